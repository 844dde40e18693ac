#pragma once
/// \file cantilever_def.h
/// The clamped cantilever shared by the implicit-against-explicit program
/// (tests/bench/cantilever_compare.cpp) and the speed/accuracy study: 0.5 m long, 5 cm square,
/// E = 1e8 Pa, nu 0.3, 1000 kg/m^3, undamped, the end x = -L/2 pinned, loaded by its own weight.
/// Header-only, on the core alone.

#include <array>
#include <cmath>

#include "bullet_fracture/body_def.h"
#include "bullet_fracture/material.h"
#include "bullet_fracture/tet_mesh.h"

namespace bf::cantilever {

constexpr double kLength = 0.5;    ///< beam length along x, metres
constexpr double kWidth = 0.05;    ///< square cross-section side, metres
constexpr double kYoung = 1e8;     ///< Young's modulus, Pa
constexpr double kPoisson = 0.3;   ///< Poisson ratio, dimensionless
constexpr double kDensity = 1000;  ///< kg/m^3
constexpr double kGravity = 9.81;  ///< load: gravity along -y, m/s^2

/// The beam's mesh: a box centred at the origin, `nx` cells along the length and `nyz` across.
inline TetMesh mesh(int nx, int nyz) {
  return makeBoxMesh(Vec3(kLength, kWidth, kWidth), std::array<int, 3>{nx, nyz, nyz});
}

/// Its material (undamped).
inline Material material() { return materialFromYoung(kDensity, kYoung, kPoisson, 0, 0); }

/// The clamp: every node with x <= -L/2 (the end face) pinned for all time.
inline NodeConstraintDef clamp() {
  NodeConstraintDef c;
  c.regionMin = Vec3(-1, -1, -1);
  c.regionMax = Vec3(-kLength / 2 + 1e-9, 1, 1);
  return c;
}

/// The body: material and clamp.
inline BodyDef bodyDef() {
  BodyDef def = defaultBodyDef();
  def.material = material();
  def.constraints.push_back(clamp());
  return def;
}

/// Whether a rest position is on the free end x = +L/2 (where the tip deflection is taken).
inline bool atTip(double restX) { return restX > kLength / 2 - 1e-9; }

/// Euler-Bernoulli tip deflection under the beam's own weight, q L^4 / (8 E I), metres.
inline double eulerBernoulliTip() {
  const double q = kDensity * kGravity * kWidth * kWidth;  // N/m
  const double I = std::pow(kWidth, 4) / 12.0;
  return q * std::pow(kLength, 4) / (8.0 * kYoung * I);
}

/// Timoshenko's shear addition for the uniform load, q L^2 / (2 kappa G A), with the
/// rectangular section's kappa = 10 (1 + nu) / (12 + 11 nu), metres (1.0 % of the bending term).
inline double shearTip() {
  const double q = kDensity * kGravity * kWidth * kWidth;
  const double G = kYoung / (2.0 * (1.0 + kPoisson));
  const double kappa = 10.0 * (1.0 + kPoisson) / (12.0 + 11.0 * kPoisson);
  return q * kLength * kLength / (2.0 * kappa * G * kWidth * kWidth);
}

}  // namespace bf::cantilever
