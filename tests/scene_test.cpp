// The scene format: a valid scene gives the right SceneDef; every unknown key and every bad
// value is rejected with a bf::Error naming the full key path.
#ifdef BF_HAVE_SCENE

#include "scene/scene.h"
#include "scene/hollow_mesh.h"
#include "scene/mesh_cache.h"
#include "scene/run.h"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <set>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "bullet_fracture/error.h"
#include "bullet_fracture/material.h"
#include "support/scratch_dir.h"

namespace bf::scene {
namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

// A scene using every key once (mesh from a box, so no file is needed).
json fullScene() {
  return json::parse(R"({
    "description": "test",
    "duration": 0.5, "fps": 30, "gravity": [0, -9.81, 0.5],
    "integrator": {"type": "explicit", "dt": null, "safety": 0.4,
                   "scheme": "velocity_verlet", "max_substeps": 1000000},
    "ground": {"height": -0.1, "friction": 0.3, "stiffness": 2e6, "damping_ratio": 0.25,
               "normal": [0, 2, 0]},
    "guard_singular_value": 0.5,
    "bodies": [{
      "name": "slab",
      "mesh": {"box": {"size": [0.5, 0.05, 0.4], "cells": [10, 1, 8]}},
      "material": {"base": "glass", "youngs_modulus": 1e7},
      "position": [0, 0.5, 0], "rotation_deg": [0, 90, 0],
      "velocity": [1, 0, 0], "angular_velocity": [0, 0, 2],
      "constraints": [{"region": {"min": [-1, -1, -1], "max": [1, 0.01, 1]},
                       "velocity": [0, 0.1, 0], "start": 0.1, "end": null}]
    }],
    "output": {"every_frames": 3, "meshes": ["ply", "vtu"]}
  })");
}

json& body(json& j) { return j["bodies"][0]; }
json& material(json& j) { return j["bodies"][0]["material"]; }

