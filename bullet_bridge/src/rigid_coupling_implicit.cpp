// RigidCoupling's implicit contacts (rigid_coupling.h): the springs written into the FEM's
// backward-Euler system, a dynamic rigid body eliminated from it (its supports, its push-out
// and its sliding friction decided on its predicted step), and the look-ahead springs' active
// set after each solve. Split from rigid_coupling.cpp, which has the explicit forces and the
// reactions.
#include "rigid_coupling.h"

#include <algorithm>
#include <cmath>

#include <BulletDynamics/Dynamics/btRigidBody.h>

#include "bullet_math.h"

BF_BULLET_BEGIN

using bf::Vec3;

namespace {

// Kinetic friction within a long (implicit) substep, as a damper on the end velocity whose start
// force is the kinetic force: viscous below the limit, limit / speed above it. It slows the
// sliding and cannot reverse it, as a constant force of that size can within one long step
// (which then spins a light shard up), N s/m.
double slidingDamper(const Vec3& vt, double limit, double damp) {
  const double speed = vt.norm();
  return speed > 0.0 ? std::min(damp, limit / speed) : damp;
}

}  // namespace

double RigidCoupling::implicitKappa(const FractureBody* body) const {
  const auto it = explicitStep_.find(body);
  const double step = it != explicitStep_.end() && it->second > 0.0 ? it->second : 0.0;
  if (!(step > 0.0 && std::isfinite(step))) return def_.contact.stiffness * 4.0 / (hStiffness_ * hStiffness_);
  return def_.contact.stiffness * 4.0 / (step * step);
}

double RigidCoupling::implicitStiffness(int proxy, const FractureBody* body, double mNode, double invMassRigid,
                                        int share) const {
  // The explicit coupling's spring at the body's explicit substep, for the node and its share
  // of the rigid body's effective mass.
  const double mEff = mNode / (1.0 + mNode * invMassRigid * std::max(1, share));
  const double k = implicitKappa(body) * mEff;
  if (linkBody_[static_cast<std::size_t>(proxy)] != -1 || !proxies_[static_cast<std::size_t>(proxy)].dynamic) return k;
  // Not eliminated: integrated after the FEM, so held to the explicit bound at this substep.
  return std::min(k, def_.contact.stiffness * 4.0 / (hImplicit_ * hImplicit_) * mEff);
}

