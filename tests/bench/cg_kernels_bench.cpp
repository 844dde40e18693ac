// Wall-clock of the implicit solver's per-iteration kernels on the shatter benchmark's slab
// mesh (24 x 3 x 24 cells, 2,500 nodes; not a test: `make bench` builds it). The whole frame
// drifts by a third between spells on this machine and breaks differently after any change of
// bits; these loops alone time in microseconds and repeat to a few per cent, so a change to a
// kernel is judged here before the frame. Each reports one call over all rows.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <random>
#include <vector>

#include "block_sparse.h"
#include "bullet_fracture/tet_mesh.h"
#include "implicit_solver.h"
#include "skyline_cholesky.h"

namespace {

using bf::Vec3;

// The slab's pattern with random values, and a random vector over its nodes.
struct Slab {
  bf::TetMesh mesh = bf::makeBoxMesh(Vec3(0.4, 0.04, 0.4), {24, 3, 24});
  std::size_t n = static_cast<std::size_t>(mesh.nodes.cols());
  bf::detail::BlockPattern pattern;
  std::vector<double> values, mass, ground, u, y;
  std::vector<std::uint8_t> fixed;
  Slab() {
    std::vector<std::vector<std::int32_t>> incident(n);
    for (std::size_t e = 0; e < mesh.tets.size(); ++e)
      for (std::int32_t v : mesh.tets[e]) incident[static_cast<std::size_t>(v)].push_back(static_cast<std::int32_t>(e));
    pattern.build(mesh.tets, incident, n, 1);
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> r(-1.0, 1.0);
    values.resize(9 * pattern.blocks() + bf::detail::kBlockPadding, 0.0);
    for (std::size_t k = 0; k < 9 * pattern.blocks(); ++k) values[k] = r(rng);
    mass.assign(n, 1.0);
    ground.assign(n, 0.0);
    for (std::size_t i = 0; i < n; i += 4) ground[i] = 1.0;  // the bottom layer's nodes
    fixed.assign(n, 0);
    u.resize(3 * n);
    for (double& v : u) v = r(rng);
    y.assign(3 * n, 0.0);
  }
  bf::detail::BlockProduct product() const {
    return bf::detail::productOf(pattern, values.data(), mass.data(), fixed.data(), ground.data());
  }
};

// y = M u + A u over all rows; range(0): 1 the AVX2 kernel, 0 the plain one.
void BM_CgBlockProduct(benchmark::State& state) {
  Slab s;
  const bf::detail::BlockProduct p = s.product();
  const bool avx2 = state.range(0) != 0;
  if (avx2 && !bf::detail::blockRowsAvx2(p, s.u.data(), s.y.data(), 0, s.n)) {
    state.SkipWithError("no AVX2 on this CPU");
    return;
  }
  for (auto _ : state) {
    if (avx2) {
      bf::detail::blockRowsAvx2(p, s.u.data(), s.y.data(), 0, s.n);
    } else {
      bf::detail::blockRowsPlain(p, s.u.data(), s.y.data(), 0, s.n);
    }
    benchmark::DoNotOptimize(s.y.data());
    benchmark::ClobberMemory();
  }
  state.counters["blocks"] = static_cast<double>(s.pattern.blocks());
  state.SetItemsProcessed(state.iterations() * static_cast<long>(s.pattern.blocks()));
}
BENCHMARK(BM_CgBlockProduct)->Arg(1)->Arg(0)->ArgName("avx2")->Unit(benchmark::kMicrosecond);

// The preconditioner's rows (block Jacobi and the coarse correction) and its restriction
// Z^T r, with aggregates of 48 consecutive nodes; range(0): 1 AVX2, 0 plain.
struct Coarse {
  Slab s;
  std::vector<bf::Mat3> diagInv;
  std::vector<Vec3> coarseD;
  std::vector<std::int32_t> aggregate, list, begin{0};
  std::vector<double> y;
  Coarse() {
    std::mt19937 rng(4);
    std::uniform_real_distribution<double> r(-1.0, 1.0);
    diagInv.resize(s.n);
    coarseD.resize(s.n);
    aggregate.resize(s.n);
    for (std::size_t i = 0; i < s.n; ++i) {
      diagInv[i] = bf::Mat3::NullaryExpr([&]() { return r(rng); }) + 3.0 * bf::Mat3::Identity();
      coarseD[i] = Vec3(r(rng), r(rng), r(rng));
      aggregate[i] = static_cast<std::int32_t>(i / 48);
    }
    const std::size_t groups = (s.n + 47) / 48;
    for (std::size_t g = 0; g < groups; ++g) {
      for (std::size_t i = 48 * g; i < std::min(s.n, 48 * (g + 1)); ++i) list.push_back(static_cast<std::int32_t>(i));
      begin.push_back(static_cast<std::int32_t>(list.size()));
    }
    y.resize(6 * groups + 4);
    for (double& v : y) v = r(rng);
  }
};

void BM_CgPreconditionRows(benchmark::State& state) {
  Coarse c;
  const bool avx2 = state.range(0) != 0;
  for (auto _ : state) {
    bf::detail::preconditionRows(avx2, c.diagInv.data(), c.s.u.data(), c.coarseD.data(), c.aggregate.data(),
                                 c.s.fixed.data(), c.y.data(), c.s.y.data(), 0, c.s.n, c.s.n);
    benchmark::DoNotOptimize(c.s.y.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * static_cast<long>(c.s.n));
}
BENCHMARK(BM_CgPreconditionRows)->Arg(1)->Arg(0)->ArgName("avx2")->Unit(benchmark::kMicrosecond);

void BM_CgRestriction(benchmark::State& state) {
  Coarse c;
  const bool avx2 = state.range(0) != 0;
  const std::size_t groups = c.begin.size() - 1;
  for (auto _ : state) {
    bf::detail::restrictRows(avx2, c.s.u.data(), c.coarseD.data(), c.list.data(), c.begin.data(), c.y.data(), 0,
                             groups, c.s.n);
    benchmark::DoNotOptimize(c.y.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * static_cast<long>(c.s.n));
}
BENCHMARK(BM_CgRestriction)->Arg(1)->Arg(0)->ArgName("avx2")->Unit(benchmark::kMicrosecond);

// The coarse solve: the two triangular solves of an envelope factor shaped like the shattered
// slab's (dimension 516, rows reaching back 40-110 columns).
void BM_CgCoarseSolve(benchmark::State& state) {
  const Eigen::Index dim = 516;
  std::mt19937 rng(5);
  std::uniform_int_distribution<int> reach(40, 110);
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(dim, dim);
  Eigen::Index first = 0;
  for (Eigen::Index r = 0; r < dim; ++r) {
    first = std::max(first, r - reach(rng));
    for (Eigen::Index c = first; c < r; ++c) a(r, c) = a(c, r) = 1e-3;
    a(r, r) = 10.0;
  }
  bf::detail::SkylineCholesky chol;
  if (!chol.compute(a)) {
    state.SkipWithError("not definite");
    return;
  }
  Eigen::VectorXd v = Eigen::VectorXd::Ones(dim);
  for (auto _ : state) {
    chol.solveInPlace(v);
    benchmark::DoNotOptimize(v.data());
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_CgCoarseSolve)->Unit(benchmark::kMicrosecond);

}  // namespace
