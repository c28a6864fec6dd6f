// Self-play MAPPO: determinism by seed and thread count, resume equivalence, and that the
// update moves the policy.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "game/check.h"
#include "tests/support/train_config.h"
#include "training/self_play.h"

namespace goat::training {
namespace {

TrainConfig Tiny(bool recurrent, int threads = 1) { return goat::testing::TinyTrainConfig(recurrent, threads); }

// The stats without wall-clock timings.
std::string Deterministic(const IterationStats& s) {
  nlohmann::json j = nlohmann::json::parse(s.Json());
  j.erase("rollout_s");
  j.erase("inference_s");
  j.erase("update_s");
  return j.dump();
}

std::vector<float> Params(MappoTrainer& t) {
  std::vector<float> out;
  for (auto& [name, p] : t.actor().module().Parameters())
    out.insert(out.end(), p->value.data(), p->value.data() + p->value.size());
  for (auto& [name, p] : t.critic().Parameters())
    out.insert(out.end(), p->value.data(), p->value.data() + p->value.size());
  return out;
}

TEST(SelfPlay, DeterministicForASeedOnAnyThreadCount) {
  for (bool recurrent : {false, true}) {
    SelfPlayTrainer a(Tiny(recurrent, 1), "cramped_room", 7), b(Tiny(recurrent, 2), "cramped_room", 7);
    for (int i = 0; i < 2; ++i) EXPECT_EQ(Deterministic(a.Iterate()), Deterministic(b.Iterate()));
    EXPECT_EQ(Params(a), Params(b));
    EXPECT_EQ(a.env_steps(), 2 * 3 * 20);
    SelfPlayTrainer c(Tiny(recurrent, 1), "cramped_room", 8);
    c.Iterate();
    c.Iterate();
    EXPECT_NE(Params(a), Params(c));
  }
}

TEST(SelfPlay, ResumedRunEndsWhereAnUninterruptedOneDoes) {
  for (bool recurrent : {false, true}) {
    SelfPlayTrainer straight(Tiny(recurrent), "cramped_room", 3);
    for (int i = 0; i < 3; ++i) straight.Iterate();
    SelfPlayTrainer first(Tiny(recurrent), "cramped_room", 3);
    first.Iterate();
    const std::string dir = ::testing::TempDir() + "/goat-sp-resume-" + (recurrent ? "r" : "f");
    std::filesystem::remove_all(dir);
    first.SaveState(dir);
    SelfPlayTrainer resumed(Tiny(recurrent), "cramped_room", 3);
    resumed.LoadState(dir);
    EXPECT_EQ(resumed.iteration(), 1);
    resumed.Iterate();
    IterationStats last = resumed.Iterate();
    EXPECT_EQ(last.iteration, 3);
    EXPECT_EQ(Params(resumed), Params(straight));
  }
}

TEST(SelfPlay, UpdateChangesThePolicyAndReportsSaneStatistics) {
  SelfPlayTrainer t(Tiny(false), "cramped_room", 1);
  std::vector<float> before = Params(t);
  IterationStats s = t.Iterate();
  EXPECT_NE(Params(t), before);
  EXPECT_GT(s.entropy, 1.5);  // near log 6 = 1.79 at the start
  EXPECT_LE(s.entropy, std::log(6.0) + 1e-6);
  EXPECT_NEAR(s.ratio, 1.0, 0.1);
  EXPECT_GT(s.actor_grad_norm, 0);
  EXPECT_GT(s.critic_grad_norm, 0);
  EXPECT_DOUBLE_EQ(s.shaping_factor, 1.0);
  IterationStats s2 = t.Iterate();
  EXPECT_NEAR(s2.shaping_factor, 1.0 - 60.0 / 1000.0, 1e-12);
}

TEST(SelfPlay, EntropyCoefficientMovesLinearlyToItsFinalValue) {
  TrainConfig c = Tiny(false);
  c.env_steps = 240;  // 4 iterations of 3 envs x 20 steps
  c.entropy_coef = 0.05;
  c.entropy_final = 0.01;
  SelfPlayTrainer t(c, "cramped_room", 1);
  for (double want : {0.05, 0.04, 0.03, 0.02, 0.01}) EXPECT_NEAR(t.Iterate().entropy_coef, want, 1e-12);
  EXPECT_NEAR(t.Iterate().entropy_coef, 0.01, 1e-12);  // past env_steps it stays at the final value
  // Without entropy_final (in a preset or in C++) the coefficient is constant.
  EXPECT_EQ(ParseTrainConfig(R"({"entropy_coef": 0.03})", "p").EntropyCoefAt(1.0), 0.03);
  EXPECT_EQ(ParseTrainConfig(R"({"entropy_coef": 0.03, "entropy_final": 0})", "p").EntropyCoefAt(1.0), 0.0);
  TrainConfig constant = Tiny(false);
  constant.entropy_coef = 0.07;
  SelfPlayTrainer t2(constant, "cramped_room", 1);
  EXPECT_NEAR(t2.Iterate().entropy_coef, 0.07, 1e-12);
  EXPECT_NEAR(t2.Iterate().entropy_coef, 0.07, 1e-12);
  // The run directory's config keeps the schedule (or its absence) through a round trip.
  EXPECT_FALSE(ParseTrainConfig(TrainConfigJson(constant), "p").entropy_final.has_value());
  EXPECT_EQ(ParseTrainConfig(TrainConfigJson(c), "p").entropy_final, 0.01);
}

}  // namespace
}  // namespace goat::training

