// CoMeDi on Overcooked (algorithms §2.2.3): the mixed-play partner switches control at its
// step; a convention with finished predecessors rolls out self-play, cross-play with every
// predecessor in both seats and mixed play, names j* = the predecessor with the best cross-play
// return, trains three critics and resumes exactly; the first convention is plain self-play.
#include <gtest/gtest.h>

#include <filesystem>

#include <unistd.h>

#include "agents/checkpoint.h"
#include "game/check.h"
#include "tests/support/train_config.h"
#include "training/comedi.h"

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

TEST(Comedi, MixedPlayPartnerSwitchesAtItsStep) {
  const ov::Layout L = ov::Layout::Load("cramped_room");
  SwitchingPartner sw(std::make_shared<Constant>(1), std::make_shared<Constant>(3));
  sw.set_switch_steps({0, 2, 5});
  auto g = sw.Begin(L, {0, 1, 0}, {});
  Rng rng(1);
  std::vector<float> masks(3, 0.f);
  for (int t = 0; t < 7; ++t) {
    PartnerStep step;
    step.rows = 3;
    step.masks = masks.data();
    int a[3];
    sw.Act(step, *g, rng, a);
    EXPECT_EQ(a[0], 3) << t;
    EXPECT_EQ(a[1], t < 2 ? 1 : 3) << t;
    EXPECT_EQ(a[2], t < 5 ? 1 : 3) << t;
    std::fill(masks.begin(), masks.end(), 1.f);
  }
  // A new episode (mask 0) starts the count again.
  std::fill(masks.begin(), masks.end(), 0.f);
  PartnerStep step;
  step.rows = 3;
  step.masks = masks.data();
  int a[3];
  sw.Act(step, *g, rng, a);
  EXPECT_EQ(a[1], 1);
  sw.set_switch_steps({0, 1});
  EXPECT_THROW(sw.Begin(L, {0, 1, 0}, {}), InputError);
}

std::shared_ptr<PartnerPolicy> Convention(const TrainConfig& cfg, uint64_t seed, const std::string& name) {
  const ov::Layout L = ov::Layout::Load("cramped_room", ov::LayoutOptions{cfg.old_dynamics});
  auto actor = std::make_shared<agents::ActorNetwork>(LearnerConfig(cfg, L, "comedi", seed));
  Rng rng(seed);
  actor->Init(rng);
  return std::make_shared<NetworkPartner>(actor, name);
}

TEST(Comedi, ConventionRollsOutSelfCrossAndMixedPlayAndNamesTheBestMatch) {
  TrainConfig cfg = goat::testing::TinyTrainConfig(false);
  std::vector<std::shared_ptr<PartnerPolicy>> finished = {Convention(cfg, 11, "c1"), Convention(cfg, 12, "c2")};
  ComediTrainer first(cfg, "cramped_room", 3, {});
  const IterationStats f = first.Iterate();
  EXPECT_FALSE(f.extra.contains("best_match"));  // the first convention: self-play only
  EXPECT_EQ(f.env_steps, static_cast<int64_t>(cfg.envs) * cfg.episode_length);

  ComediTrainer t(cfg, "cramped_room", 3, finished);
  const auto critic1 = t.mappo().critic(1).State(), critic2 = t.mappo().critic(2).State();
  const IterationStats s = t.Iterate();
  // SP, XP and MP episodes all count: three rollouts of E environments.
  EXPECT_EQ(s.env_steps, 3 * static_cast<int64_t>(cfg.envs) * cfg.episode_length);
  ASSERT_TRUE(s.extra.contains("xp_returns"));
  const auto& xp = s.extra["xp_returns"];
  ASSERT_EQ(xp.size(), 2u);
  const std::string best = s.extra["best_match"];
  EXPECT_GE(xp[best].get<double>(), xp["c1"].get<double>());
  EXPECT_GE(xp[best].get<double>(), xp["c2"].get<double>());
  EXPECT_EQ(finished[t.best_match()]->name(), best);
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
  straight.Iterate();
  const IterationStats want = straight.Iterate();
  ComediTrainer first(cfg, "cramped_room", 4, finished);
  first.Iterate();
  first.SaveState(dir.string());
  ComediTrainer second(cfg, "cramped_room", 4, finished);
  second.LoadState(dir.string());
  const IterationStats got = second.Iterate();
  EXPECT_EQ(got.env_steps, want.env_steps);
  EXPECT_EQ(got.sparse_return, want.sparse_return);
  EXPECT_EQ(got.extra["xp_returns"], want.extra["xp_returns"]);
  EXPECT_EQ(got.policy_loss, want.policy_loss);
  fs::remove_all(dir);
  EXPECT_THROW(ComediTrainer(goat::testing::TinyTrainConfig(true), "cramped_room", 1, finished), InputError);
}

}  // namespace
}  // namespace goat::training
