// The server over real sockets on 127.0.0.1: bot games in lockstep and real time, hostile
// clients (fuzzed messages, huge and binary frames), disconnects mid-game, HTTP routes.
#include <gtest/gtest.h>

#include <atomic>
#include <nlohmann/json.hpp>
#include <thread>

#include "game/check.h"
#include "game/overcooked.h"
#include "game/rng.h"
#include "game/state_json.h"
#include "server/core/lobby.h"
#include "server/net/bot.h"
#include "server/net/client.h"
#include "server/net/server.h"

namespace goat::server {
namespace {

namespace ov = goat::overcooked;
using nlohmann::json;
using std::chrono::milliseconds;

constexpr const char* kToken = "feedfacefeedfacefeedfacefeedface";
const std::string kBotHello =
    std::string(R"({"type":"hello","protocol":1,"client":"bot","token":")") + kToken + "\"}";

ServerConfig TestConfig() {
  ServerConfig c = DefaultServerConfig();
  c.port = 0;
  c.threads = 2;
  c.countdown_ms = 200;
  c.max_games = 200;
  c.max_games_per_ip = 200;
  c.max_connections_per_ip = 64;
  c.bot_token = kToken;
  c.replays_dir = testing::TempDir() + "/goat-net-replays";
  return c;
}

std::string Url(const Server& s) { return "ws://127.0.0.1:" + std::to_string(s.port()) + "/ws"; }

BotOptions Bot(const Server& s) {
  BotOptions o;
  o.url = Url(s);
  o.token = kToken;
  return o;
}

TEST(ServerNet, LockstepBotGameEqualsTheEngineStateByState) {
  Server server(TestConfig());
  server.Start();
  BotOptions o = Bot(server);
  o.agent = "random";
  o.agent_seed = 11;
  o.partner = "greedy";
  o.layout = "counter_circuit_o_1order";
  o.lockstep = true;
  o.horizon = 400;
  o.seed = 5;
  o.keep_trace = true;
  auto games = PlayAsBot(o);
  ASSERT_EQ(games.size(), 1u);
  const BotGame& g = games[0];
  EXPECT_EQ(g.reason, "horizon");
  EXPECT_EQ(g.steps, 400);
  EXPECT_TRUE(g.old_dynamics);  // the configured dynamics of the paper layout
  ASSERT_EQ(g.states.size(), 401u);
  ASSERT_EQ(g.joint_actions.size(), 400u);
  ov::LayoutOptions lo;
  lo.old_dynamics = true;
  const ov::Layout L = ov::Layout::Load("counter_circuit_o_1order", lo);
  ov::State s = L.start_state();
  double score = 0;
  for (size_t t = 0; t <= 400; ++t) {
    ASSERT_EQ(json::parse(ov::StateToJson(L, s)), json::parse(g.states[t])) << "t=" << t;
    if (t == 400) break;
    uint8_t ja[2] = {static_cast<uint8_t>(g.joint_actions[t][0]),
                     static_cast<uint8_t>(g.joint_actions[t][1])};
    ov::StepResult r;
    ov::StepInPlace(L, s, ja, r);
    score += r.sparse[0] + r.sparse[1];
  }
  EXPECT_DOUBLE_EQ(score, g.score);
  // The same seeds give the same game again.
  auto again = PlayAsBot(o);
  EXPECT_EQ(again[0].states, g.states);
}

TEST(ServerNet, RealtimeBotGameEndsAfterHorizonStates) {
  Server server(TestConfig());
  server.Start();
  BotOptions o = Bot(server);
  o.agent = "greedy";
  o.partner = "greedy";
  o.horizon = 30;
  o.tick_ms = 50;
  o.seat = 1;
  auto games = PlayAsBot(o);
  EXPECT_EQ(games[0].reason, "horizon");
  EXPECT_EQ(games[0].steps, 30);
  EXPECT_EQ(games[0].seat, 1);
  EXPECT_EQ(server.metrics().ticks.load(), 30u);
}

// One hostile message and what the server must do: answer with an error, or close.
std::vector<std::string> HostileMessages(uint64_t seed, int n) {
  Rng rng(seed);
  const std::vector<std::string> fixed = {
      "{", "}", "null", "[]", "42", "\"hello\"", "{\"type\":null}", "{\"type\":[1]}",
      R"({"type":"action"})", R"({"type":"action","action":-1})", R"({"type":"action","action":6})",
      R"({"type":"action","action":1e308})", R"({"type":"action","action":"NORTH"})",
      R"({"type":"action","action":2,"t":"now"})", R"({"type":"join","game_id":"g999999999999"})",
      R"({"type":"join","game_id":42})", R"({"type":"join"})", R"({"type":"spectate","game_id":"x"})",
      R"({"type":"create","layout":"../../etc/passwd","seats":[{"kind":"me"},{"kind":"open"}]})",
      R"({"type":"create","layout":"cramped_room","seats":"both"})",
      R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"rm -rf /"}]})",
      R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"open"}],"horizon":0})",
      R"({"type":"create","layout":"cramped_room","seats":[{"kind":"ghost"},{"kind":"open"}]})",
      R"({"type":"leave","now":true})", R"({"type":"hello","protocol":1,"client":"bot"})",
      R"({"type":"ping","client_ms":"soon"})", R"({"type":"client_event","kind":"explode"})",
      R"({"type":"action","action":2,"id":99999999999})", "{\"type\":\"\\ud800\"}",
      std::string(3000, '['), "{\"type\":\"ping\",\"client_ms\":1,\"x\":\"" + std::string(200, 'x') + "\"}",
  };
  std::vector<std::string> out;
  for (int i = 0; i < n; ++i) {
    std::string m = fixed[rng.Below(static_cast<uint32_t>(fixed.size()))];
    switch (rng.Below(4)) {
      case 0: break;
      case 1:  // flip bytes
        for (int k = 0; k < 3 && !m.empty(); ++k) m[rng.Below(static_cast<uint32_t>(m.size()))] = static_cast<char>(32 + rng.Below(95));
        break;
      case 2:  // truncate
        m.resize(rng.Below(static_cast<uint32_t>(m.size()) + 1));
        break;
      case 3:  // random printable garbage
        m.clear();
        for (uint32_t k = 0, len = 1 + rng.Below(60); k < len; ++k) m += static_cast<char>(32 + rng.Below(95));
        break;
    }
    if (m.empty()) m = "{";
    out.push_back(m);
  }
  return out;
}

