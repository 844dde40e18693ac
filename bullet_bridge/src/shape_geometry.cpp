#include "shape_geometry.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>

#include <BulletCollision/CollisionShapes/btBoxShape.h>
#include <BulletCollision/CollisionShapes/btCapsuleShape.h>
#include <BulletCollision/CollisionShapes/btCompoundShape.h>
#include <BulletCollision/CollisionShapes/btConcaveShape.h>
#include <BulletCollision/CollisionShapes/btConeShape.h>
#include <BulletCollision/CollisionShapes/btConvexHullShape.h>
#include <BulletCollision/CollisionShapes/btCylinderShape.h>
#include <BulletCollision/CollisionShapes/btPolyhedralConvexShape.h>
#include <BulletCollision/CollisionShapes/btSphereShape.h>
#include <BulletCollision/CollisionShapes/btStaticPlaneShape.h>

#include "bullet_math.h"

BF_BULLET_BEGIN

namespace geo = bf::geometry;

namespace {

// Rotation taking the primitive's Y axis to body axis `up` (0, 1, 2).
Eigen::Matrix3d axisFrame(int up) {
  Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
  if (up == 0) r << 0, 1, 0, -1, 0, 0, 0, 0, 1;  // columns: images of x, y, z; y -> x
  if (up == 2) r << 1, 0, 0, 0, 0, -1, 0, 1, 0;  // y -> z
  return r;
}

void push(std::vector<Primitive>& out, Primitive p, const Eigen::Isometry3d& toBody,
          int up = 1) {
  Eigen::Isometry3d axis = Eigen::Isometry3d::Identity();
  axis.linear() = axisFrame(up);
  p.toBody = toBody * axis;
  p.fromBody = p.toBody.inverse();
  p.probes = cornerProbes(p);
  out.push_back(std::move(p));
}

std::shared_ptr<const geo::ConvexPolytope> hullOf(const std::vector<bf::Vec3>& points) {
  return std::make_shared<const geo::ConvexPolytope>(geo::convexHull(points));
}

}  // namespace

static_assert(sizeof(bf::Vec3) == 3 * sizeof(double), "HullCache compares points as bytes");

std::shared_ptr<const geo::ConvexPolytope> HullCache::hull(const btCollisionShape* shape,
                                                           const std::vector<bf::Vec3>& points) {
  Entry& e = entries_[shape];
  e.used = true;
  const bool same = e.hull != nullptr && e.points.size() == points.size() &&
                    (points.empty() || std::memcmp(e.points.data(), points.data(), points.size() * sizeof(bf::Vec3)) == 0);
  if (!same) {
    e.points = points;
    e.hull = hullOf(points);
  }
  return e.hull;
}

void HullCache::prune() {
  for (auto it = entries_.begin(); it != entries_.end();) {
    if (it->second.used) {
      it->second.used = false;
      ++it;
    } else {
      it = entries_.erase(it);
    }
  }
}

