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

/// Node ownership for a scatter split between threads without a per-element buffer for all
/// elements. The elements are cut into `threads` contiguous ranges; a node belongs to the thread
/// whose range holds its lowest-numbered element. Thread k scatters its elements' corner
/// contributions straight into the nodes it owns, in ascending element order, exactly as the
/// one-thread scatter does; a corner whose node an earlier thread owns is "deferred": written
/// to its slot of a buffer instead. After one barrier the deferred contributions are added in
/// ascending element order, each node's by one part (the nodes with deferred corners cut into
/// one run per part of about equal counts, since on two threads the first owns them all, and
/// the other would wait while it adds them). Every node therefore receives the
/// same additions in the same order as on one thread (bit-identical), whatever the thread
/// count, and only the few elements along the range boundaries touch the buffer.
/// Built once per topology (and thread count), never inside a step that changed nothing; its
/// cuts may move between steps (rebalance()), which changes only which thread computes what.
struct OwnerPlan {
  /// What adding one deferred corner costs, in elements' work (OwnerPlan::build balances by it).
  static constexpr double kDeferredWeight = 1.0 / 12.0;

  int threads = 0;
  std::size_t elements = 0, nodes = 0;
  std::uint64_t revision = ~std::uint64_t{0};
  std::vector<std::size_t> elementBegin;  // threads + 1: thread k has [elementBegin[k], [k+1])
  std::vector<std::uint8_t> deferMask;    // per element: bit c when corner c is deferred
  std::vector<std::size_t> ownedBegin;    // threads + 1 offsets into ownedNodes
  std::vector<std::int32_t> ownedNodes;   // the nodes of each thread, ascending
  std::vector<std::size_t> deferBegin;    // threads + 1 offsets into deferNode / deferSlot
  std::vector<std::int32_t> deferNode;    // per part's run of nodes: (node, slot 4 e + c), ascending e
  std::vector<std::int32_t> deferSlot;
  std::vector<std::int32_t> deferIndex;   // per slot 4 e + c: its index in deferSlot, -1 if not deferred
  // Per part k: [splitBegin[k], splitEnd[k]), the batches of 8 of its range that hold all its
  // elements with deferred corners (empty if none; on two threads part 0 has none, part 1 the
  // layer along the cut). Outside it the part's elements write only nodes it owns, and the loops
  // take their plain scatter there: the deferral test in the hot loop cost 1.7 % more
  // instructions over the whole 24k-tet explicit step.
  std::vector<std::size_t> splitBegin, splitEnd;

  bool current(int t, std::size_t ne, std::size_t nn, std::uint64_t rev) const {
    return threads == t && elements == ne && nodes == nn && revision == rev;
  }

  /// Per part: seconds of scatter and gather work since the last rebalance (padded so the
  /// parts' clocks do not share a cache line), and the owner regions timed.
  struct alignas(64) PartClock {
    double seconds = 0.0;
  };
  mutable std::vector<PartClock> clock;
  mutable long timedRegions = 0;

  /// Regions timed before a rebalance is considered, and the imbalance (slowest part's time
  /// over the mean, less one) it must exceed.
  static constexpr long kRebalanceRegions = 64;
  static constexpr double kRebalanceTolerance = 0.01;

  void build(int t, const std::vector<Tet>& tets, std::size_t nn, std::uint64_t rev) {
    threads = t;
    elements = tets.size();
    nodes = nn;
    revision = rev;
    const std::size_t ne = elements;
    const auto T = static_cast<std::size_t>(t);
    // Equal ranges first (multiples of the force loop's batch of 8), then moved to even out
    // elements plus the deferred corners each part adds after the barrier, a corner counted as
    // kDeferredWeight of an element (what its addition costs beside an element's work in the
    // force loop and in the Newton matrix, measured). Where the cut falls changes no result.
    std::vector<std::size_t> begin(T + 1, ne);
    for (std::size_t k = 0; k < T; ++k) begin[k] = (k * ne / T) & ~std::size_t{7};
    cut(tets, begin);
    if (T > 1) {
      std::vector<double> weight(T);
      for (std::size_t k = 0; k < T; ++k)
        weight[k] = static_cast<double>(begin[k + 1] - begin[k]) +
                    kDeferredWeight * static_cast<double>(deferBegin[k + 1] - deferBegin[k]);
      rebalancedBoundaries(begin, weight, 1.0, cuts_);
      cut(tets, cuts_);
    }
  }

