// The network core: finite-difference gradient checks for every layer and a whole recurrent
// policy stack, Adam, and safetensors I/O (round trip, malformed and fuzzed files).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <string>
#include <tuple>

#include "agents/nn/gemm.h"
#include "agents/nn/heads.h"
#include "agents/nn/layers.h"
#include "agents/nn/optim.h"
#include "agents/nn/safetensors.h"
#include "game/check.h"
#include "tests/support/nn_helpers.h"

namespace goat::nn {
namespace {

using testing::Dot;
using testing::Randomize;

struct Probe {
  std::string name;
  float* value;
  std::vector<float> grad;  // analytic, copied before probing
  int64_t n;
  Parameter* param = nullptr;  // touched after every change (layers cache derived weights)
};

Probe P(const std::string& name, Tensor& value, const Tensor& grad) {
  return Probe{name, value.data(), std::vector<float>(grad.data(), grad.data() + grad.size()),
               value.size()};
}
Probe P(const std::string& name, Parameter& p) {
  Probe probe = P(name, p.value, p.grad);
  probe.param = &p;
  return probe;
}

// Central differences on up to 30 coordinates of every probed tensor.
void ExpectGradients(const std::function<double()>& loss, std::vector<Probe> probes,
                     double eps = 1e-2, double tol = 2e-2) {
  Rng rng(99);
  for (auto& p : probes) {
    int checks = static_cast<int>(std::min<int64_t>(30, p.n));
    for (int c = 0; c < checks; ++c) {
      int64_t k = p.n <= 30 ? c : rng.Below(static_cast<uint32_t>(p.n));
      float old = p.value[k];
      auto touch = [&] {
        if (p.param) p.param->Touch();
      };
      p.value[k] = old + static_cast<float>(eps);
      touch();
      double up = loss();
      p.value[k] = old - static_cast<float>(eps);
      touch();
      double down = loss();
      p.value[k] = old;
      touch();
      double num = (up - down) / (2 * eps);
      double ana = p.grad[k];
      EXPECT_NEAR(ana, num, tol * std::max(1.0, std::fabs(num))) << p.name << "[" << k << "]";
    }
  }
}

TEST(NnGrad, Linear) {
  Rng rng(1);
  Linear lin(7, 5);
  lin.InitDefault(rng);
  Tensor x({4, 7}), r({4, 5}), y, dx;
  Randomize(x, rng);
  Randomize(r, rng);
  auto loss = [&] {
    lin.Forward(x, y);
    return Dot(y, r);
  };
  lin.ZeroGrad();
  loss();
  lin.Backward(r, &dx);
  ExpectGradients(loss, {P("x", x, dx), P("weight", lin.weight()), P("bias", *lin.bias())});
}

TEST(NnGrad, Conv2d3x3) {
  Rng rng(2);
  Conv2d3x3 conv(3, 4);
  conv.InitOrthogonal(std::sqrt(2.f), rng);
  Randomize(conv.Parameters()[1].second->value, rng, 0.1f);  // non-zero bias
  Tensor x({2, 5, 4, 3}), r({2, 5, 4, 4}), y, dx;
  Randomize(x, rng);
  Randomize(r, rng);
  auto loss = [&] {
    conv.Forward(x, y);
    return Dot(y, r);
  };
  conv.ZeroGrad();
  loss();
  conv.Backward(r, &dx);
  auto ps = conv.Parameters();
  ExpectGradients(loss, {P("x", x, dx), P("weight", *ps[0].second), P("bias", *ps[1].second)});
}

TEST(NnGrad, ConvBlocksOfSamplesMatchOneSampleAtATime) {
  // The layer works a block of whole samples at a time (about 256 cells: 12 samples of 5×4 here);
  // 30 samples (blocks of 12, 12, 6) must give what 30 separate one-sample passes give.
  Rng rng(4);
  Conv2d3x3 conv(3, 5);
  conv.InitOrthogonal(std::sqrt(2.f), rng);
  Randomize(conv.Parameters()[1].second->value, rng, 0.1f);
  const int N = 30, X = 5, Y = 4;
  Tensor x({N, X, Y, 3}), r({N, X, Y, 5}), y, dx;
  Randomize(x, rng);
  Randomize(r, rng);
  conv.ZeroGrad();
  conv.Forward(x, y);
  conv.Backward(r, &dx);
  const Tensor dw = conv.Parameters()[0].second->grad, db = conv.Parameters()[1].second->grad;
  conv.ZeroGrad();
  const int64_t in = X * Y * 3, out = X * Y * 5;
  for (int n = 0; n < N; ++n) {
    Tensor xn({1, X, Y, 3}), rn({1, X, Y, 5}), yn, dxn;
    std::copy_n(x.data() + n * in, in, xn.data());
    std::copy_n(r.data() + n * out, out, rn.data());
    conv.Forward(xn, yn);
    conv.Backward(rn, &dxn);
    for (int64_t i = 0; i < out; ++i) ASSERT_NEAR(yn[i], y[n * out + i], 1e-5) << n;
    for (int64_t i = 0; i < in; ++i) ASSERT_NEAR(dxn[i], dx[n * in + i], 1e-5) << n;
  }
  const Tensor& dw1 = conv.Parameters()[0].second->grad;
  const Tensor& db1 = conv.Parameters()[1].second->grad;
  for (int64_t i = 0; i < dw.size(); ++i) EXPECT_NEAR(dw1[i], dw[i], 1e-3);
  for (int64_t i = 0; i < db.size(); ++i) EXPECT_NEAR(db1[i], db[i], 1e-3);
}

TEST(NnGrad, ConvMatchesDirectConvolution) {
  // Zero padding and PyTorch's weight layout [out, in, kx, ky] on a channels-last input.
  Rng rng(3);
  Conv2d3x3 conv(2, 3);
  Randomize(conv.Parameters()[0].second->value, rng);
  Randomize(conv.Parameters()[1].second->value, rng);
  Tensor x({1, 4, 3, 2}), y;
  Randomize(x, rng);
  conv.Forward(x, y);
  const Tensor& w = conv.Parameters()[0].second->value;
  const Tensor& b = conv.Parameters()[1].second->value;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 3; ++j)
      for (int o = 0; o < 3; ++o) {
        double s = b[o];
        for (int c = 0; c < 2; ++c)
          for (int kx = 0; kx < 3; ++kx)
            for (int ky = 0; ky < 3; ++ky) {
              int si = i + kx - 1, sj = j + ky - 1;
              if (si < 0 || si >= 4 || sj < 0 || sj >= 3) continue;
              s += w[((o * 2 + c) * 3 + kx) * 3 + ky] * x[(si * 3 + sj) * 2 + c];
            }
        EXPECT_NEAR(y[(i * 3 + j) * 3 + o], s, 1e-5);
      }
}

TEST(NnGrad, ActivationsLayerNormFlatten) {
  Rng rng(4);
  Tensor x({3, 2, 2, 5}), r1, y, dx;
  Randomize(x, rng);
  ReLU relu;
  Tanh tanh_;
  LayerNorm ln(5);
  Randomize(ln.Parameters()[0].second->value, rng);
  Randomize(ln.Parameters()[1].second->value, rng);
  FlattenChannelsFirst flat;
  Tensor a, b, c, d;
  r1 = Tensor({3, 20});
  Randomize(r1, rng);
  auto loss = [&] {
    tanh_.Forward(x, a);
    ln.Forward(a, b);
    relu.Forward(b, c);
    flat.Forward(c, d);
    return Dot(d, r1);
  };
  ln.ZeroGrad();
  loss();
  Tensor dc, db, da;
  flat.Backward(r1, dc);
  relu.Backward(dc, db);
  ln.Backward(db, da);
  tanh_.Backward(da, dx);
  auto ps = ln.Parameters();
  ExpectGradients(loss,
                  {P("x", x, dx), P("ln.weight", *ps[0].second), P("ln.bias", *ps[1].second)});
  // Flatten order is (C, X, Y).
  Tensor img({1, 2, 3, 4}), f;
  for (int64_t i = 0; i < img.size(); ++i) img[i] = static_cast<float>(i);
  flat.Forward(img, f);
  // element (x=1, y=2, c=3) sits at c*X*Y + x*Y + y
  EXPECT_EQ(f[3 * 6 + 1 * 3 + 2], img[(1 * 3 + 2) * 4 + 3]);
}

TEST(NnGrad, GruSequenceWithMasksAndTruncation) {
  Rng rng(5);
  GRU gru(4, 3);
  gru.InitOrthogonal(rng);
  for (auto& [n, p] : gru.Parameters()) Randomize(p->value, rng, 0.5f);
  const int T = 5, B = 2;
  Tensor x({T, B, 4}), h0({B, 3}), ry({T, B, 3}), rh({B, 3}), y, hl, dx, dh0;
  Randomize(x, rng);
  Randomize(h0, rng);
  Randomize(ry, rng);
  Randomize(rh, rng);
  std::vector<float> masks(T * B, 1.f);
  masks[2 * B + 1] = 0;  // an episode starts at t=2 for sequence 1
  masks[0 * B + 0] = 0;  // and at t=0 for sequence 0
  auto loss = [&] {
    gru.ForwardSequence(x, h0, masks.data(), y, hl);
    return Dot(y, ry) + Dot(hl, rh);
  };
  gru.ZeroGrad();
  loss();
  gru.BackwardSequence(ry, &rh, &dx, &dh0);
  std::vector<Probe> probes = {P("x", x, dx), P("h0", h0, dh0)};
  for (auto& [n, p] : gru.Parameters()) probes.push_back(P(n, *p));
  ExpectGradients(loss, probes);
  // A zero mask at t=0 cuts the dependence on h0 for that sequence.
  for (int k = 0; k < 3; ++k) EXPECT_EQ(dh0[k], 0.f);
  EXPECT_NE(dh0[3], 0.f);
  // Step equals one step of the sequence (sequence 1 is unmasked at t=0).
  loss();
  Tensor x0({B, 4}), h1;
  std::copy(x.data(), x.data() + B * 4, x0.data());
  gru.Step(x0, h0, h1);
  for (int k = 3; k < B * 3; ++k) EXPECT_NEAR(h1[k], y[k], 1e-6);
}

TEST(NnGrad, CategoricalHead) {
  Rng rng(6);
  Tensor logits({4, 6}), logp, dlogits;
  Randomize(logits, rng);
  std::vector<uint8_t> mask(24, 1);
  mask[5] = 0;
  mask[6 + 2] = 0;
  int actions[4] = {1, 3, 5, 0};
  float wa[4] = {0.3f, -1.2f, 0.7f, 2.0f}, we[4] = {0.5f, 0.1f, -0.4f, 1.0f};
  auto loss = [&] {
    MaskedLogSoftmax(logits, mask.data(), logp);
    float la[4], h[4];
    CategoricalStats(logp, actions, la, h);
    double s = 0;
    for (int b = 0; b < 4; ++b) s += wa[b] * la[b] + we[b] * h[b];
    return s;
  };
  loss();
  CategoricalBackward(logp, actions, wa, we, dlogits);
  EXPECT_EQ(dlogits[5], 0.f);  // masked logits get no gradient
  ExpectGradients(loss, {P("logits", logits, dlogits)}, 1e-3, 2e-2);
  // Sampling never picks a masked action and follows the probabilities.
  Rng s(1);
  int counts[6] = {};
  for (int k = 0; k < 20000; ++k) counts[SampleCategorical(logp.data(), 6, s)]++;
  EXPECT_EQ(counts[5], 0);
  for (int a = 0; a < 5; ++a) EXPECT_NEAR(counts[a] / 20000.0, std::exp(logp[a]), 0.015);
}

TEST(NnGrad, GaussianHead) {
  Rng rng(7);
  Tensor mean({3, 2}), log_std({3, 2}), x({3, 2}), dm, ds;
  Randomize(mean, rng);
  Randomize(log_std, rng, 0.3f);
  Randomize(x, rng);
  float wl[3] = {1.0f, -0.5f, 0.25f}, we[3] = {0.2f, 0.3f, -0.1f};
  auto loss = [&] {
    float lp[3], h[3];
    GaussianStats(mean, log_std, x, lp, h);
    double s = 0;
    for (int b = 0; b < 3; ++b) s += wl[b] * lp[b] + we[b] * h[b];
    return s;
  };
  GaussianBackward(mean, log_std, x, wl, we, dm, ds);
  ExpectGradients(loss, {P("mean", mean, dm), P("log_std", log_std, ds)}, 1e-3);
  float lp;
  Tensor m1({1, 1}), s1({1, 1}), x1({1, 1});
  x1[0] = 1.f;
  GaussianStats(m1, s1, x1, &lp, nullptr);
  EXPECT_NEAR(lp, -0.5 - 0.9189385332, 1e-6);
}

// The cooperator's shape in small: CNN → flatten → Linear/ReLU/LayerNorm → GRU → LayerNorm →
// categorical logits, gradients through all of it to every parameter.
TEST(NnGrad, WholeRecurrentPolicyStack) {
  Rng rng(8);
  const int T = 3, B = 2, X = 4, Y = 3, C = 5, H = 6;
  Conv2d3x3 conv(C, 4);
  FlattenChannelsFirst flat;
  Linear fc(4 * X * Y, H);
  ReLU relu;
  LayerNorm ln1(H), ln2(H);
  GRU gru(H, H);
  Linear head(H, 6);
  ReLU crelu;
  conv.InitOrthogonal(std::sqrt(2.f), rng);
  fc.InitOrthogonal(std::sqrt(2.f), rng);
  gru.InitOrthogonal(rng);
  head.InitOrthogonal(1.f, rng);
  for (Module* m : std::initializer_list<Module*>{&ln1, &ln2, &gru})
    for (auto& [n, p] : m->Parameters()) Randomize(p->value, rng, 0.5f);
  Tensor obs({T * B, X, Y, C}), h0({B, H});
  Randomize(obs, rng);
  Randomize(h0, rng);
  int actions[T * B] = {0, 1, 2, 3, 4, 5};
  std::vector<float> masks = {1, 1, 0, 1, 1, 1};
  Tensor a1, a2, a3, a4, a5, a6, a7, a6b_, hl, logits, logp;
  auto forward = [&] {
    conv.Forward(obs, a1);
    crelu.Forward(a1, a2);
    flat.Forward(a2, a3);
    fc.Forward(a3, a4);
    relu.Forward(a4, a5);
    ln1.Forward(a5, a6);
    a6.Resize({T, B, H});
    gru.ForwardSequence(a6, h0, masks.data(), a7, hl);
    a7.Resize({T * B, H});
    ln2.Forward(a7, a6b_);
    head.Forward(a6b_, logits);
    MaskedLogSoftmax(logits, nullptr, logp);
    float la[T * B], h[T * B];
    CategoricalStats(logp, actions, la, h);
    double s = 0;
    for (int k = 0; k < T * B; ++k) s += la[k] + 0.1 * h[k];
    return s;
  };
  std::vector<Module*> mods = {&conv, &fc, &ln1, &gru, &ln2, &head};
  for (Module* m : mods) m->ZeroGrad();
  forward();
  std::vector<float> ones(T * B, 1.f), tenth(T * B, 0.1f);
  Tensor d_logits, d1, d2, d3, d4, d5, d6, d7, d8, dobs;
  CategoricalBackward(logp, actions, ones.data(), tenth.data(), d_logits);
  head.Backward(d_logits, &d1);
  ln2.Backward(d1, d2);
  d2.Resize({T, B, H});
  gru.BackwardSequence(d2, nullptr, &d3, nullptr);
  d3.Resize({T * B, H});
  ln1.Backward(d3, d4);
  relu.Backward(d4, d5);
  fc.Backward(d5, &d6);
  flat.Backward(d6, d7);
  crelu.Backward(d7, d8);
  conv.Backward(d8, &dobs);
  std::vector<Probe> probes = {P("obs", obs, dobs)};
  for (Module* m : mods)
    for (auto& [n, p] : m->Parameters()) probes.push_back(P(n, *p));
  ExpectGradients(forward, probes, 1e-2, 3e-2);
}

void ExpectEveryKernelMatchesANaiveProduct(int m, int n, int k);

TEST(Gemm, EveryKernelMatchesANaiveProduct) {
  // Shapes for both paths: register tiles with row and column tails, k blocks of Aᵀ·B, and Eigen.
  for (auto [m, n, k] : {std::tuple{37, 19, 53}, {600, 40, 144}, {16, 288, 700}, {5, 7, 0},
                         {300, 200, 250}}) {
    SCOPED_TRACE(std::to_string(m) + "x" + std::to_string(n) + "x" + std::to_string(k));
    ExpectEveryKernelMatchesANaiveProduct(m, n, k);
  }
  std::printf("  GEMM kernel in use: %s\n", GemmKernel());
}

void ExpectEveryKernelMatchesANaiveProduct(int m, int n, int k) {
  Rng rng(12);
  std::vector<float> a(m * k), b(k * n), c0(m * n, 0.5f);
  for (auto& x : a) x = StandardNormal(rng);
  for (auto& x : b) x = StandardNormal(rng);
  int ran = 0;
  for (const char* kernel : {"generic", "avx2", "avx512"})
    for (int ta = 0; ta < 2; ++ta)
      for (int tb = 0; tb < 2; ++tb)
        for (int acc = 0; acc < 2; ++acc) {
          std::vector<float> c = c0;
          if (!GemmWith(kernel, ta, tb, m, n, k, a.data(), b.data(), c.data(), acc)) continue;
          ++ran;
          for (int i = 0; i < m; ++i)
            for (int j = 0; j < n; ++j) {
              double s = acc ? 0.5 : 0.0;
              for (int p = 0; p < k; ++p)
                s += static_cast<double>(ta ? a[p * m + i] : a[i * k + p]) *
                     (tb ? b[j * k + p] : b[p * n + j]);
              ASSERT_NEAR(c[i * n + j], s, 1e-3)
                  << kernel << " ta " << ta << " tb " << tb << " acc " << acc;
            }
        }
  EXPECT_GE(ran, 8);  // at least the generic kernel
}

// x rounded to bfloat16, round to nearest even (what VDPBF16PS's operands hold).
float Bf16(float x) {
  uint32_t u;
  std::memcpy(&u, &x, 4);
  u = (u + 0x7FFFu + ((u >> 16) & 1u)) & 0xFFFF0000u;
  float r;
  std::memcpy(&r, &u, 4);
  return r;
}

TEST(Gemm, Bf16MatchesTheProductOfRoundedOperands) {
  // Against a double product of the bf16-rounded operands: what is left is fp32 accumulation, so
  // a packing or masking mistake (a wrong pair, a stale tail column) shows far above the tolerance.
  if (!Bf16Supported()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  Rng rng(5);
  for (auto [m, n, k] : {std::tuple{37, 19, 53}, {600, 40, 144}, {64, 234, 700}, {5, 7, 0},
                         {3, 1, 1}, {9, 17, 2}, {300, 64, 288}, {8, 33, 255}, {513, 31, 9},
                         {100, 16, 30}, {45, 5, 31}}) {
    SCOPED_TRACE(std::to_string(m) + "x" + std::to_string(n) + "x" + std::to_string(k));
    std::vector<float> a(m * k), b(k * n), c0(m * n, 0.5f);
    for (auto& x : a) x = StandardNormal(rng);
    for (auto& x : b) x = StandardNormal(rng);
    for (int ta = 0; ta < 2; ++ta)
      for (int acc = 0; acc < 2; ++acc) {
        std::vector<float> c = c0;
        ASSERT_TRUE(GemmBf16(ta, m, n, k, a.data(), b.data(), c.data(), acc));
        for (int i = 0; i < m; ++i)
          for (int j = 0; j < n; ++j) {
            double s = acc ? 0.5 : 0.0, mag = 1.0;
            for (int p = 0; p < k; ++p) {
              const double t = static_cast<double>(Bf16(ta ? a[p * m + i] : a[i * k + p])) * Bf16(b[p * n + j]);
              s += t;
              mag += std::fabs(t);
            }
            ASSERT_NEAR(c[i * n + j], s, 1e-6 * mag) << "ta " << ta << " acc " << acc << " at " << i << "," << j;
          }
      }
  }
}

TEST(Gemm, Bf16PrecisionRoutesOnlyThinProductsAndIsOffByDefault) {
  EXPECT_EQ(CurrentGemmPrecision(), GemmPrecision::kFp32);
  if (!Bf16Supported()) {
    EXPECT_FALSE(SetGemmPrecision(GemmPrecision::kBf16));
    EXPECT_EQ(CurrentGemmPrecision(), GemmPrecision::kFp32);
    GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  }
  Rng rng(6);
  const int m = 200, n = 32, k = 90;
  std::vector<float> a(m * k), b(k * n), fp(m * n), bf(m * n), direct(m * n);
  for (auto& x : a) x = StandardNormal(rng);
  for (auto& x : b) x = StandardNormal(rng);
  Gemm(false, false, m, n, k, a.data(), b.data(), fp.data(), false);
  ASSERT_TRUE(SetGemmPrecision(GemmPrecision::kBf16));
  Gemm(false, false, m, n, k, a.data(), b.data(), bf.data(), false);
  // A transposed B is never routed to bf16.
  std::vector<float> bt(n * k), t1(m * n), t2(m * n);
  for (int p = 0; p < k; ++p)
    for (int j = 0; j < n; ++j) bt[j * k + p] = b[p * n + j];
  Gemm(false, true, m, n, k, a.data(), bt.data(), t1.data(), false);
  SetGemmPrecision(GemmPrecision::kFp32);
  Gemm(false, true, m, n, k, a.data(), bt.data(), t2.data(), false);
  GemmBf16(false, m, n, k, a.data(), b.data(), direct.data(), false);
  EXPECT_EQ(bf, direct);
  EXPECT_NE(bf, fp);
  EXPECT_EQ(t1, t2);
  double worst = 0;
  for (int i = 0; i < m * n; ++i) worst = std::max(worst, std::fabs(double{bf[i]} - fp[i]));
  EXPECT_LT(worst, 0.3);  // sums of 90 unit-normal products rounded to 8-bit mantissas
  EXPECT_EQ(CurrentGemmPrecision(), GemmPrecision::kFp32);
}

TEST(Optim, AdamFollowsPyTorch) {
  // One parameter, constant gradient: the first step moves by lr·g/(|g| + eps') (bias-corrected).
  struct One : Module {
    One() { p = &AddParameter("p", {2}); }
    Parameter* p;
  } m;
  m.p->value[0] = 1.f;
  m.p->value[1] = -2.f;
  Adam adam(m.Parameters(), AdamOptions{0.1f, 0.9f, 0.999f, 1e-8f, 0.f});
  m.p->grad[0] = 0.5f;
  m.p->grad[1] = -3.f;
  adam.Step();
  EXPECT_NEAR(m.p->value[0], 0.9f, 1e-6);
  EXPECT_NEAR(m.p->value[1], -1.9f, 1e-6);
  // Second step, PyTorch formula by hand.
  m.p->grad[0] = 0.1f;
  adam.Step();
  double m1 = 0.9 * 0.05 + 0.1 * 0.1, v1 = 0.999 * 0.00025 + 0.001 * 0.01;
  double expect = 0.9 - 0.1 / (1 - 0.81) * m1 / (std::sqrt(v1) / std::sqrt(1 - 0.998001) + 1e-8);
  EXPECT_NEAR(m.p->value[0], expect, 1e-6);
  auto state = adam.StateDict();
  EXPECT_EQ(state.at("step")[0], 2.f);
  Adam other(m.Parameters(), AdamOptions{0.1f});
  other.LoadStateDict(state);
  EXPECT_EQ(other.steps(), 2);
}

TEST(Optim, ClipGradNorm) {
  struct Two : Module {
    Two() {
      a = &AddParameter("a", {1});
      b = &AddParameter("b", {1});
    }
    Parameter *a, *b;
  } m;
  m.a->grad[0] = 3;
  m.b->grad[0] = 4;
  EXPECT_FLOAT_EQ(ClipGradNorm(m.Parameters(), 10.f), 5.f);
  EXPECT_FLOAT_EQ(m.a->grad[0], 3.f);
  EXPECT_FLOAT_EQ(ClipGradNorm(m.Parameters(), 1.f), 5.f);
  EXPECT_NEAR(GradNorm(m.Parameters()), 1.f, 1e-5);
}

TEST(Init, OrthogonalRowsAreOrthonormal) {
  Rng rng(9);
  for (auto shape : std::vector<std::vector<int>>{{8, 5}, {5, 8}, {4, 3, 3, 3}}) {
    Tensor w(shape);
    InitOrthogonal(w, 2.f, rng);
    const int rows = w.dim(0);
    const int64_t cols = w.size() / rows;
    Matrix m = w.Mat(rows);
    Matrix g = rows <= cols ? Matrix(m * m.transpose()) : Matrix(m.transpose() * m);
    for (int i = 0; i < g.rows(); ++i)
      for (int j = 0; j < g.cols(); ++j) EXPECT_NEAR(g(i, j), i == j ? 4.f : 0.f, 1e-4);
  }
}

TEST(Safetensors, RoundTripAndModuleState) {
  Rng rng(10);
  Linear a(3, 2), b(3, 2);
  a.InitDefault(rng);
  std::string path = ::testing::TempDir() + "/lin.safetensors";
  WriteSafetensors(path, a.State(), {{"format", "pt"}});
  SafetensorsFile f = ReadSafetensors(path);
  EXPECT_EQ(f.metadata.at("format"), "pt");
  b.LoadState(f.tensors);
  Tensor x({1, 3}), ya, yb;
  Randomize(x, rng);
  a.Forward(x, ya);
  b.Forward(x, yb);
  for (int k = 0; k < 2; ++k) EXPECT_EQ(ya[k], yb[k]);
  // Wrong shapes and names are refused with a message naming the parameter.
  Linear c(4, 2);
  try {
    c.LoadState(f.tensors);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("'weight' has shape [2, 3]"), std::string::npos)
        << e.what();
  }
  auto extra = f.tensors;
  extra["other"] = Tensor({1});
  EXPECT_THROW(b.LoadState(extra), InputError);
  auto missing = f.tensors;
  missing.erase("bias");
  EXPECT_THROW(b.LoadState(missing), InputError);
}

std::string Header(const std::string& json, const std::string& data) {
  std::string out(8, '\0');
  uint64_t n = json.size();
  for (int i = 0; i < 8; ++i) out[i] = static_cast<char>((n >> (8 * i)) & 0xFF);
  return out + json + data;
}

TEST(Safetensors, MalformedFilesGiveClearErrors) {
  std::string four(4, '\0');
  struct Case {
    std::string bytes;
    const char* expect;
  } cases[] = {
      {"", "truncated"},
      {"abc", "truncated"},
      {Header("{}", "").substr(0, 9), "truncated"},
      {Header("not json", ""), "not valid JSON"},
      {Header("[]", ""), "must be a JSON object"},
      {Header(R"({"w": 3})", ""), "entry must be an object"},
      {Header(R"({"w": {"dtype": "F16", "shape": [1], "data_offsets": [0, 2]}})", "xx"),
       "dtype F16 is not supported"},
      {Header(R"({"w": {"shape": [1], "data_offsets": [0, 4]}})", four), "missing dtype"},
      {Header(R"({"w": {"dtype": "F32", "data_offsets": [0, 4]}})", four), "missing shape"},
      {Header(R"({"w": {"dtype": "F32", "shape": [-1], "data_offsets": [0, 4]}})", four),
       "non-negative"},
      {Header(R"({"w": {"dtype": "F32", "shape": [1], "data_offsets": [0]}})", four),
       "data_offsets must be"},
      {Header(R"({"w": {"dtype": "F32", "shape": [1], "data_offsets": [4, 0]}})", four),
       "begin > end"},
      {Header(R"({"w": {"dtype": "F32", "shape": [1], "data_offsets": [0, 8]}})", four),
       "run past the end"},
      {Header(R"({"w": {"dtype": "F32", "shape": [2], "data_offsets": [0, 4]}})", four),
       "needs 8 bytes"},
      {Header(R"({"w": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4], "x": 1}})", four),
       "unknown key"},
      {Header(
           R"({"a": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4]}, "b": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4]}})",
           four),
       "overlaps"},
      {Header(R"({"a": {"dtype": "F32", "shape": [1], "data_offsets": [4, 8]}})", four + four),
       "gap"},
      {Header(R"({"a": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4]}})", four + four),
       "after the last tensor"},
      {Header(R"({"__metadata__": {"k": 1}})", ""), "must be a string"},
      {std::string("\xff\xff\xff\xff\xff\xff\xff\x7f", 8) + "{}", "larger than 100 MiB"},
  };
  for (const auto& c : cases) {
    try {
      ParseSafetensors(c.bytes, "m.safetensors");
      ADD_FAILURE() << "accepted: " << c.expect;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(c.expect), std::string::npos) << e.what();
      EXPECT_EQ(std::string(e.what()).rfind("m.safetensors: ", 0), 0u);
    }
  }
  EXPECT_THROW(ReadSafetensors("/nonexistent/model.safetensors"), InputError);
}

