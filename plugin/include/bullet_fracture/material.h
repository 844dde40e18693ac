#pragma once
/// \file material.h
/// Isotropic St. Venant–Kirchhoff material with Kelvin–Voigt (strain-rate) damping, in the
/// convention of O'Brien & Hodgins 1999: lambda and mu are the ordinary Lamé constants,
/// phi and psi their viscous counterparts.

#include <limits>
#include <string>
#include <vector>

#include "bullet_fracture/types.h"

namespace bf {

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

/// A named preset: "glass", "terracotta", "adobe", "ductile_metal", "rubber", and the softened
/// animation variants "glass_soft", "terracotta_paper". Throws bf::Error for an unknown name.
Material materialPreset(const std::string& name);

/// Names accepted by materialPreset(), in a fixed order.
const std::vector<std::string>& materialPresetNames();

}  // namespace bf
