// Issue 6's figure: a 10k-tet slab shattered by a ball, with coupling, in ms per 1/60 s frame
// (target <= 16.7 ms on one core). Not a test: run `build/tests/bf_shatter_bench`.
//
// The scene is demos/scenes/ball_on_slab.json refined to 10,368 tets (24 x 3 x 24 cells): a
// glass_soft slab (E = 10 MPa, psi = 100) on a Bullet ground plane, struck at 3 m/s by a 4.1 kg
// Bullet sphere, with a toughness low enough that it shatters. The scene is built and stepped up
// to the first contact untimed (one Bullet substep of 1/240 s at a time); then 15 frames of
// stepSimulation(1/60, 10, 1/240) (0.25 s after impact) are timed, wall clock, and the time per
// frame is reported (UseManualTime): the time inside stepSimulation, not the progress line's
// energy sums over the slab. Counters: pieces and rigid shards at the end, FEM substeps
// per frame; each frame's time is also printed on stderr as it ends, because an explicit
// frame takes tens of seconds (its substep is set by the slivers fracture makes).
// `--benchmark_filter=frames:1` times the impact frame only; `frames:120` runs on for 2 s, to see
// whether the shards left in the crater come to rest (their kinetic energy in the progress lines,
// and how many Bullet has put to sleep).
// `frames:360` runs on for 6 s. BM_ShatterSettle/ballx_mm:X runs 360 frames at each impact point:
// counter quiet_from_frame is the frame from which the slab, the ball and every shard stay
// asleep (361: never), ms_last_second the mean frame time over the last 60 frames.
// BM_ShatterImpactPoint/ballx_mm:X runs the implicit `tick:60` 15 frames with the ball striking
// X mm off the slab's centre in x (-40 to 60; the figure's run strikes at 20): the figure holds
// at that point only (README, "A 10k-tet slab shattered by a ball").
// `tick:60` runs Bullet (and so the implicit FEM) at one 1/60 s tick per frame instead of four
// 1/240 s ticks; the approach is stepped at 1/240 s either way. Progress lines also give the
// ball's height and speed, CG iterations per solve, the slab's energies and the rigid shards'
// kinetic energy and fastest spin. For ablations, BF_NO_FEMCONTACT=1 turns off contact between
// pieces, BF_NO_SHARDS=1 the rigid hand-off, BF_NO_MULTIPOINT=1 Bullet's multipoint manifolds
// against planes (FractureSystemDef::multipointPlanes), BF_MULTIPOINT_CONVEX=1 turns them on
// between convex shapes too (multipointConvex), BF_NO_SUPPORTS=1 the rigid bodies' ground supports
// in the coupling (contact.supportDamping = 0), BF_CG_TOLERANCE=x sets integrator.cg_tolerance
// (default 1e-4), BF_IMPLICIT_DT=x integrator.implicit_dt (default 1/60 s; 0.0041667 gives
// four FEM substeps in each 1/60 s tick), BF_COARSE_REUSE=n integrator.coarse_reuse
// (default 4; 1 rebuilds the preconditioner's coarse space every Newton iteration),
// BF_SHARD_SLEEP_SPEED=x shards.sleepSpeed (default 0.03; 0 leaves the shards' own sleep test
// out), BF_NO_RESTING=1 the sleeping slab held in Bullet's solver (FractureSystemDef::resting),
// BF_ROLLING=x resting.rollingFriction (default 0.002 m), and
// BF_STIFFNESS_REUSE=x integrator.stiffness_reuse (default 1e-4; 0 computes every element's
// Newton blocks every time). Each line
// ends with the frame's minor page faults (fresh memory touched): on this machine's VM each
// costs about 11 us when the page is first written, under 1 us when bf::populatePages maps it
// in with others (rusage counts both alike; `perf stat -e exceptions:page_fault_user` counts
// the first kind alone).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>

#include <sys/resource.h>

#include "bullet_fracture/bullet/fracture_system.h"
#include "bullet_fracture/material.h"
#include "bullet_fracture/tet_mesh.h"
#include "support/bullet_scene.h"

