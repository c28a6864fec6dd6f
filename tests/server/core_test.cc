// server/core without sockets: the tick loop on a fake clock, input queues, agent deadlines,
// lockstep, the step record, and the session protocol logic over a fake connection.
#include <gtest/gtest.h>

#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "agents/agent.h"
#include "game/check.h"
#include "game/state_json.h"
#include "server/core/game.h"
#include "server/core/limits.h"
#include "server/core/lobby.h"
#include "server/core/session.h"

namespace goat::server {
namespace {

namespace ov = goat::overcooked;
using nlohmann::json;
using std::chrono::milliseconds;

class FakeViewer : public Connection {
 public:
  void Send(std::shared_ptr<const std::string> m, bool control) override {
    messages.push_back(json::parse(*m));
    controls.push_back(control);
  }
  void Close(uint16_t code, const std::string&) override { close_code = code; }
  std::vector<json> Of(const std::string& type) const {
    std::vector<json> out;
    for (const auto& m : messages)
      if (m["type"] == type) out.push_back(m);
    return out;
  }
  std::vector<json> messages;
  std::vector<bool> controls;
  int close_code = 0;
};

// An agent seat whose action becomes ready only when the test says so.
class ManualAgent : public SeatAgent {
 public:
  std::string name() const override { return "manual"; }
  void Reset(const ov::Layout&, int) override {}
  void Begin(const ov::State&) override { ready.reset(); ++begun; }
  std::optional<int> Ready() const override { return ready; }
  std::optional<int> ready;
  int begun = 0;
};

// Keeps a game's step records in memory (the test's view of what a ReplayStore writes).
class MemoryRecorder : public Recorder {
 public:
  void Step(const StepRecord& step) override { lines.push_back(StepRecordJson(step)); }
  void End(const std::string& r, int, double, std::function<void()> durable) override {
    reason = r;
    durable();
  }
  std::vector<std::string> lines;
  std::string reason;
};

std::shared_ptr<const ov::Layout> Cramped() {
  static auto l = std::make_shared<const ov::Layout>(ov::Layout::Load("cramped_room"));
  return l;
}

struct Fixture {
  explicit Fixture(int horizon = 10, bool record = true, bool lockstep = false,
                   std::unique_ptr<SeatAgent> partner = nullptr) {
    GameConfig c;
    c.id = "gtest";
    c.layout = Cramped();
    c.horizon = horizon;
    if (record) c.recorder = recorder;
    c.lockstep = lockstep;
    std::vector<SeatInit> seats(2);
    seats[0].kind = lockstep ? SeatKind::kBot : SeatKind::kHuman;
    seats[0].viewer = viewer;
    seats[0].detail = true;
    seats[1].kind = SeatKind::kAgent;
    seats[1].agent = partner ? std::move(partner) : MakeEmbeddedAgent(agents::MakeAgent("stay"), 1);
    game = std::make_unique<Game>(c, std::move(seats));
  }
  TimePoint T(int ms) const { return t0 + milliseconds(ms); }
  // Wakes the game at each time it asks for until it is over or `until`.
  void RunUntil(TimePoint until) {
    while (!game->over()) {
      auto w = game->NextWake();
      if (!w || *w > until) return;
      game->OnWake(*w);
    }
  }
  std::shared_ptr<FakeViewer> viewer = std::make_shared<FakeViewer>();
  std::shared_ptr<MemoryRecorder> recorder = std::make_shared<MemoryRecorder>();
  const std::vector<std::string>& record() const { return recorder->lines; }
  std::unique_ptr<Game> game;
  TimePoint t0 = TimePoint{} + std::chrono::hours(1);
};

// Issue 28 item 10: ten wrong admin tokens in a minute lock an address's wrong guesses, never the
// right token (a 128-bit token cannot be guessed; the admin may share the address); a flood of
// one-off guesses from thousands of addresses neither frees a locked address nor grows the table.
TEST(ServerAdminGuard, WrongTokensLockAnAddressButNeverTheRightToken) {
  const std::string token = "0123456789abcdef0123456789abcdef";
  AdminGuard g(token);
  auto t = BudgetClock::now();
  for (int i = 0; i < 10; ++i) EXPECT_EQ(g.Check("guess" + std::to_string(i), "10.0.0.1", t), AdminGuard::Result::kDenied);
  EXPECT_EQ(g.Check("guess", "10.0.0.1", t), AdminGuard::Result::kLocked);
  EXPECT_EQ(g.Check(token, "10.0.0.1", t), AdminGuard::Result::kOk);
  EXPECT_EQ(g.Check("guess", "10.0.0.2", t), AdminGuard::Result::kDenied);  // another address
  for (int i = 0; i < 5000; ++i) g.Check("x", "192.168." + std::to_string(i / 256) + "." + std::to_string(i % 256), t);
  EXPECT_LE(g.followed(), 4096u);
  EXPECT_EQ(g.Check("guess", "10.0.0.1", t), AdminGuard::Result::kLocked);
  t += std::chrono::seconds(61);  // the minute is over
  EXPECT_EQ(g.Check("guess", "10.0.0.1", t), AdminGuard::Result::kDenied);
  EXPECT_EQ(AdminGuard("").Check(token, "10.0.0.1", t), AdminGuard::Result::kNoToken);
}

TEST(ServerGame, ExactlyHorizonStepsOnTheDeadlineGrid) {
  Fixture f(12);
  f.game->Start(f.t0);
  ASSERT_EQ(f.viewer->Of("game_start").size(), 1u);
  EXPECT_EQ(f.viewer->Of("game_start")[0]["countdown_ms"], 3000);
  // Tick k fires at T0 + (k+1)·150 ms with T0 = start + 3000 ms.
  for (int k = 0; k < 12; ++k) {
    auto w = f.game->NextWake();
    ASSERT_TRUE(w.has_value());
    EXPECT_EQ(*w, f.T(3000 + (k + 1) * 150)) << "tick " << k;
    f.game->OnWake(*w);
  }
  EXPECT_TRUE(f.game->over());
  auto states = f.viewer->Of("state");
  ASSERT_EQ(states.size(), 12u);
  for (int k = 0; k < 12; ++k) {
    EXPECT_EQ(states[k]["timestep"], k + 1);
    EXPECT_EQ(states[k]["steps_left"], 12 - (k + 1));
    EXPECT_DOUBLE_EQ(states[k]["time_left"].get<double>(), (12 - (k + 1)) * 0.15);
  }
  auto over = f.viewer->Of("game_over");
  ASSERT_EQ(over.size(), 1u);
  EXPECT_EQ(over[0]["reason"], "horizon");
  EXPECT_FALSE(f.game->NextWake().has_value());
  for (float late : f.game->lateness_ms()) EXPECT_EQ(late, 0.0f);
}

TEST(ServerGame, MissingHumanInputIsStay) {
  Fixture f(5);
  f.game->Start(f.t0);
  f.RunUntil(f.T(100000));
  ASSERT_EQ(f.record().size(), 5u);
  for (const auto& line : f.record()) {
    json r = json::parse(line);
    EXPECT_EQ(r["joint_action"], json::parse("[[0,0],[0,0]]"));
  }
  for (const auto& s : f.viewer->Of("state")) EXPECT_EQ(s["joint_action"], json::parse("[4,4]"));
}

TEST(ServerGame, InputQueueRules) {
  Fixture f(20);
  f.game->Start(f.t0);
  const Viewer* v = f.viewer.get();
  // During the countdown inputs are dropped, not queued.
  EXPECT_EQ(f.game->OnAction(v, 3, false, std::nullopt, f.T(1000)), ActionOutcome::kDropped);
  // Two quick taps are kept, a third is dropped (capacity 2).
  EXPECT_EQ(f.game->OnAction(v, 2, false, std::nullopt, f.T(3010)), ActionOutcome::kQueued);
  EXPECT_EQ(f.game->OnAction(v, 0, false, std::nullopt, f.T(3020)), ActionOutcome::kQueued);
  EXPECT_EQ(f.game->OnAction(v, 1, false, std::nullopt, f.T(3030)), ActionOutcome::kDropped);
  // An auto-repeat is queued only into an empty queue.
  EXPECT_EQ(f.game->OnAction(v, 2, true, std::nullopt, f.T(3040)), ActionOutcome::kDropped);
  f.game->OnWake(f.T(3150));  // takes EAST
  f.game->OnWake(f.T(3300));  // takes NORTH
  EXPECT_EQ(f.game->OnAction(v, 3, true, std::nullopt, f.T(3310)), ActionOutcome::kQueued);
  EXPECT_EQ(f.game->OnAction(v, 3, true, std::nullopt, f.T(3320)), ActionOutcome::kDropped);
  f.game->OnWake(f.T(3450));  // takes WEST
  f.game->OnWake(f.T(3600));  // nothing queued: STAY
  auto states = f.viewer->Of("state");
  ASSERT_EQ(states.size(), 4u);
  EXPECT_EQ(states[0]["joint_action"][0], 2);
  EXPECT_EQ(states[1]["joint_action"][0], 0);
  EXPECT_EQ(states[2]["joint_action"][0], 3);
  EXPECT_EQ(states[3]["joint_action"][0], 4);
  // A stale action (t older than the current timestep) is dropped.
  EXPECT_EQ(f.game->OnAction(v, 1, false, int64_t{2}, f.T(3610)), ActionOutcome::kStale);
  EXPECT_EQ(f.game->dropped_inputs(), 5);
}

TEST(ServerGame, LateTicksMoveTheTimelineWithoutCatchUp) {
  Fixture f(10);
  f.game->Start(f.t0);
  // Tick 0 due at 3150; it fires 400 ms late (> Δ): one step only, next due 150 ms later.
  f.game->OnWake(f.T(3550));
  EXPECT_EQ(f.game->timestep(), 1);
  EXPECT_EQ(*f.game->NextWake(), f.T(3700));
  f.game->OnWake(f.T(3700));
  EXPECT_EQ(f.game->timestep(), 2);
  // 50 ms late (≤ Δ): the grid is kept.
  f.game->OnWake(f.T(3900));
  EXPECT_EQ(f.game->timestep(), 3);
  EXPECT_EQ(*f.game->NextWake(), f.T(4000));
  ASSERT_EQ(f.game->lateness_ms().size(), 3u);
  EXPECT_FLOAT_EQ(f.game->lateness_ms()[0], 400.0f);
  EXPECT_FLOAT_EQ(f.game->lateness_ms()[1], 0.0f);
  EXPECT_FLOAT_EQ(f.game->lateness_ms()[2], 50.0f);
  // Waking early does nothing.
  f.game->OnWake(f.T(3950));
  EXPECT_EQ(f.game->timestep(), 3);
}

TEST(ServerGame, AgentDeadlineMissIsStay) {
  auto agent = std::make_unique<ManualAgent>();
  ManualAgent* a = agent.get();
  Fixture f(5, true, false, std::move(agent));
  f.game->Start(f.t0);
  EXPECT_EQ(a->begun, 1);
  // Not ready at the tick: the game waits the grace period (20 ms), then plays STAY.
  f.game->OnWake(f.T(3150));
  EXPECT_EQ(f.game->timestep(), 0);
  EXPECT_EQ(*f.game->NextWake(), f.T(3170));
  f.game->OnWake(f.T(3170));
  EXPECT_EQ(f.game->timestep(), 1);
  EXPECT_EQ(f.game->deadline_misses(), 1);
  EXPECT_EQ(f.viewer->Of("state")[0]["joint_action"][1], 4);
  EXPECT_TRUE(json::parse(f.record()[0])["agent_deadline_missed"].get<bool>());
  // Ready within the grace period: its action is used.
  f.game->OnWake(f.T(3300));
  EXPECT_EQ(f.game->timestep(), 1);
  a->ready = 5;
  f.game->OnWake(f.T(3310));
  EXPECT_EQ(f.game->timestep(), 2);
  EXPECT_EQ(f.viewer->Of("state")[1]["joint_action"][1], 5);
  EXPECT_EQ(f.game->deadline_misses(), 1);
  // Ready on time: no wait at all.
  a->ready = 0;
  f.game->OnWake(f.T(3450));
  EXPECT_EQ(f.game->timestep(), 3);
}

TEST(ServerGame, LockstepStepsOnActionsAndTimesOut) {
  Fixture f(50, false, true);
  f.game->Start(f.t0);
  const Viewer* v = f.viewer.get();
  EXPECT_EQ(f.viewer->Of("game_start")[0]["countdown_ms"], 0);
  EXPECT_EQ(f.game->OnAction(v, 2, false, int64_t{0}, f.T(1)), ActionOutcome::kQueued);
  EXPECT_EQ(f.game->timestep(), 1);  // stepped at once
  EXPECT_EQ(f.game->OnAction(v, 2, false, int64_t{0}, f.T(2)), ActionOutcome::kStale);
  EXPECT_EQ(f.game->OnAction(v, 2, false, int64_t{1}, f.T(3)), ActionOutcome::kQueued);
  EXPECT_EQ(f.game->timestep(), 2);
  // No action for 10 s: STAY; three consecutive time-outs abort the game.
  EXPECT_EQ(*f.game->NextWake(), f.T(3 + 10000));
  f.game->OnWake(f.T(3 + 10000));
  EXPECT_EQ(f.game->timestep(), 3);
  EXPECT_EQ(f.viewer->Of("state").back()["joint_action"][0], 4);
  f.game->OnWake(*f.game->NextWake());
  EXPECT_EQ(f.game->timestep(), 4);
  f.game->OnWake(*f.game->NextWake());
  EXPECT_TRUE(f.game->over());
  EXPECT_EQ(f.viewer->Of("game_over")[0]["reason"], "bot_timeout");
}

TEST(ServerGame, RecordFollowsTheHumanDataSchemaAndReplays) {
  Fixture f(30, true, false, MakeEmbeddedAgent(agents::MakeAgent("greedy"), 7));
  f.game->Start(f.t0);
  const Viewer* v = f.viewer.get();
  int k = 0;
  while (!f.game->over()) {
    TimePoint w = *f.game->NextWake();
    f.game->OnAction(v, (k++ * 7) % 6, false, std::nullopt, w - milliseconds(1));
    f.game->OnWake(w);
  }
  const auto& rec = f.record();
  ASSERT_EQ(rec.size(), 30u);
  const ov::Layout& L = *Cramped();
  ov::State s = L.start_state();
  double score = 0;
  for (size_t t = 0; t < rec.size(); ++t) {
    json r = json::parse(rec[t]);
    for (const char* key : {"state", "joint_action", "reward", "score", "time_left", "time_elapsed",
                            "cur_gameloop", "layout", "layout_name", "trial_id", "player_0_id",
                            "player_1_id", "player_0_is_human", "player_1_is_human"})
      EXPECT_TRUE(r.contains(key)) << key;
    EXPECT_EQ(r["cur_gameloop"], t + 1);
    EXPECT_EQ(r["layout_name"], "cramped_room");
    EXPECT_TRUE(r["player_0_is_human"].get<bool>());
    EXPECT_EQ(r["player_1_id"], "ai:greedy");
    // The recorded state is s_t; stepping it with the recorded joint action gives s_{t+1}.
    EXPECT_EQ(json::parse(ov::StateToJson(L, s)), r["state"]) << "t=" << t;
    uint8_t ja[2] = {static_cast<uint8_t>(r["joint_action_codes"][0].get<int>()),
                     static_cast<uint8_t>(r["joint_action_codes"][1].get<int>())};
    ov::StepResult res;
    ov::StepInPlace(L, s, ja, res);
    score += res.sparse[0] + res.sparse[1];
    EXPECT_DOUBLE_EQ(r["score"].get<double>(), score);
    EXPECT_DOUBLE_EQ(r["time_left"].get<double>(), (30 - (t + 1)) * 0.15);
  }
  EXPECT_EQ(json::parse(ov::StateToJson(L, s)), f.viewer->Of("state").back()["state"]);
}

TEST(ServerGame, PlayerLeavingEndsTheGameForEveryone) {
  Fixture f(100);
  auto spectator = std::make_shared<FakeViewer>();
  f.game->AddSpectator(spectator);
  f.game->Start(f.t0);
  f.game->OnWake(f.T(3150));
  EXPECT_TRUE(f.game->RemoveViewer(f.viewer.get(), true));
  EXPECT_TRUE(f.game->over());
  EXPECT_EQ(f.viewer->Of("game_over")[0]["reason"], "left");
  EXPECT_EQ(spectator->Of("game_over")[0]["reason"], "partner_left");
  EXPECT_FALSE(f.game->NextWake().has_value());
}

// ---- Lobby and session over a synchronous fake host ----

class InlineHost : public GameHost {
 public:
  explicit InlineHost(std::function<void()> cb) : on_timer(std::move(cb)) {}
  void Post(std::function<void()> fn) override { fn(); }
  void Arm(std::optional<TimePoint> at) override { armed = at; }
  std::function<void()> on_timer;
  std::optional<TimePoint> armed;
};

constexpr const char* kBotToken = "0123456789abcdef0123456789abcdef";
const std::string kBotHello =
    std::string(R"({"type":"hello","protocol":1,"client":"bot","token":")") + kBotToken + "\"}";

struct LobbyFixture {
  LobbyFixture() {
    ServerConfig c = DefaultServerConfig();
    c.replays_dir = testing::TempDir() + "/goat-core-replays";
    c.bot_token = kBotToken;
    lobby = std::make_unique<Lobby>(
        c,
        [this](std::function<void()> cb) {
          auto h = std::make_shared<InlineHost>(std::move(cb));
          hosts.push_back(h);
          return h;
        },
        [this] { return now; }, &metrics);
  }
  std::shared_ptr<FakeViewer> conn = std::make_shared<FakeViewer>();
  std::unique_ptr<Session> Connect(const std::string& address = "10.0.0.1") {
    return std::make_unique<Session>(*lobby, conn, "c0ffee", address);
  }
  // Fires due timers until nothing is due before `until`.
  void Advance(TimePoint until) {
    for (;;) {
      std::shared_ptr<InlineHost> next;
      for (auto& h : hosts)
        if (h->armed && *h->armed <= until && (!next || *h->armed < *next->armed)) next = h;
      if (!next) break;
      now = *next->armed;
      next->armed.reset();
      next->on_timer();
    }
    now = until;
  }
  Metrics metrics;
  TimePoint now = TimePoint{} + std::chrono::hours(2);
  std::vector<std::shared_ptr<InlineHost>> hosts;
  std::unique_ptr<Lobby> lobby;
};

TEST(ServerSession, HelloCreatePlayToTheEnd) {
  LobbyFixture f;
  auto s = f.Connect();
  s->OnText(kBotHello);
  ASSERT_EQ(f.conn->Of("welcome").size(), 1u);
  s->OnText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"greedy"}],"horizon":20,"detail":true})");
  ASSERT_EQ(f.conn->Of("game_start").size(), 1u) << f.conn->messages.back().dump();
  json start = f.conn->Of("game_start")[0];
  EXPECT_EQ(start["you"], json::parse("[0]"));
  EXPECT_EQ(start["layout"]["terrain"][0], json::parse(R"(["X","X","P","X","X"])"));
  EXPECT_EQ(f.lobby->num_games(), 1u);
  f.Advance(f.now + std::chrono::seconds(60));
  EXPECT_EQ(f.conn->Of("state").size(), 20u);
  EXPECT_EQ(f.conn->Of("game_over").at(0)["reason"], "horizon");
  EXPECT_EQ(f.lobby->num_games(), 0u);
  // A finished connection can create the next game.
  s->OnText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"agent","agent":"stay"},{"kind":"me"}],"horizon":5})");
  EXPECT_EQ(f.conn->Of("game_start").size(), 2u);
}

