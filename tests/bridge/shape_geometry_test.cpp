// Bullet shapes as the coupling's primitives (shape_geometry.h): the hull cache that keeps a
// convex shape's hull from one substep to the next gives what flattening without it gives, and
// builds a new hull when the shape's points change.
#include "shape_geometry.h"

#include <algorithm>
#include <memory>
#include <vector>

#include <BulletCollision/CollisionShapes/btCompoundShape.h>
#include <BulletCollision/CollisionShapes/btConvexHullShape.h>
#include <gtest/gtest.h>

#include "bullet_math.h"

namespace bf::bullet {
namespace {

std::unique_ptr<btConvexHullShape> tetShape(double scale) {
  auto shape = std::make_unique<btConvexHullShape>();
  const double p[4][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  for (const auto& q : p) shape->addPoint(btVector3(btScalar(scale * q[0]), btScalar(scale * q[1]), btScalar(scale * q[2])));
  return shape;
}

// The same faces, planes and corners, bit for bit.
void expectSamePolytope(const geometry::ConvexPolytope& a, const geometry::ConvexPolytope& b) {
  ASSERT_EQ(a.normals.size(), b.normals.size());
  ASSERT_EQ(a.vertices.size(), b.vertices.size());
  for (std::size_t f = 0; f < a.normals.size(); ++f) {
    EXPECT_EQ(a.normals[f], b.normals[f]);
    EXPECT_EQ(a.offsets[f], b.offsets[f]);
  }
  for (std::size_t v = 0; v < a.vertices.size(); ++v) EXPECT_EQ(a.vertices[v], b.vertices[v]);
  EXPECT_EQ(a.faceStart, b.faceStart);
  EXPECT_EQ(a.faceVertices, b.faceVertices);
}

TEST(HullCache, GivesTheUncachedHullAndBuildsItOncePerShape) {
  const auto shape = tetShape(0.01);
  std::vector<Primitive> plain, first, second;
  flattenShape(*shape, Eigen::Isometry3d::Identity(), plain);
  HullCache cache;
  flattenShape(*shape, Eigen::Isometry3d::Identity(), first, &cache);
  flattenShape(*shape, Eigen::Isometry3d::Identity(), second, &cache);
  ASSERT_EQ(plain.size(), 1u);
  ASSERT_EQ(first.size(), 1u);
  ASSERT_EQ(second.size(), 1u);
  ASSERT_EQ(first[0].kind, Primitive::Kind::Polytope);
  expectSamePolytope(*plain[0].polytope, *first[0].polytope);
  EXPECT_EQ(first[0].probes, plain[0].probes);
  // The second substep reuses the first's hull instead of building it again.
  EXPECT_EQ(first[0].polytope.get(), second[0].polytope.get());
  EXPECT_EQ(cache.size(), 1u);
}

TEST(HullCache, AShapeWhosePointsChangeGetsANewHull) {
  auto shape = tetShape(0.01);
  HullCache cache;
  std::vector<Primitive> before, after, plain;
  flattenShape(*shape, Eigen::Isometry3d::Identity(), before, &cache);
  shape->addPoint(btVector3(btScalar(0.01), btScalar(0.01), btScalar(0.01)));  // now a 5-corner hull
  flattenShape(*shape, Eigen::Isometry3d::Identity(), after, &cache);
  flattenShape(*shape, Eigen::Isometry3d::Identity(), plain);
  EXPECT_NE(before[0].polytope.get(), after[0].polytope.get());
  EXPECT_EQ(after[0].polytope->vertices.size(), 5u);
  expectSamePolytope(*plain[0].polytope, *after[0].polytope);
  // Scaling changes the points flattenShape reads, so it is a change too.
  shape->setLocalScaling(btVector3(2, 2, 2));
  std::vector<Primitive> scaled;
  flattenShape(*shape, Eigen::Isometry3d::Identity(), scaled, &cache);
  EXPECT_EQ(scaled[0].polytope->vertices.size(), 5u);
  double extent = 0.0;
  for (const Vec3& v : scaled[0].polytope->vertices) extent = std::max(extent, v.maxCoeff());
  EXPECT_NEAR(extent, 0.02, 1e-6);  // btScalar may be float
}

TEST(HullCache, PruneForgetsShapesNotUsedSinceTheLastPrune) {
  const auto a = tetShape(0.01), b = tetShape(0.02);
  HullCache cache;
  std::vector<Primitive> out;
  flattenShape(*a, Eigen::Isometry3d::Identity(), out, &cache);
  flattenShape(*b, Eigen::Isometry3d::Identity(), out, &cache);
  EXPECT_EQ(cache.size(), 2u);
  cache.prune();  // both were used: both kept
  EXPECT_EQ(cache.size(), 2u);
  flattenShape(*a, Eigen::Isometry3d::Identity(), out, &cache);
  cache.prune();  // b was not used since the last prune
  EXPECT_EQ(cache.size(), 1u);
  cache.prune();
  EXPECT_EQ(cache.size(), 0u);
}

// Two tetrahedra sharing a face, as a shard's compound of one hull per tet: five corners, so
// five probes, the three shared ones on the first part only.
TEST(FlattenShape, ACornerSharedByTwoPartsOfACompoundIsOneProbe) {
  auto first = tetShape(0.01);
  auto second = std::make_unique<btConvexHullShape>();
  for (const auto& q : {btVector3(0, 0, 0), btVector3(btScalar(0.01), 0, 0), btVector3(0, btScalar(0.01), 0),
                        btVector3(0, 0, btScalar(-0.01))})
    second->addPoint(q);
  btCompoundShape compound;
  compound.addChildShape(btTransform::getIdentity(), first.get());
  compound.addChildShape(btTransform::getIdentity(), second.get());
  std::vector<Primitive> prims;
  flattenShape(compound, Eigen::Isometry3d::Identity(), prims);
  ASSERT_EQ(prims.size(), 2u);
  ASSERT_EQ(prims[0].probes.size(), 4u);
  ASSERT_EQ(prims[1].probes.size(), 4u);
  int repeats0 = 0, repeats1 = 0;
  for (std::uint8_t r : prims[0].probeRepeats) repeats0 += r;
  for (std::size_t i = 0; i < prims[1].probes.size(); ++i) {
    repeats1 += prims[1].probeRepeats[i];
    // A repeat is exactly a corner of the first part.
    const bool shared = std::find(prims[0].probes.begin(), prims[0].probes.end(), prims[1].probes[i]) != prims[0].probes.end();
    EXPECT_EQ(prims[1].probeRepeats[i] != 0, shared) << i;
  }
  EXPECT_EQ(repeats0, 0);
  EXPECT_EQ(repeats1, 3);
  // A single shape has no repeats to mark.
  std::vector<Primitive> one;
  flattenShape(*first, Eigen::Isometry3d::Identity(), one);
  EXPECT_TRUE(one[0].probeRepeats.empty());
}

}  // namespace
}  // namespace bf::bullet
