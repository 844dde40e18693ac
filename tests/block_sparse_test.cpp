// The implicit solver's 3x3 block matrix (plugin/src/block_sparse.h): the node pattern of a
// tet mesh, and the block product against a dense one; the vector kernel gives the plain
// kernel's bits.
#include "block_sparse.h"

#include <cstring>
#include <random>
#include <vector>

#include <Eigen/Core>
#include <gtest/gtest.h>

#include "support/helpers.h"

namespace bf::detail {
namespace {

struct Fixture {
  TetMesh mesh = test::irregularBox(Vec3(0.3, 0.1, 0.2), {6, 2, 4}, 0.3, 11);
  std::vector<std::vector<std::int32_t>> incident;
  BlockPattern pattern;
  std::vector<double> values, mass, ground;
  std::vector<std::uint8_t> fixed;
  std::size_t n = 0;

  Fixture() {
    n = static_cast<std::size_t>(mesh.nodes.cols());
    incident.resize(n);
    for (std::size_t e = 0; e < mesh.tets.size(); ++e)
      for (std::int32_t v : mesh.tets[e]) incident[static_cast<std::size_t>(v)].push_back(static_cast<std::int32_t>(e));
    pattern.build(mesh.tets, incident, n, 1);
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    values.resize(9 * pattern.blocks() + kBlockPadding, 0.0);
    for (std::size_t q = 0; q < 9 * pattern.blocks(); ++q) values[q] = u(rng);
    mass.resize(n);
    ground.resize(n);
    fixed.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      mass[i] = 1.0 + u(rng) * 0.5;
      ground[i] = i % 5 == 0 ? 2.0 + u(rng) : 0.0;
      fixed[i] = i % 17 == 3 ? 1 : 0;
    }
  }
  BlockProduct product() const {
    BlockProduct p = productOf(pattern, values.data(), mass.data(), fixed.data(), ground.data());
    const Vec3 nrm = Vec3(0.2, 1.0, -0.3).normalized();
    for (int k = 0; k < 3; ++k) p.normal[k] = nrm[k];
    return p;
  }
};

TEST(BlockSparse, PatternHoldsExactlyTheNodesThatShareAnElement) {
  Fixture f;
  std::vector<std::vector<char>> shares(f.n, std::vector<char>(f.n, 0));
  for (const Tet& t : f.mesh.tets)
    for (std::int32_t a : t)
      for (std::int32_t c : t) shares[static_cast<std::size_t>(a)][static_cast<std::size_t>(c)] = 1;
  for (std::size_t r = 0; r < f.n; ++r) {
    for (std::int32_t k = f.pattern.rowBegin[r] + 1; k < f.pattern.rowBegin[r + 1]; ++k)
      EXPECT_LT(f.pattern.col[static_cast<std::size_t>(k) - 1], f.pattern.col[static_cast<std::size_t>(k)]);
    EXPECT_EQ(f.pattern.col[static_cast<std::size_t>(f.pattern.diagSlot[r])], static_cast<std::int32_t>(r));
    for (std::size_t c = 0; c < f.n; ++c) {
      const std::int32_t at = f.pattern.find(static_cast<std::int32_t>(r), static_cast<std::int32_t>(c));
      if (shares[r][c] || r == c) {
        ASSERT_GE(at, 0) << r << ", " << c;
        EXPECT_EQ(f.pattern.col[static_cast<std::size_t>(at)], static_cast<std::int32_t>(c));
      } else {
        EXPECT_EQ(at, -1) << r << ", " << c;
      }
    }
  }
  for (std::size_t e = 0; e < f.mesh.tets.size(); ++e)
    for (int a = 0; a < 4; ++a)
      for (int c = 0; c < 4; ++c)
        EXPECT_EQ(f.pattern.elementSlot[16 * e + 4 * static_cast<std::size_t>(a) + static_cast<std::size_t>(c)],
                  f.pattern.find(f.mesh.tets[e][static_cast<std::size_t>(a)], f.mesh.tets[e][static_cast<std::size_t>(c)]));
}

TEST(BlockSparse, ProductIsTheDenseOneAndBothKernelsAgreeBitForBit) {
  Fixture f;
  const BlockProduct p = f.product();
  const Points u = test::randomField(static_cast<int>(f.n), 21);
  // Dense reference: M + ground + blocks, constrained rows the identity.
  const auto N = static_cast<Eigen::Index>(3 * f.n);
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(N, N);
  const Vec3 nrm(p.normal[0], p.normal[1], p.normal[2]);
  for (std::size_t r = 0; r < f.n; ++r) {
    const auto R = static_cast<Eigen::Index>(3 * r);
    if (f.fixed[r]) {
      a.block<3, 3>(R, R).setIdentity();
      continue;
    }
    a.block<3, 3>(R, R) += f.mass[r] * Mat3::Identity() + f.ground[r] * nrm * nrm.transpose();
    for (std::int32_t k = f.pattern.rowBegin[r]; k < f.pattern.rowBegin[r + 1]; ++k)
      a.block<3, 3>(R, 3 * f.pattern.col[static_cast<std::size_t>(k)]) +=
          Eigen::Map<const Mat3>(f.values.data() + 9 * static_cast<std::size_t>(k));
  }
  const Eigen::VectorXd dense = a * Eigen::Map<const Eigen::VectorXd>(u.data(), N);
  Points plain(3, static_cast<Eigen::Index>(f.n)), vec(3, static_cast<Eigen::Index>(f.n)), split(3, static_cast<Eigen::Index>(f.n));
  blockRowsPlain(p, u.data(), plain.data(), 0, f.n);
  EXPECT_LT((Eigen::Map<const Eigen::VectorXd>(plain.data(), N) - dense).norm(), 1e-13 * dense.norm());
  // Rows in two ranges (as on two threads): the same bits.
  blockRowsPlain(p, u.data(), split.data(), 0, f.n / 3);
  blockRowsPlain(p, u.data(), split.data(), f.n / 3, f.n);
  EXPECT_EQ(std::memcmp(split.data(), plain.data(), sizeof(double) * 3 * f.n), 0);
  if (!blockRowsAvx2(p, u.data(), vec.data(), 0, f.n)) GTEST_SKIP() << "no AVX2 on this CPU";
  EXPECT_EQ(std::memcmp(vec.data(), plain.data(), sizeof(double) * 3 * f.n), 0);
  blockRows(p, u.data(), vec.data(), 0, f.n);
  EXPECT_EQ(std::memcmp(vec.data(), plain.data(), sizeof(double) * 3 * f.n), 0);
  // Without the node count the AVX2 kernel reads u_j as exactly three doubles everywhere (u
  // is exactly 3 n doubles here: under ASan a read past it stops the test): the same bits.
  BlockProduct unsized = p;
  unsized.nodes = 0;
  vec.setZero();
  ASSERT_TRUE(blockRowsAvx2(unsized, u.data(), vec.data(), 0, f.n));
  EXPECT_EQ(std::memcmp(vec.data(), plain.data(), sizeof(double) * 3 * f.n), 0);
}

}  // namespace
}  // namespace bf::detail
