// Taking a piece out of a body: the rigid hand-off of shards and tools that split bodies.
#include <algorithm>
#include <utility>
#include <sstream>

#include "bullet_fracture/error.h"
#include "bullet_fracture/fem_body.h"
#include "compact.h"
#include "implicit_solver.h"

namespace bf {

using detail::compactColumns;
using detail::compactVector;

std::vector<double> FemBody::pieceElasticEnergies() const {
  std::vector<double> w(static_cast<std::size_t>(pieceCount_), 0.0);
  for (std::size_t e = 0; e < rest_.tets.size(); ++e)
    w[static_cast<std::size_t>(pieceOf_[e])] += elementElasticEnergy(e);
  return w;
}

ExtractedPiece FemBody::extractPiece(int piece) {
  if (piece < 0 || piece >= pieceCount_) {
    std::ostringstream s;
    s << name_ << ": extractPiece: piece " << piece << " out of range (the body has "
      << pieceCount_ << ")";
    throw Error(s.str());
  }
  if (pieceCount_ == 1) throw Error(name_ + ": extractPiece: cannot remove the only piece of a body");
  ExtractedPieces all = extractPieces({piece});
  ExtractedPiece out = std::move(all.pieces.front());
  out.nodeMap = std::move(all.nodeMap);
  out.elementMap = std::move(all.elementMap);
  return out;
}

ExtractedPieces FemBody::extractPieces(const std::vector<int>& pieces) {
  const std::size_t np = pieces.size();
  // slot[p]: where piece p goes in the result, -1 if it stays.
  std::vector<std::int32_t> slot(static_cast<std::size_t>(pieceCount_), -1);
  for (std::size_t k = 0; k < np; ++k) {
    const int p = pieces[k];
    if (p < 0 || p >= pieceCount_) {
      std::ostringstream s;
      s << name_ << ": extractPieces: piece " << p << " out of range (the body has " << pieceCount_ << ")";
      throw Error(s.str());
    }
    if (slot[static_cast<std::size_t>(p)] >= 0) {
      std::ostringstream s;
      s << name_ << ": extractPieces: piece " << p << " listed twice";
      throw Error(s.str());
    }
    slot[static_cast<std::size_t>(p)] = static_cast<std::int32_t>(k);
  }

  const std::size_t ne = rest_.tets.size();
  const Eigen::Index nn = nodes_.positions.cols();
  ExtractedPieces out;
  out.nodeMap.assign(static_cast<std::size_t>(nn), -1);
  out.elementMap.assign(ne, -1);
  if (np == 0) {
    for (Eigen::Index i = 0; i < nn; ++i) out.nodeMap[static_cast<std::size_t>(i)] = static_cast<std::int32_t>(i);
    for (std::size_t e = 0; e < ne; ++e) out.elementMap[e] = static_cast<std::int32_t>(e);
    return out;
  }
  wake();  // the remaining body changed from outside the step

  // Pieces share no node (they are the components joined through nodes), so every node of a
  // leaving piece's elements leaves with it: owner[v] is that piece's slot, -1 for a node
  // that stays. Both sides keep their old order (nodes by index, elements by index).
  std::vector<std::int32_t> owner(static_cast<std::size_t>(nn), -1), local(static_cast<std::size_t>(nn), -1);
  std::vector<std::int32_t> nodeCount(np, 0), tetCount(np, 0);
  std::int32_t keptElements = 0;
  for (std::size_t e = 0; e < ne; ++e) {
    const std::int32_t k = slot[static_cast<std::size_t>(pieceOf_[e])];
    if (k < 0) {
      out.elementMap[e] = keptElements++;
      continue;
    }
    ++tetCount[static_cast<std::size_t>(k)];
    for (std::int32_t v : rest_.tets[e]) owner[static_cast<std::size_t>(v)] = k;
  }
  std::int32_t keptNodes = 0;
  for (Eigen::Index i = 0; i < nn; ++i) {
    const std::int32_t k = owner[static_cast<std::size_t>(i)];
    if (k < 0) out.nodeMap[static_cast<std::size_t>(i)] = keptNodes++;
    else local[static_cast<std::size_t>(i)] = nodeCount[static_cast<std::size_t>(k)]++;
  }

  // The pieces, each in its own numbering.
  out.pieces.resize(np);
  for (std::size_t k = 0; k < np; ++k) {
    ExtractedPiece& p = out.pieces[k];
    const Eigen::Index n = nodeCount[k];
    p.density = material_.density;
    p.restPositions.resize(3, n);
    p.positions.resize(3, n);
    p.velocities.resize(3, n);
    p.mass.resize(n);
    p.tets.reserve(static_cast<std::size_t>(tetCount[k]));
    if (plastic_) p.plasticStrain.reserve(static_cast<std::size_t>(tetCount[k]));
  }
  for (Eigen::Index i = 0; i < nn; ++i) {
    const std::int32_t k = owner[static_cast<std::size_t>(i)];
    if (k < 0) continue;
    ExtractedPiece& p = out.pieces[static_cast<std::size_t>(k)];
    const std::int32_t j = local[static_cast<std::size_t>(i)];
    p.restPositions.col(j) = nodes_.restPositions.col(i);
    p.positions.col(j) = nodes_.positions.col(i);
    p.velocities.col(j) = nodes_.velocities.col(i);
    p.mass[j] = nodes_.mass[i];
  }
  for (std::size_t e = 0; e < ne; ++e) {
    const std::int32_t k = slot[static_cast<std::size_t>(pieceOf_[e])];
    if (k < 0) continue;
    ExtractedPiece& p = out.pieces[static_cast<std::size_t>(k)];
    const Tet& t = rest_.tets[e];
    p.tets.push_back({local[t[0]], local[t[1]], local[t[2]], local[t[3]]});
    if (plastic_) p.plasticStrain.push_back(plasticStrain_[e]);
  }
  // The surface splits the same way. A face stays a boundary face when the pieces around it
  // leave (no face is shared across pieces), and the node and element maps keep order, so the
  // remaining part of the sorted surface is exactly what a rebuild would give: it is
  // compacted, not rebuilt.
  {
    const std::vector<Tri>& surf = surface();
    const std::size_t nf = surf.size();
    std::size_t kept = 0;
    for (std::size_t f = 0; f < nf; ++f) {
      const std::int32_t e = surfaceElement_[f];
      const std::int32_t k = slot[static_cast<std::size_t>(pieceOf_[static_cast<std::size_t>(e)])];
      const Tri& t = surf[f];
      if (k >= 0) {
        ExtractedPiece& p = out.pieces[static_cast<std::size_t>(k)];
        p.surface.push_back({local[t[0]], local[t[1]], local[t[2]]});
        p.surfaceIsCrack.push_back(surfaceCrack_[f]);
        continue;
      }
      surface_[kept] = {out.nodeMap[t[0]], out.nodeMap[t[1]], out.nodeMap[t[2]]};
      surfaceCrack_[kept] = surfaceCrack_[f];
      surfaceElement_[kept] = out.elementMap[static_cast<std::size_t>(e)];
      ++kept;
    }
    surface_.resize(kept);
    surfaceCrack_.resize(kept);
    surfaceElement_.resize(kept);
  }

  // What stays: per-node arrays.
  compactColumns(nodes_.restPositions, out.nodeMap, keptNodes);
  compactColumns(nodes_.positions, out.nodeMap, keptNodes);
  compactColumns(nodes_.velocities, out.nodeMap, keptNodes);
  compactColumns(nodes_.forces, out.nodeMap, keptNodes);
  if (externalActive_) compactColumns(external_, out.nodeMap, keptNodes);
  if (contactActive_) compactColumns(contact_, out.nodeMap, keptNodes);
  if (implicit_) implicit_->renumberNodes(out.nodeMap, keptNodes);  // its warm start
  Eigen::VectorXd mass(keptNodes), gersh(keptNodes);
  for (Eigen::Index i = 0; i < nn; ++i)
    if (out.nodeMap[i] >= 0) {
      mass[out.nodeMap[i]] = nodes_.mass[i];
      gersh[out.nodeMap[i]] = gershgorin_[i];
    }
  nodes_.mass = mass;
  nodes_.invMass = mass.cwiseInverse();
  gershgorin_ = gersh;  // rows depend only on a node's own elements, which all stay
  compactVector(driven_, out.nodeMap, static_cast<std::size_t>(keptNodes));
  for (Constraint& c : constraints_) {
    std::vector<std::int32_t> nodes;
    for (std::int32_t v : c.nodes)
      if (out.nodeMap[v] >= 0) nodes.push_back(out.nodeMap[v]);
    c.nodes = std::move(nodes);  // still sorted: the map keeps order
  }
  nodeBound_.clear();
  refusedUntil_.clear();  // node numbers changed; refused nodes simply become candidates again
  // A staying node's elements all stay, and the element map keeps order: its sorted
  // incidence list is renumbered in place.
  compactVector(incident_, out.nodeMap, static_cast<std::size_t>(keptNodes));
  for (std::vector<std::int32_t>& list : incident_)
    for (std::int32_t& e : list) e = out.elementMap[static_cast<std::size_t>(e)];

  // Per-element arrays.
  const std::size_t ke = static_cast<std::size_t>(keptElements);
  compactVector(rest_.tets, out.elementMap, ke);
  for (Tet& t : rest_.tets)
    for (std::int32_t& v : t) v = out.nodeMap[v];
  compactVector(rest_.dmInv, out.elementMap, ke);
  compactVector(rest_.volume, out.elementMap, ke);
  compactVector(rest_.minAltitude, out.elementMap, ke);
  compactVector(rest_.gradNorm, out.elementMap, ke);
  compactVector(rest_.originalFaces, out.elementMap, ke);
  compactVector(elementBound_, out.elementMap, ke);
  if (plastic_) compactVector(plasticStrain_, out.elementMap, ke);
  if (implicit_) implicit_->renumberElements(out.elementMap, ke, out.nodeMap);
  // The fracture pass's per-element caches are stale (their elements moved): the stamps say
  // so, and the cached values need no zeroing. The search labels are -1 between calls.
  partsStamp_.assign(ke, 0);
  partsTotal_.resize(ke);
  partsTensile_.resize(ke);
  bfsLabel_.resize(ke, -1);

  // The pieces that stay, numbered as in a body made from the remaining mesh. They are the
  // old pieces not taken, their element sets unchanged: numbered from their last elements as
  // labelPiecesFromScratch() numbers components, without its flood fill over the whole body.
  if (ke == 0) {
    labelPiecesFromScratch();
  } else {
    std::vector<std::int32_t> lastOf(static_cast<std::size_t>(pieceCount_), -1);
    for (std::size_t e = 0; e < ne; ++e)
      if (out.elementMap[e] >= 0) lastOf[static_cast<std::size_t>(pieceOf_[e])] = out.elementMap[e];
    const std::vector<std::int32_t> label = numberByLastElement(lastOf);
    pieceCount_ = static_cast<int>(std::count_if(lastOf.begin(), lastOf.end(), [](std::int32_t l) { return l >= 0; }));
    pieceSize_.assign(static_cast<std::size_t>(pieceCount_), 0);
    // In place, as compactVector(): element e moves to elementMap[e] <= e, read before written.
    for (std::size_t e = 0; e < ne; ++e) {
      const std::int32_t to = out.elementMap[e];
      if (to < 0) continue;
      const std::int32_t piece = label[static_cast<std::size_t>(pieceOf_[e])];
      pieceOf_[static_cast<std::size_t>(to)] = piece;
      ++pieceSize_[static_cast<std::size_t>(piece)];
    }
    pieceOf_.resize(ke);
  }
  refreshStabilityBound();
  ++topologyRevision_;
  forcesValid_ = false;
  change_ = MeshChange{};
  return out;
}

}  // namespace bf
