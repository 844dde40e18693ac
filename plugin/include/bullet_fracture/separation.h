#pragma once
/// \file separation.h
/// The fracture criterion of O'Brien & Hodgins 1999 (method.md section 3): the separation
/// tensor of a node from the tensile and compressive forces its elements exert on it.
/// Stateless kernels.

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>

#include "bullet_fracture/element_kernels.h"
#include "bullet_fracture/types.h"

namespace bf::kernels {

/// m(a) = a a^T / |a| (3x3, newtons), with m(0) = 0.
inline Mat3 forceOuter(const Vec3& a) {
  const double n = a.norm();
  return n > 0.0 ? Mat3(a * a.transpose() / n) : Mat3::Zero();
}

/// Accumulates one node's separation tensor
/// S = 1/2 (-m(F+) + sum m(f+) + m(F-) - sum m(f-)) over its incident elements' tensile (f+)
/// and compressive (f-) forces on it, F+ and F- their sums. Balanced forces pulling the node
/// apart from opposite sides add up; unbalanced ones, which only accelerate it, cancel.
class SeparationAccumulator {
 public:
  /// Adds one element's tensile and compressive force on the node, newtons.
  void add(const Vec3& tensile, const Vec3& compressive) {
    sumTensile_ += tensile;
    sumCompressive_ += compressive;
    outerTensile_ += forceOuter(tensile);
    outerCompressive_ += forceOuter(compressive);
  }
  /// The separation tensor S (symmetric 3x3, newtons).
  Mat3 tensor() const {
    return 0.5 * (-forceOuter(sumTensile_) + outerTensile_ + forceOuter(sumCompressive_) -
                  outerCompressive_);
  }

 private:
  Vec3 sumTensile_ = Vec3::Zero();
  Vec3 sumCompressive_ = Vec3::Zero();
  Mat3 outerTensile_ = Mat3::Zero();
  Mat3 outerCompressive_ = Mat3::Zero();
};

}  // namespace bf::kernels
