#pragma once
// Small AVX2 helpers shared by the hand-vectorised loops (block_sparse.cpp, implicit_cg.cpp,
// implicit_coarse.cpp, skyline_cholesky.cpp). Each function carries the avx2 target itself, so
// it may only be called from code that has checked the CPU (cpuHasAvx2()) and is itself
// compiled for that target. BF_AVX2_KERNELS says whether those loops are compiled at all
// (x86-64 with GCC or Clang); elsewhere only their plain versions exist.
#if defined(__x86_64__) && defined(__GNUC__)
#define BF_AVX2_KERNELS 1
#include <immintrin.h>

namespace bf::detail {

/// Whether this CPU runs AVX2 (asked once; the hand-vectorised loops check it before use).
inline bool cpuHasAvx2() {
  static const bool avx2 = __builtin_cpu_supports("avx2");
  return avx2;
}

/// Loads three doubles p[0..2] into lanes 0-2 of a register, lane 3 zero. Reads exactly three
/// doubles, so it is safe on the last node of an array (no read past its end).
__attribute__((target("avx2"), always_inline)) inline __m256d loadThree(const double* p) {
  return _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_loadu_pd(p)), _mm_load_sd(p + 2), 1);
}

/// Stores lanes 0-2 of `v` to p[0..2] (writes exactly three doubles).
__attribute__((target("avx2"), always_inline)) inline void storeThree(double* p, __m256d v) {
  _mm_storeu_pd(p, _mm256_castpd256_pd128(v));
  _mm_store_sd(p + 2, _mm256_extractf128_pd(v, 1));
}

}  // namespace bf::detail
#endif
