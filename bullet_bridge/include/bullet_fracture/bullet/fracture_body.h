#pragma once
/// \file fracture_body.h
/// A deformable, breakable body living in a Bullet world.

#include <memory>
#include <string>

#include "bullet_fracture/body_def.h"
#include "bullet_fracture/bullet/precision.h"
#include "bullet_fracture/fem_body.h"

class btCollisionObject;

BF_BULLET_BEGIN

class FemSurfaceShape;
class RestingContact;

/// Settings of one fracture body in a Bullet world.
struct FractureBodyDef {
  bf::BodyDef body;          ///< material, placement, initial motion, constraints, fracture settings
  double friction = 0.5;     ///< Coulomb friction coefficient, combined with the rigid body's by product (>= 0)
  /// Restitution in [0, 1], combined with the rigid body's by product; it sets the contact
  /// damping ratio (0: critically damped contact, 1: undamped).
  double restitution = 0.0;
  /// Hand small or settled pieces of this body to Bullet as rigid bodies (FractureSystemDef::shards).
  bool rigidShards = true;
};

/// Defaults.
FractureBodyDef defaultFractureBodyDef();

/// One fracture body: the FEM body plus the collision object that makes it visible to Bullet
/// queries. Made and owned by FractureSystem.
class FractureBody {
 public:
  /// Use FractureSystem::addBody().
  FractureBody(bf::FemBody& fem, const FractureBodyDef& def);
  ~FractureBody();
  FractureBody(const FractureBody&) = delete;
  FractureBody& operator=(const FractureBody&) = delete;

  /// The FEM body (nodes, elements, pieces, fracture statistics).
  bf::FemBody& fem() { return fem_; }
  /// The FEM body, read-only.
  const bf::FemBody& fem() const { return fem_; }
  /// Label.
  const std::string& name() const { return fem_.name(); }
  /// Settings it was made with.
  const FractureBodyDef& def() const { return def_; }
  /// The collision object in the Bullet world: ray and convex-sweep tests hit its surface, its
  /// bounds follow it in the broadphase, and Bullet never resolves contacts with it (the
  /// fracture system does, through FCL and its own penalty forces). Its user pointer is this
  /// FractureBody.
  btCollisionObject* collisionObject() const { return object_.get(); }
  /// Recomputes the collision object's bounds from the nodes (the system calls it every step).
  void updateBounds();
  /// Pieces handed to Bullet so far.
  int rigidShardCount() const { return rigidShards_; }
  /// Asleep and held as a static body in Bullet's own solver (FractureSystemDef::resting):
  /// its contacts with rigid bodies are Bullet contact points until it wakes.
  bool heldByBullet() const { return heldByBullet_; }

 private:
  friend class FractureSystem;
  friend class RestingContact;
  bf::FemBody& fem_;
  FractureBodyDef def_;
  std::unique_ptr<FemSurfaceShape> shape_;
  std::unique_ptr<btCollisionObject> object_;
  int rigidShards_ = 0;
  int lastPieceCount_ = 1;
  bool heldByBullet_ = false;
};

BF_BULLET_END
