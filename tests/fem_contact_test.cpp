// FEM-FEM contact (fem_contact.h): the assembled force of a flat overlap against the closed
// form, momentum conservation and rebound in a head-on collision, stacking at rest, contact
// between the pieces of one body, and the switches.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "bullet_fracture/error.h"
#include "bullet_fracture/geometry/aabb_tree.h"
#include "bullet_fracture/geometry/overlap.h"
#include "bullet_fracture/world.h"
#include "fem_contact.h"
#include "parallel.h"
#include "support/helpers.h"
#include "support/long_run.h"

namespace bf {
namespace {

WorldDef zeroGravity() {
  WorldDef wd = defaultWorldDef();
  wd.gravity = Vec3::Zero();
  return wd;
}

BodyDef cubeDef(const std::string& name, const Vec3& position, const Vec3& velocity,
                double density = 1000.0) {
  BodyDef d = defaultBodyDef();
  d.name = name;
  d.material = materialFromYoung(density, 1e6, 0.3);
  d.position = position;
  d.velocity = velocity;
  return d;
}

// A damped 0.2 x 0.1 x 0.2 m block for the stacking tests, and a world with a ground at y = 0.
BodyDef blockDef(const std::string& name, const Vec3& position, const Vec3& velocity) {
  BodyDef d = cubeDef(name, position, velocity);
  d.material.psi = 200.0;
  return d;
}
TetMesh blockMesh() { return makeBoxMesh(Vec3(0.2, 0.1, 0.2), {2, 1, 2}); }
WorldDef withGround() {
  WorldDef wd = defaultWorldDef();
  wd.ground.enabled = true;
  return wd;
}

Vec3 totalForce(const FemBody& b) { return b.nodes().forces.rowwise().sum(); }

Vec3 totalTorque(const FemBody& b, const Vec3& about) {
  Vec3 t = Vec3::Zero();
  for (int i = 0; i < b.nodeCount(); ++i)
    t += (b.nodes().positions.col(i) - about).cross(b.nodes().forces.col(i));
  return t;
}

// Two unit cubes of congruent Kuhn tets (cells of side s), B sunk into A's top by d: every tet
// pair has the same stiffness, so the forces add up to k * (overlap volume) exactly, along the
// face normal, with its line of action through the overlap's centroid.
TEST(FemContact, FlatOverlapForceMatchesClosedForm) {
  const double s = 0.25, d = 0.1, h = 1e-4, rho = 800.0;
  World world(zeroGravity());
  const TetMesh cube = makeBoxMesh(Vec3(1.0, 1.0, 1.0), {4, 4, 4});
  FemBody& a = world.addBody(cube, cubeDef("a", Vec3::Zero(), Vec3::Zero(), rho));
  FemBody& b = world.addBody(cube, cubeDef("b", Vec3(0.0, 1.0 - d, 0.0), Vec3::Zero(), rho));
  detail::FemContact contact;
  FemContactStats stats;
  // Undamped: the whole stability budget goes to the spring, so no node of this patch needs
  // its pairs scaled down (a scaled pair would break the closed form, and fail the test).
  FemContactDef def = world.def().contact;
  def.dampingRatio = 0.0;
  contact.apply(world.bodies(), def, h, stats);
  ForceContext ctx;  // no gravity, no ground: the bodies are undeformed and at rest
  ctx.dt = h;
  a.computeForces(ctx);
  b.computeForces(ctx);

  // The closed form, from the Kuhn tet (0,0,0), (s,0,0), (s,s,0), (s,s,s): its largest face
  // is a right triangle with legs sqrt(2) s and s.
  const double tetVolume = s * s * s / 6.0, m = rho * tetVolume, meff = 0.5 * m;
  const double largestFace = s * s / std::sqrt(2.0);
  const double k = def.stiffness * meff * (2.0 / h) * (2.0 / h) / largestFace;  // N/m^3
  const double overlap = 1.0 * d * 1.0;
  const Vec3 expected(0.0, -k * overlap, 0.0);  // on A, pushed down
  EXPECT_GT(stats.contacts, 0);
  EXPECT_NEAR(stats.lastMaxOverlapRatio, std::min(1.0, d / s * 3.0), 1.0);  // sanity: bounded
  const Vec3 fa = totalForce(a), fb = totalForce(b);
  EXPECT_LE((fa - expected).norm(), 1e-9 * expected.norm()) << fa.transpose();
  EXPECT_LE((fa + fb).norm(), 1e-12 * expected.norm());
  // Line of action through the overlap centroid (x = z = 0): no torque about it, on either.
  const Vec3 centroid(0.0, 0.5 - 0.5 * d, 0.0);
  EXPECT_LE(totalTorque(a, centroid).norm(), 1e-9 * expected.norm());
  EXPECT_LE(totalTorque(b, centroid).norm(), 1e-9 * expected.norm());
}

// A head-on collision in zero gravity: momentum is conserved exactly (equal and opposite
// pair forces), the blocks rebound, and they do not sink far into each other.
TEST(FemContact, HeadOnCollisionConservesMomentumAndRebounds) {
  World world(zeroGravity());
  const TetMesh cube = test::irregularBox(Vec3(0.2, 0.2, 0.2), {3, 3, 3}, 0.2, 5);
  FemBody& a = world.addBody(cube, cubeDef("a", Vec3(-0.11, 0.0, 0.0), Vec3(2.0, 0.0, 0.0)));
  FemBody& b = world.addBody(cube, cubeDef("b", Vec3(0.11, 0.02, 0.0), Vec3(-1.0, 0.0, 0.0), 3000.0));
  const Vec3 p0 = a.linearMomentum() + b.linearMomentum();
  const Vec3 l0 = a.angularMomentum() + b.angularMomentum();
  const double e0 = a.kineticEnergy() + b.kineticEnergy();
  double deepest = 0.0;
  for (int frame = 0; frame < 60; ++frame) {
    world.step(1.0 / 1000.0);
    deepest = std::max(deepest, world.contactStats().lastMaxOverlapRatio);
  }
  const Vec3 p1 = a.linearMomentum() + b.linearMomentum();
  const Vec3 l1 = a.angularMomentum() + b.angularMomentum();
  const double pScale = 2.0 * std::abs(p0.x()) + b.totalMass() * 1.0;
  EXPECT_LE((p1 - p0).norm(), 1e-10 * pScale);
  EXPECT_LE((l1 - l0).norm(), 1e-10 * pScale * 0.3);
  EXPECT_GT(world.contactStats().contacts, 0);
  // They move apart afterwards: A's centre is left of B's and its velocity points away.
  const double vRel = (b.linearMomentum() / b.totalMass() - a.linearMomentum() / a.totalMass()).x();
  EXPECT_GT(vRel, 0.0) << "no rebound";
  // No energy is made (the contact is damped): kinetic + elastic at the end at most the start.
  EXPECT_LE(a.kineticEnergy() + b.kineticEnergy() + a.elasticEnergy() + b.elasticEnergy(), e0 * 1.001);
  // The contact spring is at most about as stiff as the stiffest element mode, so the blocks
  // sink into each other about as far as the impact compresses an element: strain v / c =
  // 3 / 31 m/s ~ 0.1 at the face, a few tenths of a tet's volume at most, never a whole tet.
  EXPECT_LT(deepest, 0.5);
  EXPECT_LT(a.centerOfMass().x(), b.centerOfMass().x());
}

// The candidate lists are kept between passes while nodes move less than their margin: two
// cubes driven through each other (the world's own contact off, so they interpenetrate
// deeply and every pair changes) get, at every substep, the same overlapping pairs and the
// same forces from a FemContact that keeps its lists as from a new one that makes them afresh.
TEST(FemContact, KeptCandidateListsMissNoPair) {
  BF_LONG_RUN();
  WorldDef wd = zeroGravity();
  wd.contact.enabled = false;
  World world(wd);
  const TetMesh cube = test::irregularBox(Vec3(0.2, 0.2, 0.2), {3, 3, 3}, 0.2, 7);
  FemBody& a = world.addBody(cube, cubeDef("a", Vec3(-0.105, 0.0, 0.0), Vec3(3.0, 0.5, 0.0)));
  FemBody& b = world.addBody(cube, cubeDef("b", Vec3(0.105, 0.03, 0.0), Vec3(-3.0, 0.0, 0.2)));
  for (int i = 0; i < b.nodeCount(); ++i) b.velocities().col(i) += Vec3(0.0, 0.0, 20.0).cross(
      Vec3(b.nodes().positions.col(i)) - b.centerOfMass());  // spinning: nodes move unevenly
  const double h = 1e-4;
  FemContactDef def = world.def().contact;
  def.enabled = true;  // for the two FemContacts of the test, not for the world
  detail::FemContact kept;
  FemContactStats keptStats;
  ForceContext ctx;
  ctx.dt = h;
  long overlapping = 0;
  for (int step = 0; step < 400; ++step) {
    detail::FemContact fresh;
    FemContactStats freshStats;
    fresh.apply(world.bodies(), def, h, freshStats);
    a.computeForces(ctx);
    b.computeForces(ctx);
    const Points fa = a.nodes().forces, fb = b.nodes().forces;
    const long before = keptStats.contacts;
    kept.apply(world.bodies(), def, h, keptStats);
    a.computeForces(ctx);
    b.computeForces(ctx);
    ASSERT_EQ(keptStats.contacts - before, freshStats.contacts) << "step " << step;
    overlapping += freshStats.contacts;
    // Same pairs, summed in another order: equal up to round-off of the largest force.
    const double scale = std::max(1.0, std::max(fa.cwiseAbs().maxCoeff(), fb.cwiseAbs().maxCoeff()));
    ASSERT_LE((a.nodes().forces - fa).cwiseAbs().maxCoeff(), 1e-9 * scale) << "step " << step;
    ASSERT_LE((b.nodes().forces - fb).cwiseAbs().maxCoeff(), 1e-9 * scale) << "step " << step;
    world.step(h);
  }
  EXPECT_GT(overlapping, 1000);                     // they did overlap, deeply and for long
  EXPECT_LT(keptStats.listBuilds, 400 / 4);         // and the lists were kept most of the time
  EXPECT_GT(keptStats.listBuilds, 1);               // but remade as the nodes moved on
}

// A block on a block on the ground settles: the upper one rests on the lower one, sunk into it
// by little, and no longer moves.
TEST(FemContact, StackedBlocksComeToRest) {
  World world(withGround());
  FemBody& a = world.addBody(blockMesh(), blockDef("lower", Vec3(0.0, 0.05, 0.0), Vec3::Zero()));
  FemBody& b = world.addBody(blockMesh(), blockDef("upper", Vec3(0.02, 0.16, 0.0), Vec3::Zero()));
  for (int frame = 0; frame < 60; ++frame) world.step(1.0 / 60.0);
  // Resting: the upper block's bottom near the lower block's top (0.1 m).
  double lowest = 1e9;
  for (int i = 0; i < b.nodeCount(); ++i) lowest = std::min(lowest, b.nodes().positions(1, i));
  EXPECT_NEAR(lowest, 0.1, 0.01);
  EXPECT_LT(b.kineticEnergy() / b.totalMass(), 1e-6);  // m^2/s^2: still
  EXPECT_LT(a.kineticEnergy() / a.totalMass(), 1e-6);
  EXPECT_LT(world.contactStats().lastMaxOverlapRatio, 0.05);
}

// One body whose mesh has two separate pieces: they collide with self-contact on, and pass
// through each other with it off. With contact off entirely, bodies pass through too.
TEST(FemContact, PiecesOfOneBodyCollideUnlessSwitchedOff) {
  TetMesh two = makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2});
  const int n = two.nodeCount();
  TetMesh right = two;
  right.nodes.row(0).array() += 0.15;
  two.nodes.conservativeResize(3, 2 * n);
  two.nodes.rightCols(n) = right.nodes;
  for (const Tet& t : right.tets) two.tets.push_back({t[0] + n, t[1] + n, t[2] + n, t[3] + n});
  const auto run = [&](bool self, bool enabled) {
    WorldDef wd = zeroGravity();
    wd.contact.enabled = enabled;
    World world(wd);
    BodyDef d = cubeDef("pair", Vec3::Zero(), Vec3::Zero());
    d.selfContact = self;
    FemBody& body = world.addBody(two, d);
    EXPECT_EQ(body.pieceCount(), 2);
    for (int i = 0; i < body.nodeCount(); ++i) body.velocities()(0, i) = i < n ? 1.0 : -1.0;
    for (int f = 0; f < 100; ++f) world.step(1e-3);
    Vec3 left = Vec3::Zero();
    for (int i = 0; i < n; ++i) left += body.nodes().positions.col(i);
    return std::make_pair(left.x() / n, world.contactStats().passes);
  };
  const auto [withContact, passes] = run(true, true);
  const auto [withoutSelf, passesOff] = run(false, true);
  const auto [disabled, passesDisabled] = run(true, false);
  // Free flight would move the left piece 0.1 m right, through the other piece.
  EXPECT_LT(withContact, 0.03) << "the pieces passed through each other";
  EXPECT_NEAR(withoutSelf, 0.1, 1e-9);
  EXPECT_NEAR(disabled, 0.1, 1e-9);
  EXPECT_GT(passes, 0);
  EXPECT_EQ(passesOff, 0);  // one body without self-contact: nothing to test
  EXPECT_EQ(passesDisabled, 0);
}

