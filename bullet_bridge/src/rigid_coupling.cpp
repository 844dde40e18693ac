#include "rigid_coupling.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <BulletCollision/BroadphaseCollision/btBroadphaseInterface.h>
#include <BulletCollision/CollisionShapes/btConcaveShape.h>
#include <BulletCollision/CollisionShapes/btTriangleCallback.h>
#include <BulletDynamics/Dynamics/btDiscreteDynamicsWorld.h>
#include <BulletDynamics/Dynamics/btRigidBody.h>
#include <LinearMath/btTransformUtil.h>

#include "bullet_math.h"
#include "surface_shape.h"

BF_BULLET_BEGIN

namespace geo = bf::geometry;
using bf::Vec3;

namespace {


// Damping ratio of a contact spring whose bounce keeps the fraction e of the approach speed.
double dampingRatio(double e) {
  if (!(e > 0.0)) return 1.0;
  if (e >= 1.0) return 0.0;
  const double l = std::log(e);
  return -l / std::sqrt(kPi * kPi + l * l);
}

struct ObjectCollector : btBroadphaseAabbCallback {
  std::vector<const btCollisionObject*>* out = nullptr;
  bool process(const btBroadphaseProxy* proxy) override {
    out->push_back(static_cast<const btCollisionObject*>(proxy->m_clientObject));
    return true;
  }
};

struct TriangleCollector : btTriangleCallback {
  std::vector<std::array<Vec3, 3>>* out = nullptr;
  void processTriangle(btVector3* t, int, int) override {
    out->push_back({toEigen(t[0]), toEigen(t[1]), toEigen(t[2])});
  }
};

void aabbUnion(btVector3& lo, btVector3& hi, const btVector3& lo2, const btVector3& hi2) {
  lo.setMin(lo2);
  hi.setMax(hi2);
}

}  // namespace

RigidCoupling::RigidCoupling(btDiscreteDynamicsWorld& world, const FractureSystemDef& def)
    : world_(world), def_(def) {}

RigidCoupling::~RigidCoupling() = default;

void RigidCoupling::forget(const FractureBody* body) {
  broadphase_.erase(body);
  for (auto it = anchors_.begin(); it != anchors_.end();)
    it = std::get<0>(it->first) == body ? anchors_.erase(it) : std::next(it);
  candidates_.clear();
  bodies_.clear();
}

void RigidCoupling::remapNodes(const FractureBody* body, const std::vector<std::int32_t>& nodeMap) {
  std::map<AnchorKey, Vec3> kept;
  for (const auto& [key, anchor] : anchors_) {
    if (std::get<0>(key) != body) {
      kept.emplace(key, anchor);
      continue;
    }
    const std::int32_t n = std::get<1>(key);
    if (n >= 0 && static_cast<std::size_t>(n) < nodeMap.size() && nodeMap[n] >= 0)
      kept.emplace(AnchorKey{body, nodeMap[n], std::get<2>(key)}, anchor);
  }
  anchors_ = std::move(kept);
  candidates_.clear();
}

int RigidCoupling::proxyFor(const btCollisionObject* object, double dt) {
  const auto found = proxyIndex_.find(object);
  if (found != proxyIndex_.end()) return found->second;
  Proxy p;
  p.object = object;
  p.body = const_cast<btRigidBody*>(btRigidBody::upcast(object));
  const btTransform& t = object->getWorldTransform();
  p.x = toEigen(t.getOrigin());
  p.r = toEigen(t.getBasis());
  p.q = Eigen::Quaterniond(p.r).normalized();
  p.friction = object->getFriction();
  p.restitution = object->getRestitution();
  if (p.body != nullptr) {
    p.v = toEigen(p.body->getLinearVelocity());
    p.w = toEigen(p.body->getAngularVelocity());
    const bool movable = !object->isStaticOrKinematicObject() && p.body->getInvMass() > 0.0;
    p.dynamic = movable && object->isActive();
    if (p.dynamic) {
      p.invMass = p.body->getInvMass();
      p.invInertiaLocal = toEigen(p.body->getInvInertiaDiagLocal());
      p.linearFactor = toEigen(p.body->getLinearFactor());
      p.angularFactor = toEigen(p.body->getAngularFactor());
      p.gravity = toEigen(p.body->getGravity());
    } else if (movable) {
      p.v.setZero();  // asleep: it holds still until something wakes it
      p.w.setZero();
    }
  }
  flattenShape(*object->getCollisionShape(), Eigen::Isometry3d::Identity(), p.prims);
  (void)dt;
  proxies_.push_back(std::move(p));
  const int index = static_cast<int>(proxies_.size()) - 1;
  proxyIndex_.emplace(object, index);
  return index;
}

