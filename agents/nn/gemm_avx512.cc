// Compiled with -mavx512f -mavx512dq -mavx2 -mfma; only called when the CPU has AVX-512F/DQ.
#define Eigen EigenAvx512
#define GOAT_GEMM_NAME GemmAvx512
#define GOAT_GEMM_VECTOR 16
#include "agents/nn/gemm_impl.inc"
