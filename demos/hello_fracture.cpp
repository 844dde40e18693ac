// A minimal Bullet program with a breakable slab: the game's own world, a ground, a slab of
// brittle material resting on two supports, a heavy ball dropped on it, and the pieces printed.
#include <cstdio>
#include <memory>

#include <btBulletDynamicsCommon.h>

#include "bullet_fracture/bullet/fracture_system.h"
#include "bullet_fracture/tet_mesh.h"

int main() {
  // The game's world, exactly as it would be without the plugin.
  btDefaultCollisionConfiguration config;
  btCollisionDispatcher dispatcher(&config);
  btDbvtBroadphase broadphase;
  btSequentialImpulseConstraintSolver solver;
  btDiscreteDynamicsWorld world(&dispatcher, &broadphase, &solver, &config);
  world.setGravity(btVector3(0, -9.81f, 0));

  btStaticPlaneShape groundShape(btVector3(0, 1, 0), 0);
  btRigidBody ground(0, nullptr, &groundShape);
  world.addRigidBody(&ground);
  btBoxShape supportShape(btVector3(0.05f, 0.1f, 0.3f));  // two blocks the slab lies across
  btRigidBody left(0, nullptr, &supportShape), right(0, nullptr, &supportShape);
  left.setWorldTransform(btTransform(btQuaternion::getIdentity(), btVector3(-0.25f, 0.1f, 0)));
  right.setWorldTransform(btTransform(btQuaternion::getIdentity(), btVector3(0.25f, 0.1f, 0)));
  world.addRigidBody(&left);
  world.addRigidBody(&right);

  // The plugin: attach once, add fracture bodies. It steps inside world.stepSimulation().
  bf::bullet::FractureSystem fracture(world);
  bf::bullet::FractureBodyDef slab = bf::bullet::defaultFractureBodyDef();
  slab.body.material = bf::materialPreset("terracotta_paper");
  slab.body.material.toughness = 300.0;  // newtons; lower breaks more easily
  slab.body.fracture.snapDistance = slab.body.fracture.snapEdge = 0.45;  // fewer slivers
  slab.body.fracture.qualityFloor = 0.3;
  slab.body.position = bf::Vec3(0, 0.225, 0);
  fracture.addBody(bf::makeBoxMesh(bf::Vec3(0.6, 0.05, 0.3), {12, 2, 6}), slab, "slab");
  fracture.setPieceCallback([](const bf::bullet::PieceEvent& e) {
    std::printf("%s broke: %d pieces\n", e.body->name().c_str(), e.pieces);
  });

  // A 10 kg ball falling from half a metre.
  btSphereShape ballShape(0.06f);
  btVector3 inertia;
  ballShape.calculateLocalInertia(10, inertia);
  btDefaultMotionState ballState(btTransform(btQuaternion::getIdentity(), btVector3(0, 0.8f, 0)));
  btRigidBody ball(btRigidBody::btRigidBodyConstructionInfo(10, &ballState, &ballShape, inertia));
  world.addRigidBody(&ball);

  for (int frame = 0; frame < 30; ++frame) world.stepSimulation(1.0f / 60, 10, 1.0f / 240);

  const bf::bullet::FractureBody& b = *fracture.bodies().front();
  std::printf("after 0.5 s: %d FEM pieces, %d tets, %d shards handed to Bullet, ball at y = %.3f m\n",
              b.fem().pieceCount(), b.fem().elementCount(), fracture.rigidShardCount(),
              double(ball.getCenterOfMassPosition().y()));
  world.removeRigidBody(&ball);
  world.removeRigidBody(&right);
  world.removeRigidBody(&left);
  world.removeRigidBody(&ground);
  return 0;
}
