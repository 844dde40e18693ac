#pragma once
/// \file snapshot.h
/// What the off-screen renderer draws: a renderer-neutral description of one frame, filled by
/// whoever owns the simulation (the runner). World space, metres; no Bullet, no FEM types.

#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace bf::render {

/// A triangle mesh in world coordinates: a FEM body's boundary or a rigid shard's surface.
/// Drawn with flat shading (one normal per triangle) so facets and crack planes stay visible.
struct SurfaceMesh {
  std::vector<Eigen::Vector3d> positions;      ///< vertex positions, world, metres
  std::vector<std::array<int, 3>> triangles;   ///< 0-based indices into positions
  /// Per triangle: 1 = a crack face (drawn in the crack colour), 0 = original surface. Empty
  /// means every triangle is original surface; otherwise one entry per triangle.
  std::vector<std::uint8_t> crack;
};

/// A rigid body's shape in its own frame, placed in the world by a rotation and a translation.
/// Convex hulls and triangle meshes both arrive as triangles (kind Mesh): the filler
/// triangulates a hull once, so the renderer needs no geometry library.
struct RigidShape {
  /// The shapes, as Bullet's: round ones are tessellated by the renderer.
  enum class Kind {
    Sphere,    ///< radius
    Box,       ///< halfExtents
    Capsule,   ///< radius, halfHeight: cylinder of length 2 halfHeight along local y, round caps
    Cylinder,  ///< radius, halfHeight: along local y, flat caps
    Mesh,      ///< vertices, triangles (a convex hull's faces or a static triangle mesh)
  };
  Kind kind = Kind::Sphere;                    ///< which of the fields below apply
  double radius = 0.0;                         ///< Sphere, Capsule, Cylinder: metres
  double halfHeight = 0.0;                     ///< Capsule, Cylinder: metres
  Eigen::Vector3d halfExtents{0.0, 0.0, 0.0};  ///< Box: half edge lengths, metres
  std::vector<Eigen::Vector3d> vertices;       ///< Mesh: local frame, metres
  std::vector<std::array<int, 3>> triangles;   ///< Mesh: 0-based indices into vertices
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();  ///< local-to-world rotation
  Eigen::Vector3d position{0.0, 0.0, 0.0};     ///< world position of the local origin, metres
  /// Whether the automatic framing (autoCamera) includes it: false for a large static
  /// triangle mesh standing in for the ground, which would otherwise fill the view.
  bool framed = true;
};

/// The ground half-space {x : normal . x >= height}, drawn as a checkerboard around the view.
struct GroundPlane {
  bool enabled = false;                        ///< false: no ground is drawn
  Eigen::Vector3d normal{0.0, 1.0, 0.0};       ///< unit normal pointing up, out of the ground
  double height = 0.0;                         ///< plane offset along normal, metres
};

/// One frame's worth of geometry.
struct Snapshot {
  std::vector<SurfaceMesh> meshes;             ///< FEM boundaries and shard surfaces
  std::vector<RigidShape> rigidBodies;         ///< the scene's rigid bodies (third colour)
  GroundPlane ground;                          ///< the ground plane
  double time = 0.0;                           ///< simulated time of the frame, seconds
};

/// Axis-aligned bounds of everything but the ground, metres. `empty` when there is nothing.
struct Bounds {
  Eigen::Vector3d min{0.0, 0.0, 0.0};          ///< smallest corner
  Eigen::Vector3d max{0.0, 0.0, 0.0};          ///< largest corner
  bool empty = true;                           ///< no point was added
  /// Grows the box to contain `p`.
  void add(const Eigen::Vector3d& p);
};

/// Bounds of the meshes' vertices (those used by a triangle) and the framed rigid bodies'
/// shapes (round shapes by their bounding boxes, rotated: conservative). The ground is left out.
Bounds snapshotBounds(const Snapshot& s);

}  // namespace bf::render