bool RigidCoupling::implicitNode(int candidate, Proxy& p, const Vec3& startNormal, double startDistance, double h,
                                 double kinetic) {
  Candidate& c = candidates_[static_cast<std::size_t>(candidate)];
  const FractureBody* body = bodies_[static_cast<std::size_t>(c.body)];
  const bf::FemBody& fem = body->fem();
  const Vec3 x = fem.nodes().positions.col(c.node);
  const Vec3 vNode = fem.nodes().velocities.col(c.node);
  const double mNode = fem.nodes().mass[c.node];
  const Vec3 arm = x - p.x;
  // The spring acts along one normal for the whole substep, linear in the end velocities:
  // across the relative motion, it stops it. A node that the start velocities carry to just
  // inside an adjacent side (within the margin, and shallower than the start side's linear
  // depth) grazes in through that side, and its spring acts along that side's normal, with
  // the start distance along it. A node a few microns above the bottom of a box sliding
  // towards it is nearest the front face at the start; that face's spring, 1.7 cm deep by the
  // end, stopped a frictionless box sliding at 1 m/s on a slab within one 1/60 s tick. The
  // bottom presses it down.
  const Vec3 vr0 = p.v + p.w.cross(arm);
  const Vec3 vRel = vNode - vr0;
  Vec3 n = startNormal;
  double d = startDistance;
  {
    const double linearEnd = d + h * vRel.dot(n);
    double dEnd;
    Vec3 nEnd;
    if (linearEnd < 0.0 && distance(c, p, x + h * vRel, dEnd, nEnd) && dEnd < 0.0 && dEnd > linearEnd &&
        -dEnd < def_.contact.margin && nEnd.dot(n) > -0.5) {
      n = nEnd;
      d = dEnd - h * vRel.dot(nEnd);
    }
  }
  const bool predicted = d >= 0.0;
  // The spring the explicit coupling would use at the body's explicit substep (the node side
  // is implicit now, so the FEM substep does not limit it; the rigid body's end velocity is
  // predicted implicitly too, see writeImplicit), damped for the pair's reduced mass.
  const double k = implicitStiffness(c.proxy, body, mNode, inverseMassAt(p, arm, n), p.share);
  const double mRed = mNode / (1.0 + mNode * inverseMassAt(p, arm, n));
  const double damp = 2.0 * c.zeta * std::sqrt(k * mRed);
  const double vn = vRel.dot(n);
  // Inside a dynamic rigid body (asleep too), the depth the spring sees is capped
  // (contact.maxPushVelocity).
  const double depth = d < 0.0 && p.movable ? std::max(d, -def_.contact.maxPushVelocity * h) : d;
  const double push = -k * depth - damp * vn;
  const double capped = k * (depth - d);  // >= 0
  const bf::Mat3 nn = n * n.transpose();
  ImplicitContact ic;
  ic.body = c.body;
  ic.proxy = c.proxy;
  ic.count = 1;
  ic.nodes = {c.node, c.node, c.node};
  ic.arm = arm;
  ic.vr0 = vr0;
  ic.vbar0 = vNode;
  if (predicted) {
    // Not touching yet, but the start velocities carry it in within the substep: the spring
    // on the end state's depth, linear (the start part of its force may pull; the end force
    // pushes while the prediction holds). Friction only from the normal force predicted at
    // the end (an eliminated rigid body's, writeImplicitBody), none from the start force.
    // Within the margin but not carried in, the same spring is speculative: out of the system
    // unless the end state goes in (rewriteAfterSolve).
    const bool carried = d + h * vn < 0.0;
    if (!carried && !(def_.contact.speculative && d <= def_.contact.margin)) return false;
    // Beyond the margin (contact.lookAhead) the spring is one-sided: where the prediction
    // overshoots (the rigid body is stopped sooner by others) its end force would pull, and
    // it is dropped after the solve (rewriteAfterSolve). And the linearisation along the start
    // normal also sees a rigid body passing by, or a node carried past its surface's edge, as
    // going in: the exact shape along the free flight decides. (Within the margin both would
    // change the shatter benchmark's impact, which its slab's fracture was tuned on.)
    const bool ahead = d > def_.contact.margin;
    if (ahead && !reachesInFreeFlight(c, p, x, vNode, h)) return false;
    ic.k = k * nn;
    ic.c = damp * nn;
    ic.f0 = push * n;
    ic.lookAhead = ahead;
    ic.speculative = !carried;
    ic.gap0 = d;
    ic.active = carried;
    ic.wanted = carried;
    ic.candidate = candidate;
    ic.normal = n;
    c.anchored = false;
    if (!ahead && c.mu > 0.0 && p.dynamic && linkBody_[static_cast<std::size_t>(c.proxy)] == c.body)
      startSlide(ic, vRel - vn * n, kinetic * c.mu, damp);
    ++p.touching;
    implicit_.push_back(ic);
    return true;
  }
  const double fn = std::max(0.0, push);
  if (push > 0.0) {
    ic.k = k * nn;
    ic.c = damp * nn;
  }
  Vec3 f = fn * n;
  if (c.mu > 0.0) {
    // The stick spring of the explicit coupling, implicit while it sticks; sliding, a damper.
    Vec3 ft;
    const bf::Mat3 tangent = bf::Mat3::Identity() - nn;
    if (stickFriction(c, p, x, arm, n, vRel, fn, k, damp, kinetic, ft)) {
      ic.k += k * tangent;
      ic.c += damp * tangent;
    } else {
      // The damper from the start normal force; writeImplicitBody may set it again from the
      // predicted end force. With no slide yet (a spring stretched past the limit), as explicit.
      if (startSlide(ic, vRel - vn * n, kinetic * c.mu, damp)) {
        ft.setZero();
        c.anchor = p.r.transpose() * arm;  // the stick spring starts again from here, unstretched
      }
    }
    f += ft;
  }
  if (f.isZero(0.0) && ic.k.isZero(0.0)) return true;
  ic.f0 = f;
  ic.normal = n;
  if (push > 0.0) ic.capped = capped;
  if (ic.slideMu > 0.0) setSlide(ic, slidingDamper(ic.u0t, ic.slideMu * fn, ic.slideCap));
  ++p.touching;
  implicit_.push_back(ic);
  return true;
}

