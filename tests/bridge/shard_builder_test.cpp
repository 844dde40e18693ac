// Pieces handed to Bullet: the rigid body carries the piece's mass, centre of mass, inertia and
// momentum; non-convex pieces become compounds; the system's ownership rules.
#include "shard_builder.h"

#include <limits>
#include <random>

#include <Eigen/Geometry>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <gtest/gtest.h>
#include <BulletCollision/CollisionShapes/btConvexHullShape.h>

#include "bullet_fracture/tet_mesh.h"
#include "support/bullet_scene.h"

namespace bf::bullet {
namespace {

// Relative tolerance of a number that went through btScalar (float: 1e-4; double: 1e-9).
const double kScalarTol = std::max(1e-9, 1e3 * double(std::numeric_limits<btScalar>::epsilon()));

// A mesh of the given unit cells (each cell 6 Kuhn tets, 0.1 m), as separate pieces if apart.
TetMesh cells(const std::vector<std::array<int, 3>>& at, const Vec3& offset) {
  TetMesh m;
  m.nodes.resize(3, 0);
  for (const auto& c : at) {
    TetMesh cube = makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1});
    const std::int32_t off = static_cast<std::int32_t>(m.nodes.cols());
    m.nodes.conservativeResize(3, off + cube.nodes.cols());
    m.nodes.rightCols(cube.nodes.cols()) =
        (cube.nodes.colwise() + (offset + 0.1 * Vec3(c[0], c[1], c[2])));
    for (Tet t : cube.tets) m.tets.push_back({t[0] + off, t[1] + off, t[2] + off, t[3] + off});
  }
  // Merge coincident nodes so touching cells join into one piece.
  std::vector<std::int32_t> map(static_cast<std::size_t>(m.nodes.cols()));
  Points kept(3, 0);
  for (Eigen::Index i = 0; i < m.nodes.cols(); ++i) {
    std::int32_t found = -1;
    for (Eigen::Index j = 0; j < kept.cols() && found < 0; ++j)
      if ((kept.col(j) - m.nodes.col(i)).norm() < 1e-9) found = static_cast<std::int32_t>(j);
    if (found < 0) {
      kept.conservativeResize(3, kept.cols() + 1);
      kept.col(kept.cols() - 1) = m.nodes.col(i);
      found = static_cast<std::int32_t>(kept.cols() - 1);
    }
    map[static_cast<std::size_t>(i)] = found;
  }
  for (Tet& t : m.tets)
    for (auto& v : t) v = map[static_cast<std::size_t>(v)];
  m.nodes = kept;
  return m;
}

// Two meshes as one (separate pieces unless they share nodes, which they do not).
TetMesh joined(const TetMesh& a, const TetMesh& b) {
  TetMesh m;
  const std::int32_t off = static_cast<std::int32_t>(a.nodes.cols());
  m.nodes.resize(3, a.nodes.cols() + b.nodes.cols());
  m.nodes << a.nodes, b.nodes;
  m.tets = a.tets;
  for (Tet t : b.tets) m.tets.push_back({t[0] + off, t[1] + off, t[2] + off, t[3] + off});
  return m;
}

