// The fracture pass of FemBody (method.md sections 3-4): separation tensors, the split
// criterion, crack-tip re-evaluation, and the bookkeeping after a change (stability bound,
// pieces, surface).
#include <algorithm>
#include <cmath>
#include <limits>
#include <tuple>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/fem_body.h"
#include "bullet_fracture/separation.h"
#include "bullet_fracture/scoped_timer.h"
#include "boundary_faces.h"
#include "remesher.h"
#include "union_find.h"

namespace bf {

namespace {

void sortUnique(std::vector<std::int32_t>& v) {
  std::sort(v.begin(), v.end());
  v.erase(std::unique(v.begin(), v.end()), v.end());
}

// Appends to v the ids of [first, last) not yet marked, marking them: a list without repeats
// (so a large pass does not collect every id a dozen times over), for collectMarked().
template <class It>
void appendUnmarked(std::vector<std::int32_t>& v, std::vector<std::uint8_t>& mark, It first, It last) {
  for (; first != last; ++first) {
    const auto id = static_cast<std::size_t>(*first);
    if (mark[id]) continue;
    mark[id] = 1;
    v.push_back(*first);
  }
}

// The ids of v (each marked once by appendUnmarked; `mark` long enough for every id, zero
// elsewhere), in ascending order, their marks cleared: sortUnique() of the same ids with
// repeats, without sorting tens of thousands of entries (a scan over the span marked).
void collectMarked(std::vector<std::int32_t>& v, std::vector<std::uint8_t>& mark) {
  if (v.empty()) return;
  const std::int32_t lo = *std::min_element(v.begin(), v.end());
  const std::int32_t hi = *std::max_element(v.begin(), v.end());
  v.clear();
  for (std::int32_t id = lo; id <= hi; ++id)
    if (mark[static_cast<std::size_t>(id)]) {
      mark[static_cast<std::size_t>(id)] = 0;
      v.push_back(id);
    }
}

}  // namespace

void FemBody::elementForceParts(std::int32_t e, Mat3& hTotal, Mat3& hTensile) const {
  const Tet& t = rest_.tets[e];
  const Mat3& dmInv = rest_.dmInv[e];
  const Points& x = nodes_.positions;
  const Points& v = nodes_.velocities;
  const Mat3 F = kernels::edgeMatrix(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3])) * dmInv;
  if (material_.model == ElementModel::Corotational) {
    // Force R sigma_c (+ F sigma_d); its tensile part is that of the rotated stress
    // R (sigma_c + sigma_d) R^T, i.e. R sigma+ (the damping stress taken along R, not F).
    const Mat3 R = kernels::polarRotation(F);
    Mat3 sigma = kernels::elasticStress(kernels::corotationalStrain(F, R), material_.lambda, material_.mu);
    Mat3 P = R * sigma;
    if (damped_) {
      const Mat3 Fdot = kernels::edgeMatrix(v.col(t[0]), v.col(t[1]), v.col(t[2]), v.col(t[3])) * dmInv;
      const Mat3 sd = kernels::dampingStress(kernels::strainRate(F, Fdot), material_.phi, material_.psi);
      P += F * sd;
      sigma += sd;
    }
    hTotal = kernels::forceMatrix(Mat3::Identity(), P, dmInv, rest_.volume[e]);
    hTensile = kernels::forceMatrix(R, kernels::tensilePart(sigma), dmInv, rest_.volume[e]);
    return;
  }
  Mat3 eps = kernels::greenStrain(F);
  if (plastic_) eps -= plasticStrain_[e];  // the elastic strain makes the stress
  Mat3 sigma = kernels::elasticStress(eps, material_.lambda, material_.mu);
  if (damped_) {
    const Mat3 Fdot = kernels::edgeMatrix(v.col(t[0]), v.col(t[1]), v.col(t[2]), v.col(t[3])) * dmInv;
    sigma += kernels::dampingStress(kernels::strainRate(F, Fdot), material_.phi, material_.psi);
  }
  hTotal = kernels::forceMatrix(F, sigma, dmInv, rest_.volume[e]);
  hTensile = kernels::forceMatrix(F, kernels::tensilePart(sigma), dmInv, rest_.volume[e]);
}

