// The headless runner: determinism, the files and summary it writes, free-fall physics, and
// the fracture-sim command line (run as a child process).
#ifdef BF_HAVE_SCENE

#include "scene/run.h"

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "bullet_fracture/error.h"
#include "bullet_fracture/tet_mesh.h"
#include "render/contact_sheet.h"
#include "render/png_io.h"
#include "render/renderer.h"
#include "scene/pictures.h"
#include "scene/scene.h"
#include "support/scratch_dir.h"

namespace bf::scene {
namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

// A small tilted rubber box dropped onto the ground: contact, deformation and rotation in a
// few hundred substeps.
json smallDrop() {
  return json::parse(R"({
    "duration": 0.2, "fps": 60,
    "ground": {"height": 0.0, "friction": 0.5},
    "bodies": [{
      "name": "cube",
      "mesh": {"box": {"size": [0.1, 0.1, 0.1], "cells": [2, 2, 2]}},
      "material": {"base": "rubber", "youngs_modulus": 2e5, "psi": 20},
      "position": [0, 0.07, 0], "rotation_deg": [10, 0, 20],
      "velocity": [0.2, -0.5, 0], "angular_velocity": [0, 1, 0]
    }],
    "output": {"every_frames": 2, "meshes": ["obj", "ply", "vtu"]}
  })");
}

// A small soft bar with a finite toughness pulled apart by its driven ends, no gravity: it
// must break within a few thousand substeps.
json pulledBar() {
  return json::parse(R"({
    "duration": 0.3, "fps": 30, "gravity": [0, 0, 0],
    "bodies": [{
      "name": "bar",
      "mesh": {"box": {"size": [0.2, 0.04, 0.04], "cells": [8, 1, 1]}},
      "material": {"base": "rubber", "youngs_modulus": 1e5, "poisson_ratio": 0.25, "psi": 5,
                   "toughness": 1.0},
      "constraints": [
        {"region": {"min": [-1, -1, -1], "max": [-0.0749, 1, 1]}, "velocity": [-0.2, 0, 0]},
        {"region": {"min": [0.0749, -1, -1], "max": [1, 1, 1]}, "velocity": [0.2, 0, 0]}]
    }],
    "output": {"every_frames": 3, "meshes": ["obj", "ply", "vtu"]}
  })");
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

class RunnerTest : public ::testing::Test {
 protected:
  test::ScratchDir scratch_{"bf_runner_test"};
  fs::path dir_ = scratch_.path();
};

TEST_F(RunnerTest, SameSceneTwiceIsBitIdentical) {
  const SceneDef scene = parseScene(smallDrop().dump(), "");
  RunOptions opt;
  opt.progress = false;
  opt.writeFiles = false;
  const RunSummary a = runScene(scene, (dir_ / "a").string(), opt);
  const RunSummary b = runScene(scene, (dir_ / "b").string(), opt);
  EXPECT_EQ(a.stateHash, b.stateHash);
  // The run moved the state: the hash is not that of the initial world.
  EXPECT_NE(a.stateHash, stateHash(*buildWorld(scene, dir_.string())));
  json ja = summaryToJson(a), jb = summaryToJson(b);
  ja.erase("wall_time_s");
  jb.erase("wall_time_s");
  EXPECT_EQ(ja.dump(), jb.dump());  // dump() round-trips doubles exactly
  EXPECT_EQ(a.kineticEnergyFinal, b.kineticEnergyFinal);
  EXPECT_EQ(a.elasticEnergyFinal, b.elasticEnergyFinal);
  EXPECT_EQ(a.linearMomentumFinal, b.linearMomentumFinal);
  EXPECT_EQ(a.steps, b.steps);
  // writeFiles = false writes nothing at all.
  EXPECT_FALSE(fs::exists(dir_ / "a" / "summary.json"));
}

TEST_F(RunnerTest, WritesFramesSeriesAndSummary) {
  const SceneDef scene = parseScene(smallDrop().dump(), "");
  const fs::path out = dir_ / "out";
  RunOptions opt;
  opt.progress = false;
  const RunSummary s = runScene(scene, out.string(), opt);
  ASSERT_FALSE(s.nanDetected);

  const int frames = scene.frameCount();
  const int every = scene.output.everyFrames;
  ASSERT_EQ(frames % every, 0);  // so the last frame is a multiple too
  const int expected = frames / every + 1;
  EXPECT_EQ(s.framesWritten, expected);
  const std::string pvd = slurp(out / "cube.pvd");
  int found = 0;
  for (int f = 0; f <= frames; ++f) {
    char stem[32];
    std::snprintf(stem, sizeof stem, "cube_%05d", f);
    const bool wanted = f % every == 0;
    for (const char* ext : {".obj", ".ply", ".vtu"})
      EXPECT_EQ(fs::exists(out / (std::string(stem) + ext)), wanted) << stem << ext;
    const bool listed = pvd.find(std::string("\"") + stem + ".vtu\"") != std::string::npos;
    EXPECT_EQ(listed, wanted) << stem;
    found += wanted;
  }
  EXPECT_EQ(found, expected);
  const std::string vtu = slurp(out / "cube_00002.vtu");
  for (const char* field : {"principal_stress", "strain_energy_density", "quality", "velocity"})
    EXPECT_NE(vtu.find(std::string("Name=\"") + field + "\""), std::string::npos) << field;

  const json j = json::parse(slurp(out / "summary.json"));
  for (const char* key :
       {"nodes_initial", "tets_initial", "nodes_final", "tets_final", "mass_initial", "mass_final",
        "linear_momentum_final", "kinetic_energy_final", "elastic_energy_final", "steps",
        "sim_time_s", "wall_time_s", "nan_detected", "min_quality_final", "inverted_tets_final",
        "lowest_point_final", "bodies"})
    EXPECT_TRUE(j.contains(key)) << key;
  const TetMesh mesh = makeBoxMesh(Vec3(0.1, 0.1, 0.1), {2, 2, 2});
  EXPECT_EQ(j["nodes_initial"].get<int>(), mesh.nodeCount());
  EXPECT_EQ(j["tets_initial"].get<int>(), mesh.tetCount());
  EXPECT_EQ(j["nodes_final"].get<int>(), mesh.nodeCount());
  EXPECT_EQ(j["tets_final"].get<int>(), mesh.tetCount());
  EXPECT_EQ(j["mass_final"].get<double>(), j["mass_initial"].get<double>());
  EXPECT_NEAR(j["mass_initial"].get<double>(), 0.001 * scene.bodies[0].def.material.density, 1e-12);
  EXPECT_EQ(j["linear_momentum_final"].size(), 3u);
  EXPECT_FALSE(j["nan_detected"].get<bool>());
  EXPECT_GT(j["steps"].get<long>(), frames);
  EXPECT_NEAR(j["sim_time_s"].get<double>(), scene.duration, 1e-9);
  EXPECT_GE(j["kinetic_energy_final"].get<double>(), 0.0);
  EXPECT_GE(j["elastic_energy_final"].get<double>(), 0.0);
  EXPECT_GT(j["min_quality_final"].get<double>(), 0.0);
  // The ground holds it: no node far below the plane.
  EXPECT_GT(j["lowest_point_final"].get<double>(), -0.01);
  ASSERT_EQ(j["bodies"].size(), 1u);
  EXPECT_EQ(j["bodies"][0]["name"], "cube");
  EXPECT_EQ(j["bodies"][0]["centroid_final"].size(), 3u);
  EXPECT_EQ(j["bodies"][0]["velocity_final"].size(), 3u);
}

