// The implicit solver's coarse space and preconditioner (implicit_solver.h): aggregates of
// nodes, their piecewise rigid motions Z, the Galerkin matrix Z^T A Z from the assembled
// blocks and its envelope Cholesky factor, and the two-level preconditioner
// D^-1 + Z (Z^T A Z)^-1 Z^T.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include <Eigen/Eigenvalues>

#include "avx2_util.h"
#include "grow.h"
#include "implicit_solver.h"
#include "parallel.h"
#include "union_find.h"

#ifdef _OPENMP
#include <omp.h>
#endif

namespace bf::detail {

// Coarse space: piecewise rigid motions. For a stiff body the slowest modes of the
// block-Jacobi preconditioned matrix are the rigid motions (their eigenvalue is the mass, the
// others' h^2 times the stiffness, up to 1e15 times larger at E = 1e11 Pa, rho = 10 kg/m^3,
// h = 1/30 s); for a clamped slender body they are its smooth bending modes, which the rigid
// motions of slices of it represent (a beam made of rigid cross-sections). The aggregates'
// rigid motions span both: the body's own rigid motions are in their span. The additive
// two-level preconditioner D^-1 + Z (Z^T A Z)^-1 Z^T removes them.
namespace {
// Aggregates aimed at: one per kNodesPerAggregate nodes, at most kMaxAggregates (the coarse
// matrix, 6 kMaxAggregates square, is factorised in its envelope once per Newton iteration). Measured:
// on the shattered 10k-tet slab 24 nodes per aggregate took as many CG iterations as 48 at
// about 4x the factorisation time; 96 is too coarse for a clamped beam's bending modes.
constexpr int kNodesPerAggregate = 48;
constexpr int kMaxAggregates = 110;
// Distinct aggregates gathered at once along one node's row of blocks (prepareCoarse): a row
// reaching more is added in several rounds, which changes nothing but the order of additions.
constexpr int kMaxRowAggregates = 8;
// The nodes i with keep(i), listed by aggregate and ascending within each (a counting sort):
// aggregate g's are list[begin[g] .. begin[g + 1]). `fill` is scratch.
template <class Keep>
void listByAggregate(const std::vector<std::int32_t>& aggregate, std::size_t aggregates, Keep keep,
                     std::vector<std::int32_t>& begin, std::vector<std::int32_t>& list, std::vector<std::int32_t>& fill) {
  const std::size_t n = aggregate.size();
  begin.assign(aggregates + 1, 0);
  for (std::size_t i = 0; i < n; ++i)
    if (keep(i)) ++begin[static_cast<std::size_t>(aggregate[i]) + 1];
  for (std::size_t g = 0; g < aggregates; ++g) begin[g + 1] += begin[g];
  growResize(list, static_cast<std::size_t>(begin[aggregates]));
  fill.assign(begin.begin(), begin.end() - 1);
  for (std::size_t i = 0; i < n; ++i)
    if (keep(i)) list[static_cast<std::size_t>(fill[static_cast<std::size_t>(aggregate[i])]++)] = static_cast<std::int32_t>(i);
}
}  // namespace

void ImplicitSolver::buildAggregates(const FemBody& b) {
  const Points& X = b.nodes_.restPositions;
  const Eigen::Index n = X.cols();
  aggregate_.assign(static_cast<std::size_t>(n), 0);
  aggNodes_ = static_cast<std::size_t>(n);
  aggElements_ = b.rest_.tets.size();
  const int target = std::clamp(static_cast<int>(n / kNodesPerAggregate), 1, kMaxAggregates);
  aggregates_ = 1;
  std::vector<long> cellOf(static_cast<std::size_t>(n), 0);
  if (target > 1 && n > 0) {
    const Vec3 lo = X.rowwise().minCoeff(), hi = X.rowwise().maxCoeff();
    const Vec3 ext = (hi - lo).cwiseMax(1e-12);
    // A grid of about `target` cells over the bounding box; the cell edge grows until the
    // grid has at most twice that many cells (thin or flat bodies).
    double edge = std::cbrt(ext.prod() / target);
    std::array<long, 3> cells{1, 1, 1};
    for (int tries = 0; tries < 200; ++tries) {
      for (int k = 0; k < 3; ++k) cells[static_cast<std::size_t>(k)] = std::max(1L, std::lround(ext[k] / edge));
      if (cells[0] * cells[1] * cells[2] <= 2 * target) break;
      edge *= 1.1;
    }
    for (Eigen::Index i = 0; i < n; ++i) {
      long c[3];
      for (int k = 0; k < 3; ++k) {
        const long m = cells[static_cast<std::size_t>(k)];
        c[k] = std::clamp(static_cast<long>(std::floor((X(k, i) - lo[k]) / ext[k] * static_cast<double>(m))), 0L, m - 1);
      }
      cellOf[static_cast<std::size_t>(i)] = (c[2] * cells[1] + c[1]) * cells[0] + c[0];
    }
  }
  // An aggregate is a connected part of one cell: nodes joined through the cell's elements.
  // It never spans a crack (nor two pieces): the rigid motion of a cell cut by a crack is not
  // a slow motion of either side, while the sides' own rigid motions are the slow modes a
  // crack adds. Union-find over the nodes, then ids in order of first appearance over the
  // nodes, renumbered by orderAggregates (deterministic).
  std::vector<std::int32_t>& root = aggRoot_;
  root.resize(static_cast<std::size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i) root[static_cast<std::size_t>(i)] = static_cast<std::int32_t>(i);
  for (const Tet& t : b.rest_.tets)
    for (int a = 0; a < 4; ++a)
      for (int c = a + 1; c < 4; ++c)
        if (cellOf[static_cast<std::size_t>(t[a])] == cellOf[static_cast<std::size_t>(t[c])]) unite(root, t[a], t[c]);
  // A node alone in its part of a cell (a crack cut it off from the cell's other nodes on
  // its side) joins the largest part of a neighbouring cell it shares an element with: the
  // same side of the crack, so the aggregate's rigid motion is still a slow one. Alone it
  // would be an aggregate of three translations a Jacobi block already inverts, and the
  // shattered slab grew 30-60 of them, which widened the coarse factor's envelope by half
  // again to twice for no fewer CG iterations.
  {
    std::vector<std::int32_t>& size = aggSize_;
    std::vector<std::int32_t>& best = aggBest_;
    size.assign(static_cast<std::size_t>(n), 0);
    best.assign(static_cast<std::size_t>(n), -1);
    for (Eigen::Index i = 0; i < n; ++i) ++size[static_cast<std::size_t>(findRoot(root, static_cast<std::int32_t>(i)))];
    // Deterministic: the largest neighbouring part, ties to the lower root.
    const auto offer = [&](std::int32_t r, std::int32_t c) {
      if (size[static_cast<std::size_t>(r)] != 1) return;
      std::int32_t& bst = best[static_cast<std::size_t>(r)];
      if (bst < 0 || size[static_cast<std::size_t>(c)] > size[static_cast<std::size_t>(bst)] ||
          (size[static_cast<std::size_t>(c)] == size[static_cast<std::size_t>(bst)] && c < bst))
        bst = c;
    };
    // Only the lone nodes' own elements (a few dozen nodes of thousands).
    for (Eigen::Index i = 0; i < n; ++i) {
      const auto s = static_cast<std::size_t>(i);
      if (size[s] != 1 || root[s] != static_cast<std::int32_t>(i)) continue;
      for (const std::int32_t e : b.incident_[s])
        for (const std::int32_t v : b.rest_.tets[static_cast<std::size_t>(e)])
          if (v != static_cast<std::int32_t>(i)) offer(static_cast<std::int32_t>(i), findRoot(root, v));
    }
    // Every lone node joins the part it chose as that part was (two lone neighbours that
    // chose each other end up together, still connected).
    for (Eigen::Index i = 0; i < n; ++i) {
      const auto s = static_cast<std::size_t>(i);
      if (best[s] >= 0) unite(root, static_cast<std::int32_t>(i), best[s]);
    }
  }
  std::vector<std::int32_t>& idOf = aggId_;
  idOf.assign(static_cast<std::size_t>(n), -1);
  int count = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto r = static_cast<std::size_t>(findRoot(root, static_cast<std::int32_t>(i)));
    if (idOf[r] < 0) idOf[r] = count++;
    aggregate_[static_cast<std::size_t>(i)] = idOf[r];
  }
  aggregates_ = std::max(1, count);
  orderAggregates();
  const auto g = static_cast<std::size_t>(aggregates_);
  aggCentre_.resize(g);
  aggMoment_.resize(g);
  aggFree_.resize(g);
  aggRotations_.resize(g);
  growResize(coarseZ_, static_cast<std::size_t>(n));
  growResize(coarseD_, static_cast<std::size_t>(n));
  coarseDim_ = 6 * aggregates_;
  coarseY_.resize(6 * aggregates_);
}

