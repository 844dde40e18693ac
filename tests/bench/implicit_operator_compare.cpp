// The implicit solver's operator three ways (not a test: `build/tests/bf_operator_compare`).
// On box beams of 480, 3840 and 48,000 tets it times one product element by element
// (ImplicitSolver::applyMatrixFree), one through the 3x3 block matrix prepare() assembles
// (ImplicitSolver::apply, what CG uses), one Eigen sparse (CSR) product of the same matrix,
// and prepare() itself (the per-element F and S+, the block assembly, the block-Jacobi
// inverse), which the solver pays once per Newton iteration.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <random>
#include <vector>

#include <Eigen/Sparse>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/fem_body.h"
#include "implicit_solver.h"

namespace {

using Clock = std::chrono::steady_clock;

double seconds(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

void measure(int nx, int ny) {
  bf::BodyDef def = bf::defaultBodyDef();
  def.material = bf::materialFromYoung(1000, 1e8, 0.3, 0, 1e4);
  bf::FemBody b(bf::makeBoxMesh(bf::Vec3(0.5, 0.05, 0.05), {nx, ny, ny}), def);
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int i = 0; i < b.nodeCount(); ++i)
    for (int a = 0; a < 3; ++a) b.positions()(a, i) += 1e-4 * u(rng);
  bf::detail::ImplicitSolver s;
  s.prepare(b, 1.0 / 60, bf::ForceContext{}, {});
  const int n = b.nodeCount();
  bf::Points x = bf::Points::Random(3, n), y(3, n);
  const int reps = std::max(20, 2'000'000 / b.elementCount());
  auto t0 = Clock::now();
  for (int r = 0; r < reps; ++r) s.applyMatrixFree(b, x.data(), y.data());
  const double matrixFree = seconds(t0) / reps;
  t0 = Clock::now();
  for (int r = 0; r < reps; ++r) s.apply(b, x.data(), y.data());
  const double blocks = seconds(t0) / reps;

  // The same matrix in Eigen's CSR, by probing: a distance-2 colouring of the nodes, one
  // product per colour and axis.
  std::vector<std::vector<int>> nb(static_cast<std::size_t>(n));
  for (const bf::Tet& t : b.rest().tets)
    for (int a : t)
      for (int c : t) nb[a].push_back(c);
  for (auto& v : nb) {
    std::sort(v.begin(), v.end());
    v.erase(std::unique(v.begin(), v.end()), v.end());
  }
  std::vector<int> colour(static_cast<std::size_t>(n), -1);
  int colours = 0;
  for (int i = 0; i < n; ++i) {
    std::vector<char> used(1024, 0);
    for (int j : nb[i])
      for (int k : nb[j])
        if (colour[k] >= 0) used[colour[k]] = 1;
    int c = 0;
    while (used[c]) ++c;
    colour[i] = c;
    colours = std::max(colours, c + 1);
  }
  std::vector<Eigen::Triplet<double>> trip;
  for (int c = 0; c < colours; ++c)
    for (int a = 0; a < 3; ++a) {
      bf::Points e = bf::Points::Zero(3, n);
      for (int i = 0; i < n; ++i)
        if (colour[i] == c) e(a, i) = 1;
      s.apply(b, e.data(), y.data());
      for (int i = 0; i < n; ++i)
        if (colour[i] == c)
          for (int j : nb[i])
            for (int k = 0; k < 3; ++k) trip.emplace_back(3 * j + k, 3 * i + a, y(k, j));
    }
  Eigen::SparseMatrix<double, Eigen::RowMajor> A(3 * n, 3 * n);
  A.setFromTriplets(trip.begin(), trip.end());
  const Eigen::Map<const Eigen::VectorXd> xv(x.data(), 3 * n);
  Eigen::VectorXd ys(3 * n);
  t0 = Clock::now();
  for (int r = 0; r < reps; ++r) ys.noalias() = A * xv;
  const double csr = seconds(t0) / reps;

  const int reps2 = std::max(5, 200'000 / b.elementCount());
  t0 = Clock::now();
  for (int r = 0; r < reps2; ++r) s.prepare(b, 1.0 / 60, bf::ForceContext{}, {});
  const double prepare = seconds(t0) / reps2;
  std::printf("%7d tets  matrix-free %8.1f us (%5.1f M tets/s)  blocks %8.1f us  Eigen CSR %8.1f us  "
              "prepare %9.1f us = %4.1f block products\n",
              b.elementCount(), 1e6 * matrixFree, 1e-6 * b.elementCount() / matrixFree, 1e6 * blocks, 1e6 * csr,
              1e6 * prepare, prepare / blocks);
}

}  // namespace

int main() {
  measure(20, 2);
  measure(40, 4);
  measure(20, 20);
}
