#pragma once
/// \file fem_body.h
/// A deformable body of linear tetrahedra (O'Brien & Hodgins 1999, deformation only). It owns
/// rest data (topology, Dm^-1, rest volume, material) apart from runtime state (positions,
/// velocities, forces), each as its own array, and steps them with an explicit scheme.

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "bullet_fracture/body_def.h"
#include "bullet_fracture/material.h"
#include "bullet_fracture/page_populate.h"
#include "bullet_fracture/tet_mesh.h"
#include "bullet_fracture/types.h"
#include "bullet_fracture/world_def.h"

namespace bf {

/// Per-element rest data: computed when the body is made, rebuilt only where remeshing changes
/// elements.
struct ElementRest {
  std::vector<Tet> tets;           ///< corner node indices (nTets)
  std::vector<Mat3> dmInv;         ///< Dm^-1 = rows 1..3 of B, 1/m (nTets)
  std::vector<double> volume;      ///< rest volume, m^3 (nTets)
  std::vector<double> minAltitude; ///< smallest rest altitude, metres (nTets)
  std::vector<std::array<double, 4>> gradNorm;  ///< |B_k| of each corner, 1/m (nTets)
  /// Bit k set: the face opposite corner k lies on the original (uncracked) surface (nTets).
  std::vector<std::uint8_t> originalFaces;
};

/// What one fracture pass changed, so output, contact and adapters can update incrementally.
/// Element indices stay valid: a split element keeps its index for one of its parts, the
/// others are appended; nodes are only appended.
struct MeshChange {
  std::vector<std::int32_t> newNodes;         ///< nodes created (sorted)
  std::vector<std::int32_t> changedNodes;     ///< existing nodes whose mass or elements changed (sorted)
  std::vector<std::int32_t> newElements;      ///< elements appended (sorted)
  std::vector<std::int32_t> changedElements;  ///< existing elements whose corners changed (sorted)
  int splits = 0;                             ///< node splits (fracture events) in the pass
  /// True if nothing changed.
  bool empty() const { return splits == 0 && newElements.empty() && changedElements.empty(); }
};

/// Running totals of a body's fracture.
struct FractureStats {
  long events = 0;          ///< node splits (each is one crack advance)
  long elementsSplit = 0;   ///< element bisections made to cut elements along crack planes
  long rejected = 0;        ///< splits not made because they would create a poor element
  long passes = 0;          ///< fracture passes run (substeps that checked for fracture)
  long candidates = 0;      ///< nodes whose separation tensor the passes evaluated
  /// Wall-clock time spent in the passes, seconds (World::lastProfile; 0 for a body that
  /// cannot break, which runs none).
  double seconds = 0.0;
};

/// One connected piece of a body (a shard once it has broken off).
struct PieceInfo {
  int tets = 0;                  ///< element count
  double mass = 0.0;             ///< kg
  Vec3 centroid{0.0, 0.0, 0.0};  ///< centre of mass, metres
  Vec3 velocity{0.0, 0.0, 0.0};  ///< momentum / mass, m/s
  /// Centre of mass in the rest (material) configuration, metres, body frame: where in the
  /// original object the piece came from.
  Vec3 restCentroid{0.0, 0.0, 0.0};
};

/// A piece taken out of a body by FemBody::extractPiece(), with everything needed to go on as
/// a rigid body or a body of its own. Node arrays are in the piece's own numbering.
struct ExtractedPiece {
  std::vector<Tet> tets;          ///< elements, corners in the piece's numbering (nTets)
  Points restPositions;           ///< rest positions, metres (3 x nNodes)
  Points positions;               ///< world positions, metres (3 x nNodes)
  Points velocities;              ///< velocities, m/s (3 x nNodes)
  Eigen::VectorXd mass;           ///< lumped node masses, kg (nNodes)
  std::vector<Tri> surface;       ///< boundary triangles, outward winding
  std::vector<std::uint8_t> surfaceIsCrack;  ///< per surface triangle: 1 on a crack face
  double density = 0.0;           ///< kg/m^3
  /// Plastic strain per element (nTets), empty for a brittle body.
  std::vector<Mat3> plasticStrain;
  /// Old node index -> new index in the body, -1 for nodes that left (old nNodes).
  std::vector<std::int32_t> nodeMap;
  /// Old element index -> new index in the body, -1 for elements that left (old nTets).
  std::vector<std::int32_t> elementMap;
};

/// Several pieces taken out of a body at once by FemBody::extractPieces().
struct ExtractedPieces {
  /// One per requested piece, in the order asked for; their nodeMap and elementMap are empty
  /// (the maps below cover the whole extraction).
  std::vector<ExtractedPiece> pieces;
  /// Old node index -> new index in the body, -1 for nodes that left (old nNodes).
  std::vector<std::int32_t> nodeMap;
  /// Old element index -> new index in the body, -1 for elements that left (old nTets).
  std::vector<std::int32_t> elementMap;
};

/// Running totals of a body's implicit (backward Euler) substeps.
/// One block of the linear dependence of the external forces on the state at the end of an
/// implicit substep (an adapter's penalty contact taken implicitly): the force on node `row`
/// changes by -stiffness (x1 - x0) - damping (v1 - v0) of node `col`, x0, v0 the positions
/// (m) and velocities (m/s) at the start of the substep, x1, v1 at its end.
struct ExternalJacobianBlock {
  std::int32_t row = 0;           ///< node the force acts on
  std::int32_t col = 0;           ///< node whose motion changes it
  Mat3 stiffness = Mat3::Zero();  ///< N/m
  Mat3 damping = Mat3::Zero();    ///< N s/m
};

/// A rigid body whose velocity change over an implicit substep is eliminated from the
/// backward-Euler system (an adapter's rigid body in stiff penalty contact: it and the body
/// are then integrated together instead of one after the other). Its change of velocity
/// dV = (dv, dw) (m/s, rad/s) over the substep is dV = sInverse U^T v1 + dv0, U the 3 x 6
/// blocks `u` of the listed nodes (kg, kg m), v1 the nodes' end velocities; node i's
/// external force gains U_i dV / h. The Newton matrix gains -U sInverse U^T, so sInverse must
/// make the whole system definite (it does when it is the Schur complement of the rigid
/// body's mass plus its contact springs, as written by the adapter).
struct ExternalRigidLink {
  Eigen::Matrix<double, 6, 6> sInverse = Eigen::Matrix<double, 6, 6>::Zero();  ///< 1/kg, 1/(kg m^2)
  Eigen::Matrix<double, 6, 1> dv0 = Eigen::Matrix<double, 6, 1>::Zero();        ///< m/s, rad/s
  std::vector<std::int32_t> nodes;                                              ///< rows of U
  std::vector<Eigen::Matrix<double, 3, 6>> u;  ///< U's block per listed node, kg (linear), kg m (angular)

