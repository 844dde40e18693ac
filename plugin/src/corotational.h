#pragma once
// The force loop of the corotational linear element (Müller & Gross 2004; element_kernels.h
// has the kernels and the derivation): per element the polar rotation R of F, the linear
// stress of the unrotated strain, and the force -(vol/2) R sigma_c B_k^T, plus the same
// strain-rate damping as the St. Venant–Kirchhoff loop. No inversion guard is needed: the
// polar rotation of an inverted element is proper and its strain carries the reflection, so
// the force pushes it back out. Written with Eigen's fixed-size types (the polar iteration,
// not the arithmetic around it, is the cost); the same scatter and threaded gather as
// force_loop.h, so one or several threads give the same bits.

#include <algorithm>
#include <cmath>
#include <cstddef>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/types.h"
#include "element_scatter.h"

namespace bf::detail {

/// H = -(vol/2) P Dm^-T (H(r, c) at h[3 r + c], column c = corner c + 1) of corotational element
/// e, and with Bound its candidate bound (vol/2) |P|_2 bound (see force_loop.h). x, v: 3 x nNodes.
template <bool Damped, bool Bound, class In>
void corotationalElementH(const In& in, std::size_t e, double h[9]) {
  const Tet& t = in.tets[e];
  const Mat3& dmInv = in.dmInv[e];
  using CMap = Eigen::Map<const Vec3>;
  const double* x = in.x;
  const Mat3 F = kernels::edgeMatrix(CMap(x + 3 * t[0]), CMap(x + 3 * t[1]), CMap(x + 3 * t[2]),
                                     CMap(x + 3 * t[3])) * dmInv;
  const Mat3 R = kernels::polarRotation(F);
  const Mat3 sigma = kernels::elasticStress(kernels::corotationalStrain(F, R), in.lambda, in.mu);
  Mat3 P = R * sigma;
  Mat3 sigmaD = Mat3::Zero();
  if (Damped) {
    const double* v = in.v;
    const Mat3 Fdot = kernels::edgeMatrix(CMap(v + 3 * t[0]), CMap(v + 3 * t[1]), CMap(v + 3 * t[2]),
                                          CMap(v + 3 * t[3])) * dmInv;
    sigmaD = kernels::dampingStress(kernels::strainRate(F, Fdot), in.phi, in.psi);
    P += F * sigmaD;
  }
  if (Bound) {
    // |P|_2 <= |sigma|_2 + |F|_2 |sigma_d|_2, each bounded by its largest absolute row sum.
    auto rowSum = [](const Mat3& m) { return m.cwiseAbs().rowwise().sum().maxCoeff(); };
    const double f2 = Damped ? std::sqrt(rowSum(F.transpose() * F)) : 0.0;
    in.bound[e] = 0.5 * in.volume[e] * (rowSum(sigma) + std::max(1.0, f2) * rowSum(sigmaD));
  }
  const Mat3 hm = kernels::forceMatrix(Mat3::Identity(), P, dmInv, in.volume[e]);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) h[r * 3 + c] = hm(r, c);
}

/// Adds the corotational internal force of elements [begin, end) to f (3 x nNodes) as the
/// St. Venant-Kirchhoff loop does (scatterElementH: bound, owner split), or with Store writes
/// each element's H to f[9 e ..] for the threaded gather. Returns 0 (no element
/// needs the inversion guard).
template <bool Damped, bool Bound, bool Store = false, bool Split = false, class In>
int accumulateCorotationalElementForces(const In& in, double* __restrict f, std::size_t begin,
                                        std::size_t end) {
  if (end > in.count) end = in.count;
  for (std::size_t e = begin; e < end; ++e) {
    double h[9];
    corotationalElementH<Damped, Bound>(in, e, h);
    if (Store) {
      for (int k = 0; k < 9; ++k) f[9 * e + static_cast<std::size_t>(k)] = h[k];
      continue;
    }
    scatterElementH<Bound, Split>(in, e, h, Bound ? in.bound[e] : 0.0, f);
  }
  return 0;
}

}  // namespace bf::detail