// The message of the bf::Error that parsing `j` throws ("" if it does not throw).
std::string errorOf(const json& j, const std::string& sceneDir = "") {
  try {
    parseScene(j.dump(), sceneDir);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(Scene, MinimalSceneGetsTheDocumentedDefaults) {
  const SceneDef s =
      parseScene(R"({"bodies": [{"mesh": {"box": {"size": [0.1, 0.2, 0.3], "cells": [1, 2, 3]}}}]})", "");
  EXPECT_EQ(s.duration, 1.0);
  EXPECT_EQ(s.fps, 60);
  EXPECT_EQ(s.frameCount(), 60);
  EXPECT_EQ(s.world.gravity, Vec3(0, -9.81, 0));
  EXPECT_FALSE(s.world.ground.enabled);
  EXPECT_EQ(s.world.integrator.fixedDt, 0.0);
  EXPECT_EQ(s.world.integrator.scheme, ExplicitScheme::SymplecticEuler);
  ASSERT_EQ(s.bodies.size(), 1u);
  const SceneBody& b = s.bodies[0];
  EXPECT_EQ(b.def.name, "body0");
  EXPECT_EQ(b.mesh.kind, MeshSource::Kind::Box);
  EXPECT_EQ(b.mesh.boxSize, Vec3(0.1, 0.2, 0.3));
  EXPECT_EQ(b.mesh.boxCells, (std::array<int, 3>{1, 2, 3}));
  const Material rubber = materialPreset("rubber");
  EXPECT_EQ(b.def.material.mu, rubber.mu);
  EXPECT_EQ(b.def.material.lambda, rubber.lambda);
  EXPECT_EQ(b.def.position, Vec3::Zero());
  EXPECT_TRUE(b.def.rotation.isIdentity(0.0));
  EXPECT_TRUE(b.def.constraints.empty());
  EXPECT_EQ(s.output.everyFrames, 1);
  EXPECT_TRUE(s.output.obj);
  EXPECT_FALSE(s.output.ply);
  EXPECT_TRUE(s.output.vtu);
}

TEST(Scene, FullSceneSetsEveryField) {
  const SceneDef s = parseScene(fullScene().dump(), "");
  EXPECT_EQ(s.duration, 0.5);
  EXPECT_EQ(s.fps, 30);
  EXPECT_EQ(s.frameCount(), 15);
  EXPECT_EQ(s.world.gravity, Vec3(0, -9.81, 0.5));
  EXPECT_EQ(s.world.integrator.safety, 0.4);
  EXPECT_EQ(s.world.integrator.scheme, ExplicitScheme::VelocityVerlet);
  EXPECT_EQ(s.world.integrator.maxSubstepsPerStep, 1000000);
  EXPECT_EQ(s.world.guardSingularValue, 0.5);
  const GroundDef& g = s.world.ground;
  EXPECT_TRUE(g.enabled);
  EXPECT_EQ(g.height, -0.1);
  EXPECT_EQ(g.friction, 0.3);
  EXPECT_EQ(g.stiffness, 2e6);
  EXPECT_EQ(g.dampingRatio, 0.25);
  EXPECT_NEAR((g.normal - Vec3(0, 1, 0)).norm(), 0.0, 1e-15);  // normalised
  ASSERT_EQ(s.bodies.size(), 1u);
  const BodyDef& d = s.bodies[0].def;
  EXPECT_EQ(d.name, "slab");
  EXPECT_EQ(d.position, Vec3(0, 0.5, 0));
  EXPECT_EQ(d.velocity, Vec3(1, 0, 0));
  EXPECT_EQ(d.angularVelocity, Vec3(0, 0, 2));
  // 90 degrees about y takes x to -z.
  EXPECT_NEAR((d.rotation * Vec3::UnitX() - Vec3(0, 0, -1)).norm(), 0.0, 1e-12);
  // E replaced, nu and density kept from the glass preset.
  const Material glass = materialPreset("glass");
  EXPECT_NEAR(d.material.youngsModulus(), 1e7, 1e-6);
  EXPECT_NEAR(d.material.poissonRatio(), glass.poissonRatio(), 1e-12);
  EXPECT_EQ(d.material.density, glass.density);
  EXPECT_EQ(d.material.psi, glass.psi);
  ASSERT_EQ(d.constraints.size(), 1u);
  const NodeConstraintDef& c = d.constraints[0];
  EXPECT_EQ(c.regionMin, Vec3(-1, -1, -1));
  EXPECT_EQ(c.regionMax, Vec3(1, 0.01, 1));
  EXPECT_EQ(c.velocity, Vec3(0, 0.1, 0));
  EXPECT_EQ(c.start, 0.1);
  EXPECT_TRUE(std::isinf(c.end));
  EXPECT_EQ(s.output.everyFrames, 3);
  EXPECT_FALSE(s.output.obj);
  EXPECT_TRUE(s.output.ply);
  EXPECT_TRUE(s.output.vtu);
}

TEST(Scene, PictureKeysHaveDefaultsAndAreRead) {
  const SceneDef d = parseScene(fullScene().dump(), "");
  EXPECT_TRUE(d.output.images);
  EXPECT_EQ(d.output.imageWidth, 640);
  EXPECT_EQ(d.output.imageHeight, 480);
  EXPECT_EQ(d.output.contactSheetFrames, 6);
  EXPECT_FALSE(d.output.camera.has_value());
  json j = fullScene();
  j["output"]["images"] = false;
  j["output"]["image_size"] = {320, 200};
  j["output"]["contact_sheet_frames"] = 0;
  j["output"]["camera"] = {{"eye", {1, 2, 3}}, {"target", {0, 0.5, 0}}, {"fov_deg", 30}};
  const SceneDef s = parseScene(j.dump(), "");
  EXPECT_FALSE(s.output.images);
  EXPECT_EQ(s.output.imageWidth, 320);
  EXPECT_EQ(s.output.imageHeight, 200);
  EXPECT_EQ(s.output.contactSheetFrames, 0);
  ASSERT_TRUE(s.output.camera.has_value());
  EXPECT_EQ(s.output.camera->eye, Vec3(1, 2, 3));
  EXPECT_EQ(s.output.camera->target, Vec3(0, 0.5, 0));
  EXPECT_EQ(s.output.camera->up, Vec3(0, 1, 0));  // the default
  EXPECT_EQ(s.output.camera->fovDeg, 30.0);
}

TEST(Scene, MaterialAsPresetNameOrLameConstants) {
  json j = fullScene();
  j["bodies"][0]["material"] = "adobe";
  const Material adobe = materialPreset("adobe");
  const Material a = parseScene(j.dump(), "").bodies[0].def.material;
  EXPECT_EQ(a.mu, adobe.mu);
  EXPECT_EQ(a.density, adobe.density);
  j["bodies"][0]["material"] = {{"lambda", 3e5}, {"mu", 2e5}, {"phi", 1}, {"psi", 2}, {"density", 900}};
  const Material m = parseScene(j.dump(), "").bodies[0].def.material;
  EXPECT_EQ(m.lambda, 3e5);
  EXPECT_EQ(m.mu, 2e5);
  EXPECT_EQ(m.phi, 1.0);
  EXPECT_EQ(m.psi, 2.0);
  EXPECT_EQ(m.density, 900.0);
  // Only nu given: E comes from the base preset.
  j["bodies"][0]["material"] = {{"base", "rubber"}, {"poisson_ratio", 0.3}};
  const Material r = parseScene(j.dump(), "").bodies[0].def.material;
  EXPECT_NEAR(r.youngsModulus(), materialPreset("rubber").youngsModulus(), 1e-6);
  EXPECT_NEAR(r.poissonRatio(), 0.3, 1e-12);
}

TEST(Scene, IntegratorDtAndNullEnd) {
  json j = fullScene();
  j["integrator"]["dt"] = 1e-4;
  j["bodies"][0]["constraints"][0]["end"] = 0.25;
  const SceneDef s = parseScene(j.dump(), "");
  EXPECT_EQ(s.world.integrator.fixedDt, 1e-4);
  EXPECT_EQ(s.bodies[0].def.constraints[0].end, 0.25);
  j["output"]["meshes"] = json::array();
  const SceneDef none = parseScene(j.dump(), "");
  EXPECT_FALSE(none.output.obj || none.output.ply || none.output.vtu);
}

TEST(Scene, ErrorToleranceIsRead) {
  json j = fullScene();
  j["integrator"].erase("dt");
  EXPECT_EQ(parseScene(j.dump(), "").world.integrator.errorTolerance, 0.0) << "off by default";
  j["integrator"]["error_tolerance"] = 2e-3;
  EXPECT_EQ(parseScene(j.dump(), "").world.integrator.errorTolerance, 2e-3);
}

TEST(Scene, ImplicitIntegratorKeys) {
  json j = fullScene();
  j["integrator"] = {{"type", "implicit"},         {"implicit_dt", 1.0 / 30.0},
                     {"newton_iterations", 3},     {"cg_tolerance", 1e-6},
                     {"cg_max_iterations", 200},   {"coarse_reuse", 2},
                     {"stiffness_reuse", 0.0}};
  const IntegratorDef in = parseScene(j.dump(), "").world.integrator;
  EXPECT_EQ(in.type, IntegratorType::Implicit);
  EXPECT_EQ(in.implicitDt, 1.0 / 30.0);
  EXPECT_EQ(in.newtonIterations, 3);
  EXPECT_EQ(in.cgTolerance, 1e-6);
  EXPECT_EQ(in.cgMaxIterations, 200);
  EXPECT_EQ(in.coarseReuse, 2);
  EXPECT_EQ(in.stiffnessReuse, 0.0);
  // The defaults are those of IntegratorDef.
  j["integrator"] = {{"type", "implicit"}};
  const IntegratorDef d = parseScene(j.dump(), "").world.integrator;
  const IntegratorDef ref;
  EXPECT_EQ(d.implicitDt, ref.implicitDt);
  EXPECT_EQ(d.newtonIterations, ref.newtonIterations);
  EXPECT_EQ(d.cgTolerance, ref.cgTolerance);
  EXPECT_EQ(d.cgMaxIterations, ref.cgMaxIterations);
  EXPECT_EQ(d.coarseReuse, ref.coarseReuse);
  EXPECT_EQ(d.stiffnessReuse, ref.stiffnessReuse);
  EXPECT_FALSE(parseScene(fullScene().dump(), "").world.integrator.allowUnstableDt);
  j["integrator"] = {{"dt", 1e-3}, {"allow_unstable_dt", true}};
  EXPECT_TRUE(parseScene(j.dump(), "").world.integrator.allowUnstableDt);
}

TEST(Scene, ContactKeys) {
  json j = fullScene();
  const SceneDef d = parseScene(j.dump(), "");
  const FemContactDef ref;
  EXPECT_EQ(d.world.contact.enabled, ref.enabled);
  EXPECT_EQ(d.world.contact.stiffness, ref.stiffness);
  EXPECT_TRUE(d.bodies[0].def.selfContact);
  j["contact"] = {{"enabled", false}, {"stiffness", 0.05}, {"damping_ratio", 0.7}, {"friction", 0.2}};
  j["bodies"][0]["self_contact"] = false;
  const SceneDef s = parseScene(j.dump(), "");
  EXPECT_FALSE(s.world.contact.enabled);
  EXPECT_EQ(s.world.contact.stiffness, 0.05);
  EXPECT_EQ(s.world.contact.dampingRatio, 0.7);
  EXPECT_EQ(s.world.contact.friction, 0.2);
  EXPECT_FALSE(s.bodies[0].def.selfContact);
}

TEST(Scene, ToughnessAndFractureKeys) {
  json j = fullScene();
  // The presets are unbreakable unless the scene says otherwise.
  const SceneDef plain = parseScene(j.dump(), "");
  EXPECT_TRUE(std::isinf(plain.bodies[0].def.material.toughness));
  EXPECT_FALSE(plain.bodies[0].def.material.breakable());
  const FractureDef defaults;
  EXPECT_TRUE(plain.bodies[0].def.fracture.enabled);
  EXPECT_EQ(plain.bodies[0].def.fracture.maxSplitsPerStep, defaults.maxSplitsPerStep);

  material(j)["toughness"] = 2.5;
  body(j)["fracture"] = {{"enabled", true},          {"max_splits_per_step", 7},
                         {"max_crack_tip_rounds", 0}, {"snap_distance", 0.0},
                         {"snap_edge", 0.3},          {"quality_floor", 0.05},
                         {"size_floor", 0.2},         {"candidate_margin", 1.0}};
  const SceneDef s = parseScene(j.dump(), "");
  const BodyDef& d = s.bodies[0].def;
  EXPECT_EQ(d.material.toughness, 2.5);
  EXPECT_FALSE(d.material.anisotropicToughness);
  EXPECT_TRUE(d.material.breakable());
  EXPECT_TRUE(d.fracture.enabled);
  EXPECT_EQ(d.fracture.maxSplitsPerStep, 7);
  EXPECT_EQ(d.fracture.maxCrackTipRounds, 0);
  EXPECT_EQ(d.fracture.snapDistance, 0.0);
  EXPECT_EQ(d.fracture.sizeFloor, 0.2);
  EXPECT_EQ(d.fracture.snapEdge, 0.3);
  EXPECT_EQ(d.fracture.qualityFloor, 0.05);
  EXPECT_EQ(d.fracture.candidateMargin, 1.0);

  // "infinite" and null both mean unbreakable.
  for (const json& unbreakable : {json("infinite"), json(nullptr)}) {
    material(j)["toughness"] = unbreakable;
    const Material m = parseScene(j.dump(), "").bodies[0].def.material;
    EXPECT_TRUE(std::isinf(m.toughness) && m.toughness > 0.0) << unbreakable;
    EXPECT_FALSE(m.breakable());
  }

  // The bool form switches fracture off (or on) and leaves the rest at the defaults.
  body(j)["fracture"] = false;
  const FractureDef off = parseScene(j.dump(), "").bodies[0].def.fracture;
  EXPECT_FALSE(off.enabled);
  EXPECT_EQ(off.snapEdge, defaults.snapEdge);
  body(j)["fracture"] = {{"enabled", false}};
  EXPECT_FALSE(parseScene(j.dump(), "").bodies[0].def.fracture.enabled);
  body(j)["fracture"] = true;
  EXPECT_TRUE(parseScene(j.dump(), "").bodies[0].def.fracture.enabled);
}

TEST(Scene, ToughnessTensorIsReadByRows) {
  json j = fullScene();
  material(j)["toughness_tensor"] = {{4, 1, 0}, {1, 3, 0.5}, {0, 0.5, 2}};
  const Material m = parseScene(j.dump(), "").bodies[0].def.material;
  EXPECT_TRUE(m.anisotropicToughness);
  EXPECT_TRUE(m.breakable());
  Mat3 want;
  want << 4, 1, 0, 1, 3, 0.5, 0, 0.5, 2;
  EXPECT_EQ(m.toughnessTensor, want);
  EXPECT_EQ(m.toughnessAlong(Vec3::UnitX()), 4.0);
}

TEST(Scene, PlasticityAndControlKeys) {
  json j = fullScene();
  material(j) = {{"base", "rubber"}, {"yield", 0.02}, {"max_plastic", 0.3}, {"creep", 40}};
  const Material m = parseScene(j.dump(), "").bodies[0].def.material;
  EXPECT_TRUE(m.plastic());
  EXPECT_EQ(m.yield, 0.02);
  EXPECT_EQ(m.maxPlastic, 0.3);
  EXPECT_EQ(m.creep, 40.0);
  // "infinite"/null: never yields, immediate flow; presets carry their own limits.
  material(j) = {{"base", "ductile_metal"}, {"creep", nullptr}};
  const Material metal = parseScene(j.dump(), "").bodies[0].def.material;
  EXPECT_TRUE(metal.plastic());
  EXPECT_TRUE(std::isinf(metal.creep));
  material(j)["yield"] = "infinite";
  EXPECT_FALSE(parseScene(j.dump(), "").bodies[0].def.material.plastic());
  // The controls act on what the object gives: the same as calling the library.
  material(j) = {{"base", "rubber"}, {"toughness", 4}, {"violence", 0.8}, {"brittleness", 0.3}};
  const Material c = parseScene(j.dump(), "").bodies[0].def.material;
  Material want = materialPreset("rubber");
  want.toughness = 4;
  want = applyViolence(applyBrittleness(want, 0.3), 0.8);
  EXPECT_EQ(c.toughness, want.toughness);
  EXPECT_EQ(c.psi, want.psi);
  EXPECT_EQ(c.yield, want.yield);
  EXPECT_EQ(c.maxPlastic, want.maxPlastic);
  // Wood with a scalar toughness is weak across the grain.
  material(j) = {{"base", "wood"}, {"toughness", 10}};
  const Material wood = parseScene(j.dump(), "").bodies[0].def.material;
  EXPECT_TRUE(wood.anisotropic());
  EXPECT_LT(wood.toughnessAlong(Vec3::UnitY()), wood.toughnessAlong(Vec3::UnitX()));
}

// ---- Unknown keys ---------------------------------------------------------------------------

struct UnknownKeyCase {
  const char* label;
  std::function<json&(json&)> object;  // the object the stray key is put into
  const char* path;                    // full path of the stray key "typo"
};

class SceneUnknownKey : public ::testing::TestWithParam<UnknownKeyCase> {};

TEST_P(SceneUnknownKey, IsRejectedWithItsPath) {
  json j = fullScene();
  GetParam().object(j)["typo"] = 1;
  const std::string msg = errorOf(j);
  EXPECT_NE(msg.find(std::string(GetParam().path) + ": unknown key"), std::string::npos) << msg;
}

INSTANTIATE_TEST_SUITE_P(
    SceneKeys, SceneUnknownKey,
    ::testing::Values(
        UnknownKeyCase{"top", [](json& j) -> json& { return j; }, "typo"},
        UnknownKeyCase{"integrator", [](json& j) -> json& { return j["integrator"]; }, "integrator.typo"},
        UnknownKeyCase{"ground", [](json& j) -> json& { return j["ground"]; }, "ground.typo"},
        UnknownKeyCase{"body", [](json& j) -> json& { return j["bodies"][0]; }, "bodies[0].typo"},
        UnknownKeyCase{"mesh", [](json& j) -> json& { return j["bodies"][0]["mesh"]; },
                       "bodies[0].mesh.typo"},
        UnknownKeyCase{"box", [](json& j) -> json& { return j["bodies"][0]["mesh"]["box"]; },
                       "bodies[0].mesh.box.typo"},
        UnknownKeyCase{"material", [](json& j) -> json& { return j["bodies"][0]["material"]; },
                       "bodies[0].material.typo"},
        UnknownKeyCase{"constraint",
                       [](json& j) -> json& { return j["bodies"][0]["constraints"][0]; },
                       "bodies[0].constraints[0].typo"},
        UnknownKeyCase{"region",
                       [](json& j) -> json& { return j["bodies"][0]["constraints"][0]["region"]; },
                       "bodies[0].constraints[0].region.typo"},
        UnknownKeyCase{"output", [](json& j) -> json& { return j["output"]; }, "output.typo"},
        UnknownKeyCase{"fracture",
                       [](json& j) -> json& {
                         j["bodies"][0]["fracture"] = json::object();
                         return j["bodies"][0]["fracture"];
                       },
                       "bodies[0].fracture.typo"}),
    [](const ::testing::TestParamInfo<UnknownKeyCase>& i) { return std::string(i.param.label); });

TEST(Scene, MisspeltBodyKeyIsNamed) {
  json j = fullScene();
  j["bodies"][0]["materail"] = j["bodies"][0]["material"];
  EXPECT_NE(errorOf(j).find("bodies[0].materail: unknown key"), std::string::npos) << errorOf(j);
}

// ---- Bad values -----------------------------------------------------------------------------

struct BadValueCase {
  const char* label;
  std::function<void(json&)> edit;
  const char* path;  // the message must start with "<path>:"
};

// The check of every bad-value suite: the scene `j`, edited, is refused with a message that
// starts with the case's path.
void expectRefusedWithPath(json j, const BadValueCase& c) {
  c.edit(j);
  const std::string msg = errorOf(j);
  EXPECT_EQ(msg.rfind(std::string(c.path) + ":", 0), 0u) << "message: " << msg;
}

std::string caseLabel(const ::testing::TestParamInfo<BadValueCase>& i) { return i.param.label; }

class SceneBadValue : public ::testing::TestWithParam<BadValueCase> {};

TEST_P(SceneBadValue, IsRejectedWithItsPath) { expectRefusedWithPath(fullScene(), GetParam()); }

json& box(json& j) { return j["bodies"][0]["mesh"]["box"]; }
json& constraint(json& j) { return j["bodies"][0]["constraints"][0]; }

INSTANTIATE_TEST_SUITE_P(
    SceneValues, SceneBadValue,
    ::testing::Values(
        BadValueCase{"DurationNegative", [](json& j) { j["duration"] = -1; }, "duration"},
        BadValueCase{"DurationZero", [](json& j) { j["duration"] = 0; }, "duration"},
        BadValueCase{"DurationString", [](json& j) { j["duration"] = "2"; }, "duration"},
        BadValueCase{"DurationBool", [](json& j) { j["duration"] = true; }, "duration"},
        BadValueCase{"DurationBelowAFrame", [](json& j) { j["duration"] = 0.001; }, "duration"},
        BadValueCase{"FpsZero", [](json& j) { j["fps"] = 0; }, "fps"},
        BadValueCase{"FpsFractional", [](json& j) { j["fps"] = 2.5; }, "fps"},
        BadValueCase{"FpsString", [](json& j) { j["fps"] = "60"; }, "fps"},
        BadValueCase{"GravityShort", [](json& j) { j["gravity"] = {0, -9.81}; }, "gravity"},
        BadValueCase{"GravityString", [](json& j) { j["gravity"][1] = "down"; }, "gravity[1]"},
        BadValueCase{"ErrorToleranceNegative", [](json& j) { j["integrator"]["error_tolerance"] = -1; },
                     "integrator.error_tolerance"},
        BadValueCase{"ErrorToleranceWithFixedDt",
                     [](json& j) {
                       j["integrator"]["dt"] = 1e-4;
                       j["integrator"]["error_tolerance"] = 1e-3;
                     },
                     "integrator.error_tolerance"},
        BadValueCase{"ErrorToleranceImplicit",
                     [](json& j) {
                       j["integrator"] = {{"type", "implicit"}, {"error_tolerance", 1e-3}};
                     },
                     "integrator.error_tolerance"},
        BadValueCase{"SafetyZero", [](json& j) { j["integrator"]["safety"] = 0; }, "integrator.safety"},
        BadValueCase{"SafetyAboveOne", [](json& j) { j["integrator"]["safety"] = 1.5; },
                     "integrator.safety"},
        BadValueCase{"SafetyString", [](json& j) { j["integrator"]["safety"] = "half"; },
                     "integrator.safety"},
        BadValueCase{"DtNegative", [](json& j) { j["integrator"]["dt"] = -1e-4; }, "integrator.dt"},
        BadValueCase{"DtZero", [](json& j) { j["integrator"]["dt"] = 0; }, "integrator.dt"},
        BadValueCase{"DtString", [](json& j) { j["integrator"]["dt"] = "auto"; }, "integrator.dt"},
        BadValueCase{"ImplicitWithFixedDt",
                     [](json& j) {
                       j["integrator"]["type"] = "implicit";
                       j["integrator"]["dt"] = 1e-3;
                     },
                     "integrator.dt"},
        BadValueCase{"ImplicitDtZero", [](json& j) { j["integrator"]["implicit_dt"] = 0; },
                     "integrator.implicit_dt"},
        BadValueCase{"NewtonIterationsZero",
                     [](json& j) { j["integrator"]["newton_iterations"] = 0; },
                     "integrator.newton_iterations"},
        BadValueCase{"NewtonIterationsFractional",
                     [](json& j) { j["integrator"]["newton_iterations"] = 1.5; },
                     "integrator.newton_iterations"},
        BadValueCase{"CgToleranceOne", [](json& j) { j["integrator"]["cg_tolerance"] = 1; },
                     "integrator.cg_tolerance"},
        BadValueCase{"CgToleranceZero", [](json& j) { j["integrator"]["cg_tolerance"] = 0; },
                     "integrator.cg_tolerance"},
        BadValueCase{"CgMaxIterationsZero",
                     [](json& j) { j["integrator"]["cg_max_iterations"] = 0; },
                     "integrator.cg_max_iterations"},
        BadValueCase{"CoarseReuseZero", [](json& j) { j["integrator"]["coarse_reuse"] = 0; },
                     "integrator.coarse_reuse"},
        BadValueCase{"StiffnessReuseNegative", [](json& j) { j["integrator"]["stiffness_reuse"] = -1e-4; },
                     "integrator.stiffness_reuse"},
        BadValueCase{"StiffnessReuseText", [](json& j) { j["integrator"]["stiffness_reuse"] = "small"; },
                     "integrator.stiffness_reuse"},
        BadValueCase{"AllowUnstableString",
                     [](json& j) { j["integrator"]["allow_unstable_dt"] = "yes"; },
                     "integrator.allow_unstable_dt"},
        BadValueCase{"TypeUnknown", [](json& j) { j["integrator"]["type"] = "magic"; },
                     "integrator.type"},
        BadValueCase{"SchemeUnknown", [](json& j) { j["integrator"]["scheme"] = "rk4"; },
                     "integrator.scheme"},
        BadValueCase{"MaxSubstepsZero", [](json& j) { j["integrator"]["max_substeps"] = 0; },
                     "integrator.max_substeps"},
        BadValueCase{"FrictionNegative", [](json& j) { j["ground"]["friction"] = -0.1; },
                     "ground.friction"},
        BadValueCase{"DampingRatioAboveOne", [](json& j) { j["ground"]["damping_ratio"] = 2; },
                     "ground.damping_ratio"},
        BadValueCase{"GroundNormalZero", [](json& j) { j["ground"]["normal"] = {0, 0, 0}; },
                     "ground.normal"},
        BadValueCase{"GroundNotObject", [](json& j) { j["ground"] = true; }, "ground"},
        BadValueCase{"ContactStiffnessZero", [](json& j) { j["contact"] = {{"stiffness", 0}}; },
                     "contact.stiffness"},
        BadValueCase{"ContactFrictionNegative",
                     [](json& j) { j["contact"] = {{"friction", -1}}; }, "contact.friction"},
        BadValueCase{"ContactUnknownKey", [](json& j) { j["contact"] = {{"stiff", 1}}; },
                     "contact.stiff"},
        BadValueCase{"SelfContactString", [](json& j) { j["bodies"][0]["self_contact"] = "no"; },
                     "bodies[0].self_contact"},
        BadValueCase{"GuardAboveOne", [](json& j) { j["guard_singular_value"] = 1.5; },
                     "guard_singular_value"},
        BadValueCase{"SizeNegative", [](json& j) { box(j)["size"][1] = -0.05; },
                     "bodies[0].mesh.box.size[1]"},
        BadValueCase{"SizeZero", [](json& j) { box(j)["size"][0] = 0; }, "bodies[0].mesh.box.size[0]"},
        BadValueCase{"SizeString", [](json& j) { box(j)["size"] = "big"; }, "bodies[0].mesh.box.size"},
        BadValueCase{"CellsZero", [](json& j) { box(j)["cells"][0] = 0; }, "bodies[0].mesh.box.cells[0]"},
        BadValueCase{"CellsFractional", [](json& j) { box(j)["cells"][2] = 2.5; },
                     "bodies[0].mesh.box.cells[2]"},
        BadValueCase{"CellsMissing", [](json& j) { box(j).erase("cells"); }, "bodies[0].mesh.box.cells"},
        BadValueCase{"DensityNegative", [](json& j) { material(j)["density"] = -5; },
                     "bodies[0].material.density"},
        BadValueCase{"DensityString", [](json& j) { material(j)["density"] = "heavy"; },
                     "bodies[0].material.density"},
        BadValueCase{"YoungsModulusNegative", [](json& j) { material(j)["youngs_modulus"] = -3; },
                     "bodies[0].material.youngs_modulus"},
        BadValueCase{"YoungsModulusZero", [](json& j) { material(j)["youngs_modulus"] = 0; },
                     "bodies[0].material.youngs_modulus"},
        BadValueCase{"PoissonHalf", [](json& j) { material(j)["poisson_ratio"] = 0.5; },
                     "bodies[0].material.poisson_ratio"},
        BadValueCase{"PoissonMinusOne", [](json& j) { material(j)["poisson_ratio"] = -1; },
                     "bodies[0].material.poisson_ratio"},
        BadValueCase{"YoungWithLambda", [](json& j) { material(j)["lambda"] = 1e5; },
                     "bodies[0].material.lambda"},
        BadValueCase{"MuNegative",
                     [](json& j) { material(j) = {{"mu", -1}}; }, "bodies[0].material.mu"},
        BadValueCase{"PsiNegative", [](json& j) { material(j)["psi"] = -1; }, "bodies[0].material.psi"},
        BadValueCase{"BulkNegative", [](json& j) { material(j) = {{"lambda", -1e6}, {"mu", 1e5}}; },
                     "bodies[0].material.lambda"},
        BadValueCase{"UnknownPreset", [](json& j) { material(j) = "unobtainium"; }, "bodies[0].material"},
        BadValueCase{"UnknownBase", [](json& j) { material(j)["base"] = "cheese"; },
                     "bodies[0].material.base"},
        BadValueCase{"MaterialNumber", [](json& j) { material(j) = 5; }, "bodies[0].material"},
        BadValueCase{"UnknownMeshKind", [](json& j) { body(j)["mesh"] = {{"sphere", 1}}; },
                     "bodies[0].mesh.sphere"},
        BadValueCase{"NoMeshKind", [](json& j) { body(j)["mesh"] = json::object(); }, "bodies[0].mesh"},
        BadValueCase{"TwoMeshKinds", [](json& j) { body(j)["mesh"]["file"] = "a.msh"; }, "bodies[0].mesh"},
        BadValueCase{"MissingMesh", [](json& j) { body(j).erase("mesh"); }, "bodies[0].mesh"},
        BadValueCase{"MissingFile", [](json& j) { body(j)["mesh"] = {{"file", "no/such/mesh.msh"}}; },
                     "bodies[0].mesh.file"},
        BadValueCase{"FileWrongExtension", [](json& j) { body(j)["mesh"] = {{"file", "mesh.stl"}}; },
                     "bodies[0].mesh.file"},
        BadValueCase{"GeoWithoutSize", [](json& j) { body(j)["mesh"] = {{"geo", "x.geo"}}; },
                     "bodies[0].mesh.size"},
        BadValueCase{"GeoMissing", [](json& j) { body(j)["mesh"] = {{"geo", "x.geo"}, {"size", 0.01}}; },
                     "bodies[0].mesh.geo"},
        BadValueCase{"SizeWithBox", [](json& j) { body(j)["mesh"]["size"] = 0.01; }, "bodies[0].mesh.size"},
        BadValueCase{"SurfaceWithoutSize", [](json& j) { body(j)["mesh"] = {{"surface", "x.off"}}; },
                     "bodies[0].mesh.size"},
        BadValueCase{"SurfaceMissing",
                     [](json& j) { body(j)["mesh"] = {{"surface", "no/such.off"}, {"size", 0.01}}; },
                     "bodies[0].mesh.surface"},
        BadValueCase{"SurfaceWrongExtension",
                     [](json& j) { body(j)["mesh"] = {{"surface", "bunny.stl"}, {"size", 0.01}}; },
                     "bodies[0].mesh.surface"},
        BadValueCase{"SurfaceNumber", [](json& j) { body(j)["mesh"] = {{"surface", 3}, {"size", 0.01}}; },
                     "bodies[0].mesh.surface"},
        BadValueCase{"SurfaceBadCgalName",
                     [](json& j) { body(j)["mesh"] = {{"surface", "cgal:../x.off"}, {"size", 0.01}}; },
                     "bodies[0].mesh.surface"},
        BadValueCase{"HollowZero",
                     [](json& j) { body(j)["mesh"] = {{"surface", "x.off"}, {"size", 0.01}, {"hollow", 0}}; },
                     "bodies[0].mesh.hollow"},
        BadValueCase{"HollowNegative",
                     [](json& j) { body(j)["mesh"] = {{"surface", "x.off"}, {"size", 0.01}, {"hollow", -0.01}}; },
                     "bodies[0].mesh.hollow"},
        BadValueCase{"HollowString",
                     [](json& j) { body(j)["mesh"] = {{"surface", "x.off"}, {"size", 0.01}, {"hollow", "thin"}}; },
                     "bodies[0].mesh.hollow"},
        BadValueCase{"ScaleZero",
                     [](json& j) { body(j)["mesh"] = {{"surface", "x.off"}, {"size", 0.01}, {"scale", 0}}; },
                     "bodies[0].mesh.scale"},
        BadValueCase{"HollowWithGeo",
                     [](json& j) { body(j)["mesh"] = {{"geo", "x.geo"}, {"size", 0.01}, {"hollow", 0.01}}; },
                     "bodies[0].mesh.hollow"},
        BadValueCase{"ScaleWithBox", [](json& j) { body(j)["mesh"]["scale"] = 2; }, "bodies[0].mesh.scale"},
        BadValueCase{"SurfaceAndGeo",
                     [](json& j) { body(j)["mesh"] = {{"surface", "x.off"}, {"geo", "x.geo"}, {"size", 0.01}}; },
                     "bodies[0].mesh"},
        BadValueCase{"PositionNull", [](json& j) { body(j)["position"] = nullptr; }, "bodies[0].position"},
        BadValueCase{"RotationString", [](json& j) { body(j)["rotation_deg"][2] = "90"; },
                     "bodies[0].rotation_deg[2]"},
        BadValueCase{"NameWithSpace", [](json& j) { body(j)["name"] = "my slab"; }, "bodies[0].name"},
        BadValueCase{"NameWithSlash", [](json& j) { body(j)["name"] = "../x"; }, "bodies[0].name"},
        BadValueCase{"NameEmpty", [](json& j) { body(j)["name"] = ""; }, "bodies[0].name"},
        BadValueCase{"DuplicateName", [](json& j) { j["bodies"].push_back(j["bodies"][0]); },
                     "bodies[1].name"},
        BadValueCase{"DefaultNameClash",
                     [](json& j) {
                       j["bodies"].push_back(j["bodies"][0]);
                       j["bodies"][0]["name"] = "body1";
                       j["bodies"][1].erase("name");
                     },
                     "bodies[1].name"},
        BadValueCase{"BodiesEmpty", [](json& j) { j["bodies"] = json::array(); }, "bodies"},
        BadValueCase{"BodiesMissing", [](json& j) { j.erase("bodies"); }, "bodies"},
        BadValueCase{"BodyNotObject", [](json& j) { j["bodies"][0] = 3; }, "bodies[0]"},
        BadValueCase{"EndBeforeStart", [](json& j) { constraint(j)["end"] = 0.05; },
                     "bodies[0].constraints[0].end"},
        BadValueCase{"StartString", [](json& j) { constraint(j)["start"] = "now"; },
                     "bodies[0].constraints[0].start"},
        BadValueCase{"RegionMinAboveMax",
                     [](json& j) { constraint(j)["region"]["min"][1] = 0.5; },
                     "bodies[0].constraints[0].region.min[1]"},
        BadValueCase{"RegionMissing", [](json& j) { constraint(j).erase("region"); },
                     "bodies[0].constraints[0].region"},
        BadValueCase{"ConstraintsNotArray", [](json& j) { body(j)["constraints"] = json::object(); },
                     "bodies[0].constraints"},
        BadValueCase{"EveryFramesZero", [](json& j) { j["output"]["every_frames"] = 0; },
                     "output.every_frames"},
        BadValueCase{"EveryFramesFractional", [](json& j) { j["output"]["every_frames"] = 1.5; },
                     "output.every_frames"},
        BadValueCase{"UnknownOutputMesh", [](json& j) { j["output"]["meshes"] = {"obj", "stl"}; },
                     "output.meshes[1]"},
        BadValueCase{"OutputMeshesString", [](json& j) { j["output"]["meshes"] = "obj"; },
                     "output.meshes"},
        // Pictures.
        BadValueCase{"ImagesNotBool", [](json& j) { j["output"]["images"] = 1; }, "output.images"},
        BadValueCase{"ImageSizeOneNumber", [](json& j) { j["output"]["image_size"] = 640; },
                     "output.image_size"},
        BadValueCase{"ImageSizeThree", [](json& j) { j["output"]["image_size"] = {64, 48, 3}; },
                     "output.image_size"},
        BadValueCase{"ImageHeightTiny", [](json& j) { j["output"]["image_size"] = {64, 8}; },
                     "output.image_size[1]"},
        BadValueCase{"ImageWidthFractional",
                     [](json& j) { j["output"]["image_size"] = {64.5, 48}; }, "output.image_size[0]"},
        BadValueCase{"SheetFramesNegative", [](json& j) { j["output"]["contact_sheet_frames"] = -1; },
                     "output.contact_sheet_frames"},
        BadValueCase{"SheetFramesTooMany", [](json& j) { j["output"]["contact_sheet_frames"] = 33; },
                     "output.contact_sheet_frames"},
        BadValueCase{"CameraNotObject", [](json& j) { j["output"]["camera"] = {1, 2, 3}; },
                     "output.camera"},
        BadValueCase{"CameraTypo",
                     [](json& j) { j["output"]["camera"] = {{"eye", {0, 1, 3}}, {"target", {0, 0, 0}}, {"fov", 30}}; },
                     "output.camera.fov"},
        BadValueCase{"CameraWithoutEye", [](json& j) { j["output"]["camera"] = {{"target", {0, 0, 0}}}; },
                     "output.camera.eye"},
        BadValueCase{"CameraWithoutTarget", [](json& j) { j["output"]["camera"] = {{"eye", {0, 0, 1}}}; },
                     "output.camera.target"},
        BadValueCase{"CameraEyeTwoNumbers",
                     [](json& j) { j["output"]["camera"] = {{"eye", {0, 1}}, {"target", {0, 0, 0}}}; },
                     "output.camera.eye"},
        BadValueCase{"CameraTargetIsEye",
                     [](json& j) { j["output"]["camera"] = {{"eye", {1, 2, 3}}, {"target", {1, 2, 3}}}; },
                     "output.camera.target"},
        BadValueCase{"CameraUpAlongView",
                     [](json& j) {
                       j["output"]["camera"] = {{"eye", {0, 2, 0}}, {"target", {0, 0, 0}}, {"up", {0, 1, 0}}};
                     },
                     "output.camera.up"},
        BadValueCase{"CameraUpZero",
                     [](json& j) {
                       j["output"]["camera"] = {{"eye", {0, 0, 2}}, {"target", {0, 0, 0}}, {"up", {0, 0, 0}}};
                     },
                     "output.camera.up"},
        BadValueCase{"CameraFovZero",
                     [](json& j) {
                       j["output"]["camera"] = {{"eye", {0, 0, 2}}, {"target", {0, 0, 0}}, {"fov_deg", 0}};
                     },
                     "output.camera.fov_deg"},
        BadValueCase{"CameraFov180",
                     [](json& j) {
                       j["output"]["camera"] = {{"eye", {0, 0, 2}}, {"target", {0, 0, 0}}, {"fov_deg", 180}};
                     },
                     "output.camera.fov_deg"},
        // Plasticity and the intuitive controls.
        BadValueCase{"YieldNegative", [](json& j) { material(j)["yield"] = -0.01; },
                     "bodies[0].material.yield"},
        BadValueCase{"YieldString", [](json& j) { material(j)["yield"] = "soft"; },
                     "bodies[0].material.yield"},
        BadValueCase{"MaxPlasticNegative", [](json& j) { material(j)["max_plastic"] = -0.1; },
                     "bodies[0].material.max_plastic"},
        BadValueCase{"MaxPlasticTooLarge", [](json& j) { material(j)["max_plastic"] = 1.5; },
                     "bodies[0].material.max_plastic"},
        BadValueCase{"CreepZero", [](json& j) { material(j)["creep"] = 0; },
                     "bodies[0].material.creep"},
        BadValueCase{"ViolenceAboveOne",
                     [](json& j) {
                       material(j)["toughness"] = 5;
                       material(j)["violence"] = 1.5;
                     },
                     "bodies[0].material.violence"},
        BadValueCase{"ViolenceOnUnbreakable", [](json& j) { material(j)["violence"] = 0.5; },
                     "bodies[0].material.violence"},
        BadValueCase{"BrittlenessNegative", [](json& j) { material(j)["brittleness"] = -0.5; },
                     "bodies[0].material.brittleness"},
        BadValueCase{"BrittlenessString", [](json& j) { material(j)["brittleness"] = "high"; },
                     "bodies[0].material.brittleness"},
        BadValueCase{"BrittlenessWithYield",
                     [](json& j) {
                       material(j)["brittleness"] = 0.5;
                       material(j)["yield"] = 0.01;
                     },
                     "bodies[0].material.brittleness"},
        // Fracture.
        BadValueCase{"ToughnessNegative", [](json& j) { material(j)["toughness"] = -1; },
                     "bodies[0].material.toughness"},
        BadValueCase{"ToughnessZero", [](json& j) { material(j)["toughness"] = 0; },
                     "bodies[0].material.toughness"},
        BadValueCase{"ToughnessSoft", [](json& j) { material(j)["toughness"] = "soft"; },
                     "bodies[0].material.toughness"},
        BadValueCase{"ToughnessBool", [](json& j) { material(j)["toughness"] = true; },
                     "bodies[0].material.toughness"},
        BadValueCase{"ToughnessWithTensor",
                     [](json& j) {
                       material(j)["toughness"] = 5;
                       material(j)["toughness_tensor"] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
                     },
                     "bodies[0].material.toughness"},
        BadValueCase{"TensorNotSymmetric",
                     [](json& j) {
                       material(j)["toughness_tensor"] = {{2, 1, 0}, {0, 2, 0}, {0, 0, 2}};
                     },
                     "bodies[0].material.toughness_tensor"},
        BadValueCase{"TensorNotPositiveDefinite",
                     [](json& j) {
                       material(j)["toughness_tensor"] = {{1, 0, 0}, {0, -1, 0}, {0, 0, 1}};
                     },
                     "bodies[0].material.toughness_tensor"},
        BadValueCase{"TensorIndefinite",
                     [](json& j) {
                       material(j)["toughness_tensor"] = {{1, 2, 0}, {2, 1, 0}, {0, 0, 1}};
                     },
                     "bodies[0].material.toughness_tensor"},
        BadValueCase{"TensorTwoRows",
                     [](json& j) { material(j)["toughness_tensor"] = {{1, 0, 0}, {0, 1, 0}}; },
                     "bodies[0].material.toughness_tensor"},
        BadValueCase{"TensorShortRow",
                     [](json& j) {
                       material(j)["toughness_tensor"] = {{1, 0, 0}, {0, 1}, {0, 0, 1}};
                     },
                     "bodies[0].material.toughness_tensor[1]"},
        BadValueCase{"TensorEntryString",
                     [](json& j) {
                       material(j)["toughness_tensor"] = {{1, 0, 0}, {0, 1, 0}, {0, "x", 1}};
                     },
                     "bodies[0].material.toughness_tensor[2][1]"},
        BadValueCase{"FractureNumber", [](json& j) { body(j)["fracture"] = 1; }, "bodies[0].fracture"},
        BadValueCase{"FractureUnknownKey",
                     [](json& j) { body(j)["fracture"] = {{"max_splits", 4}}; },
                     "bodies[0].fracture.max_splits"},
        BadValueCase{"FractureEnabledString",
                     [](json& j) { body(j)["fracture"] = {{"enabled", "yes"}}; },
                     "bodies[0].fracture.enabled"},
        BadValueCase{"MaxSplitsZero",
                     [](json& j) { body(j)["fracture"] = {{"max_splits_per_step", 0}}; },
                     "bodies[0].fracture.max_splits_per_step"},
        BadValueCase{"MaxSplitsFractional",
                     [](json& j) { body(j)["fracture"] = {{"max_splits_per_step", 2.5}}; },
                     "bodies[0].fracture.max_splits_per_step"},
        BadValueCase{"CrackTipRoundsNegative",
                     [](json& j) { body(j)["fracture"] = {{"max_crack_tip_rounds", -1}}; },
                     "bodies[0].fracture.max_crack_tip_rounds"},
        BadValueCase{"SnapDistanceHalf",
                     [](json& j) { body(j)["fracture"] = {{"snap_distance", 0.5}}; },
                     "bodies[0].fracture.snap_distance"},
        BadValueCase{"SnapEdgeTooLarge",
                     [](json& j) { body(j)["fracture"] = {{"snap_edge", 0.7}}; },
                     "bodies[0].fracture.snap_edge"},
        BadValueCase{"SnapEdgeNegative",
                     [](json& j) { body(j)["fracture"] = {{"snap_edge", -0.1}}; },
                     "bodies[0].fracture.snap_edge"},
        BadValueCase{"QualityFloorZero",
                     [](json& j) { body(j)["fracture"] = {{"quality_floor", 0}}; },
                     "bodies[0].fracture.quality_floor"},
        BadValueCase{"QualityFloorOne",
                     [](json& j) { body(j)["fracture"] = {{"quality_floor", 1}}; },
                     "bodies[0].fracture.quality_floor"},
        BadValueCase{"SizeFloorOne",
                     [](json& j) { body(j)["fracture"] = {{"size_floor", 1}}; },
                     "bodies[0].fracture.size_floor"},
        BadValueCase{"CandidateMarginZero",
                     [](json& j) { body(j)["fracture"] = {{"candidate_margin", 0}}; },
                     "bodies[0].fracture.candidate_margin"},
        BadValueCase{"CandidateMarginAboveOne",
                     [](json& j) { body(j)["fracture"] = {{"candidate_margin", 1.5}}; },
                     "bodies[0].fracture.candidate_margin"}),
    caseLabel);

// ---- Text-level errors and files ----------------------------------------------------------

TEST(Scene, SyntaxErrorGivesSourceAndByte) {
  try {
    parseScene("{\"duration\": 1,\n \"fps\" 60}", "", "my.json");
    FAIL() << "no error";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_EQ(msg.rfind("my.json: JSON parse error at byte ", 0), 0u) << msg;
  }
}

TEST(Scene, DuplicateKeyIsNamed) {
  try {
    parseScene(R"({"bodies": [{"mesh": {"box": {"size": [1, 1, 1], "cells": [1, 1, 1]}},
                               "name": "a", "name": "b"}]})", "");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bodies[0].name: duplicate key"), std::string::npos)
        << e.what();
  }
}

