// Plasticity (O'Brien, Bargteil & Hodgins 2002; method.md section 5): the update rule, the
// inversion guard with plastic strain, a bar loaded and unloaded below and above its elastic
// limit, inheritance on splitting, brittle bodies that keep no plastic state, and a ductile
// sheet against a brittle one under the same impact.
#include "bullet_fracture/plasticity.h"

#include <algorithm>
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/error.h"
#include "bullet_fracture/fem_body.h"
#include "bullet_fracture/world.h"
#include "support/helpers.h"
#include "support/long_run.h"

namespace bf {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

Mat3 randomSymmetric(std::mt19937& rng, double scale) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Mat3 a;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) a(r, c) = u(rng);
  return scale * 0.5 * (a + a.transpose());
}

Mat3 randomTraceFree(std::mt19937& rng, double norm) {
  const Mat3 d = kernels::deviatoric(randomSymmetric(rng, 1.0));
  return norm / d.norm() * d;
}

// ---- The rule ------------------------------------------------------------------------------

TEST(PlasticRule, BelowTheElasticLimitNothingFlows) {
  std::mt19937 rng(1);
  for (int i = 0; i < 100; ++i) {
    // Any total strain whose deviator is inside the limit, with any volume change.
    const Mat3 eps = randomTraceFree(rng, 0.009) + 0.05 * (i % 7 - 3) * Mat3::Identity();
    Mat3 p = Mat3::Zero();
    EXPECT_FALSE(kernels::updatePlasticStrain(eps, p, 0.01, 0.5, 1.0));
    EXPECT_EQ(p, Mat3::Zero());
  }
}

TEST(PlasticRule, FlowReturnsTheDeviatorToTheLimitAlongItselfAndKeepsVolume) {
  std::mt19937 rng(2);
  const double yield = 0.01;
  for (int i = 0; i < 100; ++i) {
    const Mat3 eps = randomSymmetric(rng, 0.2);
    Mat3 p = randomTraceFree(rng, 0.02);
    const Mat3 devBefore = kernels::deviatoric(eps - p);
    if (devBefore.norm() <= yield) continue;
    ASSERT_TRUE(kernels::updatePlasticStrain(eps, p, yield, 1.0, 1.0));
    const Mat3 devAfter = kernels::deviatoric(eps - p);
    // The paper's immediate return: exactly on the limit, same direction (radial return).
    EXPECT_NEAR(devAfter.norm(), yield, 1e-14);
    EXPECT_LT((devAfter / devAfter.norm() - devBefore / devBefore.norm()).norm(), 1e-12);
    // Trace-free (volume kept to first order) and symmetric, to round-off of the entries.
    EXPECT_LT(std::abs(p.trace()), 1e-15 * (1.0 + p.norm()) * 10);
    EXPECT_LT((p - p.transpose()).norm(), 1e-16);
    // The hydrostatic part of the elastic strain never flows.
    EXPECT_NEAR((eps - p).trace(), eps.trace(), 1e-14);
  }
}

TEST(PlasticRule, PlasticStrainNeverExceedsTheLimit) {
  std::mt19937 rng(3);
  const double maxPlastic = 0.05;
  Mat3 p = Mat3::Zero();
  for (int i = 0; i < 1000; ++i) {
    kernels::updatePlasticStrain(randomSymmetric(rng, 0.5), p, 0.001, maxPlastic, 1.0);
    ASSERT_LE(p.norm(), maxPlastic * (1.0 + 1e-14)) << "step " << i;
    ASSERT_LT(std::abs(p.trace()), 1e-15);
  }
  EXPECT_NEAR(p.norm(), maxPlastic, 1e-14) << "the loads above must have driven it to the limit";
}