TEST(ServerNet, HostileMessagesGetErrorsOrClosesAndNeverStallOtherGames) {
  Server server(TestConfig());
  server.Start();
  // A real-time game runs alongside the whole time.
  std::atomic<bool> bystander_ok{false};
  std::thread bystander([&] {
    BotOptions o = Bot(server);
    o.horizon = 60;
    o.tick_ms = 50;
    auto g = PlayAsBot(o);
    bystander_ok = g[0].reason == "horizon" && g[0].steps == 60;
  });
  auto messages = HostileMessages(2024, 1200);
  int answered = 0, closed = 0, sent = 0;
  size_t next = 0;
  while (next < messages.size()) {
    WsClient c;
    c.Connect(Url(server));
    c.SendText(kBotHello);
    auto w = c.Read(milliseconds(3000));
    ASSERT_TRUE(w.has_value());
    ASSERT_EQ(json::parse(*w)["type"], "welcome");
    while (next < messages.size() && !c.closed()) {
      const std::string& m = messages[next++];
      c.SendText(m);
      ++sent;
      auto reply = c.Read(milliseconds(3000));
      if (!reply) {
        ASSERT_TRUE(c.closed()) << "no reply and no close for: " << m;
        ++closed;
        break;
      }
      json r = json::parse(*reply);
      // A `hello` or `leave` in the mix may draw a non-error answer; everything else is an error.
      if (r["type"] == "error") {
        ++answered;
        if (r["fatal"].get<bool>()) {
          EXPECT_FALSE(c.Read(milliseconds(3000)).has_value());
          EXPECT_EQ(c.close_code(), kClosePolicy);
          ++closed;
          break;
        }
      } else {
        ADD_FAILURE() << "unexpected reply " << *reply << " to " << m;
      }
    }
  }
  // Frames the parser never sees: too big (1009) and binary (policy close).
  {
    WsClient c;
    c.Connect(Url(server));
    c.SendText(kBotHello);
    (void)c.Read(milliseconds(3000));
    c.SendText("{\"type\":\"ping\",\"client_ms\":1,\"pad\":\"" + std::string(100000, 'a') + "\"}");
    auto r = c.Read(milliseconds(3000));
    ASSERT_TRUE(r.has_value());
    EXPECT_NE(json::parse(*r)["message"].get<std::string>().find("4096"), std::string::npos);
    EXPECT_FALSE(c.Read(milliseconds(3000)).has_value());
    EXPECT_EQ(c.close_code(), 1009);
  }
  {
    WsClient c;
    c.Connect(Url(server));
    c.SendText(kBotHello);
    (void)c.Read(milliseconds(3000));
    c.SendBinary(std::string("\x00\x01\x02", 3));
    auto r = c.Read(milliseconds(3000));
    ASSERT_TRUE(r.has_value());
    EXPECT_EQ(json::parse(*r)["code"], "bad_message");
    EXPECT_FALSE(c.Read(milliseconds(3000)).has_value());
    EXPECT_EQ(c.close_code(), kClosePolicy);
  }
  bystander.join();
  EXPECT_TRUE(bystander_ok.load());
  EXPECT_GE(sent, 1000);
  EXPECT_GE(answered, 900);
  // Still healthy: a new bot game plays through.
  BotOptions o = Bot(server);
  o.lockstep = true;
  o.horizon = 20;
  EXPECT_EQ(PlayAsBot(o)[0].steps, 20);
  std::printf("hostile: %d messages, %d error replies, %d closes\n", sent, answered, closed);
}

