// A study end to end over loopback: participants enter with Prolific ids, consent, answer, pass
// the quiz, play the practice and main rounds through /ws with their keys, and finish with the
// completion code; every step lands in the database; the participant never sees an agent's
// name; hostile requests are refused and leave the data intact; a dropped connection pauses
// the round and a reload resumes it; kill -9 of the server loses no step the participant saw.
#include <gtest/gtest.h>

#include <atomic>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <thread>

#include "game/check.h"
#include "server/core/log.h"
#include "server/net/client.h"
#include "server/net/server.h"
#include "server/store/store.h"
#include "server/study/client.h"
#include "server/store/export.h"
#include "server/study/service.h"
#include "training/human_data.h"

namespace goat::server::study {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr const char* kAdmin = "adminadminadminadminadminadmin0123456789";

std::string TempDir(const std::string& name) {
  const fs::path d = fs::path(testing::TempDir()) / ("goat-study-" + name + "-" + std::to_string(getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d.string();
}

std::string StudyJson(int grace_s = 5, const std::string& beta = "greedy", const std::string& prolific_study = "S1") {
  return R"({"id":"flow","title":"Flow test","prolific":{"study_id":")" + prolific_study + R"(","completion_codes":{"complete":"CODE-OK","no_consent":"CODE-NO","technical_problem":"CODE-TECH"}},
    "consent":"Please agree.",
    "instructions":[{"title":"Move","text":"Arrows.","image":"space-arrows.png"}],
    "quiz":[{"id":"q1","text":"Pot?","choices":["a","b"],"correct":"b"}],
    "background_questions":[{"id":"age","type":"choice","text":"Age","choices":["18-24","25+"]}],
    "post_round_questions":[{"id":"fun","type":"likert","text":"I enjoyed playing with the partner"},
                            {"id":"rating","type":"number","text":"Coordination, 1 to 5","min":1,"max":5}],
    "final_questions":[{"id":"attn","type":"likert","text":"Pick Disagree","attention_expect":"Disagree"},
                       {"id":"comments","type":"text","text":"Comments","required":false}],
    "layouts":[{"name":"cramped_room","quota":10}],
    "agents":[{"type":"alpha","pattern":"stay","seeds":[0,1]},{"type":"beta","pattern":")" + beta + R"(","seeds":[0]}],
    "rounds":{"steps":20,"practice":{"layout":"cramped_room","partner":"stay","steps":10,"repeat_if_no_soup":false}},
    "tick_ms":50,"countdown_ms":0,"disconnect_grace_s":)" +
         std::to_string(grace_s) + R"(,"seed_base":7})";
}

struct Deployment {
  explicit Deployment(const std::string& name, int grace_s = 5, const std::string& beta = "greedy",
                      AgentFactory agents = EmbeddedAgentFactory(), ServiceOptions options = {},
                      const std::string& prolific_study = "S1")
      : dir(TempDir(name)) {
    config = ParseStudyConfig(StudyJson(grace_s, beta, prolific_study), "flow.json");
    ServerConfig c;
    c.port = 0;
    c.free_play = false;
    c.bots = false;
    c.admin_token = kAdmin;
    c.replays_dir = dir + "/replays";
    c.static_dir = std::string(GOAT_SOURCE_DIR) + "/web_static";
    c.log_level = "warn";
    c.max_connections_per_ip = 64;
    store = std::make_unique<store::Store>(dir + "/goat.db");
    server = std::make_unique<Server>(c, std::move(agents));
    service = std::make_unique<StudyService>(std::vector<StudyConfig>{config}, *store, server->lobby(), options);
    service->Recover();
    service->AddRoutes(server->routes());
    port = server->Start();
  }
  ~Deployment() {
    server->Stop();
    server->Wait(false);
    store->Flush();
  }
  int64_t Count(const std::string& sql) {
    return store->Read([&](store::Db& db) {
      store::Stmt q(db, sql);
      q.Step();
      return q.Int(0);
    });
  }
  std::string dir;
  StudyConfig config;
  std::unique_ptr<store::Store> store;
  std::unique_ptr<Server> server;
  std::unique_ptr<StudyService> service;
  int port = 0;
};

int Wander(const json&, int) { return static_cast<int>(std::rand() % 6); }

// Consent and every page up to the practice round.
void ToPractice(SimParticipant& p, const StudyConfig& config) {
  json s = p.Get();
  while (s["stage"] != "practice") {
    if (s["stage"] == "consent") p.Post("/api/participant/consent", {{"agree", true}});
    else p.AnswerPage(config, s);
    s = p.Get();
  }
}

TEST(StudyFlow, ThreeParticipantsCompleteAndEveryStepIsRecordedAndMasked) {
  Deployment d("three");
  std::vector<std::unique_ptr<SimParticipant>> people;
  for (int i = 0; i < 3; ++i) {
    people.push_back(std::make_unique<SimParticipant>("127.0.0.1", d.port, "flow"));
    auto r = people.back()->Enter("PROLIFIC_PID=pid" + std::to_string(i) + "&STUDY_ID=S1&SESSION_ID=s" + std::to_string(i));
    ASSERT_EQ(r.status, 303);
    EXPECT_EQ(r.headers["location"], "/study/flow/stage");
    EXPECT_NE(r.headers["set-cookie"].find("HttpOnly"), std::string::npos);
  }
  std::vector<std::thread> threads;
  std::vector<json> ends(3);
  for (int i = 0; i < 3; ++i)
    threads.emplace_back([&, i] { ends[i] = people[i]->RunToEnd(d.config, Wander); });
  for (auto& t : threads) t.join();
  d.store->Flush();
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(ends[i]["stage"], "done") << ends[i].dump();
    auto c = people[i]->GetRaw("/api/participant/completion");
    ASSERT_EQ(c.status, 200) << c.body;
    EXPECT_EQ(json::parse(c.body)["code"], "CODE-OK");
    EXPECT_EQ(json::parse(c.body)["redirect_url"], "https://app.prolific.com/submissions/complete?cc=CODE-OK");
  }
  // 3 participants × (practice 10 + 2 rounds × 20) steps, all complete.
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM trials WHERE status = 'complete'"), 9);
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM steps"), 3 * (10 + 2 * 20));
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM trials t WHERE steps != (SELECT COUNT(*) FROM steps s WHERE s.trial_id = t.id)"), 0);
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM participants WHERE status = 'completed' AND exclusion IS NULL"), 3);
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM answers WHERE question_id = 'attn' AND value = 'Disagree'"), 3);
  // Post-round answers, one page per main round.
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM answers WHERE page IN ('post_round_1', 'post_round_2') AND question_id = 'fun'"), 6);
  // Balanced within the two types: each participant met both, one per round.
  EXPECT_EQ(d.Count("SELECT COUNT(DISTINCT participant_id || agent_type) FROM trials WHERE kind = 'main'"), 6);
  // Masking: no agent name, type, seed label or checkpoint in anything a participant received.
  for (const auto& p : people)
    for (const auto& payload : p->received())
      for (const char* secret : {"greedy", "\"stay\"", "alpha", "beta", "ai:", "checkpoint", "seed"})
        EXPECT_EQ(payload.find(secret), std::string::npos) << secret << " in " << payload.substr(0, 300);
  // The export holds every step; trials.jsonl and steps.csv import back with the human-data
  // reader, and every recorded step replays on the engine.
  const std::string out = d.dir + "/export";
  auto summary = d.store->Read([&](store::Db& db) {
    store::ExportOptions o;
    o.study = "flow";
    o.out_dir = out;
    return store::ExportStudy(db, o);
  });
  EXPECT_EQ(summary.steps, 150);
  EXPECT_EQ(summary.trials, 9);
  EXPECT_EQ(summary.participants, 3);
  for (const char* f : {"/trials.jsonl", "/steps.csv"}) {
    auto trials = training::ReadHumanData(out + f, {});
    ASSERT_EQ(trials.size(), 9u) << f;
    size_t steps = 0;
    for (const auto& t : trials) {
      steps += t.states.size();
      EXPECT_TRUE(t.mismatch_steps.empty()) << f << " " << t.trial_id;
    }
    EXPECT_EQ(steps, 150u) << f;
  }
  {
    std::ifstream in(out + "/steps.csv");
    std::string header;
    std::getline(in, header);
    EXPECT_EQ(header.rfind("state,joint_action,reward,score,time_left,time_elapsed,cur_gameloop,layout,layout_name,"
                           "trial_id,player_0_id,player_1_id,player_0_is_human,player_1_is_human,", 0), 0u);
    EXPECT_NE(header.find("button_presses_per_timstep"), std::string::npos);
  }
  // The admin sees progress with the token, nobody without.
  auto none = HttpCall("127.0.0.1", d.port, "GET", "/api/admin/studies");
  EXPECT_EQ(none.status, 401);
  auto admin = HttpCall("127.0.0.1", d.port, "GET", "/api/admin/studies", {{"Authorization", std::string("Bearer ") + kAdmin}});
  ASSERT_EQ(admin.status, 200);
  EXPECT_EQ(json::parse(admin.body)[0]["participants"]["completed/done"], 3);
  auto listed = HttpCall("127.0.0.1", d.port, "GET", "/api/admin/studies/flow/participants",
                         {{"Authorization", std::string("Bearer ") + kAdmin}});
  ASSERT_EQ(listed.status, 200);
  const json page = json::parse(listed.body);
  EXPECT_EQ(page["total"], 3);
  EXPECT_EQ(page["participants"].size(), 3u);
  EXPECT_EQ(page["participants"][0]["main_rounds_done"], 2);
  // Paged (issue 28 item 8): two at a time, then the third.
  auto paged = [&](const std::string& q) {
    return HttpCall("127.0.0.1", d.port, "GET", "/api/admin/studies/flow/participants?" + q,
                    {{"Authorization", std::string("Bearer ") + kAdmin}});
  };
  EXPECT_EQ(json::parse(paged("offset=0&limit=2").body)["participants"].size(), 2u);
  const json rest = json::parse(paged("offset=2&limit=2").body);
  EXPECT_EQ(rest["participants"].size(), 1u);
  EXPECT_EQ(rest["participants"][0]["id"], page["participants"][2]["id"]);
  EXPECT_EQ(paged("limit=501").status, 400);
  EXPECT_EQ(paged("offset=-1").status, 400);
  EXPECT_EQ(paged("colour=red").status, 400);
  EXPECT_EQ(HttpCall("127.0.0.1", d.port, "GET", "/api/admin/studies/flow/participants").status, 401);
  EXPECT_EQ(HttpCall("127.0.0.1", d.port, "GET", "/admin").status, 200);
}

TEST(StudyFlow, HostileRequestsAreRefusedAndLeaveTheDataIntact) {
  Deployment d("hostile");
  SimParticipant p("127.0.0.1", d.port, "flow");
  p.Enter("PROLIFIC_PID=victim&STUDY_ID=S1&SESSION_ID=a");
  ASSERT_EQ(p.Post("/api/participant/consent", {{"agree", true}}).status, 200);
  const auto before = d.Count("SELECT COUNT(*) FROM answers") + d.Count("SELECT COUNT(*) FROM stages");
  // Bad links.
  EXPECT_EQ(HttpCall("127.0.0.1", d.port, "GET", "/study/nope").status, 404);
  EXPECT_EQ(HttpCall("127.0.0.1", d.port, "GET", "/study/flow?PROLIFIC_PID=a%20b").status, 400);
  EXPECT_EQ(HttpCall("127.0.0.1", d.port, "GET", "/study/flow?PROLIFIC_PID=x&STUDY_ID=OTHER").status, 400);
  EXPECT_EQ(HttpCall("127.0.0.1", d.port, "GET", "/study/flow?layout=cramped_room").status, 400);
  // A guessed or tampered cookie is nobody.
  SimParticipant guess("127.0.0.1", d.port, "flow");
  guess.set_cookie("0123456789abcdef0123456789abcdef");
  EXPECT_EQ(guess.GetRaw("/api/participant").status, 401);
  SimParticipant tampered("127.0.0.1", d.port, "flow");
  tampered.set_cookie(p.cookie().substr(0, 31) + (p.cookie().back() == 'a' ? "b" : "a"));
  EXPECT_EQ(tampered.GetRaw("/api/participant").status, 401);
  // Without the CSRF header (a cross-site form) or from another origin: refused.
  EXPECT_EQ(p.Post("/api/participant/answers", {{"page", "background"}, {"answers", {{"age", "18-24"}}}}, false).status, 403);
  {
    auto h = std::map<std::string, std::string>{{"Cookie", "goat_p=" + p.cookie() + "; goat_csrf=" + p.csrf()},
                                                {"X-CSRF-Token", p.csrf()}, {"Origin", "http://evil.example"}};
    EXPECT_EQ(HttpCall("127.0.0.1", d.port, "POST", "/api/participant/answers", h,
                       R"({"page":"background","answers":{"age":"18-24"}})").status, 403);
  }
  // Answers outside the question's definition, unknown questions and fields, other pages.
  EXPECT_EQ(p.Post("/api/participant/answers", {{"page", "background"}, {"answers", {{"age", "99"}}}}).status, 400);
  EXPECT_EQ(p.Post("/api/participant/answers", {{"page", "background"}, {"answers", {{"age", "18-24"}, {"x", 1}}}}).status, 400);
  EXPECT_EQ(p.Post("/api/participant/answers", {{"page", "background"}, {"answers", json::object()}}).status, 400);
  EXPECT_EQ(p.Post("/api/participant/answers", {{"page", "final"}, {"answers", {{"attn", "Disagree"}}}}).status, 409);
  EXPECT_EQ(p.Post("/api/participant/answers", {{"page", "background"}, {"answers", {{"age", "18-24"}}}, {"partner", "goat"}}).status, 400);
  // Choosing a partner or a seat: not a thing the participant can ask for.
  EXPECT_EQ(p.Post("/api/participant/round", {{"agent", "greedy"}, {"seat", 1}}).status, 400);
  EXPECT_EQ(p.Post("/api/participant/round", json::object()).status, 409);  // not at a round
  EXPECT_EQ(p.Post("/api/participant/consent", {{"agree", false}}).status, 409);  // consent is given
  // Admin routes without the token; replays and free play off.
  EXPECT_EQ(HttpCall("127.0.0.1", d.port, "GET", "/api/admin/studies", {{"Authorization", "Bearer wrong"}}).status, 401);
  EXPECT_EQ(HttpCall("127.0.0.1", d.port, "GET", "/play").status, 404);
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM answers") + d.Count("SELECT COUNT(*) FROM stages"), before);
  // Another participant cannot join the victim's round without its key.
  SimParticipant other("127.0.0.1", d.port, "flow");
  other.Enter("PROLIFIC_PID=attacker&STUDY_ID=S1&SESSION_ID=b");
  ToPractice(p, d.config);
  auto ticket = json::parse(p.Post("/api/participant/round", json::object()).body);
  WsClient ws;
  ws.Connect("ws://127.0.0.1:" + std::to_string(d.port) + "/ws");
  ws.SendText(R"({"type":"hello","protocol":1,"client":"browser"})");
  ws.Read(std::chrono::seconds(2));  // welcome
  ws.SendText(json{{"type", "join"}, {"game_id", ticket["game_id"]}}.dump());
  auto reply = json::parse(*ws.Read(std::chrono::seconds(2)));
  EXPECT_EQ(reply["code"], "not_allowed");
  ws.SendText(json{{"type", "join"}, {"game_id", ticket["game_id"]}, {"key", "f00"}}.dump());
  reply = json::parse(*ws.Read(std::chrono::seconds(2)));
  EXPECT_EQ(reply["code"], "game_full");
  ws.SendText(json{{"type", "create"}, {"layout", "cramped_room"}, {"seats", {{{"kind", "me"}}, {{"kind", "agent"}, {"agent", "greedy"}}}}}.dump());
  reply = json::parse(*ws.Read(std::chrono::seconds(2)));
  EXPECT_EQ(reply["code"], "not_allowed");
  // Withdrawal with deletion leaves only an audit line.
  ASSERT_EQ(p.Post("/api/participant/withdraw", {{"delete_data", true}}).status, 200);
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM answers a JOIN participants p ON a.participant_id = p.id WHERE p.status = 'withdrawn'"), 0);
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM audit"), 1);
  EXPECT_EQ(p.Get()["stage"], "ended");
  EXPECT_EQ(p.Enter("PROLIFIC_PID=victim&STUDY_ID=S1&SESSION_ID=c").status, 200);  // "study ended" page
}

TEST(StudyFlow, ALinkWithoutProlificIdsGetsAGeneratedIdAndTheConditionIsNeverRedrawn) {
  // A study not run on Prolific (no prolific.study_id): the bare link is the way in.
  Deployment d("redraw", 5, "greedy", EmbeddedAgentFactory(), {}, "");
  SimParticipant p("127.0.0.1", d.port, "flow");
  ASSERT_EQ(p.Enter().status, 303);  // no Prolific parameters: a generated pseudonymous id
  ToPractice(p, d.config);
  p.PlayRound(Wander);
  ASSERT_EQ(p.Get()["stage"], "round");
  auto plan = [&] {
    return d.store->Read([&](store::Db& db) {
      store::Stmt q(db, "SELECT plan FROM participants");
      q.Step();
      return q.Text(0);
    });
  };
  const std::string first = plan();
  ASSERT_FALSE(first.empty());
  // Entering again, reloading, asking for the round again: the same plan, the same round.
  p.Enter();
  p.Get();
  ASSERT_EQ(p.Post("/api/participant/round", json::object()).status, 200);
  ASSERT_EQ(p.Post("/api/participant/round", json::object()).status, 200);  // same game, same key
  EXPECT_EQ(plan(), first);
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM trials WHERE kind = 'main'"), 1);
}

TEST(StudyFlow, ParallelAnswersCannotMultiplyQuizAttempts) {
  Deployment d("parallel");
  SimParticipant p("127.0.0.1", d.port, "flow");
  p.Enter("PROLIFIC_PID=par&STUDY_ID=S1&SESSION_ID=a");
  json s = p.Get();
  while (s["stage"] != "quiz") {
    if (s["stage"] == "consent") p.Post("/api/participant/consent", {{"agree", true}});
    else p.AnswerPage(d.config, s);
    s = p.Get();
  }
  // Eight wrong answers at once: one attempt counts, the others find the page changed.
  std::vector<std::thread> threads;
  std::atomic<int> ok{0}, conflict{0};
  for (int i = 0; i < 8; ++i)
    threads.emplace_back([&] {
      const int status = p.Post("/api/participant/answers", {{"page", "quiz"}, {"answers", {{"q1", "a"}}}}).status;
      (status == 200 ? ok : conflict)++;
    });
  for (auto& t : threads) t.join();
  // Requests read together conflict; one that arrives after an attempt was counted is a real
  // second attempt. Either way every counted attempt had its own reply, and never more than the
  // two the study allows.
  EXPECT_EQ(ok.load() + conflict.load(), 8);
  EXPECT_GE(ok.load(), 1);
  EXPECT_LE(ok.load(), 2);
  EXPECT_EQ(d.Count("SELECT quiz_attempts FROM participants"), ok.load());
  s = p.Get();
  if (ok.load() == 1) {
    EXPECT_EQ(s["stage"], "quiz");  // a second attempt is still open
    EXPECT_EQ(s["quiz_attempt"], 2);
  } else {
    EXPECT_EQ(s["stage"], "ended");
    EXPECT_EQ(s["outcome"], "failed_quiz");
  }
}

// Issue 28 item 4: a partner played by a DDS worker ("dds:<name>") starts its rounds; its name
// never reaches the checkpoint lookup of the trial's record (which failed every round with 500
// "checkpoint 'dds:fcp:…' not found"). The factory stands in for the DDS one (`goat serve
// --dds-domain`): a worker, here the embedded greedy agent, answers every `dds:` name.
TEST(StudyFlow, RoundsWithARemotePartnerStart) {
  AgentFactory embedded = EmbeddedAgentFactory();
  AgentFactory remote = [embedded](const std::string& name, uint64_t seed) {
    return embedded(name.rfind("dds:", 0) == 0 ? "greedy" : name, seed);
  };
  Deployment d("remote", 5, "dds:fcp:cramped_room:seed1", remote);
  ASSERT_TRUE(ValidateStudy(d.config, std::string(GOAT_SOURCE_DIR) + "/web_static/instructions").empty());
  SimParticipant p("127.0.0.1", d.port, "flow");
  p.Enter("PROLIFIC_PID=rm&STUDY_ID=S1&SESSION_ID=a");
  json s = p.Get();
  int rounds = 0;
  while (s["stage"] != "done" && s["stage"] != "ended" && rounds < 4) {
    if (s["stage"] == "consent") {
      p.Post("/api/participant/consent", {{"agree", true}});
    } else if (s["stage"] == "practice" || s["stage"] == "round") {
      const auto r = p.PlayRound(Wander);
      EXPECT_EQ(r.end_reason, "horizon") << "round " << rounds << " did not start or end";
      ++rounds;
    } else {
      p.AnswerPage(d.config, s);
    }
    s = p.Get();
  }
  EXPECT_EQ(rounds, 3);  // the practice and both main rounds
  d.store->Flush();
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM trials WHERE status = 'complete' AND agent = 'dds:fcp:cramped_room:seed1'"), 1);
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM trials WHERE json_extract(meta, '$.remote') = 1"), 1);
}

// Issue 28 item 7: someone else's PROLIFIC_PID from another browser, without the victim's study and
// session ids, takes nothing over (and so cannot withdraw the victim), and the page is the same
// whether the id took part or how far it got.
TEST(StudyFlow, AnotherBrowserNeedsTheWholeProlificTripleToTakeOver) {
  Deployment d("takeover");
  SimParticipant victim("127.0.0.1", d.port, "flow");
  ASSERT_EQ(victim.Enter("PROLIFIC_PID=vic&STUDY_ID=S1&SESSION_ID=s1").status, 303);
  ASSERT_EQ(victim.Post("/api/participant/consent", {{"agree", true}}).status, 200);
  for (const std::string link : {"PROLIFIC_PID=vic&STUDY_ID=S1&SESSION_ID=s2", "PROLIFIC_PID=vic&STUDY_ID=S1",
                                 "PROLIFIC_PID=vic"}) {
    SimParticipant attacker("127.0.0.1", d.port, "flow");
    const auto r = attacker.Enter(link);
    // 409 "link in use"; without STUDY_ID the link is not this study's at all (400).
    EXPECT_EQ(r.status, link.find("STUDY_ID") == std::string::npos ? 400 : 409) << link;
    EXPECT_EQ(attacker.GetRaw("/api/participant").status, 401) << link;  // no session
  }
  EXPECT_EQ(victim.Get()["stage"], "background");  // untouched, still signed in
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM participants"), 1);
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM events WHERE kind = 'reentry'"), 0);
  // The same submission in a new browser continues where the participant was.
  SimParticipant again("127.0.0.1", d.port, "flow");
  ASSERT_EQ(again.Enter("PROLIFIC_PID=vic&STUDY_ID=S1&SESSION_ID=s1").status, 303);
  EXPECT_EQ(again.Get()["stage"], "background");
}

// Issue 28 item 2: with prolific.study_id set, a link without all three Prolific parameters lets
// no new participant in; a participant turned away because the study is full gets a code.
TEST(StudyFlow, AProlificStudyNeedsItsParametersAndTheTurnedAwayGetACode) {
  Deployment d("prolific");
  for (const std::string link : {"", "PROLIFIC_PID=x1", "PROLIFIC_PID=x1&STUDY_ID=S1", "STUDY_ID=S1&SESSION_ID=s"}) {
    SimParticipant p("127.0.0.1", d.port, "flow");
    EXPECT_EQ(p.Enter(link).status, 400) << link;
  }
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM participants"), 0);
  StudyConfig c = d.config;
  EXPECT_TRUE(ValidateStudy(c, std::string(GOAT_SOURCE_DIR) + "/web_static/instructions").empty());
  c.prolific.codes.erase("technical_problem");
  EXPECT_FALSE(ValidateStudy(c, std::string(GOAT_SOURCE_DIR) + "/web_static/instructions").empty());  // no full code
  c.prolific.codes["full"] = "CODE-FULL";
  EXPECT_TRUE(ValidateStudy(c, std::string(GOAT_SOURCE_DIR) + "/web_static/instructions").empty());
}

// Issue 28 item 8: new participants are limited per address (a burst, then a refill rate);
// returning participants are not new and pass.
TEST(StudyFlow, SignUpsAreLimitedPerAddress) {
  ServiceOptions o;
  o.signup_burst = 3;
  o.signups_per_minute = 1;
  Deployment d("signups", 5, "greedy", EmbeddedAgentFactory(), o);
  std::vector<std::unique_ptr<SimParticipant>> people;
  for (int i = 0; i < 3; ++i) {
    people.push_back(std::make_unique<SimParticipant>("127.0.0.1", d.port, "flow"));
    EXPECT_EQ(people.back()->Enter("PROLIFIC_PID=su" + std::to_string(i) + "&STUDY_ID=S1&SESSION_ID=s").status, 303);
  }
  SimParticipant late("127.0.0.1", d.port, "flow");
  EXPECT_EQ(late.Enter("PROLIFIC_PID=su9&STUDY_ID=S1&SESSION_ID=s").status, 429);
  EXPECT_EQ(people[0]->Enter().status, 303);  // a returning participant (the cookie)
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM participants"), 3);
}

// Issue 28 item 6: a lock held on the database by another process stalls only the study's own
// requests (on the service's workers), never the I/O threads: /healthz answers at once while two
// sign-ups wait, and both complete once the lock goes.
TEST(StudyFlow, ALockHeldElsewhereFreezesNeitherHealthNorTheIoThreads) {
  Deployment d("locked");
  store::Db other(d.dir + "/goat.db");
  other.Exec("BEGIN EXCLUSIVE");
  std::vector<std::thread> waiting;
  std::atomic<int> entered{0};
  for (int i = 0; i < 2; ++i)
    waiting.emplace_back([&, i] {
      SimParticipant p("127.0.0.1", d.port, "flow");
      if (p.Enter("PROLIFIC_PID=lk" + std::to_string(i) + "&STUDY_ID=S1&SESSION_ID=s").status == 303) ++entered;
    });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // both sign-ups are waiting now
  for (int k = 0; k < 5; ++k) {
    const auto t0 = std::chrono::steady_clock::now();
    EXPECT_EQ(HttpCall("127.0.0.1", d.port, "GET", "/healthz").status, 200);
    EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 0.5);
  }
  EXPECT_EQ(entered.load(), 0);
  other.Exec("COMMIT");
  for (auto& t : waiting) t.join();
  EXPECT_EQ(entered.load(), 2);
}