void ImplicitSolver::orderAggregates() {
  // Reverse Cuthill-McKee over the aggregates that share a block of the Newton matrix: the
  // coarse factor's envelope (skyline_cholesky.h) is each row's reach back to its first
  // coupled aggregate, and a breadth-first numbering keeps that within about one level of
  // the search. Numbered in order of first appearance, the aggregates a crack cuts off (whose
  // nodes fracture appended at the end) came last and reached back across the whole body.
  const auto G = static_cast<std::size_t>(aggregates_);
  if (G < 3) return;
  std::vector<std::int32_t>& adjBegin = aggAdjBegin_;
  std::vector<std::int32_t>& adj = aggAdj_;
  std::vector<std::int32_t>& nodeBegin = aggOrder_;
  std::vector<std::int32_t>& nodes = aggTrial_;
  std::vector<std::int32_t>& stamp = aggLevel_;
  listByAggregate(aggregate_, G, [](std::size_t) { return true; }, nodeBegin, nodes, stamp);
  stamp.assign(G, -1);
  adjBegin.assign(G + 1, 0);
  adj.clear();
  // Each aggregate's neighbours through its nodes' rows of the block pattern (a counting sort
  // of the nodes by aggregate first), each stamped once.
  const std::int32_t* rowBegin = pattern_.rowBegin.data();
  const std::int32_t* col = pattern_.col.data();
  for (std::size_t g = 0; g < G; ++g) {
    stamp[g] = static_cast<std::int32_t>(g);
    for (std::int32_t k = nodeBegin[g]; k < nodeBegin[g + 1]; ++k) {
      const auto i = static_cast<std::size_t>(nodes[static_cast<std::size_t>(k)]);
      for (std::int32_t q = rowBegin[i]; q < rowBegin[i + 1]; ++q) {
        const std::int32_t c = aggregate_[static_cast<std::size_t>(col[q])];
        if (stamp[static_cast<std::size_t>(c)] == static_cast<std::int32_t>(g)) continue;
        stamp[static_cast<std::size_t>(c)] = static_cast<std::int32_t>(g);
        adj.push_back(c);
      }
    }
    adjBegin[g + 1] = static_cast<std::int32_t>(adj.size());
    std::sort(adj.begin() + adjBegin[g], adj.end());
  }
  const auto degree = [&](std::int32_t g) { return adjBegin[static_cast<std::size_t>(g) + 1] - adjBegin[static_cast<std::size_t>(g)]; };
  std::vector<std::int32_t>& order = aggOrder_;
  std::vector<std::int32_t>& level = aggLevel_;
  order.clear();
  level.assign(G, -1);
  // Breadth-first from `start` over the aggregates not yet numbered (level -1), each level's
  // aggregates by ascending degree (stable: then by number); appends to `out` and returns the
  // last one reached (on the deepest level).
  const auto bfs = [&](std::int32_t start, std::vector<std::int32_t>& out) {
    const std::size_t head0 = out.size();
    out.push_back(start);
    level[static_cast<std::size_t>(start)] = 0;
    for (std::size_t head = head0; head < out.size(); ++head) {
      const std::int32_t g = out[head];
      const std::size_t from = out.size();
      for (std::int32_t k = adjBegin[static_cast<std::size_t>(g)]; k < adjBegin[static_cast<std::size_t>(g) + 1]; ++k) {
        const std::int32_t c = adj[static_cast<std::size_t>(k)];
        if (level[static_cast<std::size_t>(c)] >= 0) continue;
        level[static_cast<std::size_t>(c)] = level[static_cast<std::size_t>(g)] + 1;
        out.push_back(c);
      }
      std::stable_sort(out.begin() + static_cast<std::ptrdiff_t>(from), out.end(),
                       [&](std::int32_t x, std::int32_t y) { return degree(x) < degree(y); });
    }
    return out.back();
  };
  std::vector<std::int32_t>& trial = aggSize_;  // (free again: the merge above is done)
  for (std::size_t g0 = 0; g0 < G; ++g0) {
    if (level[g0] >= 0) continue;
    // A pseudo-peripheral start for each component (piece): the far end of a search from its
    // first aggregate, twice.
    std::int32_t start = static_cast<std::int32_t>(g0);
    for (int sweep = 0; sweep < 2; ++sweep) {
      trial.clear();
      const std::int32_t far = bfs(start, trial);
      for (std::int32_t g : trial) level[static_cast<std::size_t>(g)] = -1;
      start = far;
    }
    bfs(start, order);
  }
  // Reversed, as old number -> new.
  std::vector<std::int32_t>& newId = aggTrial_;
  newId.assign(G, 0);
  for (std::size_t k = 0; k < G; ++k) newId[static_cast<std::size_t>(order[k])] = static_cast<std::int32_t>(G - 1 - k);
  for (std::int32_t& a : aggregate_) a = newId[static_cast<std::size_t>(a)];
}

