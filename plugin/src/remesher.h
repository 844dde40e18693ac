#pragma once
// Local remeshing for fracture (method.md section 4): splitting a node along a plane by
// bisecting the edges the plane crosses (which keeps the mesh conforming: every tet sharing a
// bisected edge is split with it), then giving the tets on the negative side a copy of the node.

#include <cstdint>
#include <vector>

#include "bullet_fracture/fem_body.h"

namespace bf::detail {

/// Edits a FemBody's topology, rest data and masses in place. Records what it touched in the
/// body's MeshChange; the caller finishes the change (stability bound, pieces, surface).
class Remesher {
 public:
  explicit Remesher(FemBody& body) : b_(body) {}

  /// Splits `node` along the plane through its world position with unit normal `normal`.
  /// Returns false and changes nothing if the plane separates nothing or every attempt to
  /// snap the cut would still leave an element below the quality floor. `front` receives the
  /// new crack-front nodes (the edge crossings).
  bool splitNode(std::int32_t node, const Vec3& normal, std::vector<std::int32_t>& front);

  /// Separates the parts that touch only along edge (other, node) by giving one side a copy
  /// of `node`, without cutting any element: the tets around `node` go to the nearer of the
  /// two sides of the pinch (breadth-first over shared faces), so the crack follows existing
  /// faces there. The fallback when splitNode cannot make a clean cut. Returns false if the
  /// edge is no longer pinched.
  bool separatePinch(std::int32_t other, std::int32_t node);

  /// Edges (other, node) of the region the last edit touched along which two parts meet only
  /// at that edge (the crack front has reached the surface there); `node` is the end to split
  /// (a new crack-front node where there is one). FemBody opens them, a bounded number of times.
  const std::vector<std::pair<std::int32_t, std::int32_t>>& pinchedEdges() const { return pinched_; }

  /// Looks for pinched edges among every node any edit touched since the last call (edits far
  /// apart can still meet), leaving them in pinchedEdges(); clears the record.
  void findPinchesInAllTouched();

 private:
  struct LocalTet {
    std::int32_t parent;  // element it came from
    Tet v;
    std::uint8_t original;  // original-surface face bits (see ElementRest::originalFaces)
  };
  struct Cut {
    std::int32_t a, b;  // edge endpoints, a < b
    double t;           // crossing at a + t (b - a)
  };

  int signOf(std::int32_t v) const;
  void gatherLink(std::int32_t node, const Vec3& normal);
  bool planCuts(std::int32_t node);
  void bisectLocal(std::int32_t firstNewNode);
  double worstLocalQuality(int& worstIndex) const;
  Vec3 restOf(std::int32_t v, std::int32_t firstNewNode) const;
  void commit(std::int32_t node, std::int32_t firstNewNode, std::vector<std::int32_t>& front);
  void splitFans(std::int32_t v);
  void findPinchedEdges(const std::vector<std::int32_t>& around, std::int32_t firstNew);
  int ringGroups(std::int32_t u, std::int32_t w, std::vector<std::int32_t>& ring, std::vector<int>& group) const;
  std::int32_t duplicateNode(std::int32_t v);
  // Appends `count` node columns (values unset) to every node array; returns the first.
  Eigen::Index appendNodes(Eigen::Index count);
  // Makes appended node n a copy of node v (no mass, no elements yet); returns n.
  std::int32_t copyNode(std::int32_t v, Eigen::Index n);
  void setElement(std::int32_t e, const Tet& t, std::uint8_t original);
  // Appends a part of element `parent` (same piece; inherits its plastic strain).
  std::int32_t appendElement(const Tet& t, std::uint8_t original, std::int32_t parent);
  void refreshElementRest(std::int32_t e);
  void relumpMass(const std::vector<std::int32_t>& nodes);
  void detach(std::int32_t e);
  void attach(std::int32_t e);

  FemBody& b_;
  std::int32_t linkOwner_ = -1;  // the node being split
  // Scratch of one split (kept to reuse the storage).
  std::vector<std::int32_t> linkNodes_;  // sorted
  std::vector<double> linkDist_;         // signed distance to the plane, metres
  std::vector<int> linkSign_;            // -1, 0 (on the plane), +1
  std::vector<Cut> cuts_;
  std::vector<LocalTet> local_;
  std::vector<std::int32_t> touchedNodes_;
  std::vector<std::pair<std::int32_t, std::int32_t>> pinched_;
  std::vector<std::int32_t> allTouched_;
};

}  // namespace bf::detail
