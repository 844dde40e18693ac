#pragma once
// Compacting per-node and per-element arrays by an order-keeping map (a piece extraction's
// nodeMap or elementMap: map[i] is entry i's new index, -1 if it left, map[i] <= i).

#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace bf::detail {

// Keeps the columns of `m` whose map entry is >= 0, in order (map[i] is the new index).
template <typename M>
void compactColumns(M& m, const std::vector<std::int32_t>& map, Eigen::Index kept) {
  // In place: the map keeps order (map[i] <= i), so a column moves only onto one already
  // read. A force buffer may be shorter than the node count (nodes fracture added since it
  // was last written carry no force): those columns come out zero.
  Eigen::Index moved = 0;
  for (std::size_t i = 0; i < map.size() && static_cast<Eigen::Index>(i) < m.cols(); ++i)
    if (map[i] >= 0) {
      if (map[i] != static_cast<std::int32_t>(i)) m.col(map[i]) = m.col(static_cast<Eigen::Index>(i));
      ++moved;
    }
  m.conservativeResize(m.rows(), kept);
  m.rightCols(kept - moved).setZero();
}

template <typename Vector>
void compactVector(Vector& v, const std::vector<std::int32_t>& map, std::size_t kept) {
  // In place, as compactColumns(): the capacity stays, so the next growth need not reallocate.
  for (std::size_t i = 0; i < map.size() && i < v.size(); ++i)
    if (map[i] >= 0 && static_cast<std::size_t>(map[i]) != i) v[static_cast<std::size_t>(map[i])] = std::move(v[i]);
  v.resize(kept);
}

}  // namespace bf::detail
