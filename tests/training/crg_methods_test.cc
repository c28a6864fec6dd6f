// The Cooperative Reaching Game's learning stack: the network's and the VAE's gradients against
// finite differences (the path to the latent included), the episode recorder, the MEP bonus against
// a hand computation, self-play learning a convention, the heuristic evaluation, and the smoke
// reproduction (results.json, resume without retraining).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include <unistd.h>

#include "agents/nn/heads.h"
#include "game/check.h"
#include "training/crg/reproduce.h"
#include "training/crg/vae.h"

namespace goat::training {
namespace {

namespace fs = std::filesystem;

nn::Tensor Random(std::vector<int> shape, Rng& rng) {
  nn::Tensor t(std::move(shape));
  for (int64_t i = 0; i < t.size(); ++i) t[i] = nn::StandardNormal(rng);
  return t;
}

// L = Σ w ⊙ out, so dL/dout = w.
double Loss(CrgNet& net, const nn::Tensor& x, const nn::Tensor* side, int T, const nn::Tensor& w) {
  const nn::Tensor& y = net.Forward(x, side, T);
  double s = 0;
  for (int64_t i = 0; i < y.size(); ++i) s += static_cast<double>(y[i]) * w[i];
  return s;
}

void CheckNet(bool recurrent, int side_dim) {
  Rng rng(3);
  CrgNet net(4, side_dim, 8, 5, recurrent, 1.f);
  net.Init(rng);
  // Non-zero biases: with zero ones, a row whose first layer is all dead sits exactly on the next
  // ReLU's kink, where finite differences see half a slope.
  for (auto& [name, p] : net.Parameters())
    if (name.find("bias") != std::string::npos)
      for (int64_t i = 0; i < p->value.size(); ++i) p->value[i] = 0.1f * nn::StandardNormal(rng);
  const int T = recurrent ? 3 : 1, B = 4, N = T * B;
  nn::Tensor x = Random({N, 4}, rng), side = Random({N, std::max(side_dim, 1)}, rng), w = Random({N, 5}, rng);
  const nn::Tensor* sp = side_dim > 0 ? &side : nullptr;
  Loss(net, x, sp, T, w);
  net.ZeroGrad();
  nn::Tensor dside;
  net.Backward(w, side_dim > 0 ? &dside : nullptr);
  // A small step: with hidden 8 some ReLU inputs sit within 1e-3 of their kink.
  const double h = 2e-4;
  int checked = 0;
  for (auto& [name, p] : net.Parameters()) {
    for (int64_t i = 0; i < p->value.size(); i += std::max<int64_t>(1, p->value.size() / 5)) {
      const float v = p->value[i];
      p->value[i] = static_cast<float>(v + h);
      const double up = Loss(net, x, sp, T, w);
      p->value[i] = static_cast<float>(v - h);
      const double down = Loss(net, x, sp, T, w);
      p->value[i] = v;
      const double fd = (up - down) / (2 * h);
      EXPECT_NEAR(p->grad[i], fd, 2e-2 * std::max(1.0, std::fabs(fd))) << name << "[" << i << "]";
      ++checked;
    }
  }
  EXPECT_GT(checked, 20);
  if (side_dim > 0) {
    for (int64_t i = 0; i < side.size(); i += 3) {
      const float v = side[i];
      side[i] = static_cast<float>(v + h);
      const double up = Loss(net, x, sp, T, w);
      side[i] = static_cast<float>(v - h);
      const double down = Loss(net, x, sp, T, w);
      side[i] = v;
      EXPECT_NEAR(dside[i], (up - down) / (2 * h), 2e-2 * std::max(1.0, std::fabs((up - down) / (2 * h)))) << "side " << i;
    }
  }
}

TEST(CrgNet, FeedForwardGradientsMatchFiniteDifferences) {
  CheckNet(false, 0);
  CheckNet(false, 3);
}
TEST(CrgNet, RecurrentGradientsWithSideInputMatchFiniteDifferences) {
  CheckNet(true, 0);
  CheckNet(true, 3);
}

TEST(CrgNet, StepMatchesTheSequenceForward) {
  Rng rng(5);
  CrgNet net(4, 2, 8, 5, true, 1.f);
  net.Init(rng);
  const int T = 4, B = 3;
  nn::Tensor x = Random({T * B, 4}, rng), side = Random({T * B, 2}, rng);
  const nn::Tensor y = net.Forward(x, &side, T);
  nn::Tensor h({B, 8}), out;
  for (int t = 0; t < T; ++t) {
    nn::Tensor xt = nn::Tensor::RowsView(x, t * B, B), st = nn::Tensor::RowsView(side, t * B, B);
    net.Step(xt, &st, &h, out);
    for (int i = 0; i < B * 5; ++i) EXPECT_NEAR(out[i], y[t * B * 5 + i], 1e-5);
  }
}

// A player that always chooses the same action.
class Fixed : public CrgPlayer {
 public:
  explicit Fixed(int a) : a_(a) {}
  void Act(const std::vector<crg::State>&, const std::vector<int>& envs, const std::vector<int>&, std::vector<int>& out,
           Rng&) override {
    out.assign(envs.size(), a_);
  }

