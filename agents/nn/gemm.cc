#include "agents/nn/gemm.h"

#include <cstdlib>
#include <string>

namespace goat::nn {

namespace kernels {
void GemmGeneric(bool, bool, int, int, int, const float*, const float*, float*, bool);
void GemmAvx2(bool, bool, int, int, int, const float*, const float*, float*, bool);
void GemmAvx512(bool, bool, int, int, int, const float*, const float*, float*, bool);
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

}  // namespace

void Gemm(bool ta, bool tb, int m, int n, int k, const float* a, const float* b, float* c,
          bool accumulate) {
  if (m == 0 || n == 0) return;
  Chosen().fn(ta, tb, m, n, k, a, b, c, accumulate);
}

const char* GemmKernel() { return Chosen().name; }

bool GemmWith(const char* kernel, bool ta, bool tb, int m, int n, int k, const float* a,
              const float* b, float* c, bool accumulate) {
  if (!Supported(kernel)) return false;
  Named(kernel).fn(ta, tb, m, n, k, a, b, c, accumulate);
  return true;
}

}  // namespace goat::nn
