#include "server/study/service.h"

#include <chrono>
#include <thread>

#include "game/check.h"
#include "game/rng.h"
#include "server/core/limits.h"
#include "server/core/log.h"
#include "server/study/assignment.h"

namespace goat::server::study {

using nlohmann::json;
using store::Db;
using store::Stmt;

namespace {

constexpr const char* kCookie = "goat_p";
constexpr const char* kCsrfCookie = "goat_csrf";

int64_t NowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

bool ValidParam(const std::string& s) {
  if (s.empty() || s.size() > 64) return false;
  for (char c : s)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-')) return false;
  return true;
}

std::string Escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '&': out += "&amp;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&#39;"; break;
      default: out += c;
    }
  }
  return out;
}

// A plain page for entry problems (no data, nothing about conditions).
HttpResponse Page(int status, const std::string& title, const std::string& text) {
  HttpResponse r;
  r.status = status;
  r.content_type = "text/html; charset=utf-8";
  r.body = "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>" + Escape(title) +
           "</title><meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
           "<link rel=\"stylesheet\" href=\"/static/style.css\"></head><body><main class=\"study\"><h1>" +
           Escape(title) + "</h1><p>" + Escape(text) + "</p></main></body></html>\n";
  return r;
}

HttpResponse JsonError(int status, const std::string& message) {
  return HttpResponse::Json(status, json{{"error", message}}.dump());
}

std::string Utf8Chars(const std::string& s, size_t* n) {
  *n = 0;
  for (unsigned char c : s)
    if ((c & 0xC0) != 0x80) ++*n;
  return s;
}

json QuestionsJson(const std::vector<Question>& qs) {
  json out = json::array();
  static const char* kTypes[] = {"choice", "likert", "number", "text"};
  for (const auto& q : qs) {
    json j = {{"id", q.id}, {"type", kTypes[static_cast<int>(q.type)]}, {"text", q.text}, {"required", q.required}};
    if (!q.choices.empty()) j["choices"] = q.choices;
    if (q.type == Question::Type::kNumber) {
      j["min"] = q.min;
      j["max"] = q.max;
    }
    if (q.type == Question::Type::kText) j["max_chars"] = q.max_chars;
    out.push_back(std::move(j));
  }
  return out;
}

// Checks a page's answers strictly against its questions; "" if valid, else the problem.
std::string CheckAnswers(const std::vector<Question>& qs, const json& answers, std::map<std::string, std::string>* out) {
  if (!answers.is_object()) return "field 'answers': must be an object";
  for (const auto& [id, v] : answers.items()) {
    const Question* q = nullptr;
    for (const auto& x : qs)
      if (x.id == id) q = &x;
    if (!q) return "field 'answers." + id.substr(0, 64) + "': no such question";
    switch (q->type) {
      case Question::Type::kChoice:
      case Question::Type::kLikert:
        if (!v.is_string() || std::find(q->choices.begin(), q->choices.end(), v.get<std::string>()) == q->choices.end())
          return "field 'answers." + id + "': must be one of the question's choices";
        (*out)[id] = v.get<std::string>();
        break;
      case Question::Type::kNumber:
        if (!v.is_number() || v.get<double>() < q->min || v.get<double>() > q->max)
          return "field 'answers." + id + "': must be a number from " + std::to_string(q->min) + " to " +
                 std::to_string(q->max);
        (*out)[id] = v.dump();
        break;
      case Question::Type::kText: {
        if (!v.is_string()) return "field 'answers." + id + "': must be a string";
        size_t n = 0;
        Utf8Chars(v.get<std::string>(), &n);
        if (n > static_cast<size_t>(q->max_chars))
          return "field 'answers." + id + "': at most " + std::to_string(q->max_chars) + " characters";
        (*out)[id] = v.get<std::string>();
        break;
      }
    }
  }
  for (const auto& q : qs)
    if (q.required && (!out->count(q.id) || (*out)[q.id].empty())) return "field 'answers." + q.id + "': required";
  return "";
}

// The participant's deterministic game seed for a round attempt.
uint64_t GameSeed(const StudyConfig& c, const std::string& participant, int round, int attempt) {
  uint64_t h = 1469598103934665603ull ^ c.seed_base;
  for (unsigned char ch : participant) h = (h ^ ch) * 1099511628211ull;
  return Rng(h).Fork(static_cast<uint64_t>(round) * 16 + static_cast<uint64_t>(attempt)).Next() >> 11;
}

}  // namespace

struct StudyService::Row {
  std::string id, study_id, token, csrf, status, outcome, stage, plan, completion_code, consented_at;
  int round = 0, attempt = 1, quiz_attempts = 0;
  bool is_test = false;
  int64_t last_activity_ms = 0;
};

namespace {

constexpr const char* kRowColumns =
    "id, study_id, token, csrf, status, COALESCE(outcome, ''), stage, COALESCE(plan, ''), "
    "COALESCE(completion_code, ''), COALESCE(consented_at, ''), round, attempt, quiz_attempts, is_test, "
    "last_activity_ms";

template <class R>
R ReadRow(const Stmt& s) {
  R r;
  r.id = s.Text(0);
  r.study_id = s.Text(1);
  r.token = s.Text(2);
  r.csrf = s.Text(3);
  r.status = s.Text(4);
  r.outcome = s.Text(5);
  r.stage = s.Text(6);
  r.plan = s.Text(7);
  r.completion_code = s.Text(8);
  r.consented_at = s.Text(9);
  r.round = static_cast<int>(s.Int(10));
  r.attempt = static_cast<int>(s.Int(11));
  r.quiz_attempts = static_cast<int>(s.Int(12));
  r.is_test = s.Int(13) != 0;
  r.last_activity_ms = s.Int(14);
  return r;
}

void EndParticipant(Db& db, const std::string& id, const std::string& status, const std::string& outcome,
                    const std::string& code) {
  Stmt u(db,
         "UPDATE participants SET status = ?, outcome = ?, stage = ?, completion_code = NULLIF(?, ''), "
         "ended_at = ?, last_activity_ms = ? WHERE id = ?");
  u.Bind(1, status).Bind(2, outcome).Bind(3, status == "completed" ? "done" : "ended").Bind(4, code)
      .Bind(5, store::IsoNow()).Bind(6, NowMs()).Bind(7, id).Run();
  Stmt h(db, "INSERT INTO stages(participant_id, stage, round, at) VALUES(?, ?, 0, ?)");
  h.Bind(1, id).Bind(2, status == "completed" ? "done" : "ended:" + outcome).Bind(3, store::IsoNow()).Run();
}

std::string CodeFor(const StudyConfig& c, const std::string& outcome) {
  auto it = c.prolific.codes.find(outcome);
  return it == c.prolific.codes.end() ? "" : it->second;
}

}  // namespace

