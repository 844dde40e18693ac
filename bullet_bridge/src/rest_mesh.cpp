#include "rest_mesh.h"

#include <cstdint>

BF_BULLET_BEGIN

RestMesh::RestMesh(btDiscreteDynamicsWorld& world, const bf::FemBody& fem, double friction, double restitution,
                   int group, int mask, void* owner)
    : world_(world) {
  const bf::Points& x = fem.nodes().positions;
  const std::vector<bf::Tri>& surface = fem.surface();
  // The surface's own nodes only, numbered in the order the triangles first use them.
  std::vector<std::int32_t> local(static_cast<std::size_t>(x.cols()), -1);
  indices_.reserve(3 * surface.size());
  for (const bf::Tri& t : surface)
    for (std::int32_t n : t) {
      std::int32_t& l = local[static_cast<std::size_t>(n)];
      if (l < 0) {
        l = static_cast<std::int32_t>(vertices_.size() / 3);
        for (int k = 0; k < 3; ++k) vertices_.push_back(btScalar(x(k, n)));
      }
      indices_.push_back(l);
    }
  array_ = std::make_unique<btTriangleIndexVertexArray>(
      static_cast<int>(surface.size()), indices_.data(), static_cast<int>(3 * sizeof(int)),
      static_cast<int>(vertices_.size() / 3), vertices_.data(), static_cast<int>(3 * sizeof(btScalar)));
  shape_ = std::make_unique<btBvhTriangleMeshShape>(array_.get(), true);
  object_ = std::make_unique<RestCollisionObject>();
  object_->setCollisionShape(shape_.get());
  object_->setCollisionFlags(object_->getCollisionFlags() | btCollisionObject::CF_STATIC_OBJECT);
  object_->setFriction(btScalar(friction));
  object_->setRestitution(btScalar(restitution));
  object_->setUserPointer(owner);
  world_.addCollisionObject(object_.get(), group, mask);
  // As btDiscreteDynamicsWorld::addRigidBody does for a static body: a static object that is
  // not ISLAND_SLEEPING wakes every body it touches each tick.
  object_->setActivationState(ISLAND_SLEEPING);
}

RestMesh::~RestMesh() { world_.removeCollisionObject(object_.get()); }

BF_BULLET_END
