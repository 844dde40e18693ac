// RigidCoupling::gather: the candidate pairs of one Bullet substep (rigid_coupling.h), the
// broad phase and the conservative culls before the exact distances. Split from
// rigid_coupling.cpp, which has the forces, the implicit contacts and the reactions.
#include "rigid_coupling.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <BulletCollision/BroadphaseCollision/btBroadphaseInterface.h>
#include <BulletCollision/CollisionShapes/btConcaveShape.h>
#include <BulletCollision/CollisionShapes/btStaticPlaneShape.h>
#include <BulletCollision/CollisionShapes/btTriangleCallback.h>
#include <BulletDynamics/Dynamics/btDiscreteDynamicsWorld.h>
#include <BulletDynamics/Dynamics/btRigidBody.h>
#include <LinearMath/btTransformUtil.h>

#include "bullet_math.h"
#include "surface_shape.h"

BF_BULLET_BEGIN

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

// Slack of the conservative culls in gather(), metres: they drop only what the exact tests
// after them would drop, and this covers their different rounding.
constexpr double kCullSlack = 1e-9;

// The box of a rigid body's primitives in its own frame, from their exact support points,
// when every one has an exact signed distance (spheres, boxes, polytopes with face loops):
// then no point farther than r from the box is within r of the shape. False otherwise.
// The box of [lo, hi] cut by the half-space n.x <= d, in place: each axis's extreme over the
// box and the half-space (a linear programme over a box: the other axes at their least n_j x_j).
// Returns false if they do not meet.
bool clipBoxToHalfSpace(const Vec3& n, double d, Vec3& lo, Vec3& hi) {
  const Vec3 lo0 = lo, hi0 = hi;
  double least = 0.0;  // min of n.x over the box
  for (int j = 0; j < 3; ++j) least += std::min(n[j] * lo0[j], n[j] * hi0[j]);
  if (least > d) return false;
  for (int k = 0; k < 3; ++k) {
    if (n[k] == 0.0) continue;
    const double bound = (d - (least - std::min(n[k] * lo0[k], n[k] * hi0[k]))) / n[k];
    if (n[k] > 0.0) {
      hi[k] = std::min(hi[k], bound + kCullSlack);
    } else {
      lo[k] = std::max(lo[k], bound - kCullSlack);
    }
  }
  return true;
}

bool exactBodyBox(const std::vector<Primitive>& prims, Vec3& lo, Vec3& hi) {
  if (prims.empty()) return false;
  lo = Vec3::Constant(std::numeric_limits<double>::infinity());
  hi = -lo;
  for (const Primitive& prim : prims) {
    const bool exact = prim.kind == Primitive::Kind::Sphere || prim.kind == Primitive::Kind::Box ||
                       (prim.kind == Primitive::Kind::Polytope && prim.polytope != nullptr &&
                        !prim.polytope->faceStart.empty());
    if (!exact) return false;
    const bf::Mat3 axes = prim.toBody.linear().transpose();  // body axes in the primitive frame
    for (int i = 0; i < 3; ++i) {
      hi[i] = std::max(hi[i], (prim.toBody * support(prim, axes.col(i)))[i]);
      lo[i] = std::min(lo[i], (prim.toBody * support(prim, Vec3(-axes.col(i))))[i]);
    }
  }
  lo.array() -= kCullSlack;
  hi.array() += kCullSlack;
  return true;
}

}  // namespace

