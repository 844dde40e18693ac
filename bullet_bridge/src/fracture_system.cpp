#include "bullet_fracture/bullet/fracture_system.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <sstream>
#include <vector>

#include <BulletDynamics/Dynamics/btDiscreteDynamicsWorld.h>

#include "bullet_fracture/error.h"
#include "bullet_fracture/scoped_timer.h"
#include "bullet_math.h"
#include "multipoint_contact.h"
#include "resting_contact.h"
#include "rigid_coupling.h"
#include "shard_builder.h"
#include "tick_hook.h"

BF_BULLET_BEGIN

namespace {

void require(bool ok, const std::string& field, const std::string& what, double value) {
  if (ok) return;
  std::ostringstream s;
  s << field << ": " << what << " (got " << value << ")";
  throw Error(s.str());
}

bf::WorldDef femWorldDef(const FractureSystemDef& def, const btVector3& gravity) {
  bf::WorldDef wd = bf::defaultWorldDef();
  wd.gravity = toEigen(gravity);
  wd.ground.enabled = false;  // the ground is a Bullet body like any other
  wd.integrator = def.integrator;
  // Bullet's ticks are btScalar: a 1/60 s tick in float is 4e-8 longer than 1/60 s in double,
  // and would take two implicit substeps of 1/120 s where one of implicit_dt = 1/60 s is meant.
  wd.integrator.implicitDt *= 1.0 + 1e-6;
  wd.guardSingularValue = def.guardSingularValue;
  wd.contact = def.femContact;
  wd.threads = def.threads;
  return wd;
}

}  // namespace

FractureSystemDef defaultFractureSystemDef() { return FractureSystemDef{}; }

void validateFractureSystemDef(const FractureSystemDef& def) {
  bf::validateWorldDef(femWorldDef(def, btVector3(0, 0, 0)));
  const ContactDef& c = def.contact;
  require(std::isfinite(c.stiffness) && c.stiffness > 0.0 && c.stiffness <= 0.25, "contact.stiffness",
          "must lie in (0, 0.25]", c.stiffness);
  require(std::isfinite(c.kineticRatio) && c.kineticRatio > 0.0 && c.kineticRatio <= 1.0,
          "contact.kinetic_ratio", "must lie in (0, 1]", c.kineticRatio);
  require(std::isfinite(c.margin) && c.margin >= 0.0, "contact.margin", "must be a distance >= 0, metres",
          c.margin);
  require(std::isfinite(c.maxPushVelocity) && c.maxPushVelocity > 0.0, "contact.max_push_velocity",
          "must be a speed > 0, m/s", c.maxPushVelocity);
  require(std::isfinite(c.supportDamping) && c.supportDamping >= 0.0, "contact.support_damping", "must be >= 0",
          c.supportDamping);
  const ShardDef& s = def.shards;
  require(s.maxTets >= 0, "shards.max_tets", "must be >= 0", s.maxTets);
  require(std::isfinite(s.settleEnergy) && s.settleEnergy >= 0.0, "shards.settle_energy",
          "must be >= 0, J/kg", s.settleEnergy);
  require(std::isfinite(s.settleTime) && s.settleTime >= 0.0, "shards.settle_time", "must be >= 0, seconds",
          s.settleTime);
  require(std::isfinite(s.convexity) && s.convexity > 0.0 && s.convexity <= 1.0, "shards.convexity",
          "must lie in (0, 1]", s.convexity);
  require(s.tetsPerPart >= 1, "shards.tets_per_part", "must be >= 1", s.tetsPerPart);
  require(std::isfinite(s.collisionMargin) && s.collisionMargin >= 0.0, "shards.collision_margin",
          "must be >= 0, metres", s.collisionMargin);
  require(std::isfinite(s.linearDamping) && s.linearDamping >= 0.0 && s.linearDamping <= 1.0,
          "shards.linear_damping", "must lie in [0, 1], per second", s.linearDamping);
  require(std::isfinite(s.angularDamping) && s.angularDamping >= 0.0 && s.angularDamping <= 1.0,
          "shards.angular_damping", "must lie in [0, 1], per second", s.angularDamping);
  require(std::isfinite(s.linearSleepingThreshold) && s.linearSleepingThreshold >= 0.0,
          "shards.linear_sleeping_threshold", "must be a speed >= 0, m/s", s.linearSleepingThreshold);
  require(std::isfinite(s.angularSleepingThreshold) && s.angularSleepingThreshold >= 0.0,
          "shards.angular_sleeping_threshold", "must be >= 0, rad/s", s.angularSleepingThreshold);
  require(std::isfinite(s.sleepSpeed) && s.sleepSpeed >= 0.0, "shards.sleep_speed", "must be a speed >= 0, m/s",
          s.sleepSpeed);
  require(std::isfinite(s.sleepTime) && s.sleepTime > 0.0, "shards.sleep_time", "must be > 0, seconds",
          s.sleepTime);
  require(std::isfinite(def.resting.rollingFriction) && def.resting.rollingFriction >= 0.0,
          "resting.rolling_friction", "must be a length >= 0, metres", def.resting.rollingFriction);
}

