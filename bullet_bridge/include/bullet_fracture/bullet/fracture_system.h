#pragma once
/// \file fracture_system.h
/// Fracture bodies inside a game's own btDiscreteDynamicsWorld.
///
/// The hook: the system installs Bullet's pre-tick callback (keeping and calling first any
/// pre-tick callback the game had set; the world's user info pointer and the post-tick
/// callback are left alone) and adds one btActionInterface, by which the callback finds the
/// system. Every Bullet substep (the fixed step of stepSimulation) the pre-tick callback runs,
/// before Bullet integrates the rigid bodies:
///   1. pieces marked at the previous substep become btRigidBody shards (added to the world,
///      with applyGravity(), at the state they have now);
///   2. the rigid bodies whose bounds overlap a fracture body's are gathered, and FCL's dynamic
///      AABB tree of the boundary tetrahedra gives the candidate nodes;
///   3. the FEM advances by the Bullet substep in as many substeps as stability needs; in each,
///      penalty contact forces act on the nodes and, equal and opposite, on copies of the
///      touching rigid bodies that are sub-cycled along, so a fast rigid body moves during the
///      FEM's small steps;
///   4. each touching rigid body is given the net contact impulse as a force and torque
///      (applyCentralForce/applyTorque), which Bullet integrates in this same substep;
///   5. new pieces are reported, and small or settled ones marked for hand-off.
/// If the game replaces the pre-tick callback after the system attached, the action notices on
/// the next substep, chains the new callback and re-installs the hook.

#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <BulletCollision/BroadphaseCollision/btBroadphaseProxy.h>

#include "bullet_fracture/bullet/fracture_body.h"
#include "bullet_fracture/bullet/precision.h"
#include "bullet_fracture/bullet/rigid_shard.h"
#include "bullet_fracture/tet_mesh.h"
#include "bullet_fracture/world.h"
#include "bullet_fracture/world_def.h"

class btDiscreteDynamicsWorld;
class btDynamicsWorld;

BF_BULLET_BEGIN

class TickHook;
class RigidCoupling;
class MultipointContact;
class RestingContact;

/// Penalty contact between FEM nodes and Bullet rigid bodies.
struct ContactDef {
  /// Contact stiffness as a fraction of the stiffest spring the FEM substep h can integrate:
  /// k = stiffness * m (2 / h)^2 with m the reduced mass of node and rigid body, (0, 0.25].
  /// Higher is harder contact (less penetration) with less stability margin.
  double stiffness = 0.1;
  /// Kinetic over static friction coefficient, (0, 1].
  double kineticRatio = 0.8;
  /// Extra distance, metres, within which nodes are gathered as candidates (>= 0).
  double margin = 0.005;
  /// Implicit integrator only: a node farther than `margin` from a rigid body that the start
  /// velocities would carry into it within the substep gets a contact spring too (a rigid
  /// body crossing the margin within one long tick tunnels in otherwise). Such a look-ahead
  /// spring only ever pushes: the substep is solved again without the ones that would pull
  /// at its end state (at most bf::ExternalEndCheck::kMaxRounds solves). Off by default for
  /// now: the changed impacts can leave new shards overlapping the body they came from, and
  /// the contact pushing them out makes energy (README, "Still to come").
  bool lookAhead = false;
  /// Implicit integrator only: a node or rigid corner within `margin` of the other side that
  /// the start velocities do not carry in is a one-sided spring out of the system unless the
  /// substep's end state would put it inside; then the substep is solved again with it (at
  /// most bf::ExternalEndCheck::kMaxRounds solves). Without it a body set down at rest on
  /// another falls through one long tick's worth of gravity before any contact acts (2.7 mm
  /// at 1/60 s), and a box landing on a slab's faces spins up on the uneven push-out.
  bool speculative = true;
  /// The fastest a node or face is pushed out of a dynamic rigid body it overlaps, m/s (> 0)
  /// (PhysX's maxDepenetrationVelocity is the same bound). The approach velocity is still
  /// stopped in full; only the depth already there is removed at this speed. Static and
  /// kinematic bodies are not limited.
  /// Implicit integrator: a long substep's stiff spring would remove the whole depth in one
  /// step, and the rigid body's rotation is linearised over that step: the push, off its
  /// centre, spins it, the linearisation's error makes new depth, and a small shard born
  /// overlapping the crater it came from spins up. The depth each spring sees is capped at this
  /// speed times the substep, except for a body held by its ground contacts where the push
  /// would not throw it off faster (supportDamping).
  /// Explicit integrator: a contact first found deeper than its approach over the last
  /// substep explains (a shard born overlapping its crater, a body placed inside) keeps that
  /// excess as an allowance its spring leaves out, shrinking at this speed; without it the
  /// short substep's stiff springs threw a 20 g box born 4 mm deep out at 5.6 m/s.
  double maxPushVelocity = 0.05;
  /// A dynamic rigid body the FEM touches is also held by its Bullet contacts with static and
  /// kinematic bodies (the ground) while the coupling moves it: each contact point a damper on
  /// the point's velocity relative to that body, of this many times the rigid body's effective
  /// mass there per substep (dimensionless, >= 0; 0 leaves them out). It only pushes, and along
  /// the surface only within the contact's Coulomb limit. Without it the FEM drove a small box
  /// it rested on into the ground (Bullet pushed it back after the coupling, every tick) and
  /// sank through it or squirted it out. Bullet's own solver still acts on those contacts
  /// afterwards; the damper holds the body within the coupling's step only. The implicit
  /// integrator then also pushes out a held body's depth beyond maxPushVelocity in full (it
  /// carries a load there, which a capped spring cannot) unless that would throw the body off
  /// faster than maxPushVelocity.
  double supportDamping = 1000.0;
};

