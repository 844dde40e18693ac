// A sleeping fracture body held as a static body in Bullet's own solver (RestingDef): what
// rests on it stays put and sleeps, what comes at it wakes it first, and it leaves nothing of
// its own in Bullet between ticks.
#include "resting_contact.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>

#include <gtest/gtest.h>
#include <BulletCollision/CollisionShapes/btBoxShape.h>
#include <BulletCollision/CollisionShapes/btSphereShape.h>

#include "bullet_fracture/hash.h"
#include "bullet_fracture/material.h"
#include "bullet_fracture/tet_mesh.h"
#include "support/bullet_scene.h"

namespace bf::bullet {
namespace resting_contact_test {  // named: the unity build shares one anonymous namespace

constexpr double kFrame = 1.0 / 60.0;
constexpr double kSlabDensity = 1000.0;

void frames(test::BulletScene& s, int n) {
  for (int i = 0; i < n; ++i) s.world.stepSimulation(btScalar(kFrame), 1, btScalar(kFrame));
}

// A 0.4 x 0.05 x 0.4 m slab (8 kg) on the Bullet ground, implicit at one 1/60 s tick per frame,
// with a 6 cm, 0.5 kg box resting on it off its centre lines.
struct Scene {
  test::BulletScene s;
  std::unique_ptr<FractureSystem> system;
  FractureBody* slab = nullptr;
  btRigidBody* box = nullptr;

