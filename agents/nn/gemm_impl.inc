// Included by gemm_generic.cc / gemm_avx2.cc / gemm_avx512.cc, each compiled with its own ISA
// flags. GOAT_GEMM_NAME names the function; the including file renames Eigen's namespace so the
// template instantiations of different ISAs never collide at link time.
//
// Two paths. The convolutions' products have one small operand (the 3×3 weights: at most a few
// hundred × 64) and one tall one (one row per grid cell of the batch); Eigen packs both operands
// into blocks and zeroes C first, which for such thin products costs as much as the arithmetic.
// For them a register-tiled kernel reads the tall operand in place: a tile of up to 6 rows × 16
// columns of C stays in registers while it walks k, broadcasting A and loading B rows (which stay
// in L1). A is addressed by strides, so C = A·B and C = Aᵀ·B share the kernel; for Aᵀ·B (k is the
// tall dimension) k is cut into blocks whose slice of B fits in L2. Everything else goes to Eigen.
#include <Eigen/Core>

#include <algorithm>
#include <cstdint>
#include <cstring>

namespace goat::nn::kernels {

namespace {

// The widest vector the including file's ISA has: 16 floats with AVX-512 (GOAT_GEMM_VECTOR 16),
// else 8. Every element of C is the same sequence of fused multiply-adds over p whatever the
// width, so the widths give identical numbers.
#ifndef GOAT_GEMM_VECTOR
#define GOAT_GEMM_VECTOR 8
#endif
constexpr int kVec = GOAT_GEMM_VECTOR;
// Rows of C a tile keeps in registers: 2·kRows accumulators (of 32 vector registers with AVX-512,
// 16 otherwise).
constexpr int kRows = GOAT_GEMM_VECTOR == 16 ? 8 : 6;
typedef float V8 __attribute__((vector_size(32)));
typedef float VW __attribute__((vector_size(4 * GOAT_GEMM_VECTOR)));

template <typename V>
inline V Load(const float* p) {
  V v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
template <typename V>
inline void Store(float* p, V v) {
  std::memcpy(p, &v, sizeof v);
}

// C[MR × lanes(V)·NV] (=|+=) Σ_p a(r, p)·B[p, :], a(r, p) = a[r·sai + p·sap].
template <int MR, int NV, typename V = VW>
inline void Tile(int k, const float* a, int64_t sai, int64_t sap, const float* b, int64_t ldb,
                 float* c, int64_t ldc, bool acc) {
  constexpr int L = static_cast<int>(sizeof(V) / sizeof(float));
  V s[MR][NV];
  for (int r = 0; r < MR; ++r)
    for (int v = 0; v < NV; ++v) s[r][v] = V{};
  for (int p = 0; p < k; ++p) {
    V bv[NV];
    for (int v = 0; v < NV; ++v) bv[v] = Load<V>(b + p * ldb + L * v);
    const float* ap = a + p * sap;
    for (int r = 0; r < MR; ++r) {
      const float x = ap[r * sai];
      for (int v = 0; v < NV; ++v) s[r][v] += x * bv[v];
    }
  }
  for (int r = 0; r < MR; ++r)
    for (int v = 0; v < NV; ++v) {
      float* out = c + r * ldc + L * v;
      Store<V>(out, acc ? Load<V>(out) + s[r][v] : s[r][v]);
    }
}

// Columns that do not fill a vector.
inline void Scalar(int mr, int nr, int k, const float* a, int64_t sai, int64_t sap, const float* b,
                   int64_t ldb, float* c, int64_t ldc, bool acc) {
  for (int r = 0; r < mr; ++r)
    for (int j = 0; j < nr; ++j) {
      float s = 0;
      for (int p = 0; p < k; ++p) s += a[r * sai + p * sap] * b[p * ldb + j];
      c[r * ldc + j] = acc ? c[r * ldc + j] + s : s;
    }
}

template <int MR>
void Rows(int n, int k, const float* a, int64_t sai, int64_t sap, const float* b, int64_t ldb,
          float* c, int64_t ldc, bool acc) {
  int j = 0;
  for (; j + 2 * kVec <= n; j += 2 * kVec) Tile<MR, 2>(k, a, sai, sap, b + j, ldb, c + j, ldc, acc);
  for (; j + kVec <= n; j += kVec) Tile<MR, 1>(k, a, sai, sap, b + j, ldb, c + j, ldc, acc);
  if constexpr (kVec > 8)
    for (; j + 8 <= n; j += 8) Tile<MR, 1, V8>(k, a, sai, sap, b + j, ldb, c + j, ldc, acc);
  if (j < n) Scalar(MR, n - j, k, a, sai, sap, b + j, ldb, c + j, ldc, acc);
}

// C[m×n] (=|+=) Σ_p a(i, p)·B[p, :] with B row-major k×n: row tiles outside, column tiles inside
// (A = the tall operand, read once; B small and cache-resident).
void Direct(int m, int n, int k, const float* a, int64_t sai, int64_t sap, const float* b,
            int64_t ldb, float* c, int64_t ldc, bool acc) {
  int i = 0;
  for (; i + kRows <= m; i += kRows) Rows<kRows>(n, k, a + i * sai, sai, sap, b, ldb, c + i * ldc, ldc, acc);
  const float* ai = a + i * sai;
  float* ci = c + i * ldc;
  switch (m - i) {
    case 11: Rows<11>(n, k, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 10: Rows<10>(n, k, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 9: Rows<9>(n, k, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 8: Rows<8>(n, k, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 7: Rows<7>(n, k, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 6: Rows<6>(n, k, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 5: Rows<5>(n, k, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 4: Rows<4>(n, k, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 3: Rows<3>(n, k, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 2: Rows<2>(n, k, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 1: Rows<1>(n, k, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    default: break;
  }
}

// The same with column tiles outside and row tiles inside: for Aᵀ·B, where B is the tall operand,
// each strip of two vectors' columns of a k block of B is read from memory once and then from L1.
void DirectColumnsOuter(int m, int n, int k, const float* a, int64_t sai, int64_t sap,
                        const float* b, float* c, bool acc) {
  for (int j = 0; j < n; j += 2 * kVec) {
    const int nr = std::min(2 * kVec, n - j);
    Direct(m, nr, k, a, sai, sap, b + j, n, c + j, n, acc);
  }
}

constexpr int64_t kSmallOperand = 32 * 1024;  // floats (128 KiB) of the operand kept in cache
constexpr int kKBlock = 128;                  // rows of k per block of C = Aᵀ·B (B block in L2)

}  // namespace

void GOAT_GEMM_NAME(bool ta, bool tb, int m, int n, int k, const float* A, const float* B, float* C, bool acc) {
  if (!ta && !tb && int64_t{k} * n <= kSmallOperand) {
    Direct(m, n, k, A, k, 1, B, n, C, n, acc);
    return;
  }
  if (ta && !tb && int64_t{m} * n <= kSmallOperand) {
    for (int p = 0; p < k || p == 0; p += kKBlock) {
      const int kb = std::min(kKBlock, k - p);
      DirectColumnsOuter(m, n, kb, A + int64_t{p} * m, 1, m, B + int64_t{p} * n, C, acc || p > 0);
    }
    return;
  }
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
