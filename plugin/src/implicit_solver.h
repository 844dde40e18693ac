#pragma once
// Backward Euler for one FemBody (method.md section 8): Newton iterations on the velocities
// at the end of the substep, each solved by conjugate gradients preconditioned with the 3x3
// diagonal blocks of the Newton matrix plus a coarse correction on the rigid motions of
// aggregates of nodes (piecewise rigid motions), on the Newton matrix assembled in 3x3 blocks
// once per Newton iteration (block_sparse.h). The first solve of a substep starts from the
// previous substep's velocity change.
//
// Unknown: v1, with x1 = x0 + h v1. Residual r(v) = M (v - v0) - h f(x0 + h v, v). Newton:
//   (M + h C + h^2 K) dv = -r,
// with K the elastic tangent stiffness, C the damping matrix (d damping force / d velocity),
// both per element, plus the ground spring's stiffness and damping where a node is in
// contact. Gravity, the adapters' external forces and ground friction (from the start of the
// substep) enter the residual only. Every node a constraint drives has its velocity
// prescribed: its rows and columns are projected out of the system.
//
// Definiteness: the St. Venant–Kirchhoff tangent is
//   dP = dF S + F dS(dF),  dS = lambda tr(dE) I + 2 mu dE,  dE = F^T dF + dF^T F
// (P = F S the force-producing stress product, S the papers' stress). The material part
// dF : F dS = (1/2) dE : dS(dE) >= 0 always (lambda > -2/3 mu); only the geometric part
// dF : dF S is indefinite, where S has a compressive eigenvalue. Replacing S there by its
// tensile part S+ (kernels::tensilePart) makes every element matrix positive semi-definite
// at the cost of one closed-form 3x3 eigenvalue problem per element and Newton iteration;
// it is the exact tangent whenever no principal stress is compressive. The residual is
// always exact, so the converged solution is the same. Elements under the inversion guard
// use the tangent at F with its singular values clamped at the guard value.
// The damping force also depends on positions (through F); that part of the Jacobian is
// left out (it is not symmetric), which again only slows Newton, never changes its answer.

#include <algorithm>
#include <array>
#include <cstdint>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "bullet_fracture/fem_body.h"
#include "bullet_fracture/world_def.h"
#include "block_sparse.h"
#include "parallel.h"
#include "skyline_cholesky.h"

namespace bf::detail {

/// Rows [i0, i1) of the preconditioner's z = D^-1 r (+ Z y where y is not null: Z_i y =
/// y_t + y_r x d_i for node i's aggregate, nothing on a fixed node), for `nodes` nodes:
/// diagInv 3 x 3 per node, r and z 3 per node, coarseD 3 per node, aggregate per node, y 6 per
/// aggregate. With avx2 the AVX2 kernel where the CPU has it (false if it has not), the scalar
/// loop's operations lane by lane in its order: the same bits.
bool preconditionRows(bool avx2, const Mat3* diagInv, const double* r, const Vec3* coarseD,
                      const std::int32_t* aggregate, const std::uint8_t* fixed, const double* y, double* z,
                      std::size_t i0, std::size_t i1, std::size_t nodes);

/// Aggregates [g0, g1) of the preconditioner's restriction y = Z^T r: per aggregate g the sums
/// over its free nodes aggList[aggBegin[g] .. aggBegin[g + 1]) in that order of (r_i, d_i x r_i)
/// into y[6 g .. 6 g + 5]; r and coarseD 3 per node, `nodes` of each (read no further). With
/// avx2 the AVX2 kernel where the CPU has it (false if it has not), the scalar loop's
/// operations lane by lane: the same bits.
bool restrictRows(bool avx2, const double* r, const Vec3* coarseD, const std::int32_t* aggList,
                  const std::int32_t* aggBegin, double* y, std::size_t g0, std::size_t g1, std::size_t nodes);

/// Entries [i0, i1) of CG's updates: y += a x (axpy) and p = z + b p (xpby), each entry the
/// product then the sum, no fused multiply-add. With avx2 the AVX2 loop where the CPU has it
/// (false if it has not), the same operations four entries at a time: the same bits.
bool axpyRows(bool avx2, double a, const double* x, double* y, std::size_t i0, std::size_t i1);
bool xpbyRows(bool avx2, const double* z, double b, double* p, std::size_t i0, std::size_t i1);
/// sum = a . c over entries [i0, i1), in four lanes (lane j the entries i0 + 4 m + j, each
/// summed in order), then (lane 0 + lane 1) + (lane 2 + lane 3). With avx2 the AVX2 loop where
/// the CPU has it (false if it has not), the same operations: the same bits.
bool dotEntries(bool avx2, const double* a, const double* c, std::size_t i0, std::size_t i1, double& sum);

/// Workspace and algorithm of the implicit substep; owned by its FemBody, buffers reused
/// from substep to substep (they grow only when fracture adds nodes or elements).
class ImplicitSolver {
 public:
  /// Advances `b` by one backward-Euler substep h (seconds) from time t (seconds). Returns
  /// nothing; the caller runs the fracture pass.
  void step(FemBody& b, double t, double h, const IntegratorDef& settings, const ForceContext& ctx);