bool RigidCoupling::distance(const Candidate& c, const Proxy& p, const Vec3& x, double& d,
                             Vec3& n) const {
  const Vec3 local = p.r.transpose() * (x - p.x);
  bool any = false;
  d = std::numeric_limits<double>::infinity();
  for (std::size_t k = 0; k < p.prims.size(); ++k) {
    const Primitive& prim = p.prims[k];
    const Vec3 q = prim.fromBody * local;
    if (prim.kind != Primitive::Kind::TriangleMesh) {
      const geo::SignedDistance s = primitiveDistance(prim, q);
      if (s.distance < d) {
        d = s.distance;
        n = prim.toBody.linear() * s.normal;
        any = true;
      }
      continue;
    }
    // A one-sided triangle mesh: the nearest of the triangles gathered for this node decides.
    double best = std::numeric_limits<double>::infinity();
    geo::TriangleDistance hit{};
    for (int i = c.triBegin; i < c.triEnd; ++i) {
      const Tri& tri = tris_[static_cast<std::size_t>(i)];
      if (tri.prim != static_cast<int>(k)) continue;
      const geo::TriangleDistance s = geo::triangleDistance(q, tri.p[0], tri.p[1], tri.p[2]);
      if (std::abs(s.distance) < best) {
        best = std::abs(s.distance);
        hit = s;
      }
    }
    if (best < std::numeric_limits<double>::infinity() && hit.distance < d) {
      d = hit.distance;
      n = prim.toBody.linear() * hit.normal;
      any = true;
    }
  }
  if (any) n = p.r * n;
  return any;
}

double RigidCoupling::inverseMassAt(const Proxy& p, const Vec3& arm, const Vec3& n) {
  // 1 / (effective mass of the rigid body at the contact point along n): translation plus the
  // rotation a push at that lever arm causes. A light sliver spun by an off-centre push is
  // much lighter there than its mass says, and the contact spring must be sized for that.
  if (!p.dynamic) return 0.0;
  const Vec3 a = p.r.transpose() * arm.cross(n);
  return p.invMass + a.dot(p.invInertiaLocal.cwiseProduct(a));
}

bool RigidCoupling::faceHit(const FaceCandidate& c, const Vec3& point, FaceHit& hit) const {
  const bf::FemBody& fem = bodies_[static_cast<std::size_t>(c.body)]->fem();
  const bf::Points& x = fem.nodes().positions;
  const Vec3 a = x.col(c.nodes[0]), b = x.col(c.nodes[1]), d = x.col(c.nodes[2]);
  const Vec3 cross = (b - a).cross(d - a);
  const double area2 = cross.norm();
  if (!(area2 > 0.0)) return false;
  const Vec3 n = cross / area2;
  const double depth = n.dot(a - point);
  // Deeper than the owning tet is thick cannot be a contact through this face.
  if (depth <= 0.0 || depth > fem.rest().minAltitude[static_cast<std::size_t>(c.element)]) return false;
  // Barycentric weights of the projection onto the face.
  const Vec3 q = point + depth * n;
  const double w1 = (q - a).cross(d - a).dot(n) / area2;
  const double w2 = (b - a).cross(q - a).dot(n) / area2;
  const double w0 = 1.0 - w1 - w2;
  if (w0 < 0.0 || w1 < 0.0 || w2 < 0.0) return false;
  // Towards a corner the node there takes over (a node contact), and the faces around it fade
  // out continuously, so the two never count the same contact several times over, nor flicker.
  const double wmax = std::max(w0, std::max(w1, w2));
  hit.fade = std::min(1.0, 1.5 * (1.0 - wmax));
  if (!(hit.fade > 0.0)) return false;
  hit.depth = depth;
  hit.normal = n;
  hit.point = point;
  hit.weights = Vec3(w0, w1, w2);
  return true;
}