StudyService::StudyService(std::vector<StudyConfig> studies, store::Store& store, Lobby& lobby, ServiceOptions options)
    : studies_(std::move(studies)), store_(store), lobby_(lobby), options_(std::move(options)) {
  for (size_t i = 0; i < studies_.size(); ++i)
    for (size_t j = 0; j < i; ++j)
      if (studies_[i].id == studies_[j].id) throw InputError("two studies have the id '" + studies_[i].id + "'");
}

StudyService::~StudyService() = default;

const StudyConfig* StudyService::Study(const std::string& id) const {
  for (const auto& s : studies_)
    if (s.id == id) return &s;
  return nullptr;
}

bool StudyService::StillAt(Db& db, const Row& p) {
  Stmt q(db, "SELECT status = 'active' AND stage = ? AND round = ? AND attempt = ? AND quiz_attempts = ? FROM participants WHERE id = ?");
  q.Bind(1, p.stage).Bind(2, p.round).Bind(3, p.attempt).Bind(4, p.quiz_attempts).Bind(5, p.id);
  return q.Step() && q.Int(0) != 0;
}

void StudyService::SetStage(Db& db, const std::string& participant, const std::string& stage, int round, int attempt) {
  Stmt u(db, "UPDATE participants SET stage = ?, round = ?, attempt = ?, last_activity_ms = ? WHERE id = ?");
  u.Bind(1, stage).Bind(2, round).Bind(3, attempt).Bind(4, NowMs()).Bind(5, participant).Run();
  Stmt h(db, "INSERT INTO stages(participant_id, stage, round, at) VALUES(?, ?, ?, ?)");
  h.Bind(1, participant).Bind(2, stage).Bind(3, round).Bind(4, store::IsoNow()).Run();
}

std::pair<std::string, int> StudyService::Next(const StudyConfig& c, const std::string& stage, int round) {
  const int n = c.main_rounds();
  auto after_practice = [&]() -> std::pair<std::string, int> { return {"round", 1}; };
  auto after_quiz = [&]() -> std::pair<std::string, int> {
    if (c.practice) return {"practice", 0};
    return after_practice();
  };
  auto after_instructions = [&]() -> std::pair<std::string, int> {
    if (!c.quiz.empty()) return {"quiz", 0};
    return after_quiz();
  };
  auto after_rounds = [&]() -> std::pair<std::string, int> {
    if (!c.final_questions.empty()) return {"final", 0};
    return {"done", 0};
  };
  if (stage == "consent") {
    if (!c.background_questions.empty()) return {"background", 0};
    return {"instructions", 0};
  }
  if (stage == "background") return {"instructions", 0};
  if (stage == "instructions") return after_instructions();
  if (stage == "quiz") return after_quiz();
  if (stage == "practice") return after_practice();
  if (stage == "round") {
    if (!c.post_round_questions.empty()) return {"post_round", round};
    return round < n ? std::pair<std::string, int>{"round", round + 1} : after_rounds();
  }
  if (stage == "post_round") return round < n ? std::pair<std::string, int>{"round", round + 1} : after_rounds();
  return {"done", 0};
}

bool StudyService::EnsurePlan(Db& db, const StudyConfig& c, const std::string& participant) {
  {
    Stmt q(db, "SELECT plan IS NOT NULL FROM participants WHERE id = ?");
    q.Bind(1, participant);
    if (q.Step() && q.Int(0)) return true;
  }
  // Balance over completed and recently active participants (not tests); read and stored in
  // this one transaction, so two arrivals never take the same last slot.
  BalanceCounts counts;
  Stmt q(db,
         "SELECT plan FROM participants WHERE study_id = ? AND plan IS NOT NULL AND is_test = 0 AND "
         "exclusion IS NULL AND (status = 'completed' OR (status = 'active' AND last_activity_ms >= ?))");
  q.Bind(1, c.id).Bind(2, NowMs() - options_.active_window_ms);
  while (q.Step()) counts.Add(Plan::FromJson(json::parse(q.Text(0))));
  auto plan = Assign(c, counts, participant);
  if (!plan) return false;
  Stmt u(db, "UPDATE participants SET plan = ? WHERE id = ?");
  u.Bind(1, plan->ToJson().dump()).Bind(2, participant).Run();
  return true;
}

void StudyService::Advance(Db& db, const StudyConfig& c, const std::string& participant, const std::string& stage,
                           int round) {
  auto [next, next_round] = Next(c, stage, round);
  // The assignment is made when the participant first reaches the main rounds.
  if (next == "round" && next_round == 1 && !EnsurePlan(db, c, participant)) {
    EndParticipant(db, participant, "ended", "full", CodeFor(c, "technical_problem"));
    return;
  }
  if (next == "done") {
    EndParticipant(db, participant, "completed", "complete", CodeFor(c, "complete"));
    return;
  }
  SetStage(db, participant, next, next_round, 1);
}

