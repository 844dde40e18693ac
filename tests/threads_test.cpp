// WorldDef::threads: the element loops on several threads give the same state, bit for bit,
// as on one (explicit, implicit, plastic, and with fracture changing the mesh), and a thread
// count below one is refused by name.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "bullet_fracture/error.h"
#include "bullet_fracture/world.h"
#include "implicit_solver.h"
#include "parallel.h"
#include "support/helpers.h"

namespace bf {
namespace {

struct Outcome {
  std::uint64_t hash = 0;
  long events = 0;
  int tets = 0;
  long cg = 0;
  long refused = 0;  // fracture splits refused (poor elements)
};

// The spinning, falling box (test::dropSpinningBox) of a damped St. Venant–Kirchhoff
// material, plastic or not; implicit with two Newton iterations (the second re-assembles at
// the iterate).
Outcome dropBox(int threads, IntegratorType type, bool plastic,
                ExplicitScheme scheme = defaultWorldDef().integrator.scheme) {
  Material m = materialFromYoung(1000.0, 2e5, 0.3, 0.0, 5.0);
  if (plastic) {
    m.yield = 1e-3;
    m.creep = 100.0;
  }
  const test::DropOutcome d = test::dropSpinningBox(m, threads, type, 2, scheme);
  EXPECT_TRUE(detail::runParallel(2, static_cast<std::size_t>(d.tets)));
  return {d.hash, 0, d.tets, d.cg};
}

TEST(Threads, ExplicitStepIsBitIdenticalOnTwoAndThreeThreads) {
  const Outcome one = dropBox(1, IntegratorType::Explicit, false);
  EXPECT_EQ(dropBox(2, IntegratorType::Explicit, false).hash, one.hash);
  EXPECT_EQ(dropBox(3, IntegratorType::Explicit, false).hash, one.hash);
}

TEST(Threads, PlasticExplicitStepIsBitIdenticalOnTwoThreads) {
  EXPECT_EQ(dropBox(2, IntegratorType::Explicit, true).hash,
            dropBox(1, IntegratorType::Explicit, true).hash);
}

TEST(Threads, ImplicitStepIsBitIdenticalOnTwoAndThreeThreads) {
  const Outcome one = dropBox(1, IntegratorType::Implicit, false);
  EXPECT_GT(one.cg, 0);
  const Outcome two = dropBox(2, IntegratorType::Implicit, false);
  EXPECT_EQ(two.hash, one.hash);
  EXPECT_EQ(two.cg, one.cg);
  EXPECT_EQ(dropBox(3, IntegratorType::Implicit, false).hash, one.hash);
}

// A box large enough for the blocked solve (ImplicitSolver::kBlockedSolveNodes nodes: its
// dot products in blocks, each CG iteration one parallel region), falling and spinning onto
// the ground, implicit: three 1 ms substeps on `threads` threads.
Outcome largeImplicitBox(int threads) {
  WorldDef wd = defaultWorldDef();
  wd.ground.enabled = true;
  wd.ground.height = -0.5;
  wd.threads = threads;
  wd.integrator.type = IntegratorType::Implicit;
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000.0, 1e6, 0.3, 0.0, 10.0);
  def.velocity = Vec3(0, -1, 0);
  def.angularVelocity = Vec3(0.5, 1, 0);
  def.sleep.enabled = false;
  World world(wd);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(1, 1, 1), {16, 16, 16}), def);
  EXPECT_GE(static_cast<std::size_t>(b.nodeCount()), detail::ImplicitSolver::kBlockedSolveNodes);
  for (int i = 0; i < 3; ++i) world.step(1e-3);
  return {test::nodeStateHash(b.nodes().positions, b.nodes().velocities), 0, b.elementCount(),
          b.implicitStats().cgIterations};
}