// A body of several pieces, some of them cut apart by splits (crack faces) and one box pushed
// into another (boundaries that are no crack), with every node jostled: the candidate search
// (crack tets among themselves, the fragments against the largest piece) finds exactly the
// overlapping pairs of a test of every pair of contact tets by the rule of fem_contact.h
// (no shared node; in one piece only two crack tets).
TEST(FemContact, PiecesOfACrackedBodyMissNoOverlappingPair) {
  TetMesh two = test::irregularBox(Vec3(0.1, 0.1, 0.1), {3, 3, 3}, 0.2, 11);
  const int n = two.nodeCount();
  TetMesh right = two;
  right.nodes.row(0).array() += 0.085;  // 15 mm into the left box
  right.nodes.row(1).array() += 0.02;
  two.nodes.conservativeResize(3, 2 * n);
  two.nodes.rightCols(n) = right.nodes;
  for (const Tet& t : right.tets) two.tets.push_back({t[0] + n, t[1] + n, t[2] + n, t[3] + n});
  WorldDef wd = zeroGravity();
  wd.contact.enabled = false;
  World world(wd);
  FemBody& body = world.addBody(two, cubeDef("cracked", Vec3::Zero(), Vec3::Zero()));
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int tried = 0; tried < 4000 && body.pieceCount() < 5; ++tried) {
    const int node = std::uniform_int_distribution<int>(0, body.nodeCount() - 1)(rng);
    body.splitNode(node, Vec3(u(rng), u(rng), u(rng)).normalized());
  }
  ASSERT_GE(body.pieceCount(), 4);
  FemContactDef def = world.def().contact;
  def.enabled = true;
  long total = 0, crackPairs = 0, crossPairs = 0;
  for (int round = 0; round < 6; ++round) {
    for (int i = 0; i < body.nodeCount(); ++i)
      for (int a = 0; a < 3; ++a) body.positions()(a, i) += 0.004 * u(rng);  // a tenth of a cell
    detail::FemContact contact;
    FemContactStats stats;
    contact.apply(world.bodies(), def, 1e-4, stats);
    // Every pair of contact tets (a node on the boundary), by the rule.
    const auto& tets = body.rest().tets;
    std::vector<std::uint8_t> onBoundary(static_cast<std::size_t>(body.nodeCount()), 0);
    std::vector<std::uint8_t> crack(tets.size(), 0);
    for (std::size_t f = 0; f < body.surface().size(); ++f) {
      for (std::int32_t v : body.surface()[f]) onBoundary[static_cast<std::size_t>(v)] = 1;
      if (body.surfaceIsCrack()[f]) crack[static_cast<std::size_t>(body.surfaceElement()[f])] = 1;
    }
    std::vector<std::size_t> contactTets;
    for (std::size_t e = 0; e < tets.size(); ++e)
      if (std::any_of(tets[e].begin(), tets[e].end(), [&](std::int32_t v) { return onBoundary[static_cast<std::size_t>(v)] != 0; }))
        contactTets.push_back(e);
    const auto corners = [&](std::size_t e) {
      Mat34 x;
      for (int k = 0; k < 4; ++k) x.col(k) = body.nodes().positions.col(tets[e][static_cast<std::size_t>(k)]);
      return x;
    };
    long expected = 0;
    for (std::size_t p = 0; p < contactTets.size(); ++p)
      for (std::size_t q = p + 1; q < contactTets.size(); ++q) {
        const std::size_t ep = contactTets[p], eq = contactTets[q];
        const bool samePiece = body.pieceOf()[ep] == body.pieceOf()[eq];
        if (samePiece && !(crack[ep] && crack[eq])) continue;
        bool share = false;
        for (std::int32_t v : tets[ep]) share = share || std::find(tets[eq].begin(), tets[eq].end(), v) != tets[eq].end();
        if (share) continue;
        const Mat34 xp = corners(ep), xq = corners(eq);
        if (!geometry::aabbOf(xp).overlaps(geometry::aabbOf(xq))) continue;
        if (!(geometry::tetTetOverlap(xp, xq).volume > 0.0)) continue;
        ++expected;
        (crack[ep] && crack[eq] ? crackPairs : crossPairs) += 1;
      }
    ASSERT_EQ(stats.contacts, expected) << "round " << round;
    total += expected;
  }
  // Both kinds were there to find: crack faces against each other, and pieces elsewhere.
  EXPECT_GT(crackPairs, 20);
  EXPECT_GT(crossPairs, 20);
}

