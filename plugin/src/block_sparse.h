#pragma once
// The sparsity pattern of a tet mesh's node-by-node matrix in 3x3 blocks (block CSR): one row
// per node, a block for every node sharing an element with it (itself included), columns
// ascending. Built from the topology alone and reused until it changes; the values live with
// whoever assembles them (ImplicitSolver: 9 doubles per block, column-major).

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "bullet_fracture/types.h"
#include "grow.h"

namespace bf::detail {

struct BlockPattern {
  std::vector<std::int32_t> rowBegin;  // nNodes + 1 offsets into col
  std::vector<std::int32_t> col;       // column (node) of each block, ascending per row
  std::vector<std::int32_t> diagSlot;  // per node: its diagonal block's index
  // Per element, 16 block indices: slot[16 e + 4 a + c] is the block of row tets[e][a] and
  // column tets[e][c].
  std::vector<std::int32_t> elementSlot;
  std::uint64_t revision = ~std::uint64_t{0};
  std::size_t nodes = 0, elements = 0;

  bool current(std::size_t nn, std::size_t ne, std::uint64_t rev) const {
    return nodes == nn && elements == ne && revision == rev;
  }

  std::size_t blocks() const { return col.size(); }

  /// The block of row r and column c, or -1 if the pattern has none (the nodes share no element).
  std::int32_t find(std::int32_t r, std::int32_t c) const {
    const auto first = col.begin() + rowBegin[static_cast<std::size_t>(r)];
    const auto last = col.begin() + rowBegin[static_cast<std::size_t>(r) + 1];
    const auto it = std::lower_bound(first, last, c);
    return it != last && *it == c ? static_cast<std::int32_t>(it - col.begin()) : -1;
  }

  /// Builds the pattern of `tets` over `nn` nodes; incident[v] lists node v's elements.
  void build(const std::vector<Tet>& tets, const std::vector<std::vector<std::int32_t>>& incident,
             std::size_t nn, std::uint64_t rev) {
    nodes = nn;
    elements = tets.size();
    revision = rev;
    rowBegin.assign(nn + 1, 0);
    col.clear();
    diagSlot.assign(nn, -1);
    std::vector<std::int32_t> row;
    // stamp[w] == v: w is already in row v (each neighbour is reached through every element
    // the two share; only the distinct ones, a dozen or so, are sorted). Then at[w] is w's
    // slot in row v, from which the row's element slots are read.
    std::vector<std::int32_t> stamp(nn, -1), at(nn, 0);
    growResize(elementSlot, 16 * elements);
    for (std::size_t v = 0; v < nn; ++v) {
      const auto self = static_cast<std::int32_t>(v);
      row.clear();
      row.push_back(self);  // a node without elements keeps its diagonal
      stamp[v] = self;
      for (std::int32_t e : incident[v])
        for (std::int32_t w : tets[static_cast<std::size_t>(e)])
          if (stamp[static_cast<std::size_t>(w)] != self) {
            stamp[static_cast<std::size_t>(w)] = self;
            row.push_back(w);
          }
      std::sort(row.begin(), row.end());
      const auto first = static_cast<std::int32_t>(col.size());
      for (std::size_t k = 0; k < row.size(); ++k)
        at[static_cast<std::size_t>(row[k])] = first + static_cast<std::int32_t>(k);
      diagSlot[v] = at[v];
      col.insert(col.end(), row.begin(), row.end());
      rowBegin[v + 1] = static_cast<std::int32_t>(col.size());
      for (std::int32_t e : incident[v]) {
        const Tet& t = tets[static_cast<std::size_t>(e)];
        for (std::size_t a = 0; a < 4; ++a) {
          if (t[a] != self) continue;
          for (std::size_t c = 0; c < 4; ++c)
            elementSlot[16 * static_cast<std::size_t>(e) + 4 * a + c] = at[static_cast<std::size_t>(t[c])];
        }
      }
    }
  }
};

/// Inputs of blockRows(): y = M u + A u (+ the ground spring) over rows [r0, r1) of a block
/// matrix with `pattern`'s structure. values: 9 doubles per block, column-major, followed by at
/// least kBlockPadding zeros (the vector kernel reads one double past a block).
struct BlockProduct {
  const std::int32_t* rowBegin = nullptr;
  const std::int32_t* col = nullptr;
  const double* values = nullptr;
  const double* mass = nullptr;          // per node, kg
  const std::uint8_t* fixed = nullptr;   // per node: 1 = the row is the identity
  const double* groundCoef = nullptr;    // per node: m (h^2 k + h c), 0 where no ground spring
  std::size_t nodes = 0;                 // nodes of u (3 doubles each; the kernel reads no further)
  double normal[3] = {0.0, 1.0, 0.0};    // the ground's unit normal
};
inline constexpr std::size_t kBlockPadding = 4;

/// The product's inputs over `pattern`'s rows and columns (the ground's normal left +y).
inline BlockProduct productOf(const BlockPattern& pattern, const double* values, const double* mass,
                              const std::uint8_t* fixed, const double* groundCoef) {
  BlockProduct p;
  p.rowBegin = pattern.rowBegin.data();
  p.col = pattern.col.data();
  p.values = values;
  p.mass = mass;
  p.fixed = fixed;
  p.groundCoef = groundCoef;
  p.nodes = pattern.nodes;
  return p;
}

/// Rows [r0, r1) of y = M u + A u, ground spring added, a constrained row copied from u. The
/// AVX2 kernel (where the CPU has it) does the same additions in the same order, without fused
/// multiply-adds, so both give the same bits.
void blockRows(const BlockProduct& p, const double* u, double* y, std::size_t r0, std::size_t r1);
/// The same with the plain kernel, and with the AVX2 one (false if the CPU lacks AVX2): for the
/// test that they agree.
void blockRowsPlain(const BlockProduct& p, const double* u, double* y, std::size_t r0, std::size_t r1);
bool blockRowsAvx2(const BlockProduct& p, const double* u, double* y, std::size_t r0, std::size_t r1);

}  // namespace bf::detail
