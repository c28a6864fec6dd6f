// Rollouts over Cyclone DDS on loopback (issue 18): an iteration's shards spread over two worker
// threads give exactly the numbers of the same sharded run in-process; pool partners (a network and
// a scripted agent) travel to the workers; a worker that goes silent mid-iteration has its order
// re-issued; malformed orders and results are ignored and counted.
#include <gtest/gtest.h>

#include <dds/dds.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <mutex>
#include <thread>

#include "game/check.h"
#include "goat_dds.h"
#include "dds/agents.h"
#include "training/remote/collector.h"
#include "training/remote/worker.h"
#include "game/overcooked.h"
#include "training/config.h"
#include "training/latent.h"
#include "training/self_play.h"

namespace goat::training::remote {
namespace {

using namespace std::chrono_literals;
namespace ov = goat::overcooked;

int DomainFor(int test) { return static_cast<int>(1 + (getpid() * 7 + test) % 200); }

bool WaitFor(const std::function<bool()>& f, std::chrono::milliseconds limit = 10000ms) {
  const auto end = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < end) {
    if (f()) return true;
    std::this_thread::sleep_for(2ms);
  }
  return f();
}

// A rollout worker in this process: heartbeats (an AgentWorker with no agents) and a RolloutServer.
struct Worker {
  Worker(dds::Domain& d, const std::string& name, RolloutHandler handler = MakeRolloutHandler(1))
      : agent(std::make_unique<dds::AgentWorker>(d, name, std::vector<std::string>{})),
        rollouts(std::make_unique<RolloutServer>(d, name, std::move(handler))) {
    RolloutServer* r = rollouts.get();
    agent->set_rollouts(1, [r] { return r->orders_done(); });
    thread = std::thread([this] { agent->Run(); });
  }
  ~Worker() {
    Silence();
    rollouts.reset();
  }
  // Heartbeats stop (the worker looks dead to the trainer).
  void Silence() {
    std::lock_guard<std::mutex> lock(mu);
    if (!thread.joinable()) return;
    agent->Stop();
    thread.join();
  }
  std::unique_ptr<dds::AgentWorker> agent;
  std::unique_ptr<RolloutServer> rollouts;
  std::thread thread;
  std::mutex mu;
};

training::TrainConfig SmallConfig() {
  training::TrainConfig c = training::LoadTrainConfig("smoke_sp");
  c.envs = 4;
  c.episode_length = 40;
  c.chunk_length = 10;
  c.ppo_epochs = 2;
  c.minibatches = 2;
  c.rollout_shards = 2;
  c.threads = 1;
  c.conv_channels = {8, 8, 8};
  c.hidden = 16;
  return c;
}

void ExpectSameWeights(agents::ActorNetwork& a, agents::ActorNetwork& b) {
  auto sa = a.module().State(), sb = b.module().State();
  ASSERT_EQ(sa.size(), sb.size());
  for (auto& [name, t] : sa) {
    const nn::Tensor& u = sb.at(name);
    ASSERT_EQ(t.size(), u.size()) << name;
    EXPECT_EQ(0, std::memcmp(t.data(), u.data(), sizeof(float) * t.size())) << name << " differs";
  }
}

TEST(DdsRollouts, SelfPlayOnTwoWorkersEqualsTheSameShardedRunInProcess) {
  const training::TrainConfig cfg = SmallConfig();
  training::SelfPlayTrainer local(cfg, "cramped_room", 7);
  std::vector<training::IterationStats> want;
  for (int i = 0; i < 2; ++i) want.push_back(local.Iterate());

  dds::Domain d(DomainFor(10));
  Worker w1(d, "w1"), w2(d, "w2");
  DdsCollectorOptions o;
  o.workers = 2;
  o.wait_s = 20;
  DdsCollector collector(d, o);
  training::SelfPlayTrainer remote(cfg, "cramped_room", 7);
  remote.set_collector(&collector);
  for (int i = 0; i < 2; ++i) {
    const training::IterationStats got = remote.Iterate();
    EXPECT_EQ(got.sparse_return, want[i].sparse_return);
    EXPECT_EQ(got.shaped_return, want[i].shaped_return);
    EXPECT_EQ(got.policy_loss, want[i].policy_loss);
    EXPECT_EQ(got.value_loss, want[i].value_loss);
    EXPECT_EQ(got.env_steps, want[i].env_steps);
  }
  ExpectSameWeights(local.actor(), remote.actor());
  // Both workers took part.
  EXPECT_EQ(collector.stats().results, 4u);
  EXPECT_EQ(collector.stats().shards_by_worker.size(), 2u);
  EXPECT_GT(collector.stats().wire_mb, 0);
}

TEST(DdsRollouts, PoolPartnersTravelAndASilentWorkersOrderIsReissued) {
  training::TrainConfig cfg = SmallConfig();
  cfg.envs = 6;
  cfg.rollout_shards = 3;
  const ov::Layout L = ov::Layout::Load("cramped_room", ov::LayoutOptions{cfg.old_dynamics});
  auto member = std::make_shared<agents::ActorNetwork>(training::LearnerConfig(cfg, L, "sp", 3));
  Rng init(3);
  member->Init(init);
  auto pool = [&] {
    return std::vector<std::shared_ptr<training::PartnerPolicy>>{
        std::make_shared<training::NetworkPartner>(member, "member0"),
        std::make_shared<training::ScriptedPartner>("greedy")};
  };
  training::PoolTrainer local(cfg, "cramped_room", 11, pool());
  std::vector<training::IterationStats> want;
  for (int i = 0; i < 2; ++i) want.push_back(local.Iterate());

  dds::Domain d(DomainFor(11));
  // w2 hangs in its first order and stops its heartbeats: the trainer must re-issue that order.
  std::atomic<bool> hung{false}, release{false};
  auto real = MakeRolloutHandler(1);
  Worker* w2_ptr = nullptr;
  auto hanging = [&](const WorkOrder& order, const WeightsLookup& weights) -> WorkDone {
    if (!hung.exchange(true)) {
      std::thread([&] { w2_ptr->Silence(); }).detach();
      while (!release) std::this_thread::sleep_for(5ms);
      throw InputError("hung worker released");
    }
    return real(order, weights);
  };
  Worker w1(d, "w1"), w2(d, "w2", hanging);
  w2_ptr = &w2;
  DdsCollectorOptions o;
  o.workers = 2;
  o.wait_s = 20;
  o.dead_ms = 1500;
  DdsCollector collector(d, o);
  training::PoolTrainer remote(cfg, "cramped_room", 11, pool());
  remote.set_collector(&collector);
  for (int i = 0; i < 2; ++i) {
    const training::IterationStats got = remote.Iterate();
    EXPECT_EQ(got.sparse_return, want[i].sparse_return);
    EXPECT_EQ(got.policy_loss, want[i].policy_loss);
  }
  release = true;
  ExpectSameWeights(local.actor(), remote.actor());
  EXPECT_TRUE(hung.load());
  EXPECT_GE(collector.stats().reissued, 1u);
  EXPECT_EQ(collector.stats().shards_by_worker.count("w2"), 0u);
}

// A VAE-decoder stand-in that knows its architecture (as LoadVae's decoders do).
std::shared_ptr<training::LatentDecoder> Decoder() {
  agents::CheckpointConfig c;
  c.type = "latent";
  c.width = 5;
  c.height = 4;
  c.hidden = 8;
  c.conv = {4, 4, 4};
  c.layout = "cramped_room";
  c.z.assign(3, 0.f);
  auto actor = std::make_shared<agents::ActorNetwork>(c);
  Rng rng(5);
  actor->Init(rng);
  return std::make_shared<training::LatentActorDecoder>(
      std::shared_ptr<agents::LatentRecurrentActor>(actor, actor->latent()), 3, c);
}

TEST(DdsRollouts, GoatsPartnerSelfPlayAndCrossPlayRunOnWorkersWithTheSameNumbers) {
  training::TrainConfig cfg = SmallConfig();
  cfg.placement_bonus = 0;
  auto dec = Decoder();
  training::GoatTrainer local(cfg, "cramped_room", 3, dec, training::AdversaryOptions{});
  std::vector<training::IterationStats> want;
  for (int i = 0; i < 2; ++i) want.push_back(local.Iterate());

  dds::Domain d(DomainFor(13));
  Worker w1(d, "w1"), w2(d, "w2");
  DdsCollectorOptions o;
  o.workers = 2;
  o.wait_s = 20;
  DdsCollector collector(d, o);
  training::GoatTrainer remote(cfg, "cramped_room", 3, dec, training::AdversaryOptions{});
  remote.set_collector(&collector);
  for (int i = 0; i < 2; ++i) {
    const training::IterationStats got = remote.Iterate();
    EXPECT_EQ(got.sparse_return, want[i].sparse_return);
    EXPECT_EQ(got.policy_loss, want[i].policy_loss);
    EXPECT_EQ(got.extra.dump(), want[i].extra.dump());  // the adversary's regret figures and latents
  }
  ExpectSameWeights(local.actor(), remote.actor());
  // Two collections per iteration (the partner's self-play, then the cross-play), two shards each.
  EXPECT_EQ(collector.stats().results, 8u);
}

TEST(DdsRollouts, AWorkerOfAnotherDomainOrAnotherTypeGetsNoWork) {
  dds::Domain d(DomainFor(14)), other(DomainFor(14) + 1);
  Worker elsewhere(other, "elsewhere");
  // A participant in this domain publishing samples of another type under the heartbeat topic's
  // name: never matched, so never a worker.
  const dds_entity_t p = dds_create_participant(static_cast<dds_domainid_t>(d.domain_id()), nullptr, nullptr);
  const dds_entity_t t = dds_create_topic(p, &goat_dds_RolloutOrder_desc, "goat_worker_heartbeat", nullptr, nullptr);
  ASSERT_GT(t, 0);
  const dds_entity_t wr = dds_create_writer(p, t, nullptr, nullptr);
  goat_dds_RolloutOrder fake{};
  std::strcpy(fake.worker, "fake");
  for (int i = 0; i < 10; ++i) dds_write(wr, &fake);
  DdsCollectorOptions o;
  o.wait_s = 2;
  DdsCollector collector(d, o);
  training::TrainConfig cfg = SmallConfig();
  training::SelfPlayTrainer trainer(cfg, "cramped_room", 1);
  trainer.set_collector(&collector);
  try {
    trainer.Iterate();
    FAIL() << "an iteration ran without a worker of this domain";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("no rollout worker"), std::string::npos) << e.what();
  }
  EXPECT_EQ(elsewhere.rollouts->orders_done(), 0u);
  dds_delete(p);
}

