#include "resting_contact.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include <BulletCollision/BroadphaseCollision/btBroadphaseInterface.h>
#include <BulletCollision/BroadphaseCollision/btDispatcher.h>
#include <BulletCollision/NarrowPhaseCollision/btPersistentManifold.h>
#include <BulletDynamics/Dynamics/btDiscreteDynamicsWorld.h>
#include <BulletDynamics/Dynamics/btRigidBody.h>

#include "bullet_math.h"
#include "surface_shape.h"

BF_BULLET_BEGIN

using bf::Vec3;

namespace {

struct Collector : btBroadphaseAabbCallback {
  std::vector<const btCollisionObject*>* out = nullptr;
  bool process(const btBroadphaseProxy* proxy) override {
    out->push_back(static_cast<const btCollisionObject*>(proxy->m_clientObject));
    return true;
  }
};

// Normals within this cosine share a manifold (Bullet keeps four points per manifold, the
// deepest and the widest spread): a shard jammed between a crater's walls keeps a manifold per
// wall.
constexpr double kSameNormal = 0.95;
constexpr int kMaxManifoldsPerPair = 6;

double kineticEnergy(const btRigidBody& rb) {
  const Vec3 v = toEigen(rb.getLinearVelocity());
  double e = v.squaredNorm() / static_cast<double>(rb.getInvMass());
  const Vec3 wLocal = toEigen(rb.getWorldTransform().getBasis().transpose() * rb.getAngularVelocity());
  const Vec3 invI = toEigen(rb.getInvInertiaDiagLocal());
  for (int i = 0; i < 3; ++i)
    if (invI[i] > 0.0) e += wLocal[i] * wLocal[i] / invI[i];
  return 0.5 * e;
}

}  // namespace

RestingContact::RestingContact(btDiscreteDynamicsWorld& world, const FractureSystemDef& def)
    : world_(world), def_(def) {}

RestingContact::~RestingContact() { endTick(); }

int RestingContact::pointCount() const {
  int n = 0;
  for (const Made& m : manifolds_) n += m.manifold->getNumContacts();
  return n;
}

void RestingContact::endTick() {
  if (solving_) {
    solving_ = false;
    load();
  }
  btDispatcher* dispatcher = world_.getDispatcher();
  for (const Made& m : manifolds_) {
    // Each point's index in its pair is in m_index1: the solver's impulses go back to it.
    for (int i = 0; i < m.manifold->getNumContacts(); ++i) {
      const btManifoldPoint& cp = m.manifold->getContactPoint(i);
      Point& p = m.pair->points[static_cast<std::size_t>(cp.m_index1)];
      p.impulse = static_cast<double>(cp.m_appliedImpulse);
      p.lateral1 = static_cast<double>(cp.m_appliedImpulseLateral1);
      p.lateral2 = static_cast<double>(cp.m_appliedImpulseLateral2);
    }
    dispatcher->releaseManifold(m.manifold);
  }
  manifolds_.clear();
}

void RestingContact::load() {
  for (Held& h : held_) h.impulse = h.angular = Vec3::Zero();
  for (const Made& m : manifolds_) {
    Held* h = nullptr;
    for (Held& g : held_)
      if (g.body == m.body) h = &g;
    if (h == nullptr) continue;
    for (int i = 0; i < m.manifold->getNumContacts(); ++i) {
      const btManifoldPoint& cp = m.manifold->getContactPoint(i);
      const Vec3 j = impulseOnB(cp);  // the held body is B
      h->impulse += j;
      h->angular += (toEigen(cp.m_positionWorldOnB) - h->centre).cross(j);
    }
  }
  for (Held& h : held_) {
    ++h.solvedTicks;
    // In the tick it was held the FEM's contact forces still carried what rests on it (they
    // acted on the rigid bodies before the solver ran); from the next, Bullet's solver alone.
    if (h.solvedTicks == 1) continue;
    if (h.solvedTicks == 2) {
      h.baseImpulse = h.impulse;
      h.baseAngular = h.angular;
      continue;
    }
    // A change of load wakes the body when, acting on it free for one tick, it would give it
    // more kinetic energy than its sleep speed (the measure of the other rules): a box stacked
    // on one that rests on it, which touches only the box below.
    const Vec3 dp = h.impulse - h.baseImpulse, dl = h.angular - h.baseAngular;
    const double energy = 0.5 * (dp.squaredNorm() / h.mass + dl.dot(h.invInertia * dl));
    if (energy > h.wakeEnergy) h.loaded = true;
  }
}