TEST(PlasticRule, CreepRelaxesTheExcessExponentiallyWhateverTheStep) {
  // Constant total strain: each step shrinks the excess |eps'| - yield by exp(-creep dt), so
  // after time T it is the initial excess times exp(-creep T), for any step.
  std::mt19937 rng(4);
  const Mat3 eps = randomTraceFree(rng, 0.05);
  const double yield = 0.01, creep = 30.0, T = 0.05;
  for (int steps : {10, 37, 1000}) {
    Mat3 p = Mat3::Zero();
    const double dt = T / steps;
    for (int i = 0; i < steps; ++i)
      kernels::updatePlasticStrain(eps, p, yield, 1.0, kernels::plasticFlowFraction(creep, dt));
    const double excess = kernels::deviatoric(eps - p).norm() - yield;
    EXPECT_NEAR(excess, (0.05 - yield) * std::exp(-creep * T), 1e-12) << steps << " steps";
  }
  EXPECT_EQ(kernels::plasticFlowFraction(kInf, 1e-4), 1.0);
}

// ---- Guard --------------------------------------------------------------------------------

TEST(PlasticGuard, EqualsAdditiveStVKAwayFromInversionAndTheElasticGuardWithoutPlasticStrain) {
  std::mt19937 rng(5);
  const double lambda = 2e5, mu = 1e5, g = 0.6;
  for (int i = 0; i < 50; ++i) {
    const Mat3 F = test::randomRotation(rng) * (Mat3::Identity() + randomSymmetric(rng, 0.15));
    const Mat3 p = randomTraceFree(rng, 0.2);
    const Mat3 expected = F * kernels::elasticStress(kernels::greenStrain(F) - p, lambda, mu);
    const Mat3 got = kernels::guardedPlasticStressProduct(F, p, lambda, mu, g);
    EXPECT_LT((got - expected).norm(), 1e-9 * expected.norm() + 1e-9) << i;
    const Mat3 Fi = test::randomRotation(rng) * Vec3(1.1, 0.7, -0.2).asDiagonal();
    const Mat3 a = kernels::guardedPlasticStressProduct(Fi, Mat3::Zero(), lambda, mu, g);
    const Mat3 b = kernels::guardedElasticStressProduct(Fi, lambda, mu, g);
    EXPECT_LT((a - b).norm(), 1e-9 * b.norm()) << i;
  }
}

TEST(PlasticGuard, PushesAnInvertedPlasticElementBackOut) {
  // An element flattened through itself along z: the force must push z back (the product's
  // zz entry, the stress along z times the stretch, must be negative: restoring, as
  // -(vol/2) P Dm^-T then points outward).
  std::mt19937 rng(6);
  const Mat3 p = randomTraceFree(rng, 0.2);
  const Mat3 F = Vec3(1.0, 1.0, -0.3).asDiagonal();
  const Mat3 fs = kernels::guardedPlasticStressProduct(F, p, 2e5, 1e5, 0.6);
  EXPECT_LT(fs(2, 2), 0.0) << fs;
}

// ---- Forces and energy of a plastic body ----------------------------------------------------

BodyDef plasticDef(double E, double psi, double yield, double maxPlastic) {
  BodyDef d = defaultBodyDef();
  d.material = materialFromYoung(1000.0, E, 0.3, 0.0, psi);
  d.material.yield = yield;
  d.material.maxPlastic = maxPlastic;
  return d;
}

