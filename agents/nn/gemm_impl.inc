// Included by gemm_generic.cc / gemm_avx2.cc / gemm_avx512.cc, each compiled with its own ISA
// flags. GOAT_GEMM_NAME names the function; the including file renames Eigen's namespace so the
// template instantiations of different ISAs never collide at link time.
#include <Eigen/Core>

namespace goat::nn::kernels {

void GOAT_GEMM_NAME(bool ta, bool tb, int m, int n, int k, const float* A, const float* B, float* C, bool acc) {
  using M = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  Eigen::Map<const M> a(A, ta ? k : m, ta ? m : k);
  Eigen::Map<const M> b(B, tb ? n : k, tb ? k : n);
  Eigen::Map<M> c(C, m, n);
  if (!ta && !tb) {
    if (acc) c.noalias() += a * b; else c.noalias() = a * b;
  } else if (!ta && tb) {
    if (acc) c.noalias() += a * b.transpose(); else c.noalias() = a * b.transpose();
  } else if (ta && !tb) {
    if (acc) c.noalias() += a.transpose() * b; else c.noalias() = a.transpose() * b;
  } else {
    if (acc) c.noalias() += a.transpose() * b.transpose(); else c.noalias() = a.transpose() * b.transpose();
  }
}

}  // namespace goat::nn::kernels
