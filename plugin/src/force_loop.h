#pragma once
// The hot loop of FemBody::computeForces: elastic + damping forces of every element, written
// out by hand on the symmetric tensors (6 entries, not 9) so one element costs about 170
// multiply-adds. It computes exactly what element_kernels.h's reference composition computes;
// tests compare the two. Elements near inversion go through the guard kernel instead.
// Plastic bodies (O'Brien et al. 2002) instantiate it with Plastic = true: the stress then
// comes from the elastic strain eps - eps_p. Brittle bodies use the Plastic = false
// instantiation, which reads and computes nothing of plasticity.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/plasticity.h"
#include "bullet_fracture/types.h"
#include "corotational.h"
#include "element_scatter.h"
#include "parallel.h"

namespace bf::detail {

/// Inputs of the loop: rest data and runtime state as flat arrays.
struct ForceLoopInput {
  const Tet* tets;        // nTets
  const Mat3* dmInv;      // nTets
  const double* volume;   // nTets
  const double* x;        // positions, 3 x nNodes column-major
  const double* v;        // velocities, 3 x nNodes column-major
  std::size_t count;      // nTets
  double lambda, mu, phi, psi;
  double guardSingularValue;
  double* bound;           // out, per element (nTets), when Bound: see FemBody::elementBound_
  const Mat3* plastic = nullptr;  // plastic strain per element (nTets), read when Plastic
  bool corotational = false;      // the corotational element (corotational.h), never Plastic
  // When Bound and nodeBound is set: nodeBound[t[c]] += bound[e] gradNorm[e][c] in the scatter,
  // the fracture pass's per-node filter (FemBody::fracturePass) in the same order it adds them.
  double* nodeBound = nullptr;
  const std::array<double, 4>* gradNorm = nullptr;
  // Split (OwnerPlan): per element, the corners whose node another thread owns; their
  // contributions go to slot 4 e + c of `deferred` (4 doubles: force, then bound term).
  const std::uint8_t* deferMask = nullptr;
  double* deferred = nullptr;
};

// The reference path for one element near or past inversion: guard kernel for the elastic
// part, reference kernels for damping. Writes H = -(vol/2) FS Dm^-T (3x3, column j = corner j+1).
template <bool Damped, bool Plastic>
void guardedElementH(const ForceLoopInput& in, std::size_t e, const Mat3& F, double h[9]) {
  const Tet& t = in.tets[e];
  Mat3 fs = Plastic ? kernels::guardedPlasticStressProduct(F, in.plastic[e], in.lambda, in.mu,
                                                           in.guardSingularValue)
                    : kernels::guardedElasticStressProduct(F, in.lambda, in.mu, in.guardSingularValue);
  if (Damped) {
    const double* q = in.v;
    const Mat3 vs = kernels::edgeMatrix(Eigen::Map<const Vec3>(q + 3 * t[0]), Eigen::Map<const Vec3>(q + 3 * t[1]),
                                        Eigen::Map<const Vec3>(q + 3 * t[2]), Eigen::Map<const Vec3>(q + 3 * t[3]));
    fs += F * kernels::dampingStress(kernels::strainRate(F, vs * in.dmInv[e]), in.phi, in.psi);
  }
  const Mat3 hm = kernels::forceMatrix(Mat3::Identity(), fs, in.dmInv[e], in.volume[e]);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) h[r * 3 + c] = hm(r, c);
}

