// The deformable body: forces on whole meshes, conservation, waves, ground, constraints, guard.
#include "bullet_fracture/fem_body.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <set>

#include <gtest/gtest.h>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/error.h"
#include "bullet_fracture/world.h"
#include "support/helpers.h"

namespace bf {
namespace {

Material soft(double E = 1e5, double nu = 0.3, double psi = 0.0) {
  return materialFromYoung(1000.0, E, nu, 0.0, psi);
}

using test::bodyWith;

// Nodes that lie on no boundary face.
std::vector<int> interiorNodes(const FemBody& b) {
  std::set<int> onSurface;
  for (const Tri& t : b.surface())
    for (int k : t) onSurface.insert(k);
  std::vector<int> out;
  for (int i = 0; i < b.nodeCount(); ++i)
    if (!onSurface.count(i)) out.push_back(i);
  return out;
}

ForceContext noEnvironment() { return ForceContext{}; }

TEST(FemBody, RigidTranslationAndRotationGiveZeroForce) {
  const TetMesh mesh = test::irregularBox(Vec3(0.3, 0.2, 0.4), {4, 3, 5}, 0.3, 11);
  std::mt19937 rng(12);
  BodyDef def = bodyWith(soft(1e7, 0.3, 0.0));
  def.rotation = test::randomRotation(rng);
  def.position = Vec3(3, -1, 2);
  FemBody body(mesh, def);
  body.computeForces(noEnvironment());
  // A unit strain on the smallest element would give about E h^2 newtons.
  const double h = *std::min_element(body.rest().minAltitude.begin(), body.rest().minAltitude.end());
  const double scale = body.material().youngsModulus() * h * h;
  EXPECT_LT(body.nodes().forces.cwiseAbs().maxCoeff(), test::kRoundoff * scale);
  EXPECT_LT(body.elasticEnergy(), 1e-20 * scale * h);
}

TEST(FemBody, PatchTestUniformStressAndBalancedInteriorNodes) {
  const TetMesh mesh = test::irregularBox(Vec3(0.3, 0.2, 0.4), {4, 3, 5}, 0.35, 21);
  const Material mat = soft(1e6, 0.3);
  FemBody body(mesh, bodyWith(mat));
  Mat3 A;
  A << 1.05, 0.02, 0.0, 0.01, 0.97, 0.03, 0.0, 0.02, 1.02;
  body.positions() = (A * body.nodes().restPositions).colwise() + Vec3(0.1, 0.2, 0.3);
  body.computeForces(noEnvironment());
  const Mat3 eps = A.transpose() * A - Mat3::Identity();
  Vec3 expected;
  Mat3 dirs;
  kernels::principalStresses(kernels::elasticStress(eps, mat.lambda, mat.mu), expected, dirs);
  const ElementFields fields = body.elementFields();
  for (int e = 0; e < body.elementCount(); ++e)
    ASSERT_LT((fields.principalStress.col(e) - expected).norm(), 1e-9 * expected.norm()) << "element " << e;
  const std::vector<int> interior = interiorNodes(body);
  ASSERT_GT(interior.size(), 10u);
  // Each element pushes its corners with about |sigma| h^2.
  const double h = *std::min_element(body.rest().minAltitude.begin(), body.rest().minAltitude.end());
  const double scale = expected.norm() * h * h;
  for (int i : interior)
    EXPECT_LT(body.nodes().forces.col(i).norm(), test::kRoundoff * scale) << "node " << i;
  // Boundary nodes carry the traction, so they are not balanced.
  EXPECT_GT(body.nodes().forces.cwiseAbs().maxCoeff(), 1e-3 * scale);
}

TEST(FemBody, MassIsLumpedExactly) {
  const TetMesh mesh = test::irregularBox(Vec3(0.3, 0.2, 0.4), {3, 3, 3}, 0.3, 5);
  FemBody body(mesh, bodyWith(soft()));
  // Volume is preserved by the tangential-only boundary jitter.
  EXPECT_NEAR(body.totalMass(), 1000.0 * 0.3 * 0.2 * 0.4, 1e-12 * body.totalMass());
}

TEST(FemBody, FreeFlightConservesMomentumAndEnergy) {
  const TetMesh mesh = test::irregularBox(Vec3(0.2, 0.15, 0.1), {3, 3, 2}, 0.25, 31);
  for (ExplicitScheme scheme : {ExplicitScheme::SymplecticEuler, ExplicitScheme::VelocityVerlet}) {
    WorldDef wd = defaultWorldDef();
    wd.gravity = Vec3::Zero();
    wd.integrator.scheme = scheme;
    World world(wd);
    BodyDef def = bodyWith(soft(1e5, 0.3, 0.0));
    def.velocity = Vec3(0.5, -0.2, 0.1);
    def.angularVelocity = Vec3(1.0, 2.0, -0.5);
    FemBody& body = world.addBody(mesh, def);
    // Start stretched 2 % along x so that elastic and kinetic energy exchange all along.
    const Vec3 com = body.centerOfMass();
    for (int i = 0; i < body.nodeCount(); ++i)
      body.positions()(0, i) = com.x() + 1.02 * (body.positions()(0, i) - com.x());
    const Vec3 p0 = body.linearMomentum(), l0 = body.angularMomentum();
    const double e0 = body.kineticEnergy() + body.elasticEnergy();
    const double h = world.substep();
    // Drift: the mean energy over the first and the last thousand steps. Symplectic Euler's
    // energy also oscillates at first order in h (it sees v half a step late); Verlet's only
    // at second order, so its whole range must stay within 1 % too.
    double first = 0, last = 0, emin = e0, emax = e0;
    for (int s = 0; s < 10000; ++s) {
      world.step(h);
      const double e = body.kineticEnergy() + body.elasticEnergy();
      if (s < 1000) first += e / 1000;
      if (s >= 9000) last += e / 1000;
      emin = std::min(emin, e);
      emax = std::max(emax, e);
    }
    const int id = static_cast<int>(scheme);
    EXPECT_EQ(world.substepCount(), 10000);
    EXPECT_LT((body.linearMomentum() - p0).norm(), 1e-10 * p0.norm()) << id;
    EXPECT_LT((body.angularMomentum() - l0).norm(), 1e-10 * l0.norm()) << id;
    EXPECT_LT(std::abs(last - first) / e0, 0.01) << id;
    if (scheme == ExplicitScheme::VelocityVerlet) {
      EXPECT_LT((emax - emin) / e0, 0.01) << "energy range " << emin << " .. " << emax;
    }
  }
}

TEST(FemBody, LongitudinalWaveTravelsAtBarSpeed) {
  // A slender bar along x, its left end driven at v0 from t = 0: the front travels at
  // sqrt(E / rho). Times of the half-amplitude crossing at two stations give the speed.
  const double L = 1.0, w = 0.02, v0 = 1e-3;
  const Material mat = materialFromYoung(1000.0, 1e6, 0.25, 0.0, 0.0);
  WorldDef wd = defaultWorldDef();
  wd.gravity = Vec3::Zero();
  World world(wd);
  BodyDef def = bodyWith(mat);
  NodeConstraintDef drive;
  drive.regionMin = Vec3(-L / 2 - 1e-9, -1, -1);
  drive.regionMax = Vec3(-L / 2 + 1e-9, 1, 1);
  drive.velocity = Vec3(v0, 0, 0);
  def.constraints.push_back(drive);
  FemBody& bar = world.addBody(makeBoxMesh(Vec3(L, w, w), {100, 2, 2}), def);
  const double x1 = -0.2, x2 = 0.2;
  std::vector<int> s1, s2;
  for (int i = 0; i < bar.nodeCount(); ++i) {
    const double x = bar.nodes().restPositions(0, i);
    if (std::abs(x - x1) < 1e-6) s1.push_back(i);
    if (std::abs(x - x2) < 1e-6) s2.push_back(i);
  }
  auto meanVx = [&](const std::vector<int>& s) {
    double m = 0;
    for (int i : s) m += bar.nodes().velocities(0, i);
    return m / s.size();
  };
  const double c = mat.barWaveSpeed();
  const double dt = world.substep();
  double t1 = -1, t2 = -1, prev1 = 0, prev2 = 0;
  while (world.time() < 1.5 * (x2 + L / 2) / c && t2 < 0) {
    world.step(dt);
    const double a1 = meanVx(s1), a2 = meanVx(s2);
    // Linear interpolation of the crossing of v0/2 within the step.
    if (t1 < 0 && a1 >= v0 / 2) t1 = world.time() - dt * (a1 - v0 / 2) / (a1 - prev1);
    if (t2 < 0 && a2 >= v0 / 2) t2 = world.time() - dt * (a2 - v0 / 2) / (a2 - prev2);
    prev1 = a1;
    prev2 = a2;
  }
  ASSERT_GT(t1, 0);
  ASSERT_GT(t2, t1);
  const double speed = (x2 - x1) / (t2 - t1);
  EXPECT_NEAR(speed / c, 1.0, 0.03) << "measured " << speed << " m/s, bar speed " << c;
}

TEST(FemBody, StabilityLimitIsNeitherUnsafeNorFarTooConservative) {
  // At 0.9 of the computed limit a body with every mode excited rings with bounded energy
  // (measured energy oscillates by O(h w) with symplectic Euler, hence the margin); at 2x the
  // limit it blows up, so the bound is not wildly conservative.
  auto energyGrowth = [](double factor) {
    const TetMesh mesh = test::irregularBox(Vec3(0.1, 0.1, 0.1), {4, 4, 4}, 0.3, 41);
    const BodyDef def = bodyWith(soft(1e5, 0.3, 0.0));
    WorldDef wd = defaultWorldDef();
    wd.gravity = Vec3::Zero();
    wd.integrator.fixedDt = factor * FemBody(mesh, def).stableTimeStep(nullptr);
    wd.integrator.allowUnstableDt = true;  // 2x the limit is refused otherwise
    World world(wd);
    FemBody& b = world.addBody(mesh, def);
    const double h = wd.integrator.fixedDt;
    // Small against the smallest element, so the rest stiffness is the one that matters.
    const double hmin = *std::min_element(b.rest().minAltitude.begin(), b.rest().minAltitude.end());
    std::mt19937 rng(42);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (int i = 0; i < b.nodeCount(); ++i)
      for (int a = 0; a < 3; ++a) b.positions()(a, i) += 1e-3 * hmin * u(rng);
    const double e0 = b.kineticEnergy() + b.elasticEnergy();
    double worst = 1.0;
    for (int s = 0; s < 3000 && worst < 1e6; ++s) {
      world.step(h);
      worst = std::max(worst, (b.kineticEnergy() + b.elasticEnergy()) / e0);
    }
    return worst;
  };
  EXPECT_LT(energyGrowth(0.9), 2.0);
  EXPECT_GT(energyGrowth(2.0), 1e3);
}

TEST(FemBody, StableStepBoundsTheHighestFrequency) {
  // Power iteration on M^-1 K finds the highest angular frequency w; the explicit limit 2 / w
  // must be at least the body's estimate (it is an upper bound on w), and not far above it.
  for (double jitter : {0.0, 0.3}) {
    BodyDef def = bodyWith(soft(1e5, 0.3, 0.0));
    FemBody b(test::irregularBox(Vec3(0.1, 0.1, 0.1), {3, 3, 3}, jitter, 51), def);
    const int n = b.nodeCount();
    Points u = Points::Ones(3, n);
    std::mt19937 rng(52);
    std::uniform_real_distribution<double> r(-1.0, 1.0);
    for (int i = 0; i < 3 * n; ++i) u.data()[i] = r(rng);
    double lambdaMax = 0;
    for (int it = 0; it < 2000; ++it) {
      Points f = Points::Zero(3, n);
      for (int e = 0; e < b.elementCount(); ++e) {
        const Tet& t = b.rest().tets[e];
        Mat34 dx;
        for (int k = 0; k < 4; ++k) dx.col(k) = u.col(t[k]);
        const Mat34 df = kernels::elasticForceDifferential(Mat3::Identity(), b.rest().dmInv[e], b.rest().volume[e],
                                                           def.material.lambda, def.material.mu, dx);
        for (int k = 0; k < 4; ++k) f.col(t[k]) -= df.col(k);
      }
      for (int i = 0; i < n; ++i) f.col(i) /= b.nodes().mass[i];
      lambdaMax = f.norm() / u.norm();
      u = f / f.norm();
    }
    const double limit = 2.0 / std::sqrt(lambdaMax);
    EXPECT_GE(limit, b.stableTimeStep(nullptr) * (1 - 1e-6)) << "jitter " << jitter;
    EXPECT_LT(limit, 2.0 * b.stableTimeStep(nullptr)) << "jitter " << jitter;
  }
}

TEST(FemBody, DroppedBoxComesToRestOnTheGround) {
  WorldDef wd = defaultWorldDef();
  wd.ground.enabled = true;
  wd.ground.height = 0.0;
  World world(wd);
  BodyDef def = bodyWith(materialFromYoung(1000.0, 1e5, 0.3, 0.0, 50.0));
  def.position = Vec3(0, 0.1, 0);  // box half-height 0.05: drops 5 cm
  FemBody& box = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {3, 3, 3}), def);
  const double drop = 0.05, g = 9.81;
  const double released = box.totalMass() * g * drop;
  for (int frame = 0; frame < 150; ++frame) world.step(1.0 / 60.0);
  const Points& x = box.nodes().positions;
  ASSERT_TRUE(x.allFinite());
  ASSERT_TRUE(box.nodes().velocities.allFinite());
  // Resting on the ground: the ground springs carry the weight with a sink of about
  // (M / bottom-node mass) * g / stiffness; allow four times that.
  double bottomMass = 0;
  for (int i = 0; i < box.nodeCount(); ++i)
    if (x(1, i) < 0.01) bottomMass += box.nodes().mass[i];
  const double sink = box.totalMass() / bottomMass * g / wd.ground.stiffness;
  EXPECT_LT(std::abs(x.row(1).minCoeff()), 4 * sink);
  EXPECT_LT(box.kineticEnergy(), 1e-4 * released);
  // It has not sunk or tipped: the centre is at half height within the elastic sag.
  EXPECT_NEAR(box.centerOfMass().y(), 0.05, 1e-3);
}