void StudyService::Interrupted(Db& db, const StudyConfig& c, const std::string& participant, int round, int attempt) {
  const std::string stage = round == 0 ? "practice" : "round";
  if (c.on_interrupt == "end_study" && round > 0) {
    EndParticipant(db, participant, "ended", "technical_problem", CodeFor(c, "technical_problem"));
    return;
  }
  if (c.on_interrupt == "restart_round" && attempt < 2) {
    SetStage(db, participant, stage, round, attempt + 1);
    return;
  }
  // skip (or a second interruption): the round is missing; the participant leaves the paired
  // analysis.
  if (round > 0) {
    Stmt x(db, "UPDATE participants SET exclusion = COALESCE(exclusion || '; ', '') || ? WHERE id = ?");
    x.Bind(1, "round " + std::to_string(round) + " missing (interrupted)").Bind(2, participant).Run();
  }
  Advance(db, c, participant, stage, round);
}

void StudyService::FinishTrial(Db& db, const StudyConfig& c, const std::string& participant, const std::string& trial,
                               const std::string& kind, int round, int attempt, const std::string& reason, int steps,
                               double score) {
  const bool complete = reason == "horizon";
  {
    Stmt u(db, "UPDATE trials SET status = ?, ended_at = ?, end_reason = ?, steps = ?, score = ? WHERE id = ?");
    u.Bind(1, complete ? "complete" : "interrupted").Bind(2, store::IsoNow()).Bind(3, reason).Bind(4, steps)
        .Bind(5, score).Bind(6, trial).Run();
  }
  // Only if the participant is still at this round's attempt (not withdrawn meanwhile).
  Stmt q(db, "SELECT status, stage, round, attempt FROM participants WHERE id = ?");
  q.Bind(1, participant);
  if (!q.Step()) return;
  const std::string stage = kind == "practice" ? "practice" : "round";
  if (q.Text(0) != "active" || q.Text(1) != stage || q.Int(2) != round || q.Int(3) != attempt) return;
  if (!complete) {
    Interrupted(db, c, participant, round, attempt);
    return;
  }
  if (kind == "practice") {
    if (c.practice->repeat_if_no_soup && score <= 0 && attempt == 1) {
      SetStage(db, participant, "practice", 0, 2);
      return;
    }
  }
  Advance(db, c, participant, stage, round);
}

void StudyService::Recover() {
  store_.WriteSync([this](Db& db) {
    std::vector<std::tuple<std::string, std::string, std::string, int, int, std::string>> running;
    {
      Stmt q(db, "SELECT id, study_id, participant_id, round, attempt, kind FROM trials WHERE status = 'running'");
      while (q.Step())
        running.emplace_back(q.Text(0), q.Text(1), q.Text(2), static_cast<int>(q.Int(3)), static_cast<int>(q.Int(4)),
                             q.Text(5));
    }
    for (const auto& [trial, study, participant, round, attempt, kind] : running) {
      const StudyConfig* c = Study(study);
      if (!c) {
        Stmt u(db, "UPDATE trials SET status = 'interrupted', end_reason = 'server_restart' WHERE id = ?");
        u.Bind(1, trial).Run();
        continue;
      }
      FinishTrial(db, *c, participant, trial, kind, round, attempt, "server_restart", 0, 0);
      Stmt u(db, "UPDATE trials SET steps = (SELECT COUNT(*) FROM steps WHERE trial_id = ?) WHERE id = ?");
      u.Bind(1, trial).Bind(2, trial).Run();
    }
    if (!running.empty()) log::Warn("study_trials_interrupted", {{"trials", running.size()}, {"why", "server restart"}});
  });
}

bool StudyService::OriginOk(const HttpRequest& req) const {
  const std::string origin = req.header("origin");
  if (origin.empty()) return true;  // same-origin fetches from older browsers may omit it
  if (!options_.allowed_origins.empty())
    return std::find(options_.allowed_origins.begin(), options_.allowed_origins.end(), origin) !=
           options_.allowed_origins.end();
  const std::string host = req.header("host");
  return !host.empty() && (origin == "http://" + host || origin == "https://" + host);
}

std::optional<StudyService::Row> StudyService::Authenticate(const HttpRequest& req, HttpResponse* error,
                                                            bool state_changing) {
  const std::string token = CookieValue(req.header("cookie"), kCookie);
  if (token.size() != 32) {
    *error = JsonError(401, "no participant: open the study link again");
    return std::nullopt;
  }
  auto row = store_.Read([&](Db& db) -> std::optional<Row> {
    Stmt q(db, std::string("SELECT ") + kRowColumns + " FROM participants WHERE token = ?");
    q.Bind(1, token);
    if (!q.Step()) return std::nullopt;
    return ReadRow<Row>(q);
  });
  if (!row || !ConstantTimeEqual(row->token, token)) {
    *error = JsonError(401, "no participant: open the study link again");
    return std::nullopt;
  }
  if (state_changing) {
    const std::string header = req.header("x-csrf-token"), cookie = CookieValue(req.header("cookie"), kCsrfCookie);
    if (!ConstantTimeEqual(header, row->csrf) || !ConstantTimeEqual(cookie, row->csrf) || !OriginOk(req)) {
      *error = JsonError(403, "this request did not come from the study page");
      return std::nullopt;
    }
  }
  return row;
}

