#pragma once
/// \file overlap.h
/// Exact overlap of convex cells (method.md section 6): the intersection polyhedron of a
/// tetrahedron with another tetrahedron, a half-space, a box or a convex polytope, by clipping
/// the tetrahedron with the other cell's face planes (Sutherland–Hodgman on a polyhedron held
/// in fixed-capacity arrays on the stack; no heap allocation). From the polyhedron: its volume,
/// its centroid, and the gradient of the volume with respect to translating the FIRST cell
/// (the tetrahedron), which is the sum over the polyhedron's faces lying on the first cell's
/// boundary of (area * that cell's outward unit normal). A penalty force -k * volume along the
/// gradient's direction (or -k * gradient) pushes the first cell out of the second; the
/// second gets the opposite force; both act at the centroid (see distributeForce()).
///
/// Units: corners and centroids in metres, volume m^3, gradient m^2. Tetrahedra are 3x4
/// matrices, one corner per column, of either orientation; a degenerate (zero-volume) tet
/// overlaps nothing. Every function works in whatever frame its inputs share: give the tet in
/// the box's or polytope's local frame for those. Cells that only touch have volume 0. The
/// polyhedron is computed relative to the tet's first corner, so the round-off follows the
/// cells' size, not their distance from the origin.

#include <array>

#include "bullet_fracture/geometry/convex_polytope.h"
#include "bullet_fracture/types.h"

namespace bf::geometry {

/// Volume, centroid and volume gradient of the overlap of two convex cells.
struct Overlap {
  double volume = 0.0;           ///< m^3 (0 if the cells do not overlap)
  Vec3 centroid{0.0, 0.0, 0.0};  ///< centroid of the overlap, metres (0 if empty)
  Vec3 gradient{0.0, 0.0, 0.0};  ///< d(volume)/d(translation of the first cell), m^2
};

/// Area vectors (m^2) of the overlap polyhedron's faces by the tet face they lie on, for
/// tetTetOverlap(): first[k] is the sum of (area * outward unit normal) of the polyhedron's
/// faces on the first tet's face opposite its corner k, second[k] the same for the second
/// tet. Zero where no face lies there. Since the polyhedron is closed, the eight vectors sum
/// to zero, and the sum of first[k] is Overlap::gradient. Telling which of these faces lie on
/// a body's boundary gives the contact normal between two tessellated bodies.
struct TetPairFaceAreas {
  std::array<Vec3, 4> first{Vec3::Zero(), Vec3::Zero(), Vec3::Zero(), Vec3::Zero()};   ///< m^2
  std::array<Vec3, 4> second{Vec3::Zero(), Vec3::Zero(), Vec3::Zero(), Vec3::Zero()};  ///< m^2
};

/// Most faces the overlap polyhedron of tetPolytopeOverlap() may have: 4 from the tet plus one
/// per polytope face that actually cuts it. More throws bf::Error.
inline constexpr int kMaxPolytopeOverlapFaces = 128;

/// Overlap of tetrahedron `first` (3x4, m) with tetrahedron `second` (3x4, m). Symmetric up to
/// round-off: the volume and centroid of (a, b) equal those of (b, a), and the gradients are
/// opposite.
Overlap tetTetOverlap(const Mat34& first, const Mat34& second);
/// tetTetOverlap(first, second), also writing the area vector of every tet face the overlap
/// touches into `*faces` (all zero if the tets do not overlap; nullptr: not wanted).
Overlap tetTetOverlap(const Mat34& first, const Mat34& second, TetPairFaceAreas* faces);

/// Overlap of a tetrahedron (3x4, m) with the half-space {x : normal . x <= offset}. `normal`
/// must be a non-zero vector (it is normalised; `offset` is in metres times |normal|).
Overlap tetHalfspaceOverlap(const Mat34& tet, const Vec3& normal, double offset);

/// Overlap of a tetrahedron (3x4, m, in the box's frame) with the box [-halfExtents,
/// +halfExtents] (m, all > 0).
Overlap tetBoxOverlap(const Mat34& tet, const Vec3& halfExtents);

/// Overlap of a tetrahedron (3x4, m, in the polytope's frame) with a convex polytope; only its
/// planes are used (unit normals, see convex_polytope.h). Throws bf::Error if more than
/// kMaxPolytopeOverlapFaces - 4 of its faces cut the tet.
Overlap tetPolytopeOverlap(const Mat34& tet, const ConvexPolytope& polytope);

/// Barycentric coordinates of `point` (m) in a tetrahedron (3x4, m): weights w (summing to 1)
/// with sum_k w_k corner_k = point; negative outside the tet. A degenerate tet (|volume| at
/// most 1e-14 times its longest edge cubed) gives 1/4 each.
Eigen::Vector4d barycentricCoordinates(const Mat34& tet, const Vec3& point);

/// Distributes a force (N) applied at `point` (m) to the tet's corners by barycentric weights:
/// column k = w_k * force (3x4, N). The corner forces sum to `force` and have the same moment
/// about any point as `force` at `point` (sum_k w_k corner_k = point), so the momentum balance
/// of the body is kept; for a point inside the tet (an overlap centroid is) every weight is in
/// [0, 1]. (A degenerate tet spreads the force equally and keeps only its sum.)
Mat34 distributeForce(const Mat34& tet, const Vec3& point, const Vec3& force);

}  // namespace bf::geometry
