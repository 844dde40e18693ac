// The implicit solver's substep (ImplicitSolver::step: backward Euler with Newton iterations),
// its internal forces, the products with the Newton matrix (assembled in blocks, or matrix-free
// as the reference), the adapters' blocks and rigid links, and the renumbering that follows
// fracture. The matrix assembly is in implicit_assembly.cpp, the coarse space and
// preconditioner in implicit_coarse.cpp, the conjugate gradients in implicit_cg.cpp.
#include "implicit_solver.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <utility>

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/error.h"
#include "bullet_fracture/hash.h"
#include "bullet_fracture/scoped_timer.h"
#include "compact.h"
#include "force_loop.h"
#include "grow.h"
#include "parallel.h"

#ifdef _OPENMP
#include <omp.h>
#endif

namespace bf::detail {

namespace {

// Symmetric part times two: X + X^T.
inline Mat3 twiceSym(const Mat3& x) { return x + x.transpose(); }

}  // namespace

void ImplicitSolver::resize(Eigen::Index nodes, std::size_t elements) {
  growResize(fe_, elements);
  growResize(fd_, elements);
  growResize(sPlus_, elements);
  growResize(guarded_, elements);
  const auto n = static_cast<std::size_t>(nodes);
  growResize(diag_, n);
  growResize(diagInv_, n);
  growResize(groundCoef_, n);
  growResize(contact_, n);
  growResize(fixed_, n);
  for (Points* p : {&x0_, &v0_, &friction_, &force_, &rhs_, &dv_, &r_, &z_, &p_, &q_})
    if (p->cols() != nodes) p->resize(3, nodes);
}

void ImplicitSolver::markContacts(const GroundDef& g, const Points& x) {
  groundNormal_ = g.normal.normalized();
  for (Eigen::Index i = 0; i < x.cols(); ++i)
    if (g.height - groundNormal_.dot(x.col(i)) > 0.0) contact_[static_cast<std::size_t>(i)] = 1;
}

int ImplicitSolver::rowParts(const FemBody& b) const {
  return runParallel(threads_, b.rest_.tets.size()) ? threads_ : 1;
}

int ImplicitSolver::vectorRowParts(const FemBody& b) const {
  return vectorParts(rowParts(b), static_cast<std::size_t>(b.nodes_.positions.cols()), vectorRowsPerThread_);
}

const OwnerPlan* ImplicitSolver::ownerPlan(const FemBody& b, int threads) {
  // The owner split (parallel.h) when the body has a current plan for this thread count
  // (step() makes it); otherwise the loops fall back to elementsThenNodes.
  const std::size_t ne = b.rest_.tets.size();
  const auto n = static_cast<std::size_t>(b.nodes_.positions.cols());
  if (!runParallel(threads, ne) || !b.ownerPlan_ || !b.ownerPlan_->current(threads, ne, n, b.topologyRevision_))
    return nullptr;
  return b.ownerPlan_.get();
}

std::uint64_t ImplicitSolver::coarseSignature(const FemBody& b) const {
  std::uint64_t hsh = kFnv1aBasis;
  const auto mix = [&hsh](std::uint64_t v) { hsh = fnv1aWord(v, hsh); };
  const auto n = static_cast<std::size_t>(b.nodes_.positions.cols());
  mix(n);
  mix(b.rest_.tets.size());
  mix(b.topologyRevision_);
  for (std::size_t i = 0; i < n; ++i) mix(fixed_[i]);
  // Contact springs and ground contacts come and go every substep on a shattered body, so
  // they are left to the iteration check (noteSolveIterations); a rigid body starting or
  // ending contact (an impact) rebuilds at once.
  std::size_t links = 0;
  for (const ExternalRigidLink& link : b.externalRigid_) links += link.nodes.empty() ? 0 : 1;
  mix(links);
  return hsh;
}

void ImplicitSolver::renumberNodes(const std::vector<std::int32_t>& map, Eigen::Index kept) {
  // As the body's own node arrays; the nodes the guess does not cover come out zero.
  if (havePrev_) compactColumns(dvPrev_, map, kept);
}

void ImplicitSolver::renumberElements(const std::vector<std::int32_t>& elementMap, std::size_t kept,
                                      const std::vector<std::int32_t>& nodeMap) {
  // In place, element e to elementMap[e] <= e as the body's own arrays: each kept element
  // keeps its reusable blocks and the F, S+ they were made with, its cached corners renumbered
  // with the nodes (a corner that lost its node: nothing to reuse).
  const std::size_t ne = std::min({elementMap.size(), lagTets_.size(), lagF_.size(), lagHasBlocks_.size(), fe_.size()});
  for (std::size_t e = 0; e < ne; ++e) {
    const std::int32_t to = elementMap[e];
    if (to < 0) continue;
    const auto t = static_cast<std::size_t>(to);
    Tet corners = lagTets_[e];
    for (std::int32_t& v : corners)
      v = v >= 0 && static_cast<std::size_t>(v) < nodeMap.size() ? nodeMap[static_cast<std::size_t>(v)] : -1;
    if (std::find(corners.begin(), corners.end(), -1) != corners.end()) corners = Tet{-1, -1, -1, -1};
    lagTets_[t] = corners;
    if (t == e) continue;
    std::copy_n(lagBlocks_.data() + kLagBlockDoubles * e, kLagBlockDoubles, lagBlocks_.data() + kLagBlockDoubles * t);
    lagF_[t] = lagF_[e];
    lagVolume_[t] = lagVolume_[e];
    lagHasBlocks_[t] = lagHasBlocks_[e];
    fe_[t] = fe_[e];
    fd_[t] = fd_[e];
    sPlus_[t] = sPlus_[e];
    guarded_[t] = guarded_[e];
  }
  // Entries past the kept elements describe none of them (the next growth refills them).
  for (std::size_t e = kept; e < lagTets_.size(); ++e) lagTets_[e] = Tet{-1, -1, -1, -1};
}

void ImplicitSolver::noteSolveIterations(int iterations) {
  if (!coarseActive_) return;
  if (coarseUses_ <= 1) {
    coarseFirstIterations_ = iterations;
  } else if (iterations > coarseFirstIterations_ + coarseFirstIterations_ / 2 + 5) {
    coarseStale_ = true;  // rebuilt at the next prepare()
  }
}

void ImplicitSolver::apply(const FemBody& b, const double* in, double* out) const {
  // Rows: y_i = m_i u_i + sum_j A_ij u_j (constrained columns are zero blocks), the ground
  // spring; a constrained row is the identity (block_sparse.cpp). Each row is the same
  // operations in the same order on any thread.
  BlockProduct p = productOf(pattern_, blockValues_.data(), b.nodes_.mass.data(), fixed_.data(), groundCoef_.data());
  for (int k = 0; k < 3; ++k) p.normal[k] = groundNormal_[k];
  rowRanges(rowParts(b), static_cast<std::size_t>(b.nodes_.positions.cols()),
            [&](std::size_t r0, std::size_t r1) { blockRows(p, in, out, r0, r1); });
  applyExternal(b, in, out, false);
}

void ImplicitSolver::applyMatrixFree(const FemBody& b, const double* in, double* out) const {
  const Material& mat = b.material_;
  const Eigen::Index n = b.nodes_.positions.cols();
  const double h = h_, h2 = h * h;
  const double a = h2 * mat.lambda + h * mat.phi, twoB = 2.0 * (h2 * mat.mu + h * mat.psi);
  Eigen::Map<const Points> u(in, 3, n);
  Eigen::Map<Points> y(out, 3, n);
  const std::size_t ne = b.rest_.tets.size();
  for (Eigen::Index i = 0; i < n; ++i) y.col(i) = b.nodes_.mass[i] * u.col(i);
  // Written out on plain arrays (column-major 3x3, m[c * 3 + r]) like the force loop: the
  // Eigen expressions it replaced ran at about 19 M tets/s and very slowly at -O1.
  const std::uint8_t* fixed = fixed_.data();
  // hm[r][j]: element e's product on corner j + 1 (corner 0 gets minus the three).
  auto element = [&](std::size_t e, double hm[3][3]) {
    const Tet& t = b.rest_.tets[e];
    const double* mi = b.rest_.dmInv[e].data();
    double c[4][3];
    for (int k = 0; k < 4; ++k)
      for (int r = 0; r < 3; ++r) c[k][r] = fixed[t[k]] ? 0.0 : in[3 * t[k] + r];
    double ds[3][3];  // ds[r][j] = dDs(r, j)
    for (int r = 0; r < 3; ++r)
      for (int j = 0; j < 3; ++j) ds[r][j] = c[j + 1][r] - c[0][r];
    double df[3][3];  // dF = dDs Dm^-1
    for (int r = 0; r < 3; ++r)
      for (int q = 0; q < 3; ++q)
        df[r][q] = ds[r][0] * mi[q * 3 + 0] + ds[r][1] * mi[q * 3 + 1] + ds[r][2] * mi[q * 3 + 2];
    double dp[3][3];
    if (!guarded_[e]) {
      // Elastic and damping share dE = F^T dF + dF^T F: one combined stress differential.
      const double* F = fd_[e].data();
      const double* S = sPlus_[e].data();
      double g[3][3];  // G = F^T dF
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
          g[i][j] = F[i * 3 + 0] * df[0][j] + F[i * 3 + 1] * df[1][j] + F[i * 3 + 2] * df[2][j];
      const double tr = 2.0 * (g[0][0] + g[1][1] + g[2][2]);
      double dS[3][3];
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) dS[i][j] = twoB * (g[i][j] + g[j][i]) + (i == j ? a * tr : 0.0);
      for (int r = 0; r < 3; ++r)
        for (int q = 0; q < 3; ++q)
          dp[r][q] = h2 * (df[r][0] * S[q * 3 + 0] + df[r][1] * S[q * 3 + 1] + df[r][2] * S[q * 3 + 2]) +
                     F[0 * 3 + r] * dS[0][q] + F[1 * 3 + r] * dS[1][q] + F[2 * 3 + r] * dS[2][q];
    } else {
      Mat3 dF;
      for (int r = 0; r < 3; ++r)
        for (int q = 0; q < 3; ++q) dF(r, q) = df[r][q];
      const Mat3 dEe = twiceSym(fe_[e].transpose() * dF);
      const Mat3 dEd = twiceSym(fd_[e].transpose() * dF);
      const Mat3 dSe = kernels::elasticStress(dEe, mat.lambda, mat.mu);
      const Mat3 dSd = kernels::dampingStress(dEd, mat.phi, mat.psi);
      const Mat3 P = h2 * (dF * sPlus_[e] + fe_[e] * dSe) + h * (fd_[e] * dSd);
      for (int r = 0; r < 3; ++r)
        for (int q = 0; q < 3; ++q) dp[r][q] = P(r, q);
    }
    // H = (vol/2) dP Dm^-T: column j is the product on corner j + 1.
    const double hv = 0.5 * b.rest_.volume[e];
    for (int j = 0; j < 3; ++j)
      for (int r = 0; r < 3; ++r)
        hm[r][j] = hv * (dp[r][0] * mi[0 * 3 + j] + dp[r][1] * mi[1 * 3 + j] + dp[r][2] * mi[2 * 3 + j]);
  };
  // After the element sums: projected rows of constrained nodes, the ground spring.
  auto nodeTail = [&](Eigen::Index i) {
    const auto s = static_cast<std::size_t>(i);
    if (fixed_[s]) {
      y.col(i) = u.col(i);
    } else if (groundCoef_[s] != 0.0) {
      y.col(i) += (groundCoef_[s] * groundNormal_.dot(u.col(i))) * groundNormal_;
    }
  };
  for (std::size_t e = 0; e < ne; ++e) {
    double hm[3][3];
    element(e, hm);
    const Tet& t = b.rest_.tets[e];
    double* y0 = out + 3 * t[0];
    for (int j = 0; j < 3; ++j) {
      double* yj = out + 3 * t[j + 1];
      for (int r = 0; r < 3; ++r) {
        yj[r] += hm[r][j];
        y0[r] -= hm[r][j];
      }
    }
  }
  for (Eigen::Index i = 0; i < n; ++i) nodeTail(i);
  applyExternal(b, in, out, true);
}

