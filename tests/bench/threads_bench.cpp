// Speed-up of a step on WorldDef::threads threads (not a test: run with `make bench`, or
// `build/tests/bf_bench --benchmark_filter=Threads`). Wall-clock time (UseRealTime): compare
// threads:2 with threads:1 at the same size. The results are bit-identical for every count
// (tests/threads_test.cpp), so only the time differs.
#include <benchmark/benchmark.h>

#include <cmath>

#include "bullet_fracture/world.h"

namespace {

// A damped, breakable-in-principle box of about `tets` tetrahedra resting on the ground,
// stepped by one substep (explicit) or one backward-Euler substep of 1 ms (implicit).
void threadsStep(benchmark::State& state, bf::IntegratorType type) {
  bf::WorldDef wd = bf::defaultWorldDef();
  wd.ground.enabled = true;
  wd.ground.height = -0.5;
  wd.threads = static_cast<int>(state.range(1));
  wd.integrator.type = type;
  wd.integrator.implicitDt = 1e-3;
  bf::World world(wd);
  const int cells = static_cast<int>(std::lround(std::cbrt(static_cast<double>(state.range(0)) / 6.0)));
  bf::BodyDef def = bf::defaultBodyDef();
  def.material = bf::materialFromYoung(1000.0, 1e6, 0.3, 0.0, 10.0);
  def.material.toughness = 1e12;  // the fracture pass runs (and finds nothing)
  def.velocity = bf::Vec3(0, -1, 0);
  def.angularVelocity = bf::Vec3(0.5, 1, 0);
  def.sleep.enabled = false;
  bf::FemBody& body = world.addBody(bf::makeBoxMesh(bf::Vec3(1, 1, 1), {cells, cells, cells}), def);
  const double h = type == bf::IntegratorType::Implicit ? 1e-3 : world.substep();
  world.step(h);  // buffers sized
  const long cg0 = body.implicitStats().cgIterations;
  for (auto _ : state) {
    world.step(h);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * body.elementCount());
  state.counters["tets"] = body.elementCount();
  if (type == bf::IntegratorType::Implicit)
    state.counters["cg_per_step"] =
        static_cast<double>(body.implicitStats().cgIterations - cg0) / static_cast<double>(state.iterations());
}

void BM_ThreadsExplicitStep(benchmark::State& state) { threadsStep(state, bf::IntegratorType::Explicit); }
void BM_ThreadsImplicitStep(benchmark::State& state) { threadsStep(state, bf::IntegratorType::Implicit); }

// (tets, threads): 24,576 tets (16^3 cells), on one and two threads. A fixed number of steps,
// so that every thread count times the same steps of the same motion (the state, and with it
// the cost of a step, changes as the box lands and spins; with a time budget the faster run
// would also time later steps).
BENCHMARK(BM_ThreadsExplicitStep)
    ->ArgsProduct({{24000, 100000}, {1, 2}})
    ->ArgNames({"tets", "threads"})
    ->Iterations(1000)
    ->UseRealTime()
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_ThreadsImplicitStep)
    ->ArgsProduct({{24000}, {1, 2}})
    ->ArgNames({"tets", "threads"})
    ->Iterations(200)
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace
