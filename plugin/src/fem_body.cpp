#include "bullet_fracture/fem_body.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include <Eigen/LU>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/error.h"
#include "boundary_faces.h"
#include "force_loop.h"
#include "implicit_solver.h"

namespace bf {

namespace {

void requireFiniteVec(const std::string& field, const Vec3& v) {
  if (!allFinite(v)) throw Error(field + ": every component must be a finite number");
}

void validateBodyDef(const BodyDef& def) {
  validateMaterial(def.material, "material");
  requireFiniteVec("position", def.position);
  requireFiniteVec("velocity", def.velocity);
  requireFiniteVec("angular_velocity", def.angularVelocity);
  if (!allFinite(def.rotation) ||
      !(def.rotation.transpose() * def.rotation).isApprox(Mat3::Identity(), 1e-9) ||
      !(def.rotation.determinant() > 0.0))
    throw Error("rotation: must be a proper rotation matrix");
  const FractureDef& fr = def.fracture;
  if (fr.maxSplitsPerStep < 1) throw Error("fracture.max_splits_per_step: must be at least 1");
  if (fr.maxCrackTipRounds < 0) throw Error("fracture.max_crack_tip_rounds: must be at least 0");
  auto inRange = [](const char* field, double v, double lo, double hi, bool loOpen) {
    if (!std::isfinite(v) || v > hi || v < lo || (loOpen && v == lo) || v == hi)
      throw Error(std::string(field) + ": out of range");
  };
  inRange("fracture.snap_distance", fr.snapDistance, 0.0, 0.5, false);
  inRange("fracture.snap_edge", fr.snapEdge, 0.0, 0.5, false);
  inRange("fracture.quality_floor", fr.qualityFloor, 0.0, 1.0, true);
  inRange("fracture.size_floor", fr.sizeFloor, 0.0, 1.0, true);
  if (!std::isfinite(fr.candidateMargin) || !(fr.candidateMargin > 0.0 && fr.candidateMargin <= 1.0))
    throw Error("fracture.candidate_margin: must lie in (0, 1]");
  const SleepDef& sl = def.sleep;
  if (!std::isfinite(sl.speed) || !(sl.speed > 0.0))
    throw Error("sleep.speed: must be a positive speed, m/s");
  if (!std::isfinite(sl.time) || !(sl.time > 0.0))
    throw Error("sleep.time: must be a positive time, seconds");
  if (!std::isfinite(sl.rmsSpeed) || !(sl.rmsSpeed >= 0.0))
    throw Error("sleep.rms_speed: must be a speed >= 0, m/s");
  for (std::size_t c = 0; c < def.constraints.size(); ++c) {
    const NodeConstraintDef& k = def.constraints[c];
    const std::string where = "constraints[" + std::to_string(c) + "]";
    requireFiniteVec(where + ".region.min", k.regionMin);
    requireFiniteVec(where + ".region.max", k.regionMax);
    requireFiniteVec(where + ".velocity", k.velocity);
    if (!(k.regionMin.array() <= k.regionMax.array()).all())
      throw Error(where + ".region: min must not exceed max in any component");
    if (!std::isfinite(k.start)) throw Error(where + ".start: must be a finite time, seconds");
    if (std::isnan(k.end) || !(k.end >= k.start))
      throw Error(where + ".end: must not be before start");
  }
}


// Largest stable explicit step of a damped oscillator at angular frequency w with damping
// ratio z: (2 / w) (sqrt(1 + z^2) - z), the central-difference limit.
double dampedLimit(double w, double z) { return 2.0 / w * (std::sqrt(1.0 + z * z) - z); }

}  // namespace

FemBody::FemBody(TetMesh mesh, const BodyDef& def, const std::string& source) {
  validateBodyDef(def);
  reoriented_ = prepareMesh(mesh, source).reoriented;
  name_ = def.name;
  selfContact_ = def.selfContact;
  material_ = def.material;
  if (!def.damping) material_.phi = material_.psi = 0.0;  // no damping term anywhere
  damped_ = material_.phi > 0.0 || material_.psi > 0.0;
  sleepDef_ = def.sleep;
  plastic_ = material_.plastic();

  const Eigen::Index n = mesh.nodes.cols();
  nodes_.restPositions = mesh.nodes;
  nodes_.positions = (def.rotation * mesh.nodes).colwise() + def.position;
  nodes_.velocities = Points::Zero(3, n);
  nodes_.forces = Points::Zero(3, n);
  nodes_.mass = Eigen::VectorXd::Zero(n);

  const std::size_t ne = mesh.tets.size();
  rest_.tets = std::move(mesh.tets);
  rest_.dmInv.resize(ne);
  rest_.volume.resize(ne);
  rest_.minAltitude.resize(ne);
  rest_.gradNorm.resize(ne);
  rest_.originalFaces.assign(ne, 0);
  if (plastic_) plasticStrain_.assign(ne, Mat3::Zero());
  incident_.assign(static_cast<std::size_t>(n), {});
  for (std::size_t e = 0; e < ne; ++e) {
    const Tet& t = rest_.tets[e];
    const Points& m = nodes_.restPositions;
    const Mat3 dm = kernels::edgeMatrix(m.col(t[0]), m.col(t[1]), m.col(t[2]), m.col(t[3]));
    rest_.dmInv[e] = dm.inverse();
    rest_.volume[e] = dm.determinant() / 6.0;
    rest_.minAltitude[e] = kernels::minAltitude(m.col(t[0]), m.col(t[1]), m.col(t[2]), m.col(t[3]));
    const Eigen::Vector4d g = kernels::shapeGradients(rest_.dmInv[e]).rowwise().norm();
    rest_.gradNorm[e] = {g[0], g[1], g[2], g[3]};
    const double corner = material_.density * rest_.volume[e] / 4.0;
    for (int k = 0; k < 4; ++k) {
      nodes_.mass[t[k]] += corner;
      incident_[t[k]].push_back(static_cast<std::int32_t>(e));  // ascending e: lists sorted
    }
  }
  for (const BoundaryFace& f : boundaryFacesOwned(rest_.tets))
    rest_.originalFaces[f.element] |= static_cast<std::uint8_t>(1u << f.slot);
  for (Eigen::Index i = 0; i < n; ++i)
    if (!(nodes_.mass[i] > 0.0)) {
      std::ostringstream s;
      s << source << ": node " << i + 1 << " belongs to no tetrahedron (it would have no mass)";
      throw Error(s.str());
    }
  nodes_.invMass = nodes_.mass.cwiseInverse();
  computeStabilityBounds();

  const Vec3 com = centerOfMass();
  for (Eigen::Index i = 0; i < n; ++i)
    nodes_.velocities.col(i) =
        def.velocity + def.angularVelocity.cross(Vec3(nodes_.positions.col(i)) - com);

  driven_.assign(static_cast<std::size_t>(n), 0);
  for (const NodeConstraintDef& c : def.constraints) {
    Constraint k;
    k.def = c;
    for (Eigen::Index i = 0; i < n; ++i) {
      const auto p = nodes_.positions.col(i).array();
      if ((p >= c.regionMin.array()).all() && (p <= c.regionMax.array()).all())
        k.nodes.push_back(static_cast<std::int32_t>(i));
    }
    constraints_.push_back(std::move(k));
  }
  fractureDef_ = def.fracture;
  fractureActive_ = fractureDef_.enabled && material_.breakable();
  minToughness_ = material_.minToughness();
  altitudeFloor_ = fractureDef_.sizeFloor *
                   (ne > 0 ? *std::min_element(rest_.minAltitude.begin(), rest_.minAltitude.end()) : 0.0);
  elementBound_.assign(ne, std::numeric_limits<double>::infinity());
  labelPiecesFromScratch();  // an input mesh may already be in several pieces
  if (fractureActive_) reserveForFracture(2 * ne);
}

void FemBody::reserveForFracture(std::size_t elements) {
  // Room for the elements fracture appends, taken at creation: the first split would double
  // these arrays anyway, and copying them into fresh memory in the middle of a step faults in
  // every page of the copy (microseconds a page on a virtual machine). Reserved pages that are
  // never written cost address space only.
  rest_.tets.reserve(elements);
  rest_.dmInv.reserve(elements);
  rest_.volume.reserve(elements);
  rest_.minAltitude.reserve(elements);
  rest_.gradNorm.reserve(elements);
  rest_.originalFaces.reserve(elements);
  elementBound_.reserve(elements);
  pieceOf_.reserve(elements);
  if (plastic_) plasticStrain_.reserve(elements);
  partsStamp_.reserve(elements);
  partsTotal_.reserve(elements);
  partsTensile_.reserve(elements);
}

FemBody::FemBody(FemBody&&) noexcept = default;
FemBody& FemBody::operator=(FemBody&&) noexcept = default;
FemBody::~FemBody() = default;

bool FemBody::implicitStep(double t, double h, const IntegratorDef& settings, const ForceContext& ctx) {
  if (!implicit_) implicit_ = std::make_unique<detail::ImplicitSolver>();
  nodeBoundFresh_ = false;  // the solver's last force loop sums the node filter (or not)
  candidatesFresh_ = false;
  implicit_->step(*this, t, h, settings, ctx);
  forcesValid_ = false;
  return fractureActive_ && fracturePass() > 0;
}

// Gershgorin bound on the eigenvalues of M^-1/2 K M^-1/2 (K the rest stiffness, M the lumped
// masses): omega_max^2 <= max over rows of sum_j |K_ij| / sqrt(M_i M_j). It is an upper bound
// on every mesh, tight on regular ones, and not fooled by a sliver whose small altitude is
// backed by the mass of its larger neighbours. The damping matrix has the same structure with
// (phi, psi) in place of (lambda, mu), so one bound serves both. Rows are per node, so a
// fracture pass recomputes only the rows around what it changed.
double FemBody::gershgorinRow(std::int32_t node) const {
  Vec3 row = Vec3::Zero();
  const double invSqrtMi = 1.0 / std::sqrt(nodes_.mass[node]);
  for (std::int32_t e : incident_[node]) {
    const Tet& t = rest_.tets[e];
    const Mat43 b = kernels::shapeGradients(rest_.dmInv[e]);
    const double vol = rest_.volume[e];
    int ki = 0;
    while (t[ki] != node) ++ki;
    const Vec3 bi = b.row(ki).transpose();
    for (int j = 0; j < 4; ++j) {
      const Vec3 bj = b.row(j).transpose();
      // K_ij = vol (lambda b_i b_j^T + mu b_j b_i^T + mu (b_i . b_j) I)
      const Mat3 block = (vol * (material_.lambda * bi * bj.transpose() +
                                 material_.mu * (bj * bi.transpose() + bi.dot(bj) * Mat3::Identity())))
                             .cwiseAbs();
      row += (invSqrtMi / std::sqrt(nodes_.mass[t[j]])) * block.rowwise().sum();
    }
  }
  return row.maxCoeff();
}

void FemBody::refreshStabilityBound() {
  omegaMaxSq_ = gershgorin_.size() > 0 ? gershgorin_.maxCoeff() : 0.0;
  dampingRatioAtMax_ = 0.0;
  if (damped_) {
    const double ratio = (material_.phi + 2.0 * material_.psi) / (material_.lambda + 2.0 * material_.mu);
    dampingRatioAtMax_ = 0.5 * ratio * std::sqrt(omegaMaxSq_);
  }
  // See stableTimeStep(): the plastic stress-free state is stiffer than the rest state.
  if (plastic_) {
    omegaMaxSq_ *= 1.0 + 2.0 * material_.maxPlastic;
    dampingRatioAtMax_ *= std::sqrt(1.0 + 2.0 * material_.maxPlastic);
  }
}

void FemBody::computeStabilityBounds() {
  const Eigen::Index n = nodes_.positions.cols();
  gershgorin_.resize(n);
  for (Eigen::Index i = 0; i < n; ++i) gershgorin_[i] = gershgorinRow(static_cast<std::int32_t>(i));
  refreshStabilityBound();
}

void FemBody::computeForces(const ForceContext& ctx) {
  forcesAndUpdate(ctx, NodeUpdate::None, 0.0, 0.0);
}

namespace {

// The ground's penalty and friction force on one node (FemBody::forcesAndUpdate).
struct GroundForce {
  Vec3 n;
  double height, k, c, friction, dt;
  GroundForce(const GroundDef& g, double step)
      : n(g.normal.normalized()), height(g.height), k(g.stiffness),
        c(2.0 * g.dampingRatio * std::sqrt(g.stiffness)), friction(g.friction), dt(step) {}
  // Adds the force on a node at x with velocity vel and mass m to f; nothing above the ground.
  void add(const double* x, const double* vel, double m, double* f) const {
    const double depth = height - n.dot(Eigen::Map<const Vec3>(x));
    if (depth <= 0.0) return;
    const Vec3 v = Eigen::Map<const Vec3>(vel);
    const double vn = n.dot(v);
    const double fn = std::max(0.0, m * (k * depth - c * vn));
    Vec3 force = fn * n;
    const Vec3 vt = v - vn * n;
    const double speed = vt.norm();
    if (speed > 0.0 && friction > 0.0) {
      // Coulomb friction, capped so that on its own it stops the node rather than reversing
      // it within one substep: slow sliding sticks, as static friction would.
      const double ft = std::min(friction * fn, dt > 0.0 ? m * speed / dt : friction * fn);
      force -= (ft / speed) * vt;
    }
    Eigen::Map<Vec3>(f) += force;
  }
};

}  // namespace

void FemBody::forcesAndUpdate(const ForceContext& ctx, NodeUpdate update, double kickDt,
                              double driftDt) {
  Points& f = nodes_.forces;
  detail::ForceLoopInput in;
  in.tets = rest_.tets.data();
  in.dmInv = rest_.dmInv.data();
  in.volume = rest_.volume.data();
  in.x = nodes_.positions.data();
  in.v = nodes_.velocities.data();
  in.count = rest_.tets.size();
  in.lambda = material_.lambda;
  in.mu = material_.mu;
  in.phi = material_.phi;
  in.psi = material_.psi;
  in.guardSingularValue = ctx.guardSingularValue;
  in.bound = fractureActive_ ? elementBound_.data() : nullptr;
  in.plastic = plastic_ ? plasticStrain_.data() : nullptr;
  in.corotational = material_.model == ElementModel::Corotational;
  const Eigen::Index n = f.cols();
  if (fractureActive_) {
    // The fracture pass's node filter, summed in the force loop's scatter (same order).
    nodeBound_.resize(static_cast<std::size_t>(n));
    in.nodeBound = nodeBound_.data();
    in.gradNorm = rest_.gradNorm.data();
  }
  ++forceEvaluations_;
  nodeBoundFresh_ = fractureActive_;
  candidatesFresh_ = false;  // set again below where the threads filter them
  // Everything per node after the element sum, on the nodes [b, e): gravity, ground, the
  // adapter's external and contact forces, then the kick and drift. In passes over the range
  // so the plain ones vectorise; each node gets the same operations in the same order whoever
  // runs the range (one thread below, or a share of the owner split's region).
  const bool gravity = ctx.gravity != Vec3::Zero();
  const double g[3] = {ctx.gravity[0], ctx.gravity[1], ctx.gravity[2]};
  const bool ground = ctx.ground != nullptr && ctx.ground->enabled;
  const GroundForce gf = ground ? GroundForce(*ctx.ground, ctx.dt) : GroundForce(GroundDef{}, 0.0);
  const double* mass = nodes_.mass.data();
  const double* invMass = nodes_.invMass.data();
  // Nodes fracture added since the adapter last wrote these buffers carry no such force.
  const double* ext = externalActive_ ? external_.data() : nullptr;
  const auto extCols = static_cast<std::size_t>(externalActive_ ? external_.cols() : 0);
  const double* con = contactActive_ ? contact_.data() : nullptr;
  const auto conCols = static_cast<std::size_t>(contactActive_ ? contact_.cols() : 0);
  const bool constrained = !constraints_.empty();
  const std::uint8_t* driven = driven_.data();
  double* const fData = f.data();
  double* const xData = nodes_.positions.data();
  double* const vData = nodes_.velocities.data();
  auto nodeTail = [&](std::size_t b, std::size_t e) {
    // Within the tail the three arrays are written through these pointers only.
    double* __restrict fp = fData;
    double* __restrict xp = xData;
    double* __restrict vp = vData;
    if (gravity)
      for (std::size_t i = b; i < e; ++i)
        for (std::size_t r = 0; r < 3; ++r) fp[3 * i + r] += g[r] * mass[i];
    if (ground)
      for (std::size_t i = b; i < e; ++i) gf.add(xp + 3 * i, vp + 3 * i, mass[i], fp + 3 * i);
    for (std::size_t i = b; i < std::min(e, extCols); ++i)
      for (std::size_t r = 0; r < 3; ++r) fp[3 * i + r] += ext[3 * i + r];
    for (std::size_t i = b; i < std::min(e, conCols); ++i)
      for (std::size_t r = 0; r < 3; ++r) fp[3 * i + r] += con[3 * i + r];
    if (update == NodeUpdate::None) return;
    for (std::size_t i = b; i < e; ++i) {
      if (constrained && driven[i]) continue;
      const double sc = kickDt * invMass[i];
      for (std::size_t r = 0; r < 3; ++r) vp[3 * i + r] += fp[3 * i + r] * sc;
    }
    if (update == NodeUpdate::KickDrift)
      for (std::size_t i = 3 * b; i < 3 * e; ++i) xp[i] += driftDt * vp[i];
  };
  if (!detail::runParallel(ctx.threads, in.count)) {
    f.setZero();
    if (fractureActive_) std::fill(nodeBound_.begin(), nodeBound_.end(), 0.0);
    detail::ForceLoopThreads th;  // one thread: the serial scatter
    guarded_ = plastic_ ? accumulate<true>(in, f.data(), th) : accumulate<false>(in, f.data(), th);
    nodeTail(0, static_cast<std::size_t>(n));
    return;
  }
  // Threads: the owner split (parallel.h), the node tail on contiguous shares of the nodes in
  // the same region.
  const detail::OwnerPlan& plan = ownerPlanFor(ctx.threads);
  detail::reserveScratch(deferredScratch_, 16 * in.count);
  in.deferMask = ownerPlan_->deferMask.data();
  in.deferred = deferredScratch_.data();
  if (!fractureActive_) {
    const auto tail = [&](std::size_t, std::size_t b, std::size_t e) { nodeTail(b, e); };
    guarded_ = plastic_ ? accumulateOwned<true>(in, fData, tail) : accumulateOwned<false>(in, fData, tail);
    return;
  }
  // The fracture pass's candidate filter (fracturePass), on each share of the nodes right
  // after its bounds are summed: read on the main thread, the other thread's part of nodeBound_
  // moved to its core every substep and back at the next scatter. The pass that follows is
  // the next one (stats_.passes + 1), as the filter there would see it.
  const long pass = stats_.passes + 1;
  candidateShares_.resize(static_cast<std::size_t>(plan.threads));
  for (std::vector<std::int32_t>& share : candidateShares_) share.clear();
  auto tailAndFilter = [&](std::size_t k, std::size_t b, std::size_t e) {
    nodeTail(b, e);
    filterCandidates(b, e, pass, candidateShares_[k]);
  };
  guarded_ = plastic_ ? accumulateOwned<true>(in, fData, tailAndFilter) : accumulateOwned<false>(in, fData, tailAndFilter);
  candidatesFresh_ = true;
}

const detail::OwnerPlan& FemBody::ownerPlanFor(int threads) {
  if (!ownerPlan_) ownerPlan_ = std::make_unique<detail::OwnerPlan>();
  const auto n = static_cast<std::size_t>(nodes_.positions.cols());
  if (!ownerPlan_->current(threads, rest_.tets.size(), n, topologyRevision_))
    ownerPlan_->build(threads, rest_.tets, n, topologyRevision_);
  else
    ownerPlan_->rebalance(rest_.tets);  // the parts' timed work uneven: cuts moved (same results)
  return *ownerPlan_;
}

template <bool Plastic, class NodeTail>
int FemBody::accumulateOwned(const detail::ForceLoopInput& in, double* f, NodeTail&& nodeTail) const {
  const detail::OwnerPlan& plan = *ownerPlan_;
  if (fractureActive_)
    return damped_ ? detail::accumulateForcesOwned<true, true, Plastic>(in, f, plan, nodeTail)
                   : detail::accumulateForcesOwned<false, true, Plastic>(in, f, plan, nodeTail);
  return damped_ ? detail::accumulateForcesOwned<true, false, Plastic>(in, f, plan, nodeTail)
                 : detail::accumulateForcesOwned<false, false, Plastic>(in, f, plan, nodeTail);
}

Points& FemBody::externalForces() {
  const Eigen::Index n = nodes_.positions.cols();
  if (!externalActive_) {
    external_ = Points::Zero(3, n);
    externalActive_ = true;
  } else if (external_.cols() != n) {
    const Eigen::Index old = external_.cols();
    external_.conservativeResize(3, n);
    if (n > old) external_.rightCols(n - old).setZero();
  }
  forcesValid_ = false;
  externalWritten_ = true;
  return external_;
}

void FemBody::clearExternalForces() {
  if (externalActive_) external_.setZero();
  forcesValid_ = false;
}

template <bool Plastic>
int FemBody::accumulate(const detail::ForceLoopInput& in, double* f,
                        const detail::ForceLoopThreads& th) const {
  if (fractureActive_)
    return damped_ ? detail::accumulateForces<true, true, Plastic>(in, f, th)
                   : detail::accumulateForces<false, true, Plastic>(in, f, th);
  return damped_ ? detail::accumulateForces<true, false, Plastic>(in, f, th)
                 : detail::accumulateForces<false, false, Plastic>(in, f, th);
}

void FemBody::applyConstraints(double t) {
  if (constraints_.empty()) return;
  std::fill(driven_.begin(), driven_.end(), 0);
  for (const Constraint& c : constraints_) {
    if (!(t >= c.def.start && t < c.def.end)) continue;
    for (std::int32_t i : c.nodes) {
      driven_[i] = 1;
      nodes_.velocities.col(i) = c.def.velocity;
    }
  }
}

bool FemBody::substep(double t, double dt, ExplicitScheme scheme, const ForceContext& ctx) {
  applyConstraints(t);
  Points& x = nodes_.positions;
  Points& v = nodes_.velocities;
  const Eigen::Index n = x.cols();
  auto kick = [&](double h) {
    if (constraints_.empty()) {
      v.noalias() += nodes_.forces * (h * nodes_.invMass).asDiagonal();
      return;
    }
    for (Eigen::Index i = 0; i < n; ++i)
      if (!driven_[i]) v.col(i) += (h * nodes_.invMass[i]) * nodes_.forces.col(i);
  };
  if (scheme == ExplicitScheme::SymplecticEuler) {
    forcesAndUpdate(ctx, NodeUpdate::KickDrift, dt, dt);  // force, kick, drift
    if (plastic_) updatePlasticity(dt);
    forcesValid_ = false;
    return fractureActive_ && fracturePass() > 0;
  }
  // Velocity Verlet (kick-drift-kick): the closing force is the next step's opening force.
  if (!forcesValid_) computeForces(ctx);
  kick(0.5 * dt);
  x.noalias() += dt * v;
  if (plastic_) updatePlasticity(dt);  // before the closing force, which the next step reuses
  forcesAndUpdate(ctx, NodeUpdate::Kick, 0.5 * dt, 0.0);  // the closing force and kick
  forcesValid_ = true;
  return fractureActive_ && fracturePass() > 0;
}

double FemBody::stableTimeStep(const GroundDef* ground) const {
  // An empty body (every piece handed on) sets no limit.
  double dt = omegaMaxSq_ > 0.0 ? dampedLimit(std::sqrt(omegaMaxSq_), dampingRatioAtMax_)
                                : std::numeric_limits<double>::infinity();
  if (ground != nullptr && ground->enabled)
    dt = std::min(dt, dampedLimit(std::sqrt(ground->stiffness), ground->dampingRatio));
  return dt;
}

double FemBody::totalMass() const { return nodes_.mass.sum(); }

Vec3 FemBody::centerOfMass() const {
  const double m = totalMass();
  return m > 0.0 ? Vec3(nodes_.positions * nodes_.mass / m) : Vec3::Zero();
}

Vec3 FemBody::linearMomentum() const { return nodes_.velocities * nodes_.mass; }

Vec3 FemBody::angularMomentum() const {
  Vec3 l = Vec3::Zero();
  for (Eigen::Index i = 0; i < nodes_.positions.cols(); ++i)
    l += nodes_.mass[i] * Vec3(nodes_.positions.col(i)).cross(Vec3(nodes_.velocities.col(i)));
  return l;
}

double FemBody::kineticEnergy() const {
  return 0.5 * nodes_.velocities.colwise().squaredNorm().dot(nodes_.mass.transpose());
}

double FemBody::elementElasticEnergy(std::size_t e) const {
  const Points& x = nodes_.positions;
  const Tet& t = rest_.tets[e];
  const Mat3 F = kernels::edgeMatrix(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3])) *
                 rest_.dmInv[e];
  if (material_.model == ElementModel::Corotational)
    return rest_.volume[e] * kernels::corotationalEnergyDensity(F, material_.lambda, material_.mu);
  Mat3 eps = kernels::greenStrain(F);
  if (plastic_) eps -= plasticStrain_[e];
  return rest_.volume[e] * kernels::elasticEnergyDensity(eps, material_.lambda, material_.mu);
}