  /// The rigid body's velocity change over the substep for node velocities v (m/s, 3 x
  /// nNodes): dV = S^-1 U^T v + dv0 (m/s, rad/s).
  Eigen::Matrix<double, 6, 1> velocityChange(const Points& v) const {
    Eigen::Matrix<double, 6, 1> t = Eigen::Matrix<double, 6, 1>::Zero();
    for (std::size_t j = 0; j < nodes.size(); ++j) t.noalias() += u[j].transpose() * v.col(nodes[j]);
    return sInverse * t + dv0;
  }
};

class FemBody;

/// An adapter's one-sided implicit contacts (springs that may push but never pull): the
/// implicit substep asks it, after solving, whether its end state is acceptable.
class ExternalEndCheck {
 public:
  virtual ~ExternalEndCheck() = default;
  /// `body` holds the substep's end state (positions, m; velocities, m/s). Return true after
  /// rewriting externalForces(), externalJacobian() and externalRigidLinks() of `body` (e.g.
  /// without the springs that would pull): the substep is then solved again from its start
  /// state. Return false to accept the end state. `round` counts the solves so far (1 after
  /// the first); the substep accepts whatever round kMaxRounds ends with.
  virtual bool rewriteAfterSolve(FemBody& body, int round) = 0;
  /// Solves per substep at most: the adapter's last rewrite should leave nothing to drop.
  static constexpr int kMaxRounds = 4;
};

struct ImplicitStats {
  long substeps = 0;           ///< implicit substeps taken
  long newtonIterations = 0;   ///< Newton iterations (one linear solve each)
  long cgIterations = 0;       ///< conjugate-gradient iterations over all solves
  long cgUnconverged = 0;      ///< solves that stopped at cg_max_iterations before the tolerance
  long coarseBuilds = 0;       ///< coarse spaces of the preconditioner assembled and factorised
  long elementBlocks = 0;        ///< elements whose Newton-matrix blocks were computed
  long elementBlocksReused = 0;  ///< elements whose earlier blocks were put again (IntegratorDef::stiffnessReuse)
  /// Element force loops not run: a substep began at the state the last one's end-state force
  /// loop (a breakable body's) saw, untouched since, and took its forces.
  long forceLoopsReused = 0;
  int lastCgIterations = 0;    ///< CG iterations of the last solve
  double lastRelativeResidual = 0.0;  ///< preconditioned relative residual the last solve reached
  /// Wall-clock seconds making the Newton matrices and right-hand sides (element blocks, the
  /// coarse space's set-up when the matrix asks for it).
  double assemblySeconds = 0.0;
  /// Wall-clock seconds in the conjugate-gradient solves (with a coarse set-up one of them starts).
  double solveSeconds = 0.0;
};

namespace detail {
class Remesher;
struct ForceLoopInput;
struct ForceLoopThreads;
struct OwnerPlan;
class ImplicitSolver;
class FemContact;
struct BoundaryFaceScratch;
}

/// Per-node state. Rest positions and masses are rest data; the rest changes every substep.
struct NodeState {
  Points restPositions;     ///< material (rest) positions, metres (3 x nNodes)
  Points positions;         ///< world positions, metres (3 x nNodes)
  Points velocities;        ///< velocities, m/s (3 x nNodes)
  Points forces;            ///< total force of the last evaluation, newtons (3 x nNodes)
  Eigen::VectorXd mass;     ///< lumped mass sum(rho vol / 4), kg (nNodes)
  Eigen::VectorXd invMass;  ///< 1 / mass, 1/kg (nNodes)
};

/// Environment of one force evaluation.
struct ForceContext {
  Vec3 gravity{0.0, 0.0, 0.0};    ///< m/s^2
  const GroundDef* ground = nullptr;  ///< ground or nullptr
  double dt = 0.0;                ///< substep, seconds (caps friction so it cannot reverse motion)
  double guardSingularValue = 0.6;  ///< inversion guard threshold (WorldDef)
  int threads = 1;                ///< threads for the element loops (WorldDef::threads), >= 1
};

/// Per-element output fields (for VTU).
struct ElementFields {
  Points principalStress;               ///< principal stresses, ascending, Pa (3 x nTets)
  Eigen::VectorXd energyDensity;        ///< elastic energy per rest volume, J/m^3 (nTets)
  Eigen::VectorXd quality;              ///< current kernels::tetQuality (nTets)
  /// Frobenius norm of the plastic strain, dimensionless (nTets; empty for a non-plastic body).
  Eigen::VectorXd plasticStrain;
};

/// A deformable tetrahedral body.
class FemBody {
 public:
  /// Makes a body from a mesh in its own frame (checked and oriented with prepareMesh(); throws
  /// bf::Error naming `source`) and a validated BodyDef. Rest positions are the mesh nodes; world
  /// positions are rotation * rest + position.
  FemBody(TetMesh mesh, const BodyDef& def, const std::string& source = "mesh");
  /// Movable (the implicit solver's workspace moves with it), not copyable.
  FemBody(FemBody&&) noexcept;
  /// Move assignment.
  FemBody& operator=(FemBody&&) noexcept;
  /// Destructor (out of line: the solver's workspace type is private to the library).
  ~FemBody();

