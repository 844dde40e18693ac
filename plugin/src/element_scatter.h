#pragma once
// The scatter of one element's force matrix H into the node forces, shared by the force loops
// of both elements (force_loop.h, corotational.h): corners 1-3 get H's columns, corner 0 minus
// their sum; with Bound the fracture pass's per-node bound; with Split (the owner split of
// parallel.h) the corners another thread owns go to the deferred buffer instead.
#include <array>
#include <cstddef>

#include "bullet_fracture/types.h"

namespace bf::detail {

/// Adds element e's H (3 x 3, row-major) to f (3 x nNodes) at its corners, and with Bound and
/// in.nodeBound its bound `bnd` times each corner's gradient norm to in.nodeBound; with Split
/// the corners in in.deferMask[e] go to in.deferred[16 e ..] (force, then bound term).
template <bool Bound, bool Split, class In>
inline void scatterElementH(const In& in, std::size_t e, const double* h, double bnd,
                            double* __restrict f) {
  const Tet& t = in.tets[e];
  if (Bound && in.nodeBound != nullptr) {
    const std::array<double, 4>& gn = in.gradNorm[e];
    for (int c = 0; c < 4; ++c) {
      const double term = bnd * gn[static_cast<std::size_t>(c)];
      if (Split && (in.deferMask[e] & (1u << c)))
        in.deferred[4 * (4 * e + static_cast<std::size_t>(c)) + 3] = term;
      else
        in.nodeBound[t[static_cast<std::size_t>(c)]] += term;
    }
  }
  if (Split && in.deferMask[e] != 0) {
    // Same values as below; the deferred ones are added later in the same order. Corner 0
    // is stored negated: a - s and a + (-s) are the same IEEE operation.
    const unsigned mask = in.deferMask[e];
    double* d = in.deferred + 16 * e;
    for (int r = 0; r < 3; ++r) {
      const double a1 = h[r * 3 + 0], a2 = h[r * 3 + 1], a3 = h[r * 3 + 2];
      const double s0 = a1 + a2 + a3;
      if (mask & 1u) d[r] = -s0; else f[3 * t[0] + r] -= s0;
      if (mask & 2u) d[4 + r] = a1; else f[3 * t[1] + r] += a1;
      if (mask & 4u) d[8 + r] = a2; else f[3 * t[2] + r] += a2;
      if (mask & 8u) d[12 + r] = a3; else f[3 * t[3] + r] += a3;
    }
    return;
  }
  double* f0 = f + 3 * t[0];
  double* f1 = f + 3 * t[1];
  double* f2 = f + 3 * t[2];
  double* f3 = f + 3 * t[3];
  for (int r = 0; r < 3; ++r) {
    f1[r] += h[r * 3 + 0];
    f2[r] += h[r * 3 + 1];
    f3[r] += h[r * 3 + 2];
    f0[r] -= h[r * 3 + 0] + h[r * 3 + 1] + h[r * 3 + 2];
  }
}

}  // namespace bf::detail