HttpResponse StudyService::Enter(const HttpRequest& req) {
  const StudyConfig* c = Study(req.params.at("id"));
  if (!c) return Page(404, "Study not found", "There is no study at this address. Please check the link.");
  auto q = ParseQuery(req.query);
  if (!q) return Page(400, "Invalid link", "This study link is malformed. Please use the link from Prolific.");
  for (const auto& [k, v] : *q) {
    if (k != "PROLIFIC_PID" && k != "STUDY_ID" && k != "SESSION_ID")
      return Page(400, "Invalid link", "This study link has an unexpected parameter.");
    if (!ValidParam(v)) return Page(400, "Invalid link", "This study link has an invalid " + k + ".");
  }
  const std::string pid = q->count("PROLIFIC_PID") ? q->at("PROLIFIC_PID") : "";
  const std::string study_id = q->count("STUDY_ID") ? q->at("STUDY_ID") : "";
  const std::string session = q->count("SESSION_ID") ? q->at("SESSION_ID") : "";
  if (!c->prolific.study_id.empty() && !pid.empty() && study_id != c->prolific.study_id)
    return Page(400, "Invalid link", "This link does not belong to this study.");

  const std::string cookie = CookieValue(req.header("cookie"), kCookie);
  // An existing participant: this browser's cookie, else the same Prolific id (a new token).
  struct Found {
    std::optional<Row> row;
    bool by_pid = false;
  };
  Found found = store_.Read([&](Db& db) {
    Found f;
    if (cookie.size() == 32) {
      Stmt s(db, std::string("SELECT ") + kRowColumns + " FROM participants WHERE token = ? AND study_id = ?");
      s.Bind(1, cookie).Bind(2, c->id);
      if (s.Step()) f.row = ReadRow<Row>(s);
    }
    if (!f.row && !pid.empty()) {
      Stmt s(db, std::string("SELECT ") + kRowColumns +
                     " FROM participants WHERE id = (SELECT participant_id FROM prolific WHERE study_id = ? AND "
                     "prolific_pid = ?)");
      s.Bind(1, c->id).Bind(2, pid);
      if (s.Step()) {
        f.row = ReadRow<Row>(s);
        f.by_pid = true;
      }
    }
    return f;
  });
  std::string token, csrf;
  if (found.row) {
    const Row& r = *found.row;
    if (r.status == "completed")
      return Page(200, "Already taken part", "You have already completed this study. Thank you!");
    if (r.status != "active")
      return Page(200, "Study ended",
                  "Your participation in this study has ended. If you came from Prolific, please return your submission.");
    token = found.by_pid ? RandomHex128() : r.token;  // a new browser gets a new token
    csrf = r.csrf;
    store_.WriteSync([&](Db& db) {
      if (found.by_pid) {
        Stmt u(db, "UPDATE participants SET token = ? WHERE id = ?");
        u.Bind(1, token).Bind(2, r.id).Run();
      }
      if (!session.empty()) {
        Stmt u(db,
               "UPDATE prolific SET session_ids = session_ids || ',' || ? WHERE participant_id = ? AND "
               "instr(',' || session_ids || ',', ',' || ? || ',') = 0");
        u.Bind(1, session).Bind(2, r.id).Bind(3, session).Run();
      }
      Stmt e(db, "INSERT INTO events(participant_id, kind, detail, at) VALUES(?, 'reentry', ?, ?)");
      e.Bind(1, r.id).Bind(2, json{{"by", found.by_pid ? "prolific_pid" : "cookie"}}.dump()).Bind(3, store::IsoNow()).Run();
    });
  } else {
    token = RandomHex128();
    csrf = RandomHex128();
    const std::string id = "p" + RandomHex128().substr(0, 24);
    store_.WriteSync([&](Db& db) {
      Stmt p(db,
             "INSERT INTO participants(id, study_id, token, csrf, status, stage, created_at, last_activity_ms, client) "
             "VALUES(?, ?, ?, ?, 'active', 'consent', ?, ?, ?)");
      p.Bind(1, id).Bind(2, c->id).Bind(3, token).Bind(4, csrf).Bind(5, store::IsoNow()).Bind(6, NowMs())
          .Bind(7, json{{"user_agent", req.header("user-agent").substr(0, 300)}}.dump()).Run();
      if (!pid.empty()) {
        Stmt r(db,
               "INSERT INTO prolific(participant_id, study_id, prolific_pid, prolific_study_id, session_ids) "
               "VALUES(?, ?, ?, ?, ?)");
        r.Bind(1, id).Bind(2, c->id).Bind(3, pid).Bind(4, study_id).Bind(5, session).Run();
      }
      Stmt h(db, "INSERT INTO stages(participant_id, stage, round, at) VALUES(?, 'consent', 0, ?)");
      h.Bind(1, id).Bind(2, store::IsoNow()).Run();
    });
    log::Info("participant_new", {{"study", c->id}, {"participant", id}});
  }
  HttpResponse r = HttpResponse::Redirect("/study/" + c->id + "/stage");
  const std::string secure = options_.secure_cookies ? "; Secure" : "";
  r.headers.emplace_back("Set-Cookie", std::string(kCookie) + "=" + token +
                                           "; Path=/; HttpOnly; SameSite=Lax; Max-Age=86400" + secure);
  r.headers.emplace_back("Set-Cookie",
                         std::string(kCsrfCookie) + "=" + csrf + "; Path=/; SameSite=Strict; Max-Age=86400" + secure);
  return r;
}

