// Throughput of the element force kernel and of a whole explicit substep (not a test: run with
// `make bench`). Reports tets per second as items_per_second.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>

#include "bullet_fracture/fem_body.h"
#include "bullet_fracture/world.h"

namespace {

// A box mesh with about `tets` tetrahedra (six per cell), deformed at random by 1 % of a cell
// so the kernel does real work, with damping on (the general case).
bf::FemBody makeBody(long tets, bool damped) {
  const int cells = static_cast<int>(std::lround(std::cbrt(static_cast<double>(tets) / 6.0)));
  bf::BodyDef def = bf::defaultBodyDef();
  def.material = bf::materialFromYoung(1000.0, 1e6, 0.3, 0.0, damped ? 10.0 : 0.0);
  bf::FemBody body(bf::makeBoxMesh(bf::Vec3(1, 1, 1), {cells, cells, cells}), def);
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double d = 0.01 / cells;
  for (int i = 0; i < body.nodeCount(); ++i)
    for (int a = 0; a < 3; ++a) {
      body.positions()(a, i) += d * u(rng);
      body.velocities()(a, i) = 0.01 * u(rng);
    }
  return body;
}

void BM_ElementForces(benchmark::State& state) {
  bf::FemBody body = makeBody(state.range(0), state.range(1) != 0);
  bf::ForceContext ctx;
  for (auto _ : state) {
    body.computeForces(ctx);
    benchmark::DoNotOptimize(body.nodes().forces.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * body.elementCount());
  state.counters["tets"] = body.elementCount();
}
// (tets, damped): 1k, 100k and 1M tets, with and without damping.
BENCHMARK(BM_ElementForces)
    ->ArgsProduct({{1000, 100000, 1000000}, {1, 0}})
    ->ArgNames({"tets", "damped"})
    ->Unit(benchmark::kMicrosecond);

void BM_ExplicitSubstep(benchmark::State& state) {
  bf::WorldDef wd = bf::defaultWorldDef();
  wd.ground.enabled = true;
  wd.ground.height = -0.5;
  bf::World world(wd);
  const int cells = static_cast<int>(std::lround(std::cbrt(static_cast<double>(state.range(0)) / 6.0)));
  bf::BodyDef def = bf::defaultBodyDef();
  def.material = bf::materialFromYoung(1000.0, 1e6, 0.3, 0.0, 10.0);
  bf::FemBody& body = world.addBody(bf::makeBoxMesh(bf::Vec3(1, 1, 1), {cells, cells, cells}), def);
  const double h = world.substep();
  for (auto _ : state) {
    world.step(h);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * body.elementCount());
  state.counters["tets"] = body.elementCount();
}
BENCHMARK(BM_ExplicitSubstep)->Arg(1000)->Arg(100000)->Arg(1000000)->ArgName("tets")->Unit(benchmark::kMicrosecond);

// The fracture pass on a step where nothing breaks: a stressed, breakable body far below its
// toughness. Compare with BM_ElementForces at the same size (the force loop also pays for
// the bound the pass filters with: BM_ElementForcesWithBound).
bf::FemBody makeBreakable(long tets, double toughness) {
  const int cells = static_cast<int>(std::lround(std::cbrt(static_cast<double>(tets) / 6.0)));
  bf::BodyDef def = bf::defaultBodyDef();
  def.material = bf::materialFromYoung(1000.0, 1e6, 0.3, 0.0, 10.0);
  def.material.toughness = toughness;
  bf::FemBody body(bf::makeBoxMesh(bf::Vec3(1, 1, 1), {cells, cells, cells}), def);
  // 1 % uniform stretch: every element carries stress.
  body.positions() = bf::Mat3(bf::Vec3(1.01, 1.0, 1.0).asDiagonal()) * body.nodes().restPositions;
  return body;
}

void BM_ElementForcesWithBound(benchmark::State& state) {
  bf::FemBody body = makeBreakable(state.range(0), 1e12);
  bf::ForceContext ctx;
  for (auto _ : state) {
    body.computeForces(ctx);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * body.elementCount());
}
BENCHMARK(BM_ElementForcesWithBound)->Arg(1000)->Arg(100000)->ArgName("tets")->Unit(benchmark::kMicrosecond);

void BM_FracturePassNothingBreaks(benchmark::State& state) {
  bf::FemBody body = makeBreakable(state.range(0), 1e12);
  bf::ForceContext ctx;
  body.computeForces(ctx);
  for (auto _ : state) {
    benchmark::DoNotOptimize(body.fracturePass());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * body.elementCount());
}
BENCHMARK(BM_FracturePassNothingBreaks)->Arg(1000)->Arg(100000)->ArgName("tets")->Unit(benchmark::kMicrosecond);

// One split event (random node, random plane) on a body of the given size, all bookkeeping
// included (rest data, masses, stability rows, pieces, change report).
void BM_SplitEvent(benchmark::State& state) {
  bf::FemBody body = makeBreakable(state.range(0), 1e12);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  long splits = 0;
  for (auto _ : state) {
    const int node = std::uniform_int_distribution<int>(0, body.nodeCount() - 1)(rng);
    splits += body.splitNode(node, bf::Vec3(u(rng), u(rng), u(rng))) ? 1 : 0;
  }
  state.counters["made"] = static_cast<double>(splits);
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_SplitEvent)->Arg(1000)->Arg(100000)->ArgName("tets")->Unit(benchmark::kMicrosecond)->Iterations(200);

}  // namespace

BENCHMARK_MAIN();