TEST(PlasticBody, ForceIsMinusTheGradientOfTheElasticEnergyOfEpsMinusEpsP) {
  FemBody b(test::irregularBox(Vec3(0.1, 0.1, 0.1), {2, 2, 2}, 0.2, 7), plasticDef(1e5, 0.0, 0.01, 0.5));
  ASSERT_TRUE(b.isPlastic());
  std::mt19937 rng(8);
  for (Mat3& p : b.plasticStrain()) p = randomTraceFree(rng, 0.1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < b.nodeCount(); ++i)
    for (int a = 0; a < 3; ++a) b.positions()(a, i) += 0.004 * u(rng);
  ForceContext ctx;
  b.computeForces(ctx);
  const Points f = b.nodes().forces;
  const double h = 1e-7, scale = f.cwiseAbs().maxCoeff();
  for (int i = 0; i < b.nodeCount(); i += 5)
    for (int a = 0; a < 3; ++a) {
      const double x0 = b.positions()(a, i);
      b.positions()(a, i) = x0 + h;
      const double wp = b.elasticEnergy();
      b.positions()(a, i) = x0 - h;
      const double wm = b.elasticEnergy();
      b.positions()(a, i) = x0;
      EXPECT_NEAR(f(a, i), -(wp - wm) / (2 * h), 1e-6 * scale) << "node " << i << " axis " << a;
    }
  // The rest shape is no longer stress-free: the plastic strain is a load.
  b.positions() = b.nodes().restPositions;
  b.computeForces(ctx);
  EXPECT_GT(b.nodes().forces.cwiseAbs().maxCoeff(), 1e-3 * scale);
}

// ---- A bar loaded and unloaded ---------------------------------------------------------------

// A 0.1 m bar (E 1e5 Pa, nu 0.3, rho 1000: bar wave speed 10 m/s), no gravity, its left end
// pinned; its right end is pulled out at 0.02 m/s until it has moved `stretch` metres (a
// quasi-static load: the fundamental period, 4 L / c = 0.04 s, is short beside the load
// time), then released. The bar then settles by dynamic relaxation: every substep in which
// the kinetic energy falls, the velocities are zeroed (kinetic damping), which converges to
// the static rest shape without waiting for the slow bending modes to ring down.
struct BarRun {
  double residualStrain = 0.0;  // largest |F^T F - I| over the elements at the end
  double residualElongation = 0.0;  // mean x displacement of the right-end nodes, metres
  double maxPlasticSeen = 0.0;      // largest |eps_p| at any frame
  double maxTraceSeen = 0.0;        // largest |tr eps_p| at any frame
  long flows = 0;
};

BarRun loadAndUnload(double stretch, double yield, double maxPlastic) {
  WorldDef wd = defaultWorldDef();
  wd.gravity = Vec3::Zero();
  World world(wd);
  BodyDef def = plasticDef(1e5, 20.0, yield, maxPlastic);
  const double speed = 0.02, L = 0.1;
  NodeConstraintDef pin;
  pin.regionMin = Vec3(-1, -1, -1);
  pin.regionMax = Vec3(-0.5 * L + 1e-6, 1, 1);
  NodeConstraintDef pull;
  pull.regionMin = Vec3(0.5 * L - 1e-6, -1, -1);
  pull.regionMax = Vec3(1, 1, 1);
  pull.velocity = Vec3(speed, 0, 0);
  pull.end = stretch / speed;
  def.constraints = {pin, pull};
  FemBody& bar = world.addBody(makeBoxMesh(Vec3(L, 0.02, 0.02), {10, 2, 2}), def);
  BarRun r;
  auto record = [&] {
    r.maxPlasticSeen = std::max(r.maxPlasticSeen, bar.maxPlasticStrain());
    for (const Mat3& p : bar.plasticStrain()) r.maxTraceSeen = std::max(r.maxTraceSeen, std::abs(p.trace()));
  };
  while (world.time() < pull.end - 1e-12) {
    world.step(std::min(0.005, pull.end - world.time()));
    record();
  }
  const double h = world.substep();
  double previous = 0.0;
  for (int i = 0; i < 3000; ++i) {
    world.step(h);
    const double ke = bar.kineticEnergy();
    if (ke < previous) bar.velocities().setZero();
    previous = ke < previous ? 0.0 : ke;
    if (i % 100 == 0) record();
  }
  record();
  const Points& x = bar.nodes().positions;
  const Points& m = bar.nodes().restPositions;
  for (int e = 0; e < bar.elementCount(); ++e) {
    const Tet& t = bar.rest().tets[e];
    const Mat3 F = kernels::edgeMatrix(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3])) * bar.rest().dmInv[e];
    r.residualStrain = std::max(r.residualStrain, kernels::greenStrain(F).norm());
  }
  int n = 0;
  for (int i = 0; i < bar.nodeCount(); ++i)
    if (m(0, i) > 0.5 * L - 1e-6) {
      r.residualElongation += x(0, i) - m(0, i);
      ++n;
    }
  r.residualElongation /= n;
  r.flows = bar.plasticFlows();
  return r;
}