void ImplicitSolver::prepareCoarse(const FemBody& b) {
  const Points& x = b.nodes_.positions;
  const Eigen::Index n = x.cols();
  if (aggNodes_ != static_cast<std::size_t>(n) || aggElements_ != b.rest_.tets.size())
    buildAggregates(b);
  const auto G = static_cast<std::size_t>(aggregates_);
  // Centroid and second moment of each aggregate's free nodes.
  std::fill(aggCentre_.begin(), aggCentre_.end(), Vec3::Zero());
  std::fill(aggMoment_.begin(), aggMoment_.end(), Mat3::Zero());
  std::fill(aggFree_.begin(), aggFree_.end(), 0);
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto s = static_cast<std::size_t>(i);
    if (fixed_[s]) continue;
    const auto a = static_cast<std::size_t>(aggregate_[s]);
    aggCentre_[a] += x.col(i);
    ++aggFree_[a];
  }
  for (std::size_t a = 0; a < G; ++a)
    if (aggFree_[a] > 0) aggCentre_[a] /= aggFree_[a];
  // The free nodes of each aggregate, ascending (aggId_: buildAggregates' scratch, free again).
  listByAggregate(aggregate_, G, [this](std::size_t i) { return fixed_[i] == 0; }, aggListBegin_, aggList_, aggId_);
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto s = static_cast<std::size_t>(i);
    if (fixed_[s]) continue;
    const auto a = static_cast<std::size_t>(aggregate_[s]);
    const Vec3 d = x.col(i) - aggCentre_[a];
    aggMoment_[a] += d * d.transpose();
  }
  // Rotations only where the free nodes are not collinear (then the mass alone makes the
  // aggregate's block definite); scaled by the aggregate's radius.
  std::vector<double>& scale = aggScale_;
  scale.assign(G, 0.0);
  for (std::size_t a = 0; a < G; ++a) {
    aggRotations_[a] = 0;
    if (aggFree_[a] < 3) continue;
    const Eigen::SelfAdjointEigenSolver<Mat3> es(aggMoment_[a], Eigen::EigenvaluesOnly);
    const Vec3 ev = es.eigenvalues();  // ascending
    if (!(ev[1] > 1e-8 * ev[2])) continue;
    aggRotations_[a] = 1;
    scale[a] = 1.0 / std::sqrt(aggMoment_[a].trace() / aggFree_[a]);
  }
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto s = static_cast<std::size_t>(i);
    Mat36& z = coarseZ_[s];
    z.setZero();
    coarseD_[s].setZero();
    if (fixed_[s]) continue;
    const auto a = static_cast<std::size_t>(aggregate_[s]);
    z.leftCols<3>().setIdentity();
    if (!aggRotations_[a]) continue;
    const Vec3 d = scale[a] * (x.col(i) - aggCentre_[a]);
    coarseD_[s] = d;
    // Column 3 + k: e_k x d, i.e. the block -[d]x.
    z(0, 4) = d[2], z(0, 5) = -d[1];
    z(1, 3) = -d[2], z(1, 5) = d[0];
    z(2, 3) = d[1], z(2, 4) = -d[0];
  }
  // Galerkin matrix: lumped mass and ground per node, then the element blocks
  // A_ca = (vol/2) [h^2 ((b_a.S+ b_c) I + 2 mu ((b_a.b_c) Fe Fe^T + ge_a ge_c^T)
  //                      + 2 lambda ge_c ge_a^T)
  //               + h (2 psi ((b_a.b_c) Fd Fd^T + gd_a gd_c^T) + 2 phi gd_c gd_a^T)],
  // g = F b (the matrix apply() multiplies by, written per corner pair).
  // The structure: the aggregates each aggregate's rows couple with, in their lower triangle
  // (the element blocks' pattern, the springs outside it, the rigid links' aggregates).
  const std::vector<ExternalJacobianBlock>& ext = b.externalJacobian_;
  const std::int32_t* rowBegin = pattern_.rowBegin.data();
  const std::int32_t* col = pattern_.col.data();
  aggLow_.resize(G);
  for (std::size_t a = 0; a < G; ++a) aggLow_[a] = static_cast<std::int32_t>(a);
  for (std::size_t i = 0; i < static_cast<std::size_t>(n); ++i) {
    std::int32_t& low = aggLow_[static_cast<std::size_t>(aggregate_[i])];
    for (std::int32_t k = rowBegin[i]; k < rowBegin[i + 1]; ++k)
      low = std::min(low, aggregate_[static_cast<std::size_t>(col[k])]);
  }
  for (std::int32_t k : extLoose_) {
    const std::int32_t ra = aggregate_[static_cast<std::size_t>(ext[static_cast<std::size_t>(k)].row)];
    const std::int32_t ca = aggregate_[static_cast<std::size_t>(ext[static_cast<std::size_t>(k)].col)];
    aggLow_[static_cast<std::size_t>(ra)] = std::min(aggLow_[static_cast<std::size_t>(ra)], ca);
  }
  for (const ExternalRigidLink& link : b.externalRigid_) {
    std::int32_t low = aggregates_;
    for (std::int32_t i : link.nodes) low = std::min(low, aggregate_[static_cast<std::size_t>(i)]);
    for (std::int32_t i : link.nodes) {
      std::int32_t& l = aggLow_[static_cast<std::size_t>(aggregate_[static_cast<std::size_t>(i)])];
      l = std::min(l, low);
    }
  }
  coarseFirst_.resize(static_cast<std::size_t>(coarseDim_));
  for (std::size_t j = 0; j < coarseFirst_.size(); ++j) coarseFirst_[j] = 6 * static_cast<std::size_t>(aggLow_[j / 6]);
  SkylineCholesky& coarse = coarseChol_;
  coarse.shape(coarseFirst_);
  // Adds entry(r, c) for r < rows, c < 6 into the block of aggregates (ra, ca), where it lies
  // in the lower triangle (the factorisation reads no other part of the symmetric matrix).
  const auto addLower = [&coarse](std::int32_t ra, std::int32_t ca, int rows, auto&& entry) {
    if (ca > ra) return;
    for (int r = 0; r < rows; ++r) {
      double* a = &coarse.at(6 * static_cast<std::size_t>(ra) + static_cast<std::size_t>(r), 6 * static_cast<std::size_t>(ca));
      const int cols = ca == ra ? r + 1 : 6;
      for (int c = 0; c < cols; ++c) a[c] += entry(r, c);
    }
  };
  const auto addBlock = [&addLower](std::int32_t ra, std::int32_t ca, const Mat66& m) {
    addLower(ra, ca, 6, [&m](int r, int c) { return m(r, c); });
  };
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto s = static_cast<std::size_t>(i);
    if (fixed_[s]) continue;
    Mat3 m = b.nodes_.mass[i] * Mat3::Identity();
    if (groundCoef_[s] != 0.0) m += groundCoef_[s] * groundNormal_ * groundNormal_.transpose();
    const Mat66 zmz = coarseZ_[s].transpose() * m * coarseZ_[s];
    addBlock(aggregate_[s], aggregate_[s], zmz);
  }
  for (std::int32_t k : extLoose_) {  // the others are in the assembled blocks
    const auto r = static_cast<std::size_t>(ext[static_cast<std::size_t>(k)].row);
    const auto c = static_cast<std::size_t>(ext[static_cast<std::size_t>(k)].col);
    const Mat66 zjz = coarseZ_[r].transpose() * extJ_[static_cast<std::size_t>(k)] * coarseZ_[c];
    addBlock(aggregate_[r], aggregate_[c], zjz);
  }
  for (const ExternalRigidLink& link : b.externalRigid_) {  // - (Z^T U) S^-1 (Z^T U)^T
    // Z^T U per aggregate the link touches (a handful), in order of first appearance.
    linkAgg_.clear();
    for (std::size_t j = 0; j < link.nodes.size(); ++j) {
      const auto i = static_cast<std::size_t>(link.nodes[j]);
      if (fixed_[i]) continue;
      std::size_t a = 0;
      while (a < linkAgg_.size() && linkAgg_[a].first != aggregate_[i]) ++a;
      if (a == linkAgg_.size()) linkAgg_.emplace_back(aggregate_[i], Mat66::Zero());
      linkAgg_[a].second.noalias() += coarseZ_[i].transpose() * link.u[j];
    }
    for (const auto& [ra, zr] : linkAgg_) {
      const Mat66 zs = zr * link.sInverse;
      for (const auto& [ca, zc] : linkAgg_) {
        const Mat66 minus = -(zs * zc.transpose());
        addBlock(ra, ca, minus);
      }
    }
  }
  // The assembled blocks (elements and the external springs among them): for node i's row,
  // W_g = sum over its blocks A_ij with j in aggregate g of A_ij Z_j = [A_ij | A_ij R_j], then
  // Z_i^T W_g = [W_g; R_i^T W_g] into the aggregates' block (Z_i = [I | R_i], R_i zero without
  // rotations or on a constrained node, whose row is skipped; a constrained column's blocks
  // are zero). Row-owned: part k of P adds only into the block rows of its aggregates
  // [k G / P, (k + 1) G / P), over its nodes in ascending order and each row's blocks in
  // order, so every entry receives the same additions in the same order whatever the thread
  // count (bit-identical).
  const int parts = runParallel(threads_, b.rest_.tets.size()) ? threads_ : 1;
  const double* values = blockValues_.data();
  const auto rowsOf = [&](std::size_t part) {
    const auto P = static_cast<std::size_t>(parts);
    const auto aggBegin = static_cast<std::int32_t>(part * G / P), aggEnd = static_cast<std::int32_t>((part + 1) * G / P);
    // The aggregates one row reaches (a handful) and their W.
    std::int32_t rowAgg[kMaxRowAggregates];
    Mat36 w[kMaxRowAggregates];
    for (Eigen::Index i = 0; i < n; ++i) {
      const auto si = static_cast<std::size_t>(i);
      const std::int32_t gi = aggregate_[si];
      if (fixed_[si] || gi < aggBegin || gi >= aggEnd) continue;
      int used = 0;
      const auto flush = [&]() {
        const bool ri = aggRotations_[static_cast<std::size_t>(gi)] != 0;
        for (int q = 0; q < used; ++q) {
          const std::int32_t gq = rowAgg[q];
          if (gq > gi) continue;  // the upper triangle (see addLower)
          Mat36 rot;  // the rotation rows, R_i^T W_g
          if (ri) rot.noalias() = coarseZ_[si].rightCols<3>().transpose() * w[q];
          const Mat36& wq = w[q];
          addLower(gi, gq, ri ? 6 : 3, [&](int r, int c) { return r < 3 ? wq(r, c) : rot(r - 3, c); });
        }
        used = 0;
      };
      for (std::int32_t k = rowBegin[si]; k < rowBegin[si + 1]; ++k) {
        const auto j = static_cast<std::size_t>(col[k]);
        if (fixed_[j]) continue;
        const std::int32_t gj = aggregate_[j];
        int q = 0;
        while (q < used && rowAgg[q] != gj) ++q;
        if (q == used) {
          if (used == kMaxRowAggregates) flush(), q = 0;
          rowAgg[q] = gj;
          w[q].setZero();
          used = q + 1;
        }
        const Eigen::Map<const Mat3> aij(values + 9 * static_cast<std::size_t>(k));
        w[q].leftCols<3>() += aij;
        if (aggRotations_[static_cast<std::size_t>(gj)]) w[q].rightCols<3>().noalias() += aij * coarseZ_[j].rightCols<3>();
      }
      flush();
    }
  };
  if (parts == 1) {
    rowsOf(0);
  } else {
#ifdef _OPENMP
#pragma omp parallel num_threads(parts)
#endif
    forThreadParts(parts, rowsOf);
  }
  // Motions that are not in the space (constrained or collinear aggregates) have zero rows
  // and columns: an identity diagonal entry keeps the factorisation definite, and their
  // columns of Z are zero, so they add nothing to the preconditioner.
  for (std::size_t j = 0; j < static_cast<std::size_t>(coarseDim_); ++j)
    if (coarse.at(j, j) == 0.0) coarse.at(j, j) = 1.0;
  // In envelope storage (skyline_cholesky.h): the aggregates couple only their neighbours.
  coarseActive_ = coarse.factor();
  coarseSig_ = coarseSignature(b);
  coarseUses_ = 1;
  coarseStale_ = false;
  ++coarseBuilds_;
}

