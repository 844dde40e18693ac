#include "tet_broadphase.h"

#include <algorithm>
#include <limits>

#include <fcl/broadphase/broadphase_dynamic_AABB_tree.h>
#include <fcl/geometry/shape/box.h>
#include <fcl/narrowphase/collision_object.h>

BF_BULLET_BEGIN

struct TetBroadphase::Impl {
  fcl::DynamicAABBTreeCollisionManagerd manager;
  std::vector<std::unique_ptr<fcl::CollisionObjectd>> leaves;  // at least element.size()
  std::vector<std::shared_ptr<fcl::Boxd>> boxes;
  std::vector<std::int32_t> element;     // boundary tet of each leaf
  std::vector<std::int32_t> nodeStart;   // leaf -> range in nodeList (its surface nodes)
  std::vector<std::int32_t> nodeList;
  std::vector<std::int32_t> faceStart;   // leaf -> range in faceList (its surface triangles)
  std::vector<std::int32_t> faceList;
  std::vector<std::int32_t> hits;        // leaves found by the last query
  std::vector<std::uint8_t> mark;        // gatherRanges' scratch, all zero between queries
  std::vector<std::uint8_t> surfaceFaces;  // per element: bit k, the face opposite corner k is on the surface
  std::shared_ptr<fcl::Boxd> probeBox;     // query()'s probe, made at its first use
  std::unique_ptr<fcl::CollisionObjectd> probe;
  int elementCount = -1;
  std::size_t registered = 0;  // leaves in the manager: the first `registered` of `leaves`
  int nodeCount = -1;

  void rebuild(const bf::FemBody& body) {
    element.clear();
    nodeStart.clear();
    nodeList.clear();
    faceStart.clear();
    faceList.clear();
    const std::vector<bf::Tri>& surface = body.surface();
    const std::vector<std::int32_t>& owner = body.surfaceElement();
    const std::vector<bf::Tet>& tets = body.rest().tets;
    surfaceFaces.assign(tets.size(), 0);
    for (std::size_t f = 0; f < surface.size(); ++f) {
      const auto e = static_cast<std::size_t>(owner[f]);
      for (int k = 0; k < 4; ++k)
        if (std::find(surface[f].begin(), surface[f].end(), tets[e][k]) == surface[f].end())
          surfaceFaces[e] = static_cast<std::uint8_t>(surfaceFaces[e] | (1u << k));
    }
    // Surface triangles grouped by their element, in element order (deterministic).
    std::vector<std::int32_t> order(surface.size());
    for (std::size_t f = 0; f < order.size(); ++f) order[f] = static_cast<std::int32_t>(f);
    std::stable_sort(order.begin(), order.end(),
                     [&](std::int32_t a, std::int32_t b) { return owner[a] < owner[b]; });
    for (std::size_t i = 0; i < order.size();) {
      const std::int32_t e = owner[order[i]];
      element.push_back(e);
      nodeStart.push_back(static_cast<std::int32_t>(nodeList.size()));
      faceStart.push_back(static_cast<std::int32_t>(faceList.size()));
      const std::size_t first = nodeList.size();
      for (; i < order.size() && owner[order[i]] == e; ++i) {
        faceList.push_back(order[i]);
        for (std::int32_t v : surface[order[i]]) nodeList.push_back(v);
      }
      std::sort(nodeList.begin() + static_cast<std::ptrdiff_t>(first), nodeList.end());
      nodeList.erase(std::unique(nodeList.begin() + static_cast<std::ptrdiff_t>(first), nodeList.end()),
                     nodeList.end());
    }
    nodeStart.push_back(static_cast<std::int32_t>(nodeList.size()));
    faceStart.push_back(static_cast<std::int32_t>(faceList.size()));
    mark.assign(std::max(static_cast<std::size_t>(body.nodeCount()), surface.size()), 0);
    // Leaves are kept between rebuilds (a fracture pass adds a few boundary tets each time);
    // only the first element.size() are in the tree.
    for (std::size_t l = leaves.size(); l < element.size(); ++l) {
      boxes.push_back(std::make_shared<fcl::Boxd>(1.0, 1.0, 1.0));
      leaves.push_back(std::make_unique<fcl::CollisionObjectd>(boxes.back()));
      leaves.back()->setUserData(reinterpret_cast<void*>(static_cast<std::intptr_t>(l + 1)));
    }
    refit(body, 0.0);
    if (registered == 0) {
      std::vector<fcl::CollisionObjectd*> raw;
      for (std::size_t l = 0; l < element.size(); ++l) raw.push_back(leaves[l].get());
      manager.registerObjects(raw);
      manager.setup();
    } else {
      // The tree is changed, not made again: leaf l now stands for the l-th boundary tet in
      // element order, which a split or an extraction shifts by a few places (its box moves
      // to a nearby tet's, and the refit and balancing of update() follow), and only the
      // leaves past the old or the new count come or go. Clearing and refilling it freed and
      // allocated every node and hash entry of FCL's tree: 2.6 ms a fracture pass in the
      // shatter benchmark, 0.6 ms now (the next update() refits and balances a little more
      // than before). A query's result does not depend on the tree's shape.
      for (std::size_t l = element.size(); l < registered; ++l) manager.unregisterObject(leaves[l].get());
      for (std::size_t l = registered; l < element.size(); ++l) manager.registerObject(leaves[l].get());
    }
    registered = element.size();
  }

