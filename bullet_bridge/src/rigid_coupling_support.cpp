// What holds a rigid body up while the coupling moves it: its Bullet contacts with static and
// kinematic bodies (ContactDef::supportDamping).
//
// The coupling moves a rigid body under the FEM's contact forces before Bullet's solver sees
// its other contacts. A small box under an FEM plate was driven into the ground by the plate's
// weight every tick, Bullet pushed it back, and the plate sank through it (or squirted it out
// spinning); the implicit coupling, which solves the box into the FEM's system, showed the FEM a
// box free to give way. Each contact point of the box with the ground becomes a stiff damper on
// the point's velocity relative to the ground, solved with the box's own update: it may only
// push, and along the surface only up to the contact's friction times its push.
#include <algorithm>

#include <BulletCollision/BroadphaseCollision/btDispatcher.h>
#include <BulletCollision/NarrowPhaseCollision/btPersistentManifold.h>
#include <BulletDynamics/Dynamics/btDiscreteDynamicsWorld.h>
#include <BulletDynamics/Dynamics/btRigidBody.h>
#include <Eigen/LU>

#include "bullet_math.h"
#include "rigid_coupling.h"

BF_BULLET_BEGIN

using bf::Vec3;

void RigidCoupling::gatherSupports() {
  foundSupports_.clear();
  foundProxy_.clear();
  // (The world's manifolds are walked only when some dynamic rigid body is near a fracture body.)
  const bool any = std::any_of(proxies_.begin(), proxies_.end(), [](const Proxy& p) { return p.dynamic; });
  if (any && def_.contact.supportDamping > 0.0) {
    btDispatcher* dispatcher = world_.getDispatcher();
    for (int m = 0; m < dispatcher->getNumManifolds(); ++m) {
      const btPersistentManifold* mf = dispatcher->getManifoldByIndexInternal(m);
      for (int side = 0; side < 2; ++side) {
        const btCollisionObject* self = side == 0 ? mf->getBody0() : mf->getBody1();
        const btCollisionObject* other = side == 0 ? mf->getBody1() : mf->getBody0();
        if (!other->isStaticOrKinematicObject() || !other->hasContactResponse()) continue;
        const auto it = proxyIndex_.find(self);
        if (it == proxyIndex_.end() || !proxies_[static_cast<std::size_t>(it->second)].dynamic) continue;
        const Proxy& p = proxies_[static_cast<std::size_t>(it->second)];
        const btRigidBody* otherBody = btRigidBody::upcast(other);
        for (int i = 0; i < mf->getNumContacts(); ++i) {
          const btManifoldPoint& pt = mf->getContactPoint(i);
          if (!(pt.getDistance() < def_.contact.margin)) continue;
          Support s;
          s.local = toEigen(side == 0 ? pt.m_localPointA : pt.m_localPointB);
          s.normal = (side == 0 ? 1.0 : -1.0) * toEigen(pt.m_normalWorldOnB);
          if (otherBody != nullptr)
            s.vOther = toEigen(otherBody->getVelocityInLocalPoint(
                toBullet(Vec3(p.r * s.local)) + toBullet(p.x) - otherBody->getCenterOfMassPosition()));
          s.mu = pt.m_combinedFriction;
          foundSupports_.push_back(s);
          foundProxy_.push_back(it->second);
        }
      }
    }
  }
  // Contiguous per proxy, each proxy's in the manifolds' order (Bullet's, deterministic).
  groupByKey(foundSupports_.size(), proxies_.size(), [&](std::size_t k) { return foundProxy_[k]; }, supportBegin_,
             foundOrder_, groupNext_);
  supports_.resize(foundSupports_.size());
  for (std::size_t k = 0; k < supports_.size(); ++k)
    supports_[k] = foundSupports_[static_cast<std::size_t>(foundOrder_[k])];
}

RigidCoupling::Mat66 RigidCoupling::inverseMassMatrix(const Proxy& p) {
  Mat66 minv = Mat66::Zero();
  minv.topLeftCorner<3, 3>() = p.invMass * bf::Mat3::Identity();
  minv.bottomRightCorner<3, 3>() = p.r * p.invInertiaLocal.asDiagonal() * p.r.transpose();
  return minv;
}