TEST(DdsRollouts, AFailedOrUnusableResultIsReissuedAndAThirdFailureStopsTheRun) {
  const training::TrainConfig cfg = SmallConfig();
  training::SelfPlayTrainer local(cfg, "cramped_room", 4);
  const training::IterationStats want = local.Iterate();

  dds::Domain d(DomainFor(15));
  auto real = MakeRolloutHandler(1);
  std::atomic<int> calls{0};
  // The first result is an error, the second has a column too few: both are re-issued.
  auto flaky = [&](const WorkOrder& order, const WeightsLookup& weights) -> WorkDone {
    const int n = calls++;
    if (n == 0) throw InputError("a simulated failure");
    WorkDone r = real(order, weights);
    if (n == 1) --r.output.buffer.N;  // its header then names a column too few
    return r;
  };
  {
    Worker w(d, "flaky", flaky);
    DdsCollectorOptions o;
    o.wait_s = 20;
    DdsCollector collector(d, o);
    training::SelfPlayTrainer remote(cfg, "cramped_room", 4);
    remote.set_collector(&collector);
    const training::IterationStats got = remote.Iterate();
    EXPECT_EQ(got.policy_loss, want.policy_loss);
    ExpectSameWeights(local.actor(), remote.actor());
    EXPECT_EQ(collector.stats().reissued, 2u);
  }
  // A worker whose every result fails: the run stops with the error, not silently.
  Worker bad(d, "bad", [](const WorkOrder&, const WeightsLookup&) -> WorkDone {
    throw InputError("always broken");
  });
  DdsCollectorOptions o;
  o.wait_s = 20;
  DdsCollector collector(d, o);
  training::SelfPlayTrainer remote(cfg, "cramped_room", 4);
  remote.set_collector(&collector);
  try {
    remote.Iterate();
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("failed 3 times"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("always broken"), std::string::npos) << e.what();
  }
}

