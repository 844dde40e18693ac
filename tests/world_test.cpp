// The world: substep selection, time keeping, settings validation, determinism.
#include "bullet_fracture/world.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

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
  return test::nodeStateHash(b.nodes().positions, b.nodes().velocities);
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

// A listener that does a little work, so that its part of the profile is measurable.
class BusyListener : public SubstepListener {
 public:
  void beforeSubstep(World&, double, double) override { spin(); }
  void afterSubstep(World&, double, double) override { spin(); }

 private:
  void spin() {
    for (int i = 0; i < 2000; ++i) sink_ = sink_ * 1.0000001 + 1e-9;
  }
  volatile double sink_ = 1.0;
};

TEST(World, TheProfileShowsWhereAStepWentAndOnlyThePartsItUses) {
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e6, 0.3);
  def.position = Vec3(0, 0.1, 0);
  // Explicit, unbreakable: no fracture pass, no Newton matrix, no solve, exactly.
  WorldDef wd = defaultWorldDef();
  wd.ground.enabled = true;
  World world(wd);
  world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {3, 3, 3}), def);
  world.step(1.0 / 60.0);
  StepProfile p = world.lastProfile();
  EXPECT_GT(p.step, 0.0);
  EXPECT_GT(p.bodies, 0.0);
  EXPECT_EQ(p.fracture, 0.0);
  EXPECT_EQ(p.assembly, 0.0);
  EXPECT_EQ(p.solve, 0.0);
  EXPECT_EQ(p.listener, 0.0);  // none coupled
  // Each part is timed inside the step, the bodies' own parts inside `bodies`.
  EXPECT_LE(p.listener + p.contact + p.bodies, p.step);
  // Implicit and breakable, with a listener: every part is there.
  WorldDef wi = wd;
  wi.integrator.type = IntegratorType::Implicit;
  World implicitWorld(wi);
  def.material.toughness = 50.0;
  implicitWorld.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {3, 3, 3}), def);
  BusyListener listener;
  implicitWorld.setSubstepListener(&listener);
  implicitWorld.step(1.0 / 60.0);
  p = implicitWorld.lastProfile();
  EXPECT_GT(p.listener, 0.0);
  EXPECT_GT(p.fracture, 0.0);
  EXPECT_GT(p.assembly, 0.0);
  EXPECT_GT(p.solve, 0.0);
  EXPECT_LE(p.fracture + p.assembly + p.solve, p.bodies * (1.0 + 1e-12));
  EXPECT_LE(p.listener + p.contact + p.bodies, p.step);
  // The body's running totals hold the same seconds as the step's parts.
  const FemBody& b = *implicitWorld.bodies()[0];
  EXPECT_NEAR(b.implicitStats().assemblySeconds, p.assembly, 1e-12);
  EXPECT_NEAR(b.implicitStats().solveSeconds, p.solve, 1e-12);
  EXPECT_NEAR(b.fractureStats().seconds, p.fracture, 1e-12);
  // A step of an empty world profiles nothing.
  World empty(wd);
  empty.step(0.01);
  EXPECT_EQ(empty.lastProfile().step, 0.0);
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
  d.integrator.errorTolerance = -1e-3;
  EXPECT_NE(errorOf(d).find("integrator.error_tolerance"), std::string::npos);
  d.integrator.errorTolerance = 1e-3;
  d.integrator.fixedDt = 1e-4;  // error control needs automatic substeps
  EXPECT_NE(errorOf(d).find("integrator.error_tolerance"), std::string::npos);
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

// A soft cube dropped 5 cm onto the ground's penalty spring, explicit: its centre of mass at
// `t` s and the substeps taken, at `safety` and `tolerance` (integrator.error_tolerance).
struct DropRun {
  Vec3 center, velocity;
  long substeps;
  double largestEstimate;
};
DropRun dropRun(ExplicitScheme scheme, double safety, double tolerance, double t) {
  WorldDef wd = defaultWorldDef();
  wd.ground.enabled = true;
  wd.integrator.scheme = scheme;
  wd.integrator.safety = safety;
  wd.integrator.errorTolerance = tolerance;
  World world(wd);
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e5, 0.3);
  def.position = Vec3(0.0, 0.1, 0.0);
  def.angularVelocity = Vec3(0.0, 0.0, 2.0);
  def.sleep.enabled = false;
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), def);
  DropRun r{};
  const int frames = static_cast<int>(std::lround(t * 240.0));
  for (int f = 0; f < frames; ++f) {
    world.step(1.0 / 240.0);
    r.largestEstimate = std::max(r.largestEstimate, world.lastErrorEstimate());
  }
  r.center = b.centerOfMass();
  r.velocity = b.nodes().velocities * b.nodes().mass / b.nodes().mass.sum();
  r.substeps = world.substepCount();
  return r;
}

