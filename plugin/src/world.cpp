#include "bullet_fracture/world.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "bullet_fracture/error.h"
#include "bullet_fracture/scoped_timer.h"
#include "fem_contact.h"

namespace bf {

World::World(const WorldDef& def) : def_(def), contact_(std::make_unique<detail::FemContact>()) {
  validateWorldDef(def_);
  if (def_.ground.enabled) def_.ground.normal.normalize();
}

World::~World() = default;
World::World(World&&) noexcept = default;
World& World::operator=(World&&) noexcept = default;

FemBody& World::addBody(TetMesh mesh, const BodyDef& def, const std::string& source) {
  bodies_.push_back(std::make_unique<FemBody>(std::move(mesh), def, source));
  contact_->invalidate();
  return *bodies_.back();
}

double SubstepListener::maxSubstep(const World&) const {
  return std::numeric_limits<double>::infinity();
}

void World::setGravity(const Vec3& gravity) {
  if (!allFinite(gravity)) throw Error("gravity: every component must be a finite number");
  if (gravity != def_.gravity)
    for (auto& b : bodies_) b->wake();
  def_.gravity = gravity;
}

bool World::removeBody(const FemBody& body) {
  for (auto it = bodies_.begin(); it != bodies_.end(); ++it)
    if (it->get() == &body) {
      bodies_.erase(it);
      contact_->invalidate();
      return true;
    }
  return false;
}

double World::substep() const {
  if (def_.integrator.type == IntegratorType::Implicit) {
    double dt = def_.integrator.implicitDt;
    if (listener_ != nullptr) dt = std::min(dt, listener_->maxSubstep(*this));
    return dt;
  }
  if (def_.integrator.fixedDt > 0.0) return def_.integrator.fixedDt;
  double dt = std::numeric_limits<double>::infinity();
  for (const auto& b : bodies_) dt = std::min(dt, b->stableTimeStep(&def_.ground));
  dt *= def_.integrator.safety;
  if (listener_ != nullptr) dt = std::min(dt, listener_->maxSubstep(*this));
  return dt;
}

// A fixed explicit substep above a body's stability limit is refused (unless allowed): it
// would grow without bound instead of giving a wrong but finite answer.
void World::requireStableFixedStep(double h) const {
  if (def_.integrator.allowUnstableDt) return;
  for (const auto& b : bodies_) {
    const double limit = b->stableTimeStep(&def_.ground);
    if (h <= limit) continue;
    std::ostringstream s;
    s << "integrator.dt: the fixed substep " << h << " s is above the explicit stability limit "
      << limit << " s of body '" << b->name()
      << "' (use null for automatic substeps, \"type\": \"implicit\", or allow_unstable_dt)";
    throw Error(s.str());
  }
}

// A sleeping body is skipped (and counted) unless something asks it to wake before this
// substep (FemBody::wakeRequested).
bool World::awake(FemBody& b, double t) {
  if (!b.isSleeping()) return true;
  if (b.wakeRequested(t)) {
    b.wake();
    return true;
  }
  ++skippedBodySubsteps_;
  return false;
}

int World::sleepingBodyCount() const {
  int n = 0;
  for (const auto& b : bodies_) n += b->isSleeping() ? 1 : 0;
  return n;
}

template <class Step>
bool World::substepBodies(double t, double h, Step&& step) {
  if (listener_ != nullptr) {
    const ScopedTimer timer(profile_.listener);
    listener_->beforeSubstep(*this, t, h);
  }
  {
    const ScopedTimer timer(profile_.contact);
    contact_->apply(bodies_, def_.contact, h, contactStats_, def_.threads);
  }
  bool changed = false;
  {
    const ScopedTimer timer(profile_.bodies);
    for (auto& b : bodies_)
      if (awake(*b, t)) {
        changed = step(*b) || changed;
        b->updateSleep(t, h);
      }
  }
  if (listener_ != nullptr) {
    const ScopedTimer timer(profile_.listener);
    listener_->afterSubstep(*this, t, h);
  }
  return changed;
}

double World::implicitSubsteps(double dt) const {
  // The small tolerance keeps an exact multiple of the limit from taking one extra substep.
  return std::max(1.0, std::ceil(dt / substep() * (1.0 - 1e-12)));
}

void World::stepImplicit(double dt, ForceContext& ctx) {
  const double tEnd = time_ + dt;
  const double hMax = substep();
  const double count = implicitSubsteps(dt);
  if (!(count <= static_cast<double>(def_.integrator.maxSubstepsPerStep))) {
    std::ostringstream s;
    s << "World::step: " << count << " implicit substeps of at most " << hMax << " s needed for "
      << dt << " s, more than integrator.max_substeps = " << def_.integrator.maxSubstepsPerStep;
    throw Error(s.str());
  }
  const long n = std::max(1L, static_cast<long>(count));
  const double hs = dt / static_cast<double>(n);
  ctx.dt = hs;
  for (long i = 0; i < n; ++i) {
    const double t = time_ + static_cast<double>(i) * hs;
    substepBodies(t, hs, [&](FemBody& b) {
      b.implicitStep(t, hs, def_.integrator, ctx);
      return false;
    });
    ++substeps_;
  }
  time_ = tEnd;
}

void World::step(double dt) {
  if (!std::isfinite(dt) || !(dt > 0.0)) {
    std::ostringstream s;
    s << "World::step: dt must be a positive finite time in seconds (got " << dt << ")";
    throw Error(s.str());
  }
  profile_ = StepProfile{};
  if (bodies_.empty() && listener_ == nullptr) {
    time_ += dt;
    return;
  }
  ForceContext ctx;
  ctx.gravity = def_.gravity;
  ctx.ground = &def_.ground;
  ctx.guardSingularValue = def_.guardSingularValue;
  ctx.threads = def_.threads;
  const StepProfile before = bodyTotals();
  {
    const ScopedTimer timer(profile_.step);
    if (def_.integrator.type == IntegratorType::Implicit) stepImplicit(dt, ctx);
    else stepExplicit(dt, ctx);
  }
  // (A step that throws leaves the profile of the substeps it took, without the bodies' parts.)
  const StepProfile after = bodyTotals();
  profile_.fracture = after.fracture - before.fracture;
  profile_.assembly = after.assembly - before.assembly;
  profile_.solve = after.solve - before.solve;
}

StepProfile World::bodyTotals() const {
  StepProfile p;
  for (const auto& b : bodies_) {
    p.fracture += b->fractureStats().seconds;
    p.assembly += b->implicitStats().assemblySeconds;
    p.solve += b->implicitStats().solveSeconds;
  }
  return p;
}

void World::requireSubstepBudget(double substeps, double h, double dt, double tolerance) const {
  if (substeps <= static_cast<double>(def_.integrator.maxSubstepsPerStep)) return;
  std::ostringstream s;
  s << "World::step: " << substeps << " substeps of " << h << " s needed for " << dt
    << " s, more than integrator.max_substeps = " << def_.integrator.maxSubstepsPerStep;
  if (tolerance > 0.0) s << " (integrator.error_tolerance " << tolerance << " m/s)";
  throw Error(s.str());
}

double World::velocityErrorEstimate(double h) {
  if (errorForces_.size() != bodies_.size()) errorForces_.assign(bodies_.size(), Points());
  double e = 0.0;
  for (std::size_t k = 0; k < bodies_.size(); ++k) {
    const Points& f = bodies_[k]->nodes().forces;
    const Eigen::VectorXd& invMass = bodies_[k]->nodes().invMass;
    Points& prev = errorForces_[k];
    if (prev.cols() == f.cols())
      for (Eigen::Index i = 0; i < f.cols(); ++i)
        e = std::max(e, 0.5 * h * invMass[i] * (f.col(i) - prev.col(i)).norm());
    prev = f;  // (reallocated only when a fracture changed the node count)
  }
  return e;
}

void World::stepExplicitControlled(double dt, ForceContext& ctx) {
  const double tEnd = time_ + dt, tol = def_.integrator.errorTolerance;
  const bool verlet = def_.integrator.scheme == ExplicitScheme::VelocityVerlet;
  double start = time_, remaining = dt;
  long taken = 0;
  lastErrorEstimate_ = 0.0;
  while (remaining > 0.0) {
    const double hStable = substep();
    const double h = errorStep_ > 0.0 ? std::min(hStable, errorStep_) : hStable;
    const double count = std::ceil(remaining / h * (1.0 - 1e-12));
    requireSubstepBudget(count + static_cast<double>(taken), h, dt, tol);
    const double hs = remaining / std::max(1.0, count);
    ctx.dt = hs;
    const double t = start;
    substepBodies(t, hs, [&](FemBody& b) { return b.substep(t, hs, def_.integrator.scheme, ctx); });
    ++taken;
    ++substeps_;
    // Symplectic Euler's forces are those at the start of this substep, one substep after the
    // last ones; velocity Verlet's are its closing ones, this substep after its opening ones.
    const double between = verlet ? hs : lastSubstep_;
    const double e = velocityErrorEstimate(between);  // (0 at the first substep: forces recorded)
    lastSubstep_ = hs;
    lastErrorEstimate_ = std::max(lastErrorEstimate_, e);
    // e grows as h^2: the next substep from the one the estimate is of, within [0.2, 2] times it.
    if (between > 0.0) errorStep_ = between * (e > 0.0 ? std::clamp(0.9 * std::sqrt(tol / e), 0.2, 2.0) : 2.0);
    start += hs;
    remaining = count <= 1.0 ? 0.0 : tEnd - start;
  }
  time_ = tEnd;
}

void World::stepExplicit(double dt, ForceContext& ctx) {
  if (def_.integrator.errorTolerance > 0.0) {
    stepExplicitControlled(dt, ctx);
    return;
  }
  const double tEnd = time_ + dt;
  const bool fixed = def_.integrator.fixedDt > 0.0;
  double start = time_, remaining = dt;
  long taken = 0;
  // Equal substeps over what is left of the interval; re-planned when a fracture made the
  // stability limit shorter than the substep in use.
  while (remaining > 0.0) {
    const double h = substep();
    // The small tolerance keeps an exact multiple of h from taking one extra substep.
    const double count = std::ceil(remaining / h * (1.0 - 1e-12));
    requireSubstepBudget(count + static_cast<double>(taken), h, dt, 0.0);
    const long n = std::max(1L, static_cast<long>(count));
    const double hs = remaining / static_cast<double>(n);
    if (fixed) requireStableFixedStep(hs);
    ctx.dt = hs;
    long i = 0;
    bool replan = false;
    while (i < n && !replan) {
      const double t = start + static_cast<double>(i) * hs;
      const bool changed =
          substepBodies(t, hs, [&](FemBody& b) { return b.substep(t, hs, def_.integrator.scheme, ctx); });
      ++i;
      if (fixed && changed && i < n) {
        try {
          requireStableFixedStep(hs);  // a fracture may have shortened the limit
        } catch (const Error&) {
          substeps_ += i;
          time_ = start + static_cast<double>(i) * hs;
          throw;
        }
      }
      replan = changed && i < n && hs > substep();
    }
    taken += i;
    substeps_ += i;
    start += static_cast<double>(i) * hs;
    remaining = i == n ? 0.0 : tEnd - start;
  }
  time_ = tEnd;
}

}  // namespace bf