namespace goat::training {
namespace {

// Minibatches: a random partition of the chunks per epoch, still a function of the seed alone.
TEST(SelfPlay, MinibatchesAreDeterministicAndResumable) {
  TrainConfig c = Tiny(true);
  c.episode_length = 40;
  c.minibatches = 3;
  SelfPlayTrainer a(c, "cramped_room", 5), b(c, "cramped_room", 5);
  c.threads = 2;
  SelfPlayTrainer two(c, "cramped_room", 5);
  for (int i = 0; i < 2; ++i) {
    a.Iterate();
    b.Iterate();
    two.Iterate();
  }
  EXPECT_EQ(Params(a), Params(b));
  EXPECT_EQ(Params(a), Params(two));
  TrainConfig one = c;
  one.minibatches = 1;
  SelfPlayTrainer d(one, "cramped_room", 5);
  d.Iterate();
  d.Iterate();
  EXPECT_NE(Params(a), Params(d));  // more Adam steps, other weights
}

// random_start: the first states of an iteration differ from the layout's start; still seeded.
TEST(SelfPlay, RandomStartIsSeeded) {
  TrainConfig c = Tiny(false);
  c.random_start = true;
  SelfPlayTrainer a(c, "cramped_room", 2), b(c, "cramped_room", 2);
  a.Iterate();
  b.Iterate();
  EXPECT_EQ(Params(a), Params(b));
  SelfPlayTrainer fixed(Tiny(false), "cramped_room", 2);
  fixed.Iterate();
  EXPECT_NE(Params(a), Params(fixed));
}

// BC+RL: a frozen MLP partner in the other seat; only the learner trains.
TEST(SelfPlay, FrozenPartnerStaysFrozenAndTheLearnerTrains) {
  agents::CheckpointConfig pc;
  pc.type = "mlp";
  pc.observation = "featurize";
  pc.channels = 96;
  pc.hidden = 16;
  pc.layout = "cramped_room";
  pc.width = 5;
  pc.height = 4;
  pc.old_dynamics = true;
  auto partner = std::make_shared<agents::ActorNetwork>(pc);
  Rng r(3);
  partner->Init(r);
  const auto before = partner->module().State();
  PoolOptions po;
  po.algorithm = "bcrl";
  auto pool = std::vector<std::shared_ptr<PartnerPolicy>>{std::make_shared<NetworkPartner>(partner, "bc")};
  PoolTrainer t(Tiny(false), "cramped_room", 9, pool, po);
  const std::vector<float> p0 = Params(t);
  IterationStats s = t.Iterate();
  EXPECT_EQ(t.env_steps(), 3 * 20);
  EXPECT_TRUE(std::isfinite(s.policy_loss) && std::isfinite(s.value_loss));
  EXPECT_NE(Params(t), p0);
  for (const auto& [name, v] : partner->module().State())
    EXPECT_EQ(std::vector<float>(v.data(), v.data() + v.size()),
              std::vector<float>(before.at(name).data(), before.at(name).data() + before.at(name).size()))
        << name;
  EXPECT_EQ(t.actor().config().algorithm, "bcrl");
  pc.layout = "asymmetric_advantages";
  auto other = std::vector<std::shared_ptr<PartnerPolicy>>{
      std::make_shared<NetworkPartner>(std::make_shared<agents::ActorNetwork>(pc), "bc")};
  EXPECT_THROW(PoolTrainer(Tiny(false), "cramped_room", 9, other, po), InputError);
}

}  // namespace
}  // namespace goat::training
