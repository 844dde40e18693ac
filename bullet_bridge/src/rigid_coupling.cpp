// RigidCoupling (rigid_coupling.h): the rigid bodies' proxies, the exact distances, the explicit
// coupling's forces within each substep and the reactions after it. The candidates are in
// rigid_coupling_gather.cpp, the implicit contacts in rigid_coupling_implicit.cpp, the ground
// supports in rigid_coupling_support.cpp.
#include "rigid_coupling.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <BulletDynamics/Dynamics/btDiscreteDynamicsWorld.h>
#include <BulletDynamics/Dynamics/btRigidBody.h>

#include "bullet_math.h"

BF_BULLET_BEGIN

namespace geo = bf::geometry;
using bf::Vec3;

RigidCoupling::Mat36 RigidCoupling::pointMap(const Vec3& arm) {
  Mat36 j;
  j.leftCols<3>().setIdentity();
  j.rightCols<3>() << 0, arm[2], -arm[1], -arm[2], 0, arm[0], arm[1], -arm[0], 0;
  return j;
}

RigidCoupling::RigidCoupling(btDiscreteDynamicsWorld& world, const FractureSystemDef& def)
    : world_(world), def_(def) {}

RigidCoupling::~RigidCoupling() { endTick(); }

void RigidCoupling::forget(const FractureBody* body) {
  nodeLoads_.erase(std::remove_if(nodeLoads_.begin(), nodeLoads_.end(), [&](const NodeLoad& l) { return l.body == body; }),
                   nodeLoads_.end());
  for (auto& [key, points] : stackPoints_)
    points.erase(std::remove_if(points.begin(), points.end(), [&](const StackPoint& p) { return p.at.body == body; }),
                 points.end());
  broadphase_.erase(body);
  explicitStep_.erase(body);
  implicit_.clear();
  for (auto it = memory_.begin(); it != memory_.end();)
    it = std::get<0>(it->first) == body ? memory_.erase(it) : std::next(it);
  candidates_.clear();
  bodies_.clear();
}

void RigidCoupling::remapNodes(const FractureBody* body, const std::vector<std::int32_t>& nodeMap) {
  // A contact whose node, or all of whose face nodes, stay keeps what it carries under the
  // new numbers.
  std::map<ContactKey, ContactMemory> kept;
  const auto mapped = [&](std::int32_t n) {
    return n >= 0 && static_cast<std::size_t>(n) < nodeMap.size() ? nodeMap[static_cast<std::size_t>(n)] : -1;
  };
  for (const auto& [key, memory] : memory_) {
    if (std::get<0>(key) != body) {
      kept.emplace(key, memory);
      continue;
    }
    const std::int32_t a = mapped(std::get<1>(key));
    const bool face = std::get<2>(key) >= 0;
    const std::int32_t b = face ? mapped(std::get<2>(key)) : -1, c = face ? mapped(std::get<3>(key)) : -1;
    if (a < 0 || (face && (b < 0 || c < 0))) continue;
    kept.emplace(ContactKey{body, a, b, c, std::get<4>(key), std::get<5>(key), std::get<6>(key)}, memory);
  }
  memory_ = std::move(kept);
  // The stacked bodies' loads and points under the new numbers (-1: gone, left out).
  for (NodeLoad& l : nodeLoads_)
    if (l.body == body) l.node = mapped(l.node);
  for (auto& [key, points] : stackPoints_)
    for (StackPoint& sp : points)
      if (sp.at.body == body)
        for (std::int32_t& n : sp.at.nodes) n = mapped(n);
  candidates_.clear();
  implicit_.clear();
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
  p.moves = canMove(*object);
  p.friction = object->getFriction();
  p.restitution = object->getRestitution();
  if (p.body != nullptr) {
    p.v = toEigen(p.body->getLinearVelocity());
    p.w = toEigen(p.body->getAngularVelocity());
    p.movable = !object->isStaticOrKinematicObject() && p.body->getInvMass() > 0.0;
    p.dynamic = p.movable && object->isActive();
    if (p.movable) {
      p.invMass = p.body->getInvMass();
      p.invInertiaLocal = toEigen(p.body->getInvInertiaDiagLocal());
    }
    if (p.dynamic) {
      p.linearFactor = toEigen(p.body->getLinearFactor());
      p.angularFactor = toEigen(p.body->getAngularFactor());
      p.gravity = toEigen(p.body->getGravity());
    } else if (p.movable) {
      p.v.setZero();  // asleep: it holds still until something wakes it
      p.w.setZero();
    }
  }
  flattenShape(*object->getCollisionShape(), Eigen::Isometry3d::Identity(), p.prims, &hulls_);
  (void)dt;
  proxies_.push_back(std::move(p));
  const int index = static_cast<int>(proxies_.size()) - 1;
  proxyIndex_.emplace(object, index);
  return index;
}