TEST_F(RunnerTest, LastFrameIsWrittenWhenNotAMultiple) {
  json sc = smallDrop();
  sc["duration"] = 0.1;  // 6 frames
  sc["output"] = {{"every_frames", 4}, {"meshes", {"obj"}}};
  const SceneDef scene = parseScene(sc.dump(), "");
  RunOptions opt;
  opt.progress = false;
  const RunSummary s = runScene(scene, dir_.string(), opt);
  EXPECT_EQ(s.framesWritten, 3);
  for (const char* f : {"cube_00000.obj", "cube_00004.obj", "cube_00006.obj"})
    EXPECT_TRUE(fs::exists(dir_ / f)) << f;
  EXPECT_FALSE(fs::exists(dir_ / "cube_00002.obj"));
  EXPECT_FALSE(fs::exists(dir_ / "cube.pvd"));  // the series indexes .vtu files only
  EXPECT_TRUE(fs::exists(dir_ / "summary.json"));
}

TEST_F(RunnerTest, FreeFallMatchesGravity) {
  // No ground, no deformation: the centre of mass falls as a point. Symplectic Euler makes the
  // velocity exact for constant acceleration and the position off by g T dt / 2.
  json sc = smallDrop();
  sc.erase("ground");
  sc["bodies"][0]["velocity"] = {0, 0, 0};
  sc["bodies"][0]["angular_velocity"] = {0, 0, 0};
  const SceneDef scene = parseScene(sc.dump(), "");
  RunOptions opt;
  opt.progress = false;
  opt.writeFiles = false;
  const RunSummary s = runScene(scene, dir_.string(), opt);
  const double g = 9.81, t = s.simTime;
  ASSERT_EQ(s.bodies.size(), 1u);
  EXPECT_NEAR(s.bodies[0].velocity.y(), -g * t, 1e-9);
  EXPECT_NEAR(s.bodies[0].velocity.x(), 0.0, 1e-12);
  const double dy = s.bodies[0].centroid.y() - 0.07;
  EXPECT_NEAR(dy, -0.5 * g * t * t, g * t * s.substep);
  EXPECT_NEAR(s.linearMomentumFinal.y(), -s.massFinal * g * t, 1e-9 * s.massFinal);
  EXPECT_NEAR(s.elasticEnergyFinal, 0.0, 1e-12);
}

TEST_F(RunnerTest, BadMeshFileNamesTheFile) {
  const fs::path mesh = dir_ / "bad.msh";
  std::ofstream(mesh) << "not a mesh\n";
  json sc = smallDrop();
  sc["bodies"][0]["mesh"] = {{"file", mesh.string()}};
  const SceneDef scene = parseScene(sc.dump(), "");
  RunOptions opt;
  opt.progress = false;
  opt.writeFiles = false;
  try {
    runScene(scene, dir_.string(), opt);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(mesh.string()), std::string::npos) << e.what();
  }
}

// ---- Fracture ------------------------------------------------------------------------------

TEST_F(RunnerTest, FractureRunTwiceIsBitIdenticalAndConservesMass) {
  const SceneDef scene = parseScene(pulledBar().dump(), "");
  RunOptions opt;
  opt.progress = false;
  opt.writeFiles = false;
  const RunSummary a = runScene(scene, (dir_ / "a").string(), opt);
  const RunSummary b = runScene(scene, (dir_ / "b").string(), opt);
  ASSERT_FALSE(a.nanDetected);
  EXPECT_EQ(a.stateHash, b.stateHash);
  json ja = summaryToJson(a), jb = summaryToJson(b);
  ja.erase("wall_time_s");
  jb.erase("wall_time_s");
  EXPECT_EQ(ja.dump(), jb.dump());

  EXPECT_GE(ja["pieces_final"].get<int>(), 2);
  EXPECT_GT(ja["fracture_events"].get<long>(), 0);
  EXPECT_GT(ja["fracture_passes"].get<long>(), 0);
  EXPECT_GE(ja["elements_split"].get<long>(), 0);
  EXPECT_GT(ja["tets_final"].get<int>(), ja["tets_initial"].get<int>() - 1);
  const json& pieces = ja["pieces"];
  ASSERT_EQ(static_cast<int>(pieces.size()), ja["pieces_final"].get<int>());
  double pieceMass = 0.0;
  int pieceTets = 0;
  for (const json& p : pieces) {
    EXPECT_EQ(p["body"], "bar");
    EXPECT_GT(p["tets"].get<int>(), 0);
    EXPECT_GT(p["mass"].get<double>(), 0.0);
    EXPECT_EQ(p["centroid"].size(), 3u);
    EXPECT_EQ(p["velocity"].size(), 3u);
    pieceMass += p["mass"].get<double>();
    pieceTets += p["tets"].get<int>();
  }
  EXPECT_EQ(pieceTets, ja["tets_final"].get<int>());
  const double massFinal = ja["mass_final"].get<double>();
  const double massInitial = ja["mass_initial"].get<double>();
  EXPECT_NEAR(pieceMass, massFinal, 1e-12 * massFinal);
  EXPECT_NEAR(massFinal, massInitial, 1e-12 * massInitial);
  ASSERT_EQ(ja["bodies"].size(), 1u);
  EXPECT_EQ(ja["bodies"][0]["pieces"], ja["pieces_final"]);
  EXPECT_EQ(ja["bodies"][0]["fracture_events"], ja["fracture_events"]);
  // Pulled apart along x: the two end pieces move apart.
  double vmin = 0.0, vmax = 0.0;
  for (const json& p : pieces) {
    vmin = std::min(vmin, p["velocity"][0].get<double>());
    vmax = std::max(vmax, p["velocity"][0].get<double>());
  }
  EXPECT_LT(vmin, -0.1);
  EXPECT_GT(vmax, 0.1);
}

