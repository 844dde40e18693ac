#pragma once
// FCL's dynamic AABB tree over the boundary tetrahedra of one fracture body: the broad phase
// between a body's surface and the rigid bodies near it. Only this file's .cpp includes FCL
// (one FCL translation unit costs ~9 s and 0.5 GB to compile).

#include <cstdint>
#include <memory>
#include <vector>

#include "bullet_fracture/bullet/precision.h"
#include "bullet_fracture/fem_body.h"

BF_BULLET_BEGIN

class TetBroadphase {
 public:
  TetBroadphase();
  ~TetBroadphase();
  TetBroadphase(const TetBroadphase&) = delete;
  TetBroadphase& operator=(const TetBroadphase&) = delete;

  // Brings the tree up to date with `body`: its boundary tets listed again when its surface
  // changed (the tree's leaves added or removed at the end of the list), then every leaf box
  // refitted to its tet's nodes, grown by `inflate` metres.
  void update(const bf::FemBody& body, double inflate);
  // Appends to `faces` the surface triangles (indices into body.surface()) of every boundary
  // tet whose box meets [lo, hi], and to `nodes` their corners; each sorted, unique.
  void queryFacesAndNodes(const bf::Vec3& lo, const bf::Vec3& hi, std::vector<std::int32_t>& faces,
                          std::vector<std::int32_t>& nodes);
  // Boundary tets in the tree.
  int leafCount() const;
  // Per element of the body at the last rebuild (nTets): bit k set where the face opposite
  // corner k is one of the body's surface triangles.
  const std::vector<std::uint8_t>& surfaceFaces() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

BF_BULLET_END