  // ---- Building blocks, public for tests ---------------------------------------------
  /// Caches the Newton matrix A = M + h C + h^2 K (+ ground) at the body's current positions
  /// and velocities: per-element F and S+, per-node ground terms, block-Jacobi inverse.
  /// Constrained nodes are those with `driven` set (may be empty: none). The ground spring
  /// acts on the nodes below the ground now, or with `keepContacts` on the contact set the
  /// substep has gathered so far.
  void prepare(const FemBody& b, double h, const ForceContext& ctx,
               const std::vector<std::uint8_t>& driven, bool keepContacts = false);
  /// out = A in for 3 x nNodes column-major arrays (A in kg: velocities in m/s give momenta
  /// in kg m/s): the projected Newton matrix times `in`, through the element blocks prepare()
  /// assembled (3x3 block CSR, rows on the body's threads). Rows and columns of constrained
  /// nodes act as the identity.
  void apply(const FemBody& b, const double* in, double* out) const;
  /// The same product matrix-free, element by element on one thread: the reference the
  /// assembled blocks are tested against.
  void applyMatrixFree(const FemBody& b, const double* in, double* out) const;
  /// Blocks of the assembled matrix (nonzero 3x3 blocks of the node pattern).
  std::size_t assembledBlocks() const { return pattern_.blocks(); }
  /// The cached 3x3 diagonal block of A at `node`, kg.
  Mat3 diagonalBlock(int node) const { return diag_[static_cast<std::size_t>(node)]; }
  /// out = P^-1 in: the block-Jacobi inverse plus the coarse correction on the piecewise
  /// rigid motions of the aggregates, Z (Z^T A Z)^-1 Z^T in (symmetric positive definite).
  void applyPreconditioner(const FemBody& b, const double* in, double* out) const;
  /// Solves A x = rhs by CG preconditioned with applyPreconditioner() until the residual's
  /// preconditioned norm is at most `tolerance` times that of rhs, at most `maxIterations`.
  /// x starts at zero, or with `warmStart` at the x given (m/s, 3 x nNodes; entries of
  /// constrained nodes are ignored), unless that guess is worse than zero. Returns the
  /// iterations taken; `converged` says whether the tolerance was met.
  int solve(const FemBody& b, const double* rhs, double* x, double tolerance, int maxIterations,
            bool& converged, double& relativeResidual, bool warmStart = false);
  /// CG iterations with block-Jacobi alone after which a solve switches the body to the
  /// two-level preconditioner (and keeps it for the later solves).
  static constexpr int kCoarseAfter = 40;
  /// Makes every following prepare() build the coarse space from the start (otherwise only
  /// once a solve has needed it).
  void forceCoarse() { coarseWanted_ = true; }
  /// Newton iterations one coarse space serves (IntegratorDef::coarseReuse; 1, the default
  /// here: prepare() rebuilds it every time).
  void setCoarseReuse(int uses) { coarseReuse_ = uses < 1 ? 1 : uses; }
  /// Largest change of an element's F (largest entry) for which prepare() puts the element's
  /// Newton blocks computed at an earlier F (IntegratorDef::stiffnessReuse); 0: every element
  /// every time.
  void setStiffnessReuse(double tolerance) { stiffnessReuse_ = tolerance > 0.0 ? tolerance : 0.0; }
  /// Rows of the block matrix the last prepare() kept from the one before (all their elements'
  /// blocks reused), for tests.
  std::size_t keptRows() const {
    return static_cast<std::size_t>(std::count(rowDirty_.begin(), rowDirty_.end(), std::uint8_t{0}));
  }
  /// Nodes per thread from which the solve's vector loops (the preconditioner, CG's updates)
  /// are split too (kVectorRowsPerThread by default; tests set 1 to run the split loops on
  /// small bodies). Any value gives the same bits.
  void setVectorRowsPerThread(std::size_t rows) { vectorRowsPerThread_ = rows < 1 ? 1 : rows; }
  /// Nodes per block of a large body's dot products (each block summed on its own, then the
  /// blocks in order: the same sums on any thread count).
  static constexpr std::size_t kDotBlockNodes = 64;
  /// Nodes from which a body's solve sums its dot products in blocks and runs each CG
  /// iteration in one parallel region on its threads (smaller bodies: Eigen's sums, the
  /// vector loops on one thread below kVectorRowsPerThread nodes a thread).
  static constexpr std::size_t kBlockedSolveNodes = 4096;
  /// Sets that node count (tests set a small one to run the blocked solve on small bodies).
  void setBlockedSolveNodes(std::size_t nodes) { blockedSolveNodes_ = nodes; }
  /// Whether a substep's first force evaluation may take the last end-state evaluation's forces
  /// (on by default; off only to test that it gives the same bits).
  void setEndStateReuse(bool on) { endReuse_ = on; }
  /// Coarse spaces built (assembled and factorised) so far.
  long coarseBuilds() const { return coarseBuilds_; }
  /// Tells the solver how many CG iterations the last solve took, so that a kept coarse space
  /// that has grown much worse than when it was built is rebuilt at the next prepare().
  void noteSolveIterations(int iterations);
  /// Renumbers the warm start (the last substep's velocity change) with the body's nodes when
  /// pieces leave it: map[i] is old node i's new number, -1 if it left, in the old order
  /// (map[i] <= i); `kept` is the new node count. Nodes numbered after the guess (appended by
  /// fracture since it was made) start the next solve from zero.
  void renumberNodes(const std::vector<std::int32_t>& map, Eigen::Index kept);
  /// Moves the reusable element blocks (setStiffnessReuse) with the body's elements when pieces
  /// are taken out: element e becomes elementMap[e] (-1: taken), `kept` remain, node v becomes
  /// nodeMap[v].
  void renumberElements(const std::vector<std::int32_t>& elementMap, std::size_t kept,
                        const std::vector<std::int32_t>& nodeMap);
  /// Whether the coarse correction is in use for the current Newton iteration.
  bool coarseActive() const { return coarseActive_; }
  /// Number of node aggregates of the coarse space (each carries up to 6 rigid motions).
  int aggregateCount() const { return aggregates_; }
  /// Dimension of the coarse space (6 per aggregate; columns of inactive motions are zero).
  Eigen::Index coarseDimension() const { return coarseDim_; }
  /// Column j of the coarse basis Z (3 x nNodes column-major into out, m/s per unit).
  void coarseColumn(Eigen::Index j, double* out) const;
  /// The assembled Galerkin matrix Z^T A Z of the last prepare(), kg (inactive motions carry
  /// an identity diagonal entry): dense (coarseDimension() square), its upper triangle the
  /// mirror of the lower one that is assembled and factorised. For tests.
  Eigen::MatrixXd coarseMatrix() const;

