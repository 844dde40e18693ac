#pragma once
/// \file material.h
/// Isotropic St. Venant–Kirchhoff material with Kelvin–Voigt (strain-rate) damping, in the
/// convention of O'Brien & Hodgins 1999: lambda and mu are the ordinary Lamé constants,
/// phi and psi their viscous counterparts. Optionally plastic (O'Brien, Bargteil & Hodgins
/// 2002: elastic limit, plastic limit, and a flow rate), with isotropic or anisotropic
/// toughness, and the intuitive controls violence and brittleness.

#include <limits>
#include <string>
#include <vector>

#include "bullet_fracture/types.h"

namespace bf {

/// The element's constitutive model.
enum class ElementModel {
  /// St. Venant–Kirchhoff: Green strain F^T F - I, exact in rotation, stiffness made definite
  /// by the tensile part of the stress (the default; scene value "stvk").
  StVenantKirchhoff,
  /// Corotational linear (Müller & Gross 2004; scene value "corotational"): the linear stress
  /// of the strain S - I of the polar decomposition F = R S, rotated by R; force
  /// -R K_e (R^T x - X) with the rest stiffness K_e, implicit stiffness R K_e R^T (definite
  /// as it is). The same as St. Venant–Kirchhoff to first order in the strain; softer than it
  /// under large stretch, and without its collapse under large compression. Fracture splits
  /// the rotated linear stress R sigma_lin R^T. Not plastic.
  Corotational,
};

/// Scene name of an element model: "stvk" or "corotational".
const char* elementModelName(ElementModel model);

/// Material constants of one body. Build with materialFromLame(), materialFromYoung() or
/// materialPreset(); every factory validates, and validateMaterial() checks a hand-edited one.
struct Material {
  double density = 1000.0;  ///< rest mass density rho, kg/m^3 (> 0)
  double lambda = 0.0;      ///< first Lamé constant, Pa (lambda + 2/3 mu > 0)
  double mu = 1.0e6;        ///< shear modulus, Pa (> 0)
  double phi = 0.0;         ///< dilatational damping, Pa·s (>= 0)
  double psi = 0.0;         ///< shear damping, Pa·s (>= 0)
  /// Fracture toughness tau, newtons (the papers' units: a node splits where the largest
  /// eigenvalue of its separation tensor exceeds it). +infinity: unbreakable. (> 0)
  double toughness = std::numeric_limits<double>::infinity();
  /// Anisotropic toughness: if set, tau(n) = n^T T n for the fracture plane's unit normal n in
  /// material (rest) space, T symmetric positive definite, newtons; `toughness` is then ignored.
  bool anisotropicToughness = false;
  Mat3 toughnessTensor = Mat3::Zero();  ///< T, newtons (used when anisotropicToughness)
  /// Relative toughness per plane direction, dimensionless, symmetric positive definite
  /// (material space): a scalar `toughness` tau means tau(n) = tau n^T A n. Identity:
  /// isotropic. Lets a preset (wood) carry its grain while the user picks the newtons, which
  /// depend on the element size. Ignored when anisotropicToughness is set.
  Mat3 toughnessShape = Mat3::Identity();

  /// Elastic limit gamma_1 (method.md section 5), dimensionless: plastic flow starts where the
  /// Frobenius norm of the deviatoric part of the elastic strain eps - eps_p exceeds it (the
  /// papers' Green strain F^T F - I, no 1/2). +infinity: never yields, and a body of this
  /// material keeps no plastic state at all. (>= 0)
  double yield = std::numeric_limits<double>::infinity();
  /// Plastic limit gamma_2, dimensionless: largest Frobenius norm of the plastic strain, in
  /// [0, sqrt(3/2)). The bound keeps I + eps_p positive definite (a trace-free tensor of norm
  /// g has no eigenvalue below -sqrt(2/3) g), so a stress-free shape exists. Used when plastic().
  double maxPlastic = 0.5;
  /// Plastic flow rate, 1/s (> 0): each substep of length dt moves the plastic strain by the
  /// fraction 1 - exp(-creep dt) of the excess over the elastic limit. +infinity (default): all
  /// of it at once, the paper's rule (rate-independent plasticity).
  double creep = std::numeric_limits<double>::infinity();
  /// Element model (St. Venant–Kirchhoff or corotational linear). A corotational material
  /// must not be plastic (`yield` infinite): validateMaterial() refuses it.
  ElementModel model = ElementModel::StVenantKirchhoff;