void ImplicitSolver::applyExternal(const FemBody& b, const double* in, double* out, bool allBlocks) const {
  const std::vector<ExternalJacobianBlock>& ext = b.externalJacobian_;
  if (allBlocks) {
    for (std::size_t k = 0; k < ext.size() && k < extJ_.size(); ++k) {
      const auto r = static_cast<std::size_t>(ext[k].row), c = static_cast<std::size_t>(ext[k].col);
      if (fixed_[r] || fixed_[c]) continue;
      Eigen::Map<Vec3>(out + 3 * r) += extJ_[k] * Eigen::Map<const Vec3>(in + 3 * c);
    }
  } else {
    for (std::int32_t k : extLoose_) {  // the rest are in the assembled blocks
      const auto r = static_cast<std::size_t>(ext[static_cast<std::size_t>(k)].row);
      const auto c = static_cast<std::size_t>(ext[static_cast<std::size_t>(k)].col);
      Eigen::Map<Vec3>(out + 3 * r) += extJ_[static_cast<std::size_t>(k)] * Eigen::Map<const Vec3>(in + 3 * c);
    }
  }
  // The eliminated rigid bodies: -U S^-1 U^T in (free nodes only).
  for (const ExternalRigidLink& link : b.externalRigid_) {
    Vec6 t = Vec6::Zero();
    for (std::size_t j = 0; j < link.nodes.size(); ++j) {
      const auto i = static_cast<std::size_t>(link.nodes[j]);
      if (!fixed_[i]) t.noalias() += link.u[j].transpose() * Eigen::Map<const Vec3>(in + 3 * i);
    }
    const Vec6 s = link.sInverse * t;
    for (std::size_t j = 0; j < link.nodes.size(); ++j) {
      const auto i = static_cast<std::size_t>(link.nodes[j]);
      if (!fixed_[i]) Eigen::Map<Vec3>(out + 3 * i) -= link.u[j] * s;
    }
  }
}

