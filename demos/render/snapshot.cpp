#include "render/snapshot.h"

namespace bf::render {

void Bounds::add(const Eigen::Vector3d& p) {
  if (empty) {
    min = max = p;
    empty = false;
    return;
  }
  min = min.cwiseMin(p);
  max = max.cwiseMax(p);
}

namespace {

// Local bounding box of a shape: half extents about its origin (meshes: their vertices).
void addShape(const RigidShape& r, Bounds& b) {
  Eigen::Vector3d h = Eigen::Vector3d::Zero();
  switch (r.kind) {
    case RigidShape::Kind::Sphere:
      h = Eigen::Vector3d::Constant(r.radius);
      break;
    case RigidShape::Kind::Box:
      h = r.halfExtents;
      break;
    case RigidShape::Kind::Capsule:
      h = Eigen::Vector3d(r.radius, r.halfHeight + r.radius, r.radius);
      break;
    case RigidShape::Kind::Cylinder:
      h = Eigen::Vector3d(r.radius, r.halfHeight, r.radius);
      break;
    case RigidShape::Kind::Mesh:
      for (const Eigen::Vector3d& v : r.vertices) b.add(r.rotation * v + r.position);
      return;
  }
  // The rotated box's world extent: |R| h per axis.
  const Eigen::Vector3d e = r.rotation.cwiseAbs() * h;
  b.add(r.position - e);
  b.add(r.position + e);
}

}  // namespace

Bounds snapshotBounds(const Snapshot& s) {
  Bounds b;
  for (const SurfaceMesh& m : s.meshes)
    for (const std::array<int, 3>& t : m.triangles)
      for (const int v : t) b.add(m.positions[static_cast<std::size_t>(v)]);
  for (const RigidShape& r : s.rigidBodies)
    if (r.framed) addShape(r, b);
  return b;
}

}  // namespace bf::render
