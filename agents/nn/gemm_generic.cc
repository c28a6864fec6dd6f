#define Eigen EigenGeneric
#define GOAT_GEMM_NAME GemmGeneric
#include "agents/nn/gemm_impl.inc"