void RigidCoupling::faceForce(const FaceCandidate& c, Proxy& p, const FaceHit& hit, double kappa,
                              double kinetic) {
  bf::FemBody& fem = bodies_[static_cast<std::size_t>(c.body)]->fem();
  // The force on node i is w_i f, so node i sees stiffness w_i^2 k: the lightest node limits k.
  double mNode = std::numeric_limits<double>::infinity();
  Vec3 vFace = Vec3::Zero();
  for (int i = 0; i < 3; ++i) {
    mNode = std::min(mNode, fem.nodes().mass[c.nodes[i]]);
    vFace += hit.weights[i] * fem.nodes().velocities.col(c.nodes[i]);
  }
  const Vec3 arm = hit.point - p.x;
  const double mEff =
      mNode / (1.0 + mNode * inverseMassAt(p, arm, hit.normal) * std::max(1, p.share));
  ++p.touching;
  const double k = kappa * mEff;
  const double damp = 2.0 * c.zeta * std::sqrt(k * mEff);
  const Vec3 vRel = (p.v + p.w.cross(arm)) - vFace;  // rigid point relative to the face
  const double vn = vRel.dot(hit.normal);           // < 0: moving into the face
  const double fn = hit.fade * std::max(0.0, k * hit.depth - damp * vn);
  // On the rigid body: out of the face, and kinetic friction (regularised) against sliding.
  Vec3 f = fn * hit.normal;
  if (c.mu > 0.0) {
    const Vec3 vt = vRel - vn * hit.normal;
    const double speed = vt.norm();
    const double limit = kinetic * c.mu * fn;
    if (speed > 0.0) f -= std::min(limit, damp * speed) / speed * vt;
  }
  p.force += f;
  p.torque += arm.cross(f);
  for (int i = 0; i < 3; ++i) fem.externalForces().col(c.nodes[i]) -= hit.weights[i] * f;
  hadForces_[static_cast<std::size_t>(c.body)] = 1;
  ++active_;
}