TEST_F(RunnerTest, FractureFalseKeepsTheBarWhole) {
  json sc = pulledBar();
  sc["bodies"][0]["fracture"] = false;
  RunOptions opt;
  opt.progress = false;
  opt.writeFiles = false;
  const json j = summaryToJson(runScene(parseScene(sc.dump(), ""), dir_.string(), opt));
  EXPECT_EQ(j["pieces_final"].get<int>(), 1);
  EXPECT_EQ(j["fracture_events"].get<long>(), 0);
  EXPECT_EQ(j["fracture_passes"].get<long>(), 0);
  EXPECT_EQ(j["elements_split"].get<long>(), 0);
  EXPECT_EQ(j["tets_final"], j["tets_initial"]);
  ASSERT_EQ(j["pieces"].size(), 1u);
  EXPECT_EQ(j["pieces"][0]["tets"], j["tets_final"]);
  EXPECT_EQ(j["pieces"][0]["mass"].get<double>(), j["mass_final"].get<double>());
}

TEST_F(RunnerTest, FractureOutputMarksCrackFacesAndPieces) {
  const SceneDef scene = parseScene(pulledBar().dump(), "");
  const fs::path out = dir_ / "out";
  RunOptions opt;
  opt.progress = false;
  const RunSummary s = runScene(scene, out.string(), opt);
  ASSERT_GE(s.piecesFinal, 2);
  char stem[32];
  std::snprintf(stem, sizeof stem, "bar_%05d", scene.frameCount());
  // OBJ: crack faces in their own group, with the shared material library.
  EXPECT_TRUE(fs::exists(out / "fracture.mtl"));
  const std::string obj = slurp(out / (std::string(stem) + ".obj"));
  EXPECT_NE(obj.find("mtllib fracture.mtl\n"), std::string::npos);
  EXPECT_NE(obj.find("g surface\nusemtl surface\n"), std::string::npos);
  EXPECT_NE(obj.find("g crack\nusemtl crack\n"), std::string::npos);
  const std::string obj0 = slurp(out / "bar_00000.obj");
  EXPECT_EQ(obj0.find("g crack"), std::string::npos) << "no crack faces before the run";
  // PLY: the per-face crack property, some faces set.
  const std::string ply = slurp(out / (std::string(stem) + ".ply"));
  EXPECT_NE(ply.find("property uchar crack\n"), std::string::npos);
  // VTU: piece ids up to pieces - 1 and crack-face counts.
  const std::string vtu = slurp(out / (std::string(stem) + ".vtu"));
  for (const char* field : {"piece", "crack_faces"})
    EXPECT_NE(vtu.find(std::string("Name=\"") + field + "\""), std::string::npos) << field;
  const auto values = [&vtu](const std::string& name) {
    const std::size_t at = vtu.find("Name=\"" + name + "\"");
    const std::size_t begin = vtu.find('>', at) + 1;
    std::istringstream in(vtu.substr(begin, vtu.find('<', begin) - begin));
    std::vector<double> v;
    for (double x; in >> x;) v.push_back(x);
    return v;
  };
  const std::vector<double> piece = values("piece"), crackFaces = values("crack_faces");
  ASSERT_EQ(static_cast<int>(piece.size()), s.tetsFinal);
  ASSERT_EQ(static_cast<int>(crackFaces.size()), s.tetsFinal);
  EXPECT_EQ(*std::max_element(piece.begin(), piece.end()), s.piecesFinal - 1);
  EXPECT_EQ(*std::min_element(piece.begin(), piece.end()), 0.0);
  double crackTotal = 0.0;
  for (double c : crackFaces) crackTotal += c;
  EXPECT_GT(crackTotal, 0.0);
  // Every crack face of the OBJ is counted once by its element.
  std::size_t objCrackFaces = 0;
  for (std::size_t at = obj.find("g crack\n"); at != std::string::npos && at < obj.size();) {
    at = obj.find("\nf ", at);
    if (at == std::string::npos) break;
    ++objCrackFaces;
    ++at;
  }
  EXPECT_EQ(static_cast<double>(objCrackFaces), crackTotal);
  const json j = json::parse(slurp(out / "summary.json"));
  EXPECT_EQ(j["pieces"].size(), static_cast<std::size_t>(s.piecesFinal));
}

