// The implicit integrator's substep (implicit_solver.cpp): a cantilever's static deflection,
// energy, momentum, listeners, constraints, stiff materials at frame-size steps, fracture,
// adapter springs and eliminated rigid bodies, determinism and the settings' validation. The
// matrix, its preconditioner and the solve have their own files (implicit_assembly_test.cpp,
// implicit_coarse_test.cpp, implicit_cg_test.cpp).
#include "implicit_solver.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <random>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/error.h"
#include "bullet_fracture/world.h"
#include "parallel.h"
#include "support/helpers.h"
#include "support/implicit_fixtures.h"

namespace bf {
namespace {

using test::bodyWith;
using test::Cantilever;
using test::damped;
using test::implicitWorld;
using test::settleCantilever;

TEST(Implicit, ASubstepTakesTheLastEndStateForcesOnlyWhileTheStateIsUntouched) {
  // A breakable body's substep ends with a force loop at its end state (for the fracture
  // pass's bounds), and the next substep's first force loop is at that same state: it takes
  // those forces instead, unless a node moved or the body changed in between. A solver that
  // takes them and one that runs every loop must agree bit for bit, step by step, also when a
  // velocity is nudged between two steps (which the first must notice).
  Material mat = damped(1e6, 0.3, 5.0, 20.0);
  mat.toughness = 1e12;  // breakable, so the end-state loop runs; nothing here breaks it
  const TetMesh mesh = test::irregularBox(Vec3(0.1, 0.12, 0.08), {3, 3, 2}, 0.3, 3);
  FemBody a(mesh, bodyWith(mat)), c(mesh, bodyWith(mat));
  Mat3 stretch;
  stretch << 1.05, 0.02, 0.0, -0.01, 0.97, 0.02, 0.01, 0.0, 1.03;
  for (FemBody* b : {&a, &c}) b->positions() = stretch * b->nodes().positions;
  detail::ImplicitSolver taking, running;
  running.setEndStateReuse(false);
  const IntegratorDef settings = defaultWorldDef().integrator;
  ForceContext ctx;
  ctx.gravity = Vec3(0.0, -9.81, 0.0);
  const double h = 1.0 / 120.0;
  constexpr int kSteps = 10, kNudged = 6;
  const auto sameBits = [](const Points& x, const Points& y) {
    return x.size() == y.size() && std::memcmp(x.data(), y.data(), sizeof(double) * static_cast<std::size_t>(x.size())) == 0;
  };
  for (int k = 0; k < kSteps; ++k) {
    if (k == kNudged)
      for (FemBody* b : {&a, &c}) b->velocities()(1, 4) += 1e-3;
    taking.step(a, k * h, h, settings, ctx);
    running.step(c, k * h, h, settings, ctx);
    ASSERT_TRUE(sameBits(a.nodes().positions, c.nodes().positions)) << "step " << k;
    ASSERT_TRUE(sameBits(a.nodes().velocities, c.nodes().velocities)) << "step " << k;
    ASSERT_TRUE(sameBits(a.nodes().forces, c.nodes().forces)) << "step " << k;
  }
  ASSERT_GT((a.nodes().forces - ctx.gravity * a.nodes().mass.transpose()).norm(), 0.0);  // strained: forces act
  // Every substep but the first and the nudged one began where the last one ended.
  EXPECT_EQ(a.implicitStats().forceLoopsReused, kSteps - 2);
  EXPECT_EQ(c.implicitStats().forceLoopsReused, 0);
  EXPECT_EQ(c.forceEvaluations() - a.forceEvaluations(), kSteps - 2);
}

TEST(Implicit, CantileverSettlesBelowTheBeamTheoryDeflectionAndConvergesTowardIt) {
  // A 0.5 m beam, 5 cm square, E = 1e8 Pa, under its own weight. Euler–Bernoulli:
  // tip = q L^4 / (8 E I), and the load's compliance (work) sum m g u = q^2 L^5 / (20 E I),
  // q = rho g A. Timoshenko adds the shear part q^2 L^3 / (3 kappa G A) (kappa = 5/6), about
  // 1 % here. Displacement finite elements are too stiff: the compliance of the discrete
  // static solution is below the exact one, and grows as nested meshes are refined. The
  // lumped-mass gravity load is the consistent load for linear tets, so the compliance is
  // the one the theorem is about. The box meshes 10x1x1 and 20x2x2 are nested (Kuhn cells).
  const double L = 0.5, w = 0.05, rho = 1000.0, E = 1e8, nu = 0.3;
  const Material mat = damped(E, nu, 0.0, 0.0, rho);
  const double g = 9.81, A = w * w, I = w * w * w * w / 12.0, q = rho * g * A;
  const double G = E / (2 * (1 + nu));
  const double complianceBeam =
      q * q * std::pow(L, 5) / (20 * E * I) + q * q * L * L * L / (3 * (5.0 / 6.0) * G * A);
  const Cantilever coarse = settleCantilever(L, w, mat, 10, 1);
  const Cantilever fine = settleCantilever(L, w, mat, 20, 2);
  // Static: the net force on every free node is a tiny fraction of its weight.
  EXPECT_LT(coarse.maxResidualOverWeight, 1e-4);
  EXPECT_LT(fine.maxResidualOverWeight, 1e-4);
  EXPECT_GT(coarse.compliance, 0.0);
  EXPECT_GT(fine.compliance, coarse.compliance);
  // Small deflection (tip / L ~ 0.7 %): the geometric nonlinearity changes the compliance by
  // O((tip / L)^2), far below the 3 % allowed here for it and the clamp's 3D end effects.
  EXPECT_LT(fine.compliance, 1.03 * complianceBeam);
  EXPECT_GT(fine.tip, coarse.tip);
  EXPECT_LT(fine.tip, 1.03 * q * std::pow(L, 4) / (8 * E * I));
}

TEST(Implicit, EnergyNeverIncreasesWithoutExternalWork) {
  // Free body, no gravity, released from a 5 % stretch, spinning. Backward Euler on a convex
  // energy loses energy every step: E1 - E0 <= -|v1 - v0|^2_M / 2. St. Venant–Kirchhoff is
  // convex near the rest shape, so with an exact solve no step may gain energy. The solve is
  // inexact (CG tolerance eta, Newton linearised); the error in each velocity component is
  // about eta times the change, so allow eta times the kinetic plus elastic energy per step.
  for (double psi : {0.0, 50.0}) {
    for (int newton : {1, 3}) {
      WorldDef wd = implicitWorld(1.0 / 60.0, newton);
      wd.gravity = Vec3::Zero();
      World world(wd);
      BodyDef def = bodyWith(damped(1e6, 0.3, 0.0, psi));
      def.angularVelocity = Vec3(0.5, 2.0, 0.0);
      FemBody& b = world.addBody(test::irregularBox(Vec3(0.2, 0.1, 0.1), {4, 2, 2}, 0.25, 6), def);
      const Vec3 c = b.centerOfMass();
      for (int i = 0; i < b.nodeCount(); ++i)
        b.positions()(0, i) = c.x() + 1.05 * (b.positions()(0, i) - c.x());
      double e = b.kineticEnergy() + b.elasticEnergy();
      const double e0 = e;
      for (int s = 0; s < 60; ++s) {
        world.step(1.0 / 60.0);
        const double next = b.kineticEnergy() + b.elasticEnergy();
        ASSERT_LE(next, e * (1 + wd.integrator.cgTolerance)) << "psi " << psi << " newton " << newton << " step " << s;
        e = next;
      }
      EXPECT_LT(e, e0);
    }
  }
}

TEST(Implicit, StiffMaterialAtThirtyHertzStaysFiniteAndSettles) {
  // Glass-like (E = 7e10 Pa): the explicit limit on this mesh is about a microsecond, the
  // step here 1/30 s, 30,000 times longer. Dropped 5 cm onto the ground it must come to rest
  // standing on it.
  WorldDef wd = implicitWorld(1.0 / 30.0);
  wd.ground.enabled = true;
  World world(wd);
  BodyDef def = bodyWith(damped(7e10, 0.22, 0.0, 0.0, 2500.0));
  def.position = Vec3(0, 0.1, 0);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {3, 3, 3}), def);
  EXPECT_GT(1.0 / 30.0, 1e4 * b.stableTimeStep(&world.def().ground));
  const double released = b.totalMass() * 9.81 * 0.05;
  for (int f = 0; f < 60; ++f) world.step(1.0 / 30.0);
  ASSERT_TRUE(allFinite(b.nodes().positions));
  ASSERT_TRUE(allFinite(b.nodes().velocities));
  EXPECT_EQ(b.invertedCount(), 0);
  EXPECT_LT(b.kineticEnergy(), 1e-6 * released);
  // Resting on the ground: the centre at half height within the ground's sink g / stiffness
  // (times the ratio of total to bottom mass, below 20 here) and the glass's own sag.
  EXPECT_NEAR(b.centerOfMass().y(), 0.05, 20 * 9.81 / wd.ground.stiffness);
  EXPECT_EQ(b.implicitStats().cgUnconverged, 0);
}