void RigidCoupling::implicitFace(const FaceCandidate& c, Proxy& p, const FaceHit& hit, double kinetic) {
  const FractureBody* body = bodies_[static_cast<std::size_t>(c.body)];
  const bf::FemBody& fem = body->fem();
  double mNode;
  Vec3 vFace;
  faceMassAndVelocity(fem, c, hit, mNode, vFace);
  const Vec3 arm = hit.point - p.x;
  const double k = implicitStiffness(c.proxy, body, mNode, inverseMassAt(p, arm, hit.normal), p.share);
  const double mRed = mNode / (1.0 + mNode * inverseMassAt(p, arm, hit.normal));
  const double damp = 2.0 * c.zeta * std::sqrt(k * mRed);
  const Vec3 vr0 = p.v + p.w.cross(arm);
  const Vec3 vRel = vr0 - vFace;  // rigid point relative to the face
  const double vn = vRel.dot(hit.normal);
  // Inside a dynamic rigid body (asleep too), the depth the spring sees is capped
  // (contact.maxPushVelocity).
  const double depth = p.movable ? std::min(hit.depth, def_.contact.maxPushVelocity * hImplicit_) : hit.depth;
  const double push = k * depth - damp * vn;
  // Above the face (within the margin, faceHit): a spring on the end state's depth, linear, in
  // the system from the start where the start velocities carry the point in within the
  // substep, and otherwise speculative (as implicitNode's).
  const bool speculative = hit.depth <= 0.0;
  if (!speculative && !(push > 0.0)) return;
  const double capped = hit.fade * k * (hit.depth - depth);
  const double fn = hit.fade * push;
  // A face contact has no stick spring (the probe's anchor on the face is not kept from tick to
  // tick): its sliding damper is capped at what the node's stick spring gives over one substep,
  // k h, where that is more than the contact's own damping. Below Coulomb's limit it holds a
  // body about as well within the substep; at the damping alone a 0.5 kg box carrying 1.5 kg on
  // the slab's faces crept 8 mm in 2 s (1.3 mm at this cap). At the limit nothing changes.
  const double slideCap = std::max(damp, hImplicit_ * k);
  const bf::Mat3 nn = hit.normal * hit.normal.transpose();
  ImplicitContact ic;
  ic.body = c.body;
  ic.proxy = c.proxy;
  ic.count = 3;
  ic.nodes = c.nodes;
  ic.weights = hit.weights;
  ic.arm = arm;
  ic.k = (hit.fade * k) * nn;
  ic.c = (hit.fade * damp) * nn;
  ic.f0 = -fn * hit.normal;  // on the nodes
  ic.normal = -hit.normal;
  ic.capped = capped;
  if (speculative) {
    ic.speculative = true;
    ic.gap0 = -hit.depth;
    ic.active = ic.wanted = hit.depth - hImplicit_ * vn > 0.0;
    ic.capped = 0.0;
    // Friction only from the end force an eliminated rigid body's step predicts.
    if (c.mu > 0.0 && p.dynamic && linkBody_[static_cast<std::size_t>(c.proxy)] == c.body)
      startSlide(ic, -(vRel - vn * hit.normal), kinetic * c.mu, damp);
  } else if (c.mu > 0.0) {
    // The damper from the start normal force; writeImplicitBody may set it again from the
    // predicted end force (not at rest: there it is the cap either way).
    startSlide(ic, -(vRel - vn * hit.normal), kinetic * c.mu, slideCap);
    setSlide(ic, slidingDamper(ic.u0t, kinetic * c.mu * fn, slideCap));
  }
  ic.vr0 = vr0;
  ic.vbar0 = vFace;
  ++p.touching;
  ++active_;
  implicit_.push_back(ic);
}

bool RigidCoupling::startSlide(ImplicitContact& ic, const Vec3& vt, double mu, double cap) {
  ic.u0t = vt;
  if (!(vt.norm() > 0.0)) return false;
  ic.slideMu = mu;
  ic.slideCap = cap;
  return true;
}

void RigidCoupling::setUncapped(ImplicitContact& ic, bool on) {
  if (on == ic.uncapped) return;
  ic.f0 += (on ? ic.capped : -ic.capped) * ic.normal;
  ic.uncapped = on;
}

