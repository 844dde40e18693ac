#pragma once
/// \file tessellate.h
/// Turns the snapshot's shapes into triangle lists with normals, in world space: what the
/// renderer hands to OpenGL.

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "render/snapshot.h"

namespace bf::render {

/// Independent triangles: vertex 3t, 3t+1, 3t+2 make triangle t. Each vertex has its own
/// normal (equal across a triangle for flat shading, the surface normal for round shapes).
struct TriangleList {
  std::vector<Eigen::Vector3f> positions;  ///< world, metres (3 per triangle)
  std::vector<Eigen::Vector3f> normals;    ///< unit normals, one per vertex
  std::vector<std::uint8_t> crack;         ///< per triangle: 1 = crack face, 0 = not

  /// Number of triangles.
  std::size_t size() const { return crack.size(); }
};

/// Segments around a round shape's circumference; half as many from pole to pole on spheres
/// and capsule caps.
inline constexpr int kRoundSegments = 32;

/// Appends a surface mesh with one normal per triangle (from its winding; zero-area
/// triangles get the zero normal and come out unlit) and its crack flags.
void appendSurface(const SurfaceMesh& m, TriangleList& out);

/// Appends a rigid shape placed in the world by its rotation and position. Spheres,
/// capsules and cylinders are tessellated with kRoundSegments segments and smooth normals;
/// boxes and meshes are flat-shaded. Crack flags are 0.
void appendRigid(const RigidShape& r, TriangleList& out);

}  // namespace bf::render
