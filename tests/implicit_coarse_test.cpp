// The implicit solver's coarse space and preconditioner (implicit_coarse.cpp): the kernels'
// AVX2 and plain bits, the Galerkin matrix, thread counts, a kept coarse space, and the
// aggregates (cracks, lone nodes, their numbering), and what they buy on a clamped beam.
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
using test::ClampedBox;
using test::addExternalSprings;
using test::damped;
using test::implicitWorld;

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
  // (implicit_coarse.cpp): the matrix, and so the preconditioner, must equal the one-thread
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

}  // namespace
}  // namespace bf
