// The corotational linear element (Material::model = Corotational): force against finite
// differences of its energy (also inverted), the implicit stiffness R K R^T against force
// differences, zero force under any rigid rotation, agreement with St. Venant–Kirchhoff at
// small strain, a cantilever's static deflection against beam theory, stability of stiff
// bodies at 1/30 s implicit steps, threads bit-identical, and the plasticity refusal.
#include <cmath>
#include <limits>
#include <tuple>
#include <random>

#include <gtest/gtest.h>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/error.h"
#include "bullet_fracture/world.h"
#include "implicit_solver.h"
#include "parallel.h"
#include "support/helpers.h"
#include "support/long_run.h"

namespace bf {
namespace {

Material corotational(double E, double nu, double psi = 0.0, double rho = 1000.0) {
  Material m = materialFromYoung(rho, E, nu, 0.0, psi);
  m.model = ElementModel::Corotational;
  return m;
}

using test::bodyWith;

// A reference tet and its rest data.
using Element = test::RestTet;

Element restTet() {
  Mat34 x;
  x.col(0) = Vec3(0.0, 0.0, 0.0);
  x.col(1) = Vec3(0.10, 0.01, -0.02);
  x.col(2) = Vec3(0.02, 0.09, 0.01);
  x.col(3) = Vec3(-0.01, 0.02, 0.11);
  return test::restTetOf(x);
}

double energy(const Element& e, const Mat34& x, double lambda, double mu) {
  const Mat3 F = kernels::edgeMatrix(x.col(0), x.col(1), x.col(2), x.col(3)) * e.dmInv;
  return e.vol * kernels::corotationalEnergyDensity(F, lambda, mu);
}

Mat34 forces(const Element& e, const Mat34& x, double lambda, double mu) {
  const Mat3 F = kernels::edgeMatrix(x.col(0), x.col(1), x.col(2), x.col(3)) * e.dmInv;
  return kernels::nodalForces(Mat3::Identity(), kernels::corotationalStressProduct(F, lambda, mu),
                              e.dmInv, e.vol);
}

TEST(Corotational, PolarRotationIsARotationAndLeavesASymmetricStretch) {
  std::mt19937 rng(3);
  for (int trial = 0; trial < 50; ++trial) {
    const Mat3 Q = test::randomRotation(rng);
    Mat3 S = Mat3::Identity() + 0.3 * Mat3::Random();
    S = (0.5 * (S + S.transpose())).eval();
    const Mat3 F = Q * S;
    const Mat3 R = kernels::polarRotation(F);
    EXPECT_LT((R.transpose() * R - Mat3::Identity()).norm(), 1e-12);
    EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
    const Mat3 s = R.transpose() * F;
    EXPECT_LT((s - s.transpose()).norm(), 1e-11 * s.norm()) << trial;
  }
  // Inverted: still a proper rotation, and R^T F symmetric with a negative eigenvalue.
  const Mat3 F = Vec3(1.1, 0.9, -0.4).asDiagonal();
  const Mat3 R = kernels::polarRotation(F);
  EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
  const Mat3 s = R.transpose() * F;
  EXPECT_LT((s - s.transpose()).norm(), 1e-12);
  EXPECT_LT(s.determinant(), 0.0);
}

TEST(Corotational, ForcesAreMinusEnergyGradientAlsoWhenInverted) {
  const Element e = restTet();
  const double lambda = 2e6, mu = 1e6;
  std::mt19937 rng(11);
  const Mat3 Q = test::randomRotation(rng);
  for (int c = 0; c < 2; ++c) {
    Mat3 A = Q * (Mat3::Identity() + 0.15 * Mat3::Random());
    if (c == 1) A.col(2) *= -1.0;  // reflected: det F < 0, the SVD branch
    const Mat34 x = A * e.rest;
    const Mat3 F = kernels::edgeMatrix(x.col(0), x.col(1), x.col(2), x.col(3)) * e.dmInv;
    EXPECT_EQ(F.determinant() < 0.0, c == 1);
    const Mat34 f = forces(e, x, lambda, mu);
    const double step = 1e-7;
    Mat34 fd;
    for (int k = 0; k < 4; ++k)
      for (int r = 0; r < 3; ++r) {
        Mat34 xp = x, xm = x;
        xp(r, k) += step;
        xm(r, k) -= step;
        fd(r, k) = -(energy(e, xp, lambda, mu) - energy(e, xm, lambda, mu)) / (2 * step);
      }
    // Central differences: error O(step^2 |f''|) and round-off eps |E| / step, far below
    // 1e-5 of the force at this strain.
    EXPECT_LT((f - fd).norm(), 1e-5 * f.norm()) << (c ? "inverted" : "upright");
    EXPECT_LT(f.rowwise().sum().norm(), 1e-12 * f.norm());  // no net force
  }
}

TEST(Corotational, RigidlyRotatedElementHasNoForceAtAnyAngle) {
  const Element e = restTet();
  const double lambda = 2e6, mu = 1e6;
  // The scale a unit strain would give: E * area ~ mu * vol / length.
  const double scale = mu * e.vol / 0.1;
  std::mt19937 rng(5);
  for (int trial = 0; trial < 20; ++trial) {
    const Mat3 Q = test::randomRotation(rng);
    const Mat34 x = (Q * e.rest).colwise() + Vec3(0.3, -1.0, 2.0);
    EXPECT_LT(forces(e, x, lambda, mu).norm(), 1e-12 * scale) << trial;
    EXPECT_LT(energy(e, x, lambda, mu), 1e-20 * scale * 0.1);
  }
  // The plain linear element (no rotation) is not invariant: 90 degrees about z gives a
  // force of the order of the stiffness; the corotational one none.
  const Mat3 Rz = Eigen::AngleAxisd(M_PI / 2, Vec3::UnitZ()).toRotationMatrix();
  const Mat34 x = Rz * e.rest;
  const Mat3 F = kernels::edgeMatrix(x.col(0), x.col(1), x.col(2), x.col(3)) * e.dmInv;
  const Mat3 lin = kernels::elasticStress(F + F.transpose() - 2.0 * Mat3::Identity(), lambda, mu);
  EXPECT_GT(kernels::nodalForces(Mat3::Identity(), lin, e.dmInv, e.vol).norm(), 0.1 * scale);
  EXPECT_LT(forces(e, x, lambda, mu).norm(), 1e-12 * scale);
}

TEST(Corotational, AgreesWithStVenantKirchhoffAtSmallStrain) {
  // Both are linear elasticity to first order in the strain eps; they differ at O(eps^2),
  // i.e. relatively by O(eps): 1e-4 strain, forces within 1e-3 of each other (random
  // rotation on top, which neither sees).
  const Element e = restTet();
  const double lambda = 3e6, mu = 1e6;
  std::mt19937 rng(21);
  for (int trial = 0; trial < 10; ++trial) {
    const Mat3 Q = test::randomRotation(rng);
    const Mat34 x = Q * (Mat3::Identity() + 1e-4 * Mat3::Random()) * e.rest;
    const Mat3 F = kernels::edgeMatrix(x.col(0), x.col(1), x.col(2), x.col(3)) * e.dmInv;
    const Mat34 stvk = kernels::nodalForces(
        F, kernels::elasticStress(kernels::greenStrain(F), lambda, mu), e.dmInv, e.vol);
    const Mat34 co = forces(e, x, lambda, mu);
    EXPECT_LT((co - stvk).norm(), 1e-3 * stvk.norm()) << trial;
  }
}

TEST(Corotational, ImplicitStiffnessIsTheRotatedRestStiffness) {
  // R K R^T leaves out the derivative of R, which acts on the stress: exact for a rigidly
  // rotated body (no stress), and off by O(strain) relative to K under a strain.
  FemBody b(test::irregularBox(Vec3(0.1, 0.12, 0.08), {3, 3, 2}, 0.3, 3), bodyWith(corotational(1e6, 0.3)));
  const Points rest = b.nodes().positions;
  std::mt19937 rng(8);
  const Mat3 Q = test::randomRotation(rng);
  const double h = 1.0 / 60.0;
  for (double strain : {0.0, 1e-3}) {
    Mat3 A = Mat3::Identity();
    A(0, 0) += strain;
    A(1, 2) += strain;
    b.positions() = Q * A * rest;
    detail::ImplicitSolver s;
    s.prepare(b, h, ForceContext{}, {});
    for (unsigned trial = 0; trial < 3; ++trial) {
      const Points u = test::randomField(b.nodeCount(), 40 + trial);
      Points au(3, b.nodeCount());
      s.apply(b, u.data(), au.data());
      const Points k = au - u * b.nodes().mass.asDiagonal();
      const Points fd = test::finiteDifferenceOperator(b, h, u, 1e-7);
      const double tol = strain == 0.0 ? 1e-6 : 5.0 * strain;
      EXPECT_LT((k - fd).norm(), tol * fd.norm()) << "strain " << strain << " trial " << trial;
    }
    // Definite: u^T (A - M) u >= 0 for any u.
    for (unsigned trial = 0; trial < 10; ++trial) {
      const Points u = test::randomField(b.nodeCount(), 70 + trial);
      Points au(3, b.nodeCount());
      s.apply(b, u.data(), au.data());
      EXPECT_GE(u.cwiseProduct(au - u * b.nodes().mass.asDiagonal()).sum(), 0.0);
    }
  }
}

// Static tip deflection (m, mean over the free end face) of the study's beam clamped at
// x = -L/2, settled by long implicit steps (a damped quasi-static Newton solve).
double settledTip(ElementModel model, int nx, int ny) {
  Material m = materialFromYoung(1000.0, 1e8, 0.3);
  m.model = model;
  return test::settleCantilever(0.5, 0.05, m, nx, ny).tip;
}

TEST(Corotational, CantileverDeflectsLikeTheLinearElementsBelowBeamTheory) {
  // 0.5 m, 5 cm square, E = 1e8 Pa under its own weight: Euler–Bernoulli q L^4 / (8 E I)
  // = 3.68 mm plus 1 % shear. Linear tets are too stiff in bending, so the discrete tip
  // lies below that and grows as the nested meshes refine. At tip / L = 0.7 % the
  // corotational and St. Venant–Kirchhoff elements differ by O((tip / L)^2) in the
  // geometry, so they agree within 1 % on the same mesh.
  const double g = 9.81, w = 0.05, L = 0.5, E = 1e8;
  const double q = 1000.0 * g * w * w, I = std::pow(w, 4) / 12.0;
  const double beam = q * std::pow(L, 4) / (8 * E * I);
  const double coarse = settledTip(ElementModel::Corotational, 10, 1);
  const double fine = settledTip(ElementModel::Corotational, 20, 2);
  const double stvk = settledTip(ElementModel::StVenantKirchhoff, 20, 2);
  EXPECT_GT(coarse, 0.0);
  EXPECT_GT(fine, coarse);
  EXPECT_LT(fine, 1.03 * beam);
  EXPECT_NEAR(fine, stvk, 0.01 * stvk);
}

TEST(Corotational, StiffBodyAtThirtyHertzStaysFiniteAndSettles) {
  // Glass-like, dropped 5 cm onto the ground at 1/30 s implicit steps (10,000 times the
  // explicit limit): it must come to rest on the ground, with no inverted element.
  WorldDef wd = defaultWorldDef();
  wd.integrator.type = IntegratorType::Implicit;
  wd.integrator.implicitDt = 1.0 / 30.0;
  wd.ground.enabled = true;
  World world(wd);
  BodyDef def = bodyWith(corotational(7e10, 0.22, 0.0, 2500.0));
  def.position = Vec3(0, 0.1, 0);
  def.angularVelocity = Vec3(0.5, 0.0, 1.0);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {3, 3, 3}), def);
  EXPECT_GT(1.0 / 30.0, 1e4 * b.stableTimeStep(&world.def().ground));
  const double released = b.totalMass() * 9.81 * 0.05;
  for (int f = 0; f < 60; ++f) world.step(1.0 / 30.0);
  ASSERT_TRUE(allFinite(b.nodes().positions));
  EXPECT_EQ(b.invertedCount(), 0);
  EXPECT_LT(b.kineticEnergy(), 1e-6 * released);
  EXPECT_NEAR(b.centerOfMass().y(), 0.05, 20 * 9.81 / wd.ground.stiffness + 0.01);
  EXPECT_EQ(b.implicitStats().cgUnconverged, 0);
}

