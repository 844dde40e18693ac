#pragma once
/// \file world.h
/// A set of deformable bodies stepped together under one gravity, ground and integrator.

#include <cstdint>
#include <memory>
#include <vector>

#include "bullet_fracture/fem_body.h"
#include "bullet_fracture/world_def.h"

namespace bf {

class World;
namespace detail {
class FemContact;
}

/// Running totals of the contact between FEM bodies and pieces (WorldDef::contact).
struct FemContactStats {
  long passes = 0;       ///< substeps that looked for contact (0 while nothing can touch)
  long pairsTested = 0;  ///< candidate tet pairs tested (separating plane, then clipping)
  long contacts = 0;     ///< tet pairs found overlapping (each substep counted)
  long treeBuilds = 0;   ///< per-body AABB tree builds (first use and topology changes)
  /// Candidate lists made (fem_contact.h): at the first pass, after topology changes, and when
  /// a node has moved farther than the lists' margin; the passes in between reuse them.
  long listBuilds = 0;
  /// Largest overlap volume over the smaller tet's rest volume in the last pass,
  /// dimensionless: how deep the contact lets bodies sink into each other.
  double lastMaxOverlapRatio = 0.0;
};

/// Wall-clock time of the last World::step by part, seconds (as Box2D's b2Profile): where a
/// frame goes, for choosing settings. Only timing: nothing in the simulation reads it, so the
/// results are the same bit for bit. A part a scene does not use stays exactly 0 (no fracture
/// pass for bodies that cannot break, no assembly or solve for explicit ones).
struct StepProfile {
  double step = 0.0;      ///< the whole call
  double listener = 0.0;  ///< the SubstepListener around each substep (an adapter's coupling)
  double contact = 0.0;   ///< contact between FEM bodies and pieces
  double bodies = 0.0;    ///< the bodies' own substeps: the parts below, forces, integration, sleep
  double fracture = 0.0;  ///< of `bodies`: fracture passes (separation, splits, remeshing, pieces)
  double assembly = 0.0;  ///< of `bodies`, implicit: Newton matrices, right-hand sides, coarse spaces
  double solve = 0.0;     ///< of `bodies`, implicit: conjugate-gradient solves
};

/// Something coupled to the world substep by substep: an adapter that puts contact forces from
/// another engine's bodies on the FEM nodes and moves those bodies under the reaction. The
/// world calls it around every substep; it does not own it.
class SubstepListener {
 public:
  virtual ~SubstepListener() = default;
  /// Before the bodies advance from time t (seconds) by h (seconds): write the forces the
  /// bodies should feel (FemBody::externalForces()) from the current state.
  virtual void beforeSubstep(World& world, double t, double h) = 0;
  /// After the bodies advanced by h (and any fracture pass ran): advance the coupled state.
  virtual void afterSubstep(World& world, double t, double h) = 0;
  /// Longest substep the coupled forces allow (a contact spring's limit), seconds; infinity
  /// if it imposes none.
  virtual double maxSubstep(const World& world) const;
};

/// Owns bodies and advances them in explicit substeps chosen from the stability limit, or in
/// implicit (backward Euler) substeps of a chosen length.
class World {
 public:
  /// Validates `def` (throws bf::Error naming the field).
  explicit World(const WorldDef& def = defaultWorldDef());
  /// Destructor (out of line: the contact module is private to the library).
  ~World();
  /// Not copyable (bodies are owned); movable.
  World(World&&) noexcept;
  /// Move assignment.
  World& operator=(World&&) noexcept;

  /// Adds a body made from `mesh` (in its own frame) and `def`; throws bf::Error naming `source`
  /// for a bad mesh or field. The world owns the body; the reference stays valid until the
  /// world is destroyed.
  FemBody& addBody(TetMesh mesh, const BodyDef& def, const std::string& source = "mesh");

  /// Advances every awake body by `dt` seconds (> 0) in equal substeps no longer than substep():
  /// explicit substeps (FemBody::substep), or with IntegratorType::Implicit backward-Euler
  /// substeps (FemBody::implicitStep). Throws bf::Error if that would take more than
  /// IntegratorDef::maxSubstepsPerStep substeps, or (explicit, unless allowUnstableDt) if a
  /// fixed substep is above a body's stability limit, checked before the step and after
  /// every fracture; the bodies then stay where the last completed substep left them.
  /// A sleeping body (FemBody::isSleeping) is skipped, unless it is asked to wake before a
  /// substep (FemBody::wakeRequested); after each of its substeps an awake body may fall
  /// asleep (FemBody::updateSleep). Sleeping bodies still count for the substep length.
  void step(double dt);

