// The fracture system in a game's own Bullet world: the hook, visibility to Bullet queries,
// ownership of bodies and shards.
#include "bullet_fracture/bullet/fracture_system.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>
#include <BulletCollision/CollisionDispatch/btConvexConvexAlgorithm.h>
#include <BulletCollision/CollisionDispatch/btConvexPlaneCollisionAlgorithm.h>
#include <BulletCollision/CollisionShapes/btConvexHullShape.h>

#include "bullet_fracture/error.h"
#include "bullet_fracture/tet_mesh.h"
#include "support/bullet_scene.h"
#include "tick_hook.h"

namespace bf::bullet {
namespace {

// The FEM advances by Bullet's substep as btScalar: float rounds 1/240 s at 6e-8 relative.
const double kTickTolerance = 1e-12 + 64.0 * std::numeric_limits<btScalar>::epsilon() / 240.0;

int gamePreTicks = 0, gamePostTicks = 0;
void* seenUserInfo = nullptr;
void gamePre(btDynamicsWorld* w, btScalar) {
  ++gamePreTicks;
  seenUserInfo = w->getWorldUserInfo();
}
void gamePost(btDynamicsWorld*, btScalar) { ++gamePostTicks; }
void gameLate(btDynamicsWorld*, btScalar) { ++gamePreTicks; }

FractureBodyDef softBox(double y) {
  FractureBodyDef def = defaultFractureBodyDef();
  def.body.material = materialFromYoung(1000, 2e5, 0.3, 0.0, 20.0);
  def.body.position = Vec3(0, y, 0);
  return def;
}

TEST(FractureSystem, HookKeepsTheGamesCallbacksAndUserInfo) {
  test::BulletScene s;
  int info = 0;
  s.world.setInternalTickCallback(gamePre, &info, true);
  s.world.setInternalTickCallback(gamePost, &info, false);
  gamePreTicks = gamePostTicks = 0;
  {
    FractureSystem system(s.world);
    system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), softBox(1.0));
    s.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / 240.0));
    EXPECT_EQ(gamePreTicks, 4);   // 4 substeps of 1/240 s
    EXPECT_EQ(gamePostTicks, 4);
    EXPECT_EQ(seenUserInfo, &info);
    EXPECT_EQ(s.world.getWorldUserInfo(), &info);
    EXPECT_EQ(system.lastStep().femSubsteps > 0, true);
    EXPECT_NEAR(system.femWorld().time(), 4.0 / 240.0, kTickTolerance);
    EXPECT_THROW(FractureSystem(s.world), Error);  // one system per world
  }
  // Detached: the game's callback is back in its slot and the FEM no longer runs.
  gamePreTicks = 0;
  s.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / 240.0));
  EXPECT_EQ(gamePreTicks, 4);
  EXPECT_EQ(TickHook::find(s.world), nullptr);
}

TEST(FractureSystem, ACallbackSetAfterAttachingIsChainedNotLost) {
  test::BulletScene s;
  FractureSystem system(s.world);
  system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), softBox(1.0));
  gamePreTicks = 0;
  s.world.setInternalTickCallback(gameLate, nullptr, true);  // replaces the hook
  for (int i = 0; i < 3; ++i) s.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / 240.0));
  EXPECT_EQ(gamePreTicks, 12);
  // The FEM kept pace with Bullet through the switch.
  EXPECT_NEAR(system.femWorld().time(), 12.0 / 240.0, kTickTolerance);
}

TEST(FractureSystem, BodyFallsWithTheWorldsGravityAndItsBoundsFollowIt) {
  test::BulletScene s(btVector3(0, btScalar(-5.0), 0));
  FractureSystem system(s.world);
  FractureBody& b = system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), softBox(1.0));
  const double t = 0.25;
  for (int i = 0; i < 15; ++i) s.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / 240.0));
  // Free fall: the centre drops g t^2 / 2 (symplectic Euler's O(h) error is far below 1e-3).
  EXPECT_NEAR(b.fem().centerOfMass().y(), 1.0 - 0.5 * 5.0 * t * t, 2e-3);
  btVector3 lo, hi;
  b.collisionObject()->getCollisionShape()->getAabb(b.collisionObject()->getWorldTransform(), lo, hi);
  const Points& x = b.fem().nodes().positions;
  EXPECT_NEAR(lo.y(), x.row(1).minCoeff(), 1e-5);
  EXPECT_NEAR(hi.y(), x.row(1).maxCoeff(), 1e-5);
  // The broadphase has the moved bounds too.
  btVector3 blo, bhi;
  s.broadphase.getAabb(b.collisionObject()->getBroadphaseHandle(), blo, bhi);
  EXPECT_LE(blo.y(), lo.y() + 1e-5);
  EXPECT_GE(blo.y(), lo.y() - 0.1);  // within Bullet's contact-threshold padding
  // The substep's parts are timed: the FEM's step inside its own part.
  const StepStats& st = system.lastStep();
  EXPECT_GE(st.handOffSeconds, 0.0);
  EXPECT_GE(st.gatherSeconds, 0.0);
  EXPECT_GE(st.finishSeconds, 0.0);
  EXPECT_GT(system.femWorld().lastProfile().step, 0.0);
  EXPECT_GE(st.femSeconds, system.femWorld().lastProfile().step);
}

