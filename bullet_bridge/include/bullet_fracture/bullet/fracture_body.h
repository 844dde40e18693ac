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
class RestMesh;

/// Settings of one fracture body in a Bullet world.
struct FractureBodyDef {
  bf::BodyDef body;          ///< material, placement, initial motion, constraints, fracture settings
  double friction = 0.5;     ///< Coulomb friction coefficient, combined with the rigid body's by product (>= 0)
  /// Restitution in [0, 1], combined with the rigid body's by product; it sets the contact
  /// damping ratio (0: critically damped contact, 1: undamped).
  double restitution = 0.0;
  /// Hand small or settled pieces of this body to Bullet as rigid bodies (FractureSystemDef::shards).
  bool rigidShards = true;
  /// While the FEM body sleeps (body.sleep), Bullet sees it as a static triangle mesh of its
  /// surface (FractureBody::restObject()): rigid bodies resting on it are solved by Bullet
  /// alone, in one solve with their other contacts, and can sleep with it. Resting so, it is
  /// woken by a moving kinematic body, or by an awake dynamic rigid body reaching it that was
  /// not near it when it fell asleep or has kinetic energy above (1/2) M body.sleep.speed^2
  /// (M its mass: enough to give it its sleep speed); the others (its own shards jittering in
  /// a crater, a ball at rest in it) rest on the mesh without waking it. false: a sleeping
  /// body keeps its coupling, and any awake rigid body reaching it wakes it.
  bool staticWhenAsleep = true;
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
  /// While the body sleeps as a static mesh (FractureBodyDef::staticWhenAsleep), the static
  /// collision object Bullet resolves contacts with: its surface where it fell asleep, the
  /// body's friction and restitution, its user pointer this FractureBody. nullptr otherwise.
  btCollisionObject* restObject() const;

 private:
  friend class FractureSystem;
  bf::FemBody& fem_;
  FractureBodyDef def_;
  std::unique_ptr<FemSurfaceShape> shape_;
  std::unique_ptr<btCollisionObject> object_;
  std::unique_ptr<RestMesh> rest_;  // while resting as a static mesh
  int rigidShards_ = 0;
  int lastPieceCount_ = 1;
};

BF_BULLET_END