namespace {

// Where a frame's time went, summed over its Bullet ticks (FractureSystem::lastStep() and the
// FEM world's lastProfile() after each tick, from Bullet's post-tick callback), seconds.
struct FrameParts {
  const bf::bullet::FractureSystem* system = nullptr;
  double handOff = 0, gather = 0, coupling = 0, finish = 0, contact = 0, fracture = 0, assembly = 0, solve = 0,
         bodies = 0;
  static void tick(btDynamicsWorld* world, btScalar) {
    auto* p = static_cast<FrameParts*>(world->getWorldUserInfo());
    const bf::bullet::StepStats& st = p->system->lastStep();
    const bf::StepProfile& fp = p->system->femWorld().lastProfile();
    p->handOff += st.handOffSeconds;
    p->gather += st.gatherSeconds;
    p->finish += st.finishSeconds;
    p->coupling += fp.listener;
    p->contact += fp.contact;
    p->bodies += fp.bodies;
    p->fracture += fp.fracture;
    p->assembly += fp.assembly;
    p->solve += fp.solve;
  }
};

// Minor page faults of the process so far: a frame that touches fresh memory pays for each (a
// few microseconds apiece on a virtual machine).
long minorFaults() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_minflt;
}

constexpr double kToughness = 5.0;  // newtons: the 10k-tet slab shatters (100 N only cracks it)