// A block asleep on the ground is woken by a block dropped on it, holds it up, and the stack
// falls asleep again once it has settled.
TEST(FemContact, ASleepingBodyIsWokenByAMovingOneAndStacksSleep) {
  World world(withGround());
  FemBody& a = world.addBody(blockMesh(), blockDef("lower", Vec3(0.0, 0.05, 0.0), Vec3::Zero()));
  for (int f = 0; f < 240 && !a.isSleeping(); ++f) world.step(1.0 / 60.0);
  ASSERT_TRUE(a.isSleeping()) << "the lower block never fell asleep";
  FemBody& b = world.addBody(blockMesh(), blockDef("upper", Vec3(0.0, 0.2, 0.0), Vec3(0.0, -2.0, 0.0)));
  bool woke = false;
  double lowest = 1e9;
  for (int f = 0; f < 600 && !(a.isSleeping() && b.isSleeping() && f > 60); ++f) {
    world.step(1.0 / 60.0);
    woke = woke || !a.isSleeping();
    for (int i = 0; i < b.nodeCount(); ++i) lowest = std::min(lowest, b.nodes().positions(1, i));
  }
  EXPECT_TRUE(woke) << "the impact did not wake the lower block";
  EXPECT_GT(lowest, 0.1 - 0.02) << "the upper block sank into the lower one";
  EXPECT_TRUE(a.isSleeping() && b.isSleeping()) << "the stack never fell asleep";
}

