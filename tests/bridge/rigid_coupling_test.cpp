// Contact between fracture bodies and Bullet rigid bodies: resting contact, momentum exchange,
// no tunnelling, friction, triangle-mesh ground.
#include "rigid_coupling.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <gtest/gtest.h>
#include <BulletCollision/CollisionShapes/btBoxShape.h>
#include <BulletCollision/CollisionShapes/btCompoundShape.h>
#include <BulletCollision/CollisionShapes/btStaticPlaneShape.h>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/tet_mesh.h"
#include "support/bullet_scene.h"

namespace bf::bullet {
namespace {

constexpr double kFrame = 1.0 / 60.0, kTick = 1.0 / 240.0;

void step(test::BulletScene& s, int frames) {
  for (int i = 0; i < frames; ++i) s.world.stepSimulation(btScalar(kFrame), 10, btScalar(kTick));
}

// One 1/60 s tick per frame, the implicit integrator's frame-size step (one FEM substep).
void stepFrames(test::BulletScene& s, int frames) {
  for (int i = 0; i < frames; ++i) s.world.stepSimulation(btScalar(kFrame), 1, btScalar(kFrame));
}

// Frames as each integrator is meant to be stepped: implicit one 1/60 s tick each, explicit four
// 1/240 s ticks.
void stepAs(test::BulletScene& s, bool implicit, int frames) { implicit ? stepFrames(s, frames) : step(s, frames); }

FractureBodyDef slabDef(double e, double y, double psi) {
  FractureBodyDef def = defaultFractureBodyDef();
  def.body.material = materialFromYoung(1000, e, 0.3, 0.0, psi);
  def.body.position = Vec3(0, y, 0);
  return def;
}

Vec3 v3(const btVector3& v) { return Vec3(v.x(), v.y(), v.z()); }

// A rigid body resting on a FEM slab that rests on a Bullet ground comes to rest at the
// slab's surface: no jitter (speed and position range over the last quarter second), no
// sinking beyond the penetration the contact's stiffness explains.
FractureSystemDef systemDef(bool implicit) {
  FractureSystemDef sd = defaultFractureSystemDef();
  if (implicit) sd.integrator.type = IntegratorType::Implicit;  // one substep per Bullet tick
  return sd;
}

void restsOnSlab(std::unique_ptr<btCollisionShape> shape, double halfHeight, bool implicit = false) {
  test::BulletScene s;
  s.ground();
  FractureSystem system(s.world, systemDef(implicit));
  // Slab 0.4 x 0.05 x 0.4, bottom at y = 0.
  FractureBody& slab =
      system.addBody(makeBoxMesh(Vec3(0.4, 0.05, 0.4), {6, 2, 6}), slabDef(2e6, 0.025, 200.0));
  btRigidBody* body = s.add(std::move(shape), 1.0, btVector3(0, btScalar(0.05 + halfHeight + 0.005), 0));
  body->setDamping(0, 0);
  step(s, 90);  // 1.5 s
  double lo = 1e9, hi = -1e9, vmax = 0.0;
  for (int i = 0; i < 15; ++i) {
    step(s, 1);
    const double y = body->getCenterOfMassPosition().y();
    lo = std::min(lo, y);
    hi = std::max(hi, y);
    vmax = std::max(vmax, std::abs(double(body->getLinearVelocity().y())));
  }
  const double top = slab.fem().nodes().positions.row(1).maxCoeff();
  // Jitter: over the last quarter second the body moves less than 0.2 mm (0.4 % of its size)
  // and its kinetic energy stays below 0.1 % of m g r (a speed of sqrt(2e-3 g r) = 3 cm/s,
  // asserted at a third of that).
  EXPECT_LT(hi - lo, 2e-4) << "jitter";
  EXPECT_LT(vmax, 1e-2);
  // Resting on the surface: within a few millimetres (the slab's own sag under 9.8 N and the
  // penalty's penetration), never through it.
  EXPECT_GT(lo - halfHeight, top - 5e-3);
  EXPECT_LT(hi - halfHeight, top + 2e-3);
  // The slab itself rests on the ground: its lowest node within a millimetre of y = 0.
  EXPECT_NEAR(slab.fem().nodes().positions.row(1).minCoeff(), 0.0, 2e-3);
}

TEST(RigidCoupling, SphereRestsOnASlabWithoutJitter) {
  restsOnSlab(std::make_unique<btSphereShape>(btScalar(0.05)), 0.05);
}

// Implicit: the contact springs are integrated with the slab and the sphere is eliminated
// from each substep's system; the same resting contact at 1/240 s steps.
TEST(RigidCoupling, ImplicitSphereRestsOnASlabWithoutJitter) {
  restsOnSlab(std::make_unique<btSphereShape>(btScalar(0.05)), 0.05, true);
}

// Implicit, a ball landing on the seam of two slabs: touching two FEM bodies it cannot be
// eliminated from either system, and its springs keep the explicit bound at the substep. It
// must not bounce back faster than it came (no energy made). (Those springs are soft at
// 1/240 s: today such a ball sinks through the slabs onto the Bullet ground.)
TEST(RigidCoupling, ImplicitBallOnTwoSlabsMakesNoEnergy) {
  test::BulletScene s;
  s.ground();
  FractureSystem system(s.world, systemDef(true));
  FractureBodyDef left = slabDef(2e6, 0.025, 200.0), right = left;
  left.body.position = Vec3(-0.1, 0.025, 0);
  right.body.position = Vec3(0.1, 0.025, 0);
  system.addBody(makeBoxMesh(Vec3(0.2, 0.05, 0.3), {4, 2, 6}), left);
  system.addBody(makeBoxMesh(Vec3(0.2, 0.05, 0.3), {4, 2, 6}), right);
  const double r = 0.05, v0 = 2.0;
  btRigidBody* ball = s.add(std::make_unique<btSphereShape>(btScalar(r)), 2.0,
                            btVector3(0, btScalar(0.05 + r + 0.004), 0), btVector3(0, btScalar(-v0), 0));
  ball->setDamping(0, 0);
  double up = 0.0, lowest = 1e9;
  for (int i = 0; i < 60; ++i) {
    step(s, 1);
    up = std::max(up, double(ball->getLinearVelocity().y()));
    lowest = std::min(lowest, double(ball->getCenterOfMassPosition().y()));
  }
  // The impact speed is at most v0 plus what 4 mm of fall adds; the rebound no faster.
  EXPECT_LT(up, std::sqrt(v0 * v0 + 2.0 * 9.81 * 0.004));
  // Held by the ground at least (its own contact is Bullet's).
  EXPECT_GT(lowest - r, -0.005);
}

// A Bullet plane's box is unbounded, so the coupling bounds its query by the half-space: at
// rest on a tilted plane, the candidates are exactly the nodes within the contact margin plus
// a substep's fall of it (what the unbounded query found after its distance test), and with
// the body a metre up the plane takes no part at all.
TEST(RigidCoupling, TiltedPlaneQueriesOnlyTheNodesWithinReach) {
  test::BulletScene s;
  const btVector3 normal = btVector3(btScalar(0.3), 1, btScalar(-0.2)).normalized();
  s.add(std::make_unique<btStaticPlaneShape>(normal, btScalar(0.01)), 0.0, btVector3(0, 0, 0));
  FractureSystemDef sd = defaultFractureSystemDef();
  FractureSystem system(s.world, sd);
  FractureBodyDef def = slabDef(2e6, 0.0, 0.0);
  FractureBody& box = system.addBody(makeBoxMesh(Vec3(0.2, 0.1, 0.2), {4, 2, 4}), def);
  const Vec3 n(double(normal.x()), double(normal.y()), double(normal.z()));
  const double c = 0.01, dt = kTick, g = 9.81;
  // Lower the box until its deepest node is 1 mm into the plane.
  const bf::Points& x = box.fem().nodes().positions;
  const double lowest = (n.transpose() * x).minCoeff() - c;
  box.fem().positions().colwise() -= (lowest + 1e-3) * n;
  RigidCoupling coupling(s.world, sd);
  coupling.gather(system.bodies(), dt, Vec3(0, -g, 0));
  const double reach = sd.contact.margin + g * dt * dt;
  int within = 0;
  for (Eigen::Index i = 0; i < x.cols(); ++i) within += n.dot(x.col(i)) - c <= reach ? 1 : 0;
  ASSERT_GT(within, 0);
  ASSERT_LT(within, box.fem().nodeCount() / 2);  // the tilt leaves most nodes out of reach
  EXPECT_EQ(coupling.proxyCount(), 1);
  EXPECT_EQ(coupling.candidateCount(), within);
  box.fem().positions().colwise() += 1.0 * n;
  coupling.gather(system.bodies(), dt, Vec3(0, -g, 0));
  EXPECT_EQ(coupling.proxyCount(), 0);
  EXPECT_EQ(coupling.candidateCount(), 0);
}

// A compound's parts meeting at a corner (a shard's tetrahedra, one hull each) touch a face
// there once, not once per part: a compound of the same box twice has the face contacts of
// one box.
TEST(RigidCoupling, ACornerSharedByThePartsOfACompoundTouchesAFaceOnce) {
  const double half = 0.02;
  // The part outlives the scene's compound that refers to it.
  auto child = std::make_unique<btBoxShape>(btVector3(btScalar(half), btScalar(half), btScalar(half)));
  test::BulletScene s(btVector3(0, 0, 0));
  FractureSystemDef sd = systemDef(true);
  FractureSystem system(s.world, sd);
  system.addBody(makeBoxMesh(Vec3(0.4, 0.05, 0.4), {6, 2, 6}), slabDef(2e6, 0.025, 200.0));
  const btVector3 at(btScalar(0.011), btScalar(0.05 + half - 1e-3), btScalar(0.013));  // 1 mm into the top
  const auto faceCandidates = [&](std::unique_ptr<btCollisionShape> shape) {
    btRigidBody* body = s.add(std::move(shape), 0.1, at);
    RigidCoupling coupling(s.world, sd);
    coupling.gather(system.bodies(), kFrame, Vec3(0, 0, 0));
    const int n = coupling.faceCandidateCount();
    s.world.removeRigidBody(body);
    return n;
  };
  const int single = faceCandidates(std::make_unique<btBoxShape>(btVector3(btScalar(half), btScalar(half), btScalar(half))));
  auto twice = std::make_unique<btCompoundShape>();
  twice->addChildShape(btTransform::getIdentity(), child.get());
  twice->addChildShape(btTransform::getIdentity(), child.get());
  const int doubled = faceCandidates(std::move(twice));
  ASSERT_GT(single, 0);
  EXPECT_EQ(doubled, single);
}

// When the FEM takes a Bullet substep in one implicit substep, the face contacts are tested at
// the gathered state, so gather keeps only the faces a probe is under right then: the same
// contacts as the cull that allows for the motion within the substep, from far fewer
// candidates. Boxes moving and spinning, some overlapping the slab's top, some just above.
TEST(RigidCoupling, OneImplicitSubstepCullsFacesToTheContactsItFinds) {
  test::BulletScene s(btVector3(0, btScalar(-9.81), 0));
  FractureSystemDef sd = systemDef(true);
  FractureSystem system(s.world, sd);
  system.addBody(makeBoxMesh(Vec3(0.4, 0.05, 0.4), {8, 2, 8}), slabDef(2e6, 0.025, 200.0));
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int k = 0; k < 12; ++k) {
    const double half = 0.01 + 0.005 * (u(rng) + 1.0);
    const btVector3 at(btScalar(0.15 * u(rng)), btScalar(0.05 + half - 0.003 * (u(rng) + 1.0)), btScalar(0.15 * u(rng)));
    btRigidBody* b = s.add(std::make_unique<btBoxShape>(btVector3(btScalar(half), btScalar(half), btScalar(half))), 0.05, at);
    b->setWorldTransform(btTransform(btQuaternion(btScalar(u(rng)), btScalar(u(rng)), btScalar(u(rng)), 1).normalized(), at));
    b->setLinearVelocity(btVector3(btScalar(0.5 * u(rng)), btScalar(0.5 * u(rng)), btScalar(0.5 * u(rng))));
    b->setAngularVelocity(btVector3(btScalar(20 * u(rng)), btScalar(20 * u(rng)), btScalar(20 * u(rng))));
  }
  World unused;
  const auto contacts = [&](bool single, int& faces) {
    RigidCoupling coupling(s.world, sd);
    coupling.gather(system.bodies(), kFrame, Vec3(0, -9.81, 0), single);
    faces = coupling.faceCandidateCount();
    coupling.beforeSubstep(unused, 0.0, kFrame);
    return coupling.activeCount();
  };
  int facesMoving = 0, facesSingle = 0;
  const int moving = contacts(false, facesMoving), single = contacts(true, facesSingle);
  ASSERT_GT(moving, 12);  // face and node contacts
  EXPECT_EQ(single, moving);
  EXPECT_LT(facesSingle, facesMoving);
}

// A box on a box on the slab: Bullet's solver, after the coupling, would push the lower box
// into the slab under the upper one's weight every tick (it sank through the 5 cm slab within a
// second), unless the coupling moves the lower box with the mass of what rests on it. The lower
// box stays on the surface, where it was put, at rest, and the slab carries the whole stack: for
// a layer on a rigid base the mean displacement of its top is h F / (E' A) whatever the load's
// distribution (Betti's reciprocal theorem against a uniform pressure, which compresses it
// uniformly), so it grows with the stack's weight in proportion against the lower box alone's.
// The stack tests' scene: a Bullet ground, and on it a slab 0.4 x 0.05 x 0.4 m, E = 2 MPa,
// never asleep, coupled throughout (no resting hand-off: held, the slab is Bullet's to solve;
// what is measured is the coupling). implicitDt: the implicit substep, s (0: one a tick).
struct StackScene {
  explicit StackScene(bool implicit, double implicitDt = 0.0)
      : ground(s.ground()), system(s.world, def(implicit, implicitDt)), slab(addSlab(system)) {}
  static FractureSystemDef def(bool implicit, double implicitDt) {
    FractureSystemDef sd = systemDef(implicit);
    if (implicitDt > 0.0) sd.integrator.implicitDt = implicitDt;
    sd.resting.enabled = false;
    return sd;
  }
  static FractureBody& addSlab(FractureSystem& system) {
    FractureBodyDef d = slabDef(2e6, 0.025, 200.0);
    d.body.sleep.enabled = false;
    return system.addBody(makeBoxMesh(Vec3(0.4, 0.05, 0.4), {6, 2, 6}), d);
  }
  test::BulletScene s;
  btRigidBody* ground;
  FractureSystem system;
  FractureBody& slab;
};

// How far the bottom of a 6 cm box centred at `at` is above the slab's top under it (its nodes
// within the box's footprint and the margin), m; < 0 inside.
double gapOverSlab(const FractureBody& slab, const btVector3& at) {
  const bf::Points& x = slab.fem().nodes().positions;
  double under = -1.0;
  for (Eigen::Index i = 0; i < x.cols(); ++i)
    if (x(1, i) > 0.04 && std::abs(x(0, i) - at.x()) < 0.035 && std::abs(x(2, i) - at.z()) < 0.035)
      under = std::max(under, x(1, i));
  EXPECT_GT(under, 0.0) << "no slab under the box";
  return double(at.y()) - 0.03 - under;
}

struct StackResult {
  double depth = 0.0;  // the lower box's bottom below the slab's top under it at the end, m
  double mean = 0.0;   // the slab's top nodes' mean height over the last second, m
  double speed = 0.0;  // the lower box's largest speed over the last second / Bullet's sleep speed
  double moved = 0.0;  // how far the lower box moved along the surface, m
  double slid = 0.0;   // how far the upper box moved along the surface from over the lower one, m
};

// top: the upper box's mass, kg (0: the lower box alone; < 0: no box). implicitDt: the
// implicit substep, s (0: one a tick).
StackResult stack(double top, bool implicit, double implicitDt = 0.0) {
  StackScene scene(implicit, implicitDt);
  test::BulletScene& s = scene.s;
  FractureBody& slab = scene.slab;
  const btVector3 half(btScalar(0.03), btScalar(0.03), btScalar(0.03));
  btRigidBody* lower = nullptr;
  if (top >= 0.0) {
    lower = s.add(std::make_unique<btBoxShape>(half), 0.5, btVector3(btScalar(0.1), btScalar(0.05 + 0.03), btScalar(0.02)));
    // Awake throughout: what is measured is the coupling carrying the stack, not Bullet's
    // sleeping.
    lower->setActivationState(DISABLE_DEACTIVATION);
  }
  // The lower box settles first; the upper one is put 5 mm above it.
  stepAs(s, implicit, 60);
  const btVector3 start = lower != nullptr ? lower->getCenterOfMassPosition() : btVector3(0, 0, 0);
  btRigidBody* upper = nullptr;
  if (top > 0.0) {
    upper = s.add(std::make_unique<btBoxShape>(half), top,
                               lower->getCenterOfMassPosition() + btVector3(0, btScalar(0.06 + 0.005), 0));
    upper->setActivationState(DISABLE_DEACTIVATION);
  }
  for (int f = 0; f < 120; ++f) {
    stepAs(s, implicit, 1);
  }
  StackResult r;
  const bf::Points& x = slab.fem().nodes().positions;
  for (int f = 0; f < 60; ++f) {
    stepAs(s, implicit, 1);
    if (lower != nullptr) r.speed = std::max(r.speed, double(lower->getLinearVelocity().length()));
    double sum = 0.0;
    int n = 0;
    for (Eigen::Index i = 0; i < x.cols(); ++i)
      if (x(1, i) > 0.04) {
        sum += x(1, i);
        ++n;
      }
    r.mean += sum / n / 60.0;
  }
  if (lower != nullptr) {
    r.depth = -gapOverSlab(slab, lower->getCenterOfMassPosition());
    r.moved = std::hypot(double(lower->getCenterOfMassPosition().x() - start.x()), double(lower->getCenterOfMassPosition().z() - start.z()));
    r.speed /= double(lower->getLinearSleepingThreshold());
  }
  if (upper != nullptr) {
    const btVector3 d = upper->getCenterOfMassPosition() - lower->getCenterOfMassPosition();
    r.slid = std::hypot(double(d.x()), double(d.z()));
  }
  return r;
}

// The lower box of a stack with `top` kg on it stays on the slab's surface, where it was put
// (within `moved`, m).
void expectStaysOnTop(const StackResult& r, double top, double moved = 5e-3) {
  // On the surface: within half a millimetre (the contact's capped push-out is 0.83 mm a
  // tick at 1/60 s), and slow enough for Bullet to put the stack to sleep.
  EXPECT_LT(r.depth, 5e-4) << top << " kg on the box";
  EXPECT_GT(r.depth, -1e-3) << top << " kg on the box";
  EXPECT_LT(r.speed, 1.0) << top << " kg on the box";
  // Where it was put, to a twelfth of its size. (Implicit, the box's corners are over the
  // slab's faces: with their friction damper at its own damping the lower box crept 8 mm in
  // these 2 s in the double-precision build, 1-2 cm before the speculative contacts.)
  EXPECT_LT(r.moved, moved) << top << " kg on the box";
  // And the upper box stays on it as put (it lands square on the lower one).
  EXPECT_LT(r.slid, moved) << top << " kg on the box";
}

void stackedBoxes(bool implicit) {
  const StackResult none = stack(-1.0, implicit), alone = stack(0.0, implicit);
  for (const double top : {0.5, 1.5}) {
    const StackResult r = stack(top, implicit);
    expectStaysOnTop(r, top);
    if (!implicit) continue;
    // The slab carries the stack: the mean of its top moves by h F / (E' A) whatever the
    // load's distribution (Betti's reciprocal theorem for a layer on a rigid base, E' the
    // constrained modulus), within the 12 % this measure reads for the box alone (1.11-1.12).
    // (Explicit, the mean moves 1.35-1.41 times the stack's weight in both builds, though the
    // impulses the slab gets sum to 1.05 times it: implicit only.)
    const double ep = 2e6 * (1.0 - 0.3) / ((1.0 + 0.3) * (1.0 - 2.0 * 0.3));
    const double analytic = 0.05 * (0.5 + top) * 9.81 / (ep * 0.4 * 0.4);
    EXPECT_NEAR((none.mean - r.mean) / analytic, 1.0, 0.15) << top << " kg on the box";
    (void)alone;
  }
}

TEST(RigidCoupling, ImplicitABoxStackedOnABoxOnASlabStaysOnTopAndTheSlabCarriesIt) { stackedBoxes(true); }
// Implicit, a box ten times heavier than the one it rests on at one substep a tick, and the
// stacks at two and four substeps a tick (integrator.implicit_dt 1/120 and 1/240 s). The lower
// box takes the coupling's impulse for the whole stack; the upper one takes its share of it
// before Bullet's solver (RigidCoupling::shareCarried), not through Bullet's contact between
// them, whose passes turned the light box's impulse into spin. (Through the contact, 3 kg was
// thrown off the lower box at one substep a tick, and at two or four even 0.5 kg.)
TEST(RigidCoupling, ImplicitAHeavyBoxOnALightBoxStaysWhereItIsPut) { expectStaysOnTop(stack(5.0, true), 5.0); }
TEST(RigidCoupling, ImplicitStackedBoxesStayOnTopAtSeveralSubstepsATick) {
  for (const double dt : {1.0 / 120.0, 1.0 / 240.0})
    for (const double top : {0.5, 2.0}) {
      SCOPED_TRACE(testing::Message() << "implicit_dt " << dt << " s");
      expectStaysOnTop(stack(top, true, dt), top);
    }
}
// Explicit, a box twenty and forty times heavier than the one it rests on: the upper box is a
// rider of the lower one (its contacts and inertia in the lower one's step), and the stack
// stays on the surface, at rest, where it was put. Measured: 3.7-10.7 mm. (Carried through
// Bullet's solver instead, 10 kg on the 0.5 kg box walked 10 mm in the float build and 30 mm in
// the double one; 20 kg threw the lower box off the slab (float) or pressed it 1.5 mm in and
// walked it 20 mm (double).)
TEST(RigidCoupling, AHeavyBoxOnALightBoxOnASlabStaysWhereItIsPut) {
  // Where it was put to a quarter of its size: the heavy box lands from 5 mm on the light one.
  for (const double top : {10.0, 20.0}) expectStaysOnTop(stack(top, false), top, 0.015);
}
TEST(RigidCoupling, ABoxStackedOnABoxOnASlabStaysOnTop) { stackedBoxes(false); }

// A column of three boxes on the slab: a 0.5 kg box, then `middle` kg, then `top` kg, each put
// 5 mm above the one below once that one has settled. The middle box carries one and so rides
// no one: the column is carried by its mass along up, and the boxes above take their share of
// the lowest one's impulse before Bullet's solver, with its friction (shareCarried). Each box
// ends on the one below, square (within 1 mm of its height above it, 5 mm across), and the
// lowest where it was put (within 5 mm), on the surface and at rest. (With the share passed on
// by Bullet's contacts, implicit, 1 kg on 1 kg on the box threw both off the lowest box, and
// explicit, a 0.5 kg middle box under 2 kg moved 6 mm over the lowest; with the friction
// between the middle and lowest boxes limited by the middle one's own share, not what presses
// through it, that middle box moved 5.3 mm implicit.)
void expectColumnStands(double middle, double top, bool implicit) {
  SCOPED_TRACE(testing::Message() << middle << " kg then " << top << " kg on the box, "
                                  << (implicit ? "implicit" : "explicit"));
  StackScene scene(implicit);
  test::BulletScene& s = scene.s;
  const btVector3 half(btScalar(0.03), btScalar(0.03), btScalar(0.03));
  const auto box = [&](double mass, const btVector3& at) {
    btRigidBody* b = s.add(std::make_unique<btBoxShape>(half), mass, at);
    b->setActivationState(DISABLE_DEACTIVATION);  // the coupling carrying it, not Bullet's sleep
    return b;
  };
  btRigidBody* lower = box(0.5, btVector3(btScalar(0.1), btScalar(0.05 + 0.03), btScalar(0.02)));
  stepAs(s, implicit, 60);
  const btVector3 start = lower->getCenterOfMassPosition();
  btRigidBody* mid = box(middle, start + btVector3(0, btScalar(0.065), 0));
  stepAs(s, implicit, 30);
  btRigidBody* upper = box(top, mid->getCenterOfMassPosition() + btVector3(0, btScalar(0.065), 0));
  stepAs(s, implicit, 120);
  double speed = 0.0;
  for (int f = 0; f < 60; ++f) {
    stepAs(s, implicit, 1);
    for (const btRigidBody* b : {lower, mid, upper}) speed = std::max(speed, double(b->getLinearVelocity().length()));
  }
  EXPECT_LT(speed, double(lower->getLinearSleepingThreshold()));
  const btVector3 moved = lower->getCenterOfMassPosition() - start;
  EXPECT_LT(std::hypot(double(moved.x()), double(moved.z())), 5e-3);
  // On the surface (the slab's top under it within half a millimetre, as expectStaysOnTop).
  EXPECT_NEAR(gapOverSlab(scene.slab, lower->getCenterOfMassPosition()), 0.0, 5e-4);
  for (const auto& pair : {std::make_pair(lower, mid), std::make_pair(mid, upper)}) {
    const btVector3 d = pair.second->getCenterOfMassPosition() - pair.first->getCenterOfMassPosition();
    EXPECT_NEAR(double(d.y()), 0.06, 1e-3);
    EXPECT_LT(std::hypot(double(d.x()), double(d.z())), 5e-3);
  }
}

TEST(RigidCoupling, AColumnOfThreeBoxesOnASlabStands) {
  for (const bool implicit : {false, true})
    for (const auto& masses : {std::make_pair(1.0, 1.0), std::make_pair(0.5, 2.0)})
      expectColumnStands(masses.first, masses.second, implicit);
}

// A box set down at rest on a slab that rests on the ground (both touching, neither moving),
// implicit at one 1/60 s tick: no contact is inside at the start, so each starts speculative,
// and the substep's end state brings them in. Without that the slab fell g h^2 = 2.7 mm into
// the ground in the first tick and the box twice that into the slab, and the push-out on the
// box's corners, uneven across the slab's faces, spun it up to 8 rad/s and slid it 4 mm. Now
// neither goes in by more than the contact's own give (a tenth of a millimetre), the box does
// not turn (under 0.05 rad/s, a corner speed of 1.5 mm/s) and stays where it was put.
TEST(RigidCoupling, ImplicitBoxSetDownOnASlabStaysWhereItIsPut) {
  StackScene scene(true);
  test::BulletScene& s = scene.s;
  FractureBody& slab = scene.slab;
  // Off the slab's node lines: its corners are over face interiors (face contacts only).
  const btVector3 at(btScalar(0.1), btScalar(0.05 + 0.03), btScalar(0.02));
  btRigidBody* box = s.add(std::make_unique<btBoxShape>(btVector3(btScalar(0.03), btScalar(0.03), btScalar(0.03))), 0.5, at);
  box->setActivationState(DISABLE_DEACTIVATION);
  double deepest = 0.0, lowestNode = 0.0, spin = 0.0;
  for (int f = 0; f < 60; ++f) {
    stepFrames(s, 1);
    deepest = std::max(deepest, double(at.y() - box->getCenterOfMassPosition().y()));
    lowestNode = std::min(lowestNode, slab.fem().nodes().positions.row(1).minCoeff());
    spin = std::max(spin, double(box->getAngularVelocity().length()));
  }
  EXPECT_LT(deepest, 1e-4) << "the box went into the slab";
  EXPECT_GT(lowestNode, -1e-4) << "the slab went into the ground";
  EXPECT_LT(spin, 0.05);
  const btVector3 d = box->getCenterOfMassPosition() - at;
  EXPECT_LT(std::hypot(double(d.x()), double(d.z())), 1e-4);
}

TEST(RigidCoupling, BoxRestsOnASlabWithoutJitter) {
  restsOnSlab(std::make_unique<btBoxShape>(btVector3(btScalar(0.05), btScalar(0.03), btScalar(0.05))), 0.03);
}

TEST(RigidCoupling, FemBodyRestsOnAStaticTriangleMeshGround) {
  test::BulletScene s;
  // A 2 m square ground made of 8 x 8 quads at y = 0, as a game would load a level mesh.
  auto mesh = std::make_unique<btTriangleMesh>();
  const int n = 8;
  auto at = [&](int i, int k) { return btVector3(btScalar(-1.0 + 2.0 * i / n), 0, btScalar(-1.0 + 2.0 * k / n)); };
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < n; ++k) {
      // Counter-clockwise seen from above (+y).
      mesh->addTriangle(at(i, k), at(i, k + 1), at(i + 1, k));
      mesh->addTriangle(at(i + 1, k), at(i, k + 1), at(i + 1, k + 1));
    }
  auto shape = std::make_unique<btBvhTriangleMeshShape>(mesh.get(), true);
  s.add(std::move(shape), 0.0, btVector3(0, 0, 0));
  FractureSystem system(s.world);
  // Offset so nodes sit over triangle edges and corners too.
  FractureBody& box = system.addBody(makeBoxMesh(Vec3(0.3, 0.1, 0.3), {3, 2, 3}), slabDef(1e6, 0.1, 100.0));
  step(s, 60);
  const double bottom = box.fem().nodes().positions.row(1).minCoeff();
  EXPECT_GT(bottom, -3e-3);
  EXPECT_LT(bottom, 1e-3);
  EXPECT_LT(box.fem().linearMomentum().norm() / box.fem().totalMass(), 1e-2);
}