TEST(Safetensors, FuzzedFilesNeverCrash) {
  Rng rng(11);
  std::map<std::string, Tensor> t;
  t["a.weight"] = Tensor({3, 4}, 0.5f);
  t["a.bias"] = Tensor({4}, -1.f);
  t["z"] = Tensor({0});
  std::string good = SerializeSafetensors(t, {{"arch", "test"}});
  EXPECT_EQ(ParseSafetensors(good, "good").tensors.size(), 3u);
  // Every truncation.
  for (size_t n = 0; n < good.size(); ++n)
    EXPECT_THROW(ParseSafetensors(good.substr(0, n), "cut"), InputError) << n;
  // Random byte edits: accepted or InputError, nothing else.
  for (int round = 0; round < 3000; ++round) {
    std::string b = good;
    int edits = 1 + static_cast<int>(rng.Below(4));
    for (int e = 0; e < edits; ++e)
      b[rng.Below(static_cast<uint32_t>(b.size()))] = static_cast<char>(rng.Below(256));
    try {
      ParseSafetensors(b, "fuzz");
    } catch (const InputError&) {
    }
  }
}

}  // namespace
}  // namespace goat::nn

namespace goat::nn {
namespace {

// Row views share storage; copies of views own theirs; a view cannot grow.
TEST(TensorView, RowsShareStorageCopiesOwnAndViewsCannotGrow) {
  Tensor t({4, 3});
  for (int64_t i = 0; i < t.size(); ++i) t[i] = static_cast<float>(i);
  Tensor v = Tensor::RowsView(t, 1, 2);
  EXPECT_TRUE(v.is_view());
  EXPECT_EQ(v.shape(), (std::vector<int>{2, 3}));
  EXPECT_EQ(v.data(), t.data() + 3);
  EXPECT_EQ(v[0], 3.f);
  t[3] = 30.f;
  EXPECT_EQ(v[0], 30.f);
  Tensor copy = v;
  EXPECT_FALSE(copy.is_view());
  EXPECT_NE(copy.data(), v.data());
  t[3] = 3.f;
  EXPECT_EQ(copy[0], 30.f);
  Tensor moved = std::move(v);
  EXPECT_TRUE(moved.is_view());
  EXPECT_EQ(moved.data(), t.data() + 3);
  EXPECT_DEATH(moved.Resize({3, 3}), "a view cannot grow");
  moved.Resize({1, 3});  // shrinking keeps the view
  EXPECT_EQ(moved.size(), 3);
  EXPECT_DEATH(Tensor::RowsView(t, 3, 2), "rows out of range");
  Tensor owned({1});
  owned = moved;  // assignment from a view copies
  EXPECT_FALSE(owned.is_view());
  EXPECT_EQ(owned.size(), 3);
}

}  // namespace
}  // namespace goat::nn
