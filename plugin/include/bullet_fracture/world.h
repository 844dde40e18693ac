#pragma once
/// \file world.h
/// A set of deformable bodies stepped together under one gravity, ground and integrator.

#include <cstdint>
#include <memory>
#include <vector>

#include "bullet_fracture/fem_body.h"
#include "bullet_fracture/world_def.h"

namespace bf {

/// Owns bodies and advances them in explicit substeps chosen from the stability limit.
class World {
 public:
  /// Validates `def` (throws bf::Error naming the field).
  explicit World(const WorldDef& def = defaultWorldDef());

  /// Adds a body made from `mesh` (in its own frame) and `def`; throws bf::Error naming `source`
  /// for a bad mesh or field. The world owns the body; the reference stays valid until the
  /// world is destroyed.
  FemBody& addBody(TetMesh mesh, const BodyDef& def, const std::string& source = "mesh");

  /// Advances every body by `dt` seconds (> 0) in equal substeps no longer than substep().
  /// Throws bf::Error if that would take more than IntegratorDef::maxSubstepsPerStep substeps.
  void step(double dt);

  /// The substep the world uses, seconds: IntegratorDef::fixedDt, or safety times the smallest
  /// body stability limit.
  double substep() const;
  /// Simulated time, seconds.
  double time() const { return time_; }
  /// Substeps taken so far.
  std::int64_t substepCount() const { return substeps_; }
  /// Settings.
  const WorldDef& def() const { return def_; }
  /// Bodies, in the order they were added.
  const std::vector<std::unique_ptr<FemBody>>& bodies() const { return bodies_; }

 private:
  WorldDef def_;
  std::vector<std::unique_ptr<FemBody>> bodies_;
  double time_ = 0.0;
  std::int64_t substeps_ = 0;
};

}  // namespace bf
