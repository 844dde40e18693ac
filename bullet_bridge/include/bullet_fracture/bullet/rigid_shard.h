#pragma once
/// \file rigid_shard.h
/// A piece of a fracture body handed to Bullet as an ordinary rigid body.

#include <cstdint>
#include <string>
#include <memory>
#include <vector>

#include <BulletDynamics/Dynamics/btRigidBody.h>
#include <LinearMath/btDefaultMotionState.h>

#include "bullet_fracture/bullet/precision.h"
#include "bullet_fracture/types.h"

class btCollisionShape;
class btDiscreteDynamicsWorld;

BF_BULLET_BEGIN

class ShardSleepTest;

/// Surface of a shard for building a render mesh, in the rigid body's frame (its centre of
/// mass, principal axes): apply the body's world transform to draw it.
struct ShardSurface {
  std::vector<btVector3> vertices;        ///< vertex positions, metres (nVertices)
  std::vector<int> indices;               ///< triangles, counter-clockwise seen from outside (3 nTriangles)
  std::vector<std::uint8_t> crack;        ///< per triangle: 1 on a crack face, 0 on the original surface
};

/// Everything one shard is made of. Whoever holds the unique_ptr owns it all; destroying it
/// removes the body from the world it was added to (if it is still there) and frees the body,
/// its motion state and its shapes.
class RigidShard {
 public:
  /// Takes ownership of the parts; `world` is where `body` was added (nullptr if nowhere).
  RigidShard(std::unique_ptr<btRigidBody> body, std::unique_ptr<btDefaultMotionState> motionState,
             std::vector<std::unique_ptr<btCollisionShape>> shapes, ShardSurface surface,
             btDiscreteDynamicsWorld* world);
  ~RigidShard();
  RigidShard(const RigidShard&) = delete;
  RigidShard& operator=(const RigidShard&) = delete;

  /// The Bullet rigid body.
  btRigidBody* body() const { return body_.get(); }
  /// Its root collision shape (a btConvexHullShape, or a btCompoundShape of hulls).
  btCollisionShape* shape() const { return shapes_.empty() ? nullptr : shapes_.back().get(); }
  /// Its surface in the body frame.
  const ShardSurface& surface() const { return surface_; }
  /// Name of the fracture body it came from.
  const std::string& sourceName() const { return source_; }
  /// Sets the source name (the system does it on creation).
  void setSourceName(std::string name) { source_ = std::move(name); }
  /// Centre of mass of the piece in its source body's rest configuration, metres (that body's
  /// frame): where in the original object the shard came from.
  const bf::Vec3& restCentroid() const { return restCentroid_; }
  /// Sets it (the system does it on creation).
  void setRestCentroid(const bf::Vec3& c) { restCentroid_ = c; }
  /// The world the body is in, or nullptr.
  btDiscreteDynamicsWorld* world() const { return world_; }
  /// Removes the body from its world (if there), and its sleep test, without destroying
  /// anything.
  void removeFromWorld();
  /// Adds the shard's own sleep test (ShardDef::sleepSpeed) to its world as a Bullet action:
  /// the centre of mass and the ends of the two longest axes each staying within a sphere of
  /// radius `speed` * `time` (m/s, s; both > 0) for `time` make the body want sleep whatever
  /// its velocities. The body must be in the world already. The system does it on creation.
  void addSleepTest(double speed, double time);
  /// The sleep test has held for its time (false without one).
  bool sleepTestHolds() const;

 private:
  std::unique_ptr<btDefaultMotionState> motionState_;
  std::vector<std::unique_ptr<btCollisionShape>> shapes_;  // children first, root last
  std::unique_ptr<btRigidBody> body_;
  ShardSurface surface_;
  btDiscreteDynamicsWorld* world_;
  std::unique_ptr<ShardSleepTest> sleepTest_;  // an action in world_ while the body is there
  std::string source_;
  bf::Vec3 restCentroid_{0.0, 0.0, 0.0};
};

BF_BULLET_END