json StudyService::StageJson(const Row& p, const StudyConfig& c) {
  json j = {{"study", {{"title", c.title}, {"main_rounds", c.main_rounds()}}},
            {"stage", p.stage},
            {"round", p.round},
            {"attempt", p.attempt}};
  if (p.stage == "consent") {
    j["consent"] = c.consent;
  } else if (p.stage == "background") {
    j["questions"] = QuestionsJson(c.background_questions);
  } else if (p.stage == "instructions" || p.stage == "quiz") {
    // The quiz keeps the instructions at hand: a wrong answer shows its page again.
    json pages = json::array();
    for (const auto& page : c.instructions)
      pages.push_back({{"title", page.title}, {"text", page.text},
                       {"image", page.image.empty() ? "" : "/static/instructions/" + page.image}});
    j["pages"] = pages;
  }
  if (p.stage == "quiz") {
    j["questions"] = QuestionsJson(c.quiz);
    j["quiz_attempt"] = p.quiz_attempts + 1;
    j["quiz_attempts"] = c.quiz_attempts;
  } else if (p.stage == "post_round") {
    j["questions"] = QuestionsJson(c.post_round_questions);
  } else if (p.stage == "final") {
    j["questions"] = QuestionsJson(c.final_questions);
  } else if (p.stage == "practice" || p.stage == "round") {
    std::string layout;
    std::optional<bool> old;
    int steps = c.round_steps;
    if (p.stage == "practice") {
      layout = c.practice->layout;
      steps = c.practice->steps;
    } else {
      Plan plan = Plan::FromJson(json::parse(p.plan));
      layout = plan.rounds.at(p.round - 1).layout;
    }
    for (const auto& l : c.layouts)
      if (l.name == layout) old = l.old_dynamics;
    const bool old_dynamics = old.value_or(overcooked::Layout::Load(layout).old_dynamics());
    j["play"] = {{"kind", p.stage == "practice" ? "practice" : "main"},
                 {"number", p.round},
                 {"of", c.main_rounds()},
                 {"steps", steps},
                 {"seconds", steps * c.tick_ms / 1000.0},
                 {"layout_title", LayoutTitle(layout)},
                 {"rule", CookingRule(old_dynamics)},
                 {"repeat", p.attempt > 1}};
  } else if (p.stage == "ended") {
    j["outcome"] = p.outcome;
    static const std::map<std::string, std::string> kText = {
        {"no_consent", "You chose not to take part. Thank you for your time. Please return your submission on Prolific."},
        {"failed_quiz", "Unfortunately you cannot continue with the study. Please return your submission on Prolific."},
        {"withdrawn", "You have withdrawn from the study. Please return your submission on Prolific."},
        {"timed_out", "The time for this study has run out. Please return your submission on Prolific."},
        {"technical_problem", "We are sorry: a technical problem ended the study."},
        {"full", "We are sorry: the study is already full. Please return your submission on Prolific."}};
    auto it = kText.find(p.outcome);
    j["message"] = it != kText.end() ? it->second : "The study has ended.";
    const std::string code = CodeFor(c, p.outcome);
    if (!code.empty() && p.outcome != "withdrawn") j["code"] = code;
  }
  // The score of the round just played, for the results screen.
  auto last = store_.Read([&](Db& db) -> std::optional<std::pair<double, std::string>> {
    Stmt q(db, "SELECT score, kind FROM trials WHERE participant_id = ? AND status = 'complete' ORDER BY ended_at DESC LIMIT 1");
    q.Bind(1, p.id);
    if (!q.Step()) return std::nullopt;
    return std::make_pair(q.Real(0), q.Text(1));
  });
  if (last) j["last_score"] = {{"score", last->first}, {"soups", static_cast<int>(last->first / 20)}, {"kind", last->second}};
  return j;
}

HttpResponse StudyService::Participant(const HttpRequest& req) {
  HttpResponse error;
  auto p = Authenticate(req, &error, false);
  if (!p) return error;
  const StudyConfig* c = Study(p->study_id);
  if (!c) return JsonError(410, "this study is no longer running");
  const int64_t now = NowMs();
  if (p->status == "active") {
    const bool idle = now - p->last_activity_ms > int64_t{c->inactivity_min} * 60000 && p->stage != "round" &&
                      p->stage != "practice";
    bool late = false;
    if (!p->consented_at.empty()) {
      // consented_at is ISO; the limit is checked against the stage history's first consent.
      late = store_.Read([&](Db& db) {
        Stmt q(db, "SELECT MIN(at) FROM stages WHERE participant_id = ? AND stage != 'consent'");
        q.Bind(1, p->id);
        return q.Step() && !q.IsNull(0) && q.Text(0) < [&] {
          const auto limit = std::chrono::system_clock::now() - std::chrono::minutes(c->time_limit_min);
          const std::time_t s = std::chrono::system_clock::to_time_t(limit);
          std::tm tm{};
          gmtime_r(&s, &tm);
          char buf[40];
          std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
          return std::string(buf);
        }();
      });
    }
    if (idle || late) {
      store_.WriteSync([&](Db& db) {
        EndParticipant(db, p->id, idle ? "abandoned" : "ended", "timed_out", CodeFor(*c, "timed_out"));
      });
      p->status = "ended";
      p->stage = "ended";
      p->outcome = "timed_out";
    } else {
      store_.Write([id = p->id, now](Db& db) {
        Stmt u(db, "UPDATE participants SET last_activity_ms = ? WHERE id = ?");
        u.Bind(1, now).Bind(2, id).Run();
      });
    }
  }
  json j = StageJson(*p, *c);
  j["csrf"] = p->csrf;
  return HttpResponse::Json(200, j.dump());
}

HttpResponse StudyService::Consent(const HttpRequest& req) {
  HttpResponse error;
  auto p = Authenticate(req, &error, true);
  if (!p) return error;
  const StudyConfig* found_study = Study(p->study_id);
  if (!found_study) return JsonError(410, "this study is no longer running");
  const StudyConfig& c = *found_study;
  json body = json::parse(req.body, nullptr, false);
  if (!body.is_object() || body.size() != 1 || !body.contains("agree") || !body["agree"].is_boolean())
    return JsonError(400, "body: exactly {\"agree\": true|false}");
  if (p->status != "active" || p->stage != "consent") return JsonError(409, "not at the consent page");
  const bool agree = body["agree"].get<bool>();
  bool moved = false;
  store_.WriteSync([&](Db& db) {
    if (!StillAt(db, *p)) {
      moved = true;  // a parallel request got there first
      return;
    }
    Stmt a(db, "INSERT OR REPLACE INTO answers(participant_id, page, question_id, value, answered_at) VALUES(?, 'consent', 'agree', ?, ?)");
    a.Bind(1, p->id).Bind(2, agree ? "true" : "false").Bind(3, store::IsoNow()).Run();
    if (!agree) {
      EndParticipant(db, p->id, "ended", "no_consent", CodeFor(c, "no_consent"));
      return;
    }
    Stmt u(db, "UPDATE participants SET consented_at = ? WHERE id = ?");
    u.Bind(1, store::IsoNow()).Bind(2, p->id).Run();
    Advance(db, c, p->id, "consent", 0);
  });
  if (moved) return JsonError(409, "the page changed meanwhile; reload");
  return HttpResponse::Json(200, json{{"ok", true}}.dump());
}

