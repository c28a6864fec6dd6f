#include "game/env.h"

#include <gtest/gtest.h>

#include "game/check.h"
#include "game/rng.h"

namespace goat::overcooked {
namespace {

TEST(Env, HorizonAndEpisodeSummary) {
  Layout L = Layout::Load("cramped_room");
  Env env(L, 5);
  uint8_t stay[2] = {kStay, kStay};
  for (int t = 0; t < 5; ++t) {
    EXPECT_FALSE(env.done());
    env.Step(stay);
  }
  EXPECT_TRUE(env.done());
  EXPECT_THROW(env.Step(stay), InputError);
  uint8_t bad[2] = {9, 0};
  env.Reset();
  EXPECT_THROW(env.Step(bad), InputError);
  // Event times record the timestep of the state before the step.
  env.Reset();
  uint8_t up[2] = {kNorth, kStay};
  env.Step(up);  // player 0 (1,2) → (1,1)
  uint8_t west[2] = {kWest, kStay};
  env.Step(west);  // faces the onion dispenser (0,1)
  uint8_t interact[2] = {kInteract, kStay};
  env.Step(interact);
  ASSERT_EQ(env.event_times(kOnionPickup, 0).size(), 1u);
  EXPECT_EQ(env.event_times(kOnionPickup, 0)[0], 2);
  EXPECT_THROW(Env(L, 0), InputError);
}

// EnvBatch equals independent sequential stepping, on 1 and on 2 threads, including the automatic
// reset at the horizon and the observation buffers.
TEST(EnvBatch, MatchesSequentialSteppingOnAnyThreadCount) {
  Layout L = Layout::Load("counter_circuit_o_1order");
  const int envs = 37, horizon = 50, steps = 120;
  Rng rng(5);
  std::vector<uint8_t> actions(static_cast<size_t>(steps) * envs * 2);
  for (auto& a : actions) a = static_cast<uint8_t>(rng.Below(6));
  struct Out {
    std::vector<float> lossless, feat, sparse, shaped, ep;
    std::vector<uint8_t> done;
    std::vector<uint32_t> events;
  };
  auto run = [&](int threads) {
    ThreadPool pool(threads);
    EnvBatch batch(L, envs, horizon, &pool);
    const BatchSpec& sp = batch.spec();
    EXPECT_EQ(sp.featurize_per_player, 96);
    EXPECT_EQ(sp.lossless_per_player, 8u * 5 * 26);
    Out o;
    o.lossless.resize(envs * 2 * sp.lossless_per_player);
    o.feat.resize(envs * 2 * 96);
    o.sparse.resize(envs * 2);
    o.shaped.resize(envs * 2);
    o.ep.resize(envs);
    o.done.resize(envs);
    o.events.resize(envs * 2);
    BatchBuffers b{o.lossless.data(), o.feat.data(), o.sparse.data(), o.shaped.data(),
                   o.events.data(),   o.done.data(), o.ep.data()};
    batch.Reset(b);
    std::vector<Out> trace;
    for (int t = 0; t < steps; ++t) {
      batch.Step(&actions[static_cast<size_t>(t) * envs * 2], b);
      trace.push_back(o);
    }
    return trace;
  };
  auto one = run(1), two = run(2), three = run(3);
  // Sequential reference.
  std::vector<State> states(envs, L.start_state());
  std::vector<float> ret(envs, 0), lossless(2 * LosslessSize(L)), feat(2 * 96);
  int resets = 0;
  for (int t = 0; t < steps; ++t) {
    for (int e = 0; e < envs; ++e) {
      StepResult r;
      StepInPlace(L, states[e], &actions[(static_cast<size_t>(t) * envs + e) * 2], r);
      ret[e] += static_cast<float>(r.sparse[0] + r.sparse[1]);
      bool done = states[e].timestep >= horizon;
      ASSERT_EQ(one[t].done[e], done);
      ASSERT_EQ(one[t].sparse[e * 2], r.sparse[0]);
      ASSERT_EQ(one[t].shaped[e * 2 + 1], r.shaped[1]);
      ASSERT_EQ(one[t].events[e * 2], r.events[0]);
      if (done) {
        ASSERT_EQ(one[t].ep[e], ret[e]);
        ret[e] = 0;
        states[e] = L.start_state();
        ++resets;
      }
      EncodeLosslessBoth(L, states[e], horizon, lossless.data());
      Featurize(L, states[e], FeatureMode::kDefault, feat.data());
      ASSERT_TRUE(std::equal(lossless.begin(), lossless.end(),
                             one[t].lossless.begin() + e * lossless.size()));
      ASSERT_TRUE(std::equal(feat.begin(), feat.end(), one[t].feat.begin() + e * feat.size()));
    }
    ASSERT_EQ(one[t].lossless, two[t].lossless);
    ASSERT_EQ(one[t].feat, two[t].feat);
    ASSERT_EQ(one[t].sparse, two[t].sparse);
    ASSERT_EQ(one[t].done, two[t].done);
    ASSERT_EQ(one[t].ep, two[t].ep);
    ASSERT_EQ(one[t].lossless, three[t].lossless);
    ASSERT_EQ(one[t].events, three[t].events);
  }
  EXPECT_EQ(resets, 2 * envs);
}

TEST(EnvBatch, RejectsBadActions) {
  Layout L = Layout::Load("cramped_room");
  EnvBatch batch(L, 2, 400);
  std::vector<uint8_t> a = {0, 1, 2, 7};
  BatchBuffers b;
  EXPECT_THROW(batch.Step(a.data(), b), InputError);
  EXPECT_THROW(EnvBatch(L, 0, 400), InputError);
}

TEST(ThreadPool, RunsEveryChunkOnce) {
  ThreadPool pool(3);
  for (int round = 0; round < 50; ++round) {
    std::vector<int> hits(17, 0);
    pool.ParallelFor(17, [&](int c) { hits[c]++; });
    for (int h : hits) ASSERT_EQ(h, 1);
  }
}

}  // namespace
}  // namespace goat::overcooked
