// Pay only for what a scene needs: sleeping of bodies at rest (SleepDef, FemBody::isSleeping,
// FemBody::wake) and the damping switch (BodyDef::damping).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#include "bullet_fracture/error.h"
#include "bullet_fracture/world.h"
#include "support/helpers.h"
#include "support/long_run.h"

#ifdef BF_HAVE_SCENE
#include "scene/scene.h"
#endif

namespace bf {
namespace {

std::uint64_t hashOf(const FemBody& b) {
  return test::nodeStateHash(b.nodes().positions, b.nodes().velocities);
}

// A soft damped box (0.1 m, E = 1e5 Pa, psi = 5 Pa s) dropped from 2 cm onto the ground.
struct Drop {
  explicit Drop(bool sleep, IntegratorType type = IntegratorType::Explicit) : world(def(type)) {
    BodyDef d = defaultBodyDef();
    d.material = materialFromYoung(1000.0, 1e5, 0.3, 0.0, 5.0);
    d.position = Vec3(0, 0.07, 0);
    d.sleep.enabled = sleep;
    body = &world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {5, 5, 5}), d);
  }
  static WorldDef def(IntegratorType type) {
    WorldDef wd = defaultWorldDef();
    wd.ground.enabled = true;
    wd.integrator.type = type;
    wd.integrator.implicitDt = 1e-3;
    return wd;
  }
  // Steps frames of 1/60 s until the body sleeps or `limit` seconds have passed; returns the
  // time it fell asleep (infinity if it did not).
  double stepUntilAsleep(double limit) {
    while (world.time() < limit) {
      world.step(1.0 / 60.0);
      if (body->isSleeping()) return world.time();
    }
    return std::numeric_limits<double>::infinity();
  }
  World world;
  FemBody* body = nullptr;
};

// Bound on the time to fall asleep. The fall takes sqrt(2 * 0.02 / g) = 0.06 s; the ground
// spring (sqrt(1e6) = 1000 rad/s, damping ratio 0.5) rings down by e^-1 every 2 ms; the box's
// slowest mode (about 60 Hz for E = 1e5 Pa over 0.1 m; psi = 5 Pa s damps it at a rate of
// roughly psi w^2 / E ~ 7 / s) needs about ln(1 m/s / 0.01 m/s) / 7 ~ 0.7 s to slow below
// SleepDef::speed from the impact speed 0.6 m/s, then SleepDef::time (0.5 s) more. 1.5 s
// would do; 3 s is generous and still fails if the body never sleeps.
constexpr double kSleepBound = 3.0;

TEST(Sleep, BoxOnTheGroundFallsAsleepStaysStillAndCostsNothing) {
  Drop d(true);
  const double asleepAt = d.stepUntilAsleep(kSleepBound);
  ASSERT_LT(asleepAt, kSleepBound) << "the box never fell asleep on the ground";
  EXPECT_GE(asleepAt, d.body->sleepDef().time) << "it cannot sleep before resting for sleep.time";
  EXPECT_EQ(d.world.sleepingBodyCount(), 1);
  // At rest: every node slower than the threshold, on the ground.
  const Points& v = d.body->nodes().velocities;
  EXPECT_LT(v.colwise().norm().maxCoeff(), d.body->sleepDef().speed);
  const std::uint64_t before = hashOf(*d.body);
  const long evaluations = d.body->forceEvaluations();
  const long passes = d.body->fractureStats().passes;
  const std::int64_t skipped = d.world.skippedBodySubsteps();
  const std::int64_t substeps = d.world.substepCount();
  for (int f = 0; f < 30; ++f) d.world.step(1.0 / 60.0);
  EXPECT_TRUE(d.body->isSleeping());
  EXPECT_EQ(hashOf(*d.body), before) << "a sleeping body must stay exactly still";
  EXPECT_EQ(d.body->forceEvaluations(), evaluations) << "a sleeping body costs no force evaluation";
  EXPECT_EQ(d.body->fractureStats().passes, passes);
  EXPECT_EQ(d.world.skippedBodySubsteps() - skipped, d.world.substepCount() - substeps);
}

TEST(Sleep, AppliedForceWakesItAndItMoves) {
  Drop d(true);
  ASSERT_LT(d.stepUntilAsleep(kSleepBound), kSleepBound);
  const Vec3 com = d.body->centerOfMass();
  const long evaluations = d.body->forceEvaluations();
  // A sideways push of twice the body's weight on every node, as an adapter would write it.
  const double weight = d.body->totalMass() * 9.81;
  Points& f = d.body->externalForces();
  for (int i = 0; i < d.body->nodeCount(); ++i)
    f.col(i) = Vec3(2.0 * weight / d.body->nodeCount(), 0, 0);
  d.world.step(1.0 / 60.0);
  EXPECT_FALSE(d.body->isSleeping());
  EXPECT_GT(d.body->forceEvaluations(), evaluations);
  EXPECT_GT(d.body->centerOfMass().x(), com.x()) << "pushed along +x, it must move along +x";
}