TEST(Implicit, FreeFlightConservesLinearMomentumToRoundoff) {
  // Internal forces sum to zero and the rigid translation is an exact eigenvector of the
  // Newton matrix: the momentum changes by exactly h times the external force, even though
  // each CG solve is only good to 1e-4.
  WorldDef wd = implicitWorld(1.0 / 60.0);
  wd.gravity = Vec3(0, -9.81, 0);
  World world(wd);
  BodyDef def = bodyWith(damped(1e6, 0.3, 0.0, 10.0));
  def.velocity = Vec3(0.5, -0.2, 0.1);
  def.angularVelocity = Vec3(1.0, 2.0, -0.5);
  FemBody& b = world.addBody(test::irregularBox(Vec3(0.2, 0.15, 0.1), {3, 3, 2}, 0.25, 31), def);
  const Vec3 c = b.centerOfMass();
  for (int i = 0; i < b.nodeCount(); ++i)
    b.positions()(0, i) = c.x() + 1.03 * (b.positions()(0, i) - c.x());
  const Vec3 p0 = b.linearMomentum();
  const int steps = 60;
  for (int s = 0; s < steps; ++s) world.step(1.0 / 60.0);
  const Vec3 expected = p0 + b.totalMass() * wd.gravity * world.time();
  EXPECT_LT((b.linearMomentum() - expected).norm(), 1e-12 * steps * expected.norm());
  EXPECT_GT(b.implicitStats().cgIterations, 0);
}