// One run of `frames` timed frames: explicit or implicit, on `threads` threads, Bullet at
// `ticks` ticks per second, the ball dropped at x = ballX (m) from the slab's centre.
void shatterRun(benchmark::State& state, bool implicit, int threads, int kFrames, int ticks, double ballX) {
  double femSubsteps = 0.0, pieces = 0.0, shards = 0.0, tets = 0.0, faults = 0.0, quietFrom = 0.0, lastSecond = 0.0;
  double awakeEnd = 0.0, slabAwakeEnd = 0.0, ballAwakeEnd = 0.0;
  for (auto _ : state) {
    bf::test::BulletScene scene;
    scene.ground(0.0);
    bf::bullet::FractureSystemDef sd = bf::bullet::defaultFractureSystemDef();
    sd.integrator.safety = 0.5;  // as the scene
    sd.threads = threads;
    if (implicit) sd.integrator.type = bf::IntegratorType::Implicit;
    if (std::getenv("BF_NO_FEMCONTACT")) sd.femContact.enabled = false;
    if (std::getenv("BF_NO_SHARDS")) sd.shards.enabled = false;
    if (std::getenv("BF_NO_MULTIPOINT")) sd.multipointPlanes = false;
    if (std::getenv("BF_MULTIPOINT_CONVEX")) sd.multipointConvex = true;
    if (std::getenv("BF_NO_SUPPORTS")) sd.contact.supportDamping = 0.0;
    if (std::getenv("BF_NO_RESTING")) sd.resting.enabled = false;
    if (const char* r = std::getenv("BF_ROLLING")) sd.resting.rollingFriction = std::atof(r);
    if (const char* tol = std::getenv("BF_CG_TOLERANCE")) sd.integrator.cgTolerance = std::atof(tol);
    if (const char* dt = std::getenv("BF_IMPLICIT_DT")) sd.integrator.implicitDt = std::atof(dt);
    if (const char* k = std::getenv("BF_COARSE_REUSE")) sd.integrator.coarseReuse = std::atoi(k);
    if (const char* k = std::getenv("BF_STIFFNESS_REUSE")) sd.integrator.stiffnessReuse = std::atof(k);
    bf::bullet::FractureSystem system(scene.world, sd);
    bf::bullet::FractureBodyDef def = bf::bullet::defaultFractureBodyDef();
    bf::Material m = bf::materialPreset("glass_soft");
    const double e = 1e7, nu = m.poissonRatio();
    m.mu = e / (2.0 * (1.0 + nu));
    m.lambda = e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu));
    m.psi = 100.0;
    m.toughness = kToughness;
    def.body.material = m;
    def.body.position = bf::Vec3(0, 0.02, 0);
    def.body.fracture.snapDistance = 0.45;
    def.body.fracture.snapEdge = 0.45;
    def.body.fracture.qualityFloor = 0.3;
    def.friction = 0.5;
    def.restitution = 0.0;
    if (const char* v = std::getenv("BF_SHARD_SLEEP_SPEED")) sd.shards.sleepSpeed = std::atof(v);
    bf::bullet::FractureBody& slab =
        system.addBody(bf::makeBoxMesh(bf::Vec3(0.4, 0.04, 0.4), {24, 3, 24}), def);
    btRigidBody* ball = scene.add(std::make_unique<btSphereShape>(btScalar(0.05)), 4.11,
                                  btVector3(btScalar(ballX), btScalar(0.14), btScalar(0.01)),
                                  btVector3(0, -3, 0));
    ball->setFriction(btScalar(0.5));
    ball->setRestitution(0);
    const btScalar sub = btScalar(1.0 / 240.0);
    // Untimed: up to the first contact (the ball's bottom within the contact margin of the top).
    const double reach = 0.04 + 0.005 + 0.05;
    int approach = 0;
    for (; approach < 240 && ball->getCenterOfMassPosition().y() > reach; ++approach)
      scene.world.stepSimulation(sub, 1, sub);
    std::fprintf(stderr, "approach: %d Bullet substeps of 1/240 s (untimed), then %d frames timed\n", approach, kFrames);
    const std::int64_t subBefore = system.femWorld().substepCount();
    const long faultsBefore = minorFaults();
    double stepSeconds = 0.0;  // in stepSimulation only, not in the progress line's sums
    FrameParts parts;
    parts.system = &system;
    scene.world.setInternalTickCallback(&FrameParts::tick, &parts, false);
    int lastAwake = 0;  // the last frame that ended with anything awake (slab, ball or shard)
    int asleep = 0;     // shards asleep at the end of the last frame
    double lastSecondSeconds = 0.0;
    for (int f = 0; f < kFrames; ++f) {
      parts = FrameParts{};
      parts.system = &system;
      const auto a = std::chrono::steady_clock::now();
      const std::int64_t s0 = system.femWorld().substepCount();
      const bf::ImplicitStats is0 = slab.fem().implicitStats();
      const bf::FemContactStats cs0 = system.femWorld().contactStats();
      const long faults0 = minorFaults();
      scene.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / ticks));
      const double frameSeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count();
      stepSeconds += frameSeconds;
      if (f >= kFrames - 60) lastSecondSeconds += frameSeconds;
      // Progress on stderr: a frame can take seconds.
      const bf::ImplicitStats& is = slab.fem().implicitStats();
      const bf::FemContactStats& cs = system.femWorld().contactStats();
      // The rigid shards' kinetic energy (translation and rotation) and fastest spin: a shard
      // left in the crater should come to rest, not spin up (README, "Still to come").
      double shardEnergy = 0.0, shardSpin = 0.0;
      int settled = 0;
      asleep = 0;
      for (const auto& shard : system.shards()) {
        asleep += shard->body()->isActive() ? 0 : 1;
        settled += shard->sleepTestHolds() ? 1 : 0;
        shardEnergy += bf::test::rigidKineticEnergy(*shard->body());
        shardSpin = std::max(shardSpin, static_cast<double>(shard->body()->getAngularVelocity().length()));
      }
      std::fprintf(stderr,
                   "frame %2d: %9.1f ms, %6lld FEM substeps, %4d pieces, %4d shards (%d asleep, %d settled), ball y %.4f m vy %.3f m/s, "
                   "CG/solve %.1f (%ld solves, %ld unconverged, %ld coarse builds, %.0f%% blocks reused), KE slab %.3g J ball %.3g J shards %.3g J (spin up to %.0f rad/s), "
                   "elastic %.3g J, page faults %ld; ms: shards made %.1f, gather %.1f, coupling %.1f, finish %.1f, "
                   "FEM contact %.1f (%ld pairs tested, %ld overlapping, %ld lists, %ld trees), bodies %.1f (fracture %.1f, "
                   "assembly %.1f, CG %.1f)\n",
                   f + 1, 1e3 * frameSeconds,
                   static_cast<long long>(system.femWorld().substepCount() - s0), slab.fem().pieceCount(),
                   system.rigidShardCount(), asleep, settled, static_cast<double>(ball->getCenterOfMassPosition().y()),
                   static_cast<double>(ball->getLinearVelocity().y()),
                   is.newtonIterations > is0.newtonIterations
                       ? static_cast<double>(is.cgIterations - is0.cgIterations) /
                             static_cast<double>(is.newtonIterations - is0.newtonIterations)
                       : 0.0,
                   is.newtonIterations - is0.newtonIterations, is.cgUnconverged - is0.cgUnconverged, is.coarseBuilds - is0.coarseBuilds,
                   100.0 * static_cast<double>(is.elementBlocksReused - is0.elementBlocksReused) /
                       std::max(1.0, static_cast<double>(is.elementBlocksReused - is0.elementBlocksReused +
                                                         is.elementBlocks - is0.elementBlocks)),
                   slab.fem().kineticEnergy(), 0.5 * 4.11 * static_cast<double>(ball->getLinearVelocity().length2()),
                   shardEnergy, shardSpin, slab.fem().elasticEnergy(), minorFaults() - faults0, 1e3 * parts.handOff,
                   1e3 * parts.gather, 1e3 * parts.coupling, 1e3 * parts.finish, 1e3 * parts.contact,
                   cs.pairsTested - cs0.pairsTested, cs.contacts - cs0.contacts, cs.listBuilds - cs0.listBuilds,
                   cs.treeBuilds - cs0.treeBuilds, 1e3 * parts.bodies,
                   1e3 * parts.fracture, 1e3 * parts.assembly, 1e3 * parts.solve);
      if (asleep < static_cast<int>(system.shards().size()) || !slab.fem().isSleeping() || ball->isActive())
        lastAwake = f + 1;
    }
    quietFrom = lastAwake + 1;
    awakeEnd = static_cast<double>(system.shards().size()) - asleep;
    slabAwakeEnd = slab.fem().isSleeping() ? 0 : 1;
    ballAwakeEnd = ball->isActive() ? 1 : 0;
    lastSecond = 1e3 * lastSecondSeconds / std::min(60, kFrames);
    state.SetIterationTime(stepSeconds / kFrames);
    femSubsteps = static_cast<double>(system.femWorld().substepCount() - subBefore) / kFrames;
    faults = static_cast<double>(minorFaults() - faultsBefore) / kFrames;
    pieces = slab.fem().pieceCount();
    shards = system.rigidShardCount();
    tets = slab.fem().elementCount();
    if (!system.lastError().empty()) state.SkipWithError(system.lastError().c_str());
  }
  state.counters["fem_substeps_per_frame"] = femSubsteps;
  state.counters["pieces"] = pieces;
  state.counters["shards"] = shards;
  state.counters["tets_end"] = tets;
  state.counters["page_faults_per_frame"] = faults;
  state.counters["quiet_from_frame"] = quietFrom;  // everything asleep from this frame to the end
  state.counters["ms_last_second"] = lastSecond;   // mean frame time over the last 60 frames
  state.counters["awake_shards_end"] = awakeEnd;   // at the end: shards awake, the slab, the ball
  state.counters["slab_awake_end"] = slabAwakeEnd;
  state.counters["ball_awake_end"] = ballAwakeEnd;
}

