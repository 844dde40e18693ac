// Mesh checking, orientation, statistics, boundary extraction and the box mesher.
#include "bullet_fracture/tet_mesh.h"

#include <algorithm>
#include <array>
#include <map>
#include <random>

#include <gtest/gtest.h>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/error.h"
#include "boundary_faces.h"
#include "support/helpers.h"

namespace bf {
namespace {

std::string errorOf(TetMesh m, const std::string& src = "m.msh") {
  try {
    prepareMesh(m, src);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

// Volume enclosed by a triangle surface (divergence theorem); positive for outward winding.
double enclosedVolume(const Points& x, const std::vector<Tri>& faces) {
  double v = 0;
  for (const Tri& f : faces)
    v += Vec3(x.col(f[0])).dot(Vec3(x.col(f[1])).cross(Vec3(x.col(f[2])))) / 6.0;
  return v;
}

TEST(TetMesh, BoxMesherCountsVolumeAndOrientation) {
  const TetMesh m = makeBoxMesh(Vec3(0.5, 0.2, 0.3), {5, 2, 3});
  EXPECT_EQ(m.nodeCount(), 6 * 3 * 4);
  EXPECT_EQ(m.tetCount(), 6 * 5 * 2 * 3);
  double vol = 0;
  for (const Tet& t : m.tets) {
    const double v = kernels::signedVolume(m.nodes.col(t[0]), m.nodes.col(t[1]), m.nodes.col(t[2]), m.nodes.col(t[3]));
    EXPECT_GT(v, 0);
    vol += v;
  }
  EXPECT_NEAR(vol, 0.5 * 0.2 * 0.3, 1e-15);
  EXPECT_NEAR(m.nodes.row(0).minCoeff(), -0.25, 1e-15);
  EXPECT_NEAR(m.nodes.row(1).maxCoeff(), 0.1, 1e-15);
}

TEST(TetMesh, BoundaryIsClosedOutwardAndConforming) {
  const TetMesh m = test::irregularBox(Vec3(0.5, 0.2, 0.3), {5, 2, 3}, 0.3, 3);
  const std::vector<Tri> faces = boundaryFaces(m.tets);
  // Two triangles per boundary cell face: 2 * 2 * (5*2 + 2*3 + 5*3).
  EXPECT_EQ(faces.size(), 2u * 2u * (10u + 6u + 15u));
  EXPECT_NEAR(enclosedVolume(m.nodes, faces), 0.5 * 0.2 * 0.3, 1e-14);
  // Closed and consistently wound: every directed edge appears once, its reverse once.
  std::map<std::pair<int, int>, int> directed;
  for (const Tri& f : faces)
    for (int k = 0; k < 3; ++k) ++directed[{f[k], f[(k + 1) % 3]}];
  for (const auto& [e, count] : directed) {
    EXPECT_EQ(count, 1);
    EXPECT_EQ(directed.count({e.second, e.first}), 1u);
  }
}

// The contract boundaryFacesOwned() documents, against a counting reference (a map from each
// face's sorted nodes to the tets holding it): exactly the faces held once, each with its tet
// and the corner it is opposite, in ascending order of sorted nodes. On shuffled node ids and
// elements, with part of the mesh removed (cavities) and a tet repeated (its faces held twice,
// so none of them is boundary). The variant a body uses, whose working arrays and output are
// reused from call to call, must give the same on meshes taken larger and smaller in turn.
TEST(TetMesh, BoundaryFacesAreTheFacesHeldOnceInOrderOfTheirNodes) {
  static constexpr int kFace[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
  std::mt19937 rng(7);
  detail::BoundaryFaceScratch scratch;
  std::vector<BoundaryFace> reused;
  for (int trial : {5, 0, 3, 1, 4, 2}) {
    const TetMesh box = makeBoxMesh(Vec3(1, 1, 1), {2 + trial, 3, 2});
    std::vector<std::int32_t> perm(static_cast<std::size_t>(box.nodeCount()));
    for (std::size_t i = 0; i < perm.size(); ++i) perm[i] = static_cast<std::int32_t>(i);
    std::shuffle(perm.begin(), perm.end(), rng);
    std::vector<Tet> tets = box.tets;
    for (Tet& t : tets)
      for (auto& v : t) v = perm[static_cast<std::size_t>(v)];
    std::shuffle(tets.begin(), tets.end(), rng);
    tets.erase(tets.begin(), tets.begin() + static_cast<std::ptrdiff_t>(tets.size() / 4));
    tets.push_back(tets[static_cast<std::size_t>(trial)]);
    std::map<std::array<std::int32_t, 3>, std::vector<std::pair<int, int>>> holders;
    for (std::size_t e = 0; e < tets.size(); ++e)
      for (int k = 0; k < 4; ++k) {
        std::array<std::int32_t, 3> key = {tets[e][kFace[k][0]], tets[e][kFace[k][1]], tets[e][kFace[k][2]]};
        std::sort(key.begin(), key.end());
        holders[key].push_back({static_cast<int>(e), k});
      }
    std::vector<BoundaryFace> expected;
    for (const auto& [key, held] : holders) {
      if (held.size() != 1) continue;
      const auto [e, k] = held[0];
      const Tet& t = tets[static_cast<std::size_t>(e)];
      expected.push_back({{t[kFace[k][0]], t[kFace[k][1]], t[kFace[k][2]]}, e, k});
    }
    detail::boundaryFacesOwned(tets, scratch, reused);
    for (const std::vector<BoundaryFace>& got : {boundaryFacesOwned(tets), reused}) {
      ASSERT_EQ(got.size(), expected.size()) << "trial " << trial;
      for (std::size_t i = 0; i < got.size(); ++i) {
        EXPECT_EQ(got[i].tri, expected[i].tri) << "trial " << trial << ", face " << i;
        EXPECT_EQ(got[i].element, expected[i].element) << "trial " << trial << ", face " << i;
        EXPECT_EQ(got[i].slot, expected[i].slot) << "trial " << trial << ", face " << i;
      }
    }
  }
}

TEST(TetMesh, StatsOfBox) {
  const TetMesh m = makeBoxMesh(Vec3(1, 1, 1), {2, 2, 2});
  const MeshStats s = meshStats(m);
  EXPECT_EQ(s.nodes, 27);
  EXPECT_EQ(s.tets, 48);
  EXPECT_EQ(s.surfaceTriangles, 48);
  EXPECT_NEAR(s.volume, 1.0, 1e-14);
  // Kuhn tets of a cube: edges 1, 1, 1, sqrt2, sqrt2, sqrt3 (scaled), volume 1/6.
  const double q = 12.0 * std::cbrt(9.0 / 36.0) / (3 + 2 * 2 + 3);
  EXPECT_NEAR(s.minQuality, q, 1e-12);
}

TEST(TetMesh, NegativeTetsAreReorientedAndCounted) {
  TetMesh m = makeBoxMesh(Vec3(1, 1, 1), {1, 1, 1});
  std::swap(m.tets[1][0], m.tets[1][1]);
  std::swap(m.tets[4][2], m.tets[4][3]);
  const MeshCheck c = prepareMesh(m, "m");
  EXPECT_EQ(c.reoriented, 2);
  for (const Tet& t : m.tets)
    EXPECT_GT(kernels::signedVolume(m.nodes.col(t[0]), m.nodes.col(t[1]), m.nodes.col(t[2]), m.nodes.col(t[3])), 0);
}

TEST(TetMesh, BadMeshesGiveErrorsNamingTheProblem) {
  const TetMesh good = makeBoxMesh(Vec3(1, 1, 1), {1, 1, 1});
  TetMesh flat = good;
  flat.nodes.col(flat.tets[2][3]) = flat.nodes.col(flat.tets[2][0]);  // collapse element 3
  EXPECT_NE(errorOf(flat).find("m.msh: element"), std::string::npos);
  EXPECT_NE(errorOf(flat).find("degenerate"), std::string::npos);
  TetMesh bad = good;
  bad.tets[3][1] = 99;
  EXPECT_NE(errorOf(bad).find("element 4 refers to node 100"), std::string::npos) << errorOf(bad);
  TetMesh rep = good;
  rep.tets[0][1] = rep.tets[0][0];
  EXPECT_NE(errorOf(rep).find("element 1 repeats node"), std::string::npos);
  TetMesh nan = good;
  nan.nodes(1, 4) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NE(errorOf(nan).find("node 5"), std::string::npos) << errorOf(nan);
  TetMesh inf = good;
  inf.nodes(0, 2) = std::numeric_limits<double>::infinity();
  EXPECT_NE(errorOf(inf).find("node 3"), std::string::npos) << errorOf(inf);
  TetMesh empty;
  EXPECT_NE(errorOf(empty).find("no tetrahedra"), std::string::npos);
  EXPECT_THROW(makeBoxMesh(Vec3(1, -1, 1), {1, 1, 1}), Error);
  EXPECT_THROW(makeBoxMesh(Vec3(1, 1, 1), {1, 0, 1}), Error);
}

}  // namespace
}  // namespace bf