TEST(Scene, CommentsAreAllowed) {
  const SceneDef s = parseScene(R"({
    // a comment
    "fps": 24, /* another */
    "bodies": [{"mesh": {"box": {"size": [1, 1, 1], "cells": [1, 1, 1]}}}]})", "");
  EXPECT_EQ(s.fps, 24);
}

class SceneFiles : public ::testing::Test {
 protected:
  void SetUp() override { fs::create_directories(dir_ / "meshes"); }
  void write(const fs::path& p, const std::string& text) {
    std::ofstream(p) << text;
  }
  test::ScratchDir scratch_{"bf_scene_test"};
  fs::path dir_ = scratch_.path();
};

TEST_F(SceneFiles, FilePathsAreRelativeToTheSceneFile) {
  write(dir_ / "meshes" / "tet.msh", "placeholder: only existence is checked when parsing\n");
  write(dir_ / "scene.json", R"({"bodies": [{"mesh": {"file": "meshes/tet.msh"}}]})");
  const SceneDef s = loadScene((dir_ / "scene.json").string());
  ASSERT_EQ(s.bodies.size(), 1u);
  EXPECT_EQ(s.bodies[0].mesh.kind, MeshSource::Kind::File);
  EXPECT_TRUE(fs::equivalent(s.bodies[0].mesh.path, dir_ / "meshes" / "tet.msh"));
  EXPECT_EQ(s.sceneDir, dir_.string());
}