HttpResponse StudyService::Answers(const HttpRequest& req) {
  HttpResponse error;
  auto p = Authenticate(req, &error, true);
  if (!p) return error;
  const StudyConfig* found_study = Study(p->study_id);
  if (!found_study) return JsonError(410, "this study is no longer running");
  const StudyConfig& c = *found_study;
  json body = json::parse(req.body, nullptr, false);
  if (!body.is_object() || !body.contains("page") || !body["page"].is_string() || !body.contains("answers"))
    return JsonError(400, "body: {\"page\": STAGE, \"answers\": {...}}");
  for (const auto& [k, v] : body.items())
    if (k != "page" && k != "answers") return JsonError(400, "field '" + k.substr(0, 64) + "': unknown");
  const std::string page = body["page"].get<std::string>();
  if (p->status != "active" || page != p->stage) return JsonError(409, "not at the page '" + page.substr(0, 32) + "'");
  const std::vector<Question>* qs = nullptr;
  static const std::vector<Question> kNone;
  if (page == "background") qs = &c.background_questions;
  else if (page == "instructions") qs = &kNone;
  else if (page == "quiz") qs = &c.quiz;
  else if (page == "post_round") qs = &c.post_round_questions;
  else if (page == "final") qs = &c.final_questions;
  else return JsonError(409, "this page takes no answers");
  std::map<std::string, std::string> values;
  const std::string problem = CheckAnswers(*qs, body["answers"], &values);
  if (!problem.empty()) return JsonError(400, problem);
  json reply = {{"ok", true}};
  const std::string page_key = page == "post_round" ? "post_round_" + std::to_string(p->round) : page;
  bool moved = false;
  store_.WriteSync([&](Db& db) {
    if (!StillAt(db, *p)) {
      moved = true;  // a parallel request got there first (e.g. the same quiz sent twice)
      return;
    }
    for (const auto& [id, value] : values) {
      Stmt a(db, "INSERT OR REPLACE INTO answers(participant_id, page, question_id, value, answered_at) VALUES(?, ?, ?, ?, ?)");
      a.Bind(1, p->id).Bind(2, page == "quiz" ? "quiz_" + std::to_string(p->quiz_attempts + 1) : page_key).Bind(3, id)
          .Bind(4, value).Bind(5, store::IsoNow()).Run();
    }
    if (page == "quiz") {
      json wrong = json::array();
      int show = -1;
      for (const auto& q : c.quiz)
        if (values[q.id] != *q.correct) {
          wrong.push_back(q.id);
          if (show < 0) show = q.instruction_page;
        }
      Stmt u(db, "UPDATE participants SET quiz_attempts = quiz_attempts + 1 WHERE id = ?");
      u.Bind(1, p->id).Run();
      if (!wrong.empty()) {
        reply = {{"ok", false}, {"wrong", wrong}, {"show_page", show}};
        if (p->quiz_attempts + 1 >= c.quiz_attempts)
          EndParticipant(db, p->id, "ended", "failed_quiz", CodeFor(c, "failed_quiz"));
        return;
      }
    }
    if (page == "final") {
      // The attention item's result goes with the answers (handled as the study file says).
      for (const auto& q : c.final_questions)
        if (q.attention_expect && values[q.id] != *q.attention_expect && c.attention.on_fail == "exclude") {
          Stmt x(db, "UPDATE participants SET exclusion = COALESCE(exclusion || '; ', '') || 'failed attention check' WHERE id = ?");
          x.Bind(1, p->id).Run();
        }
    }
    Advance(db, c, p->id, page, p->round);
  });
  if (moved) return JsonError(409, "the page changed meanwhile; reload");
  return HttpResponse::Json(200, reply.dump());
}