// Issue 28 item 1: rounds asked for and never joined count against their address's cap and free
// their place after round_join_timeout_s, costing the participant no attempt.
TEST(StudyFlow, UnjoinedRoundsCountAgainstTheirAddressAndExpireQuickly) {
  ServiceOptions o;
  o.rounds_per_address = 2;
  o.round_join_timeout_s = 2;
  Deployment d("unjoined", 5, "greedy", EmbeddedAgentFactory(), o);
  std::vector<std::unique_ptr<SimParticipant>> people;
  for (int i = 0; i < 3; ++i) {
    people.push_back(std::make_unique<SimParticipant>("127.0.0.1", d.port, "flow"));
    SimParticipant& p = *people.back();
    p.Enter("PROLIFIC_PID=uj" + std::to_string(i) + "&STUDY_ID=S1&SESSION_ID=s");
    ToPractice(p, d.config);
  }
  EXPECT_EQ(people[0]->Post("/api/participant/round", json::object()).status, 200);
  EXPECT_EQ(people[1]->Post("/api/participant/round", json::object()).status, 200);
  const auto full = people[2]->Post("/api/participant/round", json::object());
  EXPECT_EQ(full.status, 503);
  EXPECT_NE(full.body.find("capacity"), std::string::npos);
  std::this_thread::sleep_for(std::chrono::milliseconds(3000));  // both unjoined rounds expire
  EXPECT_EQ(people[2]->Post("/api/participant/round", json::object()).status, 200);
  const json again = people[0]->Get();
  EXPECT_EQ(again["stage"], "practice");
  EXPECT_EQ(again["attempt"], 1);  // no attempt lost
  const auto r = people[0]->PlayRound(Wander);
  EXPECT_EQ(r.end_reason, "horizon");
  d.store->Flush();
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM trials WHERE end_reason = 'expired' AND steps = 0"), 2);
}