// Uniaxial engineering strain e gives a deviatoric Green strain (no 1/2) of norm about
// 2 e (1 + nu) sqrt(2/3) = 2.12 e at nu = 0.3. A 1 mm stretch of the 0.1 m bar (e = 0.01)
// therefore reaches about 0.021.
constexpr double kYield = 0.021;

TEST(PlasticBar, BelowTheElasticLimitItReturnsToItsRestShape) {
  // Half the yield stretch: nothing may flow, and the bar must come back to rest exactly.
  const BarRun r = loadAndUnload(0.0005, kYield, 0.5);
  EXPECT_EQ(r.flows, 0);
  EXPECT_EQ(r.maxPlasticSeen, 0.0);
  EXPECT_LT(r.residualStrain, 1e-6);
  EXPECT_LT(std::abs(r.residualElongation), 1e-6 * 0.1);
}

TEST(PlasticBar, AboveItADeformationRemainsThatGrowsWithTheOverload) {
  BF_LONG_RUN();
  const std::vector<double> stretch = {0.002, 0.003, 0.004};  // 2, 3 and 4 times the yield stretch
  std::vector<double> residual;
  for (double s : stretch) {
    const BarRun r = loadAndUnload(s, kYield, 0.5);
    EXPECT_GT(r.flows, 0);
    EXPECT_LE(r.maxPlasticSeen, 0.5);
    // Trace-free: volume kept. Round-off of the entries (about 1e-16 |eps_p|) is all.
    EXPECT_LT(r.maxTraceSeen, 1e-14) << s;
    residual.push_back(r.residualElongation);
    // It keeps part of the stretch, never more than it was given.
    EXPECT_GT(r.residualElongation, 0.0) << s;
    EXPECT_LT(r.residualElongation, s) << s;
  }
  for (std::size_t i = 1; i < residual.size(); ++i)
    EXPECT_GT(residual[i], residual[i - 1]) << "stretch " << stretch[i];
  // Perfect plasticity: every millimetre beyond yield is kept (the rest springs back), so
  // the residual grows about as fast as the stretch. The pinned end and the ends' lateral
  // restraint make the bar's strain not quite uniaxial near the ends; allow 15 %.
  const double slope = (residual.back() - residual.front()) / (stretch.back() - stretch.front());
  EXPECT_GT(slope, 0.85);
  EXPECT_LT(slope, 1.15);
}

TEST(PlasticBar, PlasticStrainStopsAtItsLimit) {
  const double maxPlastic = 0.01;
  const BarRun r = loadAndUnload(0.004, kYield, maxPlastic);
  EXPECT_LE(r.maxPlasticSeen, maxPlastic * (1 + 1e-12));
  EXPECT_GT(r.maxPlasticSeen, maxPlastic * (1 - 1e-12)) << "the overload must reach the limit";
}

// ---- Bookkeeping -----------------------------------------------------------------------------