Mat3 FemBody::separationTensor(int node) const { return separationAt(node, false); }

Mat3 FemBody::separationAt(std::int32_t node, bool cached) const {
  kernels::SeparationAccumulator acc;
  for (std::int32_t e : incident_[node]) {
    Mat3 h, hp;
    if (cached) {
      // Within one pass the state is fixed: each element's parts are computed once.
      if (partsStamp_[e] != passStamp_) {
        elementForceParts(e, partsTotal_[e], partsTensile_[e]);
        partsStamp_[e] = passStamp_;
      }
      h = partsTotal_[e];
      hp = partsTensile_[e];
    } else {
      elementForceParts(e, h, hp);
    }
    const Tet& t = rest_.tets[e];
    int k = 0;
    while (t[k] != node) ++k;
    // Column j of H is the force on corner j + 1; corner 0 takes minus their sum.
    const Vec3 f = k == 0 ? Vec3(-h.rowwise().sum()) : Vec3(h.col(k - 1));
    const Vec3 fp = k == 0 ? Vec3(-hp.rowwise().sum()) : Vec3(hp.col(k - 1));
    acc.add(fp, f - fp);
  }
  return acc.tensor();
}

bool FemBody::evaluateNode(std::int32_t node, Vec3& normal, double& excess) const {
  const Mat3 S = separationAt(node, true);
  excess = 0.0;
  // Gershgorin: no eigenvalue exceeds the largest diagonal entry plus its row's off-diagonal
  // magnitudes; below the smallest toughness there is nothing to decompose.
  double upper = -std::numeric_limits<double>::infinity();
  for (int i = 0; i < 3; ++i)
    upper = std::max(upper, S(i, i) + std::abs(S(i, (i + 1) % 3)) + std::abs(S(i, (i + 2) % 3)));
  if (!(upper > minToughness_)) return false;
  Vec3 values;
  Mat3 vectors;
  kernels::symmetricEigen(S, values, vectors);
  if (!(values[2] > 0.0)) return false;
  // Anisotropic toughness is given in material space: a plane normal (a covector) maps back
  // with F^T, F the volume-weighted mean deformation gradient around the node.
  Mat3 Fmean = Mat3::Zero();
  if (material_.anisotropic()) {
    const Points& x = nodes_.positions;
    double w = 0.0;
    for (std::int32_t e : incident_[node]) {
      const Tet& t = rest_.tets[e];
      Fmean += rest_.volume[e] *
               (kernels::edgeMatrix(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3])) * rest_.dmInv[e]);
      w += rest_.volume[e];
    }
    Fmean /= w;
  }
  bool found = false;
  for (int k = 2; k >= 0; --k) {
    if (!(values[k] > 0.0)) break;
    const Vec3 n = vectors.col(k);
    double tau = material_.toughness;
    if (material_.anisotropic()) {
      const Vec3 m = Fmean.transpose() * n;
      tau = material_.toughnessAlong(m.norm() > 0.0 ? Vec3(m.normalized()) : n);
    }
    const double over = values[k] - tau;
    if (over > excess) {
      excess = over;
      normal = n;
      found = true;
    }
  }
  return found;
}

bool FemBody::splitNode(int node, const Vec3& normal) {
  change_ = MeshChange{};
  std::vector<std::int32_t> front;
  if (node < 0 || node >= nodeCount() || !allFinite(normal) || !(normal.norm() > 0.0)) return false;
  detail::Remesher remesher(*this);
  if (!splitResolvingPinches(remesher, node, normal.normalized(), front)) return false;
  finishChange();
  wake();  // its state was set from outside the step
  return true;
}

bool FemBody::splitResolvingPinches(detail::Remesher& remesher, std::int32_t node, const Vec3& normal,
                                    std::vector<std::int32_t>& front) {
  if (!remesher.splitNode(node, normal, front)) return false;
  // Where the crack front reached the surface, two parts may touch along an edge only: open
  // the crack through the front node there with the same plane (bounded: each split can
  // expose new such edges near the surface).
  auto pending = remesher.pinchedEdges();
  decltype(pending) more;
  std::vector<std::int32_t> tips;
  for (int round = 0; round < 32; ++round) {
    if (pending.empty()) {
      // Edits far apart can still meet: a last look over everything touched.
      remesher.findPinchesInAllTouched();
      pending = remesher.pinchedEdges();
      if (pending.empty()) break;
    }
    more.clear();
    for (const auto& [other, v] : pending) {
      if (remesher.splitNode(v, normal, tips)) {
        front.insert(front.end(), tips.begin(), tips.end());
      } else if (!remesher.separatePinch(other, v)) {
        continue;
      }
      more.insert(more.end(), remesher.pinchedEdges().begin(), remesher.pinchedEdges().end());
    }
    pending.swap(more);
  }
  return true;
}