/// Which pieces become Bullet rigid bodies.
struct ShardDef {
  bool enabled = true;  ///< false: every piece stays a FEM body
  /// A piece with fewer elements than this becomes rigid as soon as it separates (>= 0). So
  /// does the largest piece once the body has broken: a body whose last piece is below this
  /// is handed on whole and left empty (fem().elementCount() == 0; it steps as nothing).
  int maxTets = 16;
  /// A piece (of a body in several pieces) whose elastic energy per unit mass stays below this,
  /// J/kg, for settleTime seconds becomes rigid (>= 0; 0 disables the rule).
  double settleEnergy = 1e-3;
  double settleTime = 0.25;  ///< seconds (>= 0)
  /// A piece whose volume is at least this fraction of its convex hull's becomes one
  /// btConvexHullShape; a less convex piece a btCompoundShape of convex parts, (0, 1].
  double convexity = 0.95;
  /// Tetrahedra per convex part of a compound (>= 1). 1 is exact (each tet its own hull): a
  /// part of several tets is their hull and may cover space the rest of the body fills, which
  /// the contact then pushes apart.
  int tetsPerPart = 1;
  double collisionMargin = 0.001;  ///< Bullet collision margin of shard shapes, metres (>= 0)
  /// Bullet's damping of every shard (btRigidBody::setDamping): the fraction of its linear
  /// velocity it loses per second, in [0, 1]. 0, Bullet's default: shards fly and slide freely.
  double linearDamping = 0.0;
  /// The same for its angular velocity, in [0, 1] (0, Bullet's default).
  double angularDamping = 0.0;
  /// Bullet's sleeping thresholds of every shard (btRigidBody::setSleepingThresholds): a shard
  /// slower than both for Bullet's deactivation time (gDeactivationTime, 2 s), with every body
  /// it touches, goes to sleep. Linear, m/s (>= 0; Bullet's default 0.8). 0 keeps it awake.
  double linearSleepingThreshold = 0.8;
  /// Angular, rad/s (>= 0; Bullet's default 1.0). For a shard of radius r the matching
  /// threshold of surface speed is r times this: a 2 cm shard turning at 1 rad/s moves its
  /// corners at 2 cm/s.
  double angularSleepingThreshold = 1.0;
  /// The shard's own sleep test, besides Bullet's (RigidShard::addSleepTest): a shard whose
  /// centre of mass and the ends of its two longest axes each stay within a sphere of radius
  /// sleepSpeed * sleepTime for sleepTime wants sleep whatever its velocities (a shard jammed
  /// among others is kicked to several rad/s every tick and goes nowhere). As Bullet's rule, it
  /// sleeps only together with every body it touches. m/s (>= 0; 0 leaves the test out; Jolt
  /// Physics' default point velocity 0.03 m/s).
  double sleepSpeed = 0.03;
  double sleepTime = 0.5;  ///< seconds (> 0; Jolt's default time before sleep 0.5 s)
  int collisionGroup = btBroadphaseProxy::DefaultFilter;  ///< broadphase group of shards
  int collisionMask = btBroadphaseProxy::AllFilter;       ///< broadphase mask of shards
};