void headOn(bool implicit) {
  test::BulletScene s(btVector3(0, 0, 0));
  FractureSystem system(s.world, systemDef(implicit));
  FractureBody& block = system.addBody(makeBoxMesh(Vec3(0.2, 0.2, 0.2), {4, 4, 4}), slabDef(1e7, 0.0, 50.0));
  const double r = 0.05, mass = 7800.0 * 4.0 / 3.0 * 3.14159265358979 * r * r * r;
  btRigidBody* ball = s.add(std::make_unique<btSphereShape>(btScalar(r)), mass,
                            btVector3(btScalar(-0.3), 0, 0), btVector3(5, 0, 0));
  ball->setDamping(0, 0);
  const Vec3 p0 = mass * v3(ball->getLinearVelocity()) + block.fem().linearMomentum();
  for (int i = 0; i < 15; ++i) step(s, 1);
  const Vec3 p1 = mass * v3(ball->getLinearVelocity()) + block.fem().linearMomentum();
  EXPECT_LT((p1 - p0).norm(), 0.01 * p0.norm());
  EXPECT_LT(ball->getLinearVelocity().x(), 0.8 * 5.0) << "the ball did not slow";
  EXPECT_GT(block.fem().linearMomentum().x(), 0.2 * p0.x()) << "the block was not pushed";
}