void RestingContact::forget(const FractureBody* body) {
  endTick();
  for (std::size_t i = 0; i < held_.size(); ++i)
    if (held_[i].body == body) {
      release(held_[i], false);
      return;
    }
}

void RestingContact::release(Held& h, bool wakeFem) {
  btCollisionObject* object = h.body->collisionObject();
  object->setCollisionFlags(object->getCollisionFlags() | btCollisionObject::CF_NO_CONTACT_RESPONSE);
  object->forceActivationState(DISABLE_DEACTIVATION);
  h.body->heldByBullet_ = false;
  if (wakeFem) h.body->fem().wake();
  const auto at = held_.begin() + (&h - held_.data());
  held_.erase(at);
}

void RestingContact::hold(FractureBody& body) {
  Held h;
  h.body = &body;
  h.tree = std::make_unique<TetBroadphase>();
  h.tree->update(body.fem(), def_.contact.margin);
  h.faces.assign(body.fem().surface().size(), Face{});
  near(h, objects_);
  for (const btCollisionObject* o : objects_)
    if (!o->isStaticOrKinematicObject() && touches(h, *o, 0.0)) h.onset.push_back(objectKey(*o));
  std::sort(h.onset.begin(), h.onset.end());
  const double v = body.fem().sleepDef().speed;
  h.wakeEnergy = 0.5 * body.fem().totalMass() * v * v;
  {
    const bf::Points& x = body.fem().nodes().positions;
    const Eigen::VectorXd& mass = body.fem().nodes().mass;
    h.mass = mass.sum();
    h.centre = (x * mass) / h.mass;
    bf::Mat3 inertia = bf::Mat3::Zero();
    for (Eigen::Index i = 0; i < x.cols(); ++i) {
      const Vec3 r = x.col(i) - h.centre;
      inertia += mass[i] * (r.squaredNorm() * bf::Mat3::Identity() - r * r.transpose());
    }
    // Inverted on its eigenvalues, a zero one (all nodes on a line) left out.
    const Eigen::SelfAdjointEigenSolver<bf::Mat3> eig(inertia);
    const Vec3 ev = eig.eigenvalues();
    Vec3 inv = Vec3::Zero();
    for (int k = 0; k < 3; ++k)
      if (ev[k] > 1e-12 * ev.maxCoeff()) inv[k] = 1.0 / ev[k];
    h.invInertia = eig.eigenvectors() * inv.asDiagonal() * eig.eigenvectors().transpose();
  }
  btCollisionObject* object = body.collisionObject();
  // A static body in the solver: it answers contacts, and, asleep, wakes nothing it touches
  // (Bullet's islands wake every body a kinematic object touches unless it sleeps).
  object->setCollisionFlags(object->getCollisionFlags() & ~btCollisionObject::CF_NO_CONTACT_RESPONSE);
  object->forceActivationState(ISLAND_SLEEPING);
  body.heldByBullet_ = true;
  h.fresh = true;
  held_.push_back(std::move(h));
}