TEST(ServerSession, ErrorsNameTheProblem) {
  LobbyFixture f;
  auto s = f.Connect();
  s->OnText(R"({"type":"hello","protocol":1,"client":"browser"})");
  auto last_error = [&] { return f.conn->Of("error").back(); };
  s->OnText(R"({"type":"create","layout":"nowhere","seats":[{"kind":"me"},{"kind":"agent","agent":"stay"}],"id":7})");
  EXPECT_EQ(last_error()["code"], "bad_layout");
  EXPECT_EQ(last_error()["ref"], 7);
  EXPECT_NE(last_error()["message"].get<std::string>().find("cramped_room"), std::string::npos);
  s->OnText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"/etc/passwd"}]})");
  EXPECT_EQ(last_error()["code"], "bad_agent");
  EXPECT_NE(last_error()["message"].get<std::string>().find("greedy"), std::string::npos);
  s->OnText(R"({"type":"join","game_id":"g000000000000"})");
  EXPECT_EQ(last_error()["code"], "no_such_game");
  s->OnText(R"({"type":"action","action":2})");
  EXPECT_EQ(last_error()["code"], "not_in_game");
  s->OnText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"me"}]})");
  EXPECT_EQ(last_error()["code"], "bad_message");
  s->OnText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"agent","agent":"stay"}],"sync":"lockstep"})");
  EXPECT_EQ(last_error()["code"], "not_allowed");  // lockstep with a human seat
  s->OnText(R"({"type":"spectate","game_id":"g1"})");
  EXPECT_EQ(last_error()["code"], "unauthorized");
  EXPECT_EQ(f.conn->close_code, 0);
  for (const auto& e : f.conn->Of("error")) EXPECT_FALSE(e["fatal"].get<bool>());
}