void FemBody::filterCandidates(std::size_t begin, std::size_t end, long pass, std::vector<std::int32_t>& out) const {
  const double threshold = fractureDef_.candidateMargin * minToughness_;
  for (std::size_t i = begin; i < end; ++i)
    if (nodeBound_[i] >= threshold && !(i < refusedUntil_.size() && refusedUntil_[i] > pass))
      out.push_back(static_cast<std::int32_t>(i));
}

int FemBody::fracturePass() {
  change_ = MeshChange{};
  if (!fractureActive_) return 0;
  const ScopedTimer timer(stats_.seconds);
  ++stats_.passes;
  ++passStamp_;
  partsStamp_.resize(rest_.tets.size(), 0);
  partsTotal_.resize(rest_.tets.size());
  partsTensile_.resize(rest_.tets.size());
  const Eigen::Index n = nodes_.positions.cols();
  // Cheap filter: a node's separation eigenvalue is at most the sum of its elements' bounds.
  // The force loop that wrote elementBound_ usually summed it already, in this same order.
  // (Fresh candidates come from the force loop that just summed and sized nodeBound_.)
  const bool prefiltered = candidatesFresh_;
  if (!nodeBoundFresh_ || nodeBound_.size() != static_cast<std::size_t>(n)) {
    nodeBound_.assign(static_cast<std::size_t>(n), 0.0);
    for (std::size_t e = 0; e < rest_.tets.size(); ++e)
      for (int k = 0; k < 4; ++k) nodeBound_[rest_.tets[e][k]] += elementBound_[e] * rest_.gradNorm[e][k];
  }
  candidates_.clear();
  if (prefiltered) {
    // The threaded force loop filtered its parts' node runs already (forcesAndUpdate), each
    // part's in ascending order; the parts' runs may interleave (a part takes the nodes whose
    // deferred corners it adds), so the joined list is sorted into the one-thread order.
    for (const std::vector<std::int32_t>& share : candidateShares_)
      candidates_.insert(candidates_.end(), share.begin(), share.end());
    if (!std::is_sorted(candidates_.begin(), candidates_.end())) std::sort(candidates_.begin(), candidates_.end());
  } else {
    filterCandidates(0, static_cast<std::size_t>(n), stats_.passes, candidates_);
  }
  nodeBoundFresh_ = false;
  candidatesFresh_ = false;
  stats_.candidates += static_cast<long>(candidates_.size());
  if (candidates_.empty()) return 0;

  detail::Remesher remesher(*this);
  std::vector<std::int32_t> front, nextFront;
  int splits = 0;
  std::vector<std::tuple<double, std::int32_t, Vec3>> over;  // (excess, node, normal)
  auto splitOver = [&](const std::vector<std::int32_t>& nodes) {
    over.clear();
    for (std::int32_t v : nodes) {
      Vec3 normal;
      double excess = 0.0;
      if (evaluateNode(v, normal, excess)) over.emplace_back(excess, v, normal);
    }
    // Most overstressed first; ties by node index, so the order is deterministic.
    std::sort(over.begin(), over.end(), [](const auto& a, const auto& b) {
      return std::get<0>(a) != std::get<0>(b) ? std::get<0>(a) > std::get<0>(b)
                                              : std::get<1>(a) < std::get<1>(b);
    });
    for (const auto& [excess0, v, normal0] : over) {
      if (splits >= fractureDef_.maxSplitsPerStep) return;
      // Earlier splits may have relieved this node or changed its plane: look again.
      Vec3 normal;
      double excess = 0.0;
      if (!evaluateNode(v, normal, excess)) continue;
      if (splitResolvingPinches(remesher, v, normal, front)) {
        ++splits;
        nextFront.insert(nextFront.end(), front.begin(), front.end());
      } else {
        // Refused (it would make a poor or too small element): the same split would be refused
        // again next substep, so the node rests for a few passes instead of costing a remesh
        // attempt every substep.
        if (refusedUntil_.size() <= static_cast<std::size_t>(v))
          refusedUntil_.resize(static_cast<std::size_t>(nodes_.positions.cols()), 0);
        refusedUntil_[static_cast<std::size_t>(v)] = stats_.passes + kRefusalPasses;
      }
    }
  };
  splitOver(candidates_);
  // Crack tips: the new edge nodes on the front may split again in the same step.
  for (int round = 0; round < fractureDef_.maxCrackTipRounds && !nextFront.empty() &&
                      splits < fractureDef_.maxSplitsPerStep;
       ++round) {
    std::vector<std::int32_t> tips;
    tips.swap(nextFront);
    sortUnique(tips);
    splitOver(tips);
  }
  if (!change_.empty()) finishChange();
  return splits;
}