 private:
  int a_;
};

TEST(CrgEpisodes, RecordsPlayedStepsAndTheirRewards) {
  // H3 in both seats: each heads for the 1.0 corner nearer its own start; a shared corner pays 1
  // and ends the episode, otherwise the episode runs 50 steps.
  auto a = MakeHeuristicPlayer(3);
  Rng rng(9);
  CrgBatch b;
  std::vector<CrgEpisode> eps;
  const auto ret = PlayCrgEpisodes(32, [&](int, int) { return a.get(); }, [](int e, int s) { return s == e % 2; }, &b,
                                   &eps, rng);
  ASSERT_EQ(b.B, 32);
  ASSERT_EQ(eps.size(), 32u);
  for (int j = 0; j < b.B; ++j) {
    double sum = 0;
    int len = 0;
    bool ended = false;
    for (int t = 0; t < b.T; ++t) {
      const float v = b.valid[t * b.B + j];
      if (v == 0) ended = true;
      EXPECT_FALSE(ended && v > 0) << "a played step after the end";
      if (v > 0) ++len, sum += b.rewards[t * b.B + j];
    }
    EXPECT_DOUBLE_EQ(sum, ret[j]);
    EXPECT_EQ(static_cast<size_t>(len) * 2, eps[j].actions.size());
    EXPECT_TRUE(ret[j] == 0 || ret[j] == 0.75 || ret[j] == 1.0);
  }
  // A learner that never moves never reaches a corner from the interior: return 0 with every
  // heuristic.
  Fixed stay(crg::kNone);
  for (int h = 1; h <= 11; ++h) EXPECT_EQ(EvaluateCrgWithHeuristic(stay, h, 20, 8, rng), 0.0) << "H" << h;
  // Always LEFT ends on (0, y) with y in 1..3 (the start row): never a corner.
  Fixed left(crg::kLeft);
  EXPECT_EQ(EvaluateCrgWithHeuristic(left, 3, 50, 10, rng), 0.0);
}

// Padded steps (after an episode's end) take no part in the update: garbage in them leaves the
// learner's parameters exactly as with zeros there.
TEST(CrgLearner, PaddedStepsDoNotChangeTheUpdate) {
  CrgOptions o = CrgOptions::Preset("smoke");
  o.hidden = 8;
  o.ppo_epochs = 3;
  auto h = MakeHeuristicPlayer(11);
  Rng rng(6);
  CrgBatch b;
  PlayCrgEpisodes(6, [&](int, int) { return h.get(); }, [](int, int) { return true; }, &b, nullptr, rng);
  // Make the lengths differ: end sequence 0 after 3 steps with a reward.
  for (int t = 3; t < b.T; ++t) b.valid[t * b.B] = 0, b.rewards[t * b.B] = 0;
  b.rewards[2 * b.B] = 1;
  CrgBatch junk = b;
  for (int i = 0; i < b.T * b.B; ++i)
    if (b.valid[i] == 0) {
      junk.rewards[i] = 5.f;
      junk.actions[i] = 3;
      for (int k = 0; k < 4; ++k) junk.obs[4 * i + k] = 0.9f;
    } else {
      EXPECT_LT(b.actions[i], 5);
    }
  ASSERT_LT(b.Valid(), b.T * b.B) << "the batch needs padded steps";
  for (int i = 0; i < b.T * b.B; ++i)
    if (b.valid[i] == 0) {
      b.rewards[i] = 0;
      for (int k = 0; k < 4; ++k) b.obs[4 * i + k] = 0;
    }
  for (bool recurrent : {false, true}) {
    CrgLearner a(o, recurrent, 3), c(o, recurrent, 3);
    a.Update(b);
    c.Update(junk);
    auto sa = a.actor().State(), sc = c.actor().State();
    for (const auto& [k, v] : sa)
      for (int64_t i = 0; i < v.size(); ++i) ASSERT_EQ(v[i], sc[k][i]) << k << " recurrent " << recurrent;
    auto ca = a.critic().State(), cc = c.critic().State();
    for (const auto& [k, v] : ca)
      for (int64_t i = 0; i < v.size(); ++i) ASSERT_EQ(v[i], cc[k][i]) << k << " recurrent " << recurrent;
  }
}

TEST(CrgMep, BonusIsMinusLogOfTheMembersMeanProbability) {
  Rng rng(4);
  CrgNet m1(4, 0, 8, 5, false, 1.f), m2(4, 0, 8, 5, false, 1.f);
  m1.Init(rng);
  m2.Init(rng);
  CrgBatch b;
  b.T = 2;
  b.B = 2;
  b.obs = {0.25f, 0.5f, 0.75f, 0.25f, 0.5f, 0.5f, 0.25f, 0.75f, 0.f, 0.25f, 0.5f, 1.f, 0.f, 0.f, 0.f, 0.f};
  b.actions = {1, 3, 4, 0};
  b.rewards = {0.f, 0.5f, 0.f, 0.f};
  b.valid = {1, 1, 1, 0};
  CrgBatch out = b;
  AddMepBonus({&m1, &m2}, 0.1, out);
  for (int r = 0; r < 4; ++r) {
    nn::Tensor x({1, 4}), logp;
    std::copy_n(b.obs.data() + 4 * r, 4, x.data());
    double p = 0;
    for (CrgNet* m : {&m1, &m2}) {
      nn::MaskedLogSoftmax(m->Forward(x, nullptr, 1), nullptr, logp);
      p += std::exp(logp[b.actions[r]]) / 2;
    }
    const double want = b.valid[r] > 0 ? b.rewards[r] + 0.1 * -std::log(p) : b.rewards[r];
    EXPECT_NEAR(out.rewards[r], want, 1e-6) << r;
  }
}

TEST(CrgVae, GradientsMatchFiniteDifferencesIncludingTheLatentPath) {
  CrgOptions o = CrgOptions::Preset("smoke");
  o.hidden = 8;
  o.z_dim = 3;
  CrgVae vae(o, 1);
  Rng rng(2);
  auto h = MakeHeuristicPlayer(11);
  std::vector<CrgEpisode> eps;
  PlayCrgEpisodes(3, [&](int, int) { return h.get(); }, [](int, int) { return false; }, nullptr, &eps, rng);
  for (auto& e : eps) e.actions.resize(std::min<size_t>(e.actions.size(), 8));  // ≤ 4 steps each
  const std::vector<std::pair<int, int>> seqs = {{0, 0}, {1, 1}, {2, 0}};
  for (int d = 0; d < o.z_dim; ++d) vae.log_sigma().value[d] = -0.3f + 0.2f * d;
  const double beta = 0.7;
  Rng xi(77);
  Rng copy = xi;
  vae.Gradient(eps, seqs, beta, copy);
  std::vector<std::pair<std::string, nn::Parameter*>> params;
  for (auto& p : vae.encoder().Parameters()) params.push_back(p);
  for (auto& p : vae.decoder().Parameters()) params.push_back(p);
  params.push_back({"log_sigma", &vae.log_sigma()});
  // Gradients are read before the finite differences (each Gradient call overwrites them).
  std::vector<std::vector<float>> grads;
  for (auto& [n, p] : params) grads.emplace_back(p->grad.data(), p->grad.data() + p->grad.size());
  const double step = 1e-2;
  int checked = 0;
  for (size_t k = 0; k < params.size(); ++k) {
    nn::Parameter* p = params[k].second;
    for (int64_t i = 0; i < p->value.size(); i += std::max<int64_t>(1, p->value.size() / 3)) {
      const float v = p->value[i];
      p->value[i] = static_cast<float>(v + step);
      Rng c1 = xi;
      const double up = vae.Gradient(eps, seqs, beta, c1).loss;
      p->value[i] = static_cast<float>(v - step);
      Rng c2 = xi;
      const double down = vae.Gradient(eps, seqs, beta, c2).loss;
      p->value[i] = v;
      const double fd = (up - down) / (2 * step);
      EXPECT_NEAR(grads[k][i], fd, 3e-2 * std::max(1.0, std::fabs(fd))) << params[k].first << "[" << i << "]";
      ++checked;
    }
  }
  EXPECT_GT(checked, 40);
}

TEST(CrgSelfPlay, LearnsAConventionAndTheReproductionResumes) {
  const fs::path dir = fs::temp_directory_path() / ("goat_crg_test_" + std::to_string(getpid()));
  fs::remove_all(dir);
  CrgOptions o = CrgOptions::Preset("smoke");
  o.member_steps = 40000;  // enough for self-play to agree on a corner
  o.methods = {"sp", "fcp", "goat"};
  std::string log;
  const auto r = ReproduceCrg(dir, o, [&](const std::string& s) { log += s; });
  for (int k = 0; k < o.sp_seeds; ++k) {
    const double sp = r["populations"]["sp" + std::to_string(k)]["self_play_final"].get<double>();
    EXPECT_GE(sp, 0.7) << "SP seed " << k << " did not settle on a corner";
  }
  for (const std::string m : {"sp", "fcp", "goat"}) {
    const auto& v = r["methods"][m];
    ASSERT_TRUE(v.contains("average_score")) << m;
    EXPECT_GE(v["average_score"].get<double>(), 0.0);
    EXPECT_LE(v["average_score"].get<double>(), 1.0);
    EXPECT_EQ(v["per_heuristic"].size(), 11u);
    EXPECT_EQ(v["seeds"].size(), static_cast<size_t>(o.seeds));
  }
  EXPECT_TRUE(r["methods"]["goat"]["runs"][0].contains("regret"));
  // init / mid / final are picked by return: init near 0, final at the best logged return.
  const nlohmann::json& picked = r["populations"]["sp0"]["picked"];
  EXPECT_LE(picked["init"]["return"].get<double>(), picked["mid"]["return"].get<double>());
  EXPECT_DOUBLE_EQ(picked["final"]["return"].get<double>(), picked["r_max"].get<double>());
  EXPECT_LT(picked["init"]["steps"].get<int64_t>(), picked["final"]["steps"].get<int64_t>());
  EXPECT_TRUE(r["vae"].contains("marginal_baseline"));
  // A second call finds every stage finished: same results, nothing trained.
  std::string log2;
  const auto r2 = ReproduceCrg(dir, o, [&](const std::string& s) { log2 += s; });
  EXPECT_EQ(r2["methods"], r["methods"]);
  EXPECT_EQ(log2.find("steps"), std::string::npos) << log2;
  CrgOptions bad = o;
  bad.methods = {"trajedi"};
  EXPECT_THROW(ReproduceCrg(dir, bad, [](const std::string&) {}), InputError);
  CrgOptions other = o;
  other.coop_steps += 1;  // other settings into the same directory are refused
  EXPECT_THROW(ReproduceCrg(dir, other, [](const std::string&) {}), InputError);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace goat::training
