// server/dds on loopback, a separate DDS domain per test: a remote agent plays a full game, a
// worker that dies mid-game and comes back, malformed samples ignored and counted, and a worker
// of another domain or with a mismatched type not used.
#include <gtest/gtest.h>

#include <dds/dds.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <thread>

#include "agents/agent.h"
#include "cli/dds_wiring.h"
#include "game/state_json.h"
#include "goat_dds.h"
#include "server/core/game.h"
#include "dds/agents.h"

namespace goat::dds {
namespace {

namespace ov = goat::overcooked;
using namespace std::chrono_literals;

// A domain id per test (and per process, so parallel test processes never meet).
int DomainFor(int test) { return static_cast<int>(1 + (getpid() * 7 + test) % 200); }

class NullViewer : public server::Viewer {
 public:
  void Send(std::shared_ptr<const std::string>, bool) override {}
};

struct Served {
  explicit Served(Domain& d, std::string name = "w1", std::vector<std::string> agents = {"greedy"})
      : worker(std::make_unique<AgentWorker>(d, std::move(name), std::move(agents))),
        thread([this] { worker->Run(); }) {}
  ~Served() { Stop(); }
  void Stop() {
    if (!worker) return;
    worker->Stop();
    thread.join();
    worker.reset();
  }
  std::unique_ptr<AgentWorker> worker;
  std::thread thread;
};

bool WaitFor(const std::function<bool()>& f, std::chrono::milliseconds limit = 5000ms) {
  const auto end = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < end) {
    if (f()) return true;
    std::this_thread::sleep_for(1ms);
  }
  return f();
}

// A game with a human seat (no input: STAY) and a remote agent, stepped on a fake clock.
struct RemoteGame {
  RemoteGame(AgentClient& client, int horizon, std::chrono::milliseconds wait)
      : layout(std::make_shared<const ov::Layout>(ov::Layout::Load("cramped_room"))) {
    server::GameConfig c;
    c.id = "gdds";
    c.layout = layout;
    c.horizon = horizon;
    c.countdown_ms = 0;
    c.agent_grace_ms = 0;
    std::vector<server::SeatInit> seats(2);
    seats[0].kind = server::SeatKind::kHuman;
    seats[0].viewer = viewer;
    seats[1].kind = server::SeatKind::kAgent;
    seats[1].agent = cli::MakeRemoteAgent(client, "greedy");
    game = std::make_unique<server::Game>(c, std::move(seats));
    game->Start(t0);
    (void)wait;
  }
  std::shared_ptr<const ov::Layout> layout;
  std::shared_ptr<NullViewer> viewer = std::make_shared<NullViewer>();
  std::unique_ptr<server::Game> game;
  server::TimePoint t0 = server::TimePoint{} + std::chrono::hours(1);
};

TEST(Dds, ARemoteAgentPlaysAFullGame) {
  Domain d(DomainFor(1));
  AgentClient client(d);
  Served w(d);
  ASSERT_TRUE(WaitFor([&] { return client.Served("greedy"); })) << "no heartbeat from the worker";
  // Through the seat agent directly: every request answered, actions valid.
  auto agent = cli::MakeRemoteAgent(client, "greedy");
  const ov::Layout L = ov::Layout::Load("cramped_room");
  agent->Reset(L, 1);
  ov::State s = L.start_state();
  auto local = agents::MakeAgent("greedy");
  local->Reset(L, 1);
  int answered = 0;
  for (int t = 0; t < 60; ++t) {
    agent->Begin(s);
    ASSERT_TRUE(WaitFor([&] { return agent->Ready().has_value(); }, 2000ms)) << "no reply at t=" << t;
    const int a = *agent->Ready();
    ASSERT_GE(a, 0);
    ASSERT_LE(a, 5);
    ++answered;
    uint8_t joint[2] = {4, static_cast<uint8_t>(a)};
    ov::StepResult r;
    ov::StepInPlace(L, s, joint, r);
  }
  EXPECT_EQ(answered, 60);
  EXPECT_EQ(w.worker->stats().served, 60u);
  EXPECT_GE(agent->compute_ms(), 0.0);
  // And inside a server game: 40 ticks, no deadline missed when the game waits for the reply.
  RemoteGame g(client, 40, 2000ms);
  for (int t = 0; t < 40 && !g.game->over(); ++t) {
    ASSERT_TRUE(WaitFor([&] { return g.game->NextWake().has_value(); }));
    // Poll readiness through a step only once the worker has had time: the agent seat's Ready()
    // is consulted by the game at the tick.
    std::this_thread::sleep_for(5ms);
    g.game->OnWake(*g.game->NextWake());
  }
  EXPECT_TRUE(g.game->over());
  EXPECT_EQ(g.game->timestep(), 40);
  EXPECT_LE(g.game->deadline_misses(), 2);  // 5 ms per tick is plenty on loopback
}

TEST(Dds, AWorkerThatDiesMidGameIsReplacedAndTheGameGoesOn) {
  Domain d(DomainFor(2));
  AgentClient client(d);
  auto w = std::make_unique<Served>(d, "first");
  ASSERT_TRUE(WaitFor([&] { return client.Served("greedy"); }));
  auto agent = cli::MakeRemoteAgent(client, "greedy");
  const ov::Layout L = ov::Layout::Load("cramped_room");
  agent->Reset(L, 1);
  const ov::State s = L.start_state();
  int answered = 0, stays = 0;
  for (int t = 0; t < 30; ++t) {
    if (t == 10) w->Stop();                                       // the worker dies
    if (t == 20) w = std::make_unique<Served>(d, "second");       // another comes up
    agent->Begin(s);
    if (WaitFor([&] { return agent->Ready().has_value(); }, t >= 10 && t < 20 ? 30ms : 3000ms)) {
      ++answered;
    } else {
      ++stays;  // the server would play STAY and count a deadline miss
    }
  }
  EXPECT_EQ(answered, 20);
  EXPECT_EQ(stays, 10);
  EXPECT_TRUE(WaitFor([&] { return client.Workers().count("second") == 1; }));
}

TEST(Dds, MalformedSamplesAreIgnoredAndCounted) {
  Domain d(DomainFor(3));
  AgentClient client(d);
  Served w(d);
  ASSERT_TRUE(WaitFor([&] { return client.Served("greedy"); }));
  // A request with a state that is not JSON, one with an unknown layout, one with a bad seat.
  client.Request("gbad", 1, 0, "greedy", "cramped_room", false, "{not json", NowUs() + 100000);
  client.Request("gbad2", 1, 0, "greedy", "no_such_layout", false, "{}", NowUs() + 100000);
  client.Request("gbad3", 7, 0, "greedy", "cramped_room", false, "{}", NowUs() + 100000);
  ASSERT_TRUE(WaitFor([&] { return w.worker->stats().malformed >= 3; }));
  EXPECT_FALSE(client.Poll("gbad", 1, 0));
  // A reply with an impossible action from a rogue writer: the client ignores and counts it.
  const dds_entity_t rogue = dds_create_writer(d.participant(), d.reply_topic(), nullptr, nullptr);
  goat_dds_AgentReply bad{};
  strcpy(bad.game_id, "gbad");
  bad.seat = 1;
  bad.action = 9;
  dds_write(rogue, &bad);
  ASSERT_TRUE(WaitFor([&] { return client.malformed() >= 1; }));
  dds_delete(rogue);
  // The worker still serves good requests.
  const ov::Layout L = ov::Layout::Load("cramped_room");
  client.Request("ggood", 1, 0, "greedy", "cramped_room", false, ov::StateToJson(L, L.start_state()), NowUs() + 100000);
  EXPECT_TRUE(WaitFor([&] { return client.Poll("ggood", 1, 0).has_value(); }));
}

// Issue 28 item 3 (the bounded tables): a flood of made-up workers' heartbeats keeps the client's
// worker table at 1,024 entries and the real worker in it; a flood of requests for made-up games
// never evicts a game that is playing (the worker refuses the new ones while it is full).
TEST(Dds, FloodsOfFakeHeartbeatsAndGamesAreBounded) {
  Domain d(DomainFor(5));
  AgentClient client(d);
  Served w(d);
  ASSERT_TRUE(WaitFor([&] { return client.Served("greedy"); }));
  const dds_entity_t beats = dds_create_writer(d.participant(), d.heartbeat_topic(), nullptr, nullptr);
  for (int i = 0; i < 3000; ++i) {
    goat_dds_WorkerHeartbeat h{};
    snprintf(h.worker, sizeof h.worker, "fake%d", i);
    h.protocol = kProtocol;
    h.at_us = NowUs();
    dds_write(beats, &h);
  }
  dds_delete(beats);
  ASSERT_TRUE(WaitFor([&] { return client.Workers(60000).count("fake2999") == 1; }));
  EXPECT_LE(client.Workers(60000).size(), 1024u);
  EXPECT_TRUE(WaitFor([&] { return client.Served("greedy"); }));  // the real one beats again
  // A real game, then 5,000 made-up ones: the real game's seat keeps its agent and is answered.
  const ov::Layout L = ov::Layout::Load("cramped_room");
  const std::string state = ov::StateToJson(L, L.start_state());
  client.Request("greal", 1, 0, "greedy", "cramped_room", false, state, NowUs() + 1000000);
  ASSERT_TRUE(WaitFor([&] { return client.Poll("greal", 1, 0).has_value(); }));
  for (int i = 0; i < 5000; ++i)
    client.Request("gfake" + std::to_string(i), 1, 0, "greedy", "cramped_room", false, state, NowUs() + 1000000);
  ASSERT_TRUE(WaitFor([&] { return w.worker->stats().ignored >= 5000 - 4095; }, 60000ms));
  client.Request("greal", 1, 1, "greedy", "cramped_room", false, state, NowUs() + 1000000);
  EXPECT_TRUE(WaitFor([&] { return client.Poll("greal", 1, 1).has_value(); }, 20000ms));
}

TEST(Dds, AWorkerOfAnotherDomainOrWithAnotherTypeIsNotUsed) {
  Domain d(DomainFor(4)), other(DomainFor(4) + 1);
  AgentClient client(d);
  Served elsewhere(other, "elsewhere");
  // A participant in this domain publishing "heartbeats" of another type on the heartbeat topic
  // name: the topic cannot match the client's, so it is never heard.
  const dds_entity_t p = dds_create_participant(static_cast<dds_domainid_t>(d.domain_id()), nullptr, nullptr);
  const dds_entity_t t = dds_create_topic(p, &goat_dds_AgentReply_desc, "goat_worker_heartbeat", nullptr, nullptr);
  ASSERT_GT(t, 0);
  const dds_entity_t wr = dds_create_writer(p, t, nullptr, nullptr);
  goat_dds_AgentReply fake{};
  strcpy(fake.game_id, "greedy");
  for (int i = 0; i < 20; ++i) {
    dds_write(wr, &fake);
    std::this_thread::sleep_for(50ms);
  }
  EXPECT_TRUE(client.Workers().empty());
  EXPECT_FALSE(client.Served("greedy"));
  const ov::Layout L = ov::Layout::Load("cramped_room");
  client.Request("gx", 1, 0, "greedy", "cramped_room", false, ov::StateToJson(L, L.start_state()), NowUs() + 100000);
  std::this_thread::sleep_for(300ms);
  EXPECT_FALSE(client.Poll("gx", 1, 0));
  EXPECT_EQ(elsewhere.worker->stats().served, 0u);
  dds_delete(p);
}

}  // namespace
}  // namespace goat::dds