void RestingContact::near(const Held& h, std::vector<const btCollisionObject*>& out) {
  out.clear();
  const btCollisionObject* own = h.body->collisionObject();
  btVector3 lo, hi;
  own->getCollisionShape()->getAabb(own->getWorldTransform(), lo, hi);
  const btScalar m = static_cast<btScalar>(def_.contact.margin);
  const btVector3 grow(m, m, m);
  found_.clear();
  Collector collect;
  collect.out = &found_;
  world_.getBroadphase()->aabbTest(lo - grow, hi + grow, collect);
  for (const btCollisionObject* o : found_) {
    const btRigidBody* rb = btRigidBody::upcast(o);
    if (rb == nullptr || rb->isStaticObject() || !contactsFractureBody(own->getBroadphaseHandle(), *o)) continue;
    out.push_back(o);
  }
  // Deterministic order: the world's own.
  std::sort(out.begin(), out.end(), [](const btCollisionObject* a, const btCollisionObject* b) {
    return a->getWorldArrayIndex() < b->getWorldArrayIndex();
  });
}

bool RestingContact::touches(Held& h, const btCollisionObject& object, double reach) {
  btVector3 lo, hi;
  object.getCollisionShape()->getAabb(object.getWorldTransform(), lo, hi);
  const btScalar m = static_cast<btScalar>(def_.contact.margin + reach);
  const btVector3 grow(m, m, m);
  faces_.clear();
  nodes_.clear();
  h.tree->queryFacesAndNodes(toEigen(lo - grow), toEigen(hi + grow), faces_, nodes_);
  return !faces_.empty();
}

bool RestingContact::wakes(Held& h, const btCollisionObject& object, double dt) {
  const btRigidBody& rb = *btRigidBody::upcast(&object);
  if (!rb.isKinematicObject() && !rb.isActive()) return false;
  // How far it can come within this tick (a body more than the margin away now can be inside
  // the held body by the time Bullet's solver runs, with no contact point made for it).
  btVector3 centre;
  btScalar radius;
  object.getCollisionShape()->getBoundingSphere(centre, radius);
  const double reach = (static_cast<double>(rb.getLinearVelocity().length()) +
                        static_cast<double>(rb.getAngularVelocity().length() * radius)) * dt +
                       static_cast<double>(rb.getGravity().length()) * dt * dt;
  if (rb.isKinematicObject())
    return (!rb.getLinearVelocity().isZero() || !rb.getAngularVelocity().isZero()) && touches(h, object, reach);
  if (!std::binary_search(h.onset.begin(), h.onset.end(), objectKey(object))) return touches(h, object, reach);  // a newcomer
  // One that touched it when it fell asleep: by the energy of its motion where it touches.
  const auto pair = h.pairs.find(objectKey(object));
  if (pair != h.pairs.end() && !pair->second.points.empty())
    return contactEnergy(object, pair->second, false) > h.wakeEnergy;
  return kineticEnergy(rb) > h.wakeEnergy && touches(h, object, reach);
}

double RestingContact::contactEnergy(const btCollisionObject& object, const Pair& pair, bool forces) const {
  // At each contact point, the point's velocity into the body or along it (not away from it),
  // and the body's effective mass in that direction there: 1/2 m_eff u^2. A box sliding over
  // the body has it, and so has one coming down on it; a ball rocking in a crater rolls to and
  // fro at 2 cm/s with its contact points at rest, which loads the body no more than resting.
  const btRigidBody& rb = *btRigidBody::upcast(&object);
  const btTransform& t = object.getWorldTransform();
  const bf::Mat3 r = toEigen(t.getBasis());
  const bf::Mat3 invInertia = r * toEigen(rb.getInvInertiaDiagLocal()).asDiagonal() * r.transpose();
  const double invMass = static_cast<double>(rb.getInvMass());
  Vec3 v = toEigen(rb.getLinearVelocity()), w = toEigen(rb.getAngularVelocity());
  if (forces) {
    v += tick_ * invMass * toEigen(rb.getTotalForce()).cwiseProduct(toEigen(rb.getLinearFactor()));
    w += tick_ * invInertia * toEigen(rb.getTotalTorque());
  }
  double energy = 0.0;
  for (const Point& p : pair.points) {
    const Vec3 arm = r * p.localA;
    Vec3 u = v + w.cross(arm);
    const double away = u.dot(p.normalB);
    if (away > 0.0) u -= away * p.normalB;
    const double speed = u.norm();
    if (!(speed > 0.0)) continue;
    const Vec3 ru = arm.cross(u / speed);
    energy = std::max(energy, 0.5 * speed * speed / (invMass + ru.dot(invInertia * ru)));
  }
  return energy;
}