TEST(Corotational, InvertedElementIsPushedBackOut) {
  // One tet with its apex pushed through the base, released explicitly: the stretch of the
  // proper polar decomposition is negative along the apex, so the force restores it.
  TetMesh mesh = makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1});
  World world(defaultWorldDef());
  BodyDef def = bodyWith(corotational(1e5, 0.3, 5.0));
  FemBody& b = world.addBody(mesh, def);
  b.positions()(1, b.nodeCount() - 1) = -0.2;  // the top corner far below the bottom
  b.computeForces(ForceContext{});
  ASSERT_GT(b.invertedCount(), 0);
  for (int s = 0; s < 2000 && b.invertedCount() > 0; ++s) world.step(1e-4);
  EXPECT_EQ(b.invertedCount(), 0);
  ASSERT_TRUE(allFinite(b.nodes().positions));
}

TEST(Corotational, ThreadsGiveTheSameBits) {
  // The threads tests' spinning, falling box, of the corotational element.
  const Material m = corotational(2e5, 0.3, 5.0);
  for (IntegratorType t : {IntegratorType::Explicit, IntegratorType::Implicit}) {
    const test::DropOutcome two = test::dropSpinningBox(m, 2, t);
    EXPECT_TRUE(detail::runParallel(2, static_cast<std::size_t>(two.tets)));
    EXPECT_EQ(two.hash, test::dropSpinningBox(m, 1, t).hash);
  }
}

