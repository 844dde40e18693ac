#include "study/native_run.h"

#include <cmath>
#include <cstdio>
#include <ctime>

#include "study/cpu_clock.h"
#include "bullet_fracture/error.h"
#include "bullet_fracture/world.h"

namespace bf::study {

namespace {

WorldDef worldDef(const ProblemSetup& p, const NativeConfig& c) {
  WorldDef wd = defaultWorldDef();
  wd.gravity = p.gravity;
  wd.ground.enabled = p.ground;
  wd.ground.friction = p.groundFriction;
  wd.ground.dampingRatio = p.groundDampingRatio;
  wd.integrator.type = c.type;
  if (c.type == IntegratorType::Implicit) {
    wd.integrator.implicitDt = c.dt;
    wd.integrator.newtonIterations = c.newtonIterations;
  } else {
    wd.integrator.fixedDt = c.dt;
    wd.integrator.safety = c.safety;
    wd.integrator.allowUnstableDt = c.allowUnstable;
    wd.integrator.errorTolerance = c.errorTolerance;
  }
  return wd;
}

FemBody& addBody(World& world, const ProblemSetup& p) {
  BodyDef def = defaultBodyDef();
  def.name = problemName(p.kind);
  def.material = p.material;
  def.fracture = p.fracture;
  if (p.clamp) {
    NodeConstraintDef clamp;
    clamp.regionMin = p.clampMin;
    clamp.regionMax = p.clampMax;
    def.constraints.push_back(clamp);
  }
  FemBody& b = world.addBody(p.mesh, def, problemName(p.kind));
  if (p.initialVelocity.cols() > 0) b.velocities() = p.initialVelocity;
  return b;
}

}  // namespace

double nativeStableStep(const ProblemSetup& p) {
  NativeConfig c;
  World world(worldDef(p, c));
  const FemBody& b = addBody(world, p);
  return b.stableTimeStep(p.ground ? &world.def().ground : nullptr);
}

Trajectory runNative(const ProblemSetup& p, const NativeConfig& c) {
  World world(worldDef(p, c));
  FemBody& b = addBody(world, p);
  const double h = c.type == IntegratorType::Explicit && c.dt == 0.0 ? world.substep() : c.dt;
  const long n = std::max(1L, std::lround(p.duration / h));
  Trajectory tr;
  tr.t.reserve(static_cast<std::size_t>(n));
  tr.value.reserve(static_cast<std::size_t>(n));
  for (long i = 0; i < n; ++i) {
    const double t0 = threadCpu();
    try {
      world.step(h);
    } catch (const Error& e) {
      tr.cpuSeconds += threadCpu() - t0;
      tr.stable = false;
      tr.note = e.what();
      break;
    }
    tr.cpuSeconds += threadCpu() - t0;
    const Points& x = b.nodes().positions;
    const double drift = (x - b.nodes().restPositions).cwiseAbs().maxCoeff();
    if (!(drift < p.blowUpDisplacement)) {
      tr.stable = false;
      tr.note = "blew up: a node moved more than the problem's limit from rest";
      break;
    }
    tr.t.push_back(world.time());
    tr.value.push_back(p.observe(b.nodes().restPositions, x, b.nodes().mass));
  }
  tr.simulated = world.time();
  tr.steps = static_cast<long>(world.substepCount());
  tr.pieces = b.pieceCount();
  if (c.type == IntegratorType::Implicit && b.implicitStats().newtonIterations > 0) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "CG %.1f per solve",
                  static_cast<double>(b.implicitStats().cgIterations) /
                      static_cast<double>(b.implicitStats().newtonIterations));
    tr.note = buf;
  }
  return tr;
}

}  // namespace bf::study