void RigidCoupling::gather(const std::vector<std::unique_ptr<FractureBody>>& bodies, double dt,
                           const Vec3& gravity) {
  proxies_.clear();
  proxyIndex_.clear();
  candidates_.clear();
  faces_.clear();
  faceProbes_.clear();
  tris_.clear();
  bodies_.clear();
  for (const auto& b : bodies) bodies_.push_back(b.get());
  hadForces_.assign(bodies_.size(), 0);
  const double margin = def_.contact.margin;
  const double fall = gravity.norm() * dt * dt;

  // The fastest rigid body bounds how far anything can come in one substep.
  double rigidReach = 0.0;
  const btCollisionObjectArray& objects = world_.getCollisionObjectArray();
  for (int i = 0; i < objects.size(); ++i) {
    const btRigidBody* rb = btRigidBody::upcast(objects[i]);
    if (rb == nullptr || rb->isStaticObject()) continue;
    btVector3 c;
    btScalar radius;
    rb->getCollisionShape()->getBoundingSphere(c, radius);
    const double s = rb->getLinearVelocity().length() + rb->getAngularVelocity().length() * radius;
    rigidReach = std::max(rigidReach, s * dt);
  }

  ObjectCollector collect;
  collect.out = &scratchObjects_;
  TriangleCollector triangles;
  std::vector<std::array<Vec3, 3>> found;
  triangles.out = &found;
  for (std::size_t bi = 0; bi < bodies_.size(); ++bi) {
    FractureBody& body = *bodies_[bi];
    const bf::FemBody& fem = body.fem();
    if (fem.nodeCount() == 0) continue;
    const bf::Points& x = fem.nodes().positions;
    const bf::Points& v = fem.nodes().velocities;
    const double nodeSpeed = v.colwise().norm().maxCoeff();
    const double reach = nodeSpeed * dt + margin + fall;
    const Vec3 lo = x.rowwise().minCoeff().transpose().array() - reach;
    const Vec3 hi = x.rowwise().maxCoeff().transpose().array() + reach;
    auto& tree = broadphase_[&body];
    if (!tree) tree = std::make_unique<TetBroadphase>();
    tree->update(fem, reach);

    scratchObjects_.clear();
    world_.getBroadphase()->aabbTest(toBullet(Vec3(lo.array() - rigidReach)),
                                     toBullet(Vec3(hi.array() + rigidReach)), collect);
    // Deterministic order: the world's own object order.
    std::sort(scratchObjects_.begin(), scratchObjects_.end(),
              [](const btCollisionObject* a, const btCollisionObject* b) {
                return a->getWorldArrayIndex() < b->getWorldArrayIndex();
              });
    const btBroadphaseProxy* own = body.collisionObject()->getBroadphaseHandle();
    for (const btCollisionObject* object : scratchObjects_) {
      if (dynamic_cast<const FractureCollisionObject*>(object) != nullptr) continue;
      if (object->getCollisionFlags() & btCollisionObject::CF_NO_CONTACT_RESPONSE) continue;
      const btBroadphaseProxy* other = object->getBroadphaseHandle();
      if (own == nullptr || other == nullptr ||
          !(own->m_collisionFilterGroup & other->m_collisionFilterMask) ||
          !(other->m_collisionFilterGroup & own->m_collisionFilterMask))
        continue;
      const btRigidBody* rb = btRigidBody::upcast(object);
      // Swept bounds of the rigid body over the substep.
      const btTransform& t0 = object->getWorldTransform();
      btVector3 slo, shi, elo, ehi;
      object->getCollisionShape()->getAabb(t0, slo, shi);
      if (rb != nullptr && !rb->isStaticObject()) {
        btTransform t1;
        btTransformUtil::integrateTransform(t0, rb->getLinearVelocity() + rb->getGravity() * btScalar(dt),
                                            rb->getAngularVelocity(), btScalar(dt), t1);
        object->getCollisionShape()->getAabb(t1, elo, ehi);
        aabbUnion(slo, shi, elo, ehi);
      }
      const Vec3 sweptLo = toEigen(slo).array() - margin, sweptHi = toEigen(shi).array() + margin;
      if ((sweptLo.array() > hi.array()).any() || (sweptHi.array() < lo.array()).any()) continue;
      scratchNodes_.clear();
      tree->queryNodes(sweptLo.cwiseMax(lo), sweptHi.cwiseMin(hi), scratchNodes_);
      if (scratchNodes_.empty()) continue;
      if (rb != nullptr && !object->isActive() && !object->isStaticOrKinematicObject() &&
          nodeSpeed > rb->getLinearSleepingThreshold())
        const_cast<btRigidBody*>(rb)->activate();  // the FEM moves against it: wake it up
      const int pi = proxyFor(object, dt);
      const Proxy& q = proxies_[static_cast<std::size_t>(pi)];
      const bool hasMesh = std::any_of(q.prims.begin(), q.prims.end(), [](const Primitive& pr) {
        return pr.kind == Primitive::Kind::TriangleMesh;
      });
      const double mu = body.def().friction * q.friction;
      const double zeta = dampingRatio(body.def().restitution * q.restitution);
      for (std::int32_t node : scratchNodes_) {
        const Vec3 xn = x.col(node);
        // How far node and rigid surface can approach within the substep.
        const double rel = v.col(node).norm() + q.v.norm() + q.w.norm() * (xn - q.x).norm();
        const double nodeReach = rel * dt + margin + fall;
        Candidate c;
        c.body = static_cast<int>(bi);
        c.node = node;
        c.proxy = pi;
        c.mu = mu;
        c.zeta = zeta;
        c.triBegin = c.triEnd = static_cast<int>(tris_.size());
        if (hasMesh) {
          const Vec3 local = q.r.transpose() * (xn - q.x);
          for (std::size_t k = 0; k < q.prims.size(); ++k) {
            const Primitive& prim = q.prims[k];
            if (prim.kind != Primitive::Kind::TriangleMesh) continue;
            const Vec3 l = prim.fromBody * local;
            found.clear();
            prim.mesh->processAllTriangles(&triangles, toBullet(Vec3(l.array() - nodeReach)),
                                           toBullet(Vec3(l.array() + nodeReach)));
            for (const auto& t : found) tris_.push_back({static_cast<int>(k), t});
          }
          c.triEnd = static_cast<int>(tris_.size());
        }
        double d;
        Vec3 n;
        if (!distance(c, q, xn, d, n) || d > nodeReach) {
          tris_.resize(static_cast<std::size_t>(c.triBegin));
          continue;
        }
        const auto a = anchors_.find(AnchorKey{&body, node, object});
        if (a != anchors_.end()) {
          c.anchored = true;
          c.anchor = a->second;
        }
        candidates_.push_back(c);
        ++proxies_[static_cast<std::size_t>(c.proxy)].share;
      }
      // Faces against the bounded convex primitives.
      scratchFaces_.clear();
      tree->queryFaces(sweptLo.cwiseMax(lo), sweptHi.cwiseMin(hi), scratchFaces_);
      const std::vector<bf::Tri>& surface = fem.surface();
      const std::vector<std::int32_t>& owner = fem.surfaceElement();
      for (std::size_t k = 0; k < q.prims.size(); ++k) {
        const Primitive& prim = q.prims[k];
        if (!hasSupport(prim)) continue;
        const bf::Mat3 toWorld = q.r * prim.toBody.linear();
        const Vec3 centre = q.x + q.r * prim.toBody.translation();
        for (std::int32_t f : scratchFaces_) {
          FaceCandidate fc;
          fc.body = static_cast<int>(bi);
          fc.nodes = surface[static_cast<std::size_t>(f)];
          fc.element = owner[static_cast<std::size_t>(f)];
          fc.proxy = pi;
          fc.prim = static_cast<int>(k);
          fc.mu = mu;
          fc.zeta = zeta;
          // Every face in the swept bounds shares the rigid mass, reachable or not, as before
          // the probe culling below, which only drops tests that cannot succeed.
          ++proxies_[static_cast<std::size_t>(fc.proxy)].share;
          if (!prim.probes.empty()) {
            // Keep the probes that can come within the owning tet's depth of the face in this
            // Bullet substep: a lower bound on the probe's distance to the triangle (to its
            // plane, and to its bounding sphere) against twice the relative reach.
            const Vec3 a = x.col(fc.nodes[0]), b = x.col(fc.nodes[1]), d = x.col(fc.nodes[2]);
            const Vec3 cross = (b - a).cross(d - a);
            const double len = cross.norm();
            const Vec3 n = len > 0.0 ? Vec3(cross / len) : Vec3::Zero();
            const Vec3 mid = (a + b + d) / 3.0;
            const double radius = std::sqrt(std::max((a - mid).squaredNorm(),
                                                     std::max((b - mid).squaredNorm(), (d - mid).squaredNorm())));
            const double faceSpeed = std::max(v.col(fc.nodes[0]).norm(),
                                              std::max(v.col(fc.nodes[1]).norm(), v.col(fc.nodes[2]).norm()));
            const double depthLimit = fem.rest().minAltitude[static_cast<std::size_t>(fc.element)];
            fc.probeBegin = static_cast<int>(faceProbes_.size());
            for (std::size_t pr = 0; pr < prim.probes.size(); ++pr) {
              const Vec3 point = centre + toWorld * prim.probes[pr];
              const double rel = faceSpeed + q.v.norm() + q.w.norm() * (point - q.x).norm();
              const double probeReach = 2.0 * rel * dt + margin + fall + depthLimit;
              const double lower = std::max(std::abs(n.dot(point - a)), (point - mid).norm() - radius);
              if (lower <= probeReach) faceProbes_.push_back(static_cast<std::int32_t>(pr));
            }
            fc.probeEnd = static_cast<int>(faceProbes_.size());
            if (fc.probeEnd == fc.probeBegin) continue;  // nothing can reach this face
          }
          faces_.push_back(fc);
        }
      }
    }
  }
  anchors_.clear();
}