TEST(ServerSession, FirstMessageMustBeHello) {
  LobbyFixture f;
  auto s = f.Connect();
  s->OnText(R"({"type":"ping","client_ms":1})");
  ASSERT_EQ(f.conn->Of("error").size(), 1u);
  EXPECT_EQ(f.conn->Of("error")[0]["code"], "not_hello");
  EXPECT_TRUE(f.conn->Of("error")[0]["fatal"].get<bool>());
  EXPECT_EQ(f.conn->close_code, kClosePolicy);
  LobbyFixture g;
  auto t = g.Connect();
  t->OnText(R"({"type":"hello","protocol":2,"client":"bot"})");
  EXPECT_EQ(g.conn->Of("error")[0]["code"], "protocol_mismatch");
  EXPECT_EQ(g.conn->close_code, kClosePolicy);
}

TEST(ServerSession, SixthBadMessageInAMinuteIsFatal) {
  LobbyFixture f;
  auto s = f.Connect();
  s->OnText(kBotHello);
  for (int i = 0; i < 5; ++i) s->OnText("{not json");
  EXPECT_EQ(f.conn->close_code, 0);
  s->OnText(R"({"type":"teleport"})");
  EXPECT_EQ(f.conn->Of("error").back()["code"], "unknown_type");
  EXPECT_TRUE(f.conn->Of("error").back()["fatal"].get<bool>());
  EXPECT_EQ(f.conn->close_code, kClosePolicy);
}