// Every shipped scene builds (the notched bar's .geo is meshed by gmsh, if installed) into a
// world whose bodies can fracture; running them is left to `make` targets, they take seconds.
TEST_F(RunnerTest, ShippedFractureScenesBuild) {
  const bool haveGmsh = std::system("command -v gmsh > /dev/null 2>&1") == 0;
  for (const char* name : {"bar_pull", "notched_bar", "glass_slab_drop", "sheet_a_brittle",
                           "sheet_b_light_brittle", "sheet_c_plastic", "sheet_d_plastic_anisotropic"}) {
    const SceneDef scene =
        loadScene(std::string(BF_SOURCE_DIR) + "/demos/scenes/" + name + ".json");
    const bool geo = scene.bodies[0].mesh.kind == MeshSource::Kind::Geo;
    if (geo && !haveGmsh) continue;
    const auto world = buildWorld(scene, (dir_ / name).string());
    ASSERT_EQ(world->bodies().size(), 1u) << name;
    const FemBody& b = *world->bodies()[0];
    EXPECT_TRUE(b.canFracture()) << name;
    EXPECT_EQ(b.pieceCount(), 1) << name;
    EXPECT_EQ(b.isPlastic(), std::string(name).rfind("sheet_c", 0) == 0 || std::string(name).rfind("sheet_d", 0) == 0) << name;
    if (geo) {
      EXPECT_GT(b.elementCount(), 500) << name;
      EXPECT_LT(b.elementCount(), 5000) << name << ": keep the demo small";
    }
  }
}

// ---- Rigid bodies (the Bullet path) ---------------------------------------------------------

RunOptions quiet() {
  RunOptions opt;
  opt.progress = false;
  opt.writeFiles = false;
  return opt;
}

// A sphere dropped on the ground, nothing else: pure Bullet.
json sphereDrop() {
  return json::parse(R"({
    "duration": 1.0, "fps": 60,
    "ground": {"height": 0.0, "friction": 0.5},
    "rigid_bodies": [{"name": "ball", "shape": {"sphere": {"radius": 0.1}}, "mass": 2,
                      "position": [0, 0.5, 0]}]
  })");
}

TEST_F(RunnerTest, SphereDroppedOnBulletPlaneRestsAtItsRadius) {
  const SceneDef scene = parseScene(sphereDrop().dump(), "");
  const RunSummary s = runScene(scene, dir_.string(), quiet());
  ASSERT_FALSE(s.nanDetected);
  ASSERT_EQ(s.rigidBodies.size(), 1u);
  const double g = 9.81, h = scene.bulletSubstep, r = 0.1;
  // It lands after sqrt(2 * 0.4 / g) = 0.29 s and rests from then on. Bullet removes the
  // approach velocity each substep, and the penetration of one substep of gravity, g h^2, is
  // pushed out at the error reduction rate 0.2 per substep: the steady penetration is at most
  // g h^2 / 0.2; its velocity at most one substep of gravity.
  const double tol = g * h * h / 0.2;
  EXPECT_NEAR(s.rigidBodies[0].position.y(), r, tol);
  EXPECT_NEAR(s.rigidBodies[0].position.x(), 0.0, 1e-12);  // straight down, nothing to push it sideways
  EXPECT_LT(s.rigidBodies[0].velocity.norm(), g * h);
  EXPECT_NEAR(s.simTime, scene.duration, 0.5 * h);
  // Summary: no FEM at all, no shards, the ball's momentum is the total.
  const json j = summaryToJson(s);
  EXPECT_EQ(j["rigid_shards"].get<int>(), 0);
  ASSERT_EQ(j["rigid_bodies"].size(), 1u);
  EXPECT_EQ(j["rigid_bodies"][0]["name"], "ball");
  EXPECT_EQ(j["rigid_bodies"][0]["position"].size(), 3u);
  EXPECT_EQ(j["rigid_bodies"][0]["velocity"].size(), 3u);
  EXPECT_EQ(j["nodes_final"].get<int>(), 0);
  for (int a = 0; a < 3; ++a)
    EXPECT_EQ(j["linear_momentum_total_final"][a].get<double>(), 2.0 * s.rigidBodies[0].velocity[a]);
  // Deterministic, and the hash covers the rigid state.
  const RunSummary again = runScene(scene, dir_.string(), quiet());
  EXPECT_EQ(again.stateHash, s.stateHash);
  json shorter = sphereDrop();
  shorter["duration"] = 0.2;  // still falling (it lands at 0.29 s)
  EXPECT_NE(runScene(parseScene(shorter.dump(), ""), dir_.string(), quiet()).stateHash, s.stateHash);
}

// A ball on a point joint (or a hinge) is a pendulum: it keeps its distance to the pivot, and released
// from a small angle it passes the bottom after a quarter period, 2 pi sqrt(L / g) / 4.
TEST_F(RunnerTest, BallOnAPointJointSwingsLikeAPendulum) {
  const double L = 1.0, g = 9.81, theta = 0.1;
  const double quarter = 0.5 * M_PI * std::sqrt(L / g) * (1.0 + theta * theta / 16.0);
  json sc = json::parse(R"({
    "fps": 240, "gravity": [0, -9.81, 0],
    "rigid_bodies": [{"name": "bob", "shape": {"sphere": {"radius": 0.05}}, "mass": 2}],
    "joints": [{"type": "point", "body": "bob", "pivot": [0, 2, 0]}]
  })");
  sc["rigid_bodies"][0]["position"] = {L * std::sin(theta), 2.0 - L * std::cos(theta), 0.0};
  json hinge = sc;
  hinge["joints"][0]["type"] = "hinge";  // about z, the swing's own axis: the same motion
  hinge["joints"][0]["axis"] = {0, 0, 1};
  for (const json& variant : {sc, hinge})
  for (const double t : {0.5 * quarter, quarter}) {
    sc = variant;
    sc["duration"] = t;
    const SceneDef scene = parseScene(sc.dump(), "");
    const RunSummary s = runScene(scene, dir_.string(), quiet());
    ASSERT_EQ(s.rigidBodies.size(), 1u);
    const Vec3 p = s.rigidBodies[0].position;
    EXPECT_NEAR((p - Vec3(0, 2, 0)).norm(), L, 1e-3 * L) << "t = " << t;
    // The frames round the time to 1/240 s: the bob is off by at most that times its speed.
    const double vMax = theta * std::sqrt(g * L);
    if (t == quarter) EXPECT_NEAR(p.x(), 0.0, vMax / 240.0 + 0.02 * L * theta);
    else EXPECT_NEAR(p.x(), L * std::sin(theta) * std::cos(M_PI / 4.0), vMax / 240.0 + 0.02 * L * theta);
  }
}

