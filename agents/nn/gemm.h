// Single-precision matrix products for the layers, with the instruction set chosen at run time:
// the same code is compiled for baseline x86-64 and for AVX2+FMA (and AVX-512), and the fastest
// one the CPU supports is used, so the binary runs on any x86-64 and is fast on a modern one.
#pragma once

namespace goat::nn {

// C[m×n] = op(A)·op(B) (or += when accumulate), all row-major. op(A) is m×k: A is stored k×m when
// trans_a, else m×k; op(B) is k×n: B is stored n×k when trans_b, else k×n.
void Gemm(bool trans_a, bool trans_b, int m, int n, int k, const float* a, const float* b, float* c,
          bool accumulate);

// Which kernel Gemm uses: "avx512", "avx2" or "generic" (GOAT_GEMM=... forces one).
const char* GemmKernel();
// Runs one named kernel; false when the CPU lacks its instructions (for tests).
bool GemmWith(const char* kernel, bool trans_a, bool trans_b, int m, int n, int k, const float* a,
              const float* b, float* c, bool accumulate);

}  // namespace goat::nn
