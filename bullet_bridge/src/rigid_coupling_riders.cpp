// Riders: dynamic bodies resting on a rigid body the coupling moves, eliminated into its step
// (RigidCoupling::Rider). A rider's contacts with its proxy are stiff dampers on the points'
// relative velocity, as the supports are towards static bodies; over a substep of h the rider's
// backward-Euler step is
//     S du = e + C dv,   S = M + h sum Ju^T D Ju,   C = h sum Ju^T D Jp,
//     e = h M (g, 0) + h sum Ju^T D (Jp V - Ju U),
// (V, U the proxy's and the rider's start velocities, Jp, Ju their maps to a contact point's
// velocity, D the point's damper), and the proxy feels
//     P = h sum Jp^T D (Ju (U + du) - Jp (V + dv)) = (f0 + C^T S^-1 e) - (B - C^T S^-1 C) dv
// with B = h sum Jp^T D Jp and f0 = h sum Jp^T D (Ju U - Jp V): its supports' hs and r gain
// B - C^T S^-1 C and f0 + C^T S^-1 e. With stiff dampers this is the stack's whole inertia; the
// forces are equal and opposite, so momentum is exchanged exactly. A contact's gap g (RiderContact)
// makes its damper act on the relative velocity plus g / tick along the normal. The explicit
// integrator only (gatherRiders).
#include <algorithm>

#include <BulletCollision/BroadphaseCollision/btDispatcher.h>
#include <BulletCollision/NarrowPhaseCollision/btPersistentManifold.h>
#include <BulletDynamics/Dynamics/btDiscreteDynamicsWorld.h>
#include <BulletDynamics/Dynamics/btRigidBody.h>

#include "bullet_math.h"
#include "rigid_coupling.h"

BF_BULLET_BEGIN

using bf::Vec3;

namespace {

// 1 / (a body's effective mass at `arm` along n), its inverse inertia diagonal in frame r.
double inverseMassAlong(double invMass, const Vec3& invInertiaLocal, const bf::Mat3& r, const Vec3& arm, const Vec3& n) {
  const Vec3 a = r.transpose() * arm.cross(n);
  return invMass + a.dot(invInertiaLocal.cwiseProduct(a));
}

}  // namespace

