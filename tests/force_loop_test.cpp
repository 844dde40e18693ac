// The hand-written force loop against the reference composition of element_kernels.h.
#include "force_loop.h"

#include <algorithm>
#include <cstring>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "bullet_fracture/fem_body.h"
#include "bullet_fracture/plasticity.h"
#include "support/helpers.h"

namespace bf {
namespace {

// Reference assembly: kernels only, one element at a time.
Points referenceForces(const FemBody& b, double g) {
  const Material& m = b.material();
  Points f = Points::Zero(3, b.nodeCount());
  const Points& x = b.nodes().positions;
  const Points& v = b.nodes().velocities;
  for (int e = 0; e < b.elementCount(); ++e) {
    const Tet& t = b.rest().tets[e];
    const Mat3& dmInv = b.rest().dmInv[e];
    const Mat3 F = kernels::edgeMatrix(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3])) * dmInv;
    const Mat3 Fdot = kernels::edgeMatrix(v.col(t[0]), v.col(t[1]), v.col(t[2]), v.col(t[3])) * dmInv;
    const Mat3 p = b.isPlastic() ? b.plasticStrain()[e] : Mat3::Zero();
    Mat3 fs = F.determinant() < g * g * g
                  ? (b.isPlastic() ? kernels::guardedPlasticStressProduct(F, p, m.lambda, m.mu, g)
                                   : kernels::guardedElasticStressProduct(F, m.lambda, m.mu, g))
                  : Mat3(F * kernels::elasticStress(kernels::greenStrain(F) - p, m.lambda, m.mu));
    fs += F * kernels::dampingStress(kernels::strainRate(F, Fdot), m.phi, m.psi);
    const Mat34 fe = kernels::nodalForces(Mat3::Identity(), fs, dmInv, b.rest().volume[e]);
    for (int k = 0; k < 4; ++k) f.col(t[k]) += fe.col(k);
  }
  return f;
}

// Nodes moved by up to 3 mm and given velocities up to 1 m/s per component: a strained,
// straining state with every element different.
void jiggle(FemBody& b, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < b.nodeCount(); ++i)
    for (int a = 0; a < 3; ++a) {
      b.positions()(a, i) += 0.003 * u(rng);
      b.velocities()(a, i) = u(rng);
    }
}

void checkAgainstReference(double psi, bool invertSome, bool plastic = false) {
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e6, 0.3, psi > 0 ? 5.0 : 0.0, psi);
  if (plastic) def.material.yield = 0.01;
  // 3x3x3 cells = 162 tets: not a multiple of the batch size, so the tail batch is exercised.
  FemBody b(test::irregularBox(Vec3(0.1, 0.1, 0.1), {3, 3, 3}, 0.3, 61), def);
  std::mt19937 rng(62);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  jiggle(b, rng);
  if (invertSome) b.positions().col(5) = b.positions().col(30) + Vec3(0.001, -0.002, 0.001);
  if (plastic) {
    ASSERT_TRUE(b.isPlastic());
    for (Mat3& p : b.plasticStrain()) {
      Mat3 a = Mat3::Zero();
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) a(r, c) = u(rng);
      const Mat3 sym = 0.5 * (a + a.transpose());
      p = 0.2 * (sym - sym.trace() / 3.0 * Mat3::Identity());
    }
  }
  ForceContext ctx;
  b.computeForces(ctx);
  const Points ref = referenceForces(b, ctx.guardSingularValue);
  const double scale = ref.cwiseAbs().maxCoeff();
  EXPECT_LT((b.nodes().forces - ref).cwiseAbs().maxCoeff(), 1e-12 * scale);
  if (invertSome) {
    EXPECT_GT(b.guardedLastEvaluation(), 0);
  }
}

TEST(ForceLoop, MatchesReferenceKernelsUndamped) { checkAgainstReference(0.0, false); }
TEST(ForceLoop, MatchesReferenceKernelsDamped) { checkAgainstReference(20.0, false); }
TEST(ForceLoop, MatchesReferenceKernelsThroughTheGuard) { checkAgainstReference(20.0, true); }
TEST(ForceLoop, MatchesReferenceKernelsWithPlasticStrain) { checkAgainstReference(20.0, false, true); }
TEST(ForceLoop, MatchesReferenceKernelsWithPlasticStrainThroughTheGuard) {
  checkAgainstReference(20.0, true, true);
}