TEST(ServerSession, RateLimitDropsExcessWithOneErrorPerSecond) {
  LobbyFixture f;
  auto s = f.Connect();
  s->OnText(kBotHello);
  for (int i = 0; i < 100; ++i) s->OnText(R"({"type":"ping","client_ms":1})");
  EXPECT_EQ(f.conn->Of("pong").size(), 59u);  // 60 tokens, one spent on hello
  EXPECT_EQ(f.conn->Of("error").size(), 1u);
  EXPECT_EQ(f.conn->Of("error")[0]["code"], "rate_limited");
  f.now += std::chrono::seconds(1);
  s->OnText(R"({"type":"ping","client_ms":1})");
  EXPECT_EQ(f.conn->Of("pong").size(), 60u);
}

TEST(ServerReplayStore, StartUpRecoversCutFilesAndRemovesLeftovers) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::path(testing::TempDir()) / "goat-recover";
  fs::remove_all(dir);
  fs::create_directories(dir);
  // A crash mid-write: two whole steps and half a third.
  std::ofstream(dir / "20261218T000000Z_cramped_room_ga.jsonl.part")
      << R"({"state":{},"score":0})" << "\n" << R"({"state":{},"score":20})" << "\n" << R"({"state":{"pla)";
  std::ofstream(dir / "20261218T000001Z_cramped_room_gb.jsonl.part") << R"({"sta)";  // nothing whole
  std::ofstream(dir / ".20261218T000002Z_cramped_room_gc.jsonl.tmp") << "old";        // older version
  std::ofstream(dir / "20261218T000003Z_cramped_room_gd.jsonl") << R"({"state":{}})" << "\n";
  ReplayStore store(dir.string(), 1 << 20);
  store.Recover();
  EXPECT_FALSE(fs::exists(dir / "20261218T000000Z_cramped_room_ga.jsonl.part"));
  EXPECT_FALSE(fs::exists(dir / "20261218T000001Z_cramped_room_gb.jsonl.part"));
  EXPECT_FALSE(fs::exists(dir / ".20261218T000002Z_cramped_room_gc.jsonl.tmp"));
  std::ifstream in(dir / "20261218T000000Z_cramped_room_ga.jsonl");
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  ASSERT_EQ(lines.size(), 3u);
  json end = json::parse(lines[2]);
  EXPECT_EQ(end["game_over"]["reason"], "interrupted");
  EXPECT_EQ(end["game_over"]["steps"], 2);
  EXPECT_EQ(end["game_over"]["score"], 20);
  // The index lists finished replays, newest first.
  EXPECT_EQ(store.Newest(10), (std::vector<std::string>{"20261218T000003Z_cramped_room_gd.jsonl",
                                                        "20261218T000000Z_cramped_room_ga.jsonl"}));
}