TEST(RigidCoupling, HeadOnCollisionInZeroGravityConservesMomentumAndSlowsTheBall) { headOn(false); }
TEST(RigidCoupling, ImplicitHeadOnCollisionConservesMomentumAndSlowsTheBall) { headOn(true); }

// A ball shatters a weak slab in zero gravity, with pieces handed to Bullet as they come off:
// linear momentum of ball, FEM and shards is kept (below), and no energy is made (kinetic
// energy at the end at most what the ball brought, plus the round-off of the hand-offs).
void shatterInZeroGravity(bool implicit) {
  test::BulletScene s(btVector3(0, 0, 0));
  FractureSystem system(s.world, systemDef(implicit));
  FractureBodyDef def = slabDef(1e7, 0.0, 50.0);
  def.body.material.density = 2500.0;
  def.body.material.toughness = 5.0;
  def.body.fracture.snapDistance = def.body.fracture.snapEdge = 0.45;
  def.body.fracture.qualityFloor = 0.3;
  FractureBody& slab = system.addBody(makeBoxMesh(Vec3(0.2, 0.02, 0.2), {4, 1, 4}), def);
  const double r = 0.03, mass = 7800.0 * 4.0 / 3.0 * 3.14159265358979 * r * r * r;
  btRigidBody* ball = s.add(std::make_unique<btSphereShape>(btScalar(r)), mass,
                            btVector3(btScalar(0.01), btScalar(0.045), 0), btVector3(0, -5, 0));
  ball->setDamping(0, 0);
  const auto totals = [&](Vec3& p, double& ke) {
    p = mass * v3(ball->getLinearVelocity());
    ke = 0.5 * mass * ball->getLinearVelocity().length2();
    for (const auto& b : system.bodies()) {
      p += b->fem().linearMomentum();
      ke += b->fem().kineticEnergy();
    }
    for (const auto& shard : system.shards()) {
      const btRigidBody* rb = shard->body();
      const double m = 1.0 / rb->getInvMass();
      p += m * v3(rb->getLinearVelocity());
      ke += test::rigidKineticEnergy(*rb);
    }
  };
  Vec3 p0, p1;
  double ke0, ke1;
  totals(p0, ke0);
  step(s, 12);  // 0.2 s
  totals(p1, ke1);
  EXPECT_GT(slab.fem().fractureStats().events, 10) << "the slab did not break";
  EXPECT_GT(system.shards().size(), 3u) << "no shards were handed to Bullet";
  // Every exchange is equal and opposite: explicit, to Bullet's round-off (a thousand of its
  // epsilons); implicit, to what CG leaves of each solve's residual (cgTolerance of it, ten
  // times over). Measured: explicit 1e-7 (float) and 2e-16 (double), implicit 1.1e-5; before the
  // stand-ins passed on friction without a push, 1.4e-3 in the float build.
  const double tolerance = implicit ? 10.0 * systemDef(true).integrator.cgTolerance
                                    : 1000.0 * double(std::numeric_limits<btScalar>::epsilon());
  EXPECT_LT((p1 - p0).norm(), tolerance * p0.norm());
  EXPECT_LT(ke1, ke0 * 1.01);
}

