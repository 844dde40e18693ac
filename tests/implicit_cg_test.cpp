// The implicit solver's conjugate gradients (implicit_cg.cpp): the solve meets its tolerance on
// the definite system, the vector kernels' AVX2 and plain bits, the blocked solve of a large
// body on several threads, and the warm start.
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

using test::applyOperator;
using test::bodyWith;
using test::ClampedBox;
using test::addExternalSprings;
using test::damped;
using test::implicitWorld;
using test::joined;

// CG's updates in AVX2 are the scalar product-then-sum entry by entry: the same bits, over
// two ranges that do not fall on a multiple of four (the loops' scalar tails).
TEST(Implicit, CgUpdatesAreTheSameBitsWithAndWithoutAvx2) {
  constexpr std::size_t n = 3 * 23;
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<double> x(n), y0(n);
  for (std::size_t i = 0; i < n; ++i) x[i] = u(rng) * std::pow(10.0, 3.0 * u(rng)), y0[i] = u(rng) * std::pow(10.0, 3.0 * u(rng));
  const double a = 0.1 * std::sqrt(2.0);
  std::vector<double> plain = y0, vector = y0;
  ASSERT_TRUE(detail::axpyRows(false, a, x.data(), plain.data(), 0, n));
  if (!detail::axpyRows(true, a, x.data(), vector.data(), 0, 31)) GTEST_SKIP() << "no AVX2 on this CPU";
  detail::axpyRows(true, a, x.data(), vector.data(), 31, n);
  EXPECT_EQ(std::memcmp(plain.data(), vector.data(), n * sizeof(double)), 0);
  for (std::size_t i = 0; i < n; ++i) ASSERT_EQ(plain[i], y0[i] + a * x[i]);  // the formula, not a no-op
  plain = y0, vector = y0;
  ASSERT_TRUE(detail::xpbyRows(false, x.data(), -a, plain.data(), 0, n));
  detail::xpbyRows(true, x.data(), -a, vector.data(), 0, 18);
  detail::xpbyRows(true, x.data(), -a, vector.data(), 18, n);
  EXPECT_EQ(std::memcmp(plain.data(), vector.data(), n * sizeof(double)), 0);
  for (std::size_t i = 0; i < n; ++i) ASSERT_EQ(plain[i], x[i] + (-a) * y0[i]);
}

TEST(Implicit, ConjugateGradientsSolveTheDefiniteSystem) {
  const Material mat = damped(1e7, 0.45, 0.0, 100.0);
  FemBody b(test::irregularBox(Vec3(0.2, 0.1, 0.1), {6, 3, 3}, 0.3, 5), bodyWith(mat));
  b.positions() = Mat3(Vec3(1.0, 0.8, 1.05).asDiagonal()) * b.nodes().positions;
  detail::ImplicitSolver s;
  s.prepare(b, 1.0 / 30.0, ForceContext{}, {});
  const Points rhs = test::randomField(b.nodeCount(), 7);
  Points x(3, b.nodeCount());
  for (double tol : {1e-4, 1e-8}) {
    bool converged = false;
    double rel = 1.0;
    const int it = s.solve(b, rhs.data(), x.data(), tol, 10000, converged, rel);
    EXPECT_TRUE(converged) << tol;
    EXPECT_LE(rel, tol);
    EXPECT_GT(it, 1);
    // The true residual, in the preconditioned norm, agrees with the recurrence's estimate
    // (they differ by round-off, far below 1e-8 of the right-hand side).
    const Points r = rhs - applyOperator(s, b, x);
    Points pr(3, b.nodeCount()), pb(3, b.nodeCount());
    s.applyPreconditioner(b, r.data(), pr.data());
    s.applyPreconditioner(b, rhs.data(), pb.data());
    const double rz = r.cwiseProduct(pr).sum(), bz = rhs.cwiseProduct(pb).sum();
    EXPECT_LE(std::sqrt(rz / bz), 2.0 * tol) << tol;
  }
}