  void query(const bf::Vec3& lo, const bf::Vec3& hi);

  void refit(const bf::FemBody& body, double inflate) {
    const bf::Points& x = body.nodes().positions;
    const std::vector<bf::Tet>& tets = body.rest().tets;
    for (std::size_t l = 0; l < element.size(); ++l) {
      const bf::Tet& t = tets[static_cast<std::size_t>(element[l])];
      bf::Vec3 lo = x.col(t[0]), hi = lo;
      for (int k = 1; k < 4; ++k) {
        lo = lo.cwiseMin(x.col(t[k]));
        hi = hi.cwiseMax(x.col(t[k]));
      }
      boxes[l]->side = (hi - lo).array() + 2.0 * inflate;
      boxes[l]->computeLocalAABB();
      leaves[l]->setTranslation(0.5 * (lo + hi));
      leaves[l]->computeAABB();
    }
  }
};

TetBroadphase::TetBroadphase() : impl_(std::make_unique<Impl>()) {
  // Built from the leaves' Morton order (FCL's init level 2) instead of top-down splits: half
  // as long in the shatter benchmark, with queries as fast. A query's result does not depend
  // on the tree's shape.
  impl_->manager.tree_init_level = 2;
}
TetBroadphase::~TetBroadphase() = default;

int TetBroadphase::leafCount() const { return static_cast<int>(impl_->element.size()); }

const std::vector<std::uint8_t>& TetBroadphase::surfaceFaces() const { return impl_->surfaceFaces; }

void TetBroadphase::update(const bf::FemBody& body, double inflate) {
  Impl& m = *impl_;
  // Every topology change (a split adds a node and elements, an extraction removes some)
  // changes a count; then the tree is rebuilt, otherwise refitted.
  if (m.elementCount != body.elementCount() || m.nodeCount != body.nodeCount()) {
    m.rebuild(body);
    m.elementCount = body.elementCount();
    m.nodeCount = body.nodeCount();
  }
  m.refit(body, inflate);
  m.manager.update();
}

void TetBroadphase::Impl::query(const bf::Vec3& lo, const bf::Vec3& hi) {
  // One probe object kept for every query (a gather queries once per rigid body in reach):
  // only its box's size and its place change.
  if (!probe) {
    probeBox = std::make_shared<fcl::Boxd>(1.0, 1.0, 1.0);
    probe = std::make_unique<fcl::CollisionObjectd>(probeBox);
    probe->setUserData(nullptr);  // leaves carry their index + 1 (FCL leaves it uninitialised)
  }
  probeBox->side = hi - lo;
  probeBox->computeLocalAABB();
  probe->setTranslation(0.5 * (lo + hi));
  probe->computeAABB();
  hits.clear();
  // The manager reports every leaf whose box overlaps the probe's; the exact distances at the
  // nodes and faces are the narrow phase.
  manager.collide(probe.get(), this, [](fcl::CollisionObjectd* a, fcl::CollisionObjectd* b, void* data) {
    auto* self = static_cast<Impl*>(data);
    const std::intptr_t tag = reinterpret_cast<std::intptr_t>(a->getUserData()) +
                              reinterpret_cast<std::intptr_t>(b->getUserData());
    self->hits.push_back(static_cast<std::int32_t>(tag - 1));
    return false;
  });
}

namespace {
// Appends the ids of the hit leaves' ranges of `list`, ascending and once each: marked, then
// collected over the span of ids marked (linear in the hits and that span, where sorting the
// ranges cost n log n; the ball's query over the crater gathers a few thousand faces). Sorting
// the ids found instead when they are few against their span cost more in the shatter
// benchmark at any threshold tried (4 and 16 times their number).
void gatherRanges(const std::vector<std::int32_t>& hits, const std::vector<std::int32_t>& start,
                  const std::vector<std::int32_t>& list, std::vector<std::uint8_t>& mark,
                  std::vector<std::int32_t>& out) {
  std::int32_t lo = std::numeric_limits<std::int32_t>::max(), hi = -1;
  for (std::int32_t l : hits)
    for (std::int32_t k = start[static_cast<std::size_t>(l)]; k < start[static_cast<std::size_t>(l) + 1]; ++k) {
      const std::int32_t id = list[static_cast<std::size_t>(k)];
      mark[static_cast<std::size_t>(id)] = 1;
      lo = std::min(lo, id);
      hi = std::max(hi, id);
    }
  for (std::int32_t id = lo; id <= hi; ++id)
    if (mark[static_cast<std::size_t>(id)]) {
      mark[static_cast<std::size_t>(id)] = 0;
      out.push_back(id);
    }
}
}  // namespace

void TetBroadphase::queryFacesAndNodes(const bf::Vec3& lo, const bf::Vec3& hi, std::vector<std::int32_t>& faces,
                                       std::vector<std::int32_t>& nodes) {
  if (impl_->element.empty()) return;
  impl_->query(lo, hi);
  gatherRanges(impl_->hits, impl_->faceStart, impl_->faceList, impl_->mark, faces);
  gatherRanges(impl_->hits, impl_->nodeStart, impl_->nodeList, impl_->mark, nodes);
}

BF_BULLET_END
