#pragma once
/// \file element_kernels.h
/// Stateless kernels of one linear tetrahedron (method.md sections 1-3), in the convention of
/// O'Brien & Hodgins 1999: Green strain without the factor 1/2, eps = F^T F - I, and nodal
/// force f_k = -(vol/2) F sigma B_k^T, which makes lambda, mu ordinary Lamé constants
/// (St. Venant–Kirchhoff). Everything here is a pure function: no allocation, no state.
///
/// Shape gradients: B (4x3) has row k = rest-space gradient of barycentric coordinate k.
/// Rows 1..3 are the rows of Dm^-1, Dm = [m1-m0, m2-m0, m3-m0]; row 0 is minus their sum.
/// The kernels store Dm^-1 (3x3) only.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>

#include "bullet_fracture/types.h"

namespace bf::kernels {

/// Edge matrix [x1-x0, x2-x0, x3-x0] (3x3, metres) of four points.
inline Mat3 edgeMatrix(const Vec3& x0, const Vec3& x1, const Vec3& x2, const Vec3& x3) {
  Mat3 d;
  d.col(0) = x1 - x0;
  d.col(1) = x2 - x0;
  d.col(2) = x3 - x0;
  return d;
}

/// Signed volume, m^3: positive when (x1-x0, x2-x0, x3-x0) is right-handed.
inline double signedVolume(const Vec3& x0, const Vec3& x1, const Vec3& x2, const Vec3& x3) {
  return edgeMatrix(x0, x1, x2, x3).determinant() / 6.0;
}

/// The full 4x3 B matrix from Dm^-1 (1/m): row 0 = -(sum of rows 1..3).
inline Mat43 shapeGradients(const Mat3& dmInv) {
  Mat43 b;
  b.block<3, 3>(1, 0) = dmInv;
  b.row(0) = -dmInv.colwise().sum();
  return b;
}

/// Deformation gradient F = P B = Ds Dm^-1 (3x3, dimensionless); the same with velocities gives
/// Fdot (1/s).
inline Mat3 deformationGradient(const Mat3& ds, const Mat3& dmInv) { return ds * dmInv; }

/// Green strain eps = F^T F - I (papers' convention, no 1/2), symmetric 3x3.
inline Mat3 greenStrain(const Mat3& F) { return F.transpose() * F - Mat3::Identity(); }

/// Strain rate nu = F^T Fdot + Fdot^T F, 1/s, symmetric 3x3.
inline Mat3 strainRate(const Mat3& F, const Mat3& Fdot) {
  const Mat3 a = F.transpose() * Fdot;
  return a + a.transpose();
}

/// Elastic stress sigma_e = lambda tr(eps) I + 2 mu eps, Pa.
inline Mat3 elasticStress(const Mat3& eps, double lambda, double mu) {
  return lambda * eps.trace() * Mat3::Identity() + 2.0 * mu * eps;
}

/// Damping stress sigma_v = phi tr(nu) I + 2 psi nu, Pa.
inline Mat3 dampingStress(const Mat3& nu, double phi, double psi) {
  return phi * nu.trace() * Mat3::Identity() + 2.0 * psi * nu;
}

/// Elastic energy per unit rest volume, J/m^3: lambda/8 tr(eps)^2 + mu/4 tr(eps^2).
inline double elasticEnergyDensity(const Mat3& eps, double lambda, double mu) {
  const double tr = eps.trace();
  return lambda / 8.0 * tr * tr + mu / 4.0 * eps.cwiseProduct(eps).sum();
}

/// Force matrix H = -(vol/2) F sigma Dm^-T (3x3, newtons): column j is the force on corner j+1;
/// the force on corner 0 is minus the sum of the columns (forces sum to zero).
inline Mat3 forceMatrix(const Mat3& F, const Mat3& sigma, const Mat3& dmInv, double vol) {
  return (-0.5 * vol) * (F * sigma) * dmInv.transpose();
}

/// Nodal forces f_k = -(vol/2) F sigma B_k^T of one element (3x4, newtons, column k = corner k).
inline Mat34 nodalForces(const Mat3& F, const Mat3& sigma, const Mat3& dmInv, double vol) {
  const Mat3 h = forceMatrix(F, sigma, dmInv, vol);
  Mat34 f;
  f.block<3, 3>(0, 1) = h;
  f.col(0) = -h.rowwise().sum();
  return f;
}

/// Differential of the elastic nodal forces for a corner displacement dX (3x4, metres), at
/// deformation F (Newton solves, force checks): dF = dDs Dm^-1,
/// d(eps) = dF^T F + F^T dF, df_k = -(vol/2) (dF sigma + F dsigma) B_k^T. Returns 3x4 newtons.
inline Mat34 elasticForceDifferential(const Mat3& F, const Mat3& dmInv, double vol, double lambda,
                                      double mu, const Mat34& dX) {
  const Mat3 dDs = dX.block<3, 3>(0, 1).colwise() - dX.col(0);
  const Mat3 dF = dDs * dmInv;
  const Mat3 eps = greenStrain(F);
  const Mat3 sigma = elasticStress(eps, lambda, mu);
  const Mat3 a = dF.transpose() * F;
  const Mat3 dEps = a + a.transpose();
  const Mat3 dSigma = elasticStress(dEps, lambda, mu);
  const Mat3 h = (-0.5 * vol) * (dF * sigma + F * dSigma) * dmInv.transpose();
  Mat34 df;
  df.block<3, 3>(0, 1) = h;
  df.col(0) = -h.rowwise().sum();
  return df;
}

/// Eigen-decomposition of a symmetric 3x3 tensor: eigenvalues ascending, unit eigenvectors
/// as columns. Eigen's iterative QR solver: robust for repeated eigenvalues (Eigen's closed
/// form is not: its eigenvectors for a repeated eigenvalue come from normalising a zero
/// cross product).
inline void symmetricEigen(const Mat3& s, Vec3& values, Mat3& vectors) {
  Eigen::SelfAdjointEigenSolver<Mat3> es(s);
  values = es.eigenvalues();
  vectors = es.eigenvectors();
}

namespace detail {

/// The outermost root of q(x) = x^3 - t x^2 + c x - d, a cubic with three real roots (the
/// characteristic polynomial of a symmetric 3x3 tensor), by Halley's iteration from `x`, a bound
/// beyond the largest root or below the smallest. Stops when the Newton correction |q / q'| is
/// at most `tol`; returns false after 12 iterations (the root is then nearly double, and the
/// caller takes the closed form instead).
inline bool cubicOuterRoot(double t, double c, double d, double x, double tol, double& root) {
  for (int it = 0; it < 12; ++it) {
    const double q = ((x - t) * x + c) * x - d;
    const double dq = (3.0 * x - 2.0 * t) * x + c;
    if (std::abs(q) <= tol * std::abs(dq)) {
      root = x;
      return true;
    }
    const double d2q = 6.0 * x - 2.0 * t;
    const double den = 2.0 * dq * dq - q * d2q;
    if (!(den != 0.0)) return false;
    x -= 2.0 * q * dq / den;
  }
  return false;
}

/// tensilePart's closed form: all three eigenvalues from Eigen's direct solver.
inline Mat3 tensilePartClosedForm(const Mat3& sigma) {
  Eigen::SelfAdjointEigenSolver<Mat3> es;
  es.computeDirect(sigma, Eigen::EigenvaluesOnly);
  const Vec3 s = es.eigenvalues();  // ascending
  const Mat3 I = Mat3::Identity();
  if (s[2] <= 0.0) return Mat3::Zero();
  if (s[0] >= 0.0) return sigma;
  if (s[1] <= 0.0)
    return s[2] * ((sigma - s[0] * I) * (sigma - s[1] * I)) / ((s[2] - s[0]) * (s[2] - s[1]));
  return sigma - s[0] * ((sigma - s[1] * I) * (sigma - s[2] * I)) / ((s[0] - s[1]) * (s[0] - s[2]));
}

}  // namespace detail

/// Tensile part sigma+ = sum_j max(0, s_j) n_j n_j^T of a symmetric stress (Pa); the
/// compressive part is sigma - sigma+. Gershgorin discs settle the all-tensile and
/// all-compressive cases at once. Otherwise the signs of the characteristic polynomial's
/// coefficients count the positive eigenvalues (Descartes' rule is exact for real roots, and
/// reliable while det sigma is well clear of its rounding error). With one positive eigenvalue
/// s3, sigma+ = s3 (sigma - s1)(sigma - s2) / ((s3 - s1)(s3 - s2)); with one negative s1,
/// sigma+ = sigma - s1 (sigma - s2)(sigma - s3) / ((s1 - s2)(s1 - s3)). The lone eigenvalue
/// comes from a few Halley steps, and the other two enter only through their sum and product
/// (the coefficients), so no trigonometric closed form is needed; the denominator is q'(s).
/// Both forms are stable, repeated eigenvalues included: the eigenvalue in front never exceeds
/// the gap it is divided by, because the others lie on the other side of zero. Where the
/// determinant is too small to trust, or the lone root is nearly double, the eigenvalues come
/// from Eigen's closed form instead.
inline Mat3 tensilePart(const Mat3& sigma) {
  double upper = -std::numeric_limits<double>::infinity();
  double lower = std::numeric_limits<double>::infinity();
  for (int i = 0; i < 3; ++i) {
    const double r = std::abs(sigma(i, (i + 1) % 3)) + std::abs(sigma(i, (i + 2) % 3));
    upper = std::max(upper, sigma(i, i) + r);
    lower = std::min(lower, sigma(i, i) - r);
  }
  if (upper <= 0.0) return Mat3::Zero();
  if (lower >= 0.0) return sigma;
  // q(x) = det(x I - sigma) = x^3 - t x^2 + c x - d.
  const double a = sigma(0, 0), b = sigma(1, 1), e = sigma(2, 2);
  const double u = sigma(0, 1), v = sigma(0, 2), w = sigma(1, 2);
  const double t = a + b + e;
  const double c = a * b + a * e + b * e - u * u - v * v - w * w;
  const double d = a * (b * e - w * w) - u * (u * e - w * v) + v * (u * w - b * v);
  const double scale = std::max(upper, -lower);  // bounds every |eigenvalue|
  if (!(std::abs(d) > 1e-12 * scale * scale * scale)) return detail::tensilePartClosedForm(sigma);
  // Sign changes along (1, -t, c, -d), zeros skipped: the number of positive eigenvalues.
  const int sign[3] = {t > 0.0 ? -1 : t < 0.0 ? 1 : 0, c > 0.0 ? 1 : c < 0.0 ? -1 : 0, d > 0.0 ? -1 : 1};
  int positive = 0, previous = 1;
  for (const int sg : sign)
    if (sg != 0) {
      positive += sg != previous ? 1 : 0;
      previous = sg;
    }
  if (positive == 0) return Mat3::Zero();
  if (positive == 3) return sigma;
  // Start beyond the lone root: the tighter of Gershgorin's bound and Samuelson's
  // (every eigenvalue within mean +- sqrt(2) standard deviations).
  const double mean = t / 3.0;
  const double spread = std::sqrt(std::max(0.0, 2.0 * ((t * t - 2.0 * c) / 3.0 - mean * mean)));
  const bool onePositive = positive == 1;
  const double start = onePositive ? std::min(upper, mean + spread) : std::max(lower, mean - spread);
  double s = 0.0;
  if (detail::cubicOuterRoot(t, c, d, start, 1e-15 * scale, s)) {
    const double sum = t - s, product = c - s * sum;  // of the other two eigenvalues
    const double dq = (3.0 * s - 2.0 * t) * s + c;     // q'(s) = (s - s_i)(s - s_j)
    const double tol = 1e-12 * scale;
    // The others on the far side of zero, as the count says (else the closed form decides).
    const bool consistent = onePositive ? s > 0.0 && sum <= tol : s < 0.0 && sum >= -tol;
    if (consistent && product >= -tol * scale && dq >= 0.5 * s * s) {
      const Mat3 projector = sigma * sigma - sum * sigma + product * Mat3::Identity();
      return onePositive ? Mat3((s / dq) * projector) : Mat3(sigma - (s / dq) * projector);
    }
  }
  return detail::tensilePartClosedForm(sigma);
}

/// Principal stresses (ascending, Pa) and directions (columns) of a symmetric stress.
inline void principalStresses(const Mat3& sigma, Vec3& values, Mat3& directions) {
  symmetricEigen(sigma, values, directions);
}

/// Tensile part sigma+ and compressive part sigma- = sigma - sigma+ of a symmetric stress
/// (method.md section 3, item 1), Pa.
inline void splitTensileCompressive(const Mat3& sigma, Mat3& tensile, Mat3& compressive) {
  tensile = tensilePart(sigma);
  compressive = sigma - tensile;
}

/// Signed singular value decomposition F = U diag(s) V^T with U and V proper rotations: a
/// reflection is carried by the smallest singular value s[2], which is then negative for an
/// inverted element (the form every inversion guard needs).
inline void properSvd(const Mat3& F, Mat3& U, Vec3& s, Mat3& V) {
  Eigen::JacobiSVD<Mat3> svd(F, Eigen::ComputeFullU | Eigen::ComputeFullV);
  U = svd.matrixU();
  V = svd.matrixV();
  s = svd.singularValues();
  if (U.determinant() < 0.0) {
    U.col(2) *= -1.0;
    s[2] *= -1.0;
  }
  if (V.determinant() < 0.0) {
    V.col(2) *= -1.0;
    s[2] *= -1.0;
  }
}

// GCC 12 reports a false "maybe uninitialized" inside Eigen's fixed-size JacobiSVD.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
/// F sigma_e (3x3, Pa) for an element near or past inversion: the St. Venant–Kirchhoff stress
/// of the signed singular values of F clamped from below at g (0 < g < 1), plus the rest
/// stiffness (lambda + 2 mu) times the overshoot below g, so an inverted element is pushed back
/// out (after Irving, Teran & Fedkiw 2004). Equals F * elasticStress(greenStrain(F)) whenever
/// no singular value is below g, so switching to it is continuous. Use it in place of F sigma_e
/// in forceMatrix().
inline Mat3 guardedElasticStressProduct(const Mat3& F, double lambda, double mu, double g) {
  Mat3 U, V;
  Vec3 s;
  properSvd(F, U, s, V);
  const Vec3 c = s.cwiseMax(g);
  const Vec3 epsHat = c.cwiseProduct(c) - Vec3::Ones();
  const double tr = epsHat.sum();
  Vec3 fs;
  for (int i = 0; i < 3; ++i) {
    fs[i] = c[i] * (lambda * tr + 2.0 * mu * epsHat[i]);
    if (s[i] < g) fs[i] += 2.0 * (lambda + 2.0 * mu) * (s[i] - g);
  }
  return U * fs.asDiagonal() * V.transpose();
}
#pragma GCC diagnostic pop

// ---- Corotational linear element (Müller & Gross 2004) ------------------------------------
// The element's rotation R is the rotation of the polar decomposition F = R S. The strain is
// the linear strain of the unrotated deformation, S - I, here written in the papers' Green
// convention (twice it, no 1/2) so the St. Venant–Kirchhoff kernels apply unchanged:
//   eps_c = 2 (S - I),  sigma_c = elasticStress(eps_c) = 2 sigma_lin(S - I),
//   energy density elasticEnergyDensity(eps_c) = mu |S - I|^2 + lambda/2 tr(S - I)^2,
//   force f_k = -(vol/2) R sigma_c B_k^T = -R K_e (R^T x - X) restricted to corner k,
// which is exactly minus the gradient of the energy (the derivative of R drops out because
// R sigma_c's contraction with dR vanishes: R^T dR is skew and sigma_c symmetric).
// The stress that fracture splits is the rotated linear stress R sigma_lin R^T.

/// The rotation R (proper, det +1) of the polar decomposition F = R S (F dimensionless 3x3).
/// For det F well above zero by Higham's scaled Newton iteration R <- (g R + R^-T / g) / 2;
/// near or past inversion (det F <= 1e-6 |F|^3) from the signed SVD F = U diag(s) V^T as
/// U V^T, the rotation whose S = V diag(s) V^T carries the reflection in a negative entry, so
/// an inverted element is pushed back out. Deterministic: a fixed sequence of operations.
inline Mat3 polarRotation(const Mat3& F) {
  const double n = F.norm();
  if (!(n > 0.0)) return Mat3::Identity();
  if (F.determinant() > 1e-6 * n * n * n) {
    Mat3 R = F;
    for (int it = 0; it < 40; ++it) {
      const Mat3 inv = R.inverse();
      // Frobenius-norm scaling for the first steps (fast from far away), then plain Newton
      // (quadratic convergence to the orthogonal factor).
      const double g = it < 6 ? std::sqrt(inv.norm() / R.norm()) : 1.0;
      const Mat3 next = 0.5 * (g * R + inv.transpose() / g);
      const double change = (next - R).norm();
      R = next;
      if (change <= 1e-15 * 1.7320508075688772) break;
    }
    return R;
  }
  Mat3 U, V;
  Vec3 s;
  properSvd(F, U, s, V);
  return U * V.transpose();
}

/// The corotational strain in the papers' convention, eps_c = 2 (sym(R^T F) - I), for F
/// (dimensionless) and its polar rotation R; dimensionless, symmetric.
inline Mat3 corotationalStrain(const Mat3& F, const Mat3& R) {
  const Mat3 s = R.transpose() * F;
  return s + s.transpose() - 2.0 * Mat3::Identity();
}

/// The corotational stress product P = R sigma_c (3x3, Pa): use it in place of F sigma in
/// forceMatrix(Mat3::Identity(), P, ...). sigma_c = elasticStress(corotationalStrain(F, R)).
inline Mat3 corotationalStressProduct(const Mat3& F, double lambda, double mu) {
  const Mat3 R = polarRotation(F);
  return R * elasticStress(corotationalStrain(F, R), lambda, mu);
}

/// Elastic energy density of the corotational element, J/m^3:
/// mu |S - I|^2 + lambda/2 tr(S - I)^2 with S = R^T F.
inline double corotationalEnergyDensity(const Mat3& F, double lambda, double mu) {
  return elasticEnergyDensity(corotationalStrain(F, polarRotation(F)), lambda, mu);
}

/// Scale-free quality of a tetrahedron in [0, 1]: the mean ratio 12 (3|V|)^(2/3) / sum(l^2),
/// 1 for a regular tetrahedron, 0 for a flat one.
inline double tetQuality(const Vec3& x0, const Vec3& x1, const Vec3& x2, const Vec3& x3) {
  const double v = std::abs(signedVolume(x0, x1, x2, x3));
  const double l2 = (x1 - x0).squaredNorm() + (x2 - x0).squaredNorm() + (x3 - x0).squaredNorm() +
                    (x2 - x1).squaredNorm() + (x3 - x1).squaredNorm() + (x3 - x2).squaredNorm();
  if (!(l2 > 0.0)) return 0.0;
  return 12.0 * std::cbrt(9.0 * v * v) / l2;
}

/// Smallest altitude of a tetrahedron, metres (3 |V| / largest face area): the length that
/// bounds the explicit stable step.
inline double minAltitude(const Vec3& x0, const Vec3& x1, const Vec3& x2, const Vec3& x3) {
  const double v = std::abs(signedVolume(x0, x1, x2, x3));
  const double a0 = (x2 - x1).cross(x3 - x1).norm();
  const double a1 = (x2 - x0).cross(x3 - x0).norm();
  const double a2 = (x1 - x0).cross(x3 - x0).norm();
  const double a3 = (x1 - x0).cross(x2 - x0).norm();
  const double amax = 0.5 * std::max(std::max(a0, a1), std::max(a2, a3));
  return amax > 0.0 ? 3.0 * v / amax : 0.0;
}

}  // namespace bf::kernels
