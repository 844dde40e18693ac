#include "study/study.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>

#include "bullet_fracture/error.h"
#include "study/bullet_run.h"
#include "study/native_run.h"

namespace bf::study {

namespace {

namespace fs = std::filesystem;

ProblemSetup setupFor(const RunSpec& s) {
  switch (s.problem) {
    case ProblemKind::BarWave: return barWave(s.cells[0], s.cells[1]);
    case ProblemKind::Cantilever: return cantilever(s.cells[0], s.cells[1]);
    case ProblemKind::SlabBounce: return slab(s.cells[0], s.cells[1], false);
    case ProblemKind::SlabBreakable: return slab(s.cells[0], s.cells[1], true);
  }
  throw Error("study: unknown problem");
}

RunSpec spec(ProblemKind k, std::array<int, 3> cells, const char* integrator, double dt,
             double safety = 0.5) {
  RunSpec s;
  s.problem = k;
  s.cells = cells;
  s.integrator = integrator;
  s.dt = dt;
  s.safety = safety;
  return s;
}

// The measured quantity of a finished run.
double measure(const ProblemSetup& p, const Trajectory& tr) {
  switch (p.kind) {
    case ProblemKind::BarWave: return measurePeriod(tr);
    case ProblemKind::Cantilever: return measureStaticDeflection(tr);
    case ProblemKind::SlabBounce: return measureBounce(tr, false);
    case ProblemKind::SlabBreakable: return tr.pieces;
  }
  return 0.0;
}

RunResult runOne(const RunSpec& s, const std::map<ProblemKind, double>& references) {
  ProblemSetup p = setupFor(s);
  // "implicit_corotational": the implicit integrator with the corotational linear element.
  const bool corotational = s.integrator == "implicit_corotational";
  if (corotational) p.material.model = ElementModel::Corotational;
  RunResult r;
  r.spec = s;
  r.problem = problemName(s.problem);
  r.tets = p.mesh.tetCount();
  Trajectory tr;
  if (s.integrator == "bullet_neohookean") {
    r.dt = s.dt;
    tr = runBullet(p, s.dt);
  } else {
    NativeConfig c;
    if (s.integrator == "implicit" || corotational) {
      c.type = IntegratorType::Implicit;
      c.dt = s.dt;
    } else if (s.integrator == "explicit" || s.integrator == "explicit_controlled") {
      c.safety = s.safety;
      if (s.integrator == "explicit_controlled") c.errorTolerance = s.errorTolerance;
      if (s.overLimit > 0) {
        c.dt = s.overLimit * nativeStableStep(p);
        c.allowUnstable = true;
      } else {
        c.dt = s.dt;
      }
    } else {
      throw Error("study: unknown integrator '" + s.integrator + "'");
    }
    tr = runNative(p, c);
    r.dt = tr.steps > 0 ? tr.simulated / static_cast<double>(tr.steps) : c.dt;
  }
  r.stable = tr.stable;
  r.steps = tr.steps;
  r.pieces = tr.pieces;
  r.note = tr.note;
  r.cpuPerSimSecond = tr.cpuSeconds / (tr.simulated > 0 ? tr.simulated : p.duration);
  r.measured = tr.stable ? measure(p, tr) : 0.0;
  switch (s.problem) {
    case ProblemKind::BarWave: r.referenceValue = barPeriod(); break;
    case ProblemKind::Cantilever: r.referenceValue = cantileverReferenceDeflection(); break;
    default: {
      const auto it = references.find(s.problem);
      r.referenceValue = it != references.end() ? it->second : r.measured;
    }
  }
  if (!tr.stable || (s.problem != ProblemKind::SlabBounce && r.measured <= 0.0)) {
    r.error = 1.0;
  } else if (s.problem == ProblemKind::SlabBounce) {
    r.error = std::abs(r.measured - r.referenceValue) / slabDropHeight(false);
  } else {
    r.error = std::abs(r.measured - r.referenceValue) / r.referenceValue;
  }
  return r;
}

}  // namespace

std::vector<RunSpec> studyPlan(bool quick) {
  using K = ProblemKind;
  std::vector<RunSpec> plan;
  const double T = barPeriod();
  // Bar wave.
  const std::vector<std::array<int, 3>> bars =
      quick ? std::vector<std::array<int, 3>>{{10, 1, 1}, {20, 1, 1}, {40, 2, 2}}
            : std::vector<std::array<int, 3>>{{10, 1, 1}, {20, 1, 1}, {40, 2, 2}, {80, 4, 4}};
  const std::vector<double> barDt = quick ? std::vector<double>{T / 16, T / 64}
                                          : std::vector<double>{T / 8, T / 16, T / 32, T / 64, T / 128};
  const std::vector<double> safeties = quick ? std::vector<double>{0.5} : std::vector<double>{0.9, 0.5, 0.25};
  for (const auto& c : bars) {
    for (double s : safeties) plan.push_back(spec(K::BarWave, c, "explicit", 0.0, s));
    for (double h : barDt) plan.push_back(spec(K::BarWave, c, "implicit", h));
    for (double h : barDt) plan.push_back(spec(K::BarWave, c, "implicit_corotational", h));
    for (double h : barDt) plan.push_back(spec(K::BarWave, c, "bullet_neohookean", h));
  }
  RunSpec unstable = spec(K::BarWave, bars[0], "explicit", 0.0);
  unstable.overLimit = 2.0;
  plan.push_back(unstable);
  // Cantilever.
  const std::vector<std::array<int, 3>> beams =
      quick ? std::vector<std::array<int, 3>>{{10, 1, 1}, {20, 2, 2}}
            : std::vector<std::array<int, 3>>{{10, 1, 1}, {20, 2, 2}, {40, 4, 4}};
  const std::vector<double> beamDt = quick ? std::vector<double>{1.0 / 60, 1.0 / 240}
                                           : std::vector<double>{1.0 / 30, 1.0 / 60, 1.0 / 240, 1.0 / 960};
  for (const auto& c : beams) {
    for (double s : quick ? std::vector<double>{0.5} : std::vector<double>{0.9, 0.5})
      plan.push_back(spec(K::Cantilever, c, "explicit", 0.0, s));
    for (double h : beamDt) plan.push_back(spec(K::Cantilever, c, "implicit", h));
    for (double h : beamDt) plan.push_back(spec(K::Cantilever, c, "implicit_corotational", h));
    for (double h : beamDt) plan.push_back(spec(K::Cantilever, c, "bullet_neohookean", h));
  }
  // Slabs: the finest mesh at a quarter of the stability limit is the reference.
  const std::vector<std::array<int, 3>> slabs =
      quick ? std::vector<std::array<int, 3>>{{6, 1, 6}, {12, 2, 12}}
            : std::vector<std::array<int, 3>>{{6, 1, 6}, {12, 2, 12}, {24, 4, 24}};
  const std::vector<double> slabDt = quick ? std::vector<double>{1.0 / 60, 1.0 / 240}
                                           : std::vector<double>{1.0 / 60, 1.0 / 240, 1.0 / 960};
  for (K k : {K::SlabBounce, K::SlabBreakable}) {
    RunSpec ref = spec(k, slabs.back(), "explicit", 0.0, 0.25);
    ref.reference = true;
    plan.push_back(ref);
    for (const auto& c : slabs) {
      plan.push_back(spec(k, c, "explicit", 0.0, 0.5));
      // The bounce is where the explicit substep's own error shows (the ground spring's onset):
      // error control there, at half the stability limit.
      if (k == K::SlabBounce)
        for (double tol : quick ? std::vector<double>{1e-3} : std::vector<double>{1e-2, 1e-3, 1e-4}) {
          RunSpec controlled = spec(k, c, "explicit_controlled", 0.0, 0.5);
          controlled.errorTolerance = tol;
          plan.push_back(controlled);
        }
      for (double h : slabDt) plan.push_back(spec(k, c, "implicit", h));
      if (k == K::SlabBounce)  // Bullet has no fracture: no breakable rows
        for (double h : slabDt) plan.push_back(spec(k, c, "bullet_neohookean", h));
    }
  }
  return plan;
}

std::vector<RunResult> runStudy(const std::vector<RunSpec>& plan, bool progress) {
  std::map<ProblemKind, double> references;
  std::vector<RunResult> out(plan.size());
  std::vector<bool> done(plan.size(), false);
  auto run = [&](std::size_t i) {
    out[i] = runOne(plan[i], references);
    if (plan[i].reference) references[plan[i].problem] = out[i].measured;
    done[i] = true;
    if (progress) {
      const RunResult& r = out[i];
      std::printf("%-15s %-18s dt %-10.3g tets %-6d error %-10.3g cpu/sim %-9.3g %s%s\n",
                  r.problem.c_str(), r.spec.integrator.c_str(), r.dt, r.tets, r.error,
                  r.cpuPerSimSecond, r.stable ? "stable" : "UNSTABLE", r.spec.reference ? " (reference)" : "");
      std::fflush(stdout);
    }
  };
  for (std::size_t i = 0; i < plan.size(); ++i)
    if (plan[i].reference) run(i);
  for (std::size_t i = 0; i < plan.size(); ++i)
    if (!done[i]) run(i);
  return out;
}

void writeTradeCsv(const std::string& path, const std::vector<RunResult>& results) {
  std::ofstream out(path);
  if (!out) throw Error(path + ": cannot write");
  out << "problem,integrator,dt,tets,error,cpu_s_per_sim_s,stable,measured,reference,pieces,steps,note\n";
  char line[512];
  for (const RunResult& r : results) {
    std::string note = r.note;
    for (char& ch : note)
      if (ch == ',' || ch == '\n' || ch == '"') ch = ';';
    std::snprintf(line, sizeof line, "%s,%s,%.6g,%d,%.6g,%.6g,%d,%.9g,%.9g,%d,%ld,%s\n",
                  r.problem.c_str(), r.spec.integrator.c_str(), r.dt, r.tets, r.error,
                  r.cpuPerSimSecond, r.stable ? 1 : 0, r.measured, r.referenceValue, r.pieces,
                  r.steps, note.c_str());
    out << line;
  }
  out.close();
  if (!out) throw Error(path + ": cannot write");
}

void prepareOutputDir(const std::string& dir) {
  if (dir.empty()) throw Error("--out: empty directory name");
  std::error_code ec;
  if (fs::exists(dir, ec) && !fs::is_directory(dir, ec))
    throw Error(dir + ": exists and is not a directory");
  fs::create_directories(dir, ec);
  if (ec) throw Error(dir + ": cannot create directory: " + ec.message());
  if (access(dir.c_str(), W_OK) != 0) throw Error(dir + ": directory is not writable");
}

bool plotTrade(const std::string& csv, const std::string& png, std::string& why) {
  // Debian's interpreter, where python3-matplotlib installs (a python3 earlier on PATH, such
  // as a pyenv shim, would not see it).
  const std::string python = access("/usr/bin/python3", X_OK) == 0 ? "/usr/bin/python3" : "python3";
  if (std::system((python + " -c 'import matplotlib' > /dev/null 2>&1").c_str()) != 0) {
    why = "python3-matplotlib is missing (scripts/install-deps.sh installs it): trade.png not drawn";
    return false;
  }
  const std::string cmd = python + " '" + BF_PLOT_SCRIPT + "' '" + csv + "' '" + png + "'";
  if (std::system(cmd.c_str()) != 0) {
    why = "scripts/plot-trade.py failed: trade.png not drawn";
    return false;
  }
  return true;
}

}  // namespace bf::study