TEST(StudyFlow, ADroppedConnectionPausesAndAReloadResumesTheRound) {
  Deployment d("resume", 10);
  SimParticipant p("127.0.0.1", d.port, "flow");
  p.Enter("PROLIFIC_PID=pr&STUDY_ID=S1&SESSION_ID=a");
  ToPractice(p, d.config);
  auto first = p.PlayRound(Wander, 4);
  ASSERT_TRUE(first.dropped);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  // The reload: the same link (the same Prolific submission) in a new browser: a new token for the
  // same Prolific id.
  SimParticipant again("127.0.0.1", d.port, "flow");
  ASSERT_EQ(again.Enter("PROLIFIC_PID=pr&STUDY_ID=S1&SESSION_ID=a").status, 303);
  EXPECT_EQ(again.Get()["stage"], "practice");
  EXPECT_EQ(p.GetRaw("/api/participant").status, 401);  // the old browser's token is gone
  auto rest = again.PlayRound(Wander);
  EXPECT_EQ(rest.end_reason, "horizon");
  EXPECT_EQ(rest.last_timestep, 10);
  d.store->Flush();
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM trials WHERE kind = 'practice' AND status = 'complete' AND steps = 10"), 1);
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM events WHERE kind = 'pause'"), 1);
  EXPECT_EQ(d.Count("SELECT COUNT(*) FROM events WHERE kind = 'resume'"), 1);
  EXPECT_EQ(again.Get()["stage"], "round");
}

