// Materials: conversions, presets, validation.
#include "bullet_fracture/material.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "bullet_fracture/error.h"

namespace bf {
namespace {

std::string errorOf(const Material& m) {
  try {
    validateMaterial(m, "bodies[0].material");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(Material, YoungPoissonRoundTrip) {
  const Material m = materialFromYoung(2000, 5e7, 0.3);
  EXPECT_NEAR(m.youngsModulus(), 5e7, 1e-6);
  EXPECT_NEAR(m.poissonRatio(), 0.3, 1e-14);
  EXPECT_NEAR(m.mu, 5e7 / 2.6, 1e-6);
  // nu = 0: the dilatational and bar wave speeds coincide.
  const Material z = materialFromYoung(1000, 1e6, 0.0);
  EXPECT_DOUBLE_EQ(z.dilatationalWaveSpeed(), z.barWaveSpeed());
  EXPECT_NEAR(z.barWaveSpeed(), std::sqrt(1e3), 1e-12);
}

TEST(Material, PresetsAreValidAndPhysical) {
  for (const std::string& name : materialPresetNames()) {
    const Material m = materialPreset(name);
    EXPECT_NO_THROW(validateMaterial(m)) << name;
    EXPECT_GT(m.poissonRatio(), -1.0) << name;
    EXPECT_LT(m.poissonRatio(), 0.5) << name;
  }
  // Real glass is stiffer than real ceramic, which is stiffer than rubber.
  EXPECT_GT(materialPreset("glass").youngsModulus(), materialPreset("terracotta").youngsModulus());
  EXPECT_GT(materialPreset("terracotta").youngsModulus(), materialPreset("rubber").youngsModulus());
  EXPECT_NEAR(materialPreset("glass").youngsModulus(), 70e9, 1e-3 * 70e9);
  EXPECT_THROW(materialPreset("unobtainium"), Error);
}

TEST(Material, ValidationNamesTheField) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  Material m = materialPreset("rubber");
  m.density = -1;
  EXPECT_NE(errorOf(m).find("bodies[0].material.density"), std::string::npos) << errorOf(m);
  m = materialPreset("rubber");
  m.mu = nan;
  EXPECT_NE(errorOf(m).find("bodies[0].material.mu"), std::string::npos) << errorOf(m);
  m = materialPreset("rubber");
  m.lambda = -m.mu;  // bulk modulus lambda + 2/3 mu < 0
  EXPECT_NE(errorOf(m).find("bodies[0].material.lambda"), std::string::npos) << errorOf(m);
  m = materialPreset("rubber");
  m.psi = -1;
  EXPECT_NE(errorOf(m).find("bodies[0].material.psi"), std::string::npos) << errorOf(m);
  m = materialPreset("rubber");
  m.phi = std::numeric_limits<double>::infinity();
  EXPECT_NE(errorOf(m).find("bodies[0].material.phi"), std::string::npos) << errorOf(m);
  EXPECT_THROW(materialFromYoung(1000, 1e6, 0.5), Error);
  EXPECT_THROW(materialFromYoung(1000, -1e6, 0.3), Error);
  EXPECT_THROW(materialFromYoung(1000, nan, 0.3), Error);
}

}  // namespace
}  // namespace bf
