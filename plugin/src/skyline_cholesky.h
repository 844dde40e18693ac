#pragma once
// Cholesky factorisation of a symmetric positive definite matrix in envelope (skyline) storage:
// row r of L keeps its entries from the first nonzero column of row r of A up to the diagonal,
// and no entry outside that envelope ever fills in. The implicit solver's coarse matrix has one
// 6x6 block row per aggregate and couples only neighbouring aggregates; numbered in the order
// their nodes appear (about row by row over the body), its envelope is a quarter to a third of
// the lower triangle on the shattered slab, so the factorisation and the two triangular
// solves of every CG iteration do that much less work than the dense ones.
//
// Row-oriented (Jennings' envelope method): L(r, c) = (A(r, c) - L(r, k) . L(c, k)) / L(c, c)
// over the columns k both rows hold, a dot product of two contiguous runs (envelopeDot).
// Serial and in a fixed order: the same input gives the same bits.

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

#include <Eigen/Core>

namespace bf::detail {

// sum_k a[k] b[k] over k < n in four interleaved partial sums, added pairwise at the end: one
// sum is a chain of dependent additions (no reassociation without -ffast-math). Measured on an
// envelope like the shattered slab's (dimension 510, bandwidth 75): the factorisation 610 ->
// 490 us; the forward solve unchanged (20 us). A fixed order, so the same inputs give the same
// bits.
inline double envelopeDot(const double* a, const double* b, std::size_t n) {
  double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
  std::size_t k = 0;
  for (; k + 4 <= n; k += 4) {
    s0 += a[k] * b[k];
    s1 += a[k + 1] * b[k + 1];
    s2 += a[k + 2] * b[k + 2];
    s3 += a[k + 3] * b[k + 3];
  }
  for (; k < n; ++k) s0 += a[k] * b[k];
  return (s0 + s1) + (s2 + s3);
}

class SkylineCholesky {
 public:
  /// Factorises the symmetric matrix `a` (only its lower triangle is read; dim x dim). Returns
  /// false if a pivot is not positive (not positive definite) or not finite.
  bool compute(const Eigen::Ref<const Eigen::MatrixXd>& a) {
    const Eigen::Index n = a.rows();
    std::vector<std::size_t> first(static_cast<std::size_t>(n));
    for (Eigen::Index r = 0; r < n; ++r) {
      Eigen::Index f = 0;
      while (f < r && a(r, f) == 0.0) ++f;
      first[static_cast<std::size_t>(r)] = static_cast<std::size_t>(f);
    }
    shape(first);
    for (std::size_t r = 0; r < n_; ++r)
      for (std::size_t c = first[r]; c <= r; ++c)
        at(r, c) = a(static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(c));
    return factor();
  }

  /// Assembly in place of a dense matrix: row r of the matrix to factorise may hold columns
  /// structFirst[r]..r of its lower triangle (dim = structFirst.size(); structFirst[r] <= r).
  /// Every entry is set to zero, to be added into through at().
  void shape(const std::vector<std::size_t>& structFirst) {
    n_ = structFirst.size();
    structFirst_ = structFirst;
    structOffset_.resize(n_ + 1);
    structOffset_[0] = 0;
    for (std::size_t r = 0; r < n_; ++r) structOffset_[r + 1] = structOffset_[r] + (r - structFirst_[r] + 1);
    a_.assign(structOffset_[n_], 0.0);  // grows only when the structure does
  }

  /// Entry (r, c) of the matrix being assembled, structFirst[r] <= c <= r.
  double& at(std::size_t r, std::size_t c) { return a_[structOffset_[r] + (c - structFirst_[r])]; }
  /// The same, read-only; zero outside the structure's lower triangle (c > r: entry (c, r)).
  double entry(std::size_t r, std::size_t c) const {
    if (c > r) std::swap(r, c);
    return c < structFirst_[r] ? 0.0 : a_[structOffset_[r] + (c - structFirst_[r])];
  }

  /// Factorises the matrix assembled since shape(). Each row's envelope starts at its first
  /// nonzero entry (not at its structure's first column), as compute() of the dense matrix: the
  /// same input gives the same bits either way. Returns false as compute() does.
  bool factor() {
    first_.resize(n_);
    offset_.resize(n_ + 1);
    offset_[0] = 0;
    for (std::size_t r = 0; r < n_; ++r) {
      std::size_t f = structFirst_[r];
      while (f < r && at(r, f) == 0.0) ++f;
      first_[r] = f;
      offset_[r + 1] = offset_[r] + (r - f + 1);
    }
    l_.resize(offset_[n_]);  // grows only when the envelope does (reused between factorisations)
    for (std::size_t r = 0; r < n_; ++r) {
      const double* ar = &at(r, first_[r]);
      std::copy(ar, ar + (r - first_[r] + 1), row(r));
    }
    // In place over the copy: lr[c - fr] holds A(r, c) until L(r, c) overwrites it.
    for (std::size_t r = 0; r < n_; ++r) {
      const std::size_t fr = first_[r];
      double* lr = row(r);  // lr[k - fr] = L(r, k)
      for (std::size_t c = fr; c < r; ++c) {
        const std::size_t fc = first_[c], k0 = std::max(fr, fc);
        const double* lc = row(c);
        const double s = lr[c - fr] - envelopeDot(lr + (k0 - fr), lc + (k0 - fc), c - k0);
        lr[c - fr] = s / lc[c - fc];
      }
      const double d = lr[r - fr] - envelopeDot(lr, lr, r - fr);
      if (!(d > 0.0) || !std::isfinite(d)) return ok_ = false;
      lr[r - fr] = std::sqrt(d);
    }
    return ok_ = true;
  }

  /// Whether the last compute() succeeded.
  bool ok() const { return ok_; }

  /// x = A^-1 x in place (x has dim entries): L y = x, then L^T x = y.
  void solveInPlace(Eigen::VectorXd& x) const {
    double* v = x.data();
    for (std::size_t r = 0; r < n_; ++r) {
      const std::size_t fr = first_[r];
      const double* lr = row(r);
      v[r] = (v[r] - envelopeDot(lr, v + fr, r - fr)) / lr[r - fr];
    }
    for (std::size_t r = n_; r-- > 0;) {
      const std::size_t fr = first_[r];
      const double* lr = row(r);
      const double xr = v[r] / lr[r - fr];
      v[r] = xr;
      for (std::size_t k = fr; k < r; ++k) v[k] -= lr[k - fr] * xr;
    }
  }

  /// Entries of L held (the envelope's size; dim (dim + 1) / 2 for a dense matrix).
  std::size_t envelopeSize() const { return offset_.empty() ? 0 : offset_[n_]; }

 private:
  double* row(std::size_t r) { return l_.data() + offset_[r]; }
  const double* row(std::size_t r) const { return l_.data() + offset_[r]; }

  std::size_t n_ = 0;
  std::vector<std::size_t> structFirst_, structOffset_;  // the assembly's rows (shape())
  std::vector<double> a_;            // the matrix assembled, row r from structFirst_[r] to r
  std::vector<std::size_t> first_;   // per row: first column of its envelope
  std::vector<std::size_t> offset_;  // per row: start of its run in l_ (n + 1)
  std::vector<double> l_;            // the rows of L, each from first_[r] to r
  bool ok_ = false;
};

}  // namespace bf::detail