void RigidCoupling::gatherRiders() {
  riders_.clear();
  riderContacts_.clear();
  riderFound_.clear();
  riderFoundProxy_.clear();
  // Explicit only. Implicit at one 1/60 s substep a tick, riders made a 0.5 kg box carrying
  // another rock and throw it off, where the passengers' mass along up (gatherPassengers)
  // holds up to 2 kg; the cause was not found (README, "Session 33").
  if (!implicitMode()) {
    // One walk over the world's manifolds for all proxies.
    btDispatcher* dispatcher = world_.getDispatcher();
    for (int m = 0; m < dispatcher->getNumManifolds(); ++m) {
      const btPersistentManifold* mf = dispatcher->getManifoldByIndexInternal(m);
      for (int side = 0; side < 2; ++side) {
        const bool proxyIsB = side == 1;
        const btCollisionObject* self = proxyIsB ? mf->getBody1() : mf->getBody0();
        const btCollisionObject* other = proxyIsB ? mf->getBody0() : mf->getBody1();
        const auto it = proxyIndex_.find(self);
        if (it == proxyIndex_.end()) continue;
        const Proxy& p = proxies_[static_cast<std::size_t>(it->second)];
        if (!p.stacked || !p.dynamic || p.body == nullptr || !(p.invMass > 0.0)) continue;
        // Resting on this body alone (gatherPassengers' rests), touching no fracture body.
        std::size_t restAt = rests_.size();  // its first rest on this body
        forRestIndicesOn(p.object, [&](std::size_t i) {
          if (restAt == rests_.size() && rests_[i].upper == other) restAt = i;
        });
        if (restAt == rests_.size()) continue;
        Rest* rest = &rests_[restAt];
        if (!rest->touching || supportCount(other) != 1) continue;
        // Nothing resting on it in turn: such a column is carried by its mass along up instead
        // (a 2 kg box on a rider of a 0.5 kg one was carried by neither, and the lowest box
        // walked 8 mm, against 1.5 mm so).
        bool carriesMore = false;
        forRestsOn(other, [&](const Rest&) { carriesMore = true; });
        if (carriesMore) continue;
        if (proxyIndex_.find(other) != proxyIndex_.end()) continue;
        btRigidBody* body = const_cast<btRigidBody*>(btRigidBody::upcast(other));
        if (body == nullptr || !body->isActive() || !(body->getInvMass() > 0) ||
            body->getLinearFactor() != btVector3(1, 1, 1) || body->getAngularFactor() != btVector3(1, 1, 1))
          continue;
        const Vec3 inertia = toEigen(body->getInvInertiaDiagLocal());
        if (!(inertia.minCoeff() > 0.0)) continue;
        Rider q;
        q.body = body;
        q.invMass = body->getInvMass();
        q.invInertiaLocal = inertia;
        const btTransform& t = body->getCenterOfMassTransform();
        q.x = toEigen(t.getOrigin());
        q.r = toEigen(t.getBasis());
        q.q = Eigen::Quaterniond(q.r).normalized();
        q.v = toEigen(body->getLinearVelocity());
        q.w = toEigen(body->getAngularVelocity());
        q.gravity = toEigen(body->getGravity());
        q.contactBegin = static_cast<int>(riderContacts_.size());
        for (int i = 0; i < mf->getNumContacts(); ++i) {
          const btManifoldPoint& pt = mf->getContactPoint(i);
          // Where the point is now: the manifold's distances are from the last collision pass,
          // a tick's motion ago.
          const Vec3 a = toEigen(mf->getBody0()->getWorldTransform() * pt.m_localPointA);
          const Vec3 b = toEigen(mf->getBody1()->getWorldTransform() * pt.m_localPointB);
          const double d = (a - b).dot(toEigen(pt.m_normalWorldOnB));
          if (!(d < def_.contact.margin)) continue;
          const Vec3 at = 0.5 * (a + b);
          RiderContact c;
          c.onProxy = p.r.transpose() * (at - p.x);
          c.onRider = q.r.transpose() * (at - q.x);
          c.normal = (proxyIsB ? 1.0 : -1.0) * toEigen(pt.m_normalWorldOnB);  // B towards A
          // Apart: closed over the tick. Inside: opened as Bullet's solver would open it (its
          // own pass over the contact then has nothing to do), by erp of the depth a tick.
          c.gap = d >= 0.0 ? d : static_cast<double>(world_.getSolverInfo().m_erp) * d;
          c.mu = pt.m_combinedFriction;
          riderContacts_.push_back(c);
        }
        q.contactEnd = static_cast<int>(riderContacts_.size());
        if (q.contactEnd == q.contactBegin) continue;
        rest->rider = true;
        riderFound_.push_back(q);
        riderFoundProxy_.push_back(it->second);
      }
    }
  }
  // Grouped by proxy, each proxy's in the manifolds' order (as a walk per proxy had them).
  groupByKey(riderFound_.size(), proxies_.size(), [&](std::size_t k) { return riderFoundProxy_[k]; }, riderBegin_,
             riderOrder_, groupNext_);
  riders_.reserve(riderFound_.size());
  for (const int k : riderOrder_) riders_.push_back(riderFound_[static_cast<std::size_t>(k)]);
}

bf::Mat3 RigidCoupling::riderDamper(const RiderContact& c, const Rider& q, const Proxy& p, double h) const {
  // As supportDamper, for the pair's reduced mass at the point.
  const Vec3 ap = p.r * c.onProxy, aq = q.r * c.onRider;
  const double inv = inverseMassAt(p, ap, c.normal) + inverseMassAlong(q.invMass, q.invInertiaLocal, q.r, aq, c.normal);
  const double b = def_.contact.supportDamping / (h * inv);
  const bf::Mat3 nn = c.normal * c.normal.transpose();
  return b * nn + (c.tangent * b) * (bf::Mat3::Identity() - nn);
}

