#include "bullet_fracture/material.h"

#include <cmath>
#include <sstream>

#include <Eigen/Eigenvalues>

#include "bullet_fracture/error.h"

namespace bf {

double Material::youngsModulus() const { return mu * (3.0 * lambda + 2.0 * mu) / (lambda + mu); }
double Material::poissonRatio() const { return lambda / (2.0 * (lambda + mu)); }
double Material::dilatationalWaveSpeed() const { return std::sqrt((lambda + 2.0 * mu) / density); }
double Material::barWaveSpeed() const { return std::sqrt(youngsModulus() / density); }

bool Material::breakable() const { return anisotropicToughness || std::isfinite(toughness); }

double Material::toughnessAlong(const Vec3& n) const {
  return anisotropicToughness ? n.dot(toughnessTensor * n) : toughness;
}

double Material::minToughness() const {
  if (!anisotropicToughness) return toughness;
  return Eigen::SelfAdjointEigenSolver<Mat3>(toughnessTensor, Eigen::EigenvaluesOnly).eigenvalues()[0];
}

namespace {

[[noreturn]] void fail(const std::string& field, double value, const char* rule) {
  std::ostringstream s;
  s << field << ": " << rule << " (got " << value << ")";
  throw Error(s.str());
}

void requireFinite(const std::string& field, double v) {
  if (!std::isfinite(v)) fail(field, v, "must be a finite number");
}

}  // namespace

void validateMaterial(const Material& m, const std::string& where) {
  requireFinite(where + ".density", m.density);
  requireFinite(where + ".lambda", m.lambda);
  requireFinite(where + ".mu", m.mu);
  requireFinite(where + ".phi", m.phi);
  requireFinite(where + ".psi", m.psi);
  if (!(m.density > 0.0)) fail(where + ".density", m.density, "must be positive, kg/m^3");
  if (!(m.mu > 0.0)) fail(where + ".mu", m.mu, "shear modulus must be positive, Pa");
  // A positive bulk modulus keeps the energy convex at rest (nu < 0.5 and nu > -1).
  if (!(m.lambda + 2.0 * m.mu / 3.0 > 0.0))
    fail(where + ".lambda", m.lambda, "lambda + 2/3 mu must be positive (bulk modulus > 0)");
  if (!(m.phi >= 0.0)) fail(where + ".phi", m.phi, "damping must be non-negative, Pa*s");
  if (!(m.psi >= 0.0)) fail(where + ".psi", m.psi, "damping must be non-negative, Pa*s");
  if (std::isnan(m.toughness) || !(m.toughness > 0.0))
    fail(where + ".toughness", m.toughness, "must be positive, newtons (or infinite: unbreakable)");
  if (m.anisotropicToughness) {
    const Mat3& t = m.toughnessTensor;
    if (!allFinite(t))
      throw Error(where + ".toughness_tensor: every entry must be a finite number, newtons");
    if (!(t - t.transpose()).isZero(1e-12 * t.cwiseAbs().maxCoeff()))
      throw Error(where + ".toughness_tensor: must be symmetric");
    const double lmin = Eigen::SelfAdjointEigenSolver<Mat3>(t, Eigen::EigenvaluesOnly).eigenvalues()[0];
    if (!(lmin > 0.0)) fail(where + ".toughness_tensor", lmin, "must be positive definite (smallest eigenvalue)");
  }
}

Material materialFromLame(double density, double lambda, double mu, double phi, double psi) {
  Material m;
  m.density = density;
  m.lambda = lambda;
  m.mu = mu;
  m.phi = phi;
  m.psi = psi;
  validateMaterial(m);
  return m;
}

Material materialFromYoung(double density, double E, double nu, double phi, double psi) {
  requireFinite("material.youngs_modulus", E);
  requireFinite("material.poisson_ratio", nu);
  if (!(E > 0.0)) fail("material.youngs_modulus", E, "must be positive, Pa");
  if (!(nu > -1.0 && nu < 0.5)) fail("material.poisson_ratio", nu, "must lie in (-1, 0.5)");
  const double mu = E / (2.0 * (1.0 + nu));
  const double lambda = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu));
  return materialFromLame(density, lambda, mu, phi, psi);
}

// Damping is given as psi = E * t_d, phi = 0: t_d (seconds) is the relaxation time of the
// shear viscosity; the damping ratio of a mode at angular frequency w is about w * t_d / 2, so
// t_d = 1e-6 s damps kHz ringing lightly and leaves rigid motion untouched.
Material materialPreset(const std::string& name) {
  // Real glass (soda-lime): E 70 GPa, nu 0.22, 2500 kg/m^3 (handbook values). Explicit steps
  // at centimetre elements are about a microsecond: use it with fine steps or implicit.
  if (name == "glass") return materialFromYoung(2500.0, 70e9, 0.22, 0.0, 70e9 * 1e-6);
  // "Animation glass": the stiffness the brittle-fracture Python port calls glass
  // (lambda = mu = 1.04e4 Pa, psi 6760, rho 2588) — soft, cheap to step, still breaks crisply.
  if (name == "glass_soft") return materialFromLame(2588.0, 1.04e4, 1.04e4, 0.0, 6760.0);
  // Fired terra-cotta: E about 10 GPa, nu 0.2, about 1900 kg/m^3 (porous fired clay; handbook
  // ranges 5-20 GPa, 1600-2100 kg/m^3).
  if (name == "terracotta") return materialFromYoung(1900.0, 10e9, 0.2, 0.0, 10e9 * 1e-6);
  // The values a public port of the 1999 paper uses for its bowl drop (method.md section 10):
  // lambda 0, mu 5.29e7 Pa, psi 198 Pa*s, rho 1013. Plausible paper values, not verified.
  if (name == "terracotta_paper") return materialFromLame(1013.0, 0.0, 5.29e7, 0.0, 198.0);
  // Adobe (sun-dried clay and straw brick): E 0.1-1 GPa in the literature; 300 MPa, nu 0.2,
  // 1700 kg/m^3, with heavier damping since it is a granular, lossy material.
  if (name == "adobe") return materialFromYoung(1700.0, 3e8, 0.2, 0.0, 3e8 * 1e-5);
  // A ductile metal (aluminium alloy): E 69 GPa, nu 0.33, 2700 kg/m^3 (handbook values).
  if (name == "ductile_metal") return materialFromYoung(2700.0, 69e9, 0.33, 0.0, 69e9 * 1e-6);
  // Soft rubber-like solid: E 1 MPa, 1100 kg/m^3. Real rubber has nu near 0.5; 0.45 keeps
  // linear tetrahedra from locking and the dilatational wave (and so the step) moderate.
  if (name == "rubber") return materialFromYoung(1100.0, 1e6, 0.45, 0.0, 1e6 * 1e-3);
  std::string known;
  for (const auto& n : materialPresetNames()) known += (known.empty() ? "" : ", ") + n;
  throw Error("material: unknown preset '" + name + "' (known: " + known + ")");
}

const std::vector<std::string>& materialPresetNames() {
  static const std::vector<std::string> names = {"glass",  "glass_soft",    "terracotta",
                                                 "terracotta_paper", "adobe", "ductile_metal",
                                                 "rubber"};
  return names;
}

}  // namespace bf