void RigidCoupling::gather(const std::vector<std::unique_ptr<FractureBody>>& bodies, double dt,
                           const Vec3& gravity, bool singleSubstep) {
  tick_ = dt;
  proxies_.clear();
  proxyIndex_.clear();
  hulls_.prune();  // the hulls of shapes the last substep did not flatten
  candidates_.clear();
  faces_.clear();
  faceProbes_.clear();
  probeAllowance_.clear();
  tris_.clear();
  implicit_.clear();
  bodies_.clear();
  for (const auto& b : bodies) {
    bodies_.push_back(b.get());
    if (implicitMode()) {
      // The longest explicit substep the body has needed: fracture only shortens it, and a
      // spring stiffened under an existing depth would make energy (see beforeSubstep).
      double& step = explicitStep_[b.get()];
      step = std::max(step, def_.integrator.safety * b->fem().stableTimeStep(nullptr));
    }
  }
  hadForces_.assign(bodies_.size(), 0);
  surfaceFaces_.assign(bodies_.size(), nullptr);
  {
    // Room for the face candidates that shards bring (their faces against the body they came
    // from), taken before the first crack and written once, instead of grown by doubling in
    // the frame the shards appear: four reallocations of up to 0.9 MB there took 1.5 ms in
    // the shatter benchmark (whose candidates peak at 3.7 a surface face, its probes at 9.1).
    const bool cracked = std::any_of(bodies_.begin(), bodies_.end(), [](const FractureBody* b) {
      return b->fem().fractureStats().events > 0;
    });
    if (!cracked) {
      std::size_t faces = 0;
      for (const FractureBody* b : bodies_)
        if (b->fem().canFracture()) faces += b->fem().surface().size();
      bf::reserveWritten(faces_, 4 * faces);
      bf::reserveWritten(faceProbes_, 10 * faces);
      if (!implicitMode()) bf::reserveWritten(probeAllowance_, 10 * faces);
    }
  }
  const double margin = def_.contact.margin;
  const double fall = gravity.norm() * dt * dt;
  // Whether the face probes' reach includes the motion within this Bullet substep (explicit
  // sub-cycling, or several implicit substeps), or only the state gathered (one implicit one).
  const double faceMotion = singleSubstep && implicitMode() ? 0.0 : 1.0;
  gatheredState_ = singleSubstep && implicitMode();
  // Faces carry only the explicit coupling's allowances: the implicit one keeps no face entries
  // (memory_ then holds friction anchors alone), so its faces skip the lookups.
  const bool faceMemory = !implicitMode();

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
    if (fem.nodeCount() == 0 || body.heldByBullet()) continue;  // Bullet's solver has its contacts
    const bf::Points& x = fem.nodes().positions;
    const bf::Points& v = fem.nodes().velocities;
    // Each node's speed, once per body: every rigid body's culls below read it.
    speed_.resize(static_cast<std::size_t>(v.cols()));
    double nodeSpeed = 0.0;
    for (Eigen::Index i = 0; i < v.cols(); ++i) {
      speed_[static_cast<std::size_t>(i)] = v.col(i).norm();
      nodeSpeed = std::max(nodeSpeed, speed_[static_cast<std::size_t>(i)]);
    }
    const double reach = nodeSpeed * dt + margin + fall;
    const Vec3 lo = x.rowwise().minCoeff().transpose().array() - reach;
    const Vec3 hi = x.rowwise().maxCoeff().transpose().array() + reach;
    ++geometryStamp_;  // this body's face geometry is computed afresh
    auto& tree = broadphase_[&body];
    const bool asleep = fem.isSleeping();
    const bool fresh = !tree;
    if (fresh) tree = std::make_unique<TetBroadphase>();
    if (fresh || !asleep) tree->update(fem, reach);  // asleep, it has not moved since its last refit
    surfaceFaces_[bi] = &tree->surfaceFaces();

    scratchObjects_.clear();
    world_.getBroadphase()->aabbTest(toBullet(Vec3(lo.array() - rigidReach)),
                                     toBullet(Vec3(hi.array() + rigidReach)), collect);
    // Deterministic order: the world's own object order.
    std::sort(scratchObjects_.begin(), scratchObjects_.end(),
              [](const btCollisionObject* a, const btCollisionObject* b) {
                return a->getWorldArrayIndex() < b->getWorldArrayIndex();
              });
    const btBroadphaseProxy* own = body.collisionObject()->getBroadphaseHandle();
    // The rigid body's bounds over the substep, grown by the margin; false if it cannot touch
    // this body (filtered, or its bounds miss the body's).
    auto sweptBounds = [&](const btCollisionObject* object, Vec3& sweptLo, Vec3& sweptHi) {
      if (!contactsFractureBody(own, *object)) return false;
      const btRigidBody* rb = btRigidBody::upcast(object);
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
      sweptLo = toEigen(slo).array() - margin;
      sweptHi = toEigen(shi).array() + margin;
      const btCollisionShape* shape = object->getCollisionShape();
      if (shape->getShapeType() == STATIC_PLANE_PROXYTYPE && (rb == nullptr || rb->isStaticObject())) {
        // A plane's box is unbounded: the query would return the whole body. Only the part of
        // the body's box within its reach of the solid side can touch it (a node's reach
        // against a static plane is at most the body's).
        const auto& plane = static_cast<const btStaticPlaneShape&>(*shape);
        const Vec3 n = toEigen(t0.getBasis() * plane.getPlaneNormal());
        const double c = static_cast<double>(plane.getPlaneConstant()) + n.dot(toEigen(t0.getOrigin()));
        sweptLo = lo;
        sweptHi = hi;
        return clipBoxToHalfSpace(n, c + reach, sweptLo, sweptHi);
      }
      return !((sweptLo.array() > hi.array()).any() || (sweptHi.array() < lo.array()).any());
    };
    if (asleep) {
      // A sleeping body against static bodies, kinematic ones at rest and sleeping ones: nothing
      // can change, so it is left out (no forces written, so it stays asleep; Bullet's islands
      // do the same). One that something moving reaches wakes up and is coupled as usual.
      bool reached = false;
      for (const btCollisionObject* object : scratchObjects_) {
        Vec3 sweptLo, sweptHi;
        if (!canMove(*object) || !sweptBounds(object, sweptLo, sweptHi)) continue;
        scratchFaces_.clear();
        scratchNodes_.clear();
        tree->queryFacesAndNodes(sweptLo.cwiseMax(lo), sweptHi.cwiseMin(hi), scratchFaces_, scratchNodes_);
        if ((reached = !scratchFaces_.empty())) break;
      }
      if (!reached) continue;
      body.fem().wake();
    }
    for (const btCollisionObject* object : scratchObjects_) {
      Vec3 sweptLo, sweptHi;
      if (!sweptBounds(object, sweptLo, sweptHi)) continue;
      const btRigidBody* rb = btRigidBody::upcast(object);
      // One query: the faces of the boundary tets found and their corners.
      scratchFaces_.clear();
      scratchNodes_.clear();
      tree->queryFacesAndNodes(sweptLo.cwiseMax(lo), sweptHi.cwiseMin(hi), scratchFaces_, scratchNodes_);
      if (scratchFaces_.empty()) continue;
      const std::vector<bf::Tri>& surface = fem.surface();
      // The FEM moving against a sleeping rigid body (faster than the FEM's own sleep speed)
      // wakes it; at rest, it lets it sleep on.
      if (rb != nullptr && !object->isActive() && !object->isStaticOrKinematicObject() &&
          nodeSpeed > fem.sleepDef().speed)
        const_cast<btRigidBody*>(rb)->activate();
      const int pi = proxyFor(object, dt);
      const Proxy& q = proxies_[static_cast<std::size_t>(pi)];
      const double qSpeed = q.v.norm(), qSpin = q.w.norm();  // (the loops below change proxies_)
      const bool hasMesh = std::any_of(q.prims.begin(), q.prims.end(), [](const Primitive& pr) {
        return pr.kind == Primitive::Kind::TriangleMesh;
      });
      const double mu = body.def().friction * q.friction;
      const double zeta = dampingRatio(body.def().restitution * q.restitution);
      // The rigid body's box in its own frame, for shapes whose signed distance is exact: a
      // node farther than its reach from the box is farther from the shape, and is dropped
      // before the exact distance (which would drop it too). A shard's box in its principal
      // axes is much tighter than its world bounds, which take in most of the slab around it.
      Vec3 boxLo, boxHi;
      const bool boxed = exactBodyBox(q.prims, boxLo, boxHi);
      for (std::int32_t node : scratchNodes_) {
        const Vec3 xn = x.col(node);
        // How far node and rigid surface can approach within the substep.
        const double rel = speed_[static_cast<std::size_t>(node)] + qSpeed + qSpin * (xn - q.x).norm();
        const double nodeReach = rel * dt + margin + fall;
        if (boxed) {
          const Vec3 local = q.r.transpose() * (xn - q.x);
          if ((boxLo - local).cwiseMax(local - boxHi).cwiseMax(0.0).norm() > nodeReach + kCullSlack) continue;
        }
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
        c.distance = d;
        c.normal = n;
        const auto m = memory_.find(nodeKey(&body, node, object));
        if (m != memory_.end()) {
          c.anchored = m->second.anchored;
          c.anchor = m->second.anchor;
          c.allowance = m->second.allowance;
        }
        candidates_.push_back(c);
        ++proxies_[static_cast<std::size_t>(c.proxy)].share;
      }
      // Faces against the bounded convex primitives.
      const std::vector<std::int32_t>& owner = fem.surfaceElement();
      // What the probe test needs of each face, computed once for all primitives.
      const bool anyProbes = std::any_of(q.prims.begin(), q.prims.end(), [](const Primitive& pr) {
        return hasSupport(pr) && !pr.probes.empty();
      });
      if (anyProbes) {
        if (faceGeometry_.size() < surface.size()) {
          // Half again of room: a fracture pass grows the surface a little at a time, and
          // half a megabyte reallocated each time faults in afresh.
          if (surface.size() > faceGeometry_.capacity()) faceGeometry_.reserve(surface.size() + surface.size() / 2);
          faceGeometry_.resize(surface.size());
          faceStamp_.resize(surface.size(), 0);
        }
        faceMidLocal_.resize(scratchFaces_.size());
        for (std::size_t i = 0; i < scratchFaces_.size(); ++i) {
          const auto f = static_cast<std::size_t>(scratchFaces_[i]);
          FaceGeometry& g = faceGeometry_[f];
          if (faceStamp_[f] != geometryStamp_) {
            faceStamp_[f] = geometryStamp_;
            const bf::Tri& t = surface[f];
            g.a = x.col(t[0]);
            const Vec3 b = x.col(t[1]), d = x.col(t[2]);
            const Vec3 cross = (b - g.a).cross(d - g.a);
            const double len = cross.norm();
            g.n = len > 0.0 ? Vec3(cross / len) : Vec3::Zero();
            g.mid = (g.a + b + d) / 3.0;
            g.radius = std::sqrt(std::max((g.a - g.mid).squaredNorm(),
                                          std::max((b - g.mid).squaredNorm(), (d - g.mid).squaredNorm())));
            g.speed = std::max(speed_[static_cast<std::size_t>(t[0])],
                               std::max(speed_[static_cast<std::size_t>(t[1])], speed_[static_cast<std::size_t>(t[2])]));
            g.depthLimit = fem.rest().minAltitude[static_cast<std::size_t>(owner[f])];
          }
          faceMidLocal_[i] = q.r.transpose() * (g.mid - q.x);
        }
      }
      for (std::size_t k = 0; k < q.prims.size(); ++k) {
        const Primitive& prim = q.prims[k];
        if (!hasSupport(prim)) continue;
        const bf::Mat3 toWorld = q.r * prim.toBody.linear();
        const Vec3 centre = q.x + q.r * prim.toBody.translation();
        // The probes in the world, their spin term of the reach, and their bounds, in the
        // world and in the rigid body's frame (each is the tighter one for some shards): a
        // face farther from either than the largest reach has no probe that can reach it.
        const std::size_t np = prim.probes.size();
        probeWorld_.resize(np);
        probeSpin_.resize(np);
        Vec3 probeLo = Vec3::Constant(std::numeric_limits<double>::infinity()), probeHi = -probeLo;
        Vec3 localLo = probeLo, localHi = probeHi;
        double spinMax = 0.0;
        for (std::size_t pr = 0; pr < np; ++pr) {
          probeWorld_[pr] = centre + toWorld * prim.probes[pr];
          probeSpin_[pr] = qSpin * (probeWorld_[pr] - q.x).norm();
          probeLo = probeLo.cwiseMin(probeWorld_[pr]);
          probeHi = probeHi.cwiseMax(probeWorld_[pr]);
          const Vec3 local = prim.toBody * prim.probes[pr];
          localLo = localLo.cwiseMin(local);
          localHi = localHi.cwiseMax(local);
          spinMax = std::max(spinMax, probeSpin_[pr]);
        }
        // Every face in the swept bounds shares the rigid mass, reachable or not, as before
        // the probe culling below, which only drops tests that cannot succeed.
        proxies_[static_cast<std::size_t>(pi)].share += static_cast<int>(scratchFaces_.size());
        const auto keepFace = [&](std::int32_t f, int probeBegin, int probeEnd, double allowance) {
          FaceCandidate fc;
          fc.body = static_cast<int>(bi);
          fc.nodes = surface[static_cast<std::size_t>(f)];
          fc.element = owner[static_cast<std::size_t>(f)];
          fc.proxy = pi;
          fc.prim = static_cast<int>(k);
          fc.mu = mu;
          fc.zeta = zeta;
          fc.probeBegin = probeBegin;
          fc.probeEnd = probeEnd;
          fc.allowance = allowance;
          faces_.push_back(fc);
        };
        // The explicit allowance a face contact carried from the last tick (-1: none).
        const auto remembered = [&](std::int32_t f, int probe) {
          const auto m = memory_.find(faceKey(&body, surface[static_cast<std::size_t>(f)], object, static_cast<int>(k), probe));
          return m != memory_.end() ? m->second.allowance : -1.0;
        };
        if (np == 0) {
          for (const std::int32_t f : scratchFaces_) keepFace(f, 0, 0, faceMemory ? remembered(f, -1) : -1.0);
          continue;
        }
        for (std::size_t i = 0; i < scratchFaces_.size(); ++i) {
          const std::int32_t f = scratchFaces_[i];
          // Keep the probes that can come within the owning tet's depth of the face in this
          // Bullet substep: a lower bound on the probe's distance to the triangle (to its
          // plane, and to its bounding sphere) against twice the relative reach.
          const FaceGeometry& g = faceGeometry_[static_cast<std::size_t>(f)];
          const Vec3& midLocal = faceMidLocal_[i];
          const double base = g.speed + qSpeed;
          // The whole face first: no probe is nearer its centre than the probes' bounds
          // (the margin covers rounding; the test per probe decides the rest). In a single
          // implicit substep the face contacts are tested at this very state (faceHit: a probe
          // below the face, no deeper than depthLimit): nothing moves, no margin.
          const double reachMax = faceMotion * (2.0 * (base + spinMax) * dt + margin + fall) + g.depthLimit;
          // Squared, without the square roots: a box distance d - radius > reach + slack is
          // d^2 > (reach + slack + radius)^2, both sides non-negative.
          const double keepWithin = reachMax + kCullSlack + g.radius;
          const double keep2 = keepWithin * keepWithin;
          if ((probeLo - g.mid).cwiseMax(g.mid - probeHi).cwiseMax(0.0).squaredNorm() > keep2 ||
              (localLo - midLocal).cwiseMax(midLocal - localHi).cwiseMax(0.0).squaredNorm() > keep2)
            continue;
          const auto begin = static_cast<int>(faceProbes_.size());
          for (std::size_t pr = 0; pr < np; ++pr) {
            if (!prim.probeRepeats.empty() && prim.probeRepeats[pr]) continue;  // an earlier part's corner
            const Vec3& point = probeWorld_[pr];
            const double probeReach = faceMotion * (2.0 * (base + probeSpin_[pr]) * dt + margin + fall) + g.depthLimit;
            // The plane's distance first: it needs no square root, and drops most probes.
            if (std::abs(g.n.dot(point - g.a)) > probeReach) continue;
            const double within = probeReach + g.radius + kCullSlack;  // (squared, as above)
            if ((point - g.mid).squaredNorm() > within * within) continue;
            faceProbes_.push_back(static_cast<std::int32_t>(pr));
          }
          const auto end = static_cast<int>(faceProbes_.size());
          if (end == begin) continue;  // nothing can reach this face
          // The explicit coupling's allowances, one per kept probe (the implicit one has none).
          if (faceMemory)
            for (int a = begin; a < end; ++a) probeAllowance_.push_back(remembered(f, faceProbes_[static_cast<std::size_t>(a)]));
          keepFace(f, begin, end, -1.0);
        }
      }
    }
  }
  memory_.clear();
  gatherSupports();
  gatherPassengers();
}

BF_BULLET_END