TEST(PlasticBody, BrittleBodiesKeepNoPlasticState) {
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000.0, 1e5, 0.25, 0.0, 5.0);
  def.material.toughness = 0.05;
  FemBody b(test::irregularBox(Vec3(0.4, 0.05, 0.05), {16, 2, 2}, 0.2, 7), def);
  EXPECT_FALSE(b.isPlastic());
  EXPECT_EQ(b.plasticStrain().capacity(), 0u);
  b.positions() = Mat3(Vec3(1.05, 0.99, 0.99).asDiagonal()) * b.nodes().restPositions;
  ForceContext ctx;
  b.computeForces(ctx);
  ASSERT_GT(b.fracturePass(), 0);
  EXPECT_EQ(b.updatePlasticity(1e-3), 0);
  EXPECT_EQ(b.plasticStrain().capacity(), 0u);
  EXPECT_EQ(b.maxPlasticStrain(), 0.0);
  EXPECT_EQ(b.elementFields().plasticStrain.size(), 0);
}

// Barycentric coordinates of p in a rest tet; all >= -tol means inside.
bool inside(const Points& m, const Tet& t, const Vec3& p, double tol) {
  const Mat3 d = kernels::edgeMatrix(m.col(t[0]), m.col(t[1]), m.col(t[2]), m.col(t[3]));
  const Vec3 b = d.inverse() * (p - Vec3(m.col(t[0])));
  return b.minCoeff() >= -tol && b.sum() <= 1.0 + tol;
}

TEST(PlasticBody, ElementsMadeBySplittingInheritTheirParentsPlasticStrain) {
  BodyDef def = plasticDef(1e5, 0.0, 0.01, 1.0);
  def.material.toughness = 1e9;
  FemBody b(test::irregularBox(Vec3(0.1, 0.1, 0.1), {3, 3, 3}, 0.25, 9), def);
  std::mt19937 rng(10);
  for (Mat3& p : b.plasticStrain()) p = randomTraceFree(rng, 0.3);
  const std::vector<Mat3> before = b.plasticStrain();
  const std::vector<Tet> tets0 = b.rest().tets;
  const Points rest0 = b.nodes().restPositions;
  int splits = 0;
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int tries = 0; tries < 200 && splits < 20; ++tries)
    splits += b.splitNode(std::uniform_int_distribution<int>(0, static_cast<int>(rest0.cols()) - 1)(rng),
                          Vec3(u(rng), u(rng), u(rng)))
                  ? 1
                  : 0;
  ASSERT_GT(splits, 10);
  ASSERT_EQ(b.plasticStrain().size(), static_cast<std::size_t>(b.elementCount()));
  // Every element, new or old, lies inside one original element in rest space and carries
  // exactly that element's plastic strain.
  const Points& m = b.nodes().restPositions;
  for (int e = 0; e < b.elementCount(); ++e) {
    const Tet& t = b.rest().tets[e];
    const Vec3 c = 0.25 * (m.col(t[0]) + m.col(t[1]) + m.col(t[2]) + m.col(t[3]));
    int parent = -1;
    for (std::size_t k = 0; k < tets0.size() && parent < 0; ++k)
      if (inside(rest0, tets0[k], c, 1e-9)) parent = static_cast<int>(k);
    ASSERT_GE(parent, 0) << e;
    EXPECT_EQ(b.plasticStrain()[e], before[parent]) << "element " << e << " parent " << parent;
  }
}

// ---- Ductile against brittle ------------------------------------------------------------------

// A 0.2 m square sheet, 1 cm thick (8 x 1 x 8 cells, 384 tets; E 5 MPa, rho 2500, psi 20,
// toughness 3 N), its edges pinned, struck at its centre by a driven node patch 6.7 cm wide
// moving down at 10 m/s for 8 ms (FEM-FEM contact does not exist yet, so a prescribed
// velocity stands in for a heavy projectile), then followed for 40 ms more.
struct SheetRun {
  int pieces = 0;
  double largestFraction = 0.0;  // mass share of the largest piece
  double sag = 0.0;              // mean |y - y_rest| of the largest piece's free nodes, metres
  double maxPlastic = 0.0;
};

