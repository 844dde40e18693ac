#pragma once
// The collision shape of a fracture body as Bullet sees it: the FEM surface triangles in world
// coordinates, as a concave shape, so ray and convex-sweep tests hit the deformed, cracked
// surface. Bullet never computes contacts with it (FractureCollisionObject refuses them).

#include <BulletCollision/BroadphaseCollision/btBroadphaseProxy.h>
#include <BulletCollision/CollisionDispatch/btCollisionObject.h>
#include <BulletCollision/CollisionShapes/btConcaveShape.h>

#include "bullet_fracture/bullet/precision.h"
#include "bullet_fracture/fem_body.h"

BF_BULLET_BEGIN

class FemSurfaceShape : public btConcaveShape {
 public:
  explicit FemSurfaceShape(const bf::FemBody& body);

  // Bounds of the current node positions, world frame.
  void updateBounds();

  void processAllTriangles(btTriangleCallback* callback, const btVector3& aabbMin,
                           const btVector3& aabbMax) const override;
  void getAabb(const btTransform& t, btVector3& aabbMin, btVector3& aabbMax) const override;
  void setLocalScaling(const btVector3&) override {}  // the nodes are already in world space
  const btVector3& getLocalScaling() const override { return scaling_; }
  void calculateLocalInertia(btScalar, btVector3& inertia) const override { inertia.setZero(); }
  const char* getName() const override { return "FemSurface"; }

 private:
  const bf::FemBody& body_;
  btVector3 min_{0, 0, 0}, max_{0, 0, 0};
  btVector3 scaling_{1, 1, 1};
};

// A collision object whose pairs the dispatcher always skips, so Bullet builds no contact
// manifold with a fracture body; the broadphase and ray tests still see it.
class FractureCollisionObject : public btCollisionObject {
 public:
  FractureCollisionObject() { m_checkCollideWith = 1; }
  bool checkCollideWithOverride(const btCollisionObject*) const override { return false; }
};

// Whether `other` can be in contact with a fracture body whose broadphase handle is `own`: not
// a fracture body itself, answering contacts, and passing both bodies' collision filters.
inline bool contactsFractureBody(const btBroadphaseProxy* own, const btCollisionObject& other) {
  if (dynamic_cast<const FractureCollisionObject*>(&other) != nullptr) return false;
  if (other.getCollisionFlags() & btCollisionObject::CF_NO_CONTACT_RESPONSE) return false;
  const btBroadphaseProxy* handle = other.getBroadphaseHandle();
  return own != nullptr && handle != nullptr && (own->m_collisionFilterGroup & handle->m_collisionFilterMask) &&
         (handle->m_collisionFilterGroup & own->m_collisionFilterMask);
}

BF_BULLET_END