const RestingContact::Face& RestingContact::face(Held& h, std::int32_t f) const {
  Face& g = h.faces[static_cast<std::size_t>(f)];
  if (g.ready) return g;
  g.ready = true;
  const bf::FemBody& fem = h.body->fem();
  const bf::Points& x = fem.nodes().positions;
  const bf::Tri& tri = fem.surface()[static_cast<std::size_t>(f)];
  g.a = x.col(tri[0]);
  g.ab = x.col(tri[1]) - g.a;
  g.ac = x.col(tri[2]) - g.a;
  const Vec3 cross = g.ab.cross(g.ac);
  g.area2 = cross.norm();
  if (!(g.area2 > 0.0)) {
    g.area2 = 0.0;
    return g;
  }
  g.n = cross / g.area2;
  const auto e = static_cast<std::size_t>(fem.surfaceElement()[static_cast<std::size_t>(f)]);
  g.depth = fem.rest().minAltitude[e];
  const bf::Tet& tet = fem.rest().tets[e];
  g.t0 = x.col(tet[0]);
  bf::Mat3 edges;
  edges << x.col(tet[1]) - g.t0, x.col(tet[2]) - g.t0, x.col(tet[3]) - g.t0;
  g.inverse = edges.inverse();
  if (!g.inverse.allFinite()) g.area2 = 0.0;
  return g;
}

void RestingContact::beforeStep(double dt) {
  tick_ = dt;
  endTick();
  for (std::size_t i = 0; i < held_.size();) {
    Held& h = held_[i];
    if (!h.body->fem().isSleeping()) {
      release(h, false);
      continue;
    }
    if (h.loaded) {
      release(h, true);
      continue;
    }
    near(h, objects_);
    const bool wake = std::any_of(objects_.begin(), objects_.end(),
                                  [&](const btCollisionObject* o) { return wakes(h, *o, dt); });
    if (wake) {
      release(h, true);
      continue;
    }
    ++i;
  }
}

void RestingContact::afterStep(const std::vector<std::unique_ptr<FractureBody>>& bodies) {
  hulls_.prune();  // the pairs keep the hulls they use
  for (const auto& b : bodies) {
    if (b->heldByBullet_ || !b->fem().isSleeping() || b->fem().elementCount() == 0) continue;
    hold(*b);
  }
  for (std::size_t i = 0; i < held_.size();) {
    Held& h = held_[i];
    near(h, objects_);
    bool wake = false;
    touched_.clear();
    for (const btCollisionObject* o : objects_) {
      if (o->isKinematicObject()) continue;  // at rest (a moving one woke the body)
      Pair& pair = h.pairs[objectKey(*o)];
      touched_.emplace_back(o, &pair);
      pair.used = true;
      update(h, *o, pair);
      // Also when it is just held, with the velocities Bullet's solver starts from (this tick's
      // forces in: the FEM's last substep put its contact impulses on a body it fell asleep
      // under, up against gravity for a resting one). A box sliding on it then has the FEM's
      // friction next tick again, not the solver's.
      if (h.fresh && o->isActive() && std::binary_search(h.onset.begin(), h.onset.end(), objectKey(*o)) &&
          contactEnergy(*o, pair, true) > h.wakeEnergy) {
        wake = true;
        break;
      }
    }
    h.fresh = false;
    if (wake) {
      release(h, true);
      continue;
    }
    for (const auto& [o, pair] : touched_) makeManifolds(h, *o, *pair);
    for (auto it = h.pairs.begin(); it != h.pairs.end();) {
      if (!it->second.used) {
        it = h.pairs.erase(it);
      } else {
        it->second.used = false;
        ++it;
      }
    }
    ++i;
  }
  solving_ = true;
}

