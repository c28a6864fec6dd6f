// GAMMA, GOAT and MiniMax: the adversary's loss against finite differences (its mean shift
// included), the regret standardisation, the adversary climbing a toy regret, and tiny runs of
// each trainer with a stand-in decoder (seats, logged latents, partner self-play accounting,
// resume).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include <unistd.h>

#include "agents/nn/heads.h"
#include "game/check.h"
#include "tests/support/train_config.h"
#include "training/latent.h"

namespace goat::training {
namespace {

namespace fs = std::filesystem;

std::vector<std::vector<float>> Normal(int n, int d, Rng& rng, float scale = 1.f) {
  std::vector<std::vector<float>> v(n, std::vector<float>(d));
  for (auto& r : v)
    for (float& x : r) x = scale * nn::StandardNormal(rng);
  return v;
}

void CheckGradient(Adversary& adv, const std::vector<std::vector<float>>& eps, const std::vector<std::vector<float>>& z,
                   const std::vector<double>& A) {
  AdversaryGradient(adv, eps, z, A);
  int checked = 0;
  for (auto& [name, p] : adv.Parameters()) {
    const int64_t n = p->value.size();
    for (int64_t i = 0; i < n; i += std::max<int64_t>(1, n / 7)) {
      const float x = p->value.data()[i];
      const float h = 1e-3f;
      p->value.data()[i] = x + h;
      const double up = AdversaryLoss(adv, eps, z, A);
      p->value.data()[i] = x - h;
      const double down = AdversaryLoss(adv, eps, z, A);
      p->value.data()[i] = x;
      const double fd = (up - down) / (2 * h);
      EXPECT_NEAR(p->grad.data()[i], fd, 2e-3 + 2e-2 * std::fabs(fd)) << name << "[" << i << "]";
      ++checked;
    }
  }
  EXPECT_GE(checked, 40);
}

TEST(Adversary, GradientMatchesFiniteDifferencesWithAndWithoutTheMeanShift) {
  AdversaryOptions o;
  o.kl_coef = 0.5;  // large enough to matter in the check
  o.entropy_coef = 0.1;
  Adversary adv(4, o);
  Rng rng(3);
  adv.Init(rng);
  auto eps = Normal(6, 4, rng), z = Normal(6, 4, rng, 2.f);
  std::vector<double> A = {1.2, -0.3, 0.5, -1.4, 0.1, -0.1};
  const Adversary::Out plain = adv.Forward(eps);
  double mean = 0;
  for (float m : plain.m) mean += m / plain.m.size();
  ASSERT_LT(std::fabs(mean), 0.2) << "the check without a shift needs a small mean";
  CheckGradient(adv, eps, z, A);
  // Push the output biases so that the batch mean is far above 0.2: the shift is active.
  for (auto& [name, p] : adv.Parameters())
    if (name == "out.bias")
      for (int d = 0; d < 4; ++d) p->value.data()[d] += 1.5f;
  const Adversary::Out shifted = adv.Forward(eps);
  mean = 0;
  for (float m : shifted.m) mean += m / shifted.m.size();
  EXPECT_NEAR(mean, 0.2, 1e-5);  // one scalar shift: the global mean sits at the bound
  CheckGradient(adv, eps, z, A);
  // σ = exp(4·tanh(u) + 1) + 1e-6 stays in [e^−3, e^5].
  for (float s : shifted.sigma) {
    EXPECT_GT(s, std::exp(-3.0));
    EXPECT_LT(s, std::exp(5.0) + 1e-3);
  }
}

TEST(Adversary, StartsWideAroundSigmaE) {
  Adversary adv(16, AdversaryOptions{});
  Rng rng(1);
  adv.Init(rng);
  const Adversary::Out o = adv.Forward(Normal(32, 16, rng));
  double s = 0;
  for (float x : o.sigma) s += std::log(x) / o.sigma.size();
  EXPECT_NEAR(s, 1.0, 0.5);  // u ≈ 0 ⇒ ℓ ≈ 1 (pitfall 3)
}

TEST(Adversary, RegretIsStandardisedWithTheUnbiasedStd) {
  const std::vector<double> x = {1, 2, 3, 6};
  const std::vector<double> a = StandardiseRegret(x);
  const double mean = 3, sd = std::sqrt((4 + 1 + 0 + 9) / 3.0);
  for (size_t i = 0; i < x.size(); ++i) EXPECT_NEAR(a[i], (x[i] - mean) / (sd + 1e-8), 1e-12);
  const std::vector<double> neg = StandardiseRegret(x, -1.0);
  for (size_t i = 0; i < x.size(); ++i) EXPECT_NEAR(neg[i], -a[i], 1e-12);
}

TEST(Adversary, ClimbsAToyRegret) {
  // Regret(z) = −|z − c|² with c of mean zero (so the mean shift does not get in the way).
  const int Z = 4, B = 64;
  const std::vector<float> c = {1.5f, -1.5f, 1.0f, -1.0f};
  auto regret = [&](const std::vector<float>& z) {
    double r = 0;
    for (int d = 0; d < Z; ++d) r -= (z[d] - c[d]) * (z[d] - c[d]);
    return r;
  };
  AdversaryOptions o;
  o.lr = 3e-3;
  Adversary adv(Z, o);
  Rng rng(7);
  adv.Init(rng);
  nn::Adam opt(adv.Parameters(), nn::AdamOptions{static_cast<float>(o.lr), 0.9f, 0.999f, 1e-8f, 1e-4f});
  auto mean_regret = [&](Rng& r) {
    const auto eps = Normal(256, Z, r);
    const Adversary::Out out = adv.Forward(eps);
    double s = 0;
    for (int b = 0; b < 256; ++b) {
      std::vector<float> z(Z);
      for (int d = 0; d < Z; ++d) z[d] = out.m[b * Z + d] + out.sigma[b * Z + d] * nn::StandardNormal(r);
      s += regret(z) / 256;
    }
    return s;
  };
  Rng eval(99);
  const double before = mean_regret(eval);
  for (int it = 0; it < 400; ++it) {
    const auto eps = Normal(B, Z, rng);
    const Adversary::Out out = adv.Forward(eps);
    std::vector<std::vector<float>> z(B, std::vector<float>(Z));
    std::vector<double> r(B);
    for (int b = 0; b < B; ++b) {
      for (int d = 0; d < Z; ++d) z[b][d] = out.m[b * Z + d] + out.sigma[b * Z + d] * nn::StandardNormal(rng);
      r[b] = regret(z[b]);
    }
    AdversaryUpdate(adv, opt, eps, z, StandardiseRegret(r), rng);
  }
  Rng eval2(99);
  const double after = mean_regret(eval2);
  EXPECT_GT(after, before + 10) << "before " << before << " after " << after;
  EXPECT_GT(after, -4.0) << "the adversary did not find the regret's peak";
}

// A stand-in decoder: a small LatentRecurrentActor (z_dim 3) on cramped_room.
std::shared_ptr<LatentDecoder> StandIn() {
  auto net = std::make_shared<agents::LatentRecurrentActor>(26, 5, 4, 3, 6, 8, std::array<int, 3>{2, 2, 2});
  Rng rng(5);
  net->Init(rng);
  return std::make_shared<LatentActorDecoder>(net, 3);
}

TEST(Gamma, LearnerSitsInSeatEModTwoAgainstTheDecoder) {
  TrainConfig c = goat::testing::TinyTrainConfig(true, 1, 4);
  GammaTrainer t(c, "cramped_room", 2, StandIn());
  const IterationStats s = t.Iterate();
  EXPECT_EQ(s.iteration, 1);
  for (int e = 0; e < 4; ++e) {
    EXPECT_EQ(t.last_rollout().envs[e].seats[e % 2], kLearner);
    EXPECT_EQ(t.last_rollout().envs[e].seats[1 - e % 2], 0);
  }
  EXPECT_EQ(t.critic().config().channels, 54);
}

TEST(Goat, RunsLogsLatentsCountsPartnerSelfPlayAndResumesExactly) {
  TrainConfig c = goat::testing::TinyTrainConfig(true, 1, 4);
  auto dec = StandIn();
  GoatTrainer straight(c, "cramped_room", 3, dec, AdversaryOptions{});
  IterationStats s;
  for (int i = 0; i < 3; ++i) s = straight.Iterate();
  EXPECT_EQ(straight.partner_self_play_steps(), 3 * 4 * 20);
  EXPECT_EQ(straight.env_steps(), 3 * 4 * 20);  // the budget counts cross-play only
  const nlohmann::json& a = s.extra["adversary"];
  for (const char* k : {"vae_vs_vae_reward", "xp_reward", "raw_regret", "loss", "kl", "entropy_after", "policy_update"})
    EXPECT_TRUE(a.contains(k) && a[k].is_number()) << k;
  ASSERT_EQ(s.extra["latents"]["z"].size(), 4u);
  EXPECT_EQ(s.extra["latents"]["z"][0].size(), 3u);
  EXPECT_EQ(s.extra["latents"]["eps"].size(), 4u);

  const fs::path dir = fs::temp_directory_path() / ("goat_goat_resume_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  GoatTrainer first(c, "cramped_room", 3, dec, AdversaryOptions{});
  first.Iterate();
  first.SaveState(dir.string());
  GoatTrainer second(c, "cramped_room", 3, dec, AdversaryOptions{});
  second.LoadState(dir.string());
  second.Iterate();
  const IterationStats last = second.Iterate();
  EXPECT_EQ(last.extra["latents"], s.extra["latents"]);
  EXPECT_EQ(second.partner_self_play_steps(), straight.partner_self_play_steps());
  auto sa = straight.adversary().State(), sb = second.adversary().State();
  for (const auto& [name, t] : sa)
    EXPECT_TRUE(std::equal(t.data(), t.data() + t.size(), sb.at(name).data())) << name;
  auto pa = straight.actor().module().State(), pb = second.actor().module().State();
  for (const auto& [name, t] : pa)
    EXPECT_TRUE(std::equal(t.data(), t.data() + t.size(), pb.at(name).data())) << name;
  fs::remove_all(dir);
}

TEST(Goat, MiniMaxSkipsThePartnerSelfPlay) {
  TrainConfig c = goat::testing::TinyTrainConfig(true, 1, 4);
  AdversaryOptions o;
  o.objective = "minimax";
  GoatTrainer t(c, "cramped_room", 3, StandIn(), o);
  const IterationStats s = t.Iterate();
  EXPECT_EQ(t.partner_self_play_steps(), 0);
  EXPECT_TRUE(s.extra["adversary"]["vae_vs_vae_reward"].is_null());
  EXPECT_EQ(s.extra["adversary"]["objective"], "minimax");
  AdversaryOptions bad;
  bad.objective = "maxmax";
  EXPECT_THROW(GoatTrainer(c, "cramped_room", 3, StandIn(), bad), InputError);
}

TEST(LatentTrace, ProjectsOnThePrincipalDirectionsAndMeasuresTheBall) {
  // Two iterations of 3-D latents: the first inside the prior's ball, the second far along x.
  std::vector<nlohmann::json> lines = {
      {{"iteration", 1}, {"latents", {{"z", {{0.5, 0.0, 0.1}, {-0.5, 0.2, 0.0}}}}}},
      {{"iteration", 2}, {"latents", {{"z", {{9.0, 0.0, 0.0}, {-9.0, 1.0, 0.0}}}}}},
      {{"iteration", 3}, {"eval_sparse_return", 1.0}}};  // lines without latents are skipped
  const LatentTrace t = ReadLatentTrace(lines);
  ASSERT_EQ(t.iterations, (std::vector<int64_t>{1, 2}));
  EXPECT_EQ(t.z_dim, 3);
  ASSERT_EQ(t.x.size(), 4u);
  // The first principal direction is ±x: the projections keep |x|.
  EXPECT_NEAR(std::fabs(t.x[2]), 9.0, 0.05);
  EXPECT_NEAR(t.mean_norm[0], (std::sqrt(0.26) + std::sqrt(0.29)) / 2, 1e-9);
  EXPECT_EQ(t.outside_ball[0], 0.0);
  EXPECT_EQ(t.outside_ball[1], 1.0);  // 81 > χ²₃(0.95) ≈ 7.8
  EXPECT_NEAR(t.prior_mean_norm, 1.5957691, 1e-6);  // E‖z‖ for k = 3: 2√(2/π)
  EXPECT_TRUE(ReadLatentTrace({{{"iteration", 1}}}).iterations.empty());
}

}  // namespace
}  // namespace goat::training
