// Meshes from closed surfaces (demos/scene/hollow_mesh.h): the OFF reader, the closed-surface
// check, the hollowing of a solid into a shell of a given wall, and gmsh meshing a closed
// surface through the cache. The surfaces are made here (a box, an icosphere); the bunny is
// only used by the scene tests.
#ifdef BF_HAVE_SCENE
#include "scene/hollow_mesh.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <numeric>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "bullet_fracture/error.h"
#include "bullet_fracture/tet_mesh.h"
#include "support/scratch_dir.h"
#include "support/tools.h"

namespace bf::scene {
namespace {

namespace fs = std::filesystem;

using test::haveGmsh;

std::string errorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

// Face-connected groups of a tet mesh.
int faceConnectedGroups(const TetMesh& m) {
  std::vector<int> parent(m.tets.size());
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int i) {
    while (parent[static_cast<std::size_t>(i)] != i) i = parent[static_cast<std::size_t>(i)];
    return i;
  };
  std::map<std::array<std::int32_t, 3>, int> owner;
  for (std::size_t t = 0; t < m.tets.size(); ++t)
    for (int skip = 0; skip < 4; ++skip) {
      std::array<std::int32_t, 3> f{};
      int n = 0;
      for (int k = 0; k < 4; ++k)
        if (k != skip) f[static_cast<std::size_t>(n++)] = m.tets[t][static_cast<std::size_t>(k)];
      std::sort(f.begin(), f.end());
      const auto [it, fresh] = owner.emplace(f, static_cast<int>(t));
      if (!fresh) parent[static_cast<std::size_t>(find(it->second))] = find(static_cast<int>(t));
    }
  int groups = 0;
  for (std::size_t t = 0; t < m.tets.size(); ++t) groups += find(static_cast<int>(t)) == static_cast<int>(t);
  return groups;
}

double tetVolume(const TetMesh& m, const Tet& c) {
  const Vec3 a = m.nodes.col(c[0]);
  return std::abs((m.nodes.col(c[1]) - a).dot((m.nodes.col(c[2]) - a).cross(m.nodes.col(c[3]) - a))) / 6.0;
}

double meshVolume(const TetMesh& m) {
  double v = 0.0;
  for (const Tet& c : m.tets) v += tetVolume(m, c);
  return v;
}

// Largest distance from a tet's centroid to one of its corners: any point of a kept tet is at
// most this much further from the surface than the centroid that decided to keep it.
double maxCentroidReach(const TetMesh& m) {
  double r = 0.0;
  for (const Tet& c : m.tets) {
    const Vec3 g = 0.25 * (m.nodes.col(c[0]) + m.nodes.col(c[1]) + m.nodes.col(c[2]) + m.nodes.col(c[3]));
    for (std::int32_t n : c) r = std::max(r, (m.nodes.col(n) - g).norm());
  }
  return r;
}

// An icosphere of radius r: the icosahedron, each triangle split into four `levels` times,
// vertices pushed onto the sphere; outward winding.
TriSurface icosphere(double r, int levels) {
  const double p = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<Vec3> v = {{-1, p, 0}, {1, p, 0}, {-1, -p, 0}, {1, -p, 0}, {0, -1, p}, {0, 1, p},
                         {0, -1, -p}, {0, 1, -p}, {p, 0, -1}, {p, 0, 1}, {-p, 0, -1}, {-p, 0, 1}};
  std::vector<Tri> t = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                        {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                        {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                        {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (Vec3& x : v) x.normalize();
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      const std::pair<int, int> k{std::min(a, b), std::max(a, b)};
      const auto it = mid.find(k);
      if (it != mid.end()) return it->second;
      v.push_back((v[static_cast<std::size_t>(a)] + v[static_cast<std::size_t>(b)]).normalized());
      return mid[k] = static_cast<int>(v.size()) - 1;
    };
    std::vector<Tri> next;
    for (const Tri& c : t) {
      const int ab = midpoint(c[0], c[1]), bc = midpoint(c[1], c[2]), ca = midpoint(c[2], c[0]);
      next.push_back({c[0], ab, ca});
      next.push_back({c[1], bc, ab});
      next.push_back({c[2], ca, bc});
      next.push_back({ab, bc, ca});
    }
    t = next;
  }
  TriSurface s;
  s.vertices.resize(3, static_cast<Eigen::Index>(v.size()));
  for (std::size_t i = 0; i < v.size(); ++i) s.vertices.col(static_cast<Eigen::Index>(i)) = r * v[i];
  s.triangles = t;
  return s;
}

void writeOff(const fs::path& p, const TriSurface& s) {
  std::ofstream out(p);
  out.precision(17);
  out << "OFF\n# made by hollow_mesh_test\n" << s.vertices.cols() << " " << s.triangles.size() << " 0\n";
  for (Eigen::Index i = 0; i < s.vertices.cols(); ++i)
    out << s.vertices(0, i) << " " << s.vertices(1, i) << " " << s.vertices(2, i) << "\n";
  for (const Tri& c : s.triangles) out << "3 " << c[0] << " " << c[1] << " " << c[2] << "\n";
}

// An axis-aligned box's surface as six quads (OFF polygons), outward winding.
const char* kBoxOff =
    "OFF\n8 6 12\n"
    "0 0 0\n2 0 0\n2 3 0\n0 3 0\n0 0 5\n2 0 5\n2 3 5\n0 3 5\n"
    "4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4\n4 2 3 7 6\n4 1 2 6 5\n4 0 4 7 3\n";

class HollowMeshTest : public ::testing::Test {
 protected:
  test::ScratchDir scratch_{"bf_hollow"};
  fs::path dir_ = scratch_.path();
  std::string write(const std::string& name, const std::string& text) {
    std::ofstream(dir_ / name) << text;
    return (dir_ / name).string();
  }
};

TEST_F(HollowMeshTest, OffBoxIsReadFanTriangulatedAndClosed) {
  const TriSurface s = readOff(write("box.off", kBoxOff));
  ASSERT_EQ(s.vertices.cols(), 8);
  ASSERT_EQ(s.triangles.size(), 12u);  // six quads, two triangles each
  EXPECT_NO_THROW(checkClosedSurface(s, "box.off"));
  EXPECT_NEAR(enclosedVolume(s), 2.0 * 3.0 * 5.0, 1e-12);
  EXPECT_NEAR(surfaceArea(s), 2.0 * (2 * 3 + 3 * 5 + 2 * 5), 1e-12);
}

TEST_F(HollowMeshTest, BadSurfacesAreRefused) {
  EXPECT_NE(errorOf([&] { readOff((dir_ / "none.off").string()); }).find("none.off:0: cannot open"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { readOff(write("x.off", "PLY\n")); }).find("x.off:1: not an ASCII OFF"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { readOff(write("i.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n")); })
                .find("i.off:6: face vertex index 3 out of range"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { readOff(write("n.off", "OFF\n1 0 0\n0 nan 0\n")); }).find("n.off:3:"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { readOff(write("t.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n")); }).find("file ends"),
            std::string::npos);

  TriSurface open = readOff(write("box.off", kBoxOff));
  open.triangles.pop_back();  // a hole
  EXPECT_NE(errorOf([&] { checkClosedSurface(open, "open.off"); }).find("open.off:0: not a closed surface"),
            std::string::npos);
  TriSurface flipped = readOff(write("box.off", kBoxOff));
  std::swap(flipped.triangles[0][1], flipped.triangles[0][2]);  // wound against its neighbours
  EXPECT_NE(errorOf([&] { checkClosedSurface(flipped, "flip.off"); }).find("inconsistently wound"),
            std::string::npos);
  TriSurface few = open;
  few.triangles.resize(3);
  EXPECT_NE(errorOf([&] { checkClosedSurface(few, "few.off"); }).find("at least 4 triangles"),
            std::string::npos);
}

TEST_F(HollowMeshTest, BadThicknessIsRefused) {
  const TetMesh solid = makeBoxMesh({0.1, 0.1, 0.1}, {4, 4, 4});
  for (double t : {0.0, -0.01, std::nan(""), std::numeric_limits<double>::infinity()})
    EXPECT_NE(errorOf([&] { hollowMesh(solid, t, "s"); }).find("s:0: wall thickness must be"),
              std::string::npos)
        << t;
  // Thinner than any centroid's distance: nothing is kept, and it says so.
  EXPECT_NE(errorOf([&] { hollowMesh(solid, 1e-6, "s"); }).find("no tetrahedron"), std::string::npos);
  const std::string surface = write("box.off", kBoxOff);
  const std::string cache = (dir_ / "cache").string();
  EXPECT_NE(errorOf([&] { cachedSurfaceMesh(surface, std::nan(""), 0.1, 1.0, cache); }).find("element size"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { cachedSurfaceMesh(surface, 0.5, -1.0, 1.0, cache); }).find("wall thickness"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { cachedSurfaceMesh(surface, 0.5, 0.1, 0.0, cache); }).find("scale"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { cachedSurfaceMesh((dir_ / "none.off").string(), 0.5, 0.1, 1.0, cache); })
                .find("none.off:0: cannot open"),
            std::string::npos);
  // An open surface is refused before gmsh runs.
  std::string openBox = kBoxOff;  // the box without its last face
  openBox.replace(openBox.find("8 6 12"), 6, "8 5 12");
  openBox.erase(openBox.rfind("4 0 4 7 3"));
  write("open.off", openBox);
  EXPECT_NE(errorOf([&] { cachedSurfaceMesh((dir_ / "open.off").string(), 0.5, 0.1, 1.0, cache); })
                .find("not a closed surface"),
            std::string::npos);
}

TEST(HollowMesh, CgalNames) {
  EXPECT_TRUE(isCgalSurfaceName("cgal:meshes/bunny00.off"));
  EXPECT_FALSE(isCgalSurfaceName("meshes/bunny00.off"));
  EXPECT_FALSE(isCgalSurfaceName("cgal:meshes/bunny00.stl"));
  EXPECT_FALSE(isCgalSurfaceName("cgal:../etc/x.off"));
  EXPECT_FALSE(isCgalSurfaceName("cgal:/abs.off"));
  EXPECT_FALSE(isCgalSurfaceName("cgal:a b.off"));
  EXPECT_FALSE(isCgalSurfaceName("cgal:.off"));
  EXPECT_EQ(surfaceFile("some/file.off", "/nonexistent"), "some/file.off");
}

// A structured solid cube hollowed: the facts hold for any solid, no gmsh needed.
TEST(HollowMesh, CubeShellIsOneConnectedWallOfTheGivenThickness) {
  const double side = 0.2, t = 0.03;
  const TetMesh solid = makeBoxMesh({side, side, side}, {16, 16, 16});
  const TetMesh shell = hollowMesh(solid, t, "cube");
  ASSERT_GT(shell.tetCount(), 0);
  EXPECT_LT(shell.tetCount(), solid.tetCount());
  EXPECT_EQ(faceConnectedGroups(shell), 1);
  // Every node is used and lies within the wall, plus the reach from a centroid to a corner.
  const double reach = maxCentroidReach(solid);
  std::vector<char> used(static_cast<std::size_t>(shell.nodeCount()), 0);
  for (const Tet& c : shell.tets)
    for (std::int32_t n : c) used[static_cast<std::size_t>(n)] = 1;
  EXPECT_EQ(std::count(used.begin(), used.end(), 1), shell.nodeCount());
  for (int n = 0; n < shell.nodeCount(); ++n) {
    const double depth = 0.5 * side - shell.nodes.col(n).cwiseAbs().maxCoeff();
    ASSERT_LE(depth, t + reach + 1e-12) << n;
  }
  // Between the shells of thickness t - reach and t + reach (the centroid rule keeps every
  // tet meeting the first and none beyond the second), and near area x thickness.
  auto shellVolume = [&](double w) { return std::pow(side, 3) - std::pow(side - 2 * w, 3); };
  const double v = meshVolume(shell);
  EXPECT_GE(v, shellVolume(t - reach));
  EXPECT_LE(v, shellVolume(t + reach));
  // The exact wall volume, within one layer of elements on the inner wall's area.
  const double cell = side / 16;
  EXPECT_NEAR(v, shellVolume(t), 6 * std::pow(side - 2 * t, 2) * cell);
  // Deterministic.
  const TetMesh again = hollowMesh(solid, t, "cube");
  EXPECT_EQ(again.tets, shell.tets);
  EXPECT_EQ(again.nodes, shell.nodes);
}

// A floating bit (a separate small cube) is dropped: only the largest connected wall stays.
TEST(HollowMesh, FloatingBitsAreDropped) {
  TetMesh a = makeBoxMesh({0.2, 0.2, 0.2}, {8, 8, 8});
  const TetMesh b = makeBoxMesh({0.05, 0.05, 0.05}, {2, 2, 2});
  const int offset = a.nodeCount();
  TetMesh both;
  both.nodes.resize(3, a.nodeCount() + b.nodeCount());
  both.nodes.leftCols(a.nodeCount()) = a.nodes;
  both.nodes.rightCols(b.nodeCount()) = b.nodes.colwise() + Vec3(1.0, 0, 0);
  both.tets = b.tets;  // the small one first, so it is not kept for being first
  for (Tet& c : both.tets)
    for (auto& n : c) n += offset;
  both.tets.insert(both.tets.end(), a.tets.begin(), a.tets.end());
  const TetMesh shell = hollowMesh(both, 0.05, "two");
  EXPECT_EQ(faceConnectedGroups(shell), 1);
  EXPECT_LT(shell.nodes.row(0).maxCoeff(), 0.5);  // nothing of the cube at x = 1
}

// gmsh meshes an icosphere solid and it is hollowed; the cache serves the second call.
TEST_F(HollowMeshTest, SphereShellFromGmshThroughTheCache) {
  if (!haveGmsh()) GTEST_SKIP() << "gmsh not installed";
  const double r = 0.1, t = 0.025, h = 0.015;
  const TriSurface sphere = icosphere(r, 3);
  ASSERT_NO_THROW(checkClosedSurface(sphere, "icosphere"));
  writeOff(dir_ / "ball.off", sphere);
  const std::string cache = (dir_ / "cache").string();
  bool made = false;
  // The surface is given at half size and scaled by 2.
  TriSurface half = sphere;
  half.vertices *= 0.5;
  writeOff(dir_ / "half.off", half);
  const TetMesh shell = cachedSurfaceMesh((dir_ / "half.off").string(), h, t, 2.0, cache, &made);
  EXPECT_TRUE(made);
  ASSERT_GT(shell.tetCount(), 0);
  EXPECT_EQ(faceConnectedGroups(shell), 1);
  // How far the input facets and gmsh's remeshed facets lie inside the sphere: the facet
  // sagitta of the icosphere (from its own geometry) plus that of gmsh's chords of size h.
  double facetDepth = 0.0;
  for (const Tri& c : sphere.triangles) {
    const Vec3 g = (sphere.vertices.col(c[0]) + sphere.vertices.col(c[1]) + sphere.vertices.col(c[2])) / 3.0;
    facetDepth = std::max(facetDepth, r - g.norm());
  }
  const double inward = facetDepth + h * h / (4.0 * r);
  const double reach = maxCentroidReach(shell);
  for (int n = 0; n < shell.nodeCount(); ++n) {
    const double rn = shell.nodes.col(n).norm();
    ASSERT_LE(rn, r * (1 + 1e-9)) << n;                      // inside the surface
    ASSERT_LE(r - rn, inward + t + reach) << n;              // within the wall
  }
  auto shellVolume = [&](double w) { return 4.0 / 3.0 * M_PI * (std::pow(r, 3) - std::pow(r - w, 3)); };
  const double v = meshVolume(shell);
  EXPECT_GE(v, shellVolume(t - reach) - 4 * M_PI * r * r * inward);
  EXPECT_LE(v, shellVolume(t + reach));
  // Area x thickness (with the sphere's curvature), within one element layer of the inner wall.
  EXPECT_NEAR(v, shellVolume(t), 4 * M_PI * std::pow(r - t, 2) * h + 4 * M_PI * r * r * inward);

  bool madeAgain = true;
  const TetMesh cached = cachedSurfaceMesh((dir_ / "half.off").string(), h, t, 2.0, cache, &madeAgain);
  EXPECT_FALSE(madeAgain);
  EXPECT_EQ(cached.tets, shell.tets);
  EXPECT_TRUE(cached.nodes.isApprox(shell.nodes, 1e-15));
  // The solid (thickness 0) is a different entry and holds the whole ball.
  const TetMesh solid = cachedSurfaceMesh((dir_ / "ball.off").string(), h, 0.0, 1.0, cache, &made);
  EXPECT_TRUE(made);
  EXPECT_GT(solid.tetCount(), shell.tetCount());
  EXPECT_NEAR(meshVolume(solid), 4.0 / 3.0 * M_PI * std::pow(r, 3), 4 * M_PI * r * r * inward);
}

}  // namespace
}  // namespace bf::scene
#endif  // BF_HAVE_SCENE