void RigidCoupling::setSlide(ImplicitContact& ic, double cf) {
  // On the nodes: F = f0 + c u0 - (h k + c) u1 with f0 = -cf u0t and c = cf (I - n n^T)
  // in the tangent plane, so the damper's part is -cf u1t, the end tangential velocity.
  const double dc = cf - ic.cf;
  if (dc == 0.0) return;
  ic.c += dc * (bf::Mat3::Identity() - ic.normal * ic.normal.transpose());
  ic.f0 -= dc * ic.u0t;
  ic.cf = cf;
}

void RigidCoupling::writeImplicit(double h) {
  linkOf_.assign(proxies_.size(), -1);
  linksUsed_.assign(bodies_.size(), 0);
  // The contacts grouped by rigid body once, each group in list order (the sums' order, and
  // so the bits, as when each body walked the whole list): writeImplicitBody visits a solved-in
  // body's contacts a dozen times. The list itself does not change until afterSubstep.
  groupByKey(implicit_.size(), proxies_.size(), [&](std::size_t k) { return implicit_[k].proxy; }, contactBegin_,
             contactOrder_, groupNext_);
  for (std::size_t bi = 0; bi < bodies_.size(); ++bi) writeImplicitBody(bi, h, true);
}

RigidCoupling::Vec6 RigidCoupling::predictedChange(std::size_t pi, double h, const Mat66& minv,
                                                  Eigen::PartialPivLU<Mat66>& lu) const {
  Mat66 hj;
  Vec6 rhsNodes;  // + h sum J^T B vbar, the nodes at their start velocities
  assembleRigid(pi, h, hj, rhsNodes);
  for (const int c : contactsOf(pi)) {
    const ImplicitContact& ic = implicit_[static_cast<std::size_t>(c)];
    if (ic.active) rhsNodes.noalias() += h * (pointMap(ic.arm).transpose() * ((h * ic.k + ic.c) * ic.vbar0));
  }
  lu.compute(Mat66::Identity() + minv * hj);
  return lu.solve(minv * rhsNodes + gravityChange(proxies_[pi], h));
}

void RigidCoupling::predictSpeculative(std::size_t pi, double h) {
  const auto group = contactsOf(pi);
  if (std::none_of(group.begin(), group.end(), [&](int c) {
        const ImplicitContact& ic = implicit_[static_cast<std::size_t>(c)];
        return ic.speculative && !ic.active;
      }))
    return;
  const Mat66 minv = inverseMassMatrix(proxies_[pi]);
  const double enter = speculativeEntry(h);
  // A small active set on the rigid body alone: each round joins the contacts its predicted
  // step puts inside and drops those it joined that would pull; one that was dropped does not
  // join again, so the rounds end.
  std::vector<std::uint8_t>& tried = predictTried_;
  tried.assign(group.size(), 0);
  Eigen::PartialPivLU<Mat66> lu;
  for (int round = 0; round < 8; ++round) {
    const Vec6 dv = predictedChange(pi, h, minv, lu);
    bool changed = false;
    for (std::size_t k = 0; k < group.size(); ++k) {
      ImplicitContact& ic = implicit_[static_cast<std::size_t>(group[k])];
      if (!ic.speculative) continue;
      const Vec3 vr1 = ic.vr0 + pointMap(ic.arm) * dv;
      if (!ic.active && !tried[k] && ic.gap0 + h * ic.normal.dot(ic.vbar0 - vr1) < -enter) {
        ic.active = ic.wanted = true;
        tried[k] = 1;
        changed = true;
      } else if (ic.active && tried[k] &&
                 !(ic.normal.dot(ic.f0 + ic.c * (ic.vbar0 - ic.vr0) - (h * ic.k + ic.c) * (ic.vbar0 - vr1)) > 0.0)) {
        ic.active = ic.wanted = false;
        changed = true;
      }
    }
    if (!changed) break;
  }
}

void RigidCoupling::assembleRigid(std::size_t pi, double h, Mat66& hj, Vec6& rhs) const {
  hj.setZero();
  rhs.setZero();
  for (const int c : contactsOf(pi)) {
    const ImplicitContact& ic = implicit_[static_cast<std::size_t>(c)];
    if (!ic.active) continue;
    const Mat36 j = pointMap(ic.arm);
    const bf::Mat3 bm = h * ic.k + ic.c;
    hj.noalias() += h * (j.transpose() * bm * j);
    rhs.noalias() += h * (j.transpose() * (-bm * ic.vr0 - (ic.f0 + ic.c * (ic.vbar0 - ic.vr0))));
  }
  addSupports(pi, h, hj, rhs);
}

