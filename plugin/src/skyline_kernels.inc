// The envelope Cholesky's loops (skyline_cholesky.h), included twice by skyline_cholesky.cpp:
// once as they are, once compiled for AVX2 (BF_SKYLINE_AVX2; not FMA). Both give the same bits:
// the dot product's four partial sums are the four lanes of one AVX2 accumulator, added in the
// same order, and the update v -= l x is element-wise.

// sum_k a[k] b[k] over k < n in four interleaved partial sums (partial j takes k = j mod 4),
// the tail into the first, added pairwise at the end: one sum would be a chain of dependent
// additions (no reassociation without -ffast-math). Measured on an envelope like the shattered
// slab's (dimension 510, bandwidth 75), plain loops: the factorisation 610 -> 490 us.
inline double dot(const double* a, const double* b, std::size_t n) {
  double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
  std::size_t k = 0;
#ifdef BF_SKYLINE_AVX2
  __m256d acc = _mm256_setzero_pd();
  for (; k + 4 <= n; k += 4) acc = _mm256_add_pd(acc, _mm256_mul_pd(_mm256_loadu_pd(a + k), _mm256_loadu_pd(b + k)));
  alignas(32) double s[4];
  _mm256_store_pd(s, acc);
  s0 = s[0], s1 = s[1], s2 = s[2], s3 = s[3];
#else
  for (; k + 4 <= n; k += 4) {
    s0 += a[k] * b[k];
    s1 += a[k + 1] * b[k + 1];
    s2 += a[k + 2] * b[k + 2];
    s3 += a[k + 3] * b[k + 3];
  }
#endif
  for (; k < n; ++k) s0 += a[k] * b[k];
  return (s0 + s1) + (s2 + s3);
}

// Row-oriented factorisation in place (Jennings): on entry row r of l holds A(r, first[r]..r),
// on return L(r, first[r]..r). False at a pivot that is not positive or not finite.
bool factorRows(double* l, const std::size_t* first, const std::size_t* offset, std::size_t n) {
  for (std::size_t r = 0; r < n; ++r) {
    const std::size_t fr = first[r];
    double* lr = l + offset[r];  // lr[k - fr] = L(r, k)
    for (std::size_t c = fr; c < r; ++c) {
      const std::size_t fc = first[c], k0 = std::max(fr, fc);
      const double* lc = l + offset[c];
      const double s = lr[c - fr] - dot(lr + (k0 - fr), lc + (k0 - fc), c - k0);
      lr[c - fr] = s / lc[c - fc];
    }
    const double d = lr[r - fr] - dot(lr, lr, r - fr);
    if (!(d > 0.0) || !std::isfinite(d)) return false;
    lr[r - fr] = std::sqrt(d);
  }
  return true;
}

// v = A^-1 v: L y = v by rows, then L^T x = y by columns (each a contiguous update of v).
void solveRows(const double* l, const std::size_t* first, const std::size_t* offset, std::size_t n, double* v) {
  for (std::size_t r = 0; r < n; ++r) {
    const std::size_t fr = first[r];
    const double* lr = l + offset[r];
    v[r] = (v[r] - dot(lr, v + fr, r - fr)) / lr[r - fr];
  }
  for (std::size_t r = n; r-- > 0;) {
    const std::size_t fr = first[r];
    const double* lr = l + offset[r];
    const double xr = v[r] / lr[r - fr];
    v[r] = xr;
    double* vf = v + fr;
    const std::size_t m = r - fr;
    for (std::size_t k = 0; k < m; ++k) vf[k] -= lr[k] * xr;
  }
}