void ImplicitSolver::addRigidLinkForces(const FemBody& b, const Points& v, double h, Points& f) const {
  for (const ExternalRigidLink& link : b.externalRigid_) {
    if (link.nodes.empty()) continue;  // an inert entry an adapter keeps for reuse
    const Vec6 dV = link.velocityChange(v);
    for (std::size_t j = 0; j < link.nodes.size(); ++j) f.col(link.nodes[j]) += (link.u[j] * dV) / h;
  }
}

void ImplicitSolver::elasticTimes(const FemBody& b, const double* in, double* out) {
  const Material& mat = b.material_;
  const Eigen::Index n = b.nodes_.positions.cols();
  const double h2 = h_ * h_;
  Eigen::Map<const Points> u(in, 3, n);
  Eigen::Map<Points> y(out, 3, n);
  y.setZero();
  // Columns 0-2: element e's product on corners 1-3; column 3: their sum (corner 0 gets minus).
  auto element = [&](std::size_t e, Mat34& hm) {
    const Tet& t = b.rest_.tets[e];
    const Mat3& dmInv = b.rest_.dmInv[e];
    const Mat3 dF = kernels::edgeMatrix(u.col(t[0]), u.col(t[1]), u.col(t[2]), u.col(t[3])) * dmInv;
    const Mat3 dE = twiceSym(fe_[e].transpose() * dF);
    const Mat3 dP = dF * sPlus_[e] + fe_[e] * kernels::elasticStress(dE, mat.lambda, mat.mu);
    hm.leftCols<3>() = (0.5 * h2 * b.rest_.volume[e]) * dP * dmInv.transpose();
    hm.col(3) = hm.leftCols<3>().rowwise().sum();
  };
  const std::size_t ne = b.rest_.tets.size();
  // The elements [e0, e1) added straight into y, in element order (returns 0: no count).
  const auto scatterRange = [&](std::size_t e0, std::size_t e1) {
    for (std::size_t e = e0; e < e1; ++e) {
      Mat34 hm;
      element(e, hm);
      const Tet& t = b.rest_.tets[e];
      y.col(t[1]) += hm.col(0);
      y.col(t[2]) += hm.col(1);
      y.col(t[3]) += hm.col(2);
      y.col(t[0]) -= hm.col(3);
    }
    return 0;
  };
  if (!runParallel(threads_, ne)) {
    scatterRange(0, ne);
    return;
  }
  if (const OwnerPlan* plan = ownerPlan(b, threads_)) {
    // The owner split, as apply(): deferred corners in parts_ (corner 0: the sum column,
    // 3 values; corners 1-3: 3 values each), added by their owners in element order; outside
    // the batches that defer corners (splitRanges), the plain scatter.
    reserveScratch(parts_, 12 * ne);
    double* d = parts_.data();
    const auto deferring = [&](std::size_t e0, std::size_t e1) {
      for (std::size_t e = e0; e < e1; ++e) {
        Mat34 hm;
        element(e, hm);
        const Tet& t = b.rest_.tets[e];
        const unsigned mask = plan->deferMask[e];
        double* de = d + 12 * e;
        for (int j = 0; j < 3; ++j) {
          if (mask & (2u << j)) Eigen::Map<Vec3>(de + 3 + 3 * j) = hm.col(j);
          else y.col(t[j + 1]) += hm.col(j);
        }
        if (mask & 1u) Eigen::Map<Vec3>(de + 0) = hm.col(3);
        else y.col(t[0]) -= hm.col(3);
      }
      return 0;
    };
    auto scatter = [&](std::size_t uk) { return splitRanges(*plan, uk, scatterRange, deferring); };
    auto gather = [&](std::size_t uk) {
      for (std::size_t q = plan->deferBegin[uk]; q < plan->deferBegin[uk + 1]; ++q) {
        const auto slot = static_cast<std::size_t>(plan->deferSlot[q]);
        const std::size_t e = slot / 4, c = slot % 4;
        const auto col = static_cast<Eigen::Index>(plan->deferNode[q]);
        if (c == 0) y.col(col) -= Eigen::Map<const Vec3>(d + 12 * e);
        else y.col(col) += Eigen::Map<const Vec3>(d + 12 * e + 3 * c);
      }
      return 0;
    };
    ownerRegion(*plan, scatter, gather);
    return;
  }
  if (elasticParts_.size() < ne) elasticParts_.resize(ne);
  auto elements = [&](std::size_t e0, std::size_t e1) {
    for (std::size_t e = e0; e < e1; ++e) element(e, elasticParts_[e]);
    return 0;
  };
  elementsThenNodes(threads_, ne, elements, static_cast<std::size_t>(n), b.incident_, b.rest_.tets,
              [&](std::size_t i, std::size_t e, int k) {
                const Mat34& hm = elasticParts_[e];
                const auto col = static_cast<Eigen::Index>(i);
                if (k == 0) {
                  y.col(col) -= hm.col(3);
                } else {
                  y.col(col) += hm.col(k - 1);
                }
              });
}

