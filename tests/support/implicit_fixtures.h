#pragma once
// Shared set-up of the implicit solver's tests (tests/implicit*_test.cpp): materials, joined
// meshes, the Newton matrix applied to a field, and a clamped, stretched box with adapter
// springs that exercises every term of the matrix.
#include <cstdint>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "implicit_solver.h"
#include "support/helpers.h"

namespace bf::test {

// A material from Young's modulus E (Pa), Poisson's ratio, damping phi and psi (Pa s) and
// density rho (kg/m^3).
inline Material damped(double E, double nu, double phi, double psi, double rho = 1000.0) {
  return materialFromYoung(rho, E, nu, phi, psi);
}

// One mesh of two bodies: `a`, then `b` moved by `offset` (its nodes and elements after a's).
inline TetMesh joined(TetMesh a, const TetMesh& b, const Vec3& offset) {
  const auto n0 = static_cast<std::int32_t>(a.nodeCount());
  a.nodes.conservativeResize(3, n0 + b.nodeCount());
  for (int i = 0; i < b.nodeCount(); ++i) a.nodes.col(n0 + i) = b.nodes.col(i) + offset;
  for (Tet t : b.tets) {
    for (std::int32_t& v : t) v += n0;
    a.tets.push_back(t);
  }
  return a;
}

// The solver's Newton matrix (its last prepare()) times u (3 x nNodes).
inline Points applyOperator(const detail::ImplicitSolver& s, const FemBody& b, const Points& u) {
  Points y(3, u.cols());
  s.apply(b, u.data(), y.data());
  return y;
}

// A stretched, damped 1,296-tet box on the ground with its left end clamped: every term of
// the Newton matrix (elements, ground, constrained nodes), several aggregates, and enough
// elements for the threaded loops.
struct ClampedBox {
  explicit ClampedBox(const Material& mat)
      : body(test::irregularBox(Vec3(0.8, 0.1, 0.1), {24, 3, 3}, 0.3, 9), bodyWith(mat)) {
    Mat3 A;
    A << 1.05, 0.02, -0.01, -0.01, 0.97, 0.02, 0.015, -0.02, 1.03;
    body.positions() = A * body.nodes().positions;
    ground.enabled = true;
    ground.height = body.nodes().positions.row(1).minCoeff() + 0.01;
    driven.assign(static_cast<std::size_t>(body.nodeCount()), 0);
    for (int i = 0; i < body.nodeCount(); ++i)
      driven[static_cast<std::size_t>(i)] = body.nodes().positions(0, i) < -0.39 ? 1 : 0;
  }
  FemBody body;
  GroundDef ground;
  std::vector<std::uint8_t> driven;
};

// Adapter springs of every kind on a ClampedBox: on one node, between the corners of one
// element (both go into the assembled blocks) and between nodes that share no element (a list
// apply() adds on its own); symmetric pairs, so the matrix stays symmetric.
inline void addExternalSprings(FemBody& b) {
  const Tet t = b.rest().tets[b.elementCount() / 3];
  const int far = b.nodeCount() - 1;
  ASSERT_GT((b.nodes().positions.col(far) - b.nodes().positions.col(t[0])).norm(), 0.3);
  Mat3 k;
  k << 40.0, 3.0, -2.0, 3.0, 25.0, 1.0, -2.0, 1.0, 30.0;
  const Mat3 c = 0.1 * k;
  std::vector<ExternalJacobianBlock>& ext = b.externalJacobian();
  ext.push_back({t[1], t[1], k, c});
  for (const auto& [i, j] : {std::pair<int, int>{t[0], t[2]}, std::pair<int, int>{t[0], far}}) {
    ext.push_back({i, i, k, c});
    ext.push_back({i, j, -k, -c});
    ext.push_back({j, i, -k, -c});
    ext.push_back({j, j, k, c});
  }
}

}  // namespace bf::test