// Two fracture bodies in one Bullet world collide through the FEM-FEM contact: they bounce
// apart, and their total momentum is conserved (the pair forces are equal and opposite).
TEST(FractureSystem, TwoFractureBodiesCollide) {
  test::BulletScene s(btVector3(0, 0, 0));
  FractureSystem system(s.world);
  FractureBodyDef left = softBox(0.0), right = softBox(0.02);
  left.body.material = right.body.material = materialFromYoung(1000, 1e6, 0.3);
  left.body.position.x() = -0.06;
  left.body.velocity = Vec3(1.0, 0.0, 0.0);
  right.body.position.x() = 0.06;
  right.body.velocity = Vec3(-1.0, 0.0, 0.0);
  FractureBody& a = system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), left);
  FractureBody& b = system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), right);
  for (int i = 0; i < 12; ++i) s.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / 240.0));
  const Vec3 p = a.fem().linearMomentum() + b.fem().linearMomentum();
  EXPECT_LE(p.norm(), 1e-10 * a.fem().totalMass());
  EXPECT_LT(a.fem().linearMomentum().x(), 0.0) << "no rebound";
  EXPECT_GT(b.fem().linearMomentum().x(), 0.0);
  EXPECT_LT(a.fem().centerOfMass().x(), b.fem().centerOfMass().x());
  // Free flight would have carried A's centre to +0.14 m, through B.
  EXPECT_LT(a.fem().centerOfMass().x(), -0.04);
}

TEST(FractureSystem, RaysHitTheSurface) {
  test::BulletScene s;
  FractureSystem system(s.world);
  FractureBody& b = system.addBody(makeBoxMesh(Vec3(0.2, 0.1, 0.2), {2, 2, 2}), softBox(0.5));
  s.world.updateAabbs();
  // Box [-0.1, 0.1] x [0.45, 0.55] x [-0.1, 0.1]: a ray down through (0.07, ., -0.03) hits y = 0.55.
  btCollisionWorld::ClosestRayResultCallback ray(btVector3(btScalar(0.07), 2, btScalar(-0.03)),
                                                btVector3(btScalar(0.07), -2, btScalar(-0.03)));
  s.world.rayTest(ray.m_rayFromWorld, ray.m_rayToWorld, ray);
  ASSERT_TRUE(ray.hasHit());
  EXPECT_EQ(ray.m_collisionObject, b.collisionObject());
  EXPECT_EQ(ray.m_collisionObject->getUserPointer(), &b);
  EXPECT_NEAR(ray.m_hitPointWorld.y(), 0.55, 1e-5);
  EXPECT_NEAR(ray.m_hitNormalWorld.y(), 1.0, 1e-5);
  // A ray beside it misses.
  btCollisionWorld::ClosestRayResultCallback miss(btVector3(btScalar(0.3), 2, 0), btVector3(btScalar(0.3), -2, 0));
  s.world.rayTest(miss.m_rayFromWorld, miss.m_rayToWorld, miss);
  EXPECT_FALSE(miss.hasHit());
}

TEST(FractureSystem, BulletMakesNoContactManifoldWithAFractureBody) {
  test::BulletScene s;
  FractureSystem system(s.world);
  system.addBody(makeBoxMesh(Vec3(0.2, 0.1, 0.2), {2, 2, 2}), softBox(0.0));
  s.add(std::make_unique<btSphereShape>(btScalar(0.05)), 1.0, btVector3(0, btScalar(0.07), 0));
  s.world.stepSimulation(btScalar(1.0 / 240.0), 1, btScalar(1.0 / 240.0));
  for (int i = 0; i < s.dispatcher.getNumManifolds(); ++i)
    EXPECT_EQ(s.dispatcher.getManifoldByIndexInternal(i)->getNumContacts(), 0);
}

