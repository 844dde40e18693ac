#include "scene/calibrate.h"

#include <chrono>
#include <cstdio>
#include <fstream>
#include <limits>

#include <nlohmann/json.hpp>

#include "bullet_fracture/error.h"
#include "scene/run.h"

namespace bf::scene {

const char* const kStandardDropJson = R"({
  "description": "Standard drop for calibrating violence and brittleness: a soft slab dropped flat from 0.3 m. Toughness 2 N is where it just holds together.",
  "duration": 0.4,
  "fps": 60,
  "ground": {"height": 0.0, "friction": 0.6},
  "bodies": [{
    "name": "slab",
    "mesh": {"box": {"size": [0.15, 0.02, 0.15], "cells": [6, 1, 6]}},
    "material": {"base": "rubber", "density": 1000, "youngs_modulus": 1e5,
                 "poisson_ratio": 0.25, "psi": 5, "toughness": 2},
    "position": [0, 0.3, 0],
    "fracture": {"snap_distance": 0.45, "snap_edge": 0.45, "quality_floor": 0.3}
  }],
  "output": {"meshes": []}
})";

SceneDef standardDropScene(double violence, double brittleness) {
  nlohmann::json j = nlohmann::json::parse(kStandardDropJson);
  j["bodies"][0]["material"]["violence"] = violence;
  j["bodies"][0]["material"]["brittleness"] = brittleness;
  return parseScene(j.dump(), "", "standard drop");
}

namespace {

CalibrationPoint runOne(const std::string& control, double violence, double brittleness) {
  const SceneDef scene = standardDropScene(violence, brittleness);
  RunOptions opt;
  opt.progress = false;
  opt.writeFiles = false;
  const RunSummary s = runScene(scene, "", opt);
  const Material& m = scene.bodies[0].def.material;
  CalibrationPoint p;
  p.control = control;
  p.violence = violence;
  p.brittleness = brittleness;
  p.toughness = m.toughness;
  p.psi = m.psi;
  p.yield = m.yield;
  p.maxPlastic = m.maxPlastic;
  p.pieces = s.piecesFinal;
  p.fractureEvents = s.fractureEvents;
  p.plasticStrainMax = s.bodies.empty() ? 0.0 : s.bodies[0].plasticStrainMax;
  p.wallTime = s.wallTime;
  // Rest volumes from masses: one density, and fracture only re-partitions the mass.
  double total = 0.0, squares = 0.0, largest = 0.0;
  for (const PieceSummary& piece : s.pieces) {
    const double v = piece.mass / m.density;
    total += v;
    squares += v * v;
    largest = std::max(largest, v);
  }
  p.meanPieceVolume = s.pieces.empty() ? 0.0 : total / static_cast<double>(s.pieces.size());
  p.weightedPieceVolume = total > 0.0 ? squares / total : 0.0;
  p.largestPieceFraction = total > 0.0 ? largest / total : 0.0;
  return p;
}

}  // namespace

std::vector<CalibrationPoint> runCalibration(const std::vector<double>& violence,
                                             double brittlenessForViolence,
                                             const std::vector<double>& brittleness,
                                             double violenceForBrittleness) {
  std::vector<CalibrationPoint> out;
  for (double v : violence) out.push_back(runOne("violence", v, brittlenessForViolence));
  for (double b : brittleness) out.push_back(runOne("brittleness", violenceForBrittleness, b));
  return out;
}

void writeCalibrationCsv(const std::string& path, const std::vector<CalibrationPoint>& points) {
  std::ofstream out(path);
  out << "control,violence,brittleness,toughness_N,psi_Pa_s,yield,max_plastic,pieces,"
         "mean_piece_volume_m3,weighted_piece_volume_m3,largest_piece_fraction,fracture_events,"
         "plastic_strain_max,wall_time_s\n";
  char line[512];
  for (const CalibrationPoint& p : points) {
    std::snprintf(line, sizeof line, "%s,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%d,%.17g,%.17g,%.17g,%ld,%.17g,%.3f\n",
                  p.control.c_str(), p.violence, p.brittleness, p.toughness, p.psi, p.yield,
                  p.maxPlastic, p.pieces, p.meanPieceVolume, p.weightedPieceVolume,
                  p.largestPieceFraction, p.fractureEvents, p.plasticStrainMax, p.wallTime);
    out << line;
  }
  out.close();
  if (!out) throw Error(path + ": cannot write calibration CSV");
}

bool calibrationMonotone(const std::vector<CalibrationPoint>& points, const std::string& control,
                         std::string& why) {
  const CalibrationPoint* last = nullptr;
  for (const CalibrationPoint& p : points) {
    if (p.control != control) continue;
    if (last != nullptr) {
      const double at = control == "violence" ? p.violence : p.brittleness;
      char msg[256];
      if (p.pieces < last->pieces) {
        std::snprintf(msg, sizeof msg, "%s %g: %d pieces, fewer than %d before", control.c_str(),
                      at, p.pieces, last->pieces);
        why = msg;
        return false;
      }
      // The mass-weighted mean, sum v^2 / V, is set by the largest pieces, and one run's
      // largest piece is a matter of where a few cracks happened to stop: one fragment of
      // the mean size v staying on a piece of volume v_L instead of breaking off changes it
      // by about 2 v v_L / V. It may not grow by more than that from one setting to the next.
      const double oneFragment = 2.0 * last->meanPieceVolume * last->largestPieceFraction;
      if (p.meanPieceVolume > last->meanPieceVolume * (1.0 + 1e-12) ||
          p.weightedPieceVolume > last->weightedPieceVolume * (1.0 + 1e-12) + oneFragment) {
        std::snprintf(msg, sizeof msg, "%s %g: pieces larger than before (mean %g, weighted %g m^3)",
                      control.c_str(), at, p.meanPieceVolume, p.weightedPieceVolume);
        why = msg;
        return false;
      }
    }
    last = &p;
  }
  return true;
}

}  // namespace bf::scene
