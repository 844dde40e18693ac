#pragma once
// A shard's own sleep test (ShardDef::sleepSpeed): Bullet's rule puts a body to sleep only
// when its velocities stay below the thresholds, which a small shard jammed between others
// never does (each tick's contact kick spins it at several rad/s while it goes nowhere). This
// test looks at where the shard goes instead, as Jolt Physics does: three points of the shard
// (its centre of mass and the ends of its two longest axes) each stay within a sphere of radius
// speed * time for `time` seconds. A shard that passes is made to want sleep in Bullet's terms;
// Bullet's islands still put it to sleep only with every body it touches.

#include <BulletDynamics/Dynamics/btActionInterface.h>
#include <BulletDynamics/Dynamics/btRigidBody.h>

#include "bullet_fracture/bullet/precision.h"

BF_BULLET_BEGIN

class ShardSleepTest : public btActionInterface {
 public:
  // Tests `body` (whose world transform is its centre of mass and principal axes); `speed`
  // m/s > 0, `time` s > 0. The body's own sleeping thresholds are what it returns to when the
  // test fails.
  ShardSleepTest(btRigidBody& body, double speed, double time);

  // Runs after Bullet integrated the tick and before it updates activation states.
  void updateAction(btCollisionWorld* world, btScalar dt) override;
  void debugDraw(btIDebugDraw*) override {}

  // The test has held for `time` (the body wants sleep by it).
  bool settled() const { return settled_; }

 private:
  struct Sphere {
    btVector3 centre{0, 0, 0};
    btScalar radius = 0;
  };
  void points(btVector3 out[3]) const;
  void reset();

  btRigidBody& body_;
  btScalar maxMovement_;    // sphere radius beyond which the test starts again, metres
  btScalar time_;           // seconds the points must stay within their spheres
  btVector3 ends_[2];       // the two longest half axes of the shape's bounds, body frame
  btScalar linear_, angular_;  // the body's own sleeping thresholds
  Sphere spheres_[3];
  btScalar timer_ = 0;
  bool settled_ = false;
  bool wasActive_ = false;
};

BF_BULLET_END