TEST(FemBody, PinnedAndDrivenRegionsFollowTheirWindow) {
  WorldDef wd = defaultWorldDef();
  World world(wd);
  BodyDef def = bodyWith(soft(1e5, 0.3, 20.0));
  NodeConstraintDef pin;  // the top face is pinned: a hanging box
  pin.regionMin = Vec3(-1, 0.05 - 1e-9, -1);
  pin.regionMax = Vec3(1, 1, 1);
  NodeConstraintDef drive;  // the bottom face is pulled down for 0.1 s, then let go
  drive.regionMin = Vec3(-1, -1, -1);
  drive.regionMax = Vec3(1, -0.05 + 1e-9, 1);
  drive.velocity = Vec3(0, -0.1, 0);
  drive.start = 0.0;
  drive.end = 0.1;
  def.constraints = {pin, drive};
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), def);
  const Points x0 = b.nodes().positions;
  for (int f = 0; f < 6; ++f) world.step(1.0 / 60.0);  // t = 0.1
  for (int i = 0; i < b.nodeCount(); ++i) {
    if (x0(1, i) > 0.05 - 1e-9) {
      EXPECT_EQ(b.nodes().positions.col(i), x0.col(i)) << "pinned node " << i << " moved";
    }
    if (x0(1, i) < -0.05 + 1e-9) {
      EXPECT_NEAR(b.nodes().positions(1, i) - x0(1, i), -0.01, 1e-9) << "driven node " << i;
    }
  }
  // After the window the bottom is free: the stretched box pulls it back up.
  const double yStretched = b.nodes().positions(1, 0);
  for (int f = 0; f < 3; ++f) world.step(1.0 / 60.0);
  EXPECT_GT(b.nodes().positions(1, 0), yStretched + 1e-4);
}

