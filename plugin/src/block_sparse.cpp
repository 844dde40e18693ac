// The block matrix product of the implicit solver (block_sparse.h): a plain kernel and an AVX2
// one chosen once from the CPU. Both add, per row, the mass term, then each block's product
// (m0 u0 + m3 u1) + m6 u2 for row 0 and so on, then the ground term, in that order and without
// fused multiply-adds (the AVX2 kernel is compiled for AVX2 alone, not FMA), so the result is
// the same bit for bit on any x86-64 CPU.
#include "block_sparse.h"

#include "avx2_util.h"

namespace bf::detail {

namespace {

// A constrained row is the identity.
inline bool copyIfFixed(const BlockProduct& p, std::size_t i, const double* ui, double* yi) {
  if (!p.fixed[i]) return false;
  yi[0] = ui[0], yi[1] = ui[1], yi[2] = ui[2];
  return true;
}

inline void groundAndStore(const BlockProduct& p, std::size_t i, const double* ui, double y0, double y1,
                           double y2, double* yi) {
  if (p.groundCoef[i] != 0.0) {
    const double* n = p.normal;
    const double d = p.groundCoef[i] * (n[0] * ui[0] + n[1] * ui[1] + n[2] * ui[2]);
    y0 += d * n[0], y1 += d * n[1], y2 += d * n[2];
  }
  yi[0] = y0, yi[1] = y1, yi[2] = y2;
}

#ifdef BF_AVX2_KERNELS
// acc += B u_j for the column-major block at b, u_j spread from lanes 0-2 of uv by permutes
// (lane 3 is never read).
__attribute__((target("avx2"), always_inline)) inline __m256d addBlock(__m256d acc, const double* b, __m256d uv) {
  const __m256d t0 = _mm256_mul_pd(_mm256_loadu_pd(b), _mm256_permute4x64_pd(uv, 0x00));
  const __m256d t1 = _mm256_mul_pd(_mm256_loadu_pd(b + 3), _mm256_permute4x64_pd(uv, 0x55));
  const __m256d t2 = _mm256_mul_pd(_mm256_loadu_pd(b + 6), _mm256_permute4x64_pd(uv, 0xAA));
  return _mm256_add_pd(acc, _mm256_add_pd(_mm256_add_pd(t0, t1), t2));
}

__attribute__((target("avx2"))) void rowsAvx2(const BlockProduct& p, const double* u, double* y, std::size_t r0,
                                              std::size_t r1) {
  const auto last = static_cast<std::int32_t>(p.nodes) - 1;
  const bool sized = p.nodes > 0;  // (unsized: three doubles at every block)
  for (std::size_t i = r0; i < r1; ++i) {
    double* yi = y + 3 * i;
    const double* ui = u + 3 * i;
    if (copyIfFixed(p, i, ui, yi)) continue;
    // Lanes 0-2 are the row's three sums; lane 3 carries a neighbouring value and is dropped.
    const __m256d m = _mm256_set1_pd(p.mass[i]);
    __m256d acc = _mm256_mul_pd(m, _mm256_set_pd(0.0, ui[2], ui[1], ui[0]));
    // u_j in one load of four doubles (its three and the next node's first, unused): timed
    // alone on the shatter slab's pattern (BM_CgBlockProduct) 2-3 % faster than a load of
    // exactly three (two loads and an insert), where three broadcasts from memory were slower.
    // The last node has no double after it; the columns ascend, so only a row's last block
    // can be its.
    const std::int32_t k0 = p.rowBegin[i], k1 = p.rowBegin[i + 1];
    const std::int32_t kFour = !sized ? k0 : k1 > k0 && p.col[k1 - 1] == last ? k1 - 1 : k1;
    for (std::int32_t k = k0; k < kFour; ++k)
      acc = addBlock(acc, p.values + 9 * static_cast<std::size_t>(k),
                     _mm256_loadu_pd(u + 3 * static_cast<std::size_t>(p.col[k])));
    for (std::int32_t k = kFour; k < k1; ++k)
      acc = addBlock(acc, p.values + 9 * static_cast<std::size_t>(k), loadThree(u + 3 * static_cast<std::size_t>(p.col[k])));
    alignas(32) double s[4];
    _mm256_store_pd(s, acc);
    groundAndStore(p, i, ui, s[0], s[1], s[2], yi);
  }
}
#endif

}  // namespace

void blockRowsPlain(const BlockProduct& p, const double* u, double* y, std::size_t r0, std::size_t r1) {
  for (std::size_t i = r0; i < r1; ++i) {
    double* yi = y + 3 * i;
    const double* ui = u + 3 * i;
    if (copyIfFixed(p, i, ui, yi)) continue;
    double y0 = p.mass[i] * ui[0], y1 = p.mass[i] * ui[1], y2 = p.mass[i] * ui[2];
    for (std::int32_t k = p.rowBegin[i]; k < p.rowBegin[i + 1]; ++k) {
      const double* m = p.values + 9 * static_cast<std::size_t>(k);  // column-major
      const double* uj = u + 3 * static_cast<std::size_t>(p.col[k]);
      y0 += (m[0] * uj[0] + m[3] * uj[1]) + m[6] * uj[2];
      y1 += (m[1] * uj[0] + m[4] * uj[1]) + m[7] * uj[2];
      y2 += (m[2] * uj[0] + m[5] * uj[1]) + m[8] * uj[2];
    }
    groundAndStore(p, i, ui, y0, y1, y2, yi);
  }
}

bool blockRowsAvx2(const BlockProduct& p, const double* u, double* y, std::size_t r0, std::size_t r1) {
#ifdef BF_AVX2_KERNELS
  if (!cpuHasAvx2()) return false;
  rowsAvx2(p, u, y, r0, r1);
  return true;
#else
  (void)p, (void)u, (void)y, (void)r0, (void)r1;
  return false;
#endif
}

void blockRows(const BlockProduct& p, const double* u, double* y, std::size_t r0, std::size_t r1) {
#ifdef BF_AVX2_KERNELS
  if (cpuHasAvx2()) {
    rowsAvx2(p, u, y, r0, r1);
    return;
  }
#endif
  blockRowsPlain(p, u, y, r0, r1);
}

}  // namespace bf::detail
