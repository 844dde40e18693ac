#include <cmath>
#include <sstream>

#include <Eigen/Geometry>

#include "bullet_fracture/body_def.h"
#include "bullet_fracture/error.h"
#include "bullet_fracture/world_def.h"

namespace bf {

WorldDef defaultWorldDef() { return WorldDef{}; }

BodyDef defaultBodyDef() { return BodyDef{}; }

Mat3 rotationFromEulerDegrees(const Vec3& degrees) {
  const Vec3 r = degrees * (M_PI / 180.0);
  return (Eigen::AngleAxisd(r.z(), Vec3::UnitZ()) * Eigen::AngleAxisd(r.y(), Vec3::UnitY()) *
          Eigen::AngleAxisd(r.x(), Vec3::UnitX()))
      .toRotationMatrix();
}

namespace {

[[noreturn]] void fail(const std::string& field, const std::string& rule, double value) {
  std::ostringstream s;
  s << field << ": " << rule << " (got " << value << ")";
  throw Error(s.str());
}

void finite(const std::string& field, double v) {
  if (!std::isfinite(v)) fail(field, "must be a finite number", v);
}

}  // namespace

void validateWorldDef(const WorldDef& def) {
  for (int a = 0; a < 3; ++a) finite("gravity[" + std::to_string(a) + "]", def.gravity[a]);
  const GroundDef& g = def.ground;
  if (g.enabled) {
    for (int a = 0; a < 3; ++a) finite("ground.normal[" + std::to_string(a) + "]", g.normal[a]);
    if (!(g.normal.norm() > 1e-12)) fail("ground.normal", "must be a non-zero vector", g.normal.norm());
    finite("ground.height", g.height);
    finite("ground.friction", g.friction);
    if (!(g.friction >= 0.0)) fail("ground.friction", "must be non-negative", g.friction);
    finite("ground.stiffness", g.stiffness);
    if (!(g.stiffness > 0.0)) fail("ground.stiffness", "must be positive, 1/s^2", g.stiffness);
    finite("ground.damping_ratio", g.dampingRatio);
    if (!(g.dampingRatio >= 0.0 && g.dampingRatio <= 1.0))
      fail("ground.damping_ratio", "must lie in [0, 1]", g.dampingRatio);
  }
  const FemContactDef& c = def.contact;
  finite("contact.stiffness", c.stiffness);
  if (!(c.stiffness > 0.0 && c.stiffness <= 1.0)) fail("contact.stiffness", "must lie in (0, 1]", c.stiffness);
  finite("contact.damping_ratio", c.dampingRatio);
  if (!(c.dampingRatio >= 0.0 && c.dampingRatio <= 1.0))
    fail("contact.damping_ratio", "must lie in [0, 1]", c.dampingRatio);
  finite("contact.friction", c.friction);
  if (!(c.friction >= 0.0)) fail("contact.friction", "must be non-negative", c.friction);
  const IntegratorDef& in = def.integrator;
  finite("integrator.dt", in.fixedDt);
  if (!(in.fixedDt >= 0.0)) fail("integrator.dt", "must be positive, seconds (or null for automatic)", in.fixedDt);
  finite("integrator.safety", in.safety);
  if (!(in.safety > 0.0 && in.safety <= 1.0)) fail("integrator.safety", "must lie in (0, 1]", in.safety);
  if (in.maxSubstepsPerStep < 1)
    fail("integrator.max_substeps", "must be at least 1", static_cast<double>(in.maxSubstepsPerStep));
  if (in.type != IntegratorType::Explicit && in.type != IntegratorType::Implicit)
    fail("integrator.type", "must be explicit or implicit", static_cast<double>(in.type));
  finite("integrator.implicit_dt", in.implicitDt);
  if (!(in.implicitDt > 0.0)) fail("integrator.implicit_dt", "must be positive, seconds", in.implicitDt);
  if (in.newtonIterations < 1)
    fail("integrator.newton_iterations", "must be at least 1", in.newtonIterations);
  finite("integrator.cg_tolerance", in.cgTolerance);
  if (!(in.cgTolerance > 0.0 && in.cgTolerance < 1.0))
    fail("integrator.cg_tolerance", "must lie in (0, 1)", in.cgTolerance);
  if (in.cgMaxIterations < 1)
    fail("integrator.cg_max_iterations", "must be at least 1", in.cgMaxIterations);
  if (in.coarseReuse < 1) fail("integrator.coarse_reuse", "must be at least 1", in.coarseReuse);
  finite("integrator.stiffness_reuse", in.stiffnessReuse);
  if (!(in.stiffnessReuse >= 0.0 && in.stiffnessReuse <= 0.1))
    fail("integrator.stiffness_reuse", "must lie in [0, 0.1]", in.stiffnessReuse);
  finite("integrator.error_tolerance", in.errorTolerance);
  if (!(in.errorTolerance >= 0.0))
    fail("integrator.error_tolerance", "must be a speed >= 0, m/s (0: off)", in.errorTolerance);
  if (in.errorTolerance > 0.0 && in.fixedDt > 0.0)
    fail("integrator.error_tolerance", "needs automatic substeps (integrator.dt null), not a fixed one",
         in.errorTolerance);
  finite("guard_singular_value", def.guardSingularValue);
  if (!(def.guardSingularValue > 0.0 && def.guardSingularValue < 1.0))
    fail("guard_singular_value", "must lie in (0, 1)", def.guardSingularValue);
  if (def.threads < 1) fail("threads", "must be at least 1", def.threads);
}

}  // namespace bf
