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

#include <algorithm>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "bullet_fracture/types.h"
#include "owner_plan.h"

#ifdef _OPENMP
#include <omp.h>
#endif

namespace bf::detail {

/// Elements per work item of the parallel element loops (a multiple of the force loop's
/// batch of 8); below two chunks a loop runs on one thread.
inline constexpr std::size_t kElementChunk = 512;

/// Whether a loop over `count` items is worth running on `threads` threads.
inline bool runParallel(int threads, std::size_t count) {
  return threads > 1 && count >= 2 * kElementChunk;
}

/// Rows per thread below which the implicit solver's vector loops (CG's updates and the
/// preconditioner) stay on one thread while its block product is split: each entry is a few
/// loads and stores, and the entries the other core wrote last must first cross over to it.
/// On this project's two-core machine, at 2,500 nodes (the shatter benchmark's slab) the
/// split loops took 54-56 us of a CG iteration against 35-36 us on one thread, and the
/// iteration fell from 85-89 to 68-73 us; at 4,900 and 20,000 nodes the two were even, because
/// a product on two threads then reads more of the vector from the other core (README,
/// "Session 25").
inline constexpr std::size_t kVectorRowsPerThread = 2048;

/// The parts for a vector loop over `rows` rows where an element loop would use `parts`:
/// those, if each gets at least `perThread` rows, else 1.
inline int vectorParts(int parts, std::size_t rows, std::size_t perThread = kVectorRowsPerThread) {
  return parts > 1 && rows >= perThread * static_cast<std::size_t>(parts) ? parts : 1;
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

/// Inside a parallel region: f(k) for the parts k of [0, parts) this thread takes (its number,
/// then every team size further on), so a team smaller than `parts` still covers them all.
template <class F>
void forThreadParts(int parts, F&& f) {
#ifdef _OPENMP
  const int tid = omp_get_thread_num(), team = omp_get_num_threads();
#else
  const int tid = 0, team = 1;
#endif
  for (int k = tid; k < parts; k += team) f(static_cast<std::size_t>(k));
}

/// part(k, begin, end) for the parts k of [0, parts), each over its range [k n / parts, (k + 1)
/// n / parts) of [0, n), on `parts` threads (parts > 1) or in one call of part 0 over [0, n):
/// for work where each row is computed on its own (no sums across rows), so the result is the
/// same bit for bit either way; k names a part's own scratch.
template <class Part>
void partRanges(int parts, std::size_t n, Part&& part) {
  if (parts <= 1) {
    part(std::size_t{0}, std::size_t{0}, n);
    return;
  }
#ifdef _OPENMP
#pragma omp parallel num_threads(parts)
#endif
  forThreadParts(parts, [&](std::size_t k) {
    const auto P = static_cast<std::size_t>(parts);
    part(k, k * n / P, (k + 1) * n / P);
  });
}

/// rows(begin, end) over [0, n) cut into `parts` contiguous ranges as partRanges() cuts them.
template <class Rows>
void rowRanges(int parts, std::size_t n, Rows&& rows) {
  partRanges(parts, n, [&](std::size_t, std::size_t begin, std::size_t end) { rows(begin, end); });
}

/// Part k's elements in order as plain(begin, end) + split(begin, end) + plain(begin, end):
/// split() over the batches that hold its deferred corners (OwnerPlan::splitBegin), plain()
/// over the rest, whose elements write only nodes the part owns. Returns the sum of the three
/// counts they return.
template <class Plain, class Split>
long splitRanges(const OwnerPlan& plan, std::size_t k, Plain&& plain, Split&& split) {
  const std::size_t s0 = plan.splitBegin[k], s1 = plan.splitEnd[k];
  return static_cast<long>(plain(plan.elementBegin[k], s0)) + static_cast<long>(split(s0, s1)) +
         static_cast<long>(plain(s1, plan.elementBegin[k + 1]));
}

/// A barrier of the enclosing parallel region (nothing without OpenMP).
inline void regionBarrier() {
#ifdef _OPENMP
#pragma omp barrier
#endif
}

/// Seconds on the steady clock, for timing the owner split's parts.
inline double partClockNow() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

/// The owner split's parallel region (OwnerPlan), one fork and join on plan.threads threads:
/// scatter(k) for every part k (the part's own nodes and elements), one barrier, then
/// gather(k) for every part (the deferred corners of its nodes, and anything per node). A team
/// smaller than asked for takes several parts per thread; the result does not change. Each
/// part's scatter and gather time goes to the plan's clock (OwnerPlan::rebalance). Returns the
/// sum of what scatter() returned (an integer, so the sum is order-independent). With
/// `equalRuns` the gathers add the equal runs' corners (deferBegin), and their times also go
/// to the plan's runClock, which moves the runs' boundaries.
template <class Scatter, class Gather>
long ownerRegion(const OwnerPlan& plan, Scatter&& scatter, Gather&& gather, bool equalRuns = false) {
  long total = 0;
  OwnerPlan::PartClock* clock = plan.clock.data();
  OwnerPlan::PartClock* runClock = plan.runClock.data();
#ifdef _OPENMP
#pragma omp parallel num_threads(plan.threads) reduction(+ : total)
#endif
  {
    forThreadParts(plan.threads, [&](std::size_t k) {
      const double t0 = partClockNow();
      total += static_cast<long>(scatter(k));
      clock[k].seconds += partClockNow() - t0;
    });
    regionBarrier();
    forThreadParts(plan.threads, [&](std::size_t k) {
      const double t0 = partClockNow();
      gather(k);
      const double dt = partClockNow() - t0;
      clock[k].seconds += dt;
      if (equalRuns) runClock[k].seconds += dt;
    });
  }
  ++plan.timedRegions;
  return total;
}

/// The owner split's region with per-node work on contiguous node runs, which vectorises
/// where the owned-node lists of ownerRegion do not: one fork and join on plan.threads threads,
/// and for every part k:
///   1. before(begin, end) on its share [begin, end) = [ownedBegin[k], ownedBegin[k + 1]) of the
///      node numbers, e.g. zeroing the sums; barrier;
///   2. scatter(k); barrier;
///   3. gather(k): the deferred corners that part k wrote (the plan's writer lists), then
///      after(k, begin, end) for each of its tail runs (OwnerPlan::tailRuns): anything per
///      node that needs its finished sum. A node's run belongs to the part that adds its
///      deferred corners, so no barrier is needed between the two.
/// Each node's result is computed by the same operations whoever runs it, so the outcome does
/// not depend on the team size. Steps 2 and 3's gather are timed into the plan's clock as in
/// ownerRegion. Returns the sum of what scatter() returned.
template <class Before, class Scatter, class Gather, class After>
long ownerRegionRanges(const OwnerPlan& plan, Before&& before, Scatter&& scatter, Gather&& gather,
                       After&& after) {
  long total = 0;
  const int parts = plan.threads;
  OwnerPlan::PartClock* clock = plan.clock.data();
#ifdef _OPENMP
#pragma omp parallel num_threads(parts) reduction(+ : total)
#endif
  {
    forThreadParts(parts, [&](std::size_t k) { before(plan.ownedBegin[k], plan.ownedBegin[k + 1]); });
    regionBarrier();
    forThreadParts(parts, [&](std::size_t k) {
      const double t0 = partClockNow();
      total += static_cast<long>(scatter(k));
      clock[k].seconds += partClockNow() - t0;
    });
    regionBarrier();
    forThreadParts(parts, [&](std::size_t k) {
      const double t0 = partClockNow();
      gather(k);
      clock[k].seconds += partClockNow() - t0;
      for (std::size_t a = plan.tailBegin[k]; a < plan.tailBegin[k + 1]; ++a)
        after(k, plan.tailRuns[2 * a], plan.tailRuns[2 * a + 1]);
    });
  }
  ++plan.timedRegions;
  return total;
}

}  // namespace bf::detail
