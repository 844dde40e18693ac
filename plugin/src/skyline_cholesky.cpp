// The envelope Cholesky's factorisation and solve (skyline_cholesky.h): a plain version and an
// AVX2 one chosen once from the CPU, the same bits either way (skyline_kernels.inc).
#include "skyline_cholesky.h"

#include <algorithm>
#include <cmath>

#include "avx2_util.h"

namespace bf::detail {

namespace plain {
#include "skyline_kernels.inc"
}  // namespace plain

#ifdef BF_AVX2_KERNELS
#pragma GCC push_options
#pragma GCC target("avx2")
namespace avx2 {
#define BF_SKYLINE_AVX2 1
#include "skyline_kernels.inc"
#undef BF_SKYLINE_AVX2
}  // namespace avx2
#pragma GCC pop_options
#endif

bool SkylineCholesky::vectorKernels() const {
#ifdef BF_AVX2_KERNELS
  return !plain_ && cpuHasAvx2();
#else
  return false;
#endif
}

bool SkylineCholesky::factorRows() {
#ifdef BF_AVX2_KERNELS
  if (vectorKernels()) return avx2::factorRows(l_.data(), first_.data(), offset_.data(), n_);
#endif
  return plain::factorRows(l_.data(), first_.data(), offset_.data(), n_);
}

void SkylineCholesky::solveInPlace(Eigen::VectorXd& x) const {
#ifdef BF_AVX2_KERNELS
  if (vectorKernels()) return avx2::solveRows(l_.data(), first_.data(), offset_.data(), n_, x.data());
#endif
  plain::solveRows(l_.data(), first_.data(), offset_.data(), n_, x.data());
}

}  // namespace bf::detail