// Fracture reads the corotational element's stress too: a bar whose ends are pulled apart
// breaks across its axis, on one thread and on two (the owner split sums the fracture pass's
// node filter inside the force loop) with the same bits. With an infinite toughness it holds.
TEST(Corotational, PulledBarBreaksOnOneAndTwoThreadsAlike) {
  BF_LONG_RUN();
  auto run = [](int threads, double toughness, int maxFrames = 30) {
    WorldDef wd = defaultWorldDef();
    wd.gravity = Vec3::Zero();
    wd.threads = threads;
    World world(wd);
    Material m = corotational(1e5, 0.25, 5.0);
    m.toughness = toughness;
    BodyDef def = bodyWith(m);
    test::pullEndsApart(def, 0.19, 0.5);
    // 1,152 tets: just above the size that runs on threads (two chunks of 512).
    FemBody& bar = world.addBody(test::irregularBox(Vec3(0.4, 0.05, 0.05), {16, 3, 4}, 0.2, 7), def);
    EXPECT_TRUE(threads == 1 || detail::runParallel(threads, static_cast<std::size_t>(bar.elementCount())));
    int frames = 0;
    for (; frames < maxFrames && bar.pieceCount() < 2; ++frames) world.step(1.0 / 120.0);
    return std::make_tuple(bar.pieceCount(), test::nodeStateHash(bar.nodes().positions, bar.nodes().velocities), frames);
  };
  const auto one = run(1, 2.0), two = run(2, 2.0);
  EXPECT_GE(std::get<0>(one), 2);
  EXPECT_EQ(std::get<0>(two), std::get<0>(one));
  EXPECT_EQ(std::get<1>(two), std::get<1>(one));
  // Unbreakable, it holds over the frames in which the breakable one broke.
  EXPECT_EQ(std::get<0>(run(1, std::numeric_limits<double>::infinity(), std::get<2>(one))), 1);
}