// A rigid body of 0.2 kg held by springs of stiffness k on the ClampedBox's nodes `nodes`, as
// an adapter eliminates it (FemBody::externalRigidLinks): each spring's block k in the Newton
// matrix (h^2 k with the step), and the link -U S^-1 U^T with U_j = h^2 k [I 0] and S the
// rigid body's mass plus the springs, so that the matrix with the link stays definite (the
// Schur complement of the system with the rigid body's velocity in it).
void addRigidLink(FemBody& b, const std::vector<std::int32_t>& nodes, double k, double h) {
  ExternalRigidLink link;
  Eigen::Matrix<double, 6, 6> S = Eigen::Matrix<double, 6, 6>::Identity() * 0.2;
  for (const std::int32_t i : nodes) {
    b.externalJacobian().push_back({i, i, k * Mat3::Identity(), Mat3::Zero()});
    Eigen::Matrix<double, 3, 6> u = Eigen::Matrix<double, 3, 6>::Zero();
    u.leftCols<3>() = h * h * k * Mat3::Identity();
    S.topLeftCorner<3, 3>() += h * h * k * Mat3::Identity();
    link.nodes.push_back(i);
    link.u.push_back(u);
  }
  link.sInverse = S.inverse();
  b.externalRigidLinks().push_back(link);
}

// The clamped box with adapter springs (some outside the element pattern) and an eliminated
// rigid body, which add across rows after the product: the blocked solve's fullest case.
struct LinkedBox {
  ClampedBox box{damped(1e6, 0.3, 5.0, 20.0)};
  FemBody& b = box.body;
  const double h = 1.0 / 60.0;
  LinkedBox() {
    addExternalSprings(b);
    addRigidLink(b, {3, 40, 41, static_cast<std::int32_t>(b.nodeCount()) - 2}, 2e4, h);
  }
  // A right-hand side uniform in [-1, 1], zero in the clamped rows.
  Points randomRhs(std::mt19937& rng) const {
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    Points rhs(3, b.nodeCount());
    for (Eigen::Index i = 0; i < rhs.size(); ++i) rhs.data()[i] = u(rng);
    for (int i = 0; i < b.nodeCount(); ++i)
      if (box.driven[static_cast<std::size_t>(i)]) rhs.col(i).setZero();
    return rhs;
  }
};

TEST(Implicit, BlockedSolveIsTheSameOnOneTwoAndThreeThreadsAndMeetsItsTolerance) {
  // A large body's solve (ImplicitSolver::kBlockedSolveNodes; here from one node on) sums
  // its dot products per block of kDotBlockNodes nodes and runs each CG iteration in one
  // parallel region, rows cut at block boundaries: on one, two and three threads the same
  // iterations and solution bits, with the coarse space, adapter springs (some outside the
  // element pattern) and an eliminated rigid body, which add across rows after the product.
  // The solution meets the tolerance in the true residual, as the plain solve's does.
  LinkedBox linked;
  ClampedBox& box = linked.box;
  FemBody& b = linked.b;
  const double h = linked.h;
  ASSERT_GT(static_cast<std::size_t>(b.nodeCount()), 5 * detail::ImplicitSolver::kDotBlockNodes);
  std::mt19937 rng(11);
  const Points rhs = linked.randomRhs(rng);
  const double tolerance = 1e-8;
  auto run = [&](int threads, bool blocked, Points& x, int& iterations, double& trueResidual) {
    ForceContext ctx;
    ctx.ground = &box.ground;
    ctx.threads = threads;
    detail::ImplicitSolver s;
    s.forceCoarse();
    if (blocked) s.setBlockedSolveNodes(1);
    s.prepare(b, h, ctx, box.driven);
    ASSERT_TRUE(s.coarseActive());
    x = Points::Zero(3, b.nodeCount());
    bool converged = false;
    double relative = 0.0;
    // Two solves: the second with the parts' cuts balanced by the first one's times.
    for (int solveNo = 0; solveNo < 2; ++solveNo) {
      x.setZero();
      iterations = s.solve(b, rhs.data(), x.data(), tolerance, 500, converged, relative);
      ASSERT_TRUE(converged);
      ASSERT_LE(relative, tolerance);
    }
    Points ax(3, b.nodeCount());
    s.apply(b, x.data(), ax.data());
    trueResidual = (ax - rhs).norm() / rhs.norm();
  };
  Points xOne, xMany, xPlain;
  int itOne = 0, itMany = 0, itPlain = 0;
  double resOne = 0.0, resMany = 0.0, resPlain = 0.0;
  run(1, true, xOne, itOne, resOne);
  ASSERT_GT(itOne, 10);
  for (int threads : {2, 3}) {
    run(threads, true, xMany, itMany, resMany);
    EXPECT_EQ(itMany, itOne) << threads << " threads";
    EXPECT_EQ(std::memcmp(xMany.data(), xOne.data(), sizeof(double) * static_cast<std::size_t>(xOne.size())), 0)
        << threads << " threads: solution";
  }
  // The plain solve sums differently (Eigen's dot products): not the same bits, the same answer.
  run(1, false, xPlain, itPlain, resPlain);
  EXPECT_NEAR(itOne, itPlain, 2);
  // Preconditioned residual 1e-8 of the right-hand side's: the true one within the
  // preconditioner's condition (a few hundred here), as for the plain solve.
  EXPECT_LT(resOne, 1e-5);
  EXPECT_LT(resPlain, 1e-5);
  EXPECT_LT((xOne - xPlain).norm(), 1e-5 * xPlain.norm());
}

