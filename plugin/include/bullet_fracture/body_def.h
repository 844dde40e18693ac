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

/// Fracture settings of a body (O'Brien & Hodgins 1999, sections 3-4 of method.md). A body
/// whose material is unbreakable, or with `enabled` false, runs no fracture pass at all.
struct FractureDef {
  bool enabled = true;  ///< false: never fractures, whatever the toughness
  /// Most node splits per body per substep, crack-tip re-evaluations included (>= 1).
  int maxSplitsPerStep = 64;
  /// Rounds of re-evaluating the new crack-front nodes within one substep, so a fast crack can
  /// cross several elements in one step (>= 0; 0: only nodes found at the start of the pass).
  int maxCrackTipRounds = 8;
  /// A vertex closer to the fracture plane than this fraction of its distance to the splitting
  /// node is snapped onto the plane (the plane passes through it), in [0, 0.5).
  double snapDistance = 0.2;
  /// An edge crossing closer to an end than this fraction of the edge snaps to that end, so no
  /// sliver is cut off, in [0, 0.5).
  double snapEdge = 0.25;
  /// No element of kernels::tetQuality below this is created; a split that would make one is
  /// snapped further or, failing that, not made. In (0, 1).
  double qualityFloor = 0.1;
  /// No element whose smallest altitude is below this fraction of the smallest altitude of the
  /// body's original mesh is created (snapped or refused like a poor element), in (0, 1). It
  /// stops a crack tip from refining the mesh without end, which would shrink the stable step
  /// with the element size.
  double sizeFloor = 0.05;
  /// Nodes whose cheap upper bound on the separation eigenvalue (from the last force
  /// evaluation, one substep old) is below this fraction of the smallest toughness are skipped,
  /// in (0, 1]. Smaller is more conservative.
  double candidateMargin = 0.5;
};

/// When a body at rest goes to sleep (is not stepped until something wakes it; see
/// FemBody::isSleeping and FemBody::wake). The test is on velocities, not forces, so a body
/// resting on the ground, whose contact springs never stop pushing, still falls asleep.
struct SleepDef {
  bool enabled = true;  ///< false: never sleeps
  /// A body whose every node is slower than this, m/s (> 0) ...
  double speed = 0.01;
  /// ... or whose nodes' mass-weighted rms speed, sqrt(2 KE / M), is below this, m/s (>= 0;
  /// 0: the first test alone). In the shatter benchmark's many-shard craters the fastest nodes,
  /// jostled by shards jammed against them, were light ones (1/6 to 1/15 of the mean node mass)
  /// at 2-7 cm/s while the slab's rms speed was 0.2-2 mm/s, and kept it awake for ever ...
  double rmsSpeed = 0.001;
  /// ... for this long without a break, seconds (> 0), falls asleep. A body with an active
  /// constraint of non-zero velocity never does.
  double time = 0.5;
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
  FractureDef fracture;                 ///< fracture settings (used if the material can break)
  /// Contact between this body's own pieces and across its cracks (WorldDef::contact), once
  /// it has fractured or has more than one piece; a whole, unbroken body never tests itself
  /// (its own folding is not detected). Contact with other bodies is on
  /// whenever WorldDef::contact is.
  bool selfContact = true;
  /// false: the strain-rate damping term (the material's phi, psi) is not evaluated at all:
  /// no damping stress in the force loop, no damping matrix in the implicit solver, and the
  /// stability limit of an undamped body. true (default): damping as the material says (a
  /// material with phi = psi = 0 pays nothing either way).
  bool damping = true;
  SleepDef sleep;                       ///< when the body sleeps at rest
};

/// A BodyDef with the defaults above (a 1000 kg/m^3, 1 MPa shear solid at the origin, at rest).
BodyDef defaultBodyDef();

/// Rotation from Euler angles in degrees, applied about x, then y, then z (R = Rz Ry Rx).
Mat3 rotationFromEulerDegrees(const Vec3& degrees);

}  // namespace bf