// A body of a big block and a small L-shaped piece, spinning and deforming.
FemBody spinningPieces(std::mt19937& rng) {
  TetMesh big = makeBoxMesh(Vec3(0.3, 0.3, 0.3), {2, 2, 2});
  // An L of arms 3 cells long: 5 cells in a hull of 7, well below the convexity threshold.
  TetMesh small = cells({{0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {0, 1, 0}, {0, 2, 0}}, Vec3(1.0, 0.0, 0.0));
  TetMesh m = joined(big, small);
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(2500, 1e7, 0.25);
  def.velocity = Vec3(1.0, -2.0, 0.5);
  def.angularVelocity = Vec3(0.4, 3.0, -1.0);
  FemBody body(m, def);
  std::normal_distribution<double> noise(0.0, 0.3);
  for (Eigen::Index i = 0; i < body.nodeCount(); ++i)
    body.velocities().col(i) += Vec3(noise(rng), noise(rng), noise(rng));
  return body;
}

TEST(ShardBuilder, HandOffConservesMassCentreAndMomentum) {
  std::mt19937 rng(7);
  FemBody body = spinningPieces(rng);
  ASSERT_EQ(body.pieceCount(), 2);
  const int small = body.pieces()[0].tets < body.pieces()[1].tets ? 0 : 1;
  const ExtractedPiece piece = body.extractPiece(small);
  double m = piece.mass.sum();
  Vec3 com = piece.positions * piece.mass / m, p = piece.velocities * piece.mass;
  Vec3 l = Vec3::Zero();
  for (Eigen::Index i = 0; i < piece.positions.cols(); ++i)
    l += piece.mass[i] * (Vec3(piece.positions.col(i)) - com).cross(Vec3(piece.velocities.col(i)));

  ShardState st;
  std::unique_ptr<RigidShard> shard = buildShard(piece, defaultFractureSystemDef().shards, 0.5, 0.1, nullptr, &st);
  // Lumped masses are exact (rho V / 4 per corner), so tet integrals and node sums agree.
  EXPECT_NEAR(st.mass, m, 1e-12 * m);
  EXPECT_LT((st.centerOfMass - com).norm(), 1e-12);
  EXPECT_LT((st.mass * st.velocity - p).norm(), 1e-9 * p.norm());
  EXPECT_LT((st.inertia * st.angularVelocity - l).norm(), 1e-9 * l.norm());
  // The rigid body's kinetic energy is the rigid part of the piece's motion: never more than
  // the piece had (the spinning pieces also carry random deformation velocities).
  double ke = 0.0;
  for (Eigen::Index i = 0; i < piece.positions.cols(); ++i)
    ke += 0.5 * piece.mass[i] * piece.velocities.col(i).squaredNorm();
  const double keRigid = 0.5 * st.mass * st.velocity.squaredNorm() +
                         0.5 * st.angularVelocity.dot(st.inertia * st.angularVelocity);
  EXPECT_LE(keRigid, ke * (1.0 + 1e-12));
  EXPECT_GT(keRigid, 0.5 * ke) << "the rigid motion should carry most of it";
  EXPECT_NEAR(st.frame.determinant(), 1.0, 1e-12);
  EXPECT_TRUE(st.compound) << "an L-shaped piece is not convex";

  // The same numbers in the Bullet body, to the precision of btScalar.
  btRigidBody* rb = shard->body();
  EXPECT_NEAR(1.0 / rb->getInvMass(), m, kScalarTol * m);
  const btVector3 c = rb->getCenterOfMassPosition();
  EXPECT_LT((Vec3(c.x(), c.y(), c.z()) - com).norm(), kScalarTol);
  const btVector3 v = rb->getLinearVelocity(), w = rb->getAngularVelocity();
  EXPECT_LT((m * Vec3(v.x(), v.y(), v.z()) - p).norm(), kScalarTol * p.norm());
  rb->updateInertiaTensor();
  const btMatrix3x3 invI = rb->getInvInertiaTensorWorld();
  Mat3 inv;
  for (int i = 0; i < 3; ++i)
    for (int k = 0; k < 3; ++k) inv(i, k) = invI[i][k];
  const Vec3 lb = inv.inverse() * Vec3(w.x(), w.y(), w.z());
  EXPECT_LT((lb - l).norm(), 10 * kScalarTol * l.norm());
  // Render mesh: every surface triangle of the piece, in the body frame.
  EXPECT_EQ(shard->surface().indices.size(), 3 * piece.surface.size());
}

// A 1 x 2 x 1 cell box (0.1 x 0.2 x 0.1 m, 1,000 kg/m^3) moving at `velocity`, and the whole of
// it as one piece to hand on.
FemBody boxBody(const Vec3& velocity) {
  BodyDef d = defaultBodyDef();
  d.material = materialFromYoung(1000, 1e6, 0.3);
  d.velocity = velocity;
  return FemBody(makeBoxMesh(Vec3(0.1, 0.2, 0.1), {1, 2, 1}), d);
}
ExtractedPiece wholePiece(const FemBody& body) {
  ExtractedPiece piece;
  piece.tets = body.rest().tets;
  piece.restPositions = body.nodes().restPositions;
  piece.positions = body.nodes().positions;
  piece.velocities = body.nodes().velocities;
  piece.mass = body.nodes().mass;
  piece.density = body.material().density;
  return piece;
}

TEST(ShardBuilder, ConvexPieceIsOneHull) {
  const FemBody body = boxBody(Vec3::Zero());
  const ExtractedPiece piece = wholePiece(body);
  ShardState st;
  auto shard = buildShard(piece, defaultFractureSystemDef().shards, 0.5, 0.0, nullptr, &st);
  EXPECT_FALSE(st.compound);
  EXPECT_EQ(shard->shape()->getShapeType(), CONVEX_HULL_SHAPE_PROXYTYPE);
  // Its bounding box is the hull's grown by its collision margin (once in the cached local box,
  // once more in getAabb), not by Bullet's default 4 cm margin.
  const auto& hull = static_cast<const btConvexHullShape&>(*shard->shape());
  const double margin = static_cast<double>(hull.getMargin());
  EXPECT_LT(margin, 0.01);
  btVector3 vlo(1e9, 1e9, 1e9), vhi(-1e9, -1e9, -1e9), blo, bhi;
  for (int i = 0; i < hull.getNumPoints(); ++i) {
    vlo.setMin(hull.getScaledPoint(i));
    vhi.setMax(hull.getScaledPoint(i));
  }
  btTransform identity;
  identity.setIdentity();
  hull.getAabb(identity, blo, bhi);
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(double(blo[k]), double(vlo[k]) - 2.0 * margin, kScalarTol) << k;
    EXPECT_NEAR(double(bhi[k]), double(vhi[k]) + 2.0 * margin, kScalarTol) << k;
  }
  // The inertia of the lumped node masses about the centre (the FEM's own mass model): the
  // 1 x 2 x 1 cell box has its mass at the 12 grid nodes, all at |x| = |z| = 0.05 m, and at
  // y = +-0.1 m (corners) or 0 (middle layer). Principal moments sum_i m_i (y^2 + z^2) etc.
  // (The Kuhn tets give the corners on their diagonal more mass, so the tensor is not
  // diagonal in the box's axes.)
  const Vec3 com = body.centerOfMass();
  Mat3 lumped = Mat3::Zero();
  for (int i = 0; i < body.nodeCount(); ++i) {
    const Vec3 r = Vec3(body.nodes().restPositions.col(i)) - com;
    lumped += body.nodes().mass[i] * (r.squaredNorm() * Mat3::Identity() - r * r.transpose());
  }
  const Vec3 expected = Eigen::SelfAdjointEigenSolver<Mat3>(lumped).eigenvalues();  // ascending
  const btVector3 inv = shard->body()->getInvInertiaDiagLocal();
  std::vector<double> moments{1 / double(inv.x()), 1 / double(inv.y()), 1 / double(inv.z())};
  std::sort(moments.begin(), moments.end());
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(moments[k], expected[k], kScalarTol * expected[2]);
}

