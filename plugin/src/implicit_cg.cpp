// ImplicitSolver::solve: preconditioned conjugate gradients on the Newton matrix, and its
// vector kernels. Split from implicit_solver.cpp (the matrix, the substep), which had grown
// past a thousand lines. A body of blockedSolveNodes_ nodes or more sums its dot products in
// fixed blocks (kDotBlockNodes), the same on any thread count, and runs each iteration in one
// parallel region (teamIterations); a smaller one keeps the plain loop, whose vector loops
// stay on one thread (parallel.h, kVectorRowsPerThread).
#include "implicit_solver.h"

#include <algorithm>
#include <cmath>

#include "avx2_util.h"
#include "grow.h"
#include "parallel.h"

#ifdef _OPENMP
#include <omp.h>
#endif

namespace bf::detail {

namespace {
#ifdef BF_AVX2_KERNELS
__attribute__((target("avx2"))) void axpyAvx2(double a, const double* x, double* y, std::size_t i0, std::size_t i1) {
  const __m256d av = _mm256_set1_pd(a);
  std::size_t i = i0;
  for (; i + 4 <= i1; i += 4)
    _mm256_storeu_pd(y + i, _mm256_add_pd(_mm256_loadu_pd(y + i), _mm256_mul_pd(av, _mm256_loadu_pd(x + i))));
  for (; i < i1; ++i) y[i] += a * x[i];
}
__attribute__((target("avx2"))) void xpbyAvx2(const double* z, double b, double* p, std::size_t i0, std::size_t i1) {
  const __m256d bv = _mm256_set1_pd(b);
  std::size_t i = i0;
  for (; i + 4 <= i1; i += 4)
    _mm256_storeu_pd(p + i, _mm256_add_pd(_mm256_loadu_pd(z + i), _mm256_mul_pd(bv, _mm256_loadu_pd(p + i))));
  for (; i < i1; ++i) p[i] = z[i] + b * p[i];
}
// dotEntries' lanes in one register: lane j the products of entries i0 + 4 m + j, in order.
__attribute__((target("avx2"))) double dotAvx2(const double* a, const double* c, std::size_t i0, std::size_t i1) {
  __m256d acc = _mm256_setzero_pd();
  std::size_t i = i0;
  for (; i + 4 <= i1; i += 4) acc = _mm256_add_pd(acc, _mm256_mul_pd(_mm256_loadu_pd(a + i), _mm256_loadu_pd(c + i)));
  alignas(32) double s[4];
  _mm256_store_pd(s, acc);
  for (std::size_t j = 0; i < i1; ++i, ++j) s[j] += a[i] * c[i];
  return (s[0] + s[1]) + (s[2] + s[3]);
}
#endif

}  // namespace

bool axpyRows(bool avx2, double a, const double* x, double* y, std::size_t i0, std::size_t i1) {
#ifdef BF_AVX2_KERNELS
  if (avx2 && cpuHasAvx2()) {
    axpyAvx2(a, x, y, i0, i1);
    return true;
  }
#endif
  for (std::size_t i = i0; i < i1; ++i) y[i] += a * x[i];
  return !avx2;
}

bool xpbyRows(bool avx2, const double* z, double b, double* p, std::size_t i0, std::size_t i1) {
#ifdef BF_AVX2_KERNELS
  if (avx2 && cpuHasAvx2()) {
    xpbyAvx2(z, b, p, i0, i1);
    return true;
  }
#endif
  for (std::size_t i = i0; i < i1; ++i) p[i] = z[i] + b * p[i];
  return !avx2;
}

bool dotEntries(bool avx2, const double* a, const double* c, std::size_t i0, std::size_t i1, double& sum) {
#ifdef BF_AVX2_KERNELS
  if (avx2 && cpuHasAvx2()) {
    sum = dotAvx2(a, c, i0, i1);
    return true;
  }
#endif
  double s[4] = {0.0, 0.0, 0.0, 0.0};
  std::size_t i = i0;
  for (; i + 4 <= i1; i += 4)
    for (int j = 0; j < 4; ++j) s[j] += a[i + static_cast<std::size_t>(j)] * c[i + static_cast<std::size_t>(j)];
  for (std::size_t j = 0; i < i1; ++i, ++j) s[j] += a[i] * c[i];
  sum = (s[0] + s[1]) + (s[2] + s[3]);
  return !avx2;
}

namespace {

// Entries [3 k B, min(3 (k + 1) B, 3 n)) of node block k (B = kDotBlockNodes).
std::size_t blockEntryEnd(std::size_t k, std::size_t nodes) {
  return 3 * std::min((k + 1) * ImplicitSolver::kDotBlockNodes, nodes);
}

// The partial dot products of blocks [k0, k1) into partial[k].
void blockPartials(const double* a, const double* c, std::size_t k0, std::size_t k1, std::size_t nodes,
                   double* partial) {
  for (std::size_t k = k0; k < k1; ++k)
    dotEntries(true, a, c, 3 * k * ImplicitSolver::kDotBlockNodes, blockEntryEnd(k, nodes), partial[k]);
}

// The blocks' partial sums added in ascending order.
double sumInOrder(const std::vector<double>& partial, std::size_t blocks) {
  double s = 0.0;
  for (std::size_t k = 0; k < blocks; ++k) s += partial[k];
  return s;
}

}  // namespace

double ImplicitSolver::blockedDot(const double* a, const double* c, std::size_t nodes, int parts) {
  const std::size_t blocks = (nodes + kDotBlockNodes - 1) / kDotBlockNodes;
  growResize(dotPartial_, blocks);
  double* partial = dotPartial_.data();
  partRanges(std::min(parts, static_cast<int>(std::max<std::size_t>(blocks, 1))), blocks,
             [&](std::size_t, std::size_t k0, std::size_t k1) { blockPartials(a, c, k0, k1, nodes, partial); });
  return sumInOrder(dotPartial_, blocks);
}

void ImplicitSolver::balanceTeam(int parts, std::size_t blocks) {
  // The cuts follow the parts' measured speeds (blocks a second) over the last solve, once
  // the slowest part is behind the mean by more than the owner split's tolerance, moved as the
  // owner split moves its own (parallel.h, OwnerPlan::rebalancedBoundaries). The cuts decide
  // only who computes a block, never how: the result does not change.
  const auto P = static_cast<std::size_t>(parts);
  const bool fresh = teamCut_.size() != P + 1 || teamCut_.back() != blocks;
  if (fresh) {
    teamCut_.assign(P + 1, 0);
    for (std::size_t k = 0; k <= P; ++k) teamCut_[k] = k * blocks / P;
    teamClock_.assign(P, {});
    return;
  }
  if (P < 2 || teamClock_.size() != P) return;
  std::vector<double>& seconds = teamSeconds_;
  seconds.resize(P);
  double mean = 0.0, slowest = 0.0;
  for (std::size_t k = 0; k < P; ++k) {
    seconds[k] = teamClock_[k].seconds;
    mean += seconds[k] / static_cast<double>(P);
    slowest = std::max(slowest, seconds[k]);
  }
  if (mean > 0.0 && slowest > (1.0 + OwnerPlan::kRebalanceTolerance) * mean) {
    OwnerPlan::rebalancedBoundaries(teamCut_, seconds, 0.5, teamCutNew_, 1);
    teamCut_.swap(teamCutNew_);
  }
  for (auto& c : teamClock_) c.seconds = 0.0;
}

// The shared view of a blocked solve's region (teamIterations, teamStart), on the body's
// rows cut at block boundaries (teamCut_, balanced by balanceTeam). Called from inside the
// region by every thread; `lead` is the team's first thread.
struct ImplicitSolver::Team {
  Team(ImplicitSolver& solver, const FemBody& body, bool balance)
      : s(solver),
        b(body),
        N(static_cast<std::size_t>(body.nodes_.positions.cols())),
        blocks((N + kDotBlockNodes - 1) / kDotBlockNodes),
        parts(std::max(1, std::min(solver.rowParts(body), static_cast<int>(blocks)))),
        P(static_cast<std::size_t>(parts)),
        G(static_cast<std::size_t>(solver.aggregates_)),
        // The adapters' loose blocks and rigid links add across rows after the product (one thread).
        external(!solver.extLoose_.empty() || !body.externalRigid_.empty()),
        coarse(solver.coarseActive_) {
    if (balance) {
      s.balanceTeam(parts, blocks);
    } else if (s.teamCut_.size() != P + 1 || s.teamCut_.back() != blocks) {
      s.balanceTeam(parts, blocks);  // (fresh cuts only)
    }
    growResize(s.dotPartial_, blocks);
    growResize(s.dotPartial2_, blocks);
    growResize(s.dotPartial3_, blocks);
    prod = productOf(s.pattern_, s.blockValues_.data(), b.nodes_.mass.data(), s.fixed_.data(), s.groundCoef_.data());
    for (int k = 0; k < 3; ++k) prod.normal[k] = s.groundNormal_[k];
    cut = s.teamCut_.data();
    clock = s.teamClock_.data();
    y = coarse ? s.coarseY_.data() : nullptr;
  }