TEST(FractureSystem, AddingRemovingAndDestroyingMidRunLeavesNothingBehind) {
  test::BulletScene s;
  const int before = s.world.getNumCollisionObjects();
  {
    FractureSystem system(s.world);
    FractureBody& a = system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), softBox(1.0));
    system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), softBox(2.0));
    EXPECT_EQ(s.world.getNumCollisionObjects(), before + 2);
    s.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / 240.0));
    system.removeBody(a);
    EXPECT_EQ(s.world.getNumCollisionObjects(), before + 1);
    EXPECT_EQ(system.bodies().size(), 1u);
    EXPECT_EQ(system.femWorld().bodies().size(), 1u);
    s.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / 240.0));
    system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1}), softBox(3.0));
    s.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / 240.0));
  }
  EXPECT_EQ(s.world.getNumCollisionObjects(), before);
  s.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / 240.0));
}

// FractureSystemDef::multipointPlanes and multipointConvex: Bullet's multipoint manifolds while
// the system lives, the world's own settings after; left alone when off.
int planePerturbations(test::BulletScene& s) {
  return dynamic_cast<const btConvexPlaneCollisionAlgorithm::CreateFunc&>(
             *s.config.getCollisionAlgorithmCreateFunc(CONVEX_HULL_SHAPE_PROXYTYPE, STATIC_PLANE_PROXYTYPE))
      .m_numPerturbationIterations;
}
int convexPerturbations(test::BulletScene& s) {
  return dynamic_cast<const btConvexConvexAlgorithm::CreateFunc&>(
             *s.config.getCollisionAlgorithmCreateFunc(CONVEX_HULL_SHAPE_PROXYTYPE, CONVEX_HULL_SHAPE_PROXYTYPE))
      .m_numPerturbationIterations;
}

TEST(FractureSystem, MultipointContactIsOnWhileTheSystemLivesAndRestoredAfter) {
  test::BulletScene s;
  const int plane = planePerturbations(s), convex = convexPerturbations(s);
  ASSERT_LT(plane, 3);  // Bullet's defaults: 1 and 0
  ASSERT_LT(convex, 3);
  const auto expectIterations = [&](int planeNow, int convexNow, const char* when) {
    EXPECT_EQ(planePerturbations(s), planeNow) << when;
    EXPECT_EQ(convexPerturbations(s), convexNow) << when;
  };
  {
    FractureSystem system(s.world);
    expectIterations(3, convex, "defaults: planes only");
  }
  expectIterations(plane, convex, "after the default system");
  {
    FractureSystemDef def = defaultFractureSystemDef();
    def.multipointConvex = true;
    FractureSystem system(s.world, def);
    expectIterations(3, 3, "planes and convex");
  }
  expectIterations(plane, convex, "after the convex system");
  FractureSystemDef def = defaultFractureSystemDef();
  def.multipointPlanes = false;
  FractureSystem system(s.world, def);
  expectIterations(plane, convex, "both off");
}

// What it is for: a light shard-sized tetrahedron (0.9 g, 3 cm) dropped tilted onto the ground
// at one 1/60 s tick per frame comes to rest. With one new contact point per tick it rocks from
// corner to corner, a corner up to 13 mm into the ground, and still tumbled at 6 rad/s after 3 s.
TEST(FractureSystem, MultipointContactLetsALightShardRestOnTheGroundAtSixtyHertz) {
  for (const bool multipoint : {true, false}) {
    test::BulletScene s;
    s.ground();
    FractureSystemDef def = defaultFractureSystemDef();
    def.multipointPlanes = multipoint;
    FractureSystem system(s.world, def);
    auto hull = std::make_unique<btConvexHullShape>();
    hull->setMargin(btScalar(0.001));
    const btVector3 corners[4] = {{0, 0, 0}, {btScalar(0.03), 0, btScalar(0.005)}, {btScalar(0.01), btScalar(0.003), btScalar(0.028)},
                                  {btScalar(0.012), btScalar(0.025), btScalar(0.01)}};
    btVector3 c(0, 0, 0);
    for (const btVector3& p : corners) c += p / 4;
    for (const btVector3& p : corners) hull->addPoint(p - c);
    btRigidBody* shard = s.add(std::move(hull), 0.00087, btVector3(0, btScalar(c.y() + 0.002), 0));
    shard->getWorldTransform().setRotation(btQuaternion(btVector3(1, btScalar(0.3), btScalar(0.2)).normalized(), btScalar(0.3)));
    double spin = 0.0;
    for (int f = 0; f < 120; ++f) {
      s.world.stepSimulation(btScalar(1.0 / 60.0), 1, btScalar(1.0 / 60.0));
      if (f >= 60) spin = std::max(spin, double(shard->getAngularVelocity().length()));
    }
    // At rest over the second second: under 0.1 rad/s (a corner 15 mm out moving 1.5 mm/s).
    if (multipoint) EXPECT_LT(spin, 0.1);
    else EXPECT_GT(spin, 1.0) << "Bullet's single-point manifold let it rest: the comparison shows nothing";
  }
}

