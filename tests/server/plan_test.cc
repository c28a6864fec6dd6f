// server/core room for studies: the step record and its serializer, a recorder that holds the
// next tick until its steps are durable, games from a server-side plan (keyed seats, pause on a
// dropped player and resume, take-over by a second connection, masking), the agent factory, and
// the HTTP route table.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "agents/agent.h"
#include "game/check.h"
#include "server/core/game.h"
#include "server/core/http.h"
#include "server/core/lobby.h"
#include "server/core/record.h"
#include "server/core/replay.h"
#include "server/core/session.h"

#include <filesystem>
#include <unistd.h>

namespace goat::server {
namespace {

namespace ov = goat::overcooked;
using nlohmann::json;
using std::chrono::milliseconds;

class FakeConn : public Connection {
 public:
  void Send(std::shared_ptr<const std::string> m, bool) override { messages.push_back(json::parse(*m)); }
  void Close(uint16_t code, const std::string&) override { close_code = code; }
  std::vector<json> Of(const std::string& type) const {
    std::vector<json> out;
    for (const auto& m : messages)
      if (m["type"] == type) out.push_back(m);
    return out;
  }
  std::vector<json> messages;
  int close_code = 0;
};

// Steps become durable only when the test says so.
class SlowRecorder : public Recorder {
 public:
  void Step(const StepRecord& s) override {
    records.push_back(json::parse(StepRecordJson(s)));
    ++queued;
  }
  bool Durable() const override { return !failed && durable >= queued; }
  bool Failed() const override { return failed; }
  void End(const std::string& r, int, double, std::function<void()> done) override {
    reason = r;
    done();
  }
  void Event(const std::string& kind, const std::string& detail) override { events.emplace_back(kind, detail); }
  std::vector<json> records;
  std::vector<std::pair<std::string, std::string>> events;
  int queued = 0, durable = 0;
  bool failed = false;
  std::string reason;
};

std::shared_ptr<const ov::Layout> Cramped() {
  static auto l = std::make_shared<const ov::Layout>(ov::Layout::Load("cramped_room"));
  return l;
}

TEST(ServerRecord, StepRecordHasTheHumanDataColumnsAndTheExtras) {
  const ov::Layout& L = *Cramped();
  StepRecord r;
  r.layout = &L;
  r.state = L.start_state();
  r.joint = {0, 5};
  r.t = 7;
  r.reward = 0;
  r.score = 20;
  r.time_left = 1.5;
  r.trial_id = "tr1";
  r.player_ids = {"p1", "ai:greedy"};
  r.is_human = {true, false};
  r.input = {"key", "agent"};
  r.input_age_ms = {12.5, -1};
  r.agent_ms = {-1, 0.25};
  r.horizon = 10;
  r.tick_ms = 150;
  json j = json::parse(StepRecordJson(r));
  for (const char* k : {"state", "joint_action", "reward", "score", "time_left", "time_elapsed", "cur_gameloop",
                        "layout", "layout_name", "trial_id", "player_0_id", "player_1_id", "player_0_is_human",
                        "player_1_is_human"})
    EXPECT_TRUE(j.contains(k)) << k;
  EXPECT_EQ(j["joint_action"], json::parse(R"([[0,-1],"interact"])"));
  EXPECT_EQ(j["cur_gameloop"], 8);
  EXPECT_EQ(j["layout"][0][0], "X");
  EXPECT_EQ(j["human_input"], json::parse(R"(["key","agent"])"));
  EXPECT_EQ(j["human_input_age_ms"][0], 12.5);
  EXPECT_TRUE(j["human_input_age_ms"][1].is_null());
  EXPECT_EQ(j["agent_ms"][1], 0.25);
  EXPECT_EQ(j["player_0_is_human"], true);
}

struct PlanGame {
  explicit PlanGame(std::shared_ptr<Recorder> rec = nullptr, int grace_ms = 5000, bool masked = true) {
    GameConfig c;
    c.id = "gplan";
    c.layout = Cramped();
    c.horizon = 6;
    c.recorder = std::move(rec);
    c.pause_grace_ms = grace_ms;
    c.masked = masked;
    c.seed = 77;
    std::vector<SeatInit> seats(2);
    seats[0].kind = SeatKind::kOpen;
    seats[0].join_key = "k3y";
    seats[0].player_id = "participant-1";
    seats[1].kind = SeatKind::kAgent;
    seats[1].agent = MakeEmbeddedAgent(agents::MakeAgent("stay"), 1);
    game = std::make_unique<Game>(c, std::move(seats));
  }
  TimePoint T(int ms) const { return t0 + milliseconds(ms); }
  std::unique_ptr<Game> game;
  TimePoint t0 = TimePoint{} + std::chrono::hours(1);
};

TEST(ServerPlan, AKeyedSeatTakesOnlyItsKeyAndKeepsThePlannedPlayerId) {
  PlanGame g;
  auto stranger = std::make_shared<FakeConn>(), me = std::make_shared<FakeConn>();
  EXPECT_FALSE(g.game->open_to_anyone());
  EXPECT_EQ(g.game->Join(stranger, std::nullopt, false, SeatKind::kHuman, "player:x"), -1);
  EXPECT_EQ(g.game->Join(stranger, std::nullopt, false, SeatKind::kHuman, "player:x", "wrong"), -1);
  EXPECT_EQ(g.game->Join(me, std::nullopt, false, SeatKind::kHuman, "player:me", "k3y"), 0);
  g.game->Start(g.t0);
  auto start = me->Of("game_start");
  ASSERT_EQ(start.size(), 1u);
  // Masked: neither the agent's name nor the game seed reaches the participant.
  EXPECT_FALSE(start[0]["seats"][1].contains("agent"));
  EXPECT_FALSE(start[0].contains("seed"));
  EXPECT_EQ(start[0].dump().find("stay"), std::string::npos);
  EXPECT_EQ(start[0]["colors"], json::parse(R"(["blue","green"])"));
}

TEST(ServerPlan, TheGameWaitsForTheRecorderBeforeTheNextTick) {
  auto rec = std::make_shared<SlowRecorder>();
  PlanGame g(rec);
  auto me = std::make_shared<FakeConn>();
  ASSERT_EQ(g.game->Join(me, std::nullopt, false, SeatKind::kHuman, "", "k3y"), 0);
  g.game->Start(g.t0);
  g.game->OnWake(g.T(3150));  // step 0
  EXPECT_EQ(g.game->timestep(), 1);
  g.game->OnWake(g.T(3300));  // step 0 not durable: held
  EXPECT_EQ(g.game->timestep(), 1);
  EXPECT_EQ(g.game->store_waits(), 1);
  EXPECT_EQ(*g.game->NextWake(), g.T(3301));
  rec->durable = 1;
  g.game->OnWake(g.T(3301));
  EXPECT_EQ(g.game->timestep(), 2);
  EXPECT_FLOAT_EQ(g.game->lateness_ms().back(), 1.0f);  // the wait counts as lateness
  EXPECT_EQ(rec->records[0]["player_0_id"], "participant-1");
}

// Issue 28 item 9: the state after a step goes out only once that step is durable, so a crash can
// never lose a step a participant has seen.
TEST(ServerPlan, AStateGoesOutOnlyOnceItsStepIsDurable) {
  auto rec = std::make_shared<SlowRecorder>();
  PlanGame g(rec);
  auto me = std::make_shared<FakeConn>();
  ASSERT_EQ(g.game->Join(me, std::nullopt, false, SeatKind::kHuman, "", "k3y"), 0);
  g.game->Start(g.t0);
  g.game->OnWake(g.T(3150));  // step 0, not durable yet
  EXPECT_EQ(g.game->timestep(), 1);
  EXPECT_TRUE(me->Of("state").empty());
  EXPECT_EQ(*g.game->NextWake(), g.T(3151));
  g.game->OnWake(g.T(3151));
  EXPECT_TRUE(me->Of("state").empty());
  rec->durable = 1;
  g.game->OnWake(g.T(3152));
  ASSERT_EQ(me->Of("state").size(), 1u);
  EXPECT_EQ(me->Of("state")[0]["timestep"], 1);
}

// Issue 28 item 5: a step the store gave up on ends the round ("storage") at the next tick, and a
// store that does not answer ends it after store_hold_limit_ms — never a game going on without
// its steps.
TEST(ServerPlan, AStepThatCannotBeRecordedEndsTheRoundWithStorage) {
  {
    auto rec = std::make_shared<SlowRecorder>();
    PlanGame g(rec);
    auto me = std::make_shared<FakeConn>();
    ASSERT_EQ(g.game->Join(me, std::nullopt, false, SeatKind::kHuman, "", "k3y"), 0);
    g.game->Start(g.t0);
    g.game->OnWake(g.T(3150));  // step 0
    rec->failed = true;         // the store gave up on it
    g.game->OnWake(g.T(3300));
    EXPECT_TRUE(g.game->over());
    EXPECT_EQ(rec->reason, "storage");
    EXPECT_EQ(g.game->timestep(), 1);  // no step after the lost one
  }
  auto rec = std::make_shared<SlowRecorder>();
  PlanGame g(rec);
  auto me = std::make_shared<FakeConn>();
  ASSERT_EQ(g.game->Join(me, std::nullopt, false, SeatKind::kHuman, "", "k3y"), 0);
  g.game->Start(g.t0);
  g.game->OnWake(g.T(3150));
  g.game->OnWake(g.T(3300));  // held from here
  EXPECT_FALSE(g.game->over());
  g.game->OnWake(g.T(3300 + 24999));
  EXPECT_FALSE(g.game->over());
  g.game->OnWake(g.T(3300 + 25000));
  EXPECT_TRUE(g.game->over());
  EXPECT_EQ(rec->reason, "storage");
}

TEST(ServerPlan, ADroppedParticipantPausesTheGameAndRejoinsWithTheKey) {
  auto rec = std::make_shared<SlowRecorder>();
  rec->durable = 1000;
  PlanGame g(rec, 5000);
  auto first = std::make_shared<FakeConn>();
  ASSERT_EQ(g.game->Join(first, std::nullopt, false, SeatKind::kHuman, "", "k3y"), 0);
  g.game->Start(g.t0);
  g.game->OnWake(g.T(3150));
  g.game->OnWake(g.T(3300));
  ASSERT_EQ(g.game->timestep(), 2);
  EXPECT_TRUE(g.game->RemoveViewer(first.get(), false, g.T(3350)));
  EXPECT_TRUE(g.game->paused());
  EXPECT_FALSE(g.game->over());
  EXPECT_EQ(*g.game->NextWake(), g.T(8350));  // the grace period's end
  g.game->OnWake(g.T(3450));                 // no ticks while paused
  EXPECT_EQ(g.game->timestep(), 2);
  auto again = std::make_shared<FakeConn>();
  ASSERT_EQ(g.game->Join(again, std::nullopt, false, SeatKind::kHuman, "", "k3y"), 0);
  g.game->Start(g.T(5000));  // resumes: game_start {resumed: true}, a countdown, then ticks
  EXPECT_FALSE(g.game->paused());
  auto start = again->Of("game_start");
  ASSERT_EQ(start.size(), 1u);
  EXPECT_TRUE(start[0]["resumed"].get<bool>());
  EXPECT_EQ(start[0]["timestep"], 2);
  EXPECT_EQ(g.game->OnAction(again.get(), 2, false, std::nullopt, g.T(6000)), ActionOutcome::kDropped);
  EXPECT_EQ(*g.game->NextWake(), g.T(8150));  // 5000 + 3000 countdown + 150
  g.game->OnWake(g.T(8150));
  EXPECT_EQ(g.game->timestep(), 3);
  EXPECT_EQ(g.game->pauses(), 1);
  EXPECT_DOUBLE_EQ(g.game->total_pause_ms(), 1650.0);
  // time_elapsed leaves the pause and the countdown after it out: 300 ms of ticks, 50 ms until
  // the drop, 150 ms after the countdown.
  EXPECT_NEAR(rec->records.back()["time_elapsed"].get<double>(), 0.5, 1e-9);
}

TEST(ServerPlan, APauseThatOutlastsTheGraceInterruptsTheGame) {
  auto rec = std::make_shared<SlowRecorder>();
  PlanGame g(rec, 1000);
  auto me = std::make_shared<FakeConn>();
  ASSERT_EQ(g.game->Join(me, std::nullopt, false, SeatKind::kHuman, "", "k3y"), 0);
  g.game->Start(g.t0);
  g.game->RemoveViewer(me.get(), false, g.T(100));
  g.game->OnWake(g.T(1100));
  EXPECT_TRUE(g.game->over());
  EXPECT_EQ(g.game->over_reason(), "interrupted");
  EXPECT_EQ(rec->reason, "interrupted");
}

TEST(ServerPlan, PausesShareABudgetOfTwiceTheGrace) {
  auto rec = std::make_shared<SlowRecorder>();
  rec->durable = 1000;
  PlanGame g(rec, 1000);
  auto me = std::make_shared<FakeConn>();
  ASSERT_EQ(g.game->Join(me, std::nullopt, false, SeatKind::kHuman, "", "k3y"), 0);
  g.game->Start(g.t0);
  int at = 100;
  for (int k = 0; k < 2; ++k) {  // drop, come back after 900 ms: twice
    g.game->RemoveViewer(me.get(), false, g.T(at));
    EXPECT_EQ(*g.game->NextWake(), g.T(at + 1000));
    me = std::make_shared<FakeConn>();
    ASSERT_EQ(g.game->Join(me, std::nullopt, false, SeatKind::kHuman, "", "k3y"), 0);
    g.game->Start(g.T(at + 900));
    at += 5000;
  }
  // 1800 ms of the 2000-ms budget are used: the third pause lasts at most 200 ms.
  g.game->RemoveViewer(me.get(), false, g.T(at));
  EXPECT_EQ(*g.game->NextWake(), g.T(at + 200));
  g.game->OnWake(g.T(at + 200));
  EXPECT_EQ(g.game->over_reason(), "interrupted");
  EXPECT_EQ(rec->events.size(), 5u);  // pause, resume, pause, resume, pause
}

TEST(ServerPlan, ClientEventsAreBoundedPerGame) {
  auto rec = std::make_shared<SlowRecorder>();
  PlanGame g(rec);
  auto me = std::make_shared<FakeConn>();
  ASSERT_EQ(g.game->Join(me, std::nullopt, false, SeatKind::kHuman, "", "k3y"), 0);
  g.game->Start(g.t0);
  for (int i = 0; i < 600; ++i) g.game->OnClientEvent(me.get(), "blur", i == 0 ? std::string(300, 'x') : "");
  EXPECT_EQ(rec->events.size(), 500u);
  EXPECT_EQ(rec->events[0].first, "client_blur");
  EXPECT_EQ(rec->events[0].second.find("xxx"), std::string::npos);  // an oversized detail is left out
}

TEST(ServerPlan, ASecondConnectionWithTheKeyTakesTheSeatOver) {
  PlanGame g;
  auto tab1 = std::make_shared<FakeConn>(), tab2 = std::make_shared<FakeConn>();
  ASSERT_EQ(g.game->Join(tab1, std::nullopt, false, SeatKind::kHuman, "", "k3y"), 0);
  g.game->Start(g.t0);
  g.game->OnWake(g.T(3150));
  ASSERT_EQ(g.game->Join(tab2, std::nullopt, false, SeatKind::kHuman, "", "k3y"), 0);
  EXPECT_EQ(tab1->close_code, kCloseSuperseded);
  EXPECT_FALSE(g.game->HasViewer(tab1.get()));
  ASSERT_EQ(tab2->Of("game_start").size(), 1u);
  EXPECT_EQ(tab2->Of("game_start")[0]["timestep"], 1);
  EXPECT_EQ(g.game->OnAction(tab2.get(), 2, false, std::nullopt, g.T(3200)), ActionOutcome::kQueued);
  EXPECT_EQ(g.game->OnAction(tab1.get(), 2, false, std::nullopt, g.T(3200)), ActionOutcome::kNotYourSeat);
}

// A host that runs posted work at once (the lobby's tests drive games by hand).
class InlineHost : public GameHost {
 public:
  void Post(std::function<void()> fn) override { fn(); }
  void Arm(std::optional<TimePoint>) override {}
};

TEST(ServerPlan, TheLobbyMakesGamesFromAPlanWithTheInjectedAgentFactory) {
  ServerConfig c;
  c.replays_dir = testing::TempDir() + "/goat-plan-replays";
  c.free_play = false;
  std::vector<std::pair<std::string, uint64_t>> made;
  Lobby lobby(c, [](std::function<void()>) { return std::make_shared<InlineHost>(); },
              [] { return TimePoint{} + std::chrono::hours(1); }, nullptr,
              [&](const std::string& name, uint64_t seed) {
                made.emplace_back(name, seed);
                return MakeEmbeddedAgent(agents::MakeAgent("stay"), seed);
              });
  GameSpec spec;
  spec.layout = "cramped_room";
  spec.seats.resize(2);
  spec.seats[0].kind = SeatKind::kOpen;
  spec.seats[0].join_key = "secret";
  spec.seats[1].kind = SeatKind::kAgent;
  spec.seats[1].agent = "remote:partner";
  spec.horizon = 20;
  spec.seed = 5;
  spec.masked = true;
  auto created = lobby.CreateGame(spec);
  ASSERT_FALSE(created.error) << created.error->message;
  ASSERT_EQ(made.size(), 1u);
  EXPECT_EQ(made[0].first, "remote:partner");
  EXPECT_TRUE(lobby.OpenGames().empty());  // keyed seats are not listed for free play
  EXPECT_EQ(created.live->game->config().seed, 5u);
  // A factory that cannot make the agent: bad_agent, and no game.
  spec.seats[1].agent = "nonsense";
  Lobby strict(c, [](std::function<void()>) { return std::make_shared<InlineHost>(); },
               [] { return TimePoint{}; }, nullptr, EmbeddedAgentFactory());
  auto bad = strict.CreateGame(spec);
  ASSERT_TRUE(bad.error);
  EXPECT_EQ(bad.error->code, ErrorCode::kBadAgent);
  EXPECT_EQ(strict.num_games(), 0u);
}

TEST(ServerPlan, AKeyedJoinWorksWithFreePlayOffAndOthersAreRefused) {
  ServerConfig c;
  c.replays_dir = testing::TempDir() + "/goat-plan-replays2";
  c.free_play = false;
  Lobby lobby(c, [](std::function<void()>) { return std::make_shared<InlineHost>(); },
              [] { return TimePoint{} + std::chrono::hours(1); }, nullptr);
  GameSpec spec;
  spec.layout = "cramped_room";
  spec.seats.resize(2);
  spec.seats[0].kind = SeatKind::kOpen;
  spec.seats[0].join_key = "secret-key";
  spec.seats[1].kind = SeatKind::kAgent;
  spec.seats[1].agent = "stay";
  auto created = lobby.CreateGame(spec);
  ASSERT_FALSE(created.error);
  const std::string id = created.live->id;
  auto conn = std::make_shared<FakeConn>();
  Session s(lobby, conn, "c1", "127.0.0.1");
  s.OnText(R"({"type":"hello","protocol":1,"client":"browser"})");
  s.OnText(R"({"type":"join","game_id":")" + id + R"("})");
  ASSERT_FALSE(conn->Of("error").empty());
  EXPECT_EQ(conn->Of("error").back()["code"], "not_allowed");
  s.OnText(R"({"type":"join","game_id":")" + id + R"(","key":"secret-key"})");
  ASSERT_EQ(conn->Of("game_start").size(), 1u);
}

TEST(ServerHttp, RouteTableMatchesPatternsMethodsAndPrefixes) {
  RouteTable t;
  t.Get("/a", [](const HttpRequest&) { return HttpResponse::Text(200, "a"); });
  t.Get("/study/{id}", [](const HttpRequest& r) { return HttpResponse::Text(200, r.params.at("id")); });
  t.Post("/study/{id}", [](const HttpRequest&) { return HttpResponse::Text(201, ""); });
  t.Get("/static/*", [](const HttpRequest& r) { return HttpResponse::Text(200, r.params.at("*")); });
  auto m = t.Find("GET", "/study/goat-replica");
  ASSERT_TRUE(m.route);
  EXPECT_EQ(m.params.at("id"), "goat-replica");
  EXPECT_TRUE(t.Find("HEAD", "/a").route);
  EXPECT_EQ(t.Find("POST", "/study/x").route->method, "POST");
  auto none = t.Find("POST", "/a");
  EXPECT_FALSE(none.route);
  EXPECT_TRUE(none.path_known);  // 405, not 404
  EXPECT_FALSE(t.Find("GET", "/study/x/y").route);
  EXPECT_FALSE(t.Find("GET", "/study/").route);
  EXPECT_FALSE(t.Find("GET", "/nope").path_known);
  EXPECT_EQ(t.Find("GET", "/static/img/a.png").params.at("*"), "img/a.png");
  EXPECT_FALSE(t.Find("GET", "/static/").route);
}

TEST(ServerHttp, QueryAndCookieParsing) {
  auto q = ParseQuery("PROLIFIC_PID=abc_1&STUDY_ID=s%2D2&x=a+b&empty");
  ASSERT_TRUE(q);
  EXPECT_EQ(q->at("PROLIFIC_PID"), "abc_1");
  EXPECT_EQ(q->at("STUDY_ID"), "s-2");
  EXPECT_EQ(q->at("x"), "a b");
  EXPECT_EQ(q->at("empty"), "");
  EXPECT_FALSE(ParseQuery("a=1&a=2"));  // a key twice
  EXPECT_FALSE(ParseQuery("a=%zz"));
  EXPECT_FALSE(ParseQuery("a=%2"));
  EXPECT_EQ(CookieValue("x=1; goat_participant=tok; y=2", "goat_participant"), "tok");
  EXPECT_EQ(CookieValue("goat_participantx=1", "goat_participant"), "");
}

}  // namespace
}  // namespace goat::server