/// Adds the internal force of every element of [begin, end) (end clamped to in.count) to f
/// (3 x nNodes, column-major). Returns the number of elements the inversion guard handled.
/// Elements go in batches: gather corner differences into small structure-of-arrays buffers,
/// do the arithmetic in a loop the compiler vectorises across elements, then scatter.
/// With Store, nothing is scattered: element e's H (9 entries, H(r, c) at 9 e + 3 r + c) is
/// written to f instead, for a gather in a fixed order (accumulateForces on threads).
/// With Split, corners in in.deferMask go to in.deferred instead of f (see OwnerPlan).
template <bool Damped, bool Bound, bool Plastic = false, bool Store = false, bool Split = false>
int accumulateElementForces(const ForceLoopInput& in, double* __restrict f, std::size_t begin = 0,
                            std::size_t end = static_cast<std::size_t>(-1)) {
  constexpr int B = 8;
  if (end > in.count) end = in.count;
  const double lambda = in.lambda, twoMu = 2.0 * in.mu, phi = in.phi, twoPsi = 2.0 * in.psi;
  const double g = in.guardSingularValue, guardDet = g * g * g;
  const double* __restrict x = in.x;
  const double* __restrict v = in.v;
  int guarded = 0;
  alignas(64) double ds[9][B], vs[9][B], mi[9][B], kv[B], H[9][B], det[B], Fb[9][B], bnd[B];
  alignas(64) double pl[6][B];  // plastic strain xx, yy, zz, xy, xz, yz (Plastic only)
  for (std::size_t e0 = begin; e0 < end; e0 += B) {
    const int nb = static_cast<int>(std::min<std::size_t>(B, end - e0));
    // Gather. A short last batch repeats its last element; its results are not scattered.
    for (int j = 0; j < B; ++j) {
      const std::size_t e = e0 + static_cast<std::size_t>(j < nb ? j : nb - 1);
      const Tet& t = in.tets[e];
      const double* m = in.dmInv[e].data();
      for (int k = 0; k < 9; ++k) mi[k][j] = m[k];
      kv[j] = -0.5 * in.volume[e];
      if (Plastic) {
        const Mat3& p = in.plastic[e];
        pl[0][j] = p(0, 0), pl[1][j] = p(1, 1), pl[2][j] = p(2, 2);
        pl[3][j] = p(0, 1), pl[4][j] = p(0, 2), pl[5][j] = p(1, 2);
      }
      const double* p0 = x + 3 * t[0];
      const double* p1 = x + 3 * t[1];
      const double* p2 = x + 3 * t[2];
      const double* p3 = x + 3 * t[3];
      for (int r = 0; r < 3; ++r) {
        ds[r * 3 + 0][j] = p1[r] - p0[r];
        ds[r * 3 + 1][j] = p2[r] - p0[r];
        ds[r * 3 + 2][j] = p3[r] - p0[r];
      }
      if (Damped) {
        const double* q0 = v + 3 * t[0];
        const double* q1 = v + 3 * t[1];
        const double* q2 = v + 3 * t[2];
        const double* q3 = v + 3 * t[3];
        for (int r = 0; r < 3; ++r) {
          vs[r * 3 + 0][j] = q1[r] - q0[r];
          vs[r * 3 + 1][j] = q2[r] - q0[r];
          vs[r * 3 + 2][j] = q3[r] - q0[r];
        }
      }
    }
    // Arithmetic, element j in lane j. m[c * 3 + r] = Dm^-1(r, c) (column-major).
    for (int j = 0; j < B; ++j) {
      double F[3][3], D[3][3];
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c)
          F[r][c] = ds[r * 3 + 0][j] * mi[c * 3 + 0][j] + ds[r * 3 + 1][j] * mi[c * 3 + 1][j] +
                    ds[r * 3 + 2][j] * mi[c * 3 + 2][j];
      det[j] = F[0][0] * (F[1][1] * F[2][2] - F[1][2] * F[2][1]) -
               F[0][1] * (F[1][0] * F[2][2] - F[1][2] * F[2][0]) +
               F[0][2] * (F[1][0] * F[2][1] - F[1][1] * F[2][0]);
      // Green strain eps = F^T F - I, symmetric: six entries.
      const double c00 = F[0][0] * F[0][0] + F[1][0] * F[1][0] + F[2][0] * F[2][0] - 1.0;
      const double c11 = F[0][1] * F[0][1] + F[1][1] * F[1][1] + F[2][1] * F[2][1] - 1.0;
      const double c22 = F[0][2] * F[0][2] + F[1][2] * F[1][2] + F[2][2] * F[2][2] - 1.0;
      const double c01 = F[0][0] * F[0][1] + F[1][0] * F[1][1] + F[2][0] * F[2][1];
      const double c02 = F[0][0] * F[0][2] + F[1][0] * F[1][2] + F[2][0] * F[2][2];
      const double c12 = F[0][1] * F[0][2] + F[1][1] * F[1][2] + F[2][1] * F[2][2];
      // Elastic strain: the total minus the plastic strain (the same as c for brittle bodies).
      double e00 = c00, e11 = c11, e22 = c22, e01 = c01, e02 = c02, e12 = c12;
      if (Plastic) {
        e00 -= pl[0][j], e11 -= pl[1][j], e22 -= pl[2][j];
        e01 -= pl[3][j], e02 -= pl[4][j], e12 -= pl[5][j];
      }
      const double diag = lambda * (e00 + e11 + e22);
      double s00 = diag + twoMu * e00, s11 = diag + twoMu * e11, s22 = diag + twoMu * e22;
      double s01 = twoMu * e01, s02 = twoMu * e02, s12 = twoMu * e12;
      if (Damped) {
        for (int r = 0; r < 3; ++r)
          for (int c = 0; c < 3; ++c)
            D[r][c] = vs[r * 3 + 0][j] * mi[c * 3 + 0][j] + vs[r * 3 + 1][j] * mi[c * 3 + 1][j] +
                      vs[r * 3 + 2][j] * mi[c * 3 + 2][j];
        // nu = F^T Fdot + Fdot^T F = G + G^T with G = F^T Fdot.
        const double g00 = F[0][0] * D[0][0] + F[1][0] * D[1][0] + F[2][0] * D[2][0];
        const double g11 = F[0][1] * D[0][1] + F[1][1] * D[1][1] + F[2][1] * D[2][1];
        const double g22 = F[0][2] * D[0][2] + F[1][2] * D[1][2] + F[2][2] * D[2][2];
        const double g01 = F[0][0] * D[0][1] + F[1][0] * D[1][1] + F[2][0] * D[2][1];
        const double g10 = F[0][1] * D[0][0] + F[1][1] * D[1][0] + F[2][1] * D[2][0];
        const double g02 = F[0][0] * D[0][2] + F[1][0] * D[1][2] + F[2][0] * D[2][2];
        const double g20 = F[0][2] * D[0][0] + F[1][2] * D[1][0] + F[2][2] * D[2][0];
        const double g12 = F[0][1] * D[0][2] + F[1][1] * D[1][2] + F[2][1] * D[2][2];
        const double g21 = F[0][2] * D[0][1] + F[1][2] * D[1][1] + F[2][2] * D[2][1];
        const double n00 = 2.0 * g00, n11 = 2.0 * g11, n22 = 2.0 * g22;
        const double vdiag = phi * (n00 + n11 + n22);
        s00 += vdiag + twoPsi * n00;
        s11 += vdiag + twoPsi * n11;
        s22 += vdiag + twoPsi * n22;
        s01 += twoPsi * (g01 + g10);
        s02 += twoPsi * (g02 + g20);
        s12 += twoPsi * (g12 + g21);
      }
      if (Bound) {
        // (vol/2) |F|_2 |sigma|_2, each spectral norm bounded by the largest absolute row sum
        // (of F^T F for F): times |B_k| it bounds corner k's separation contribution.
        const double r0 = std::abs(c00 + 1.0) + std::abs(c01) + std::abs(c02);
        const double r1 = std::abs(c01) + std::abs(c11 + 1.0) + std::abs(c12);
        const double r2 = std::abs(c02) + std::abs(c12) + std::abs(c22 + 1.0);
        const double q0 = std::abs(s00) + std::abs(s01) + std::abs(s02);
        const double q1 = std::abs(s01) + std::abs(s11) + std::abs(s12);
        const double q2 = std::abs(s02) + std::abs(s12) + std::abs(s22);
        bnd[j] = -kv[j] * std::sqrt(std::max(std::max(r0, r1), r2)) * std::max(std::max(q0, q1), q2);
      }
      // Fold -(vol/2) into the stress once, then H = F S Dm^-T.
      const double k = kv[j];
      s00 *= k, s11 *= k, s22 *= k, s01 *= k, s02 *= k, s12 *= k;
      for (int r = 0; r < 3; ++r) {
        const double a = F[r][0] * s00 + F[r][1] * s01 + F[r][2] * s02;
        const double b = F[r][0] * s01 + F[r][1] * s11 + F[r][2] * s12;
        const double c = F[r][0] * s02 + F[r][1] * s12 + F[r][2] * s22;
        H[r * 3 + 0][j] = a * mi[0][j] + b * mi[3][j] + c * mi[6][j];
        H[r * 3 + 1][j] = a * mi[1][j] + b * mi[4][j] + c * mi[7][j];
        H[r * 3 + 2][j] = a * mi[2][j] + b * mi[5][j] + c * mi[8][j];
        Fb[r * 3 + 0][j] = F[r][0];
        Fb[r * 3 + 1][j] = F[r][1];
        Fb[r * 3 + 2][j] = F[r][2];
      }
    }
    // Scatter; elements near inversion are redone through the guard first.
    for (int j = 0; j < nb; ++j) {
      const std::size_t e = e0 + static_cast<std::size_t>(j);
      double h[9];
      if (det[j] < guardDet) {
        Mat3 F;
        for (int r = 0; r < 3; ++r)
          for (int c = 0; c < 3; ++c) F(r, c) = Fb[r * 3 + c][j];
        guardedElementH<Damped, Plastic>(in, e, F, h);
        ++guarded;
      } else {
        for (int k = 0; k < 9; ++k) h[k] = H[k][j];
      }
      if (Bound) in.bound[e] = bnd[j];
      if (Store) {
        for (int k = 0; k < 9; ++k) f[9 * e + static_cast<std::size_t>(k)] = h[k];
        continue;
      }
      scatterElementH<Bound, Split>(in, e, h, Bound ? bnd[j] : 0.0, f);
    }
  }
  return guarded;
}