TEST(FractureSystem, BadSettingsAreNamed) {
  test::BulletScene s;
  FractureSystemDef def = defaultFractureSystemDef();
  def.contact.stiffness = 0.5;
  try {
    FractureSystem system(s.world, def);
    FAIL() << "accepted contact.stiffness = 0.5";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("contact.stiffness"), std::string::npos);
  }
  def = defaultFractureSystemDef();
  def.contact.maxPushVelocity = std::nan("");
  try {
    FractureSystem system(s.world, def);
    FAIL() << "accepted contact.max_push_velocity = NaN";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("contact.max_push_velocity"), std::string::npos);
  }
  // The shards' Bullet settings: damping is a fraction per second, thresholds are speeds.
  const std::vector<std::pair<std::string, std::function<void(ShardDef&)>>> shardCases = {
      {"shards.linear_damping", [](ShardDef& d) { d.linearDamping = 1.5; }},
      {"shards.angular_damping", [](ShardDef& d) { d.angularDamping = -0.1; }},
      {"shards.linear_sleeping_threshold", [](ShardDef& d) { d.linearSleepingThreshold = std::nan(""); }},
      {"shards.angular_sleeping_threshold", [](ShardDef& d) { d.angularSleepingThreshold = -1.0; }},
  };
  for (const auto& [field, spoil] : shardCases) {
    def = defaultFractureSystemDef();
    spoil(def.shards);
    try {
      FractureSystem system(s.world, def);
      ADD_FAILURE() << "accepted a bad " << field;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  }
  def = defaultFractureSystemDef();
  def.resting.rollingFriction = -0.001;
  try {
    FractureSystem system(s.world, def);
    ADD_FAILURE() << "accepted resting.rolling_friction = -0.001";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("resting.rolling_friction"), std::string::npos) << e.what();
  }
  FractureSystem system(s.world);
  FractureBodyDef body = softBox(0.0);
  body.friction = -1.0;
  EXPECT_THROW(system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1}), body, "slab.json"), Error);
  body = softBox(0.0);
  body.body.material.density = -5.0;
  EXPECT_THROW(system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {1, 1, 1}), body, "slab.json"), Error);
}

TEST(FractureSystem, AnErrorInAStepStopsTheSystemInsteadOfUnwindingThroughBullet) {
  test::BulletScene s;
  FractureSystemDef def = defaultFractureSystemDef();
  def.integrator.maxSubstepsPerStep = 1;  // a stiff body needs many: the FEM step must refuse
  FractureSystem system(s.world, def);
  FractureBodyDef body = softBox(1.0);
  body.body.material = materialFromYoung(2500, 1e10, 0.2);
  FractureBody& b = system.addBody(makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2}), body);
  int calls = 0;
  system.setErrorCallback([&](const std::string& message) {
    ++calls;
    EXPECT_NE(message.find("max_substeps"), std::string::npos) << message;
  });
  btRigidBody* ball = s.add(std::make_unique<btSphereShape>(btScalar(0.05)), 1.0, btVector3(1, 1, 0));
  EXPECT_NO_THROW(s.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / 240.0)));
  EXPECT_TRUE(system.failed());
  EXPECT_EQ(calls, 1);
  const Points frozen = b.fem().nodes().positions;
  const btScalar y0 = ball->getCenterOfMassPosition().y();
  s.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / 240.0));
  EXPECT_EQ((b.fem().nodes().positions - frozen).norm(), 0.0);  // stopped
  EXPECT_LT(ball->getCenterOfMassPosition().y(), y0);           // Bullet goes on
  EXPECT_EQ(calls, 1);
  system.clearError();
  EXPECT_FALSE(system.failed());
}

}  // namespace
}  // namespace bf::bullet
