#pragma once
// The owner split of an element loop between threads (OwnerPlan): which thread computes which
// elements and adds into which nodes, so that every node's sum is the one-thread scatter's bit
// for bit. The loops that run it are in parallel.h.

#include <cstddef>
#include <cstdint>
#include <vector>

#include "bullet_fracture/types.h"

namespace bf::detail {

/// Node ownership for a scatter split between threads without a per-element buffer for all
/// elements. The elements are cut into `threads` contiguous ranges; a node belongs to the thread
/// whose range holds its lowest-numbered element. Thread k scatters its elements' corner
/// contributions straight into the nodes it owns, in ascending element order, exactly as the
/// one-thread scatter does; a corner whose node an earlier thread owns is "deferred": written
/// to its slot of a buffer instead. After one barrier the deferred contributions are added in
/// ascending element order, each node's by one part: either by runs of about equal counts
/// (deferBegin: the Newton matrix's deferred rows, 36 numbers a corner, too many for one
/// thread to add while the other waits) or by the part that wrote them (writerBegin: the force
/// loops' corners, 3-4 numbers each, added from the writer's own cache, which then runs the
/// node tail of those nodes too; tailBegin). Every node therefore receives the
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
  // The same corners by the part that deferred them (each node's by the part of its first
  // deferring element; on two threads part 1 has them all), each node's in ascending element
  // order: for the loops whose corners are a few numbers, which the part that wrote them then
  // adds from its own cache instead of the other core reading them over (the 24k-tet explicit
  // step on two threads: 457-463 us with the equal runs, 444-446 us by writer).
  std::vector<std::size_t> writerBegin;   // threads + 1 offsets into writerNode / writerSlot
  std::vector<std::int32_t> writerNode;   // (node, slot 4 e + c) per part, ascending e
  std::vector<std::int32_t> writerSlot;
  // Per part k: the node runs [tailRuns[2 a], tailRuns[2 a + 1]) for a in [tailBegin[k],
  // tailBegin[k + 1]), ascending, on which ownerRegionRanges runs its per-node work: the part's
  // share [ownedBegin[k], ownedBegin[k + 1]) of the node numbers, less the nodes whose corners
  // another part adds (writer lists), plus those whose corners this part adds. Every node is
  // in exactly one part's runs.
  std::vector<std::size_t> tailBegin;
  std::vector<std::size_t> tailRuns;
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
  /// Per part: seconds of gathers over the equal runs (deferBegin) since the last rebalance,
  /// from the regions that use them (the Newton matrix's): part 1 adds into rows part 0 wrote,
  /// and took about twice as long a corner as part 0 (24k tets, two threads).
  mutable std::vector<PartClock> runClock;
  /// The equal runs' boundaries: part k's run holds the nodes whose corners' middle falls in
  /// [runBoundary[k], runBoundary[k + 1]) of all deferred corners (threads + 1 fractions from
  /// 0 to 1; k / threads after build(), then moved by rebalance()).
  std::vector<double> runBoundary;

  /// Regions timed before a rebalance is considered, and the imbalance (slowest part's time
  /// over the mean, less one) it must exceed.
  static constexpr long kRebalanceRegions = 64;
  static constexpr double kRebalanceTolerance = 0.01;

  void build(int t, const std::vector<Tet>& tets, std::size_t nn, std::uint64_t rev);

  /// Moves the cuts between the parts when the timed work says they are uneven (a core slowed
  /// by another process, or parts whose data sit farther from their core), and the equal runs'
  /// boundaries when their gathers' times do. Called between steps; the results do not
  /// change, only which thread computes what. Returns whether the cuts or the runs moved.
  bool rebalance(const std::vector<Tet>& tets);

  /// New cuts `out` for parts whose current ranges `begin` (parts + 1 offsets) cost `cost` each
  /// (any unit): each part's range scaled by its speed (items per unit of cost) so that all
  /// cost the same, moved `step` of the way there (1: all the way; less, so that a noisy
  /// measurement does not swing the cuts), in multiples of `multiple` items (8 elements: the
  /// force loop's batch), in order, covering the same items.
  static void rebalancedBoundaries(const std::vector<std::size_t>& begin, const std::vector<double>& cost,
                                   double step, std::vector<std::size_t>& out, std::size_t multiple = 8);

  /// Ownership, deferred corners and the owners' lists for the element ranges `begin` (threads
  /// + 1 ascending offsets from 0 to the element count); the parts' clocks start again.
  void cut(const std::vector<Tet>& tets, const std::vector<std::size_t>& begin);

 private:
  // Reused by build(), rebalance() and cut(), so that a rebalance between steps allocates
  // nothing once the plan has been built.
  std::vector<std::int32_t> owner_, writer_;
  std::vector<std::size_t> count_, fill_, cuts_;  // count_: per node its deferred corners
  std::vector<double> seconds_;
  std::size_t deferredTotal_ = 0;

  /// The equal runs' lists (deferBegin, deferNode, deferSlot, deferIndex) from the last cut's
  /// deferred corners and runBoundary.
  void segmentRuns(const std::vector<Tet>& tets);
  /// The last cut's deferred corners grouped by part, part[v] the one that adds node v's:
  /// offsets `begin` (threads + 1) into `node` and `slot` (4 e + c), each part's in ascending
  /// element order; with `index`, each slot's place in the lists (-1 if not deferred).
  void listDeferred(const std::vector<Tet>& tets, const std::vector<std::int32_t>& part, std::vector<std::size_t>& begin,
                    std::vector<std::int32_t>& node, std::vector<std::int32_t>& slot, std::vector<std::int32_t>* index);
};

}  // namespace bf::detail