const RigidCoupling::Rider::System& RigidCoupling::riderSystem(std::size_t k, double h) const {
  const Rider& q = riders_[k];
  Rider::System& sys = q.system;
  if (sys.cached && sys.h == h) return sys;
  Mat66& c = sys.c;
  Vec6& e = sys.e;
  const std::size_t pi = static_cast<std::size_t>(
      std::upper_bound(riderBegin_.begin(), riderBegin_.end(), static_cast<int>(k)) - riderBegin_.begin() - 1);
  const Proxy& p = proxies_[pi];
  Mat66 m = Mat66::Zero();
  m.topLeftCorner<3, 3>() = bf::Mat3::Identity() / q.invMass;
  m.bottomRightCorner<3, 3>() = q.r * q.invInertiaLocal.cwiseInverse().asDiagonal() * q.r.transpose();
  e = Vec6::Zero();
  e.head<3>() = (h / q.invMass) * q.gravity;
  c.setZero();
  for (int i = q.contactBegin; i < q.contactEnd; ++i) {
    const RiderContact& rc = riderContacts_[static_cast<std::size_t>(i)];
    if (!rc.active) continue;
    const Vec3 ap = p.r * rc.onProxy, aq = q.r * rc.onRider;
    const Mat36 jp = pointMap(ap), ju = pointMap(aq);
    const bf::Mat3 d = riderDamper(rc, q, p, h);
    m.noalias() += h * (ju.transpose() * d * ju);
    c.noalias() += h * (ju.transpose() * d * jp);
    e.noalias() += h * (ju.transpose() * (d * ((p.v + p.w.cross(ap)) - (q.v + q.w.cross(aq)) - (rc.gap / tick_) * rc.normal)));
  }
  sys.s.compute(m);
  sys.h = h;
  sys.cached = true;
  return sys;
}

void RigidCoupling::addRiders(std::size_t pi, double h, Mat66& hs, Vec6& r) const {
  if (!carriesRiders(pi)) return;
  const Proxy& p = proxies_[pi];
  for (int k = riderBegin_[pi]; k < riderBegin_[pi + 1]; ++k) {
    const Rider& q = riders_[static_cast<std::size_t>(k)];
    const Rider::System& sys = riderSystem(static_cast<std::size_t>(k), h);
    for (int i = q.contactBegin; i < q.contactEnd; ++i) {
      const RiderContact& rc = riderContacts_[static_cast<std::size_t>(i)];
      if (!rc.active) continue;
      const Vec3 ap = p.r * rc.onProxy, aq = q.r * rc.onRider;
      const Mat36 jp = pointMap(ap);
      const bf::Mat3 d = riderDamper(rc, q, p, h);
      hs.noalias() += h * (jp.transpose() * d * jp);
      r.noalias() += h * (jp.transpose() * (d * ((q.v + q.w.cross(aq)) - (p.v + p.w.cross(ap)) + (rc.gap / tick_) * rc.normal)));
    }
    hs.noalias() -= sys.c.transpose() * sys.s.solve(sys.c);
    r.noalias() += sys.c.transpose() * sys.s.solve(sys.e);
  }
}

RigidCoupling::Vec6 RigidCoupling::riderChange(std::size_t k, const Vec6& dv, double h) const {
  const Rider::System& sys = riderSystem(k, h);
  return sys.s.solve(sys.e + sys.c * dv);
}

Vec3 RigidCoupling::riderForce(const RiderContact& c, const Rider& q, const Proxy& p, const Vec6& du, const Vec6& dv,
                               double h) const {
  const Vec3 ap = p.r * c.onProxy, aq = q.r * c.onRider;
  // (A gap closes within the substep: the rider may approach by it before the damper pushes.)
  return riderDamper(c, q, p, h) *
         ((q.v + q.w.cross(aq) + pointMap(aq) * du) - (p.v + p.w.cross(ap) + pointMap(ap) * dv) + (c.gap / tick_) * c.normal);
}