Eigen::MatrixXd ImplicitSolver::coarseMatrix() const {
  Eigen::MatrixXd a(coarseDim_, coarseDim_);
  for (Eigen::Index r = 0; r < coarseDim_; ++r)
    for (Eigen::Index c = 0; c < coarseDim_; ++c)
      a(r, c) = coarseChol_.entry(static_cast<std::size_t>(r), static_cast<std::size_t>(c));
  return a;
}

void ImplicitSolver::coarseColumn(Eigen::Index j, double* out) const {
  const Eigen::Index n = static_cast<Eigen::Index>(coarseZ_.size());
  const Eigen::Index agg = j / 6, k = j % 6;
  for (Eigen::Index i = 0; i < n; ++i) {
    const bool mine = aggregate_[static_cast<std::size_t>(i)] == agg;
    for (int r = 0; r < 3; ++r) out[3 * i + r] = mine ? coarseZ_[static_cast<std::size_t>(i)](r, k) : 0.0;
  }
}

namespace {

#ifdef BF_AVX2_KERNELS
// Rows [i0, i1) of z = D^-1 r (+ Z y when y is given), i1 below the last node (the 3 x 3 loads
// read one double past a node's block): the scalar loop's operations lane by lane, in its
// order and without fused multiply-adds, so the same bits. (r_i and d_i loaded as four
// doubles instead of three made this loop 16 % slower in a stand-alone timing, unlike the
// restriction's below: two 32-byte loads that cross a cache line three nodes in eight.)
__attribute__((target("avx2"))) void preconditionRowsAvx2(const Mat3* diagInv, const double* in, const Vec3* coarseD,
                                                          const std::int32_t* aggregate, const std::uint8_t* fixed,
                                                          const double* y, double* out, std::size_t i0, std::size_t i1) {
  for (std::size_t i = i0; i < i1; ++i) {
    const double* d = diagInv[i].data();
    const double* ri = in + 3 * i;
    const __m256d rv = loadThree(ri);
    const __m256d t0 = _mm256_mul_pd(_mm256_loadu_pd(d), _mm256_permute4x64_pd(rv, 0x00));
    const __m256d t1 = _mm256_mul_pd(_mm256_loadu_pd(d + 3), _mm256_permute4x64_pd(rv, 0x55));
    const __m256d t2 = _mm256_mul_pd(_mm256_loadu_pd(d + 6), _mm256_permute4x64_pd(rv, 0xAA));
    __m256d z = _mm256_add_pd(_mm256_add_pd(t0, t1), t2);
    if (y != nullptr && !fixed[i]) {
      const double* c = coarseD[i].data();
      const double* yg = y + 6 * static_cast<std::size_t>(aggregate[i]);
      const __m256d dv = loadThree(c);
      const __m256d a = _mm256_loadu_pd(yg);      // (y0, y1, y2, -)
      const __m256d hi = _mm256_loadu_pd(yg + 2); // (y2, y3, y4, y5)
      const __m256d bv = _mm256_permute4x64_pd(hi, 0x1E);  // (y4, y5, y3, -)
      const __m256d dd = _mm256_permute4x64_pd(hi, 0x27);  // (y5, y3, y4, -)
      const __m256d cv = _mm256_permute4x64_pd(dv, 0x12);  // (d2, d0, d1, -)
      const __m256d ev = _mm256_permute4x64_pd(dv, 0x09);  // (d1, d2, d0, -)
      z = _mm256_add_pd(z, _mm256_add_pd(a, _mm256_sub_pd(_mm256_mul_pd(bv, cv), _mm256_mul_pd(dd, ev))));
    }
    storeThree(out + 3 * i, z);
  }
}

// Aggregates [g0, g1) of y = Z^T r (restrictRows): the scalar loop's sums in two registers,
// (s0, s1, s2, s3) and (s4, s5, -, -), each lane the same additions in the same order. r_i and
// d_i are loaded as four doubles below the last node (the fourth, the next node's, gives
// d3 r3 - d3 r3 = 0 in a lane that is dropped), as three at the last.
__attribute__((target("avx2"))) void restrictRowsAvx2(const double* in, const Vec3* coarseD, const std::int32_t* aggList,
                                                      const std::int32_t* aggBegin, double* y, std::size_t g0,
                                                      std::size_t g1, std::size_t nodes) {
  for (std::size_t g = g0; g < g1; ++g) {
    __m256d a = _mm256_setzero_pd(), b = _mm256_setzero_pd();
    for (std::int32_t k = aggBegin[g]; k < aggBegin[g + 1]; ++k) {
      const auto i = static_cast<std::size_t>(aggList[static_cast<std::size_t>(k)]);
      const bool four = i + 1 < nodes;
      const __m256d r = four ? _mm256_loadu_pd(in + 3 * i) : loadThree(in + 3 * i);
      const __m256d d = four ? _mm256_loadu_pd(coarseD[i].data()) : loadThree(coarseD[i].data());
      // d x r = (d1 r2 - d2 r1, d2 r0 - d0 r2, d0 r1 - d1 r0, 0): (d1, d2, d0) (r2, r0, r1)
      // minus (d2, d0, d1) (r1, r2, r0).
      const __m256d cross = _mm256_sub_pd(_mm256_mul_pd(_mm256_permute4x64_pd(d, 0xC9), _mm256_permute4x64_pd(r, 0xD2)),
                                          _mm256_mul_pd(_mm256_permute4x64_pd(d, 0xD2), _mm256_permute4x64_pd(r, 0xC9)));
      a = _mm256_add_pd(a, _mm256_blend_pd(r, _mm256_permute4x64_pd(cross, 0x00), 0x8));  // (r0, r1, r2, c0)
      b = _mm256_add_pd(b, _mm256_permute4x64_pd(cross, 0xF9));                          // (c1, c2, 0, 0)
    }
    double* yg = y + 6 * g;
    _mm256_storeu_pd(yg, a);
    _mm_storeu_pd(yg + 4, _mm256_castpd256_pd128(b));
  }
}
#endif

}  // namespace

