// The shipped scenes (demos/scenes/): every one runs a few frames without NaN and writes its
// frames; the papers' scenes do what the papers show: the glass slab breaks into several
// pieces with cracks reaching away from the impact and smaller pieces near it, and the bowls
// break into no fewer pieces as their toughness falls.
#ifdef BF_HAVE_SCENE
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "bullet_fracture/error.h"
#include "scene/run.h"
#include "scene/scene.h"
#include "support/scratch_dir.h"
#include "support/long_run.h"
#include "support/tools.h"

namespace bf::scene {
namespace {

namespace fs = std::filesystem;

const std::string kScenes = std::string(BF_SOURCE_DIR) + "/demos/scenes";

std::vector<std::string> shippedScenes() {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(kScenes))
    if (e.path().extension() == ".json") names.push_back(e.path().stem().string());
  std::sort(names.begin(), names.end());  // directory order is not fixed
  return names;
}

using test::haveGmsh;

// A scene that needs a tool or package this machine lacks is skipped, not failed: the
// loader's error names what is missing.
bool missingTool(const std::string& message) {
  return message.find("gmsh failed with exit status 127") != std::string::npos ||
         message.find("libcgal-demo") != std::string::npos;
}

RunOptions quietOptions() {
  RunOptions o;
  o.progress = false;
  o.images = false;
  return o;
}

class SceneSmoke : public ::testing::TestWithParam<std::string> {};

// The first frame of every scene (the first impact of most of them is inside it), with its
// mesh output: no NaN, no inverted element, mass conserved, and the frame files are there.
TEST_P(SceneSmoke, RunsAFrameWithoutNaNAndWritesIt) {
  const std::string name = GetParam();
  SceneDef scene;
  try {
    scene = loadScene(kScenes + "/" + name + ".json");
  } catch (const Error& e) {
    if (missingTool(e.what())) GTEST_SKIP() << e.what();
    throw;
  }
  const int frames = 1;  // enough for a first impact: the paper scenes' cost most there
#ifdef BF_SANITIZED
  scene.fps *= 4;  // a quarter of a frame under the sanitizers, which cost about five times more
#endif
  scene.duration = (frames - 0.1) / scene.fps;
  scene.output.everyFrames = 1;
  const test::ScratchDir scratch("bf_scene");
  const fs::path dir = scratch.path();
  RunSummary s;
  try {
    s = runScene(scene, dir.string(), quietOptions());
  } catch (const Error& e) {
    if (missingTool(e.what()) || (!haveGmsh() && std::string(e.what()).find(".geo") != std::string::npos))
      GTEST_SKIP() << e.what();
    throw;
  }
  EXPECT_FALSE(s.nanDetected) << name;
  EXPECT_EQ(s.framesDone, frames) << name;
  EXPECT_EQ(s.invertedTetsFinal, 0) << name;
  double shardMass = 0.0;
  for (const ShardSummary& sh : s.shards) shardMass += sh.mass;
  // Fracture and the hand-off only re-partition the mass (shard masses are Bullet's floats).
  EXPECT_NEAR(s.massFinal + shardMass, s.massInitial, 1e-6 * s.massInitial) << name;
  EXPECT_TRUE(fs::is_regular_file(dir / "summary.json")) << name;
  for (const SceneBody& b : scene.bodies)
    for (const int frame : {0, frames}) {
      char digits[8];
      std::snprintf(digits, sizeof digits, "%05d", frame);
      const std::string stem = b.def.name + "_" + digits;
      if (scene.output.obj) {
        EXPECT_TRUE(fs::is_regular_file(dir / (stem + ".obj"))) << stem;
      }
      if (scene.output.vtu) {
        EXPECT_TRUE(fs::is_regular_file(dir / (stem + ".vtu"))) << stem;
      }
    }
}

INSTANTIATE_TEST_SUITE_P(Shipped, SceneSmoke, ::testing::ValuesIn(shippedScenes()),
                         [](const ::testing::TestParamInfo<std::string>& i) { return i.param; });

// The crack faces of a written OBJ frame (group "crack"), as triangle centroids.
std::vector<Vec3> crackCentroids(const std::string& path) {
  std::ifstream in(path);
  std::vector<Vec3> v, out;
  std::string line;
  bool crack = false;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    std::string tag;
    ls >> tag;
    if (tag == "v") {
      Vec3 p;
      ls >> p.x() >> p.y() >> p.z();
      v.push_back(p);
    } else if (tag == "g") {
      std::string group;
      ls >> group;
      crack = group == "crack";
    } else if (tag == "f" && crack) {
      Vec3 c = Vec3::Zero();
      for (int k = 0; k < 3; ++k) {
        std::string idx;
        ls >> idx;
        c += v[static_cast<std::size_t>(std::stol(idx) - 1)];
      }
      out.push_back(c / 3.0);
    }
  }
  return out;
}