void RigidCoupling::decideUncapped(std::size_t pi, double h) {
  // A rigid body on the ground: its supports, and the depth its contacts push out. Beyond
  // contact.maxPushVelocity times the substep, a contact's depth is left out of its force
  // unless the push-out would not throw the body off faster than that: held, the body carries
  // a load there (the FEM resting on it), which a capped spring cannot, and an FEM plate sank
  // through the small boxes it rested on. Both are decided on the rigid body under the
  // contacts' start forces (the nodes moving with it, so that the springs' own response
  // neither pushes nor pulls), gravity and the supports. (With the nodes at their start
  // velocities instead, a plate node leaving a held box made the springs lift the box off its
  // support: the support dropped, the box gave way, and node and box bounced with a period
  // of two substeps.) The supports are dampers towards bodies the coupling does not move,
  // applied as solved in: whatever the FEM's end state, they take energy out.
  const bool onGround = held(pi);
  for (const int c : contactsOf(pi)) {
    ImplicitContact& ic = implicit_[static_cast<std::size_t>(c)];
    if (ic.active) setUncapped(ic, onGround && ic.capped > 0.0);
  }
  for (int round = 0; onGround && round < 6; ++round) {
    Vec6 load = Vec6::Zero();
    for (const int c : contactsOf(pi)) {
      const ImplicitContact& ic = implicit_[static_cast<std::size_t>(c)];
      if (ic.active) load.noalias() -= pointMap(ic.arm).transpose() * (ic.f0 + ic.c * (ic.vbar0 - ic.vr0));
    }
    const Vec6 dv = supportedChange(pi, load, h);
    bool changed = false;
    for (const int c : contactsOf(pi)) {
      ImplicitContact& ic = implicit_[static_cast<std::size_t>(c)];
      if (!ic.active || !ic.uncapped) continue;
      if (ic.normal.dot(ic.vbar0 - (ic.vr0 + pointMap(ic.arm) * dv)) > def_.contact.maxPushVelocity) {
        setUncapped(ic, false);
        changed = true;
      }
    }
    if (!changed) break;
  }
}

bool RigidCoupling::limitSlides(std::size_t pi, double h) {
  // Sliding friction's limit from the normal force at the end of the substep, where backward
  // Euler puts the normal impulse (Coulomb's law on impulses), not the start force: under
  // the stiff contact springs of a long substep the start force swings about the load, and
  // a box sliding on a slab at 1/60 s ticks slowed about 20 % faster than mu_k g. The end
  // force is predicted with the rigid body's backward-Euler step under its contacts without
  // the sliding dampers, the nodes moving on at their start velocities.
  bool slides = false;
  for (const int c : contactsOf(pi)) {
    ImplicitContact& ic = implicit_[static_cast<std::size_t>(c)];
    if (ic.active && ic.slideMu > 0.0) {
      setSlide(ic, 0.0);
      slides = true;
    }
  }
  if (!slides) return false;
  const Mat66 minv = inverseMassMatrix(proxies_[pi]);
  Eigen::PartialPivLU<Mat66> lu;
  const Vec6 dv = predictedChange(pi, h, minv, lu);
  // Each sliding contact's limit, and the rigid body's further change under those limits
  // as constant forces along the slides (on the rigid body, with the relative slide).
  Vec6 rhsSlide = Vec6::Zero();
  for (const int c : contactsOf(pi)) {
    ImplicitContact& ic = implicit_[static_cast<std::size_t>(c)];
    if (!ic.active || !(ic.slideMu > 0.0)) continue;
    const Vec3 u1 = ic.vbar0 - (ic.vr0 + pointMap(ic.arm) * dv);
    const Vec3 f = ic.f0 + ic.c * (ic.vbar0 - ic.vr0) - (h * ic.k + ic.c) * u1;
    ic.cf = ic.slideMu * std::max(0.0, ic.normal.dot(f));  // (the limit, N, until set below)
    rhsSlide.noalias() += h * (pointMap(ic.arm).transpose() * (ic.cf / ic.u0t.norm() * ic.u0t));
  }
  const Vec6 dvSlide = dv + lu.solve(minv * rhsSlide);
  // The damper that gives the limit at the predicted end slide: the limit over the end
  // speed along the start slide; the cap where the slide would stop within the substep.
  // (The limit over the start speed slowed a box more and more weakly as it slowed
  // itself: half of mu_k g at 10 cm/s.)
  for (const int c : contactsOf(pi)) {
    ImplicitContact& ic = implicit_[static_cast<std::size_t>(c)];
    if (!ic.active || !(ic.slideMu > 0.0)) continue;
    const double limit = ic.cf;
    ic.cf = 0.0;
    const Vec3 u1 = ic.vbar0 - (ic.vr0 + pointMap(ic.arm) * dvSlide);
    const double along = u1.dot(ic.u0t) / ic.u0t.norm();
    setSlide(ic, along > 0.0 ? std::min(ic.slideCap, limit / along) : ic.slideCap);
  }
  return true;
}