TEST(FemBody, InvertedElementRecoversUnderTheGuard) {
  WorldDef wd = defaultWorldDef();
  wd.gravity = Vec3::Zero();
  World world(wd);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1}),
                             bodyWith(soft(1e5, 0.3, 100.0)));
  // Push the top corner node through the box, past the bottom face.
  int corner = 0;
  for (int i = 0; i < b.nodeCount(); ++i)
    if (b.nodes().positions.col(i).sum() > b.nodes().positions.col(corner).sum()) corner = i;
  b.positions()(1, corner) = -0.09;
  ASSERT_GT(b.invertedCount(), 0);
  const double inverted = b.elasticEnergy();
  for (int f = 0; f < 60; ++f) world.step(1.0 / 60.0);
  EXPECT_EQ(b.invertedCount(), 0);
  // Back to a rest shape (up to a rigid motion): the strain energy is nearly gone.
  EXPECT_LT(b.elasticEnergy(), 1e-4 * inverted);
  EXPECT_GT(b.minQuality(), 0.5 * meshStats(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1})).minQuality);
  EXPECT_TRUE(b.nodes().positions.allFinite());
}

TEST(FemBody, BadInputIsNamed) {
  TetMesh m = makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1});
  BodyDef def = defaultBodyDef();
  def.material.density = -1;
  try {
    FemBody b(m, def);
    FAIL() << "negative density accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("material.density"), std::string::npos) << e.what();
  }
  def = defaultBodyDef();
  def.velocity = Vec3(0, std::nan(""), 0);
  EXPECT_THROW(FemBody(m, def), Error);
  // A node that belongs to no tet would have no mass.
  TetMesh orphan = m;
  orphan.nodes.conservativeResize(3, m.nodeCount() + 1);
  orphan.nodes.col(m.nodeCount()) = Vec3(5, 5, 5);
  try {
    FemBody b(orphan, defaultBodyDef(), "orphan.msh");
    FAIL() << "orphan node accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("orphan.msh: node 9"), std::string::npos) << e.what();
  }
}