FractureSystem::FractureSystem(btDiscreteDynamicsWorld& world, const FractureSystemDef& def)
    : world_(world), def_(def), fem_((validateFractureSystemDef(def), femWorldDef(def, world.getGravity()))) {
  if (def_.multipointPlanes || def_.multipointConvex)
    multipoint_ = std::make_unique<MultipointContact>(world_, def_.multipointPlanes, def_.multipointConvex);
  coupling_ = std::make_unique<RigidCoupling>(world_, def_);
  if (def_.resting.enabled) resting_ = std::make_unique<RestingContact>(world_, def_);
  fem_.setSubstepListener(coupling_.get());
  hook_ = std::make_unique<TickHook>(world_, *this);
}

FractureSystem::~FractureSystem() {
  hook_.reset();
  resting_.reset();  // its manifolds released, before the bodies they name leave
  for (const auto& b : bodies_) world_.removeCollisionObject(b->collisionObject());
  shards_.clear();  // each removes its body from the world
  multipoint_.reset();  // the world's manifold settings as they were
}

FractureBody& FractureSystem::addBody(bf::TetMesh mesh, const FractureBodyDef& def,
                                      const std::string& source) {
  require(std::isfinite(def.friction) && def.friction >= 0.0, source + ": friction", "must be >= 0",
          def.friction);
  require(std::isfinite(def.restitution) && def.restitution >= 0.0 && def.restitution <= 1.0,
          source + ": restitution", "must lie in [0, 1]", def.restitution);
  bf::FemBody& fem = fem_.addBody(std::move(mesh), def.body, source);
  auto body = std::make_unique<FractureBody>(fem, def);
  body->lastPieceCount_ = fem.pieceCount();
  world_.addCollisionObject(body->collisionObject(), def_.collisionGroup, def_.collisionMask);
  bodies_.push_back(std::move(body));
  return *bodies_.back();
}

void FractureSystem::removeBody(FractureBody& body) {
  const auto it = std::find_if(bodies_.begin(), bodies_.end(),
                               [&](const std::unique_ptr<FractureBody>& b) { return b.get() == &body; });
  if (it == bodies_.end()) throw Error("FractureSystem::removeBody: the body is not in this system");
  if (resting_) resting_->forget(&body);
  world_.removeCollisionObject(body.collisionObject());
  coupling_->forget(&body);
  marked_.erase(std::remove_if(marked_.begin(), marked_.end(), [&](const Marked& m) { return m.body == &body; }),
                marked_.end());
  settling_.erase(std::remove_if(settling_.begin(), settling_.end(),
                                 [&](const Settling& s) { return s.body == &body; }),
                  settling_.end());
  const bf::FemBody& fem = body.fem();
  bodies_.erase(it);
  fem_.removeBody(fem);
}

std::unique_ptr<RigidShard> FractureSystem::releaseShard(std::size_t index) {
  if (index >= shards_.size()) throw Error("FractureSystem::releaseShard: index out of range");
  std::unique_ptr<RigidShard> s = std::move(shards_[index]);
  shards_.erase(shards_.begin() + static_cast<std::ptrdiff_t>(index));
  return s;
}

