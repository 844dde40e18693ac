#pragma once
// Shared test helpers: random irregular meshes, random rotations, tolerances.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <random>

#include <Eigen/Geometry>
#include <Eigen/LU>

#include "bullet_fracture/body_def.h"
#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/fem_body.h"
#include "bullet_fracture/hash.h"
#include "bullet_fracture/tet_mesh.h"
#include "bullet_fracture/world.h"
#include "bullet_fracture/types.h"

namespace bf::test {

/// Relative tolerance for quantities that are exact up to round-off in a few hundred flops.
inline constexpr double kRoundoff = 1e-10;

/// A structured box mesh whose interior nodes are moved at random by up to `jitter` of a cell,
/// so no two elements share a shape: an irregular mesh with known volume.
inline TetMesh irregularBox(const Vec3& size, const std::array<int, 3>& cells, double jitter,
                            unsigned seed) {
  TetMesh m = makeBoxMesh(size, cells);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Vec3 cell(size[0] / cells[0], size[1] / cells[1], size[2] / cells[2]);
  for (int i = 0; i < m.nodeCount(); ++i) {
    for (int a = 0; a < 3; ++a) {
      const double x = m.nodes(a, i);
      const bool onBoundary = std::abs(std::abs(x) - 0.5 * size[a]) < 1e-9 * size[a];
      const double d = u(rng) * jitter * cell[a];
      if (!onBoundary) m.nodes(a, i) = x + d;
    }
  }
  return m;
}

/// A rest tetrahedron: its corners (3 x 4, metres), Dm^-1 (3 x 3, 1/m) and volume (m^3).
struct RestTet {
  Mat34 rest;
  Mat3 dmInv;
  double vol;
};

/// The rest data of a tetrahedron with corners `rest` (3 x 4, metres), positively oriented.
inline RestTet restTetOf(const Mat34& rest) {
  RestTet t;
  t.rest = rest;
  const Mat3 dm = kernels::edgeMatrix(rest.col(0), rest.col(1), rest.col(2), rest.col(3));
  t.dmInv = dm.inverse();
  t.vol = dm.determinant() / 6.0;
  return t;
}

/// A default body (defaultBodyDef()) of material `m`.
inline BodyDef bodyWith(const Material& m) {
  BodyDef d = defaultBodyDef();
  d.material = m;
  return d;
}

/// FNV-1a 64 over raw bytes, chained through `h` (bullet_fracture/hash.h): equal hashes of a
/// state mean bit-identical.
using bf::fnv1a;

/// Hash of node positions and velocities (3 x n each): equal hashes mean a bit-identical state.
inline std::uint64_t nodeStateHash(const Points& x, const Points& v) {
  const std::uint64_t h = fnv1a(x.data(), sizeof(double) * static_cast<std::size_t>(x.size()));
  return fnv1a(v.data(), sizeof(double) * static_cast<std::size_t>(v.size()), h);
}

/// A uniformly random rotation from a fixed-seed generator.
inline Mat3 randomRotation(std::mt19937& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Eigen::Quaterniond q(n(rng), n(rng), n(rng), n(rng));
  q.normalize();
  return q.toRotationMatrix();
}

/// A field of uniform random values in [-1, 1] (3 x n), e.g. velocities or a direction for a
/// finite-difference check, from a fixed seed.
inline Points randomField(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Points p(3, n);
  for (int i = 0; i < 3 * n; ++i) p.data()[i] = u(rng);
  return p;
}

/// The internal (elastic and damping) forces of `b` at its current state, newtons (3 x
/// nNodes): no gravity, ground or external force.
inline Points internalForces(FemBody& b) {
  b.computeForces(ForceContext{});
  return b.nodes().forces;
}

/// Drives the nodes with |x| >= `inner` (metres) at `speed` m/s outwards along x, one
/// velocity constraint per end: a bar along x (within |y|, |z| < 1 m) pulled apart.
inline void pullEndsApart(BodyDef& def, double inner, double speed) {
  for (double side : {-1.0, 1.0}) {
    NodeConstraintDef c;
    c.regionMin = Vec3(side > 0 ? inner : -1.0, -1, -1);
    c.regionMax = Vec3(side > 0 ? 1.0 : -inner, 1, 1);
    c.velocity = Vec3(speed * side, 0, 0);
    def.constraints.push_back(c);
  }
}

/// The backward-Euler operator minus the mass, (A - M) u = -(h^2 df/dx + h df/dv) u (3 x
/// nNodes, kg m for u in metres), from central differences of the internal forces with a step
/// `step` along u; h is the time step in seconds. At zero velocity the damping force vanishes
/// for every position, so the position difference sees elasticity only, and the damping force
/// is linear in the velocity, so that difference is exact. Leaves the body at rest at its
/// positions.
inline Points finiteDifferenceOperator(FemBody& b, double h, const Points& u, double step) {
  const Points x = b.nodes().positions;
  b.velocities().setZero();
  b.positions() = x + step * u;
  const Points fp = test::internalForces(b);
  b.positions() = x - step * u;
  const Points fm = test::internalForces(b);
  b.positions() = x;
  b.velocities() = step * u;
  const Points vp = test::internalForces(b);
  b.velocities() = -step * u;
  const Points vm = test::internalForces(b);
  b.velocities().setZero();
  return -(h * h * (fp - fm) + h * (vp - vm)) / (2.0 * step);
}

/// A default world integrated by backward Euler at substeps of at most h seconds, with
/// `newton` Newton iterations per substep.
inline WorldDef implicitWorld(double h, int newton = 1) {
  WorldDef wd = defaultWorldDef();
  wd.integrator.type = IntegratorType::Implicit;
  wd.integrator.implicitDt = h;
  wd.integrator.newtonIterations = newton;
  return wd;
}

/// What dropSpinningBox() ends with: the body's state hash, its element count and the CG
/// iterations its implicit solves took (0 for explicit).
struct DropOutcome {
  std::uint64_t hash = 0;
  int tets = 0;
  long cg = 0;
};

/// The threads tests' scene: a 3,456-tet irregular box of material `mat` (above the threaded
/// loops' threshold of two chunks), spinning and falling onto the ground so contact, friction
/// and damping all act, stepped twice by 4 ms on `threads` threads (implicit substeps of 1 ms
/// with `newton` Newton iterations).
inline DropOutcome dropSpinningBox(const Material& mat, int threads, IntegratorType type, int newton = 1,
                                   ExplicitScheme scheme = defaultWorldDef().integrator.scheme) {
  WorldDef wd = defaultWorldDef();
  wd.ground.enabled = true;
  wd.threads = threads;
  wd.integrator.type = type;
  wd.integrator.scheme = scheme;
  wd.integrator.implicitDt = 1e-3;
  wd.integrator.newtonIterations = newton;
  World world(wd);
  BodyDef def = defaultBodyDef();
  def.material = mat;
  def.position = Vec3(0, 0.06, 0);
  def.velocity = Vec3(0.1, -1.0, 0);
  def.angularVelocity = Vec3(1, 2, 3);
  FemBody& b = world.addBody(irregularBox(Vec3(0.1, 0.1, 0.1), {8, 8, 9}, 0.2, 7), def);
  for (int i = 0; i < 2; ++i) world.step(0.004);
  return {nodeStateHash(b.nodes().positions, b.nodes().velocities), b.elementCount(), b.implicitStats().cgIterations};
}

/// Tip deflection (mean over the free end face, m), the load's compliance sum m g u_y (J) and
/// the largest nodal residual over its weight, of a settled cantilever (settleCantilever).
struct Cantilever {
  double tip = 0.0, compliance = 0.0, maxResidualOverWeight = 0.0;
  long reused = 0;  ///< element blocks the Newton matrices reused (IntegratorDef::stiffnessReuse)
};

/// A cantilever L x w x w (metres) of material `mat`, nx x ny x ny cells, clamped at x = -L/2
/// and settled under gravity by `steps` implicit steps of `h` seconds (by default four of 10 s):
/// the static solution, whichever element the material names; `stiffnessReuse` as
/// IntegratorDef's.
inline Cantilever settleCantilever(double L, double w, const Material& mat, int nx, int ny,
                                   double stiffnessReuse = defaultWorldDef().integrator.stiffnessReuse,
                                   int steps = 4, double h = 10.0) {
  // Backward Euler with steps far longer than the beam's periods (0.1 s) is a damped
  // quasi-static solve: each substep is a Newton step towards the static equilibrium.
  WorldDef wd = implicitWorld(h, 3);
  wd.integrator.cgTolerance = 1e-8;
  wd.integrator.stiffnessReuse = stiffnessReuse;
  World world(wd);
  BodyDef def = bodyWith(mat);
  NodeConstraintDef clamp;
  clamp.regionMin = Vec3(-1, -1, -1);
  clamp.regionMax = Vec3(-L / 2 + 1e-9, 1, 1);
  def.constraints.push_back(clamp);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(L, w, w), {nx, ny, ny}), def);
  for (int s = 0; s < steps; ++s) world.step(h);
  Cantilever c;
  int count = 0;
  const double g = -wd.gravity.y();
  b.computeForces(ForceContext{wd.gravity, nullptr, 0.0, wd.guardSingularValue});
  for (int i = 0; i < b.nodeCount(); ++i) {
    const double uy = b.nodes().positions(1, i) - b.nodes().restPositions(1, i);
    c.compliance += -b.nodes().mass[i] * g * uy;
    if (b.nodes().restPositions(0, i) > L / 2 - 1e-9) {
      c.tip += -uy;
      ++count;
    }
    if (b.nodes().restPositions(0, i) > -L / 2 + 1e-9)
      c.maxResidualOverWeight = std::max(c.maxResidualOverWeight,
                                         b.nodes().forces.col(i).norm() / (b.nodes().mass[i] * g));
  }
  c.tip /= count;
  c.reused = b.implicitStats().elementBlocksReused;
  return c;
}

}  // namespace bf::test