TEST(ShardBuilder, AFlattenedPieceStillBecomesABodyOfItsRestShape) {
  // A fragment squashed flat at the moment it leaves has no current volume; its rest shape,
  // placed by the best-fit rotation, gives the body.
  TetMesh m = makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1});
  ExtractedPiece piece;
  piece.tets = m.tets;
  piece.restPositions = m.nodes;
  piece.positions = m.nodes;
  piece.positions.row(1).setZero();  // every node in the plane y = 0
  piece.velocities = Points::Zero(3, m.nodes.cols());
  piece.velocities.row(0).setConstant(2.0);
  piece.mass = Eigen::VectorXd::Constant(m.nodes.cols(), 1000 * 1e-3 / m.nodes.cols());
  piece.density = 1000;
  ShardState st;
  std::unique_ptr<RigidShard> shard;
  ASSERT_NO_THROW(shard = buildShard(piece, defaultFractureSystemDef().shards, 0.5, 0.0, nullptr, &st));
  EXPECT_NEAR(st.mass, 1.0, 1e-12);
  EXPECT_NEAR(st.velocity.x(), 2.0, 1e-12);
  // The inertia of its eight corner masses (m / 8 each at (+-a/2)^3): m a^2 / 2 about every
  // axis.
  EXPECT_LT((st.inertia - Mat3::Identity() * (1.0 * 0.01 / 2.0)).norm(), 1e-9);
}