SheetRun strikeSheet(bool ductile) {
  WorldDef wd = defaultWorldDef();
  wd.gravity = Vec3::Zero();
  World world(wd);
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(2500.0, 5e6, 0.3, 0.0, 20.0);
  def.material.toughness = 3.0;
  if (ductile) {
    def.material.yield = 0.01;
    def.material.maxPlastic = 1.0;
  }
  def.fracture.snapDistance = def.fracture.snapEdge = 0.45;
  def.fracture.qualityFloor = 0.3;
  const double h = 0.1 - 1e-4, p = 0.034;
  auto region = [](Vec3 lo, Vec3 hi, Vec3 v, double end) {
    NodeConstraintDef c;
    c.regionMin = lo;
    c.regionMax = hi;
    c.velocity = v;
    c.end = end;
    return c;
  };
  def.constraints = {region({-1, -1, -1}, {-h, 1, 1}, Vec3::Zero(), kInf),
                     region({h, -1, -1}, {1, 1, 1}, Vec3::Zero(), kInf),
                     region({-1, -1, -1}, {1, 1, -h}, Vec3::Zero(), kInf),
                     region({-1, -1, h}, {1, 1, 1}, Vec3::Zero(), kInf),
                     region({-p, -1, -p}, {p, 1, p}, Vec3(0, -10, 0), 0.008)};
  FemBody& sheet = world.addBody(makeBoxMesh(Vec3(0.2, 0.01, 0.2), {8, 1, 8}), def);
  for (int f = 0; f < 12; ++f) world.step(0.004);
  SheetRun r;
  r.pieces = sheet.pieceCount();
  const std::vector<PieceInfo> pieces = sheet.pieces();
  int largest = 0;
  for (int k = 0; k < static_cast<int>(pieces.size()); ++k)
    if (pieces[k].mass > pieces[largest].mass) largest = k;
  r.largestFraction = pieces[largest].mass / sheet.totalMass();
  // The largest piece holds the pinned frame; its nodes away from the frame and the striker.
  const Points& x = sheet.nodes().positions;
  const Points& m = sheet.nodes().restPositions;
  std::vector<char> inLargest(static_cast<std::size_t>(sheet.nodeCount()), 0);
  for (int e = 0; e < sheet.elementCount(); ++e)
    if (sheet.pieceOf()[e] == largest)
      for (std::int32_t v : sheet.rest().tets[e]) inLargest[v] = 1;
  int n = 0;
  for (int i = 0; i < sheet.nodeCount(); ++i) {
    const double ax = std::abs(m(0, i)), az = std::abs(m(2, i));
    if (!inLargest[i] || std::max(ax, az) > h || std::max(ax, az) < p) continue;
    r.sag += std::abs(x(1, i) - m(1, i));
    ++n;
  }
  r.sag /= std::max(n, 1);
  r.maxPlastic = sheet.maxPlasticStrain();
  return r;
}

TEST(DuctileFracture, ADuctileSheetDeformsMoreAndBreaksIntoFewerLargerPiecesThanABrittleOne) {
  BF_LONG_RUN();
  const SheetRun brittle = strikeSheet(false), ductile = strikeSheet(true);
  std::printf("brittle: %d pieces, largest %.3f, sag %.4g m; ductile: %d pieces, largest %.3f, "
              "sag %.4g m, max plastic %.3g\n",
              brittle.pieces, brittle.largestFraction, brittle.sag, ductile.pieces,
              ductile.largestFraction, ductile.sag, ductile.maxPlastic);
  EXPECT_EQ(brittle.maxPlastic, 0.0);
  EXPECT_GT(ductile.maxPlastic, 0.0);
  EXPECT_GT(brittle.pieces, 1) << "the impact must break the brittle sheet";
  EXPECT_LT(ductile.pieces, brittle.pieces);
  EXPECT_GT(ductile.largestFraction, brittle.largestFraction);
  EXPECT_GT(ductile.sag, brittle.sag) << "the ductile sheet keeps a dent";
}

}  // namespace
}  // namespace bf
