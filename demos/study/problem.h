#pragma once
/// \file problem.h
/// The reference problems of the speed/accuracy study (`fracture-sim study`), described
/// independently of the engine that runs them, so this project's integrators and Bullet's own
/// FEM run the same tet mesh, material, loads and observation. A problem is a set-up plus one
/// scalar observed after every step; the problem's measure turns that time series into the
/// number compared with the analytic (or reference) answer.

#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "bullet_fracture/body_def.h"
#include "bullet_fracture/material.h"
#include "bullet_fracture/tet_mesh.h"
#include "bullet_fracture/types.h"

namespace bf::study {

/// The problems. Each is a struct of its own below; this names them in the CSV.
enum class ProblemKind {
  BarWave,         ///< first longitudinal mode period of a free bar against 2 L / sqrt(E / rho)
  Cantilever,      ///< static tip deflection of a clamped beam against Euler-Bernoulli + shear
  SlabBounce,      ///< bounce height of a dropped elastic slab against the finest explicit run
  SlabBreakable,   ///< piece count of a dropped breakable slab against the finest explicit run
};

/// Name used in the CSV: "bar_wave", "cantilever", "slab_bounce", "slab_breakable".
const char* problemName(ProblemKind kind);

/// Observes one scalar from the current state: rest positions (metres, 3 x n), positions
/// (metres, 3 x n) and lumped masses (kg, n). Node count may grow (fracture).
using Observer = std::function<double(const Points& rest, const Points& x, const Eigen::VectorXd& mass)>;

/// Everything an engine needs to run one problem on one mesh.
struct ProblemSetup {
  ProblemKind kind = ProblemKind::BarWave;  ///< which problem
  TetMesh mesh;                 ///< prepared (positively oriented) mesh in world coordinates, metres
  std::array<int, 3> cells{};   ///< box cells the mesh was made with
  Material material;            ///< material (Lamé constants, damping, toughness)
  Vec3 gravity{0, 0, 0};        ///< m/s^2
  bool clamp = false;           ///< whether nodes in [clampMin, clampMax] are pinned
  Vec3 clampMin{0, 0, 0};       ///< pinned region corner, metres
  Vec3 clampMax{0, 0, 0};       ///< opposite corner, metres
  bool ground = false;          ///< a ground plane y = 0
  double groundFriction = 0.6;  ///< Coulomb coefficient of the ground, dimensionless
  double groundDampingRatio = 0.2;  ///< this project's ground spring damping ratio
  FractureDef fracture;         ///< this project's fracture settings (breakable materials only)
  Points initialVelocity;       ///< m/s (3 x n); empty: at rest
  double duration = 1.0;        ///< simulated time, s
  double blowUpDisplacement = 1.0;  ///< a node this far from rest (metres) marks the run unstable
  Observer observe;             ///< the scalar recorded after every step
};

/// What a run records.
struct Trajectory {
  std::vector<double> t;      ///< time after each step, s
  std::vector<double> value;  ///< ProblemSetup::observe after each step
  bool stable = true;         ///< false: blew up (or was refused) before the end
  double cpuSeconds = 0.0;    ///< thread CPU time of the stepping loop, s
  double simulated = 0.0;     ///< simulated time reached, s
  long steps = 0;             ///< steps (substeps) taken
  int pieces = 1;             ///< connected pieces at the end
  std::string note;           ///< why a run stopped early, or solver statistics
};

/// The bar: 1 m x 5 cm x 5 cm, E 1 MPa, nu 0.3, 1000 kg/m^3, undamped, no gravity, started in
/// its first longitudinal mode (v_x = v0 sin(pi x / L), v0 = 0.01 m/s); 1.25 analytic periods.
/// `cells` along x, and `lateral` across.
ProblemSetup barWave(int cells, int lateral);
/// Analytic first longitudinal period of the bar, 2 L / sqrt(E / rho), s (the lateral inertia
/// correction of Rayleigh, nu^2 pi^2 r_g^2 / (2 L^2) = 7e-5 here, is left out).
double barPeriod();
/// Period measured from the end displacement: the time of its second zero crossing (linear
/// interpolation between steps), which is one period for a motion starting at zero upward.
/// Returns 0 if the record has no such crossing.
double measurePeriod(const Trajectory& tr);

/// The cantilever of tests/bench/cantilever_compare.cpp (demos/study/cantilever_def.h), released
/// from rest under gravity, undamped, 1 s.
ProblemSetup cantilever(int nx, int nyz);
/// Euler-Bernoulli tip deflection under the beam's own weight plus Timoshenko's shear term:
/// q L^4 / (8 E I) + q L^2 / (2 kappa G A), kappa = 10 (1 + nu) / (12 + 11 nu), metres.
double cantileverReferenceDeflection();
/// The static deflection the tip rings around: the mean of the record between its first and
/// last upward crossing of the mean of the second half (a whole number of periods), metres.
double measureStaticDeflection(const Trajectory& tr);

/// The slab: 0.15 x 0.02 x 0.15 m, E 0.1 MPa, nu 0.25, 1000 kg/m^3, dropped flat from 0.1 m
/// (bottom above the ground) onto the ground, 0.4 s. Breakable: toughness 0.63 N times
/// (6 / nxz)^2 (the same splitting stress on every mesh) and shear damping 2.8 Pa s (the
/// standard drop of `fracture-sim calibrate` at violence 0.5, from 0.3 m); elastic:
/// unbreakable, psi 0.5 Pa s.
ProblemSetup slab(int nxz, int ny, bool breakable);
/// Drop height of the slab's centre of mass above where it rests, metres.
double slabDropHeight(bool breakable);
/// Bounce height: highest centre-of-mass height after the first impact (the first minimum),
/// above its resting height, metres.
double measureBounce(const Trajectory& tr, bool breakable);

}  // namespace bf::study