void RestingContact::update(Held& h, const btCollisionObject& object, Pair& pair) {
  const btTransform& t = object.getWorldTransform();
  const Vec3 origin = toEigen(t.getOrigin());
  const bf::Mat3 basis = toEigen(t.getBasis());
  if (!pair.computed || pair.shape != object.getCollisionShape()) {
    computePoints(h, object, pair);
    return;
  }
  if (origin == pair.origin && basis == pair.basis) return;
  // As Bullet's persistent manifolds: the points found are kept while the body has moved less
  // than half the margin since (at its farthest point), their gaps brought up to date along
  // their normals; the margin covers the features that can come into contact meanwhile.
  // (Jammed shards move a millimetre a tick and would otherwise be searched afresh every tick.)
  btVector3 c;
  btScalar radius;
  object.getCollisionShape()->getBoundingSphere(c, radius);
  const double reach = static_cast<double>(radius + c.length());
  const double moved = (origin - pair.origin).norm() + (basis - pair.basis).norm() * reach / std::sqrt(2.0);
  if (moved > 0.5 * def_.contact.margin) {
    computePoints(h, object, pair);
    return;
  }
  for (Point& p : pair.points) {
    p.distance = (origin + basis * p.localA - p.worldB).dot(p.normalB);
    allow(p, true, false);
  }
}