// A blocked solve's start runs in one parallel region (ImplicitSolver::teamStart). From a
// guess near the answer the same bits on one, two and three threads, meeting the tolerance,
// and the plain solve's answer; from a guess that is zero wherever the right-hand side is
// not (r.x = 0 exactly, so its best multiple is 0), exactly the cold solve, iterations and
// bits. With and without the coarse space, with adapter springs and an eliminated rigid body.
TEST(Implicit, BlockedSolveWarmStartIsTheSameOnOneTwoAndThreeThreads) {
  LinkedBox linked;
  ClampedBox& box = linked.box;
  FemBody& b = linked.b;
  const double h = linked.h;
  std::mt19937 rng(29);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Points rhs = linked.randomRhs(rng);
  Points guess(3, b.nodeCount()), orthogonal = Points::Zero(3, b.nodeCount());
  for (Eigen::Index i = 0; i < guess.size(); ++i) guess.data()[i] = 1e-6 * u(rng);
  for (int i = 0; i < b.nodeCount(); ++i) {
    if (box.driven[static_cast<std::size_t>(i)]) {
      guess.col(i).setZero();
    } else if (i % 7 == 0) {
      rhs.col(i).setZero();
      orthogonal.col(i) = guess.col(i);
    }
  }
  const double tolerance = 1e-8;
  for (const bool coarse : {false, true}) {
    // The preconditioned residual r.z from zero and from the guess x at its best multiple,
    // as the start computes them (Eigen's sums here).
    auto startResiduals = [&](const Points& x0, double& fromZero, double& fromGuess) {
      ForceContext ctx;
      ctx.ground = &box.ground;
      detail::ImplicitSolver s;
      if (coarse) s.forceCoarse();
      s.prepare(b, h, ctx, box.driven);
      Points x = x0, q(3, b.nodeCount()), z(3, b.nodeCount());
      for (int i = 0; i < b.nodeCount(); ++i)
        if (box.driven[static_cast<std::size_t>(i)]) x.col(i).setZero();
      s.applyPreconditioner(b, rhs.data(), z.data());
      fromZero = rhs.cwiseProduct(z).sum();
      s.apply(b, x.data(), q.data());
      const Points r = rhs - (rhs.cwiseProduct(x).sum() / x.cwiseProduct(q).sum()) * q;
      s.applyPreconditioner(b, r.data(), z.data());
      fromGuess = r.cwiseProduct(z).sum();
    };
    // One solve by a fresh solver on `threads` threads from x (warm, else from zero), blocked
    // or plain; its iterations.
    auto solveFrom = [&](int threads, Points& x, bool warm, bool blocked = true) {
      ForceContext ctx;
      ctx.ground = &box.ground;
      ctx.threads = threads;
      detail::ImplicitSolver s;
      if (coarse) s.forceCoarse();
      if (blocked) s.setBlockedSolveNodes(1);
      s.prepare(b, h, ctx, box.driven);
      bool converged = false;
      double relative = 0.0;
      const int it = s.solve(b, rhs.data(), x.data(), tolerance, 500, converged, relative, warm);
      EXPECT_TRUE(converged);
      EXPECT_LE(relative, tolerance);
      Points ax(3, b.nodeCount());
      s.apply(b, x.data(), ax.data());
      EXPECT_LT((ax - rhs).norm() / rhs.norm(), 1e-5);
      return it;
    };
    const auto same = [](const Points& a, const Points& c) {
      return std::memcmp(a.data(), c.data(), sizeof(double) * static_cast<std::size_t>(a.size())) == 0;
    };
    Points cold = Points::Zero(3, b.nodeCount());
    const int itCold = solveFrom(1, cold, false);
    // A guess near the answer (as the last substep's change is): kept, and scaled.
    const Points near = 0.7 * cold + (1e-2 * cold.cwiseAbs().maxCoeff() / 1e-6) * guess;
    Points warmOne = near;
    const int itWarm = solveFrom(1, warmOne, true);
    EXPECT_FALSE(same(warmOne, cold)) << "the guess was not kept";
    // The plain solve from the same guess (Eigen's dot products: other bits, the same answer).
    Points warmPlain = near;
    EXPECT_NEAR(solveFrom(1, warmPlain, true, false), itWarm, 2);
    EXPECT_LT((warmPlain - warmOne).norm(), 1e-5 * warmPlain.norm());
    // (The near guess lowers the preconditioned residual, as the start computes it.)
    double rzZero = 0.0, rzGuess = 0.0;
    startResiduals(near, rzZero, rzGuess);
    ASSERT_LT(rzGuess, rzZero * (1.0 - 1e-6)) << "the near guess does not lower r.z";
    for (int threads : {1, 2, 3}) {
      Points x = near;
      EXPECT_EQ(solveFrom(threads, x, true), itWarm) << threads << " threads, coarse " << coarse;
      EXPECT_TRUE(same(x, warmOne)) << threads << " threads, coarse " << coarse << ": from the guess";
      x = orthogonal;
      EXPECT_EQ(solveFrom(threads, x, true), itCold) << threads << " threads, coarse " << coarse;
      EXPECT_TRUE(same(x, cold)) << threads << " threads, coarse " << coarse << ": back to zero";
    }
  }
}