// Two separate boxes in one mesh: two pieces from the start.
TetMesh twoBoxes() {
  TetMesh a = makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2});
  TetMesh b = makeBoxMesh(Vec3(0.05, 0.05, 0.05), {1, 1, 1});
  const std::int32_t off = static_cast<std::int32_t>(a.nodes.cols());
  TetMesh m;
  m.nodes.resize(3, a.nodes.cols() + b.nodes.cols());
  m.nodes << a.nodes, (b.nodes.colwise() + Vec3(0.5, 0.0, 0.0));
  m.tets = a.tets;
  for (Tet t : b.tets) m.tets.push_back({t[0] + off, t[1] + off, t[2] + off, t[3] + off});
  return m;
}

TEST(FemBody, ExtractPieceConservesMassAndMomentumAndLeavesAWorkingBody) {
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e5, 0.3);
  def.angularVelocity = Vec3(0.3, -1.0, 2.0);
  def.velocity = Vec3(1.0, 0.5, -0.2);
  FemBody body(twoBoxes(), def);
  ASSERT_EQ(body.pieceCount(), 2);
  const double m0 = body.totalMass();
  const Vec3 p0 = body.linearMomentum(), l0 = body.angularMomentum();
  const Vec3 c0 = body.centerOfMass();
  const std::vector<PieceInfo> before = body.pieces();
  const int small = before[0].tets < before[1].tets ? 0 : 1;
  const int nodes0 = body.nodeCount(), tets0 = body.elementCount();
  const ExtractedPiece piece = body.extractPiece(small);

  EXPECT_EQ(body.pieceCount(), 1);
  EXPECT_EQ(static_cast<int>(piece.tets.size()), before[small].tets);
  EXPECT_EQ(body.elementCount() + static_cast<int>(piece.tets.size()), tets0);
  EXPECT_EQ(body.nodeCount() + piece.positions.cols(), nodes0);
  const double mp = piece.mass.sum();
  EXPECT_NEAR(body.totalMass() + mp, m0, 1e-14 * m0);
  Vec3 pp = piece.velocities * piece.mass, cp = piece.positions * piece.mass;
  Vec3 lp = Vec3::Zero();
  for (Eigen::Index i = 0; i < piece.positions.cols(); ++i)
    lp += piece.mass[i] * Vec3(piece.positions.col(i)).cross(Vec3(piece.velocities.col(i)));
  EXPECT_LT((body.linearMomentum() + pp - p0).norm(), 1e-13 * p0.norm());
  EXPECT_LT((body.angularMomentum() + lp - l0).norm(), 1e-13 * (l0.norm() + 1.0));
  EXPECT_LT(((body.centerOfMass() * body.totalMass() + cp) / m0 - c0).norm(), 1e-14);
  // A closed box surface: every edge in exactly two triangles, opposite ways.
  std::map<std::pair<int, int>, int> edges;
  for (const Tri& t : piece.surface)
    for (int k = 0; k < 3; ++k) ++edges[{t[k], t[(k + 1) % 3]}];
  for (const auto& e : edges) EXPECT_EQ(edges.count({e.first.second, e.first.first}), 1u);
  EXPECT_EQ(piece.surface.size(), piece.surfaceIsCrack.size());
  // Maps: what stays keeps its order, what left maps to -1.
  int left = 0;
  for (std::int32_t m : piece.nodeMap) left += m < 0;
  EXPECT_EQ(left, piece.positions.cols());
  // The remaining body is consistent: unstressed at rest, stable step positive, steps.
  EXPECT_GT(body.stableTimeStep(nullptr), 0.0);
  ForceContext ctx;
  body.computeForces(ctx);
  EXPECT_LT(body.nodes().forces.norm(), 1e-9);
  EXPECT_THROW(body.extractPiece(0), Error);  // the only piece left
  EXPECT_THROW(body.extractPiece(3), Error);
}