bool ImplicitSolver::EndKey::operator==(const EndKey& o) const {
  return nodes == o.nodes && elements == o.elements && revision == o.revision && evaluations == o.evaluations &&
         plasticFlows == o.plasticFlows && lambda == o.lambda && mu == o.mu && phi == o.phi && psi == o.psi &&
         guard == o.guard && model == o.model && damped == o.damped && fracture == o.fracture;
}

ImplicitSolver::EndKey ImplicitSolver::endKeyOf(const FemBody& b, const ForceContext& ctx) const {
  EndKey k;
  k.nodes = b.nodes_.positions.cols();
  k.elements = b.rest_.tets.size();
  k.revision = b.topologyRevision_;
  k.evaluations = b.forceEvaluations_;
  k.plasticFlows = b.plasticFlows_;
  k.lambda = b.material_.lambda;
  k.mu = b.material_.mu;
  k.phi = b.material_.phi;
  k.psi = b.material_.psi;
  k.guard = ctx.guardSingularValue;
  k.model = static_cast<int>(b.material_.model);
  k.damped = b.damped_;
  k.fracture = b.fractureActive_;
  return k;
}

namespace {

bool sameBits(const Points& a, const Points& b) {
  if (a.cols() != b.cols()) return false;
  // (memcmp may not be given the null data of empty arrays, even for no bytes.)
  return a.size() == 0 || std::memcmp(a.data(), b.data(), sizeof(double) * static_cast<std::size_t>(a.size())) == 0;
}

}  // namespace