  /// Label from the BodyDef.
  const std::string& name() const { return name_; }
  /// Material constants.
  const Material& material() const { return material_; }
  /// Node count.
  int nodeCount() const { return static_cast<int>(nodes_.positions.cols()); }
  /// Element count.
  int elementCount() const { return static_cast<int>(rest_.tets.size()); }
  /// Tets reoriented when the mesh was prepared.
  int reorientedOnLoad() const { return reoriented_; }

  /// Rest data (read-only).
  const ElementRest& rest() const { return rest_; }
  /// Node state (read-only).
  const NodeState& nodes() const { return nodes_; }
  /// World positions, metres (3 x nNodes); writable for tests and adapters (wakes the body).
  Points& positions() {
    wake();
    return nodes_.positions;
  }
  /// Velocities, m/s (3 x nNodes); writable for tests and adapters (wakes the body).
  Points& velocities() {
    wake();
    return nodes_.velocities;
  }

  /// Evaluates internal (elastic + damping), gravity, ground and external forces into
  /// nodes().forces, on ctx.threads threads (bit-identical for any count).
  void computeForces(const ForceContext& ctx);
  /// Running count of internal-force evaluations (explicit force loops and the implicit
  /// solver's residuals): what a step cost, and zero for the steps a sleeping body skips.
  long forceEvaluations() const { return forceEvaluations_; }

