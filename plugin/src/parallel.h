#pragma once
// Deterministic element loops on several threads (OpenMP). An element loop that adds each
// element's corner contributions into shared node arrays is split in two:
//   1. elements in fixed chunks, in parallel, each writing its contributions into its own slot
//      of a per-element buffer (no shared writes);
//   2. nodes in parallel, each node summing its elements' contributions from the buffer in
//      ascending element order (the node's incidence list), which is the order in which the
//      one-thread loop adds them into that node.
// The sums are therefore the same floating-point operations in the same order whatever the
// thread count, and the same as the one-thread scatter: bit-identical results. Only integer
// counts are reduced across threads.

#include <cstddef>
#include <cstdint>
#include <vector>

#include "bullet_fracture/types.h"

namespace bf::detail {

/// Elements per work item of the parallel element loops (a multiple of the force loop's
/// batch of 8); below two chunks a loop runs on one thread.
inline constexpr std::size_t kElementChunk = 512;

/// Whether a loop over `count` items is worth running on `threads` threads.
inline bool runParallel(int threads, std::size_t count) {
  return threads > 1 && count >= 2 * kElementChunk;
}

/// The two passes in one parallel region (one fork and join, one barrier between them), on
/// `threads` threads:
///   1. body(begin, end) for the chunks [k c, min((k + 1) c, count)) of the elements [0, count)
///      with c = kElementChunk; it writes element slots only and returns an integer count;
///   2. add(node, element, corner) for every node of [0, nodes) and each of its elements in
///      ascending order (incident[node] is sorted), `corner` the node's slot 0-3 in
///      tets[element]; add() may write only to the node's own entries.
/// Returns the sum of what body() returned (an integer, so the sum is order-independent).
template <class Body, class Add>
long elementsThenNodes(int threads, std::size_t count, Body&& body, std::size_t nodes,
                       const std::vector<std::vector<std::int32_t>>& incident,
                       const std::vector<Tet>& tets, Add&& add) {
  const auto chunks = static_cast<std::ptrdiff_t>((count + kElementChunk - 1) / kElementChunk);
  const auto n = static_cast<std::ptrdiff_t>(nodes);
  long total = 0;
#ifdef _OPENMP  // targets that include this header link OpenMP::OpenMP_CXX like the core
#pragma omp parallel num_threads(threads)
#endif
  {
#ifdef _OPENMP
#pragma omp for schedule(static) reduction(+ : total)
#endif
    for (std::ptrdiff_t k = 0; k < chunks; ++k) {
      const std::size_t begin = static_cast<std::size_t>(k) * kElementChunk;
      const std::size_t end = begin + kElementChunk < count ? begin + kElementChunk : count;
      total += static_cast<long>(body(begin, end));
    }
    // (the implicit barrier of the loop above: every element slot is written)
#ifdef _OPENMP
#pragma omp for schedule(static, 256)
#endif
    for (std::ptrdiff_t i = 0; i < n; ++i) {
      const auto node = static_cast<std::int32_t>(i);
      for (const std::int32_t e : incident[static_cast<std::size_t>(i)]) {
        const Tet& t = tets[static_cast<std::size_t>(e)];
        const int corner = t[0] == node ? 0 : t[1] == node ? 1 : t[2] == node ? 2 : 3;
        add(static_cast<std::size_t>(i), static_cast<std::size_t>(e), corner);
      }
    }
  }
  return total;
}

/// Grows `buffer` to at least `size` entries; never shrinks it, so a body's steps allocate only
/// after fracture has added elements.
inline void reserveScratch(std::vector<double>& buffer, std::size_t size) {
  if (buffer.size() < size) buffer.resize(size);
}

}  // namespace bf::detail
