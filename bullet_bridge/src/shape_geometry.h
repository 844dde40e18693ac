#pragma once
// Bullet collision shapes as exact primitives for the node-versus-rigid contact: every shape
// of a (possibly compound) btCollisionShape becomes one Primitive in the rigid body's frame.

#include <cstdint>
#include <map>
#include <memory>
#include <vector>

#include <Eigen/Geometry>

#include "bullet_fracture/bullet/precision.h"
#include "bullet_fracture/geometry/convex_polytope.h"
#include "bullet_fracture/geometry/signed_distance.h"
#include "bullet_fracture/types.h"

class btCollisionShape;
class btConcaveShape;

BF_BULLET_BEGIN

struct Primitive {
  enum class Kind { Sphere, Box, Capsule, Cylinder, Cone, Polytope, Plane, TriangleMesh };
  Kind kind = Kind::Sphere;
  // Primitive frame (Y the axis of capsules, cylinders, cones) to the body frame, and back.
  Eigen::Isometry3d toBody = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d fromBody = Eigen::Isometry3d::Identity();
  bf::Vec3 size{0, 0, 0};  // sphere (r), box (half extents), capsule/cylinder (r, half height), cone (r, height), plane (normal)
  double constant = 0.0;   // plane constant
  std::shared_ptr<const bf::geometry::ConvexPolytope> polytope;  // Polytope
  const btConcaveShape* mesh = nullptr;                          // TriangleMesh
  bf::Vec3 meshScale{1, 1, 1};
  std::vector<bf::Vec3> probes;  // cornerProbes(), filled by flattenShape()
  // Per probe, 1 where an earlier primitive of the same shape has the same corner (the parts
  // of a compound sharing a vertex): that corner is tested once, on the first. Empty: none.
  std::vector<std::uint8_t> probeRepeats;
};

// The hulls flattenShape has built, kept from one Bullet substep to the next: a shard's
// btConvexHullShape is flattened every substep it touches a fracture body, and its hull is
// the same as long as its points are. Each entry holds the points it was built from and is
// reused only for the same points bit for bit, so a changed shape (or a new shape at a freed
// address) gets its own hull: what flattenShape returns does not depend on the cache.
class HullCache {
 public:
  // The hull of `points` (the convex shape `shape`'s, its frame).
  std::shared_ptr<const bf::geometry::ConvexPolytope> hull(const btCollisionShape* shape,
                                                           const std::vector<bf::Vec3>& points);
  // Forgets the entries not used since the last call (shapes gone or out of reach).
  void prune();
  std::size_t size() const { return entries_.size(); }

 private:
  struct Entry {
    std::vector<bf::Vec3> points;
    std::shared_ptr<const bf::geometry::ConvexPolytope> hull;
    bool used = false;
  };
  std::map<const btCollisionShape*, Entry> entries_;  // lookup only, never iterated for arithmetic
};

// Appends the primitives of `shape` placed by `toBody`. Convex shapes without an exact form
// (multi-sphere, user convex shapes) become the hull of their support points in 62 directions.
// A corner shared by several of the shape's primitives is marked as a repeat on all but the
// first (Primitive::probeRepeats).
// Hulls come from `cache` when given (the same result, built once per shape).
void flattenShape(const btCollisionShape& shape, const Eigen::Isometry3d& toBody,
                  std::vector<Primitive>& out, HullCache* cache = nullptr);

// Whether support() is defined (bounded convex primitives: not planes or meshes).
inline bool hasSupport(const Primitive& prim) {
  return prim.kind != Primitive::Kind::Plane && prim.kind != Primitive::Kind::TriangleMesh;
}
// Corner points of a primitive with flat parts (box, polytope corners; cylinder and cone rims
// at 8 angles, cone apex), primitive frame; empty for smooth ones (sphere, capsule), whose
// deepest point under a face is support(). A flat side lying on a face then presses at all its
// corners, not at one of them.
std::vector<bf::Vec3> cornerProbes(const Primitive& prim);
// The primitive's point farthest along `d` (primitive frame, need not be unit), exact.
bf::Vec3 support(const Primitive& prim, const bf::Vec3& d);

// Signed distance of a point given in the primitive's frame (not for TriangleMesh).
bf::geometry::SignedDistance primitiveDistance(const Primitive& prim, const bf::Vec3& p);

BF_BULLET_END