// A listener that pushes every node with a constant force.
class Push : public SubstepListener {
 public:
  explicit Push(Vec3 f) : force_(std::move(f)) {}
  void beforeSubstep(World& world, double, double h) override {
    for (auto& b : world.bodies()) b->externalForces().colwise() = force_;
    ++calls;
    sum += h;
  }
  void afterSubstep(World&, double, double) override { ++after; }
  double maxSubstep(const World&) const override { return 0.005; }
  int calls = 0, after = 0;
  double sum = 0.0;

 private:
  Vec3 force_;
};

TEST(Implicit, ListenerIsCalledAroundEverySubstepAndItsForcesAct) {
  WorldDef wd = implicitWorld(1.0 / 60.0);
  wd.gravity = Vec3::Zero();
  World world(wd);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), bodyWith(damped(1e5, 0.3, 0, 1)));
  Push push(Vec3(0, 0, 1e-3));
  world.setSubstepListener(&push);
  EXPECT_EQ(world.substep(), 0.005);  // the listener's limit is shorter than implicit_dt
  world.step(1.0 / 60.0);
  EXPECT_EQ(push.calls, 4);  // ceil((1/60) / 0.005)
  EXPECT_EQ(push.after, 4);
  EXPECT_NEAR(push.sum, 1.0 / 60.0, 1e-15);
  const double expected = 1e-3 * b.nodeCount() / 60.0;
  EXPECT_NEAR(b.linearMomentum().z(), expected, 1e-12 * expected);
}

TEST(Implicit, PinnedAndDrivenNodesFollowTheirConstraints) {
  WorldDef wd = implicitWorld(1.0 / 60.0);
  World world(wd);
  BodyDef def = bodyWith(damped(1e6, 0.3, 0.0, 20.0));
  NodeConstraintDef pin;
  pin.regionMin = Vec3(-1, 0.05 - 1e-9, -1);
  pin.regionMax = Vec3(1, 1, 1);
  NodeConstraintDef drive;
  drive.regionMin = Vec3(-1, -1, -1);
  drive.regionMax = Vec3(1, -0.05 + 1e-9, 1);
  drive.velocity = Vec3(0, -0.1, 0);
  drive.end = 0.1;
  def.constraints = {pin, drive};
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), def);
  const Points x0 = b.nodes().positions;
  for (int f = 0; f < 6; ++f) world.step(1.0 / 60.0);  // t = 0.1
  for (int i = 0; i < b.nodeCount(); ++i) {
    if (x0(1, i) > 0.05 - 1e-9) {
      EXPECT_EQ(b.nodes().positions.col(i), x0.col(i)) << i;
    }
    if (x0(1, i) < -0.05 + 1e-9) {
      EXPECT_NEAR(b.nodes().positions(1, i) - x0(1, i), -0.01, 1e-12) << i;
    }
  }
  const double yStretched = b.nodes().positions(1, 0);
  for (int f = 0; f < 3; ++f) world.step(1.0 / 60.0);
  EXPECT_GT(b.nodes().positions(1, 0), yStretched + 1e-4);  // released, it springs back
}

