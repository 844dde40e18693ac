// What holds a rigid body up while the coupling moves it: its Bullet contacts with static and
// kinematic bodies (ContactDef::supportDamping); and what presses on it: its Bullet contacts
// with dynamic bodies the coupling does not move (Proxy::stacked).
//
// The coupling moves a rigid body under the FEM's contact forces before Bullet's solver sees
// its other contacts. A small box under an FEM plate was driven into the ground by the plate's
// weight every tick, Bullet pushed it back, and the plate sank through it (or squirted it out
// spinning); the implicit coupling, which solves the box into the FEM's system, showed the FEM a
// box free to give way. Each contact point of the box with the ground becomes a stiff damper on
// the point's velocity relative to the ground, solved with the box's own update: it may only
// push, and along the surface only up to the contact's friction times its push.
#include <algorithm>
#include <functional>

#include <BulletCollision/BroadphaseCollision/btDispatcher.h>
#include <BulletCollision/CollisionShapes/btEmptyShape.h>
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
  if (any) {
    btDispatcher* dispatcher = world_.getDispatcher();
    for (int m = 0; m < dispatcher->getNumManifolds(); ++m) {
      const btPersistentManifold* mf = dispatcher->getManifoldByIndexInternal(m);
      for (int side = 0; side < 2; ++side) {
        const btCollisionObject* self = side == 0 ? mf->getBody0() : mf->getBody1();
        const btCollisionObject* other = side == 0 ? mf->getBody1() : mf->getBody0();
        if (!other->hasContactResponse()) continue;
        const auto it = proxyIndex_.find(self);
        if (it == proxyIndex_.end() || !proxies_[static_cast<std::size_t>(it->second)].dynamic) continue;
        Proxy& p = proxies_[static_cast<std::size_t>(it->second)];
        if (!other->isStaticOrKinematicObject()) {
          // A body the coupling moves too is held by its own contacts; one it does not (on this
          // one, touching no fracture body) presses this one into the FEM in Bullet's solver,
          // after the coupling (gatherPassengers, supportStacked). (Any manifold: Bullet makes
          // one when the bounds meet, a tick or more before the contact.)
          const auto o = proxyIndex_.find(other);
          if (o == proxyIndex_.end() || !proxies_[static_cast<std::size_t>(o->second)].dynamic) p.stacked = true;
          continue;
        }
        if (!(def_.contact.supportDamping > 0.0)) continue;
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
  minv.topLeftCorner<3, 3>() = p.invMass * (bf::Mat3::Identity() - p.carriedShare * p.up * p.up.transpose());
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
  addRiders(pi, h, hs, r);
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
  resetRiders(pi);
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
    if (decideRiders(pi, dv, h)) changed = true;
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

void RigidCoupling::noteStacked(const Proxy& p, int proxy, const Vec3& arm, const Vec3& normal, const NodeSet& at) {
  if (p.stacked) stackContacts_.push_back({proxy, arm, normal, at});
}

void RigidCoupling::supportStacked(double dt) {
  // The coupling moved each rigid body before Bullet's solver sees its other contacts, and
  // Bullet's solver does not see the fracture bodies: what rests on a rigid body the FEM holds
  // up pushes it into the FEM there. gatherPassengers has the coupling carry their weight; what
  // it does not (a landing, a tick the body's corners are just out of the slab) would still
  // push it in. So each of its contacts with the FEM becomes a contact with a static stand-in
  // that lets the point go as far into the FEM as the coupling moves it and no further. What a
  // stand-in takes the FEM carries over the next tick, on the nodes under it (addStackLoads):
  // momentum reaches the FEM a tick late, all of it. (As a load on the rigid body instead, it
  // drove the body into the slab in a tick its corners were just out and had no contact.)
  if (stackPoints_.empty() && stackContacts_.empty()) return;
  if (!standIn_) {
    standInShape_ = std::make_unique<btEmptyShape>();
    standIn_ = std::make_unique<btCollisionObject>();  // static (Bullet's default flags)
    standIn_->setCollisionShape(standInShape_.get());
  }
  btDispatcher* dispatcher = world_.getDispatcher();
  std::vector<ObjectKey>& used = stackUsed_;
  used.clear();
  for (std::size_t pi = 0; pi < proxies_.size(); ++pi) {
    const Proxy& p = proxies_[pi];
    if (!p.stacked || !p.dynamic) continue;
    const ObjectKey key = objectKey(*p.object);
    // This substep's contacts, at the coupling's end state; else the last ones, while the
    // body is within the margin of them (their gap along the normal, m).
    stackScratch_.clear();
    for (const StackContact& c : stackContacts_)
      if (c.proxy == static_cast<int>(pi)) stackScratch_.push_back({p.r.transpose() * c.arm, p.x + c.arm, c.normal, c.at});
    std::vector<StackPoint>& points = stackPoints_[key];
    used.push_back(key);
    // The last points where this substep has none near (a corner of a rocking box just out of
    // the slab), while within the margin: without them the box turned about the edge still in
    // contact and dug the other into the slab, a millimetre in a tick.
    const std::size_t fresh = stackScratch_.size();
    for (const StackPoint& old : points) {
      // Not where the FEM under it has left as a shard: nothing would take its load.
      if (std::any_of(old.at.nodes.begin(), old.at.nodes.begin() + old.at.count, [](std::int32_t n) { return n < 0; }))
        continue;
      bool near = false;
      for (std::size_t k = 0; k < fresh && !near; ++k)
        near = (stackScratch_[k].local - old.local).norm() < def_.contact.margin;
      if (!near && (p.x + p.r * old.local - old.world).dot(old.normal) < def_.contact.margin) stackScratch_.push_back(old);
    }
    points.swap(stackScratch_);
    const btTransform& t = p.object->getWorldTransform();
    const Vec3 v = velocityAfterSolver(p, dt);
    const Vec3 w = toEigen(p.body->getAngularVelocity());
    btPersistentManifold* manifold = nullptr;
    for (std::size_t k = 0; k < points.size(); ++k) {
      const StackPoint& sp = points[k];
      const double gap = k < fresh ? 0.0 : (p.x + p.r * sp.local - sp.world).dot(sp.normal);
      if (manifold == nullptr) {
        manifold = dispatcher->getNewManifold(p.object, standIn_.get());
        standIns_.push_back({manifold, p.object, key});
      }
      // Bullet moves the point from where the coupling started it, gap + approach dt above the
      // contact, by its velocity times dt: as far as the coupling's end state and no further.
      const btVector3 at = t * toBullet(sp.local);
      const double approach = -(v + w.cross(toEigen(t.getBasis()) * sp.local)).dot(sp.normal);
      btManifoldPoint cp(toBullet(sp.local), at, toBullet(sp.normal), btScalar(gap + approach * dt));
      cp.m_positionWorldOnA = at;
      cp.m_positionWorldOnB = at;
      // With the contact's friction: what rests on the body does not slide it over the FEM in
      // Bullet's solver either (frictionless, a box under a box wobbled sideways at 1-2 cm/s).
      cp.m_combinedFriction = btScalar(sp.at.body->def().friction * static_cast<double>(p.object->getFriction()));
      cp.m_combinedRestitution = 0;
      cp.m_index1 = static_cast<int>(k);  // its point, for endTick
      manifold->addManifoldPoint(cp, true);
    }
  }
  // Bodies no longer stacked (or gone) keep no points.
  std::sort(used.begin(), used.end());
  for (auto it = stackPoints_.begin(); it != stackPoints_.end();)
    it = std::binary_search(used.begin(), used.end(), it->first) ? std::next(it) : stackPoints_.erase(it);
}

void RigidCoupling::endTick() {
  nodeLoads_.clear();
  if (standIns_.empty()) return;
  btDispatcher* dispatcher = world_.getDispatcher();
  for (const StandIn& s : standIns_) {
    const auto found = stackPoints_.find(s.key);
    for (int i = 0; i < s.manifold->getNumContacts() && found != stackPoints_.end(); ++i) {
      const btManifoldPoint& cp = s.manifold->getContactPoint(i);
      // The rigid body pressed on the stand-in with the opposite of its push and friction: the
      // FEM's load. (Friction too where the push ended at zero: Bullet's solver keeps a
      // friction row's impulse from the iterations where the push was positive. Taken only
      // with a push, a shattering slab in zero gravity lost 0.13 % of its momentum.)
      const Vec3 j = impulseOnB(cp);
      if (j.isZero(0.0)) continue;
      if (cp.m_index1 < 0 || static_cast<std::size_t>(cp.m_index1) >= found->second.size()) continue;
      const StackPoint& sp = found->second[static_cast<std::size_t>(cp.m_index1)];
      for (int n = 0; n < sp.at.count; ++n)
        nodeLoads_.push_back({sp.at.body, sp.at.nodes[static_cast<std::size_t>(n)], sp.at.weights[n] * j});
    }
    dispatcher->releaseManifold(s.manifold);
  }
  standIns_.clear();
}

void RigidCoupling::addStackLoads(std::size_t bi) {
  if (nodeLoads_.empty() || !(tick_ > 0.0)) return;
  bf::FemBody& fem = bodies_[bi]->fem();
  if (fem.isSleeping()) return;
  for (const NodeLoad& l : nodeLoads_) {
    if (l.body != bodies_[bi] || l.node < 0 || l.node >= fem.nodeCount()) continue;
    fem.externalForces().col(l.node) += l.impulse / tick_;
    hadForces_[bi] = 1;
  }
}

void RigidCoupling::handOverLoads(FractureBody* body, const std::vector<std::uint8_t>& leavingPiece) {
  if (std::none_of(nodeLoads_.begin(), nodeLoads_.end(), [&](const NodeLoad& l) { return l.body == body; })) return;
  bf::FemBody& fem = body->fem();
  std::vector<std::uint8_t>& leaving = leavingScratch_;
  leaving.assign(static_cast<std::size_t>(fem.nodeCount()), 0);
  const std::vector<std::int32_t>& piece = fem.pieceOf();
  const std::vector<bf::Tet>& tets = fem.rest().tets;
  for (std::size_t e = 0; e < tets.size() && e < piece.size(); ++e) {
    const auto p = static_cast<std::size_t>(piece[e]);
    if (p < leavingPiece.size() && leavingPiece[p])
      for (const std::int32_t n : tets[e]) leaving[static_cast<std::size_t>(n)] = 1;
  }
  bf::Points* v = nullptr;  // taken only where a load is handed over (taking it wakes the body)
  for (NodeLoad& l : nodeLoads_) {
    if (l.body != body || l.node < 0 || l.node >= fem.nodeCount() || !leaving[static_cast<std::size_t>(l.node)]) continue;
    if (v == nullptr) v = &fem.velocities();
    const double m = fem.nodes().mass[l.node];
    if (m > 0.0) v->col(l.node) += l.impulse / m;
    l.node = -1;  // handed over (remapNodes drops it)
  }
}

void RigidCoupling::gatherPassengers() {
  rests_.clear();
  indexRests();  // (empty, for the returns before the rests are gathered)
  riders_.clear();
  riderContacts_.clear();
  riderBegin_.clear();
  const bool any = std::any_of(proxies_.begin(), proxies_.end(), [](const Proxy& p) { return p.stacked; });
  const Vec3 g = toEigen(world_.getGravity());
  if (!any || !(g.norm() > 0.0)) return;
  const Vec3 up = -g.normalized();
  // Resting: a contact point within the margin whose normal is within 60 degrees of up.
  btDispatcher* dispatcher = world_.getDispatcher();
  for (int m = 0; m < dispatcher->getNumManifolds(); ++m) {
    const btPersistentManifold* mf = dispatcher->getManifoldByIndexInternal(m);
    const btCollisionObject* a = mf->getBody0();
    const btCollisionObject* b = mf->getBody1();
    if (!a->hasContactResponse() || !b->hasContactResponse()) continue;
    const std::size_t before = rests_.size();
    for (int i = 0; i < mf->getNumContacts(); ++i) {
      const btManifoldPoint& pt = mf->getContactPoint(i);
      if (!(pt.getDistance() < def_.contact.margin)) continue;
      const double along = toEigen(pt.m_normalWorldOnB).dot(up);  // from b towards a
      const btCollisionObject* upper = along > 0.5 ? a : along < -0.5 ? b : nullptr;
      if (upper == nullptr) continue;
      const btRigidBody* rb = btRigidBody::upcast(upper);
      if (rb == nullptr || upper->isStaticOrKinematicObject() || !(rb->getInvMass() > 0)) break;
      rests_.push_back({upper, upper == a ? b : a, false, static_cast<double>(pt.m_combinedFriction)});
      break;
    }
    if (rests_.size() == before) continue;
    // Touching: some point of the manifold stays within a hundredth of the margin of contact
    // over the tick at the bodies' relative velocity along up (a body lifting off, or one
    // just above, is not carried).
    Rest& rest = rests_.back();
    const btRigidBody* ub = btRigidBody::upcast(rest.upper);
    const btRigidBody* lb = btRigidBody::upcast(rest.lower);
    double apart = toEigen(ub->getLinearVelocity()).dot(up);
    if (lb != nullptr) apart -= toEigen(lb->getLinearVelocity()).dot(up);
    for (int i = 0; i < mf->getNumContacts() && !rest.touching; ++i)
      rest.touching = mf->getContactPoint(i).getDistance() + tick_ * apart < 0.01 * def_.contact.margin;
  }
  if (rests_.empty()) return;
  indexRests();
  gatherRiders();
  for (Proxy& p : proxies_) {
    if (!p.stacked || !(p.invMass > 0.0)) continue;
    double carried = 0.0;
    forRestsOn(p.object, [&](const Rest& rest) {
      if (carries(p, rest)) carried += supportedMass(rest.upper, 0) / supportCount(rest.upper);
    });
    if (!(carried > 0.0)) continue;
    // Their weight moves with it: their mass is added along up only. (Added in every direction,
    // the coupling's friction stopped both sideways through the lower body alone, and Bullet's
    // friction between them passed it on late: a box carrying a box shook to and fro at
    // 5 cm/s. With their inertia too, it rocked at up to 5 rad/s.)
    p.up = up;
    p.carriedShare = carried / (1.0 / p.invMass + carried);
  }
}

bool RigidCoupling::carries(const Proxy& p, const Rest& rest) const {
  if (rest.lower != p.object || rest.rider) return false;
  // A body the coupling moves too is held by its own contacts.
  const auto o = proxyIndex_.find(rest.upper);
  return o == proxyIndex_.end() || !proxies_[static_cast<std::size_t>(o->second)].dynamic;
}

double RigidCoupling::supportedMass(const btCollisionObject* body, int depth) const {
  // Its own mass and its share of what rests on it, a few bodies up.
  double m = 1.0 / static_cast<double>(btRigidBody::upcast(body)->getInvMass());
  if (depth >= 4) return m;
  forRestsOn(body, [&](const Rest& rest) {
    if (rest.upper != body) m += supportedMass(rest.upper, depth + 1) / supportCount(rest.upper);
  });
  return m;
}

Vec3 RigidCoupling::shareCarried(const Proxy& p, double along, double dt) {
  // The impulse per kilogram along up as the coupling moved them all: carriedShare is their
  // mass over the stack's, so the stack's mass is the proxy's over 1 - carriedShare.
  const double perMass = along * (p.invMass * (1.0 - p.carriedShare));
  Vec3 taken = Vec3::Zero();
  forRestsOn(p.object, [&](const Rest& rest) {
    if (!rest.touching || !carries(p, rest)) return;
    const Carried c = giveCarried(p, rest, 1.0 / p.invMass, perMass, 1.0 / supportCount(rest.upper), dt, 0);
    taken += c.normal * p.up + c.friction;
  });
  return taken;
}

RigidCoupling::Carried RigidCoupling::giveCarried(const Proxy& p, const Rest& rest, double belowMass, double perMass,
                                                  double weight, double dt, int depth) {
  // As supportedMass counts it: its own mass, and what rests on it, a few bodies up. Along up
  // only as much as a contact would push: up to the coupling's end velocity there (a body
  // moving up off it, pushed out of an overlap by Bullet, is not thrown; one landing gets its
  // share, and Bullet's contact the rest). Bullet's contact under it then carries next to
  // nothing, and so its friction could hold nothing: the friction that share allows is
  // applied here too, towards the stack's motion (with the pair's reduced mass), and the body
  // below takes the opposite.
  btRigidBody* rb = const_cast<btRigidBody*>(btRigidBody::upcast(rest.upper));
  const double m = 1.0 / static_cast<double>(rb->getInvMass());
  const Vec3 at = toEigen(rb->getCenterOfMassPosition());
  const Vec3 target = p.v + p.w.cross(at - p.x);  // the stack's velocity there
  const Vec3 free = toEigen(rb->getLinearVelocity()) + dt * toEigen(rb->getGravity());
  Carried out;
  out.normal = std::min(weight * m * perMass, std::max(0.0, m * p.up.dot(target - free)));
  rb->applyCentralImpulse(toBullet(Vec3(out.normal * p.up)));
  // What rests on it first: their friction pushes it too, and their share presses it on the
  // body below (the friction there is limited by all of it).
  if (depth < 4)
    forRestsOn(rest.upper, [&](const Rest& on) {
      if (on.upper == rest.upper || !on.touching) return;
      const Carried c = giveCarried(p, on, m, perMass, weight / supportCount(on.upper), dt, depth + 1);
      out.normal += c.normal;
      rb->applyCentralImpulse(toBullet(Vec3(-c.friction)));
    });
  const Vec3 slip = (bf::Mat3::Identity() - p.up * p.up.transpose()) * (toEigen(rb->getLinearVelocity()) - target);
  out.friction = -(m * belowMass / (m + belowMass)) * slip;
  const double limit = rest.friction * out.normal;
  if (out.friction.norm() > limit) out.friction *= limit / out.friction.norm();
  rb->applyCentralImpulse(toBullet(out.friction));
  return out;
}

int RigidCoupling::supportCount(const btCollisionObject* body) const {
  const int id = restBodyId(body);
  return std::max(1, id < 0 ? 0 : restsUnder_[static_cast<std::size_t>(id)]);
}

void RigidCoupling::indexRests() {
  restBodies_.clear();
  for (const Rest& r : rests_) {
    restBodies_.push_back(r.upper);
    restBodies_.push_back(r.lower);
  }
  std::sort(restBodies_.begin(), restBodies_.end(), std::less<const btCollisionObject*>());
  restBodies_.erase(std::unique(restBodies_.begin(), restBodies_.end()), restBodies_.end());
  restsUnder_.assign(restBodies_.size(), 0);
  for (const Rest& r : rests_) ++restsUnder_[static_cast<std::size_t>(restBodyId(r.upper))];
  groupByKey(rests_.size(), restBodies_.size(), [&](std::size_t i) { return restBodyId(rests_[i].lower); }, restsOnBegin_,
             restsOn_, groupNext_);
}

int RigidCoupling::restBodyId(const btCollisionObject* body) const {
  const auto it = std::lower_bound(restBodies_.begin(), restBodies_.end(), body, std::less<const btCollisionObject*>());
  return it != restBodies_.end() && *it == body ? static_cast<int>(it - restBodies_.begin()) : -1;
}

BF_BULLET_END
