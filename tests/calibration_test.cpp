// Calibration of the intuitive controls (demos/scene/calibrate.cpp): the violence control
// is monotone on the standard drop, and the CSV the runner writes has one line per run.
#ifdef BF_HAVE_SCENE

#include "scene/calibrate.h"

#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "bullet_fracture/error.h"
#include "support/long_run.h"

namespace bf::scene {
namespace {

TEST(Calibration, ViolenceIsMonotoneOverFiveValues) {
  BF_LONG_RUN();
  const std::vector<double> violence = {0.0, 0.25, 0.5, 0.75, 1.0};
  const auto points = runCalibration(violence, 1.0, {}, 0.5);
  ASSERT_EQ(points.size(), violence.size());
  std::string why;
  EXPECT_TRUE(calibrationMonotone(points, "violence", why)) << why;
  // Violence 0 is the material as given, whose toughness was chosen so the slab just holds
  // together; violence 1 must really shatter it, not just nick it.
  EXPECT_EQ(points.front().pieces, 1);
  EXPECT_GT(points.back().pieces, 10 * points.front().pieces);
  EXPECT_LT(points.back().largestPieceFraction, 0.5);
  for (std::size_t i = 1; i < points.size(); ++i) {
    EXPECT_LT(points[i].toughness, points[i - 1].toughness);
    EXPECT_LT(points[i].psi, points[i - 1].psi);
  }
}

TEST(Calibration, MonotoneAllowsTheWeightedVolumeOneFragmentOfNoise) {
  // Two settings of 100 and 120 pieces of a 1e-3 m^3 slab: mean volumes 1e-5 and 8.3e-6, the
  // largest piece 20 % of the mass. The mass-weighted mean may grow by one fragment's worth,
  // 2 v v_L / V = 4e-6 m^3, and no more; fewer pieces or a larger mean is refused outright.
  auto point = [](int pieces, double weighted) {
    CalibrationPoint p;
    p.control = "violence";
    p.pieces = pieces;
    p.meanPieceVolume = 1e-3 / pieces;
    p.weightedPieceVolume = weighted;
    p.largestPieceFraction = 0.2;
    return p;
  };
  std::string why;
  EXPECT_TRUE(calibrationMonotone({point(100, 5e-5), point(120, 5e-5 + 3.9e-6)}, "violence", why)) << why;
  EXPECT_FALSE(calibrationMonotone({point(100, 5e-5), point(120, 5e-5 + 4.1e-6)}, "violence", why));
  EXPECT_NE(why.find("larger"), std::string::npos) << why;
  EXPECT_FALSE(calibrationMonotone({point(100, 5e-5), point(99, 4e-5)}, "violence", why));
  EXPECT_NE(why.find("fewer"), std::string::npos) << why;
}

TEST(Calibration, ControlsOutOfRangeNameTheKey) {
  try {
    standardDropScene(1.5, 1.0);
    ADD_FAILURE() << "violence 1.5 accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bodies[0].material.violence"), std::string::npos) << e.what();
  }
  EXPECT_THROW(standardDropScene(0.5, -0.1), Error);
}

TEST(Calibration, CsvHasAHeaderAndOneLinePerRun) {
  std::vector<CalibrationPoint> points(3);
  points[0].control = "violence";
  points[1].control = "violence";
  points[2].control = "brittleness";
  const auto path = std::filesystem::temp_directory_path() / "bf_calibration_test.csv";
  writeCalibrationCsv(path.string(), points);
  std::ifstream in(path);
  std::string line;
  int lines = 0;
  std::getline(in, line);
  EXPECT_EQ(line.rfind("control,violence,brittleness,toughness_N", 0), 0u) << line;
  while (std::getline(in, line)) ++lines;
  EXPECT_EQ(lines, 3);
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace bf::scene

#endif  // BF_HAVE_SCENE