TEST(World, ErrorControlSpendsSubstepsWhereTheAccelerationsChange) {
  for (ExplicitScheme s : {ExplicitScheme::SymplecticEuler, ExplicitScheme::VelocityVerlet}) {
    // In free fall (the cube lands at about 0.1 s) the accelerations hardly change (a spin of
    // 2 rad/s turns them by 2 h rad a substep): the same substeps as without error control.
    EXPECT_EQ(dropRun(s, 0.5, 1e-3, 0.08).substeps, dropRun(s, 0.5, 0.0, 0.08).substeps);
    // Through the bounce (back up by 0.25 s) against a run at a fiftieth of the substep: at
    // half the stability limit the ground spring's onset changes a node's acceleration by
    // hundreds of m/s^2 within a substep (estimates of 0.3-0.4 m/s, 0.1 m/s off in the
    // rebound); held to 1 mm/s a substep, the error is over ten times smaller, for a fraction
    // of the reference's substeps.
    const double t = 0.25;
    const DropRun ref = dropRun(s, 0.01, 0.0, t);
    const DropRun plain = dropRun(s, 0.5, 0.0, t);
    const DropRun controlled = dropRun(s, 0.5, 1e-3, t);
    const auto err = [&](const DropRun& r) { return (r.velocity - ref.velocity).norm(); };
    EXPECT_GT(err(plain), 0.03) << static_cast<int>(s) << ": the bounce is no test of the control";
    EXPECT_LT(err(controlled), 0.1 * err(plain)) << static_cast<int>(s);
    EXPECT_LT((controlled.center - ref.center).norm(), 0.1 * (plain.center - ref.center).norm()) << static_cast<int>(s);
    EXPECT_GT(controlled.substeps, plain.substeps);
    EXPECT_LT(4 * controlled.substeps, ref.substeps) << static_cast<int>(s);
    EXPECT_GT(controlled.largestEstimate, 1e-3) << "the onset's substep is over the tolerance, as documented";
    // Deterministic, like every step.
    const DropRun again = dropRun(s, 0.5, 1e-3, t);
    EXPECT_EQ(again.substeps, controlled.substeps);
    EXPECT_EQ(std::memcmp(again.center.data(), controlled.center.data(), sizeof(double) * 3), 0);
  }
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


// A listener that pushes every node with a constant external force and records the substeps.
class ConstantPush : public SubstepListener {
 public:
  explicit ConstantPush(Vec3 f) : force_(std::move(f)) {}
  void beforeSubstep(World& world, double t, double h) override {
    for (auto& b : world.bodies()) b->externalForces().colwise() = force_;
    before.push_back(t);
    stepSum += h;
  }
  void afterSubstep(World&, double t, double) override { after.push_back(t); }
  double maxSubstep(const World&) const override { return limit; }
  std::vector<double> before, after;
  double stepSum = 0.0;
  double limit = std::numeric_limits<double>::infinity();

 private:
  Vec3 force_;
};

TEST(World, ListenerForcesAccelerateEveryNodeByForceOverMass) {
  World world(defaultWorldDef());
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e5, 0.3);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), def);
  ConstantPush push(Vec3(0.0, 0.0, 1e-3));
  push.limit = 1e-4;
  world.setSubstepListener(&push);
  EXPECT_LE(world.substep(), push.limit);
  const double dt = 1e-2;
  world.step(dt);
  // Internal forces sum to zero, so the momentum grows by exactly (sum of external forces) * dt.
  const double expected = 1e-3 * b.nodeCount() * dt;
  EXPECT_NEAR(b.linearMomentum().z(), expected, 1e-12 * expected + 1e-18);
  EXPECT_NEAR(push.stepSum, dt, 1e-15);
  ASSERT_EQ(push.before.size(), push.after.size());
  EXPECT_GE(push.before.size(), static_cast<std::size_t>(std::ceil(dt / push.limit)));
  for (std::size_t i = 0; i < push.before.size(); ++i) EXPECT_EQ(push.before[i], push.after[i]);
  world.setSubstepListener(nullptr);
  const Vec3 p = b.linearMomentum();
  world.step(dt);  // the buffer stays as it was last written
  EXPECT_NEAR(b.linearMomentum().z() - p.z(), expected, 1e-12 * expected);
  b.clearExternalForces();
  const Vec3 q = b.linearMomentum();
  world.step(dt);
  EXPECT_NEAR(b.linearMomentum().z(), q.z(), 1e-15);
}

TEST(World, RemoveBodyForgetsOnlyThatBody) {
  World world(defaultWorldDef());
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e5, 0.3);
  FemBody& a = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1}), def);
  FemBody& c = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1}), def);
  EXPECT_TRUE(world.removeBody(a));
  ASSERT_EQ(world.bodies().size(), 1u);
  EXPECT_EQ(world.bodies()[0].get(), &c);
  World other(defaultWorldDef());
  EXPECT_FALSE(world.removeBody(other.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1}), def)));
  EXPECT_TRUE(world.removeBody(c));
  EXPECT_TRUE(world.bodies().empty());
  world.step(1e-3);  // an empty world only keeps time
  EXPECT_NEAR(world.time(), 1e-3, 1e-18);
}

}  // namespace
}  // namespace bf