/// Where accumulateForces may run on threads: the body's node -> element incidence (sorted)
/// and a per-element scratch buffer it grows as needed.
struct ForceLoopThreads {
  int threads = 1;
  const std::vector<std::vector<std::int32_t>>* incident = nullptr;
  const std::vector<Tet>* tets = nullptr;
  std::vector<double>* scratch = nullptr;
  std::size_t nodes = 0;
};

/// accumulateElementForces over all elements into f, which must be zero (3 x nNodes): on one
/// thread the serial scatter; on several (parallel.h) per-element H into the scratch buffer,
/// then each node sums its elements' contributions in ascending element order, the same
/// operations in the same order as the scatter, so the result is bit-identical.
template <bool Damped, bool Bound, bool Plastic = false>
int accumulateForces(const ForceLoopInput& in, double* __restrict f, const ForceLoopThreads& th) {
  if (!runParallel(th.threads, in.count))
    return in.corotational ? accumulateCorotationalElementForces<Damped, Bound>(in, f, 0, in.count)
                           : accumulateElementForces<Damped, Bound, Plastic>(in, f);
  reserveScratch(*th.scratch, 9 * in.count);
  double* h = th.scratch->data();
  auto elements = [&](std::size_t b, std::size_t e) {
    if (in.corotational) return accumulateCorotationalElementForces<Damped, Bound, true>(in, h, b, e);
    return accumulateElementForces<Damped, Bound, Plastic, true>(in, h, b, e);
  };
  const long guarded = elementsThenNodes(th.threads, in.count, elements, th.nodes, *th.incident,
                                         *th.tets, [&](std::size_t i, std::size_t e, int k) {
    const double* he = h + 9 * e;
    double* fi = f + 3 * i;
    if (k == 0) {
      for (int r = 0; r < 3; ++r) fi[r] -= he[r * 3 + 0] + he[r * 3 + 1] + he[r * 3 + 2];
    } else {
      for (int r = 0; r < 3; ++r) fi[r] += he[r * 3 + k - 1];
    }
  });
  return static_cast<int>(guarded);
}