// External forces written before a split added nodes: extraction keeps the old nodes' forces
// (renumbered), gives the nodes added since then none, and reads nothing past the buffer.
TEST(FemBody, ExtractPieceKeepsExternalForcesWrittenBeforeASplit) {
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e5, 0.3);
  FemBody body(twoBoxes(), def);
  Points& f = body.externalForces();
  for (Eigen::Index i = 0; i < f.cols(); ++i) f.col(i) = Vec3(double(i), 1.0, -double(i));
  const Eigen::Index written = f.cols();
  // Split the big box's centre node (0, 0, 0) along x: it gets a twin.
  int centre = -1;
  for (int i = 0; i < body.nodeCount(); ++i)
    if (body.nodes().positions.col(i).norm() < 1e-12) centre = i;
  ASSERT_GE(centre, 0);
  ASSERT_TRUE(body.splitNode(centre, Vec3(1.0, 0.0, 0.0)));
  ASSERT_GT(body.nodeCount(), written);
  const int small = body.pieces()[0].tets < body.pieces()[1].tets ? 0 : 1;
  const ExtractedPiece piece = body.extractPiece(small);
  const Points& g = body.externalForces();
  ASSERT_EQ(g.cols(), body.nodeCount());
  for (std::size_t i = 0; i < piece.nodeMap.size(); ++i) {
    const std::int32_t j = piece.nodeMap[i];
    if (j < 0) continue;
    const Vec3 expected = static_cast<Eigen::Index>(i) < written
                              ? Vec3(double(i), 1.0, -double(i))
                              : Vec3::Zero();
    EXPECT_EQ(Vec3(g.col(j)), expected) << "node " << i;
  }
}

// A body in two pieces from its mesh, one taken out before it ever cracked, then cut in two
// along its mid-plane by node splits: its pieces are numbered as in a body made from the
// remaining mesh. (The piece search's scratch labels, -1 between searches, were sized by the
// extraction before the first search ever ran: grown with 0 instead, every element looked
// already reached.)
TEST(FemBody, ExtractPieceThenCrackNumbersThePiecesAsAFreshBodyWould) {
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e5, 0.3);
  FemBody body(twoBoxes(), def);
  const int small = body.pieces()[0].tets < body.pieces()[1].tets ? 0 : 1;
  body.extractPiece(small);
  ASSERT_EQ(body.pieceCount(), 1);
  // The big box spans x in [-0.05, 0.05]: split every node of its x = 0 plane along x.
  for (int i = 0; i < body.nodeCount(); ++i)
    if (std::abs(body.nodes().restPositions(0, i)) < 1e-12) body.splitNode(i, Vec3(1.0, 0.0, 0.0));
  TetMesh rest;
  rest.nodes = body.nodes().restPositions;
  rest.tets = body.rest().tets;
  const FemBody fresh(rest, defaultBodyDef());
  ASSERT_EQ(fresh.pieceCount(), 2);  // the cut went through
  EXPECT_EQ(body.pieceCount(), fresh.pieceCount());
  EXPECT_EQ(body.pieceOf(), fresh.pieceOf());
}

