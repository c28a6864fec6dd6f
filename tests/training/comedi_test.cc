// CoMeDi on Overcooked (algorithms §2.2.3): the mixed-play partner switches control at its
// step; a convention with finished predecessors rolls out self-play, cross-play with every
// predecessor in both seats and mixed play, names j* = the predecessor with the best cross-play
// return, trains three critics and resumes exactly; the first convention is plain self-play.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>

#include <unistd.h>

#include "agents/checkpoint.h"
#include "game/check.h"
#include "tests/support/train_config.h"
#include "training/comedi.h"
#include "training/ppo.h"

namespace goat::training {
namespace {

namespace fs = std::filesystem;
namespace ov = goat::overcooked;

// A policy that always plays one action (to see who is in control).
class Constant : public PartnerPolicy {
 public:
  explicit Constant(int a) : a_(a) {}
  std::string name() const override { return "const" + std::to_string(a_); }
  Observation observation() const override { return Observation::kLossless; }
  std::unique_ptr<PartnerGroup> Begin(const ov::Layout&, const std::vector<int>&,
                                      const std::vector<std::vector<float>>&) const override {
    return std::make_unique<PartnerGroup>();
  }
  void Act(const PartnerStep& step, PartnerGroup&, Rng&, int* actions) override {
    for (int r = 0; r < step.rows; ++r) actions[r] = a_;
  }