  /// Whether the body sleeps (see SleepDef): World::step skips it (no force loop, no fracture
  /// pass; its state stays bit-identical) until it wakes.
  bool isSleeping() const { return sleeping_; }
  /// Wakes the body (and restarts its sleep timer). World::step also wakes a sleeping body
  /// whose externalForces() have been written non-zero, or a constraint of which starts or
  /// ends; World::setGravity wakes every body; writing positions(), velocities() or
  /// plasticStrain(), splitNode() and extractPiece() wake it too. Cheap; for adapters (FEM-FEM
  /// contact, the Bullet bridge) that touch a body.
  void wake();
  /// Puts the body to sleep now (tests and tools; World::step does it by SleepDef), whatever
  /// SleepDef says; forces written into externalForces() before this do not wake it.
  void sleep();
  /// Sleep settings.
  const SleepDef& sleepDef() const { return sleepDef_; }
  /// Simulated time the body has spent at rest (SleepDef) so far, seconds.
  double restingTime() const { return restingTime_; }
  /// After an awake substep of h seconds ending at time t: advances the resting time while
  /// every node is slower than SleepDef::speed or the nodes' mass-weighted rms speed is under
  /// SleepDef::rmsSpeed (and no driven constraint moves it), and puts
  /// the body to sleep once it reaches SleepDef::time. Returns whether it now sleeps. World::step
  /// calls it; it costs one pass over the velocities.
  bool updateSleep(double t, double h);
  /// Whether a sleeping body must wake before a substep at time t (seconds): its external
  /// forces were written non-zero, or a constraint is active at t that was not when it fell
  /// asleep (or the reverse). World::step calls it for sleeping bodies.
  bool wakeRequested(double t);
  /// Whether the damping term is evaluated (BodyDef::damping and a material with phi or psi
  /// non-zero).
  bool isDamped() const { return damped_; }
  /// Forces applied from outside the body (an adapter's contacts), newtons (3 x nNodes): added
  /// to every force evaluation until changed. The first call allocates it (zero); later calls
  /// grow it with zero columns for nodes fracture has added. Write it before a substep, not
  /// during one. A sleeping body whose buffer holds a non-zero force after this call wakes
  /// at the next substep (zeros keep it asleep).
  Points& externalForces();
  /// Whether externalForces() has been used (a body that never had one pays nothing).
  bool hasExternalForces() const { return externalActive_; }
  /// Sets every external force to zero (keeps the buffer).
  void clearExternalForces();
  /// Implicit integrator only (the explicit one ignores it): blocks of the Jacobian of
  /// externalForces() with respect to the end state of the substep, so that an adapter's
  /// penalty springs are integrated by backward Euler with the body instead of explicitly.
  /// The substep takes node i's external force at its end as externalForces().col(i) minus
  /// the sum over the blocks with row i of stiffness (x1 - x0) + damping (v1 - v0) of node
  /// col, and its Newton matrix gains h^2 stiffness + h damping. The blocks must make a
  /// symmetric positive semi-definite matrix (write (i, j) and (j, i) alike); several blocks
  /// for one pair add. Rows or columns of nodes a constraint drives are ignored. The adapter
  /// writes them before a substep and clears them; they refer to the node numbering of that
  /// substep.
  std::vector<ExternalJacobianBlock>& externalJacobian() { return externalJacobian_; }
  const std::vector<ExternalJacobianBlock>& externalJacobian() const { return externalJacobian_; }
  /// Implicit integrator only: rigid bodies coupled through the external springs, eliminated
  /// from the substep's system (see ExternalRigidLink). Written and cleared by the adapter,
  /// like externalJacobian(); an entry with no nodes is inert.
  std::vector<ExternalRigidLink>& externalRigidLinks() { return externalRigid_; }
  const std::vector<ExternalRigidLink>& externalRigidLinkList() const { return externalRigid_; }
  /// Implicit integrator only: the adapter asked after each solve of a substep whether to
  /// solve it again (see ExternalEndCheck); null: none. Not owned; set by the adapter before
  /// a substep and cleared after it.
  void setExternalEndCheck(ExternalEndCheck* check) { externalCheck_ = check; }
  /// Advances by one substep dt (seconds) at time t (seconds) with the given scheme, then runs
  /// the fracture pass if the body can break. Returns true if the mesh changed (the stable
  /// step may then be shorter).
  bool substep(double t, double dt, ExplicitScheme scheme, const ForceContext& ctx);

