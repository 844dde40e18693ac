#pragma once
/// \file tet_mesh.h
/// A tetrahedral mesh as read from a file or made by a mesher: node positions and tet
/// connectivity, before it becomes a body. Checking, orientation, statistics, boundary.

#include <string>
#include <vector>

#include "bullet_fracture/types.h"

namespace bf {

/// Node positions and tetrahedra. Indices are 0-based into the columns of `nodes`.
struct TetMesh {
  Points nodes;                  ///< node positions, metres (3 x nNodes)
  std::vector<Tet> tets;         ///< corner node indices (nTets)
  std::vector<int> physicalTag;  ///< per-tet physical group from the file, 0 if none (nTets or empty)

  /// Number of nodes.
  int nodeCount() const { return static_cast<int>(nodes.cols()); }
  /// Number of tetrahedra.
  int tetCount() const { return static_cast<int>(tets.size()); }
};

/// What prepareMesh() did and found.
struct MeshCheck {
  int reoriented = 0;  ///< negatively oriented tets whose corners were swapped to fix them
};

/// Volume of a tet relative to the regular tet with the same mean edge length, below which it
/// counts as degenerate (a flat or zero-volume tet): prepareMesh()'s default.
inline constexpr double kDefaultDegenerateRelativeVolume = 1e-6;

/// Checks a mesh and orients it in place: every coordinate finite, every index in range, no
/// repeated corner, no degenerate tet (relative volume below `degenerateRelativeVolume`), at
/// least one tet; negatively oriented tets are reoriented (corners 2 and 3 swapped) and counted.
/// Throws bf::Error naming `source` and the node or element (1-based, as files number them).
MeshCheck prepareMesh(TetMesh& mesh, const std::string& source,
                      double degenerateRelativeVolume = kDefaultDegenerateRelativeVolume);

/// Boundary triangles: faces of exactly one tet, wound counter-clockwise seen from outside
/// (normal pointing out of the tet), sorted so the order depends only on the connectivity.
std::vector<Tri> boundaryFaces(const std::vector<Tet>& tets);

/// A boundary triangle with the tet it belongs to.
struct BoundaryFace {
  Tri tri;                 ///< corners, outward winding
  std::int32_t element;    ///< owning tet
  std::int32_t slot;       ///< corner of that tet the face is opposite to (0..3)
};

/// boundaryFaces() with the owner of each face, in the same order.
std::vector<BoundaryFace> boundaryFacesOwned(const std::vector<Tet>& tets);

/// Summary numbers of a mesh (what `fracture-sim info` prints).
struct MeshStats {
  int nodes = 0;              ///< node count
  int tets = 0;               ///< tet count
  double volume = 0.0;        ///< total volume, m^3
  int surfaceTriangles = 0;   ///< boundary triangle count
  double minQuality = 0.0;    ///< smallest kernels::tetQuality over all tets, in (0, 1]
};

/// Statistics of a mesh (positive orientation assumed, as after prepareMesh()).
MeshStats meshStats(const TetMesh& mesh);

/// Structured box mesh centred at the origin: size (metres) split into cells along x, y, z
/// (each >= 1), every cell cut into six tetrahedra around its main diagonal (Kuhn
/// subdivision), so neighbouring cells match and all tets are positively oriented.
/// Throws bf::Error for a non-positive size or cell count.
TetMesh makeBoxMesh(const Vec3& size, const std::array<int, 3>& cells);

}  // namespace bf