 private:
  void resize(Eigen::Index nodes, std::size_t elements);
  // Threads for the per-node loops (the block product, the Newton matrix's rows): the body's,
  // where its element loops run on them too, else 1.
  int rowParts(const FemBody& b) const;
  // Threads for the solve's vector loops (the preconditioner, CG's updates): rowParts() where
  // each gets vectorRowsPerThread_ nodes, else 1 (parallel.h, kVectorRowsPerThread).
  int vectorRowParts(const FemBody& b) const;
  std::size_t vectorRowsPerThread_ = kVectorRowsPerThread;
  // The blocked solve (kBlockedSolveNodes, implicit_cg.cpp): the node count from which it is
  // used; per block the partial sums of up to three dot products (CG's two; the start's three,
  // teamStart); per part its first block
  // (parts + 1 offsets, balanced by balanceTeam) and its seconds of work since the last balance.
  std::size_t blockedSolveNodes_ = kBlockedSolveNodes;
  std::vector<double> dotPartial_, dotPartial2_, dotPartial3_;
  std::vector<std::size_t> teamCut_, teamCutNew_;
  std::vector<OwnerPlan::PartClock> teamClock_;
  std::vector<double> teamSeconds_;  // balanceTeam's scratch
  // u . w over `nodes` nodes (3 entries each) in blocks, the blocks' partials on `parts` threads.
  double blockedDot(const double* u, const double* w, std::size_t nodes, int parts);
  // Makes or moves the cuts of `blocks` blocks into `parts` parts (by the measured speeds).
  void balanceTeam(int parts, std::size_t blocks);
  // What a blocked solve's parallel regions share (implicit_cg.cpp): the rows cut at block
  // boundaries, the product, the preconditioner pass and the partial sums.
  struct Team;
  // CG iterations [itFrom, itTo] of a blocked solve, each one parallel region: returns what
  // solve() returns if the solve ends within them, else -1 (rz carried over).
  int teamIterations(const FemBody& b, double* x, int itFrom, int itTo, double& rz, double stop, double tolerance,
                     bool& converged, double& relativeResidual);
  // A blocked solve's start in one parallel region, the same operations as solve()'s plain
  // start: r = rhs (zero in constrained rows), x zero or (warmStart) the guess there; z and
  // rz0 = r.z; with the guess, q = A x, x scaled by a = (r.x) / (x.q), r -= a q, z and rz
  // again, and back to the start from zero where that is not below rz0; p = z. Returns rz0
  // (x zero if it is not positive) and sets rz to the start's r.z.
  double teamStart(const FemBody& b, const double* rhs, double* x, bool warmStart, double& rz);
  // The body's owner split for `threads` if it is current, else null (parallel.h).
  static const OwnerPlan* ownerPlan(const FemBody& b, int threads);
  // out += (h^2 K + h C) in over the adapters' implicit springs (FemBody::externalJacobian):
  // every block, or only those not in the assembled blocks; and the eliminated rigid bodies.
  void applyExternal(const FemBody& b, const double* in, double* out, bool allBlocks) const;
  // f += U_i dV / h of the eliminated rigid bodies at node velocities v (FemBody::externalRigidLinks).
  void addRigidLinkForces(const FemBody& b, const Points& v, double h, Points& f) const;
  using Vec6 = Eigen::Matrix<double, 6, 1>;
  // f = the internal forces at the body's state (3 x nNodes), refreshing its element bounds
  // where it breaks; with `nodeBounds` also the fracture pass's node filter (FemBody::nodeBound_,
  // summed in the force loop's scatter where it is the serial or the owner-split loop).
  void internalForces(FemBody& b, const ForceContext& ctx, double* f, bool nodeBounds = false);
  // The element loop of internalForces() itself.
  void internalForcesLoop(FemBody& b, const ForceContext& ctx, double* f, bool nodeBounds);
  void addGroundNormal(const FemBody& b, const GroundDef& g, const Points& x, double* f);
  void prepareCoarse(const FemBody& b);
  // A hash of what a kept coarse space must match: node and element counts, topology
  // revision, constrained nodes (Z is zero on them), and the number of rigid bodies linked.
  // (A collision could only keep a poorer preconditioner, never change the tolerance met.)
  std::uint64_t coarseSignature(const FemBody& b) const;
  void buildAggregates(const FemBody& b);
  void markContacts(const GroundDef& g, const Points& x);
  // out = h^2 K in, the elastic part of the cached matrix alone (no projection of
  // constrained nodes: their prescribed velocities strain their neighbours).
  void elasticTimes(const FemBody& b, const double* in, double* out);

