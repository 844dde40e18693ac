// A shard's own sleep test (ShardSleepTest, ShardDef::sleepSpeed): where its points go decides,
// not how fast it moves at each tick, and Bullet's islands still decide with every body it
// touches.
#include "shard_sleep.h"

#include <cmath>
#include <memory>

#include <gtest/gtest.h>
#include <BulletCollision/CollisionShapes/btBoxShape.h>

#include "support/bullet_scene.h"

namespace bf::bullet {
namespace shard_sleep_test {  // named: the unity build shares one anonymous namespace

constexpr double kTick = 1.0 / 60.0;
constexpr double kSpeed = 0.03, kTime = 0.5;  // the defaults (ShardDef)

// A 4 x 2 x 2 cm box in zero gravity, with a small margin (Bullet's 4 cm would be wider than it).
btRigidBody* addBox(test::BulletScene& s, const btVector3& at) {
  auto shape = std::make_unique<btBoxShape>(btVector3(btScalar(0.02), btScalar(0.01), btScalar(0.01)));
  shape->setMargin(btScalar(0.001));
  btRigidBody* b = s.add(std::move(shape), 0.01, at);
  b->setDamping(0, 0);
  return b;
}

struct Scene {
  test::BulletScene s;
  Scene() { s.world.setGravity(btVector3(0, 0, 0)); }
  void tick() { s.world.stepSimulation(btScalar(kTick), 1, btScalar(kTick)); }
};

// A box kicked into a spin of 3 rad/s, one way and then the other, tick after tick, goes
// nowhere: its ends swing 1 mm. Bullet's rule (1 rad/s) never puts it to sleep; with the test,
// it sleeps once its points have stayed within their spheres for the test's time, plus the
// tick Bullet's islands take to act.
TEST(ShardSleepTest, AJitteringBoxThatGoesNowhereSleeps) {
  for (const bool withTest : {false, true}) {
    SCOPED_TRACE(withTest ? "with the test" : "Bullet's rule alone");
    Scene sc;
    btRigidBody* box = addBox(sc.s, btVector3(0, 0, 0));
    ShardSleepTest test(*box, kSpeed, kTime);
    if (withTest) sc.s.world.addAction(&test);
    int asleepAt = -1;
    for (int t = 0; t < 180 && asleepAt < 0; ++t) {
      box->setAngularVelocity(btVector3(0, btScalar(t % 2 ? -3.0 : 3.0), 0));
      sc.tick();
      if (!box->isActive()) asleepAt = t;
    }
    if (withTest) {
      ASSERT_GE(asleepAt, 0) << "never slept";
      EXPECT_GE((asleepAt + 1) * kTick, kTime - 1e-9);
      EXPECT_LE((asleepAt + 1) * kTick, kTime + 3 * kTick);
      EXPECT_TRUE(test.settled());
      EXPECT_EQ(box->getAngularVelocity().length(), 0) << "Bullet stops a body it puts to sleep";
    } else {
      EXPECT_LT(asleepAt, 0) << "Bullet's own rule slept it";
    }
    if (withTest) sc.s.world.removeAction(&test);
  }
}

// A straight path of length L fits in a sphere of radius L / 2: over the test's time a drift at
// up to twice its speed passes. At its speed (a path of r) the box sleeps; at three times (a
// path of 3 r within the time: the sphere outgrows r after 2/3 of it) it never does. (Bullet's
// thresholds, far above both speeds, would sleep both after 2 s: they are 0 here, so that the
// test alone decides.)
TEST(ShardSleepTest, ADriftFasterThanTheSpheresAllowNeverSleeps) {
  for (const double factor : {1.0, 3.0}) {
    SCOPED_TRACE(factor);
    Scene sc;
    btRigidBody* box = addBox(sc.s, btVector3(0, 0, 0));
    box->setSleepingThresholds(0, 0);
    ShardSleepTest test(*box, kSpeed, kTime);
    sc.s.world.addAction(&test);
    box->setLinearVelocity(btVector3(btScalar(factor * kSpeed), 0, 0));
    bool slept = false;
    for (int t = 0; t < 120 && !slept; ++t) {
      sc.tick();
      slept = !box->isActive();
    }
    EXPECT_EQ(slept, factor < 2.0);
    sc.s.world.removeAction(&test);
  }
}

// Bullet's islands: a settled box resting against one that keeps moving stays awake, and a
// sleeping one hit wakes, with its own thresholds back and its test started again.
TEST(ShardSleepTest, SleepsOnlyWithWhatItTouchesAndWakesWithItsThresholds) {
  Scene sc;
  btRigidBody* box = addBox(sc.s, btVector3(0, 0, 0));
  box->setSleepingThresholds(btScalar(0.8), btScalar(1.0));
  // A second box end to end with it (their bounds overlap: one island), kept awake as a game
  // keeps a body it drives.
  btRigidBody* other = addBox(sc.s, btVector3(btScalar(0.0395), 0, 0));
  ShardSleepTest test(*box, kSpeed, kTime);
  sc.s.world.addAction(&test);
  for (int t = 0; t < 90; ++t) {
    other->activate(true);  // restarts its deactivation timer: it never wants sleep
    sc.tick();
  }
  EXPECT_TRUE(test.settled()) << "its points stayed put";
  EXPECT_TRUE(box->isActive()) << "slept while touching an awake body";
  // Left alone, both sleep (the other by Bullet's rule after its 2 s deactivation time).
  for (int t = 0; t < 150; ++t) sc.tick();
  EXPECT_FALSE(box->isActive());
  EXPECT_FALSE(other->isActive());
  // Hit: awake again, its own thresholds back, the test started over.
  btRigidBody* ball = sc.s.add(std::make_unique<btBoxShape>(btVector3(btScalar(0.01), btScalar(0.01), btScalar(0.01))),
                               0.01, btVector3(btScalar(-0.1), 0, 0), btVector3(2, 0, 0));
  ball->getCollisionShape()->setMargin(btScalar(0.001));
  for (int t = 0; t < 6; ++t) sc.tick();
  EXPECT_TRUE(box->isActive());
  EXPECT_FALSE(test.settled());
  EXPECT_EQ(box->getLinearSleepingThreshold(), btScalar(0.8));
  EXPECT_EQ(box->getAngularSleepingThreshold(), btScalar(1.0));
  sc.s.world.removeAction(&test);
}

}  // namespace shard_sleep_test
}  // namespace bf::bullet
