// What sleeping saves (not a test: run with `make bench`, or
// `build/tests/bf_bench --benchmark_filter=Sleep`): 20 boxes on the ground, of which 18 rest
// and 2 are thrown into the ground again at the start of every timed interval. Timed: the
// kick and 10 frames of 1/60 s. With sleep:1 (every switch at its default) the 18 resting
// boxes sleep; with sleep:0 (SleepDef::enabled false) all 20 are stepped. Compare the times.
#include <benchmark/benchmark.h>

#include <cstdint>
#include <string>

#include "bullet_fracture/world.h"

namespace {

void BM_SleepTwentyBoxesTwoHit(benchmark::State& state) {
  const bool sleep = state.range(0) != 0;
  bf::WorldDef wd = bf::defaultWorldDef();
  wd.ground.enabled = true;
  bf::World world(wd);
  bf::BodyDef def = bf::defaultBodyDef();
  def.material = bf::materialFromYoung(1000.0, 1e5, 0.3, 0.0, 5.0);
  def.material.toughness = 1e12;  // breakable in principle: each awake body runs a fracture pass
  def.sleep.enabled = sleep;
  for (int i = 0; i < 20; ++i) {
    def.name = "box" + std::to_string(i);
    def.position = bf::Vec3(0.2 * (i % 5), 0.05, 0.2 * (i / 5));  // resting on the ground
    world.addBody(bf::makeBoxMesh(bf::Vec3(0.1, 0.1, 0.1), {4, 4, 4}), def);
  }
  for (int f = 0; f < 90; ++f) world.step(1.0 / 60.0);  // 1.5 s: settled (and asleep with sleep:1)
  long tets = 0;
  for (const auto& b : world.bodies()) tets += b->elementCount();
  const std::int64_t skipped0 = world.skippedBodySubsteps(), substeps0 = world.substepCount();
  for (auto _ : state) {
    for (int k = 0; k < 2; ++k) {  // the two struck boxes: thrown down into the ground
      bf::FemBody& b = *world.bodies()[static_cast<std::size_t>(k)];
      b.velocities().colwise() = bf::Vec3(0.3, -1.5, 0.0);
    }
    for (int f = 0; f < 10; ++f) world.step(1.0 / 60.0);
    benchmark::ClobberMemory();
  }
  const double bodySubsteps = 20.0 * static_cast<double>(world.substepCount() - substeps0);
  state.counters["asleep"] = world.sleepingBodyCount();
  state.counters["skipped_fraction"] =
      static_cast<double>(world.skippedBodySubsteps() - skipped0) / bodySubsteps;
  state.counters["tets"] = static_cast<double>(tets);
}
BENCHMARK(BM_SleepTwentyBoxesTwoHit)->Arg(1)->Arg(0)->ArgName("sleep")->Unit(benchmark::kMillisecond);

}  // namespace