TEST_F(RunnerTest, FemOnlySceneReportsNoRigidState) {
  json sc = smallDrop();
  sc["duration"] = 0.05;
  const RunSummary s = runScene(parseScene(sc.dump(), ""), dir_.string(), quiet());
  const json j = summaryToJson(s);
  EXPECT_EQ(j["rigid_shards"].get<int>(), 0);
  EXPECT_TRUE(j["rigid_bodies"].is_array());
  EXPECT_TRUE(j["rigid_bodies"].empty());
  EXPECT_EQ(j["linear_momentum_total_final"], j["linear_momentum_final"]);
  // The substep is the FEM's (the core World ran, not Bullet).
  EXPECT_LT(s.substep, 1.0 / 240.0);
}

TEST_F(RunnerTest, BallHittingABlockInZeroGravityConservesMomentum) {
  const json sc = json::parse(R"({
    "duration": 0.15, "fps": 60, "gravity": [0, 0, 0],
    "bodies": [{"name": "block", "mesh": {"box": {"size": [0.1, 0.1, 0.1], "cells": [2, 2, 2]}},
                "material": {"base": "rubber", "youngs_modulus": 2e5, "psi": 20},
                "fracture": false}],
    "rigid_bodies": [{"name": "ball", "shape": {"sphere": {"radius": 0.03}}, "mass": 1,
                      "position": [-0.15, 0.01, 0.005], "velocity": [2, 0, 0]}]
  })");
  const SceneDef scene = parseScene(sc.dump(), "");
  const RunSummary s = runScene(scene, dir_.string(), quiet());
  ASSERT_FALSE(s.nanDetected);
  const Vec3 p0(2.0, 0.0, 0.0);  // the ball's; the block is at rest
  EXPECT_LT((s.linearMomentumTotalInitial - p0).norm(), 1e-12);
  // The ball reaches the block after (0.15 - 0.05 - 0.03) / 2 = 0.035 s, well inside the run.
  // A collision that has run its course leaves the block at least the perfectly inelastic
  // share m_block / (m_block + m_ball) of the momentum; half of that shows it happened.
  ASSERT_EQ(s.bodies.size(), 1u);
  const double mb = s.bodies[0].mass;
  EXPECT_GT(mb * s.bodies[0].velocity.x(), 0.5 * mb / (mb + 1.0) * p0.x());
  EXPECT_LT((s.linearMomentumTotalFinal - s.linearMomentumTotalInitial).norm(), 0.01 * p0.norm());
  EXPECT_EQ(s.rigidShards, 0);  // fracture off: nothing to hand over
}

TEST_F(RunnerTest, EveryRigidShapeSteps) {
  std::ofstream(dir_ / "floor.obj") << "v -1 0 -1\nv 1 0 -1\nv 1 0 1\nv -1 0 1\nf 1 4 3 2\n";
  const json sc = json::parse(R"({
    "duration": 0.1, "fps": 60, "output": {"meshes": ["obj"]},
    "rigid_bodies": [
      {"name": "floor", "shape": {"mesh": {"file": "floor.obj"}}, "mass": 0},
      {"name": "box", "shape": {"box": {"half_extents": [0.05, 0.05, 0.05]}}, "position": [0, 0.3, 0],
       "rotation_deg": [0, 30, 0]},
      {"name": "capsule", "shape": {"capsule": {"radius": 0.03, "half_height": 0.05}},
       "position": [0.3, 0.3, 0]},
      {"name": "cylinder", "shape": {"cylinder": {"radius": 0.03, "half_height": 0.05}},
       "position": [-0.3, 0.3, 0]},
      {"name": "hull", "shape": {"convex_hull": {"points": [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]]}},
       "position": [0, 0.3, 0.3], "angular_velocity": [1, 2, 3]}]
  })");
  const SceneDef scene = parseScene(sc.dump(), dir_.string());
  RunOptions opt;
  opt.progress = false;
  const RunSummary s = runScene(scene, (dir_ / "out").string(), opt);
  ASSERT_FALSE(s.nanDetected);
  ASSERT_EQ(s.rigidBodies.size(), 5u);
  EXPECT_EQ(s.rigidBodies[0].position, Vec3::Zero());  // static
  // No ground plane in this scene, and the dynamic bodies are still falling freely after 0.1 s
  // (they started 0.3 m up): v = -g t with symplectic Euler, exact for constant gravity.
  for (std::size_t i = 1; i < 5; ++i)
    EXPECT_NEAR(s.rigidBodies[i].velocity.y(), -9.81 * s.simTime, 1e-9) << s.rigidBodies[i].name;
  EXPECT_TRUE(fs::exists(dir_ / "out" / "summary.json"));
}

TEST_F(RunnerTest, MalformedRigidObjNamesFileAndLine) {
  const fs::path obj = dir_ / "broken.obj";
  std::ofstream(obj) << "v 0 0 0\nv 1 0 0\nf 1 2 3\n";
  json sc = sphereDrop();
  sc["rigid_bodies"].push_back({{"name", "floor"}, {"shape", {{"mesh", {{"file", "broken.obj"}}}}}, {"mass", 0}});
  const SceneDef scene = parseScene(sc.dump(), dir_.string());
  try {
    runScene(scene, dir_.string(), quiet());
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(obj.lexically_normal().string() + ":3: ", 0), 0u) << e.what();
  }
}