  /// Whether this body flows plastically (its material has a finite elastic limit). A body that
  /// does not keeps no plastic state and runs no plastic update at all.
  bool isPlastic() const { return plastic_; }
  /// Plastic strain eps_p of each element, rest space, dimensionless (papers' Green strain,
  /// no 1/2; nTets entries, symmetric and trace-free; empty for a non-plastic body). Elements
  /// made by splitting inherit their parent's.
  const std::vector<Mat3>& plasticStrain() const { return plasticStrain_; }
  /// Writable plastic strain, for tests and tools (each entry must stay symmetric, and
  /// I + eps_p positive definite); empty for a non-plastic body.
  std::vector<Mat3>& plasticStrain() {
    wake();
    return plasticStrain_;
  }
  /// The plastic update of method.md section 5 (O'Brien, Bargteil & Hodgins 2002; see
  /// bullet_fracture/plasticity.h) of every element at the current positions, for a substep
  /// of `dt` seconds (it sets the flow fraction when the material has a finite creep rate).
  /// substep() calls it after moving the nodes. Returns the number of elements that flowed;
  /// does nothing on a non-plastic body.
  int updatePlasticity(double dt);
  /// Largest Frobenius norm of the plastic strain over the elements, dimensionless (0 for a
  /// non-plastic body).
  double maxPlasticStrain() const;
  /// Running count of element updates in which the element flowed plastically.
  long plasticFlows() const { return plasticFlows_; }
  /// Advances by one backward-Euler substep h (seconds) from time t (seconds): Newton
  /// iterations with block-Jacobi preconditioned CG as `settings` say (newtonIterations,
  /// cgTolerance, cgMaxIterations), constraints active at t prescribing their nodes' velocities,
  /// gravity and the ground spring implicit, friction and externalForces() explicit. Then
  /// runs the fracture pass if the body can break; returns true if the mesh changed. The
  /// first call allocates the solver's buffers; later calls reuse them.
  bool implicitStep(double t, double h, const IntegratorDef& settings, const ForceContext& ctx);
  /// Running totals of implicitStep().
  const ImplicitStats& implicitStats() const { return implicitStats_; }