RigidCoupling::Vec6 RigidCoupling::gravityChange(const Proxy& p, double h) {
  Vec6 g = Vec6::Zero();
  g.head<3>() = h * p.gravity;
  return g;
}

void RigidCoupling::addSupports(std::size_t pi, double h, Mat66& hs, Vec6& r) const {
  const Proxy& p = proxies_[pi];
  for (int k = supportBegin_[pi]; k < supportBegin_[pi + 1]; ++k) {
    const Support& s = supports_[static_cast<std::size_t>(k)];
    if (!s.active) continue;
    const Vec3 arm = p.r * s.local;
    const Mat36 j = pointMap(arm);
    const bf::Mat3 d = supportDamper(s, p, h);
    hs.noalias() += h * (j.transpose() * d * j);
    r.noalias() += h * (j.transpose() * (d * (s.vOther - (p.v + p.w.cross(arm)))));
  }
}

Vec3 RigidCoupling::supportForce(const Support& s, const Proxy& p, const Vec6& dv, double h) const {
  const Vec3 arm = p.r * s.local;
  return supportDamper(s, p, h) * (s.vOther - (p.v + p.w.cross(arm) + pointMap(arm) * dv));
}

bf::Mat3 RigidCoupling::supportDamper(const Support& s, const Proxy& p, double h) const {
  // Stiff beside the body's own inertia over the substep: supportDamping times its effective
  // mass there per substep (the point's velocity change it allows is that fraction of what the
  // load alone would give).
  const double b = def_.contact.supportDamping / (h * inverseMassAt(p, p.r * s.local, s.normal));
  const bf::Mat3 nn = s.normal * s.normal.transpose();
  return b * nn + (s.tangent * b) * (bf::Mat3::Identity() - nn);
}

RigidCoupling::Vec6 RigidCoupling::supportedChange(std::size_t pi, const Vec6& load, double h) {
  const Proxy& p = proxies_[pi];
  const Mat66 minv = inverseMassMatrix(p);
  const Vec6 grav = gravityChange(p, h);
  const auto first = supports_.begin() + supportBegin_[pi], last = supports_.begin() + supportBegin_[pi + 1];
  for (auto s = first; s != last; ++s) {
    s->active = true;
    s->tangent = 1.0;
  }
  Vec6 dv = Vec6::Zero();
  // Each round only drops supports or softens their tangential dampers: a few settle it.
  for (int round = 0; round < 8; ++round) {
    Mat66 hs = Mat66::Zero();
    Vec6 r = h * load;
    addSupports(pi, h, hs, r);
    // (I + M^-1 hs)^-1 M^-1: also for a body with an infinite inertia.
    dv = Eigen::PartialPivLU<Mat66>(Mat66::Identity() + minv * hs).solve(minv * r + grav);
    bool changed = false;
    for (auto s = first; s != last; ++s) {
      if (!s->active) continue;
      const Vec3 f = supportForce(*s, p, dv, h);
      const double fn = f.dot(s->normal);
      if (!(fn > 0.0)) {  // it would pull
        s->active = false;
        changed = true;
        continue;
      }
      const double ft = (f - fn * s->normal).norm();
      if (ft > 1.01 * s->mu * fn) {
        s->tangent *= s->mu * fn / ft;
        changed = true;
      }
    }
    if (!changed) break;
  }
  return dv;
}

RigidCoupling::Vec6 RigidCoupling::supportWrench(std::size_t pi, const Vec6& dv, double h) const {
  const Proxy& p = proxies_[pi];
  Vec6 w = Vec6::Zero();
  for (int k = supportBegin_[pi]; k < supportBegin_[pi + 1]; ++k) {
    const Support& s = supports_[static_cast<std::size_t>(k)];
    if (!s.active) continue;
    const Vec3 f = supportForce(s, p, dv, h);
    w.head<3>() += f;
    w.tail<3>() += (p.r * s.local).cross(f);
  }
  return w;
}

BF_BULLET_END
