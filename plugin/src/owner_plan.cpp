#include "owner_plan.h"

#include <algorithm>

namespace bf::detail {

void OwnerPlan::build(int t, const std::vector<Tet>& tets, std::size_t nn, std::uint64_t rev) {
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
  runBoundary.assign(T + 1, 1.0);
  for (std::size_t k = 0; k < T; ++k) runBoundary[k] = static_cast<double>(k) / static_cast<double>(T);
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

bool OwnerPlan::rebalance(const std::vector<Tet>& tets) {
  if (threads < 2 || timedRegions < kRebalanceRegions || tets.size() != elements) return false;
  const auto T = static_cast<std::size_t>(threads);
  seconds_.resize(T);  // the plan's own buffers: no allocation after the first time
  // Whether the clocks `c` say the parts are uneven (then seconds_ holds their times); the
  // clocks start again.
  const auto uneven = [&](std::vector<PartClock>& c) {
    double mean = 0.0, slowest = 0.0;
    for (std::size_t k = 0; k < T; ++k) {
      seconds_[k] = c[k].seconds;
      mean += seconds_[k] / static_cast<double>(T);
      slowest = std::max(slowest, seconds_[k]);
      c[k].seconds = 0.0;
    }
    return mean > 0.0 && slowest > (1.0 + kRebalanceTolerance) * mean;
  };
  timedRegions = 0;
  // The equal runs by their gathers' times (the other core's rows cost a part more to add
  // into than its own), in corners.
  bool runsMoved = false;
  if (deferredTotal_ > 0 && uneven(runClock)) {
    rebalancedBoundaries(deferBegin, seconds_, 0.5, cuts_, 1);
    for (std::size_t k = 1; k < T; ++k)
      runBoundary[k] = static_cast<double>(cuts_[k]) / static_cast<double>(deferredTotal_);
    runsMoved = true;
  }
  if (uneven(clock)) {
    rebalancedBoundaries(elementBegin, seconds_, 0.5, cuts_);
    if (cuts_ != elementBegin) {
      cut(tets, cuts_);  // (with the runs' new boundaries)
      return true;
    }
  }
  if (runsMoved) segmentRuns(tets);
  return runsMoved;
}

void OwnerPlan::rebalancedBoundaries(const std::vector<std::size_t>& begin, const std::vector<double>& cost,
                                 double step, std::vector<std::size_t>& out, std::size_t multiple) {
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

void OwnerPlan::cut(const std::vector<Tet>& tets, const std::vector<std::size_t>& begin) {
  const std::size_t ne = elements, nn = nodes;
  const auto T = static_cast<std::size_t>(threads);
  elementBegin = begin;
  clock.assign(T, PartClock{});
  runClock.assign(T, PartClock{});
  timedRegions = 0;
  std::vector<std::int32_t>& owner = owner_;
  owner.assign(nn, -1);
  std::vector<std::int32_t>& writer = writer_;  // per node: the part of its first deferring element
  writer.assign(nn, -1);
  deferMask.assign(ne, 0);
  std::vector<std::size_t>& nodeDeferred = count_;  // per node: its deferred corners
  nodeDeferred.assign(nn, 0);
  std::size_t& deferredTotal = deferredTotal_;
  deferredTotal = 0;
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
          if (writer[v] < 0) writer[v] = static_cast<std::int32_t>(k);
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
  segmentRuns(tets);
  // The same corners by writer: each node's in the list of the part that deferred its first.
  listDeferred(tets, writer, writerBegin, writerNode, writerSlot, nullptr);
  // The tails' node runs: node v goes to its writer if it has one, else to the part whose share
  // [ownedBegin[k], ownedBegin[k + 1]) of the node numbers holds it; the maximal runs of one
  // part, counted, then written.
  std::vector<std::int32_t>& tailPart = owner_;  // (free again after segmentRuns)
  for (std::size_t v = 0, share = 0; v < nn; ++v) {
    while (share + 1 < T && v >= ownedBegin[share + 1]) ++share;
    tailPart[v] = writer[v] >= 0 ? writer[v] : static_cast<std::int32_t>(share);
  }
  tailBegin.assign(T + 1, 0);
  for (int pass = 0; pass < 2; ++pass) {
    if (pass == 1) {
      for (std::size_t k = 0; k < T; ++k) tailBegin[k + 1] += tailBegin[k];
      tailRuns.resize(2 * tailBegin[T]);
      fill.assign(tailBegin.begin(), tailBegin.end() - 1);
    }
    for (std::size_t v = 0; v < nn;) {
      const auto k = static_cast<std::size_t>(tailPart[v]);
      std::size_t end = v + 1;
      while (end < nn && tailPart[end] == tailPart[v]) ++end;
      if (pass == 0) {
        ++tailBegin[k + 1];
      } else {
        const std::size_t at = fill[k]++;
        tailRuns[2 * at] = v;
        tailRuns[2 * at + 1] = end;
      }
      v = end;
    }
  }
}

void OwnerPlan::segmentRuns(const std::vector<Tet>& tets) {
  const std::size_t nn = nodes;
  const auto T = static_cast<std::size_t>(threads);
  const std::vector<std::size_t>& nodeDeferred = count_;  // (from cut())
  const std::size_t deferredTotal = deferredTotal_;
  // The deferred corners all belong to nodes of the earlier parts (of part 0 on two
  // threads), but after the barrier any part may add them: the nodes that have some, in
  // ascending order, are cut into one run per part, part k's run the nodes whose corners'
  // middle falls in [runBoundary[k], runBoundary[k + 1]) of all corners (equal shares at
  // first), and part k adds the corners of its run (segment k of the lists). Each node's
  // corners stay in ascending element order, so every node's sum is still the one-thread one.
  std::vector<std::int32_t>& segment = owner_;  // (the owners are not needed after cut())
  std::size_t before = 0, seg = 0;
  for (std::size_t v = 0; v < nn; ++v) {
    if (deferredTotal > 0) {
      const double middle = static_cast<double>(before + nodeDeferred[v] / 2) / static_cast<double>(deferredTotal);
      while (seg + 1 < T && middle >= runBoundary[seg + 1]) ++seg;  // (middle grows with v)
    }
    segment[v] = static_cast<std::int32_t>(seg);
    before += nodeDeferred[v];
  }
  listDeferred(tets, segment, deferBegin, deferNode, deferSlot, &deferIndex);
}

void OwnerPlan::listDeferred(const std::vector<Tet>& tets, const std::vector<std::int32_t>& part,
                             std::vector<std::size_t>& begin, std::vector<std::int32_t>& node,
                             std::vector<std::int32_t>& slot, std::vector<std::int32_t>* index) {
  const std::size_t ne = elements, nn = nodes;
  const auto T = static_cast<std::size_t>(threads);
  const std::vector<std::size_t>& nodeDeferred = count_;  // (from cut())
  begin.assign(T + 1, 0);
  for (std::size_t v = 0; v < nn; ++v)
    if (nodeDeferred[v] > 0) begin[static_cast<std::size_t>(part[v]) + 1] += nodeDeferred[v];
  for (std::size_t k = 0; k < T; ++k) begin[k + 1] += begin[k];
  node.resize(begin[T]);
  slot.resize(begin[T]);
  if (index != nullptr) index->assign(4 * ne, -1);
  std::vector<std::size_t>& fill = fill_;
  fill.assign(begin.begin(), begin.end() - 1);
  for (std::size_t e = 0; e < ne; ++e)  // ascending e: each part's list in element order
    for (int c = 0; c < 4; ++c) {
      if (!(deferMask[e] & (1u << c))) continue;
      const std::int32_t v = tets[e][static_cast<std::size_t>(c)];
      const std::size_t at = fill[static_cast<std::size_t>(part[static_cast<std::size_t>(v)])]++;
      node[at] = v;
      slot[at] = static_cast<std::int32_t>(4 * e + static_cast<std::size_t>(c));
      if (index != nullptr) (*index)[4 * e + static_cast<std::size_t>(c)] = static_cast<std::int32_t>(at);
    }
}

}  // namespace bf::detail
