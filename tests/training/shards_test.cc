// Sharded rollouts (issue 18): a merged rollout is its shards side by side (columns in environment
// order, time-major arrays interleaved), a sharded run is a function of its seed whatever the
// thread count, and a shard count that does not divide the environments is refused by name.
#include <gtest/gtest.h>

#include <cstring>

#include "game/check.h"
#include "tests/support/train_config.h"
#include "training/config.h"
#include "training/self_play.h"
#include "training/shards.h"

namespace goat::training {
namespace {

namespace ov = goat::overcooked;

TEST(Shards, AMergedRolloutIsItsShardsSideBySide) {
  TrainConfig c = goat::testing::TinyTrainConfig(true, 1, 6);
  const ov::Layout L = ov::Layout::Load("cramped_room", ov::LayoutOptions{c.old_dynamics});
  agents::ActorNetwork actor(LearnerConfig(c, L, "sp", 1));
  Rng init(1);
  actor.Init(init);
  agents::NetConfig nc;
  nc.width = L.width();
  nc.height = L.height();
  nc.channels = 52;
  nc.hidden = c.hidden;
  nc.outputs = 1;
  nc.conv = {c.conv_channels[0], c.conv_channels[1], c.conv_channels[2]};
  agents::RecurrentNet critic(nc);
  critic.Init(init);
  EpisodePlan plan;
  plan.seats.assign(6, {kLearner, kLearner});
  plan.seats[1] = {kLearner, 0};  // environment 1: a scripted partner in seat 1
  ScriptedPartner greedy("greedy");
  std::vector<PartnerPolicy*> partners = {&greedy};
  Rng rng(5);
  std::vector<ShardOrder> orders = SplitPlan(plan, 3, rng);
  ASSERT_EQ(orders.size(), 3u);
  EXPECT_EQ(orders[2].begin, 4);
  EXPECT_NE(orders[0].seed, orders[1].seed);
  RolloutOptions ro;
  const LearnerNets nets{actor.recurrent(), &critic};
  RolloutEngine engine(L, 2, c.episode_length, nullptr);
  std::vector<ShardOutput> alone;
  for (const auto& o : orders) alone.push_back(RunShard(engine, o, partners, &nets, ro));
  std::vector<ShardOutput> copy = alone;
  TrajectoryBuffer merged;
  const RolloutResult r = MergeShards(copy, orders, &merged);
  ASSERT_EQ(r.envs.size(), 6u);
  ASSERT_EQ(merged.N, 11);  // 12 seats, one of them the partner's
  EXPECT_EQ(merged.env, (std::vector<int>{0, 0, 1, 2, 2, 3, 3, 4, 4, 5, 5}));
  const int T = merged.T;
  const size_t cells = static_cast<size_t>(merged.critic_obs.size() / (static_cast<int64_t>(T) * merged.N));
  int col = 0;
  for (size_t k = 0; k < alone.size(); ++k) {
    const TrajectoryBuffer& b = alone[k].buffer;
    for (int n = 0; n < b.N; ++n, ++col) {
      for (int t = 0; t < T; ++t) {
        const size_t from = static_cast<size_t>(t) * b.N + n, to = static_cast<size_t>(t) * merged.N + col;
        ASSERT_EQ(merged.rewards[to], b.rewards[from]);
        ASSERT_EQ(merged.actions[to], b.actions[from]);
        ASSERT_EQ(merged.log_probs[to], b.log_probs[from]);
        ASSERT_EQ(merged.values[to], b.values[from]);
        ASSERT_EQ(0, std::memcmp(merged.critic_obs.data() + to * cells, b.critic_obs.data() + from * cells,
                                 cells * sizeof(float)));
      }
      for (size_t ch = 0; ch < b.h_actor.size(); ++ch)
        ASSERT_EQ(0, std::memcmp(merged.h_actor[ch].data() + col * c.hidden, b.h_actor[ch].data() + n * c.hidden,
                                 c.hidden * sizeof(float)));
    }
    for (size_t e = 0; e < alone[k].result.envs.size(); ++e)
      EXPECT_EQ(r.envs[orders[k].begin + e].sparse, alone[k].result.envs[e].sparse);
  }
  Rng again(5);
  EXPECT_THROW(SplitPlan(plan, 4, again), InputError);
}

TEST(Shards, AShardedRunIsAFunctionOfItsSeedOnAnyThreadCount) {
  std::vector<std::vector<float>> finals;
  for (int threads : {1, 2}) {
    TrainConfig c = goat::testing::TinyTrainConfig(true, threads, 6);
    c.rollout_shards = 3;
    SelfPlayTrainer t(c, "cramped_room", 9);
    IterationStats st;
    for (int i = 0; i < 2; ++i) st = t.Iterate();
    EXPECT_EQ(st.extra.value("rollout_shards", 0), 3);
    std::vector<float> w;
    for (const auto& [k, v] : t.actor().module().State()) w.insert(w.end(), v.data(), v.data() + v.size());
    finals.push_back(w);
  }
  EXPECT_EQ(finals[0], finals[1]);
}

TEST(Shards, ConfigRefusesAShardCountThatDoesNotDivideTheEnvironments) {
  try {
    ParseTrainConfig(R"({"envs": 6, "rollout_shards": 4})", "test.json");
    FAIL() << "accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("rollout_shards"), std::string::npos) << e.what();
  }
  EXPECT_EQ(ParseTrainConfig(R"({"envs": 6, "rollout_shards": 3})", "test.json").rollout_shards, 3);
}

}  // namespace
}  // namespace goat::training