void FemBody::finishChange() {
  sortUnique(change_.newNodes);
  sortUnique(change_.newElements);
  sortUnique(change_.changedElements);
  sortUnique(change_.changedNodes);
  const auto firstNew = static_cast<std::int32_t>(nodeCount() - static_cast<int>(change_.newNodes.size()));
  change_.changedNodes.erase(std::remove_if(change_.changedNodes.begin(), change_.changedNodes.end(),
                                            [&](std::int32_t v) { return v >= firstNew; }),
                             change_.changedNodes.end());
  const auto firstNewElement =
      static_cast<std::int32_t>(elementCount() - static_cast<int>(change_.newElements.size()));
  change_.changedElements.erase(
      std::remove_if(change_.changedElements.begin(), change_.changedElements.end(),
                     [&](std::int32_t e) { return e >= firstNewElement; }),
      change_.changedElements.end());
  // Stability rows depend on the elements around a node and the masses of their corners:
  // recompute them for every node sharing an element with a touched node. (This list and the
  // seeds below are kept between calls: tens of thousands of ids after a big pass. Each id
  // enters once, marked.)
  std::vector<std::int32_t>& rows = finishRows_;
  rows.clear();
  idMark_.resize(std::max(static_cast<std::size_t>(nodeCount()), rest_.tets.size()), 0);
  for (const auto* list : {&change_.newNodes, &change_.changedNodes})
    for (std::int32_t v : *list)
      for (std::int32_t e : incident_[v]) appendUnmarked(rows, idMark_, rest_.tets[e].begin(), rest_.tets[e].end());
  collectMarked(rows, idMark_);
  for (std::int32_t v : rows) gershgorin_[v] = gershgorinRow(v);
  refreshStabilityBound();
  // Seeds: the changed and new elements, and the elements still around every node that lost
  // some (an element that took copies of all its corners has left the others no element in
  // common with it: they are reached through the nodes it left).
  // (Each once: relabelPieces() goes round every seed's corners.)
  std::vector<std::int32_t>& seeds = finishSeeds_;
  seeds.clear();
  appendUnmarked(seeds, idMark_, change_.changedElements.begin(), change_.changedElements.end());
  appendUnmarked(seeds, idMark_, change_.newElements.begin(), change_.newElements.end());
  for (std::int32_t v : change_.changedNodes) appendUnmarked(seeds, idMark_, incident_[v].begin(), incident_[v].end());
  for (std::int32_t e : seeds) idMark_[static_cast<std::size_t>(e)] = 0;
  relabelPieces(seeds);
  driven_.resize(static_cast<std::size_t>(nodeCount()), 0);
  for (auto& c : constraints_) sortUnique(c.nodes);
  surfaceDirty_ = true;
  forcesValid_ = false;
  ++topologyRevision_;
}