  /// Changes gravity, m/s^2 (finite; throws bf::Error otherwise); a change wakes every body.
  void setGravity(const Vec3& gravity);
  /// Removes `body` (a reference from addBody()); false if it is not in this world.
  bool removeBody(const FemBody& body);

  /// Couples `listener` (or nobody, with nullptr) to every substep; the world does not own it.
  void setSubstepListener(SubstepListener* listener) { listener_ = listener; }
  /// The coupled listener or nullptr.
  SubstepListener* substepListener() const { return listener_; }

  /// The substep the world uses, seconds. Explicit: IntegratorDef::fixedDt, or safety times the
  /// smallest body stability limit (and no longer than the listener allows). Implicit: the
  /// longest substep, IntegratorDef::implicitDt or the listener's limit if shorter.
  double substep() const;
  /// Implicit integrator: how many equal substeps no longer than substep() step(dt) takes for
  /// dt seconds (> 0): at least 1, a whole number (a double: a tiny limit can ask for more than
  /// any integer holds, which step() refuses).
  double implicitSubsteps(double dt) const;
  /// Simulated time, seconds.
  double time() const { return time_; }
  /// Substeps taken so far.
  std::int64_t substepCount() const { return substeps_; }
  /// Bodies sleeping now (FemBody::isSleeping).
  int sleepingBodyCount() const;
  /// Running count of body substeps skipped because the body slept: one per sleeping body per
  /// substep.
  std::int64_t skippedBodySubsteps() const { return skippedBodySubsteps_; }
  /// Settings.
  const WorldDef& def() const { return def_; }
  /// Running totals of the FEM-FEM contact.
  const FemContactStats& contactStats() const { return contactStats_; }
  /// Where the last step's time went.
  const StepProfile& lastProfile() const { return profile_; }
  /// Explicit error control (IntegratorDef::errorTolerance): the largest velocity error
  /// estimate of the last step's substeps, m/s; 0 without error control.
  double lastErrorEstimate() const { return lastErrorEstimate_; }
  /// Bodies, in the order they were added.
  const std::vector<std::unique_ptr<FemBody>>& bodies() const { return bodies_; }

 private:
  void requireStableFixedStep(double h) const;
  // Throws bf::Error (naming integrator.max_substeps, and the error tolerance when > 0) if an
  // explicit step of dt s needs more than that many substeps of h s in all.
  void requireSubstepBudget(double substeps, double h, double dt, double tolerance) const;
  void stepImplicit(double dt, ForceContext& ctx);
  void stepExplicit(double dt, ForceContext& ctx);
  // stepExplicit with error control: one substep at a time, each as long as the controller
  // and the stability limit allow, over equal shares of what is left of dt.
  void stepExplicitControlled(double dt, ForceContext& ctx);
  // (h / 2) max |a - a_prev| over every body's nodes, a = f / m from the last force
  // evaluation, m/s; the forces are kept for the next call. 0 for a body seen for the first
  // time or whose node count changed.
  double velocityErrorEstimate(double h);
  // One substep of every awake body from time t by h (s): the listener before and after, the
  // FEM-FEM contact, step(body) (true where it changed a mesh) and the sleep update, each timed
  // into the profile. True if any body changed its mesh.
  template <class Step>
  bool substepBodies(double t, double h, Step&& step);
  bool awake(FemBody& b, double t);
  // The bodies' running totals of fracture, assembly and solve seconds.
  StepProfile bodyTotals() const;

  WorldDef def_;
  std::vector<std::unique_ptr<FemBody>> bodies_;
  SubstepListener* listener_ = nullptr;
  std::unique_ptr<detail::FemContact> contact_;
  FemContactStats contactStats_;
  StepProfile profile_;
  double time_ = 0.0;
  std::int64_t substeps_ = 0;
  std::int64_t skippedBodySubsteps_ = 0;
  // Error control: each body's forces at the last estimate (as bodies_; reset when the bodies
  // change), the substep the controller allows (0: not yet limited), the last substep taken
  // and the last step's largest estimate.
  std::vector<Points> errorForces_;
  double errorStep_ = 0.0;
  double lastSubstep_ = 0.0;
  double lastErrorEstimate_ = 0.0;
};

}  // namespace bf
