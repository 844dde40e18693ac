#pragma once
// FEM-FEM contact (method.md section 6): penalty forces from the overlap volume of tet pairs,
// between bodies and between the pieces of one fractured body. Internal to the library; the
// world owns one and calls it before every substep.

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "bullet_fracture/fem_body.h"
#include "bullet_fracture/geometry/aabb_tree.h"
#include "bullet_fracture/world_def.h"

namespace bf {
struct FemContactStats;
}

namespace bf::detail {

/// Finds the overlapping tet pairs with one AABB tree per body over its contact tets (tets
/// with a node on the boundary), and writes each body's contact forces for the coming substep.
/// The trees hold the tets' boxes inflated by a margin (a quarter of the body's mean smallest
/// tet altitude) and give a list of candidate pairs that is kept while no node has moved
/// farther than that margin along any axis since (a Verlet list): two tets whose current boxes
/// overlap then had overlapping inflated boxes, so no pair is missed. Each substep tests only
/// the candidates (a separating face plane, then clipping). The lists are remade when a node
/// has moved past the margin, when a body's topology or self-contact changed, and when the
/// body list changed; the trees are refitted then, and rebuilt only on topology changes.
/// Self-contact: within a piece only the two sides of a crack can meet, so the tets at cracks
/// are paired among themselves in a tree of their own; a body of several pieces also pairs the
/// tets outside its largest piece (the fragments, in a third tree) with each other and with
/// the largest piece's tets, each looked up in that tree. (A self query of one tree over every
/// contact tet met each pair of neighbouring tets of the slab only to drop it.)
///
/// The force of a pair (tet a of body A, tet b of body B) with overlap volume V:
///   n   = sum of the overlap's area vectors on a's faces that lie on A's boundary, minus
///         those on b's faces on B's boundary, leaving out faces where the two boundaries are
///         flush (the gradient of V under translating the whole body A; per-tet gradients
///         would include the faces shared inside a body, which cancel only in the sum over
///         pairs and bend each pair's direction); for an overlap that touches no boundary
///         (a pair just inside a contact patch) the sum of n over all overlaps of the two
///         bodies, which is exact for a flat patch;
///   f_n = k V + c v_n >= 0 on A along -n/|n|, with k = stiffness m (2/h)^2 / A_ref, A_ref
///         the smaller of the two tets' largest current face area (so dF/d(depth) <= stiffness
///         m (2/h)^2), c = 2 zeta sqrt(stiffness) (2/h) m and v_n the approach speed at the
///         centroid; m = s m_eff, m_eff the tets' reduced mass and s <= 1 the largest factor
///         that keeps, at every corner node, the sum over its pairs of 2 w m (w its barycentric
///         weight; a Gershgorin bound of the pairs' coupling) within budget = beta / stiffness
///         times the node's mass, beta = min(0.5, sqrt(stiffness) / (8 zeta)): many overlaps
///         on one node cannot add up past half its stability bound, nor their damping past
///         h c / m = 0.5;
///   f_t = min(mu f_n, m |v_t| / (4 h budget)) against the tangential relative velocity
///         there (the cap keeps the pairs on a node from reversing its sliding in a substep);
/// applied at the overlap's centroid, spread over each tet's corners by barycentric weights,
/// equal and opposite on B: linear and angular momentum are conserved exactly. h is the
/// longest substep seen so far (springs only soften as substeps change, never stiffen: a
/// stiffer spring on an existing overlap would make energy).
class FemContact {
 public:
  /// Writes the contact forces of the coming substep of length `h` (seconds) into every
  /// body's contact buffer (zeroing the previous ones) and adds to `stats`. With contact
  /// disabled, or nothing that could touch (one body that has not fractured), it only clears.
  /// The overlaps of a body pair's candidates are computed on up to `threads` threads (their
  /// forces then on one, in the candidates' order: the same bits on any thread count).
  void apply(const std::vector<std::unique_ptr<FemBody>>& bodies, const FemContactDef& def,
             double h, FemContactStats& stats, int threads = 1);
  /// Forgets every body's cached trees (the world's body list changed).
  void invalidate() {
    cache_.clear();
    listsValid_ = false;
  }