TEST_F(SceneFiles, LoadErrorsStartWithThePath) {
  const std::string path = (dir_ / "scene.json").string();
  write(path, R"({"bodies": [{"mesh": {"file": "missing.msh"}}]})");
  try {
    loadScene(path);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(path + ": bodies[0].mesh.file: file not found", 0), 0u)
        << e.what();
  }
  write(path, "{ \"fps\": ");
  try {
    loadScene(path);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(path + ": JSON parse error at byte", 0), 0u) << e.what();
  }
  EXPECT_THROW(loadScene((dir_ / "nope.json").string()), Error);
}

TEST(Scene, DemoSceneIsValid) {
  const SceneDef s = loadScene(std::string(BF_SOURCE_DIR) + "/demos/scenes/soft_box_drop.json");
  EXPECT_TRUE(s.world.ground.enabled);
  ASSERT_EQ(s.bodies.size(), 1u);
  EXPECT_EQ(s.bodies[0].mesh.kind, MeshSource::Kind::Box);
  EXPECT_EQ(s.output.everyFrames, 2);
  EXPECT_TRUE(s.output.obj && s.output.vtu);
}

// Every scene shipped in demos/scenes parses (geo meshes are only checked to exist here; the
// runner tests and `make demo` mesh them).
TEST(Scene, ShippedScenesAreValid) {
  const fs::path dir = fs::path(BF_SOURCE_DIR) / "demos" / "scenes";
  int scenes = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.path().extension() != ".json") continue;
    // bunny.json's surface ships in libcgal-demo (scripts/install-deps.sh installs it).
    if (entry.path().filename() == "bunny.json" && !fs::is_regular_file(cgalDataArchive())) continue;
    ++scenes;
    EXPECT_NO_THROW(loadScene(entry.path().string())) << entry.path();
  }
  EXPECT_GE(scenes, 4);
  const SceneDef bar = loadScene((dir / "bar_pull.json").string());
  EXPECT_TRUE(bar.bodies[0].def.material.breakable());
  EXPECT_EQ(bar.world.gravity, Vec3::Zero());
  const SceneDef notch = loadScene((dir / "notched_bar.json").string());
  EXPECT_EQ(notch.bodies[0].mesh.kind, MeshSource::Kind::Geo);
  EXPECT_TRUE(notch.bodies[0].def.material.breakable());
  // The papers' four struck sheets: two brittle, two plastic, the last with a weak direction.
  for (const char* brittle : {"sheet_a_brittle.json", "sheet_b_light_brittle.json"}) {
    const Material m = loadScene((dir / brittle).string()).bodies[0].def.material;
    EXPECT_TRUE(m.breakable() && !m.plastic()) << brittle;
  }
  for (const char* plastic : {"sheet_c_plastic.json", "sheet_d_plastic_anisotropic.json"}) {
    const Material m = loadScene((dir / plastic).string()).bodies[0].def.material;
    EXPECT_TRUE(m.breakable() && m.plastic()) << plastic;
  }
  EXPECT_TRUE(loadScene((dir / "sheet_d_plastic_anisotropic.json").string()).bodies[0].def.material.anisotropic());
  const SceneDef slab = loadScene((dir / "glass_slab_drop.json").string());
  EXPECT_TRUE(slab.world.ground.enabled);
  EXPECT_TRUE(slab.bodies[0].def.material.breakable());
}