void RigidCoupling::beforeSubstep(bf::World&, double, double h) {
  for (std::size_t bi = 0; bi < bodies_.size(); ++bi)
    if (hadForces_[bi]) {
      bodies_[bi]->fem().clearExternalForces();
      hadForces_[bi] = 0;
    }
  // The springs are set from the longest substep seen so far, not the current one: a spring
  // stiffened when fracture shortens the substep would turn the depth its nodes already have
  // into new energy (4x for a halved substep). A softer spring than the bound is still stable.
  hStiffness_ = std::max(hStiffness_, h);
  const double kappa = def_.contact.stiffness * 4.0 / (hStiffness_ * hStiffness_);
  const double kinetic = def_.contact.kineticRatio;
  active_ = 0;
  for (Candidate& c : candidates_) {
    Proxy& p = proxies_[static_cast<std::size_t>(c.proxy)];
    bf::FemBody& fem = bodies_[static_cast<std::size_t>(c.body)]->fem();
    const Vec3 x = fem.nodes().positions.col(c.node);
    double d;
    Vec3 n;
    if (!distance(c, p, x, d, n) || d >= 0.0) {
      c.anchored = false;
      continue;
    }
    ++active_;
    const double mNode = fem.nodes().mass[c.node];
    const Vec3 arm = x - p.x;
    const double mEff = mNode / (1.0 + mNode * inverseMassAt(p, arm, n) * std::max(1, p.share));
    ++p.touching;
    const double k = kappa * mEff;
    const double damp = 2.0 * c.zeta * std::sqrt(k * mEff);
    const Vec3 vRel = Vec3(fem.nodes().velocities.col(c.node)) - (p.v + p.w.cross(arm));
    const double vn = vRel.dot(n);
    const double fn = std::max(0.0, -k * d - damp * vn);
    Vec3 f = fn * n;
    if (c.mu > 0.0) {
      // Stick spring to an anchor on the rigid body; it slides (kinetic friction) when the
      // spring force would pass the static limit.
      if (!c.anchored) {
        c.anchor = p.r.transpose() * arm;
        c.anchored = true;
      }
      const Vec3 s = x - (p.x + p.r * c.anchor);
      const Vec3 st = s - s.dot(n) * n;
      const Vec3 vt = vRel - vn * n;
      Vec3 ft = -k * st - damp * vt;
      const double limit = c.mu * fn;
      if (ft.norm() > limit) {
        const double len = ft.norm();
        ft *= kinetic * limit / len;
        // Move the anchor so the spring alone carries the sliding force.
        c.anchor = p.r.transpose() * (x + ft / k - p.x);
      }
      f += ft;
    }
    fem.externalForces().col(c.node) += f;
    hadForces_[static_cast<std::size_t>(c.body)] = 1;
    p.force -= f;
    p.torque -= arm.cross(f);
  }
  for (const FaceCandidate& c : faces_) {
    Proxy& p = proxies_[static_cast<std::size_t>(c.proxy)];
    const Primitive& prim = p.prims[static_cast<std::size_t>(c.prim)];
    const bf::Points& x = bodies_[static_cast<std::size_t>(c.body)]->fem().nodes().positions;
    const Vec3 a = x.col(c.nodes[0]);
    const Vec3 n = (Vec3(x.col(c.nodes[1])) - a).cross(Vec3(x.col(c.nodes[2])) - a);
    const bf::Mat3 toWorld = p.r * prim.toBody.linear();
    const Vec3 centre = p.x + p.r * prim.toBody.translation();
    // The primitive must lie on the outer side of the face: otherwise this is a face on the
    // far side of the body from it.
    if (!(n.dot(centre - a) > 0.0)) continue;
    FaceHit hit;
    if (prim.probes.empty()) {
      if (faceHit(c, centre + toWorld * support(prim, toWorld.transpose() * (-n)), hit))
        faceForce(c, p, hit, kappa, kinetic);
      continue;
    }
    for (int k = c.probeBegin; k < c.probeEnd; ++k) {
      const Vec3& probe = prim.probes[static_cast<std::size_t>(faceProbes_[static_cast<std::size_t>(k)])];
      if (faceHit(c, centre + toWorld * probe, hit)) faceForce(c, p, hit, kappa, kinetic);
    }
  }
}

