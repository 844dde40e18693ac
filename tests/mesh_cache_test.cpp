// The mesh cache of the scene runner (demos/scene/mesh_cache.h): a .geo file is meshed by gmsh
// once, later loads read the cached file; any change of the input makes a new entry.
#ifdef BF_HAVE_SCENE
#include "scene/mesh_cache.h"

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "bullet_fracture/error.h"
#include "support/scratch_dir.h"
#include "support/tools.h"

namespace bf::scene {
namespace {

namespace fs = std::filesystem;

using test::haveGmsh;

class MeshCacheTest : public ::testing::Test {
 protected:
  std::string writeGeo(const std::string& name, double side) {
    const fs::path p = dir_ / name;
    std::ofstream(p) << "SetFactory(\"OpenCASCADE\");\nBox(1) = {0, 0, 0, " << side << ", 1, 1};\n";
    return p.string();
  }
  std::size_t cacheEntries() const {
    std::size_t n = 0;
    for (const auto& e : fs::directory_iterator(dir_ / "cache")) n += e.path().extension() == ".msh";
    return n;
  }
  test::ScratchDir scratch_{"bf_mesh_cache"};
  fs::path dir_ = scratch_.path();
};

double volume(const TetMesh& m) { return meshStats(m).volume; }

TEST_F(MeshCacheTest, SecondLoadReadsTheCachedMeshAndAnEditMakesANewOne) {
  if (!haveGmsh()) GTEST_SKIP() << "gmsh not installed";
  const std::string geo = writeGeo("block.geo", 2.0);
  const std::string cache = (dir_ / "cache").string();
  bool made = false;
  const TetMesh first = cachedGeoMesh(geo, 0.5, cache, &made);
  EXPECT_TRUE(made);
  EXPECT_NEAR(volume(first), 2.0, 1e-9);  // a box meshed exactly: 2 x 1 x 1 m
  const TetMesh second = cachedGeoMesh(geo, 0.5, cache, &made);
  EXPECT_FALSE(made);
  EXPECT_EQ(second.tets, first.tets);
  EXPECT_TRUE(second.nodes == first.nodes);
  EXPECT_EQ(cacheEntries(), 1u);
  // Another size is another mesh; so is an edited file (same name, same size).
  cachedGeoMesh(geo, 0.25, cache, &made);
  EXPECT_TRUE(made);
  writeGeo("block.geo", 3.0);
  const TetMesh edited = cachedGeoMesh(geo, 0.5, cache, &made);
  EXPECT_TRUE(made);
  EXPECT_NEAR(volume(edited), 3.0, 1e-9);
  EXPECT_EQ(cacheEntries(), 3u);
  // No work folders are left behind.
  for (const auto& e : fs::directory_iterator(cache)) EXPECT_EQ(e.path().extension(), ".msh");
}

TEST_F(MeshCacheTest, AFailedMeshingNamesTheFileAndCachesNothing) {
  if (!haveGmsh()) GTEST_SKIP() << "gmsh not installed";
  const fs::path geo = dir_ / "broken.geo";
  std::ofstream(geo) << "Box(1) = {0, 0, 0, 1, 1;\n";  // syntax error
  const std::string cache = (dir_ / "cache").string();
  try {
    cachedGeoMesh(geo.string(), 0.5, cache);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(geo.string()), std::string::npos) << e.what();
  }
  EXPECT_EQ(cacheEntries(), 0u);
}

TEST_F(MeshCacheTest, AMissingFileIsAnErrorNamingIt) {
  const std::string missing = (dir_ / "nowhere.geo").string();
  try {
    cachedGeoMesh(missing, 0.5, (dir_ / "cache").string());
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(missing), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace bf::scene
#endif  // BF_HAVE_SCENE
