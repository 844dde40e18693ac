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

bool Material::anisotropic() const {
  return anisotropicToughness || toughnessShape != Mat3::Identity();
}

bool Material::plastic() const { return std::isfinite(yield); }

double Material::toughnessAlong(const Vec3& n) const {
  if (anisotropicToughness) return n.dot(toughnessTensor * n);
  if (!std::isfinite(toughness) || toughnessShape == Mat3::Identity()) return toughness;
  return toughness * n.dot(toughnessShape * n);
}

double Material::minToughness() const {
  if (anisotropicToughness)
    return Eigen::SelfAdjointEigenSolver<Mat3>(toughnessTensor, Eigen::EigenvaluesOnly).eigenvalues()[0];
  if (!std::isfinite(toughness) || toughnessShape == Mat3::Identity()) return toughness;
  return toughness *
         Eigen::SelfAdjointEigenSolver<Mat3>(toughnessShape, Eigen::EigenvaluesOnly).eigenvalues()[0];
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

// Symmetric (within 1e-12 of the largest entry) and positive definite, every entry finite.
void requireSpd(const std::string& field, const Mat3& t, const char* unit) {
  if (!allFinite(t)) throw Error(field + ": every entry must be a finite number, " + unit);
  if (!(t - t.transpose()).isZero(1e-12 * t.cwiseAbs().maxCoeff()))
    throw Error(field + ": must be symmetric");
  const double lmin = Eigen::SelfAdjointEigenSolver<Mat3>(t, Eigen::EigenvaluesOnly).eigenvalues()[0];
  if (!(lmin > 0.0)) fail(field, lmin, "must be positive definite (smallest eigenvalue)");
}

// A plastic strain of Frobenius norm g that is trace-free has no eigenvalue below
// -sqrt(2/3) g; below sqrt(3/2), I + eps_p stays positive definite.
constexpr double kMaxPlasticBound = 1.2247448713915890;  // sqrt(3/2)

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
  if (m.anisotropicToughness) requireSpd(where + ".toughness_tensor", m.toughnessTensor, "newtons");
  if (m.toughnessShape != Mat3::Identity())
    requireSpd(where + ".toughness_shape", m.toughnessShape, "dimensionless");
  if (std::isnan(m.yield) || !(m.yield >= 0.0))
    fail(where + ".yield", m.yield,
         "elastic limit must be a non-negative strain, dimensionless (or infinite: never yields)");
  if (!std::isfinite(m.maxPlastic) || !(m.maxPlastic >= 0.0) || !(m.maxPlastic < kMaxPlasticBound))
    fail(where + ".max_plastic", m.maxPlastic,
         "plastic limit must lie in [0, sqrt(3/2) = 1.2247), dimensionless (beyond it I + eps_p "
         "can lose positive definiteness)");
  if (std::isnan(m.creep) || !(m.creep > 0.0))
    fail(where + ".creep", m.creep, "flow rate must be positive, 1/s (or infinite: immediate flow)");
  if (m.model != ElementModel::StVenantKirchhoff && m.model != ElementModel::Corotational)
    throw Error(where + ".model: unknown element model (stvk or corotational)");
  if (m.model == ElementModel::Corotational && m.plastic())
    throw Error(where + ".model: the corotational element is not plastic: a finite yield (" +
                std::to_string(m.yield) +
                ") needs model stvk (plasticity is defined on the Green strain)");
}

const char* elementModelName(ElementModel model) {
  return model == ElementModel::Corotational ? "corotational" : "stvk";
}

Material applyViolence(const Material& m, double violence, const std::string& where) {
  if (std::isnan(violence) || !(violence >= 0.0 && violence <= 1.0))
    fail(where + ".violence", violence, "must lie in [0, 1]");
  if (!m.breakable())
    throw Error(where + ".violence: needs a finite toughness or a toughness_tensor to scale (the "
                "material is unbreakable)");
  Material out = m;
  // Calibrated with `fracture-sim calibrate` (README, "Intuitive controls"): one decade of
  // toughness and half a decade of damping span, on the standard drop, from a slab that
  // holds together to one in more than a hundred pieces, monotonically and cheaply. A wider
  // range (two decades) was tried: it made the pieces so small that the stable step, and the
  // run, collapsed (minutes instead of a second per run).
  const double tough = std::pow(10.0, -violence);
  const double damp = std::pow(10.0, -0.5 * violence);
  out.toughness *= tough;
  out.toughnessTensor *= tough;
  out.phi *= damp;
  out.psi *= damp;
  validateMaterial(out, where);
  return out;
}

