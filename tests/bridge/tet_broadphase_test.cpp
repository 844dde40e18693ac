// The coupling's broad phase over a body's boundary tets (FCL's dynamic AABB tree): every query
// against brute force over the surface, before and after a refit, and after rebuilds when the
// body loses a piece and gains boundary tets.
#include "tet_broadphase.h"

#include <algorithm>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "bullet_fracture/fem_body.h"
#include "bullet_fracture/tet_mesh.h"
#include "support/helpers.h"

namespace bf::bullet {
namespace {

// Box of element e's corners grown by `inflate`, metres.
void elementBox(const FemBody& b, std::int32_t e, double inflate, Vec3& lo, Vec3& hi) {
  const Tet& t = b.rest().tets[static_cast<std::size_t>(e)];
  lo = hi = b.nodes().positions.col(t[0]);
  for (int k = 1; k < 4; ++k) {
    lo = lo.cwiseMin(Vec3(b.nodes().positions.col(t[k])));
    hi = hi.cwiseMax(Vec3(b.nodes().positions.col(t[k])));
  }
  lo.array() -= inflate;
  hi.array() += inflate;
}

// Random query boxes over the body's bounds, large and small; for each, the faces (and corners) the query
// returns are those of the boundary tets whose grown box meets the query box. Faces whose box
// is within 1e-9 m of touching it are not judged (the tree's boxes are stored as centre and
// extent, which rounds differently).
void expectQueriesMatchBruteForce(TetBroadphase& tree, const FemBody& b, double inflate, unsigned seed) {
  const std::vector<Tri>& surface = b.surface();
  const std::vector<std::int32_t>& owner = b.surfaceElement();
  const Vec3 lo = b.nodes().positions.rowwise().minCoeff(), hi = b.nodes().positions.rowwise().maxCoeff();
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int q = 0; q < 60; ++q) {
    Vec3 a, c;
    for (int k = 0; k < 3; ++k) {
      const double x = lo[k] + u(rng) * (hi[k] - lo[k]), y = lo[k] + u(rng) * (hi[k] - lo[k]);
      // The last third small (a shard's reach: a few faces whose numbers lie far apart), the
      // others large (the ball's reach over the crater).
      a[k] = q < 40 ? std::min(x, y) - 0.02 : x - 0.005;
      c[k] = q < 40 ? std::max(x, y) + 0.02 : x + 0.005;
    }
    std::vector<std::int32_t> faces, nodes;
    tree.queryFacesAndNodes(a, c, faces, nodes);
    EXPECT_TRUE(std::is_sorted(faces.begin(), faces.end()));
    EXPECT_EQ(std::adjacent_find(faces.begin(), faces.end()), faces.end()) << "a face twice, query " << q;
    // The nodes are the corners of the faces found, sorted, once each.
    std::vector<std::int32_t> corners;
    for (std::int32_t f : faces)
      for (std::int32_t v : surface[static_cast<std::size_t>(f)]) corners.push_back(v);
    std::sort(corners.begin(), corners.end());
    corners.erase(std::unique(corners.begin(), corners.end()), corners.end());
    EXPECT_EQ(nodes, corners) << "query " << q;
    for (std::size_t f = 0; f < surface.size(); ++f) {
      Vec3 blo, bhi;
      elementBox(b, owner[f], inflate, blo, bhi);
      const double gap = (blo - c).cwiseMax(a - bhi).maxCoeff();  // > 0: apart along some axis
      const bool found = std::binary_search(faces.begin(), faces.end(), static_cast<std::int32_t>(f));
      if (gap < -1e-9) {
        EXPECT_TRUE(found) << "face " << f << " missed, query " << q;
      } else if (gap > 1e-9) {
        EXPECT_FALSE(found) << "face " << f << " reported, query " << q;
      }
    }
  }
}

TEST(TetBroadphase, QueriesAreTheBoundaryTetsWhoseBoxesMeetTheQueryAfterRefitAndRebuild) {
  // Two boxes apart: two pieces, so one can be taken away (a rebuild with fewer leaves).
  TetMesh m = test::irregularBox(Vec3(0.2, 0.1, 0.1), {6, 3, 3}, 0.2, 5);
  TetMesh other = test::irregularBox(Vec3(0.1, 0.1, 0.1), {3, 3, 3}, 0.2, 6);
  const auto off = static_cast<std::int32_t>(m.nodes.cols());
  m.nodes.conservativeResize(3, off + other.nodes.cols());
  m.nodes.rightCols(other.nodes.cols()) = other.nodes.colwise() + Vec3(0.3, 0.0, 0.0);
  for (Tet t : other.tets) m.tets.push_back({t[0] + off, t[1] + off, t[2] + off, t[3] + off});
  FemBody body(m, defaultBodyDef());
  ASSERT_EQ(body.pieceCount(), 2);

  TetBroadphase tree;
  tree.update(body, 0.005);
  EXPECT_EQ(tree.leafCount(), [&] {
    std::vector<std::int32_t> owners = body.surfaceElement();
    std::sort(owners.begin(), owners.end());
    return static_cast<int>(std::unique(owners.begin(), owners.end()) - owners.begin());
  }());
  expectQueriesMatchBruteForce(tree, body, 0.005, 11);

  // Refit: every node moved (a stretch and a shift), the tree updated in place.
  for (Eigen::Index i = 0; i < body.nodes().positions.cols(); ++i) {
    const Vec3 x = body.nodes().positions.col(i);
    body.positions().col(i) = Vec3(1.3 * x[0] + 0.01, x[1] - 0.2 * x[0] * x[0], 0.9 * x[2]);
  }
  tree.update(body, 0.002);
  expectQueriesMatchBruteForce(tree, body, 0.002, 12);

  // Rebuild: the small box leaves; the tree now holds the large one's boundary tets only.
  const int leaves = tree.leafCount();
  body.extractPieces({body.pieceOf()[static_cast<std::size_t>(body.elementCount() - 1)]});
  tree.update(body, 0.002);
  EXPECT_LT(tree.leafCount(), leaves);
  expectQueriesMatchBruteForce(tree, body, 0.002, 13);

  // And a rebuild with more leaves than the tree holds (a fracture pass adds boundary tets): the
  // same tree brought up to a body of both boxes again.
  FemBody both(m, defaultBodyDef());
  tree.update(both, 0.003);
  EXPECT_EQ(tree.leafCount(), leaves);
  expectQueriesMatchBruteForce(tree, both, 0.003, 14);
}

TEST(TetBroadphase, QueriesStayExactOverManyRefitsAndRebuildsOfChangingSize) {
  // A tree that lives through a shattering body: refitted every step (FCL balances it a little
  // each time) and rebuilt whenever the boundary tets change, with more or fewer leaves, each
  // leaf standing for another tet after the rebuild. Bodies of different sizes stand in for
  // the body's states; every few updates the queries are checked against brute force.
  std::vector<FemBody> bodies;
  for (int k = 0; k < 4; ++k)
    bodies.emplace_back(test::irregularBox(Vec3(0.2, 0.1, 0.1), {4 + 2 * k, 3 + k % 2, 3}, 0.2, 20 + k),
                        defaultBodyDef());
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> pick(0, 3);
  std::uniform_real_distribution<double> wobble(-0.01, 0.01);
  TetBroadphase tree;
  for (int step = 0; step < 60; ++step) {
    FemBody& b = bodies[static_cast<std::size_t>(step % 5 == 0 ? pick(rng) : (step / 5) % 4)];
    for (Eigen::Index i = 0; i < b.nodes().positions.cols(); ++i)
      b.positions().col(i) += Vec3(wobble(rng), wobble(rng), wobble(rng));
    tree.update(b, 0.003);
    if (step % 3 == 0) expectQueriesMatchBruteForce(tree, b, 0.003, 100 + static_cast<unsigned>(step));
  }
}

}  // namespace
}  // namespace bf::bullet