  double h_ = 0.0;
  int threads_ = 1;  // ForceContext::threads of the last prepare()
  // The element part h^2 K + h C of the Newton matrix, assembled by prepare(): the node
  // pattern (rebuilt when the topology changes) and 9 doubles per block, column-major.
  // Blocks in a constrained node's column are zero.
  BlockPattern pattern_;
  std::vector<double> blockValues_;
  // The owner split's deferred rows of the assembly: 4 blocks (36 doubles) per entry of the
  // plan's deferred list (OwnerPlan::deferIndex).
  std::vector<double> deferredRows_;
  // Per-element scratch of the threaded loops (parallel.h): products of elasticTimes().
  mutable std::vector<double> parts_;
  std::vector<Mat34, Eigen::aligned_allocator<Mat34>> elasticParts_;
  // Per element (Newton iterate): elastic F (clamped when guarded), damping F, S+.
  std::vector<Mat3> fe_, fd_, sPlus_;
  std::vector<std::uint8_t> guarded_;
  // Reuse of the element blocks (setStiffnessReuse): per element, its 10 blocks (row corner c
  // <= column corner a, 9 doubles each, k[r][q] at 3 r + q) of h^2 K + h C and the corners,
  // rest volume and F they were computed for (corners -1: none), and the step and material
  // they hold for (lagKey_: h, lambda, mu, phi, psi, guard, corotational, damped).
  static constexpr std::size_t kLagBlockDoubles = 90;
  double stiffnessReuse_ = 0.0;
  std::vector<double> lagBlocks_;
  std::vector<Mat3> lagF_;
  std::vector<double> lagVolume_;
  std::vector<Tet> lagTets_;
  std::array<double, 8> lagKey_{};
  long blocksComputed_ = 0, blocksReused_ = 0;
  // Per element: whether this prepare() puts its kept blocks. Per node: whether its row of
  // blockValues_ is zeroed and summed this time (otherwise kept, being what the sum would
  // give). The constrained nodes of the last prepare() (a changed constraint changes rows).
  // The rows adapter blocks were added to last time, with their element-only sums before
  // that (row k's values at [savedBegin_[k], savedBegin_[k + 1]) of savedValues_), and per
  // node whether its row is among them.
  std::vector<std::uint8_t> rowDirty_, lastFixed_, rowSaved_;
  // Per element: whether lagBlocks_ holds blocks for lagF_ (an element that moved more than
  // kLagStoreFactor times the tolerance since its last blocks keeps only its F), and this
  // prepare()'s findings (kLag* bits): its cache describes it, its F is within the tolerance
  // of lagF_, it puts its kept blocks. Whether the last look found the body moving (then
  // only every kLagProbeEvery-th matrix looks), and the matrices since that look.
  static constexpr std::uint8_t kLagComparable = 1, kLagWithin = 2, kLagReused = 4;
  static constexpr double kLagStoreFactor = 8.0;
  static constexpr int kLagProbeEvery = 8;
  std::vector<std::uint8_t> lagHasBlocks_, lagState_;
  bool lagMoving_ = false;
  int lagSkipped_ = 0;
  std::vector<std::int32_t> savedRows_;
  std::vector<double> savedValues_;
  std::vector<std::size_t> savedBegin_;
  // Per node.
  std::vector<Mat3> diag_, diagInv_;
  std::vector<std::pair<std::int32_t, Eigen::Matrix<double, 6, 6>>,
              Eigen::aligned_allocator<std::pair<std::int32_t, Eigen::Matrix<double, 6, 6>>>>
      linkAgg_;  // prepareCoarse's scratch: Z^T U of one rigid link per aggregate
  std::vector<Mat3> extJ_;  // h^2 K + h C per FemBody::externalJacobian block (0: constrained), kg
  // The external blocks outside the node pattern (nodes sharing no element), which apply()
  // adds from the list; the others are in blockValues_.
  std::vector<std::int32_t> extLoose_;
  std::vector<double> groundCoef_;  // m (h^2 k + h c) where the ground spring acts, else 0, kg
  std::vector<std::uint8_t> fixed_;  // 1: velocity prescribed, row and column projected out
  // 1: the ground spring acts on this node for the rest of the substep (it was below the
  // ground at some Newton iterate), as a two-sided spring so the set of equations is fixed.
  std::vector<std::uint8_t> contact_;
  Vec3 groundNormal_{0.0, 1.0, 0.0};
  bool anyFixedOrGround_ = false;
  // Two-level preconditioner. Nodes are grouped into aggregates: the connected parts of the
  // cells of a grid over the rest positions (rebuilt when the node or element count
  // changes, so a crack splits the cells it crosses); each aggregate contributes
  // its six rigid motions about its free nodes' centroid (rotations scaled by its radius),
  // zero on constrained nodes. Node i's block of Z is coarseZ_[i] (3 x 6) in the columns of
  // aggregate aggregate_[i]. The Galerkin matrix Z^T A Z is formed from the assembled blocks
  // (stored dense, 6 per aggregate) and Cholesky-factorised in its envelope (skyline_cholesky.h).
  using Mat36 = Eigen::Matrix<double, 3, 6>;
  using Mat66 = Eigen::Matrix<double, 6, 6>;
  std::vector<std::int32_t> aggregate_;
  std::vector<std::int32_t> aggRoot_, aggId_;  // scratch: buildAggregates' union-find, prepareCoarse's list fill
  // buildAggregates' scratch for the merge of lone nodes (part sizes, chosen neighbours) and
  // orderAggregates' (the aggregates' adjacency, the search's order, levels, trials).
  std::vector<std::int32_t> aggSize_, aggBest_, aggAdjBegin_, aggAdj_, aggOrder_, aggLevel_, aggTrial_;
  // Renumbers the aggregates in reverse Cuthill-McKee order (the coarse factor's envelope).
  void orderAggregates();
  int aggregates_ = 0;
  std::size_t aggNodes_ = 0, aggElements_ = 0;  // the counts the aggregates were built for
  std::vector<Mat36, Eigen::aligned_allocator<Mat36>> coarseZ_;
  std::vector<Vec3> coarseD_;  // per node: its scaled offset d in Z = [I | -[d]x] (zero: no rotations)
  std::vector<Vec3> aggCentre_;
  std::vector<Mat3> aggMoment_;
  std::vector<int> aggFree_;
  // Per aggregate its free nodes, ascending (aggListBegin_: aggregates + 1 offsets into
  // aggList_): the preconditioner's restriction sums each aggregate over them.
  std::vector<std::int32_t> aggListBegin_, aggList_;
  std::vector<double> aggScale_;
  std::vector<std::uint8_t> aggRotations_;
  Eigen::Index coarseDim_ = 0;  // 6 per aggregate
  // The Galerkin matrix is assembled in the factorisation's own rows (its lower triangle, each
  // aggregate's rows from the lowest aggregate it couples with: aggLow_), not in a dense
  // matrix of a few MB that every prepare() would clear and scan.
  std::vector<std::int32_t> aggLow_;
  std::vector<std::size_t> coarseFirst_;  // per coarse row: 6 aggLow_ of its aggregate
  SkylineCholesky coarseChol_;
  mutable Eigen::VectorXd coarseY_;
  bool coarseActive_ = false;
  // Whether prepare() makes the coarse space: set (for good) by the first solve that has not
  // converged after kCoarseAfter block-Jacobi iterations, or by forceCoarse().
  bool coarseWanted_ = false;
  // Reuse of the coarse space (IntegratorDef::coarseReuse): uses so far of the current one,
  // the most allowed, the signature it was built for, the iterations of its first solve, and
  // whether a later solve took so many more that it is to be rebuilt.
  int coarseUses_ = 0, coarseReuse_ = 1, coarseFirstIterations_ = -1;
  std::uint64_t coarseSig_ = 0;
  bool coarseStale_ = false;
  long coarseBuilds_ = 0;
  // The velocity change of the previous substep's first solve: the next one starts there.
  Points dvPrev_;
  bool havePrev_ = false;
  // The internal forces of the last end-state evaluation (internalForces with nodeBounds, which
  // a breakable body runs after its Newton iterations) and the state they were computed at:
  // the next substep's first evaluation is at that same state unless something moved a node
  // or changed the body in between, and then takes them instead of running the element loop
  // again. The same inputs give the same bits, and so do these (tested). endKey_ is what a
  // kept result must match besides the positions and velocities (EndKey); the force
  // evaluations count is in it, so any other element loop in between (which writes the
  // element bounds) voids it.
  struct EndKey {
    Eigen::Index nodes = -1;
    std::size_t elements = 0;
    std::uint64_t revision = 0;
    long evaluations = -1, plasticFlows = 0;
    double lambda = 0.0, mu = 0.0, phi = 0.0, psi = 0.0, guard = 0.0;
    int model = 0;
    bool damped = false, fracture = false;
    bool operator==(const EndKey& o) const;
  };
  EndKey endKeyOf(const FemBody& b, const ForceContext& ctx) const;
  EndKey endKey_;
  Points endX_, endV_, endF_;
  int endGuarded_ = 0;
  bool endReuse_ = true;
  // Vectors of 3 x nNodes.
  Points x0_, v0_, friction_, force_, rhs_, dv_, r_, z_, p_, q_;
};

}  // namespace bf::detail
