// Compiled with AVX-512 F/BW/VL/DQ and BF16; only called when the CPU has AVX512_BF16.
//
// The convolutions' thin products (see gemm_impl.inc) in mixed precision: both operands are
// rounded to bfloat16 (round to nearest even) and multiplied with VDPBF16PS, which adds the
// products of two neighbouring k terms into an fp32 accumulator per instruction — twice the
// multiply-adds per instruction of an fp32 FMA. Accumulation stays fp32 throughout.
//
// Operands are packed so that the two k terms of a pair sit side by side: B (and A where k is
// its tall dimension) as "pair rows" — row p2 holds, for every column j, (x[2·p2][j],
// x[2·p2 + 1][j]) — and A, where it is m×k row-major, simply as bf16 rows (its pairs already
// touch). The tile kernel keeps 8 rows × 32 columns of C in 16 registers, broadcasts one pair of
// A per row and loads 16 columns × 2 k of B per vector. Columns past n are padded with zeros and
// stored under a mask, so there is no scalar tail; an odd k gets a zero term.
#include <immintrin.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <vector>

namespace goat::nn::kernels {

namespace {

constexpr int kRows = 8;          // rows of C per tile (16 where C has one vector of columns)
constexpr int kLanes = 16;        // fp32 lanes per vector = columns per vector of B pairs
constexpr int kRowBlock = 256;    // rows of a row-major A converted at once (stays in L1/L2)
constexpr int kKBlock = 256;      // rows of k per block of C = Aᵀ·B

struct Scratch {
  std::vector<uint32_t> a, b;  // packed pairs (two bf16 per element)
};
Scratch& Buffers() {
  thread_local Scratch s;
  return s;
}

inline __mmask16 TailMask(int cols) {
  return cols >= kLanes ? static_cast<__mmask16>(0xFFFF) : static_cast<__mmask16>((1u << cols) - 1u);
}

// 16 floats (fewer under a mask, the rest zero) → 16 bf16.
inline __m256i Convert(const float* p, int cols) {
  const __m512 v = _mm512_maskz_loadu_ps(TailMask(cols), p);
  return reinterpret_cast<__m256i>(_mm512_cvtneps_pbh(v));
}

// Pair rows of a row-major rows×cols matrix (leading dimension ld): dst[p2·dst_ld + j] holds
// (x[2·p2][j], x[2·p2 + 1][j]) for j < cols, zero for cols ≤ j < dst_ld and for the missing
// partner of an odd last row. dst_ld is a multiple of 16.
void PackPairRows(const float* x, int64_t ld, int rows, int cols, uint32_t* dst, int dst_ld) {
  const __m512i interleave = _mm512_set_epi16(31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8,
                                              23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
  const int pairs = (rows + 1) / 2;
  for (int p2 = 0; p2 < pairs; ++p2) {
    const float* r0 = x + 2 * p2 * ld;
    const bool has_second = 2 * p2 + 1 < rows;
    uint32_t* out = dst + static_cast<int64_t>(p2) * dst_ld;
    for (int j = 0; j < dst_ld; j += kLanes) {
      const int left = std::max(0, cols - j);
      const __m256i lo = Convert(r0 + j, left);
      const __m256i hi = has_second ? Convert(r0 + ld + j, left) : _mm256_setzero_si256();
      const __m512i both = _mm512_inserti64x4(_mm512_castsi256_si512(lo), hi, 1);
      _mm512_storeu_si512(out + j, _mm512_permutexvar_epi16(interleave, both));
    }
  }
}

// bf16 rows of a row-major rows×cols matrix, each padded with zeros to an even length (dst_ld
// pairs per row).
void PackRows(const float* x, int64_t ld, int rows, int cols, uint32_t* dst, int dst_ld) {
  for (int r = 0; r < rows; ++r) {
    uint16_t* out = reinterpret_cast<uint16_t*>(dst + static_cast<int64_t>(r) * dst_ld);
    const float* in = x + r * ld;
    int j = 0;
    for (; j < cols; j += kLanes) {
      const int n = std::min(kLanes, cols - j);
      _mm256_mask_storeu_epi16(out + j, static_cast<__mmask16>((1u << n) - 1u), Convert(in + j, n));
    }
    if (cols % 2) out[cols] = 0;
  }
}

// C[MR × 16·NV] (=|+=) Σ_p2 a(r, p2)·B[p2, :] with a(r, p2) = a[r·sai + p2·sap] (one pair), B as
// pair rows (ldb pairs per row). The last vector stores only `last` columns.
template <int MR, int NV>
inline void Tile(int k2, const uint32_t* a, int64_t sai, int64_t sap, const uint32_t* b, int64_t ldb,
                 float* c, int64_t ldc, bool acc, __mmask16 last) {
  __m512 s[MR][NV];
  for (int r = 0; r < MR; ++r)
    for (int v = 0; v < NV; ++v) s[r][v] = _mm512_setzero_ps();
  for (int p = 0; p < k2; ++p) {
    __m512bh bv[NV];
    for (int v = 0; v < NV; ++v)
      bv[v] = reinterpret_cast<__m512bh>(_mm512_loadu_si512(b + p * ldb + kLanes * v));
    const uint32_t* ap = a + p * sap;
    for (int r = 0; r < MR; ++r) {
      const __m512bh x = reinterpret_cast<__m512bh>(_mm512_set1_epi32(static_cast<int>(ap[r * sai])));
      for (int v = 0; v < NV; ++v) s[r][v] = _mm512_dpbf16_ps(s[r][v], x, bv[v]);
    }
  }
  for (int r = 0; r < MR; ++r)
    for (int v = 0; v < NV; ++v) {
      float* out = c + r * ldc + kLanes * v;
      const __mmask16 m = v == NV - 1 ? last : static_cast<__mmask16>(0xFFFF);
      const __m512 prev = acc ? _mm512_maskz_loadu_ps(m, out) : _mm512_setzero_ps();
      _mm512_mask_storeu_ps(out, m, _mm512_add_ps(prev, s[r][v]));
    }
}

template <int MR>
void Rows(int n, int k2, const uint32_t* a, int64_t sai, int64_t sap, const uint32_t* b, int64_t ldb,
          float* c, int64_t ldc, bool acc) {
  int j = 0;
  for (; j + 2 * kLanes <= n; j += 2 * kLanes)
    Tile<MR, 2>(k2, a, sai, sap, b + j, ldb, c + j, ldc, acc, 0xFFFF);
  if (j + kLanes < n) {
    Tile<MR, 2>(k2, a, sai, sap, b + j, ldb, c + j, ldc, acc, TailMask(n - j - kLanes));
  } else if (j < n) {
    Tile<MR, 1>(k2, a, sai, sap, b + j, ldb, c + j, ldc, acc, TailMask(n - j));
  }
}

// C[m×n] (=|+=) A·B over k2 pairs: A addressed by pair strides, B as pair rows.
void Direct(int m, int n, int k2, const uint32_t* a, int64_t sai, int64_t sap, const uint32_t* b,
            int64_t ldb, float* c, int64_t ldc, bool acc) {
  int i = 0;
  // One vector of columns: tiles of 16 rows, so that 16 accumulators hide the instruction's latency.
  if (n <= kLanes)
    for (; i + 2 * kRows <= m; i += 2 * kRows)
      Rows<2 * kRows>(n, k2, a + i * sai, sai, sap, b, ldb, c + i * ldc, ldc, acc);
  for (; i + kRows <= m; i += kRows) Rows<kRows>(n, k2, a + i * sai, sai, sap, b, ldb, c + i * ldc, ldc, acc);
  const uint32_t* ai = a + i * sai;
  float* ci = c + i * ldc;
  switch (m - i) {
    case 7: Rows<7>(n, k2, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 6: Rows<6>(n, k2, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 5: Rows<5>(n, k2, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 4: Rows<4>(n, k2, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 3: Rows<3>(n, k2, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 2: Rows<2>(n, k2, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    case 1: Rows<1>(n, k2, ai, sai, sap, b, ldb, ci, ldc, acc); break;
    default: break;
  }
}

int RoundUp(int x, int to) { return (x + to - 1) / to * to; }

}  // namespace

// C[m×n] (=|+=) op(A)·B (B row-major k×n; A m×k, or k×m when ta) with bf16 operands and fp32
// accumulation.
void GemmBf16(bool ta, int m, int n, int k, const float* A, const float* B, float* C, bool acc) {
  Scratch& s = Buffers();
  const int nld = RoundUp(n, kLanes);
  if (!ta) {
    // B once as pair rows; A a block of rows at a time as bf16 rows.
    const int k2 = (k + 1) / 2;
    s.b.resize(static_cast<size_t>(k2) * nld);
    PackPairRows(B, n, k, n, s.b.data(), nld);
    s.a.resize(static_cast<size_t>(kRowBlock) * k2);
    for (int i = 0; i < m; i += kRowBlock) {
      const int rows = std::min(kRowBlock, m - i);
      PackRows(A + static_cast<int64_t>(i) * k, k, rows, k, s.a.data(), k2);
      Direct(rows, n, k2, s.a.data(), k2, 1, s.b.data(), nld, C + static_cast<int64_t>(i) * n, n, acc);
    }
    return;
  }
  // Aᵀ·B: k (the tall dimension of both) in blocks; both operands of a block as pair rows.
  const int mld = RoundUp(m, kLanes);
  s.a.resize(static_cast<size_t>(kKBlock / 2) * mld);
  s.b.resize(static_cast<size_t>(kKBlock / 2) * nld);
  for (int p = 0; p < k || p == 0; p += kKBlock) {
    const int kb = std::min(kKBlock, k - p);
    const int k2 = (kb + 1) / 2;
    PackPairRows(A + static_cast<int64_t>(p) * m, m, kb, m, s.a.data(), mld);
    PackPairRows(B + static_cast<int64_t>(p) * n, n, kb, n, s.b.data(), nld);
    Direct(m, n, k2, s.a.data(), 1, mld, s.b.data(), nld, C, n, acc || p > 0);
  }
}

}  // namespace goat::nn::kernels