  // work(k, r0, r1) for this thread's parts k over their rows [r0, r1), timed into the part's
  // clock (balanceTeam).
  template <class Work>
  void onRows(Work&& work) const {
    forThreadParts(parts, [&](std::size_t k) {
      const double t0 = partClockNow();
      work(k, std::min(cut[k] * kDotBlockNodes, N), std::min(cut[k + 1] * kDotBlockNodes, N));
      clock[k].seconds += partClockNow() - t0;
    });
  }
  // Part k's blocks of a.c into `partial`.
  void partials(const double* a, const double* c, std::size_t k, double* partial) const {
    blockPartials(a, c, cut[k], cut[k + 1], N, partial);
  }
  // The partials' sum in block order (after a barrier that follows their writing).
  double sum(const std::vector<double>& partial) const { return sumInOrder(partial, blocks); }
  // out = A u (apply()'s operations), then partials(k) for every part k: with the rows where
  // nothing adds across them, else after the adapters' terms.
  template <class Partials>
  void product(const double* u, double* out, bool lead, Partials&& partialsOf) const {
    onRows([&](std::size_t k, std::size_t r0, std::size_t r1) {
      blockRows(prod, u, out, r0, r1);
      if (!external) partialsOf(k);
    });
    if (external) {
      regionBarrier();
      if (lead) s.applyExternal(b, u, out, false);
      regionBarrier();
      forThreadParts(parts, partialsOf);
    }
  }
  // z = M^-1 r (applyPreconditioner()'s operations) and r.z by block into `partial`.
  void precondition(const double* r, double* z, double* partial, bool lead) const {
    if (coarse) {
      regionBarrier();  // the restriction reads r across the parts
      forThreadParts(parts, [&](std::size_t k) {
        restrictRows(true, r, s.coarseD_.data(), s.aggList_.data(), s.aggListBegin_.data(), y, k * G / P, (k + 1) * G / P, N);
      });
      regionBarrier();
      if (lead) s.coarseChol_.solveInPlace(s.coarseY_);
      regionBarrier();
    }
    onRows([&](std::size_t k, std::size_t r0, std::size_t r1) {
      preconditionRows(true, s.diagInv_.data(), r, s.coarseD_.data(), s.aggregate_.data(), s.fixed_.data(), y, z, r0, r1, N);
      partials(r, z, k, partial);
    });
  }