  /// Moves the cuts between the parts when the timed work says they are uneven (a core slowed
  /// by another process, or parts whose data sit farther from their core). Called between
  /// steps; the results do not change, only which thread computes what. Returns whether the
  /// cuts moved.
  bool rebalance(const std::vector<Tet>& tets) {
    if (threads < 2 || timedRegions < kRebalanceRegions || tets.size() != elements) return false;
    const auto T = static_cast<std::size_t>(threads);
    seconds_.resize(T);  // the plan's own buffers: no allocation after the first time
    double mean = 0.0, slowest = 0.0;
    for (std::size_t k = 0; k < T; ++k) {
      seconds_[k] = clock[k].seconds;
      mean += seconds_[k] / static_cast<double>(T);
      slowest = std::max(slowest, seconds_[k]);
    }
    for (PartClock& c : clock) c.seconds = 0.0;
    timedRegions = 0;
    if (!(mean > 0.0) || slowest <= (1.0 + kRebalanceTolerance) * mean) return false;
    rebalancedBoundaries(elementBegin, seconds_, 0.5, cuts_);
    if (cuts_ == elementBegin) return false;
    cut(tets, cuts_);
    return true;
  }

  /// New cuts `out` for parts whose current ranges `begin` (parts + 1 offsets) cost `cost` each
  /// (any unit): each part's range scaled by its speed (items per unit of cost) so that all
  /// cost the same, moved `step` of the way there (1: all the way; less, so that a noisy
  /// measurement does not swing the cuts), in multiples of `multiple` items (8 elements: the
  /// force loop's batch), in order, covering the same items.
  static void rebalancedBoundaries(const std::vector<std::size_t>& begin, const std::vector<double>& cost,
                                   double step, std::vector<std::size_t>& out, std::size_t multiple = 8) {
    const std::size_t T = cost.size(), ne = begin[T];
    const auto rate = [&](std::size_t k) {
      const auto len = static_cast<double>(begin[k + 1] - begin[k]);
      return cost[k] > 0.0 ? len / cost[k] : len;
    };
    double rateSum = 0.0;
    for (std::size_t k = 0; k < T; ++k) rateSum += rate(k);
    out.assign(begin.begin(), begin.end());
    if (!(rateSum > 0.0)) return;
    double at = 0.0;
    for (std::size_t k = 0; k + 1 < T; ++k) {
      const auto len = static_cast<double>(begin[k + 1] - begin[k]);
      at += (1.0 - step) * len + step * static_cast<double>(ne) * rate(k) / rateSum;
      const auto cut = static_cast<std::size_t>(std::max(0.0, at)) / multiple * multiple;
      out[k + 1] = std::min(ne, std::max(out[k], cut));
    }
  }

  /// Ownership, deferred corners and the owners' lists for the element ranges `begin` (threads
  /// + 1 ascending offsets from 0 to the element count); the parts' clocks start again.
  void cut(const std::vector<Tet>& tets, const std::vector<std::size_t>& begin) {
    const std::size_t ne = elements, nn = nodes;
    const auto T = static_cast<std::size_t>(threads);
    elementBegin = begin;
    clock.assign(T, PartClock{});
    timedRegions = 0;
    std::vector<std::int32_t>& owner = owner_;
    owner.assign(nn, -1);
    deferMask.assign(ne, 0);
    std::vector<std::size_t>& nodeDeferred = count_;  // per node: its deferred corners
    nodeDeferred.assign(nn, 0);
    std::size_t deferredTotal = 0;
    splitBegin.assign(T, 0);
    splitEnd.assign(T, 0);
    for (std::size_t k = 0; k < T; ++k) {
      const std::size_t b0 = elementBegin[k], b1 = elementBegin[k + 1];
      std::size_t first = b1, last = b0;  // the part's first deferring element, one past its last
      for (std::size_t e = b0; e < b1; ++e)
        for (int c = 0; c < 4; ++c) {
          const auto v = static_cast<std::size_t>(tets[e][static_cast<std::size_t>(c)]);
          if (owner[v] < 0) owner[v] = static_cast<std::int32_t>(k);
          if (owner[v] != static_cast<std::int32_t>(k)) {
            deferMask[e] = static_cast<std::uint8_t>(deferMask[e] | (1u << c));
            ++nodeDeferred[v];
            ++deferredTotal;
            first = std::min(first, e);
            last = e + 1;
          }
        }
      if (last <= first) first = last = b0;
      // In whole batches from the part's start (a multiple of 8): only the part's last one is short.
      splitBegin[k] = b0 + (first - b0) / 8 * 8;
      splitEnd[k] = std::min(b1, b0 + (last - b0 + 7) / 8 * 8);
    }
    for (auto& o : owner)
      if (o < 0) o = 0;  // a node without elements: thread 0 zeroes and updates it
    ownedBegin.assign(T + 1, 0);
    for (std::size_t v = 0; v < nn; ++v) ++ownedBegin[static_cast<std::size_t>(owner[v]) + 1];
    for (std::size_t k = 0; k < T; ++k) ownedBegin[k + 1] += ownedBegin[k];
    ownedNodes.resize(nn);
    std::vector<std::size_t>& fill = fill_;
    fill.assign(ownedBegin.begin(), ownedBegin.end() - 1);
    for (std::size_t v = 0; v < nn; ++v)
      ownedNodes[fill[static_cast<std::size_t>(owner[v])]++] = static_cast<std::int32_t>(v);
    // The deferred corners all belong to nodes of the earlier parts (of part 0 on two
    // threads), but after the barrier any part may add them: the nodes that have some, in
    // ascending order, are cut into one run per part of about equal corner counts, and part
    // k adds the corners of its run (segment k of the lists). Each node's corners stay in
    // ascending element order, so every node's sum is still the one-thread one.
    std::vector<std::int32_t>& segment = owner;  // (the owners are not needed further)
    deferBegin.assign(T + 1, 0);
    std::size_t before = 0;
    for (std::size_t v = 0; v < nn; ++v) {
      const auto seg = deferredTotal == 0 ? std::size_t{0} : std::min(T - 1, (before + nodeDeferred[v] / 2) * T / deferredTotal);
      segment[v] = static_cast<std::int32_t>(seg);
      before += nodeDeferred[v];
      deferBegin[seg + 1] += nodeDeferred[v];
    }
    for (std::size_t k = 0; k < T; ++k) deferBegin[k + 1] += deferBegin[k];
    deferNode.resize(deferBegin[T]);
    deferSlot.resize(deferBegin[T]);
    deferIndex.assign(4 * ne, -1);
    fill.assign(deferBegin.begin(), deferBegin.end() - 1);
    for (std::size_t e = 0; e < ne; ++e)  // ascending e: each segment's list in element order
      for (int c = 0; c < 4; ++c) {
        if (!(deferMask[e] & (1u << c))) continue;
        const std::int32_t v = tets[e][static_cast<std::size_t>(c)];
        const std::size_t at = fill[static_cast<std::size_t>(segment[static_cast<std::size_t>(v)])]++;
        deferNode[at] = v;
        deferSlot[at] = static_cast<std::int32_t>(4 * e + static_cast<std::size_t>(c));
        deferIndex[4 * e + static_cast<std::size_t>(c)] = static_cast<std::int32_t>(at);
      }
  }