/// A fracture body asleep (bf::SleepDef) as a static body in Bullet's own solver, until it wakes.
/// Awake, a fracture body's contacts with rigid bodies are the coupling's springs, and Bullet
/// solves the rigid bodies' contacts with each other after them, apart: shards jammed in a
/// crater were pushed out of its walls by the one and back by the other every tick, jittered
/// for ever and kept everything awake (the shatter benchmark's slab slept at none of its eleven
/// impact points, and its shards at five). Held, the body does not move; its contacts are Bullet
/// contact points made every tick from the coupling's exact geometry (its surface nodes against
/// the rigid shapes, the shapes' corners and the deepest points of their smooth parts under its
/// surface faces), solved with everything else. An overlap a contact already has when the body
/// is held is left as it is (a shard's hull covering part of its crater); only deeper is pushed
/// out. It wakes when a rigid body that did not touch it when it was held comes within reach of
/// it, when one that did moves where it touches (sliding, coming down; not rolling) with more
/// kinetic energy than would give the whole body its sleep speed (1/2 M v_sleep^2), when a
/// kinematic body moves against it, or when its FEM wakes (a constraint, a force, another
/// fracture body). The FEM keeps the load it had when it fell asleep; what rests on it is
/// carried by Bullet's solver. Manifolds live within a tick: Bullet's own manifold list never
/// holds one between stepSimulation calls.
struct RestingDef {
  bool enabled = true;  ///< false: a sleeping body is woken by any awake rigid body within reach
  /// Bullet's rolling friction (a lever arm, metres, >= 0; the larger of this and the rigid
  /// body's own) of the held contacts. Awake, the body's viscosity damps what rolls on it; held
  /// rigid, a ball rocks to and fro in a crater for ever (2-4 cm/s), and wakes it.
  double rollingFriction = 0.002;
};

/// Settings of a FractureSystem, validated where it is made.
struct FractureSystemDef {
  bf::IntegratorDef integrator;     ///< the FEM's substeps inside each Bullet substep
  double guardSingularValue = 0.6;  ///< inversion guard (bf::WorldDef)
  int threads = 1;                  ///< threads for the FEM's element loops (bf::WorldDef), >= 1
  ContactDef contact;               ///< FEM-rigid contact
  /// Contact between fracture bodies and between the pieces of one (bf::WorldDef::contact).
  bf::FemContactDef femContact;
  ShardDef shards;                  ///< rigid hand-off
  int collisionGroup = btBroadphaseProxy::DefaultFilter;  ///< broadphase group of fracture bodies
  int collisionMask = btBroadphaseProxy::AllFilter;       ///< broadphase mask of fracture bodies
  /// Turns on Bullet's multipoint contact manifolds for convex shapes against planes in the
  /// world's btDefaultCollisionConfiguration (setPlaneConvexMultipointIterations) while the
  /// system lives, and restores the previous setting when it is destroyed. It applies to every
  /// body of the world. With Bullet's default single new point per tick, a light shard on the
  /// ground at 1/60 s ticks rocks on one corner after another and never rests (a 0.9 g
  /// tetrahedron still tumbled at 6-13 rad/s after 3 s), and the coupling's ground supports
  /// (ContactDef::supportDamping) are as lopsided as the manifold. No effect on other collision
  /// configurations.
  bool multipointPlanes = true;
  /// The same for convex shapes against each other (setConvexConvexMultipointIterations): off
  /// by default, since every shard pair pays for it (about 1 ms of a 16 ms frame in the shatter
  /// benchmark, whose crater shards it did not calm).
  bool multipointConvex = false;
  RestingDef resting;  ///< a sleeping fracture body in Bullet's own solver
};

/// Defaults, in the style of b2DefaultWorldDef().
FractureSystemDef defaultFractureSystemDef();
/// Throws bf::Error naming the field if a setting is out of range.
void validateFractureSystemDef(const FractureSystemDef& def);

/// A fracture body's piece count grew.
struct PieceEvent {
  FractureBody* body = nullptr;  ///< the body that broke
  int pieces = 0;                ///< pieces now
  int created = 0;               ///< pieces made since the last event
};

/// Counters of the last Bullet substep.
struct StepStats {
  int femSubsteps = 0;     ///< FEM substeps taken
  int rigidInContact = 0;  ///< rigid bodies with at least one candidate node
  int candidates = 0;      ///< node-rigid candidate pairs
  int activeContacts = 0;  ///< pairs in contact at the last FEM substep
  /// Wall-clock seconds of this substep's parts (timing only, as bf::StepProfile): pieces
  /// marked at the previous substep made into rigid shards,
  double handOffSeconds = 0.0;
  double gatherSeconds = 0.0;  ///< the rigid bodies near each body and their candidate contacts
  /// the FEM's step with the contact forces (femWorld().lastProfile() splits it: its
  /// `listener` part is the coupling's contact forces and rigid bodies' sub-cycling),
  double femSeconds = 0.0;
  double finishSeconds = 0.0;  ///< the rigid bodies' impulses, bounds, piece events, shard marking
  /// Fracture bodies held in Bullet's solver (RestingDef) for this substep, and the contact
  /// points made for them.
  int heldBodies = 0;
  int restingPoints = 0;
};