// A single whole body pays nothing: no contact pass at all.
TEST(FemContact, SingleWholeBodyRunsNoPass) {
  World world(defaultWorldDef());
  world.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), cubeDef("one", Vec3::Zero(), Vec3::Zero()));
  for (int f = 0; f < 10; ++f) world.step(1e-3);
  EXPECT_EQ(world.contactStats().passes, 0);
  EXPECT_EQ(world.contactStats().pairsTested, 0);
}

// Same input, same bits: the collision run twice hashes equal.
TEST(FemContact, CollisionIsDeterministic) {
  const auto run = [] {
    World world(zeroGravity());
    const TetMesh cube = test::irregularBox(Vec3(0.2, 0.2, 0.2), {3, 3, 3}, 0.2, 9);
    world.addBody(cube, cubeDef("a", Vec3(-0.105, 0.0, 0.0), Vec3(2.0, 0.3, 0.0)));
    world.addBody(cube, cubeDef("b", Vec3(0.105, 0.03, 0.01), Vec3(-2.0, 0.0, 0.0)));
    for (int f = 0; f < 30; ++f) world.step(1e-3);
    std::uint64_t h = 0;
    for (const auto& b : world.bodies()) h ^= test::nodeStateHash(b->nodes().positions, b->nodes().velocities) + 0x9e3779b97f4a7c15ull + (h << 6);
    return h;
  };
  EXPECT_EQ(run(), run());
}

