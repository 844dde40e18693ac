#include "bullet_fracture/world.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "bullet_fracture/error.h"

namespace bf {

World::World(const WorldDef& def) : def_(def) {
  validateWorldDef(def_);
  if (def_.ground.enabled) def_.ground.normal.normalize();
}

FemBody& World::addBody(TetMesh mesh, const BodyDef& def, const std::string& source) {
  bodies_.push_back(std::make_unique<FemBody>(std::move(mesh), def, source));
  return *bodies_.back();
}

double World::substep() const {
  if (def_.integrator.fixedDt > 0.0) return def_.integrator.fixedDt;
  double dt = std::numeric_limits<double>::infinity();
  for (const auto& b : bodies_) dt = std::min(dt, b->stableTimeStep(&def_.ground));
  return def_.integrator.safety * dt;
}

void World::step(double dt) {
  if (!std::isfinite(dt) || !(dt > 0.0)) {
    std::ostringstream s;
    s << "World::step: dt must be a positive finite time in seconds (got " << dt << ")";
    throw Error(s.str());
  }
  if (bodies_.empty()) {
    time_ += dt;
    return;
  }
  const double h = substep();
  // The small tolerance keeps a frame that is an exact multiple of h from taking one extra.
  const double count = std::ceil(dt / h * (1.0 - 1e-12));
  if (!(count <= static_cast<double>(def_.integrator.maxSubstepsPerStep))) {
    std::ostringstream s;
    s << "World::step: " << count << " substeps of " << h << " s needed for " << dt
      << " s, more than integrator.max_substeps = " << def_.integrator.maxSubstepsPerStep;
    throw Error(s.str());
  }
  const long n = std::max(1L, static_cast<long>(count));
  const double hs = dt / static_cast<double>(n);
  ForceContext ctx;
  ctx.gravity = def_.gravity;
  ctx.ground = &def_.ground;
  ctx.dt = hs;
  ctx.guardSingularValue = def_.guardSingularValue;
  const double t0 = time_;
  for (long i = 0; i < n; ++i) {
    const double t = t0 + static_cast<double>(i) * hs;
    for (auto& b : bodies_) b->substep(t, hs, def_.integrator.scheme, ctx);
  }
  substeps_ += n;
  time_ = t0 + dt;
}

}  // namespace bf