namespace {

void flattenInto(const btCollisionShape& shape, const Eigen::Isometry3d& toBody,
                 std::vector<Primitive>& out, HullCache* cache) {
  Primitive p;
  const btVector3 scale = shape.getLocalScaling();
  switch (shape.getShapeType()) {
    case SPHERE_SHAPE_PROXYTYPE:
      p.kind = Primitive::Kind::Sphere;
      p.size.x() = static_cast<const btSphereShape&>(shape).getRadius();
      push(out, p, toBody);
      return;
    case BOX_SHAPE_PROXYTYPE:
      p.kind = Primitive::Kind::Box;
      p.size = toEigen(static_cast<const btBoxShape&>(shape).getHalfExtentsWithMargin());
      push(out, p, toBody);
      return;
    case CAPSULE_SHAPE_PROXYTYPE: {
      const auto& c = static_cast<const btCapsuleShape&>(shape);
      p.kind = Primitive::Kind::Capsule;
      p.size = bf::Vec3(c.getRadius(), c.getHalfHeight(), 0.0);
      push(out, p, toBody, c.getUpAxis());
      return;
    }
    case CYLINDER_SHAPE_PROXYTYPE: {
      const auto& c = static_cast<const btCylinderShape&>(shape);
      const int up = c.getUpAxis();
      p.kind = Primitive::Kind::Cylinder;
      p.size = bf::Vec3(c.getRadius(), c.getHalfExtentsWithMargin()[up], 0.0);
      push(out, p, toBody, up);
      return;
    }
    case CONE_SHAPE_PROXYTYPE: {
      const auto& c = static_cast<const btConeShape&>(shape);
      p.kind = Primitive::Kind::Cone;
      p.size = bf::Vec3(c.getRadius(), c.getHeight(), 0.0);
      push(out, p, toBody, c.getConeUpIndex());
      return;
    }
    case STATIC_PLANE_PROXYTYPE: {
      const auto& s = static_cast<const btStaticPlaneShape&>(shape);
      p.kind = Primitive::Kind::Plane;
      p.size = toEigen(s.getPlaneNormal());
      p.constant = s.getPlaneConstant();
      push(out, p, toBody);
      return;
    }
    case COMPOUND_SHAPE_PROXYTYPE: {
      const auto& c = static_cast<const btCompoundShape&>(shape);
      for (int i = 0; i < c.getNumChildShapes(); ++i)
        flattenInto(*c.getChildShape(i), toBody * toEigen(c.getChildTransform(i)), out, cache);
      return;
    }
    default:
      break;
  }
  if (shape.isConcave()) {
    p.kind = Primitive::Kind::TriangleMesh;
    p.mesh = static_cast<const btConcaveShape*>(&shape);
    p.meshScale = toEigen(scale);
    push(out, p, toBody);
    return;
  }
  if (!shape.isConvex()) return;  // nothing else can be touched (soft bodies, empty shapes)
  std::vector<bf::Vec3> points;
  if (shape.getShapeType() == CONVEX_HULL_SHAPE_PROXYTYPE) {
    const auto& h = static_cast<const btConvexHullShape&>(shape);
    for (int i = 0; i < h.getNumPoints(); ++i)
      points.push_back(toEigen(h.getUnscaledPoints()[i] * scale));
  } else if (shape.isPolyhedral()) {
    const auto& h = static_cast<const btPolyhedralConvexShape&>(shape);
    for (int i = 0; i < h.getNumVertices(); ++i) {
      btVector3 v;
      h.getVertex(i, v);
      points.push_back(toEigen(v));
    }
  } else {
    // Support points of a general convex shape (margin included) in a fixed set of directions.
    const auto& c = static_cast<const btConvexShape&>(shape);
    for (int i = 0; i < 62; ++i) {
      // Directions from a golden-angle spiral: deterministic and well spread.
      const double z = 1.0 - (2.0 * i + 1.0) / 62.0, r = std::sqrt(1.0 - z * z);
      const double a = 2.399963229728653 * i;
      const btVector3 d(btScalar(r * std::cos(a)), btScalar(r * std::sin(a)), btScalar(z));
      points.push_back(toEigen(c.localGetSupportingVertex(d)));
    }
  }
  p.kind = Primitive::Kind::Polytope;
  p.polytope = cache != nullptr ? cache->hull(&shape, points) : hullOf(points);
  push(out, p, toBody);
}

}  // namespace

void flattenShape(const btCollisionShape& shape, const Eigen::Isometry3d& toBody,
                  std::vector<Primitive>& out, HullCache* cache) {
  const std::size_t first = out.size();
  flattenInto(shape, toBody, out, cache);
  // The parts of a compound share corners (a shard's tetrahedra, one hull each, meet at their
  // nodes): each corner is one probe, on the first part that has it, not one per part.
  std::vector<std::pair<std::array<double, 3>, std::size_t>> seen;  // body-frame corner, order
  std::size_t count = 0;
  for (std::size_t k = first; k < out.size(); ++k) count += out[k].probes.size();
  if (out.size() - first < 2 || count == 0) return;
  seen.reserve(count);
  for (std::size_t k = first; k < out.size(); ++k) {
    Primitive& prim = out[k];
    prim.probeRepeats.assign(prim.probes.size(), 0);
    for (std::size_t i = 0; i < prim.probes.size(); ++i) {
      const bf::Vec3 b = prim.toBody * prim.probes[i];
      seen.push_back({{b.x(), b.y(), b.z()}, seen.size()});
    }
  }
  // Sorted by position, then by order: the first of equal corners is the one kept.
  std::sort(seen.begin(), seen.end());
  std::vector<std::uint8_t> repeat(seen.size(), 0);
  for (std::size_t i = 1; i < seen.size(); ++i)
    if (seen[i].first == seen[i - 1].first) repeat[seen[i].second] = 1;
  std::size_t at = 0;
  for (std::size_t k = first; k < out.size(); ++k)
    for (std::size_t i = 0; i < out[k].probes.size(); ++i) out[k].probeRepeats[i] = repeat[at++];
}

