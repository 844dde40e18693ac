// Element kernels: strain, stress, forces, energy, differentials, stress split, quality.
#include "bullet_fracture/element_kernels.h"

#include <random>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "support/helpers.h"

namespace bf {
namespace {

using kernels::edgeMatrix;

using Element = test::RestTet;

// A random, reasonably shaped rest tetrahedron (quality bounded away from 0).
Element randomElement(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  Mat34 base, rest;
  base << 0, 1, 0, 0,  //
      0, 0, 1, 0,      //
      0, 0, 0, 1;
  for (int k = 0; k < 4; ++k)
    for (int a = 0; a < 3; ++a) rest(a, k) = 0.1 * (base(a, k) + u(rng));
  if (edgeMatrix(rest.col(0), rest.col(1), rest.col(2), rest.col(3)).determinant() < 0)
    rest.col(1).swap(rest.col(2));
  return test::restTetOf(rest);
}

Mat3 gradientOf(const Element& el, const Mat34& x) {
  return edgeMatrix(x.col(0), x.col(1), x.col(2), x.col(3)) * el.dmInv;
}

double energyOf(const Element& el, const Mat34& x, double lambda, double mu) {
  return el.vol * kernels::elasticEnergyDensity(kernels::greenStrain(gradientOf(el, x)), lambda, mu);
}

Mat34 forcesOf(const Element& el, const Mat34& x, double lambda, double mu) {
  const Mat3 F = gradientOf(el, x);
  return kernels::nodalForces(F, kernels::elasticStress(kernels::greenStrain(F), lambda, mu),
                              el.dmInv, el.vol);
}

TEST(ElementKernels, ShapeGradientsAreGradientsOfBarycentricCoordinates) {
  std::mt19937 rng(1);
  const Element el = randomElement(rng);
  const Mat43 B = kernels::shapeGradients(el.dmInv);
  // beta = [m; 1]^-1 has B as its first three columns: [m; 1] * beta = I.
  Eigen::Matrix4d m1;
  m1.topRows<3>() = el.rest;
  m1.row(3).setOnes();
  const Eigen::Matrix4d beta = m1.inverse();
  EXPECT_LT((beta.leftCols<3>() - B).norm(), 1e-12 * B.norm());
}

TEST(ElementKernels, RigidMotionHasZeroStrainAndForce) {
  std::mt19937 rng(2);
  for (int trial = 0; trial < 100; ++trial) {
    const Element el = randomElement(rng);
    const Mat3 R = test::randomRotation(rng);
    const Vec3 c(0.3, -2.0, 5.0);
    const Mat34 x = (R * el.rest).colwise() + c;
    const Mat3 F = gradientOf(el, x);
    EXPECT_LT(kernels::greenStrain(F).norm(), test::kRoundoff);
    // Force scale: mu times the element's area scale, a unit-strain force.
    const double mu = 1e7, lambda = 2e7;
    const double scale = mu * std::cbrt(el.vol * el.vol);
    EXPECT_LT(forcesOf(el, x, lambda, mu).norm(), test::kRoundoff * scale);
    // A rigid velocity field (omega x r) has zero strain rate.
    const Vec3 w(0.7, -1.1, 2.3);
    Mat34 v;
    for (int k = 0; k < 4; ++k) v.col(k) = Vec3(1, 2, 3) + w.cross(Vec3(x.col(k)));
    const Mat3 Fdot = edgeMatrix(v.col(0), v.col(1), v.col(2), v.col(3)) * el.dmInv;
    EXPECT_LT(kernels::strainRate(F, Fdot).norm(), test::kRoundoff * w.norm());
  }
}

TEST(ElementKernels, ForcesAreMinusEnergyGradient) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double lambda = 3.1e6, mu = 1.7e6;
  for (int trial = 0; trial < 50; ++trial) {
    const Element el = randomElement(rng);
    // Deformed state: random affine map plus per-node noise, up to ~30 % strain.
    Mat3 A = Mat3::Identity();
    for (int i = 0; i < 9; ++i) A(i / 3, i % 3) += 0.3 * u(rng);
    Mat34 x = A * el.rest;
    for (int k = 0; k < 4; ++k)
      for (int a = 0; a < 3; ++a) x(a, k) += 0.01 * u(rng);
    const Mat34 f = forcesOf(el, x, lambda, mu);
    const double h = 1e-6 * 0.1;  // relative to the 0.1 m element size
    for (int k = 0; k < 4; ++k)
      for (int a = 0; a < 3; ++a) {
        Mat34 xp = x, xm = x;
        xp(a, k) += h;
        xm(a, k) -= h;
        const double fd = -(energyOf(el, xp, lambda, mu) - energyOf(el, xm, lambda, mu)) / (2 * h);
        EXPECT_NEAR(f(a, k), fd, 1e-6 * f.norm())
            << "trial " << trial << ", node " << k << ", component " << a;
      }
  }
}

TEST(ElementKernels, ForceDifferentialMatchesFiniteDifferences) {
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double lambda = 2e6, mu = 1e6;
  for (int trial = 0; trial < 30; ++trial) {
    const Element el = randomElement(rng);
    Mat3 A = Mat3::Identity();
    for (int i = 0; i < 9; ++i) A(i / 3, i % 3) += 0.2 * u(rng);
    const Mat34 x = A * el.rest;
    Mat34 dx;
    for (int i = 0; i < 12; ++i) dx(i % 3, i / 3) = u(rng);
    const Mat3 F = gradientOf(el, x);
    const Mat34 df = kernels::elasticForceDifferential(F, el.dmInv, el.vol, lambda, mu, dx);
    const double h = 1e-7;
    const Mat34 fd = (forcesOf(el, x + h * dx, lambda, mu) - forcesOf(el, x - h * dx, lambda, mu)) / (2 * h);
    EXPECT_LT((df - fd).norm(), 1e-6 * df.norm()) << "trial " << trial;
  }
}

TEST(ElementKernels, NodalForcesMatchPapersDoubleSum) {
  // f_i = -(vol/2) sum_j p_j sum_k sum_l beta_jl beta_ik sigma_kl (O'Brien & Hodgins eq. 6).
  std::mt19937 rng(5);
  const Element el = randomElement(rng);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Mat34 x = el.rest;
  for (int i = 0; i < 12; ++i) x(i % 3, i / 3) += 0.01 * u(rng);
  Mat3 sigma;
  for (int i = 0; i < 9; ++i) sigma(i / 3, i % 3) = u(rng);
  sigma = (sigma + sigma.transpose()).eval();
  const Mat43 beta = kernels::shapeGradients(el.dmInv);
  const Mat34 f = kernels::nodalForces(gradientOf(el, x), sigma, el.dmInv, el.vol);
  for (int i = 0; i < 4; ++i) {
    Vec3 fi = Vec3::Zero();
    for (int j = 0; j < 4; ++j)
      for (int k = 0; k < 3; ++k)
        for (int l = 0; l < 3; ++l) fi += Vec3(x.col(j)) * beta(j, l) * beta(i, k) * sigma(k, l);
    fi *= -0.5 * el.vol;
    EXPECT_LT((fi - Vec3(f.col(i))).norm(), 1e-12 * f.norm()) << "node " << i;
  }
}

TEST(ElementKernels, EnergyMatchesSmallStrainLinearElasticity) {
  // For small strain e (symmetric), F = I + e: eps ~ 2e, W/vol ~ lambda/2 tr(e)^2 + mu e:e.
  const double lambda = 2e6, mu = 1e6, s = 1e-6;
  Mat3 e;
  e << 1, 0.2, 0.3, 0.2, -0.5, 0.1, 0.3, 0.1, 0.7;
  e *= s;
  const Mat3 eps = kernels::greenStrain(Mat3::Identity() + e);
  const double w = kernels::elasticEnergyDensity(eps, lambda, mu);
  const double lin = lambda / 2 * e.trace() * e.trace() + mu * e.cwiseProduct(e).sum();
  EXPECT_NEAR(w, lin, 1e-5 * lin);
}

TEST(ElementKernels, TensileCompressiveSplitHandlesRepeatedEigenvalues) {
  std::mt19937 rng(6);
  const Mat3 R = test::randomRotation(rng);
  for (const Vec3& s : {Vec3(2, 2, -1), Vec3(3, 3, 3), Vec3(-1, -1, -1), Vec3(0, 0, 5), Vec3(-4, 1e-9, 1e-9)}) {
    const Mat3 sigma = R * s.asDiagonal() * R.transpose();
    Mat3 plus, minus;
    kernels::splitTensileCompressive(sigma, plus, minus);
    EXPECT_LT((plus + minus - sigma).norm(), 1e-12 * sigma.norm());
    const Vec3 expectedPlus = s.cwiseMax(0.0);
    const Mat3 ref = R * expectedPlus.asDiagonal() * R.transpose();
    EXPECT_LT((plus - ref).norm(), 1e-9 * sigma.norm()) << s.transpose();
    Eigen::SelfAdjointEigenSolver<Mat3> ep(plus), em(minus);
    EXPECT_GE(ep.eigenvalues().minCoeff(), -1e-9 * sigma.norm());
    EXPECT_LE(em.eigenvalues().maxCoeff(), 1e-9 * sigma.norm());
  }
}

TEST(ElementKernels, TensilePartMatchesTheSpectralDefinition) {
  // sigma+ = R max(s, 0) R^T against Eigen's iterative eigensolver, over random stresses of
  // every sign pattern and spectra with repeated, tiny and clustered eigenvalues, across
  // 20 orders of magnitude: every branch of tensilePart (Gershgorin, the sign count, the
  // lone-root iteration, the closed-form fallback). The bound 1e-8 |sigma| is what Eigen's
  // closed form reaches for two eigenvalues clustered near zero; elsewhere it is ~1e-15.
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int k = 0; k < 20000; ++k) {
    const Mat3 R = test::randomRotation(rng);
    Vec3 s(u(rng), u(rng), u(rng));
    switch (k % 6) {
      case 1: s[1] = s[2]; break;                             // repeated
      case 2: s[0] *= 1e-9; break;                            // one near zero
      case 3: s[1] *= 1e-12, s[2] *= 1e-12; break;            // two near zero
      case 4: s = s.cwiseAbs() * (k % 12 < 6 ? 1.0 : -1.0); break;  // one sign
      case 5: s[2] = -s[1] * (1.0 + 1e-6 * u(rng)); break;   // opposite pair
      default: break;
    }
    s *= std::pow(10.0, 10.0 * u(rng));
    const Mat3 sigma = R * s.asDiagonal() * R.transpose();
    Eigen::SelfAdjointEigenSolver<Mat3> es(sigma);
    const Mat3 ref = es.eigenvectors() * es.eigenvalues().cwiseMax(0.0).asDiagonal() * es.eigenvectors().transpose();
    const double err = (kernels::tensilePart(sigma) - ref).norm() / sigma.norm();
    ASSERT_LT(err, 1e-8) << "stress " << k << " eigenvalues " << s.transpose();
  }
}