 private:
  struct BodyCache {
    const FemBody* body = nullptr;
    std::uint64_t revision = 0;
    bool built = false;
    std::vector<std::int32_t> tets;           // contact tets: a node on the boundary
    std::vector<std::uint8_t> nearCrack;      // per contact tet: it owns a crack face
    std::vector<std::uint8_t> boundaryFaces;  // per element: bit k = face opposite k on boundary
    std::vector<geometry::Aabb> boxes;        // per contact tet, current
    std::vector<std::array<Eigen::Vector4d, 4>> planes;  // per contact tet: face planes (n, c)
    geometry::AabbTree tree;
    // The contact tets at cracks (indices into tets) and their own tree, for a body of one
    // piece, whose self-contact is only across its cracks.
    std::vector<std::int32_t> crackLeaves;
    std::vector<geometry::Aabb> crackBoxes;
    geometry::AabbTree crackTree;
    bool crackBuilt = false;
    // Of a body of several pieces: the contact tets outside the piece with the most of them
    // (indices into tets) and their tree, which the other piece's tets are looked up in.
    std::vector<std::int32_t> smallLeaves;
    std::vector<geometry::Aabb> smallBoxes;
    geometry::AabbTree smallTree;
    std::int32_t largestPiece = 0;
    bool smallBuilt = false;
    double margin = 0.0;     // box inflation, metres (rest data: from the contact tets)
    Points anchor;           // node positions when the candidate lists were made
    std::vector<std::int32_t> active;   // contact tets in some candidate pair (ascending)
    std::vector<std::uint8_t> isActive;  // per contact tet: in `active`
  };
  // The candidate pairs of one body pair (first <= second; equal for self-contact), indices
  // into the two caches' tets.
  struct PairList {
    std::int32_t first = 0, second = 0;
    std::vector<geometry::LeafPair> pairs;
  };

  // One overlapping tet pair of the body pair being resolved.
  struct Hit {
    std::int32_t ea = 0, eb = 0;  // elements of the first and second body
    double volume = 0.0;          // overlap volume, m^3
    Vec3 centroid;                // overlap centroid, metres
    Vec3 normal;                  // boundary area vector (see above), m^2
    Vec3 gradient;                // d volume / d translation of ea, m^2
    double meff = 0.0;            // reduced mass of the two tets, kg (0: no force)
    double aRef = 0.0;            // smaller of the tets' largest face areas, m^2
    Eigen::Vector4d wa = Eigen::Vector4d::Zero();  // barycentric weights of the centroid in ea
    Eigen::Vector4d wb = Eigen::Vector4d::Zero();  // and in eb
  };

  void refresh(BodyCache& c, const FemBody& body);
  // Appends to `out` the self-contact candidates of body a (several pieces) between pieces,
  // other than those of two crack tets.
  void crossPiecePairs(const FemBody& a, BodyCache& ca, std::vector<geometry::LeafPair>& out, FemContactStats& stats);
  // Gives every body that may crack and touch itself room in its cache for all its elements.
  void reserveAhead(const std::vector<std::unique_ptr<FemBody>>& bodies);
  // Remakes every candidate list from the current positions.
  void remakeCandidates(const std::vector<std::unique_ptr<FemBody>>& bodies, FemContactStats& stats);
  // Whether some node of an awake body has moved past its body's margin since the lists were
  // made.
  bool movedPastMargin(const std::vector<std::unique_ptr<FemBody>>& bodies) const;
  // Computes the overlap of contact tets ia of a and ib of b (indices into their caches'
  // tets), appends it to `hits` if non-empty, and counts the pair in `tested`.
  static void gather(const FemBody& a, const BodyCache& ca, std::int32_t ia, const FemBody& b,
                     const BodyCache& cb, std::int32_t ib, std::vector<Hit>& hits, long& tested);
  // Turns the recorded overlaps between a and b into forces, then forgets them.
  void resolve(FemBody& a, FemBody& b, const FemContactDef& def, double h, FemContactStats& stats);

  std::vector<BodyCache> cache_;
  double hStiffness_ = 0.0;        // longest substep seen, seconds: sets the springs
  std::vector<Hit> hits_;          // overlaps of the body pair being resolved (reused)
  // Per thread: the overlaps of its share of a pair list, and its pairs tested (reused).
  std::vector<std::vector<Hit>> threadHits_;
  std::vector<long> threadTested_;
  std::vector<double> load_[2];    // per node of the two bodies: sum of w^2 m_eff, kg
  std::vector<std::uint8_t> self_;  // per body: self-contact on this pass
  std::vector<std::uint8_t> onBoundary_, ownsCrack_;  // refresh()'s scratch (per node, element)
  std::vector<std::int32_t> pieceTets_;  // crossPiecePairs()' scratch: contact tets per piece
  std::vector<std::uint8_t> listSelf_;  // self_ when the candidate lists were made
  std::vector<PairList> lists_;         // candidate pairs, in body-pair order (reused)
  std::size_t listCount_ = 0;           // lists_ in use
  bool listsValid_ = false;
};

}  // namespace bf::detail