TEST(ServerLobby, LockstepStepsOfOneAddressShareItsBudget) {
  LobbyFixture f;
  auto s = f.Connect("10.0.0.9");
  s->OnText(kBotHello);
  // Agent against agent: nothing but the budget paces it (config default 4000 steps/s).
  s->OnText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"agent","agent":"greedy"},{"kind":"agent","agent":"greedy"}],"sync":"lockstep","horizon":2000})");
  ASSERT_EQ(f.conn->Of("game_start").size(), 1u);
  f.Advance(f.now + milliseconds(250));
  const size_t steps = f.conn->Of("state").size();
  // 4000/s × 0.25 s plus the burst of 400: about 1400.
  EXPECT_GE(steps, 1300u);
  EXPECT_LE(steps, 1500u);
  EXPECT_GT(f.metrics.budget_waits.load(), 0u);
}

TEST(ServerLobby, RealTimeStepsAreChargedToTheAddressBudget) {
  // A budget that real-time steps have used up makes the same address's lockstep game wait.
  StepBudget b(100, 10);
  const TimePoint t0 = TimePoint{} + std::chrono::hours(3);
  for (int i = 0; i < 30; ++i) b.Charge(t0);  // down to −10 (one burst of debt)
  auto wait = b.Take(t0);
  ASSERT_TRUE(wait.has_value());
  EXPECT_NEAR(std::chrono::duration<double>(*wait - t0).count(), 0.11, 0.005);  // 11 tokens at 100/s
  EXPECT_FALSE(b.Take(t0 + milliseconds(120)).has_value());
}

