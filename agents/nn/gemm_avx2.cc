// Compiled with -mavx2 -mfma (agents/CMakeLists.txt); only called when the CPU has both.
#define Eigen EigenAvx2
#define GOAT_GEMM_NAME GemmAvx2
#include "agents/nn/gemm_impl.inc"
