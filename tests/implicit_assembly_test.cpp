// The implicit solver's Newton matrix (implicit_assembly.cpp): its product against finite
// differences of the forces and against the matrix-free operator, definiteness under
// compression, and the reuse of element blocks and whole rows computed at an earlier F.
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
using test::Cantilever;
using test::ClampedBox;
using test::addExternalSprings;
using test::damped;
using test::implicitWorld;
using test::joined;
using test::settleCantilever;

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

}  // namespace
}  // namespace bf
