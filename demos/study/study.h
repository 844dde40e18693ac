#pragma once
/// \file study.h
/// The speed/accuracy study of `fracture-sim study`: reference problems run over integrator x
/// time step x mesh resolution, with this project's explicit and implicit integrators and with
/// Bullet 3.24's own FEM on the same tet meshes. Each run gives an error against the analytic
/// answer (or the finest explicit run where there is none) and its CPU seconds per simulated
/// second. Writes trade.csv, bullet_settings.json and (through scripts/plot-trade.py and
/// python3-matplotlib) trade.png.

#include <array>
#include <string>
#include <vector>

#include "study/problem.h"

namespace bf::study {

/// One configured run.
struct RunSpec {
  ProblemKind problem = ProblemKind::BarWave;  ///< which problem
  std::array<int, 3> cells{};  ///< box cells (bar: x, lateral, lateral; slab: x, y, z)
  /// "explicit", "explicit_controlled" (explicit with error control at `errorTolerance`),
  /// "implicit", "implicit_corotational" (implicit with the corotational linear element) or
  /// "bullet_neohookean"
  std::string integrator;
  /// Step, seconds: implicit and Bullet always; explicit 0 = automatic at `safety`.
  double dt = 0.0;
  double safety = 0.5;         ///< explicit automatic: fraction of the stability limit
  /// Explicit only, > 0: a fixed step of this many times the stability limit, allowed to be
  /// unstable (the study shows what an unstable run looks like).
  double overLimit = 0.0;
  bool reference = false;      ///< the reference run of a problem without an analytic answer
  /// "explicit_controlled" only: IntegratorDef::errorTolerance, m/s (> 0).
  double errorTolerance = 0.0;
};

/// One row of trade.csv.
struct RunResult {
  RunSpec spec;                ///< what was run
  std::string problem;         ///< problemName()
  double dt = 0.0;             ///< step actually used, seconds
  int tets = 0;                ///< elements of the mesh
  /// Relative error, dimensionless, finite and >= 0: bar |T - T_a| / T_a; cantilever
  /// |d - d_EB| / d_EB; slab bounce |h - h_ref| / drop height; breakable slab
  /// |pieces - pieces_ref| / pieces_ref. An unstable run (or one without a measurement) has 1.
  double error = 1.0;
  double cpuPerSimSecond = 0.0;  ///< thread CPU seconds per simulated second
  bool stable = true;          ///< false: blew up or was refused
  double measured = 0.0;       ///< the measured quantity (s, m, m or pieces)
  double referenceValue = 0.0; ///< what it is compared with (same unit)
  int pieces = 1;              ///< connected pieces at the end
  long steps = 0;              ///< steps (substeps) taken
  std::string note;            ///< solver statistics, or why it stopped
};

/// The plan of `fracture-sim study` (`quick`: the < 2 minute subset) as a list of runs.
std::vector<RunSpec> studyPlan(bool quick);

/// Runs every spec in order (reference runs first, whatever their place), printing one line
/// per run to stdout when `progress`.
std::vector<RunResult> runStudy(const std::vector<RunSpec>& plan, bool progress);

/// Writes trade.csv: header `problem,integrator,dt,tets,error,cpu_s_per_sim_s,stable,measured,
/// reference,pieces,steps,note`, one row per run. Throws bf::Error if it cannot be written.
void writeTradeCsv(const std::string& path, const std::vector<RunResult>& results);

/// Creates `dir` (and parents) if needed and checks it is a writable directory; throws
/// bf::Error naming it otherwise.
void prepareOutputDir(const std::string& dir);

/// Runs scripts/plot-trade.py on `csv` to make `png`. Returns false with `why` set (and no
/// exception) if python3 or python3-matplotlib is missing or the script fails.
bool plotTrade(const std::string& csv, const std::string& png, std::string& why);

}  // namespace bf::study