// The papers' glass plate struck by a heavy weight: the area near the impact is crushed into
// many small fragments, and farther away cracks run out. Checked on the first 0.1 s (the
// weight lands at about 3 ms; the pattern is set by then): several pieces, crack faces
// beyond half the distance to the slab's edge, and the fragments (FEM pieces and rigid
// shards, by where they came from in the slab) that started within 0.1 m of the impact are
// lighter on average than those from farther out.
TEST(PaperScenes, GlassSlabBreaksRadiallyWithSmallerPiecesNearTheImpact) {
  BF_LONG_RUN();
  SceneDef scene = loadScene(kScenes + "/glass_slab_heavy_weight.json");
  scene.duration = 0.1;
  scene.output.everyFrames = 1000;  // frame 0 and the last
  scene.output.vtu = false;
  const test::ScratchDir scratch("bf_scene");
  const fs::path dir = scratch.path();
  const RunSummary s = runScene(scene, dir.string(), quietOptions());
  ASSERT_FALSE(s.nanDetected);
  // The weight's centre over the slab, in the slab's frame (the body is not rotated).
  const Vec3 slabAt = scene.bodies[0].def.position;
  const Vec3 weightAt = scene.rigidBodies.back().position;
  ASSERT_EQ(scene.rigidBodies.back().name, "weight");
  const double impactX = weightAt.x() - slabAt.x(), impactZ = weightAt.z() - slabAt.z();
  auto fromImpact = [&](const Vec3& restCentroid) {
    return std::hypot(restCentroid.x() - impactX, restCentroid.z() - impactZ);
  };
  struct Fragment {
    double mass, distance;
  };
  std::vector<Fragment> fragments;
  for (const PieceSummary& p : s.pieces) fragments.push_back({p.mass, fromImpact(p.restCentroid)});
  for (const ShardSummary& p : s.shards) fragments.push_back({p.mass, fromImpact(p.restCentroid)});
  EXPECT_GE(fragments.size(), 8u) << "it should break into several pieces";

  const double near = 0.1;  // m: about the weight's diameter around the impact
  double nearMass = 0.0, farMass = 0.0;
  int nearCount = 0, farCount = 0;
  for (const Fragment& f : fragments) {
    if (f.distance < near) {
      nearMass += f.mass;
      ++nearCount;
    } else {
      farMass += f.mass;
      ++farCount;
    }
  }
  ASSERT_GT(nearCount, 0);
  ASSERT_GT(farCount, 0);
  EXPECT_LT(nearMass / nearCount, farMass / farCount)
      << nearCount << " fragments near the impact, " << farCount << " farther out";

  // Cracks reach out: crack faces left in the slab lie beyond half the distance from the
  // impact to the nearest edge of the 0.5 m slab (about 0.11 m).
  const auto cracks = crackCentroids((dir / "slab_00006.obj").string());
  ASSERT_FALSE(cracks.empty());
  double reach = 0.0;
  for (const Vec3& c : cracks) reach = std::max(reach, std::hypot(c.x() - weightAt.x(), c.z() - weightAt.z()));
  EXPECT_GT(reach, 0.5 * (0.25 - std::abs(impactX)));
}

// A slab so small and weak that every piece the ball breaks off is below shards.maxTets: the
// whole body goes to Bullet, the FEM body is left empty, and the run ends without NaN, the
// shards carrying all of the slab's mass.
TEST(ShippedScenes, ASlabShatteredIntoSmallPiecesGoesToBulletWhole) {
  SceneDef scene = loadScene(kScenes + "/ball_on_slab.json");
  ASSERT_EQ(scene.bodies.size(), 1u);
  scene.bodies[0].mesh.boxCells = {2, 1, 2};  // 24 tets
  scene.bodies[0].def.material.toughness = 0.5;
  scene.duration = 0.1;
  const test::ScratchDir scratch("bf_scene");
  RunOptions o = quietOptions();
  o.writeFiles = false;
  const RunSummary s = runScene(scene, scratch.path().string(), o);
  ASSERT_FALSE(s.nanDetected);
  ASSERT_EQ(s.bodies.size(), 1u);
  EXPECT_EQ(s.bodies[0].tets, 0);
  EXPECT_EQ(s.bodies[0].nodes, 0);
  EXPECT_GE(s.rigidShards, 2);
  double shardMass = 0.0;
  for (const ShardSummary& p : s.shards) shardMass += p.mass;
  EXPECT_NEAR(shardMass, s.massInitial, 1e-6 * s.massInitial);
  EXPECT_TRUE(std::isfinite(s.kineticEnergyFinal));
}

// The papers' four bowls: identical but for the toughness, dropped alike; a lower toughness
// never gives fewer pieces, and the weakest breaks into more than the toughest.
TEST(PaperScenes, BowlsNeverBreakIntoFewerPiecesAsToughnessFalls) {
  BF_LONG_RUN();
  if (!haveGmsh()) GTEST_SKIP() << "gmsh not installed";
  SceneDef scene = loadScene(kScenes + "/bowls.json");
  ASSERT_EQ(scene.bodies.size(), 4u);
  const test::ScratchDir scratch("bf_scene");
  const fs::path dir = scratch.path();
  RunOptions o = quietOptions();
  o.writeFiles = false;
  const RunSummary s = runScene(scene, dir.string(), o);
  ASSERT_FALSE(s.nanDetected);
  std::vector<std::pair<double, int>> byToughness;  // (toughness, pieces)
  for (std::size_t i = 0; i < scene.bodies.size(); ++i)
    byToughness.emplace_back(scene.bodies[i].def.material.toughness, s.bodies[i].pieces);
  std::sort(byToughness.begin(), byToughness.end(), std::greater<>());
  for (std::size_t i = 0; i + 1 < byToughness.size(); ++i) {
    EXPECT_GT(byToughness[i].first, byToughness[i + 1].first) << "the toughnesses must differ";
    EXPECT_LE(byToughness[i].second, byToughness[i + 1].second)
        << "toughness " << byToughness[i + 1].first << " N gave fewer pieces than "
        << byToughness[i].first << " N";
  }
  EXPECT_GT(byToughness.back().second, byToughness.front().second);
}

}  // namespace
}  // namespace bf::scene
#endif  // BF_HAVE_SCENE