// A surface mesh source: the path is resolved against the scene folder, hollow and scale are
// read; without hollow the solid is meshed (hollow 0) and the scale is 1.
TEST(Scene, SurfaceMeshSourceIsParsed) {
  const fs::path dir = fs::temp_directory_path() / ("bf_scene_surface_" + std::to_string(getpid()));
  fs::create_directories(dir);
  std::ofstream(dir / "ball.off") << "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
                                  << "3 0 2 1\n3 0 1 3\n3 1 2 3\n3 0 3 2\n";
  json j = fullScene();
  body(j)["mesh"] = {{"surface", "ball.off"}, {"size", 0.02}, {"hollow", 0.005}, {"scale", 0.5}};
  const SceneDef s = parseScene(j.dump(), dir.string());
  EXPECT_EQ(s.bodies[0].mesh.kind, MeshSource::Kind::Surface);
  EXPECT_EQ(fs::path(s.bodies[0].mesh.path), dir / "ball.off");
  EXPECT_EQ(s.bodies[0].mesh.geoSize, 0.02);
  EXPECT_EQ(s.bodies[0].mesh.hollow, 0.005);
  EXPECT_EQ(s.bodies[0].mesh.surfaceScale, 0.5);
  body(j)["mesh"] = {{"surface", "ball.off"}, {"size", 0.02}};
  const SceneDef solid = parseScene(j.dump(), dir.string());
  EXPECT_EQ(solid.bodies[0].mesh.hollow, 0.0);
  EXPECT_EQ(solid.bodies[0].mesh.surfaceScale, 1.0);
  // A cgal: name is kept as given (it is extracted from CGAL's archive when the mesh is made),
  // or, without libcgal-demo, refused with a message saying to install it.
  body(j)["mesh"] = {{"surface", "cgal:meshes/bunny00.off"}, {"size", 0.02}};
  if (fs::is_regular_file(cgalDataArchive())) {
    EXPECT_EQ(parseScene(j.dump(), dir.string()).bodies[0].mesh.path, "cgal:meshes/bunny00.off");
  } else {
    EXPECT_NE(errorOf(j, dir.string()).find("bodies[0].mesh.surface: 'cgal:meshes/bunny00.off'"),
              std::string::npos);
    EXPECT_NE(errorOf(j, dir.string()).find("install Debian's libcgal-demo"), std::string::npos);
  }
  fs::remove_all(dir);
}

