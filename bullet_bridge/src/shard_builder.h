#pragma once
// A piece taken out of a fracture body, as a Bullet rigid body with the piece's mass, centre of
// mass, inertia tensor (from its tetrahedra) and momentum.

#include <memory>

#include "bullet_fracture/bullet/fracture_system.h"
#include "bullet_fracture/bullet/precision.h"
#include "bullet_fracture/bullet/rigid_shard.h"
#include "bullet_fracture/fem_body.h"

BF_BULLET_BEGIN

// What the hand-off computed in double precision, before it became btScalar (for tests).
struct ShardState {
  double mass = 0.0;                      // kg
  bf::Vec3 centerOfMass{0, 0, 0};         // metres, world
  bf::Mat3 inertia = bf::Mat3::Zero();    // about the centre of mass, world axes, kg m^2
  bf::Mat3 frame = bf::Mat3::Identity();  // principal axes (columns), a proper rotation
  bf::Vec3 velocity{0, 0, 0};             // m/s
  bf::Vec3 angularVelocity{0, 0, 0};      // rad/s, world
  bool compound = false;                  // several convex parts
  bool currentShape = false;              // shaped as the piece is now (else its rest shape)
};

// Builds the shard (not yet in a world). `state` receives the numbers it was built from.
// `world` is where the caller will add it (the shard removes itself from there when destroyed).
std::unique_ptr<RigidShard> buildShard(const bf::ExtractedPiece& piece, const ShardDef& def,
                                       double friction, double restitution,
                                       btDiscreteDynamicsWorld* world, ShardState* state);

BF_BULLET_END
