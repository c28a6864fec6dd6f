// The training platform: rollouts with partners per environment (frozen networks, scripted
// agents, latent-conditioned decoders), the policy-id planes, in-memory evaluation, and the MAPPO
// updater over several buffers.
#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include "agents/checkpoint.h"
#include "game/check.h"
#include "game/encodings.h"
#include "game/env.h"
#include "tests/support/train_config.h"
#include "training/evaluation.h"
#include "training/mappo.h"
#include "training/rollout.h"
#include "training/self_play.h"

namespace goat::training {
namespace {

namespace ov = goat::overcooked;

TrainConfig Tiny(bool recurrent, int threads = 1) {
  TrainConfig c = goat::testing::TinyTrainConfig(recurrent, threads, 30);
  c.ppo_epochs = 1;
  return c;
}

// A small recurrent CNN actor for cramped_room whose head is scaled so that its most likely
// action has probability ~1: it acts as a deterministic function of what it has seen.
std::shared_ptr<agents::ActorNetwork> SharpPartner(uint64_t seed, int horizon) {
  agents::CheckpointConfig pc;
  pc.type = "recurrent";
  pc.layout = "cramped_room";
  pc.width = 5;
  pc.height = 4;
  pc.old_dynamics = true;
  pc.hidden = 16;
  pc.conv = {4, 8, 4};
  pc.horizon = horizon;
  auto p = std::make_shared<agents::ActorNetwork>(pc);
  Rng r(seed);
  p->Init(r);
  for (auto& [name, param] : p->module().Parameters())
    if (name.rfind("head.", 0) == 0) {
      for (int64_t i = 0; i < param->value.size(); ++i) param->value.data()[i] *= 1e5f;
      param->Touch();
    }
  return p;
}

std::map<std::string, std::vector<float>> Weights(agents::ActorNetwork& a) {
  std::map<std::string, std::vector<float>> out;
  for (const auto& [k, t] : a.module().State()) out[k] = std::vector<float>(t.data(), t.data() + t.size());
  return out;
}

TEST(Rollout, ThreeFrozenPartnersUniformIdPlanesFrozenWeightsSeparateState) {
  const int T = 20;
  std::vector<std::shared_ptr<agents::ActorNetwork>> nets = {SharpPartner(1, T), SharpPartner(2, T), SharpPartner(3, T)};
  std::vector<std::shared_ptr<PartnerPolicy>> pool;
  for (int k = 0; k < 3; ++k) pool.push_back(std::make_shared<NetworkPartner>(nets[k], "p" + std::to_string(k)));
  std::vector<std::map<std::string, std::vector<float>>> before;
  for (auto& n : nets) before.push_back(Weights(*n));
  PoolOptions po;
  po.algorithm = "fcp";
  PoolTrainer trainer(Tiny(true), "cramped_room", 5, pool, po);
  EXPECT_EQ(trainer.mappo().critic_channels(), 54);
  std::map<std::pair<int, int>, int> counts;  // (partner, learner seat) → environments
  const int iterations = 12;
  for (int it = 0; it < iterations; ++it) {
    trainer.Iterate();
    const TrajectoryBuffer& b = trainer.buffer();
    ASSERT_EQ(b.N, 30);  // one learner column per environment
    for (int n = 0; n < b.N; ++n) {
      ASSERT_GE(b.partner[n], 0);
      ASSERT_LT(b.partner[n], 3);
      ++counts[{b.partner[n], b.seat[n]}];
      // The critic's planes: [own 26, own id = −1, other 26, other id = (k+1)/n] in every cell of
      // every step.
      const float want = static_cast<float>(b.partner[n] + 1) / 3.f;
      const int cells = 5 * 4, C = 54;
      for (int t : {0, 7, T - 1})
        for (int cell = 0; cell < cells; ++cell) {
          const float* c = b.critic_obs.data() + ((static_cast<size_t>(t) * b.N + n) * cells + cell) * C;
          ASSERT_EQ(c[26], -1.f);
          ASSERT_EQ(c[53], want);
        }
    }
    // Each environment's partner seat is the other one.
    for (const EnvOutcome& o : trainer.last_rollout().envs) {
      EXPECT_TRUE((o.seats[0] == kLearner) != (o.seats[1] == kLearner));
    }
  }
  // Uniform over the 6 (partner, seat) pairs: 360 draws, 60 expected each; a chi-square above 20.5
  // (5 degrees of freedom) has probability 0.001.
  double chi2 = 0;
  for (int k = 0; k < 3; ++k)
    for (int s = 0; s < 2; ++s) {
      const double got = counts[{k, s}];
      chi2 += (got - 60.0) * (got - 60.0) / 60.0;
    }
  EXPECT_LT(chi2, 20.5);
  for (int k = 0; k < 3; ++k) EXPECT_EQ(Weights(*nets[k]), before[k]) << "partner " << k << " changed";

  // Separate recurrent state: replay each environment of the last rollout with its partner alone
  // (a fresh agent, batch of one): the sharp partner must pick the very actions it picked inside
  // the batch, which it only does when its GRU state was its own all along.
  RolloutEngine engine(trainer.layout(), 12, T, nullptr);
  EpisodePlan plan;
  for (int e = 0; e < 12; ++e) plan.seats.push_back(e % 2 ? std::array<int, 2>{e % 3, (e + 1) % 3}
                                                          : std::array<int, 2>{(e + 2) % 3, e % 3});
  RolloutOptions ro;
  ro.record_actions = true;
  std::vector<PartnerPolicy*> partners = {pool[0].get(), pool[1].get(), pool[2].get()};
  Rng rng(17);
  const RolloutResult r = engine.Run(plan, partners, nullptr, nullptr, ro, rng);
  ASSERT_EQ(r.actions.size(), static_cast<size_t>(T) * 12 * 2);
  int checked = 0;
  for (int e = 0; e < 12; ++e) {
    std::unique_ptr<agents::NetworkAgent> alone[2];
    for (int s = 0; s < 2; ++s) {
      alone[s] = std::make_unique<agents::NetworkAgent>(nets[plan.seats[e][s]], "alone", true);
      alone[s]->Reset(trainer.layout(), s);
    }
    ov::Env env(trainer.layout(), T);
    Rng unused(0);
    for (int t = 0; t < T; ++t) {
      uint8_t joint[2];
      for (int s = 0; s < 2; ++s) {
        joint[s] = r.actions[(static_cast<size_t>(t) * 12 + e) * 2 + s];
        EXPECT_EQ(alone[s]->Act(env.state(), unused), joint[s]) << "env " << e << " seat " << s << " step " << t;
        ++checked;
      }
      env.Step(joint);
    }
  }
  EXPECT_EQ(checked, 12 * 2 * T);
}

// A stand-in latent decoder: its logits pick action round(z[0]) with certainty and its state
// counts steps, so each seat's z and state can be told apart.
class CountingDecoder : public LatentDecoder {
 public:
  int z_dim() const override { return 2; }
  int hidden() const override { return 3; }
  void Step(const nn::Tensor& obs, const nn::Tensor& z, nn::Tensor& h, const float* masks,
            nn::Tensor& logits) override {
    const int B = obs.dim(0);
    logits.Resize({B, 6});
    for (int b = 0; b < B; ++b) {
      float* hb = h.data() + b * 3;
      if (masks && masks[b] == 0.f) std::fill(hb, hb + 3, 0.f);
      hb[0] += 1;
      steps_seen.push_back(hb[0]);
      const int a = static_cast<int>(std::lround(z.data()[b * 2])) % 6;
      for (int k = 0; k < 6; ++k) logits.data()[b * 6 + k] = k == a ? 0.f : -1e30f;
    }
  }
  std::vector<float> steps_seen;
};

TEST(Rollout, LatentPartnerActsOnItsOwnZPerEnvironment) {
  const ov::Layout layout = ov::Layout::Load("cramped_room", ov::LayoutOptions{true});
  auto decoder = std::make_shared<CountingDecoder>();
  LatentPartner latent(decoder, "vae");
  RolloutEngine engine(layout, 6, 10, nullptr);
  EpisodePlan plan;
  for (int e = 0; e < 6; ++e) {
    plan.seats.push_back({0, 1});
    plan.z.push_back({std::vector<float>{static_cast<float>(e), 0.f}, {}});
  }
  ScriptedPartner stay("stay");
  RolloutOptions ro;
  ro.record_actions = true;
  Rng rng(3);
  const RolloutResult r = engine.Run(plan, {&latent, &stay}, nullptr, nullptr, ro, rng);
  for (int t = 0; t < 10; ++t)
    for (int e = 0; e < 6; ++e) {
      EXPECT_EQ(r.actions[(static_cast<size_t>(t) * 6 + e) * 2], e % 6);
      EXPECT_EQ(r.actions[(static_cast<size_t>(t) * 6 + e) * 2 + 1], ov::kStay);
    }
  // One state row per seat: every row counted 1, 2, …, 10.
  ASSERT_EQ(decoder->steps_seen.size(), 60u);
  for (int t = 0; t < 10; ++t)
    for (int e = 0; e < 6; ++e) EXPECT_EQ(decoder->steps_seen[t * 6 + e], t + 1);
  // The partner's own self-play (GOAT §2.6: not counted in the budget): both seats the latent
  // policy, each seat with its own z and its own state row.
  EpisodePlan self;
  for (int e = 0; e < 6; ++e) {
    self.seats.push_back({0, 0});
    self.z.push_back({std::vector<float>{1.f, 0.f}, std::vector<float>{3.f, 0.f}});
  }
  decoder->steps_seen.clear();
  const RolloutResult sp = engine.Run(self, {&latent}, nullptr, nullptr, ro, rng);
  for (int t = 0; t < 10; ++t)
    for (int e = 0; e < 6; ++e) {
      EXPECT_EQ(sp.actions[(static_cast<size_t>(t) * 6 + e) * 2], 1);
      EXPECT_EQ(sp.actions[(static_cast<size_t>(t) * 6 + e) * 2 + 1], 3);
    }
  EXPECT_EQ(decoder->steps_seen.size(), 120u);  // 12 rows a step
  EXPECT_EQ(decoder->steps_seen.back(), 10);
  // A latent policy without latents, or with the wrong size, is refused.
  EpisodePlan bad = plan;
  bad.z.clear();
  EXPECT_THROW(engine.Run(bad, {&latent, &stay}, nullptr, nullptr, ro, rng), InputError);
  bad = plan;
  bad.z[2][0] = {1.f};
  EXPECT_THROW(engine.Run(bad, {&latent, &stay}, nullptr, nullptr, ro, rng), InputError);
}

// The VAE decoder block's single step matches its sequence forward.
TEST(Rollout, LatentActorStepMatchesItsSequenceForward) {
  agents::LatentRecurrentActor net(26, 5, 4, 3, 6, 8);
  Rng r(4);
  net.Init(r);
  const int T = 4, B = 2;
  nn::Tensor obs({T * B, 5, 4, 26}), side({T * B, 3});
  for (int64_t i = 0; i < obs.size(); ++i) obs.data()[i] = static_cast<float>((i * 7919) % 5);
  for (int64_t i = 0; i < side.size(); ++i) side.data()[i] = static_cast<float>(i % 3) - 1.f;
  std::vector<float> masks(T * B, 1.f);
  for (int b = 0; b < B; ++b) masks[b] = 0.f;
  const nn::Tensor seq = net.ForwardSequence(obs, side, T, masks.data());
  nn::Tensor h({B, 8}), o1({B, 5, 4, 26}), s1({B, 3}), out;
  for (int t = 0; t < T; ++t) {
    std::copy(obs.data() + t * B * 520, obs.data() + (t + 1) * B * 520, o1.data());
    std::copy(side.data() + t * B * 3, side.data() + (t + 1) * B * 3, s1.data());
    net.Step(o1, s1, h, masks.data() + t * B, out);
    for (int i = 0; i < B * 6; ++i) EXPECT_NEAR(out.data()[i], seq.data()[t * B * 6 + i], 1e-5) << t;
  }
}

TEST(Evaluation, InMemoryBothSeatsDeterministicOnAnyThreadCount) {
  const ov::Layout layout = ov::Layout::Load("cramped_room", ov::LayoutOptions{true});
  ScriptedPartner greedy("greedy"), random("random");
  ThreadPool one(1), two(2);
  auto a = EvaluateWith(layout, greedy, {&greedy, &random}, 3, 400, 9, &one);
  auto b = EvaluateWith(layout, greedy, {&greedy, &random}, 3, 400, 9, &two);
  ASSERT_EQ(a.size(), 2u);
  for (int j = 0; j < 2; ++j)
    for (int s = 0; s < 2; ++s) {
      EXPECT_EQ(a[j].seat[s].returns, b[j].seat[s].returns);
      EXPECT_EQ(a[j].seat[s].returns.size(), 3u);
      EXPECT_EQ(a[j].seat[s].agent_seat, s);
    }
  EXPECT_EQ(a[0].partner, "greedy");
  // Two greedy cooks deliver soups on cramped_room; the sparse return is 20 per delivery.
  EXPECT_GT(a[0].mean, 40);
  for (int s = 0; s < 2; ++s)
    for (size_t k = 0; k < 3; ++k) EXPECT_EQ(a[0].seat[s].returns[k], 20.0 * a[0].seat[s].deliveries[k]);
  EXPECT_GT(a[0].mean, a[1].mean);
}

// Several buffers in one update: a zero-weight second buffer (with its own critic) leaves the
// actor exactly where the first buffer alone takes it; a negative weight moves it elsewhere.
TEST(Mappo, SeveralBuffersWithTheirOwnCriticsAndWeights) {
  TrainConfig c = Tiny(false);
  c.envs = 3;
  const ov::Layout layout = ov::Layout::Load("cramped_room", ov::LayoutOptions{true});
  const agents::CheckpointConfig ac = LearnerConfig(c, layout, "test", 3);
  ThreadPool pool(1);
  RolloutEngine engine(layout, 3, c.episode_length, &pool);
  auto collect = [&](Mappo& m, TrajectoryBuffer& b, uint64_t seed) {
    EpisodePlan plan;
    plan.seats.assign(3, {kLearner, kLearner});
    RolloutOptions ro;
    ro.recurrent = false;
    Rng rng(seed);
    const LearnerNets nets = m.nets();
    engine.Run(plan, {}, &nets, &b, ro, rng);
    m.ComputeAdvantages(b);
  };
  // w scales the term's advantages inside the clipped objective; the entropy bonus is per term
  // and unweighted.
  auto run = [&](int terms, double w, double entropy, double pre_scale) {
    Mappo m(c, ac, 52, 3, &pool, 2);
    TrajectoryBuffer b1, b2;
    collect(m, b1, 1);
    collect(m, b2, 2);
    for (float& a : b2.advantages) a *= static_cast<float>(pre_scale);
    Rng rng(5);
    std::vector<UpdateTerm> t = {{&b1, 0, 1.0}};
    if (terms == 2) t.push_back({&b2, 1, w});
    m.Update(t, entropy, rng);
    return Weights(m.actor());
  };
  const auto alone = run(1, 0, 0.0, 1);
  EXPECT_EQ(run(2, 0.0, 0.0, 1), alone);  // no advantage, no entropy: the second term moves nothing
  EXPECT_NE(run(2, 0.0, 0.01, 1), run(1, 0, 0.01, 1));  // its entropy bonus still counts
  EXPECT_NE(run(2, -0.25, 0.01, 1), run(1, 0, 0.01, 1));
  // A weight is the same as advantages scaled beforehand (inside the clip).
  EXPECT_EQ(run(2, -0.25, 0.01, 1), run(2, 1.0, 0.01, -0.25));
}

}  // namespace
}  // namespace goat::training