// The bunny scene loads and builds: one hollow bunny, standing on the ground, of a real
// bunny's size, with a moderate tet count, and a heavy weight above it. The mesh is made by
// gmsh on first use (about 10 s of CPU) and read from the build's mesh cache afterwards.
TEST(Scene, BunnySceneBuilds) {
  if (!fs::is_regular_file(cgalDataArchive())) GTEST_SKIP() << "libcgal-demo not installed";
  if (std::system("command -v gmsh > /dev/null 2>&1") != 0) GTEST_SKIP() << "gmsh not installed";
  const SceneDef scene =
      loadScene((fs::path(BF_SOURCE_DIR) / "demos" / "scenes" / "bunny.json").string());
  ASSERT_EQ(scene.bodies.size(), 1u);
  const MeshSource& src = scene.bodies[0].mesh;
  ASSERT_EQ(src.kind, MeshSource::Kind::Surface);
  const TetMesh mesh = loadMesh(src, defaultMeshCacheDir());
  EXPECT_GT(mesh.tetCount(), 1000);
  EXPECT_LT(mesh.tetCount(), 8000) << "keep the demo small";
  const auto world = buildWorld(scene, defaultMeshCacheDir());
  ASSERT_EQ(world->bodies().size(), 1u);
  const FemBody& b = *world->bodies()[0];
  EXPECT_TRUE(b.canFracture());
  EXPECT_EQ(b.pieceCount(), 1);
  // Standing on the ground (at most a few millimetres above it), 0.15-0.25 m tall.
  const Points& x = b.nodes().positions;
  const double bottom = x.row(1).minCoeff(), top = x.row(1).maxCoeff();
  EXPECT_GE(bottom, scene.world.ground.height);
  EXPECT_LT(bottom, scene.world.ground.height + 0.005);
  EXPECT_GT(top - bottom, 0.15);
  EXPECT_LT(top - bottom, 0.25);
  // Hollow: the shell's boundary has two separate sheets, the outer surface and the cavity's
  // wall (vertex-connected groups of boundary triangles).
  const std::vector<Tri> faces = boundaryFaces(mesh.tets);
  std::vector<int> parent(static_cast<std::size_t>(mesh.nodeCount()));
  for (std::size_t i = 0; i < parent.size(); ++i) parent[i] = static_cast<int>(i);
  auto find = [&](int i) {
    while (parent[static_cast<std::size_t>(i)] != i) i = parent[static_cast<std::size_t>(i)];
    return i;
  };
  for (const Tri& f : faces) {
    parent[static_cast<std::size_t>(find(f[1]))] = find(f[0]);
    parent[static_cast<std::size_t>(find(f[2]))] = find(f[0]);
  }
  std::set<int> sheets;
  for (const Tri& f : faces) sheets.insert(find(f[0]));
  EXPECT_EQ(sheets.size(), 2u);
  // The weight starts clear of the bunny, above its back, and moves down.
  ASSERT_EQ(scene.rigidBodies.size(), 1u);
  const RigidBodyDef& w = scene.rigidBodies[0];
  ASSERT_EQ(w.shape.kind, RigidShapeDef::Kind::Sphere);
  for (int n = 0; n < b.nodeCount(); ++n)
    ASSERT_GT((x.col(n) - w.position).norm(), w.shape.radius) << n;
  EXPECT_LT(w.velocity.y(), 0.0);
}

// README.md's "Scene format" section is demos/scene_format.md with every heading one level
// deeper and relative links prefixed with demos/ (scripts/sync-scene-format.py writes it).
TEST(Scene, FormatDocIsMirroredInTheReadme) {
  auto read = [](const fs::path& p) {
    std::ifstream in(p);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
  };
  const std::string doc = read(fs::path(BF_SOURCE_DIR) / "demos" / "scene_format.md");
  const std::string readme = read(fs::path(BF_SOURCE_DIR) / "README.md");
  // The section runs to the next second-level heading (its subsections are third-level).
  const auto start = readme.find("## Scene format");
  const auto next = start == std::string::npos ? start : readme.find("\n## ", start + 1);
  const auto end = next == std::string::npos ? next : next + 1;
  ASSERT_NE(start, std::string::npos);
  ASSERT_NE(end, std::string::npos);
  std::string expected;
  std::istringstream lines(doc);
  for (std::string line; std::getline(lines, line);) {
    if (!line.empty() && line[0] == '#') line = "#" + line;
    // "](target)" with a relative target becomes "](demos/target)".
    for (std::size_t at = line.find("]("); at != std::string::npos; at = line.find("](", at + 2)) {
      const std::string rest = line.substr(at + 2);
      const bool relative = rest.rfind("http:", 0) != 0 && rest.rfind("https:", 0) != 0 &&
                            rest.rfind("#", 0) != 0 && rest.rfind("/", 0) != 0;
      if (relative) line.insert(at + 2, "demos/");
    }
    expected += line + "\n";
  }
  std::string section = readme.substr(start, end - start);
  while (!section.empty() && section.back() == '\n') section.pop_back();
  while (!expected.empty() && expected.back() == '\n') expected.pop_back();
  EXPECT_EQ(section, expected) << "run scripts/sync-scene-format.py";
}

// ---- Rigid bodies ----------------------------------------------------------------------------

json rigidScene() {
  return json::parse(R"({
    "bullet": {"substep": 0.002},
    "bodies": [{"name": "block", "mesh": {"box": {"size": [0.1, 0.1, 0.1], "cells": [1, 1, 1]}},
                "friction": 0.3, "restitution": 0.2}],
    "rigid_bodies": [
      {"name": "ball", "shape": {"sphere": {"radius": 0.05}}, "mass": 2, "position": [1, 2, 3],
       "rotation_deg": [0, 0, 90], "velocity": [0, -1, 0], "angular_velocity": [0, 0, 3],
       "friction": 0.7, "restitution": 0.4},
      {"name": "crate", "shape": {"box": {"half_extents": [0.1, 0.2, 0.3]}}},
      {"shape": {"capsule": {"radius": 0.02, "half_height": 0.1}}, "mass": 1},
      {"shape": {"cylinder": {"radius": 0.03, "half_height": 0.2}}, "mass": 1},
      {"shape": {"convex_hull": {"points": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]}}, "mass": 0}
    ]
  })");
}

TEST(Scene, RigidBodyKeysParse) {
  const SceneDef s = parseScene(rigidScene().dump(), "");
  EXPECT_EQ(s.bulletSubstep, 0.002);
  ASSERT_EQ(s.bodies.size(), 1u);
  EXPECT_EQ(s.bodies[0].friction, 0.3);
  EXPECT_EQ(s.bodies[0].restitution, 0.2);
  ASSERT_EQ(s.rigidBodies.size(), 5u);
  const RigidBodyDef& ball = s.rigidBodies[0];
  EXPECT_EQ(ball.name, "ball");
  EXPECT_EQ(ball.shape.kind, RigidShapeDef::Kind::Sphere);
  EXPECT_EQ(ball.shape.radius, 0.05);
  EXPECT_EQ(ball.mass, 2.0);
  EXPECT_EQ(ball.position, Vec3(1, 2, 3));
  EXPECT_TRUE(ball.rotation.isApprox(rotationFromEulerDegrees(Vec3(0, 0, 90))));
  EXPECT_EQ(ball.velocity, Vec3(0, -1, 0));
  EXPECT_EQ(ball.angularVelocity, Vec3(0, 0, 3));
  EXPECT_EQ(ball.friction, 0.7);
  EXPECT_EQ(ball.restitution, 0.4);
  const RigidBodyDef& crate = s.rigidBodies[1];
  EXPECT_EQ(crate.shape.kind, RigidShapeDef::Kind::Box);
  EXPECT_EQ(crate.shape.halfExtents, Vec3(0.1, 0.2, 0.3));
  EXPECT_EQ(crate.mass, 1.0);  // the documented default
  EXPECT_EQ(crate.friction, 0.5);
  EXPECT_EQ(crate.restitution, 0.0);
  EXPECT_TRUE(crate.rotation.isApprox(Mat3::Identity()));
  EXPECT_EQ(s.rigidBodies[2].shape.kind, RigidShapeDef::Kind::Capsule);
  EXPECT_EQ(s.rigidBodies[2].shape.halfHeight, 0.1);
  EXPECT_EQ(s.rigidBodies[2].name, "rigid2");
  EXPECT_EQ(s.rigidBodies[3].shape.kind, RigidShapeDef::Kind::Cylinder);
  EXPECT_EQ(s.rigidBodies[3].shape.radius, 0.03);
  EXPECT_EQ(s.rigidBodies[4].shape.kind, RigidShapeDef::Kind::ConvexHull);
  EXPECT_EQ(s.rigidBodies[4].shape.points.size(), 4u);
  EXPECT_EQ(s.rigidBodies[4].mass, 0.0);
  // Without rigid bodies nothing changes: FEM defaults, the default Bullet substep.
  const SceneDef plain = parseScene(fullScene().dump(), "");
  EXPECT_TRUE(plain.rigidBodies.empty());
  EXPECT_EQ(plain.bulletSubstep, 1.0 / 240.0);
  EXPECT_EQ(plain.bodies[0].friction, 0.5);
  EXPECT_EQ(plain.bodies[0].restitution, 0.0);
}

TEST(Scene, BulletShardKeysOverrideOnlyWhatTheyName) {
  json j = rigidScene();
  EXPECT_FALSE(parseScene(j.dump(), "").shards.maxTets.has_value()) << "absent: ShardDef's default";
  j["bullet"]["shards"] = {{"enabled", false},          {"max_tets", 40},
                           {"settle_energy", 0.01},     {"settle_time", 0.5},
                           {"convexity", 0.9},          {"tets_per_part", 4},
                           {"collision_margin", 0.002}, {"linear_damping", 0.1},
                           {"angular_damping", 0.2},    {"linear_sleeping_threshold", 0.05},
                           {"angular_sleeping_threshold", 2.5}, {"sleep_speed", 0.05},
                           {"sleep_time", 0.75}};
  const ShardSettings s = parseScene(j.dump(), "").shards;
  EXPECT_EQ(s.enabled, false);
  EXPECT_EQ(s.maxTets, 40);
  EXPECT_EQ(s.settleEnergy, 0.01);
  EXPECT_EQ(s.settleTime, 0.5);
  EXPECT_EQ(s.convexity, 0.9);
  EXPECT_EQ(s.tetsPerPart, 4);
  EXPECT_EQ(s.collisionMargin, 0.002);
  EXPECT_EQ(s.linearDamping, 0.1);
  EXPECT_EQ(s.angularDamping, 0.2);
  EXPECT_EQ(s.linearSleepingThreshold, 0.05);
  EXPECT_EQ(s.angularSleepingThreshold, 2.5);
  EXPECT_EQ(s.sleepSpeed, 0.05);
  EXPECT_EQ(s.sleepTime, 0.75);
  j["bullet"]["shards"] = {{"max_tets", 0}};
  const ShardSettings one = parseScene(j.dump(), "").shards;
  EXPECT_EQ(one.maxTets, 0);
  EXPECT_FALSE(one.enabled.has_value());
  EXPECT_FALSE(one.linearDamping.has_value());
}