bool restrictRows(bool avx2, const double* r, const Vec3* coarseD, const std::int32_t* aggList,
                  const std::int32_t* aggBegin, double* y, std::size_t g0, std::size_t g1, std::size_t nodes) {
#ifdef BF_AVX2_KERNELS
  if (avx2 && cpuHasAvx2()) {
    restrictRowsAvx2(r, coarseD, aggList, aggBegin, y, g0, g1, nodes);
    return true;
  }
#endif
  for (std::size_t g = g0; g < g1; ++g) {
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0, s4 = 0.0, s5 = 0.0;
    for (std::int32_t k = aggBegin[g]; k < aggBegin[g + 1]; ++k) {
      const auto i = static_cast<std::size_t>(aggList[static_cast<std::size_t>(k)]);
      const double* ri = r + 3 * i;
      const Vec3& d = coarseD[i];
      s0 += ri[0], s1 += ri[1], s2 += ri[2];
      s3 += d[1] * ri[2] - d[2] * ri[1];
      s4 += d[2] * ri[0] - d[0] * ri[2];
      s5 += d[0] * ri[1] - d[1] * ri[0];
    }
    double* yg = y + 6 * g;
    yg[0] = s0, yg[1] = s1, yg[2] = s2, yg[3] = s3, yg[4] = s4, yg[5] = s5;
  }
  return !avx2;
}

