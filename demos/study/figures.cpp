#include "study/figures.h"

#include <cmath>
#include <cstdio>
#include <ctime>
#include <vector>

#include "study/cpu_clock.h"
#include "bullet_fracture/world.h"
#include "study/bullet_run.h"
#include "study/native_run.h"
#include "study/problem.h"

namespace bf::study {

namespace {

// One cantilever at one mesh: ours (implicit) and Bullet's at the same step.
nlohmann::json versusBullet(int nx, int nyz, double dt, double duration, bool progress) {
  ProblemSetup p = cantilever(nx, nyz);
  p.duration = duration;
  NativeConfig c;
  c.type = IntegratorType::Implicit;
  c.dt = dt;
  const Trajectory ours = runNative(p, c);
  ProblemSetup pc = p;
  pc.material.model = ElementModel::Corotational;
  const Trajectory corot = runNative(pc, c);
  const Trajectory bullet = runBullet(p, dt);
  const double ref = cantileverReferenceDeflection();
  const double eOurs = std::abs(measureStaticDeflection(ours) - ref) / ref;
  const double eBullet = bullet.stable ? std::abs(measureStaticDeflection(bullet) - ref) / ref : 1.0;
  // Where the tip is at the end: a run that still rings is farther from static than its mean.
  const double fOurs = std::abs(ours.value.back() - ref) / ref;
  const double fBullet = bullet.stable ? std::abs(bullet.value.back() - ref) / ref : 1.0;
  const double sOurs = ours.cpuSeconds / static_cast<double>(ours.steps);
  const double sBullet = bullet.cpuSeconds / static_cast<double>(bullet.steps);
  const double eCorot = std::abs(measureStaticDeflection(corot) - ref) / ref;
  const double fCorot = std::abs(corot.value.back() - ref) / ref;
  const double sCorot = corot.cpuSeconds / static_cast<double>(corot.steps);
  nlohmann::json j = {{"tets", p.mesh.tetCount()},
                      {"cells", {nx, nyz, nyz}},
                      {"dt_s", dt},
                      {"steps", ours.steps},
                      {"ours_integrator", "implicit (backward Euler, 1 Newton iteration, CG 1e-4)"},
                      {"ours_cpu_s_per_step", sOurs},
                      {"ours_tip_error", eOurs},
                      {"ours_final_tip_error", fOurs},
                      {"ours_solver", ours.note},
                      {"bullet_cpu_s_per_step", sBullet},
                      {"bullet_tip_error", eBullet},
                      {"bullet_final_tip_error", fBullet},
                      {"bullet_stable", bullet.stable},
                      {"speedup", sBullet / sOurs},
                      {"corotational_cpu_s_per_step", sCorot},
                      {"corotational_tip_error", eCorot},
                      {"corotational_final_tip_error", fCorot},
                      {"corotational_solver", corot.note},
                      {"corotational_speedup", sBullet / sCorot},
                      {"error_equal_or_better", eOurs <= eBullet * (1 + 1e-9)}};
  if (progress)
    std::printf("vs Bullet: %6d tets, dt %.4g s: ours %.4g s/step (error %.3g, final %.3g, %s), Bullet "
                "%.4g s/step (error %.3g, final %.3g): %.2fx\n",
                p.mesh.tetCount(), dt, sOurs, eOurs, fOurs, ours.note.c_str(), sBullet, eBullet, fBullet, sBullet / sOurs);
  if (progress)
    std::printf("  corotational: %.4g s/step (error %.3g, final %.3g, %s): %.2fx Bullet\n", sCorot,
                eCorot, fCorot, corot.note.c_str(), sBullet / sCorot);
  std::fflush(stdout);
  return j;
}

// CPU seconds of one explicit substep of a free cube of k^3 cells (6 k^3 tets).
nlohmann::json substepCost(int k, bool progress) {
  WorldDef wd = defaultWorldDef();
  wd.ground.enabled = true;  // the README's benchmark substep: damped, with ground
  World world(wd);
  BodyDef def = defaultBodyDef();
  def.material = materialFromYoung(1000, 1e6, 0.3, 0, 1e2);
  def.position = Vec3(0, 0.6, 0);
  FemBody& b = world.addBody(makeBoxMesh(Vec3(1, 1, 1), {k, k, k}), def);
  const double h = world.substep();
  const int tets = b.elementCount();
  const int reps = std::max(10, 4'000'000 / tets);
  world.step(h);  // first substep allocates
  const double t0 = threadCpu();
  for (int r = 0; r < reps; ++r) world.step(h);
  const double per = (threadCpu() - t0) / reps;
  if (progress) {
    std::printf("explicit substep: %7d tets %.4g s (%.1f M tets/s)\n", tets, per, 1e-6 * tets / per);
    std::fflush(stdout);
  }
  return {{"tets", tets}, {"cpu_s_per_substep", per}, {"substeps_timed", reps}};
}

}  // namespace

nlohmann::json measureVersusBullet(bool large, bool progress) {
  nlohmann::json j;
  j["vs_bullet"] = nlohmann::json::array();
  j["vs_bullet_settings"] = bulletSettings();
  const double dt = 1.0 / 60;
  j["vs_bullet"].push_back(versusBullet(20, 3, dt, 2.0, progress));   // 1,080 tets
  j["vs_bullet"].push_back(versusBullet(40, 6, dt, 2.0, progress));   // 8,640 tets
  if (large) j["vs_bullet"].push_back(versusBullet(80, 10, dt, 1.0, progress));  // 48,000 tets
  j["vs_bullet_target"] = "at least 3x faster per step at equal or better cantilever error";
  j["vs_bullet_what"] =
      "the study's cantilever released from rest under gravity, both implicit at dt, CPU "
      "seconds per step averaged over the run (the first steps need the most CG iterations); "
      "tip_error: |mean tip deflection (whole periods of the second half) - Euler-Bernoulli+shear| "
      "/ that; final_tip_error: the same for the last step's deflection (a run that still rings "
      "is farther from static than its mean)";
  return j;
}

nlohmann::json measureFigures(bool large, bool progress) {
  nlohmann::json j = measureVersusBullet(large, progress);
  j["note"] = "CPU seconds of the calling thread; the machine's two cores are shared, so absolute "
              "times vary from run to run, ratios less";

  std::vector<int> ks = {6, 9, 13, 20};
  if (large) ks.push_back(26);
  nlohmann::json pts = nlohmann::json::array();
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (int k : ks) {
    nlohmann::json pnt = substepCost(k, progress);
    const double x = std::log(pnt["tets"].get<double>()), y = std::log(pnt["cpu_s_per_substep"].get<double>());
    sx += x;
    sy += y;
    sxx += x * x;
    sxy += x * y;
    pts.push_back(pnt);
  }
  const double n = static_cast<double>(ks.size());
  const double slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
  j["step_cost_vs_tets"] = {{"points", pts},
                            {"loglog_exponent", slope},
                            {"target_exponent", 1.05},
                            {"meets_target", slope <= 1.05},
                            {"what", "explicit substep (damped, with ground) of a free cube"}};
  if (progress) std::printf("step cost against tets: log-log exponent %.3f (target <= 1.05)\n", slope);
  return j;
}

}  // namespace bf::study
