// Taking a piece out of a body: the rigid hand-off of shards and tools that split bodies.
#include <algorithm>
#include <sstream>

#include "bullet_fracture/error.h"
#include "bullet_fracture/fem_body.h"

namespace bf {

namespace {

// Keeps the columns of `m` whose map entry is >= 0, in order (map[i] is the new index).
template <typename M>
void compactColumns(M& m, const std::vector<std::int32_t>& map, Eigen::Index kept) {
  // A force buffer may be shorter than the node count (nodes fracture added since it was last
  // written carry no force): those columns come out zero.
  M out = M::Zero(m.rows(), kept);
  for (std::size_t i = 0; i < map.size() && static_cast<Eigen::Index>(i) < m.cols(); ++i)
    if (map[i] >= 0) out.col(map[i]) = m.col(static_cast<Eigen::Index>(i));
  m = std::move(out);
}

template <typename T>
void compactVector(std::vector<T>& v, const std::vector<std::int32_t>& map, std::size_t kept) {
  std::vector<T> out(kept);
  for (std::size_t i = 0; i < map.size() && i < v.size(); ++i)
    if (map[i] >= 0) out[static_cast<std::size_t>(map[i])] = std::move(v[i]);
  v = std::move(out);
}

}  // namespace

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
  wake();  // the remaining body changed from outside the step

  const std::size_t ne = rest_.tets.size();
  const Eigen::Index nn = nodes_.positions.cols();
  ExtractedPiece out;
  out.density = material_.density;
  out.nodeMap.assign(static_cast<std::size_t>(nn), -1);
  out.elementMap.assign(ne, -1);
  // Pieces share no node (they are the components joined through nodes), so every node of the
  // piece's elements leaves with it.
  std::vector<std::int32_t> local(static_cast<std::size_t>(nn), -1);
  std::int32_t keptElements = 0, pieceNodes = 0;
  for (std::size_t e = 0; e < ne; ++e) {
    if (pieceOf_[e] != piece) {
      out.elementMap[e] = keptElements++;
      continue;
    }
    for (std::int32_t v : rest_.tets[e])
      if (local[v] < 0) local[v] = 0;  // numbered below, in node order
  }
  for (Eigen::Index i = 0; i < nn; ++i)
    if (local[i] >= 0) local[i] = pieceNodes++;
  std::int32_t keptNodes = 0;
  for (Eigen::Index i = 0; i < nn; ++i)
    if (local[i] < 0) out.nodeMap[i] = keptNodes++;

  // The piece, in its own numbering.
  out.restPositions.resize(3, pieceNodes);
  out.positions.resize(3, pieceNodes);
  out.velocities.resize(3, pieceNodes);
  out.mass.resize(pieceNodes);
  for (Eigen::Index i = 0; i < nn; ++i) {
    if (local[i] < 0) continue;
    out.restPositions.col(local[i]) = nodes_.restPositions.col(i);
    out.positions.col(local[i]) = nodes_.positions.col(i);
    out.velocities.col(local[i]) = nodes_.velocities.col(i);
    out.mass[local[i]] = nodes_.mass[i];
  }
  for (std::size_t e = 0; e < ne; ++e)
    if (pieceOf_[e] == piece) {
      const Tet& t = rest_.tets[e];
      out.tets.push_back({local[t[0]], local[t[1]], local[t[2]], local[t[3]]});
      if (plastic_) out.plasticStrain.push_back(plasticStrain_[e]);
    }
  const std::vector<Tri>& surf = surface();
  const std::vector<std::uint8_t>& crack = surfaceIsCrack();
  const std::vector<std::int32_t>& owner = surfaceElement();
  for (std::size_t f = 0; f < surf.size(); ++f)
    if (pieceOf_[owner[f]] == piece) {
      const Tri& t = surf[f];
      out.surface.push_back({local[t[0]], local[t[1]], local[t[2]]});
      out.surfaceIsCrack.push_back(crack[f]);
    }

  // What stays: per-node arrays.
  compactColumns(nodes_.restPositions, out.nodeMap, keptNodes);
  compactColumns(nodes_.positions, out.nodeMap, keptNodes);
  compactColumns(nodes_.velocities, out.nodeMap, keptNodes);
  compactColumns(nodes_.forces, out.nodeMap, keptNodes);
  if (externalActive_) compactColumns(external_, out.nodeMap, keptNodes);
  if (contactActive_) compactColumns(contact_, out.nodeMap, keptNodes);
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
  partsStamp_.assign(ke, 0);
  partsTotal_.assign(ke, Mat3::Zero());
  partsTensile_.assign(ke, Mat3::Zero());
  bfsLabel_.assign(ke, -1);

  incident_.assign(static_cast<std::size_t>(keptNodes), {});
  for (std::size_t e = 0; e < ke; ++e)
    for (std::int32_t v : rest_.tets[e]) incident_[v].push_back(static_cast<std::int32_t>(e));

  pieceOf_.assign(ke, 0);
  pieceSize_.assign(1, keptElements);
  pieceCount_ = 1;
  std::vector<std::int32_t> all(ke);
  for (std::size_t e = 0; e < ke; ++e) all[e] = static_cast<std::int32_t>(e);
  relabelPieces(all);
  refreshStabilityBound();
  surfaceDirty_ = true;
  ++topologyRevision_;
  forcesValid_ = false;
  change_ = MeshChange{};
  return out;
}

}  // namespace bf