void RigidCoupling::resetRiders(std::size_t pi) {
  if (!carriesRiders(pi)) return;
  for (int k = riderBegin_[pi]; k < riderBegin_[pi + 1]; ++k) {
    const Rider& q = riders_[static_cast<std::size_t>(k)];
    for (int i = q.contactBegin; i < q.contactEnd; ++i) {
      RiderContact& rc = riderContacts_[static_cast<std::size_t>(i)];
      if (!rc.active || rc.tangent != 1.0) q.system.cached = false;
      rc.active = true;
      rc.tangent = 1.0;
    }
  }
}

bool RigidCoupling::decideRiders(std::size_t pi, const Vec6& dv, double h) {
  if (!carriesRiders(pi)) return false;
  bool changed = false;
  const Proxy& p = proxies_[pi];
  for (int k = riderBegin_[pi]; k < riderBegin_[pi + 1]; ++k) {
    const Rider& q = riders_[static_cast<std::size_t>(k)];
    const Vec6 du = riderChange(static_cast<std::size_t>(k), dv, h);
    for (int i = q.contactBegin; i < q.contactEnd; ++i) {
      RiderContact& rc = riderContacts_[static_cast<std::size_t>(i)];
      if (!rc.active) continue;
      const Vec3 f = riderForce(rc, q, p, du, dv, h);
      const double fn = -f.dot(rc.normal);  // the rider pressing on the proxy
      if (!(fn > 0.0)) {
        rc.active = false;
        q.system.cached = false;
        changed = true;
        continue;
      }
      const double ft = (f + fn * rc.normal).norm();
      if (ft > 1.01 * rc.mu * fn) {
        rc.tangent *= rc.mu * fn / ft;
        q.system.cached = false;
        changed = true;
      }
    }
  }
  return changed;
}

RigidCoupling::Vec6 RigidCoupling::stepRiders(std::size_t pi, const Vec6& dv, double h) {
  Vec6 wrench = Vec6::Zero();
  if (!carriesRiders(pi)) return wrench;
  const Proxy& p = proxies_[pi];
  for (int k = riderBegin_[pi]; k < riderBegin_[pi + 1]; ++k) {
    Rider& q = riders_[static_cast<std::size_t>(k)];
    // The contacts' forces at the start state (the same ones the rider's step takes, so they
    // are equal and opposite), then the step.
    const Vec6 du = riderChange(static_cast<std::size_t>(k), dv, h);
    for (int i = q.contactBegin; i < q.contactEnd; ++i) {
      const RiderContact& rc = riderContacts_[static_cast<std::size_t>(i)];
      if (!rc.active) continue;
      const Vec3 f = riderForce(rc, q, p, du, dv, h);
      wrench.head<3>() += f;
      wrench.tail<3>() += (p.r * rc.onProxy).cross(f);
    }
    // The contacts' impulse: all but gravity's part, which Bullet applies itself.
    q.impulse += (du.head<3>() - h * q.gravity) / q.invMass;
    q.angular += q.r * q.invInertiaLocal.cwiseInverse().asDiagonal() * q.r.transpose() * du.tail<3>();
    moveRider(q, du, h);
  }
  return wrench;
}

void RigidCoupling::freeRiders(std::size_t pi, double h) {
  if (!carriesRiders(pi)) return;
  for (int k = riderBegin_[pi]; k < riderBegin_[pi + 1]; ++k) {
    Rider& q = riders_[static_cast<std::size_t>(k)];
    Vec6 du = Vec6::Zero();
    du.head<3>() = h * q.gravity;
    moveRider(q, du, h);
  }
}

void RigidCoupling::moveRider(Rider& q, const Vec6& du, double h) {
  q.system.cached = false;
  q.v += du.head<3>();
  q.w += du.tail<3>();
  q.x += h * q.v;
  const double angle = q.w.norm() * h;
  if (angle > 0.0) {
    q.q = (Eigen::Quaterniond(Eigen::AngleAxisd(angle, q.w.normalized())) * q.q).normalized();
    q.r = q.q.toRotationMatrix();
  }
}

BF_BULLET_END