TEST(ServerLobby, OpenSeatExpires) {
  LobbyFixture f;
  auto s = f.Connect();
  s->OnText(R"({"type":"hello","protocol":1,"client":"browser"})");
  s->OnText(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"open"}]})");
  ASSERT_EQ(f.conn->Of("waiting").size(), 1u);
  f.Advance(f.now + std::chrono::seconds(119));
  EXPECT_EQ(f.lobby->num_games(), 1u);
  f.Advance(f.now + std::chrono::seconds(2));
  f.lobby->replays().Flush();  // game_over follows the replay's fsync, on the store's thread
  ASSERT_EQ(f.conn->Of("game_over").size(), 1u);
  EXPECT_EQ(f.conn->Of("game_over")[0]["reason"], "expired");
  EXPECT_EQ(f.lobby->num_games(), 0u);
  EXPECT_EQ(f.metrics.games_expired.load(), 1u);
}

TEST(ServerProtocol, ParsesEveryClientMessageType) {
  const char* ok[] = {
      R"({"type":"hello","protocol":1,"client":"browser","role":"player","token":"x","id":3})",
      R"({"type":"ready"})",
      R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"open"}],"horizon":400,"tick_ms":150,"sync":"lockstep","old_dynamics":true,"seed":5,"record":false,"detail":true})",
      R"({"type":"join","game_id":"gabc","seat":1,"detail":false})",
      R"({"type":"action","action":"SPACE","t":12,"repeat":true,"client_ms":1.5})",
      R"({"type":"action","action":3})",
      R"({"type":"leave"})",
      R"({"type":"ping","client_ms":12345.5})",
      R"({"type":"spectate","game_id":"gabc"})",
      R"({"type":"client_event","kind":"blur","client_ms":1,"detail":{"w":3}})",
  };
  for (const char* m : ok) {
    ParseResult r = ParseClientMessage(m);
    EXPECT_TRUE(r.message.has_value()) << m << " -> " << (r.error ? r.error->message : "");
  }
  ParseResult a = ParseClientMessage(R"({"type":"action","action":"SPACE","t":12})");
  EXPECT_EQ(a.message->action, 5);
  EXPECT_EQ(a.message->t, 12);
  struct Bad {
    const char* text;
    const char* code;
    const char* mentions;
  } bad[] = {
      {"", "bad_json", ""},
      {"[1,2]", "bad_message", "object"},
      {R"({"type":5})", "bad_message", "type"},
      {R"({"protocol":1})", "bad_message", "type"},
      {R"({"type":"dance"})", "unknown_type", "dance"},
      {R"({"type":"ready","extra":1})", "bad_message", "extra"},
      {R"({"type":"action","action":6})", "bad_message", "action"},
      {R"({"type":"action","action":"JUMP"})", "bad_message", "action"},
      {R"({"type":"action","action":1.5})", "bad_message", "action"},
      {R"({"type":"action","action":2,"t":-1})", "bad_message", "'t'"},
      {R"({"type":"action","action":2,"repeat":"yes"})", "bad_message", "repeat"},
      {R"({"type":"hello","protocol":1,"client":"toaster"})", "bad_message", "client"},
      {R"({"type":"create","layout":"x","seats":[{"kind":"me"}]})", "bad_message", "seats"},
      {R"({"type":"create","layout":"x","seats":[{"kind":"me"},{"kind":"agent"}]})", "bad_message", "seats[1].agent"},
      {R"({"type":"create","layout":"x","seats":[{"kind":"me"},{"kind":"open","agent":"a"}]})", "bad_message", "seats[1].agent"},
      {R"({"type":"create","layout":"x","seats":[{"kind":"me"},{"kind":"open"}],"tick_ms":10})", "bad_message", "tick_ms"},
      {R"({"type":"join","game_id":"g","seat":2})", "bad_message", "seat"},
      {R"({"type":"ping"})", "bad_message", "client_ms"},
      {R"({"type":"ping","client_ms":1,"id":-4})", "bad_message", "id"},
      {R"({"type":"a","b":[[[[[[[[[1]]]]]]]]]})", "bad_json", "deeper"},
  };
  for (const auto& b : bad) {
    ParseResult r = ParseClientMessage(b.text);
    ASSERT_TRUE(r.error.has_value()) << b.text;
    EXPECT_STREQ(ErrorCodeName(r.error->code), b.code) << b.text;
    EXPECT_NE(r.error->message.find(b.mentions), std::string::npos) << b.text << " -> " << r.error->message;
  }
  std::string long_string = R"({"type":"join","game_id":")" + std::string(129, 'a') + "\"}";
  EXPECT_EQ(ParseClientMessage(long_string).error->code, ErrorCode::kBadMessage);
  std::string big = R"({"type":"join","game_id":")" + std::string(5000, 'a') + "\"}";
  EXPECT_NE(ParseClientMessage(big).error->message.find("4096"), std::string::npos);
  EXPECT_EQ(ParseClientMessage("{\"type\":\"join\",\"game_id\":\"\xff\xfe\"}").error->code,
            ErrorCode::kBadJson);
}