TEST(ElementKernels, QualityIsOneForRegularAndScaleFree) {
  const Vec3 a(1, 1, 1), b(1, -1, -1), c(-1, 1, -1), d(-1, -1, 1);
  EXPECT_NEAR(kernels::tetQuality(a, b, c, d), 1.0, 1e-14);
  EXPECT_NEAR(kernels::tetQuality(1e-3 * a, 1e-3 * b, 1e-3 * c, 1e-3 * d), 1.0, 1e-12);
  // Flattening it drives the quality to zero.
  EXPECT_LT(kernels::tetQuality(a, b, c, (a + b + c) / 3.0 + Vec3(0, 0, 1e-9)), 1e-5);
  // The corner of a cube: edge lengths 1,1,1,sqrt2 x3, volume 1/6.
  const double q = kernels::tetQuality(Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(0, 0, 1));
  EXPECT_NEAR(q, 12.0 * std::cbrt(9.0 / 36.0) / 9.0, 1e-14);
}

TEST(ElementKernels, MinAltitudeOfRegularTet) {
  // Regular tet of edge a has height a sqrt(2/3).
  const Vec3 a(1, 1, 1), b(1, -1, -1), c(-1, 1, -1), d(-1, -1, 1);
  const double edge = (a - b).norm();
  EXPECT_NEAR(kernels::minAltitude(a, b, c, d), edge * std::sqrt(2.0 / 3.0), 1e-14);
}

}  // namespace
}  // namespace bf

