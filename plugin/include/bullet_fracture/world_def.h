#pragma once
/// \file world_def.h
/// Settings of a simulation world: gravity, ground, integrator. Start from defaultWorldDef()
/// and change what you need, as with Box2D's b2DefaultWorldDef().

#include <string>

#include "bullet_fracture/types.h"

namespace bf {

/// Explicit time-integration scheme.
enum class ExplicitScheme {
  SymplecticEuler,  ///< v += dt a(x, v); x += dt v. One force evaluation per substep.
  VelocityVerlet,   ///< kick-drift-kick; forces at the half-step velocity. One evaluation.
};

/// Which integrator World::step uses.
enum class IntegratorType {
  Explicit,  ///< ExplicitScheme substeps below the stability limit (IntegratorDef::scheme)
  Implicit,  ///< backward Euler, Newton iterations, block-Jacobi preconditioned CG
};

/// A ground half-space {x : normal . x >= height} that pushes nodes out with a penalty spring
/// and Coulomb friction.
struct GroundDef {
  bool enabled = false;        ///< whether there is a ground at all
  Vec3 normal{0.0, 1.0, 0.0};  ///< outward unit normal of the ground (normalised on validation)
  double height = 0.0;         ///< plane offset along the normal, metres
  double friction = 0.6;       ///< Coulomb friction coefficient, dimensionless (>= 0)
  /// Penalty stiffness per unit nodal mass, 1/s^2: a resting node sinks g / stiffness
  /// (1e6: 10 micrometres under 9.81 m/s^2). Its frequency sqrt(stiffness) bounds the step.
  double stiffness = 1.0e6;
  double dampingRatio = 0.5;   ///< damping ratio of the penalty spring, dimensionless [0, 1]
};

/// Time-integration settings.
struct IntegratorDef {
  IntegratorType type = IntegratorType::Explicit;  ///< explicit or implicit
  ExplicitScheme scheme = ExplicitScheme::SymplecticEuler;  ///< explicit scheme
  /// Explicit only. Fixed substep, seconds; 0 picks it from the stability limit times
  /// `safety`. World::step throws bf::Error (naming integrator.dt) when a fixed step is above
  /// the current stability limit of a body, unless allowUnstableDt is set.
  double fixedDt = 0.0;
  /// Explicit only: accept a fixed step above the stability limit (it may blow up; the runner
  /// then stops with exit status 3).
  bool allowUnstableDt = false;
  /// Explicit only. Fraction of the stability limit used for automatic substeps, (0, 1].
  double safety = 0.5;
  /// Largest number of substeps in one World::step(); more throws instead of hanging.
  long maxSubstepsPerStep = 50'000'000;
  /// Implicit only. Longest substep, seconds (> 0): World::step(dt) takes ceil(dt / implicitDt)
  /// equal backward-Euler substeps (also no longer than a SubstepListener allows).
  double implicitDt = 1.0 / 60.0;
  /// Implicit only. Newton iterations per substep (>= 1); fewer are taken when the residual
  /// has already dropped below cgTolerance times its first value.
  int newtonIterations = 1;
  /// Implicit only. Conjugate-gradient stopping rule: preconditioned residual norm relative to
  /// that of the right-hand side, in (0, 1).
  double cgTolerance = 1e-4;
  /// Implicit only. Most CG iterations per Newton iteration (>= 1); the iterate reached is used
  /// if the tolerance was not met (counted in ImplicitStats::cgUnconverged).
  int cgMaxIterations = 1000;
  /// Implicit only. Newton iterations (>= 1) one coarse space of CG's preconditioner serves:
  /// its Galerkin matrix, assembled and factorised, is kept while the body's mesh, its
  /// constraints and the number of rigid bodies touching it stay the same, and rebuilt after
  /// this many uses (1: every iteration), or sooner when a solve takes half as many
  /// iterations again as the first one with it. A kept space is still a definite
  /// preconditioner, so CG meets cgTolerance as before, in a few more iterations; each use
  /// saves a rebuild (about 1.8 ms at 10k tets).
  int coarseReuse = 4;
  /// Implicit only. Largest change of an element's deformation gradient F (its largest entry,
  /// dimensionless, >= 0) since its Newton-matrix blocks were computed for which they are put
  /// again instead of computed (a lagged Jacobian: the forces are always exact). The blocks
  /// then differ from exact ones by about twice this relatively, the order of cgTolerance;
  /// elements at rest or in translation keep theirs (on the shattered 10k-tet slab the
  /// Newton matrix of a settled frame takes 1.4 ms instead of 4.2). 0: every element every
  /// Newton iteration.
  double stiffnessReuse = 1e-4;
  /// Explicit, automatic substeps only: error control. The largest velocity error a substep
  /// may make, m/s (>= 0; 0, the default: off). A substep's error is estimated from the
  /// change of the accelerations a = f / m between two force evaluations h apart, as
  /// (h / 2) max over nodes |a(t + h) - a(t)|: the difference between the Euler and the
  /// trapezoidal velocity update (symplectic Euler's local velocity error; an upper estimate
  /// of velocity Verlet's, which is of higher order). The
  /// substeps then shrink below safety times the stability limit where accelerations change
  /// fast (an impact, a contact starting) and grow back (at most doubling each substep) to
  /// that limit where they do not. World::lastErrorEstimate() reports the estimates.
  double errorTolerance = 0.0;
};

/// Contact between FEM bodies and between the pieces of one body (method.md section 6): where
/// two tetrahedra overlap, a penalty force proportional to the overlap volume acts at the
/// overlap's centroid along the contact normal, equal and opposite on the two, with damping
/// and Coulomb friction. The stiffness is set from the substep so the contact is stable by
/// construction: for a pair of tets with masses m_a, m_b the force per unit penetration is at
/// most stiffness * m_eff * (2/h)^2 (m_eff = m_a m_b / (m_a + m_b)), stiffness times the
/// explicit stability bound of that mass on that spring.
struct FemContactDef {
  bool enabled = true;        ///< false: bodies and pieces pass through each other
  double stiffness = 0.1;     ///< fraction of the substep's stability bound, (0, 1]
  double dampingRatio = 0.3;  ///< damping ratio of the normal spring, [0, 1]
  double friction = 0.5;      ///< Coulomb friction coefficient, dimensionless (>= 0)
};

/// Everything a World needs besides its bodies.
struct WorldDef {
  Vec3 gravity{0.0, -9.81, 0.0};  ///< gravitational acceleration, m/s^2
  GroundDef ground;               ///< optional ground plane
  IntegratorDef integrator;       ///< time stepping
  FemContactDef contact;          ///< contact between bodies and between pieces
  /// Inversion guard: elements whose det F falls below guardSingularValue^3 get their elastic
  /// force from the singular values of F clamped at this value, with a linear restoring term
  /// below it (after Irving, Teran & Fedkiw 2004), so an inverted element pushes back out.
  double guardSingularValue = 0.6;
  /// Threads for the element loops (the explicit force loop; the implicit solver's residual,
  /// matrix-free product and preconditioner assembly), >= 1. Any count gives the same result
  /// bit for bit: elements are evaluated into per-element buffers and gathered into nodes in
  /// ascending element order, as the one-thread loop adds them. 1 (the default) runs the
  /// serial loops and starts no thread. Scene key `threads`; `fracture-sim run --threads N`.
  int threads = 1;
};

/// A WorldDef with the defaults above: gravity -9.81 along y, no ground, automatic symplectic
/// Euler at half the stability limit.
WorldDef defaultWorldDef();

/// Throws bf::Error naming the field if a setting is not finite or out of range.
void validateWorldDef(const WorldDef& def);

}  // namespace bf