void ImplicitSolver::internalForces(FemBody& b, const ForceContext& ctx, double* f, bool nodeBounds) {
  const Eigen::Index nodes = b.nodes_.positions.cols();
  if (!nodeBounds && endReuse_ && endKey_ == endKeyOf(b, ctx) && sameBits(b.nodes_.positions, endX_) &&
      sameBits(b.nodes_.velocities, endV_)) {
    // The state the last end-state evaluation left, untouched since (see endKey_): its
    // forces, guard count and element bounds (still in place) are this evaluation's.
    std::copy(endF_.data(), endF_.data() + endF_.size(), f);
    b.guarded_ = endGuarded_;
    b.nodeBoundFresh_ = false;
    ++b.implicitStats_.forceLoopsReused;
    return;
  }
  internalForcesLoop(b, ctx, f, nodeBounds);
  if (nodeBounds) {
    endKey_ = endKeyOf(b, ctx);
    endX_ = b.nodes_.positions;
    endV_ = b.nodes_.velocities;
    endF_ = Eigen::Map<const Points>(f, 3, nodes);
    endGuarded_ = b.guarded_;
  }
}

void ImplicitSolver::internalForcesLoop(FemBody& b, const ForceContext& ctx, double* f, bool nodeBounds) {
  ForceLoopInput in;
  in.tets = b.rest_.tets.data();
  in.dmInv = b.rest_.dmInv.data();
  in.volume = b.rest_.volume.data();
  in.x = b.nodes_.positions.data();
  in.v = b.nodes_.velocities.data();
  in.count = b.rest_.tets.size();
  in.lambda = b.material_.lambda;
  in.mu = b.material_.mu;
  in.phi = b.material_.phi;
  in.psi = b.material_.psi;
  in.guardSingularValue = ctx.guardSingularValue;
  in.bound = b.fractureActive_ ? b.elementBound_.data() : nullptr;
  in.corotational = b.material_.model == ElementModel::Corotational;
  ForceLoopThreads th;
  th.threads = ctx.threads;
  th.incident = &b.incident_;
  th.tets = &b.rest_.tets;
  th.scratch = &b.elementScratch_;
  th.nodes = static_cast<std::size_t>(b.nodes_.positions.cols());
  const OwnerPlan* split = ownerPlan(b, ctx.threads);
  // The node filter in the same loop, as the explicit step sums it (same order, same bits),
  // where that loop is the serial or the owner-split one; the fracture pass sums it otherwise.
  const bool sumBounds = nodeBounds && b.fractureActive_ && (split != nullptr || !runParallel(ctx.threads, in.count));
  if (sumBounds) {
    b.nodeBound_.resize(th.nodes);
    if (split == nullptr) std::fill(b.nodeBound_.begin(), b.nodeBound_.end(), 0.0);
    in.nodeBound = b.nodeBound_.data();
    in.gradNorm = b.rest_.gradNorm.data();
  }
  b.nodeBoundFresh_ = sumBounds;
  if (split != nullptr) {
    // The owner split of the explicit force loop (force_loop.h), nothing per node after it.
    reserveScratch(b.deferredScratch_, 16 * in.count);
    in.deferMask = split->deferMask.data();
    in.deferred = b.deferredScratch_.data();
    const OwnerPlan& plan = *split;
    const auto none = [](std::size_t, std::size_t, std::size_t) {};
    if (b.fractureActive_)
      b.guarded_ = b.damped_ ? accumulateForcesOwned<true, true, false>(in, f, plan, none)
                             : accumulateForcesOwned<false, true, false>(in, f, plan, none);
    else
      b.guarded_ = b.damped_ ? accumulateForcesOwned<true, false, false>(in, f, plan, none)
                             : accumulateForcesOwned<false, false, false>(in, f, plan, none);
    ++b.forceEvaluations_;
    return;
  }
  Eigen::Map<Points>(f, 3, b.nodes_.positions.cols()).setZero();  // (the owner split zeroes its own)
  if (b.fractureActive_)
    b.guarded_ = b.damped_ ? accumulateForces<true, true>(in, f, th)
                           : accumulateForces<false, true>(in, f, th);
  else
    b.guarded_ = b.damped_ ? accumulateForces<true, false>(in, f, th)
                           : accumulateForces<false, false>(in, f, th);
  ++b.forceEvaluations_;
}

