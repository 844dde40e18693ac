// Speed-up of a step on WorldDef::threads threads (not a test: run with `make bench`, or
// `build/tests/bf_bench --benchmark_filter=Threads`). Wall-clock time (UseRealTime): compare
// threads:2 with threads:1 at the same size. The results are bit-identical for every count
// (tests/threads_test.cpp), so only the time differs.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <vector>

#include "bullet_fracture/world.h"

namespace {

// A world with one damped, breakable-in-principle box of about `tets` tetrahedra falling onto
// the ground and spinning, on `threads` threads. BF_STIFFNESS_REUSE=x sets
// integrator.stiffness_reuse (the spinning box reuses no element blocks either way).
bf::FemBody& addBox(bf::World& world, long tets) {
  const int cells = static_cast<int>(std::lround(std::cbrt(static_cast<double>(tets) / 6.0)));
  bf::BodyDef def = bf::defaultBodyDef();
  def.material = bf::materialFromYoung(1000.0, 1e6, 0.3, 0.0, 10.0);
  def.material.toughness = 1e12;  // the fracture pass runs (and finds nothing)
  def.velocity = bf::Vec3(0, -1, 0);
  def.angularVelocity = bf::Vec3(0.5, 1, 0);
  def.sleep.enabled = false;
  return world.addBody(bf::makeBoxMesh(bf::Vec3(1, 1, 1), {cells, cells, cells}), def);
}

bf::WorldDef boxWorldDef(int threads, bf::IntegratorType type) {
  bf::WorldDef wd = bf::defaultWorldDef();
  wd.ground.enabled = true;
  wd.ground.height = -0.5;
  wd.threads = threads;
  wd.integrator.type = type;
  wd.integrator.implicitDt = 1e-3;
  if (const char* k = std::getenv("BF_STIFFNESS_REUSE")) wd.integrator.stiffnessReuse = std::atof(k);
  return wd;
}

// One substep (explicit) or one backward-Euler substep of 1 ms (implicit) of the box.
void threadsStep(benchmark::State& state, bf::IntegratorType type) {
  bf::World world(boxWorldDef(static_cast<int>(state.range(1)), type));
  bf::FemBody& body = addBox(world, state.range(0));
  const double h = type == bf::IntegratorType::Implicit ? 1e-3 : world.substep();
  world.step(h);  // buffers sized
  const long cg0 = body.implicitStats().cgIterations;
  const double solve0 = body.implicitStats().solveSeconds, assembly0 = body.implicitStats().assemblySeconds;
  for (auto _ : state) {
    world.step(h);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * body.elementCount());
  state.counters["tets"] = body.elementCount();
  if (type == bf::IntegratorType::Implicit) {
    const auto steps = static_cast<double>(state.iterations());
    state.counters["cg_per_step"] = static_cast<double>(body.implicitStats().cgIterations - cg0) / steps;
    // Wall-clock milliseconds a step in the solves and in making the Newton matrices.
    state.counters["solve_ms"] = 1e3 * (body.implicitStats().solveSeconds - solve0) / steps;
    state.counters["assembly_ms"] = 1e3 * (body.implicitStats().assemblySeconds - assembly0) / steps;
  }
}

void BM_ThreadsExplicitStep(benchmark::State& state) { threadsStep(state, bf::IntegratorType::Explicit); }

// The speed-up itself, measured so that the virtual machine's drift (its speed changes by a
// third within minutes) falls on both thread counts alike: two worlds with the same box, one
// on one thread and one on `threads`, stepped in turn (the order swapped every step), each
// step timed on its own. Their states stay bit-identical, so each pair of steps is the same
// work. Counters: speedup = the one-thread world's total time over the other's; the same
// for the medians of the step times (robust to a step that a preempted core made slow). The
// reported time is the many-thread world's.
void threadsSpeedup(benchmark::State& state, bf::IntegratorType type) {
  const int threads = static_cast<int>(state.range(1));
  bf::World one(boxWorldDef(1, type)), many(boxWorldDef(threads, type));
  addBox(one, state.range(0));
  bf::FemBody& body = addBox(many, state.range(0));
  const double h = type == bf::IntegratorType::Implicit ? 1e-3 : one.substep();
  one.step(h);  // buffers sized
  many.step(h);
  std::vector<double> t1, tn;
  t1.reserve(static_cast<std::size_t>(state.max_iterations));
  tn.reserve(static_cast<std::size_t>(state.max_iterations));
  const auto timed = [h](bf::World& w) {
    const auto t0 = std::chrono::steady_clock::now();
    w.step(h);
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  bool manyFirst = false;
  for (auto _ : state) {
    double a = 0.0, b = 0.0;
    if (manyFirst) {
      b = timed(many);
      a = timed(one);
    } else {
      a = timed(one);
      b = timed(many);
    }
    manyFirst = !manyFirst;
    t1.push_back(a);
    tn.push_back(b);
    state.SetIterationTime(b);
  }
  double s1 = 0.0, sn = 0.0;
  for (std::size_t k = 0; k < t1.size(); ++k) {
    s1 += t1[k];
    sn += tn[k];
  }
  const auto median = [](std::vector<double>& v) {
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  state.counters["tets"] = body.elementCount();
  state.counters["speedup"] = s1 / sn;
  state.counters["speedup_median"] = median(t1) / median(tn);
  state.counters["one_thread_ms"] = 1e3 * s1 / static_cast<double>(t1.size());
}

void BM_ThreadsSpeedupExplicit(benchmark::State& state) { threadsSpeedup(state, bf::IntegratorType::Explicit); }
void BM_ThreadsSpeedupImplicit(benchmark::State& state) { threadsSpeedup(state, bf::IntegratorType::Implicit); }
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
BENCHMARK(BM_ThreadsSpeedupExplicit)
    ->Args({24000, 2})
    ->ArgNames({"tets", "threads"})
    ->Iterations(1000)
    ->UseManualTime()
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_ThreadsSpeedupImplicit)
    ->Args({24000, 2})
    ->ArgNames({"tets", "threads"})
    ->Iterations(200)
    ->UseManualTime()
    ->Unit(benchmark::kMillisecond);
// The same at 105,456 tets (44^3 cells): the figure is for 20k tets or more.
BENCHMARK(BM_ThreadsSpeedupExplicit)
    ->Args({100000, 2})
    ->ArgNames({"tets", "threads"})
    ->Iterations(300)
    ->UseManualTime()
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_ThreadsSpeedupImplicit)
    ->Args({100000, 2})
    ->ArgNames({"tets", "threads"})
    ->Iterations(40)
    ->UseManualTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace
