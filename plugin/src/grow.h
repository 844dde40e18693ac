// Resizing a step's buffers without reallocating them every time a body grows.
#pragma once

#include <cstddef>

namespace bf::detail {

// Why: a body that fractures grows by a few percent a pass. Resized to the exact size, a large
// buffer (above glibc's mmap threshold) is mapped afresh on every growth and each of its pages
// faults in on first touch, which costs microseconds a page on a virtual machine (9 us here: a
// 3 MB block matrix, 7 ms). Growing by half again makes the reallocation rare.

/// Resizes `v` to `n` elements; when the capacity is short, reserves 1.5 n first.
template <class Vector>
void growResize(Vector& v, std::size_t n) {
  if (n > v.capacity()) v.reserve(n + n / 2);
  v.resize(n);
}

/// Sets `v` to `n` copies of `value`; when the capacity is short, reserves 1.5 n first (the
/// old contents are not copied).
template <class Vector, class T>
void growAssign(Vector& v, std::size_t n, const T& value) {
  if (n > v.capacity()) {
    v.clear();
    v.reserve(n + n / 2);
  }
  v.assign(n, value);
}

}  // namespace bf::detail