TEST_F(RunnerTest, BallOnSlabSceneRuns) {
  const SceneDef scene = loadScene(std::string(BF_SOURCE_DIR) + "/demos/scenes/ball_on_slab.json");
  ASSERT_EQ(scene.rigidBodies.size(), 1u);
  const RunSummary s = runScene(scene, dir_.string(), quiet());
  ASSERT_FALSE(s.nanDetected);
  const json j = summaryToJson(s);
  for (const char* key : {"rigid_shards", "linear_momentum_total_final", "rigid_bodies"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_EQ(j["linear_momentum_total_final"].size(), 3u);
  ASSERT_EQ(j["rigid_bodies"].size(), 1u);
  EXPECT_EQ(j["rigid_bodies"][0]["name"], "ball");
  EXPECT_GE(j["rigid_shards"].get<int>(), 0);
  // The ball never goes through the ground: its centre stays at least a radius up, less the
  // resting penetration bound of the sphere test.
  const double r = scene.rigidBodies[0].shape.radius, h = scene.bulletSubstep;
  EXPECT_GT(s.rigidBodies[0].position.y(), r - 9.81 * h * h / 0.2);
  EXPECT_NEAR(s.simTime, scene.duration, 0.5 * h);
}

TEST_F(RunnerTest, BulletShardSettingsReachTheHandOff) {
  // The ball-on-slab scene at 30 N toughness shatters within 0.05 s (its description): pieces
  // become rigid shards. With the hand-off off, or both of its rules off (no piece is small
  // enough, no settled piece qualifies), they stay FEM pieces. (What each Bullet setting does
  // to a shard: ShardBuilder.ShardsTakeBulletsDampingAndSleepingThresholdsFromTheDef.)
  json sc;
  {
    std::ifstream in(std::string(BF_SOURCE_DIR) + "/demos/scenes/ball_on_slab.json");
    sc = json::parse(in, nullptr, true, true);
  }
  sc["duration"] = 0.05;
  sc["bodies"][0]["material"]["toughness"] = 30;
  sc["output"] = {{"meshes", json::array()}, {"images", false}};
  const auto run = [&](const json& shards) {
    json j = sc;
    if (!shards.is_null()) j["bullet"]["shards"] = shards;
    const RunSummary s = runScene(parseScene(j.dump(), ""), dir_.string(), quiet());
    EXPECT_FALSE(s.nanDetected);
    return s;
  };
  const RunSummary plain = run(nullptr);
  ASSERT_GT(plain.rigidShards, 5) << "the scene no longer shatters: the comparison shows nothing";
  for (const json& off : {json{{"enabled", false}}, json{{"max_tets", 0}, {"settle_energy", 0}}}) {
    const RunSummary s = run(off);
    EXPECT_EQ(s.rigidShards, 0) << off.dump();
    EXPECT_GT(s.piecesFinal, 5) << off.dump() << ": it still breaks, into FEM pieces";
  }
}

TEST_F(RunnerTest, BulletContactSettingsReachTheCoupling) {
  // A 20 g box born 4 mm inside a block, without gravity: the coupling pushes it out at no
  // more than bullet.contact.max_push_velocity (ContactDef::maxPushVelocity). In 0.1 s the
  // slower cap moves it 2 mm (it is still inside), the faster one all the way out.
  const json base = json::parse(R"({
    "duration": 0.1, "fps": 60, "gravity": [0, 0, 0], "ground": {"height": -1},
    "integrator": {"type": "implicit"},
    "bodies": [{"name": "block", "mesh": {"box": {"size": [0.4, 0.05, 0.4], "cells": [6, 2, 6]}},
                "position": [0, 0.025, 0], "fracture": false}],
    "rigid_bodies": [{"name": "box", "shape": {"box": {"half_extents": [0.01, 0.01, 0.01]}},
                      "mass": 0.02, "position": [0.03, 0.056, 0.02]}],
    "output": {"meshes": [], "images": false}
  })");
  const double overlap = 0.004, duration = 0.1, y0 = 0.056;
  double rise[2] = {0.0, 0.0};
  const double caps[2] = {0.02, 0.1};
  for (int k = 0; k < 2; ++k) {
    json j = base;
    j["bullet"] = {{"contact", {{"max_push_velocity", caps[k]}}}};
    const RunSummary s = runScene(parseScene(j.dump(), ""), dir_.string(), quiet());
    ASSERT_FALSE(s.nanDetected);
    ASSERT_EQ(s.rigidBodies.size(), 1u);
    rise[k] = s.rigidBodies[0].position.y() - y0;
    EXPECT_LE(rise[k], 1.05 * caps[k] * duration) << caps[k];
    EXPECT_GE(rise[k], 0.5 * std::min(caps[k] * duration, overlap)) << caps[k];
  }
  EXPECT_GT(rise[1], 1.5 * rise[0]);
}

// ---- Pictures ---------------------------------------------------------------------------------

// Every .png file under `dir`, as paths relative to it, sorted.
std::vector<std::string> pngsUnder(const fs::path& dir) {
  std::vector<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.path().extension() == ".png") out.push_back(fs::relative(e.path(), dir).string());
  std::sort(out.begin(), out.end());
  return out;
}

TEST_F(RunnerTest, WritesPngFramesAndAContactSheetOfThem) {
  json sc = smallDrop();  // 12 frames, meshes every 2
  sc["output"]["image_size"] = {64, 48};
  sc["output"]["contact_sheet_frames"] = 4;  // frames 0, 4, 8, 12: all written frames
  const SceneDef scene = parseScene(sc.dump(), "");
  RunOptions opt;
  opt.progress = false;
  const fs::path out = dir_ / "run";
  const RunSummary s = runScene(scene, out.string(), opt);
  std::vector<std::string> expected;
  for (int f = 0; f <= scene.frameCount(); f += scene.output.everyFrames)
    expected.push_back((fs::path("frames") / framePngName(f)).string());
  expected.push_back("contact_sheet.png");
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(pngsUnder(out), expected);
  EXPECT_EQ(static_cast<int>(expected.size()) - 1, s.framesWritten);  // one PNG per mesh frame
  for (const std::string& f : expected) {
    if (f == "contact_sheet.png") continue;
    const render::Image img = render::readPng((out / f).string());
    EXPECT_EQ(img.width, 64) << f;
    EXPECT_EQ(img.height, 48) << f;
  }
  // The sheet: four tiles side by side, each the frame PNG it stands for.
  const render::Image sheet = render::readPng((out / "contact_sheet.png").string());
  const std::vector<int> tiles = render::contactSheetFrames(scene.frameCount(), 4);
  ASSERT_EQ(tiles, (std::vector<int>{0, 4, 8, 12}));
  EXPECT_EQ(sheet.width, 4 * 64 + 5 * render::kSheetPadding);
  EXPECT_EQ(sheet.height, 48 + 2 * render::kSheetPadding + render::kSheetCaptionHeight);
  for (std::size_t k = 0; k < tiles.size(); ++k) {
    const render::Image frame = render::readPng((out / "frames" / framePngName(tiles[k])).string());
    const std::array<int, 2> o = render::contactSheetTileOrigin(static_cast<int>(k), 64);
    int differ = 0;
    for (int y = 0; y < 48; ++y)
      for (int x = 0; x < 64; ++x) differ += sheet.at(o[0] + x, o[1] + y) != frame.at(x, y);
    EXPECT_EQ(differ, 0) << "tile " << k << " (frame " << tiles[k] << ")";
  }
  // The box moves, and the fixed camera sees it: the first and last frames differ.
  EXPECT_NE(render::readPng((out / expected[0]).string()).rgb,
            render::readPng((out / expected[expected.size() - 2]).string()).rgb);
  // Pictures are output only: the run without them ends in the same state.
  opt.images = false;
  EXPECT_EQ(runScene(scene, (dir_ / "plain").string(), opt).stateHash, s.stateHash);
}