void FractureSystem::substep(double dt) noexcept {
  stats_ = StepStats{};
  time_ += dt;
  if (bodies_.empty() || failed()) return;
  try {
    step(dt);
  } catch (const std::exception& e) {
    error_ = e.what();
    if (error_.empty()) error_ = "FractureSystem: unknown error";
    for (const auto& b : bodies_) b->fem().clearExternalForces();
    if (errorCallback_) {
      try {
        errorCallback_(error_);
      } catch (...) {
        // The game's callback must not unwind through Bullet either.
      }
    }
  } catch (...) {
    error_ = "FractureSystem: unknown error";
  }
}

void FractureSystem::step(double dt) {
  stats_.handOffSeconds = stats_.gatherSeconds = stats_.femSeconds = stats_.finishSeconds = 0.0;
  {
    const bf::ScopedTimer timer(stats_.handOffSeconds);
    fem_.setGravity(toEigen(world_.getGravity()));
    handOffMarked();
  }
  {
    const bf::ScopedTimer timer(stats_.gatherSeconds);
    if (resting_) resting_->beforeStep(dt);
    // One implicit FEM substep for this Bullet substep (the count World::step takes; the
    // coupling sets no substep limit of its own, so gathering does not change it).
    const bool single = def_.integrator.type == bf::IntegratorType::Implicit && fem_.implicitSubsteps(dt) == 1.0;
    coupling_->gather(bodies_, dt, fem_.def().gravity, single);
    stats_.rigidInContact = coupling_->proxyCount();
    stats_.candidates = coupling_->candidateCount();
  }
  {
    const bf::ScopedTimer timer(stats_.femSeconds);
    const std::int64_t before = fem_.substepCount();
    fem_.step(dt);
    stats_.femSubsteps = static_cast<int>(fem_.substepCount() - before);
    stats_.activeContacts = coupling_->activeCount();
  }
  const bf::ScopedTimer timer(stats_.finishSeconds);
  coupling_->finish(dt);
  for (const auto& b : bodies_) b->updateBounds();
  reportPieces();
  markShards(dt);
  if (resting_) {
    resting_->afterStep(bodies_);
    stats_.heldBodies = resting_->heldCount();
    stats_.restingPoints = resting_->pointCount();
  }
}

void FractureSystem::endTick() {
  coupling_->endTick();
  if (resting_) resting_->endTick();
}

void FractureSystem::reportPieces() {
  for (const auto& b : bodies_) {
    const int now = b->fem().pieceCount();
    if (now > b->lastPieceCount_ && pieceCallback_) {
      PieceEvent e;
      e.body = b.get();
      e.pieces = now;
      e.created = now - b->lastPieceCount_;
      pieceCallback_(e);
    }
    b->lastPieceCount_ = now;
  }
}

void FractureSystem::markShards(double dt) {
  (void)dt;
  const ShardDef& sd = def_.shards;
  if (!sd.enabled) return;
  std::vector<Settling> settling;
  for (const auto& b : bodies_) {
    const bf::FemBody& fem = b->fem();
    // A body in one piece is left alone until it has broken: then a remnant below maxTets
    // goes too (its few elements, squeezed between shards, are no use as FEM).
    if (!b->def().rigidShards || fem.elementCount() == 0 || (fem.pieceCount() < 2 && b->rigidShards_ == 0))
      continue;
    const std::vector<std::int32_t>& pieceOf = fem.pieceOf();
    const int np = fem.pieceCount();
    std::vector<std::int32_t> first(static_cast<std::size_t>(np), -1), size(static_cast<std::size_t>(np), 0);
    for (std::size_t e = 0; e < pieceOf.size(); ++e) {
      const auto p = static_cast<std::size_t>(pieceOf[e]);
      if (first[p] < 0) first[p] = static_cast<std::int32_t>(e);
      ++size[p];
    }
    // The largest piece stays the FEM body unless it is below maxTets too and the body has
    // broken (cracked, or shed a shard already).
    const auto largest = static_cast<std::size_t>(std::max_element(size.begin(), size.end()) - size.begin());
    if (size[largest] < sd.maxTets && (fem.fractureStats().events > 0 || b->rigidShards_ > 0)) {
      for (std::size_t p = 0; p < first.size(); ++p) marked_.push_back({b.get(), first[p]});
      continue;
    }
    std::vector<double> energy;
    std::vector<bf::PieceInfo> info;
    // The settle rule looks at the pieces besides the largest: a body in one piece (its shards
    // gone) needs no energies (a pass over every element each substep).
    if (sd.settleEnergy > 0.0 && np > 1) {
      energy = fem.pieceElasticEnergies();
      info = fem.pieces();
    }
    for (std::size_t p = 0; p < first.size(); ++p) {
      if (p == largest) continue;
      bool mark = size[p] < sd.maxTets;
      if (!mark && sd.settleEnergy > 0.0) {
        if (energy[p] < sd.settleEnergy * info[p].mass) {
          double since = time_;
          for (const Settling& s : settling_)
            if (s.body == b.get() && s.firstElement == first[p]) since = s.since;
          if (time_ - since >= sd.settleTime) mark = true;
          else settling.push_back({b.get(), first[p], since});
        }
      }
      if (mark) marked_.push_back({b.get(), first[p]});
    }
  }
  settling_ = std::move(settling);
}