void RigidCoupling::afterSubstep(bf::World&, double, double h) {
  for (Proxy& p : proxies_) {
    p.touching = 0;
    if (p.dynamic) {
      p.impulse += h * p.force;
      p.angular += h * p.torque;
      p.v += h * (p.gravity + p.invMass * p.force).cwiseProduct(p.linearFactor);
      const bf::Mat3 invI = p.r * p.invInertiaLocal.asDiagonal() * p.r.transpose();
      p.w += h * (invI * p.torque).cwiseProduct(p.angularFactor);
    }
    p.force.setZero();
    p.torque.setZero();
    if (p.body == nullptr) continue;
    p.x += h * p.v;
    const double angle = p.w.norm() * h;
    if (angle > 0.0) {
      p.q = (Eigen::Quaterniond(Eigen::AngleAxisd(angle, p.w.normalized())) * p.q).normalized();
      p.r = p.q.toRotationMatrix();
    }
  }
}

void RigidCoupling::finish(double dt) {
  for (Proxy& p : proxies_) {
    if (!p.dynamic || (p.impulse.isZero(0.0) && p.angular.isZero(0.0))) continue;
    // An impulse, not a force: Bullet keeps forces until the end of stepSimulation, so a force
    // would act again in the later substeps. Applied before Bullet integrates this substep,
    // the velocity change is the same as a force's.
    p.body->applyCentralImpulse(toBullet(p.impulse));
    p.body->applyTorqueImpulse(toBullet(p.angular));
    // Bullet then moves the body by its end-of-substep velocity times dt; start it where that
    // lands it on the sub-cycled path, so position and momentum both follow the contact.
    const Vec3 v = toEigen(p.body->getLinearVelocity()) + dt * toEigen(p.body->getGravity());
    const Vec3 w = toEigen(p.body->getAngularVelocity());
    Eigen::Quaterniond q = p.q;
    const double angle = w.norm() * dt;
    if (angle > 0.0) q = (Eigen::Quaterniond(Eigen::AngleAxisd(-angle, w.normalized())) * q).normalized();
    btTransform t(toBullet(bf::Mat3(q.toRotationMatrix())), toBullet(Vec3(p.x - dt * v)));
    p.body->setCenterOfMassTransform(t);
    p.body->activate();
  }
  for (const Candidate& c : candidates_)
    if (c.anchored)
      anchors_.emplace(AnchorKey{bodies_[static_cast<std::size_t>(c.body)], c.node,
                                 proxies_[static_cast<std::size_t>(c.proxy)].object},
                       c.anchor);
  for (std::size_t bi = 0; bi < bodies_.size(); ++bi)
    if (hadForces_[bi]) {
      bodies_[bi]->fem().clearExternalForces();
      hadForces_[bi] = 0;
    }
}

BF_BULLET_END
