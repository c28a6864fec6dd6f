#include "agents/nn/gemm.h"

#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <string>

namespace goat::nn {

namespace kernels {
void GemmGeneric(bool, bool, int, int, int, const float*, const float*, float*, bool);
void GemmAvx2(bool, bool, int, int, int, const float*, const float*, float*, bool);
void GemmAvx512(bool, bool, int, int, int, const float*, const float*, float*, bool);
void GemmBf16(bool, int, int, int, const float*, const float*, float*, bool);
}  // namespace kernels

namespace {

using Kernel = void (*)(bool, bool, int, int, int, const float*, const float*, float*, bool);

struct Choice {
  Kernel fn;
  const char* name;
};

bool Supported(const std::string& name) {
#if defined(__x86_64__)
  __builtin_cpu_init();
  if (name == "avx512")
    return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
           __builtin_cpu_supports("fma");
  if (name == "avx2") return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#endif
  return name == "generic";
}

Choice Named(const std::string& name) {
  if (name == "avx512") return {kernels::GemmAvx512, "avx512"};
  if (name == "avx2") return {kernels::GemmAvx2, "avx2"};
  return {kernels::GemmGeneric, "generic"};
}

Choice Pick() {
  // GOAT_GEMM=generic|avx2|avx512 forces a kernel the CPU supports (for tests and comparisons).
  if (const char* env = std::getenv("GOAT_GEMM"); env && Supported(env)) return Named(env);
#if defined(__x86_64__)
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
      __builtin_cpu_supports("fma"))
    return {kernels::GemmAvx512, "avx512"};
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma"))
    return {kernels::GemmAvx2, "avx2"};
#endif
  return {kernels::GemmGeneric, "generic"};
}

const Choice& Chosen() {
  static const Choice c = Pick();
  return c;
}

bool CpuHasBf16() {
#if defined(__x86_64__)
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
         __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512dq") &&
         __builtin_cpu_supports("avx512bf16");
#else
  return false;
#endif
}

std::atomic<bool> g_bf16{false};

// The products gemm_impl.inc tiles directly (one operand small enough to stay in cache).
constexpr int64_t kThinOperand = 32 * 1024;
bool Thin(bool ta, bool tb, int m, int n, int k) {
  if (tb) return false;
  return ta ? int64_t{m} * n <= kThinOperand : int64_t{k} * n <= kThinOperand;
}

}  // namespace

void Gemm(bool ta, bool tb, int m, int n, int k, const float* a, const float* b, float* c,
          bool accumulate) {
  if (m == 0 || n == 0) return;
  if (g_bf16.load(std::memory_order_relaxed) && Thin(ta, tb, m, n, k)) {
    kernels::GemmBf16(ta, m, n, k, a, b, c, accumulate);
    return;
  }
  Chosen().fn(ta, tb, m, n, k, a, b, c, accumulate);
}

bool Bf16Supported() {
  static const bool has = CpuHasBf16();
  return has;
}

bool SetGemmPrecision(GemmPrecision precision) {
  const bool bf16 = precision == GemmPrecision::kBf16;
  if (bf16 && !Bf16Supported()) {
    g_bf16.store(false);
    return false;
  }
  g_bf16.store(bf16);
  return true;
}

GemmPrecision CurrentGemmPrecision() {
  return g_bf16.load() ? GemmPrecision::kBf16 : GemmPrecision::kFp32;
}

const char* GemmPrecisionName(GemmPrecision precision) {
  return precision == GemmPrecision::kBf16 ? "bf16" : "fp32";
}

bool GemmBf16(bool ta, int m, int n, int k, const float* a, const float* b, float* c,
              bool accumulate) {
  if (!Bf16Supported()) return false;
  if (m > 0 && n > 0) kernels::GemmBf16(ta, m, n, k, a, b, c, accumulate);
  return true;
}

const char* GemmKernel() { return Chosen().name; }

bool GemmWith(const char* kernel, bool ta, bool tb, int m, int n, int k, const float* a,
              const float* b, float* c, bool accumulate) {
  if (!Supported(kernel)) return false;
  Named(kernel).fn(ta, tb, m, n, k, a, b, c, accumulate);
  return true;
}

}  // namespace goat::nn