TEST(ServerConfigTest, StrictKeys) {
  EXPECT_THROW(ParseServerConfig(R"({"tick":150})", "cfg.json"), InputError);
  try {
    ParseServerConfig(R"({"tick_ms": 5})", "cfg.json");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("tick_ms"), std::string::npos);
  }
  EXPECT_THROW(ParseServerConfig(R"({"layouts": ["nowhere"]})", "c"), InputError);
  EXPECT_THROW(ParseServerConfig(R"({"agents": ["no_such_agent"]})", "c"), InputError);
  ServerConfig c = ParseServerConfig(
      R"({"port": 9000, "layouts": [{"name": "cramped_room", "old_dynamics": true}], "agents": ["stay"]})", "c");
  EXPECT_EQ(c.port, 9000);
  ASSERT_EQ(c.layouts.size(), 1u);
  EXPECT_TRUE(*c.layouts[0].old_dynamics);
  ASSERT_EQ(c.agents.size(), 1u);
  EXPECT_EQ(c.agents[0].name, "stay");
  // Bounds are checked against each other; the admin token file must be private and long.
  EXPECT_THROW(ParseServerConfig(R"({"horizon": 3000})", "c"), InputError);  // over max_horizon
  EXPECT_THROW(ParseServerConfig(R"({"min_tick_ms": 500, "max_tick_ms": 100})", "c"), InputError);
  const std::string tf = testing::TempDir() + "/goat-admin-token";
  {
    std::ofstream(tf) << std::string(40, 'k') << "\n";
  }
  chmod(tf.c_str(), 0644);
  try {
    ParseServerConfig(R"({"admin_token_file": ")" + tf + "\"}", "c");
    FAIL() << "a world-readable token file was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("chmod 600"), std::string::npos);
  }
  chmod(tf.c_str(), 0600);
  EXPECT_EQ(ParseServerConfig(R"({"admin_token_file": ")" + tf + "\"}", "c").admin_token, std::string(40, 'k'));
  {
    std::ofstream(tf) << "short\n";
  }
  EXPECT_THROW(ParseServerConfig(R"({"admin_token_file": ")" + tf + "\"}", "c"), InputError);
  ServerConfig d = DefaultServerConfig();
  EXPECT_EQ(d.layouts[0].name, "counter_circuit_o_1order");
  EXPECT_TRUE(*d.layouts[0].old_dynamics);
  EXPECT_EQ(d.layouts[1].name, "diverse_counter_circuit_6x5");
}

}  // namespace
}  // namespace goat::server