void RestingContact::computePoints(Held& h, const btCollisionObject& object, Pair& pair) {
  const bf::FemBody& fem = h.body->fem();
  const bf::Points& x = fem.nodes().positions;
  const btTransform& t = object.getWorldTransform();
  pair.origin = toEigen(t.getOrigin());
  pair.basis = toEigen(t.getBasis());
  pair.computed = true;
  const Vec3& o = pair.origin;
  const bf::Mat3& r = pair.basis;
  const double margin = def_.contact.margin;
  std::vector<Point> old = std::move(pair.points);
  pair.points.clear();
  if (pair.shape != object.getCollisionShape()) {
    pair.shape = object.getCollisionShape();
    pair.prims.clear();
    flattenShape(*pair.shape, Eigen::Isometry3d::Identity(), pair.prims, &hulls_);
  }
  const std::vector<Primitive>& prims = pair.prims;
  if (!touches(h, object, 0.0)) return;  // faces_ and nodes_: what its bounds meet

  // The body's surface nodes against the rigid shapes.
  for (const std::int32_t node : nodes_) {
    const Vec3 xn = x.col(node);
    const Vec3 local = r.transpose() * (xn - o);
    double d = margin;  // only nearer than the margin counts
    Vec3 n = Vec3::Zero();
    bool found = false;
    for (const Primitive& prim : prims) {
      if (!hasSupport(prim)) continue;
      const Vec3 q = prim.fromBody * local;
      if (prim.kind == Primitive::Kind::Polytope) {
        // A convex polytope is no nearer than its farthest face plane: most parts of a
        // compound shard are dropped on that bound before the exact distance.
        const bf::geometry::ConvexPolytope& poly = *prim.polytope;
        double bound = -std::numeric_limits<double>::infinity();
        for (std::size_t f = 0; f < poly.normals.size(); ++f) bound = std::max(bound, poly.normals[f].dot(q) - poly.offsets[f]);
        if (!(bound < d)) continue;
      }
      const bf::geometry::SignedDistance s = primitiveDistance(prim, q);
      if (s.distance < d) {
        d = s.distance;
        n = prim.toBody.linear() * s.normal;  // body frame
        found = true;
      }
    }
    if (!found) continue;
    Point p;
    p.localA = local - d * n;
    p.worldB = xn;
    p.normalB = -(r * n);
    p.distance = d;
    p.feature = node;
    pair.points.push_back(p);
  }

  // The rigid shapes' corners, and the deepest points of its smooth parts (spheres, capsules:
  // no corners) along each face's inward normal, under (or within the margin above) the
  // body's surface faces. Under a face means inside its owning tet, not only in the prism under
  // it (a corner in the crater beside a crack's wall lies under the top face of a tet at the
  // crater's edge, a tet's altitude deep, and would be pushed out through the wrong face), and
  // only through a face towards the rigid body's centre of mass (a corner poked into a crater's
  // wall near the bottom is nearer the slab's bottom face than the wall, but pushing it out
  // there drives it into the ground, against the ground's contact: its body lies on the
  // crater's side). Each corner gets one point, the shallowest under a face, else the nearest
  // above one.
  const auto under = [&](const Face& g, const Vec3& pw, double& s, Vec3& q) {
    s = g.n.dot(pw - g.a);
    if (!(s < margin) || !(s > -g.depth)) return false;
    q = pw - s * g.n;
    const double w1 = (q - g.a).cross(g.ac).dot(g.n) / g.area2;
    const double w2 = g.ab.cross(q - g.a).dot(g.n) / g.area2;
    if (w1 < 0.0 || w2 < 0.0 || w1 + w2 > 1.0) return false;
    if (s < 0.0) {
      if (!(g.n.dot(o - pw) > 0.0)) return false;
      const Vec3 w = g.inverse * (pw - g.t0);
      if (w.minCoeff() < 0.0 || w.sum() > 1.0) return false;
    }
    return true;
  };
  probes_.clear();
  Vec3 centre = Vec3::Zero();
  std::int64_t probeId = 0;
  bool smooth = false;
  for (const Primitive& prim : prims) {
    if (!hasSupport(prim)) continue;
    smooth = smooth || prim.probes.empty();
    for (std::size_t k = 0; k < prim.probes.size(); ++k, ++probeId) {
      if (!prim.probeRepeats.empty() && prim.probeRepeats[k]) continue;
      const Vec3 local = prim.toBody * prim.probes[k];
      probes_.push_back({local, o + r * local, probeId});
      centre += probes_.back().world;
    }
  }
  if (!probes_.empty()) {
    centre /= static_cast<double>(probes_.size());
    double radius = 0.0;
    for (const Probe& pr : probes_) radius = std::max(radius, (pr.world - centre).norm());
    best_.assign(probes_.size(), Best{});
    for (const std::int32_t f : faces_) {
      const Face& g = face(h, f);
      if (!(g.area2 > 0.0)) continue;
      // All the corners farther above the face than the margin, or deeper below it than its tet.
      const double sc = g.n.dot(centre - g.a);
      if (sc - radius >= margin || sc + radius <= -g.depth) continue;
      for (std::size_t i = 0; i < probes_.size(); ++i) {
        double sp;
        Vec3 q;
        if (!under(g, probes_[i].world, sp, q)) continue;
        Best& b = best_[i];
        const bool inside = sp < 0.0;
        // Inside beats outside, then the shallower, or the nearer.
        if (b.face >= 0 && (b.inside ? !inside || sp <= b.s : !inside && sp >= b.s)) continue;
        b = Best{f, sp, inside, q, g.n};
      }
    }
    for (std::size_t i = 0; i < probes_.size(); ++i) {
      const Best& b = best_[i];
      if (b.face < 0) continue;
      Point p;
      p.localA = probes_[i].local;
      p.worldB = b.q;
      p.normalB = b.n;
      p.distance = b.s;
      p.feature = -1 - probes_[i].id;
      pair.points.push_back(p);
    }
  }
  if (smooth) {
    for (std::size_t k = 0; k < prims.size(); ++k) {
      const Primitive& prim = prims[k];
      if (!hasSupport(prim) || !prim.probes.empty()) continue;
      for (const std::int32_t f : faces_) {
        const Face& g = face(h, f);
        if (!(g.area2 > 0.0)) continue;
        const Vec3 dir = prim.fromBody.linear() * (r.transpose() * -g.n);  // inward, primitive frame
        const Vec3 local = prim.toBody * support(prim, dir);
        double sp;
        Vec3 q;
        if (!under(g, o + r * local, sp, q)) continue;
        Point p;
        p.localA = local;
        p.worldB = q;
        p.normalB = g.n;
        p.distance = sp;
        p.feature = -(std::int64_t{1} << 40) - static_cast<std::int64_t>(k) * (std::int64_t{1} << 32) - f;
        pair.points.push_back(p);
      }
    }
  }

  // Warm starts: a point keeps the impulses (and the allowance) of last tick's point on the
  // same feature.
  for (Point& p : pair.points) {
    bool seen = false;
    for (const Point& q : old)
      if (q.feature == p.feature) {
        p.impulse = q.impulse;
        p.lateral1 = q.lateral1;
        p.lateral2 = q.lateral2;
        p.allowance = q.allowance;
        seen = true;
        break;
      }
    allow(p, seen, h.fresh);
  }
}