namespace goat::server {
namespace {

TEST(ServerPlan, ACheckpointPlaysUnderTheDynamicsItWasTrainedWith) {
  setenv("GOAT_CHECKPOINTS", (std::string(GOAT_SOURCE_DIR) + "/checkpoints").c_str(), 1);
  const std::string agent = "goat:diverse_counter_circuit_6x5:seed1";
  ASSERT_EQ(TrainedDynamics(agent), std::optional<bool>(true));
  EXPECT_EQ(TrainedDynamics("greedy"), std::nullopt);
  ServerConfig c;
  c.replays_dir = testing::TempDir() + "/goat-plan-replays3";
  c.layouts = {{"diverse_counter_circuit_6x5", false}};  // the server would offer new dynamics
  Lobby lobby(c, [](std::function<void()>) { return std::make_shared<InlineHost>(); },
              [] { return TimePoint{} + std::chrono::hours(1); }, nullptr);
  GameSpec spec;
  spec.layout = "diverse_counter_circuit_6x5";
  spec.seats.resize(2);
  spec.seats[0].kind = SeatKind::kOpen;
  spec.seats[1].kind = SeatKind::kAgent;
  spec.seats[1].agent = agent;
  auto made = lobby.CreateGame(spec);
  ASSERT_FALSE(made.error) << made.error->message;
  EXPECT_TRUE(made.live->game->layout().old_dynamics());  // the checkpoint's, not the offer's
  spec.old_dynamics = false;                               // a plan that insists on others
  auto refused = lobby.CreateGame(spec);
  ASSERT_TRUE(refused.error);
  EXPECT_EQ(refused.error->code, ErrorCode::kBadAgent);
  EXPECT_NE(refused.error->message.find("trained with old dynamics"), std::string::npos);
  // The lobby says which rule each kitchen plays, and which dynamics a checkpoint brings.
  const json lobby_json = json::parse(lobby.LobbyJson());
  EXPECT_EQ(lobby_json["layouts"][0]["rule"], "Press SPACE at a full pot to start cooking it.");
}

TEST(ServerPlan, ReplaySummariesListLayoutPlayersScoreAndDate) {
  const std::string dir = testing::TempDir() + "/goat-summaries-" + std::to_string(getpid());
  std::filesystem::remove_all(dir);
  ReplayStore store(dir, 1 << 20);
  store.Recover();
  const ov::Layout L = ov::Layout::Load("cramped_room");
  auto rec = store.Open("20261219T041500Z_cramped_room_gs.jsonl");
  ASSERT_TRUE(rec);
  StepRecord r;
  r.layout = &L;
  r.state = L.start_state();
  r.player_ids = {"player:abc", "ai:greedy"};
  r.is_human = {true, false};
  for (int t = 0; t < 3; ++t) {
    r.t = t;
    rec->Step(r);
  }
  rec->End("horizon", 3, 20, nullptr);
  store.Flush();
  auto list = store.Summaries(10);
  ASSERT_EQ(list.size(), 1u);
  EXPECT_EQ(list[0].layout, "cramped_room");
  EXPECT_EQ(list[0].players, (std::vector<std::string>{"human", "ai:greedy"}));
  EXPECT_EQ(list[0].steps, 3);
  EXPECT_EQ(list[0].score, 20);
  EXPECT_EQ(list[0].reason, "horizon");
  EXPECT_EQ(list[0].date, "2026-12-19 04:15 UTC");
}

}  // namespace
}  // namespace goat::server