TEST(Implicit, PulledBarBreaksUnderImplicitSteps) {
  // The bar_pull scene's bar (toughness 2 N, ends driven apart at 0.2 m/s each), stepped
  // implicitly at 1/60 s: the fracture pass runs after every substep, so the bar must end in
  // pieces, with its mass unchanged and its state finite. Pulled quasi-statically the stress is
  // nearly uniform, so where it breaks is not asserted.
  WorldDef wd = implicitWorld(1.0 / 60.0);
  wd.gravity = Vec3::Zero();
  World world(wd);
  Material mat = damped(1e5, 0.25, 0.0, 5.0, materialPreset("rubber").density);
  mat.toughness = 2.0;
  BodyDef def = bodyWith(mat);
  test::pullEndsApart(def, 0.1749, 0.2);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.4, 0.05, 0.05), {16, 2, 2}), def);
  ASSERT_TRUE(b.canFracture());
  const double m0 = b.totalMass();
  for (int f = 0; f < 30; ++f) world.step(1.0 / 60.0);
  EXPECT_GE(b.pieceCount(), 2);
  EXPECT_GT(b.fractureStats().events, 0);
  EXPECT_EQ(b.fractureStats().passes, 30);
  EXPECT_NEAR(b.totalMass(), m0, 1e-12 * m0);
  EXPECT_TRUE(allFinite(b.nodes().positions));
  EXPECT_TRUE(allFinite(b.nodes().velocities));
}

std::uint64_t runImplicitAndHash() {
  WorldDef wd = implicitWorld(1.0 / 60.0, 2);
  wd.ground.enabled = true;
  World world(wd);
  BodyDef def = bodyWith(damped(2e5, 0.3, 0.0, 20.0));
  def.position = Vec3(0, 0.08, 0);
  def.angularVelocity = Vec3(0, 0, 3);
  world.addBody(test::irregularBox(Vec3(0.1, 0.1, 0.1), {3, 3, 3}, 0.3, 9), def);
  for (int f = 0; f < 20; ++f) world.step(1.0 / 60.0);
  const FemBody& b = *world.bodies()[0];
  return test::nodeStateHash(b.nodes().positions, b.nodes().velocities);
}

// Springs from every node to its starting place, written as an adapter's implicit contact
// springs would be (FemBody::externalJacobian), k h^2 / m = 1e4: far beyond the explicit
// limit of 4, yet stable, and the body comes to rest at the static sag of a uniform
// translation by m g / k (the springs carry its weight; a translation strains nothing).
class AnchorSprings : public SubstepListener {
 public:
  AnchorSprings(const Points& anchors, double ratio) : anchors_(anchors), ratio_(ratio) {}
  void beforeSubstep(World& world, double, double h) override {
    FemBody& b = *world.bodies().front();
    Points& ext = b.externalForces();
    std::vector<ExternalJacobianBlock>& jac = b.externalJacobian();
    jac.clear();
    for (int i = 0; i < b.nodeCount(); ++i) {
      const double m = b.nodes().mass[i], k = ratio_ * m / (h * h), c = 2.0 * std::sqrt(k * m);
      ext.col(i) = -k * (b.nodes().positions.col(i) - anchors_.col(i)) - c * b.nodes().velocities.col(i);
      jac.push_back({i, i, k * Mat3::Identity(), c * Mat3::Identity()});
    }
  }
  void afterSubstep(World&, double, double) override {}
  double stiffnessPerMass(double h) const { return ratio_ / (h * h); }

 private:
  Points anchors_;
  double ratio_;
};