// ... the same state on one, two and three threads.
TEST(Threads, LargeImplicitBodyIsBitIdenticalOnTwoAndThreeThreads) {
  const Outcome one = largeImplicitBox(1);
  EXPECT_GT(one.cg, 3);
  for (int threads : {2, 3}) {
    const Outcome many = largeImplicitBox(threads);
    EXPECT_EQ(many.hash, one.hash) << threads << " threads";
    EXPECT_EQ(many.cg, one.cg) << threads << " threads";
  }
}

// A game may step a world from inside its own parallel region. Nested regions then get a team
// of one thread (OpenMP's default), which takes every part of a split itself: the same state,
// bit for bit, as a world stepped on one thread, explicit and implicit, and the blocked solve
// of a large body too (its barriers and its first thread's work within the one thread).
TEST(Threads, StepsInsideAnotherParallelRegionGiveTheSameBits) {
#ifdef _OPENMP
  ASSERT_LE(omp_get_max_active_levels(), 1) << "nested parallelism is on: the inner team would not shrink";
  for (IntegratorType type : {IntegratorType::Explicit, IntegratorType::Implicit}) {
    const Outcome one = dropBox(1, type, false);
    Outcome inner;
#pragma omp parallel num_threads(2)
    {
#pragma omp single
      inner = dropBox(3, type, false);
    }
    EXPECT_EQ(inner.hash, one.hash) << (type == IntegratorType::Implicit ? "implicit" : "explicit");
    EXPECT_EQ(inner.cg, one.cg);
  }
  const Outcome large = largeImplicitBox(1);
  Outcome largeInner;
#pragma omp parallel num_threads(2)
  {
#pragma omp single
    largeInner = largeImplicitBox(2);
  }
  EXPECT_EQ(largeInner.hash, large.hash) << "blocked solve";
  EXPECT_EQ(largeInner.cg, large.cg);
#else
  GTEST_SKIP() << "built without OpenMP";
#endif
}

// A breakable bar (1,536 tets) whose ends are driven apart: it cracks, so the loops run on a
// mesh whose node -> element lists fracture has rewritten.
Outcome pullBar(int threads, IntegratorType type) {
  WorldDef wd = defaultWorldDef();
  wd.gravity = Vec3::Zero();
  wd.threads = threads;
  wd.integrator.type = type;
  wd.integrator.implicitDt = 5e-4;
  World world(wd);
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000.0, 1e5, 0.25, 0.0, 5.0);
  def.material.toughness = 2.0;
  test::pullEndsApart(def, 0.1874, 0.4);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(0.4, 0.05, 0.05), {32, 4, 2}), def);
  for (int i = 0; i < 25; ++i) world.step(1e-3);
  return {test::nodeStateHash(b.nodes().positions, b.nodes().velocities),
          b.fractureStats().events, b.elementCount(), 0, b.fractureStats().rejected};
}

// The explicit loop's threads also filter the fracture pass's candidates, each over its share
// of the nodes: the same splits on every thread count.
TEST(Threads, FractureIsBitIdenticalOnTwoAndThreeThreads) {
  const Outcome one = pullBar(1, IntegratorType::Explicit);
  ASSERT_GT(one.events, 0) << "the bar must crack for this test to mean anything";
  for (int threads : {2, 3}) {
    const Outcome many = pullBar(threads, IntegratorType::Explicit);
    EXPECT_EQ(many.events, one.events) << threads;
    EXPECT_EQ(many.tets, one.tets) << threads;
    EXPECT_EQ(many.refused, one.refused) << threads;
    EXPECT_EQ(many.hash, one.hash) << threads;
  }
}

TEST(Threads, ImplicitFractureIsBitIdenticalOnTwoThreads) {
  const Outcome one = pullBar(1, IntegratorType::Implicit);
  ASSERT_GT(one.events, 0) << "the bar must crack for this test to mean anything";
  const Outcome two = pullBar(2, IntegratorType::Implicit);
  EXPECT_EQ(two.events, one.events);
  EXPECT_EQ(two.hash, one.hash);
}

