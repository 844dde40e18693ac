#include "bullet_fracture/bullet/rigid_shard.h"

#include <BulletCollision/CollisionShapes/btCollisionShape.h>
#include <BulletDynamics/Dynamics/btDiscreteDynamicsWorld.h>

#include "bullet_fracture/error.h"
#include "shard_sleep.h"

BF_BULLET_BEGIN

RigidShard::RigidShard(std::unique_ptr<btRigidBody> body,
                       std::unique_ptr<btDefaultMotionState> motionState,
                       std::vector<std::unique_ptr<btCollisionShape>> shapes, ShardSurface surface,
                       btDiscreteDynamicsWorld* world)
    : motionState_(std::move(motionState)),
      shapes_(std::move(shapes)),
      body_(std::move(body)),
      surface_(std::move(surface)),
      world_(world) {}

RigidShard::~RigidShard() { removeFromWorld(); }

void RigidShard::removeFromWorld() {
  if (world_ != nullptr && sleepTest_ != nullptr) world_->removeAction(sleepTest_.get());
  sleepTest_.reset();
  if (world_ != nullptr && body_ != nullptr && body_->isInWorld()) world_->removeRigidBody(body_.get());
  world_ = nullptr;
}

void RigidShard::addSleepTest(double speed, double time) {
  if (world_ == nullptr || body_ == nullptr || !body_->isInWorld())
    throw Error("RigidShard::addSleepTest: the body is not in a world");
  if (!(speed > 0.0) || !(time > 0.0))
    throw Error("RigidShard::addSleepTest: speed and time must be > 0");
  if (sleepTest_ != nullptr) world_->removeAction(sleepTest_.get());
  sleepTest_ = std::make_unique<ShardSleepTest>(*body_, speed, time);
  world_->addAction(sleepTest_.get());
}

bool RigidShard::sleepTestHolds() const {
  return sleepTest_ != nullptr && sleepTest_->settled();
}

BF_BULLET_END
