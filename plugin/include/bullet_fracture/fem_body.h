#pragma once
/// \file fem_body.h
/// A deformable body of linear tetrahedra (O'Brien & Hodgins 1999, deformation only). It owns
/// rest data (topology, Dm^-1, rest volume, material) apart from runtime state (positions,
/// velocities, forces), each as its own array, and steps them with an explicit scheme.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "bullet_fracture/body_def.h"
#include "bullet_fracture/material.h"
#include "bullet_fracture/tet_mesh.h"
#include "bullet_fracture/types.h"
#include "bullet_fracture/world_def.h"

namespace bf {

/// Per-element rest data: computed when the body is made, rebuilt only where remeshing changes
/// elements.
struct ElementRest {
  std::vector<Tet> tets;           ///< corner node indices (nTets)
  std::vector<Mat3> dmInv;         ///< Dm^-1 = rows 1..3 of B, 1/m (nTets)
  std::vector<double> volume;      ///< rest volume, m^3 (nTets)
  std::vector<double> minAltitude; ///< smallest rest altitude, metres (nTets)
};

/// Per-node state. Rest positions and masses are rest data; the rest changes every substep.
struct NodeState {
  Points restPositions;     ///< material (rest) positions, metres (3 x nNodes)
  Points positions;         ///< world positions, metres (3 x nNodes)
  Points velocities;        ///< velocities, m/s (3 x nNodes)
  Points forces;            ///< total force of the last evaluation, newtons (3 x nNodes)
  Eigen::VectorXd mass;     ///< lumped mass sum(rho vol / 4), kg (nNodes)
  Eigen::VectorXd invMass;  ///< 1 / mass, 1/kg (nNodes)
};

/// Environment of one force evaluation.
struct ForceContext {
  Vec3 gravity{0.0, 0.0, 0.0};    ///< m/s^2
  const GroundDef* ground = nullptr;  ///< ground or nullptr
  double dt = 0.0;                ///< substep, seconds (caps friction so it cannot reverse motion)
  double guardSingularValue = 0.6;  ///< inversion guard threshold (WorldDef)
};

/// Per-element output fields (for VTU).
struct ElementFields {
  Points principalStress;               ///< principal stresses, ascending, Pa (3 x nTets)
  Eigen::VectorXd energyDensity;        ///< elastic energy per rest volume, J/m^3 (nTets)
  Eigen::VectorXd quality;              ///< current kernels::tetQuality (nTets)
};

/// A deformable tetrahedral body.
class FemBody {
 public:
  /// Makes a body from a mesh in its own frame (checked and oriented with prepareMesh(); throws
  /// bf::Error naming `source`) and a validated BodyDef. Rest positions are the mesh nodes; world
  /// positions are rotation * rest + position.
  FemBody(TetMesh mesh, const BodyDef& def, const std::string& source = "mesh");

  /// Label from the BodyDef.
  const std::string& name() const { return name_; }
  /// Material constants.
  const Material& material() const { return material_; }
  /// Node count.
  int nodeCount() const { return static_cast<int>(nodes_.positions.cols()); }
  /// Element count.
  int elementCount() const { return static_cast<int>(rest_.tets.size()); }
  /// Tets reoriented when the mesh was prepared.
  int reorientedOnLoad() const { return reoriented_; }

  /// Rest data (read-only).
  const ElementRest& rest() const { return rest_; }
  /// Node state (read-only).
  const NodeState& nodes() const { return nodes_; }
  /// World positions, metres (3 x nNodes); writable for tests and adapters.
  Points& positions() {
    forcesValid_ = false;
    return nodes_.positions;
  }
  /// Velocities, m/s (3 x nNodes); writable for tests and adapters.
  Points& velocities() {
    forcesValid_ = false;
    return nodes_.velocities;
  }

  /// Evaluates internal (elastic + damping), gravity and ground forces into nodes().forces.
  void computeForces(const ForceContext& ctx);
  /// Advances by one substep dt (seconds) at time t (seconds) with the given scheme.
  void substep(double t, double dt, ExplicitScheme scheme, const ForceContext& ctx);

  /// Largest stable explicit substep without a safety factor, seconds: the smaller of the
  /// central-difference limit of the highest mode (bounded from above by Gershgorin's theorem
  /// on the rest stiffness and damping over the lumped masses) and the ground spring's limit.
  double stableTimeStep(const GroundDef* ground) const;

  /// Total mass, kg.
  double totalMass() const;
  /// Centre of mass, metres.
  Vec3 centerOfMass() const;
  /// Linear momentum, kg m/s.
  Vec3 linearMomentum() const;
  /// Angular momentum about the world origin, kg m^2/s.
  Vec3 angularMomentum() const;
  /// Kinetic energy, joules.
  double kineticEnergy() const;
  /// Elastic (strain) energy, joules.
  double elasticEnergy() const;
  /// Gravitational potential energy -m g.x, joules.
  double potentialEnergy(const Vec3& gravity) const;
  /// Smallest current tet quality (kernels::tetQuality) over all elements.
  double minQuality() const;
  /// Elements with det F <= 0 now.
  int invertedCount() const;
  /// Elements the inversion guard handled in the last force evaluation.
  int guardedLastEvaluation() const { return guarded_; }
  /// Per-element stresses, energy density and quality at the current state.
  ElementFields elementFields() const;
  /// Boundary triangles of the rest topology (outward winding).
  const std::vector<Tri>& surface() const { return surface_; }

 private:
  struct Constraint {
    NodeConstraintDef def;
    std::vector<std::int32_t> nodes;  // sorted node indices inside the region at creation
  };

  void computeStabilityBounds();
  void applyConstraints(double t);
  void addGroundForces(const GroundDef& g, double dt);

  std::string name_;
  Material material_;
  int reoriented_ = 0;
  ElementRest rest_;
  NodeState nodes_;
  std::vector<Constraint> constraints_;
  std::vector<std::uint8_t> driven_;  // per node: 1 while a constraint prescribes its velocity
  std::vector<Tri> surface_;
  double omegaMaxSq_ = 0.0;          // bound on the largest squared angular frequency, 1/s^2
  double dampingRatioAtMax_ = 0.0;   // damping ratio of that mode
  bool damped_ = false;
  bool forcesValid_ = false;  // Verlet reuses the force of the previous substep
  int guarded_ = 0;
};

}  // namespace bf