  explicit Scene(const RestingDef& resting = RestingDef{}, bool withBox = true, bool implicit = true)
      : system(std::make_unique<FractureSystem>(s.world, systemDef(resting, implicit))) {
    s.ground();
    FractureBodyDef def = defaultFractureBodyDef();
    def.body.material = materialFromYoung(kSlabDensity, 2e6, 0.3, 0.0, 200.0);
    def.body.position = Vec3(0, 0.025, 0);
    slab = &system->addBody(makeBoxMesh(Vec3(0.4, 0.05, 0.4), {6, 2, 6}), def);
    if (withBox) box = addBox(btVector3(btScalar(0.1), btScalar(0.05 + 0.03 + 0.002), btScalar(0.02)));
  }
  static FractureSystemDef systemDef(const RestingDef& resting, bool implicit) {
    FractureSystemDef sd = defaultFractureSystemDef();
    if (implicit) sd.integrator.type = IntegratorType::Implicit;
    sd.resting = resting;
    return sd;
  }
  btRigidBody* addBox(const btVector3& at, double mass = 0.5) {
    btRigidBody* b = s.add(std::make_unique<btBoxShape>(btVector3(btScalar(0.03), btScalar(0.03), btScalar(0.03))), mass, at);
    b->setDamping(0, 0);
    return b;
  }
  // Frames until the slab is held (at most `limit`); false if it never is.
  bool untilHeld(int limit) {
    for (int f = 0; f < limit; ++f) {
      if (slab->heldByBullet()) return true;
      frames(s, 1);
    }
    return slab->heldByBullet();
  }
  double top() const { return slab->fem().nodes().positions.row(1).maxCoeff(); }
};

// The slab falls asleep under the box and is held; from then on the FEM is not stepped, the
// box stays where the FEM left it (no sinking into the solver's contacts, no lift) and goes to
// sleep by Bullet's rule, and nothing of the slab's contacts is left in Bullet between ticks.
// Implicit, and explicit (its substeps inside each 1/60 s tick).
void staysPutAndSleeps(bool implicit) {
  Scene sc(RestingDef{}, true, implicit);
  ASSERT_TRUE(sc.untilHeld(180)) << "the slab never fell asleep under the box";
  EXPECT_TRUE(sc.slab->fem().isSleeping());
  const long evaluations = sc.slab->fem().forceEvaluations();
  const double y0 = sc.box->getCenterOfMassPosition().y();
  double lo = y0, hi = y0;
  int points = 0;
  for (int f = 0; f < 180; ++f) {
    frames(sc.s, 1);
    ASSERT_TRUE(sc.slab->heldByBullet()) << "woken at frame " << f;
    points = std::max(points, sc.system->lastStep().restingPoints);
    lo = std::min(lo, double(sc.box->getCenterOfMassPosition().y()));
    hi = std::max(hi, double(sc.box->getCenterOfMassPosition().y()));
    // Between ticks Bullet's manifolds are its own: none names the slab.
    for (int i = 0; i < sc.s.dispatcher.getNumManifolds(); ++i) {
      const btPersistentManifold* m = sc.s.dispatcher.getManifoldByIndexInternal(i);
      ASSERT_NE(m->getBody0(), sc.slab->collisionObject());
      ASSERT_NE(m->getBody1(), sc.slab->collisionObject());
    }
  }
  EXPECT_GT(points, 0) << "the box had no contact point with the held slab";
  EXPECT_EQ(sc.system->lastStep().heldBodies, 1);
  EXPECT_EQ(sc.slab->fem().forceEvaluations(), evaluations) << "the FEM was stepped while held";
  // A tenth of a millimetre: a 6 cm box sinking into (or lifted off) its support by more would
  // be the solver's contacts fighting the overlap the FEM left, which the allowance keeps.
  EXPECT_LT(y0 - lo, 1e-4);
  EXPECT_LT(hi - y0, 1e-4);
  EXPECT_FALSE(sc.box->isActive()) << "the box never slept on the held slab";
}

TEST(RestingContact, ABoxOnASleepingSlabStaysPutAndSleeps) { staysPutAndSleeps(true); }
TEST(RestingContact, ExplicitABoxOnASleepingSlabStaysPutAndSleeps) { staysPutAndSleeps(false); }

// A ball thrown at the held slab is a body that did not touch it when it fell asleep: the slab
// wakes before the ball arrives (by the ball's reach over the tick), so the coupling, not a
// rigid solver contact, takes the impact: the slab gives under it, and the ball stays out of
// it. (At 1 m/s and 1/240 s ticks the ball moves 4 mm a tick, within the coupling's 5 mm
// margin: at 1/60 s ticks a fast ball crosses the margin within one and tunnels, awake or not,
// unless contact.lookAhead.)
TEST(RestingContact, ABallThrownAtAHeldSlabWakesItBeforeItArrives) {
  Scene sc;
  ASSERT_TRUE(sc.untilHeld(180));
  const double top = sc.top();
  const bf::Points rest = sc.slab->fem().nodes().positions;
  const double r = 0.03;
  btRigidBody* ball = sc.s.add(std::make_unique<btSphereShape>(btScalar(r)), 2.0,
                               btVector3(btScalar(-0.05), btScalar(top + r + 0.05), 0), btVector3(0, -1, 0));
  double lowest = 1e9, moved = 0.0;
  for (int f = 0; f < 60; ++f) {
    sc.s.world.stepSimulation(btScalar(1.0 / 240.0), 1, btScalar(1.0 / 240.0));
    const double bottom = double(ball->getCenterOfMassPosition().y()) - r;
    lowest = std::min(lowest, bottom);
    moved = std::max(moved, (sc.slab->fem().nodes().positions - rest).colwise().norm().maxCoeff());
    if (bottom < top + 0.005) {
      EXPECT_FALSE(sc.slab->heldByBullet()) << "held with the ball on it, tick " << f;
    }
  }
  EXPECT_FALSE(sc.slab->fem().isSleeping());
  // Under the impact (1.2 mm at its deepest; resting, the ball leaves 0.07 mm).
  EXPECT_GT(moved, 1e-4) << "the slab did not give under the ball";
  // No deeper than the coupling's springs let a ball in: its margin.
  EXPECT_GT(lowest, top - 0.005);
}

// A body that rested on the slab when it fell asleep wakes it by the kinetic energy of its
// motion where it touches: more than would give the whole slab its sleep speed,
// 1/2 m v^2 > 1/2 M v_sleep^2, v > v_sleep sqrt(M / m) = 0.01 sqrt(8 / 0.5) = 4 cm/s for the
// box sliding. At half that it stays held; at twice, the slab wakes within the tick.
TEST(RestingContact, ABoxSlidingOnAHeldSlabWakesItAboveTheEnergyOfItsSleepSpeed) {
  for (const double factor : {0.5, 2.0}) {
    Scene sc;
    ASSERT_TRUE(sc.untilHeld(180));
    const double mass = sc.slab->fem().totalMass();
    ASSERT_NEAR(mass, kSlabDensity * 0.4 * 0.05 * 0.4, 1e-9);
    const double threshold = sc.slab->fem().sleepDef().speed * std::sqrt(mass / 0.5);
    sc.box->activate();
    sc.box->setLinearVelocity(btVector3(btScalar(factor * threshold), 0, 0));
    frames(sc.s, 1);
    EXPECT_EQ(sc.slab->heldByBullet(), factor < 1.0) << factor << " times the threshold";
    EXPECT_EQ(sc.slab->fem().isSleeping(), factor < 1.0) << factor << " times the threshold";
  }
}

// A box stacked on the box the slab fell asleep under touches only that box, yet loads the
// slab. The load Bullet's solver puts on the held slab wakes it when its change, acting on the
// free slab for one tick, would give it more than the energy of its sleep speed:
// 1/2 (P^2 / M + L . I^-1 L) > 1/2 M v_sleep^2, with P = m g dt the added weight's impulse and
// L = r x P its moment about the slab's centre. A box of half the threshold mass (a quarter of
// the energy) leaves it held; one of twice the mass wakes it, and the FEM then carries the stack
// where it does with the slab never held.
double stackedBoxHeight(const RestingDef& resting, double mass, int& heldAfter) {
  Scene sc(resting);
  for (int f = 0; f < 240 && !sc.slab->fem().isSleeping(); ++f) frames(sc.s, 1);
  EXPECT_TRUE(sc.slab->fem().isSleeping());
  frames(sc.s, 5);
  const double y = sc.box->getCenterOfMassPosition().y();
  // Just touching the lower box: its weight, not a landing, is the change.
  sc.addBox(btVector3(btScalar(0.1), btScalar(y + 0.06), btScalar(0.02)), mass);
  heldAfter = 0;
  for (int f = 0; f < 10; ++f) {
    frames(sc.s, 1);
    heldAfter += sc.slab->heldByBullet() ? 1 : 0;
  }
  frames(sc.s, 110);
  return sc.box->getCenterOfMassPosition().y();
}

TEST(RestingContact, ALoadStackedOnWhatRestsOnAHeldSlabWakesItAboveTheEnergyOfItsSleepSpeed) {
  // The threshold mass, from the slab (0.4 x 0.05 x 0.4 m, 8 kg, centre 2.5 cm up) and the box's
  // place (x 0.1, z 0.02 m): I = M/12 (0.05^2 + 0.4^2) about x and z, and L = r x P has x and z
  // parts r_z P and r_x P.
  const double M = kSlabDensity * 0.4 * 0.05 * 0.4, v = defaultBodyDef().sleep.speed;
  const double i = M / 12.0 * (0.05 * 0.05 + 0.4 * 0.4);
  const double perP2 = 1.0 / M + (0.02 * 0.02 + 0.1 * 0.1) / i;  // 2 E / P^2
  const double threshold = std::sqrt(M * v * v / perP2) / (9.81 * kFrame);
  for (const double factor : {0.5, 2.0}) {
    int held = 0;
    stackedBoxHeight(RestingDef{}, factor * threshold, held);
    if (factor < 1.0) {
      EXPECT_EQ(held, 10) << "a box of " << factor * threshold << " kg stacked woke the slab";
    } else {
      EXPECT_LT(held, 3) << "a box of " << factor * threshold << " kg stacked left the slab held";
    }
  }
  // Woken, the FEM carries the stack (RigidCoupling's stand-in supports) where it does when the
  // slab is never held: the lower box as high, to a tenth of a millimetre, on the surface.
  RestingDef off;
  off.enabled = false;
  int held = 0;
  const double woken = stackedBoxHeight(RestingDef{}, 2 * threshold, held);
  const double never = stackedBoxHeight(off, 2 * threshold, held);
  EXPECT_NEAR(woken, never, 1e-4);
  EXPECT_GT(woken, 0.05 + 0.03 - 5e-4) << "the lower box sank into the slab";
}

// A kinematic body at rest on the slab lets it be held; moved against it, it wakes it.
TEST(RestingContact, AKinematicBodyMovingAgainstAHeldSlabWakesIt) {
  Scene sc;
  sc.box->setCollisionFlags(sc.box->getCollisionFlags() | btCollisionObject::CF_KINEMATIC_OBJECT);
  sc.box->setActivationState(DISABLE_DEACTIVATION);
  ASSERT_TRUE(sc.untilHeld(240)) << "a kinematic body at rest kept the slab awake";
  frames(sc.s, 10);
  EXPECT_TRUE(sc.slab->heldByBullet());
  btTransform t = sc.box->getWorldTransform();
  bool woke = false;
  for (int f = 0; f < 5 && !woke; ++f) {
    t.setOrigin(t.getOrigin() - btVector3(0, btScalar(0.001), 0));  // 6 cm/s down into it
    sc.box->getMotionState()->setWorldTransform(t);
    frames(sc.s, 1);
    woke = !sc.slab->heldByBullet();
  }
  EXPECT_TRUE(woke);
  EXPECT_FALSE(sc.slab->fem().isSleeping());
}

// Off, a sleeping slab is never held: as before RestingDef, it sleeps only while nothing awake
// reaches it (here the box, once Bullet puts it to sleep too).
TEST(RestingContact, OffASleepingSlabIsNeverHeld) {
  RestingDef off;
  off.enabled = false;
  Scene sc(off);
  bool slept = false;
  for (int f = 0; f < 300; ++f) {
    frames(sc.s, 1);
    ASSERT_FALSE(sc.slab->heldByBullet());
    ASSERT_EQ(sc.system->lastStep().heldBodies, 0);
    slept = slept || sc.slab->fem().isSleeping();
  }
  EXPECT_TRUE(slept);
}

// A held slab removed from the system leaves no contact behind: the box it carried falls to
// the ground. A system destroyed while it holds a body does too.
TEST(RestingContact, RemovingAHeldSlabOrItsSystemLeavesNoContactBehind) {
  for (const bool wholeSystem : {false, true}) {
    Scene sc;
    ASSERT_TRUE(sc.untilHeld(180));
    const double before = sc.box->getCenterOfMassPosition().y();
    const int objects = sc.s.world.getNumCollisionObjects();
    if (wholeSystem) {
      sc.system.reset();
    } else {
      sc.system->removeBody(*sc.slab);
    }
    sc.slab = nullptr;
    EXPECT_EQ(sc.s.world.getNumCollisionObjects(), objects - 1);
    sc.box->activate();
    frames(sc.s, 60);
    // On the ground now: its centre at its half height (3 cm), 5 cm lower.
    EXPECT_NEAR(double(sc.box->getCenterOfMassPosition().y()), 0.03, 2e-3) << wholeSystem;
    EXPECT_LT(double(sc.box->getCenterOfMassPosition().y()), before - 0.04) << wholeSystem;
  }
}

// A box the slab falls asleep with while the coupling still pushes it out of an overlap (born
// 4 mm inside, as a shard's hull in its crater) stays where it is: the overlap it has when the
// slab is held is not pushed out by Bullet's solver (erp times the depth per tick, as velocity),
// so it makes no energy, and it comes to rest at once.
TEST(RestingContact, AnOverlapTheSlabIsHeldWithIsLeftAsItIs) {
  Scene sc(RestingDef{}, false);
  // The slab starts at rest: it falls asleep after its sleep time (30-31 frames), two or three
  // frames after the box appears, while the coupling pushes it out at contact.maxPushVelocity.
  frames(sc.s, 28);
  ASSERT_FALSE(sc.slab->fem().isSleeping());
  const double half = 0.01, overlap = 0.004;
  btRigidBody* small = sc.s.add(std::make_unique<btBoxShape>(btVector3(btScalar(half), btScalar(half), btScalar(half))),
                                0.02, btVector3(btScalar(0.03), btScalar(sc.top() + half - overlap), btScalar(0.02)));
  small->setDamping(0, 0);
  ASSERT_TRUE(sc.untilHeld(120));
  const double y0 = small->getCenterOfMassPosition().y();
  ASSERT_LT(y0 - half, sc.top()) << "out of the slab before it was held: nothing to test";
  double fastest = 0.0;
  for (int f = 1; f < 60; ++f) {
    frames(sc.s, 1);
    ASSERT_TRUE(sc.slab->heldByBullet());
    if (f > 1) fastest = std::max(fastest, double(small->getLinearVelocity().length()));
  }
  // After the tick it is held in (the coupling's last push-out is in its velocity), at rest:
  // under a millimetre a second, and within a tenth of a millimetre of where it was held.
  EXPECT_LT(fastest, 1e-3);
  EXPECT_NEAR(double(small->getCenterOfMassPosition().y()), y0, 1e-4);
}

// The same input gives the same held contacts bit for bit: three boxes resting on the slab,
// the state of every body hashed over the frames after the slab is held, run twice.
std::uint64_t heldRunHash() {
  Scene sc;
  sc.addBox(btVector3(btScalar(-0.1), btScalar(0.082), btScalar(-0.05)));
  sc.addBox(btVector3(btScalar(0.0), btScalar(0.082), btScalar(0.12)));
  EXPECT_TRUE(sc.untilHeld(240));
  std::uint64_t h = kFnv1aBasis;
  for (int f = 0; f < 60; ++f) {
    frames(sc.s, 1);
    for (const auto& b : sc.s.bodies) {
      // x, y, z of each vector only: btVector3's fourth slot is padding.
      const btTransform& t = b->getWorldTransform();
      const btVector3 parts[6] = {t.getBasis()[0], t.getBasis()[1], t.getBasis()[2], t.getOrigin(),
                                  b->getLinearVelocity(), b->getAngularVelocity()};
      for (const btVector3& v : parts)
        for (int k = 0; k < 3; ++k) {
          const double x = v[k];
          h = fnv1a(&x, sizeof(x), h);
        }
    }
  }
  return h;
}

TEST(RestingContact, HeldContactIsDeterministic) { EXPECT_EQ(heldRunHash(), heldRunHash()); }

}  // namespace resting_contact_test
}  // namespace bf::bullet