 private:
  int a_;
};

TEST(Comedi, MixedPlayPartnerMixesUntilItsStepThenPlaysSelf) {
  const ov::Layout L = ov::Layout::Load("cramped_room");
  SwitchingPartner sw(std::make_shared<Constant>(1), std::make_shared<Constant>(3));  // self, other
  sw.set_switch_steps({0, 4, 40});
  auto g = sw.Begin(L, {0, 1, 0}, {});
  Rng rng(1);
  std::vector<float> masks(3, 0.f);
  int other_before = 0, self_before = 0;
  for (int t = 0; t < 60; ++t) {
    PartnerStep step;
    step.rows = 3;
    step.masks = masks.data();
    int a[3];
    sw.Act(step, *g, rng, a);
    EXPECT_EQ(a[0], 1) << t;  // switched at 0: self throughout
    if (t >= 4) {
      EXPECT_EQ(a[1], 1) << t;
    }
    if (t >= 40) {
      EXPECT_EQ(a[2], 1) << t;
    } else {
      ASSERT_TRUE(a[2] == 1 || a[2] == 3) << t;
      (a[2] == 3 ? other_before : self_before) += 1;
    }
    std::fill(masks.begin(), masks.end(), 1.f);
  }
  // Before the switch each step is a coin flip between the two.
  EXPECT_GT(other_before, 8);
  EXPECT_GT(self_before, 8);
  sw.set_switch_steps({0, 1});
  EXPECT_THROW(sw.Begin(L, {0, 1, 0}, {}), InputError);
}

TEST(Comedi, SelectColumnsCopiesTheColumnsOfATimeMajorBuffer) {
  TrajectoryBuffer b;
  b.Allocate(10, 3, 5, 4, 52, 5, true);
  for (size_t i = 0; i < b.samples(); ++i) {
    b.actions[i] = static_cast<int>(i % 6);
    b.rewards[i] = static_cast<float>(i);
    b.obs.data()[i * b.obs.size() / b.samples()] = static_cast<float>(i);
  }
  for (size_t i = 0; i < b.values.size(); ++i) b.values[i] = static_cast<float>(i) * 0.5f;
  b.env = {0, 1, 2};
  b.seat = {0, 1, 0};
  b.partner = {7, 8, 9};
  for (auto* hs : {&b.h_actor, &b.h_critic})
    for (nn::Tensor& h : *hs) {
      h.Resize({3, 2});
      for (int k = 0; k < 6; ++k) h.data()[k] = static_cast<float>(k);
    }
  const TrajectoryBuffer s = b.SelectColumns({2, 0});
  ASSERT_EQ(s.N, 2);
  EXPECT_EQ(s.partner, (std::vector<int>{9, 7}));
  for (int t = 0; t < 10; ++t)
    for (int k = 0; k < 2; ++k) {
      const size_t from = static_cast<size_t>(t) * 3 + (k == 0 ? 2 : 0), to = static_cast<size_t>(t) * 2 + k;
      EXPECT_EQ(s.rewards[to], b.rewards[from]);
      EXPECT_EQ(s.actions[to], b.actions[from]);
      EXPECT_EQ(s.obs.data()[to * s.obs.size() / s.samples()], static_cast<float>(from));
    }
  EXPECT_EQ(s.values[10 * 2 + 0], b.values[10 * 3 + 2]);  // the bootstrap row T
  EXPECT_EQ(s.h_actor[1].data()[0], 4.f);  // column 2's hidden state first
  EXPECT_EQ(s.h_actor[1].data()[2], 0.f);
}

std::shared_ptr<PartnerPolicy> Convention(const TrainConfig& cfg, uint64_t seed, const std::string& name) {
  const ov::Layout L = ov::Layout::Load("cramped_room", ov::LayoutOptions{cfg.old_dynamics});
  auto actor = std::make_shared<agents::ActorNetwork>(LearnerConfig(cfg, L, "comedi", seed));
  Rng rng(seed);
  actor->Init(rng);
  return std::make_shared<NetworkPartner>(actor, name);
}

TEST(Comedi, ConventionRollsOutSelfCrossAndMixedPlayAndNamesTheBestMatch) {
  TrainConfig cfg = goat::testing::TinyTrainConfig(false, 1, 4);
  // Predecessors that differ: a network and two scripted cooks of different skill.
  std::vector<std::shared_ptr<PartnerPolicy>> finished = {Convention(cfg, 11, "c1"),
                                                          std::make_shared<ScriptedPartner>("stay"),
                                                          std::make_shared<ScriptedPartner>("greedy")};
  // Scripted partners look at states, not at the lossless planes: refused.
  EXPECT_THROW(ComediTrainer(cfg, "cramped_room", 3, finished), InputError);
  finished = {Convention(cfg, 11, "c1"), Convention(cfg, 12, "c2")};
  ComediTrainer first(cfg, "cramped_room", 3, {});
  const IterationStats f = first.Iterate();
  EXPECT_FALSE(f.extra.contains("best_match"));  // the first convention: self-play only
  EXPECT_EQ(f.env_steps, static_cast<int64_t>(cfg.envs) * cfg.episode_length);

  ComediTrainer t(cfg, "cramped_room", 3, finished);
  const auto critic1 = t.mappo().critic(1).State(), critic2 = t.mappo().critic(2).State();
  const IterationStats s = t.Iterate();
  // SP, XP and MP episodes all count: three rollouts of E environments.
  EXPECT_EQ(s.env_steps, 3 * static_cast<int64_t>(cfg.envs) * cfg.episode_length);
  // Cross-play: every (predecessor, learner seat) pair was played.
  std::set<std::pair<int, int>> pairs;
  std::map<int, std::array<double, 2>> sum;
  std::map<int, std::array<int, 2>> n;
  for (const EnvOutcome& o : t.last_cross_play().envs) {
    const int seat = o.seats[0] == kLearner ? 0 : 1;
    ASSERT_EQ(o.seats[seat], kLearner);
    pairs.insert({o.seats[1 - seat], seat});
    sum[o.seats[1 - seat]][seat] += o.sparse;
    n[o.seats[1 - seat]][seat] += 1;
  }
  EXPECT_EQ(pairs, (std::set<std::pair<int, int>>{{0, 0}, {0, 1}, {1, 0}, {1, 1}}));
  // j* maximises the sum of the two seats' mean returns.
  const auto& xp = s.extra["xp_returns"];
  ASSERT_EQ(xp.size(), 2u);
  for (int j = 0; j < 2; ++j)
    EXPECT_DOUBLE_EQ(xp[finished[j]->name()].get<double>(), sum[j][0] / n[j][0] + sum[j][1] / n[j][1]);
  const std::string best = s.extra["best_match"];
  EXPECT_EQ(finished[t.best_match()]->name(), best);
  EXPECT_GE(xp[best].get<double>(), xp[finished[1 - t.best_match()]->name()].get<double>());
  // Mixed play: the learner's seat alternates, and only the steps from each switch on train it.
  const TrajectoryBuffer& mpb = t.mixed_play_buffer();
  int zero_prefix = 0;
  for (int c = 0; c < mpb.N; ++c) {
    EXPECT_EQ(mpb.seat[c], mpb.env[c] % 2);
    if (mpb.advantages[c] == 0.f) ++zero_prefix;  // t = 0 lies before every switch but one
  }
  EXPECT_GE(zero_prefix, mpb.N - 1);
  EXPECT_TRUE(s.extra.contains("mp_return"));
  EXPECT_TRUE(s.extra.contains("xp_policy_loss") && s.extra.contains("mp_policy_loss"));
  // The cross-play and mixed-play critics learned from their own buffers.
  auto changed = [](const std::map<std::string, nn::Tensor>& before, const std::map<std::string, nn::Tensor>& after) {
    for (const auto& [k, v] : before)
      if (!std::equal(v.data(), v.data() + v.size(), after.at(k).data())) return true;
    return false;
  };
  EXPECT_TRUE(changed(critic1, t.mappo().critic(1).State()));
  EXPECT_TRUE(changed(critic2, t.mappo().critic(2).State()));
}

TEST(Comedi, ResumesExactlyAndRefusesRecurrentConventions) {
  TrainConfig cfg = goat::testing::TinyTrainConfig(false);
  std::vector<std::shared_ptr<PartnerPolicy>> finished = {Convention(cfg, 21, "c1")};
  const fs::path dir = fs::temp_directory_path() / ("goat_comedi_resume_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  ComediTrainer straight(cfg, "cramped_room", 4, finished);
  std::vector<IterationStats> want;
  for (int i = 0; i < 4; ++i) want.push_back(straight.Iterate());
  ComediTrainer first(cfg, "cramped_room", 4, finished);
  first.Iterate();
  first.Iterate();
  first.SaveState(dir.string());
  ComediTrainer second(cfg, "cramped_room", 4, finished);
  second.LoadState(dir.string());
  for (int i = 2; i < 4; ++i) {  // two iterations: the optimisers' moments of every critic matter
    const IterationStats got = second.Iterate();
    EXPECT_EQ(got.env_steps, want[i].env_steps);
    EXPECT_EQ(got.extra["xp_returns"], want[i].extra["xp_returns"]);
    EXPECT_EQ(got.extra["xp_value_loss"], want[i].extra["xp_value_loss"]);
    EXPECT_EQ(got.extra["mp_value_loss"], want[i].extra["mp_value_loss"]);
    EXPECT_EQ(got.policy_loss, want[i].policy_loss);
  }
  for (int k = 0; k < 3; ++k) {
    const auto a = straight.mappo().critic(k).State(), b = second.mappo().critic(k).State();
    for (const auto& [name, v] : a)
      EXPECT_TRUE(std::equal(v.data(), v.data() + v.size(), b.at(name).data())) << "critic " << k << " " << name;
  }
  fs::remove_all(dir);
  EXPECT_THROW(ComediTrainer(goat::testing::TinyTrainConfig(true), "cramped_room", 1, finished), InputError);
}

TEST(Comedi, CrossPlayWeightIsInsideTheClip) {
  // With advantages times −1, PPO's clip must still bound the step: a sample whose ratio is far
  // below 1 − ε with a positive advantage gets no gradient from a negated term (the clipped
  // branch is the minimum), while the unclipped gradient would push it further down.
  const float logits[6] = {0, 0, 0, 0, 0, 0};
  const int action = 2;
  const float old_logp = std::log(1.f / 6.f) + 1.0f;  // ratio = e^-1 ≈ 0.37
  const float adv = -1.f;                             // −w · A with A = 1, w = 1
  float d[6];
  PolicyLoss(1, 6, logits, &action, &old_logp, &adv, 0.2f, 0.f, d);
  for (float x : d) EXPECT_EQ(x, 0.f);
}

}  // namespace
}  // namespace goat::training
