#pragma once
/// \file types.h
/// Fixed-size Eigen aliases used across the core. All quantities are SI, double precision.

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <cstdint>

namespace bf {

using Vec3 = Eigen::Vector3d;                 ///< a 3-vector
using Mat3 = Eigen::Matrix3d;                 ///< a 3x3 matrix
using Mat34 = Eigen::Matrix<double, 3, 4>;    ///< four 3-vectors as columns (one per tet corner)
using Mat43 = Eigen::Matrix<double, 4, 3>;    ///< the 4x3 shape-gradient matrix B
using Points = Eigen::Matrix<double, 3, Eigen::Dynamic>;  ///< points as columns (3 x n)
using Tet = std::array<std::int32_t, 4>;      ///< the four node indices of a tetrahedron
using Tri = std::array<std::int32_t, 3>;      ///< the three node indices of a triangle

/// pi, to double precision (std::numbers::pi is C++20)
inline constexpr double kPi = 3.14159265358979323846;

/// True if every coefficient is finite. Unlike Eigen's allFinite() it does no arithmetic on
/// the values, so an infinity does not raise an invalid-operation trap (inf - inf).
template <typename Derived>
bool allFinite(const Eigen::DenseBase<Derived>& m) {
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i)
      if (!std::isfinite(m(i, j))) return false;
  return true;
}

}  // namespace bf