TEST(Implicit, ImplicitExternalSpringsFarBeyondTheExplicitLimitHoldTheStaticSag) {
  const double h = 1.0 / 60.0;
  WorldDef wd = implicitWorld(h);
  World world(wd);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), bodyWith(damped(1e6, 0.3, 0.0, 10.0)));
  const Points start = b.nodes().positions;
  AnchorSprings springs(start, 1e4);
  world.setSubstepListener(&springs);
  double peak = 0.0;
  for (int s = 0; s < 120; ++s) {
    world.step(h);
    peak = std::max(peak, b.kineticEnergy());
  }
  const double sag = 9.81 / springs.stiffnessPerMass(h);  // m g / k, metres
  const Points d = b.nodes().positions - start;
  for (int i = 0; i < b.nodeCount(); ++i) {
    EXPECT_NEAR(d(1, i), -sag, 1e-3 * sag) << "node " << i;
    EXPECT_NEAR(d(0, i), 0.0, 1e-3 * sag);
    EXPECT_NEAR(d(2, i), 0.0, 1e-3 * sag);
  }
  // Bounded: never more kinetic energy than the weight could give falling through the sag.
  EXPECT_LT(peak, b.totalMass() * 9.81 * sag);
}

// A rigid body of mass M moving at V into a free FEM body through stiff springs on the
// body's top nodes, eliminated from each substep's system as an adapter does it
// (FemBody::externalRigidLinks: dV = S^-1 U^T v1 + dv0, S = M + h sum B, U_i = h B_i,
// B = h k + c): momentum is exchanged exactly (to the CG tolerance), and the springs being
// critically damped the two end up moving together at the centre-of-mass velocity.
class RigidThroughSprings : public SubstepListener {
 public:
  RigidThroughSprings(FemBody& b, double mass, const Vec3& v, double ratio) : mass_(mass), v_(v), ratio_(ratio) {
    for (int i = 0; i < b.nodeCount(); ++i)
      if (b.nodes().positions(1, i) > b.nodes().positions.row(1).maxCoeff() - 1e-9) {
        nodes_.push_back(i);
        offsets_.push_back(b.nodes().positions.col(i));
      }
  }
  void beforeSubstep(World& world, double, double h) override {
    FemBody& b = *world.bodies().front();
    Points& ext = b.externalForces();
    ext.setZero();
    b.externalJacobian().clear();
    b.externalRigidLinks().clear();
    ExternalRigidLink link;
    Mat3 hb = Mat3::Zero();
    Vec3 rhs = Vec3::Zero();
    for (std::size_t j = 0; j < nodes_.size(); ++j) {
      const int i = nodes_[j];
      const double m = b.nodes().mass[i], k = ratio_ * m / (h * h), c = 2.0 * std::sqrt(k * m);
      const Vec3 vi = b.nodes().velocities.col(i);
      const Vec3 f0 = -k * (Vec3(b.nodes().positions.col(i)) - (x_ + offsets_[j])) - c * (vi - v_);
      ext.col(i) = f0 + h * k * v_;
      b.externalJacobian().push_back({i, i, k * Mat3::Identity(), c * Mat3::Identity()});
      const Mat3 bm = (h * k + c) * Mat3::Identity();
      hb += h * bm;
      rhs += h * (-bm * v_ - (f0 + c * (vi - v_)));
      Eigen::Matrix<double, 3, 6> u = Eigen::Matrix<double, 3, 6>::Zero();
      u.leftCols<3>() = h * bm;
      link.nodes.push_back(i);
      link.u.push_back(u);
    }
    link.sInverse.topLeftCorner<3, 3>() = (mass_ * Mat3::Identity() + hb).inverse();  // no rotation
    link.dv0.head<3>() = link.sInverse.topLeftCorner<3, 3>() * rhs;
    b.externalRigidLinks().push_back(link);
  }
  void afterSubstep(World& world, double, double h) override {
    const FemBody& b = *world.bodies().front();
    const ExternalRigidLink& link = b.externalRigidLinkList().front();
    Eigen::Matrix<double, 6, 1> t = Eigen::Matrix<double, 6, 1>::Zero();
    for (std::size_t j = 0; j < link.nodes.size(); ++j) t += link.u[j].transpose() * b.nodes().velocities.col(link.nodes[j]);
    v_ += (link.sInverse * t + link.dv0).head<3>();
    x_ += h * v_;
  }
  Vec3 momentum() const { return mass_ * v_; }
  const Vec3& velocity() const { return v_; }