TEST(Scene, BulletContactKeysOverrideOnlyWhatTheyName) {
  json j = rigidScene();
  const SceneDef plain = parseScene(j.dump(), "");
  EXPECT_FALSE(plain.coupling.margin.has_value());
  EXPECT_FALSE(plain.multipointPlanes.has_value());
  j["bullet"]["contact"] = {{"stiffness", 0.2},  {"kinetic_ratio", 0.5},      {"margin", 0.01},
                            {"look_ahead", true}, {"speculative", false}, {"max_push_velocity", 0.1}, {"support_damping", 50}};
  j["bullet"]["multipoint_planes"] = false;
  j["bullet"]["multipoint_convex"] = true;
  j["bullet"]["resting"] = {{"enabled", false}, {"rolling_friction", 0.004}};
  EXPECT_FALSE(plain.resting.enabled.has_value());
  EXPECT_FALSE(plain.resting.rollingFriction.has_value());
  const SceneDef s = parseScene(j.dump(), "");
  EXPECT_EQ(s.resting.enabled, false);
  EXPECT_EQ(s.resting.rollingFriction, 0.004);
  EXPECT_EQ(s.coupling.stiffness, 0.2);
  EXPECT_EQ(s.coupling.kineticRatio, 0.5);
  EXPECT_EQ(s.coupling.margin, 0.01);
  EXPECT_EQ(s.coupling.lookAhead, true);
  EXPECT_EQ(s.coupling.speculative, false);
  EXPECT_EQ(s.coupling.maxPushVelocity, 0.1);
  EXPECT_EQ(s.coupling.supportDamping, 50.0);
  EXPECT_EQ(s.multipointPlanes, false);
  EXPECT_EQ(s.multipointConvex, true);
}

TEST(Scene, RigidBodiesAloneNeedNoFemBody) {
  json j = rigidScene();
  j.erase("bodies");
  EXPECT_EQ(parseScene(j.dump(), "").bodies.size(), 0u);
  j["bodies"] = json::array();
  EXPECT_EQ(parseScene(j.dump(), "").bodies.size(), 0u);
  j.erase("rigid_bodies");
  j.erase("bullet");
  EXPECT_EQ(errorOf(j).rfind("bodies:", 0), 0u) << errorOf(j);
}

class SceneRigidBadValue : public ::testing::TestWithParam<BadValueCase> {};

TEST_P(SceneRigidBadValue, IsRejectedWithItsPath) { expectRefusedWithPath(rigidScene(), GetParam()); }

json& rigid(json& j, int i) { return j["rigid_bodies"][static_cast<std::size_t>(i)]; }

INSTANTIATE_TEST_SUITE_P(
    RigidValues, SceneRigidBadValue,
    ::testing::Values(
        BadValueCase{"NotArray", [](json& j) { j["rigid_bodies"] = 3; }, "rigid_bodies"},
        BadValueCase{"NotObject", [](json& j) { rigid(j, 1) = "ball"; }, "rigid_bodies[1]"},
        BadValueCase{"UnknownKey", [](json& j) { rigid(j, 1)["masss"] = 1; }, "rigid_bodies[1].masss"},
        BadValueCase{"NameUnsafe", [](json& j) { rigid(j, 0)["name"] = "a b"; }, "rigid_bodies[0].name"},
        BadValueCase{"NameDuplicate", [](json& j) { rigid(j, 1)["name"] = "ball"; }, "rigid_bodies[1].name"},
        BadValueCase{"NameClashesWithBody", [](json& j) { rigid(j, 0)["name"] = "block"; },
                     "rigid_bodies[0].name"},
        BadValueCase{"ShapeMissing", [](json& j) { rigid(j, 1).erase("shape"); }, "rigid_bodies[1].shape"},
        BadValueCase{"ShapeTwoKinds",
                     [](json& j) { rigid(j, 0)["shape"]["box"] = {{"half_extents", {1, 1, 1}}}; },
                     "rigid_bodies[0].shape"},
        BadValueCase{"ShapeEmpty", [](json& j) { rigid(j, 0)["shape"] = json::object(); },
                     "rigid_bodies[0].shape"},
        BadValueCase{"ShapeUnknown", [](json& j) { rigid(j, 0)["shape"] = {{"cone", 1}}; },
                     "rigid_bodies[0].shape.cone"},
        BadValueCase{"SphereRadiusNegative",
                     [](json& j) { rigid(j, 0)["shape"]["sphere"]["radius"] = -1; },
                     "rigid_bodies[0].shape.sphere.radius"},
        BadValueCase{"SphereRadiusMissing",
                     [](json& j) { rigid(j, 0)["shape"]["sphere"] = json::object(); },
                     "rigid_bodies[0].shape.sphere.radius"},
        BadValueCase{"SphereTypo", [](json& j) { rigid(j, 0)["shape"]["sphere"]["radious"] = 1; },
                     "rigid_bodies[0].shape.sphere.radious"},
        BadValueCase{"BoxHalfExtentZero",
                     [](json& j) { rigid(j, 1)["shape"]["box"]["half_extents"][2] = 0; },
                     "rigid_bodies[1].shape.box.half_extents[2]"},
        BadValueCase{"BoxHalfExtentsShort",
                     [](json& j) { rigid(j, 1)["shape"]["box"]["half_extents"] = {1, 2}; },
                     "rigid_bodies[1].shape.box.half_extents"},
        BadValueCase{"CapsuleHalfHeightZero",
                     [](json& j) { rigid(j, 2)["shape"]["capsule"]["half_height"] = 0; },
                     "rigid_bodies[2].shape.capsule.half_height"},
        BadValueCase{"CylinderRadiusString",
                     [](json& j) { rigid(j, 3)["shape"]["cylinder"]["radius"] = "3"; },
                     "rigid_bodies[3].shape.cylinder.radius"},
        BadValueCase{"HullTooFewPoints",
                     [](json& j) { rigid(j, 4)["shape"]["convex_hull"]["points"].erase(0); },
                     "rigid_bodies[4].shape.convex_hull.points"},
        BadValueCase{"HullPointBad",
                     [](json& j) { rigid(j, 4)["shape"]["convex_hull"]["points"][2][1] = "x"; },
                     "rigid_bodies[4].shape.convex_hull.points[2][1]"},
        BadValueCase{"HullFlat",
                     [](json& j) { rigid(j, 4)["shape"]["convex_hull"]["points"][3] = {1, 1, 0}; },
                     "rigid_bodies[4].shape.convex_hull.points"},
        BadValueCase{"MeshMissingFile",
                     [](json& j) { rigid(j, 1)["shape"] = {{"mesh", {{"file", "nowhere.obj"}}}}; },
                     "rigid_bodies[1].shape.mesh.file"},
        BadValueCase{"MeshWrongType",
                     [](json& j) { rigid(j, 1)["shape"] = {{"mesh", {{"file", "x.msh"}}}}; },
                     "rigid_bodies[1].shape.mesh.file"},
        BadValueCase{"MassNegative", [](json& j) { rigid(j, 0)["mass"] = -2; }, "rigid_bodies[0].mass"},
        BadValueCase{"MassString", [](json& j) { rigid(j, 0)["mass"] = "heavy"; }, "rigid_bodies[0].mass"},
        BadValueCase{"StaticMoving", [](json& j) { rigid(j, 0)["mass"] = 0; }, "rigid_bodies[0].velocity"},
        BadValueCase{"PositionShort", [](json& j) { rigid(j, 0)["position"] = {1}; },
                     "rigid_bodies[0].position"},
        BadValueCase{"RotationString", [](json& j) { rigid(j, 0)["rotation_deg"][0] = "x"; },
                     "rigid_bodies[0].rotation_deg[0]"},
        BadValueCase{"VelocityNull", [](json& j) { rigid(j, 0)["velocity"] = nullptr; },
                     "rigid_bodies[0].velocity"},
        BadValueCase{"AngularVelocityShort", [](json& j) { rigid(j, 0)["angular_velocity"] = {1, 2}; },
                     "rigid_bodies[0].angular_velocity"},
        BadValueCase{"FrictionNegative", [](json& j) { rigid(j, 0)["friction"] = -0.1; },
                     "rigid_bodies[0].friction"},
        BadValueCase{"RestitutionAboveOne", [](json& j) { rigid(j, 0)["restitution"] = 1.5; },
                     "rigid_bodies[0].restitution"},
        BadValueCase{"BodyFrictionNegative", [](json& j) { j["bodies"][0]["friction"] = -1; },
                     "bodies[0].friction"},
        BadValueCase{"BodyRestitutionNegative", [](json& j) { j["bodies"][0]["restitution"] = -1; },
                     "bodies[0].restitution"},
        BadValueCase{"BulletNotObject", [](json& j) { j["bullet"] = 1; }, "bullet"},
        BadValueCase{"BulletTypo", [](json& j) { j["bullet"]["substeps"] = 1; }, "bullet.substeps"},
        BadValueCase{"BulletSubstepZero", [](json& j) { j["bullet"]["substep"] = 0; }, "bullet.substep"},
        BadValueCase{"BulletSubstepHuge", [](json& j) { j["bullet"]["substep"] = 1; }, "bullet.substep"},
        BadValueCase{"ShardsNotObject", [](json& j) { j["bullet"]["shards"] = 3; }, "bullet.shards"},
        BadValueCase{"ShardsTypo", [](json& j) { j["bullet"]["shards"]["max_tet"] = 3; }, "bullet.shards.max_tet"},
        BadValueCase{"ShardsEnabledNotBool", [](json& j) { j["bullet"]["shards"]["enabled"] = 1; },
                     "bullet.shards.enabled"},
        BadValueCase{"ShardsMaxTetsNegative", [](json& j) { j["bullet"]["shards"]["max_tets"] = -1; },
                     "bullet.shards.max_tets"},
        BadValueCase{"ShardsMaxTetsFraction", [](json& j) { j["bullet"]["shards"]["max_tets"] = 2.5; },
                     "bullet.shards.max_tets"},
        BadValueCase{"ShardsSettleEnergyNegative", [](json& j) { j["bullet"]["shards"]["settle_energy"] = -1; },
                     "bullet.shards.settle_energy"},
        BadValueCase{"ShardsSettleTimeNaN", [](json& j) { j["bullet"]["shards"]["settle_time"] = "nan"; },
                     "bullet.shards.settle_time"},
        BadValueCase{"ShardsConvexityZero", [](json& j) { j["bullet"]["shards"]["convexity"] = 0; },
                     "bullet.shards.convexity"},
        BadValueCase{"ShardsTetsPerPartZero", [](json& j) { j["bullet"]["shards"]["tets_per_part"] = 0; },
                     "bullet.shards.tets_per_part"},
        BadValueCase{"ShardsMarginNegative", [](json& j) { j["bullet"]["shards"]["collision_margin"] = -0.1; },
                     "bullet.shards.collision_margin"},
        BadValueCase{"ShardsLinearDampingAboveOne", [](json& j) { j["bullet"]["shards"]["linear_damping"] = 1.5; },
                     "bullet.shards.linear_damping"},
        BadValueCase{"ShardsAngularDampingNegative",
                     [](json& j) { j["bullet"]["shards"]["angular_damping"] = -0.5; }, "bullet.shards.angular_damping"},
        BadValueCase{"ShardsLinearSleepNegative",
                     [](json& j) { j["bullet"]["shards"]["linear_sleeping_threshold"] = -1; },
                     "bullet.shards.linear_sleeping_threshold"},
        BadValueCase{"ShardsAngularSleepNotNumber",
                     [](json& j) { j["bullet"]["shards"]["angular_sleeping_threshold"] = true; },
                     "bullet.shards.angular_sleeping_threshold"},
        BadValueCase{"ShardsSleepSpeedNegative", [](json& j) { j["bullet"]["shards"]["sleep_speed"] = -0.01; },
                     "bullet.shards.sleep_speed"},
        BadValueCase{"RestingRollingFrictionNegative",
                     [](json& j) { j["bullet"]["resting"]["rolling_friction"] = -0.001; },
                     "bullet.resting.rolling_friction"},
        BadValueCase{"RestingEnabledNotBool", [](json& j) { j["bullet"]["resting"]["enabled"] = 1; },
                     "bullet.resting.enabled"},
        BadValueCase{"ShardsSleepTimeZero", [](json& j) { j["bullet"]["shards"]["sleep_time"] = 0; },
                     "bullet.shards.sleep_time"},
        BadValueCase{"CouplingNotObject", [](json& j) { j["bullet"]["contact"] = "soft"; }, "bullet.contact"},
        BadValueCase{"CouplingTypo", [](json& j) { j["bullet"]["contact"]["stifness"] = 0.1; }, "bullet.contact.stifness"},
        BadValueCase{"CouplingStiffnessTooHigh", [](json& j) { j["bullet"]["contact"]["stiffness"] = 0.5; },
                     "bullet.contact.stiffness"},
        BadValueCase{"CouplingKineticRatioZero", [](json& j) { j["bullet"]["contact"]["kinetic_ratio"] = 0; },
                     "bullet.contact.kinetic_ratio"},
        BadValueCase{"CouplingMarginNegative", [](json& j) { j["bullet"]["contact"]["margin"] = -0.001; },
                     "bullet.contact.margin"},
        BadValueCase{"CouplingLookAheadNotBool", [](json& j) { j["bullet"]["contact"]["look_ahead"] = 1; },
                     "bullet.contact.look_ahead"},
        BadValueCase{"CouplingPushZero", [](json& j) { j["bullet"]["contact"]["max_push_velocity"] = 0; },
                     "bullet.contact.max_push_velocity"},
        BadValueCase{"CouplingSupportNegative", [](json& j) { j["bullet"]["contact"]["support_damping"] = -1; },
                     "bullet.contact.support_damping"},
        BadValueCase{"MultipointNotBool", [](json& j) { j["bullet"]["multipoint_planes"] = "yes"; },
                     "bullet.multipoint_planes"},
        BadValueCase{"BulletWithoutRigidBodies",
                     [](json& j) { j.erase("rigid_bodies"); }, "bullet"}),
    caseLabel);