bool preconditionRows(bool avx2, const Mat3* diagInv, const double* r, const Vec3* coarseD,
                      const std::int32_t* aggregate, const std::uint8_t* fixed, const double* y, double* z,
                      std::size_t i0, std::size_t i1, std::size_t nodes) {
  std::size_t i = i0;
  bool vectorised = false;
#ifdef BF_AVX2_KERNELS
  if (avx2 && cpuHasAvx2()) {
    // Up to the last node, whose block's last load would read past the array.
    const std::size_t vectorEnd = std::min(i1, nodes - 1);
    if (vectorEnd > i0) preconditionRowsAvx2(diagInv, r, coarseD, aggregate, fixed, y, z, i0, vectorEnd);
    i = std::max(i0, vectorEnd);
    vectorised = true;
  }
#endif
  for (; i < i1; ++i) {
    const double* d = diagInv[i].data();
    const double* ri = r + 3 * i;
    double* zi = z + 3 * i;
    zi[0] = d[0] * ri[0] + d[3] * ri[1] + d[6] * ri[2];
    zi[1] = d[1] * ri[0] + d[4] * ri[1] + d[7] * ri[2];
    zi[2] = d[2] * ri[0] + d[5] * ri[1] + d[8] * ri[2];
    if (y == nullptr || fixed[i]) continue;
    const Vec3& c = coarseD[i];
    const double* yg = y + 6 * static_cast<std::size_t>(aggregate[i]);
    zi[0] += yg[0] + (yg[4] * c[2] - yg[5] * c[1]);
    zi[1] += yg[1] + (yg[5] * c[0] - yg[3] * c[2]);
    zi[2] += yg[2] + (yg[3] * c[1] - yg[4] * c[0]);
  }
  return vectorised || !avx2;
}

