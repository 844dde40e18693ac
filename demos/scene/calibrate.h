#pragma once
/// \file calibrate.h
/// Calibration of the intuitive controls (Material violence and brittleness): the standard
/// drop scene run over a range of each control, with the numbers that show what the control
/// does (pieces, piece sizes, plastic strain). What `fracture-sim calibrate` runs and writes.

#include <string>
#include <vector>

#include "scene/scene.h"

namespace bf::scene {

/// The standard drop, as scene JSON text: a 0.15 x 0.02 x 0.15 m slab (6 x 1 x 6 cells, 216
/// tets; E 0.1 MPa, nu 0.25, 1000 kg/m^3, psi 5 Pa s, toughness 2 N) dropped flat from 0.3 m
/// onto the ground, 0.4 s. Toughness 2 N is where this slab just holds together, so
/// violence 0 is "survives the drop". Large snap fractions keep the pieces well shaped and
/// each run under a second. The controls are not set in the text: standardDropScene() adds them.
extern const char* const kStandardDropJson;

/// The standard drop with `violence` and `brittleness` (each in [0, 1]) applied to the slab's
/// material, as a SceneDef (validated; throws bf::Error naming the control if out of range).
SceneDef standardDropScene(double violence, double brittleness);

/// One run of the calibration.
struct CalibrationPoint {
  std::string control;           ///< "violence" or "brittleness": the control swept
  double violence = 0.0;         ///< violence used, [0, 1]
  double brittleness = 1.0;      ///< brittleness used, [0, 1]
  double toughness = 0.0;        ///< resulting toughness, newtons
  double psi = 0.0;              ///< resulting shear damping, Pa s
  double yield = 0.0;            ///< resulting elastic limit (infinite: brittle), dimensionless
  double maxPlastic = 0.0;       ///< resulting plastic limit, dimensionless
  int pieces = 0;                ///< pieces at the end
  double meanPieceVolume = 0.0;  ///< rest volume / pieces, m^3
  /// Mass-weighted mean piece volume sum(v_i^2) / sum(v_i), m^3: the size of the piece a
  /// random bit of material ends up in (less sensitive to single-element chips than the mean).
  double weightedPieceVolume = 0.0;
  double largestPieceFraction = 0.0;  ///< largest piece's share of the mass
  long fractureEvents = 0;       ///< node splits
  double plasticStrainMax = 0.0; ///< largest |eps_p| at the end, dimensionless
  double wallTime = 0.0;         ///< seconds
};

/// Runs the standard drop for every violence in `violence` (at brittleness
/// `brittlenessForViolence`), then for every brittleness in `brittleness` (at violence
/// `violenceForBrittleness`), in that order.
std::vector<CalibrationPoint> runCalibration(const std::vector<double>& violence,
                                             double brittlenessForViolence,
                                             const std::vector<double>& brittleness,
                                             double violenceForBrittleness);

/// Writes the points as CSV (one header line, then one line per point, full precision).
/// Throws bf::Error if the file cannot be written.
void writeCalibrationCsv(const std::string& path, const std::vector<CalibrationPoint>& points);

/// Whether, over the points of `control` ("violence" or "brittleness") taken in the order
/// they were run (ascending values of the control), the piece count never decreases, the
/// mean piece volume never increases, and the mass-weighted mean piece volume never grows by
/// more than one fragment's worth (see calibrate.cpp). `why` receives the first violation.
bool calibrationMonotone(const std::vector<CalibrationPoint>& points, const std::string& control,
                         std::string& why);

}  // namespace bf::scene
