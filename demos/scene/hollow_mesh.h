#pragma once
/// \file hollow_mesh.h
/// Tetrahedral meshes from a closed triangle surface (an OFF file, such as the Stanford bunny
/// in Debian's libcgal-demo package): the solid is remeshed by gmsh at a given element size,
/// and optionally hollowed into a shell of a given wall thickness. Made on first use and cached
/// (mesh_cache.h).

#include <cstdint>
#include <string>
#include <vector>

#include "bullet_fracture/tet_mesh.h"
#include "bullet_fracture/types.h"

namespace bf::scene {

/// A triangle surface: vertex positions (metres, 3 x n) and triangles (vertex indices).
struct TriSurface {
  Points vertices;             ///< positions, metres (3 x nVertices)
  std::vector<Tri> triangles;  ///< corner vertex indices, 0-based
};

/// Reads an ASCII OFF file ("OFF", then "nv nf ne", nv lines "x y z", nf lines "k i1 .. ik";
/// `#` starts a comment; polygons are fan-triangulated). Throws bf::Error naming the file and
/// line for a missing file, a bad header, a non-finite coordinate or an index out of range.
TriSurface readOff(const std::string& path);

/// Checks that `s` is a closed, consistently oriented 2-manifold: at least 4 triangles, no
/// degenerate triangle (repeated corner), every edge shared by exactly two triangles which use
/// it in opposite directions. Throws bf::Error naming `source` and the first bad edge
/// (1-based vertex numbers).
void checkClosedSurface(const TriSurface& s, const std::string& source);

/// Area of the surface, m^2.
double surfaceArea(const TriSurface& s);

/// Signed volume enclosed by the surface, m^3 (positive when the triangles are wound
/// counter-clockwise seen from outside).
double enclosedVolume(const TriSurface& s);

/// The shell of a solid tet mesh: the tets whose centroid lies closer than `thickness`
/// (metres, finite, > 0) to the mesh's boundary, then only the largest face-connected group of
/// them (ties: the one holding the lowest tet index), unused nodes dropped and the rest
/// renumbered in their original order. The inner wall is as ragged as the elements are large;
/// the outer surface is the solid's. Throws bf::Error naming `source` if the thickness is not a
/// finite positive length or no tet is kept.
TetMesh hollowMesh(const TetMesh& solid, double thickness, const std::string& source);

/// The prefix of a surface in CGAL's data archive: "cgal:meshes/bunny00.off" is
/// `data/meshes/bunny00.off` inside cgalDataArchive().
inline constexpr const char* kCgalPrefix = "cgal:";

/// Where Debian's libcgal-demo package puts CGAL's example data (a .tar.gz holding the closed
/// bunny surface data/meshes/bunny00.off).
std::string cgalDataArchive();

/// True if `name` is a well-formed CGAL data name: kCgalPrefix, then a relative path of
/// letters, digits, `_`, `-`, `.` and `/`, without `..`, ending in `.off`.
bool isCgalSurfaceName(const std::string& name);

/// The OFF file a surface name stands for: a `cgal:` name is extracted from cgalDataArchive()
/// (with `tar`) into `<cacheDir>/surfaces/` on first use (atomically) and that copy's path
/// returned; any other name is returned as it is. Throws bf::Error naming the surface and
/// saying to install libcgal-demo if the archive is absent, or naming the member if the
/// archive lacks it.
std::string surfaceFile(const std::string& name, const std::string& cacheDir);

/// The closed surface `surfacePath` (OFF, or a `cgal:` name, see surfaceFile()) scaled by
/// `scale` about the origin, meshed solid by gmsh with maximum element size `size` metres
/// (the surface is remeshed: ClassifySurfaces, CreateGeometry, one volume), then hollowed to a
/// wall of `thickness` metres (hollowMesh()) unless `thickness` is 0. Cached in `cacheDir`
/// (cachedMesh()) under a key covering the surface's bytes, scale, size, thickness, gmsh's
/// version and this algorithm's version; `made` (if given) says whether it was made. The
/// surface is checked (checkClosedSurface()) before gmsh runs. Throws bf::Error naming the
/// surface file.
TetMesh cachedSurfaceMesh(const std::string& surfacePath, double size, double thickness,
                          double scale, const std::string& cacheDir, bool* made = nullptr);

/// Writes `mesh` as a Gmsh MSH 2.2 ASCII file (nodes with 17 significant digits, tets as
/// element type 4), readable by io::readGmsh. Throws bf::Error naming the file.
void writeGmsh22(const std::string& path, const TetMesh& mesh);

}  // namespace bf::scene
