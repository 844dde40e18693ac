#include "study/problem.h"

#include <algorithm>
#include <cmath>

#include "study/cantilever_def.h"

namespace bf::study {

namespace {


// Bar.
constexpr double kBarLength = 1.0, kBarWidth = 0.05, kBarYoung = 1e6, kBarPoisson = 0.3,
                 kBarDensity = 1000, kBarV0 = 0.01;

// Slab.
constexpr double kSlabX = 0.15, kSlabY = 0.02, kSlabZ = 0.15;

double slabCentre(bool breakable) { return breakable ? 0.3 : 0.11; }

// Mean of a quantity over the nodes whose rest x is on the face x = `face`.
double endFaceMean(const Points& rest, const Points& x, double face, int axis, double sign) {
  double s = 0;
  int c = 0;
  for (Eigen::Index i = 0; i < rest.cols(); ++i)
    if (std::abs(rest(0, i) - face) < 1e-9) {
      s += sign * (x(axis, i) - rest(axis, i));
      ++c;
    }
  return c > 0 ? s / c : 0.0;
}

}  // namespace

const char* problemName(ProblemKind kind) {
  switch (kind) {
    case ProblemKind::BarWave: return "bar_wave";
    case ProblemKind::Cantilever: return "cantilever";
    case ProblemKind::SlabBounce: return "slab_bounce";
    case ProblemKind::SlabBreakable: return "slab_breakable";
  }
  return "?";
}

ProblemSetup barWave(int cells, int lateral) {
  ProblemSetup p;
  p.kind = ProblemKind::BarWave;
  p.cells = {cells, lateral, lateral};
  p.mesh = makeBoxMesh(Vec3(kBarLength, kBarWidth, kBarWidth), p.cells);
  prepareMesh(p.mesh, "bar");
  p.material = materialFromYoung(kBarDensity, kBarYoung, kBarPoisson, 0, 0);
  p.initialVelocity = Points::Zero(3, p.mesh.nodeCount());
  for (int i = 0; i < p.mesh.nodeCount(); ++i)
    p.initialVelocity(0, i) = kBarV0 * std::sin(kPi * p.mesh.nodes(0, i) / kBarLength);
  p.duration = 1.25 * barPeriod();
  p.blowUpDisplacement = 0.5;
  p.observe = [](const Points& rest, const Points& x, const Eigen::VectorXd&) {
    return endFaceMean(rest, x, kBarLength / 2, 0, 1.0);
  };
  return p;
}

double barPeriod() { return 2.0 * kBarLength / std::sqrt(kBarYoung / kBarDensity); }

double measurePeriod(const Trajectory& tr) {
  int crossings = 0;
  double prevT = 0.0, prevV = 0.0;
  for (std::size_t i = 0; i < tr.t.size(); ++i) {
    const double v = tr.value[i];
    if (i > 0 && ((prevV > 0 && v <= 0) || (prevV < 0 && v >= 0))) {
      if (++crossings == 2) return prevT + (tr.t[i] - prevT) * prevV / (prevV - v);
    }
    prevT = tr.t[i];
    prevV = v;
  }
  return 0.0;
}

ProblemSetup cantilever(int nx, int nyz) {
  ProblemSetup p;
  p.kind = ProblemKind::Cantilever;
  p.cells = {nx, nyz, nyz};
  p.mesh = bf::cantilever::mesh(nx, nyz);
  prepareMesh(p.mesh, "cantilever");
  p.material = bf::cantilever::material();
  p.gravity = Vec3(0, -bf::cantilever::kGravity, 0);
  p.clamp = true;
  const NodeConstraintDef c = bf::cantilever::clamp();
  p.clampMin = c.regionMin;
  p.clampMax = c.regionMax;
  p.duration = 1.0;
  p.blowUpDisplacement = 0.5;
  p.observe = [](const Points& rest, const Points& x, const Eigen::VectorXd&) {
    return endFaceMean(rest, x, bf::cantilever::kLength / 2, 1, -1.0);
  };
  return p;
}

double cantileverReferenceDeflection() {
  return bf::cantilever::eulerBernoulliTip() + bf::cantilever::shearTip();
}

double measureStaticDeflection(const Trajectory& tr) {
  const std::size_t n = tr.value.size();
  if (n == 0) return 0.0;
  double m0 = 0;
  for (std::size_t i = n / 2; i < n; ++i) m0 += tr.value[i];
  m0 /= static_cast<double>(n - n / 2);
  std::size_t first = n, last = n;
  for (std::size_t i = 1; i < n; ++i)
    if (tr.value[i - 1] < m0 && tr.value[i] >= m0) {
      if (first == n) first = i;
      last = i;
    }
  if (first == n || last == first) return tr.value.back();  // overdamped: where it went
  double s = 0;
  for (std::size_t i = first; i < last; ++i) s += tr.value[i];
  return s / static_cast<double>(last - first);
}

ProblemSetup slab(int nxz, int ny, bool breakable) {
  ProblemSetup p;
  p.kind = breakable ? ProblemKind::SlabBreakable : ProblemKind::SlabBounce;
  p.cells = {nxz, ny, nxz};
  p.mesh = makeBoxMesh(Vec3(kSlabX, kSlabY, kSlabZ), p.cells);
  p.mesh.nodes.row(1).array() += slabCentre(breakable);
  prepareMesh(p.mesh, "slab");
  if (breakable) {
    // The standard drop of `fracture-sim calibrate` at violence 0.5: toughness 2 N and psi
    // 5 Pa s scaled by 10^-0.5 and 10^-0.25, its snap settings.
    p.material = materialFromYoung(1000, 1e5, 0.25, 0, 5.0 * std::pow(10.0, -0.25));
    // The toughness is a nodal force, and an element's force on a node grows with its face
    // area: scaled by (6 / nxz)^2 so the stress at which a node splits is the same on every
    // mesh (at 6 x 1 x 6 it is the standard drop's).
    p.material.toughness = 2.0 * std::pow(10.0, -0.5) * std::pow(6.0 / nxz, 2);
    p.fracture.snapDistance = 0.45;
    p.fracture.snapEdge = 0.45;
    p.fracture.qualityFloor = 0.3;
    p.groundDampingRatio = 0.5;
  } else {
    p.material = materialFromYoung(1000, 1e5, 0.25, 0, 0.5);
    p.groundDampingRatio = 0.2;
  }
  p.gravity = Vec3(0, -9.81, 0);
  p.ground = true;
  p.groundFriction = 0.6;
  p.duration = 0.4;
  p.blowUpDisplacement = 2.0;
  p.observe = [](const Points&, const Points& x, const Eigen::VectorXd& m) {
    return x.row(1).dot(m) / m.sum();
  };
  return p;
}

double slabDropHeight(bool breakable) { return slabCentre(breakable) - kSlabY / 2; }

double measureBounce(const Trajectory& tr, bool breakable) {
  const double start = slabCentre(breakable);
  const double drop = slabDropHeight(breakable);
  std::size_t i = 1;
  // The first minimum below half the drop: the impact.
  while (i < tr.value.size() && !(tr.value[i] > tr.value[i - 1] && tr.value[i - 1] < start - drop / 2)) ++i;
  if (i >= tr.value.size()) return 0.0;
  double top = tr.value[i - 1];
  for (; i < tr.value.size(); ++i) top = std::max(top, tr.value[i]);
  return std::max(0.0, top - kSlabY / 2);
}

}  // namespace bf::study
