// The implicit integrator: its Newton matrix against finite differences of the forces,
// definiteness under compression, the CG solve, a cantilever's static deflection, energy,
// momentum, constraints, stiff materials at frame-size steps, determinism.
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

namespace bf {
namespace {

Material damped(double E, double nu, double phi, double psi, double rho = 1000.0) {
  return materialFromYoung(rho, E, nu, phi, psi);
}

using test::bodyWith;

using test::implicitWorld;
using test::Cantilever;
using test::settleCantilever;

// One mesh of two bodies: `a`, then `b` moved by `offset` (its nodes and elements after a's).
TetMesh joined(TetMesh a, const TetMesh& b, const Vec3& offset) {
  const auto n0 = static_cast<std::int32_t>(a.nodeCount());
  a.nodes.conservativeResize(3, n0 + b.nodeCount());
  for (int i = 0; i < b.nodeCount(); ++i) a.nodes.col(n0 + i) = b.nodes.col(i) + offset;
  for (Tet t : b.tets) {
    for (std::int32_t& v : t) v += n0;
    a.tets.push_back(t);
  }
  return a;
}

Points applyOperator(const detail::ImplicitSolver& s, const FemBody& b, const Points& u) {
  Points y(3, u.cols());
  s.apply(b, u.data(), y.data());
  return y;
}

TEST(Implicit, NewtonMatrixTimesVectorMatchesForceDifferences) {
  // Stretched in every direction: every principal stress is tensile, so the definite
  // tangent is the exact one and must match the force differences.
  const Material mat = damped(1e6, 0.3, 5.0, 20.0);
  FemBody b(test::irregularBox(Vec3(0.1, 0.12, 0.08), {3, 3, 2}, 0.3, 3), bodyWith(mat));
  const Points rest = b.nodes().positions;
  Mat3 A;
  A << 1.10, 0.02, 0.01, -0.01, 1.06, 0.02, 0.015, -0.02, 1.08;
  b.positions() = A * rest;
  const double h = 1.0 / 60.0;
  detail::ImplicitSolver s;
  s.prepare(b, h, ForceContext{}, {});
  for (unsigned trial = 0; trial < 3; ++trial) {
    const Points u = test::randomField(b.nodeCount(), 10 + trial);
    const Points matrixFree = applyOperator(s, b, u) - u * b.nodes().mass.asDiagonal();
    const Points fd = test::finiteDifferenceOperator(b, h, u, 1e-7);
    EXPECT_LT((matrixFree - fd).norm(), 1e-6 * fd.norm()) << "trial " << trial;
  }
  // The diagonal blocks used by the preconditioner are those of the operator.
  for (int node : {0, b.nodeCount() / 2, b.nodeCount() - 1}) {
    Mat3 col;
    for (int a = 0; a < 3; ++a) {
      Points e = Points::Zero(3, b.nodeCount());
      e(a, node) = 1.0;
      col.col(a) = applyOperator(s, b, e).col(node);
    }
    EXPECT_LT((col - s.diagonalBlock(node)).norm(), 1e-12 * col.norm()) << "node " << node;
  }
}

// The preconditioner's AVX2 rows do the scalar rows' operations lane by lane: the same bits,
// with and without the coarse correction, on fixed nodes, and up to the last node (which the
// kernel leaves to the scalar loop: its block's last load would read past the array).
TEST(Implicit, PreconditionerRowsAreTheSameBitsWithAndWithoutAvx2) {
  constexpr std::size_t n = 37, aggregates = 5;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Mat3> diagInv(n);
  std::vector<Vec3> coarseD(n);
  std::vector<std::int32_t> aggregate(n);
  std::vector<std::uint8_t> fixed(n);
  std::vector<double> r(3 * n), y(6 * aggregates);
  for (std::size_t i = 0; i < n; ++i) {
    for (int k = 0; k < 9; ++k) diagInv[i](k % 3, k / 3) = u(rng) * std::pow(10.0, 3.0 * u(rng));
    coarseD[i] = Vec3(u(rng), u(rng), u(rng));
    aggregate[i] = static_cast<std::int32_t>(rng() % aggregates);
    fixed[i] = rng() % 5 == 0 ? 1 : 0;
  }
  for (double& v : r) v = u(rng) * std::pow(10.0, 2.0 * u(rng));
  for (double& v : y) v = u(rng);
  for (const double* coarse : {static_cast<const double*>(nullptr), static_cast<const double*>(y.data())}) {
    std::vector<double> plain(3 * n, -7.0), vector(3 * n, -7.0);
    ASSERT_TRUE(detail::preconditionRows(false, diagInv.data(), r.data(), coarseD.data(), aggregate.data(), fixed.data(),
                                         coarse, plain.data(), 0, n, n));
    // Two ranges, as two threads split the rows.
    if (!detail::preconditionRows(true, diagInv.data(), r.data(), coarseD.data(), aggregate.data(), fixed.data(), coarse,
                                  vector.data(), 0, 20, n))
      GTEST_SKIP() << "no AVX2 on this CPU";
    detail::preconditionRows(true, diagInv.data(), r.data(), coarseD.data(), aggregate.data(), fixed.data(), coarse,
                             vector.data(), 20, n, n);
    EXPECT_EQ(std::memcmp(plain.data(), vector.data(), plain.size() * sizeof(double)), 0);
    // Not a trivial agreement: the rows differ from plain Jacobi where the coarse part acts.
    if (coarse != nullptr) {
      std::vector<double> jacobi(3 * n);
      detail::preconditionRows(false, diagInv.data(), r.data(), coarseD.data(), aggregate.data(), fixed.data(), nullptr,
                               jacobi.data(), 0, n, n);
      EXPECT_NE(std::memcmp(plain.data(), jacobi.data(), plain.size() * sizeof(double)), 0);
    }
  }
}

// The restriction y = Z^T r in AVX2 does the scalar loop's additions lane by lane: the same
// bits, over aggregates of several sizes (one empty) in two ranges, as two threads split them.
TEST(Implicit, CoarseRestrictionIsTheSameBitsWithAndWithoutAvx2) {
  constexpr std::size_t n = 41, aggregates = 6;
  std::mt19937 rng(13);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Vec3> coarseD(n);
  std::vector<double> r(3 * n);
  for (std::size_t i = 0; i < n; ++i) coarseD[i] = Vec3(u(rng), u(rng), u(rng));
  for (double& v : r) v = u(rng) * std::pow(10.0, 3.0 * u(rng));
  // Free nodes listed per aggregate, ascending (as prepareCoarse lists them); aggregate 3 empty.
  std::vector<std::int32_t> list, begin{0};
  for (std::size_t g = 0; g < aggregates; ++g) {
    for (std::size_t i = 0; i < n; ++i)
      if (g != 3 && (i * 7 + g) % aggregates == 0 && (rng() % 4 != 0 || i + 1 == n)) list.push_back(static_cast<std::int32_t>(i));
    begin.push_back(static_cast<std::int32_t>(list.size()));
  }
  std::vector<double> plain(6 * aggregates, -7.0), vector(6 * aggregates, -7.0);
  ASSERT_TRUE(detail::restrictRows(false, r.data(), coarseD.data(), list.data(), begin.data(), plain.data(), 0, aggregates, n));
  if (!detail::restrictRows(true, r.data(), coarseD.data(), list.data(), begin.data(), vector.data(), 0, 2, n))
    GTEST_SKIP() << "no AVX2 on this CPU";
  detail::restrictRows(true, r.data(), coarseD.data(), list.data(), begin.data(), vector.data(), 2, aggregates, n);
  EXPECT_EQ(std::memcmp(plain.data(), vector.data(), plain.size() * sizeof(double)), 0);
  // The sums themselves: aggregate 0's translation part is the sum of its nodes' r.
  Vec3 sum = Vec3::Zero(), moment = Vec3::Zero();
  for (std::int32_t k = begin[0]; k < begin[1]; ++k) {
    const Vec3 ri(r[3 * static_cast<std::size_t>(list[static_cast<std::size_t>(k)])], r[3 * static_cast<std::size_t>(list[static_cast<std::size_t>(k)]) + 1],
                  r[3 * static_cast<std::size_t>(list[static_cast<std::size_t>(k)]) + 2]);
    sum += ri;
    moment += coarseD[static_cast<std::size_t>(list[static_cast<std::size_t>(k)])].cross(ri);
  }
  for (int c = 0; c < 3; ++c) {
    EXPECT_NEAR(plain[static_cast<std::size_t>(c)], sum[c], 1e-12 * (1.0 + std::abs(sum[c])) * 1e3);
    EXPECT_NEAR(plain[static_cast<std::size_t>(3 + c)], moment[c], 1e-12 * (1.0 + std::abs(moment[c])) * 1e3);
  }
  for (int c = 0; c < 6; ++c) EXPECT_EQ(plain[18 + static_cast<std::size_t>(c)], 0.0);  // the empty aggregate
}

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

TEST(Implicit, ProjectedStiffnessStaysDefiniteUnderCompression) {
  // Compressed 30 % along y (no lateral strain): every principal stress is compressive. Along
  // an infinitesimal rigid rotation u = w x the material term of the true tangent vanishes
  // (dE = 0) and only the geometric term tr(dF^T dF S) < 0 is left: negative curvature that
  // would break CG. The projected matrix is non-negative along every direction.
  const Material mat = damped(1e6, 0.3, 0.0, 0.0);
  FemBody b(test::irregularBox(Vec3(0.1, 0.1, 0.1), {3, 3, 3}, 0.3, 4), bodyWith(mat));
  b.positions() = Mat3(Vec3(1.0, 0.7, 1.0).asDiagonal()) * b.nodes().positions;
  const double h = 1.0 / 60.0;
  detail::ImplicitSolver s;
  s.prepare(b, h, ForceContext{}, {});
  auto projected = [&](const Points& u) {
    return u.cwiseProduct(applyOperator(s, b, u) - u * b.nodes().mass.asDiagonal()).sum();
  };
  for (unsigned trial = 0; trial < 20; ++trial) {
    const Points u = test::randomField(b.nodeCount(), 100 + trial);
    EXPECT_GE(projected(u), 0.0) << "trial " << trial;
  }
  const Vec3 w(0.3, -0.5, 0.8);
  Points rot(3, b.nodeCount());
  for (int i = 0; i < b.nodeCount(); ++i) rot.col(i) = w.cross(Vec3(b.nodes().positions.col(i)));
  const double exact = rot.cwiseProduct(test::finiteDifferenceOperator(b, h, rot, 1e-7)).sum();
  EXPECT_LT(exact, 0.0);
  EXPECT_GE(projected(rot), -1e-9 * std::abs(exact));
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

// A stretched, damped 1,296-tet box on the ground with its left end clamped: every term of
// the Newton matrix (elements, ground, constrained nodes), several aggregates, and enough
// elements for the threaded loops.
struct ClampedBox {
  explicit ClampedBox(const Material& mat)
      : body(test::irregularBox(Vec3(0.8, 0.1, 0.1), {24, 3, 3}, 0.3, 9), bodyWith(mat)) {
    Mat3 A;
    A << 1.05, 0.02, -0.01, -0.01, 0.97, 0.02, 0.015, -0.02, 1.03;
    body.positions() = A * body.nodes().positions;
    ground.enabled = true;
    ground.height = body.nodes().positions.row(1).minCoeff() + 0.01;
    driven.assign(static_cast<std::size_t>(body.nodeCount()), 0);
    for (int i = 0; i < body.nodeCount(); ++i)
      driven[static_cast<std::size_t>(i)] = body.nodes().positions(0, i) < -0.39 ? 1 : 0;
  }
  FemBody body;
  GroundDef ground;
  std::vector<std::uint8_t> driven;
};

// Adapter springs of every kind on a ClampedBox: on one node, between the corners of one
// element (both go into the assembled blocks) and between nodes that share no element (a list
// apply() adds on its own); symmetric pairs, so the matrix stays symmetric.
void addExternalSprings(FemBody& b) {
  const Tet t = b.rest().tets[b.elementCount() / 3];
  const int far = b.nodeCount() - 1;
  ASSERT_GT((b.nodes().positions.col(far) - b.nodes().positions.col(t[0])).norm(), 0.3);
  Mat3 k;
  k << 40.0, 3.0, -2.0, 3.0, 25.0, 1.0, -2.0, 1.0, 30.0;
  const Mat3 c = 0.1 * k;
  std::vector<ExternalJacobianBlock>& ext = b.externalJacobian();
  ext.push_back({t[1], t[1], k, c});
  for (const auto& [i, j] : {std::pair<int, int>{t[0], t[2]}, std::pair<int, int>{t[0], far}}) {
    ext.push_back({i, i, k, c});
    ext.push_back({i, j, -k, -c});
    ext.push_back({j, i, -k, -c});
    ext.push_back({j, j, k, c});
  }
}

TEST(Implicit, AssembledMatrixIsTheMatrixFreeOperator) {
  // The block matrix prepare() assembles times a vector equals the element-by-element product
  // (to round-off), with every term: damping, ground, clamped nodes, elements under the
  // inversion guard (one node pushed through its opposite face), undamped and damped, and the
  // corotational element; on one thread and with its rows on two (the same bits).
  for (int variant = 0; variant < 4; ++variant) {
    const bool corot = variant >= 2, dampedBody = variant % 2 == 1;
    Material mat = damped(1e6, 0.3, dampedBody ? 5.0 : 0.0, dampedBody ? 20.0 : 0.0);
    if (corot) mat.model = ElementModel::Corotational;
    ClampedBox box(mat);
    FemBody& b = box.body;
    const Tet t = b.rest().tets[b.elementCount() / 2];
    const Vec3 face = (b.nodes().positions.col(t[1]) + b.nodes().positions.col(t[2]) + b.nodes().positions.col(t[3])) / 3.0;
    b.positions().col(t[0]) += 1.5 * (face - Vec3(b.nodes().positions.col(t[0])));
    ForceContext ctx;
    ctx.ground = &box.ground;
    if (!corot) {
      b.computeForces(ctx);
      EXPECT_GT(b.guardedLastEvaluation(), 0) << "no element under the guard";
    }
    addExternalSprings(b);
    detail::ImplicitSolver s;
    s.prepare(b, 1.0 / 60.0, ctx, box.driven);
    EXPECT_GT(s.assembledBlocks(), static_cast<std::size_t>(b.nodeCount()));
    const Points u = test::randomField(b.nodeCount(), 40 + static_cast<unsigned>(variant));
    Points assembled(3, b.nodeCount()), matrixFree(3, b.nodeCount());
    s.apply(b, u.data(), assembled.data());
    s.applyMatrixFree(b, u.data(), matrixFree.data());
    EXPECT_LT((assembled - matrixFree).norm(), 1e-12 * matrixFree.norm()) << "variant " << variant;
    ctx.threads = 2;
    detail::ImplicitSolver two;
    two.prepare(b, 1.0 / 60.0, ctx, box.driven);
    Points rows(3, b.nodeCount());
    two.apply(b, u.data(), rows.data());
    EXPECT_EQ(std::memcmp(rows.data(), assembled.data(), sizeof(double) * static_cast<std::size_t>(rows.size())), 0)
        << "variant " << variant;
  }
}

TEST(Implicit, CoarseMatrixIsTheGalerkinProductOfTheOperator) {
  // The assembled Z^T A Z equals Z^T (A Z) column by column through the operator, for a
  // stretched, damped, partly clamped body on the ground with adapter springs (every term of
  // A), with several aggregates, and for the corotational element.
  for (bool corot : {false, true}) {
    Material mat = damped(1e6, 0.3, 5.0, 20.0);
    if (corot) mat.model = ElementModel::Corotational;
    ClampedBox box(mat);
    FemBody& b = box.body;
    addExternalSprings(b);
    ForceContext ctx;
    ctx.ground = &box.ground;
    detail::ImplicitSolver s;
    s.forceCoarse();
    s.prepare(b, 1.0 / 60.0, ctx, box.driven);
    ASSERT_TRUE(s.coarseActive());
    ASSERT_GT(s.aggregateCount(), 4);
    const Eigen::Index dim = s.coarseDimension();
    ASSERT_EQ(dim, 6 * s.aggregateCount());
    const Eigen::MatrixXd coarse = s.coarseMatrix();
    Points zj(3, b.nodeCount()), zk(3, b.nodeCount()), az(3, b.nodeCount());
    double worst = 0.0;
    for (Eigen::Index j = 0; j < dim; j += 5) {
      s.coarseColumn(j, zj.data());
      if (zj.isZero(0.0)) continue;  // an inactive motion (clamped aggregate)
      s.apply(b, zj.data(), az.data());
      for (Eigen::Index k = 0; k < dim; ++k) {
        s.coarseColumn(k, zk.data());
        const double exact = zk.cwiseProduct(az).sum();
        worst = std::max(worst, std::abs(exact - coarse(k, j)) /
                                    std::sqrt(coarse(j, j) * std::max(coarse(k, k), 1e-300)));
      }
    }
    EXPECT_LT(worst, 1e-10) << (corot ? "corotational" : "stvk");
  }
}

TEST(Implicit, CoarseSpaceAndSolveAreBitIdenticalOnTwoAndThreeThreads) {
  // The Galerkin matrix is assembled with each thread adding into its own aggregates' rows
  // (implicit_solver.cpp): the matrix, and so the preconditioner, must equal the one-thread
  // result bit for bit, with the ground and a clamp in the matrix too. So must a solve, with
  // the vector loops split as well (on a body this small they stay on one thread unless
  // told otherwise: setVectorRowsPerThread).
  ClampedBox box(damped(1e6, 0.3, 5.0, 20.0));
  FemBody& b = box.body;
  ASSERT_TRUE(detail::runParallel(2, static_cast<std::size_t>(b.elementCount())));
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Points r(3, b.nodeCount());
  for (Eigen::Index i = 0; i < r.size(); ++i) r.data()[i] = u(rng);
  auto run = [&](int threads, Eigen::MatrixXd& coarse, Points& z, Points& x, int& iterations) {
    ForceContext ctx;
    ctx.ground = &box.ground;
    ctx.threads = threads;
    detail::ImplicitSolver s;
    s.forceCoarse();
    s.setVectorRowsPerThread(1);
    s.prepare(b, 1.0 / 60.0, ctx, box.driven);
    ASSERT_TRUE(s.coarseActive());
    ASSERT_GT(s.aggregateCount(), 4);
    coarse = s.coarseMatrix();
    z.resize(3, b.nodeCount());
    s.applyPreconditioner(b, r.data(), z.data());
    x = Points::Zero(3, b.nodeCount());
    bool converged = false;
    double relative = 0.0;
    iterations = s.solve(b, r.data(), x.data(), 1e-8, 500, converged, relative);
    ASSERT_TRUE(converged);
  };
  Eigen::MatrixXd one, many;
  Points zOne, zMany, xOne, xMany;
  int itOne = 0, itMany = 0;
  run(1, one, zOne, xOne, itOne);
  ASSERT_GT(itOne, 5);
  for (int threads : {2, 3}) {
    run(threads, many, zMany, xMany, itMany);
    EXPECT_EQ(itMany, itOne) << threads << " threads";
    EXPECT_EQ(std::memcmp(xMany.data(), xOne.data(), sizeof(double) * static_cast<std::size_t>(xOne.size())), 0)
        << threads << " threads: solution";
    ASSERT_EQ(many.size(), one.size());
    EXPECT_EQ(std::memcmp(many.data(), one.data(), sizeof(double) * static_cast<std::size_t>(one.size())), 0)
        << threads << " threads: Galerkin matrix";
    EXPECT_EQ(std::memcmp(zMany.data(), zOne.data(), sizeof(double) * static_cast<std::size_t>(zOne.size())), 0)
        << threads << " threads: preconditioner";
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

TEST(Implicit, BlockedSolveIsTheSameOnOneTwoAndThreeThreadsAndMeetsItsTolerance) {
  // A large body's solve (ImplicitSolver::kBlockedSolveNodes; here from one node on) sums
  // its dot products per block of kDotBlockNodes nodes and runs each CG iteration in one
  // parallel region, rows cut at block boundaries: on one, two and three threads the same
  // iterations and solution bits, with the coarse space, adapter springs (some outside the
  // element pattern) and an eliminated rigid body, which add across rows after the product.
  // The solution meets the tolerance in the true residual, as the plain solve's does.
  ClampedBox box(damped(1e6, 0.3, 5.0, 20.0));
  FemBody& b = box.body;
  const double h = 1.0 / 60.0;
  addExternalSprings(b);
  addRigidLink(b, {3, 40, 41, static_cast<std::int32_t>(b.nodeCount()) - 2}, 2e4, h);
  ASSERT_GT(static_cast<std::size_t>(b.nodeCount()), 5 * detail::ImplicitSolver::kDotBlockNodes);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Points rhs(3, b.nodeCount());
  for (Eigen::Index i = 0; i < rhs.size(); ++i) rhs.data()[i] = u(rng);
  for (int i = 0; i < b.nodeCount(); ++i)
    if (box.driven[static_cast<std::size_t>(i)]) rhs.col(i).setZero();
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

// A slender beam, 0.5 m x 5 cm square (480 tets), E = 1e8 Pa, its end face at x = -0.25 m
// clamped: the bending modes are the slowest of the block-Jacobi preconditioned matrix.
FemBody& addClampedBeam(World& world) {
  BodyDef def = bodyWith(damped(1e8, 0.3, 0.0, 0.0));
  NodeConstraintDef clamp;
  clamp.regionMin = Vec3(-1, -1, -1);
  clamp.regionMax = Vec3(-0.25 + 1e-9, 1, 1);
  def.constraints.push_back(clamp);
  return world.addBody(makeBoxMesh(Vec3(0.5, 0.05, 0.05), {20, 2, 2}), def);
}

TEST(Implicit, KeptCoarseSpaceIsRebuiltWhenItNoLongerFits) {
  // coarse_reuse 3 on the clamped box: the Galerkin matrix of the first prepare() serves the
  // next two unchanged, bit for bit, even as the body deforms; the fourth use rebuilds it, and
  // so, at once, does a change of the constrained nodes, a rigid body linked to the body, or
  // a solve that takes half as many iterations again as the first one with the space.
  ClampedBox box(damped(1e6, 0.3, 5.0, 20.0));
  FemBody& b = box.body;
  ForceContext ctx;
  ctx.ground = &box.ground;
  const double h = 1.0 / 60.0;
  detail::ImplicitSolver s;
  s.forceCoarse();
  s.setCoarseReuse(3);
  const Points x0 = b.nodes().positions;
  auto deform = [&](double strain) {
    b.positions() = Mat3(Vec3(1.0 + strain, 1.0 - 0.3 * strain, 1.0).asDiagonal()) * x0;
  };
  s.prepare(b, h, ctx, box.driven);
  ASSERT_TRUE(s.coarseActive());
  EXPECT_EQ(s.coarseBuilds(), 1);
  const Eigen::MatrixXd built = s.coarseMatrix();
  auto same = [&built](const Eigen::MatrixXd& m) {
    return m.size() == built.size() &&
           std::memcmp(m.data(), built.data(), sizeof(double) * static_cast<std::size_t>(m.size())) == 0;
  };
  for (int use = 2; use <= 3; ++use) {
    deform(0.01 * use);
    s.prepare(b, h, ctx, box.driven);
    EXPECT_EQ(s.coarseBuilds(), 1) << "use " << use;
    EXPECT_TRUE(same(s.coarseMatrix())) << "use " << use;
  }
  s.prepare(b, h, ctx, box.driven);
  EXPECT_EQ(s.coarseBuilds(), 2) << "a fourth use";
  EXPECT_FALSE(same(s.coarseMatrix()));
  // Constraints: one more constrained node.
  std::vector<std::uint8_t> driven = box.driven;
  const auto freeNode = static_cast<std::size_t>(std::find(driven.begin(), driven.end(), 0) - driven.begin());
  driven[freeNode] = 1;
  s.prepare(b, h, ctx, driven);
  EXPECT_EQ(s.coarseBuilds(), 3) << "a new constraint";
  // The iteration check: 40 iterations with the new space, then 65 with it kept (not above
  // 40 + 40 / 2 + 5) keep it to its third use; the fourth rebuilds it. Then 40 with the new
  // one and 66 with it kept: rebuilt before its use limit.
  s.noteSolveIterations(40);
  s.prepare(b, h, ctx, driven);
  s.noteSolveIterations(65);
  s.prepare(b, h, ctx, driven);
  EXPECT_EQ(s.coarseBuilds(), 3) << "third use after 40 then 65 iterations";
  s.noteSolveIterations(40);
  s.prepare(b, h, ctx, driven);
  EXPECT_EQ(s.coarseBuilds(), 4) << "use limit";
  s.noteSolveIterations(40);
  s.prepare(b, h, ctx, driven);
  EXPECT_EQ(s.coarseBuilds(), 4);
  s.noteSolveIterations(66);
  s.prepare(b, h, ctx, driven);
  EXPECT_EQ(s.coarseBuilds(), 5) << "66 iterations against 40 first";
  // A rigid body linked to the body.
  ExternalRigidLink link;
  link.sInverse.setIdentity();
  link.nodes = {static_cast<std::int32_t>(b.nodeCount() - 1)};
  link.u.push_back(Eigen::Matrix<double, 3, 6>::Zero());
  b.externalRigidLinks().push_back(link);
  s.prepare(b, h, ctx, driven);
  EXPECT_EQ(s.coarseBuilds(), 6) << "a rigid body linked";
  b.externalRigidLinks().clear();
}

TEST(Implicit, KeptCoarseSpaceGivesTheSameMotionToTheTolerance) {
  // The clamped beam (addClampedBeam), 30 frames at 1/60 s, with the coarse space
  // rebuilt every Newton iteration and kept for up to 4. The preconditioner only steers CG:
  // both runs solve every step to cg_tolerance 1e-8, so they may differ by the solves'
  // errors only (the residual bound times the preconditioned condition number, at most a
  // few thousand for the tens of iterations these solves take: 1e-5 of the motion here),
  // and the clamped nodes do not move at all.
  auto run = [](int reuse, ImplicitStats& stats) {
    WorldDef wd = implicitWorld(1.0 / 60.0);
    wd.integrator.cgTolerance = 1e-8;
    wd.integrator.coarseReuse = reuse;
    World world(wd);
    FemBody& b = addClampedBeam(world);
    const Points x0 = b.nodes().positions;
    for (int f = 0; f < 30; ++f) world.step(1.0 / 60.0);
    stats = b.implicitStats();
    for (int i = 0; i < b.nodeCount(); ++i)
      if (x0(0, i) < -0.25 + 1e-9) {
        EXPECT_EQ(b.nodes().positions.col(i), x0.col(i)) << "clamped node " << i << ", reuse " << reuse;
      }
    return Points(b.nodes().positions - x0);
  };
  ImplicitStats every, kept;
  const Points uEvery = run(1, every), uKept = run(4, kept);
  EXPECT_EQ(every.cgUnconverged, 0);
  EXPECT_EQ(kept.cgUnconverged, 0);
  EXPECT_EQ(every.coarseBuilds, every.newtonIterations);
  EXPECT_LT(kept.coarseBuilds, every.newtonIterations / 2);  // kept for most iterations
  const double motion = uEvery.cwiseAbs().maxCoeff();
  ASSERT_GT(motion, 1e-4);  // the beam sags
  EXPECT_LT((uKept - uEvery).cwiseAbs().maxCoeff(), 1e-5 * motion);
}

TEST(Implicit, AggregatesDoNotSpanACrack) {
  // A bar cracked through its lower half at x = 0 (the nodes there split, the elements on the
  // right given the copies) is still one piece, joined above the crack. Every aggregate must
  // be connected through edges of its own elements: an aggregate that held both faces of the
  // crack would carry a rigid motion that opens it, far from a slow mode.
  TetMesh mesh = makeBoxMesh(Vec3(0.4, 0.2, 0.1), {16, 6, 2});
  const int n0 = mesh.nodeCount();
  std::vector<int> copy(static_cast<std::size_t>(n0), -1);
  int copies = 0;
  for (int i = 0; i < n0; ++i)
    if (std::abs(mesh.nodes(0, i)) < 1e-9 && mesh.nodes(1, i) < 0.01) copy[static_cast<std::size_t>(i)] = n0 + copies++;
  Points nodes(3, n0 + copies);
  nodes.leftCols(n0) = mesh.nodes;
  for (int i = 0; i < n0; ++i)
    if (copy[static_cast<std::size_t>(i)] >= 0) nodes.col(copy[static_cast<std::size_t>(i)]) = mesh.nodes.col(i);
  mesh.nodes = nodes;
  for (Tet& t : mesh.tets) {
    double cx = 0.0;
    for (int c = 0; c < 4; ++c) cx += mesh.nodes(0, t[c]) / 4.0;
    if (cx > 0.0)
      for (int c = 0; c < 4; ++c)
        if (copy[static_cast<std::size_t>(t[c])] >= 0) t[c] = copy[static_cast<std::size_t>(t[c])];
  }
  FemBody b(mesh, bodyWith(damped(1e6, 0.3, 0.0, 0.0)));
  ASSERT_EQ(b.pieceCount(), 1);
  detail::ImplicitSolver s;
  s.forceCoarse();
  s.prepare(b, 1.0 / 60.0, ForceContext{}, {});
  ASSERT_TRUE(s.coarseActive());
  const int n = b.nodeCount();
  Points z(3, n);
  bool crackSplitsACell = false;
  for (int g = 0; g < s.aggregateCount(); ++g) {
    s.coarseColumn(6 * g, z.data());  // the aggregate's x translation: 1 on its nodes
    std::vector<int> root(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i) root[static_cast<std::size_t>(i)] = i;
    auto find = [&](int i) {
      while (root[static_cast<std::size_t>(i)] != i) i = root[static_cast<std::size_t>(i)];
      return i;
    };
    auto in = [&](int i) { return z(0, i) != 0.0; };
    for (const Tet& t : b.rest().tets)
      for (int a = 0; a < 4; ++a)
        for (int c = a + 1; c < 4; ++c)
          if (in(t[a]) && in(t[c])) root[static_cast<std::size_t>(find(t[a]))] = find(t[c]);
    int parts = 0, members = 0;
    for (int i = 0; i < n; ++i)
      if (in(i)) {
        ++members;
        if (find(i) == i) ++parts;
      }
    ASSERT_GT(members, 0) << g;
    EXPECT_EQ(parts, 1) << "aggregate " << g << " has " << members << " nodes";
    for (int i = 0; i < n0; ++i)  // an aggregate holding split nodes on one face only
      if (in(i) && copy[static_cast<std::size_t>(i)] >= 0 && !in(copy[static_cast<std::size_t>(i)]))
        crackSplitsACell = true;
  }
  EXPECT_TRUE(crackSplitsACell);  // the test reaches the case it is about
}

// The nodes of each coarse aggregate (its x-translation column), and whether they are
// connected through edges of elements whose both ends are in it.
std::vector<int> aggregateNodes(const detail::ImplicitSolver& s, const FemBody& b, int g, bool& connected) {
  const int n = b.nodeCount();
  Points z(3, n);
  s.coarseColumn(6 * g, z.data());
  std::vector<int> members, root(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) root[static_cast<std::size_t>(i)] = i;
  const auto find = [&](int i) {
    while (root[static_cast<std::size_t>(i)] != i) i = root[static_cast<std::size_t>(i)];
    return i;
  };
  const auto in = [&](int i) { return z(0, i) != 0.0; };
  for (const Tet& t : b.rest().tets)
    for (int a = 0; a < 4; ++a)
      for (int c = a + 1; c < 4; ++c)
        if (in(t[a]) && in(t[c])) root[static_cast<std::size_t>(find(t[a]))] = find(t[c]);
  int parts = 0;
  for (int i = 0; i < n; ++i)
    if (in(i)) {
      members.push_back(i);
      if (find(i) == i) ++parts;
    }
  connected = parts == 1;
  return members;
}

// A block cut up by random splits (many cracks, some nodes left alone in their cell on their
// side): no aggregate is a lone node, and each is still connected through its own elements
// (on one side of every crack).
TEST(Implicit, ANodeAloneInItsCellJoinsANeighbouringAggregate) {
  FemBody b(test::irregularBox(Vec3(0.3, 0.1, 0.3), {9, 3, 9}, 0.2, 21), bodyWith(damped(1e6, 0.3, 0.0, 0.0)));
  std::mt19937 rng(22);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int splits = 0;
  for (int tried = 0; tried < 4000 && splits < 300; ++tried)
    splits += b.splitNode(std::uniform_int_distribution<int>(0, b.nodeCount() - 1)(rng), Vec3(u(rng), u(rng), u(rng))) ? 1 : 0;
  ASSERT_EQ(splits, 300);
  detail::ImplicitSolver s;
  s.forceCoarse();
  s.prepare(b, 1.0 / 60.0, ForceContext{}, {});
  ASSERT_TRUE(s.coarseActive());
  std::size_t smallest = static_cast<std::size_t>(b.nodeCount());
  for (int g = 0; g < s.aggregateCount(); ++g) {
    bool connected = false;
    const std::vector<int> members = aggregateNodes(s, b, g, connected);
    smallest = std::min(smallest, members.size());
    EXPECT_TRUE(connected) << "aggregate " << g << " of " << members.size() << " nodes";
  }
  EXPECT_GE(smallest, 2u);
}

// A bar whose nodes are numbered at random: its aggregates (slices along it) are numbered
// along it, so the coarse matrix couples each only with the next and the one before (a block
// tridiagonal envelope) whatever the node order.
TEST(Implicit, AggregatesOfABarAreNumberedAlongItWhateverTheNodeOrder) {
  TetMesh mesh = makeBoxMesh(Vec3(1.2, 0.05, 0.05), {48, 2, 2});
  const int n = mesh.nodeCount();
  std::vector<int> perm(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) perm[static_cast<std::size_t>(i)] = i;
  std::shuffle(perm.begin(), perm.end(), std::mt19937(23));
  Points nodes(3, n);
  for (int i = 0; i < n; ++i) nodes.col(perm[static_cast<std::size_t>(i)]) = mesh.nodes.col(i);
  mesh.nodes = nodes;
  for (Tet& t : mesh.tets)
    for (auto& v : t) v = perm[static_cast<std::size_t>(v)];
  FemBody b(mesh, bodyWith(damped(1e6, 0.3, 0.0, 0.0)));
  detail::ImplicitSolver s;
  s.forceCoarse();
  s.prepare(b, 1.0 / 60.0, ForceContext{}, {});
  ASSERT_TRUE(s.coarseActive());
  const int g = s.aggregateCount();
  ASSERT_GE(g, 6);
  const Eigen::MatrixXd c = s.coarseMatrix();
  int coupled = 0;
  for (int i = 0; i < g; ++i)
    for (int j = 0; j < i; ++j) {
      if (c.block(6 * i, 6 * j, 6, 6).isZero(0.0)) continue;
      ++coupled;
      EXPECT_EQ(i - j, 1) << "aggregates " << i << " and " << j;
    }
  EXPECT_EQ(coupled, g - 1);  // a chain: every slice touches the next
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

// Lagged element blocks (IntegratorDef::stiffnessReuse).
TEST(Implicit, ElementBlocksAreReusedForABodyInTranslationAndNotForARotatingOne) {
  // Free fall without contact translates every element: F stays the identity, so after the
  // first Newton matrix every element puts its blocks again. Spinning at 2 rad/s, F turns by
  // 2 h = 0.033 rad a step, far beyond 1e-4: every element is computed every step. With
  // stiffnessReuse 0 none is ever reused.
  constexpr int kSteps = 5;
  for (const double spin : {0.0, 2.0}) {
    for (const double reuse : {1e-4, 0.0}) {
      WorldDef wd = implicitWorld(1.0 / 60.0);
      wd.integrator.stiffnessReuse = reuse;
      World world(wd);
      BodyDef def = bodyWith(damped(1e6, 0.3, 0.0, 10.0));
      def.angularVelocity = Vec3(0.0, 0.0, spin);
      FemBody& b = world.addBody(test::irregularBox(Vec3(0.2, 0.1, 0.1), {4, 2, 2}, 0.25, 3), def);
      for (int s = 0; s < kSteps; ++s) world.step(1.0 / 60.0);
      const ImplicitStats& st = b.implicitStats();
      const long ne = b.elementCount();
      ASSERT_EQ(st.newtonIterations, kSteps);
      EXPECT_EQ(st.elementBlocks + st.elementBlocksReused, kSteps * ne) << "spin " << spin << " reuse " << reuse;
      const long expectedReused = reuse > 0.0 && spin == 0.0 ? (kSteps - 1) * ne : 0;
      EXPECT_EQ(st.elementBlocksReused, expectedReused) << "spin " << spin << " reuse " << reuse;
    }
  }
}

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

TEST(Implicit, ABodyThatStopsTurningReusesItsBlocksAgain) {
  // A turning body is assembled as without reuse and looked at only every eighth matrix
  // (kLagProbeEvery): put back at rest, within that many steps and two more it puts every
  // element's kept blocks again.
  WorldDef wd = implicitWorld(1.0 / 60.0);
  wd.gravity = Vec3::Zero();
  World world(wd);
  BodyDef def = bodyWith(damped(1e6, 0.3, 0.0, 10.0));
  def.angularVelocity = Vec3(0.0, 0.0, 2.0);
  FemBody& b = world.addBody(test::irregularBox(Vec3(0.2, 0.1, 0.1), {4, 2, 2}, 0.25, 3), def);
  for (int s = 0; s < 10; ++s) world.step(1.0 / 60.0);
  EXPECT_EQ(b.implicitStats().elementBlocksReused, 0);
  b.positions() = b.nodes().restPositions;  // at rest, unstrained: F stays the identity
  b.velocities().setZero();
  for (int s = 0; s < 10; ++s) world.step(1.0 / 60.0);
  const long before = b.implicitStats().elementBlocksReused;
  for (int s = 0; s < 10; ++s) world.step(1.0 / 60.0);
  EXPECT_EQ(b.implicitStats().elementBlocksReused - before, 10L * b.elementCount());
}

TEST(Implicit, ReusedElementBlocksLeaveTheStaticDeflectionUnchanged) {
  // A lagged Jacobian changes the Newton path, not its fixed point (the forces are exact): a
  // damped cantilever that sags and comes to rest in 300 steps of 1/60 s with reused blocks
  // ends where the quasi-static settle (four steps of 10 s) computed afresh puts it, to the
  // static solve's own residual (1e-4 of the weight per node, the tip to 1e-3 of itself), and
  // blocks were reused on the way.
  const Material mat = damped(1e8, 0.3, 0.0, 2e4);
  const test::Cantilever fresh = settleCantilever(0.5, 0.05, mat, 20, 2, 0.0);
  const test::Cantilever lagged = settleCantilever(0.5, 0.05, mat, 20, 2, 1e-4, 300, 1.0 / 60.0);
  EXPECT_EQ(fresh.reused, 0);
  EXPECT_GT(lagged.reused, 0);
  EXPECT_LT(lagged.maxResidualOverWeight, 1e-4);
  EXPECT_NEAR(lagged.tip, fresh.tip, 1e-3 * fresh.tip);
}

TEST(Implicit, ReusedElementBlocksFollowTheirElementsWhenAPieceLeaves) {
  // Two irregular boxes, the small one's elements first, so that taking it out moves every
  // element of the other to a new index. A world that reuses blocks and one that does not,
  // stepped alike from the same bent state (CG to 1e-10, so the two differ by the lag
  // alone): after the extraction the next step reuses every element's blocks and stays with
  // the fresh one to twice the largest change of F allowed (about the blocks' largest relative
  // error) times the step's velocity change. Blocks (or the F and S+ of the right-hand side's K v) left
  // at the old indices would belong to other elements, of other shapes and strains: an error
  // of per cents of the change at least.
  const TetMesh small = test::irregularBox(Vec3(0.05, 0.05, 0.05), {2, 2, 2}, 0.25, 5);
  const TetMesh big = test::irregularBox(Vec3(0.2, 0.1, 0.1), {6, 3, 3}, 0.25, 9);
  const auto n0 = static_cast<std::int32_t>(small.nodeCount());
  const TetMesh mesh = joined(small, big, Vec3(0.5, 0.0, 0.0));
  constexpr double kReuse = 1e-4;
  // Soft and heavily damped (relaxation time psi / E = 10 s): in a step of 1 ms F moves by
  // about 1e-6, so every element reuses its blocks, while the damping blocks h C outweigh the
  // mass 100 times, so that the blocks decide the step.
  constexpr double kStep = 1e-3;
  std::vector<std::unique_ptr<World>> worlds;
  std::vector<FemBody*> bodies;
  for (const double reuse : {kReuse, 0.0}) {
    WorldDef wd = implicitWorld(kStep);
    wd.gravity = Vec3::Zero();
    wd.integrator.cgTolerance = 1e-10;
    wd.integrator.stiffnessReuse = reuse;
    worlds.push_back(std::make_unique<World>(wd));
    FemBody& b = worlds.back()->addBody(mesh, bodyWith(damped(1e4, 0.3, 0.0, 1e5)));
    // A bend and a shear that differ from element to element (strains of a few per cent).
    for (int i = n0; i < b.nodeCount(); ++i) {
      const Vec3 p = b.nodes().restPositions.col(i) - Vec3(0.5, 0.0, 0.0);
      b.positions().col(i) += 0.2 * Vec3(p.y() * p.z(), p.x() * p.x(), p.x() * p.y());
    }
    bodies.push_back(&b);
  }
  for (std::size_t k = 0; k < 2; ++k) {
    worlds[k]->step(kStep);
    ASSERT_EQ(bodies[k]->pieceCount(), 2);
    bodies[k]->extractPieces({bodies[k]->pieceOf().front()});  // the small box
    ASSERT_EQ(bodies[k]->nodeCount(), big.nodeCount());
  }
  // The same state in both (the lag of the first step set aside), then one step each.
  bodies[0]->positions() = bodies[1]->nodes().positions;
  bodies[0]->velocities() = bodies[1]->nodes().velocities;
  const Points v0 = bodies[1]->nodes().velocities;
  const long reused0 = bodies[0]->implicitStats().elementBlocksReused;
  for (std::size_t k = 0; k < 2; ++k) worlds[k]->step(kStep);
  EXPECT_EQ(bodies[0]->implicitStats().elementBlocksReused - reused0, bodies[0]->elementCount());
  const double change = (bodies[1]->nodes().velocities - v0).norm();
  ASSERT_GT(change, 0.0);
  EXPECT_LT((bodies[0]->nodes().velocities - bodies[1]->nodes().velocities).norm(), 2 * kReuse * change);
}

TEST(Implicit, KeptRowsOfTheNewtonMatrixAreTheRowsAssembledAfresh) {
  // With reused blocks, a row whose elements all reuse theirs is kept from the last matrix
  // instead of summed again. The first matrix of a ClampedBox has adapter springs, the second
  // none, and one node has moved (its elements computed afresh): the kept matrix must be,
  // bit for bit, the one a fresh solver assembles, on one thread and on the owner split of two
  // (rows that hold a new block are summed again; rows that took a spring get back their sums
  // from before it).
  for (const int threads : {1, 2}) {
    ClampedBox box(damped(1e6, 0.3, 5.0, 20.0));
    FemBody& b = box.body;
    ForceContext ctx;
    ctx.ground = &box.ground;
    ctx.threads = threads;
    b.computeForces(ctx);  // on two threads this makes the body's owner plan, which prepare() uses
    detail::ImplicitSolver kept;
    kept.setStiffnessReuse(1e-4);
    addExternalSprings(b);
    kept.prepare(b, 1.0 / 60.0, ctx, box.driven);
    b.externalJacobian().clear();
    const int moved = b.nodeCount() / 2;
    b.positions()(1, moved) += 1e-3;  // a strain of about 3 % in its elements
    kept.prepare(b, 1.0 / 60.0, ctx, box.driven);
    // Summed again: the rows of the nodes that share an element with the moved one, no more
    // (the spring rows get back their sums from before the springs).
    std::vector<std::uint8_t> near(static_cast<std::size_t>(b.nodeCount()), 0);
    for (const Tet& t : b.rest().tets)
      if (std::find(t.begin(), t.end(), moved) != t.end())
        for (const std::int32_t v : t) near[static_cast<std::size_t>(v)] = 1;
    const auto summed = static_cast<std::size_t>(std::count(near.begin(), near.end(), std::uint8_t{1}));
    ASSERT_GT(summed, 4u);
    EXPECT_EQ(kept.keptRows(), static_cast<std::size_t>(b.nodeCount()) - summed) << "threads " << threads;
    detail::ImplicitSolver fresh;
    fresh.prepare(b, 1.0 / 60.0, ctx, box.driven);
    const Points u = test::randomField(b.nodeCount(), 77);
    Points a(3, b.nodeCount()), f(3, b.nodeCount());
    kept.apply(b, u.data(), a.data());
    fresh.apply(b, u.data(), f.data());
    EXPECT_EQ(std::memcmp(a.data(), f.data(), sizeof(double) * static_cast<std::size_t>(a.size())), 0)
        << "threads " << threads << ": largest difference " << (a - f).cwiseAbs().maxCoeff();
    // Reuse turned off for one matrix (made at another state) and on again back at this
    // state: nothing kept from before may be used, though every F is again what it was.
    addExternalSprings(b);
    kept.prepare(b, 1.0 / 60.0, ctx, box.driven);
    b.positions()(1, moved) += 1e-3;
    kept.setStiffnessReuse(0.0);
    kept.prepare(b, 1.0 / 60.0, ctx, box.driven);
    b.positions()(1, moved) -= 1e-3;
    b.externalJacobian().clear();
    kept.setStiffnessReuse(1e-4);
    kept.prepare(b, 1.0 / 60.0, ctx, box.driven);
    kept.apply(b, u.data(), a.data());
    EXPECT_EQ(std::memcmp(a.data(), f.data(), sizeof(double) * static_cast<std::size_t>(a.size())), 0)
        << "threads " << threads << " after reuse off and on: largest difference " << (a - f).cwiseAbs().maxCoeff();
  }
}

TEST(Implicit, ClampedBeamSolvesNeedTensNotHundredsOfIterations) {
  // The bending modes of a clamped slender beam are the slowest of the block-Jacobi
  // preconditioned matrix (about 150 CG iterations per solve on this beam with rigid-body
  // modes only); the aggregates' piecewise rigid motions represent them.
  WorldDef wd = implicitWorld(1.0 / 60.0);
  World world(wd);
  FemBody& b = addClampedBeam(world);
  for (int f = 0; f < 30; ++f) world.step(1.0 / 60.0);
  const ImplicitStats& st = b.implicitStats();
  EXPECT_EQ(st.cgUnconverged, 0);
  EXPECT_LT(static_cast<double>(st.cgIterations) / static_cast<double>(st.newtonIterations), 50.0);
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
