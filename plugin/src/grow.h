// Resizing a step's buffers without reallocating them every time a body grows.
#pragma once

#include <cstddef>
#include "bullet_fracture/page_populate.h"

namespace bf::detail {

// Why: a body that fractures grows by a few percent a pass. Resized to the exact size, a large
// buffer (above glibc's mmap threshold) is mapped afresh on every growth and each of its pages
// faults in on first touch, which costs microseconds a page on a virtual machine (about 11 us
// here). Growing by half again makes the reallocation rare, and the new storage is mapped in
// at once (bullet_fracture/page_populate.h).

/// Resizes `v` to `n` elements; when the capacity is short, reserves 1.5 n first.
template <class Vector>
void growResize(Vector& v, std::size_t n) {
  if (n > v.capacity()) reservePopulated(v, n + n / 2);
  v.resize(n);
}

/// Sets `v` to `n` copies of `value`; when the capacity is short, reserves 1.5 n first (the
/// old contents are not copied).
template <class Vector, class T>
void growAssign(Vector& v, std::size_t n, const T& value) {
  if (n > v.capacity()) {
    v.clear();
    reservePopulated(v, n + n / 2);
  }
  v.assign(n, value);
}

}  // namespace bf::detail