TEST(FemBody, ExtractPieceOfAPlasticBodyCarriesItsPlasticState) {
  BodyDef def = defaultBodyDef();
  def.material = materialPreset("ductile_metal");
  FemBody body(twoBoxes(), def);
  ASSERT_EQ(body.pieceCount(), 2);
  const int small = body.pieces()[0].tets < body.pieces()[1].tets ? 0 : 1;
  const ExtractedPiece piece = body.extractPiece(small);
  EXPECT_EQ(piece.plasticStrain.size(), piece.tets.size());
  // The remaining body's per-element plastic state matches its elements: forces at rest are
  // zero and the energy is zero (every strain is zero), with no out-of-range access.
  ForceContext ctx;
  body.computeForces(ctx);
  EXPECT_LT(body.nodes().forces.norm(), 1e-6);
  EXPECT_LT(body.elasticEnergy(), 1e-20);
}

// Four separate boxes of different sizes in one mesh, their nodes shuffled so that every
// piece's nodes are spread through the node order.
TetMesh fourShuffledBoxes() {
  TetMesh m;
  std::vector<Vec3> nodes;
  const Vec3 sizes[4] = {Vec3(0.1, 0.1, 0.1), Vec3(0.05, 0.05, 0.05), Vec3(0.08, 0.04, 0.06), Vec3(0.06, 0.06, 0.06)};
  const std::array<int, 3> cells[4] = {{2, 2, 2}, {1, 1, 1}, {2, 1, 1}, {1, 2, 1}};
  for (int b = 0; b < 4; ++b) {
    const TetMesh box = makeBoxMesh(sizes[b], cells[b]);
    const auto off = static_cast<std::int32_t>(nodes.size());
    for (Eigen::Index i = 0; i < box.nodes.cols(); ++i) nodes.push_back(Vec3(box.nodes.col(i)) + Vec3(0.3 * b, 0, 0));
    for (Tet t : box.tets) m.tets.push_back({t[0] + off, t[1] + off, t[2] + off, t[3] + off});
  }
  std::vector<std::int32_t> perm(nodes.size());
  for (std::size_t i = 0; i < perm.size(); ++i) perm[i] = static_cast<std::int32_t>(i);
  std::mt19937 rng(7);
  std::shuffle(perm.begin(), perm.end(), rng);
  m.nodes.resize(3, static_cast<Eigen::Index>(nodes.size()));
  for (std::size_t i = 0; i < nodes.size(); ++i) m.nodes.col(perm[i]) = nodes[i];
  for (Tet& t : m.tets)
    for (std::int32_t& v : t) v = perm[static_cast<std::size_t>(v)];
  return m;
}

// The body of fourShuffledBoxes(), moving and spinning, with external forces written and a
// crack inside the first box (crack faces on its surface).
FemBody fourPieceBody() {
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e5, 0.3);
  def.angularVelocity = Vec3(0.3, -1.0, 2.0);
  def.velocity = Vec3(1.0, 0.5, -0.2);
  FemBody body(fourShuffledBoxes(), def);
  Points& f = body.externalForces();
  for (Eigen::Index i = 0; i < f.cols(); ++i) f.col(i) = Vec3(double(i), 1.0, -double(i));
  int centre = -1;
  for (int i = 0; i < body.nodeCount(); ++i)
    if (body.nodes().positions.col(i).norm() < 1e-12) centre = i;
  EXPECT_GE(centre, 0);
  EXPECT_TRUE(body.splitNode(centre, Vec3(1.0, 0.0, 0.0)));
  return body;
}

int pieceOfElementNear(const FemBody& b, double x) {
  for (int e = 0; e < b.elementCount(); ++e)
    if (std::abs(b.nodes().restPositions.col(b.rest().tets[e][0]).x() - x) < 0.1)
      return b.pieceOf()[static_cast<std::size_t>(e)];
  return -1;
}

void expectSamePiece(const ExtractedPiece& a, const ExtractedPiece& b) {
  EXPECT_EQ(a.tets, b.tets);
  EXPECT_EQ(a.restPositions, b.restPositions);
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_EQ(a.velocities, b.velocities);
  EXPECT_EQ(a.mass, b.mass);
  EXPECT_EQ(a.surface, b.surface);
  EXPECT_EQ(a.surfaceIsCrack, b.surfaceIsCrack);
  EXPECT_EQ(a.density, b.density);
}

