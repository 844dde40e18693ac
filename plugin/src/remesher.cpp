#include "remesher.h"

#include <algorithm>
#include <cmath>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/error.h"
#include "union_find.h"

namespace bf::detail {

namespace {

int slotOf(const Tet& t, std::int32_t v) {
  for (int k = 0; k < 4; ++k)
    if (t[k] == v) return k;
  return -1;
}

// Corners of `a` that are also corners of `b`, not counting `except` (-1: count all).
int sharedCorners(const Tet& a, const Tet& b, std::int32_t except = -1) {
  int shared = 0;
  for (std::int32_t x : a)
    if (x != except && slotOf(b, x) >= 0) ++shared;
  return shared;
}

void insertSorted(std::vector<std::int32_t>& list, std::int32_t v) {
  auto it = std::lower_bound(list.begin(), list.end(), v);
  if (it == list.end() || *it != v) list.insert(it, v);
}

void eraseSorted(std::vector<std::int32_t>& list, std::int32_t v) {
  auto it = std::lower_bound(list.begin(), list.end(), v);
  if (it != list.end() && *it == v) list.erase(it);
}

// Whether the sorted lists a and b have an element below e in common.
bool shareBelow(const std::vector<std::int32_t>& a, const std::vector<std::int32_t>& b, std::int32_t e) {
  auto i = a.begin(), j = b.begin();
  while (i != a.end() && j != b.end() && *i < e && *j < e) {
    if (*i == *j) return true;
    if (*i < *j) ++i;
    else ++j;
  }
  return false;
}

}  // namespace

int Remesher::signOf(std::int32_t v) const {
  auto it = std::lower_bound(linkNodes_.begin(), linkNodes_.end(), v);
  if (it == linkNodes_.end() || *it != v) return 0;
  return linkSign_[static_cast<std::size_t>(it - linkNodes_.begin())];
}

void Remesher::gatherLink(std::int32_t node, const Vec3& normal) {
  linkNodes_.clear();
  for (std::int32_t e : b_.incident_[node])
    for (std::int32_t v : b_.rest_.tets[e])
      if (v != node) linkNodes_.push_back(v);
  std::sort(linkNodes_.begin(), linkNodes_.end());
  linkNodes_.erase(std::unique(linkNodes_.begin(), linkNodes_.end()), linkNodes_.end());
  const Vec3 p = b_.nodes_.positions.col(node);
  const double snap = b_.fractureDef_.snapDistance;
  linkDist_.resize(linkNodes_.size());
  linkSign_.resize(linkNodes_.size());
  for (std::size_t i = 0; i < linkNodes_.size(); ++i) {
    const Vec3 r = Vec3(b_.nodes_.positions.col(linkNodes_[i])) - p;
    const double d = normal.dot(r);
    linkDist_[i] = d;
    // Snap by angle: a vertex nearly in the plane, seen from the node, lies on it.
    linkSign_[i] = std::abs(d) <= snap * r.norm() ? 0 : (d > 0.0 ? 1 : -1);
  }
}

bool Remesher::planCuts(std::int32_t node) {
  auto index = [&](std::int32_t v) {
    return static_cast<std::size_t>(std::lower_bound(linkNodes_.begin(), linkNodes_.end(), v) - linkNodes_.begin());
  };
  const double snapEdge = b_.fractureDef_.snapEdge;
  // Snapping one crossing to an end removes the crossings of every edge at that end, so
  // repeat until stable (each round snaps at least one vertex, so it ends).
  for (bool changed = true; changed;) {
    changed = false;
    cuts_.clear();
    for (std::int32_t e : b_.incident_[node]) {
      const Tet& t = b_.rest_.tets[e];
      for (int i = 0; i < 4; ++i)
        for (int j = i + 1; j < 4; ++j) {
          std::int32_t a = t[i], c = t[j];
          if (a == node || c == node) continue;
          if (a > c) std::swap(a, c);
          const std::size_t ia = index(a), ic = index(c);
          if (linkSign_[ia] * linkSign_[ic] >= 0) continue;
          const double tt = linkDist_[ia] / (linkDist_[ia] - linkDist_[ic]);
          if (tt < snapEdge) {
            linkSign_[ia] = 0;
            changed = true;
          } else if (tt > 1.0 - snapEdge) {
            linkSign_[ic] = 0;
            changed = true;
          } else {
            cuts_.push_back({a, c, tt});
          }
        }
    }
  }
  std::sort(cuts_.begin(), cuts_.end(), [](const Cut& x, const Cut& y) {
    return x.a != y.a ? x.a < y.a : x.b < y.b;
  });
  cuts_.erase(std::unique(cuts_.begin(), cuts_.end(),
                          [](const Cut& x, const Cut& y) { return x.a == y.a && x.b == y.b; }),
              cuts_.end());
  // Something must lie on each side for the plane to separate anything.
  bool pos = false, neg = false;
  for (std::int32_t e : b_.incident_[node])
    for (std::int32_t v : b_.rest_.tets[e]) {
      if (v == node) continue;
      const int s = signOf(v);
      pos = pos || s > 0;
      neg = neg || s < 0;
    }
  return pos && neg;
}

Vec3 Remesher::restOf(std::int32_t v, std::int32_t firstNewNode) const {
  if (v < firstNewNode) return b_.nodes_.restPositions.col(v);
  const Cut& c = cuts_[static_cast<std::size_t>(v - firstNewNode)];
  const Vec3 ma = b_.nodes_.restPositions.col(c.a), mb = b_.nodes_.restPositions.col(c.b);
  return ma + c.t * (mb - ma);
}

void Remesher::bisectLocal(std::int32_t firstNewNode) {
  // Every tet incident to the node or containing a cut edge: those are all a bisection touches.
  std::vector<std::int32_t> ids = b_.incident_[linkOwner_];
  for (const Cut& c : cuts_) {
    const auto& la = b_.incident_[c.a];
    const auto& lb = b_.incident_[c.b];
    std::set_intersection(la.begin(), la.end(), lb.begin(), lb.end(), std::back_inserter(ids));
  }
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  local_.clear();
  for (std::int32_t e : ids) local_.push_back({e, b_.rest_.tets[e], b_.rest_.originalFaces[e]});
  // Bisect the cut edges one after another; each splits every local tet holding that edge.
  for (std::size_t k = 0; k < cuts_.size(); ++k) {
    const std::int32_t p = firstNewNode + static_cast<std::int32_t>(k);
    const std::size_t n = local_.size();
    for (std::size_t i = 0; i < n; ++i) {
      const int sa = slotOf(local_[i].v, cuts_[k].a), sb = slotOf(local_[i].v, cuts_[k].b);
      if (sa < 0 || sb < 0) continue;
      LocalTet second = local_[i];
      local_[i].v[sa] = p;  // the part towards b
      local_[i].original = static_cast<std::uint8_t>(local_[i].original & ~(1u << sb));
      second.v[sb] = p;     // the part towards a
      second.original = static_cast<std::uint8_t>(second.original & ~(1u << sa));
      local_.push_back(second);
    }
  }
}

double Remesher::worstLocalQuality(int& worstIndex) const {
  const std::int32_t firstNew = b_.nodeCount();
  double worst = 1.0;
  worstIndex = -1;
  for (std::size_t i = 0; i < local_.size(); ++i) {
    const Tet& t = local_[i].v;
    if (*std::max_element(t.begin(), t.end()) < firstNew) continue;  // unchanged
    const Vec3 p0 = restOf(t[0], firstNew), p1 = restOf(t[1], firstNew);
    const Vec3 p2 = restOf(t[2], firstNew), p3 = restOf(t[3], firstNew);
    // An element below the size floor counts as the worst possible one.
    const double q = kernels::minAltitude(p0, p1, p2, p3) < b_.altitudeFloor_
                         ? 0.0
                         : kernels::tetQuality(p0, p1, p2, p3);
    if (q < worst) {
      worst = q;
      worstIndex = static_cast<int>(i);
    }
  }
  return worst;
}

bool Remesher::splitNode(std::int32_t node, const Vec3& normal, std::vector<std::int32_t>& front) {
  front.clear();
  pinched_.clear();
  if (b_.incident_[node].empty()) return false;
  linkOwner_ = node;
  gatherLink(node, normal);
  const std::int32_t firstNew = b_.nodeCount();
  constexpr int kAttempts = 6;
  for (int attempt = 0;; ++attempt) {
    if (!planCuts(node)) return false;
    bisectLocal(firstNew);
    int worst = -1;
    if (worstLocalQuality(worst) >= b_.fractureDef_.qualityFloor) break;
    // Snap the crossing of the worst new tet that lies nearest an end of its edge, and retry.
    double best = 2.0;
    std::int32_t snapVertex = -1;
    for (std::int32_t v : local_[static_cast<std::size_t>(worst)].v) {
      if (v < firstNew) continue;
      const Cut& c = cuts_[static_cast<std::size_t>(v - firstNew)];
      const double toEnd = std::min(c.t, 1.0 - c.t);
      if (toEnd < best) {
        best = toEnd;
        snapVertex = c.t < 0.5 ? c.a : c.b;
      }
    }
    if (snapVertex < 0 || attempt + 1 == kAttempts) {
      ++b_.stats_.rejected;
      return false;
    }
    linkSign_[static_cast<std::size_t>(std::lower_bound(linkNodes_.begin(), linkNodes_.end(), snapVertex) -
                                       linkNodes_.begin())] = 0;
  }
  // Sides of the tets around the node: new nodes lie on the plane (sign 0).
  bool pos = false, neg = false;
  for (const LocalTet& lt : local_) {
    if (slotOf(lt.v, node) < 0) continue;
    int side = 0;
    for (std::int32_t v : lt.v)
      if (v != node && v < firstNew && signOf(v) != 0) side = signOf(v);
    pos = pos || side >= 0;
    neg = neg || side < 0;
  }
  if (!(pos && neg)) return false;
  commit(node, firstNew, front);
  return true;
}

Eigen::Index Remesher::appendNodes(Eigen::Index count) {
  // One reallocation of each node array for all the nodes a split makes (its crack-front
  // nodes and its twin) instead of one per node: each is a copy of the whole array.
  NodeState& ns = b_.nodes_;
  const Eigen::Index n = ns.positions.cols();
  // (Eigen's conservativeResize reallocates, in place where the heap allows. Copying into new
  // storage mapped in first, bf::populatePages, cost more than the faults it saved: the arrays
  // are a few pages each and regrown at every split, a system call each.)
  ns.restPositions.conservativeResize(3, n + count);
  ns.positions.conservativeResize(3, n + count);
  ns.velocities.conservativeResize(3, n + count);
  ns.forces.conservativeResize(3, n + count);
  ns.mass.conservativeResize(n + count);
  ns.invMass.conservativeResize(n + count);
  b_.gershgorin_.conservativeResize(n + count);
  return n;
}

std::int32_t Remesher::duplicateNode(std::int32_t v) { return copyNode(v, appendNodes(1)); }

std::int32_t Remesher::copyNode(std::int32_t v, Eigen::Index n) {
  NodeState& ns = b_.nodes_;
  ns.restPositions.col(n) = ns.restPositions.col(v);
  ns.positions.col(n) = ns.positions.col(v);
  ns.velocities.col(n) = ns.velocities.col(v);
  ns.forces.col(n).setZero();
  ns.mass[n] = 0.0;
  ns.invMass[n] = 0.0;
  b_.gershgorin_[n] = b_.gershgorin_[v];
  b_.incident_.emplace_back();
  b_.driven_.push_back(b_.driven_[static_cast<std::size_t>(v)]);
  const auto id = static_cast<std::int32_t>(n);
  for (auto& c : b_.constraints_)
    if (std::binary_search(c.nodes.begin(), c.nodes.end(), v)) c.nodes.push_back(id);
  b_.change_.newNodes.push_back(id);
  touchedNodes_.push_back(v);
  touchedNodes_.push_back(id);
  return id;
}

void Remesher::detach(std::int32_t e) {
  for (std::int32_t v : b_.rest_.tets[e]) {
    eraseSorted(b_.incident_[v], e);
    touchedNodes_.push_back(v);
  }
}

void Remesher::attach(std::int32_t e) {
  for (std::int32_t v : b_.rest_.tets[e]) {
    insertSorted(b_.incident_[v], e);
    touchedNodes_.push_back(v);
  }
}

void Remesher::refreshElementRest(std::int32_t e) {
  ElementRest& r = b_.rest_;
  const Tet& t = r.tets[e];
  const Points& m = b_.nodes_.restPositions;
  const Mat3 dm = kernels::edgeMatrix(m.col(t[0]), m.col(t[1]), m.col(t[2]), m.col(t[3]));
  r.dmInv[e] = dm.inverse();
  r.volume[e] = dm.determinant() / 6.0;
  r.minAltitude[e] = kernels::minAltitude(m.col(t[0]), m.col(t[1]), m.col(t[2]), m.col(t[3]));
  const Eigen::Vector4d g = kernels::shapeGradients(r.dmInv[e]).rowwise().norm();
  r.gradNorm[e] = {g[0], g[1], g[2], g[3]};
  // Not yet evaluated by the force loop: never skip its nodes in the next pass.
  b_.elementBound_[e] = std::numeric_limits<double>::infinity();
  if (static_cast<std::size_t>(e) < b_.partsStamp_.size()) b_.partsStamp_[e] = 0;
  else {
    b_.partsStamp_.resize(static_cast<std::size_t>(e) + 1, 0);
    b_.partsTotal_.resize(static_cast<std::size_t>(e) + 1);
    b_.partsTensile_.resize(static_cast<std::size_t>(e) + 1);
  }
}

void Remesher::setElement(std::int32_t e, const Tet& t, std::uint8_t original) {
  detach(e);
  b_.rest_.tets[e] = t;
  b_.rest_.originalFaces[e] = original;
  attach(e);
  refreshElementRest(e);
  b_.change_.changedElements.push_back(e);
}

std::int32_t Remesher::appendElement(const Tet& t, std::uint8_t original, std::int32_t parent) {
  ElementRest& r = b_.rest_;
  const std::int32_t piece = b_.pieceOf_[parent];
  const auto e = static_cast<std::int32_t>(r.tets.size());
  r.tets.push_back(t);
  r.dmInv.emplace_back();
  r.volume.push_back(0.0);
  r.minAltitude.push_back(0.0);
  r.gradNorm.push_back({0.0, 0.0, 0.0, 0.0});
  r.originalFaces.push_back(original);
  b_.pieceOf_.push_back(piece);
  ++b_.pieceSize_[piece];
  b_.elementBound_.push_back(0.0);
  // A part of the parent, in the same rest space: it inherits the parent's plastic strain.
  if (b_.plastic_) {
    const Mat3 inherited = b_.plasticStrain_[static_cast<std::size_t>(parent)];
    b_.plasticStrain_.push_back(inherited);
  }
  attach(e);
  refreshElementRest(e);
  b_.change_.newElements.push_back(e);
  return e;
}

void Remesher::relumpMass(const std::vector<std::int32_t>& nodes) {
  const double rho = b_.material_.density;
  for (std::int32_t v : nodes) {
    double m = 0.0;
    for (std::int32_t e : b_.incident_[v]) m += b_.rest_.volume[e];
    if (!(m > 0.0)) throw Error("fracture: internal error, node left without elements");
    b_.nodes_.mass[v] = rho * m / 4.0;
    b_.nodes_.invMass[v] = 1.0 / b_.nodes_.mass[v];
  }
}

void Remesher::commit(std::int32_t node, std::int32_t firstNew, std::vector<std::int32_t>& front) {
  touchedNodes_.clear();
  // New crack-front nodes where the plane crosses edges: rest position, position and velocity
  // interpolate with the same parameter (each element is affine), which keeps momentum exact.
  NodeState& ns = b_.nodes_;
  Eigen::Index next = appendNodes(static_cast<Eigen::Index>(cuts_.size()) + 1);  // the cuts' nodes, then the twin
  for (const Cut& c : cuts_) {
    const std::int32_t p = copyNode(c.a, next++);
    for (auto& k : b_.constraints_)  // driven only if both ends are
      if (!k.nodes.empty() && k.nodes.back() == p &&
          !std::binary_search(k.nodes.begin(), k.nodes.end() - 1, c.b))
        k.nodes.pop_back();
    b_.driven_[static_cast<std::size_t>(p)] = 0;
    ns.restPositions.col(p) = (1.0 - c.t) * ns.restPositions.col(c.a) + c.t * ns.restPositions.col(c.b);
    ns.positions.col(p) = (1.0 - c.t) * ns.positions.col(c.a) + c.t * ns.positions.col(c.b);
    ns.velocities.col(p) = (1.0 - c.t) * ns.velocities.col(c.a) + c.t * ns.velocities.col(c.b);
    front.push_back(p);
  }
  if (next != firstNew + static_cast<Eigen::Index>(cuts_.size()) || ns.positions.cols() != next + 1)
    throw Error("fracture: internal error, node numbering out of step");
  const std::int32_t twin = copyNode(node, next);
  // Tets on the negative side of the plane take the twin.
  for (LocalTet& lt : local_) {
    const int s = slotOf(lt.v, node);
    if (s < 0) continue;
    int side = 0;
    for (std::int32_t v : lt.v)
      if (v != node && v < firstNew && signOf(v) != 0) side = signOf(v);
    if (side < 0) lt.v[s] = twin;
  }
  // Write back: the first part of each element keeps its index, the others are appended.
  std::vector<std::int32_t> seen;
  for (const LocalTet& lt : local_) {
    if (std::binary_search(seen.begin(), seen.end(), lt.parent)) {
      appendElement(lt.v, lt.original, lt.parent);
      ++b_.stats_.elementsSplit;
      continue;
    }
    insertSorted(seen, lt.parent);
    if (lt.v != b_.rest_.tets[lt.parent] || lt.original != b_.rest_.originalFaces[lt.parent])
      setElement(lt.parent, lt.v, lt.original);
  }
  std::sort(touchedNodes_.begin(), touchedNodes_.end());
  touchedNodes_.erase(std::unique(touchedNodes_.begin(), touchedNodes_.end()), touchedNodes_.end());
  relumpMass(touchedNodes_);
  for (std::int32_t v : touchedNodes_)
    if (v < firstNew) b_.change_.changedNodes.push_back(v);
  // Any node whose elements changed may now join parts that meet only at it (or along an
  // edge through it): give each fan its own copy.
  std::vector<std::int32_t> around = touchedNodes_;
  for (std::int32_t v : around) splitFans(v);
  (void)twin;
  findPinchedEdges(around, firstNew);
  ++b_.stats_.events;
  ++b_.change_.splits;
}

int Remesher::ringGroups(std::int32_t u, std::int32_t w, std::vector<std::int32_t>& ring,
                         std::vector<int>& group) const {
  // The tets around edge (u, w), grouped by shared faces (u, w, x).
  ring.clear();
  const auto& lu = b_.incident_[u];
  const auto& lw = b_.incident_[w];
  std::set_intersection(lu.begin(), lu.end(), lw.begin(), lw.end(), std::back_inserter(ring));
  group.assign(ring.size(), -1);
  int groups = 0;
  // A stack on the machine's stack: a ring holds a dozen tets or so (heap only past 64).
  std::size_t local[64];
  std::vector<std::size_t> spill;
  const bool small = ring.size() <= 64;
  if (!small) spill.resize(ring.size());
  std::size_t* stack = small ? local : spill.data();
  for (std::size_t i = 0; i < ring.size(); ++i) {
    if (group[i] >= 0) continue;
    std::size_t top = 0;
    stack[top++] = i;
    group[i] = groups;
    while (top > 0) {
      const std::size_t a = stack[--top];
      for (std::size_t c = 0; c < ring.size(); ++c) {
        if (group[c] >= 0) continue;
        if (sharedCorners(b_.rest_.tets[ring[a]], b_.rest_.tets[ring[c]]) >= 3) {
          group[c] = groups;
          stack[top++] = c;  // each tet once: at most ring.size() entries
        }
      }
    }
    ++groups;
  }
  return groups;
}

void Remesher::findPinchesInAllTouched() {
  std::sort(allTouched_.begin(), allTouched_.end());
  allTouched_.erase(std::unique(allTouched_.begin(), allTouched_.end()), allTouched_.end());
  const std::vector<std::int32_t> around = std::move(allTouched_);
  allTouched_.clear();
  findPinchedEdges(around, b_.nodeCount());
  allTouched_.clear();
}

void Remesher::findPinchedEdges(const std::vector<std::int32_t>& around, std::int32_t firstNew) {
  // An edge is pinched if the tets around it fall into groups that share no face through the
  // edge: two parts touching along a line. Checked for the edges between touched nodes.
  pinched_.clear();
  allTouched_.insert(allTouched_.end(), around.begin(), around.end());
  std::vector<std::int32_t> ring;
  std::vector<int> group;
  for (std::int32_t u : around)
    for (std::int32_t e : b_.incident_[u])
      for (std::int32_t w : b_.rest_.tets[e]) {
        if (w <= u || !std::binary_search(around.begin(), around.end(), w)) continue;
        // Once per edge, from its first tet, before grouping its ring.
        if (shareBelow(b_.incident_[u], b_.incident_[w], e)) continue;
        if (ringGroups(u, w, ring, group) < 2) continue;
        if (w >= firstNew || u < firstNew) pinched_.emplace_back(u, w);
        else pinched_.emplace_back(w, u);
      }
  std::sort(pinched_.begin(), pinched_.end());
  pinched_.erase(std::unique(pinched_.begin(), pinched_.end()), pinched_.end());
}

bool Remesher::separatePinch(std::int32_t other, std::int32_t node) {
  std::vector<std::int32_t> ring;
  std::vector<int> group;
  if (ringGroups(other, node, ring, group) < 2) {
    pinched_.clear();
    return false;
  }
  // Multi-source breadth-first search over the fan of `node`: group 0 of the ring on one side,
  // the other groups on the other; every tet joins the side that reaches it first.
  const std::vector<std::int32_t> inc = b_.incident_[node];
  std::vector<int> side(inc.size(), -1);
  std::vector<std::size_t> queue;
  for (std::size_t i = 0; i < inc.size(); ++i) {
    const auto it = std::find(ring.begin(), ring.end(), inc[i]);
    if (it == ring.end()) continue;
    side[i] = group[static_cast<std::size_t>(it - ring.begin())] == 0 ? 0 : 1;
    queue.push_back(i);
  }
  for (std::size_t head = 0; head < queue.size(); ++head) {
    const std::size_t a = queue[head];
    for (std::size_t c = 0; c < inc.size(); ++c) {
      if (side[c] >= 0) continue;
      if (sharedCorners(b_.rest_.tets[inc[a]], b_.rest_.tets[inc[c]], node) >= 2) {
        side[c] = side[a];
        queue.push_back(c);
      }
    }
  }
  touchedNodes_.clear();
  const std::int32_t twin = duplicateNode(node);
  for (std::size_t i = 0; i < inc.size(); ++i) {
    if (side[i] != 1) continue;  // unreached tets (other fans) stay; splitFans sorts them out
    Tet t = b_.rest_.tets[inc[i]];
    t[slotOf(t, node)] = twin;
    setElement(inc[i], t, b_.rest_.originalFaces[inc[i]]);
  }
  std::sort(touchedNodes_.begin(), touchedNodes_.end());
  touchedNodes_.erase(std::unique(touchedNodes_.begin(), touchedNodes_.end()), touchedNodes_.end());
  relumpMass(touchedNodes_);
  for (std::int32_t v : touchedNodes_) b_.change_.changedNodes.push_back(v);
  std::vector<std::int32_t> around = touchedNodes_;
  for (std::int32_t v : around) splitFans(v);
  findPinchedEdges(around, b_.nodeCount());
  return true;
}

void Remesher::splitFans(std::int32_t v) {
  // Tets around v that share a face through v form a fan; after a cut, the tets left on one
  // copy of a node may form several fans meeting only at the node. Each fan gets its own copy
  // so pieces stay manifold instead of hanging together at a point.
  const std::vector<std::int32_t> inc = b_.incident_[v];
  const std::size_t m = inc.size();
  std::vector<std::size_t> comp(m);
  for (std::size_t i = 0; i < m; ++i) comp[i] = i;
  auto find = [&](std::size_t i) { return findRoot(comp, i); };
  for (std::size_t i = 0; i < m; ++i)
    for (std::size_t j = i + 1; j < m; ++j)
      if (sharedCorners(b_.rest_.tets[inc[i]], b_.rest_.tets[inc[j]], v) >= 2) unite(comp, i, j);
  touchedNodes_.clear();
  bool split = false;
  std::vector<std::int32_t> copyOf(m, -1);  // per root
  for (std::size_t i = 0; i < m; ++i) {
    const std::size_t r = find(i);
    if (r == find(0)) continue;  // the fan of the lowest element keeps v
    if (copyOf[r] < 0) copyOf[r] = duplicateNode(v);
    Tet t = b_.rest_.tets[inc[i]];
    t[slotOf(t, v)] = copyOf[r];
    setElement(inc[i], t, b_.rest_.originalFaces[inc[i]]);
    split = true;
  }
  if (!split) return;
  for (std::int32_t w : touchedNodes_) b_.change_.changedNodes.push_back(w);
  allTouched_.insert(allTouched_.end(), touchedNodes_.begin(), touchedNodes_.end());
  std::sort(touchedNodes_.begin(), touchedNodes_.end());
  touchedNodes_.erase(std::unique(touchedNodes_.begin(), touchedNodes_.end()), touchedNodes_.end());
  relumpMass(touchedNodes_);
}

}  // namespace bf::detail