  /// Whether this body runs a fracture pass (breakable material and fracture enabled).
  bool canFracture() const { return fractureActive_; }
  /// Fracture settings.
  const FractureDef& fractureDef() const { return fractureDef_; }
  /// The fracture pass (method.md sections 3-4) at the current state: separation tensors at
  /// candidate nodes, splits where the largest eigenvalue exceeds the toughness, crack-tip
  /// re-evaluation, then rest data, masses, stability bound and pieces updated for what
  /// changed. Returns the number of splits. Does nothing on an unbreakable body.
  int fracturePass();
  /// Separation tensor of a node at the current state (symmetric 3x3, newtons).
  Mat3 separationTensor(int node) const;
  /// Splits `node` along the plane through it with world-space unit normal `normal`, cutting
  /// the elements the plane passes through (the building block of fracturePass, public for
  /// tools and tests). Returns false, changing nothing, if the plane separates nothing or the
  /// split would create an element below the quality floor. Updates everything a fracture
  /// pass updates; lastChange() reports this split alone.
  bool splitNode(int node, const Vec3& normal);
  /// What the last fracture pass (or splitNode call) changed.
  const MeshChange& lastChange() const { return change_; }
  /// Running fracture totals.
  const FractureStats& fractureStats() const { return stats_; }
  /// Number of connected pieces.
  int pieceCount() const { return pieceCount_; }
  /// Piece of each element (nTets), 0 .. pieceCount()-1.
  const std::vector<std::int32_t>& pieceOf() const { return pieceOf_; }
  /// Mass, centroid, velocity and size of every piece, in piece order.
  std::vector<PieceInfo> pieces() const;
  /// Elastic energy of every piece, joules, in piece order.
  std::vector<double> pieceElasticEnergies() const;
  /// Removes piece `piece` (0 .. pieceCount()-1) from the body and returns it. The remaining
  /// nodes and elements are renumbered in their old order (the maps in the result say how),
  /// pieces are relabelled, and everything derived is updated. Throws bf::Error for a piece
  /// out of range or the only piece (a body cannot be emptied).
  ExtractedPiece extractPiece(int piece);
  /// Removes every listed piece (each 0 .. pieceCount()-1, none twice) in
  /// one pass over the body, O(body) once instead of once per piece. Each listed piece leaves
  /// whole, as pieceOf() labels it; the pieces that stay are then numbered from scratch, as
  /// in a body made from the remaining mesh. For pieces that are each connected, the pieces and the remaining body
  /// are the same as extracting them one by one with extractPiece(). An empty list changes
  /// nothing (identity maps). Listing every piece leaves an empty body (no nodes, elements
  /// or pieces), which steps as nothing: how an adapter hands a body's last piece on. Throws
  /// bf::Error for a piece out of range or one listed twice.
  ExtractedPieces extractPieces(const std::vector<int>& pieces);

  /// Largest stable explicit substep without a safety factor, seconds: the smaller of the
  /// central-difference limit of the highest mode (bounded from above by Gershgorin's theorem
  /// on the rest stiffness and damping over the lumped masses) and the ground spring's limit.
  /// A plastic body's squared frequency bound is raised by the factor 1 + 2 maxPlastic: its
  /// stress-free state is stretched by up to 1 + sqrt(2/3) maxPlastic in F^T F, with residual
  /// stresses of the same relative order. An empty body's is the ground's alone (infinite
  /// without one).
  double stableTimeStep(const GroundDef* ground) const;

  /// Total mass, kg.
  double totalMass() const;
  /// Centre of mass, metres (zero for an empty body).
  Vec3 centerOfMass() const;
  /// Linear momentum, kg m/s.
  Vec3 linearMomentum() const;
  /// Angular momentum about the world origin, kg m^2/s.
  Vec3 angularMomentum() const;
  /// Kinetic energy, joules.
  double kineticEnergy() const;
  /// Elastic (strain) energy, joules.
  double elasticEnergy() const;
  /// Gravitational potential energy -m g.x, joules.
  double potentialEnergy(const Vec3& gravity) const;
  /// Smallest current tet quality (kernels::tetQuality) over all elements.
  double minQuality() const;
  /// Elements with det F <= 0 now.
  int invertedCount() const;
  /// Elements the inversion guard handled in the last force evaluation.
  int guardedLastEvaluation() const { return guarded_; }
  /// Per-element stresses, energy density and quality at the current state.
  ElementFields elementFields() const;
  /// Boundary triangles of the current topology (outward winding), crack faces included.
  const std::vector<Tri>& surface() const;
  /// Per surface() triangle: 1 if it is a crack face (made by fracture), 0 if it lies on the
  /// original surface.
  const std::vector<std::uint8_t>& surfaceIsCrack() const;
  /// Element owning each surface() triangle.
  const std::vector<std::int32_t>& surfaceElement() const;
  /// Counts changes of the topology (fracture passes or splits that changed the mesh, piece
  /// extraction): equal values mean the same elements and nodes, so derived per-element data
  /// (an adapter's broadphase, say) is still valid.
  std::uint64_t topologyRevision() const { return topologyRevision_; }
  /// Whether contact between this body's own pieces is on (BodyDef::selfContact).
  bool selfContact() const { return selfContact_; }