/// accumulateElementForces over all elements on plan.threads threads with the owner split
/// (parallel.h, OwnerPlan, ownerRegionRanges): in one parallel region the threads zero f (and
/// in.nodeBound) over contiguous node ranges, scatter their element ranges, add the deferred
/// contributions they wrote in element order, and then call nodeTail(part, begin, end) on
/// their runs of nodes (gravity, ground, kick, drift: anything that reads and writes the
/// nodes of the range only; `part` names the caller's own output for that part). The force
/// at every node is the one-thread scatter's, bit for bit. `deferred` must hold 16 nTets.
/// Returns the number of guarded elements.
template <bool Damped, bool Bound, bool Plastic, class NodeTail>
int accumulateForcesOwned(const ForceLoopInput& in, double* __restrict f, const OwnerPlan& plan,
                          NodeTail&& nodeTail) {
  const auto zero = [&](std::size_t b, std::size_t e) {
    std::fill(f + 3 * b, f + 3 * e, 0.0);
    if (Bound && in.nodeBound != nullptr) std::fill(in.nodeBound + b, in.nodeBound + e, 0.0);
  };
  const auto scatter = [&](std::size_t uk) {
    // The plain scatter outside the batches that defer corners (splitRanges).
    if (in.corotational)
      return splitRanges(
          plan, uk,
          [&](std::size_t b, std::size_t e) { return accumulateCorotationalElementForces<Damped, Bound, false, false>(in, f, b, e); },
          [&](std::size_t b, std::size_t e) { return accumulateCorotationalElementForces<Damped, Bound, false, true>(in, f, b, e); });
    return splitRanges(
        plan, uk,
        [&](std::size_t b, std::size_t e) { return accumulateElementForces<Damped, Bound, Plastic, false, false>(in, f, b, e); },
        [&](std::size_t b, std::size_t e) { return accumulateElementForces<Damped, Bound, Plastic, false, true>(in, f, b, e); });
  };
  const auto gather = [&](std::size_t uk) {
    for (std::size_t a = plan.writerBegin[uk]; a < plan.writerBegin[uk + 1]; ++a) {
      const auto i = static_cast<std::size_t>(plan.writerNode[a]);
      const double* d = in.deferred + 4 * static_cast<std::size_t>(plan.writerSlot[a]);
      f[3 * i] += d[0];
      f[3 * i + 1] += d[1];
      f[3 * i + 2] += d[2];
      if (Bound && in.nodeBound != nullptr) in.nodeBound[i] += d[3];
    }
  };
  return static_cast<int>(ownerRegionRanges(plan, zero, scatter, gather, nodeTail));
}

}  // namespace bf::detail