void RigidCoupling::writeLink(std::size_t bi, std::size_t pi, double h) {
  bf::FemBody& fem = bodies_[bi]->fem();
  std::vector<bf::ExternalRigidLink>& links = fem.externalRigidLinks();
  const Proxy& p = proxies_[pi];
  const Mat66 minv = inverseMassMatrix(p);
  const Vec6 grav = gravityChange(p, h);
  Mat66 hj;
  Vec6 rhs;
  assembleRigid(pi, h, hj, rhs);
  // S^-1 = (I + M^-1 hJ)^-1 M^-1, which also serves a body with an infinite inertia.
  const Eigen::PartialPivLU<Mat66> lu(Mat66::Identity() + minv * hj);
  if (linksUsed_[bi] == links.size()) links.emplace_back();
  bf::ExternalRigidLink& link = links[linksUsed_[bi]++];
  link.nodes.clear();
  link.u.clear();
  Mat66 sInv = lu.solve(minv);
  link.sInverse = 0.5 * (sInv + sInv.transpose());
  link.dv0 = link.sInverse * rhs + lu.solve(grav);
  linkOf_[pi] = static_cast<int>(linksUsed_[bi]) - 1;
  // U, one block per node (first appearance order: deterministic).
  if (slot_.size() < static_cast<std::size_t>(fem.nodeCount())) slot_.resize(static_cast<std::size_t>(fem.nodeCount()), -1);
  for (const int c : contactsOf(pi)) {
    const ImplicitContact& ic = implicit_[static_cast<std::size_t>(c)];
    if (!ic.active) continue;
    const Mat36 bj = h * ((h * ic.k + ic.c) * pointMap(ic.arm));
    for (int i = 0; i < ic.count; ++i) {
      const auto node = ic.nodes[static_cast<std::size_t>(i)];
      std::int32_t& sl = slot_[static_cast<std::size_t>(node)];
      if (sl < 0) {
        sl = static_cast<std::int32_t>(link.nodes.size());
        link.nodes.push_back(node);
        link.u.push_back(Mat36::Zero());
      }
      link.u[static_cast<std::size_t>(sl)] += ic.weights[i] * bj;
    }
  }
  for (std::int32_t node : link.nodes) slot_[static_cast<std::size_t>(node)] = -1;
}

void RigidCoupling::writeSprings(std::size_t bi, double h) {
  bf::FemBody& fem = bodies_[bi]->fem();
  std::vector<bf::ExternalJacobianBlock>& jac = fem.externalJacobian();
  {
    // Room for all of this body's blocks at once, in storage mapped in before it is filled: the
    // list grows with the crack, and doubling it block by block faults each new page in alone.
    std::size_t need = jac.size();
    for (const ImplicitContact& ic : implicit_)
      if (ic.body == static_cast<int>(bi) && ic.active) need += static_cast<std::size_t>(ic.count * ic.count);
    if (need > jac.capacity()) bf::reservePopulated(jac, need + need / 2);
  }
  for (ImplicitContact& ic : implicit_) {
    if (ic.body != static_cast<int>(bi) || !ic.active) continue;
    // Written force f0 + k h vr0 with the blocks (k, c): F = that - k h vbar1 - c (vbar1 - vbar0)
    // is e - B (vbar1 - vr0); the link adds B J dV.
    ic.g = ic.f0 + h * (ic.k * ic.vr0);
    bf::Points& ext = fem.externalForces();
    for (int i = 0; i < ic.count; ++i) {
      ext.col(ic.nodes[static_cast<std::size_t>(i)]) += ic.weights[i] * ic.g;
      for (int j = 0; j < ic.count; ++j) {
        const double w = ic.weights[i] * ic.weights[j];
        jac.push_back({ic.nodes[static_cast<std::size_t>(i)], ic.nodes[static_cast<std::size_t>(j)], w * ic.k,
                       w * ic.c});
      }
    }
    hadForces_[bi] = 1;
  }
}

