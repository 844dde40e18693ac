#pragma once
// Disjoint sets over the indices 0 .. n-1 of a caller's parent array (parent[i] == i at a
// root). Unions keep the smaller root, so the sets' representatives do not depend on the
// order in which unions are made.
#include <algorithm>
#include <cstddef>
#include <vector>

namespace bf::detail {

/// The root of i's set, halving the path on the way.
template <class Index>
Index findRoot(std::vector<Index>& parent, Index i) {
  while (parent[static_cast<std::size_t>(i)] != i)
    i = parent[static_cast<std::size_t>(i)] = parent[static_cast<std::size_t>(parent[static_cast<std::size_t>(i)])];
  return i;
}

/// Joins the sets of a and c under the smaller of their roots.
template <class Index>
void unite(std::vector<Index>& parent, Index a, Index c) {
  const Index ra = findRoot(parent, a), rc = findRoot(parent, c);
  if (ra != rc) parent[static_cast<std::size_t>(std::max(ra, rc))] = std::min(ra, rc);
}

}  // namespace bf::detail