// Velocity Verlet: the closing force and kick run in the threaded region, the opening kick and
// drift outside it.
TEST(Threads, VerletStepIsBitIdenticalOnTwoAndFourThreads) {
  auto run = [](int threads) {
    return dropBox(threads, IntegratorType::Explicit, false, ExplicitScheme::VelocityVerlet).hash;
  };
  const std::uint64_t one = run(1);
  EXPECT_EQ(run(2), one);
  EXPECT_EQ(run(4), one);
}

// The owner split: every node is owned by exactly one part, the one holding its first element;
// a corner is deferred exactly when an earlier part owns its node; every deferred corner is in
// the lists once, all of a node's in one part's run and in ascending element order there; the
// runs are even (each within the largest count of one node of an equal share); the same holds
// for the lists by writer, where a node's corners go to the part of its first deferring
// element; and the node tails' runs cover every node once, each with the part that adds it.
TEST(Threads, OwnerPlanOwnsEveryNodeOnceAndDefersInElementOrder) {
  const TetMesh mesh = test::irregularBox(Vec3(0.1, 0.1, 0.1), {6, 5, 7}, 0.2, 3);
  const auto nn = static_cast<std::size_t>(mesh.nodes.cols());
  for (int parts : {1, 2, 3, 5}) {
    detail::OwnerPlan plan;
    plan.build(parts, mesh.tets, nn, 0);
    ASSERT_TRUE(plan.current(parts, mesh.tets.size(), nn, 0));
    std::vector<int> owner(nn, -1);
    for (int k = 0; k < parts; ++k)
      for (std::size_t a = plan.ownedBegin[k]; a < plan.ownedBegin[k + 1]; ++a) {
        ASSERT_EQ(owner[plan.ownedNodes[a]], -1) << "node owned twice";
        owner[plan.ownedNodes[a]] = k;
      }
    std::vector<int> first(nn, -1);
    std::vector<std::size_t> deferredOf(nn, 0);
    std::size_t deferred = 0;
    for (int k = 0; k < parts; ++k)
      for (std::size_t e = plan.elementBegin[k]; e < plan.elementBegin[k + 1]; ++e)
        for (int c = 0; c < 4; ++c) {
          const auto v = static_cast<std::size_t>(mesh.tets[e][c]);
          if (first[v] < 0) first[v] = k;
          EXPECT_EQ((plan.deferMask[e] >> c) & 1u, owner[v] != k ? 1u : 0u);
          if (owner[v] != k) ++deferredOf[v], ++deferred;
        }
    for (std::size_t v = 0; v < nn; ++v) EXPECT_EQ(owner[v], first[v]);
    if (parts > 1) {
      EXPECT_GT(deferred, 0u);
    }
    // The span of each part where the loops test for deferred corners: whole batches of 8
    // from the part's start, every deferring element inside it, and no batch at either end
    // without one (outside it the plain scatter writes only the part's own nodes).
    for (int k = 0; k < parts; ++k) {
      const std::size_t b0 = plan.elementBegin[k], b1 = plan.elementBegin[k + 1];
      const std::size_t s0 = plan.splitBegin[k], s1 = plan.splitEnd[k];
      ASSERT_TRUE(b0 <= s0 && s0 <= s1 && s1 <= b1) << parts << " parts, part " << k;
      EXPECT_EQ((s0 - b0) % 8, 0u);
      EXPECT_TRUE((s1 - b0) % 8 == 0 || s1 == b1);
      for (std::size_t e = b0; e < b1; ++e) {
        if (e < s0 || e >= s1) {
          EXPECT_EQ(plan.deferMask[e], 0u) << "element " << e << " defers outside the span";
        }
      }
      if (s1 > s0) {
        const auto defers = [&](std::size_t e0, std::size_t e1) {
          for (std::size_t e = e0; e < std::min(e1, s1); ++e)
            if (plan.deferMask[e] != 0) return true;
          return false;
        };
        EXPECT_TRUE(defers(s0, s0 + 8)) << "the span's first batch defers nothing";
        EXPECT_TRUE(defers(s0 + (s1 - 1 - s0) / 8 * 8, s1)) << "the span's last batch defers nothing";
      }
    }
    EXPECT_EQ(plan.splitEnd[0], plan.splitBegin[0]) << "part 0 owns the nodes of all its elements";
    ASSERT_EQ(plan.deferBegin.back(), deferred);
    std::vector<int> run(nn, -1);
    std::vector<std::int32_t> lastSlot(nn, -1);
    std::vector<int> seen(4 * mesh.tets.size(), 0);
    const std::size_t most = *std::max_element(deferredOf.begin(), deferredOf.end());
    // The equal runs: every corner once, a node's in one run and in element order, each run's
    // size within one node's corners of its share (runBoundary) of all corners.
    const auto checkRuns = [&](const char* when) {
      std::fill(run.begin(), run.end(), -1);
      std::fill(lastSlot.begin(), lastSlot.end(), -1);
      std::fill(seen.begin(), seen.end(), 0);
      ASSERT_EQ(plan.deferBegin.back(), deferred) << when;
      for (int k = 0; k < parts; ++k) {
        const auto size = static_cast<double>(plan.deferBegin[k + 1] - plan.deferBegin[k]);
        const double share = (plan.runBoundary[k + 1] - plan.runBoundary[k]) * static_cast<double>(deferred);
        EXPECT_LE(std::abs(size - share), static_cast<double>(most) + 1.0) << when << ", " << parts << " parts, run " << k;
        for (std::size_t a = plan.deferBegin[k]; a < plan.deferBegin[k + 1]; ++a) {
          const auto v = static_cast<std::size_t>(plan.deferNode[a]);
          const auto slot = static_cast<std::size_t>(plan.deferSlot[a]);
          EXPECT_EQ(static_cast<std::size_t>(mesh.tets[slot / 4][slot % 4]), v);
          EXPECT_TRUE((plan.deferMask[slot / 4] >> (slot % 4)) & 1u);
          EXPECT_EQ(plan.deferIndex[slot], static_cast<std::int32_t>(a));
          EXPECT_EQ(seen[slot]++, 0) << when << ": a corner listed twice";
          if (run[v] < 0) run[v] = k;
          EXPECT_EQ(run[v], k) << when << ": a node's corners in two runs";
          EXPECT_LT(lastSlot[v], plan.deferSlot[a]) << when << ": a node's corners out of element order";
          lastSlot[v] = plan.deferSlot[a];
        }
      }
    };
    for (int k = 0; k <= parts; ++k) EXPECT_DOUBLE_EQ(plan.runBoundary[k], static_cast<double>(k) / parts);
    checkRuns("built");
    if (parts > 1) {
      // The last run's gathers took three times as long a corner as the others': its
      // boundary moves halfway towards the even time (its share from 1/P to (1/P + 1/(1 +
      // 3 (P - 1))) / 2), the element cuts stay (their clocks even), and the runs are whole
      // again. Two plans from the same cuts with the same boundaries: the same lists.
      const std::vector<std::size_t> cutsBefore = plan.elementBegin;
      for (int k = 0; k < parts; ++k) {
        const double corners = static_cast<double>(plan.deferBegin[k + 1] - plan.deferBegin[k]);
        plan.runClock[k].seconds = (k == parts - 1 ? 3.0 : 1.0) * corners;
        plan.clock[k].seconds = 1.0;
      }
      plan.timedRegions = detail::OwnerPlan::kRebalanceRegions;
      const double lastBefore = static_cast<double>(plan.deferBegin[parts] - plan.deferBegin[parts - 1]);
      ASSERT_TRUE(plan.rebalance(mesh.tets));
      EXPECT_EQ(plan.elementBegin, cutsBefore);
      const double P = parts, even = 1.0 / (1.0 + 3.0 * (P - 1.0));
      const double want = 0.5 * (lastBefore / static_cast<double>(deferred) + even);
      EXPECT_NEAR(1.0 - plan.runBoundary[parts - 1], want, 1.0 / static_cast<double>(deferred)) << parts << " parts";
      checkRuns("rebalanced");
      detail::OwnerPlan again;
      again.build(parts, mesh.tets, nn, 0);
      again.runBoundary = plan.runBoundary;
      again.cut(mesh.tets, plan.elementBegin);
      EXPECT_EQ(again.deferNode, plan.deferNode);
      EXPECT_EQ(again.deferSlot, plan.deferSlot);
    }
    // The same corners by writer: each node's in the list of the part of its first deferring
    // element, each corner once, in element order.
    ASSERT_EQ(plan.writerBegin.back(), deferred);
    std::vector<int> firstWriter(nn, -1);
    for (int k = 0; k < parts; ++k)
      for (std::size_t e = plan.elementBegin[k]; e < plan.elementBegin[k + 1]; ++e)
        for (int c = 0; c < 4; ++c)
          if (((plan.deferMask[e] >> c) & 1u) && firstWriter[mesh.tets[e][c]] < 0) firstWriter[mesh.tets[e][c]] = k;
    std::fill(lastSlot.begin(), lastSlot.end(), -1);
    std::fill(seen.begin(), seen.end(), 0);
    for (int k = 0; k < parts; ++k)
      for (std::size_t a = plan.writerBegin[k]; a < plan.writerBegin[k + 1]; ++a) {
        const auto v = static_cast<std::size_t>(plan.writerNode[a]);
        const auto slot = static_cast<std::size_t>(plan.writerSlot[a]);
        EXPECT_EQ(static_cast<std::size_t>(mesh.tets[slot / 4][slot % 4]), v);
        EXPECT_TRUE((plan.deferMask[slot / 4] >> (slot % 4)) & 1u);
        EXPECT_EQ(seen[slot]++, 0) << "a corner listed twice";
        EXPECT_EQ(firstWriter[v], k) << "a node's corners not with the part of its first deferring element";
        EXPECT_LT(lastSlot[v], plan.writerSlot[a]) << "a node's corners out of element order";
        lastSlot[v] = plan.writerSlot[a];
      }
    // The tails' runs: every node in exactly one part's runs, a node with deferred corners in
    // its writer's, any other in the part whose share of the node numbers holds it; each part's
    // runs non-empty and ascending.
    std::vector<int> tailOf(nn, -1);
    for (int k = 0; k < parts; ++k) {
      std::size_t last = 0;
      for (std::size_t a = plan.tailBegin[k]; a < plan.tailBegin[k + 1]; ++a) {
        const std::size_t r0 = plan.tailRuns[2 * a], r1 = plan.tailRuns[2 * a + 1];
        ASSERT_TRUE(r0 < r1 && r1 <= nn && r0 >= last) << parts << " parts, part " << k << ", run " << a;
        last = r1;
        for (std::size_t v = r0; v < r1; ++v) {
          EXPECT_EQ(tailOf[v], -1) << "node " << v << " in two runs";
          tailOf[v] = k;
        }
      }
    }
    for (std::size_t v = 0; v < nn; ++v) {
      int share = 0;
      while (v >= plan.ownedBegin[static_cast<std::size_t>(share) + 1]) ++share;
      EXPECT_EQ(tailOf[v], firstWriter[v] >= 0 ? firstWriter[v] : share) << "node " << v;
    }
  }
}

TEST(Threads, CountBelowOneIsRefusedByName) {
  WorldDef wd = defaultWorldDef();
  wd.threads = 0;
  try {
    World world(wd);
    FAIL() << "threads = 0 was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind("threads:", 0), 0u) << e.what();
  }
}

}  // namespace
}  // namespace bf