// The blocked dot product in AVX2 is the four scalar lanes' sums: the same bits, over ranges
// whose ends are not multiples of four, and within the rounding bound of the exact sum
// (n eps sum |a_i c_i|, here against a long double sum of the products).
TEST(Implicit, BlockDotProductIsTheSameBitsWithAndWithoutAvx2) {
  constexpr std::size_t n = 3 * 67;
  std::mt19937 rng(23);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<double> a(n), c(n);
  for (std::size_t i = 0; i < n; ++i) a[i] = u(rng) * std::pow(10.0, 3.0 * u(rng)), c[i] = u(rng);
  for (const auto& [i0, i1] : {std::pair<std::size_t, std::size_t>{0, n}, {5, 118}, {7, 9}, {13, 13}}) {
    double plain = 0.0, vector = 0.0;
    ASSERT_TRUE(detail::dotEntries(false, a.data(), c.data(), i0, i1, plain));
    long double exact = 0.0L, magnitude = 0.0L;
    for (std::size_t i = i0; i < i1; ++i) {
      exact += static_cast<long double>(a[i]) * static_cast<long double>(c[i]);
      magnitude += std::abs(static_cast<long double>(a[i]) * static_cast<long double>(c[i]));
    }
    EXPECT_LE(std::abs(static_cast<long double>(plain) - exact),
              static_cast<long double>(i1 - i0 + 1) * 1.1e-16L * magnitude) << i0 << ".." << i1;
    if (i1 == i0) {
      EXPECT_EQ(plain, 0.0);
    }
    if (!detail::dotEntries(true, a.data(), c.data(), i0, i1, vector)) GTEST_SKIP() << "no AVX2 on this CPU";
    EXPECT_EQ(std::memcmp(&plain, &vector, sizeof(double)), 0) << i0 << ".." << i1;
  }
}