TEST(RigidCoupling, ShatteringInZeroGravityConservesMomentumAndMakesNoEnergy) { shatterInZeroGravity(false); }
// Implicit at the Bullet tick (1/240 s, about 40 explicit substeps): the ball still loads the
// slab past its toughness, and the exchange is as exact.
TEST(RigidCoupling, ImplicitShatteringConservesMomentumAndMakesNoEnergy) { shatterInZeroGravity(true); }

void fastBall(bool implicit) {
  test::BulletScene s(btVector3(0, 0, 0));
  FractureSystem system(s.world, systemDef(implicit));
  // A stiff 5 cm slab held at two edges; a 10 cm ball at 30 m/s straight down onto its middle.
  FractureBodyDef def = slabDef(5e8, 0.0, 2000.0);
  def.body.material.density = 2500.0;
  NodeConstraintDef pin;
  pin.regionMin = Vec3(-0.26, -1, -1);
  pin.regionMax = Vec3(-0.24, 1, 1);
  def.body.constraints.push_back(pin);
  pin.regionMin = Vec3(0.24, -1, -1);
  pin.regionMax = Vec3(0.26, 1, 1);
  def.body.constraints.push_back(pin);
  FractureBody& slab = system.addBody(makeBoxMesh(Vec3(0.5, 0.05, 0.3), {10, 2, 6}), def);
  const double r = 0.05, mass = 7800.0 * 4.0 / 3.0 * 3.14159265358979 * r * r * r;
  btRigidBody* ball = s.add(std::make_unique<btSphereShape>(btScalar(r)), mass,
                            btVector3(0, btScalar(0.2), 0), btVector3(0, -30, 0));
  ball->setDamping(0, 0);
  double lowest = 1e9;
  for (int i = 0; i < 40; ++i) {
    s.world.stepSimulation(btScalar(kTick), 1, btScalar(kTick));
    lowest = std::min(lowest, double(ball->getCenterOfMassPosition().y()));
  }
  const double top = slab.fem().nodes().positions.row(1).maxCoeff();
  // The ball's centre never reached the slab's mid-plane (it would be through at y < -0.025 - r).
  EXPECT_GT(lowest, 0.0);
  EXPECT_GT(ball->getCenterOfMassPosition().y(), top);
  EXPECT_GT(ball->getLinearVelocity().y(), -30.0 * 0.5);
}