 private:
  struct Constraint {
    NodeConstraintDef def;
    std::vector<std::int32_t> nodes;  // sorted node indices inside the region at creation
  };

  friend class detail::Remesher;
  friend class detail::ImplicitSolver;
  friend class detail::FemContact;

  void computeStabilityBounds();
  double gershgorinRow(std::int32_t node) const;
  void refreshStabilityBound();
  void applyConstraints(double t);
  void rebuildSurface() const;
  void relabelPieces(const std::vector<std::int32_t>& seeds);
  void reserveForFracture(std::size_t elements);
  void labelPiecesFromScratch();
  // Piece numbers of components given each one's last element (-1: no component): in order of
  // last element from 1, the one with the very last element 0, as relabelPieces() numbers.
  static std::vector<std::int32_t> numberByLastElement(const std::vector<std::int32_t>& last);
  void finishChange();
  bool evaluateNode(std::int32_t node, Vec3& normal, double& excess) const;
  Mat3 separationAt(std::int32_t node, bool cached) const;
  bool splitResolvingPinches(detail::Remesher& remesher, std::int32_t node, const Vec3& normal,
                             std::vector<std::int32_t>& front);
  void elementForceParts(std::int32_t e, Mat3& hTotal, Mat3& hTensile) const;
  double elementElasticEnergy(std::size_t e) const;
  template <bool Plastic>
  int accumulate(const detail::ForceLoopInput& in, double* f, const detail::ForceLoopThreads& th) const;
  // computeForces, then optionally the kick v += kickDt M^-1 f and the drift x += driftDt v,
  // on threads in one parallel region (each node finished by the thread that owns it).
  enum class NodeUpdate { None, Kick, KickDrift };
  void forcesAndUpdate(const ForceContext& ctx, NodeUpdate update, double kickDt, double driftDt);
  // The owner split of the element loops on `threads` threads (parallel.h), rebuilt after a
  // topology change.
  const detail::OwnerPlan& ownerPlanFor(int threads);
  template <bool Plastic, class NodeTail>
  int accumulateOwned(const detail::ForceLoopInput& in, double* f, NodeTail&& nodeTail) const;

  std::string name_;
  Material material_;
  int reoriented_ = 0;
  ElementRest rest_;
  NodeState nodes_;
  std::vector<Constraint> constraints_;
  std::vector<std::uint8_t> driven_;  // per node: 1 while a constraint prescribes its velocity
  std::vector<std::vector<std::int32_t>> incident_;  // node -> elements, sorted
  Eigen::VectorXd gershgorin_;       // per node: largest Gershgorin row sum, 1/s^2
  double omegaMaxSq_ = 0.0;          // bound on the largest squared angular frequency, 1/s^2
  double dampingRatioAtMax_ = 0.0;   // damping ratio of that mode
  bool damped_ = false;
  bool forcesValid_ = false;  // Verlet reuses the force of the previous substep
  bool externalActive_ = false;
  bool externalWritten_ = false;  // externalForces() handed out since the last wake check
  Points external_;  // adapters' forces, newtons (3 x nNodes once active)
  std::vector<ExternalJacobianBlock> externalJacobian_;  // implicit only, see externalJacobian()
  std::vector<ExternalRigidLink> externalRigid_;         // implicit only, see externalRigidLinks()
  ExternalEndCheck* externalCheck_ = nullptr;             // implicit only, see setExternalEndCheck()
  // FEM-FEM contact forces of the current substep, written by detail::FemContact.
  bool contactActive_ = false;
  Points contact_;
  bool selfContact_ = true;
  std::uint64_t topologyRevision_ = 0;
  long forceEvaluations_ = 0;
  std::vector<double> elementScratch_;  // per-element force parts of the threaded loop
  std::unique_ptr<detail::OwnerPlan> ownerPlan_;  // the explicit force loop's thread split
  std::vector<double> deferredScratch_;           // its deferred corner contributions
  bool nodeBoundFresh_ = false;  // nodeBound_ was filled by the last force loop (fracturePass)
  // Sleeping (sleep.cpp).
  SleepDef sleepDef_;
  bool sleeping_ = false;
  double restingTime_ = 0.0;  // seconds at rest (SleepDef) so far
  double asleepSince_ = 0.0;  // time the body fell asleep, seconds
  double lastStepEnd_ = 0.0;  // end time of the last substep updateSleep saw, seconds
  // Plasticity: one entry per element, allocated only when the material is plastic.
  bool plastic_ = false;
  std::vector<Mat3> plasticStrain_;
  long plasticFlows_ = 0;
  int guarded_ = 0;
  std::unique_ptr<detail::ImplicitSolver> implicit_;  // created by the first implicitStep
  ImplicitStats implicitStats_;