void FemBody::relabelPieces(const std::vector<std::int32_t>& seedElements) {
  // Pieces are sets of elements joined through shared nodes. A piece can only have come apart
  // around the nodes a change touched, and every part of it holds an element incident to one
  // of those nodes: the seeds. Breadth-first searches start from every seed at once, one
  // element per search in turn; searches that meet are merged. When one merged search is left
  // in a piece, the piece is whole; a search that runs out of elements first has found a
  // complete separate part, which gets a new number. So the cost follows the smaller side of
  // a crack, not the size of the body.
  const std::size_t ne = rest_.tets.size();
  if (bfsLabel_.size() < ne) bfsLabel_.resize(ne, -1);
  // Seeds: every element around a touched node (with repeats until sorted: after a big pass,
  // hundreds of thousands of entries, so the list is kept between calls).
  std::vector<std::int32_t>& seeds = bfsSeeds_;
  seeds.clear();
  if (idMark_.size() < ne) idMark_.resize(ne, 0);
  for (std::int32_t e : seedElements)
    for (std::int32_t v : rest_.tets[e]) appendUnmarked(seeds, idMark_, incident_[v].begin(), incident_[v].end());
  collectMarked(seeds, idMark_);
  std::vector<std::int32_t> pieces;
  for (std::int32_t e : seeds) pieces.push_back(pieceOf_[e]);
  sortUnique(pieces);
  // Per search, every element it visited (bfsQueue_: kept between calls with their capacity,
  // as bfsVisited_, so a big pass does not grow them afresh each time).
  std::vector<std::vector<std::int32_t>>& queue = bfsQueue_;
  std::vector<std::int32_t>& visitedAll = bfsVisited_;
  visitedAll.clear();
  for (std::int32_t piece : pieces) {
    std::vector<std::size_t> head;
    int n = 0;
    for (std::int32_t e : seeds) {
      if (pieceOf_[e] != piece || bfsLabel_[e] >= 0) continue;
      bfsLabel_[e] = n;
      if (queue.size() <= static_cast<std::size_t>(n)) queue.emplace_back();
      queue[static_cast<std::size_t>(n)].assign(1, e);
      ++n;
      head.push_back(0);
      visitedAll.push_back(e);
    }
    std::vector<int> parent(n), active(n, 1);  // union-find; searches not yet dry per set
    for (int k = 0; k < n; ++k) parent[k] = k;
    auto find = [&](int k) { return detail::findRoot(parent, k); };
    int live = n;  // sets neither merged away nor complete
    while (live > 1) {
      for (int k = 0; k < n && live > 1; ++k) {
        if (head[k] >= queue[k].size()) continue;
        const std::int32_t e = queue[k][head[k]++];
        for (std::int32_t v : rest_.tets[e])
          for (std::int32_t f : incident_[v]) {
            const int other = bfsLabel_[f];
            if (other < 0) {
              bfsLabel_[f] = k;
              queue[k].push_back(f);
              visitedAll.push_back(f);
              continue;
            }
            const int a = find(k), c = find(other);
            if (a == c) continue;
            parent[std::max(a, c)] = std::min(a, c);
            active[std::min(a, c)] += active[std::max(a, c)];
            --live;
          }
        if (head[k] < queue[k].size()) continue;
        // This search ran dry; if its whole set has, the set is a complete part of its own.
        const int r = find(k);
        if (--active[r] > 0 || live <= 1) continue;
        const std::int32_t id = pieceCount_++;
        pieceSize_.push_back(0);
        for (int j = 0; j < n; ++j) {
          if (find(j) != r) continue;
          for (std::int32_t f : queue[j]) pieceOf_[f] = id;
          pieceSize_[id] += static_cast<std::int32_t>(queue[j].size());
        }
        pieceSize_[piece] -= pieceSize_[id];
        --live;
      }
    }
  }
  for (std::int32_t e : visitedAll) bfsLabel_[e] = -1;
}

