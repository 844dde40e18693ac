// FEM-FEM contact forces from tet-tet overlap volumes (fem_contact.h).
#include "fem_contact.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "bullet_fracture/geometry/overlap.h"
#include "bullet_fracture/world.h"
#include "grow.h"
#include "parallel.h"

namespace bf::detail {
namespace {

// Refits `tree` to `boxes`, or builds it (counted) when a topology change has cleared `built`.
void refitOrBuild(geometry::AabbTree& tree, const std::vector<geometry::Aabb>& boxes, bool& built,
                  FemContactStats& stats) {
  if (built) {
    tree.refit(boxes);
    return;
  }
  tree.build(boxes);
  built = true;
  ++stats.treeBuilds;
}

Mat34 corners(const FemBody& b, std::int32_t e) {
  const Tet& t = b.rest().tets[static_cast<std::size_t>(e)];
  Mat34 x;
  for (int k = 0; k < 4; ++k) x.col(k) = b.nodes().positions.col(t[k]);
  return x;
}

double largestFaceArea(const Mat34& x) {
  static constexpr int kFaces[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
  double best = 0.0;
  for (const auto& f : kFaces) {
    const Vec3 a = x.col(f[1]) - x.col(f[0]), c = x.col(f[2]) - x.col(f[0]);
    best = std::max(best, 0.5 * a.cross(c).norm());
  }
  return best;
}

// Outward unit normal and offset (n . x on the face, metres) of the face opposite corner k.
void facePlane(const Mat34& x, int k, Vec3& n, double& c) {
  static constexpr int kFaces[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
  const Vec3 p = x.col(kFaces[k][0]);
  n = (x.col(kFaces[k][1]) - p).cross(x.col(kFaces[k][2]) - p);
  if (n.dot(x.col(k) - p) > 0.0) n = -n;  // away from the opposite corner
  const double len = n.norm();
  n = len > 0.0 ? Vec3(n / len) : Vec3::Zero();
  c = n.dot(p);
}

using Planes = std::array<Eigen::Vector4d, 4>;  // outward unit normal and offset per face

Planes facePlanes(const Mat34& x) {
  Planes out;
  for (int k = 0; k < 4; ++k) {
    Vec3 n;
    double c;
    facePlane(x, k, n, c);
    out[static_cast<std::size_t>(k)] << n, c;
  }
  return out;
}

// True if a face plane of one tet has all of the other's corners on its outer side (or on it,
// up to round-off): they cannot overlap. A cheap test before clipping, which catches the
// common case of tets that only touch, as across a fresh crack. The face planes px of x and
// py of y are computed once per substep.
bool separated(const Mat34& x, const Planes& px, const Mat34& y, const Planes& py,
               double gap = 0.0) {
  const double tol = gap > 0.0 ? -gap : 1e-12 * (x.cwiseAbs().maxCoeff() + y.cwiseAbs().maxCoeff());
  for (int side = 0; side < 2; ++side) {
    const Planes& p = side == 0 ? px : py;
    const Mat34& q = side == 0 ? y : x;
    for (const Eigen::Vector4d& pl : p) {
      if (!(pl.head<3>().squaredNorm() > 0.0)) continue;
      bool allOut = true;
      for (int j = 0; j < 4 && allOut; ++j) allOut = pl.head<3>().dot(q.col(j)) - pl[3] >= -tol;
      if (allOut) return true;
    }
  }
  return false;
}

bool shareNode(const Tet& a, const Tet& b) {
  for (std::int32_t u : a)
    for (std::int32_t v : b)
      if (u == v) return true;
  return false;
}

}  // namespace

void FemContact::refresh(BodyCache& c, const FemBody& body) {
  const auto ne = static_cast<std::size_t>(body.elementCount());
  const auto& tets = body.rest().tets;
  c.body = &body;
  c.revision = body.topologyRevision();
  c.built = false;
  // Grown by half again when short (grow.h): refreshed after every remesh of a growing body.
  growAssign(c.boundaryFaces, ne, std::uint8_t{0});
  std::vector<std::uint8_t>& onBoundary = onBoundary_;
  std::vector<std::uint8_t>& ownsCrack = ownsCrack_;
  growAssign(onBoundary, static_cast<std::size_t>(body.nodeCount()), std::uint8_t{0});
  growAssign(ownsCrack, ne, std::uint8_t{0});
  const auto& surface = body.surface();
  const auto& owner = body.surfaceElement();
  const auto& crack = body.surfaceIsCrack();
  for (std::size_t f = 0; f < surface.size(); ++f) {
    const Tri& tri = surface[f];
    const Tet& t = tets[static_cast<std::size_t>(owner[f])];
    for (int k = 0; k < 4; ++k)
      if (std::find(tri.begin(), tri.end(), t[k]) == tri.end())
        c.boundaryFaces[static_cast<std::size_t>(owner[f])] |= static_cast<std::uint8_t>(1u << k);
    for (std::int32_t v : tri) onBoundary[static_cast<std::size_t>(v)] = 1;
    if (crack[f] != 0) ownsCrack[static_cast<std::size_t>(owner[f])] = 1;
  }
  c.tets.clear();
  c.nearCrack.clear();
  c.crackLeaves.clear();
  for (std::size_t e = 0; e < ne; ++e) {
    bool any = false;
    for (std::int32_t v : tets[e]) any = any || onBoundary[static_cast<std::size_t>(v)] != 0;
    if (!any) continue;
    const bool cracked = ownsCrack[e] != 0;
    if (cracked) c.crackLeaves.push_back(static_cast<std::int32_t>(c.tets.size()));
    c.tets.push_back(static_cast<std::int32_t>(e));
    c.nearCrack.push_back(cracked ? 1 : 0);
  }
  growResize(c.crackBoxes, c.crackLeaves.size());
  c.crackBuilt = false;
  c.smallBuilt = false;
  growResize(c.boxes, c.tets.size());
  growResize(c.planes, c.tets.size());
  // The candidate lists' margin: a quarter of the mean smallest altitude of the contact tets,
  // so a list lasts while nodes move a fraction of an element (rest data: deterministic).
  double sum = 0.0;
  for (const std::int32_t e : c.tets) sum += body.rest().minAltitude[static_cast<std::size_t>(e)];
  c.margin = c.tets.empty() ? 0.0 : 0.25 * sum / static_cast<double>(c.tets.size());
}

bool FemContact::movedPastMargin(const std::vector<std::unique_ptr<FemBody>>& bodies) const {
  for (std::size_t i = 0; i < bodies.size(); ++i) {
    const FemBody& b = *bodies[i];
    if (b.isSleeping()) continue;  // a sleeper's nodes do not move
    const BodyCache& c = cache_[i];
    const Points& x = b.nodes().positions;
    if (c.anchor.cols() != x.cols()) return true;
    const double* p = x.data();
    const double* q = c.anchor.data();
    for (Eigen::Index k = 0; k < x.size(); ++k)
      if (std::abs(p[k] - q[k]) > c.margin) return true;
  }
  return false;
}

void FemContact::remakeCandidates(const std::vector<std::unique_ptr<FemBody>>& bodies,
                                  FemContactStats& stats) {
  const std::size_t nb = bodies.size();
  for (std::size_t i = 0; i < nb; ++i) {
    BodyCache& c = cache_[i];
    const FemBody& b = *bodies[i];
    c.anchor = b.nodes().positions;  // same size after the first time: no allocation
    c.isActive.assign(c.tets.size(), 0);
    for (std::size_t k = 0; k < c.tets.size(); ++k) c.planes[k] = facePlanes(corners(b, c.tets[k]));
    // A lone body of one piece needs only the tree of its crack tets; of several pieces, that
    // and the boxes of its contact tets (below).
    if (nb == 1 && b.pieceCount() == 1) continue;
    for (std::size_t k = 0; k < c.tets.size(); ++k)
      c.boxes[k] = geometry::aabbOf(corners(b, c.tets[k])).inflated(c.margin);
    if (nb == 1) continue;
    refitOrBuild(c.tree, c.boxes, c.built, stats);
  }
  listCount_ = 0;
  // Drops the pairs a face plane separates by more than the two margins: while no node has
  // moved farther than its margin, that plane moved inwards still separates them.
  auto prune = [&](PairList& l) {
    const FemBody& a = *bodies[static_cast<std::size_t>(l.first)];
    const FemBody& b = *bodies[static_cast<std::size_t>(l.second)];
    const BodyCache& ca = cache_[static_cast<std::size_t>(l.first)];
    const BodyCache& cb = cache_[static_cast<std::size_t>(l.second)];
    const double gap = ca.margin + cb.margin;
    std::size_t kept = 0;
    for (const auto& pq : l.pairs) {
      const auto p = static_cast<std::size_t>(pq.first), q = static_cast<std::size_t>(pq.second);
      if (separated(corners(a, ca.tets[p]), ca.planes[p], corners(b, cb.tets[q]), cb.planes[q], gap))
        continue;
      l.pairs[kept++] = pq;
    }
    l.pairs.resize(kept);
  };
  auto newList = [this](std::size_t i, std::size_t j) -> PairList& {
    if (listCount_ == lists_.size()) lists_.emplace_back();
    PairList& l = lists_[listCount_++];
    l.first = static_cast<std::int32_t>(i);
    l.second = static_cast<std::int32_t>(j);
    l.pairs.clear();
    return l;
  };
  for (std::size_t i = 0; i < nb; ++i) {
    FemBody& a = *bodies[i];
    BodyCache& ca = cache_[i];
    for (std::size_t j = i + 1; j < nb; ++j) {
      BodyCache& cb = cache_[j];
      if (!ca.tree.bounds().overlaps(cb.tree.bounds())) continue;
      PairList& l = newList(i, j);
      ca.tree.pairs(cb.tree, l.pairs);
      prune(l);
      for (const auto& pq : l.pairs) {
        ca.isActive[static_cast<std::size_t>(pq.first)] = 1;
        cb.isActive[static_cast<std::size_t>(pq.second)] = 1;
      }
      if (l.pairs.empty()) --listCount_;
    }
    if (self_[i] == 0) continue;
    const auto& tets = a.rest().tets;
    PairList& l = newList(i, i);
    {
      // Within a piece only the two sides of a crack can meet (its own folding is not looked
      // for), so only the tets at cracks are tested among themselves, in a tree of their own;
      // pieces meet anywhere (below).
      for (std::size_t k = 0; k < ca.crackLeaves.size(); ++k) {
        const auto leaf = static_cast<std::size_t>(ca.crackLeaves[k]);
        ca.crackBoxes[k] = geometry::aabbOf(corners(a, ca.tets[leaf])).inflated(ca.margin);
      }
      refitOrBuild(ca.crackTree, ca.crackBoxes, ca.crackBuilt, stats);
      const auto element = [&ca](std::int32_t leaf) {
        return ca.tets[static_cast<std::size_t>(ca.crackLeaves[static_cast<std::size_t>(leaf)])];
      };
      ca.crackTree.selfPairs(
          [&](std::int32_t p, std::int32_t q) {
            l.pairs.emplace_back(ca.crackLeaves[static_cast<std::size_t>(p)],
                                 ca.crackLeaves[static_cast<std::size_t>(q)]);
          },
          [&](std::int32_t p, std::int32_t q) {
            return !shareNode(tets[static_cast<std::size_t>(element(p))],
                              tets[static_cast<std::size_t>(element(q))]);
          });
    }
    if (a.pieceCount() > 1) crossPiecePairs(a, ca, l.pairs, stats);
    prune(l);
    for (const auto& pq : l.pairs) {
      ca.isActive[static_cast<std::size_t>(pq.first)] = 1;
      ca.isActive[static_cast<std::size_t>(pq.second)] = 1;
    }
    if (l.pairs.empty()) --listCount_;
  }
  for (BodyCache& c : cache_) {
    c.active.clear();
    for (std::size_t k = 0; k < c.isActive.size(); ++k)
      if (c.isActive[k] != 0) c.active.push_back(static_cast<std::int32_t>(k));
  }
  listSelf_ = self_;
  listsValid_ = true;
  ++stats.listBuilds;
}

void FemContact::crossPiecePairs(const FemBody& a, BodyCache& ca, std::vector<geometry::LeafPair>& out,
                                 FemContactStats& stats) {
  // The pairs of contact tets in different pieces that are not both at a crack (those came
  // from the crack tree), each once with the lower contact-tet index first. One tree over the
  // tets outside the piece with the most contact tets (the slab, not its fragments); each of
  // that piece's tets is looked up in it: a whole-body tree's self query met every pair of
  // neighbouring tets of the slab only to drop them (270k pairs for 20k kept).
  const auto& pieceOf = a.pieceOf();
  const std::size_t nt = ca.tets.size();
  if (!ca.smallBuilt) {
    std::vector<std::int32_t>& count = pieceTets_;
    count.assign(static_cast<std::size_t>(a.pieceCount()), 0);
    for (std::size_t k = 0; k < nt; ++k) ++count[static_cast<std::size_t>(pieceOf[static_cast<std::size_t>(ca.tets[k])])];
    ca.largestPiece = static_cast<std::int32_t>(std::max_element(count.begin(), count.end()) - count.begin());
    ca.smallLeaves.clear();
    for (std::size_t k = 0; k < nt; ++k)
      if (pieceOf[static_cast<std::size_t>(ca.tets[k])] != ca.largestPiece) ca.smallLeaves.push_back(static_cast<std::int32_t>(k));
  }
  if (ca.smallLeaves.empty()) return;
  growResize(ca.smallBoxes, ca.smallLeaves.size());
  for (std::size_t s = 0; s < ca.smallLeaves.size(); ++s) ca.smallBoxes[s] = ca.boxes[static_cast<std::size_t>(ca.smallLeaves[s])];
  refitOrBuild(ca.smallTree, ca.smallBoxes, ca.smallBuilt, stats);
  const auto bothAtCrack = [&ca](std::size_t p, std::size_t q) { return ca.nearCrack[p] != 0 && ca.nearCrack[q] != 0; };
  // Among the fragments (ascending leaves keep the lower index first).
  ca.smallTree.selfPairs(
      [&](std::int32_t p, std::int32_t q) { out.emplace_back(ca.smallLeaves[static_cast<std::size_t>(p)], ca.smallLeaves[static_cast<std::size_t>(q)]); },
      [&](std::int32_t p, std::int32_t q) {
        const auto kp = static_cast<std::size_t>(ca.smallLeaves[static_cast<std::size_t>(p)]);
        const auto kq = static_cast<std::size_t>(ca.smallLeaves[static_cast<std::size_t>(q)]);
        return pieceOf[static_cast<std::size_t>(ca.tets[kp])] != pieceOf[static_cast<std::size_t>(ca.tets[kq])] && !bothAtCrack(kp, kq);
      });
  // The largest piece against them.
  const geometry::Aabb reach = ca.smallTree.bounds();
  for (std::size_t k = 0; k < nt; ++k) {
    if (pieceOf[static_cast<std::size_t>(ca.tets[k])] != ca.largestPiece || !ca.boxes[k].overlaps(reach)) continue;
    ca.smallTree.query(ca.boxes[k], [&](std::int32_t s) {
      const auto q = static_cast<std::size_t>(ca.smallLeaves[static_cast<std::size_t>(s)]);
      if (bothAtCrack(k, q)) return;
      const auto lo = static_cast<std::int32_t>(std::min(k, q)), hi = static_cast<std::int32_t>(std::max(k, q));
      out.emplace_back(lo, hi);
    });
  }
}

void FemContact::reserveAhead(const std::vector<std::unique_ptr<FemBody>>& bodies) {
  // Before the first crack, in a step before the impact: a 10k-tet slab's planes and boxes
  // took 2.4 ms to map in and clear in the impact frame (fresh pages cost microseconds each
  // on a virtual machine). Once per body (a cache slot keeps its capacity until invalidate()).
  if (cache_.size() < bodies.size()) cache_.resize(bodies.size());
  for (std::size_t i = 0; i < bodies.size(); ++i) {
    const FemBody& b = *bodies[i];
    if (!b.selfContact() || !b.canFracture()) continue;
    BodyCache& c = cache_[i];
    const auto ne = static_cast<std::size_t>(b.elementCount());
    if (c.planes.capacity() >= ne) continue;
    const std::size_t room = ne + ne / 2;  // growResize's headroom
    reserveWritten(c.planes, room);  // (1.3 ms for the planes' megabyte at the first write)
    reserveWritten(c.boxes, room);
    c.tets.reserve(room);
    c.nearCrack.reserve(room);
    c.isActive.reserve(room);
    c.active.reserve(room);
  }
}

void FemContact::apply(const std::vector<std::unique_ptr<FemBody>>& bodies,
                       const FemContactDef& def, double h, FemContactStats& stats, int threads) {
  const std::size_t nb = bodies.size();
  // Contact forces are recomputed from scratch every substep.
  for (const auto& b : bodies)
    if (b->contactActive_) b->contact_.setZero();
  if (!def.enabled) return;
  self_.resize(nb);
  std::vector<std::uint8_t>& self = self_;
  bool any = nb >= 2;
  for (std::size_t i = 0; i < nb; ++i) {
    const FemBody& b = *bodies[i];
    self[i] = b.selfContact() && (b.pieceCount() > 1 || b.fractureStats().events > 0) ? 1 : 0;
    any = any || self[i] != 0;
  }
  reserveAhead(bodies);
  if (!any) return;
  ++stats.passes;
  stats.lastMaxOverlapRatio = 0.0;

  bool remake = !listsValid_ || cache_.size() != nb || listSelf_ != self;
  cache_.resize(nb);
  for (std::size_t i = 0; i < nb; ++i) {
    BodyCache& c = cache_[i];
    const FemBody& b = *bodies[i];
    if (c.body != &b || c.revision != b.topologyRevision() || c.boundaryFaces.size() !=
        static_cast<std::size_t>(b.elementCount())) {
      refresh(c, b);
      remake = true;
    }
  }
  if (remake || movedPastMargin(bodies)) remakeCandidates(bodies, stats);

  // The face planes of the tets that take part, for the separation test.
  for (std::size_t i = 0; i < nb; ++i) {
    BodyCache& c = cache_[i];
    for (const std::int32_t k : c.active)
      c.planes[static_cast<std::size_t>(k)] = facePlanes(corners(*bodies[i], c.tets[static_cast<std::size_t>(k)]));
  }
  for (std::size_t l = 0; l < listCount_; ++l) {
    const PairList& list = lists_[l];
    const auto i = static_cast<std::size_t>(list.first), j = static_cast<std::size_t>(list.second);
    FemBody& a = *bodies[i];
    FemBody& b = *bodies[j];
    if (i == j ? a.isSleeping() : a.isSleeping() && b.isSleeping()) continue;  // nothing changes
    const BodyCache& ca = cache_[i];
    const BodyCache& cb = cache_[j];
    // The overlaps: each pair on its own, so the list is cut into one contiguous share per
    // thread and the shares' hits joined in order, the one-thread order.
    const int parts = runParallel(threads, list.pairs.size()) ? threads : 1;
    threadHits_.resize(std::max(threadHits_.size(), static_cast<std::size_t>(parts)));
    threadTested_.assign(static_cast<std::size_t>(parts), 0);
    partRanges(parts, list.pairs.size(), [&](std::size_t k, std::size_t q0, std::size_t q1) {
      // (one part writes straight into hits_)
      std::vector<Hit>& out = parts == 1 ? hits_ : threadHits_[k];
      if (parts > 1) out.clear();
      for (std::size_t q = q0; q < q1; ++q)
        gather(a, ca, list.pairs[q].first, b, cb, list.pairs[q].second, out, threadTested_[k]);
    });
    for (int k = 0; k < parts; ++k) {
      const auto sk = static_cast<std::size_t>(k);
      if (parts > 1) hits_.insert(hits_.end(), threadHits_[sk].begin(), threadHits_[sk].end());
      stats.pairsTested += threadTested_[sk];
    }
    resolve(a, b, def, h, stats);
  }
}

void FemContact::gather(const FemBody& a, const BodyCache& ca, std::int32_t ia, const FemBody& b,
                        const BodyCache& cb, std::int32_t ib, std::vector<Hit>& hits, long& tested) {
  ++tested;
  const std::int32_t ea = ca.tets[static_cast<std::size_t>(ia)];
  const std::int32_t eb = cb.tets[static_cast<std::size_t>(ib)];
  const Mat34 xa = corners(a, ea), xb = corners(b, eb);
  if (separated(xa, ca.planes[static_cast<std::size_t>(ia)], xb, cb.planes[static_cast<std::size_t>(ib)]))
    return;
  geometry::TetPairFaceAreas faces;
  const geometry::Overlap o = geometry::tetTetOverlap(xa, xb, &faces);
  if (!(o.volume > 0.0)) return;
  // Contact normal: the overlap's faces on the two bodies' boundaries (see fem_contact.h).
  std::uint8_t fa = ca.boundaryFaces[static_cast<std::size_t>(ea)];
  std::uint8_t fb = cb.boundaryFaces[static_cast<std::size_t>(eb)];
  // A boundary face of one tet is a contact face only if the other tet reaches out through it
  // (by more than a twentieth of its size): that is where one body pushes into the other. A
  // boundary face the other tet does not cross is where both bodies end side by side (two
  // flush sides, even slightly deformed): its area vector cancels against the opposite side
  // only in the sum over pairs, and counted per pair it would push the bodies sideways.
  const double reach = 0.05 * std::sqrt(std::max(largestFaceArea(xa), largestFaceArea(xb)));
  const auto crossedFaces = [reach](const Mat34& x, std::uint8_t mask, const Mat34& other) {
    std::uint8_t kept = 0;
    for (int k = 0; k < 4; ++k) {
      if (!(mask & (1u << k))) continue;
      Vec3 n;
      double c;
      facePlane(x, k, n, c);
      double out = -std::numeric_limits<double>::infinity();
      for (int j = 0; j < 4; ++j) out = std::max(out, n.dot(other.col(j)) - c);
      if (out > reach) kept = static_cast<std::uint8_t>(kept | (1u << k));
    }
    return kept;
  };
  fa = crossedFaces(xa, fa, xb);
  fb = crossedFaces(xb, fb, xa);
  Hit hit;
  hit.ea = ea;
  hit.eb = eb;
  hit.volume = o.volume;
  hit.centroid = o.centroid;
  hit.gradient = o.gradient;
  hit.normal = Vec3::Zero();
  for (int k = 0; k < 4; ++k) {
    if (fa & (1u << k)) hit.normal += faces.first[static_cast<std::size_t>(k)];
    if (fb & (1u << k)) hit.normal -= faces.second[static_cast<std::size_t>(k)];
  }
  hits.push_back(hit);
}

void FemContact::resolve(FemBody& a, FemBody& b, const FemContactDef& def, double h,
                         FemContactStats& stats) {
  if (hits_.empty()) return;
  // The pair of bodies' normal: the boundary area vectors of all their overlaps (exact for a
  // flat patch), for the overlaps that touch no boundary face themselves.
  Vec3 total = Vec3::Zero(), totalGradient = Vec3::Zero();
  for (const Hit& hit : hits_) {
    total += hit.normal;
    totalGradient += hit.gradient;
  }
  for (FemBody* body : {&a, &b}) {
    if (!body->contactActive_ || body->contact_.cols() != body->nodes().positions.cols()) {
      const Eigen::Index old = body->contactActive_ ? body->contact_.cols() : 0;
      body->contact_.conservativeResize(3, body->nodes().positions.cols());
      if (body->contact_.cols() > old) body->contact_.rightCols(body->contact_.cols() - old).setZero();
      body->contactActive_ = true;
    }
    body->forcesValid_ = false;
  }
  // The springs are set from the longest substep seen so far, not the current one: a spring
  // stiffened when fracture shortens the substep would turn the depth its pairs already have
  // into new energy (4x for a halved substep). A softer spring than the bound is still stable.
  hStiffness_ = std::max(hStiffness_, h);
  const double omega = 2.0 / hStiffness_;  // explicit stability bound of a spring on m_eff, rad/s
  // Pass 1: each overlap's normal, corner weights and reduced mass; each node's share of the
  // pairs pulling on it (the Gershgorin row sum of the pairs' coupling, w_k sum_j |w_j| = 2 w_k,
  // times m_eff: kg).
  std::vector<double>& loadA = load_[0];
  std::vector<double>& loadB = &a == &b ? load_[0] : load_[1];
  loadA.resize(static_cast<std::size_t>(a.nodeCount()), 0.0);
  loadB.resize(static_cast<std::size_t>(b.nodeCount()), 0.0);
  for (Hit& hit : hits_) {
    const double size2 = std::pow(hit.volume, 2.0 / 3.0);
    Vec3 n = hit.normal;
    if (!(n.norm() > 1e-3 * size2)) n = total;
    if (!(n.norm() > 1e-3 * size2)) n = hit.gradient;
    if (!(n.norm() > 0.0)) n = totalGradient;
    hit.meff = 0.0;
    if (!(n.norm() > 0.0)) continue;
    hit.normal = n.normalized();
    const Mat34 xa = corners(a, hit.ea), xb = corners(b, hit.eb);
    hit.aRef = std::min(largestFaceArea(xa), largestFaceArea(xb));
    if (!(hit.aRef > 0.0)) continue;
    const double va0 = a.rest().volume[static_cast<std::size_t>(hit.ea)];
    const double vb0 = b.rest().volume[static_cast<std::size_t>(hit.eb)];
    stats.lastMaxOverlapRatio = std::max(stats.lastMaxOverlapRatio, hit.volume / std::min(va0, vb0));
    const double ma = a.material().density * va0, mb = b.material().density * vb0;
    hit.meff = ma * mb / (ma + mb);
    hit.wa = geometry::barycentricCoordinates(xa, hit.centroid);
    hit.wb = geometry::barycentricCoordinates(xb, hit.centroid);
    const Tet& ta = a.rest().tets[static_cast<std::size_t>(hit.ea)];
    const Tet& tb = b.rest().tets[static_cast<std::size_t>(hit.eb)];
    for (int k = 0; k < 4; ++k) {
      loadA[static_cast<std::size_t>(ta[k])] += 2.0 * hit.wa[k] * hit.meff;
      loadB[static_cast<std::size_t>(tb[k])] += 2.0 * hit.wb[k] * hit.meff;
    }
  }
  // A node under many overlaps would see their stiffness and damping add up past its own
  // stability bound. A pair is scaled by min over its corners of min(1, budget m_node / load),
  // so on every node the pairs' stiffness adds up to at most beta m_node (2/h)^2 (half the
  // bound, or less so that their damping adds up to at most h c / m = 0.5).
  const double beta = def.dampingRatio > 0.0
                          ? std::min(0.5, std::sqrt(def.stiffness) / (8.0 * def.dampingRatio))
                          : 0.5;
  const double budget = beta / def.stiffness;
  const auto scaleOf = [budget](const FemBody& body, const std::vector<double>& load, const Tet& t) {
    double sc = 1.0;
    for (std::int32_t v : t) {
      const double l = load[static_cast<std::size_t>(v)];
      if (l > 0.0) sc = std::min(sc, budget * body.nodes().mass[v] / l);
    }
    return sc;
  };
  // Pass 2: the forces.
  bool pushed = false;
  for (const Hit& hit : hits_) {
    if (!(hit.meff > 0.0)) continue;
    ++stats.contacts;
    const Tet& ta = a.rest().tets[static_cast<std::size_t>(hit.ea)];
    const Tet& tb = b.rest().tets[static_cast<std::size_t>(hit.eb)];
    const double scale = std::min(scaleOf(a, loadA, ta), scaleOf(b, loadB, tb));
    const Vec3& nhat = hit.normal;
    Vec3 vrel = Vec3::Zero();
    for (int k = 0; k < 4; ++k)
      vrel += hit.wa[k] * a.nodes().velocities.col(ta[k]) - hit.wb[k] * b.nodes().velocities.col(tb[k]);
    const double vn = vrel.dot(nhat);  // > 0: approaching
    const double m = scale * hit.meff;
    const double kEff = def.stiffness * m * omega * omega;
    const double damping = 2.0 * def.dampingRatio * std::sqrt(def.stiffness) * omega * m;
    const double fn = kEff / hit.aRef * hit.volume + damping * vn;
    if (!(fn > 0.0)) continue;
    Vec3 force = -fn * nhat;  // on A
    const Vec3 vt = vrel - vn * nhat;
    const double vtn = vt.norm();
    // At most a quarter of the impulse that would stop the sliding of m / budget in this
    // substep, so the pairs on a node together cannot reverse its sliding either.
    if (vtn > 0.0 && def.friction > 0.0)
      force -= std::min(def.friction * fn, 0.25 * m / budget * vtn / h) / vtn * vt;
    for (int k = 0; k < 4; ++k) {
      a.contact_.col(ta[k]) += hit.wa[k] * force;
      b.contact_.col(tb[k]) -= hit.wb[k] * force;
    }
    pushed = true;
  }
  // A sleeping body is woken by a moving one pushing on it; one at rest on it (still slower
  // than its sleep speed) leaves it asleep, so stacks can fall asleep. Until it wakes, the
  // sleeper holds still and its side of the forces is not used.
  if (pushed) {
    if (a.isSleeping() && !b.isSleeping() && b.restingTime() == 0.0) a.wake();
    if (b.isSleeping() && !a.isSleeping() && a.restingTime() == 0.0) b.wake();
  }
  for (const Hit& hit : hits_) {
    for (std::int32_t v : a.rest().tets[static_cast<std::size_t>(hit.ea)]) loadA[static_cast<std::size_t>(v)] = 0.0;
    for (std::int32_t v : b.rest().tets[static_cast<std::size_t>(hit.eb)]) loadB[static_cast<std::size_t>(v)] = 0.0;
  }
  hits_.clear();
}

}  // namespace bf::detail
