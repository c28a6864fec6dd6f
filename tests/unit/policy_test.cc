// The spec's networks: parameter counts, gradients end to end, Step ≡ sequence, save → load.
#include "agents/policy.h"

#include <gtest/gtest.h>

#include <cmath>

#include "agents/nn/heads.h"
#include "agents/nn/safetensors.h"
#include "game/check.h"
#include "tests/support/nn_helpers.h"

namespace goat::agents {
namespace {

using nn::Tensor;

using testing::Dot;
using testing::Randomize;

TEST(Policy, ParameterCountsMatchThePaperNetworks) {
  // algorithms §2.1.1 states actor 160,134 / 139,654 and critic 167,873 / 147,393 (CC 8×5 / MSC
  // 6×5); its own layer table (three Linear+ReLU+LayerNorm rows and a LayerNorm after the GRU) adds
  // 4 × LayerNorm(64) = 512 parameters to each. The table is what is built; the stated counts are
  // the table without its LayerNorms.
  const int kLayerNorms = 4 * 2 * 64;
  RecurrentNet cc_actor({8, 5, 26, 64, 6, true, 0.01f}), msc_actor({6, 5, 26, 64, 6, true, 0.01f});
  RecurrentNet cc_critic({8, 5, 54, 64, 1, true, 1.f}), msc_critic({6, 5, 54, 64, 1, true, 1.f});
  EXPECT_EQ(cc_actor.NumParameters(), 160134 + kLayerNorms);
  EXPECT_EQ(msc_actor.NumParameters(), 139654 + kLayerNorms);
  EXPECT_EQ(cc_critic.NumParameters(), 167873 + kLayerNorms);
  EXPECT_EQ(msc_critic.NumParameters(), 147393 + kLayerNorms);
  // VAE decoder ≈ 1.10M (CC) / 1.02M (MSC) parameters (§2.4.2).
  LatentRecurrentActor dec_cc(26, 8, 5, 16, 6), dec_msc(26, 6, 5, 16, 6);
  EXPECT_NEAR(dec_cc.NumParameters() / 1e6, 1.10, 0.01);
  EXPECT_NEAR(dec_msc.NumParameters() / 1e6, 1.02, 0.01);
  MlpPolicy bc;
  EXPECT_EQ(bc.NumParameters(),
            2 * 96 + 96 * 64 + 64 + 2 * 64 + 64 * 64 + 64 + 2 * 64 + 64 * 6 + 6);
}

// Finite differences through a whole network on a few coordinates of every parameter.
template <typename Loss>
void CheckAllParameters(nn::Module& m, Loss&& loss, double eps = 1e-3, double tol = 3e-2) {
  Rng rng(3);
  for (auto& [name, p] : m.Parameters()) {
    std::vector<float> g(p->grad.data(), p->grad.data() + p->grad.size());
    for (int c = 0; c < 4; ++c) {
      int64_t k = rng.Below(static_cast<uint32_t>(p->value.size()));
      float old = p->value[k];
      p->value[k] = old + static_cast<float>(eps);
      p->Touch();
      double up = loss();
      p->value[k] = old - static_cast<float>(eps);
      p->Touch();
      double down = loss();
      p->value[k] = old;
      p->Touch();
      double num = (up - down) / (2 * eps);
      EXPECT_NEAR(g[k], num, tol * std::max(1.0, std::fabs(num))) << name << "[" << k << "]";
    }
  }
}

TEST(Policy, RecurrentNetGradients) {
  Rng rng(1);
  for (bool recurrent : {true, false}) {
    RecurrentNet net({4, 3, 5, 8, 6, recurrent, 1.f});
    net.Init(rng);
    const int T = 3, B = 2;
    Tensor obs({T * B, 4, 3, 5}), h0({B, 8}), r({T * B, 6});
    Randomize(obs, rng);
    Randomize(h0, rng);
    Randomize(r, rng);
    std::vector<float> masks = {1, 1, 1, 0, 1, 1};
    auto loss = [&] { return Dot(net.ForwardSequence(obs, T, h0, masks.data()), r); };
    net.ZeroGrad();
    loss();
    net.BackwardSequence(r);
    CheckAllParameters(net, loss);
  }
}

TEST(Policy, MlpAndLatentActorGradients) {
  Rng rng(2);
  MlpPolicy bc(10, 8, 6);
  bc.Init(rng);
  Tensor x({5, 10}), r({5, 6});
  Randomize(x, rng);
  Randomize(r, rng);
  auto loss = [&] { return Dot(bc.Forward(x), r); };
  bc.ZeroGrad();
  loss();
  bc.Backward(r);
  CheckAllParameters(bc, loss);

  LatentRecurrentActor vae(4, 3, 3, 6, 5, 8);
  vae.Init(rng);
  const int T = 3, B = 2;
  Tensor obs({T * B, 3, 3, 4}), side({T * B, 6}), rr({T * B, 5});
  Randomize(obs, rng);
  Randomize(side, rng);
  Randomize(rr, rng);
  auto vloss = [&] { return Dot(vae.ForwardSequence(obs, side, T, nullptr), rr); };
  vae.ZeroGrad();
  vloss();
  vae.BackwardSequence(rr);
  CheckAllParameters(vae, vloss);
}

TEST(Policy, StepEqualsSequenceAndMasksReset) {
  Rng rng(4);
  RecurrentNet net({8, 5, 26, 64, 6, true, 0.01f});
  net.Init(rng);
  const int T = 4, B = 3;
  Tensor obs({T * B, 8, 5, 26}), h0({B, 64});
  Randomize(obs, rng);
  Randomize(h0, rng, 0.5f);
  std::vector<float> masks(T * B, 1.f);
  masks[2 * B + 1] = 0.f;
  Tensor seq = net.ForwardSequence(obs, T, h0, masks.data());
  Tensor h = h0, out;
  for (int t = 0; t < T; ++t) {
    Tensor ot({B, 8, 5, 26});
    std::copy(obs.data() + static_cast<int64_t>(t) * B * ot.size() / B,
              obs.data() + static_cast<int64_t>(t + 1) * B * ot.size() / B, ot.data());
    net.Step(ot, h, masks.data() + t * B, out);
    for (int k = 0; k < B * 6; ++k) EXPECT_NEAR(out[k], seq[t * B * 6 + k], 1e-5);
  }
}

TEST(Policy, SaveLoadGivesIdenticalOutputsAndInitIsDeterministic) {
  Rng a(7), b(7), c(8);
  RecurrentNet n1({6, 5, 26, 64, 6, true, 0.01f}), n2({6, 5, 26, 64, 6, true, 0.01f}),
      n3({6, 5, 26, 64, 6, true, 0.01f});
  n1.Init(a);
  n2.Init(b);
  n3.Init(c);
  auto s1 = n1.State(), s2 = n2.State(), s3 = n3.State();
  bool same12 = true, same13 = true;
  for (auto& [k, t] : s1) {
    for (int64_t i = 0; i < t.size(); ++i) {
      same12 &= t[i] == s2[k][i];
      same13 &= t[i] == s3[k][i];
    }
  }
  EXPECT_TRUE(same12);
  EXPECT_FALSE(same13);
  std::string path = ::testing::TempDir() + "/actor.safetensors";
  nn::WriteSafetensors(path, n1.State());
  n3.LoadState(nn::ReadSafetensors(path).tensors);
  Rng r(9);
  Tensor obs({2, 6, 5, 26}), h1({2, 64}), h3({2, 64}), o1, o3;
  Randomize(obs, r);
  n1.Step(obs, h1, nullptr, o1);
  n3.Step(obs, h3, nullptr, o3);
  for (int k = 0; k < 12; ++k) EXPECT_EQ(o1[k], o3[k]);
  // Another architecture's file is refused.
  RecurrentNet other({8, 5, 26, 64, 6, true, 0.01f});
  EXPECT_THROW(other.LoadState(nn::ReadSafetensors(path).tensors), InputError);
}

}  // namespace
}  // namespace goat::agents
