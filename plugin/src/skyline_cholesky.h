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
// over the columns k both rows hold, a dot product of two contiguous runs
// (skyline_kernels.inc, with an AVX2 version of the same bits). Serial and in a fixed order:
// the same input gives the same bits.

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

#include <Eigen/Core>

#include "grow.h"

namespace bf::detail {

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
    // Grows only when the structure does, then by half again: the coarse structure changes
    // with every remesh, and a buffer regrown to the exact size faults in afresh each time.
    growAssign(a_, structOffset_[n_], 0.0);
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
    growResize(l_, offset_[n_]);  // grows only when the envelope does (reused between factorisations)
    for (std::size_t r = 0; r < n_; ++r) {
      const double* ar = &at(r, first_[r]);
      std::copy(ar, ar + (r - first_[r] + 1), row(r));
    }
    // In place over the copy: row r holds A(r, c) until L(r, c) overwrites it.
    return ok_ = factorRows();
  }

  /// Whether the last compute() succeeded.
  bool ok() const { return ok_; }

  /// x = A^-1 x in place (x has dim entries): L y = x, then L^T x = y.
  void solveInPlace(Eigen::VectorXd& x) const;

  /// Uses the plain loops even where the CPU has AVX2 (for the test that both agree).
  void usePlainKernels(bool plain) { plain_ = plain; }
  /// Whether factor() and solveInPlace() run the AVX2 loops.
  bool vectorKernels() const;

  /// Entries of L held (the envelope's size; dim (dim + 1) / 2 for a dense matrix).
  std::size_t envelopeSize() const { return offset_.empty() ? 0 : offset_[n_]; }

 private:
  double* row(std::size_t r) { return l_.data() + offset_[r]; }
  bool factorRows();  // the loops over l_ (skyline_kernels.inc)

  std::size_t n_ = 0;
  std::vector<std::size_t> structFirst_, structOffset_;  // the assembly's rows (shape())
  std::vector<double> a_;            // the matrix assembled, row r from structFirst_[r] to r
  std::vector<std::size_t> first_;   // per row: first column of its envelope
  std::vector<std::size_t> offset_;  // per row: start of its run in l_ (n + 1)
  std::vector<double> l_;            // the rows of L, each from first_[r] to r
  bool ok_ = false;
  bool plain_ = false;
};

}  // namespace bf::detail