TEST(Corotational, PlasticMaterialIsRefusedByName) {
  Material m = corotational(1e6, 0.3);
  m.yield = 0.01;
  try {
    validateMaterial(m, "bodies[0].material");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bodies[0].material.model"), std::string::npos) << e.what();
  }
  m.yield = std::numeric_limits<double>::infinity();
  EXPECT_NO_THROW(validateMaterial(m));
  EXPECT_STREQ(elementModelName(ElementModel::Corotational), "corotational");
  EXPECT_STREQ(elementModelName(ElementModel::StVenantKirchhoff), "stvk");
}

}  // namespace
}  // namespace bf

#ifdef BF_HAVE_SCENE
#include "scene/scene.h"

namespace bf {
namespace {

TEST(Corotational, SceneKeySelectsTheModelAndIsValidated) {
  const std::string box = R"("mesh": {"box": {"size": [0.1, 0.1, 0.1], "cells": [1, 1, 1]}})";
  auto parse = [&](const std::string& material) {
    return scene::parseScene(R"({"bodies": [{)" + box + R"(, "material": )" + material + "}]}", "");
  };
  EXPECT_EQ(parse(R"({"model": "corotational"})").bodies[0].def.material.model, ElementModel::Corotational);
  EXPECT_EQ(parse(R"({"model": "stvk"})").bodies[0].def.material.model, ElementModel::StVenantKirchhoff);
  EXPECT_EQ(parse(R"("rubber")").bodies[0].def.material.model, ElementModel::StVenantKirchhoff);
  auto message = [&](const std::string& material) {
    try {
      parse(material);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(message(R"({"model": "linear"})").find("bodies[0].material.model"), std::string::npos);
  EXPECT_NE(message(R"({"model": "corotational", "yield": 0.01})").find("bodies[0].material.model"),
            std::string::npos);
  EXPECT_NE(message(R"({"model": "corotational", "brittleness": 0.5})").find("bodies[0].material.model"),
            std::string::npos);
}

}  // namespace
}  // namespace bf
#endif  // BF_HAVE_SCENE