TEST(Sleep, ZeroExternalForceDoesNotWakeIt) {
  Drop d(true);
  ASSERT_LT(d.stepUntilAsleep(kSleepBound), kSleepBound);
  d.body->externalForces().setZero();  // an adapter that found no contact this substep
  d.world.step(1.0 / 60.0);
  EXPECT_TRUE(d.body->isSleeping());
}

TEST(Sleep, GravityChangeStateChangeAndWakeWakeIt) {
  Drop d(true);
  ASSERT_LT(d.stepUntilAsleep(kSleepBound), kSleepBound);
  d.world.setGravity(d.world.def().gravity);  // unchanged: stays asleep
  EXPECT_TRUE(d.body->isSleeping());
  d.world.setGravity(Vec3(0, 9.81, 0));
  EXPECT_FALSE(d.body->isSleeping());
  d.body->sleep();
  d.body->velocities().col(0).setZero();
  EXPECT_FALSE(d.body->isSleeping()) << "writing the state wakes the body";
  d.body->sleep();
  d.body->wake();
  EXPECT_FALSE(d.body->isSleeping());
  EXPECT_EQ(d.body->restingTime(), 0.0);
}

TEST(Sleep, DisabledNeverSleeps) {
  Drop d(false);
  EXPECT_EQ(d.stepUntilAsleep(kSleepBound), std::numeric_limits<double>::infinity());
  EXPECT_EQ(d.world.skippedBodySubsteps(), 0);
}

TEST(Sleep, ImplicitBoxFallsAsleepToo) {
  BF_LONG_RUN();
  Drop d(true, IntegratorType::Implicit);
  ASSERT_LT(d.stepUntilAsleep(kSleepBound), kSleepBound);
  const std::uint64_t before = hashOf(*d.body);
  const long evaluations = d.body->forceEvaluations();
  for (int f = 0; f < 10; ++f) d.world.step(1.0 / 60.0);
  EXPECT_EQ(hashOf(*d.body), before);
  EXPECT_EQ(d.body->forceEvaluations(), evaluations);
}

TEST(Sleep, AConstraintThatStartsLaterWakesIt) {
  WorldDef wd = defaultWorldDef();
  wd.gravity = Vec3::Zero();
  World world(wd);
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000.0, 1e5, 0.3, 0.0, 5.0);
  NodeConstraintDef c;
  c.regionMin = Vec3(-1, -1, -1);
  c.regionMax = Vec3(1, 1, 1);
  c.velocity = Vec3(0, 0, 0.1);
  c.start = 1.0;
  def.constraints.push_back(c);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), def);
  for (int f = 0; f < 54; ++f) world.step(1.0 / 60.0);  // 0.9 s at rest: asleep after 0.5 s
  EXPECT_TRUE(b.isSleeping());
  for (int f = 0; f < 12; ++f) world.step(1.0 / 60.0);  // past t = 1 s: driven
  EXPECT_FALSE(b.isSleeping());
  EXPECT_GT(b.centerOfMass().z(), 0.0);
}

TEST(Sleep, BadSettingsAreRefusedByName) {
  BodyDef def = defaultBodyDef();
  def.sleep.speed = 0.0;
  try {
    FemBody b(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1}), def);
    FAIL() << "sleep.speed = 0 was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind("sleep.speed:", 0), 0u) << e.what();
  }
  def = defaultBodyDef();
  def.sleep.time = -1.0;
  EXPECT_THROW(FemBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1}), def), Error);
  def = defaultBodyDef();
  def.sleep.rmsSpeed = std::nan("");
  try {
    FemBody b(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1}), def);
    FAIL() << "sleep.rms_speed = NaN was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind("sleep.rms_speed:", 0), 0u) << e.what();
  }
}

