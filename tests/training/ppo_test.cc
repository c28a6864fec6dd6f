// MAPPO arithmetic against hand-computed values and finite differences; presets.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "game/check.h"
#include "game/rng.h"
#include "training/config.h"
#include "training/ppo.h"

namespace goat::training {
namespace {

TEST(Gae, HandComputed) {
  const float r[] = {1, 0, 2}, v[] = {0.5f, 0.4f, 0.3f, 0.9f}, m[] = {1, 1, 0};
  float adv[3], ret[3];
  ComputeGae(3, 1, r, v, m, 0.9f, 0.8f, adv, ret);
  EXPECT_NEAR(adv[2], 1.7, 1e-6);
  EXPECT_NEAR(adv[1], -0.13 + 0.72 * 1.7, 1e-6);
  EXPECT_NEAR(adv[0], 0.86 + 0.72 * (-0.13 + 0.72 * 1.7), 1e-6);
  EXPECT_NEAR(ret[0], adv[0] + 0.5, 1e-6);
  EXPECT_NEAR(ret[2], 2.0, 1e-6);
  // An episode boundary after step 0: no bootstrapping across it.
  const float m2[] = {0, 1, 0};
  ComputeGae(3, 1, r, v, m2, 0.9f, 0.8f, adv, ret);
  EXPECT_NEAR(adv[0], 0.5, 1e-6);
}

TEST(Gae, EnvironmentsAreIndependentColumns) {
  // Time-major [T=2, N=2]: env 0 rewards 1,1; env 1 rewards 0,5.
  const float r[] = {1, 0, 1, 5}, v[] = {0, 0, 0, 0, 0, 0}, m[] = {1, 1, 0, 0};
  float adv[4], ret[4];
  ComputeGae(2, 2, r, v, m, 1.0f, 1.0f, adv, ret);
  EXPECT_FLOAT_EQ(adv[0], 2);  // env 0, t 0
  EXPECT_FLOAT_EQ(adv[1], 5);  // env 1, t 0
  EXPECT_FLOAT_EQ(adv[2], 1);
  EXPECT_FLOAT_EQ(adv[3], 5);
}

TEST(Advantages, StandardisedWithPopulationStd) {
  std::vector<float> a = {1, 2, 3, 4};
  StandardizeAdvantages(a);
  const double sd = std::sqrt(1.25) + 1e-5;
  EXPECT_NEAR(a[0], -1.5 / sd, 1e-6);
  EXPECT_NEAR(a[3], 1.5 / sd, 1e-6);
}

TEST(ValueNormTest, RunningStatisticsDebiased) {
  ValueNorm n;
  const float y[] = {2, 4};
  n.Update(y, 2);
  EXPECT_NEAR(n.mean(), 3, 1e-9);
  EXPECT_NEAR(n.var(), 1, 1e-6);
  EXPECT_NEAR(n.Normalize(5), 2, 1e-5);
  EXPECT_NEAR(n.Denormalize(2), 5, 1e-5);
  n.Update(y, 2);  // the same batch again (as in every value-loss evaluation)
  EXPECT_NEAR(n.mean(), 3, 1e-6);
  ValueNorm c;
  const float z[] = {3, 3};
  c.Update(z, 2);
  EXPECT_NEAR(c.var(), 1e-2, 1e-9);  // clamped
  EXPECT_NEAR(c.Normalize(3.1f), 1, 1e-4);
  // β matters: a second, different batch moves the mean by (1−β)/d-weighted averaging.
  ValueNorm d;
  const float a[] = {0}, b[] = {10};
  d.Update(a, 1);
  d.Update(b, 1);
  EXPECT_NEAR(d.mean(), 10 * 1e-5 / (1e-5 + 0.99999e-5), 1e-6);
}

TEST(PolicyLossTest, HandComputedClippedAndUnclipped) {
  const float logits[] = {0, 0};
  const int action[] = {0};
  const float old_logp[] = {std::log(0.4f)};
  float d[2];
  // ρ = 1.25, Â = 2: the clipped term (1.2 · 2) is the minimum, no policy gradient.
  const float adv_pos[] = {2};
  PolicyLossStats s = PolicyLoss(1, 2, logits, action, old_logp, adv_pos, 0.2f, 0.1f, d);
  EXPECT_NEAR(s.ratio, 1.25, 1e-6);
  EXPECT_NEAR(s.policy_loss, -2.4, 1e-6);
  EXPECT_NEAR(s.entropy, std::log(2.0), 1e-6);
  EXPECT_NEAR(s.loss, -2.4 - 0.1 * std::log(2.0), 1e-6);
  EXPECT_NEAR(s.clip_fraction, 1, 1e-9);
  EXPECT_NEAR(d[0], 0, 1e-7);  // the entropy gradient is 0 at the uniform distribution
  EXPECT_NEAR(d[1], 0, 1e-7);
  // Â = −2: the unclipped term (−2.5) is the minimum; d/dz = −Â ρ (onehot − p).
  const float adv_neg[] = {-2};
  s = PolicyLoss(1, 2, logits, action, old_logp, adv_neg, 0.2f, 0.1f, d);
  EXPECT_NEAR(s.policy_loss, 2.5, 1e-6);
  EXPECT_NEAR(d[0], 1.25, 1e-6);
  EXPECT_NEAR(d[1], -1.25, 1e-6);
}

template <typename F>
void CheckGradient(std::vector<float>& x, const std::vector<float>& analytic, F loss, double tol) {
  for (size_t i = 0; i < x.size(); ++i) {
    const float keep = x[i];
    const double h = 1e-3;
    x[i] = static_cast<float>(keep + h);
    const double up = loss();
    x[i] = static_cast<float>(keep - h);
    const double down = loss();
    x[i] = keep;
    EXPECT_NEAR(analytic[i], (up - down) / (2 * h), tol) << "index " << i;
  }
}

TEST(PolicyLossTest, GradientMatchesFiniteDifferences) {
  Rng rng(3);
  const int B = 7, A = 6;
  std::vector<float> logits(B * A), old_logp(B), adv(B), d(B * A);
  std::vector<int> actions(B);
  for (auto& z : logits) z = static_cast<float>(rng.Uniform() * 2 - 1);
  for (int b = 0; b < B; ++b) {
    actions[b] = static_cast<int>(rng.Below(A));
    old_logp[b] = static_cast<float>(std::log(1.0 / A) + (rng.Uniform() - 0.5) * 0.2);
    adv[b] = static_cast<float>(rng.Uniform() * 4 - 2);
  }
  PolicyLoss(B, A, logits.data(), actions.data(), old_logp.data(), adv.data(), 0.2f, 0.01f, d.data());
  std::vector<float> scratch(B * A);
  CheckGradient(logits, d, [&] {
    return PolicyLoss(B, A, logits.data(), actions.data(), old_logp.data(), adv.data(), 0.2f, 0.01f,
                      scratch.data()).loss;
  }, 2e-3);
}

TEST(ValueLossTest, HandComputedAndFiniteDifferences) {
  float d[1];
  // v − v_old = 0.5 > ε: the clipped error (1.8) is larger, and it does not depend on v.
  float v[] = {1.5f}, v_old[] = {1.0f}, target[] = {3};
  EXPECT_NEAR(ValueLoss(1, v, v_old, target, 0.2f, 10, d), 0.5 * 1.8 * 1.8, 1e-5);
  EXPECT_EQ(d[0], 0);
  // Inside the clip range both errors are 1.9: the gradient is −e.
  v[0] = 1.1f;
  EXPECT_NEAR(ValueLoss(1, v, v_old, target, 0.2f, 10, d), 0.5 * 1.9 * 1.9, 1e-5);
  EXPECT_NEAR(d[0], -1.9, 1e-5);
  // Huber beyond δ = 10: 10 (29 − 5) and gradient −10.
  v[0] = 1.0f;
  target[0] = 30;
  EXPECT_NEAR(ValueLoss(1, v, v_old, target, 0.2f, 10, d), 240, 1e-4);
  EXPECT_NEAR(d[0], -10, 1e-6);
  Rng rng(9);
  const int B = 9;
  std::vector<float> vv(B), vo(B), tg(B), dv(B), scratch(B);
  for (int b = 0; b < B; ++b) {
    vo[b] = static_cast<float>(rng.Uniform() * 4 - 2);
    vv[b] = vo[b] + static_cast<float>(rng.Uniform() - 0.5);
    tg[b] = static_cast<float>(rng.Uniform() * 30 - 15);
  }
  ValueLoss(B, vv.data(), vo.data(), tg.data(), 0.2f, 10, dv.data());
  CheckGradient(vv, dv, [&] { return ValueLoss(B, vv.data(), vo.data(), tg.data(), 0.2f, 10, scratch.data()); }, 1e-3);
}

TEST(Presets, BundledOnesParseAndBadOnesNameTheKey) {
  auto names = PresetNames();
  ASSERT_NE(std::find(names.begin(), names.end(), "paper"), names.end());
  ASSERT_NE(std::find(names.begin(), names.end(), "fast"), names.end());
  TrainConfig paper = LoadTrainConfig("paper");
  EXPECT_EQ(paper.envs, 200);
  EXPECT_EQ(paper.ppo_epochs, 15);
  EXPECT_EQ(paper.conv_channels, (std::vector<int>{32, 64, 32}));
  TrainConfig fast = LoadTrainConfig("fast");
  EXPECT_EQ(fast.conv_channels, (std::vector<int>{16, 32, 16}));
  // Cooperator presets (§2.1, §5.3): recurrent, 4 epochs, 2M steps, shaping over 1.33M.
  EXPECT_TRUE(fast.recurrent);
  EXPECT_EQ(fast.ppo_epochs, 4);
  EXPECT_EQ(fast.env_steps, 2000000);
  EXPECT_NEAR(fast.shaping_horizon, 1.333e6, 1e3);
  EXPECT_FALSE(fast.random_start);
  // Population presets (§2.2.1, §5.3): feed-forward, random starts, +5 per potting, shaping 10M.
  TrainConfig fast_sp = LoadTrainConfig("fast_sp"), paper_sp = LoadTrainConfig("paper_sp");
  for (const TrainConfig* c : {&fast_sp, &paper_sp}) {
    EXPECT_FALSE(c->recurrent);
    EXPECT_TRUE(c->random_start);
    EXPECT_EQ(c->placement_bonus, 5);
  }
  EXPECT_EQ(fast_sp.ppo_epochs, 3);
  EXPECT_EQ(fast_sp.shaping_horizon, 10e6);
  EXPECT_EQ(fast_sp.env_steps, 1000000);
  EXPECT_EQ(paper_sp.ppo_epochs, 15);
  EXPECT_EQ(paper_sp.envs, 100);
  EXPECT_EQ(paper_sp.env_steps, 10000000);
  // Smoke presets: the fast ones with every count divided by 20, on 4 environments.
  for (auto [smoke_name, base] : {std::pair{"smoke", &fast}, std::pair{"smoke_sp", &fast_sp}}) {
    TrainConfig s = LoadTrainConfig(smoke_name);
    EXPECT_EQ(s.envs, 4) << smoke_name;
    EXPECT_EQ(s.env_steps, base->env_steps / 20) << smoke_name;
    EXPECT_NEAR(s.shaping_horizon, base->shaping_horizon / 20, 1) << smoke_name;
    EXPECT_EQ(s.recurrent, base->recurrent) << smoke_name;
    EXPECT_EQ(s.ppo_epochs, base->ppo_epochs) << smoke_name;
    EXPECT_EQ(s.random_start, base->random_start) << smoke_name;
  }
  // Round trip through JSON.
  TrainConfig again = ParseTrainConfig(TrainConfigJson(fast), "roundtrip");
  EXPECT_EQ(TrainConfigJson(again), TrainConfigJson(fast));
  struct Bad {
    const char* json;
    const char* key;
  } bad[] = {
      {R"({"envz": 3})", "envz"},
      {R"({"envs": 0})", "envs"},
      {R"({"envs": 2.5})", "envs"},
      {R"({"gamma": 1.5})", "gamma"},
      {R"({"recurrent": "yes"})", "recurrent"},
      {R"({"conv_channels": [16, 32]})", "conv_channels"},
      {R"({"chunk_length": 7})", "chunk_length"},
      {R"({"lr_actor": "fast"})", "lr_actor"},
      {R"({"entropy_final": -1})", "entropy_final"},
  };
  for (const auto& b : bad) {
    try {
      ParseTrainConfig(b.json, "p.json");
      ADD_FAILURE() << b.json;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(std::string("'") + b.key + "'"), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(ParseTrainConfig("[1]", "p"), InputError);
  EXPECT_THROW(LoadTrainConfig("no_such_preset"), InputError);
  EXPECT_THROW(LoadTrainConfig("../../etc/passwd"), InputError);
}

}  // namespace
}  // namespace goat::training