 private:
  // Reused by build(), rebalance() and cut(), so that a rebalance between steps allocates
  // nothing once the plan has been built.
  std::vector<std::int32_t> owner_;
  std::vector<std::size_t> count_, fill_, cuts_;
  std::vector<double> seconds_;
};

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
/// sum of what scatter() returned (an integer, so the sum is order-independent).
template <class Scatter, class Gather>
long ownerRegion(const OwnerPlan& plan, Scatter&& scatter, Gather&& gather) {
  long total = 0;
  OwnerPlan::PartClock* clock = plan.clock.data();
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
      clock[k].seconds += partClockNow() - t0;
    });
  }
  ++plan.timedRegions;
  return total;
}

/// The owner split's region with per-node work on contiguous node ranges, which vectorises
/// where the owned-node lists of ownerRegion do not: one fork and join on plan.threads threads,
/// and for every part k with its share [begin, end) = [k n / parts, (k + 1) n / parts) of the
/// plan's nodes:
///   1. before(begin, end), e.g. zeroing the sums; barrier;
///   2. scatter(k); barrier;
///   3. gather(k) (the deferred corners of part k's nodes); barrier;
///   4. after(begin, end): anything per node that needs its finished sum.
/// Each node's result is computed by the same operations whoever runs it, so the outcome does
/// not depend on the team size. Steps 2 and 3 are timed into the plan's clock as in
/// ownerRegion. Returns the sum of what scatter() returned.
template <class Before, class Scatter, class Gather, class After>
long ownerRegionRanges(const OwnerPlan& plan, Before&& before, Scatter&& scatter, Gather&& gather,
                       After&& after) {
  long total = 0;
  const int parts = plan.threads;
  // The node shares follow the ownership (the nodes of part k are mostly those it owns, and
  // their number follows the element cuts, which follow the parts' measured speeds).
  const auto share = [&](std::size_t k) { return plan.ownedBegin[k]; };
  OwnerPlan::PartClock* clock = plan.clock.data();
#ifdef _OPENMP
#pragma omp parallel num_threads(parts) reduction(+ : total)
#endif
  {
    forThreadParts(parts, [&](std::size_t k) { before(share(k), share(k + 1)); });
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
    });
    regionBarrier();
    forThreadParts(parts, [&](std::size_t k) { after(share(k), share(k + 1)); });
  }
  ++plan.timedRegions;
  return total;
}

}  // namespace bf::detail