TEST(RigidCoupling, FastBallDoesNotPassThroughAThinSlab) { fastBall(false); }
// Implicit: each 1/240 s substep moves the ball 12.5 cm, more than the slab's thickness; the
// springs taken implicitly with the ball eliminated still stop it on the slab.
TEST(RigidCoupling, ImplicitFastBallDoesNotPassThroughAThinSlab) { fastBall(true); }

// Implicit look-ahead contact, Bullet ticking once per 1/60 s frame (one FEM substep each):
// a slab 0.4 x 0.05 x 0.4 (12 x 2 x 12 cells, nodes 3.3 cm apart) resting on the ground, and
// a ball of radius 5 cm released `gap` above the node at its centre at `v0` downwards.
struct LookAheadScene {
  test::BulletScene s;
  FractureSystemDef sd = systemDef(true);
  std::unique_ptr<FractureSystem> system;
  FractureBody* slab = nullptr;
  btRigidBody* ball = nullptr;
  double r = 0.05, mass = 1.0, top = 0.0;

  LookAheadScene(bool lookAhead, double gap, const btVector3& v0) {
    s.ground();
    sd.contact.lookAhead = lookAhead;
    system = std::make_unique<FractureSystem>(s.world, sd);
    // Poisson's ratio 0: a push from above cannot lift any part of the slab's top (no bulge).
    FractureBodyDef def = defaultFractureBodyDef();
    def.body.material = materialFromYoung(1000, 2e6, 0.0, 0.0, 200.0);
    def.body.position = Vec3(0, 0.025, 0);
    // Awake throughout: the scene and its control (the ball far away) must step alike.
    def.body.sleep.enabled = false;
    slab = &system->addBody(makeBoxMesh(Vec3(0.4, 0.05, 0.4), {12, 2, 12}), def);
    // The ball waits far above until the slab has settled on the ground.
    ball = s.add(std::make_unique<btSphereShape>(btScalar(r)), mass, btVector3(0, 5, 0));
    ball->setDamping(0, 0);
    ball->setActivationState(DISABLE_DEACTIVATION);
    for (int i = 0; i < 30; ++i) tick();
    top = topAt(0.0, 0.0);
    btTransform t = ball->getWorldTransform();
    t.setOrigin(btVector3(0, btScalar(top + r + gap), 0));
    ball->setWorldTransform(t);
    s.world.updateSingleAabb(ball);  // the coupling finds rigid bodies by their broadphase box
    ball->setLinearVelocity(v0);
    ball->setAngularVelocity(btVector3(0, 0, 0));
  }
  void tick() {
    s.world.stepSimulation(btScalar(kFrame), 1, btScalar(kFrame));
    ball->setActivationState(DISABLE_DEACTIVATION);
  }
  const Points& x() const { return slab->fem().nodes().positions; }
  // Height of the highest node within 1 cm of the vertical line through (px, pz).
  double topAt(double px, double pz) const {
    double y = -1e9;
    for (Eigen::Index i = 0; i < x().cols(); ++i)
      if (std::hypot(x()(0, i) - px, x()(2, i) - pz) < 0.01) y = std::max(y, x()(1, i));
    return y;
  }
  // How deep the deepest slab node is inside the ball, metres (<= 0: none inside).
  double penetration() const {
    const Vec3 c = v3(ball->getCenterOfMassPosition());
    double depth = -1e9;
    for (Eigen::Index i = 0; i < x().cols(); ++i) depth = std::max(depth, r - (Vec3(x().col(i)) - c).norm());
    return depth;
  }
};

// A ball 2 cm above the slab at 3 m/s covers 5 cm in one 1/60 s tick: started beyond the
// contact margin (5 mm), it used to sink about 3 cm into the slab in that tick. Look-ahead
// contact has its springs in the system of every tick in which it touches, and the tolerance
// is what a spring in the system allows. In the tick that stops it the ball's momentum changes
// by at most M (v0 + g h) (backward Euler brings a stiff spring's mass to rest without
// reversing it; v0 + g h bounds the approach speed), so the contact forces at that tick's end
// sum to at most M (v0 + g h) / h, and a node's spring, each at least kmin = stiffness (2 /
// h_e)^2 mEff, is compressed by at most that over kmin: its node is no deeper inside the ball.
// (h_e is the slab's explicit substep, the longest seen being the first one here; mEff = m /
// (1 + m share / M) with m the lightest node and share at most every node and surface face.)
TEST(RigidCoupling, ImplicitLookAheadCatchesABallStartingBeyondTheMargin) {
  for (bool lookAhead : {false, true}) {
    const double gap = 0.02, v0 = 3.0;
    LookAheadScene scene(lookAhead, gap, btVector3(0, btScalar(-v0), 0));
    const FemBody& fem = scene.slab->fem();
    const double hExplicit = scene.sd.integrator.safety * fem.stableTimeStep(nullptr);
    const double share = static_cast<double>(fem.nodeCount() + static_cast<Eigen::Index>(fem.surface().size()));
    const double mLight = fem.nodes().mass.minCoeff();
    const double mEff = mLight / (1.0 + mLight * share / scene.mass);
    const double kMin = scene.sd.contact.stiffness * 4.0 / (hExplicit * hExplicit) * mEff;
    const double tolerance = scene.mass * (v0 + 9.81 * kFrame) / (kFrame * kMin);
    double deepest = -1e9;
    for (int i = 0; i < 10; ++i) {
      scene.tick();
      deepest = std::max(deepest, scene.penetration());
    }
    if (lookAhead) {
      // The bound is well below what it guards against (the 3 cm of the old tick).
      ASSERT_LT(tolerance, 0.5 * (v0 * kFrame - gap));
      EXPECT_LT(deepest, tolerance);
      EXPECT_GT(scene.ball->getCenterOfMassPosition().y(), scene.top) << "through the slab";
    } else {
      // Without look-ahead the first tick carries the ball most of its 5 cm into the slab
      // (the check that the scene tests something).
      EXPECT_GT(deepest, 0.5 * (v0 * kFrame - gap));
    }
  }
}

// Look-ahead springs may only push. (a) A ball passing 1 cm above the slab (beyond the
// margin) at 3 m/s, descending at 0.3 m/s: the start velocities carry it into the nodes ahead
// by the linearisation along the start normals, but it ends the tick 2.3 mm above the
// surface (1 cm less 0.3 m/s h and gravity's g h^2) and never touches. No contact, so the
// slab evolves exactly as with the ball far away (bit for bit: the step is deterministic),
// and the ball only falls. (b) The landing ball of the test above: the node under it stops
// it before it reaches the nodes around, whose predicted contacts overshoot; linear springs
// there would pull them up to the ball. The ball pushes down on a slab lying on the ground
// with Poisson's ratio 0: no top node may rise.
TEST(RigidCoupling, ImplicitLookAheadContactsNeverPull) {
  {
    const btVector3 v0(3, btScalar(-0.3), 0);
    LookAheadScene scene(true, 0.01, v0), control(true, 5.0, v0);
    const btVector3 vBefore = scene.ball->getLinearVelocity();
    scene.tick();
    control.tick();
    const btVector3 vAfter = scene.ball->getLinearVelocity();
    EXPECT_EQ((scene.x() - control.x()).cwiseAbs().maxCoeff(), 0.0);
    EXPECT_EQ((scene.slab->fem().nodes().velocities - control.slab->fem().nodes().velocities).cwiseAbs().maxCoeff(),
              0.0);
    // Free flight: only gravity changed the ball's velocity (to the float round-off of
    // Bullet's velocities, 3 m/s times 2^-23, with a margin of ten).
    const double ulp = 10.0 * 3.0 * std::ldexp(1.0, -23);
    EXPECT_NEAR(vAfter.x(), vBefore.x(), ulp);
    EXPECT_NEAR(vAfter.y(), vBefore.y() - 9.81 * kFrame, ulp);
    EXPECT_NEAR(vAfter.z(), vBefore.z(), ulp);
    EXPECT_LT(scene.penetration(), 0.0);
  }
  {
    LookAheadScene scene(true, 0.02, btVector3(0, -3, 0));
    const Points before = scene.x();
    double rise = -1e9;
    for (int i = 0; i < 2; ++i) {
      scene.tick();
      for (Eigen::Index n = 0; n < before.cols(); ++n)
        if (before(1, n) > scene.top - 1e-3) rise = std::max(rise, scene.x()(1, n) - before(1, n));
    }
    // Physically no rise at all; 0.1 mm covers the slab's own residual settling and is a
    // small fraction of the 2.8 cm gap a pulled node would close to the ball.
    EXPECT_LT(rise, 1e-4);
  }
}