TEST(ServerNet, ClientVanishingMidGameLeavesOthersHealthy) {
  Server server(TestConfig());
  server.Start();
  std::atomic<bool> other_ok{false};
  std::thread other([&] {
    BotOptions o = Bot(server);
    o.horizon = 40;
    o.tick_ms = 50;
    auto g = PlayAsBot(o);
    other_ok = g[0].reason == "horizon" && g[0].steps == 40;
  });
  for (int i = 0; i < 5; ++i) {
    WsClient c;
    c.Connect(Url(server));
    c.SendText(R"({"type":"hello","protocol":1,"client":"browser"})");
    (void)c.Read(milliseconds(3000));
    c.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"greedy"}],"tick_ms":50})");
    auto start = c.Read(milliseconds(3000));
    ASSERT_TRUE(start.has_value());
    EXPECT_EQ(json::parse(*start)["type"], "game_start");
    (void)c.Read(milliseconds(500));
    c.Abort();  // TCP drop, no close handshake
  }
  other.join();
  EXPECT_TRUE(other_ok.load());
  for (int i = 0; i < 100 && server.lobby().num_games() > 0; ++i) std::this_thread::sleep_for(milliseconds(20));
  EXPECT_EQ(server.lobby().num_games(), 0u);
  // The dropped games were saved as replays (free-play browser games are recorded).
  server.lobby().replays().Flush();
  EXPECT_GE(server.lobby().replays().written(), 5u);
}

TEST(ServerNet, OpenSeatGameStartsWhenABotJoins) {
  Server server(TestConfig());
  server.Start();
  WsClient human;
  human.Connect(Url(server));
  human.SendText(R"({"type":"hello","protocol":1,"client":"browser"})");
  (void)human.Read(milliseconds(3000));
  human.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"open"}],"horizon":10,"tick_ms":50})");
  auto waiting = json::parse(*human.Read(milliseconds(3000)));
  ASSERT_EQ(waiting["type"], "waiting");
  std::string id = waiting["game_id"];
  BotOptions o = Bot(server);
  o.join = id;
  auto g = PlayAsBot(o);
  EXPECT_EQ(g[0].game_id, id);
  EXPECT_EQ(g[0].seat, 1);
  EXPECT_EQ(g[0].steps, 10);
  int states = 0;
  for (;;) {
    auto m = human.Read(milliseconds(3000));
    ASSERT_TRUE(m.has_value());
    json j = json::parse(*m);
    if (j["type"] == "state") ++states;
    if (j["type"] == "game_over") break;
  }
  EXPECT_EQ(states, 10);
}

TEST(ServerNet, ConnectionAndGameLimits) {
  ServerConfig c = TestConfig();
  c.max_connections_per_ip = 2;
  c.max_games = 1;
  Server server(c);
  server.Start();
  WsClient a, b, third;
  a.Connect(Url(server));
  b.Connect(Url(server));
  EXPECT_THROW(third.Connect(Url(server)), InputError);  // 503 from the upgrade
  a.SendText(kBotHello);
  b.SendText(kBotHello);
  (void)a.Read(milliseconds(3000));
  (void)b.Read(milliseconds(3000));
  const std::string create = R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"stay"}]})";
  a.SendText(create);
  EXPECT_EQ(json::parse(*a.Read(milliseconds(3000)))["type"], "game_start");
  b.SendText(create);
  json e = json::parse(*b.Read(milliseconds(3000)));
  EXPECT_EQ(e["code"], "capacity");
  EXPECT_FALSE(e["fatal"].get<bool>());
  // A browser page from another origin may not open the socket.
  a.Close();
  for (int i = 0; i < 100 && server.metrics().connections.load() > 1; ++i) std::this_thread::sleep_for(milliseconds(10));
  WsClient foreign;
  EXPECT_THROW(foreign.Connect(Url(server), std::chrono::seconds(5), "http://evil.example"), InputError);
}

TEST(ServerNet, ShutdownEndsGamesWithServerShutdown) {
  auto server = std::make_unique<Server>(TestConfig());
  server->Start();
  WsClient c;
  c.Connect(Url(*server));
  c.SendText(kBotHello);
  (void)c.Read(milliseconds(3000));
  c.SendText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"stay"}]})");
  ASSERT_EQ(json::parse(*c.Read(milliseconds(3000)))["type"], "game_start");
  std::thread stopper([&] { server->Stop(); server->Wait(false); });
  std::string reason;
  for (;;) {
    auto m = c.Read(milliseconds(5000));
    if (!m) break;
    json j = json::parse(*m);
    if (j["type"] == "game_over") reason = j["reason"];
  }
  stopper.join();
  EXPECT_EQ(reason, "server_shutdown");
  EXPECT_EQ(c.close_code(), kCloseGoingAway);
}

}  // namespace
}  // namespace goat::server