void RestingContact::allow(Point& p, bool seen, bool fresh) {
  // An overlap a body already has where it rests on a sleeping body (a shard's hull covering
  // part of the crater it came from, 7-10 mm deep in the shatter benchmark, held there by the
  // coupling's capped push-out) is left as it is: Bullet's solver pushes out what it is shown
  // at erp times the depth per tick, 0.1 m/s for 8 mm at 60 Hz, which flung jammed shards
  // about. Only depth beyond it, or beyond less of it once the body has moved out, is pushed,
  // and a point first seen later has none (a ball rolling on would sink into the body's surface
  // where every new point kept the depth it came with).
  const double depth = std::max(0.0, -p.distance);
  p.allowance = seen ? std::min(p.allowance, depth) : fresh ? depth : 0.0;
}

void RestingContact::makeManifolds(const Held& h, const btCollisionObject& object, Pair& pair) {
  if (pair.points.empty()) return;
  btDispatcher* dispatcher = world_.getDispatcher();
  const btCollisionObject* slab = h.body->collisionObject();
  const double mu = h.body->def().friction * static_cast<double>(object.getFriction());
  const double e = h.body->def().restitution * static_cast<double>(object.getRestitution());
  const double rolling = std::max(def_.resting.rollingFriction, static_cast<double>(object.getRollingFriction()));
  btPersistentManifold* made[kMaxManifoldsPerPair];
  Vec3 normal[kMaxManifoldsPerPair];
  int count = 0;
  const btTransform& t = object.getWorldTransform();
  for (std::size_t i = 0; i < pair.points.size(); ++i) {
    const Point& p = pair.points[i];
    int k = 0;
    for (; k < count && normal[k].dot(p.normalB) < kSameNormal; ++k) {
    }
    if (k == count) {
      if (count < kMaxManifoldsPerPair) {
        made[count] = dispatcher->getNewManifold(&object, slab);
        normal[count] = p.normalB;
        manifolds_.push_back({made[count], &pair, h.body});
        ++count;
      } else {
        k = 0;  // the nearest normal's
        for (int j = 1; j < count; ++j)
          if (normal[j].dot(p.normalB) > normal[k].dot(p.normalB)) k = j;
      }
    }
    const btVector3 localA = toBullet(p.localA), worldB = toBullet(p.worldB);
    btManifoldPoint cp(localA, worldB, toBullet(p.normalB), btScalar(p.distance + p.allowance));
    cp.m_positionWorldOnA = t * localA;
    cp.m_positionWorldOnB = worldB;
    cp.m_combinedFriction = btScalar(mu);
    cp.m_combinedRestitution = btScalar(e);
    cp.m_combinedRollingFriction = btScalar(rolling);
    cp.m_appliedImpulse = btScalar(p.impulse);
    cp.m_appliedImpulseLateral1 = btScalar(p.lateral1);
    cp.m_appliedImpulseLateral2 = btScalar(p.lateral2);
    cp.m_index1 = static_cast<int>(i);
    made[k]->addManifoldPoint(cp, true);
  }
}

BF_BULLET_END