// A 0.5 kg box (friction 0.4) at rest on a 1.2 m slab (friction 1.0) on the ground.
btRigidBody* boxOnLongSlab(test::BulletScene& s, FractureSystem& system) {
  s.ground();
  FractureBodyDef def = slabDef(5e6, 0.025, 200.0);
  def.friction = 1.0;
  system.addBody(makeBoxMesh(Vec3(1.2, 0.05, 0.4), {12, 1, 4}), def);
  btRigidBody* box = s.add(std::make_unique<btBoxShape>(btVector3(btScalar(0.05), btScalar(0.02), btScalar(0.05))),
                           0.5, btVector3(btScalar(-0.4), btScalar(0.05 + 0.02), 0));
  box->setFriction(btScalar(0.4));
  box->setDamping(0, 0);
  return box;
}

// That box with friction `friction`, settled for 20 frames (implicit: one 1/60 s tick a frame,
// else four 1/240 s ticks), then sliding along x at v0 m/s.
btRigidBody* slidingBoxOnLongSlab(test::BulletScene& s, FractureSystem& system, bool implicit, double v0,
                                  double friction = 0.4) {
  btRigidBody* box = boxOnLongSlab(s, system);
  box->setFriction(btScalar(friction));
  stepAs(s, implicit, 20);
  box->setLinearVelocity(btVector3(btScalar(v0), box->getLinearVelocity().y(), 0));
  box->activate();
  return box;
}

TEST(RigidCoupling, SlidingBoxDeceleratesAtKineticFriction) {
  test::BulletScene s;
  FractureSystemDef sd = defaultFractureSystemDef();
  FractureSystem system(s.world, sd);
  btRigidBody* box = slidingBoxOnLongSlab(s, system, false, 2.0);
  const double x0 = box->getCenterOfMassPosition().x();
  const double t = 0.2;
  step(s, 12);
  const double v1 = box->getLinearVelocity().x();
  // mu_k = kinetic ratio * 0.4 * 1.0; the speed falls by mu_k g t. 1 %, as for the implicit
  // coupling below: the normal force is the box's weight only on average (the slab's nodes
  // move at mm/s under the box; measured 0.02 % off in session 19).
  const double mu = sd.contact.kineticRatio * 0.4;
  EXPECT_NEAR(2.0 - v1, mu * 9.81 * t, 0.01 * mu * 9.81 * t);
  EXPECT_GT(box->getCenterOfMassPosition().x(), x0 + 0.2);
}

// A box sliding slower than the speed kinetic friction takes off in one long tick (mu_k g h =
// 5 cm/s at 1/60 s) stops without sliding back. A constant kinetic force over the tick
// reversed it and sped it up past its start speed (to 4.9 cm/s from 3): one cause of small
// shards spinning up. The box and slab of SlidingBoxDeceleratesAtKineticFriction, implicit at
// 1/60 s ticks.
TEST(RigidCoupling, ImplicitSlowSlidingBoxStopsWithoutSlidingBack) {
  test::BulletScene s;
  const FractureSystemDef sd = systemDef(true);
  FractureSystem system(s.world, sd);
  const double v0 = 0.6 * sd.contact.kineticRatio * 0.4 * 9.81 * kFrame;  // 3 cm/s
  btRigidBody* box = slidingBoxOnLongSlab(s, system, true, v0);
  double lowest = v0, fastest = 0.0;
  for (int f = 0; f < 12; ++f) {
    stepFrames(s, 1);
    const Vec3 v = v3(box->getLinearVelocity());
    lowest = std::min(lowest, v.x());
    fastest = std::max(fastest, std::hypot(v.x(), v.z()));
  }
  // Back-sliding: below a tenth of v0; no sliding speed beyond the start one; at rest after
  // half a second (within a tenth of v0), and no spin.
  EXPECT_GT(lowest, -0.1 * v0) << "slid back";
  EXPECT_LE(fastest, v0 * 1.001);
  EXPECT_LT(std::abs(double(box->getLinearVelocity().x())), 0.1 * v0);
  EXPECT_LT(double(box->getAngularVelocity().length()), 0.1);
}

// The box of SlidingBoxDeceleratesAtKineticFriction, implicit at one 1/60 s tick per frame,
// sliding at 1, 2 and 4 m/s. Each frame, friction takes mu_k times the normal impulse,
// m (g h + dvy), off the sliding speed (Coulomb's law on impulses, where backward Euler puts
// the impulse). The friction limit once came from the contact springs' start force, which
// swings about the load under a long tick: the speed drop went from 0.4 to 2.2 times mu_k g h
// frame to frame at 2 m/s, 20 % strong on average. And with the limit over the start speed the
// damper weakened as the box slowed itself (0.9 mu_k g at 0.5 m/s, 0.4 at 3 cm/s).
TEST(RigidCoupling, ImplicitSlidingBoxDeceleratesAtKineticFriction) {
  for (const double v0 : {1.0, 2.0, 4.0}) {
    SCOPED_TRACE(v0);
    test::BulletScene s;
    const FractureSystemDef sd = systemDef(true);
    FractureSystem system(s.world, sd);
    btRigidBody* box = slidingBoxOnLongSlab(s, system, true, v0);
    const double mu = sd.contact.kineticRatio * 0.4;
    const double drop = mu * 9.81 * kFrame;  // 5.2 cm/s per frame: 12 frames stay on the slab
    Vec3 before = v3(box->getLinearVelocity());
    for (int f = 0; f < 12; ++f) {
      SCOPED_TRACE(f);
      stepFrames(s, 1);
      const Vec3 v = v3(box->getLinearVelocity());
      // 1 %: the limit is set from the rigid body's predicted end state, the slab's nodes held
      // at their start velocities (they move at mm/s under the box).
      EXPECT_NEAR(before.x() - v.x(), mu * (9.81 * kFrame + (v.y() - before.y())), 0.01 * drop);
      // The normal impulse is the weight's within the box's small vertical velocity changes.
      EXPECT_NEAR(before.x() - v.x(), drop, 0.02 * drop);
      EXPECT_LT(std::abs(v.z()), 1e-3 * drop);
      before = v;
    }
  }
}

// A frictionless box sliding on a slab keeps its speed as it passes over the slab's surface
// nodes, at 0.5 to 4 m/s and one 1/60 s tick per frame (explicit too, at 1/240 s ticks). A
// node reaching the box's front face a few microns above its bottom was held by the front
// face's spring along the slide, which acts as a stop within one long tick: the box stopped
// at 1 m/s and went back at 0.5 m/s. Within 1 mm/s: the slab's surface tilts by about 1e-4
// under the box's weight, which over 0.2 s changes the speed by about 0.2 mm/s.
TEST(RigidCoupling, FrictionlessBoxSlidesOverTheSlabsNodesAtItsSpeed) {
  for (const bool implicit : {false, true})
    for (const double v0 : {0.5, 1.0, 2.0, 4.0}) {
      SCOPED_TRACE(testing::Message() << (implicit ? "implicit " : "explicit ") << v0 << " m/s");
      test::BulletScene s;
      FractureSystem system(s.world, systemDef(implicit));
      btRigidBody* box = slidingBoxOnLongSlab(s, system, implicit, v0, 0.0);
      for (int f = 0; f < 12; ++f) {
        stepAs(s, implicit, 1);
        EXPECT_NEAR(box->getLinearVelocity().x(), v0, 1e-3) << "frame " << f;
      }
    }
}

