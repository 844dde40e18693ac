// What sleeping saves in a Bullet world (not a test: run with `make bench`, or
// `build/tests/bf_bullet_bench`): bf_bench's 20 boxes of 384 tets, now fracture bodies on a
// Bullet ground plane (btStaticPlaneShape) stepped by stepSimulation(1/60, 10, 1/240), of which
// 2 are thrown into the ground again at the start of every timed interval. Timed: the kick and
// 10 frames. With sleep:1 the 18 resting boxes sleep: the coupling leaves a sleeping body out of
// its contact with the static ground, so the ground's forces no longer wake it. With sleep:0
// (SleepDef::enabled false) all 20 are stepped and coupled. Compare the times.
#include <benchmark/benchmark.h>

#include <cstdint>
#include <string>
#include <vector>

#include "bullet_fracture/bullet/fracture_system.h"
#include "bullet_fracture/tet_mesh.h"
#include "support/bullet_scene.h"

namespace {

void BM_BulletSleepTwentyBoxesTwoHit(benchmark::State& state) {
  const bool sleep = state.range(0) != 0;
  bf::test::BulletScene scene;
  scene.ground(0.0);
  bf::bullet::FractureSystem system(scene.world, bf::bullet::defaultFractureSystemDef());
  bf::bullet::FractureBodyDef def = bf::bullet::defaultFractureBodyDef();
  def.body.material = bf::materialFromYoung(1000.0, 1e5, 0.3, 0.0, 5.0);
  def.body.material.toughness = 1e12;  // breakable in principle: each awake body runs a fracture pass
  def.body.sleep.enabled = sleep;
  std::vector<bf::bullet::FractureBody*> boxes;
  for (int i = 0; i < 20; ++i) {
    def.body.name = "box" + std::to_string(i);
    def.body.position = bf::Vec3(0.2 * (i % 5), 0.05, 0.2 * (i / 5));  // resting on the ground
    boxes.push_back(&system.addBody(bf::makeBoxMesh(bf::Vec3(0.1, 0.1, 0.1), {4, 4, 4}), def));
  }
  auto frame = [&] { scene.world.stepSimulation(btScalar(1.0 / 60.0), 10, btScalar(1.0 / 240.0)); };
  for (int f = 0; f < 90; ++f) frame();  // 1.5 s: settled (and asleep with sleep:1)
  const bf::World& fem = system.femWorld();
  const std::int64_t skipped0 = fem.skippedBodySubsteps(), substeps0 = fem.substepCount();
  for (auto _ : state) {
    for (int k = 0; k < 2; ++k)  // the two struck boxes: thrown down into the ground
      boxes[static_cast<std::size_t>(k)]->fem().velocities().colwise() = bf::Vec3(0.3, -1.5, 0.0);
    for (int f = 0; f < 10; ++f) frame();
    benchmark::ClobberMemory();
  }
  const double bodySubsteps = 20.0 * static_cast<double>(fem.substepCount() - substeps0);
  state.counters["asleep"] = fem.sleepingBodyCount();
  state.counters["skipped_fraction"] =
      bodySubsteps > 0.0 ? static_cast<double>(fem.skippedBodySubsteps() - skipped0) / bodySubsteps : 0.0;
  if (!system.lastError().empty()) state.SkipWithError(system.lastError().c_str());
}
BENCHMARK(BM_BulletSleepTwentyBoxesTwoHit)->Arg(1)->Arg(0)->ArgName("sleep")->Unit(benchmark::kMillisecond);

}  // namespace
BENCHMARK_MAIN();