TEST_F(RunnerTest, ImagesOffWritesNoPng) {
  json sc = smallDrop();
  sc["duration"] = 0.05;
  RunOptions opt;
  opt.progress = false;
  opt.images = false;
  const fs::path a = dir_ / "option";
  runScene(parseScene(sc.dump(), ""), a.string(), opt);
  EXPECT_TRUE(fs::exists(a / "summary.json"));
  EXPECT_TRUE(pngsUnder(a).empty());
  EXPECT_FALSE(fs::exists(a / "frames"));
  sc["output"]["images"] = false;
  opt.images = true;
  const fs::path b = dir_ / "key";
  runScene(parseScene(sc.dump(), ""), b.string(), opt);
  EXPECT_TRUE(fs::exists(b / "cube_00000.obj"));
  EXPECT_TRUE(pngsUnder(b).empty());
}

// The scene's camera is used as given: a rigid ball and a FEM box, each where the pinhole
// projection of output.camera puts it, in its own colour (rigid blue; surface grey).
TEST_F(RunnerTest, SceneCameraShowsRigidBodiesAndFemBodiesWhereTheyProject) {
  const json sc = json::parse(R"({
    "duration": 0.0167, "fps": 60, "gravity": [0, 0, 0],
    "bodies": [{"name": "box", "mesh": {"box": {"size": [0.3, 0.3, 0.3], "cells": [1, 1, 1]}},
                "material": "rubber", "position": [-0.4, 0, 0]}],
    "rigid_bodies": [{"name": "ball", "shape": {"sphere": {"radius": 0.15}}, "mass": 0,
                      "position": [0.4, 0, 0]}],
    "output": {"meshes": [], "image_size": [96, 64], "contact_sheet_frames": 0,
               "camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "up": [0, 1, 0], "fov_deg": 40}}
  })");
  const SceneDef scene = parseScene(sc.dump(), "");
  RunOptions opt;
  opt.progress = false;
  const fs::path out = dir_ / "run";
  runScene(scene, out.string(), opt);
  EXPECT_FALSE(fs::exists(out / "contact_sheet.png"));  // contact_sheet_frames 0
  const render::Image img = render::readPng((out / "frames" / framePngName(0)).string());
  // Pinhole: x = w/2 + X / (Z tan(fov/2)) * h/2 for a point X across at depth Z.
  const double t = std::tan(20.0 * 3.14159265358979323846 / 180.0);
  const int ballX = static_cast<int>(48 + 0.4 / ((3.0 - 0.15) * t) * 32);  // the ball's front
  const int boxX = static_cast<int>(48 - 0.4 / ((3.0 - 0.15) * t) * 32);   // the box's front
  const render::Rgb8 ball = img.at(ballX, 32), box = img.at(boxX, 32);
  EXPECT_GT(int(ball[2]), int(ball[0]) + 40) << int(ball[0]) << " " << int(ball[1]) << " "
                                               << int(ball[2]);
  EXPECT_EQ(box[0], box[1]);
  EXPECT_EQ(box[1], box[2]);
  EXPECT_EQ(img.at(48, 32), render::Palette{}.background);  // between the two
}

// ---- The command line -----------------------------------------------------------------------

struct Result {
  int status = -1;
  std::string out, err;
};

// Runs fracture-sim with `args` (already shell-quoted where needed), capturing both streams.
Result sim(const std::string& args, const fs::path& dir) {
  const fs::path out = dir / "stdout.txt", err = dir / "stderr.txt";
  const std::string cmd = std::string("'") + BF_FRACTURE_SIM + "' " + args + " >'" +
                          out.string() + "' 2>'" + err.string() + "'";
  const int raw = std::system(cmd.c_str());
  Result r;
  r.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : -1;
  r.out = slurp(out);
  r.err = slurp(err);
  return r;
}

// Tiny MSH 2.2 writer (test-only): nodes and 4-node tets, 1-based.
void writeMsh22(const fs::path& p, const TetMesh& m) {
  std::ofstream f(p);
  f.precision(17);
  f << "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n" << m.nodeCount() << "\n";
  for (int i = 0; i < m.nodeCount(); ++i)
    f << i + 1 << " " << m.nodes(0, i) << " " << m.nodes(1, i) << " " << m.nodes(2, i) << "\n";
  f << "$EndNodes\n$Elements\n" << m.tetCount() << "\n";
  for (int e = 0; e < m.tetCount(); ++e) {
    const Tet& t = m.tets[static_cast<std::size_t>(e)];
    f << e + 1 << " 4 2 1 1 " << t[0] + 1 << " " << t[1] + 1 << " " << t[2] + 1 << " " << t[3] + 1
      << "\n";
  }
  f << "$EndElements\n";
}