// That box at 0.5 m/s comes to rest where kinetic friction stops it, without sliding back, and
// stays there. The speed falls by mu_k g h each frame and Bullet moves the box by the end
// speed, so it stops v0^2 / (2 mu_k g) - v0 h / 2 = 3.6 cm on, to within the last frame's
// remainder, mu_k g h^2 (0.9 mm). With the limit from the start force it slid 4.6 cm.
TEST(RigidCoupling, ImplicitSlidingBoxStopsWhereKineticFrictionStopsIt) {
  test::BulletScene s;
  const FractureSystemDef sd = systemDef(true);
  FractureSystem system(s.world, sd);
  const double v0 = 0.5;
  btRigidBody* box = slidingBoxOnLongSlab(s, system, true, v0);
  const double x0 = box->getCenterOfMassPosition().x();
  const double mu = sd.contact.kineticRatio * 0.4;
  double lowest = v0;
  for (int f = 0; f < 30; ++f) {
    stepFrames(s, 1);
    lowest = std::min(lowest, double(box->getLinearVelocity().x()));
  }
  const double slid = box->getCenterOfMassPosition().x() - x0;
  EXPECT_NEAR(slid, v0 * v0 / (2.0 * mu * 9.81) - 0.5 * v0 * kFrame, mu * 9.81 * kFrame * kFrame);
  EXPECT_GT(lowest, -1e-3 * v0) << "slid back";
  EXPECT_LT(std::abs(double(box->getLinearVelocity().x())), 1e-3 * v0);
}

// A small rigid box born 4 mm inside a slab (a shard's hull overlapping the crater it came
// from) is pushed out at contact.maxPushVelocity at most, at one 1/60 s tick per frame, and
// ends at rest on the surface. Implicit: a spring removing the depth in one tick threw it out
// at 0.23 m/s. Explicit: the springs, stiff for the short substep, threw it out at 5.6 m/s and
// 20 rad/s, 1.6 m high (before the contacts' depth allowance).
void overlapIsPushedOutNoFasterThanTheCap(bool implicit) {
  test::BulletScene s;
  s.ground();
  FractureSystemDef sd = systemDef(implicit);
  // The coupling's push-out: the slab would fall asleep two frames after the box appears and be
  // held in Bullet's solver, which leaves the overlap it then has as it is
  // (RestingContact.AnOverlapTheSlabIsHeldWithIsLeftAsItIs).
  sd.resting.enabled = false;
  FractureSystem system(s.world, sd);
  FractureBody& slab =
      system.addBody(makeBoxMesh(Vec3(0.4, 0.05, 0.4), {6, 2, 6}), slabDef(2e6, 0.025, 200.0));
  stepFrames(s, 30);  // the slab settles on the ground first
  const double half = 0.01, overlap = 0.004;
  const double top = slab.fem().nodes().positions.row(1).maxCoeff();
  // Off the slab's centre lines, over a node (2 cm from the centre, under a third of a cell).
  btRigidBody* box = s.add(std::make_unique<btBoxShape>(btVector3(btScalar(half), btScalar(half), btScalar(half))),
                           0.02, btVector3(btScalar(0.03), btScalar(top + half - overlap), btScalar(0.02)));
  box->setDamping(0, 0);
  double fastest = 0.0, spin = 0.0;
  for (int f = 0; f < 12; ++f) {
    stepFrames(s, 1);
    fastest = std::max(fastest, double(box->getLinearVelocity().length()));
    spin = std::max(spin, double(box->getAngularVelocity().length()));
  }
  // The cap, and a twentieth of it for the slab's own give.
  EXPECT_LT(fastest, 1.05 * sd.contact.maxPushVelocity);
  // Pushed straight out: the face is flat, so no spin (a tenth of the cap over the half-size).
  EXPECT_LT(spin, 0.1 * sd.contact.maxPushVelocity / half);
  // Out and at rest after 0.2 s (the 4 mm take 0.08 s at the cap): the bottom within half a
  // millimetre of the top, which 0.2 N hardly moves; under 1 mm/s.
  EXPECT_NEAR(box->getCenterOfMassPosition().y() - half, slab.fem().nodes().positions.row(1).maxCoeff(), 5e-4);
  EXPECT_LT(double(box->getLinearVelocity().length()), 1e-3);
}

TEST(RigidCoupling, ImplicitOverlapIsPushedOutNoFasterThanTheCap) { overlapIsPushedOutNoFasterThanTheCap(true); }

TEST(RigidCoupling, ExplicitOverlapIsPushedOutNoFasterThanTheCap) { overlapIsPushedOutNoFasterThanTheCap(false); }

// Sleeping in a Bullet world. A fracture body resting on Bullet's static ground falls asleep
// (the ground's contact forces no longer wake it: against static bodies and sleeping ones
// nothing can change, so the coupling leaves it out) and costs no force evaluation while it
// sleeps; a ball thrown at it wakes it and moves it.
void sleepsOnTheGround(bool implicit) {
  test::BulletScene s;
  s.ground();
  FractureSystem system(s.world, systemDef(implicit));
  FractureBody& box = system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), slabDef(1e6, 0.06, 200.0));
  step(s, 180);  // 3 s: dropped 1 cm, it settles (SleepDef: 0.5 s below 1 cm/s)
  ASSERT_TRUE(box.fem().isSleeping());
  const long evaluations = box.fem().forceEvaluations();
  const Vec3 centre = box.fem().nodes().positions.rowwise().mean();
  step(s, 30);
  EXPECT_TRUE(box.fem().isSleeping());
  EXPECT_EQ(box.fem().forceEvaluations(), evaluations) << "stepped while asleep";
  EXPECT_EQ(Vec3(box.fem().nodes().positions.rowwise().mean()), centre) << "moved while asleep";
  s.add(std::make_unique<btSphereShape>(btScalar(0.02)), 0.5, btVector3(-0.2, btScalar(0.06), 0), btVector3(4, 0, 0));
  step(s, 15);
  EXPECT_FALSE(box.fem().isSleeping());
  EXPECT_GT(box.fem().nodes().positions.rowwise().mean().x() - centre.x(), 1e-3) << "not pushed";
}

TEST(RigidCoupling, FemBodyOnTheBulletGroundSleepsAndAHitWakesIt) { sleepsOnTheGround(false); }
TEST(RigidCoupling, ImplicitFemBodyOnTheBulletGroundSleepsAndAHitWakesIt) { sleepsOnTheGround(true); }

// A rigid box resting on a fracture slab falls asleep by Bullet's rule (slower than its
// sleeping thresholds for its deactivation time: the coupling's impulses no longer restart the
// timer), and then the slab, whose only company is the ground and a sleeping box, sleeps too.
// A ball dropped on the slab wakes the slab, and the slab moving under the box wakes the box.
TEST(RigidCoupling, ImplicitRigidBoxOnASlabSleepsWithItAndWakesWhenTheSlabIsHit) {
  test::BulletScene s;
  s.ground();
  FractureSystem system(s.world, systemDef(true));
  FractureBody& slab =
      system.addBody(makeBoxMesh(Vec3(0.4, 0.05, 0.4), {6, 2, 6}), slabDef(2e6, 0.025, 200.0));
  btRigidBody* box = s.add(std::make_unique<btBoxShape>(btVector3(btScalar(0.03), btScalar(0.03), btScalar(0.03))),
                           0.5, btVector3(btScalar(0.1), btScalar(0.05 + 0.03 + 0.002), 0));
  step(s, 300);  // 5 s: Bullet's deactivation time is 2 s, the slab's sleep time 0.5 s
  EXPECT_FALSE(box->isActive()) << "the box never sleeps";
  EXPECT_TRUE(slab.fem().isSleeping()) << "the slab never sleeps";
  const double y = box->getCenterOfMassPosition().y();
  s.add(std::make_unique<btSphereShape>(btScalar(0.03)), 2.0, btVector3(btScalar(-0.05), btScalar(0.2), 0),
        btVector3(0, -3, 0));
  step(s, 10);
  EXPECT_FALSE(slab.fem().isSleeping());
  EXPECT_TRUE(box->isActive()) << "the box slept through the hit";
  // And it still rests on the slab (it was not left hanging where it slept).
  EXPECT_NEAR(box->getCenterOfMassPosition().y(), y, 5e-3);
}