/// Fracture bodies coupled to one btDiscreteDynamicsWorld. Destroy it before the world.
class FractureSystem {
 public:
  /// Attaches to `world` (see the file comment for the hook). Throws bf::Error if `def` is
  /// invalid or the world already has a FractureSystem.
  explicit FractureSystem(btDiscreteDynamicsWorld& world,
                          const FractureSystemDef& def = defaultFractureSystemDef());
  /// Removes every fracture body's collision object and the shards the system still owns from
  /// the world, restores the game's pre-tick callback and detaches.
  ~FractureSystem();
  FractureSystem(const FractureSystem&) = delete;
  FractureSystem& operator=(const FractureSystem&) = delete;

  /// Adds a body made from `mesh` (in its own frame) and `def`; throws bf::Error naming
  /// `source` for a bad mesh or field. The system owns it until removeBody() or destruction.
  FractureBody& addBody(bf::TetMesh mesh, const FractureBodyDef& def,
                        const std::string& source = "mesh");
  /// Removes and destroys `body` (its collision object leaves the world). Safe between
  /// stepSimulation calls and from the system's own callbacks for another body.
  void removeBody(FractureBody& body);
  /// Bodies, in the order added.
  const std::vector<std::unique_ptr<FractureBody>>& bodies() const { return bodies_; }

  /// Called when a body breaks into more pieces.
  void setPieceCallback(std::function<void(const PieceEvent&)> callback) {
    pieceCallback_ = std::move(callback);
  }
  /// Called when a piece has been handed to Bullet: the body is already in the world and
  /// the callee owns the shard from then on. Without a callback the system keeps it.
  void setShardCallback(std::function<void(std::unique_ptr<RigidShard>)> callback) {
    shardCallback_ = std::move(callback);
  }
  /// Shards the system owns (handed off while no shard callback was set).
  const std::vector<std::unique_ptr<RigidShard>>& shards() const { return shards_; }
  /// Gives up ownership of owned shard `index` (it stays in the world).
  std::unique_ptr<RigidShard> releaseShard(std::size_t index);

  /// The Bullet world.
  btDiscreteDynamicsWorld& world() { return world_; }
  /// The FEM world the bodies live in (gravity follows the Bullet world's).
  const bf::World& femWorld() const { return fem_; }
  /// Settings.
  const FractureSystemDef& def() const { return def_; }
  /// Counters of the last Bullet substep.
  const StepStats& lastStep() const { return stats_; }
  /// Total rigid shards made.
  int rigidShardCount() const { return shardCount_; }

  /// Advances the fracture bodies by one Bullet substep of `dt` seconds. The pre-tick callback
  /// calls it; call it yourself only for a world you step without stepSimulation. It never
  /// throws: an error (the FEM would need more than integrator.max_substeps, a refused step)
  /// must not unwind through Bullet's stepSimulation, so the system stops advancing its bodies,
  /// keeps the message in lastError(), and calls the error callback. clearError() resumes.
  void substep(double dt) noexcept;

  /// Called once when a step fails (see substep()), with the message.
  void setErrorCallback(std::function<void(const std::string&)> callback) {
    errorCallback_ = std::move(callback);
  }
  /// The message of the error that stopped the system, or empty.
  const std::string& lastError() const { return error_; }
  /// Whether an error has stopped the system.
  bool failed() const { return !error_.empty(); }
  /// Forgets the error and lets the bodies advance again.
  void clearError() { error_.clear(); }

 private:
  friend class TickHook;
  void handOffMarked();
  // Makes a rigid shard of every piece in `extracted` (just taken out of `body`).
  void handOff(FractureBody& body, const bf::ExtractedPieces& extracted);
  void markShards(double dt);
  void reportPieces();
  void step(double dt);
  // After Bullet's solver, every tick (the hook's action): the resting contacts' manifolds go.
  void endTick();

  btDiscreteDynamicsWorld& world_;
  FractureSystemDef def_;
  bf::World fem_;
  std::vector<std::unique_ptr<FractureBody>> bodies_;
  std::unique_ptr<MultipointContact> multipoint_;  // null unless def_.multipointPlanes or Convex
  std::unique_ptr<RigidCoupling> coupling_;
  std::unique_ptr<RestingContact> resting_;  // null unless def_.resting.enabled
  std::unique_ptr<TickHook> hook_;
  std::function<void(const PieceEvent&)> pieceCallback_;
  std::function<void(std::unique_ptr<RigidShard>)> shardCallback_;
  std::function<void(const std::string&)> errorCallback_;
  std::string error_;
  std::vector<std::unique_ptr<RigidShard>> shards_;
  struct Marked {
    FractureBody* body;
    std::int32_t firstElement;  // identifies the piece
  };
  std::vector<Marked> marked_;
  struct Settling {
    FractureBody* body;
    std::int32_t firstElement;
    double since;
  };
  std::vector<Settling> settling_;
  StepStats stats_;
  int shardCount_ = 0;
  double time_ = 0.0;
};

BF_BULLET_END