HttpResponse StudyService::Round(const HttpRequest& req) {
  HttpResponse error;
  auto p = Authenticate(req, &error, true);
  if (!p) return error;
  const StudyConfig* found_study = Study(p->study_id);
  if (!found_study) return JsonError(410, "this study is no longer running");
  const StudyConfig& c = *found_study;
  if (!req.body.empty() && req.body != "{}") return JsonError(400, "body: {} (the server decides the round)");
  if (p->status != "active" || (p->stage != "practice" && p->stage != "round"))
    return JsonError(409, "no round to play now");
  // mu_ is never held while waiting for the store: the writer thread takes it at a trial's end.
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = live_.find(p->id);
    if (it != live_.end()) {
      auto live = it->second.live.lock();
      if (live && !live->over)
        return HttpResponse::Json(200, json{{"game_id", it->second.game_id}, {"key", it->second.key}}.dump());
      live_.erase(it);
    }
    if (!starting_.insert(p->id).second) return HttpResponse::Json(503, json{{"waiting", "starting"}}.dump());
  }
  struct Unmark {
    StudyService* s;
    std::string id;
    ~Unmark() {
      std::lock_guard<std::mutex> lock(s->mu_);
      s->starting_.erase(id);
    }
  } unmark{this, p->id};
  if (store_.overloaded()) return HttpResponse::Json(503, json{{"waiting", "capacity"}}.dump());
  RoundPlan r;
  std::string kind = "main";
  int row = -1;
  if (p->stage == "practice") {
    kind = "practice";
    r.layout = c.practice->layout;
    r.agent_type = "practice";
    r.agent = c.practice->partner;
    r.human_seat = 0;
    r.position = -1;
  } else {
    Plan plan = Plan::FromJson(json::parse(p->plan));
    r = plan.rounds.at(p->round - 1);
    row = plan.row;
  }
  std::optional<bool> old;
  for (const auto& l : c.layouts)
    if (l.name == r.layout) old = l.old_dynamics;
  const int steps = kind == "practice" ? c.practice->steps : c.round_steps;
  const uint64_t seed = GameSeed(c, p->id, p->round, p->attempt);
  const std::string trial = "t" + RandomHex128();
  const std::string key = RandomHex128();
  bool moved = false;
  store_.WriteSync([&](Db& db) {
    // Only while the participant is still at this round's attempt: a round that just ended (its
    // end is committed before this, the writer being FIFO) or a withdrawal starts nothing.
    if (!StillAt(db, *p)) {
      moved = true;
      return;
    }
    Stmt t(db,
           "INSERT INTO trials(id, study_id, participant_id, round, kind, attempt, layout, old_dynamics, horizon, "
           "tick_ms, human_seat, agent_type, agent, agent_seed, game_seed, position, plan_row, status, started_at, meta) "
           "VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'running', ?, ?)");
    t.Bind(1, trial).Bind(2, c.id).Bind(3, p->id).Bind(4, p->round).Bind(5, kind).Bind(6, p->attempt)
        .Bind(7, r.layout).Bind(8, old.value_or(overcooked::Layout::Load(r.layout).old_dynamics()) ? 1 : 0)
        .Bind(9, steps).Bind(10, c.tick_ms).Bind(11, r.human_seat).Bind(12, r.agent_type).Bind(13, r.agent)
        .Bind(14, r.seed).Bind(15, static_cast<int64_t>(seed)).Bind(16, r.position).Bind(17, row)
        .Bind(18, store::IsoNow())
        .Bind(19, json{{"action_selection", c.action_selection}, {"registry_name", r.agent},
                       {"checkpoint", agents::CheckpointDir(r.agent)}, {"protocol_version", kProtocolVersion}}
                      .dump())
        .Run();
  });
  if (moved) return JsonError(409, "this round has ended; reload");
  GameSpec spec;
  spec.layout = r.layout;
  spec.old_dynamics = old;
  spec.seats.resize(2);
  SeatPlan& human = spec.seats[r.human_seat];
  human.kind = SeatKind::kOpen;
  human.join_key = key;
  human.player_id = p->id;
  SeatPlan& agent = spec.seats[1 - r.human_seat];
  agent.kind = SeatKind::kAgent;
  agent.agent = r.agent;
  agent.player_id = "ai:" + r.agent_type + ":seed" + std::to_string(r.seed);
  spec.horizon = steps;
  spec.tick_ms = c.tick_ms;
  spec.countdown_ms = c.countdown_ms;
  spec.seed = seed;
  spec.trial_id = trial;
  spec.address = "study:" + p->id;  // one game per participant at a time; not the per-address cap
  spec.masked = true;
  spec.pause_grace_ms = c.disconnect_grace_s * 1000;
  spec.open_seat_timeout_s = std::max(120, c.disconnect_grace_s);
  const std::string participant = p->id;
  const int round = p->round, attempt = p->attempt;
  spec.recorder = store_.TrialRecorder(trial, participant, [this, cfg = &c, participant, trial, kind, round, attempt](
                                                               Db& db, const std::string& reason, int n, double score) {
    FinishTrial(db, *cfg, participant, trial, kind, round, attempt, reason, n, score);
    std::lock_guard<std::mutex> l(mu_);
    auto found = live_.find(participant);
    if (found != live_.end() && found->second.trial_id == trial) live_.erase(found);
  });
  auto created = lobby_.CreateGame(std::move(spec));
  if (created.error) {
    store_.WriteSync([&](Db& db) {
      Stmt u(db, "UPDATE trials SET status = 'aborted', end_reason = ?, ended_at = ? WHERE id = ?");
      u.Bind(1, created.error->message).Bind(2, store::IsoNow()).Bind(3, trial).Run();
    });
    log::Warn("study_round_not_started", {{"participant", participant}, {"error", created.error->message}});
    if (created.error->code == ErrorCode::kCapacity) return HttpResponse::Json(503, json{{"waiting", "capacity"}}.dump());
    return JsonError(500, "the round could not start; please try again");
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    live_[participant] = {created.live->id, key, trial, created.live};
  }
  return HttpResponse::Json(200, json{{"game_id", created.live->id}, {"key", key}}.dump());
}