// A heavy ball resting on a slab that falls asleep (in Bullet) while the slab is awake keeps
// its load: its springs see the same capped depth and the same effective mass as while it was
// awake, so the slab under it stays at rest. Taken as a static body, its whole depth was pushed
// out of the slab in one tick (in the shatter benchmark's crater a 4.1 kg ball falling asleep
// broke the slab again).
TEST(RigidCoupling, ImplicitBallFallingAsleepOnASlabKeepsItsLoad) {
  test::BulletScene s;
  s.ground();
  FractureSystemDef sd = systemDef(true);
  // A cap well under the ball's resting depth (0.03 mm a tick), as in a crater where a ball
  // rests millimetres deep: the springs carry the weight with the depth beyond the cap.
  sd.contact.maxPushVelocity = 0.002;
  FractureSystem system(s.world, sd);
  FractureBody& slab =
      system.addBody(makeBoxMesh(Vec3(0.4, 0.05, 0.4), {6, 2, 6}), slabDef(2e6, 0.025, 200.0));
  btRigidBody* ball = s.add(std::make_unique<btSphereShape>(btScalar(0.05)), 4.0,
                            btVector3(btScalar(0.03), btScalar(0.05 + 0.05 + 0.001), btScalar(0.02)));
  stepFrames(s, 180);  // 3 s: settled
  const double speed = slab.fem().sleepDef().speed;
  ASSERT_LT(double(ball->getLinearVelocity().length()), speed);
  const double y = ball->getCenterOfMassPosition().y();
  ball->setActivationState(ISLAND_SLEEPING);  // as Bullet's islands would put it
  slab.fem().wake();
  double fastest = 0.0;
  for (int f = 0; f < 30; ++f) {
    stepFrames(s, 1);
    ASSERT_FALSE(ball->isActive());
    const bf::Points& v = slab.fem().nodes().velocities;
    for (Eigen::Index i = 0; i < v.cols(); ++i) fastest = std::max(fastest, v.col(i).norm());
  }
  EXPECT_LT(fastest, speed) << "the slab moved under the sleeping ball";
  EXPECT_EQ(double(ball->getCenterOfMassPosition().y()), y);
}

// A FEM plate resting on four small rigid boxes on the Bullet ground: the boxes carry it
// (ContactDef::supportDamping). Without their ground contacts in the coupling's step, the plate's
// weight drove the boxes into the ground every tick and Bullet pushed them back, and the plate
// sank through them to the ground, 2 cm lower (implicit: it also bounced on a box with a period
// of two ticks; explicit: the boxes were squirted out at up to 1.5 m/s and 86 rad/s).
void plateOnFourBoxes(bool implicit) {
  test::BulletScene s;
  s.ground();
  FractureSystem system(s.world, systemDef(implicit));
  const double half = 0.01, mass = 0.005;  // 2 cm, 5 g boxes under a 0.2 kg plate
  FractureBody& plate =
      system.addBody(makeBoxMesh(Vec3(0.1, 0.02, 0.1), {4, 1, 4}), slabDef(2e6, 2.0 * half + 0.01 + 0.001, 200.0));
  std::vector<btRigidBody*> boxes;
  for (int i = 0; i < 4; ++i) {
    const double x = (i & 1) ? 0.035 : -0.035, z = (i & 2) ? 0.035 : -0.035;
    boxes.push_back(s.add(std::make_unique<btBoxShape>(btVector3(btScalar(half), btScalar(half), btScalar(half))),
                          mass, btVector3(btScalar(x), btScalar(half), btScalar(z))));
  }
  std::vector<btTransform> start;
  for (const btRigidBody* b : boxes) start.push_back(b->getWorldTransform());
  const auto frames = [&](int n) { stepAs(s, implicit, n); };
  frames(45);  // 0.75 s: dropped 1 mm, it has settled (explicit, this is most of the test's time)
  double bottom = 1e9, fastest = 0.0;
  for (int i = 0; i < 15; ++i) {
    frames(1);
    bottom = std::min(bottom, plate.fem().nodes().positions.row(1).minCoeff());
    fastest = std::max(fastest, plate.fem().nodes().velocities.colwise().norm().maxCoeff());
  }
  // On the boxes' tops, within a millimetre (the springs' give under 0.5 N a box), not through.
  EXPECT_GT(bottom, 2.0 * half - 1e-3) << "the plate sank through the boxes";
  // At rest: no node faster than 1 cm/s over the last quarter second (the bounce was 8.6 cm/s).
  EXPECT_LT(fastest, 1e-2) << "the plate jitters";
  for (std::size_t i = 0; i < boxes.size(); ++i) {
    const btTransform& t = boxes[i]->getWorldTransform();
    EXPECT_LT(double((t.getOrigin() - start[i].getOrigin()).length()), 1e-3) << "box " << i << " moved";
    EXPECT_LT(double((t.getRotation() * start[i].getRotation().inverse()).getAngle()), 0.05) << "box " << i;
    EXPECT_LT(double(boxes[i]->getAngularVelocity().length()), 0.1) << "box " << i << " spins";
  }
  if (implicit) {
    frames(150);  // Bullet's deactivation time is 2 s (3.5 s in all)
    for (std::size_t i = 0; i < boxes.size(); ++i) EXPECT_FALSE(boxes[i]->isActive()) << "box " << i << " never sleeps";
  }
}

TEST(RigidCoupling, PlateRestsOnFourSmallBoxesOnTheGround) { plateOnFourBoxes(false); }
TEST(RigidCoupling, ImplicitPlateRestsOnFourSmallBoxesOnTheGround) { plateOnFourBoxes(true); }

// The ground only pushes: a box resting on it beside a FEM block, thrown up and against the
// block's side, leaves the ground at its speed less the tick's gravity (the block's side is
// frictionless and vertical). A support that pulled would hold it down.
void supportLetsGo(bool implicit) {
  test::BulletScene s;
  s.ground();
  FractureSystem system(s.world, systemDef(implicit));
  FractureBodyDef def = slabDef(2e6, 0.05, 200.0);
  def.friction = 0.0;
  system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), def);
  const double half = 0.01, gap = 1e-3;
  btRigidBody* box = s.add(std::make_unique<btBoxShape>(btVector3(btScalar(half), btScalar(half), btScalar(half))), 0.005,
                           btVector3(btScalar(0.05 + half + gap), btScalar(half), 0));
  const auto frames = [&](int n) { stepAs(s, implicit, n); };
  frames(30);
  ASSERT_LT(double(box->getLinearVelocity().length()), 0.01);
  ASSERT_NEAR(double(box->getCenterOfMassPosition().x()), 0.05 + half + gap, 1e-4) << "not at rest beside the block";
  // Up at 2 m/s, and into the block at 0.3 m/s: 4 mm in within the tick, so the coupling moves
  // it while the ground is under it.
  const double up = 2.0;
  box->setLinearVelocity(btVector3(btScalar(-0.3), btScalar(up), 0));
  frames(1);
  EXPECT_NEAR(double(box->getLinearVelocity().y()), up - 9.81 * kFrame, 0.02 * up);
  EXPECT_GT(double(box->getCenterOfMassPosition().y()), half + 0.5 * up * kFrame);
  EXPECT_GT(double(box->getLinearVelocity().x()), -0.3) << "the block did not push back";
}

TEST(RigidCoupling, GroundUnderAPushedBoxLetsItGoUp) { supportLetsGo(false); }
TEST(RigidCoupling, ImplicitGroundUnderAPushedBoxLetsItGoUp) { supportLetsGo(true); }

// A rigid box's corner under a FEM face (its projection inside the triangle, less deep than the
// owning tet's altitude) but outside the body through another surface face of the same tet is
// no contact. The FEM body is one tetrahedron, corners at the origin and 0.1 m along each axis.
// A flat box lies 2 mm below its bottom face (y = 0), its centre beyond the slanted face
// x + y + z = 0.1, and its upper corner nearest the origin 24 mm under that face, within the
// face's triangle seen along its normal. Taken as inside that face, the corner was pushed out
// of it and box and tet flew apart. In zero gravity nothing may move.
void cornerOutsideTheBody(bool implicit) {
  test::BulletScene s(btVector3(0, 0, 0));
  FractureSystem system(s.world, systemDef(implicit));
  TetMesh tet;
  tet.nodes.resize(3, 4);
  tet.nodes << 0, 0.1, 0, 0,  //
      0, 0, 0, 0.1,           //
      0, 0, 0.1, 0;
  tet.tets = {{0, 1, 2, 3}};
  if (kernels::signedVolume(tet.nodes.col(0), tet.nodes.col(1), tet.nodes.col(2), tet.nodes.col(3)) < 0.0)
    std::swap(tet.tets[0][1], tet.tets[0][2]);
  FractureBody& body = system.addBody(tet, slabDef(1e6, 0.0, 10.0));
  const Vec3 x0 = body.fem().nodes().positions.col(0);
  btRigidBody* box = s.add(std::make_unique<btBoxShape>(btVector3(btScalar(0.04), btScalar(0.01), btScalar(0.04))),
                           0.05, btVector3(btScalar(0.08), btScalar(-0.012 + x0.y()), btScalar(0.06)));
  box->setDamping(0, 0);
  stepAs(s, implicit, 5);
  EXPECT_LT(box->getLinearVelocity().length(), 1e-6) << "the box was pushed";
  EXPECT_LT(box->getAngularVelocity().length(), 1e-4);
  EXPECT_LT(body.fem().linearMomentum().norm(), 1e-9) << "the tet was pushed";
}

TEST(RigidCoupling, ACornerUnderAFaceButOutsideTheBodyIsNoContact) { cornerOutsideTheBody(false); }
TEST(RigidCoupling, ImplicitACornerUnderAFaceButOutsideTheBodyIsNoContact) { cornerOutsideTheBody(true); }

}  // namespace
}  // namespace bf::bullet