  // Fracture. elementBound_ is written by the force loop: (vol/2) |F|_2 |sigma|_2 (bounded);
  // times |B_k| it bounds corner k's contribution to that node's separation eigenvalue.
  FractureDef fractureDef_;
  bool fractureActive_ = false;
  double minToughness_ = 0.0;  // smallest toughness over plane directions, newtons
  double altitudeFloor_ = 0.0;
  static constexpr long kRefusalPasses = 16;  // passes a node whose split was refused rests
  std::vector<long> refusedUntil_;            // per node: first pass it is a candidate again  // no new element thinner than this, metres (FractureDef::sizeFloor)
  std::vector<double> elementBound_;
  std::vector<double> nodeBound_;               // scratch of the pass, per node
  std::vector<std::int32_t> candidates_;        // scratch of the pass
  // The pass's node filter run by the threaded explicit force loop, each thread over its share
  // of the nodes (ascending, in share order), so that the main thread does not read the other
  // threads' bounds; fresh when that loop filled them for this pass.
  std::vector<std::vector<std::int32_t>> candidateShares_;
  bool candidatesFresh_ = false;
  // Appends to `out` the nodes of [begin, end) whose bound reaches the candidate threshold
  // (candidateMargin times the smallest toughness) and that are not resting after a refused
  // split at pass `pass`.
  void filterCandidates(std::size_t begin, std::size_t end, long pass, std::vector<std::int32_t>& out) const;
  // Per-element force parts of the current pass (H and H+, see forceMatrix), by stamp.
  mutable PopulatedVector<std::uint32_t> partsStamp_;
  mutable PopulatedVector<Mat3> partsTotal_, partsTensile_;
  std::uint32_t passStamp_ = 0;
  std::vector<std::int32_t> pieceOf_;
  std::vector<std::int32_t> pieceSize_;  // elements per piece
  std::vector<int> bfsLabel_;            // scratch of relabelPieces, -1 between calls
  std::vector<std::vector<std::int32_t>> bfsQueue_;  // scratch of relabelPieces: per search
  std::vector<std::int32_t> bfsVisited_, bfsSeeds_;  // scratch of relabelPieces
  std::vector<std::int32_t> finishRows_, finishSeeds_;  // scratch of finishChange
  std::vector<std::uint8_t> idMark_;     // scratch of finishChange and relabelPieces, 0 between calls
  int pieceCount_ = 1;
  MeshChange change_;
  FractureStats stats_;
  mutable bool surfaceDirty_ = true;
  mutable std::unique_ptr<detail::BoundaryFaceScratch> faceScratch_;  // rebuildSurface's arrays
  mutable std::vector<BoundaryFace> faceList_;                         // and its result
  mutable std::vector<Tri> surface_;
  mutable std::vector<std::uint8_t> surfaceCrack_;
  mutable std::vector<std::int32_t> surfaceElement_;
};

}  // namespace bf
