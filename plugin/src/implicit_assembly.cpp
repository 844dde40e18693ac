// ImplicitSolver::prepare: the Newton matrix h^2 K + h C of a substep in 3x3 blocks (every
// element's 16 blocks summed into the node pattern, on the owner split's threads), the
// diagonal blocks and ground springs of the preconditioner, and the reuse of element blocks
// and whole rows computed at an earlier F (IntegratorDef::stiffnessReuse). Split from
// implicit_solver.cpp (the substep, the products), which had grown past a thousand lines.
#include "implicit_solver.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <Eigen/LU>
#include <Eigen/SVD>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/scoped_timer.h"
#include "grow.h"
#include "parallel.h"

#ifdef _OPENMP
#include <omp.h>
#endif

namespace bf::detail {

namespace {

// GCC 12 reports a false "maybe uninitialized" inside Eigen's fixed-size JacobiSVD.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
// F with its signed singular values clamped from below at g (proper rotations, the
// reflection carried by the smallest singular value), as in the inversion guard's force.
Mat3 clampedDeformation(const Mat3& F, double g) {
  Mat3 U, V;
  Vec3 s;
  kernels::properSvd(F, U, s, V);
  return U * s.cwiseMax(g).asDiagonal() * V.transpose();
}
#pragma GCC diagnostic pop

// Block k (k[r][q]: row r, column q; its transpose if `transposed`) added into (Add) or set
// at m (column-major 3x3).
template <bool Add>
void putBlock(double* m, const double (&k)[3][3], bool transposed) {
  for (int r = 0; r < 3; ++r)
    for (int q = 0; q < 3; ++q) {
      double& out = m[transposed ? 3 * r + q : 3 * q + r];
      out = Add ? out + k[r][q] : k[r][q];
    }
}

// Whether two elements have the same corners in the same order (std::array's == compiles to
// a call of memcmp, once per element of every Newton matrix).
inline bool sameCorners(const Tet& a, const Tet& b) {
  return a[0] == b[0] && a[1] == b[1] && a[2] == b[2] && a[3] == b[3];
}

}  // namespace

void ImplicitSolver::prepare(const FemBody& b, double h, const ForceContext& ctx,
                             const std::vector<std::uint8_t>& driven, bool keepContacts) {
  const Material& mat = b.material_;
  const Points& x = b.nodes_.positions;
  const Eigen::Index n = x.cols();
  const std::size_t ne = b.rest_.tets.size();
  resize(n, ne);
  h_ = h;
  const double g = ctx.guardSingularValue, guardDet = g * g * g;
  const double h2 = h * h;
  threads_ = ctx.threads;
  rowRanges(rowParts(b), static_cast<std::size_t>(n), [&](std::size_t i0, std::size_t i1) {
    for (std::size_t k = i0; k < i1; ++k) {
      fixed_[k] = driven.empty() ? 0 : driven[k];
      diag_[k] = b.nodes_.mass[static_cast<Eigen::Index>(k)] * Mat3::Identity();
    }
  });
  anyFixedOrGround_ = std::find(fixed_.begin(), fixed_.end(), 1) != fixed_.end();
  const bool damped = b.damped_;
  const bool corotational = mat.model == ElementModel::Corotational;
  bool allRowsDirty = false;  // no row of blockValues_ may be kept (see rowDirty_ below)
  if (!pattern_.current(static_cast<std::size_t>(n), ne, b.topologyRevision_)) {
    pattern_.build(b.rest_.tets, b.incident_, static_cast<std::size_t>(n), b.topologyRevision_);
    growAssign(blockValues_, 9 * pattern_.blocks() + kBlockPadding, 0.0);
    allRowsDirty = true;
  }
  const std::uint8_t* fixed = fixed_.data();
  // Element e: caches its F, S+, and writes its 16 blocks of h^2 K + h C into blk (blk[4 a + c]:
  // row corner a, column corner c; zero in a constrained node's column). For corners c, a with
  // b the shape gradients, g = Fe b and gd = Fd b, the block of row c and column a is
  //   (vol/2) [h^2 ((b_a.S+ b_c) I + 2 mu ((b_a.b_c) Fe Fe^T + g_a g_c^T) + 2 lambda g_c g_a^T)
  //            + h (2 psi ((b_a.b_c) Fd Fd^T + gd_a gd_c^T) + 2 phi gd_c gd_a^T)]
  // (the product apply() once made element by element, written per corner pair); where
  // Fd = Fe the two parts share one set of outer products.
  const double h2mu = 2.0 * h2 * mat.mu, h2lambda = 2.0 * h2 * mat.lambda;
  const double hpsi = damped ? 2.0 * h * mat.psi : 0.0, hphi = damped ? 2.0 * h * mat.phi : 0.0;
  // Reuse (IntegratorDef::stiffnessReuse): an element whose F is within `reuse` (largest
  // entry) of the F its blocks were last computed at, with the same corners and volume and
  // the same step and material, puts those blocks again; its fe_, fd_, sPlus_ and guarded_
  // stay those of that F, so the right-hand side's K v0 (elasticTimes) uses the same K.
  const double reuse = stiffnessReuse_;
  const std::array<double, 8> lagKey{h, mat.lambda, mat.mu, damped ? mat.phi : 0.0, damped ? mat.psi : 0.0, g,
                                     corotational ? 1.0 : 0.0, damped ? 1.0 : 0.0};
  growResize(rowDirty_, static_cast<std::size_t>(n));
  // A body that keeps moving (the last look found under an eighth of its elements within the
  // tolerance of their F before) is assembled as without reuse, and looked at again every
  // kLagProbeEvery matrices: keeping and checking blocks costs a tenth of a matrix, which
  // it would pay for nothing (a spinning box took 11 % longer a step).
  bool bookkeeping = false;
  // Whether element e's cache entry is this element's (the same corners and rest volume).
  const auto cacheDescribes = [&](std::size_t e, const Tet& t) {
    return sameCorners(lagTets_[e], t) && lagVolume_[e] == b.rest_.volume[e];
  };
  if (reuse > 0.0) {
    if (lagKey != lagKey_) {
      lagKey_ = lagKey;
      std::fill(lagTets_.begin(), lagTets_.end(), Tet{-1, -1, -1, -1});
      lagMoving_ = false;
    }
    // A look at a moving body is two matrices in a row: the first takes each element's F, the
    // second measures the motion over one step from it.
    bookkeeping = !lagMoving_ || ++lagSkipped_ >= kLagProbeEvery - 1;
  }
  if (bookkeeping) {
    growResize(lagBlocks_, kLagBlockDoubles * ne);
    growResize(lagF_, ne);
    growResize(lagVolume_, ne);
    growResize(lagTets_, ne);  // new entries {0, 0, 0, 0}: no element's corners
    growResize(lagHasBlocks_, ne);
    growResize(lagState_, ne);
    // Which elements put their kept blocks (each element on its own: any split, same flags).
    // After a body was found moving, this first look again only measures.
    const bool check = !lagMoving_;
    rowRanges(rowParts(b), ne, [&](std::size_t e0, std::size_t e1) {
      for (std::size_t e = e0; e < e1; ++e) {
        std::uint8_t state = 0;
        const Tet& t = b.rest_.tets[e];
        if (check && lagHasBlocks_[e] && cacheDescribes(e, t)) {
          const Mat3 F = kernels::edgeMatrix(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3])) * b.rest_.dmInv[e];
          if ((F - lagF_[e]).cwiseAbs().maxCoeff() <= reuse) state = kLagComparable | kLagWithin | kLagReused;
        }
        lagState_[e] = state;
      }
    });
    // A row of the matrix whose elements all put their kept blocks, in a matrix of the same
    // pattern and constraints, holds what adding them again would give, bit for bit (the same
    // additions in the same order): it is kept, and only the other ("dirty") rows are zeroed
    // and summed. A kept row that took adapter blocks last time gets back its element-only
    // sum, saved before they were added.
    allRowsDirty = allRowsDirty || lastFixed_ != fixed_;
    std::fill(rowDirty_.begin(), rowDirty_.end(), static_cast<std::uint8_t>(allRowsDirty ? 1 : 0));
    if (!allRowsDirty) {
      for (std::size_t e = 0; e < ne; ++e)
        if (!(lagState_[e] & kLagReused))
          for (const std::int32_t v : b.rest_.tets[e]) rowDirty_[static_cast<std::size_t>(v)] = 1;
      const std::int32_t* rowBegin = pattern_.rowBegin.data();
      for (std::size_t k = 0; k < savedRows_.size(); ++k) {
        const auto r = static_cast<std::size_t>(savedRows_[k]);
        if (rowDirty_[r]) continue;
        std::copy(savedValues_.begin() + static_cast<std::ptrdiff_t>(savedBegin_[k]),
                  savedValues_.begin() + static_cast<std::ptrdiff_t>(savedBegin_[k + 1]),
                  blockValues_.begin() + 9 * static_cast<std::ptrdiff_t>(rowBegin[r]));
      }
    }
  } else {
    // Made afresh, and fe_, fd_, sPlus_ overwritten without keeping the blocks they go with:
    // no kept block is valid afterwards. (With reuse off nothing is kept; a moving body keeps
    // its elements' last F, which the next look measures the motion from.)
    std::fill(rowDirty_.begin(), rowDirty_.end(), static_cast<std::uint8_t>(1));
    if (reuse > 0.0) {
      std::fill(lagHasBlocks_.begin(), lagHasBlocks_.end(), std::uint8_t{0});
    } else {
      std::fill(lagTets_.begin(), lagTets_.end(), Tet{-1, -1, -1, -1});
      lagMoving_ = false;
    }
    savedRows_.clear();
  }
  lastFixed_ = fixed_;
  const std::uint8_t* dirty = rowDirty_.data();
  // put(row corner, column corner, k, transposed, column node) takes each block: into a block
  // array (the owner split) or straight into the matrix (one thread); only blocks of dirty
  // rows are made. Returns whether the element's blocks were reused.
  auto element = [&](std::size_t e, auto&& put) {
    const Tet& t = b.rest_.tets[e];
    if (!(dirty[t[0]] | dirty[t[1]] | dirty[t[2]] | dirty[t[3]])) return true;  // kept rows only: reused
    double* cached = bookkeeping ? lagBlocks_.data() + kLagBlockDoubles * e : nullptr;
    if (cached != nullptr && (lagState_[e] & kLagReused)) {
      for (int c = 0, at = 0; c < 4; ++c)
        for (int a = c; a < 4; ++a, at += 9) {
          double k[3][3];
          for (int r = 0; r < 3; ++r)
            for (int q = 0; q < 3; ++q) k[r][q] = cached[at + 3 * r + q];
          put(c, a, k, false, t[a]);
          if (a != c) put(a, c, k, true, t[c]);
        }
      return true;
    }
    const Mat3& dmInv = b.rest_.dmInv[e];
    const Mat3 F = kernels::edgeMatrix(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3])) * dmInv;
    if (cached != nullptr) {
      // How far F moved since the element's last blocks (for the next matrix's choice of
      // whether to look), and whether to keep these: only where F has moved by at most
      // kLagStoreFactor times the tolerance since then (or where the element is new), so that
      // an element that keeps moving does not store 720 bytes every time for nothing.
      const bool comparable = cacheDescribes(e, t);
      const double moved = comparable ? (F - lagF_[e]).cwiseAbs().maxCoeff() : 0.0;
      const bool within = comparable && moved <= reuse;
      lagState_[e] = static_cast<std::uint8_t>((comparable ? kLagComparable : 0) | (within ? kLagWithin : 0));
      lagHasBlocks_[e] = !comparable || moved <= kLagStoreFactor * reuse ? 1 : 0;
      if (!lagHasBlocks_[e]) cached = nullptr;
      lagTets_[e] = t;
      lagVolume_[e] = b.rest_.volume[e];
      lagF_[e] = F;
    }
    if (corotational) {
      // Stiffness R K_e R^T: the St. Venant–Kirchhoff form with Fe = R and no geometric term.
      // Undamped, the combined form reads Fd = R too.
      const Mat3 R = kernels::polarRotation(F);
      fe_[e] = R;
      fd_[e] = damped ? F : R;
      guarded_[e] = damped ? 1 : 0;  // damped: separate elastic and damping parts
      sPlus_[e].setZero();
    } else {
      fd_[e] = F;
      guarded_[e] = F.determinant() < guardDet ? 1 : 0;
      fe_[e] = guarded_[e] ? clampedDeformation(F, g) : F;
      sPlus_[e] = kernels::tensilePart(
          kernels::elasticStress(kernels::greenStrain(fe_[e]), mat.lambda, mat.mu));
    }
    // Written out on plain arrays (column-major 3x3, m[q * 3 + r]) like apply() once was: the
    // Eigen expressions took about twice as long. Scaled by vol/2 up front.
    const Mat43 B = kernels::shapeGradients(dmInv);
    const double hv = 0.5 * b.rest_.volume[e];
    const bool separate = guarded_[e] && damped;
    // Combined (Fd = Fe): the damping coefficients join the elastic ones.
    const double cMu = hv * (separate ? h2mu : h2mu + hpsi), cLambda = hv * (separate ? h2lambda : h2lambda + hphi);
    const double* fe = fe_[e].data();
    const double* sp = sPlus_[e].data();
    double bc[4][3], ge[4][3], sb[4][3], feT[3][3];
    for (int c = 0; c < 4; ++c)
      for (int r = 0; r < 3; ++r) bc[c][r] = B(c, r);
    for (int c = 0; c < 4; ++c)
      for (int r = 0; r < 3; ++r) {
        ge[c][r] = fe[r] * bc[c][0] + fe[3 + r] * bc[c][1] + fe[6 + r] * bc[c][2];
        sb[c][r] = (hv * h2) * (sp[r] * bc[c][0] + sp[3 + r] * bc[c][1] + sp[6 + r] * bc[c][2]);
      }
    for (int r = 0; r < 3; ++r)
      for (int q = 0; q < 3; ++q) feT[r][q] = cMu * (fe[r] * fe[q] + fe[3 + r] * fe[3 + q] + fe[6 + r] * fe[6 + q]);
    double gd[4][3], fdT[3][3];
    const double dPsi = hv * hpsi, dPhi = hv * hphi;
    if (separate) {
      const double* fd = fd_[e].data();
      for (int c = 0; c < 4; ++c)
        for (int r = 0; r < 3; ++r) gd[c][r] = fd[r] * bc[c][0] + fd[3 + r] * bc[c][1] + fd[6 + r] * bc[c][2];
      for (int r = 0; r < 3; ++r)
        for (int q = 0; q < 3; ++q) fdT[r][q] = dPsi * (fd[r] * fd[q] + fd[3 + r] * fd[3 + q] + fd[6 + r] * fd[6 + q]);
    }
    for (int c = 0, at = 0; c < 4; ++c)
      for (int a = c; a < 4; ++a, at += 9) {
        const double bb = bc[a][0] * bc[c][0] + bc[a][1] * bc[c][1] + bc[a][2] * bc[c][2];
        const double geo = bc[a][0] * sb[c][0] + bc[a][1] * sb[c][1] + bc[a][2] * sb[c][2];
        double k[3][3];  // k[r][q]: the block of row corner c, column corner a
        for (int r = 0; r < 3; ++r)
          for (int q = 0; q < 3; ++q)
            k[r][q] = bb * feT[r][q] + cMu * ge[a][r] * ge[c][q] + cLambda * ge[c][r] * ge[a][q];
        k[0][0] += geo, k[1][1] += geo, k[2][2] += geo;
        if (separate)
          for (int r = 0; r < 3; ++r)
            for (int q = 0; q < 3; ++q) k[r][q] += bb * fdT[r][q] + dPsi * gd[a][r] * gd[c][q] + dPhi * gd[c][r] * gd[a][q];
        if (cached != nullptr)
          for (int r = 0; r < 3; ++r)
            for (int q = 0; q < 3; ++q) cached[at + 3 * r + q] = k[r][q];
        // Block (row c, column a) is k, block (a, c) its transpose; zero in a constrained column.
        put(c, a, k, false, t[a]);
        if (a != c) put(a, c, k, true, t[c]);
      }
    return false;
  };
  double* values = blockValues_.data();
  const std::int32_t* slot = pattern_.elementSlot.data();
  // The slot of element e's block (row corner a, column corner c) in the matrix.
  const auto slotOf = [&](std::size_t e, int a, int c) {
    return values + 9 * static_cast<std::size_t>(slot[16 * e + 4 * static_cast<std::size_t>(a) + static_cast<std::size_t>(c)]);
  };
  // Adds element e's row-corner-a blocks (4 x 9 doubles at row) into the matrix.
  const auto addRow = [&](std::size_t e, int a, const double* row) {
    for (int c = 0; c < 4; ++c) {
      double* v = slotOf(e, a, c);
      const double* r = row + 9 * c;
      for (int q = 0; q < 9; ++q) v[q] += r[q];
    }
  };
  // The elements [e0, e1) with each block added straight into its slot: every slot takes one
  // addition per element, in element order, as through a block array. Returns how many
  // elements put their kept blocks.
  const auto scatterRange = [&](std::size_t e0, std::size_t e1) {
    long count = 0;
    for (std::size_t e = e0; e < e1; ++e) {
      const Tet& t = b.rest_.tets[e];
      count += element(e, [&](int row, int column, const double (&k)[3][3], bool transposed, std::int32_t node) {
        // A constrained column's block stays zero: adding 0.0 to a sum that starts at +0.0
        // changes no bit, so the block is skipped. (Tested once here, not per entry: the
        // stores through m may alias the byte array, so the compiler reloads it each time.)
        if (!fixed[node] && dirty[t[static_cast<std::size_t>(row)]]) putBlock<true>(slotOf(e, row, column), k, transposed);
      });
    }
    return count;
  };
  const OwnerPlan* plan = ownerPlan(b, threads_);
  long reused = 0;
  if (plan == nullptr) {
    const std::int32_t* rowBegin = pattern_.rowBegin.data();
    for (std::size_t i = 0; i < static_cast<std::size_t>(n); ++i)
      if (dirty[i])
        std::fill(values + 9 * static_cast<std::size_t>(rowBegin[i]), values + 9 * static_cast<std::size_t>(rowBegin[i + 1]), 0.0);
    reused = scatterRange(0, ne);
  } else {
    // The owner split: each thread zeroes the rows of the nodes it owns, adds its elements'
    // rows there, and defers the rows of nodes an earlier thread owns; after one barrier the
    // owners add those in element order (parallel.h). Every block receives the same additions
    // in the same order as on one thread: bit-identical.
    reserveScratch(deferredRows_, 36 * plan->deferSlot.size());
    const std::int32_t* rowBegin = pattern_.rowBegin.data();
    auto scatter = [&](std::size_t uk) {
      for (std::size_t q = plan->ownedBegin[uk]; q < plan->ownedBegin[uk + 1]; ++q) {
        const auto i = static_cast<std::size_t>(plan->ownedNodes[q]);
        if (dirty[i])
          std::fill(values + 9 * static_cast<std::size_t>(rowBegin[i]), values + 9 * static_cast<std::size_t>(rowBegin[i + 1]), 0.0);
      }
      // Each block straight into its slot where this thread owns its row, else into the
      // row's deferred copy (a zero block in a constrained column: the gather adds it). Outside
      // the batches that defer rows (splitRanges) every row is this thread's.
      const auto deferring = [&](std::size_t e0, std::size_t e1) {
        long count = 0;
        for (std::size_t e = e0; e < e1; ++e) {
          const unsigned mask = plan->deferMask[e];
          const Tet& t = b.rest_.tets[e];
          count += element(e, [&](int row, int column, const double (&k)[3][3], bool transposed, std::int32_t node) {
            if (!dirty[t[static_cast<std::size_t>(row)]]) return;  // a kept row (its deferred copy unread)
            if (!(mask & (1u << row))) {
              if (!fixed[node]) putBlock<true>(slotOf(e, row, column), k, transposed);
              return;
            }
            double* d = deferredRows_.data() + 36 * static_cast<std::size_t>(plan->deferIndex[4 * e + static_cast<std::size_t>(row)]) +
                        9 * static_cast<std::size_t>(column);
            if (fixed[node]) {
              std::fill(d, d + 9, 0.0);
            } else {
              putBlock<false>(d, k, transposed);
            }
          });
        }
        return count;
      };
      return splitRanges(*plan, uk, scatterRange, deferring);
    };
    auto gather = [&](std::size_t uk) {
      for (std::size_t q = plan->deferBegin[uk]; q < plan->deferBegin[uk + 1]; ++q) {
        if (!dirty[static_cast<std::size_t>(plan->deferNode[q])]) continue;
        const auto sl = static_cast<std::size_t>(plan->deferSlot[q]);
        addRow(sl / 4, static_cast<int>(sl % 4), deferredRows_.data() + 36 * q);
      }
      return 0;
    };
    reused = ownerRegion(*plan, scatter, gather, true);
  }
  blocksReused_ += reused;
  blocksComputed_ += static_cast<long>(ne) - reused;
  if (bookkeeping) {
    long comparable = 0, within = 0;
    for (std::size_t e = 0; e < ne; ++e) {
      comparable += (lagState_[e] & kLagComparable) ? 1 : 0;
      within += (lagState_[e] & kLagWithin) ? 1 : 0;
    }
    // Moving: most elements could be compared, and under an eighth were within the tolerance
    // (the first matrix of a look at a moving body decides nothing).
    if (!(lagMoving_ && lagSkipped_ == kLagProbeEvery - 1)) {
      lagMoving_ = comparable * 8 >= static_cast<long>(ne) && within * 8 < static_cast<long>(ne);
      lagSkipped_ = 0;
    }
  }
  // The adapters' implicit springs (FemBody::externalJacobian): h^2 K + h C per block, zero
  // where a constrained node is involved. A block between nodes that share an element (every
  // block of a node or face contact) joins the assembled matrix; the others stay a list.
  const std::vector<ExternalJacobianBlock>& ext = b.externalJacobian_;
  extJ_.resize(ext.size());
  extLoose_.clear();
  savedRows_.clear();
  savedValues_.clear();
  savedBegin_.assign(1, 0);
  growResize(rowSaved_, static_cast<std::size_t>(n));  // all 0 between calls (cleared below)
  for (std::size_t k = 0; k < ext.size(); ++k) {
    const auto r = static_cast<std::size_t>(ext[k].row), c = static_cast<std::size_t>(ext[k].col);
    if (fixed_[r] || fixed_[c]) {
      extJ_[k].setZero();
      continue;
    }
    extJ_[k] = h2 * ext[k].stiffness + h * ext[k].damping;
    anyFixedOrGround_ = true;  // the rigid translation is no longer an eigenvector
    // (A node's own block is always in the pattern, so a loose block is off the diagonal.)
    const std::int32_t at = pattern_.find(ext[k].row, ext[k].col);
    if (at < 0) {
      extLoose_.push_back(static_cast<std::int32_t>(k));
      continue;
    }
    if (bookkeeping && !rowSaved_[r]) {  // its element-only sum, for the next prepare()
      rowSaved_[r] = 1;
      savedRows_.push_back(ext[k].row);
      const double* row = values + 9 * static_cast<std::size_t>(pattern_.rowBegin[r]);
      const double* rowEnd = values + 9 * static_cast<std::size_t>(pattern_.rowBegin[r + 1]);
      savedValues_.insert(savedValues_.end(), row, rowEnd);
      savedBegin_.push_back(savedValues_.size());
    }
    Eigen::Map<Mat3>(values + 9 * static_cast<std::size_t>(at)) += extJ_[k];
  }
  for (const std::int32_t r : savedRows_) rowSaved_[static_cast<std::size_t>(r)] = 0;
  // Per node, on the body's threads (each node's block the same operations either way): the
  // assembled diagonal block, then the ground spring on the nodes in contact, stiffness m k
  // and damping m c along the normal.
  const bool ground = ctx.ground != nullptr && ctx.ground->enabled;
  if (ground && !keepContacts) {
    std::fill(contact_.begin(), contact_.end(), 0);
    markContacts(*ctx.ground, b.nodes_.positions);
  }
  const double gk = ground ? ctx.ground->stiffness : 0.0;
  const double gc = ground ? 2.0 * ctx.ground->dampingRatio * std::sqrt(gk) : 0.0;
  const int parts = rowParts(b);
  rowRanges(parts, static_cast<std::size_t>(n), [&](std::size_t i0, std::size_t i1) {
    for (std::size_t s = i0; s < i1; ++s) {
      diag_[s] += Eigen::Map<const Mat3>(values + 9 * static_cast<std::size_t>(pattern_.diagSlot[s]));
      groundCoef_[s] = 0.0;
      if (!ground || !contact_[s]) continue;
      groundCoef_[s] = b.nodes_.mass[static_cast<Eigen::Index>(s)] * (h2 * gk + h * gc);
      diag_[s] += groundCoef_[s] * groundNormal_ * groundNormal_.transpose();
    }
  });
  if (ground && std::find(contact_.begin(), contact_.end(), 1) != contact_.end()) anyFixedOrGround_ = true;
  // The eliminated rigid bodies' part of the diagonal blocks: -U_i S^-1 U_i^T (the blocks
  // stay definite: they are diagonal blocks of the definite matrix).
  for (const ExternalRigidLink& link : b.externalRigid_) {
    if (!link.nodes.empty()) anyFixedOrGround_ = true;
    for (std::size_t j = 0; j < link.nodes.size(); ++j) {
      const auto i = static_cast<std::size_t>(link.nodes[j]);
      if (!fixed_[i]) diag_[i] -= link.u[j] * link.sInverse * link.u[j].transpose();
    }
  }
  rowRanges(parts, static_cast<std::size_t>(n), [&](std::size_t i0, std::size_t i1) {
    for (std::size_t i = i0; i < i1; ++i) diagInv_[i] = fixed_[i] ? Mat3::Zero() : Mat3(diag_[i].inverse());
  });
  // The coarse space costs an assembly and a factorisation; it is made only for a body whose
  // solves have needed it (see solve()), and kept for up to coarseReuse_ Newton iterations
  // while what it was built on, besides the matrix values, stays the same. A kept space is
  // still a symmetric definite preconditioner (Z and Z^T A Z of an earlier iterate): CG
  // meets the same tolerance, in a few more iterations.
  if (coarseWanted_) {
    const bool keep = coarseActive_ && !coarseStale_ && coarseUses_ < coarseReuse_ &&
                      coarseSignature(b) == coarseSig_;
    if (keep) {
      ++coarseUses_;
    } else {
      prepareCoarse(b);
    }
  } else {
    coarseActive_ = false;
  }
}

}  // namespace bf::detail