void expectSameBody(const FemBody& a, const FemBody& b) {
  ASSERT_EQ(a.nodeCount(), b.nodeCount());
  ASSERT_EQ(a.elementCount(), b.elementCount());
  EXPECT_EQ(a.nodes().restPositions, b.nodes().restPositions);
  EXPECT_EQ(a.nodes().positions, b.nodes().positions);
  EXPECT_EQ(a.nodes().velocities, b.nodes().velocities);
  EXPECT_EQ(a.nodes().mass, b.nodes().mass);
  EXPECT_EQ(a.rest().tets, b.rest().tets);
  EXPECT_EQ(a.rest().volume, b.rest().volume);
  EXPECT_EQ(a.pieceCount(), b.pieceCount());
  EXPECT_EQ(a.pieceOf(), b.pieceOf());
  EXPECT_EQ(a.surface(), b.surface());
  EXPECT_EQ(a.surfaceIsCrack(), b.surfaceIsCrack());
  EXPECT_EQ(a.surfaceElement(), b.surfaceElement());
  EXPECT_EQ(a.stableTimeStep(nullptr), b.stableTimeStep(nullptr));
  const Points& fa = const_cast<FemBody&>(a).externalForces();
  const Points& fb = const_cast<FemBody&>(b).externalForces();
  EXPECT_EQ(fa, fb);
}

TEST(FemBody, ExtractPiecesAtOnceGivesWhatExtractingThemOneByOneGives) {
  FemBody once = fourPieceBody(), oneByOne = fourPieceBody();
  ASSERT_EQ(once.pieceCount(), 4);
  const double m0 = once.totalMass();
  const Vec3 p0 = once.linearMomentum(), l0 = once.angularMomentum();
  const int nodes0 = once.nodeCount(), tets0 = once.elementCount();
  // The cracked first box, the third and the small second, in that order; the fourth stays.
  const std::vector<int> asked = {pieceOfElementNear(once, 0.0), pieceOfElementNear(once, 0.6),
                                  pieceOfElementNear(once, 0.3)};
  const ExtractedPieces all = once.extractPieces(asked);
  ASSERT_EQ(all.pieces.size(), asked.size());

  // One by one: each later piece found again through the maps of the extractions before it.
  std::vector<std::int32_t> nodeMap(static_cast<std::size_t>(nodes0)), elementMap(static_cast<std::size_t>(tets0));
  for (std::size_t i = 0; i < nodeMap.size(); ++i) nodeMap[i] = static_cast<std::int32_t>(i);
  for (std::size_t e = 0; e < elementMap.size(); ++e) elementMap[e] = static_cast<std::int32_t>(e);
  const FemBody fresh = fourPieceBody();
  double mLeft = 0.0;
  Vec3 pLeft = Vec3::Zero(), lLeft = Vec3::Zero();
  bool crackFaces = false;
  for (std::size_t k = 0; k < asked.size(); ++k) {
    int first = 0;
    while (fresh.pieceOf()[static_cast<std::size_t>(first)] != asked[k]) ++first;
    const std::int32_t now = elementMap[static_cast<std::size_t>(first)];
    ASSERT_GE(now, 0);
    const ExtractedPiece piece = oneByOne.extractPiece(oneByOne.pieceOf()[static_cast<std::size_t>(now)]);
    expectSamePiece(all.pieces[k], piece);
    for (std::int32_t& m : nodeMap) m = m < 0 ? -1 : piece.nodeMap[static_cast<std::size_t>(m)];
    for (std::int32_t& m : elementMap) m = m < 0 ? -1 : piece.elementMap[static_cast<std::size_t>(m)];
    EXPECT_TRUE(all.pieces[k].nodeMap.empty());  // the batch's maps are shared
    mLeft += piece.mass.sum();
    pLeft += piece.velocities * piece.mass;
    for (Eigen::Index i = 0; i < piece.positions.cols(); ++i)
      lLeft += piece.mass[i] * Vec3(piece.positions.col(i)).cross(Vec3(piece.velocities.col(i)));
    for (std::uint8_t c : piece.surfaceIsCrack) crackFaces = crackFaces || c;
  }
  EXPECT_TRUE(crackFaces);  // the cracked box's faces went with it
  EXPECT_EQ(all.nodeMap, nodeMap);
  EXPECT_EQ(all.elementMap, elementMap);
  expectSameBody(once, oneByOne);
  EXPECT_EQ(once.pieceCount(), 1);

  // Mass and momentum are shared out, not made: what left and what stayed add up.
  EXPECT_NEAR(once.totalMass() + mLeft, m0, 1e-14 * m0);
  EXPECT_LT((once.linearMomentum() + pLeft - p0).norm(), 1e-13 * p0.norm());
  EXPECT_LT((once.angularMomentum() + lLeft - l0).norm(), 1e-13 * (l0.norm() + 1.0));
  // The compacted surface is the remaining mesh's boundary.
  std::vector<Tri> rebuilt;
  for (const BoundaryFace& f : boundaryFacesOwned(once.rest().tets)) rebuilt.push_back(f.tri);
  EXPECT_EQ(once.surface(), rebuilt);
  // The remaining body works: unstressed at rest, stable step positive.
  EXPECT_GT(once.stableTimeStep(nullptr), 0.0);
  once.clearExternalForces();
  ForceContext ctx;
  once.computeForces(ctx);
  EXPECT_LT(once.nodes().forces.norm(), 1e-9);
}

