#pragma once
// A game-like Bullet world for the bridge tests: its own dispatcher, broadphase and solver.
#include <memory>
#include <vector>

#include <btBulletDynamicsCommon.h>

#include "bullet_fracture/bullet/fracture_system.h"

namespace bf::test {

struct BulletScene {
  btDefaultCollisionConfiguration config;
  btCollisionDispatcher dispatcher{&config};
  btDbvtBroadphase broadphase;
  btSequentialImpulseConstraintSolver solver;
  btDiscreteDynamicsWorld world{&dispatcher, &broadphase, &solver, &config};
  std::vector<std::unique_ptr<btCollisionShape>> shapes;
  std::vector<std::unique_ptr<btDefaultMotionState>> states;
  std::vector<std::unique_ptr<btRigidBody>> bodies;

  explicit BulletScene(const btVector3& gravity = btVector3(0, btScalar(-9.81), 0)) {
    world.setGravity(gravity);
  }
  ~BulletScene() {
    for (auto& b : bodies)
      if (b->isInWorld()) world.removeRigidBody(b.get());
  }
  // Adds a rigid body owning `shape`; mass 0 is static.
  btRigidBody* add(std::unique_ptr<btCollisionShape> shape, double mass, const btVector3& position,
                   const btVector3& velocity = btVector3(0, 0, 0)) {
    btVector3 inertia(0, 0, 0);
    if (mass > 0) shape->calculateLocalInertia(btScalar(mass), inertia);
    states.push_back(std::make_unique<btDefaultMotionState>(btTransform(btQuaternion::getIdentity(), position)));
    btRigidBody::btRigidBodyConstructionInfo info(btScalar(mass), states.back().get(), shape.get(), inertia);
    bodies.push_back(std::make_unique<btRigidBody>(info));
    shapes.push_back(std::move(shape));
    btRigidBody* b = bodies.back().get();
    b->setLinearVelocity(velocity);
    world.addRigidBody(b);
    return b;
  }
  btRigidBody* ground(double height = 0.0) {
    return add(std::make_unique<btStaticPlaneShape>(btVector3(0, 1, 0), btScalar(height)), 0.0,
               btVector3(0, 0, 0));
  }
};

/// Kinetic energy of a dynamic rigid body, translation and rotation, joules.
inline double rigidKineticEnergy(const btRigidBody& rb) {
  const btVector3 w = rb.getAngularVelocity();
  const btVector3 iw = rb.getInvInertiaTensorWorld().inverse() * w;  // the angular momentum
  return 0.5 * double(rb.getLinearVelocity().length2()) / double(rb.getInvMass()) + 0.5 * double(w.dot(iw));
}

}  // namespace bf::test
