#pragma once
/// \file native_run.h
/// Runs a study problem with this project's integrators (bf::World).

#include "bullet_fracture/world_def.h"
#include "study/problem.h"

namespace bf::study {

/// One setting of this project's integrators.
struct NativeConfig {
  IntegratorType type = IntegratorType::Explicit;  ///< explicit or implicit
  /// Step, seconds. Explicit: 0 = automatic (`safety` times the stability limit), else a fixed
  /// substep; implicit: the backward-Euler substep (> 0).
  double dt = 0.0;
  double safety = 0.5;          ///< explicit automatic: fraction of the stability limit
  bool allowUnstable = false;   ///< explicit fixed: run above the stability limit anyway
  int newtonIterations = 1;     ///< implicit: Newton iterations per substep
  /// Explicit automatic: IntegratorDef::errorTolerance, m/s (0: no error control).
  double errorTolerance = 0.0;
};

/// Runs `p` with `c`, one World::step per substep, observing after each. A bf::Error from the
/// world (a refused step) or a node farther than p.blowUpDisplacement from rest ends the run
/// as unstable. Trajectory::note carries CG statistics for implicit runs.
Trajectory runNative(const ProblemSetup& p, const NativeConfig& c);

/// The explicit stability limit of `p`'s body (no safety factor), seconds.
double nativeStableStep(const ProblemSetup& p);

}  // namespace bf::study