// A body in two pieces from the start, moving and spinning: a block of 48 tets and an L of
// three cells (18 tets).
FractureBody& addBlockAndL(FractureSystem& system) {
  TetMesh m = joined(makeBoxMesh(Vec3(0.3, 0.3, 0.3), {2, 2, 2}),
                     cells({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, Vec3(1.0, 0.0, 0.0)));
  FractureBodyDef def = defaultFractureBodyDef();
  def.body.material = materialFromYoung(2500, 1e7, 0.25);
  def.body.velocity = Vec3(0.5, 0.0, 0.0);
  def.body.angularVelocity = Vec3(0.0, 0.2, 0.0);
  return system.addBody(m, def);
}

// The box of boxBody() moving at `velocity` as a shard built with `def` for `world` (not added
// to it).
std::unique_ptr<RigidShard> boxShard(const ShardDef& def, const Vec3& velocity, btDiscreteDynamicsWorld* world) {
  return buildShard(wholePiece(boxBody(velocity)), def, 0.5, 0.0, world, nullptr);
}

TEST(ShardBuilder, ShardsTakeBulletsDampingAndSleepingThresholdsFromTheDef) {
  {
    // Free flight without gravity: Bullet scales a body's velocities by (1 - damping)^dt every
    // substep, so one second later they are (1 - damping) times what they were. The spin is
    // about a principal axis, which the gyroscopic term leaves alone.
    test::BulletScene s(btVector3(0, 0, 0));
    ShardDef def = defaultFractureSystemDef().shards;
    def.linearDamping = 0.5;
    def.angularDamping = 0.3;
    auto shard = boxShard(def, Vec3(1.0, 0.0, 0.0), &s.world);
    btRigidBody* rb = shard->body();
    rb->setAngularVelocity(btScalar(2.0) * rb->getWorldTransform().getBasis().getColumn(0));
    s.world.addRigidBody(rb);
    for (int i = 0; i < 60; ++i) s.world.stepSimulation(btScalar(1.0 / 60.0), 1, btScalar(1.0 / 60.0));
    EXPECT_NEAR(double(rb->getLinearVelocity().length()), 1.0 * (1.0 - 0.5), 1e-4);
    EXPECT_NEAR(double(rb->getAngularVelocity().length()), 2.0 * (1.0 - 0.3), 1e-4);
  }
  // Sleeping: a shard moving at 0.3 m/s, or turning at 0.5 rad/s, is below Bullet's default
  // thresholds (0.8 m/s, 1 rad/s) and sleeps once that has lasted Bullet's deactivation time
  // (2 s); with the threshold set below its speed it keeps moving, awake.
  struct Case {
    double linearThreshold, angularThreshold, speed, spin;
    bool sleeps;
  };
  for (const Case& c : {Case{0.8, 1.0, 0.3, 0.0, true}, Case{0.1, 1.0, 0.3, 0.0, false},
                        Case{0.8, 1.0, 0.0, 0.5, true}, Case{0.8, 0.2, 0.0, 0.5, false}}) {
    test::BulletScene s(btVector3(0, 0, 0));
    ShardDef def = defaultFractureSystemDef().shards;
    def.linearSleepingThreshold = c.linearThreshold;
    def.angularSleepingThreshold = c.angularThreshold;
    auto shard = boxShard(def, Vec3(c.speed, 0.0, 0.0), &s.world);
    btRigidBody* rb = shard->body();
    rb->setAngularVelocity(btScalar(c.spin) * rb->getWorldTransform().getBasis().getColumn(0));
    s.world.addRigidBody(rb);
    for (int i = 0; i < 180; ++i) s.world.stepSimulation(btScalar(1.0 / 60.0), 1, btScalar(1.0 / 60.0));
    const double moving = double(rb->getLinearVelocity().length()) + double(rb->getAngularVelocity().length());
    if (c.sleeps) {
      EXPECT_EQ(rb->getActivationState(), ISLAND_SLEEPING) << c.linearThreshold << " " << c.angularThreshold;
      EXPECT_EQ(moving, 0.0) << "Bullet stops a sleeping body";
    } else {
      EXPECT_EQ(rb->getActivationState(), ACTIVE_TAG) << c.linearThreshold << " " << c.angularThreshold;
      EXPECT_NEAR(moving, c.speed + c.spin, 1e-4) << "undamped, it keeps its speed";
    }
  }
}

TEST(ShardBuilder, SystemHandsSmallPiecesToBulletAndConservesMomentum) {
  test::BulletScene s(btVector3(0, 0, 0));
  FractureSystemDef sd = defaultFractureSystemDef();
  sd.shards.maxTets = 32;  // the L (18 tets) goes to Bullet, the block (48) stays FEM
  FractureSystem system(s.world, sd);
  FractureBody& body = addBlockAndL(system);
  const double m0 = body.fem().totalMass();
  const Vec3 p0 = body.fem().linearMomentum();
  std::vector<std::unique_ptr<RigidShard>> mine;
  system.setShardCallback([&](std::unique_ptr<RigidShard> shard) { mine.push_back(std::move(shard)); });
  for (int i = 0; i < 4; ++i) s.world.stepSimulation(btScalar(1.0 / 240.0), 1, btScalar(1.0 / 240.0));
  ASSERT_EQ(mine.size(), 1u);
  EXPECT_EQ(body.fem().pieceCount(), 1);
  EXPECT_EQ(body.rigidShardCount(), 1);
  EXPECT_EQ(body.fem().elementCount(), 48);
  btRigidBody* rb = mine[0]->body();
  EXPECT_TRUE(rb->isInWorld());
  const double mr = 1.0 / rb->getInvMass();
  EXPECT_NEAR(body.fem().totalMass() + mr, m0, kScalarTol * m0);
  const btVector3 v = rb->getLinearVelocity();
  const Vec3 p1 = body.fem().linearMomentum() + mr * Vec3(v.x(), v.y(), v.z());
  EXPECT_LT((p1 - p0).norm(), kScalarTol * p0.norm());
  // The game owns it: destroying it takes it out of the world.
  const int objects = s.world.getNumCollisionObjects();
  mine.clear();
  EXPECT_EQ(s.world.getNumCollisionObjects(), objects - 1);
  s.world.stepSimulation(btScalar(1.0 / 240.0), 1, btScalar(1.0 / 240.0));
}

// A body whose largest piece is below maxTets too goes to Bullet whole: every piece becomes a
// shard, the shards carry all its mass and momentum, and the empty body left behind steps as
// nothing (on both integrators) while the shards fly on.
TEST(ShardBuilder, ABodyWhoseLargestPieceIsSmallIsHandedOnWhole) {
  for (const bool implicit : {false, true}) {
    test::BulletScene s(btVector3(0, 0, 0));
    FractureSystemDef sd = defaultFractureSystemDef();
    sd.shards.maxTets = 64;  // above the block's 48
    if (implicit) sd.integrator.type = IntegratorType::Implicit;
    FractureSystem system(s.world, sd);
    FractureBody& body = addBlockAndL(system);
    const double m0 = body.fem().totalMass();
    const Vec3 p0 = body.fem().linearMomentum();
    for (int i = 0; i < 4; ++i) s.world.stepSimulation(btScalar(1.0 / 240.0), 1, btScalar(1.0 / 240.0));
    ASSERT_EQ(system.shards().size(), 2u) << (implicit ? "implicit" : "explicit");
    EXPECT_EQ(body.rigidShardCount(), 2);
    EXPECT_EQ(body.fem().elementCount(), 0);
    EXPECT_EQ(body.fem().nodeCount(), 0);
    double mass = 0.0;
    Vec3 p = Vec3::Zero();
    for (const auto& shard : system.shards()) {
      const btRigidBody* rb = shard->body();
      EXPECT_TRUE(rb->isInWorld());
      const double mr = 1.0 / rb->getInvMass();
      const btVector3 v = rb->getLinearVelocity();
      mass += mr;
      p += mr * Vec3(v.x(), v.y(), v.z());
    }
    EXPECT_NEAR(mass, m0, kScalarTol * m0);
    EXPECT_LT((p - p0).norm(), kScalarTol * p0.norm());
    const btVector3 x0 = system.shards()[0]->body()->getCenterOfMassPosition();
    for (int i = 0; i < 10; ++i) s.world.stepSimulation(btScalar(1.0 / 240.0), 1, btScalar(1.0 / 240.0));
    EXPECT_TRUE(system.lastError().empty()) << system.lastError();
    EXPECT_EQ(body.fem().elementCount(), 0);
    EXPECT_GT((system.shards()[0]->body()->getCenterOfMassPosition() - x0).length(), btScalar(0.01));
  }
}

TEST(ShardBuilder, ShardsTheSystemKeepsLeaveWithIt) {
  test::BulletScene s(btVector3(0, 0, 0));
  const int objects = s.world.getNumCollisionObjects();
  {
    FractureSystemDef sd = defaultFractureSystemDef();
    sd.shards.maxTets = 10;
    FractureSystem system(s.world, sd);
    TetMesh m = cells({{0, 0, 0}, {3, 0, 0}, {4, 0, 0}}, Vec3::Zero());  // 6 + 12 tets
    FractureBodyDef def = defaultFractureBodyDef();
    def.body.material = materialFromYoung(2500, 1e7, 0.25);
    system.addBody(m, def);
    for (int i = 0; i < 3; ++i) s.world.stepSimulation(btScalar(1.0 / 240.0), 1, btScalar(1.0 / 240.0));
    EXPECT_EQ(system.shards().size(), 1u);
    EXPECT_EQ(s.world.getNumCollisionObjects(), objects + 2);
  }
  EXPECT_EQ(s.world.getNumCollisionObjects(), objects);
}

}  // namespace
}  // namespace bf::bullet