bool RigidCoupling::distance(const Candidate& c, const Proxy& p, const Vec3& x, double& d,
                             Vec3& n, bool penetrationOnly) const {
  const Vec3 local = p.r.transpose() * (x - p.x);
  bool any = false;
  d = std::numeric_limits<double>::infinity();
  for (std::size_t k = 0; k < p.prims.size(); ++k) {
    const Primitive& prim = p.prims[k];
    const Vec3 q = prim.fromBody * local;
    if (penetrationOnly && prim.kind == Primitive::Kind::Polytope) {
      // Outside a face plane is outside the polytope, at a positive distance: it cannot be
      // the (negative) smallest distance the caller looks for. Skipping it changes nothing.
      const geo::ConvexPolytope& poly = *prim.polytope;
      bool outside = false;
      for (std::size_t f = 0; f < poly.normals.size() && !outside; ++f)
        outside = poly.normals[f].dot(q) - poly.offsets[f] > 0.0;
      if (outside) continue;
    }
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
  if (!p.movable) return 0.0;
  const Vec3 a = p.r.transpose() * arm.cross(n);
  const double un = p.up.dot(n);
  return p.invMass * (1.0 - p.carriedShare * un * un) + a.dot(p.invInertiaLocal.cwiseProduct(a));
}

bool RigidCoupling::faceHit(const FaceCandidate& c, const Vec3& point, FaceHit& hit, double above) const {
  const bf::FemBody& fem = bodies_[static_cast<std::size_t>(c.body)]->fem();
  const bf::Points& x = fem.nodes().positions;
  const Vec3 a = x.col(c.nodes[0]), b = x.col(c.nodes[1]), d = x.col(c.nodes[2]);
  const Vec3 cross = (b - a).cross(d - a);
  const double area2 = cross.norm();
  if (!(area2 > 0.0)) return false;
  const Vec3 n = cross / area2;
  const double depth = n.dot(a - point);
  // Deeper than the owning tet is thick cannot be a contact through this face.
  if (depth <= -above || depth > fem.rest().minAltitude[static_cast<std::size_t>(c.element)]) return false;
  // Barycentric weights of the projection onto the face.
  const Vec3 q = point + depth * n;
  const double w1 = (q - a).cross(d - a).dot(n) / area2;
  const double w2 = (b - a).cross(q - a).dot(n) / area2;
  const double w0 = 1.0 - w1 - w2;
  if (w0 < 0.0 || w1 < 0.0 || w2 < 0.0) return false;
  // Nor beyond another surface face of the owning tet: the point is then outside the body,
  // only in the prism under this face (in the shatter benchmark's crater half of the rigid
  // corners found under a face were such, beside a crack's wall, up to the tet's altitude deep).
  const bf::Tet& t = fem.rest().tets[static_cast<std::size_t>(c.element)];
  const std::uint8_t faces = (*surfaceFaces_[static_cast<std::size_t>(c.body)])[static_cast<std::size_t>(c.element)];
  for (int k = 0; k < 4; ++k) {
    if (!(faces & (1u << k))) continue;
    // (This contact's own face, opposite the corner not on it, has the point inside: depth > 0.)
    if (std::find(c.nodes.begin(), c.nodes.end(), t[k]) == c.nodes.end()) continue;
    const Vec3 p0 = x.col(t[(k + 1) % 4]), p1 = x.col(t[(k + 2) % 4]), p2 = x.col(t[(k + 3) % 4]);
    const Vec3 fn = (p1 - p0).cross(p2 - p0);
    if (fn.dot(x.col(t[k]) - p0) * fn.dot(point - p0) < 0.0) return false;
  }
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

void RigidCoupling::faceMassAndVelocity(const bf::FemBody& fem, const FaceCandidate& c,
                                        const FaceHit& hit, double& mNode, Vec3& vFace) {
  mNode = std::numeric_limits<double>::infinity();
  vFace = Vec3::Zero();
  for (int i = 0; i < 3; ++i) {
    mNode = std::min(mNode, fem.nodes().mass[c.nodes[i]]);
    vFace += hit.weights[i] * fem.nodes().velocities.col(c.nodes[i]);
  }
}

double RigidCoupling::springDepth(const Proxy& p, double depth, double vn, double h, double& allowance) const {
  if (!p.movable) return depth;
  // First seen inside: the depth beyond what the approach made over the last substep.
  if (allowance < 0.0) allowance = std::max(0.0, depth - std::max(0.0, -vn) * h);
  allowance = std::max(0.0, std::min(allowance, depth) - def_.contact.maxPushVelocity * h);
  return depth - allowance;
}

void RigidCoupling::faceForce(const FaceCandidate& c, Proxy& p, const FaceHit& hit, double kappa,
                              double kinetic, double h, double& allowance) {
  bf::FemBody& fem = bodies_[static_cast<std::size_t>(c.body)]->fem();
  double mNode;
  Vec3 vFace;
  faceMassAndVelocity(fem, c, hit, mNode, vFace);
  const Vec3 arm = hit.point - p.x;
  const double mEff =
      mNode / (1.0 + mNode * inverseMassAt(p, arm, hit.normal) * std::max(1, p.share));
  ++p.touching;
  const double k = kappa * mEff;
  const double damp = 2.0 * c.zeta * std::sqrt(k * mEff);
  const Vec3 vRel = (p.v + p.w.cross(arm)) - vFace;  // rigid point relative to the face
  const double vn = vRel.dot(hit.normal);           // < 0: moving into the face
  const double fn = hit.fade * std::max(0.0, k * springDepth(p, hit.depth, vn, h, allowance) - damp * vn);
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
  if (fn > 0.0) noteStacked(p, c.proxy, arm, hit.normal, {bodies_[static_cast<std::size_t>(c.body)], 3, c.nodes, hit.weights});
  for (int i = 0; i < 3; ++i) fem.externalForces().col(c.nodes[i]) -= hit.weights[i] * f;
  hadForces_[static_cast<std::size_t>(c.body)] = 1;
  ++active_;
}

bool RigidCoupling::canMove(const btCollisionObject& object) {
  const btRigidBody* rb = btRigidBody::upcast(&object);
  if (rb == nullptr || rb->isStaticObject()) return false;
  if (rb->isKinematicObject()) return !rb->getLinearVelocity().isZero() || !rb->getAngularVelocity().isZero();
  return rb->isActive();
}

bool RigidCoupling::keepsAwake(bf::FemBody& fem, const Proxy& p) {
  // A body fallen asleep within this tick (gather leaves sleeping bodies out, see there):
  // nothing that cannot move it keeps it awake; a rigid body that can wakes it.
  if (!fem.isSleeping()) return true;
  if (!p.moves) return false;
  fem.wake();
  return true;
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
  const bool implicit = implicitMode();
  if (implicit) {
    implicit_.clear();
    // A dynamic rigid body whose candidates are on several FEM bodies cannot be eliminated
    // from one body's system: its springs keep the explicit coupling's bound at this substep.
    linkBody_.assign(proxies_.size(), -2);
    auto note = [&](int proxy, int body) {
      int& l = linkBody_[static_cast<std::size_t>(proxy)];
      l = l == -2 || l == body ? body : -1;
    };
    for (const Candidate& c : candidates_) note(c.proxy, c.body);
    for (const FaceCandidate& c : faces_) note(c.proxy, c.body);
    hImplicit_ = h;
    for (FractureBody* b : bodies_) {
      // One-sided look-ahead contacts (rewriteAfterSolve); without them nothing is ever dropped,
      // so the solver is not asked.
      b->fem().setExternalEndCheck(def_.contact.lookAhead || def_.contact.speculative ? this : nullptr);
      b->fem().externalJacobian().clear();
      // Links are reused (their node lists keep their capacity): writeImplicit trims them.
      for (bf::ExternalRigidLink& l : b->fem().externalRigidLinks()) {
        l.nodes.clear();
        l.u.clear();
        l.dv0.setZero();
      }
    }
  }
  active_ = 0;
  stackContacts_.clear();
  for (std::size_t ci = 0; ci < candidates_.size(); ++ci) {
    Candidate& c = candidates_[ci];
    Proxy& p = proxies_[static_cast<std::size_t>(c.proxy)];
    bf::FemBody& fem = bodies_[static_cast<std::size_t>(c.body)]->fem();
    if (!keepsAwake(fem, p)) continue;
    const Vec3 x = fem.nodes().positions.col(c.node);
    double d;
    Vec3 n;
    if (implicit) {
      // Implicit: also the nodes that the substep's motion would carry in, within the margin
      // or (look-ahead) anywhere gather found them.
      bool found;
      if (gatheredState_) {
        d = c.distance;
        n = c.normal;
        found = true;
      } else {
        found = distance(c, p, x, d, n);
      }
      if (!found || (!def_.contact.lookAhead && d > def_.contact.margin) ||
          !implicitNode(static_cast<int>(ci), p, n, d, h, kinetic)) {
        c.anchored = false;
        continue;
      }
      ++active_;
      continue;
    }
    if (!distance(c, p, x, d, n, true) || d >= 0.0) {
      c.anchored = false;
      c.allowance = 0.0;  // seen outside: any depth from now on is the approach's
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
    const double fn = std::max(0.0, k * springDepth(p, -d, vn, h, c.allowance) - damp * vn);
    Vec3 f = fn * n;
    if (c.mu > 0.0) {
      Vec3 ft;
      stickFriction(c, p, x, arm, n, vRel, fn, k, damp, kinetic, ft);
      f += ft;
    }
    fem.externalForces().col(c.node) += f;
    hadForces_[static_cast<std::size_t>(c.body)] = 1;
    p.force -= f;
    p.torque -= arm.cross(f);
    if (fn > 0.0) noteStacked(p, c.proxy, arm, -n, {bodies_[static_cast<std::size_t>(c.body)], 1, {c.node, c.node, c.node}, Vec3(1, 0, 0)});
  }
  // Implicit: a face's speculative contacts too, up to the margin above it (implicitFace).
  const double above = implicit && def_.contact.speculative ? def_.contact.margin : 0.0;
  for (FaceCandidate& c : faces_) {
    Proxy& p = proxies_[static_cast<std::size_t>(c.proxy)];
    if (!keepsAwake(bodies_[static_cast<std::size_t>(c.body)]->fem(), p)) continue;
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
      if (faceHit(c, centre + toWorld * support(prim, toWorld.transpose() * (-n)), hit, above)) {
        if (implicit) implicitFace(c, p, hit, kinetic);
        else faceForce(c, p, hit, kappa, kinetic, h, c.allowance);
      }
      continue;
    }
    for (int k = c.probeBegin; k < c.probeEnd; ++k) {
      const Vec3& probe = prim.probes[static_cast<std::size_t>(faceProbes_[static_cast<std::size_t>(k)])];
      if (faceHit(c, centre + toWorld * probe, hit, above)) {
        if (implicit) implicitFace(c, p, hit, kinetic);
        else faceForce(c, p, hit, kappa, kinetic, h, probeAllowance_[static_cast<std::size_t>(k)]);
      }
    }
  }
  if (implicit) {
    writeImplicit(h);
  } else {
    for (std::size_t bi = 0; bi < bodies_.size(); ++bi) addStackLoads(bi);
  }
}

bool RigidCoupling::stickFriction(Candidate& c, const Proxy& p, const Vec3& x, const Vec3& arm,
                                  const Vec3& n, const Vec3& vRel, double fn, double k, double damp,
                                  double kinetic, Vec3& ft) {
  // Stick spring to an anchor on the rigid body; it slides (kinetic friction) when the spring
  // force would pass the static limit.
  if (!c.anchored) {
    c.anchor = p.r.transpose() * arm;
    c.anchored = true;
  }
  const Vec3 s = x - (p.x + p.r * c.anchor);
  const Vec3 st = s - s.dot(n) * n;
  const Vec3 vt = vRel - vRel.dot(n) * n;
  ft = -k * st - damp * vt;
  const double limit = c.mu * fn;
  if (!(ft.norm() > limit)) return true;
  const double len = ft.norm();
  ft *= kinetic * limit / len;
  // Move the anchor so the spring alone carries the sliding force.
  c.anchor = p.r.transpose() * (x + ft / k - p.x);
  return false;
}


void RigidCoupling::afterSubstep(bf::World&, double, double h) {
  gatheredState_ = false;  // a later substep starts from another state
  // Implicit: the rigid bodies take the reaction to the contact forces the FEM's substep
  // ended with (equal and opposite: momentum is exchanged exactly).
  if (!implicit_.empty()) {
    // The eliminated rigid bodies' velocity changes at the FEM's end state.
    linkDv_.assign(proxies_.size(), Vec6::Zero());
    for (std::size_t pi = 0; pi < proxies_.size(); ++pi) linkDv_[pi] = linkVelocityChange(pi);
  }
  for (FractureBody* b : bodies_) b->fem().setExternalEndCheck(nullptr);
  for (const ImplicitContact& ic : implicit_) {
    if (!ic.active) continue;  // a look-ahead spring the FEM's last solve went without
    noteStacked(proxies_[static_cast<std::size_t>(ic.proxy)], ic.proxy, ic.arm, -ic.normal,
                {bodies_[static_cast<std::size_t>(ic.body)], ic.count, ic.nodes, ic.weights});
    const Vec3 vbar = contactVelocity(ic);
    const auto pi = static_cast<std::size_t>(ic.proxy);
    Vec3 vr1 = ic.vr0;
    if (linkOf_[pi] >= 0) vr1 += pointMap(ic.arm) * linkDv_[pi];
    const Vec3 f = ic.f0 + ic.c * (ic.vbar0 - ic.vr0) - (h * ic.k + ic.c) * (vbar - vr1);
    Proxy& p = proxies_[pi];
    p.force -= f;
    p.torque -= ic.arm.cross(f);
  }
  implicit_.clear();
  for (std::size_t pi = 0; pi < proxies_.size(); ++pi) {
    Proxy& p = proxies_[pi];
    if (!p.dynamic || !(held(pi) || carriesRiders(pi))) continue;
    Vec6 dv;
    if (implicitMode() && linkOf_[pi] >= 0) {
      dv = linkDv_[pi];  // solved in: the supports as the FEM's solve had them
    } else {
      if (p.force.isZero(0.0) && p.torque.isZero(0.0)) {  // the coupling does not move it
        freeRiders(pi, h);
        continue;
      }
      Vec6 load;
      load << p.force, p.torque;
      dv = supportedChange(pi, load, h);
    }
    const Vec6 w = supportWrench(pi, dv, h) + stepRiders(pi, dv, h);
    p.force += w.head<3>();
    p.torque += w.tail<3>();
  }
  for (Proxy& p : proxies_) {
    p.touching = 0;
    if (p.dynamic) {
      p.impulse += h * p.force;
      p.angular += h * p.torque;
      p.v += h * (p.gravity + p.invMass * (p.force - p.carriedShare * p.up.dot(p.force) * p.up)).cwiseProduct(p.linearFactor);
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

namespace {

// Bullet moves a body by its end-of-substep velocities (v, w) times dt after the coupling;
// start it where that lands it at the end of the coupling's sub-cycled path (x, q), so that
// position and momentum both follow the contact.
void placeBack(btRigidBody& body, const Vec3& x, const Eigen::Quaterniond& q, const Vec3& v, const Vec3& w,
               double dt) {
  Eigen::Quaterniond back = q;
  const double angle = w.norm() * dt;
  if (angle > 0.0) back = (Eigen::Quaterniond(Eigen::AngleAxisd(-angle, w.normalized())) * back).normalized();
  body.setCenterOfMassTransform(btTransform(toBullet(bf::Mat3(back.toRotationMatrix())), toBullet(Vec3(x - dt * v))));
}

}  // namespace

bf::Vec3 RigidCoupling::velocityAfterSolver(const Proxy& p, double dt) {
  // Carrying passengers, they have their share of the impulse (finish): the body ends at the
  // coupling's velocity for all of them.
  if (p.carriedShare > 0.0) return p.v;
  return toEigen(p.body->getLinearVelocity()) + dt * toEigen(p.body->getGravity());
}

void RigidCoupling::finish(double dt) {
  for (Proxy& p : proxies_) {
    if (!p.dynamic || (p.impulse.isZero(0.0) && p.angular.isZero(0.0))) continue;
    // An impulse, not a force: Bullet keeps forces until the end of stepSimulation, so a force
    // would act again in the later substeps. Applied before Bullet integrates this substep,
    // the velocity change is the same as a force's.
    // What it carried takes its share here (shareCarried), not through Bullet's contacts: the
    // light box under a heavy one entered Bullet's solver with the whole stack's impulse, and
    // the solver's passes over their contact turned it into spin.
    Vec3 own = p.impulse;
    if (p.carriedShare > 0.0) own -= shareCarried(p, p.up.dot(p.impulse), dt);
    p.body->applyCentralImpulse(toBullet(own));
    p.body->applyTorqueImpulse(toBullet(p.angular));
    placeBack(*p.body, p.x, p.q, velocityAfterSolver(p, dt), toEigen(p.body->getAngularVelocity()), dt);
    // Not activate(): that restarts Bullet's deactivation timer, so a body resting on a
    // fracture body would never sleep. Bullet's own velocity test decides (the impulse is in).
  }
  for (Rider& q : riders_) {
    if (q.impulse.isZero(0.0) && q.angular.isZero(0.0)) continue;
    // Its share of the stack's step, placed as the proxies are.
    q.body->applyCentralImpulse(toBullet(q.impulse));
    q.body->applyTorqueImpulse(toBullet(q.angular));
    placeBack(*q.body, q.x, q.q, q.v, q.w, dt);
  }
  supportStacked(dt);
  for (const Candidate& c : candidates_) {
    if (!c.anchored && c.allowance < 0.0) continue;  // nothing to carry
    ContactMemory m;
    m.anchored = c.anchored;
    m.anchor = c.anchor;
    m.allowance = c.allowance;
    memory_.emplace(nodeKey(bodies_[static_cast<std::size_t>(c.body)], c.node,
                            proxies_[static_cast<std::size_t>(c.proxy)].object),
                    m);
  }
  // Faces carry the explicit allowances only.
  for (const FaceCandidate& c : faces_) {
    if (implicitMode()) break;
    const FractureBody* body = bodies_[static_cast<std::size_t>(c.body)];
    const btCollisionObject* object = proxies_[static_cast<std::size_t>(c.proxy)].object;
    const auto keep = [&](int probe, double allowance) {
      if (allowance < 0.0) return;
      ContactMemory m;
      m.allowance = allowance;
      memory_.emplace(faceKey(body, c.nodes, object, c.prim, probe), m);
    };
    keep(-1, c.allowance);
    for (int k = c.probeBegin; k < c.probeEnd; ++k)
      keep(faceProbes_[static_cast<std::size_t>(k)], probeAllowance_[static_cast<std::size_t>(k)]);
  }
  for (std::size_t bi = 0; bi < bodies_.size(); ++bi) {
    if (hadForces_[bi]) {
      bodies_[bi]->fem().clearExternalForces();
      hadForces_[bi] = 0;
    }
    bodies_[bi]->fem().externalJacobian().clear();
    for (bf::ExternalRigidLink& l : bodies_[bi]->fem().externalRigidLinks()) {  // kept for reuse, inert
      l.nodes.clear();
      l.u.clear();
      l.dv0.setZero();
    }
  }
}

BF_BULLET_END