double FemBody::elasticEnergy() const {
  double w = 0.0;
  for (std::size_t e = 0; e < rest_.tets.size(); ++e) w += elementElasticEnergy(e);
  return w;
}

double FemBody::potentialEnergy(const Vec3& gravity) const {
  return -(gravity.transpose() * nodes_.positions * nodes_.mass)(0, 0);
}

double FemBody::minQuality() const {
  double q = 1.0;
  const Points& x = nodes_.positions;
  for (const Tet& t : rest_.tets)
    q = std::min(q, kernels::tetQuality(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3])));
  return q;
}

int FemBody::invertedCount() const {
  int count = 0;
  const Points& x = nodes_.positions;
  for (const Tet& t : rest_.tets)
    if (kernels::signedVolume(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3])) <= 0.0) ++count;
  return count;
}

ElementFields FemBody::elementFields() const {
  const Eigen::Index ne = elementCount();
  ElementFields out;
  out.principalStress.resize(3, ne);
  out.energyDensity.resize(ne);
  out.quality.resize(ne);
  if (plastic_) out.plasticStrain.resize(ne);
  const Points& x = nodes_.positions;
  const Points& v = nodes_.velocities;
  for (Eigen::Index e = 0; e < ne; ++e) {
    const Tet& t = rest_.tets[e];
    const Mat3& dmInv = rest_.dmInv[e];
    const Mat3 F = kernels::edgeMatrix(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3])) * dmInv;
    const Mat3 Fdot = kernels::edgeMatrix(v.col(t[0]), v.col(t[1]), v.col(t[2]), v.col(t[3])) * dmInv;
    Mat3 eps = material_.model == ElementModel::Corotational
                   ? kernels::corotationalStrain(F, kernels::polarRotation(F))
                   : kernels::greenStrain(F);
    if (plastic_) {
      eps -= plasticStrain_[e];
      out.plasticStrain[e] = plasticStrain_[e].norm();
    }
    const Mat3 sigma = kernels::elasticStress(eps, material_.lambda, material_.mu) +
                       kernels::dampingStress(kernels::strainRate(F, Fdot), material_.phi,
                                              material_.psi);
    Vec3 s;
    Mat3 dirs;
    kernels::principalStresses(sigma, s, dirs);
    out.principalStress.col(e) = s;
    out.energyDensity[e] = kernels::elasticEnergyDensity(eps, material_.lambda, material_.mu);
    out.quality[e] = kernels::tetQuality(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3]));
  }
  return out;
}

}  // namespace bf