void FractureSystem::handOffMarked() {
  if (marked_.empty()) return;
  std::vector<Marked> marked = std::move(marked_);
  marked_.clear();
  std::vector<std::uint8_t> done(marked.size(), 0);
  std::vector<std::size_t> mine;
  std::vector<int> pieces;
  std::vector<std::uint8_t> listed;
  for (std::size_t i = 0; i < marked.size(); ++i) {
    if (done[i]) continue;
    FractureBody& body = *marked[i].body;
    bf::FemBody& fem = body.fem();
    mine.clear();
    for (std::size_t j = i; j < marked.size(); ++j)
      if (marked[j].body == &body) {
        done[j] = 1;
        mine.push_back(j);
      }
    const auto valid = [&](std::size_t j) {
      return marked[j].firstElement >= 0 && marked[j].firstElement < fem.elementCount();
    };
    // The marked pieces by the labels they were marked with (marking ends the previous step,
    // so they still hold), all in one extraction: one pass over the body.
    if (fem.elementCount() == 0) continue;
    pieces.clear();
    listed.assign(static_cast<std::size_t>(fem.pieceCount()), 0);
    for (std::size_t j : mine) {
      if (!valid(j)) continue;
      const int piece = fem.pieceOf()[static_cast<std::size_t>(marked[j].firstElement)];
      if (listed[static_cast<std::size_t>(piece)]) continue;
      listed[static_cast<std::size_t>(piece)] = 1;
      pieces.push_back(piece);
    }
    if (pieces.empty()) continue;
    coupling_->handOverLoads(&body, listed);
    handOff(body, fem.extractPieces(pieces));
  }
  for (const auto& b : bodies_) b->updateBounds();
}

void FractureSystem::handOff(FractureBody& body, const bf::ExtractedPieces& extracted) {
  bf::FemBody& fem = body.fem();
  coupling_->remapNodes(&body, extracted.nodeMap);
  body.lastPieceCount_ = fem.pieceCount();
  for (const bf::ExtractedPiece& piece : extracted.pieces) {
    std::unique_ptr<RigidShard> shard =
        buildShard(piece, def_.shards, body.def().friction, body.def().restitution, &world_, nullptr);
    shard->setSourceName(body.name());
    if (piece.mass.sum() > 0.0) shard->setRestCentroid(piece.restPositions * piece.mass / piece.mass.sum());
    world_.addRigidBody(shard->body(), def_.shards.collisionGroup, def_.shards.collisionMask);
    if (def_.shards.sleepSpeed > 0.0) shard->addSleepTest(def_.shards.sleepSpeed, def_.shards.sleepTime);
    // stepSimulation applied gravity before its substeps; a body added now needs its own.
    shard->body()->applyGravity();
    ++shardCount_;
    ++body.rigidShards_;
    if (shardCallback_) shardCallback_(std::move(shard));
    else shards_.push_back(std::move(shard));
  }
}

BF_BULLET_END