TEST(Implicit, WarmStartedSolveMeetsTheToleranceRelativeToTheRightHandSide) {
  const Material mat = damped(1e7, 0.45, 0.0, 100.0);
  FemBody b(test::irregularBox(Vec3(0.2, 0.1, 0.1), {6, 3, 3}, 0.3, 5), bodyWith(mat));
  detail::ImplicitSolver s;
  s.prepare(b, 1.0 / 30.0, ForceContext{}, {});
  const Points rhs = test::randomField(b.nodeCount(), 7);
  Points exact(3, b.nodeCount());
  bool converged = false;
  double rel = 1.0;
  const int cold = s.solve(b, rhs.data(), exact.data(), 1e-12, 10000, converged, rel);
  ASSERT_TRUE(converged);
  const double tol = 1e-4;
  Points fromZero(3, b.nodeCount());
  const int coldAtTol = s.solve(b, rhs.data(), fromZero.data(), tol, 10000, converged, rel);
  ASSERT_GT(coldAtTol, 2);
  EXPECT_LT(coldAtTol, cold);
  auto check = [&](const Points& guess, bool expectFewer) {
    Points x = guess;
    const int it = s.solve(b, rhs.data(), x.data(), tol, 10000, converged, rel, true);
    EXPECT_TRUE(converged);
    const Points r = rhs - applyOperator(s, b, x);
    Points pr(3, b.nodeCount()), pb(3, b.nodeCount());
    s.applyPreconditioner(b, r.data(), pr.data());
    s.applyPreconditioner(b, rhs.data(), pb.data());
    EXPECT_LE(std::sqrt(r.cwiseProduct(pr).sum() / rhs.cwiseProduct(pb).sum()), 2.0 * tol);
    if (expectFewer) {
      EXPECT_LT(it, coldAtTol);
    }
    return it;
  };
  // A guess within 1e-3 of the answer needs fewer iterations than a solve from zero to the
  // same tolerance; a useless guess (far worse than zero) is dropped and the solve still
  // converges.
  check(exact + 1e-3 * exact.norm() / std::sqrt(3.0 * b.nodeCount()) * test::randomField(b.nodeCount(), 3), true);
  check(1e6 * test::randomField(b.nodeCount(), 4), false);
}

// A spinning box, stretched by its own rotation (no gravity), next to a second box in the same
// body: 1 ms substeps, so each substep's velocity change is close to the last one's and the
// warm-started solve takes a few iterations. The warm start survives the second box leaving
// (renumbered with the nodes) and a crack appending a node (which starts from zero): the
// solves right after take about as many iterations as before, not a solve from zero's.
TEST(Implicit, WarmStartFollowsTheNodesWhenAPieceLeavesOrACrackAddsOne) {
  WorldDef wd = implicitWorld(1e-3);
  wd.gravity = Vec3::Zero();
  wd.ground.enabled = false;
  World world(wd);
  const TetMesh box = makeBoxMesh(Vec3(0.2, 0.1, 0.1), {6, 4, 4});
  const auto n0 = static_cast<std::int32_t>(box.nodeCount());
  const TetMesh mesh = joined(box, makeBoxMesh(Vec3(0.05, 0.05, 0.05), {2, 2, 2}), Vec3(1.0, 0.0, 0.0));
  BodyDef def = bodyWith(damped(1e8, 0.3, 0.0, 5.0));
  def.angularVelocity = Vec3(0.0, 0.0, 2.0);
  FemBody& b = world.addBody(mesh, def);
  ASSERT_EQ(b.pieceCount(), 2);
  for (int k = 0; k < 30; ++k) world.step(1e-3);
  const int steady = b.implicitStats().lastCgIterations;
  // The same state in a new body solves from zero (its preconditioner also starts from block
  // Jacobi alone): several times as many iterations, so the bounds below tell the two apart.
  // (Without the renumbering, the solves after the extraction and the crack take 23 here.)
  World cold(wd);
  FemBody& c = cold.addBody(mesh, def);
  c.positions() = b.nodes().positions;
  c.velocities() = b.nodes().velocities;
  cold.step(1e-3);
  const int fromZero = c.implicitStats().lastCgIterations;
  ASSERT_GT(fromZero, 2 * steady);  // the test can tell the two apart

  b.extractPieces({b.pieceOf().back()});  // the small box (its elements come last)
  ASSERT_EQ(b.nodeCount(), n0);
  world.step(1e-3);
  EXPECT_LE(b.implicitStats().lastCgIterations, steady + 2) << "after the piece left";

  int centre = -1;  // an interior node of the box, split along the box's length
  for (int i = 0; i < b.nodeCount(); ++i)
    if (b.nodes().restPositions.col(i).norm() < 1e-9) centre = i;
  ASSERT_GE(centre, 0);
  ASSERT_TRUE(b.splitNode(centre, Vec3(1.0, 0.0, 0.0)));
  ASSERT_GT(b.nodeCount(), n0);
  world.step(1e-3);
  EXPECT_LE(b.implicitStats().lastCgIterations, steady + 3) << "after the crack";
}

}  // namespace
}  // namespace bf