  ImplicitSolver& s;
  const FemBody& b;
  const std::size_t N, blocks;
  const int parts;
  const std::size_t P, G;
  const bool external, coarse;
  BlockProduct prod{};
  const std::size_t* cut = nullptr;
  OwnerPlan::PartClock* clock = nullptr;
  double* y = nullptr;
};

namespace {

// Inside a parallel region: whether this thread is the team's first.
bool teamLead() {
#ifdef _OPENMP
  return omp_get_thread_num() == 0;
#else
  return true;
#endif
}

}  // namespace

int ImplicitSolver::teamIterations(const FemBody& b, double* x, int itFrom, int itTo, double& rz, double stop,
                                   double tolerance, bool& converged, double& relativeResidual) {
  const Team team(*this, b, true);
  double* pq = dotPartial_.data();
  double* rzp = dotPartial2_.data();
  double* p = p_.data();
  double* q = q_.data();
  double* r = r_.data();
  double* z = z_.data();
  int result = -1;
  const double rzStart = rz;
  double rzEnd = rz;
#ifdef _OPENMP
#pragma omp parallel num_threads(team.parts) if (team.parts > 1)
#endif
  {
    // Every thread follows the same decisions: each sums the same partials in the same order.
    double rzAt = rzStart;
    const bool lead = teamLead();
    for (int it = itFrom; it <= itTo; ++it) {
      team.product(p, q, lead, [&](std::size_t k) { team.partials(p, q, k, pq); });
      regionBarrier();
      const double pqSum = team.sum(dotPartial_);
      if (!(pqSum > 0.0)) {  // cannot happen for a definite matrix; keep the iterate
        if (lead) {
          converged = false;
          relativeResidual = std::sqrt(std::max(rzAt, 0.0) * (tolerance * tolerance) / stop);
          result = it;
        }
        break;
      }
      const double alpha = rzAt / pqSum;
      team.onRows([&](std::size_t, std::size_t r0, std::size_t r1) {
        axpyRows(true, alpha, p, x, 3 * r0, 3 * r1);
        axpyRows(true, -alpha, q, r, 3 * r0, 3 * r1);
      });
      team.precondition(r, z, rzp, lead);
      regionBarrier();
      const double rzNew = team.sum(dotPartial2_);
      if (lead) relativeResidual = std::sqrt(std::max(rzNew, 0.0) * (tolerance * tolerance) / stop);
      if (rzNew <= stop) {
        if (lead) result = it;
        break;
      }
      const double beta = rzNew / rzAt;
      team.onRows([&](std::size_t, std::size_t r0, std::size_t r1) { xpbyRows(true, z, beta, p, 3 * r0, 3 * r1); });
      regionBarrier();  // the next product reads p across the parts
      rzAt = rzNew;
    }
    if (lead) rzEnd = rzAt;
  }
  rz = rzEnd;
  return result;
}

double ImplicitSolver::teamStart(const FemBody& b, const double* rhs, double* x, bool warmStart, double& rz) {
  const Team team(*this, b, false);
  // Three buffers of partial sums, so that no thread writes one that another may still be
  // summing (each is written again only after a barrier that follows every sum of it).
  double* p1 = dotPartial_.data();
  double* p2 = dotPartial2_.data();
  double* p3 = dotPartial3_.data();
  double* r = r_.data();
  double* z = z_.data();
  double* q = q_.data();
  double* p = p_.data();
  const std::uint8_t* fixed = fixed_.data();
  // r = rhs, zero in constrained rows; x zero, or the guess zero there.
  const auto startRows = [&](bool keepGuess) {
    team.onRows([&](std::size_t, std::size_t r0, std::size_t r1) {
      for (std::size_t i = r0; i < r1; ++i)
        for (std::size_t c = 0; c < 3; ++c) {
          r[3 * i + c] = fixed[i] ? 0.0 : rhs[3 * i + c];
          if (!keepGuess || fixed[i]) x[3 * i + c] = 0.0;
        }
    });
  };
  double rz0 = 0.0, rzEnd = 0.0;
#ifdef _OPENMP
#pragma omp parallel num_threads(team.parts) if (team.parts > 1)
#endif
  {
    // Every thread takes the same decisions: each sums the same partials in the same order.
    const bool lead = teamLead();
    startRows(warmStart);
    team.precondition(r, z, p1, lead);
    regionBarrier();
    const double rzStart = team.sum(dotPartial_);
    double rzAt = rzStart;
    if (!(rzStart > 0.0)) {
      team.onRows([&](std::size_t, std::size_t r0, std::size_t r1) { std::fill(x + 3 * r0, x + 3 * r1, 0.0); });
    } else {
      if (warmStart) {
        // q = A x (x's rows were written before the last barrier), x.q and r.x.
        team.product(x, q, lead, [&](std::size_t k) {
          team.partials(x, q, k, p2);
          team.partials(r, x, k, p3);
        });
        regionBarrier();
        const double xax = team.sum(dotPartial2_);
        const double a = xax > 0.0 ? team.sum(dotPartial3_) / xax : 0.0;
        team.onRows([&](std::size_t, std::size_t r0, std::size_t r1) {
          for (std::size_t i = 3 * r0; i < 3 * r1; ++i) {
            x[i] *= a;
            r[i] -= a * q[i];
          }
        });
        team.precondition(r, z, p1, lead);
        regionBarrier();
        rzAt = team.sum(dotPartial_);
        if (!(rzAt < rzStart)) {
          regionBarrier();  // (every thread has summed p1 before the start writes it again)
          startRows(false);
          team.precondition(r, z, p1, lead);
          rzAt = rzStart;
        }
      }
      team.onRows([&](std::size_t, std::size_t r0, std::size_t r1) { std::copy(z + 3 * r0, z + 3 * r1, p + 3 * r0); });
    }
    if (lead) {
      rz0 = rzStart;
      rzEnd = rzAt;
    }
  }
  rz = rzEnd;
  return rz0;
}

int ImplicitSolver::solve(const FemBody& b, const double* rhs, double* x, double tolerance,
                          int maxIterations, bool& converged, double& relativeResidual,
                          bool warmStart) {
  const Eigen::Index n = b.nodes_.positions.cols();
  Eigen::Map<const Points> bvec(rhs, 3, n);
  Eigen::Map<Points> xv(x, 3, n);
  auto precondition = [&]() { applyPreconditioner(b, r_.data(), z_.data()); };
  const int parts = vectorRowParts(b);  // (the product is split on its own: rowParts)
  const auto nn = static_cast<std::size_t>(n);
  // Dot products: in fixed blocks on a large body (the same sums on any thread count), else
  // Eigen's own sum on one thread.
  const bool blocked = nn >= blockedSolveNodes_;
  const auto dot = [&](const auto& u, const auto& w) {
    return blocked ? blockedDot(u.data(), w.data(), nn, rowParts(b)) : u.cwiseProduct(w).sum();
  };
  auto startAtZero = [&]() {
    xv.setZero();
    r_ = bvec;
    for (Eigen::Index i = 0; i < n; ++i)
      if (fixed_[static_cast<std::size_t>(i)]) r_.col(i).setZero();
  };
  double rz0 = 0.0, rz = 0.0;
  converged = true;
  relativeResidual = 0.0;
  if (blocked) {
    // The same start in one parallel region (teamStart), instead of seven and the serial
    // vector operations between them.
    rz0 = teamStart(b, rhs, x, warmStart, rz);
    if (!(rz0 > 0.0)) return 0;
  } else {
    // r = b first (x is the guess when warm-starting, so it is kept until used).
    r_ = bvec;
    for (Eigen::Index i = 0; i < n; ++i)
      if (fixed_[static_cast<std::size_t>(i)]) r_.col(i).setZero();
    if (!warmStart) xv.setZero();
    precondition();
    // rz0: the right-hand side's preconditioned norm squared, what the tolerance is relative to.
    rz0 = dot(r_, z_);
    if (!(rz0 > 0.0)) {
      xv.setZero();
      return 0;
    }
    rz = rz0;
    if (warmStart) {
      // The guess scaled by its best multiple a = (b.x) / (x.A x) (which minimises the error
      // in the A-norm along x, so it is never worse than zero in that norm), r = b - a A x;
      // kept only if the preconditioned residual is below that of zero.
      for (Eigen::Index i = 0; i < n; ++i)
        if (fixed_[static_cast<std::size_t>(i)]) xv.col(i).setZero();
      apply(b, x, q_.data());
      const double xax = dot(xv, q_);
      const double a = xax > 0.0 ? dot(r_, xv) / xax : 0.0;
      xv *= a;
      r_ -= a * q_;
      precondition();
      rz = dot(r_, z_);
      if (!(rz < rz0)) {
        startAtZero();
        precondition();
        rz = rz0;
      }
    }
    p_ = z_;
  }
  double stop = tolerance * tolerance * rz0;
  relativeResidual = std::sqrt(std::max(rz, 0.0) / rz0);
  if (rz <= stop) return 0;
  // Iterations [from, to] of the plain loop; returns what solve() returns once it ends within
  // them, else -1.
  const auto plainIterations = [&](int from, int to) {
    for (int it = from; it <= to; ++it) {
      apply(b, p_.data(), q_.data());
      const double pq = p_.cwiseProduct(q_).sum();
      if (!(pq > 0.0)) {  // cannot happen for a definite matrix; keep the iterate
        converged = false;
        relativeResidual = std::sqrt(std::max(rz, 0.0) * (tolerance * tolerance) / stop);
        return it;
      }
      const double alpha = rz / pq;
      // Entry-wise updates on the body's threads (each entry the same operations either way).
      rowRanges(parts, nn, [&](std::size_t i0, std::size_t i1) {
        axpyRows(true, alpha, p_.data(), x, 3 * i0, 3 * i1);
        axpyRows(true, -alpha, q_.data(), r_.data(), 3 * i0, 3 * i1);
      });
      precondition();
      const double rzNew = r_.cwiseProduct(z_).sum();
      relativeResidual = std::sqrt(std::max(rzNew, 0.0) * (tolerance * tolerance) / stop);
      if (rzNew <= stop) return it;
      const double beta = rzNew / rz;
      rowRanges(parts, nn, [&](std::size_t i0, std::size_t i1) { xpbyRows(true, z_.data(), beta, p_.data(), 3 * i0, 3 * i1); });
      rz = rzNew;
    }
    return -1;
  };
  int it = 1;
  while (it <= maxIterations) {
    if (it == kCoarseAfter + 1 && !coarseActive_) {
      // Block-Jacobi alone is slow here (a stiff or clamped body): from now on the body uses
      // the coarse space too. CG restarts from the iterate reached, the tolerance relative to
      // the right-hand side's norm under the new preconditioner.
      coarseWanted_ = true;
      prepareCoarse(b);
      if (coarseActive_) {
        r_ = bvec;
        for (Eigen::Index i = 0; i < n; ++i)
          if (fixed_[static_cast<std::size_t>(i)]) r_.col(i).setZero();
        precondition();
        const double rz0New = dot(r_, z_);
        apply(b, x, q_.data());
        r_ -= q_;
        for (Eigen::Index i = 0; i < n; ++i)
          if (fixed_[static_cast<std::size_t>(i)]) r_.col(i).setZero();
        precondition();
        rz = dot(r_, z_);
        p_ = z_;
        stop = tolerance * tolerance * rz0New;
        if (rz <= stop) return it - 1;
      }
    }
    // Up to the switch to the coarse space, or to the end.
    const int last = !coarseActive_ && it <= kCoarseAfter ? std::min(maxIterations, kCoarseAfter) : maxIterations;
    const int done = blocked ? teamIterations(b, x, it, last, rz, stop, tolerance, converged, relativeResidual)
                             : plainIterations(it, last);
    if (done >= 0) return done;
    it = last + 1;
  }
  converged = false;
  return maxIterations;
}

}  // namespace bf::detail