void RigidCoupling::writeImplicitBody(std::size_t bi, double h, bool first) {
  // A contact's force on its nodes at the end of the substep, u = vbar - vr the relative
  // velocity, B = h k + c:  F = f0 - k h u1 - c (u1 - u0) = e - B u1, e = f0 + c u0.
  // A dynamic rigid body touching one FEM body is eliminated from that body's system
  // (FemBody::externalRigidLinks): with vr1 = vr0 + J dV, its backward-Euler equation
  //   (M + h sum J^T B J) dV = h sum J^T (B (vbar1 - vr0) - e) + h M g
  // gives dV = S^-1 U^T v1 + dv0, S = M + h sum J^T B J, U_i = h sum_c w_ic B_c J_c. Other
  // rigid bodies (static, kinematic, or touching several FEM bodies) keep their velocity
  // within the substep and take the reaction afterwards.
  bf::FemBody& fem = bodies_[bi]->fem();
  // From scratch: a rewrite after a solve must leave nothing of the contacts it dropped.
  if (hadForces_[bi]) {
    fem.clearExternalForces();
    hadForces_[bi] = 0;
  }
  fem.externalJacobian().clear();
  linksUsed_[bi] = 0;
  for (std::size_t pi = 0; pi < proxies_.size(); ++pi) {
    if (linkBody_[pi] != static_cast<int>(bi)) continue;
    linkOf_[pi] = -1;
    if (!proxies_[pi].dynamic) continue;
    if (first && def_.contact.speculative) predictSpeculative(pi, h);
    const auto group = contactsOf(pi);
    if (std::none_of(group.begin(), group.end(), [&](int c) { return implicit_[static_cast<std::size_t>(c)].active; }))
      continue;  // no contact in the system this substep
    decideUncapped(pi, h);
    limitSlides(pi, h);
    writeLink(bi, pi, h);
  }
  std::vector<bf::ExternalRigidLink>& links = fem.externalRigidLinks();
  if (links.size() > linksUsed_[bi]) links.resize(linksUsed_[bi]);  // unused ones drop
  writeSprings(bi, h);
  addStackLoads(bi);
}

RigidCoupling::Vec6 RigidCoupling::linkVelocityChange(std::size_t pi) const {
  if (linkOf_[pi] < 0) return Vec6::Zero();
  const bf::FemBody& fem = bodies_[static_cast<std::size_t>(linkBody_[pi])]->fem();
  return fem.externalRigidLinkList()[static_cast<std::size_t>(linkOf_[pi])].velocityChange(fem.nodes().velocities);
}

Vec3 RigidCoupling::contactVelocity(const ImplicitContact& ic) const {
  const bf::Points& v = bodies_[static_cast<std::size_t>(ic.body)]->fem().nodes().velocities;
  Vec3 vbar = Vec3::Zero();
  for (int i = 0; i < ic.count; ++i) vbar += ic.weights[i] * v.col(ic.nodes[static_cast<std::size_t>(i)]);
  return vbar;
}

double RigidCoupling::gapAtEnd(const ImplicitContact& ic, const Vec6& dv, double h) const {
  // The nodes moving along `normal` (away from the rigid body) open the gap.
  return ic.gap0 + h * ic.normal.dot(contactVelocity(ic) - (ic.vr0 + pointMap(ic.arm) * dv));
}

bool RigidCoupling::pushesAtEnd(const ImplicitContact& ic, const Vec6& dv, double h) const {
  const Vec3 vbar = contactVelocity(ic);
  const Vec3 vr1 = ic.vr0 + pointMap(ic.arm) * dv;
  // The linear spring's force at the end state (what afterSubstep would exchange). The same
  // linear model as the solve's: with the exact geometry instead, the set need not settle.
  const Vec3 f = ic.f0 + ic.c * (ic.vbar0 - ic.vr0) - (h * ic.k + ic.c) * (vbar - vr1);
  return ic.normal.dot(f) > 0.0;
}