void ImplicitSolver::applyPreconditioner(const FemBody& b, const double* in, double* out) const {
  const Eigen::Index n = b.nodes_.positions.cols();
  const auto N = static_cast<std::size_t>(n);
  const int parts = vectorRowParts(b);
  // Block Jacobi, z_i = D_i^-1 r_i, with the coarse correction Z_i y added where there is one
  // (preconditionRows, AVX2 where the CPU has it).
  const auto rows = [&](std::size_t i0, std::size_t i1, const double* y) {
    preconditionRows(true, diagInv_.data(), in, coarseD_.data(), aggregate_.data(), fixed_.data(), y, out, i0, i1, N);
  };
  if (!coarseActive_) {
    rowRanges(parts, N, [&](std::size_t i0, std::size_t i1) { rows(i0, i1, nullptr); });
    return;
  }
  // Z_i = [I | -[d_i]x] (d_i zero without rotations): Z_i^T r = (r, d_i x r) and
  // Z_i y = y_t + y_r x d_i, written out. The Jacobi term and the coarse correction are added
  // in one pass over the nodes, z_i = D_i^-1 r_i + Z_i y.
  // Z^T r per aggregate over its free nodes in ascending order (aggList_): the additions of a
  // pass over the nodes, in the same order, but in registers, and on the body's threads.
  double* y = coarseY_.data();
  rowRanges(parts, static_cast<std::size_t>(aggregates_), [&](std::size_t g0, std::size_t g1) {
    restrictRows(true, in, coarseD_.data(), aggList_.data(), aggListBegin_.data(), y, g0, g1, N);
  });
  coarseChol_.solveInPlace(coarseY_);
  rowRanges(parts, N, [&](std::size_t i0, std::size_t i1) { rows(i0, i1, y); });
}

}  // namespace bf::detail