std::vector<bf::Vec3> cornerProbes(const Primitive& prim) {
  std::vector<bf::Vec3> out;
  switch (prim.kind) {
    case Primitive::Kind::Box:
      for (int i = 0; i < 8; ++i)
        out.emplace_back((i & 1 ? 1 : -1) * prim.size.x(), (i & 2 ? 1 : -1) * prim.size.y(),
                         (i & 4 ? 1 : -1) * prim.size.z());
      break;
    case Primitive::Kind::Polytope: out = prim.polytope->vertices; break;
    case Primitive::Kind::Cylinder:
    case Primitive::Kind::Cone:
      for (int i = 0; i < 8; ++i) {
        const double a = 0.7853981633974483 * i;
        const bf::Vec3 rim(prim.size.x() * std::cos(a), 0.0, prim.size.x() * std::sin(a));
        const double h = prim.kind == Primitive::Kind::Cylinder ? prim.size.y() : 0.5 * prim.size.y();
        out.push_back(rim - bf::Vec3(0.0, h, 0.0));
        if (prim.kind == Primitive::Kind::Cylinder) out.push_back(rim + bf::Vec3(0.0, h, 0.0));
      }
      if (prim.kind == Primitive::Kind::Cone) out.emplace_back(0.0, 0.5 * prim.size.y(), 0.0);
      break;
    default: break;
  }
  return out;
}

bf::Vec3 support(const Primitive& prim, const bf::Vec3& d) {
  const double len = d.norm();
  const bf::Vec3 u = len > 0.0 ? bf::Vec3(d / len) : bf::Vec3::UnitY();
  const double sy = d.y() >= 0.0 ? 1.0 : -1.0;
  const double radial = std::hypot(d.x(), d.z());
  const bf::Vec3 rim = radial > 0.0 ? bf::Vec3(d.x() / radial, 0.0, d.z() / radial) : bf::Vec3::UnitX();
  switch (prim.kind) {
    case Primitive::Kind::Sphere: return prim.size.x() * u;
    case Primitive::Kind::Box:
      return bf::Vec3(d.x() >= 0 ? prim.size.x() : -prim.size.x(), d.y() >= 0 ? prim.size.y() : -prim.size.y(),
                      d.z() >= 0 ? prim.size.z() : -prim.size.z());
    case Primitive::Kind::Capsule: return bf::Vec3(0.0, sy * prim.size.y(), 0.0) + prim.size.x() * u;
    case Primitive::Kind::Cylinder: return prim.size.x() * rim + bf::Vec3(0.0, sy * prim.size.y(), 0.0);
    case Primitive::Kind::Cone: {
      const bf::Vec3 apex(0.0, 0.5 * prim.size.y(), 0.0);
      const bf::Vec3 base = prim.size.x() * rim - apex;
      return apex.dot(d) >= base.dot(d) ? apex : base;
    }
    case Primitive::Kind::Polytope: {
      const std::vector<bf::Vec3>& v = prim.polytope->vertices;
      std::size_t best = 0;
      for (std::size_t i = 1; i < v.size(); ++i)
        if (v[i].dot(d) > v[best].dot(d)) best = i;
      return v[best];
    }
    case Primitive::Kind::Plane:
    case Primitive::Kind::TriangleMesh: break;
  }
  return bf::Vec3::Zero();
}

geo::SignedDistance primitiveDistance(const Primitive& prim, const bf::Vec3& p) {
  switch (prim.kind) {
    case Primitive::Kind::Sphere: return geo::sphereDistance(p, prim.size.x());
    case Primitive::Kind::Box: return geo::boxDistance(p, prim.size);
    case Primitive::Kind::Capsule: return geo::capsuleDistance(p, prim.size.x(), prim.size.y());
    case Primitive::Kind::Cylinder: return geo::cylinderDistance(p, prim.size.x(), prim.size.y());
    case Primitive::Kind::Cone: return geo::coneDistance(p, prim.size.x(), prim.size.y());
    case Primitive::Kind::Polytope: return geo::polytopeDistance(p, *prim.polytope);
    case Primitive::Kind::Plane: return geo::planeDistance(p, prim.size, prim.constant);
    case Primitive::Kind::TriangleMesh: break;
  }
  return {std::numeric_limits<double>::infinity(), bf::Vec3::UnitY()};
}

BF_BULLET_END