 private:
  double mass_;
  Vec3 v_, x_{0, 0, 0};
  double ratio_;
  std::vector<int> nodes_;
  std::vector<Vec3> offsets_;
};

TEST(Implicit, EliminatedRigidBodyExchangesMomentumExactlyAndMovesOnWithTheBody) {
  const double h = 1.0 / 60.0;
  WorldDef wd = implicitWorld(h);
  wd.gravity = Vec3::Zero();
  wd.integrator.cgTolerance = 1e-9;
  World world(wd);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), bodyWith(damped(1e6, 0.3, 0.0, 10.0)));
  const double mass = 3.0 * b.totalMass();
  RigidThroughSprings rigid(b, mass, Vec3(0.3, -1.0, 0.2), 1e3);
  world.setSubstepListener(&rigid);
  const Vec3 p0 = rigid.momentum() + b.linearMomentum();
  for (int s = 0; s < 90; ++s) {
    world.step(h);
    // Each solve meets 1e-9 relative to its right-hand side (at most the body's momentum).
    EXPECT_LT((rigid.momentum() + b.linearMomentum() - p0).norm(), 1e-6 * p0.norm()) << "step " << s;
  }
  const Vec3 vcm = p0 / (mass + b.totalMass());
  EXPECT_LT((rigid.velocity() - vcm).norm(), 1e-2 * vcm.norm());
  EXPECT_LT((b.linearMomentum() / b.totalMass() - vcm).norm(), 1e-2 * vcm.norm());
}

TEST(Implicit, SameInputGivesBitIdenticalState) { EXPECT_EQ(runImplicitAndHash(), runImplicitAndHash()); }

TEST(Implicit, SettingsValidationNamesTheField) {
  auto errorOf = [](const WorldDef& d) {
    try {
      World w(d);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  WorldDef d = implicitWorld(1.0 / 60.0);
  d.integrator.newtonIterations = 0;
  EXPECT_EQ(errorOf(d).rfind("integrator.newton_iterations: must be at least 1", 0), 0u) << errorOf(d);
  d = implicitWorld(0.0);
  EXPECT_EQ(errorOf(d).rfind("integrator.implicit_dt", 0), 0u);
  d = implicitWorld(1.0 / 60.0);
  d.integrator.cgTolerance = 1.0;
  EXPECT_EQ(errorOf(d).rfind("integrator.cg_tolerance", 0), 0u);
  d = implicitWorld(1.0 / 60.0);
  d.integrator.cgMaxIterations = 0;
  EXPECT_EQ(errorOf(d).rfind("integrator.cg_max_iterations", 0), 0u);
  d = implicitWorld(1.0 / 60.0);
  d.integrator.coarseReuse = 0;
  EXPECT_EQ(errorOf(d).rfind("integrator.coarse_reuse: must be at least 1", 0), 0u) << errorOf(d);
  for (const double bad : {-1e-4, 0.5, std::nan("")}) {
    d = implicitWorld(1.0 / 60.0);
    d.integrator.stiffnessReuse = bad;
    EXPECT_EQ(errorOf(d).rfind("integrator.stiffness_reuse", 0), 0u) << errorOf(d);
  }
}

TEST(Implicit, ExplicitRefusesAFixedStepAboveTheLimit) {
  WorldDef wd = defaultWorldDef();
  BodyDef def = bodyWith(damped(1e6, 0.3, 0.0, 0.0));
  const TetMesh mesh = makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2});
  const double limit = FemBody(mesh, def).stableTimeStep(nullptr);
  wd.integrator.fixedDt = 1.01 * limit;
  World world(wd);
  world.addBody(mesh, def);
  try {
    world.step(10 * wd.integrator.fixedDt);  // ten substeps of exactly fixedDt
    FAIL() << "a fixed step above the limit was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind("integrator.dt: the fixed substep", 0), 0u) << e.what();
  }
  EXPECT_EQ(world.substepCount(), 0);
  wd.integrator.fixedDt = 0.99 * limit;
  World ok(wd);
  ok.addBody(mesh, def);
  ok.step(1e-2);
  EXPECT_GT(ok.substepCount(), 0);
}

}  // namespace
}  // namespace bf
