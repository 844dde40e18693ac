#pragma once
/// \file figures.h
/// The measured figures of `fracture-sim study --figures` (figures.json): time per step
/// against Bullet's FEM on the same cantilever mesh and step, with each one's cantilever
/// error, and the explicit substep's cost against tet count with its fitted log-log exponent.

#include <nlohmann/json.hpp>

namespace bf::study {

/// Runs the figures. `large`: also the ~50k-tet cantilever and the 100k-tet scaling point
/// (minutes); otherwise cantilevers of ~1k and ~10k tets and scaling up to ~50k tets. Prints
/// one line per measurement when `progress`.
nlohmann::json measureFigures(bool large, bool progress);

/// The versus-Bullet part of measureFigures() alone (`fracture-sim study --vs-bullet`):
/// cantilevers of ~1k and ~10k tets, with `large` also ~50k.
nlohmann::json measureVersusBullet(bool large, bool progress);

}  // namespace bf::study