void ImplicitSolver::addGroundNormal(const FemBody& b, const GroundDef& g, const Points& x,
                                     double* f) {
  const Points& v = b.nodes_.velocities;
  Eigen::Map<Points> fm(f, 3, x.cols());
  const double k = g.stiffness, c = 2.0 * g.dampingRatio * std::sqrt(k);
  for (Eigen::Index i = 0; i < x.cols(); ++i) {
    if (!contact_[static_cast<std::size_t>(i)]) continue;
    const double depth = g.height - groundNormal_.dot(x.col(i));
    fm.col(i) += (b.nodes_.mass[i] * (k * depth - c * groundNormal_.dot(v.col(i)))) * groundNormal_;
  }
}

void ImplicitSolver::step(FemBody& b, double t, double h, const IntegratorDef& settings,
                          const ForceContext& ctx) {
  b.applyConstraints(t);
  if (runParallel(ctx.threads, b.rest_.tets.size())) b.ownerPlanFor(ctx.threads);  // apply()'s split
  setCoarseReuse(settings.coarseReuse);
  setStiffnessReuse(settings.stiffnessReuse);
  Points& x = b.nodes_.positions;
  Points& v = b.nodes_.velocities;
  const Eigen::Index n = x.cols();
  resize(n, b.rest_.tets.size());
  x0_ = x;
  v0_ = v;
  const Eigen::VectorXd& m = b.nodes_.mass;
  const bool ground = ctx.ground != nullptr && ctx.ground->enabled;

  // Friction from the state at the start of the substep (explicit), capped as in the explicit
  // integrator so that on its own it stops a node within the substep instead of reversing it.
  friction_.setZero();
  if (ground && ctx.ground->friction > 0.0) {
    const GroundDef& g = *ctx.ground;
    const Vec3 nrm = g.normal.normalized();
    const double k = g.stiffness, c = 2.0 * g.dampingRatio * std::sqrt(k);
    for (Eigen::Index i = 0; i < n; ++i) {
      const double depth = g.height - nrm.dot(x0_.col(i));
      if (depth <= 0.0) continue;
      const double vn = nrm.dot(v0_.col(i));
      const double fn = std::max(0.0, m[i] * (k * depth - c * vn));
      const Vec3 vt = v0_.col(i) - vn * nrm;
      const double speed = vt.norm();
      if (!(speed > 0.0)) continue;
      const double ft = std::min(g.friction * fn, m[i] * speed / h);
      friction_.col(i) = -(ft / speed) * vt;
    }
  }

  const std::vector<ExternalJacobianBlock>& ext = b.externalJacobian_;
  const auto checkExternal = [&] {
    for (const ExternalJacobianBlock& blk : ext)
      if (blk.row < 0 || blk.row >= n || blk.col < 0 || blk.col >= n)
        throw Error("FemBody::externalJacobian: a block names a node out of range");
    for (const ExternalRigidLink& link : b.externalRigid_) {
      if (link.u.size() != link.nodes.size())
        throw Error("FemBody::externalRigidLinks: one block of u per listed node");
      for (std::int32_t i : link.nodes)
        if (i < 0 || i >= n) throw Error("FemBody::externalRigidLinks: a node out of range");
    }
  };
  checkExternal();

  ImplicitStats& stats = b.implicitStats_;
  ++stats.substeps;
  const long builds0 = coarseBuilds_, computed0 = blocksComputed_, reused0 = blocksReused_;
  // An adapter's one-sided springs (ExternalEndCheck) may be dropped at the end state; the
  // substep is then solved again from its start without them.
  for (int round = 1;; ++round) {
    std::fill(contact_.begin(), contact_.end(), 0);
    double norm0 = 0.0;
    for (int it = 0; it < settings.newtonIterations; ++it) {
      // Iteration 0 linearises at the start (x0, v0), Baraff & Witkin's step: the right-hand
      // side h (f(x0, v0) - h K v0) is the force extrapolated along x0 + h v0 to first order.
      // Starting Newton from the explicit prediction x0 + h v0 instead leaves the second-order
      // error of a strained prediction, which on a stiff material is a large spurious energy.
      // Later iterations are Newton steps at x = x0 + h v.
      if (it > 0) x = x0_ + h * v;
      // Contacts only accumulate within a substep: Newton on a contact set that may also shrink
      // cycles between "falls through" and "pushed out". The ground spring is linear on the
      // contact set, so iteration 0 evaluates it at the prediction directly.
      if (ground) {
        if (it == 0) {
          markContacts(*ctx.ground, x0_);
          q_ = x0_ + h * v0_;
          markContacts(*ctx.ground, q_);
        } else {
          markContacts(*ctx.ground, x);
        }
      }
      internalForces(b, ctx, force_.data());
      if (ctx.gravity != Vec3::Zero()) force_.noalias() += ctx.gravity * m.transpose();
      if (b.externalActive_) force_.leftCols(b.external_.cols()) += b.external_;
      if (b.contactActive_) force_.leftCols(b.contact_.cols()) += b.contact_;
      // The implicit springs at this iterate (at iteration 0, x = x0 and v = v0: no change).
      if (it > 0)
        for (const ExternalJacobianBlock& blk : ext)
          force_.col(blk.row) -= blk.stiffness * (x.col(blk.col) - x0_.col(blk.col)) +
                                 blk.damping * (v.col(blk.col) - v0_.col(blk.col));
      addRigidLinkForces(b, v, h, force_);
      force_ += friction_;
      if (ground) addGroundNormal(b, *ctx.ground, it == 0 ? q_ : x, force_.data());
      if (it == 0) {
        const ScopedTimer timer(stats.assemblySeconds);
        prepare(b, h, ctx, b.driven_, true);
        elasticTimes(b, v0_.data(), r_.data());  // h^2 K v0
        for (const ExternalJacobianBlock& blk : ext)  // and the implicit springs' h^2 K v0
          r_.col(blk.row) += (h * h) * (blk.stiffness * v0_.col(blk.col));
        rhs_ = h * force_ - r_;
      } else {
        rhs_ = h * force_ - (v - v0_) * m.asDiagonal();  // -r = h f - M (v - v0)
      }
      double norm = 0.0;
      for (Eigen::Index i = 0; i < n; ++i) {
        if (b.driven_[static_cast<std::size_t>(i)]) {
          rhs_.col(i).setZero();  // prescribed velocity: no change
        } else {
          norm += rhs_.col(i).squaredNorm() / m[i];
        }
      }
      norm = std::sqrt(norm);
      if (it == 0) norm0 = norm;
      if (!(norm > 0.0) || (it > 0 && norm <= settings.cgTolerance * norm0)) break;
      if (it > 0) {
        const ScopedTimer timer(stats.assemblySeconds);
        prepare(b, h, ctx, b.driven_, true);
      }
      bool converged = false;
      double rel = 0.0;
      // The first solve starts from the previous substep's velocity change (slowly varying
      // under a steady load); later Newton corrections from zero. Fracture appends nodes after
      // the others, which keep their numbers: those start from zero (a piece leaving
      // renumbers the guess with the body, renumberNodes()).
      const bool warm = it == 0 && havePrev_ && dvPrev_.cols() <= n;
      if (warm) {
        dv_.leftCols(dvPrev_.cols()) = dvPrev_;
        dv_.rightCols(n - dvPrev_.cols()).setZero();
      }
      int cg = 0;
      {
        const ScopedTimer timer(stats.solveSeconds);
        cg = solve(b, rhs_.data(), dv_.data(), settings.cgTolerance, settings.cgMaxIterations, converged, rel, warm);
      }
      noteSolveIterations(cg);
      // The rigid translation is an exact eigenvector of a matrix without ground or
      // constraint terms (element matrices annihilate it): put the CG's momentum error back,
      // so momentum changes by exactly h times the external force sum. This also lowers the
      // error in the matrix's own norm, so it never hurts convergence.
      if (!anyFixedOrGround_) {
        const Vec3 shift = (rhs_.rowwise().sum() - dv_ * m) / m.sum();
        dv_.colwise() += shift;
      }
      if (it == 0) {
        if (dvPrev_.cols() != n) dvPrev_.resize(3, n);
        dvPrev_ = dv_;
        havePrev_ = true;
      }
      v += dv_;
      ++stats.newtonIterations;
      stats.cgIterations += cg;
      stats.lastCgIterations = cg;
      stats.lastRelativeResidual = rel;
      if (!converged) ++stats.cgUnconverged;
    }
    x = x0_ + h * v;
    if (b.externalCheck_ == nullptr || round >= ExternalEndCheck::kMaxRounds ||
        !b.externalCheck_->rewriteAfterSolve(b, round))
      break;
    checkExternal();
    x = x0_;
    v = v0_;
  }
  stats.coarseBuilds += coarseBuilds_ - builds0;
  stats.elementBlocks += blocksComputed_ - computed0;
  stats.elementBlocksReused += blocksReused_ - reused0;
  b.nodes_.forces = force_;  // the total force at the last Newton iterate
  // The fracture pass's candidate filter reads element bounds from the last force evaluation:
  // refresh them at the new state (one force evaluation, small beside the solve).
  if (b.fractureActive_) internalForces(b, ctx, rhs_.data(), true);
}

}  // namespace bf::detail
