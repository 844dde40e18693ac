// Resizing a step's buffers without reallocating them every time a body grows.
#pragma once

#include <cstddef>
#include <iterator>

#include "bullet_fracture/page_populate.h"

namespace bf::detail {

// Why: a body that fractures grows by a few percent a pass. Resized to the exact size, a large
// buffer (above glibc's mmap threshold) is mapped afresh on every growth and each of its pages
// faults in on first touch, which costs microseconds a page on a virtual machine (9 us here: a
// 3 MB block matrix, 7 ms). Growing by half again makes the reallocation rare.

/// Maps in the pages of `v`'s storage at once (populatePages) when it is large: called after
/// a reallocation, before the new storage is filled.
template <class Vector>
void populateCapacity(Vector& v) {
  const std::size_t bytes = v.capacity() * sizeof(typename Vector::value_type);
  if (bytes >= kPopulateMinBytes) populatePages(v.data(), bytes);
}

/// Resizes `v` to `n` elements; when the capacity is short, reserves 1.5 n first.
template <class Vector>
void growResize(Vector& v, std::size_t n) {
  if (n > v.capacity()) {
    // Into storage mapped in before the old entries are moved there (reserve() would copy
    // them into the new storage first, faulting it in page by page).
    Vector grown(v.get_allocator());
    grown.reserve(n + n / 2);
    populateCapacity(grown);
    grown.insert(grown.end(), std::make_move_iterator(v.begin()), std::make_move_iterator(v.end()));
    v.swap(grown);
  }
  v.resize(n);
}

/// Sets `v` to `n` copies of `value`; when the capacity is short, reserves 1.5 n first (the
/// old contents are not copied).
template <class Vector, class T>
void growAssign(Vector& v, std::size_t n, const T& value) {
  if (n > v.capacity()) {
    v.clear();
    v.reserve(n + n / 2);
    populateCapacity(v);
  }
  v.assign(n, value);
}

}  // namespace bf::detail