TEST(DdsRollouts, MalformedOrdersAndResultsAreIgnoredAndCounted) {
  dds::Domain d(DomainFor(12));
  Worker w1(d, "w1");
  RolloutClient client(d, "run-malformed");
  ASSERT_TRUE(WaitFor([&] { return client.Workers().count("w1") == 1; }));
  dds_qos_t* q = dds_create_qos();
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
  dds_qset_durability(q, DDS_DURABILITY_TRANSIENT_LOCAL);
  const dds_entity_t orders = dds_create_writer(d.participant(), d.order_topic(), q, nullptr);
  const dds_entity_t results = dds_create_writer(d.participant(), d.result_topic(), nullptr, nullptr);
  dds_delete_qos(q);
  // An order for w1 whose seats do not fit its environment count.
  goat_dds_RolloutOrder bad{};
  std::strcpy(bad.run, "run-malformed");
  std::strcpy(bad.worker, "w1");
  bad.steps = 40;
  bad.chunk_length = 10;
  bad.env_count = 2;
  int32_t seats[3] = {-1, -1, -1};
  bad.seats._buffer = seats;
  bad.seats._length = bad.seats._maximum = 3;
  ASSERT_GE(dds_write(orders, &bad), 0);
  ASSERT_TRUE(WaitFor([&] { return w1.rollouts->malformed() >= 1; }));
  EXPECT_EQ(w1.rollouts->orders_done(), 0u);
  // A result for this run whose arrays do not fit its header.
  goat_dds_RolloutResult r{};
  std::strcpy(r.run, "run-malformed");
  r.steps = 40;
  r.columns = 2;
  r.chunk_length = 10;
  r.width = 5;
  r.height = 4;
  r.channels = 26;
  r.critic_channels = 52;
  r.error = const_cast<char*>("");
  client.set_job(3, nullptr);  // no orders: every result of job 3 is malformed
  r.job = 3;
  r.shard = 1;
  ASSERT_GE(dds_write(results, &r), 0);
  ASSERT_TRUE(WaitFor([&] { return client.malformed() >= 1; }));
  // Counted, and handed over as a failure of its shard (so the trainer re-issues it), unpacked never.
  std::vector<Received> got = client.Take(1000000);
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].shard, 1);
  EXPECT_NE(got[0].error.find("malformed"), std::string::npos);
  // A result of another job (a straggler or a forgery) is dropped on receipt.
  r.job = 2;
  r.shard = 0;
  ASSERT_GE(dds_write(results, &r), 0);
  std::this_thread::sleep_for(300ms);
  EXPECT_TRUE(client.Take(100000).empty());
  EXPECT_EQ(client.malformed(), 1u);
  dds_delete(orders);
  dds_delete(results);
}

}  // namespace
}  // namespace goat::training::remote