// The CLI tests need the executable, which building bf_tests alone does not make.
class RunnerCli : public RunnerTest {
 protected:
  void SetUp() override {
    RunnerTest::SetUp();
    ASSERT_TRUE(fs::exists(BF_FRACTURE_SIM))
        << BF_FRACTURE_SIM << " is missing: build the fracture-sim target";
  }
};

TEST_F(RunnerCli, InfoPrintsMeshStatistics) {
  const TetMesh m = makeBoxMesh(Vec3(0.2, 0.1, 0.3), {2, 3, 1});
  const fs::path file = dir_ / "box.msh";
  writeMsh22(file, m);
  const Result r = sim("info '" + file.string() + "'", dir_);
  ASSERT_EQ(r.status, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["nodes"].get<int>(), m.nodeCount());
  EXPECT_EQ(j["tets"].get<int>(), m.tetCount());
  EXPECT_NEAR(j["volume"].get<double>(), 0.2 * 0.1 * 0.3, 1e-12);
  EXPECT_EQ(j["surface_triangles"].get<int>(), static_cast<int>(boundaryFaces(m.tets).size()));
  EXPECT_EQ(j["reoriented"].get<int>(), 0);
  EXPECT_GT(j["min_quality"].get<double>(), 0.0);
  EXPECT_LE(j["min_quality"].get<double>(), 1.0);
}

TEST_F(RunnerCli, InfoReportsAMissingFile) {
  const std::string missing = (dir_ / "nowhere.msh").string();
  const Result r = sim("info '" + missing + "'", dir_);
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.err.find(missing), std::string::npos) << r.err;
}

TEST_F(RunnerCli, RunRejectsAnUnknownKey) {
  json sc = smallDrop();
  sc["bodies"][0]["materail"] = "rubber";
  const fs::path scene = dir_ / "typo.json";
  std::ofstream(scene) << sc.dump(2);
  const Result r = sim("run '" + scene.string() + "' --out '" + (dir_ / "o").string() + "'", dir_);
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("bodies[0].materail"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("fracture-sim: "), std::string::npos) << r.err;
}

TEST_F(RunnerCli, RunWritesSummaryAndExitsZero) {
  json sc = smallDrop();
  sc["duration"] = 0.05;
  const fs::path scene = dir_ / "ok.json";
  std::ofstream(scene) << sc.dump(2);
  const fs::path out = dir_ / "o";
  const Result r = sim("run '" + scene.string() + "' --out '" + out.string() + "' --quiet", dir_);
  ASSERT_EQ(r.status, 0) << r.err;
  const json j = json::parse(slurp(out / "summary.json"));
  EXPECT_FALSE(j["nan_detected"].get<bool>());
  EXPECT_TRUE(fs::exists(out / "cube.pvd"));
}

TEST_F(RunnerCli, NoImagesWritesNoPng) {
  json sc = smallDrop();
  sc["duration"] = 0.05;
  sc["output"]["image_size"] = {32, 24};
  const fs::path scene = dir_ / "ok.json";
  std::ofstream(scene) << sc.dump(2);
  const fs::path with = dir_ / "with", without = dir_ / "without";
  const Result a = sim("run '" + scene.string() + "' --out '" + with.string() + "' --quiet", dir_);
  ASSERT_EQ(a.status, 0) << a.err;
  EXPECT_TRUE(fs::exists(with / "contact_sheet.png"));
  EXPECT_TRUE(fs::exists(with / "frames" / framePngName(0)));
  const Result b = sim("run '" + scene.string() + "' --out '" + without.string() +
                           "' --quiet --no-images", dir_);
  ASSERT_EQ(b.status, 0) << b.err;
  EXPECT_TRUE(fs::exists(without / "summary.json"));
  EXPECT_TRUE(pngsUnder(without).empty());
}

TEST_F(RunnerCli, ExitCodesForUsageHelpAndNaN) {
  EXPECT_EQ(sim("", dir_).status, 2);
  EXPECT_EQ(sim("frobnicate", dir_).status, 2);
  EXPECT_EQ(sim("run", dir_).status, 2);
  EXPECT_EQ(sim("run x.json --bogus", dir_).status, 2);
  const Result help = sim("--help", dir_);
  EXPECT_EQ(help.status, 0);
  EXPECT_NE(help.out.find("fracture-sim run"), std::string::npos);
  // A fixed step a thousand times above glass's stability limit, accepted on request, blows up
  // within a frame.
  const json sc = json::parse(R"({"duration": 0.5, "integrator": {"dt": 1e-3, "allow_unstable_dt": true},
    "bodies": [{"mesh": {"box": {"size": [0.1, 0.1, 0.1], "cells": [2, 2, 2]}},
                "material": "glass", "angular_velocity": [0, 0, 5]}]})");
  const fs::path scene = dir_ / "nan.json";
  std::ofstream(scene) << sc.dump();
  const fs::path out = dir_ / "nan";
  const Result r = sim("run '" + scene.string() + "' --out '" + out.string() + "'", dir_);
  EXPECT_EQ(r.status, 3) << r.err;
  const json j = json::parse(slurp(out / "summary.json"));
  EXPECT_TRUE(j["nan_detected"].get<bool>());
  EXPECT_TRUE(j["kinetic_energy_final"].is_null());
  // Without the request the same step is refused before anything moves: exit status 1, the
  // message names the key, and the summary records the error.
  json refused = sc;
  refused["integrator"].erase("allow_unstable_dt");
  const fs::path scene2 = dir_ / "refused.json";
  std::ofstream(scene2) << refused.dump();
  const fs::path out2 = dir_ / "refused";
  const Result r2 = sim("run '" + scene2.string() + "' --out '" + out2.string() + "'", dir_);
  EXPECT_EQ(r2.status, 1) << r2.err;
  EXPECT_NE(r2.err.find("integrator.dt: the fixed substep"), std::string::npos) << r2.err;
  const json j2 = json::parse(slurp(out2 / "summary.json"));
  EXPECT_FALSE(j2["nan_detected"].get<bool>());
  EXPECT_NE(j2["error"].get<std::string>().find("integrator.dt"), std::string::npos);
}

}  // namespace
}  // namespace bf::scene

#endif  // BF_HAVE_SCENE