namespace bf {
namespace {

TEST(ElementKernels, GuardEqualsStVKAboveThresholdAndIsContinuous) {
  std::mt19937 rng(7);
  const double lambda = 2e6, mu = 1e6, g = 0.6;
  for (int trial = 0; trial < 50; ++trial) {
    const Mat3 U = test::randomRotation(rng), V = test::randomRotation(rng);
    std::uniform_real_distribution<double> u(g + 1e-3, 1.6);
    const Vec3 s(u(rng), u(rng), u(rng));
    const Mat3 F = U * s.asDiagonal() * V.transpose();
    const Mat3 ref = F * kernels::elasticStress(kernels::greenStrain(F), lambda, mu);
    const Mat3 got = kernels::guardedElasticStressProduct(F, lambda, mu, g);
    EXPECT_LT((got - ref).norm(), 1e-9 * ref.norm()) << "trial " << trial;
  }
  // Continuity across the threshold in the smallest singular value.
  const Mat3 U = test::randomRotation(rng), V = test::randomRotation(rng);
  auto at = [&](double s3) {
    return kernels::guardedElasticStressProduct(U * Vec3(1.1, 0.9, s3).asDiagonal() * V.transpose(),
                                               lambda, mu, g);
  };
  EXPECT_LT((at(g + 1e-9) - at(g - 1e-9)).norm(), 1e-5 * at(g).norm());
}

TEST(ElementKernels, GuardPushesAnInvertedElementBackOut) {
  // Reflected through its third axis, St. Venant–Kirchhoff sees zero strain and no force;
  // the guard sees a singular value of -1 and must resist, i.e. its energy decreases as
  // the element un-inverts: the work rate of F sigma against dF = e3 e3^T is negative.
  const double lambda = 2e6, mu = 1e6, g = 0.6;
  const Mat3 F = Vec3(1, 1, -1).asDiagonal();
  EXPECT_LT((F * kernels::elasticStress(kernels::greenStrain(F), lambda, mu)).norm(), 1e-9);
  const Mat3 fs = kernels::guardedElasticStressProduct(F, lambda, mu, g);
  // Force on the stretch coordinate s3 is -dW/ds3 = -fs(2,2)/2: positive, pushing s3 up to +1.
  EXPECT_LT(fs(2, 2), -(lambda + 2 * mu));
}

}  // namespace
}  // namespace bf