// The pieces that stay are numbered as in a body made from the remaining mesh (the
// extraction renumbers the pieces left instead of finding them again), one or two taken.
TEST(FemBody, ExtractPiecesNumbersTheRemainingPiecesAsAFreshBodyWould) {
  const std::vector<std::vector<double>> taken = {{0.0}, {0.3}, {0.6}, {0.9}, {0.0, 0.6}, {0.9, 0.3}, {0.6, 0.3}};
  for (const std::vector<double>& xs : taken) {
    FemBody body = fourPieceBody();
    std::vector<int> pieces;
    for (double x : xs) pieces.push_back(pieceOfElementNear(body, x));
    body.extractPieces(pieces);
    const int left = 4 - static_cast<int>(xs.size());
    ASSERT_EQ(body.pieceCount(), left);
    TetMesh rest;
    rest.nodes = body.nodes().restPositions;
    rest.tets = body.rest().tets;
    const FemBody fresh(rest, defaultBodyDef());
    EXPECT_EQ(body.pieceOf(), fresh.pieceOf()) << "without the pieces at x = " << xs.front() << ", ...";
    const std::vector<PieceInfo> a = body.pieces(), b = fresh.pieces();
    for (int p = 0; p < left; ++p) EXPECT_EQ(a[p].tets, b[p].tets);
  }
}

TEST(FemBody, ExtractPiecesRefusesBadListsAndTakesAnEmptyOne) {
  FemBody body = fourPieceBody();
  const int nodes = body.nodeCount(), tets = body.elementCount();
  EXPECT_THROW(body.extractPieces({0, 4}), Error);     // out of range
  EXPECT_THROW(body.extractPieces({1, 1}), Error);     // twice
  EXPECT_EQ(body.nodeCount(), nodes);
  EXPECT_EQ(body.pieceCount(), 4);
  const ExtractedPieces none = body.extractPieces({});
  EXPECT_TRUE(none.pieces.empty());
  EXPECT_EQ(body.nodeCount(), nodes);
  EXPECT_EQ(body.elementCount(), tets);
  for (std::size_t i = 0; i < none.nodeMap.size(); ++i) EXPECT_EQ(none.nodeMap[i], static_cast<std::int32_t>(i));
  EXPECT_EQ(static_cast<int>(none.elementMap.size()), tets);
}

// Every piece at once (an adapter handing on a body's last piece): the pieces carry all the
// mass, momentum and elements, and the empty body that is left steps as nothing, on either
// integrator, without a NaN (the tests trap invalid operations).
TEST(FemBody, ExtractingEveryPieceLeavesAnEmptyBodyThatSteps) {
  FemBody body = fourPieceBody();
  ASSERT_EQ(body.pieceCount(), 4);
  const double m0 = body.totalMass();
  const Vec3 p0 = body.linearMomentum();
  const int tets0 = body.elementCount();
  const ExtractedPieces all = body.extractPieces({3, 1, 0, 2});
  ASSERT_EQ(all.pieces.size(), 4u);
  double m = 0.0;
  Vec3 p = Vec3::Zero();
  int tets = 0;
  for (const ExtractedPiece& piece : all.pieces) {
    m += piece.mass.sum();
    p += piece.velocities * piece.mass;
    tets += static_cast<int>(piece.tets.size());
  }
  EXPECT_NEAR(m, m0, 1e-12 * m0);
  EXPECT_LT((p - p0).norm(), 1e-12 * (p0.norm() + 1.0));
  EXPECT_EQ(tets, tets0);
  for (std::int32_t k : all.nodeMap) EXPECT_EQ(k, -1);
  for (std::int32_t k : all.elementMap) EXPECT_EQ(k, -1);
  EXPECT_EQ(body.nodeCount(), 0);
  EXPECT_EQ(body.elementCount(), 0);
  EXPECT_TRUE(body.surface().empty());
  EXPECT_EQ(body.totalMass(), 0.0);
  EXPECT_EQ(body.kineticEnergy(), 0.0);
  EXPECT_EQ(body.elasticEnergy(), 0.0);
  EXPECT_EQ(body.centerOfMass(), Vec3::Zero());
  EXPECT_TRUE(std::isinf(body.stableTimeStep(nullptr)));
  ForceContext ctx;
  ctx.gravity = Vec3(0, -9.81, 0);
  IntegratorDef implicit;
  implicit.type = IntegratorType::Implicit;
  for (int i = 0; i < 3; ++i) {
    body.substep(0.01 * i, 0.01, ExplicitScheme::SymplecticEuler, ctx);
    body.implicitStep(0.01 * i, 0.01, implicit, ctx);
  }
  EXPECT_EQ(body.nodeCount(), 0);
  EXPECT_EQ(body.fracturePass(), 0);
  EXPECT_TRUE(body.extractPieces({}).pieces.empty());
}
}  // namespace
}  // namespace bf
