// The world: substep selection, time keeping, settings validation, determinism.
#include "bullet_fracture/world.h"

#include <cstring>

#include <gtest/gtest.h>

#include "bullet_fracture/error.h"
#include "support/helpers.h"

namespace bf {
namespace {

std::uint64_t runAndHash() {
  WorldDef wd = defaultWorldDef();
  wd.ground.enabled = true;
  World world(wd);
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 2e5, 0.3, 0.0, 20.0);
  def.position = Vec3(0, 0.08, 0);
  def.angularVelocity = Vec3(0, 0, 3);
  world.addBody(test::irregularBox(Vec3(0.1, 0.1, 0.1), {3, 3, 3}, 0.3, 9), def);
  for (int f = 0; f < 20; ++f) world.step(1.0 / 60.0);
  const FemBody& b = *world.bodies()[0];
  std::uint64_t h = test::fnv1a(b.nodes().positions.data(), sizeof(double) * b.nodes().positions.size());
  return test::fnv1a(b.nodes().velocities.data(), sizeof(double) * b.nodes().velocities.size(), h);
}

TEST(World, SameInputGivesBitIdenticalState) { EXPECT_EQ(runAndHash(), runAndHash()); }

TEST(World, SubstepsFollowTheStabilityLimitAndSafety) {
  WorldDef wd = defaultWorldDef();
  wd.integrator.safety = 0.25;
  World world(wd);
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e6, 0.3);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), def);
  EXPECT_DOUBLE_EQ(world.substep(), 0.25 * b.stableTimeStep(nullptr));
  const double frame = 1.0 / 60.0;
  world.step(frame);
  EXPECT_EQ(world.substepCount(), static_cast<long>(std::ceil(frame / world.substep())));
  EXPECT_DOUBLE_EQ(world.time(), frame);
  // A fixed step is used as given.
  WorldDef fixed = defaultWorldDef();
  fixed.integrator.fixedDt = 1e-4;
  World w2(fixed);
  w2.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1}), def);
  w2.step(1e-2);
  EXPECT_EQ(w2.substepCount(), 100);
}

TEST(World, DampingShortensTheStableStep) {
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e6, 0.3, 0.0, 0.0);
  FemBody a(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), def);
  def.material.psi = 1e3;
  FemBody b(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), def);
  EXPECT_LT(b.stableTimeStep(nullptr), a.stableTimeStep(nullptr));
}

TEST(World, TooManySubstepsThrowsInsteadOfHanging) {
  WorldDef wd = defaultWorldDef();
  wd.integrator.maxSubstepsPerStep = 10;
  World world(wd);
  world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), defaultBodyDef());
  EXPECT_THROW(world.step(1.0), Error);
  EXPECT_THROW(world.step(std::numeric_limits<double>::quiet_NaN()), Error);
  EXPECT_THROW(world.step(-1.0), Error);
}

TEST(World, SettingsValidationNamesTheField) {
  auto errorOf = [](const WorldDef& d) {
    try {
      World w(d);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  WorldDef d = defaultWorldDef();
  d.integrator.safety = 1.5;
  EXPECT_NE(errorOf(d).find("integrator.safety"), std::string::npos);
  d = defaultWorldDef();
  d.integrator.fixedDt = -1;
  EXPECT_NE(errorOf(d).find("integrator.dt"), std::string::npos);
  d = defaultWorldDef();
  d.gravity.y() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NE(errorOf(d).find("gravity[1]"), std::string::npos);
  d = defaultWorldDef();
  d.ground.enabled = true;
  d.ground.friction = -0.1;
  EXPECT_NE(errorOf(d).find("ground.friction"), std::string::npos);
  d = defaultWorldDef();
  d.ground.enabled = true;
  d.ground.normal = Vec3::Zero();
  EXPECT_NE(errorOf(d).find("ground.normal"), std::string::npos);
}

TEST(World, VelocityVerletAgreesWithSymplecticEulerOnSmoothMotion) {
  // Both are second-order for positions of a smooth trajectory: a body falling freely under
  // gravity lands on the analytic parabola with either scheme.
  for (ExplicitScheme s : {ExplicitScheme::SymplecticEuler, ExplicitScheme::VelocityVerlet}) {
    WorldDef wd = defaultWorldDef();
    wd.integrator.scheme = s;
    World world(wd);
    BodyDef def = defaultBodyDef();
    def.velocity = Vec3(1, 2, 0);
    FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1}), def);
    const Vec3 c0 = b.centerOfMass();
    for (int f = 0; f < 30; ++f) world.step(1.0 / 60.0);
    const double t = world.time();
    const Vec3 expected = c0 + def.velocity * t + 0.5 * wd.gravity * t * t;
    EXPECT_LT((b.centerOfMass() - expected).norm(), 1e-3 * 9.81 * t * t) << static_cast<int>(s);
  }
}

}  // namespace
}  // namespace bf