// SleepDef::rmsSpeed: a still body with one light node kept moving faster than SleepDef::speed
// (a sliver's corner jostled by a shard) falls asleep when the nodes' mass-weighted rms speed,
// v_node sqrt(m_node / M), is under rmsSpeed: at half of it after sleep.time, at twice never,
// and with the criterion off (0) never either.
TEST(Sleep, ALightNodeMovingInAStillBodyKeepsItAwakeOnlyAboveTheRmsSpeed) {
  for (const double factor : {0.5, 2.0, -1.0}) {
    BodyDef def = defaultBodyDef();
    def.material = materialFromYoung(1000.0, 1e5, 0.3, 0.0, 5.0);
    if (factor < 0.0) def.sleep.rmsSpeed = 0.0;
    FemBody b(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {5, 5, 5}), def);
    const double rms = factor < 0.0 ? 0.001 : def.sleep.rmsSpeed;
    const double m = b.nodes().mass[0], total = b.totalMass();  // node 0: a corner
    const double v = std::abs(factor) * rms * std::sqrt(total / m);
    ASSERT_GT(v, def.sleep.speed) << "the node must be too fast for the per-node test";
    b.velocities().col(0) = Vec3(v, 0, 0);
    const double h = 1.0 / 60.0;
    double asleepAt = std::numeric_limits<double>::infinity();
    for (int f = 0; f < 60 && !b.isSleeping(); ++f)
      if (b.updateSleep(f * h, h)) asleepAt = (f + 1) * h;
    if (factor == 0.5) {
      EXPECT_NEAR(asleepAt, def.sleep.time, h + 1e-12) << factor;
    } else {
      EXPECT_FALSE(b.isSleeping()) << factor;
    }
  }
}

// damping = false is exactly a material without damping, and skips the term.
TEST(Switches, DampingOffEqualsAnUndampedMaterialBitForBit) {
  auto run = [](bool dampingSwitch, double psi, IntegratorType type) {
    WorldDef wd = defaultWorldDef();
    wd.ground.enabled = true;
    wd.integrator.type = type;
    wd.integrator.implicitDt = 1e-3;
    World world(wd);
    BodyDef def = defaultBodyDef();
    def.material = materialFromYoung(1000.0, 1e5, 0.3, 0.0, psi);
    def.damping = dampingSwitch;
    def.position = Vec3(0, 0.06, 0);
    def.angularVelocity = Vec3(0, 0, 3);
    FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {3, 3, 3}), def);
    EXPECT_EQ(b.isDamped(), dampingSwitch && psi > 0.0);
    for (int f = 0; f < 3; ++f) world.step(1.0 / 60.0);
    return hashOf(b);
  };
  for (IntegratorType type : {IntegratorType::Explicit, IntegratorType::Implicit}) {
    EXPECT_EQ(run(false, 5.0, type), run(true, 0.0, type));
    EXPECT_NE(run(true, 5.0, type), run(true, 0.0, type)) << "damping must matter when on";
  }
}

#ifdef BF_HAVE_SCENE
TEST(Switches, SceneKeysReachTheDefs) {
  const scene::SceneDef s = scene::parseScene(R"({"threads": 2, "bodies": [
      {"mesh": {"box": {"size": [0.1, 0.1, 0.1], "cells": [1, 1, 1]}},
       "damping": false, "sleep": {"speed": 0.002, "rms_speed": 0.0005, "time": 1.5}},
      {"mesh": {"box": {"size": [0.1, 0.1, 0.1], "cells": [1, 1, 1]}}, "sleep": false}]})",
                                              "");
  EXPECT_EQ(s.world.threads, 2);
  EXPECT_FALSE(s.bodies[0].def.damping);
  EXPECT_TRUE(s.bodies[0].def.sleep.enabled);
  EXPECT_EQ(s.bodies[0].def.sleep.speed, 0.002);
  EXPECT_EQ(s.bodies[0].def.sleep.time, 1.5);
  EXPECT_EQ(s.bodies[0].def.sleep.rmsSpeed, 0.0005);
  EXPECT_FALSE(s.bodies[1].def.sleep.enabled);
  EXPECT_TRUE(s.bodies[1].def.damping);
  auto errorOf = [](const std::string& text) {
    try {
      scene::parseScene(text, "");
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const std::string box = R"("mesh": {"box": {"size": [0.1, 0.1, 0.1], "cells": [1, 1, 1]}})";
  EXPECT_EQ(errorOf(R"({"threads": 0, "bodies": [{)" + box + "}]}").rfind("threads:", 0), 0u);
  EXPECT_NE(errorOf(R"({"bodies": [{)" + box + R"(, "sleep": {"speed": -1}}]})")
                .find("bodies[0].sleep.speed"),
            std::string::npos);
  EXPECT_NE(errorOf(R"({"bodies": [{)" + box + R"(, "damping": 1}]})").find("bodies[0].damping"),
            std::string::npos);
  EXPECT_NE(errorOf(R"({"bodies": [{)" + box + R"(, "sleep": {"rms_speed": -0.001}}]})")
                .find("bodies[0].sleep.rms_speed"),
            std::string::npos);
}
#endif

}  // namespace
}  // namespace bf
