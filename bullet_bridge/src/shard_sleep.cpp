#include "shard_sleep.h"

#include <algorithm>

#include <BulletCollision/CollisionShapes/btCollisionShape.h>

BF_BULLET_BEGIN

ShardSleepTest::ShardSleepTest(btRigidBody& body, double speed, double time)
    : body_(body),
      maxMovement_(btScalar(speed * time)),
      time_(btScalar(time)),
      linear_(body.getLinearSleepingThreshold()),
      angular_(body.getAngularSleepingThreshold()) {
  btVector3 lo, hi;
  body.getCollisionShape()->getAabb(btTransform::getIdentity(), lo, hi);
  const btVector3 half = btScalar(0.5) * (hi - lo);
  const int shortest = half.minAxis();
  int k = 0;
  for (int a = 0; a < 3; ++a) {
    if (a == shortest) continue;
    ends_[k] = btVector3(0, 0, 0);
    ends_[k][a] = half[a];
    ++k;
  }
  reset();
}

void ShardSleepTest::points(btVector3 out[3]) const {
  const btTransform& t = body_.getWorldTransform();
  out[0] = t.getOrigin();
  out[1] = t * ends_[0];
  out[2] = t * ends_[1];
}

void ShardSleepTest::reset() {
  btVector3 p[3];
  points(p);
  for (int i = 0; i < 3; ++i) spheres_[i] = Sphere{p[i], 0};
  timer_ = 0;
  if (settled_) {
    body_.setSleepingThresholds(linear_, angular_);
    body_.setDeactivationTime(0);
  }
  settled_ = false;
}

void ShardSleepTest::updateAction(btCollisionWorld*, btScalar dt) {
  const bool active = body_.isActive();
  if (!active) {
    wasActive_ = false;
    return;
  }
  if (!wasActive_) {
    // Just woken (or new): start again from here.
    wasActive_ = true;
    reset();
    return;
  }
  btVector3 p[3];
  points(p);
  for (int i = 0; i < 3; ++i) {
    Sphere& s = spheres_[i];
    const btVector3 d = p[i] - s.centre;
    const btScalar len = d.length();
    if (len > s.radius) {
      // The smallest sphere holding the old one and the point.
      const btScalar r = btScalar(0.5) * (s.radius + len);
      s.centre += d * ((r - s.radius) / len);
      s.radius = r;
    }
    if (s.radius > maxMovement_) {
      reset();
      return;
    }
  }
  timer_ += dt;
  if (timer_ >= time_ && !settled_) {
    settled_ = true;
    // Bullet's own test then counts every tick as slow: the body wants sleep from this tick on.
    body_.setSleepingThresholds(btScalar(BT_LARGE_FLOAT), btScalar(BT_LARGE_FLOAT));
  }
  if (settled_) body_.setDeactivationTime(std::max(body_.getDeactivationTime(), gDeactivationTime));
}

BF_BULLET_END