Material applyBrittleness(const Material& m, double brittleness, const std::string& where) {
  if (std::isnan(brittleness) || !(brittleness >= 0.0 && brittleness <= 1.0))
    fail(where + ".brittleness", brittleness, "must lie in [0, 1]");
  Material out = m;
  if (brittleness == 1.0) {
    out.yield = std::numeric_limits<double>::infinity();
  } else {
    out.yield = std::pow(10.0, -3.0 + 3.0 * brittleness);
    out.maxPlastic = 0.05 + (1.0 - brittleness);
  }
  // A ductile material is also tougher: its fracture toughness includes the plastic work
  // done ahead of the crack, which the separation tensor does not see. Half a decade at 0.
  const double tough = std::pow(10.0, 0.5 * (1.0 - brittleness));
  out.toughness *= tough;
  out.toughnessTensor *= tough;
  validateMaterial(out, where);
  return out;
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
  // Plastic limits from uniaxial test data. In uniaxial tension at engineering strain e the
  // papers' Green strain is about 2e along the axis and -2 nu e across, whose deviatoric part
  // has the norm 2 e (1 + nu) sqrt(2/3); plastic flow keeps volume (nu = 1/2), so a plastic
  // elongation e_p gives 2 e_p sqrt(3/2).
  //
  // A ductile metal (aluminium alloy 6061-T6, handbook values): E 69 GPa, nu 0.33,
  // 2700 kg/m^3; yield stress 276 MPa, so e = 0.0040 and yield = 2 (0.0040) (1.33) sqrt(2/3)
  // = 0.0087; elongation at break 12 %: max_plastic = 2 (0.12) sqrt(3/2) = 0.29.
  if (name == "ductile_metal") {
    Material m = materialFromYoung(2700.0, 69e9, 0.33, 0.0, 69e9 * 1e-6);
    m.yield = 0.0087;
    m.maxPlastic = 0.29;
    validateMaterial(m);
    return m;
  }
  // A soft polymer (low-density polyethylene, handbook ranges): E 0.1-0.3 GPa, take 0.2 GPa,
  // nu 0.45, 920 kg/m^3; yield stress about 10 MPa, so e = 0.05 and yield = 2 (0.05) (1.45)
  // sqrt(2/3) = 0.118. It stretches several times its length before it breaks; the model's
  // bound caps max_plastic at 1.2. Polymers flow at a finite rate: creep 20 1/s (a 50 ms
  // relaxation time) is this project's choice, not a measured value; damping is heavier
  // (t_d = 1e-4 s) since polymers are lossy.
  if (name == "polymer") {
    Material m = materialFromYoung(920.0, 2e8, 0.45, 0.0, 2e8 * 1e-4);
    m.yield = 0.118;
    m.maxPlastic = 1.2;
    m.creep = 20.0;
    validateMaterial(m);
    return m;
  }
  // Wood-like (softwood along the grain, e.g. Douglas fir; USDA Wood Handbook, FPL-GTR-190):
  // E_L about 12 GPa, 500 kg/m^3, nu 0.3. Only the toughness is anisotropic here (the
  // elastic constants are isotropic, the stiffness along the grain): the grain runs along the
  // material x axis, and planes that contain it (normals across the grain, y and z) split at a
  // tenth of the toughness of planes that cut the fibres. Wood's strength across the grain is
  // 1/10 to 1/40 of its strength along it; 1/10 is the conservative end.
  if (name == "wood") {
    Material m = materialFromYoung(500.0, 12e9, 0.3, 0.0, 12e9 * 1e-6);
    m.toughnessShape = Vec3(1.0, 0.1, 0.1).asDiagonal();
    validateMaterial(m);
    return m;
  }
  // Soft rubber-like solid: E 1 MPa, 1100 kg/m^3. Real rubber has nu near 0.5; 0.45 keeps
  // linear tetrahedra from locking and the dilatational wave (and so the step) moderate.
  if (name == "rubber") return materialFromYoung(1100.0, 1e6, 0.45, 0.0, 1e6 * 1e-3);
  std::string known;
  for (const auto& n : materialPresetNames()) known += (known.empty() ? "" : ", ") + n;
  throw Error("material: unknown preset '" + name + "' (known: " + known + ")");
}

const std::vector<std::string>& materialPresetNames() {
  static const std::vector<std::string> names = {
      "glass", "glass_soft", "terracotta", "terracotta_paper", "adobe", "ductile_metal",
      "polymer", "wood", "rubber"};
  return names;
}

}  // namespace bf
