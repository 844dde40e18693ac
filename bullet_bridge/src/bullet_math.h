#pragma once
// Conversions between Bullet's and the core's types: the only place btScalar meets double.
// And two readings of Bullet's state the bridge's parts share.

#include <utility>

#include <BulletCollision/BroadphaseCollision/btBroadphaseProxy.h>
#include <BulletCollision/CollisionDispatch/btCollisionObject.h>
#include <BulletCollision/NarrowPhaseCollision/btManifoldPoint.h>
#include <Eigen/Geometry>
#include <LinearMath/btTransform.h>

#include "bullet_fracture/bullet/precision.h"
#include "bullet_fracture/types.h"

BF_BULLET_BEGIN

inline bf::Vec3 toEigen(const btVector3& v) { return bf::Vec3(v.x(), v.y(), v.z()); }
inline btVector3 toBullet(const bf::Vec3& v) {
  return btVector3(btScalar(v.x()), btScalar(v.y()), btScalar(v.z()));
}
inline bf::Mat3 toEigen(const btMatrix3x3& m) {
  bf::Mat3 r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r(i, j) = m[i][j];
  return r;
}
inline btMatrix3x3 toBullet(const bf::Mat3& m) {
  return btMatrix3x3(btScalar(m(0, 0)), btScalar(m(0, 1)), btScalar(m(0, 2)), btScalar(m(1, 0)),
                     btScalar(m(1, 1)), btScalar(m(1, 2)), btScalar(m(2, 0)), btScalar(m(2, 1)),
                     btScalar(m(2, 2)));
}
inline Eigen::Isometry3d toEigen(const btTransform& t) {
  Eigen::Isometry3d r = Eigen::Isometry3d::Identity();
  r.linear() = toEigen(t.getBasis());
  r.translation() = toEigen(t.getOrigin());
  return r;
}
inline btTransform toBullet(const Eigen::Isometry3d& t) {
  return btTransform(toBullet(bf::Mat3(t.linear())), toBullet(bf::Vec3(t.translation())));
}
// The impulse Bullet's last solve gave a contact point's body B, N s: its normal and friction
// impulses act on body A along the normal and the friction directions, on B against them.
inline bf::Vec3 impulseOnB(const btManifoldPoint& cp) {
  return -(static_cast<double>(cp.m_appliedImpulse) * toEigen(cp.m_normalWorldOnB) +
           static_cast<double>(cp.m_appliedImpulseLateral1) * toEigen(cp.m_lateralFrictionDir1) +
           static_cast<double>(cp.m_appliedImpulseLateral2) * toEigen(cp.m_lateralFrictionDir2));
}
// A collision object as kept from one tick to the next: its address and its broadphase proxy's
// unique id (an object the game deletes and another made at its address differ).
using ObjectKey = std::pair<const btCollisionObject*, int>;
inline ObjectKey objectKey(const btCollisionObject& object) {
  const btBroadphaseProxy* proxy = object.getBroadphaseHandle();
  return {&object, proxy != nullptr ? proxy->m_uniqueId : -1};
}

BF_BULLET_END