// The owner split (parallel.h) gives the one-thread scatter's forces bit for bit wherever the
// cuts between its parts fall: the even cuts, skewed ones, an empty part, and the cuts that
// OwnerPlan::rebalance makes from (here invented) part timings, which move elements away from
// the slower part. Parts run on as many threads as OpenMP gives; the result does not depend
// on it either.
TEST(ForceLoop, OwnerSplitGivesTheSerialForcesWhereverTheCutsFall) {
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e6, 0.3, 5.0, 20.0);
  FemBody b(test::irregularBox(Vec3(0.1, 0.1, 0.1), {6, 5, 7}, 0.3, 71), def);
  std::mt19937 rng(72);
  jiggle(b, rng);
  const Material& m = b.material();
  const std::vector<Tet>& tets = b.rest().tets;
  const std::size_t ne = tets.size(), nn = static_cast<std::size_t>(b.nodeCount());
  detail::ForceLoopInput in{};
  in.tets = tets.data();
  in.dmInv = b.rest().dmInv.data();
  in.volume = b.rest().volume.data();
  in.x = b.nodes().positions.data();
  in.v = b.nodes().velocities.data();
  in.count = ne;
  in.lambda = m.lambda;
  in.mu = m.mu;
  in.phi = m.phi;
  in.psi = m.psi;
  in.guardSingularValue = ForceContext{}.guardSingularValue;
  Points serial = Points::Zero(3, b.nodeCount());
  detail::ForceLoopThreads one;
  detail::accumulateForces<true, false>(in, serial.data(), one);
  std::vector<double> deferred(16 * ne);
  in.deferred = deferred.data();
  // The node tail sees each node once, after its sum is finished (its deferred corners added):
  // what it copies out is the serial force too.
  Points tailSaw;
  std::vector<int> tailVisits;
  const auto owned = [&](const detail::OwnerPlan& plan) {
    Points f = Points::Constant(3, b.nodeCount(), 1e300);  // every entry must be written
    tailSaw = Points::Constant(3, b.nodeCount(), 1e300);
    tailVisits.assign(nn, 0);
    in.deferMask = plan.deferMask.data();
    detail::accumulateForcesOwned<true, false, false>(in, f.data(), plan, [&](std::size_t, std::size_t i0, std::size_t i1) {
      for (std::size_t i = i0; i < i1; ++i) {
        ++tailVisits[i];
        tailSaw.col(static_cast<Eigen::Index>(i)) = f.col(static_cast<Eigen::Index>(i));
      }
    });
    EXPECT_EQ(std::count(tailVisits.begin(), tailVisits.end(), 1), static_cast<std::ptrdiff_t>(nn)) << "a node's tail not run once";
    EXPECT_EQ(std::memcmp(tailSaw.data(), serial.data(), sizeof(double) * static_cast<std::size_t>(f.size())), 0)
        << "a node's tail ran before its sum was finished";
    return f;
  };
  const auto same = [&](const Points& f) {
    return std::memcmp(f.data(), serial.data(), sizeof(double) * static_cast<std::size_t>(f.size())) == 0;
  };
  const std::size_t third = (ne / 3) & ~std::size_t{7};
  const std::vector<std::vector<std::size_t>> cuts = {
      {0, 8, ne}, {0, third, ne}, {0, ne - 8, ne}, {0, 0, ne}, {0, 8, third, ne}, {0, third, third, ne}};
  for (const auto& begin : cuts) {
    detail::OwnerPlan plan;
    plan.build(static_cast<int>(begin.size()) - 1, tets, nn, 0);
    EXPECT_TRUE(same(owned(plan))) << "the build's cuts, " << begin.size() - 1 << " parts";
    plan.cut(tets, begin);
    EXPECT_TRUE(same(owned(plan))) << "cut at " << begin[1] << ", " << begin.size() - 1 << " parts";
  }
  // Part 1 took twice as long per element as part 0: the cut moves towards part 1's start
  // (part 0 takes more), halfway to the even-time cut, and the forces stay the same.
  detail::OwnerPlan plan;
  plan.build(2, tets, nn, 0);
  const std::size_t before = plan.elementBegin[1];
  const double n0 = static_cast<double>(before), n1 = static_cast<double>(ne - before);
  plan.clock[0].seconds = 1.0 * n0;
  plan.clock[1].seconds = 2.0 * n1;
  plan.timedRegions = detail::OwnerPlan::kRebalanceRegions;
  ASSERT_TRUE(plan.rebalance(tets));
  // Even time: part 0 holds 2/3 of the elements; halfway there from where it was.
  const double expected = 0.5 * (n0 + 2.0 * static_cast<double>(ne) / 3.0);
  EXPECT_NEAR(static_cast<double>(plan.elementBegin[1]), expected, 8.0);
  EXPECT_TRUE(same(owned(plan)));
  // Balanced timings move nothing.
  plan.clock[0].seconds = plan.clock[1].seconds = 1.0;
  plan.timedRegions = detail::OwnerPlan::kRebalanceRegions;
  const std::size_t settled = plan.elementBegin[1];
  EXPECT_FALSE(plan.rebalance(tets));
  EXPECT_EQ(plan.elementBegin[1], settled);
}

}  // namespace
}  // namespace bf