HttpResponse StudyService::Withdraw(const HttpRequest& req) {
  HttpResponse error;
  auto p = Authenticate(req, &error, true);
  if (!p) return error;
  json body = json::parse(req.body, nullptr, false);
  if (!body.is_object() || body.size() != 1 || !body.contains("delete_data") || !body["delete_data"].is_boolean())
    return JsonError(400, "body: exactly {\"delete_data\": true|false}");
  if (p->status != "active") return JsonError(409, "not taking part now");
  const bool del = body["delete_data"].get<bool>();
  // End a running round first (its end is recorded before the deletion below).
  std::shared_ptr<LiveGame> live;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = live_.find(p->id);
    if (it != live_.end()) live = it->second.live.lock();
  }
  if (live) {
    lobby_.Run(live, [](Game& g) { g.End("withdrawn"); });
    // The round's end (queued on the game's context) is recorded before the deletion below.
    for (int i = 0; i < 200 && !live->over; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  store_.Flush();
  store_.WriteSync([&](Db& db) {
    EndParticipant(db, p->id, "withdrawn", "withdrawn", "");
    Stmt u(db, "UPDATE participants SET withdraw_delete = ? WHERE id = ?");
    u.Bind(1, del ? 1 : 0).Bind(2, p->id).Run();
    if (del) {
      int64_t steps = 0, trials = 0;
      {
        Stmt q(db, "SELECT (SELECT COUNT(*) FROM steps WHERE trial_id IN (SELECT id FROM trials WHERE participant_id = ?1)), (SELECT COUNT(*) FROM trials WHERE participant_id = ?1)");
        q.Bind(1, p->id);
        if (q.Step()) {
          steps = q.Int(0);
          trials = q.Int(1);
        }
      }
      for (const char* sql : {"DELETE FROM steps WHERE trial_id IN (SELECT id FROM trials WHERE participant_id = ?)",
                              "DELETE FROM trials WHERE participant_id = ?", "DELETE FROM answers WHERE participant_id = ?",
                              "DELETE FROM events WHERE participant_id = ?", "UPDATE participants SET plan = NULL, client = NULL WHERE id = ?"}) {
        Stmt d(db, sql);
        d.Bind(1, p->id).Run();
      }
      Stmt a(db, "INSERT INTO audit(at, what) VALUES(?, ?)");
      a.Bind(1, store::IsoNow())
          .Bind(2, "participant " + p->id + " withdrew and asked for deletion: " + std::to_string(trials) +
                       " trials, " + std::to_string(steps) + " steps, answers and events deleted")
          .Run();
    }
  });
  return HttpResponse::Json(200, json{{"ok", true}}.dump());
}

HttpResponse StudyService::Completion(const HttpRequest& req) {
  HttpResponse error;
  auto p = Authenticate(req, &error, false);
  if (!p) return error;
  const StudyConfig* found_study = Study(p->study_id);
  if (!found_study) return JsonError(410, "this study is no longer running");
  const StudyConfig& c = *found_study;
  if (p->status != "completed" || p->completion_code.empty()) return JsonError(409, "the study is not complete yet");
  return HttpResponse::Json(200, json{{"code", p->completion_code}, {"redirect_url", c.prolific.redirect_base + p->completion_code}}.dump());
}

json StudyService::Progress() {
  return store_.Read([&](Db& db) {
    json out = json::array();
    for (const auto& c : studies_) {
      json s = {{"id", c.id}, {"title", c.title}, {"layouts", json::array()}, {"participants", json::object()}};
      for (const auto& l : c.layouts) {
        Stmt q(db, "SELECT COUNT(*) FROM participants WHERE study_id = ? AND status = 'completed' AND is_test = 0 AND json_extract(plan, '$.layout') = ?");
        q.Bind(1, c.id).Bind(2, l.name);
        q.Step();
        s["layouts"].push_back({{"name", l.name}, {"quota", l.quota}, {"completed", q.Int(0)}});
      }
      Stmt q(db, "SELECT status, stage, COUNT(*) FROM participants WHERE study_id = ? GROUP BY status, stage");
      q.Bind(1, c.id);
      while (q.Step()) s["participants"][q.Text(0) + "/" + q.Text(1)] = q.Int(2);
      Stmt t(db, "SELECT status, COUNT(*), COALESCE(SUM(steps), 0) FROM trials WHERE study_id = ? GROUP BY status");
      t.Bind(1, c.id);
      json trials = json::object();
      while (t.Step()) trials[t.Text(0)] = {{"trials", t.Int(1)}, {"steps", t.Int(2)}};
      s["trials"] = trials;
      BalanceCounts counts;
      Stmt b(db, "SELECT plan FROM participants WHERE study_id = ? AND plan IS NOT NULL AND is_test = 0 AND status IN ('completed', 'active')");
      b.Bind(1, c.id);
      while (b.Step()) counts.Add(Plan::FromJson(json::parse(b.Text(0))));
      s["balance"] = counts.ToJson();
      out.push_back(std::move(s));
    }
    return out;
  });
}

json StudyService::Participants(const std::string& study) {
  const int64_t now = NowMs();
  std::map<std::string, LiveRound> live;
  {
    std::lock_guard<std::mutex> lock(mu_);
    live = live_;
  }
  return store_.Read([&](Db& db) {
    json out = json::array();
    Stmt q(db,
           "SELECT id, status, COALESCE(outcome, ''), stage, round, attempt, is_test, last_activity_ms, "
           "COALESCE(exclusion, ''), COALESCE(json_extract(plan, '$.layout'), ''), "
           "(SELECT COUNT(*) FROM trials t WHERE t.participant_id = p.id AND t.status = 'complete' AND t.kind = 'main'), "
           "(SELECT COUNT(*) FROM events e WHERE e.participant_id = p.id AND e.kind IN ('client_blur', 'client_hidden')) "
           "FROM participants p WHERE study_id = ? ORDER BY created_at");
    q.Bind(1, study);
    while (q.Step()) {
      json row = {{"id", q.Text(0)}, {"status", q.Text(1)}, {"outcome", q.Text(2)}, {"stage", q.Text(3)},
                  {"round", q.Int(4)}, {"attempt", q.Int(5)}, {"test", q.Int(6) != 0},
                  {"idle_s", (now - q.Int(7)) / 1000}, {"exclusion", q.Text(8)}, {"layout", q.Text(9)},
                  {"main_rounds_done", q.Int(10)}, {"focus_losses", q.Int(11)}};
      auto it = live.find(q.Text(0));
      if (it != live.end()) {
        if (auto g = it->second.live.lock(); g && !g->over) row["live_game"] = it->second.game_id;
      }
      out.push_back(std::move(row));
    }
    return out;
  });
}

void StudyService::AddRoutes(RouteTable& routes) {
  const std::string static_dir = FindStaticDir(lobby_.config().static_dir);
  auto guard = [](auto fn) {
    return [fn](const HttpRequest& req) {
      try {
        return fn(req);
      } catch (const std::exception& e) {
        log::Error("study_request_failed", {{"path", req.path}, {"error", e.what()}});
        return JsonError(500, "internal error; please try again");
      }
    };
  };
  routes.Get("/study/{id}", guard([this](const HttpRequest& r) { return Enter(r); }));
  routes.Get("/study/{id}/stage", [this, static_dir](const HttpRequest& r) {
    if (!Study(r.params.at("id"))) return Page(404, "Study not found", "There is no study at this address.");
    return HttpResponse::File(static_dir, "study.html");
  });
  routes.Get("/api/participant", guard([this](const HttpRequest& r) { return Participant(r); }));
  routes.Post("/api/participant/consent", guard([this](const HttpRequest& r) { return Consent(r); }));
  routes.Post("/api/participant/answers", guard([this](const HttpRequest& r) { return Answers(r); }));
  routes.Post("/api/participant/round", guard([this](const HttpRequest& r) { return Round(r); }));
  routes.Post("/api/participant/withdraw", guard([this](const HttpRequest& r) { return Withdraw(r); }));
  routes.Get("/api/participant/completion", guard([this](const HttpRequest& r) { return Completion(r); }));
  routes.Get("/api/admin/studies", guard([this](const HttpRequest&) { return HttpResponse::Json(200, Progress().dump()); }),
             RouteAuth::kAdmin);
  routes.Get("/api/admin/studies/{id}/participants", guard([this](const HttpRequest& r) {
               if (!Study(r.params.at("id"))) return JsonError(404, "no such study");
               return HttpResponse::Json(200, Participants(r.params.at("id")).dump());
             }),
             RouteAuth::kAdmin);
  routes.Get("/admin", [static_dir](const HttpRequest&) { return HttpResponse::File(static_dir, "admin.html"); });
}

}  // namespace goat::server::study