bool RigidCoupling::reachesInFreeFlight(const Candidate& c, const Proxy& p, const Vec3& x, const Vec3& vNode,
                                        double h) const {
  // Sampled along the substep, not at its end only: a thin slab a fast ball would pass
  // right through is inside it halfway.
  constexpr int kSamples = 8;
  const Vec3 v1 = p.v + (p.dynamic ? Vec3(h * p.gravity) : Vec3::Zero());
  for (int k = 1; k <= kSamples; ++k) {
    const double t = h * k / kSamples;
    const Vec3 xt = p.x + t * v1;
    bf::Mat3 rt = p.r;
    const double angle = p.w.norm() * t;
    if (angle > 0.0) rt = Eigen::AngleAxisd(angle, p.w.normalized()).toRotationMatrix() * p.r;
    // The node's position in the rigid body's frame at t, mapped to its start frame.
    const Vec3 local = rt.transpose() * (x + t * vNode - xt);
    double d;
    Vec3 n;
    if (distance(c, p, p.x + p.r * local, d, n) && d < 0.0) return true;
  }
  return false;
}

bool RigidCoupling::rewriteAfterSolve(bf::FemBody& body, int round) {
  std::size_t bi = 0;
  while (bi < bodies_.size() && &bodies_[bi]->fem() != &body) ++bi;
  if (bi == bodies_.size()) return false;
  const bool any = std::any_of(implicit_.begin(), implicit_.end(), [&](const ImplicitContact& ic) {
    return ic.body == static_cast<int>(bi) && ic.oneSided();
  });
  if (!any) return false;  // nothing one-sided on this body
  const double h = hImplicit_;
  linkDv_.assign(proxies_.size(), Vec6::Zero());
  for (std::size_t pi = 0; pi < proxies_.size(); ++pi) {
    if (linkBody_[pi] != static_cast<int>(bi)) continue;
    // A dynamic body with no contact in the system yet takes its step without the FEM: under
    // gravity and its supports (a box set down on a slab falls onto it within the substep).
    if (linkOf_[pi] < 0 && proxies_[pi].dynamic)
      linkDv_[pi] = held(pi) ? supportedChange(pi, Vec6::Zero(), h) : gravityChange(proxies_[pi], h);
    else
      linkDv_[pi] = linkVelocityChange(pi);
  }
  // An active set: a look-ahead spring is in the system where it pushes at the end state.
  // A dropped one is asked again at the next end state (the rigid body
  // may go deeper without it).
  bool changed = false;
  // A speculative one joins where the end state would put it inside by more than the capped
  // push-out removes in two substeps (three where predictSpeculative already took the rigid
  // body's own step with the FEM's start velocities: what that missed by less, the next
  // substeps push out), and stays for the substep: contacts only accumulate, as the solver's
  // own ground contacts do, so the set settles in a round or two instead of cycling. (At one
  // substep's push-out the shatter benchmark's crater took a second solve in most frames, 19
  // % more time a frame; at these bounds one in fifteen, the same time.)
  for (ImplicitContact& ic : implicit_) {
    if (ic.body != static_cast<int>(bi) || !ic.oneSided()) continue;
    const Vec6& dv = linkDv_[static_cast<std::size_t>(ic.proxy)];
    const double enter = (linkOf_[static_cast<std::size_t>(ic.proxy)] >= 0 ? 3.0 : 2.0) * speculativeEntry(h);
    ic.wanted = ic.speculative ? ic.active || gapAtEnd(ic, dv, h) < -enter : pushesAtEnd(ic, dv, h);
    changed = changed || ic.wanted != ic.active;
  }
  if (!changed) return false;
  // The last solve the substep allows must not pull: if the set has not settled by then, it
  // goes without look-ahead springs (the penetrating contacts catch the rigid body next).
  // Speculative ones keep the last verdict: dropping them all would let what rests go in.
  const bool last = round + 1 >= bf::ExternalEndCheck::kMaxRounds;
  for (ImplicitContact& ic : implicit_)
    if (ic.body == static_cast<int>(bi) && ic.oneSided()) ic.active = ic.wanted && !(last && ic.lookAhead);
  writeImplicitBody(bi, h);
  return true;
}

BF_BULLET_END