// The server runs in a child process; the participant plays; the child is killed with SIGKILL
// after a random number of states; a new server on the same database marks the trial
// interrupted, keeps every step up to the one before the last state the participant saw, and
// the participant restarts the round as attempt 2. Five times, at different moments.
TEST(StudyFlow, KillNineDuringARoundLosesNoStepAndTheRoundRestarts) {
  const std::string dir = TempDir("kill");
  const std::string db = dir + "/goat.db";
  auto spawn = [&]() {
    int fds[2];
    EXPECT_EQ(pipe(fds), 0);
    const pid_t pid = fork();
    if (pid == 0) {
      close(fds[0]);
      log::Configure("off", "text");
      StudyConfig cfg = ParseStudyConfig(StudyJson(), "flow.json");
      cfg.round_steps = 400;
      cfg.practice->steps = 400;
      ServerConfig c;
      c.port = 0;
      c.free_play = false;
      c.bots = false;
      c.replays_dir = dir + "/replays";
      store::Store st(db);
      Server server(c);
      StudyService svc({cfg}, st, server.lobby());
      svc.Recover();
      svc.AddRoutes(server.routes());
      const int port = server.Start();
      if (write(fds[1], &port, sizeof port) != sizeof port) _exit(3);
      close(fds[1]);
      server.Wait(false);
      _exit(0);
    }
    close(fds[1]);
    int port = 0;
    EXPECT_EQ(read(fds[0], &port, sizeof port), static_cast<ssize_t>(sizeof port));
    close(fds[0]);
    return std::make_pair(pid, port);
  };
  StudyConfig cfg = ParseStudyConfig(StudyJson(), "flow.json");
  std::string cookie, csrf;
  std::srand(3);
  for (int round = 0; round < 5; ++round) {
    auto [pid, port] = spawn();
    SimParticipant p("127.0.0.1", port, "flow");
    if (cookie.empty()) {
      p.Enter("PROLIFIC_PID=kk&STUDY_ID=S1&SESSION_ID=a");
      cookie = p.cookie();
      csrf = p.csrf();
    } else {
      p.set_cookie(cookie);
      p.Enter();
    }
    json s = p.Get();
    while (s["stage"] != "practice" && s["stage"] != "round") {
      if (s["stage"] == "consent") p.Post("/api/participant/consent", {{"agree", true}});
      else p.AnswerPage(cfg, s);
      s = p.Get();
    }
    const int states = 5 + std::rand() % 40;
    auto played = p.PlayRound(
        [&](const json&, int) {
          return 4;
        },
        states);
    kill(pid, SIGKILL);
    int status = 0;
    waitpid(pid, &status, 0);
    // A fresh server on the same database: the trial is interrupted, its steps are there.
    store::Store st(db);
    ServerConfig lc;
    lc.replays_dir = dir + "/replays";
    Lobby lobby(lc, [](std::function<void()>) { return nullptr; }, [] { return TimePoint{}; }, nullptr);
    StudyService svc({cfg}, st, lobby);
    svc.Recover();
    auto last = st.Read([&](store::Db& dbh) {
      store::Stmt q(dbh, "SELECT status, steps, (SELECT COUNT(*) FROM steps WHERE trial_id = t.id) FROM trials t ORDER BY started_at DESC LIMIT 1");
      q.Step();
      return std::make_tuple(q.Text(0), q.Int(1), q.Int(2));
    });
    EXPECT_EQ(std::get<0>(last), "interrupted") << "kill " << round;
    // The participant saw the state after step (last_timestep − 1), and a state goes out only once
    // its step is durable (issue 28 item 9): every step up to that one is recorded.
    EXPECT_GE(std::get<2>(last), played.last_timestep) << "kill " << round << " after " << states << " states";
    EXPECT_EQ(std::get<1>(last), std::get<2>(last));
  }
}

}  // namespace
}  // namespace goat::server::study