  /// Young's modulus E = mu (3 lambda + 2 mu) / (lambda + mu), Pa.
  double youngsModulus() const;
  /// Poisson's ratio nu = lambda / (2 (lambda + mu)), dimensionless.
  double poissonRatio() const;
  /// Dilatational (P-) wave speed sqrt((lambda + 2 mu) / rho), m/s: sets the explicit step.
  double dilatationalWaveSpeed() const;
  /// Thin-bar wave speed sqrt(E / rho), m/s.
  double barWaveSpeed() const;
  /// Whether the material can break at all (finite toughness in some direction).
  bool breakable() const;
  /// Whether the toughness depends on the plane's direction (a tensor, or a non-identity shape).
  bool anisotropic() const;
  /// Whether the material flows plastically (finite elastic limit `yield`).
  bool plastic() const;
  /// Toughness for a fracture plane with unit normal `n` in material space, newtons.
  double toughnessAlong(const Vec3& n) const;
  /// Smallest toughness over all plane directions, newtons (lower bound used to skip nodes).
  double minToughness() const;
};

/// Throws bf::Error naming the field ("<where>.density", ...) if a constant is not finite or
/// out of its physical range. \param where prefix for the field names in the message
void validateMaterial(const Material& m, const std::string& where = "material");

/// Material from Lamé constants; validated. Units as in Material.
Material materialFromLame(double density, double lambda, double mu, double phi = 0.0,
                          double psi = 0.0);

/// Material from Young's modulus (Pa, > 0) and Poisson's ratio (-1 < nu < 0.5); validated.
Material materialFromYoung(double density, double youngsModulus, double poissonRatio,
                           double phi = 0.0, double psi = 0.0);

/// A named preset: "glass", "terracotta", "adobe", "ductile_metal" (plastic), "polymer" (soft,
/// plastic, with a flow rate), "wood" (toughness weak across the grain), "rubber", and the
/// softened animation variants "glass_soft", "terracotta_paper". Every preset is
/// unbreakable (infinite toughness): toughness in newtons depends on the element size, so a
/// scene gives it. Throws bf::Error for an unknown name.
Material materialPreset(const std::string& name);

/// The intuitive control "how violently it shatters", `violence` in [0, 1]. 0 leaves the
/// material as given: give the toughness at which the object just holds together under the
/// impacts it is meant for. Higher values scale the toughness (scalar or tensor, so a weak
/// direction stays weak) by 10^-violence — ten times weaker at 1 — and both damping constants
/// by 10^(-violence / 2): a violent material is weak and rings. Calibrated by
/// `fracture-sim calibrate` (monotone on the standard drop: more violence, more and smaller
/// pieces). Throws bf::Error naming `<where>.violence` for a value outside [0, 1] (or NaN),
/// and if the material is unbreakable (there is no toughness to scale).
Material applyViolence(const Material& m, double violence, const std::string& where = "material");

/// The intuitive control `brittleness` in [0, 1]: 1 is brittle (no plasticity: yield
/// infinite); below 1 the material yields, at the elastic limit 10^(-3 + 3 brittleness)
/// (0.001 at 0, 0.03 at 0.5) with the plastic limit 0.05 + (1 - brittleness) (1.05 at 0):
/// the lower the brittleness, the earlier and further it flows before it tears. The creep
/// rate is left as it is. Throws bf::Error naming `<where>.brittleness` for a value outside
/// [0, 1] (or NaN).
Material applyBrittleness(const Material& m, double brittleness,
                          const std::string& where = "material");

/// Names accepted by materialPreset(), in a fixed order.
const std::vector<std::string>& materialPresetNames();

}  // namespace bf