void FemBody::labelPiecesFromScratch() {
  // The components joined through nodes, by one flood fill through the incidence lists with
  // one stack. Numbered as the incremental relabelling numbers parts it finds: a component
  // gets the next number when the search reaches its last element, and the component of the
  // very last element is the one left over and keeps 0.
  const std::size_t ne = rest_.tets.size();
  if (ne == 0) {  // no elements: one empty piece
    pieceCount_ = 1;
    pieceSize_.assign(1, 0);
    pieceOf_.clear();
    return;
  }
  std::vector<std::int32_t> component(ne, -1), last, stack;
  for (std::size_t seed = 0; seed < ne; ++seed) {
    if (component[seed] >= 0) continue;
    const auto c = static_cast<std::int32_t>(last.size());
    last.push_back(static_cast<std::int32_t>(seed));
    component[seed] = c;
    stack.assign(1, static_cast<std::int32_t>(seed));
    while (!stack.empty()) {
      const std::int32_t e = stack.back();
      stack.pop_back();
      last[static_cast<std::size_t>(c)] = std::max(last[static_cast<std::size_t>(c)], e);
      for (std::int32_t v : rest_.tets[static_cast<std::size_t>(e)])
        for (std::int32_t f : incident_[static_cast<std::size_t>(v)])
          if (component[static_cast<std::size_t>(f)] < 0) {
            component[static_cast<std::size_t>(f)] = c;
            stack.push_back(f);
          }
    }
  }
  const std::vector<std::int32_t> label = numberByLastElement(last);
  pieceCount_ = static_cast<int>(last.size());
  pieceSize_.assign(last.size(), 0);
  pieceOf_.resize(ne);
  for (std::size_t e = 0; e < ne; ++e) {
    pieceOf_[e] = label[static_cast<std::size_t>(component[e])];
    ++pieceSize_[static_cast<std::size_t>(pieceOf_[e])];
  }
}

std::vector<std::int32_t> FemBody::numberByLastElement(const std::vector<std::int32_t>& last) {
  std::vector<std::int32_t> order, label(last.size(), -1);
  for (std::size_t c = 0; c < last.size(); ++c)
    if (last[c] >= 0) order.push_back(static_cast<std::int32_t>(c));
  std::sort(order.begin(), order.end(), [&](std::int32_t x, std::int32_t y) {
    return last[static_cast<std::size_t>(x)] < last[static_cast<std::size_t>(y)];
  });
  for (std::size_t i = 0; i < order.size(); ++i)
    label[static_cast<std::size_t>(order[i])] = i + 1 == order.size() ? 0 : static_cast<std::int32_t>(i + 1);
  return label;
}

std::vector<PieceInfo> FemBody::pieces() const {
  std::vector<PieceInfo> out(static_cast<std::size_t>(pieceCount_));
  std::vector<Vec3> momentum(out.size(), Vec3::Zero()), moment(out.size(), Vec3::Zero()),
      restMoment(out.size(), Vec3::Zero());
  for (std::int32_t p : pieceOf_) ++out[p].tets;
  for (int v = 0; v < nodeCount(); ++v) {
    if (incident_[v].empty()) continue;
    const std::int32_t p = pieceOf_[incident_[v].front()];
    const double m = nodes_.mass[v];
    out[p].mass += m;
    momentum[p] += m * nodes_.velocities.col(v);
    moment[p] += m * nodes_.positions.col(v);
    restMoment[p] += m * nodes_.restPositions.col(v);
  }
  for (std::size_t p = 0; p < out.size(); ++p)
    if (out[p].mass > 0.0) {
      out[p].centroid = moment[p] / out[p].mass;
      out[p].velocity = momentum[p] / out[p].mass;
      out[p].restCentroid = restMoment[p] / out[p].mass;
    }
  return out;
}

void FemBody::rebuildSurface() const {
  surface_.clear();
  surfaceCrack_.clear();
  surfaceElement_.clear();
  if (!faceScratch_) faceScratch_ = std::make_unique<detail::BoundaryFaceScratch>();
  detail::boundaryFacesOwned(rest_.tets, *faceScratch_, faceList_);
  for (const BoundaryFace& f : faceList_) {
    surface_.push_back(f.tri);
    surfaceElement_.push_back(f.element);
    surfaceCrack_.push_back((rest_.originalFaces[f.element] >> f.slot) & 1u ? 0 : 1);
  }
  surfaceDirty_ = false;
}

const std::vector<Tri>& FemBody::surface() const {
  if (surfaceDirty_) rebuildSurface();
  return surface_;
}

const std::vector<std::uint8_t>& FemBody::surfaceIsCrack() const {
  if (surfaceDirty_) rebuildSurface();
  return surfaceCrack_;
}

const std::vector<std::int32_t>& FemBody::surfaceElement() const {
  if (surfaceDirty_) rebuildSurface();
  return surfaceElement_;
}

}  // namespace bf
