#pragma once
// Mapping a large buffer's memory in at once. A body that fractures grows its buffers (node and
// element arrays, contact and coupling lists) within a step, and each new page of a fresh
// allocation faults in on first touch: on a virtual machine that costs about 11 us a page
// (measured here), against under 1 us a page when the same pages are mapped in by one system
// call. The allocator below does that for every allocation of 64 KiB or more.

#include <cstddef>
#include <iterator>
#include <memory>
#include <type_traits>
#include <vector>

namespace bf {

/// Smallest allocation, bytes, whose pages PopulatingAllocator maps in at once (16 pages of 4 KiB:
/// below that, the system call costs about what the faults it saves do on bare metal).
inline constexpr std::size_t kPopulateMinBytes = std::size_t{64} << 10;

/// Maps in the whole pages of [data, data + bytes) for writing with one system call (Linux 5.14
/// and later: madvise MADV_POPULATE_WRITE), without changing their contents; pages already
/// mapped are left as they are. Returns whether the system did so. Elsewhere, or when the
/// kernel refuses, it does nothing (false) and the pages fault in on first touch as usual.
/// `data` must point into one live allocation of at least `bytes` bytes.
bool populatePages(void* data, std::size_t bytes) noexcept;

/// std::allocator, except that an allocation of kPopulateMinBytes or more has its pages mapped
/// in at once (populatePages), so that filling it does not fault page by page. For the buffers
/// that grow while a body fractures.
template <class T>
class PopulatingAllocator {
 public:
  using value_type = T;
  using is_always_equal = std::true_type;
  using propagate_on_container_move_assignment = std::true_type;

  PopulatingAllocator() noexcept = default;
  template <class U>
  PopulatingAllocator(const PopulatingAllocator<U>&) noexcept {}  // NOLINT: converting, as std::allocator

  /// Storage for `n` objects (uninitialised), pages mapped in when it is large.
  T* allocate(std::size_t n) {
    T* p = std::allocator<T>().allocate(n);
    if (n * sizeof(T) >= kPopulateMinBytes) populatePages(p, n * sizeof(T));
    return p;
  }
  /// Frees what allocate(n) returned.
  void deallocate(T* p, std::size_t n) noexcept { std::allocator<T>().deallocate(p, n); }

  template <class U>
  bool operator==(const PopulatingAllocator<U>&) const noexcept {
    return true;
  }
  template <class U>
  bool operator!=(const PopulatingAllocator<U>&) const noexcept {
    return false;
  }
};

/// Gives the vector `v` (any allocator) room for `capacity` elements when it has less: its
/// elements move into new storage whose pages are mapped in first (populatePages, when it is
/// kPopulateMinBytes or more), so that neither the move nor later filling faults page by page
/// (std::vector::reserve would copy into the new storage first).
template <class Vector>
void reservePopulated(Vector& v, std::size_t capacity) {
  if (capacity <= v.capacity()) return;
  Vector grown(v.get_allocator());
  grown.reserve(capacity);
  const std::size_t bytes = grown.capacity() * sizeof(typename Vector::value_type);
  if (bytes >= kPopulateMinBytes) populatePages(grown.data(), bytes);
  grown.insert(grown.end(), std::make_move_iterator(v.begin()), std::make_move_iterator(v.end()));
  v.swap(grown);
}

/// reservePopulated(v, capacity), then the whole new capacity written once (its elements
/// value-initialised past size() and dropped again; the elements kept). For storage taken
/// ahead of its use: on a virtual machine a page mapped in but not yet written from user space
/// still costs microseconds at its first write (about 4.5 us a page here).
template <class Vector>
void reserveWritten(Vector& v, std::size_t capacity) {
  if (capacity <= v.capacity()) return;
  reservePopulated(v, capacity);
  const std::size_t n = v.size();
  v.resize(v.capacity());
  v.resize(n);
}

/// A std::vector whose large allocations are mapped in at once (PopulatingAllocator).
template <class T>
using PopulatedVector = std::vector<T, PopulatingAllocator<T>>;

}  // namespace bf
