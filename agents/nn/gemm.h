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

// Mixed precision (for training): with kBf16 the convolutions' thin products (the register-tiled
// path) round both operands to bfloat16 and accumulate in fp32 with AVX512_BF16's VDPBF16PS
// (twice the multiply-adds per instruction); every other product stays fp32. Process-wide; the
// default is fp32, which the server's agents always use.
enum class GemmPrecision { kFp32, kBf16 };
bool Bf16Supported();
// False (and fp32 stays) when kBf16 is asked for and the CPU lacks AVX512_BF16.
bool SetGemmPrecision(GemmPrecision precision);
GemmPrecision CurrentGemmPrecision();
const char* GemmPrecisionName(GemmPrecision precision);
// Sets a precision for a scope and restores the previous one after it.
class ScopedGemmPrecision {
 public:
  explicit ScopedGemmPrecision(GemmPrecision precision)
      : previous_(CurrentGemmPrecision()), applied_(SetGemmPrecision(precision)) {}
  ~ScopedGemmPrecision() { SetGemmPrecision(previous_); }
  ScopedGemmPrecision(const ScopedGemmPrecision&) = delete;
  ScopedGemmPrecision& operator=(const ScopedGemmPrecision&) = delete;
  bool applied() const { return applied_; }

 private:
  GemmPrecision previous_;
  bool applied_;
};
// One bf16 product whatever the setting (no transposed B); false when the CPU lacks the
// instructions (for tests).
bool GemmBf16(bool trans_a, int m, int n, int k, const float* a, const float* b, float* c,
              bool accumulate);

}  // namespace goat::nn