// The overlaps of a pair list are computed on the world's threads, each on its share of the
// list, and joined in the list's order: two cubes driven deep into each other (thousands of
// candidate pairs a substep, enough to be split) end in the same state bit for bit, after the
// same pairs and contacts, on one, two and three threads.
TEST(FemContact, OverlapsOnTwoAndThreeThreadsGiveTheSameBits) {
  struct Outcome {
    std::uint64_t hash;
    long tested, contacts, passes;
  };
  const auto run = [](int threads) {
    WorldDef wd = zeroGravity();
    wd.threads = threads;
    World world(wd);
    const TetMesh cube = test::irregularBox(Vec3(0.2, 0.2, 0.2), {6, 6, 6}, 0.2, 4);
    world.addBody(cube, cubeDef("a", Vec3(-0.09, 0.0, 0.0), Vec3(3.0, 0.2, 0.0)));
    world.addBody(cube, cubeDef("b", Vec3(0.09, 0.02, 0.01), Vec3(-3.0, 0.0, 0.0)));
    for (int f = 0; f < 12; ++f) world.step(1e-3);
    std::uint64_t h = 0;
    for (const auto& b : world.bodies())
      h ^= test::nodeStateHash(b->nodes().positions, b->nodes().velocities) + 0x9e3779b97f4a7c15ull + (h << 6);
    const FemContactStats& cs = world.contactStats();
    return Outcome{h, cs.pairsTested, cs.contacts, cs.passes};
  };
  const Outcome one = run(1);
  ASSERT_GT(one.contacts, 0);
  ASSERT_GT(one.tested, 2 * static_cast<long>(detail::kElementChunk) * one.passes)
      << "too few pairs a pass for the list to be split";
  for (int threads : {2, 3}) {
    const Outcome many = run(threads);
    EXPECT_EQ(many.hash, one.hash) << threads << " threads";
    EXPECT_EQ(many.tested, one.tested) << threads << " threads";
    EXPECT_EQ(many.contacts, one.contacts) << threads << " threads";
  }
}

TEST(FemContact, SettingsAreValidated) {
  WorldDef wd = defaultWorldDef();
  wd.contact.stiffness = 0.0;
  try {
    World w(wd);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("contact.stiffness"), std::string::npos) << e.what();
  }
  wd = defaultWorldDef();
  wd.contact.friction = std::nan("");
  EXPECT_THROW(World{wd}, Error);
  wd = defaultWorldDef();
  wd.contact.dampingRatio = 1.5;
  EXPECT_THROW(World{wd}, Error);
}

}  // namespace
}  // namespace bf