// The figure's run: state.range(0) = 0 explicit, 1 implicit; state.range(1) = threads;
// state.range(2) = frames timed (15: the 0.25 s of the figure; 1: the impact frame alone, a
// quicker look); state.range(3) = Bullet ticks per second: 240 (the scene's 1/240 s, one FEM
// coupling step each), or 60 for the implicit integrator at one substep per frame. The ball
// strikes 2 cm off the slab's centre in x.
void BM_ShatterFrame(benchmark::State& state) {
  shatterRun(state, state.range(0) == 1, static_cast<int>(state.range(1)), static_cast<int>(state.range(2)),
             state.range(3) > 0 ? static_cast<int>(state.range(3)) : 240, 0.02);
}

// The same implicit 15 frames at one 1/60 s tick, one thread, with the ball striking elsewhere:
// state.range(0) = its x offset from the slab's centre, mm (the figure's run is at 20). Brittle
// fracture is chaotic, and the cost per frame follows the pieces and shards a blow makes.
void BM_ShatterImpactPoint(benchmark::State& state) {
  shatterRun(state, true, 1, 15, 60, 1e-3 * static_cast<double>(state.range(0)));
}

// The implicit run of BM_ShatterImpactPoint for 360 frames (6 s): whether the crater comes to
// rest (counter quiet_from_frame: the slab, the ball and every shard asleep from that frame on;
// past the end if never) and what a frame then costs (ms_last_second).
void BM_ShatterSettle(benchmark::State& state) {
  shatterRun(state, true, 1, 360, 60, 1e-3 * static_cast<double>(state.range(0)));
}

BENCHMARK(BM_ShatterSettle)
    ->DenseRange(-40, 60, 10)
    ->ArgName("ballx_mm")
    ->UseManualTime()
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond);

BENCHMARK(BM_ShatterImpactPoint)
    ->DenseRange(-40, 60, 10)
    ->ArgName("ballx_mm")
    ->UseManualTime()
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond);

BENCHMARK(BM_ShatterFrame)
    ->ArgsProduct({{0, 1}, {1, 2}, {1, 15}, {240}})
    ->Args({1, 1, 1, 60})
    ->Args({1, 1, 15, 60})
    ->Args({1, 2, 15, 60})
    ->Args({1, 1, 120, 60})
    ->Args({1, 1, 120, 240})
    ->Args({1, 1, 360, 60})
    ->ArgNames({"implicit", "threads", "frames", "tick"})
    ->UseManualTime()
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond);

}  // namespace
BENCHMARK_MAIN();