TEST_F(SceneFiles, RigidMeshMustBeStaticAndIsRelativeToTheScene) {
  write(dir_ / "meshes" / "ramp.obj", "v 0 0 0\nv 1 0 0\nv 0 0 1\nf 1 2 3\n");
  json j = rigidScene();
  j["rigid_bodies"][1]["shape"] = {{"mesh", {{"file", "meshes/ramp.obj"}}}};
  j["rigid_bodies"][1]["mass"] = 0;
  write(dir_ / "scene.json", j.dump());
  const SceneDef s = loadScene((dir_ / "scene.json").string());
  EXPECT_EQ(s.rigidBodies[1].shape.kind, RigidShapeDef::Kind::Mesh);
  EXPECT_TRUE(fs::equivalent(s.rigidBodies[1].shape.path, dir_ / "meshes" / "ramp.obj"));
  j["rigid_bodies"][1].erase("mass");  // default 1 kg: not allowed for a mesh
  const std::string msg = errorOf(j, dir_.string());
  EXPECT_EQ(msg.rfind("rigid_bodies[1].mass: must be 0", 0), 0u) << msg;
}

TEST_F(SceneFiles, ObjIsTriangulatedWithAllIndexForms) {
  write(dir_ / "quad.obj",
        "# a quad and a triangle\nmtllib x.mtl\no quad\nv 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\r\n"
        "vn 0 1 0\nvt 0 0\nf 1/1/1 2//1 3/1 4\nf -1 -2 -3\n");
  const TriangleSoup soup = readObjTriangles((dir_ / "quad.obj").string());
  ASSERT_EQ(soup.vertices.size(), 4u);
  EXPECT_EQ(soup.vertices[2], Vec3(1, 0, 1));
  ASSERT_EQ(soup.triangles.size(), 3u);  // the quad as a fan of two, then the triangle
  EXPECT_EQ(soup.triangles[0], (std::array<int, 3>{0, 1, 2}));
  EXPECT_EQ(soup.triangles[1], (std::array<int, 3>{0, 2, 3}));
  EXPECT_EQ(soup.triangles[2], (std::array<int, 3>{3, 2, 1}));
}

TEST_F(SceneFiles, MalformedObjNamesFileAndLine) {
  const std::string path = (dir_ / "bad.obj").string();
  const std::pair<const char*, const char*> cases[] = {
      {"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", ":4: face vertex index 4 out of range"},
      {"v 0 0 0\nv 1 zero 0\n", ":2: vertex coordinate 'zero'"},
      {"# c\nv 0 0\n", ":2: vertex needs 3 coordinates"},
      {"v 0 0 0\nv 1 0 0\nf 1 2\n", ":3: face needs at least 3 vertices"},
      {"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", ":4: face vertex 'x' is not an index"},
      {"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", ":4: face vertex index 0 out of range"},
      {"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -4 1 2\n", ":4: face vertex index -4 out of range"},
      {"v 0 0 0\nv 1e999 0 0\n", ":2: vertex coordinate"},
  };
  for (const auto& [text, expected] : cases) {
    write(path, text);
    try {
      readObjTriangles(path);
      ADD_FAILURE() << "no error for " << text;
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).rfind(path + expected, 0), 0u) << e.what();
    }
  }
  write(path, "v 0 0 0\n");
  EXPECT_THROW(readObjTriangles(path), Error);  // no faces
  EXPECT_THROW(readObjTriangles((dir_ / "missing.obj").string()), Error);
}

TEST(Scene, SafeNames) {
  EXPECT_TRUE(isSafeName("slab_2-b"));
  EXPECT_FALSE(isSafeName(""));
  EXPECT_FALSE(isSafeName("a.b"));
  EXPECT_FALSE(isSafeName(std::string(65, 'a')));
}

}  // namespace
}  // namespace bf::scene

#endif  // BF_HAVE_SCENE

namespace bf::scene {
namespace {

json jointScene() {
  json j = rigidScene();
  j["joints"] = json::parse(R"([
    {"type": "point", "body": "ball", "pivot": [1, 3, 3]},
    {"type": "hinge", "body": "crate", "other": "ball", "pivot": [0, 0.2, 0], "axis": [0, 0, 2]}
  ])");
  j["rigid_bodies"][1]["mass"] = 5;
  return j;
}

TEST(Scene, JointsAreParsed) {
  const SceneDef s = parseScene(jointScene().dump(), "");
  ASSERT_EQ(s.joints.size(), 2u);
  EXPECT_EQ(s.joints[0].type, JointDef::Type::Point);
  EXPECT_EQ(s.joints[0].body, 0);
  EXPECT_EQ(s.joints[0].other, -1);  // the world
  EXPECT_EQ(s.joints[0].pivot, Vec3(1, 3, 3));
  EXPECT_EQ(s.joints[1].type, JointDef::Type::Hinge);
  EXPECT_EQ(s.joints[1].body, 1);
  EXPECT_EQ(s.joints[1].other, 0);
  EXPECT_EQ(s.joints[1].axis, Vec3(0, 0, 1));  // normalised
}

class SceneJointBadValue : public ::testing::TestWithParam<BadValueCase> {};

TEST_P(SceneJointBadValue, IsRejectedWithItsPath) { expectRefusedWithPath(jointScene(), GetParam()); }

INSTANTIATE_TEST_SUITE_P(
    JointValues, SceneJointBadValue,
    ::testing::Values(
        BadValueCase{"NotArray", [](json& j) { j["joints"] = 1; }, "joints"},
        BadValueCase{"WithoutRigidBodies",
                     [](json& j) {
                       j.erase("rigid_bodies");
                       j.erase("bullet");
                     },
                     "joints"},
        BadValueCase{"UnknownKey", [](json& j) { j["joints"][0]["pivott"] = 1; }, "joints[0].pivott"},
        BadValueCase{"TypeMissing", [](json& j) { j["joints"][0].erase("type"); }, "joints[0].type"},
        BadValueCase{"TypeUnknown", [](json& j) { j["joints"][0]["type"] = "slider"; }, "joints[0].type"},
        BadValueCase{"BodyUnknown", [](json& j) { j["joints"][0]["body"] = "nobody"; }, "joints[0].body"},
        BadValueCase{"BodyStatic", [](json& j) { j["joints"][0]["body"] = "rigid4"; }, "joints[0].body"},
        BadValueCase{"OtherItself", [](json& j) { j["joints"][1]["other"] = "crate"; }, "joints[1].other"},
        BadValueCase{"PivotMissing", [](json& j) { j["joints"][0].erase("pivot"); }, "joints[0].pivot"},
        BadValueCase{"PivotNaN", [](json& j) { j["joints"][0]["pivot"] = {0, "x", 0}; }, "joints[0].pivot[1]"},
        BadValueCase{"HingeAxisMissing", [](json& j) { j["joints"][1].erase("axis"); }, "joints[1].axis"},
        BadValueCase{"HingeAxisZero", [](json& j) { j["joints"][1]["axis"] = {0, 0, 0}; }, "joints[1].axis"},
        BadValueCase{"PointAxis", [](json& j) { j["joints"][0]["axis"] = {1, 0, 0}; }, "joints[0].axis"}),
    caseLabel);

}  // namespace
}  // namespace bf::scene
