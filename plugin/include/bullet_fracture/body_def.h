#pragma once
/// \file body_def.h
/// Settings of one deformable body: material, placement, initial motion, constraints.

#include <limits>
#include <string>
#include <vector>

#include "bullet_fracture/material.h"
#include "bullet_fracture/types.h"

namespace bf {

/// Nodes inside an axis-aligned box (world coordinates at the time the body is created) move at
/// a prescribed velocity between `start` and `end`; velocity zero pins them. Outside that
/// window they are free.
struct NodeConstraintDef {
  Vec3 regionMin{0.0, 0.0, 0.0};  ///< box corner, metres (world, time of creation)
  Vec3 regionMax{0.0, 0.0, 0.0};  ///< opposite box corner, metres
  Vec3 velocity{0.0, 0.0, 0.0};   ///< prescribed velocity, m/s
  double start = 0.0;             ///< first time it applies, seconds
  double end = std::numeric_limits<double>::infinity();  ///< time it stops applying, seconds
};

/// Settings of a deformable body.
struct BodyDef {
  std::string name = "body";            ///< label for output
  Material material;                    ///< material constants (validated on creation)
  Vec3 position{0.0, 0.0, 0.0};         ///< translation of the mesh, metres
  Mat3 rotation = Mat3::Identity();     ///< rotation of the mesh about its own origin
  Vec3 velocity{0.0, 0.0, 0.0};         ///< initial linear velocity, m/s
  Vec3 angularVelocity{0.0, 0.0, 0.0};  ///< initial angular velocity about the centre of mass, rad/s
  std::vector<NodeConstraintDef> constraints;  ///< pinned or driven node regions
};

/// A BodyDef with the defaults above (a 1000 kg/m^3, 1 MPa shear solid at the origin, at rest).
BodyDef defaultBodyDef();

/// Rotation from Euler angles in degrees, applied about x, then y, then z (R = Rz Ry Rx).
Mat3 rotationFromEulerDegrees(const Vec3& degrees);

}  // namespace bf
