// The coarse solve's envelope Cholesky (plugin/src/skyline_cholesky.h): it solves symmetric
// positive definite systems whose envelope is banded, ragged or full to round-off, stores no
// more than the envelope, and refuses a matrix that is not positive definite.
#include "skyline_cholesky.h"

#include <cstring>
#include <random>

#include <gtest/gtest.h>

#include <Eigen/Cholesky>

namespace bf {
namespace {

// A random symmetric matrix with the given envelope (row r couples columns first[r]..r, each
// entry in [-1, 1]) whose diagonal is twice its row's absolute off-diagonal sum plus one:
// strictly diagonally dominant, so SPD, with a condition number below 3 (Gershgorin).
Eigen::MatrixXd envelopeMatrix(const std::vector<int>& first, unsigned seed) {
  const auto n = static_cast<Eigen::Index>(first.size());
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(n, n);
  for (Eigen::Index r = 0; r < n; ++r)
    for (Eigen::Index c = first[static_cast<std::size_t>(r)]; c < r; ++c) a(r, c) = a(c, r) = u(rng);
  for (Eigen::Index r = 0; r < n; ++r) a(r, r) = 2.0 * a.row(r).cwiseAbs().sum() + 1.0;
  return a;
}

void expectSolves(const Eigen::MatrixXd& a, const char* what) {
  detail::SkylineCholesky chol;
  ASSERT_TRUE(chol.compute(a)) << what;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::VectorXd x(a.rows());
  for (Eigen::Index i = 0; i < x.size(); ++i) x[i] = u(rng);
  const Eigen::VectorXd rhs = a * x;
  Eigen::VectorXd y = rhs;
  chol.solveInPlace(y);
  // Backward stable: the error is the condition number (below 3) times round-off, a few
  // 1e-16 per entry, far below 1e-11.
  EXPECT_LT((y - x).norm() / x.norm(), 1e-11) << what;
  const Eigen::VectorXd ref = a.llt().solve(rhs);
  EXPECT_LT((y - ref).norm() / ref.norm(), 1e-11) << what;
}

TEST(SkylineCholesky, SolvesBandedRaggedAndFullEnvelopes) {
  const int n = 120;
  std::vector<int> banded(n), ragged(n), full(n, 0), late(n);
  std::mt19937 rng(11);
  for (int r = 0; r < n; ++r) {
    banded[static_cast<std::size_t>(r)] = std::max(0, r - 13);
    ragged[static_cast<std::size_t>(r)] = std::max(0, r - static_cast<int>(rng() % 30));
    // Like aggregates fracture adds at the end of the numbering: a band, then rows reaching
    // back to the start.
    late[static_cast<std::size_t>(r)] = r < 100 ? std::max(0, r - 8) : static_cast<int>(rng() % 20);
  }
  expectSolves(envelopeMatrix(banded, 1), "banded");
  expectSolves(envelopeMatrix(ragged, 2), "ragged");
  expectSolves(envelopeMatrix(full, 3), "full");
  expectSolves(envelopeMatrix(late, 4), "late rows");
}

// The AVX2 loops, where the CPU has them, must give the plain loops' bits: the factor's and
// the solution's, on envelopes whose runs end at every remainder modulo the vector width.
TEST(SkylineCholesky, VectorAndPlainLoopsGiveTheSameBits) {
  const int n = 97;
  std::vector<int> ragged(n);
  std::mt19937 rng(17);
  for (int r = 0; r < n; ++r) ragged[static_cast<std::size_t>(r)] = std::max(0, r - static_cast<int>(rng() % 41));
  const Eigen::MatrixXd a = envelopeMatrix(ragged, 6);
  detail::SkylineCholesky vec, plain;
  plain.usePlainKernels(true);
  ASSERT_FALSE(plain.vectorKernels());
  if (!vec.vectorKernels()) GTEST_SKIP() << "this CPU has no AVX2: only the plain loops run";
  ASSERT_TRUE(vec.compute(a));
  ASSERT_TRUE(plain.compute(a));
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::VectorXd x(n);
  for (Eigen::Index i = 0; i < n; ++i) x[i] = u(rng);
  Eigen::VectorXd xv = x, xp = x;
  vec.solveInPlace(xv);
  plain.solveInPlace(xp);
  EXPECT_EQ(std::memcmp(xv.data(), xp.data(), sizeof(double) * static_cast<std::size_t>(n)), 0);
  EXPECT_GT((xv - x).norm(), 0.0);  // a solve happened
}

TEST(SkylineCholesky, StoresOnlyTheEnvelope) {
  const int n = 60, band = 7;
  std::vector<int> first(n);
  for (int r = 0; r < n; ++r) first[static_cast<std::size_t>(r)] = std::max(0, r - band);
  detail::SkylineCholesky chol;
  ASSERT_TRUE(chol.compute(envelopeMatrix(first, 5)));
  std::size_t expected = 0;
  for (int r = 0; r < n; ++r) expected += static_cast<std::size_t>(r - first[static_cast<std::size_t>(r)] + 1);
  EXPECT_EQ(chol.envelopeSize(), expected);
  EXPECT_LT(chol.envelopeSize(), static_cast<std::size_t>(n * (n + 1) / 2));
}

TEST(SkylineCholesky, RefusesAMatrixThatIsNotPositiveDefinite) {
  // (A NaN never reaches it: the tests trap invalid operations where a NaN is made.)
  Eigen::MatrixXd a(3, 3);
  a << 2, 1, 0, 1, 2, 3, 0, 3, 2;  // eigenvalues 2 - sqrt(10) < 0, 2, 2 + sqrt(10)
  detail::SkylineCholesky chol;
  EXPECT_FALSE(chol.compute(a));
  EXPECT_FALSE(chol.ok());
  // A 1x1 and an empty matrix are fine.
  EXPECT_TRUE(chol.compute(Eigen::MatrixXd::Constant(1, 1, 4.0)));
  Eigen::VectorXd x = Eigen::VectorXd::Constant(1, 2.0);
  chol.solveInPlace(x);
  EXPECT_DOUBLE_EQ(x[0], 0.5);
  EXPECT_TRUE(chol.compute(Eigen::MatrixXd(0, 0)));
}

}  // namespace
}  // namespace bf
