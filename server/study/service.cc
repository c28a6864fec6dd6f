#include "server/study/service.h"

#include <chrono>
#include <thread>

#include "game/check.h"
#include "game/rng.h"
#include "server/core/limits.h"
#include "server/core/log.h"
#include "server/study/assignment.h"
#include "server/study/records.h"

namespace goat::server::study {

using nlohmann::json;
using records::NowMs;
using store::Db;

namespace {

constexpr const char* kCookie = "goat_p";
constexpr const char* kCsrfCookie = "goat_csrf";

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
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '&':
        out += "&amp;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&#39;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

// A plain page for entry problems (no data, nothing about conditions).
HttpResponse Page(int status, const std::string& title, const std::string& text) {
  HttpResponse r;
  r.status = status;
  r.content_type = "text/html; charset=utf-8";
  r.body = "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>" +
           Escape(title) +
           "</title><meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
           "<link rel=\"stylesheet\" href=\"/static/style.css\"></head><body><main "
           "class=\"study\"><h1>" +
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
    json j = {{"id", q.id},
              {"type", kTypes[static_cast<int>(q.type)]},
              {"text", q.text},
              {"required", q.required}};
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
std::string CheckAnswers(const std::vector<Question>& qs, const json& answers,
                         std::map<std::string, std::string>* out) {
  if (!answers.is_object()) return "field 'answers': must be an object";
  for (const auto& [id, v] : answers.items()) {
    const Question* q = nullptr;
    for (const auto& x : qs)
      if (x.id == id) q = &x;
    if (!q) return "field 'answers." + id.substr(0, 64) + "': no such question";
    switch (q->type) {
      case Question::Type::kChoice:
      case Question::Type::kLikert:
        if (!v.is_string() || std::find(q->choices.begin(), q->choices.end(),
                                        v.get<std::string>()) == q->choices.end())
          return "field 'answers." + id + "': must be one of the question's choices";
        (*out)[id] = v.get<std::string>();
        break;
      case Question::Type::kNumber:
        if (!v.is_number() || v.get<double>() < q->min || v.get<double>() > q->max)
          return "field 'answers." + id + "': must be a number from " + std::to_string(q->min) +
                 " to " + std::to_string(q->max);
        (*out)[id] = v.dump();
        break;
      case Question::Type::kText: {
        if (!v.is_string()) return "field 'answers." + id + "': must be a string";
        size_t n = 0;
        Utf8Chars(v.get<std::string>(), &n);
        if (n > static_cast<size_t>(q->max_chars))
          return "field 'answers." + id + "': at most " + std::to_string(q->max_chars) +
                 " characters";
        (*out)[id] = v.get<std::string>();
        break;
      }
    }
  }
  for (const auto& q : qs)
    if (q.required && (!out->count(q.id) || (*out)[q.id].empty()))
      return "field 'answers." + q.id + "': required";
  return "";
}

// The participant's deterministic game seed for a round attempt.
uint64_t GameSeed(const StudyConfig& c, const std::string& participant, int round, int attempt) {
  uint64_t h = 1469598103934665603ull ^ c.seed_base;
  for (unsigned char ch : participant) h = (h ^ ch) * 1099511628211ull;
  return Rng(h).Fork(static_cast<uint64_t>(round) * 16 + static_cast<uint64_t>(attempt)).Next() >>
         11;
}

}  // namespace

namespace {

std::string CodeFor(const StudyConfig& c, const std::string& outcome) {
  auto it = c.prolific.codes.find(outcome);
  if (it != c.prolific.codes.end()) return it->second;
  // Turned away because the study is full: the technical-problem code when there is no own one.
  if (outcome == "full") return CodeFor(c, "technical_problem");
  return "";
}

}  // namespace

StudyService::StudyService(std::vector<StudyConfig> studies, store::Store& store, Lobby& lobby,
                           ServiceOptions options)
    : studies_(std::move(studies)), store_(store), lobby_(lobby), options_(std::move(options)) {
  if (options_.workers < 1 || options_.max_queued < 1 || options_.rounds_per_address < 1 ||
      options_.round_join_timeout_s < 1 || !(options_.signup_burst >= 1) ||
      !(options_.signups_per_minute > 0) || !(options_.signups_per_second_total > 0))
    throw InputError("study service options: workers, queue, sign-up burst and rates must be positive");
  signups_total_ = {5 * options_.signups_per_second_total, NowMs()};
  workers_ = std::make_unique<BlockingWorkers>(options_.workers, options_.max_queued);
  for (size_t i = 0; i < studies_.size(); ++i)
    for (size_t j = 0; j < i; ++j)
      if (studies_[i].id == studies_[j].id)
        throw InputError("two studies have the id '" + studies_[i].id + "'");
}

StudyService::~StudyService() = default;

const StudyConfig* StudyService::Study(const std::string& id) const {
  for (const auto& s : studies_)
    if (s.id == id) return &s;
  return nullptr;
}

std::pair<std::string, int> StudyService::Next(const StudyConfig& c, const std::string& stage,
                                               int round) {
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
  if (stage == "post_round")
    return round < n ? std::pair<std::string, int>{"round", round + 1} : after_rounds();
  return {"done", 0};
}

bool StudyService::EnsurePlan(Db& db, const StudyConfig& c, const std::string& participant) {
  if (records::HasPlan(db, participant)) return true;
  // Balance over completed and recently active participants (not tests); read and stored in
  // this one transaction, so two arrivals never take the same last slot.
  BalanceCounts counts;
  for (const std::string& plan :
       records::BalancePlans(db, c.id, NowMs() - options_.active_window_ms))
    counts.Add(Plan::FromJson(json::parse(plan)));
  auto plan = Assign(c, counts, participant);
  if (!plan) return false;
  records::StorePlan(db, participant, plan->ToJson().dump());
  return true;
}

void StudyService::Advance(Db& db, const StudyConfig& c, const std::string& participant,
                           const std::string& stage, int round) {
  auto [next, next_round] = Next(c, stage, round);
  // The assignment is made when the participant first reaches the main rounds.
  if (next == "round" && next_round == 1 && !EnsurePlan(db, c, participant)) {
    records::End(db, participant, "ended", "full", CodeFor(c, "full"));
    return;
  }
  if (next == "done") {
    records::End(db, participant, "completed", "complete", CodeFor(c, "complete"));
    return;
  }
  records::SetStage(db, participant, next, next_round, 1);
}

void StudyService::Interrupted(Db& db, const StudyConfig& c, const std::string& participant,
                               int round, int attempt) {
  const std::string stage = round == 0 ? "practice" : "round";
  if (c.on_interrupt == "end_study" && round > 0) {
    records::End(db, participant, "ended", "technical_problem", CodeFor(c, "technical_problem"));
    return;
  }
  if (c.on_interrupt == "restart_round" && attempt < 2) {
    records::SetStage(db, participant, stage, round, attempt + 1);
    return;
  }
  // skip (or a second interruption): the round is missing; the participant leaves the paired
  // analysis.
  if (round > 0) {
    records::AddExclusion(db, participant,
                          "round " + std::to_string(round) + " missing (interrupted)");
  }
  Advance(db, c, participant, stage, round);
}

void StudyService::FinishTrial(Db& db, const StudyConfig& c, const std::string& participant,
                               const std::string& trial, const std::string& kind, int round,
                               int attempt, const std::string& reason, int steps, double score) {
  // Complete only with every step recorded: a trial whose steps did not all reach the database is
  // never marked complete, whatever the game says.
  const int64_t recorded = records::RecordedSteps(db, trial);
  const bool complete = reason == "horizon" && recorded == steps;
  if (reason == "horizon" && !complete)
    log::Error("trial_steps_missing", {{"trial", trial}, {"steps", steps}, {"recorded", recorded}});
  records::EndTrial(db, trial, complete, complete || reason != "horizon" ? reason : "storage",
                    static_cast<int>(recorded), score);
  // A round nobody joined (its place freed after round_join_timeout_s) costs the participant no
  // attempt: they stay where they are and may ask for the round again.
  if (reason == "expired" && steps == 0) return;
  // Only if the participant is still at this round's attempt (not withdrawn meanwhile).
  const auto at = records::PositionOf(db, participant);
  if (!at) return;
  const std::string stage = kind == "practice" ? "practice" : "round";
  if (at->status != "active" || at->stage != stage || at->round != round || at->attempt != attempt)
    return;
  if (!complete) {
    Interrupted(db, c, participant, round, attempt);
    return;
  }
  if (kind == "practice") {
    if (c.practice->repeat_if_no_soup && score <= 0 && attempt == 1) {
      records::SetStage(db, participant, "practice", 0, 2);
      return;
    }
  }
  Advance(db, c, participant, stage, round);
}

void StudyService::Recover() {
  store_.WriteSync([this](Db& db) {
    const std::vector<records::RunningTrial> running = records::RunningTrials(db);
    for (const records::RunningTrial& r : running) {
      const StudyConfig* c = Study(r.study);
      if (!c) {
        records::InterruptOrphan(db, r.trial);
        continue;
      }
      FinishTrial(db, *c, r.participant, r.trial, r.kind, r.round, r.attempt, "server_restart", 0,
                  0);
      records::RecountSteps(db, r.trial);
    }
    if (!running.empty())
      log::Warn("study_trials_interrupted",
                {{"trials", running.size()}, {"why", "server restart"}});
  });
}

HttpResponse StudyService::AsParticipant(
    const HttpRequest& req, bool state_changing, bool running,
    const std::function<HttpResponse(Row*, const StudyConfig*)>& handle) {
  HttpResponse error;
  auto p = Authenticate(req, &error, state_changing);
  if (!p) return error;
  const StudyConfig* c = Study(p->study_id);
  if (running && !c) return JsonError(410, "this study is no longer running");
  return handle(&*p, c);
}

bool StudyService::WriteIfStillAt(const Row& p, const std::function<void(Db&)>& write) {
  bool moved = false;
  store_.WriteSync([&](Db& db) {
    if (!records::StillAt(db, p)) {
      moved = true;  // a parallel request got there first
      return;
    }
    write(db);
  });
  return !moved;
}

bool StudyService::SignupAllowed(const std::string& address) {
  const int64_t now = NowMs();
  std::lock_guard<std::mutex> lock(signup_mu_);
  auto refill = [&](Bucket& b, double per_ms, double cap) {
    b.tokens = std::min(cap, b.tokens + (now - b.at_ms) * per_ms);
    b.at_ms = now;
  };
  refill(signups_total_, options_.signups_per_second_total / 1000.0, 5 * options_.signups_per_second_total);
  auto it = signups_.find(address);
  if (it == signups_.end()) {
    if (signups_.size() >= 4096) {
      // Full: forget the addresses whose buckets have refilled (they lose nothing).
      for (auto b = signups_.begin(); b != signups_.end();) {
        refill(b->second, options_.signups_per_minute / 60000.0, options_.signup_burst);
        b = b->second.tokens >= options_.signup_burst ? signups_.erase(b) : std::next(b);
      }
      if (signups_.size() >= 4096) return false;  // 4096 addresses signing up at once: wait
    }
    it = signups_.emplace(address, Bucket{options_.signup_burst, now}).first;
  }
  Bucket& mine = it->second;
  refill(mine, options_.signups_per_minute / 60000.0, options_.signup_burst);
  if (mine.tokens < 1 || signups_total_.tokens < 1) return false;
  mine.tokens -= 1;
  signups_total_.tokens -= 1;
  return true;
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

std::optional<StudyService::Row> StudyService::Authenticate(const HttpRequest& req,
                                                            HttpResponse* error,
                                                            bool state_changing) {
  const std::string token = CookieValue(req.header("cookie"), kCookie);
  if (token.size() != 32) {
    *error = JsonError(401, "no participant: open the study link again");
    return std::nullopt;
  }
  auto row = store_.Read([&](Db& db) { return records::ByToken(db, token); });
  if (!row || !ConstantTimeEqual(row->token, token)) {
    *error = JsonError(401, "no participant: open the study link again");
    return std::nullopt;
  }
  if (state_changing) {
    const std::string header = req.header("x-csrf-token"),
                      cookie = CookieValue(req.header("cookie"), kCsrfCookie);
    if (!ConstantTimeEqual(header, row->csrf) || !ConstantTimeEqual(cookie, row->csrf) ||
        !OriginOk(req)) {
      *error = JsonError(403, "this request did not come from the study page");
      return std::nullopt;
    }
  }
  return row;
}

HttpResponse StudyService::Enter(const HttpRequest& req) {
  const StudyConfig* c = Study(req.params.at("id"));
  if (!c)
    return Page(404, "Study not found",
                "There is no study at this address. Please check the link.");
  auto q = ParseQuery(req.query);
  if (!q)
    return Page(400, "Invalid link",
                "This study link is malformed. Please use the link from Prolific.");
  for (const auto& [k, v] : *q) {
    if (k != "PROLIFIC_PID" && k != "STUDY_ID" && k != "SESSION_ID")
      return Page(400, "Invalid link", "This study link has an unexpected parameter.");
    if (!ValidParam(v))
      return Page(400, "Invalid link", "This study link has an invalid " + k + ".");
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
  // Another browser takes a participant over only with the whole Prolific triple the participant
  // started with (PROLIFIC_PID, STUDY_ID, SESSION_ID: the same submission); with a known PID and
  // anything else, the page says only that the id is in use — not whether or how the participant
  // took part — and nothing changes.
  bool in_use = false;
  Found found = store_.Read([&](Db& db) {
    Found f;
    if (cookie.size() == 32) f.row = records::ByTokenInStudy(db, cookie, c->id);
    if (!f.row && !pid.empty()) {
      f.row = records::ByProlificId(db, c->id, pid);
      f.by_pid = f.row.has_value();
      if (f.row && (session.empty() || !records::StartedWith(db, f.row->id, study_id, session))) {
        in_use = true;
        f.row.reset();
      }
    }
    return f;
  });
  // A Prolific study's link carries all three Prolific parameters; without them only a returning
  // participant (the cookie) enters.
  if (!in_use && !found.row && !c->prolific.study_id.empty() && (pid.empty() || study_id.empty() || session.empty()))
    return Page(400, "Please start from Prolific",
                "This study is run on Prolific: please open it from your Prolific study page, so that "
                "your participation can be recorded.");
  if (in_use) {
    log::Limited(log::Level::kWarn, "study_entry_refused", "pid-in-use",
                 {{"study", c->id}, {"why", "prolific id in use with another study or session id"}});
    return Page(409, "Link in use",
                "This Prolific ID is already in use for this study in another browser or "
                "submission. Please continue in the browser where you started, or contact the "
                "researcher through Prolific.");
  }
  std::string token, csrf;
  if (found.row) {
    const Row& r = *found.row;
    if (r.status == "completed")
      return Page(200, "Already taken part", "You have already completed this study. Thank you!");
    if (r.status != "active")
      return Page(200, "Study ended",
                  "Your participation in this study has ended. If you came from Prolific, please "
                  "return your submission.");
    token = found.by_pid ? RandomHex128() : r.token;  // a new browser gets a new token
    csrf = r.csrf;
    store_.WriteSync([&](Db& db) {
      if (found.by_pid) records::ReplaceToken(db, r.id, token);
      if (!session.empty()) records::AddSessionId(db, r.id, session);
      records::AddEvent(db, r.id, "reentry",
                        json{{"by", found.by_pid ? "prolific_pid" : "cookie"}}.dump());
    });
  } else {
    if (!SignupAllowed(req.address)) {
      log::Limited(log::Level::kWarn, "study_signup_limited", req.address, {{"study", c->id}, {"address", req.address}});
      return Page(429, "Please wait a moment",
                  "Many people are joining this study right now. Please try the link again in a "
                  "minute.");
    }
    token = RandomHex128();
    csrf = RandomHex128();
    const std::string id = "p" + RandomHex128().substr(0, 24);
    store_.WriteSync([&](Db& db) {
      records::Create(db, id, c->id, token, csrf,
                      json{{"user_agent", req.header("user-agent").substr(0, 300)}}.dump());
      if (!pid.empty()) records::AddProlific(db, id, c->id, pid, study_id, session);
    });
    log::Info("participant_new", {{"study", c->id}, {"participant", id}});
  }
  HttpResponse r = HttpResponse::Redirect("/study/" + c->id + "/stage");
  const std::string secure = options_.secure_cookies ? "; Secure" : "";
  r.headers.emplace_back("Set-Cookie", std::string(kCookie) + "=" + token +
                                           "; Path=/; HttpOnly; SameSite=Lax; Max-Age=86400" +
                                           secure);
  r.headers.emplace_back("Set-Cookie", std::string(kCsrfCookie) + "=" + csrf +
                                           "; Path=/; SameSite=Strict; Max-Age=86400" + secure);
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
      pages.push_back({{"title", page.title},
                       {"text", page.text},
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
        {"no_consent",
         "You chose not to take part. Thank you for your time. Please return your submission on "
         "Prolific."},
        {"failed_quiz",
         "Unfortunately you cannot continue with the study. Please return your submission on "
         "Prolific."},
        {"withdrawn",
         "You have withdrawn from the study. Please return your submission on Prolific."},
        {"timed_out",
         "The time for this study has run out. Please return your submission on Prolific."},
        {"technical_problem", "We are sorry: a technical problem ended the study."},
        {"full",
         "We are sorry: the study is already full. Please return your submission on Prolific."}};
    auto it = kText.find(p.outcome);
    j["message"] = it != kText.end() ? it->second : "The study has ended.";
    const std::string code = CodeFor(c, p.outcome);
    if (!code.empty() && p.outcome != "withdrawn") j["code"] = code;
  }
  // The score of the round just played, for the results screen.
  auto last = store_.Read([&](Db& db) { return records::LastCompleteTrial(db, p.id); });
  if (last)
    j["last_score"] = {{"score", last->first},
                       {"soups", static_cast<int>(last->first / 20)},
                       {"kind", last->second}};
  return j;
}

HttpResponse StudyService::Participant(const HttpRequest& req) {
  return AsParticipant(req, false, true, [&](Row* p, const StudyConfig* study) {
    const StudyConfig* c = study;
    const int64_t now = NowMs();
    if (p->status == "active") {
      const bool idle = now - p->last_activity_ms > int64_t{c->inactivity_min} * 60000 &&
                        p->stage != "round" && p->stage != "practice";
      bool late = false;
      if (!p->consented_at.empty()) {
        // consented_at is ISO; the limit is checked against the stage history's first consent.
        const auto first =
            store_.Read([&](Db& db) { return records::FirstStageAfterConsent(db, p->id); });
        late = first && *first < [&] {
          const auto limit =
              std::chrono::system_clock::now() - std::chrono::minutes(c->time_limit_min);
          const std::time_t s = std::chrono::system_clock::to_time_t(limit);
          std::tm tm{};
          gmtime_r(&s, &tm);
          char buf[40];
          std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
          return std::string(buf);
        }();
      }
      if (idle || late) {
        store_.WriteSync([&](Db& db) {
          records::End(db, p->id, idle ? "abandoned" : "ended", "timed_out",
                       CodeFor(*c, "timed_out"));
        });
        p->status = "ended";
        p->stage = "ended";
        p->outcome = "timed_out";
      } else {
        store_.Write([id = p->id, now](Db& db) { records::Touch(db, id, now); });
      }
    }
    json j = StageJson(*p, *c);
    j["csrf"] = p->csrf;
    return HttpResponse::Json(200, j.dump());
  });
}

HttpResponse StudyService::Consent(const HttpRequest& req) {
  return AsParticipant(req, true, true, [&](Row* p, const StudyConfig* study) {
    const StudyConfig& c = *study;
    json body = json::parse(req.body, nullptr, false);
    if (!body.is_object() || body.size() != 1 || !body.contains("agree") ||
        !body["agree"].is_boolean())
      return JsonError(400, "body: exactly {\"agree\": true|false}");
    if (p->status != "active" || p->stage != "consent")
      return JsonError(409, "not at the consent page");
    const bool agree = body["agree"].get<bool>();
    if (!WriteIfStillAt(*p, [&](Db& db) {
          records::SaveAnswer(db, p->id, "consent", "agree", agree ? "true" : "false");
          if (!agree) {
            records::End(db, p->id, "ended", "no_consent", CodeFor(c, "no_consent"));
            return;
          }
          records::SetConsented(db, p->id);
          Advance(db, c, p->id, "consent", 0);
        }))
      return JsonError(409, "the page changed meanwhile; reload");
    return HttpResponse::Json(200, json{{"ok", true}}.dump());
  });
}

HttpResponse StudyService::Answers(const HttpRequest& req) {
  return AsParticipant(req, true, true, [&](Row* p, const StudyConfig* study) {
    const StudyConfig& c = *study;
    json body = json::parse(req.body, nullptr, false);
    if (!body.is_object() || !body.contains("page") || !body["page"].is_string() ||
        !body.contains("answers"))
      return JsonError(400, "body: {\"page\": STAGE, \"answers\": {...}}");
    for (const auto& [k, v] : body.items())
      if (k != "page" && k != "answers")
        return JsonError(400, "field '" + k.substr(0, 64) + "': unknown");
    const std::string page = body["page"].get<std::string>();
    if (p->status != "active" || page != p->stage)
      return JsonError(409, "not at the page '" + page.substr(0, 32) + "'");
    const std::vector<Question>* qs = nullptr;
    static const std::vector<Question> kNone;
    if (page == "background")
      qs = &c.background_questions;
    else if (page == "instructions")
      qs = &kNone;
    else if (page == "quiz")
      qs = &c.quiz;
    else if (page == "post_round")
      qs = &c.post_round_questions;
    else if (page == "final")
      qs = &c.final_questions;
    else
      return JsonError(409, "this page takes no answers");
    std::map<std::string, std::string> values;
    const std::string problem = CheckAnswers(*qs, body["answers"], &values);
    if (!problem.empty()) return JsonError(400, problem);
    json reply = {{"ok", true}};
    const std::string page_key =
        page == "post_round" ? "post_round_" + std::to_string(p->round) : page;
    // Nothing is written if a parallel request got there first (e.g. the same quiz sent twice).
    if (!WriteIfStillAt(*p, [&](Db& db) {
          for (const auto& [id, value] : values)
            records::SaveAnswer(
                db, p->id,
                page == "quiz" ? "quiz_" + std::to_string(p->quiz_attempts + 1) : page_key, id,
                value);
          if (page == "quiz") {
            json wrong = json::array();
            int show = -1;
            for (const auto& q : c.quiz)
              if (values[q.id] != *q.correct) {
                wrong.push_back(q.id);
                if (show < 0) show = q.instruction_page;
              }
            records::CountQuizAttempt(db, p->id);
            if (!wrong.empty()) {
              reply = {{"ok", false}, {"wrong", wrong}, {"show_page", show}};
              if (p->quiz_attempts + 1 >= c.quiz_attempts)
                records::End(db, p->id, "ended", "failed_quiz", CodeFor(c, "failed_quiz"));
              return;
            }
          }
          if (page == "final") {
            // The attention item's result goes with the answers (handled as the study file says).
            for (const auto& q : c.final_questions)
              if (q.attention_expect && values[q.id] != *q.attention_expect &&
                  c.attention.on_fail == "exclude")
                records::AddExclusion(db, p->id, "failed attention check");
          }
          Advance(db, c, p->id, page, p->round);
        }))
      return JsonError(409, "the page changed meanwhile; reload");
    return HttpResponse::Json(200, reply.dump());
  });
}

HttpResponse StudyService::Round(const HttpRequest& req) {
  return AsParticipant(req, true, true, [&](Row* p, const StudyConfig* study) {
    const StudyConfig& c = *study;
    if (!req.body.empty() && req.body != "{}")
      return JsonError(400, "body: {} (the server decides the round)");
    if (p->status != "active" || (p->stage != "practice" && p->stage != "round"))
      return JsonError(409, "no round to play now");
    // mu_ is never held while waiting for the store: the writer thread takes it at a trial's end.
    {
      std::lock_guard<std::mutex> lock(mu_);
      auto it = live_.find(p->id);
      if (it != live_.end()) {
        auto live = it->second.live.lock();
        if (live && !live->over)
          return HttpResponse::Json(
              200, json{{"game_id", it->second.game_id}, {"key", it->second.key}}.dump());
        live_.erase(it);
      }
      if (starting_.count(p->id)) return HttpResponse::Json(503, json{{"waiting", "starting"}}.dump());
      // An address's rounds, unjoined ones included, count against its cap: strangers cannot
      // hold every place with rounds nobody plays.
      int at_address = 0;
      for (const auto& [id, lr] : live_)
        if (lr.address == req.address)
          if (auto g = lr.live.lock(); g && !g->over) ++at_address;
      for (const auto& [id, address] : starting_) at_address += address == req.address;
      if (at_address >= options_.rounds_per_address) {
        log::Limited(log::Level::kWarn, "study_round_refused", req.address,
                     {{"why", "rounds_per_address"}, {"address", req.address}});
        return HttpResponse::Json(503, json{{"waiting", "capacity"}}.dump());
      }
      starting_[p->id] = req.address;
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
    // Only while the participant is still at this round's attempt: a round that just ended (its
    // end is committed before this, the writer being FIFO) or a withdrawal starts nothing.
    const bool started = WriteIfStillAt(*p, [&](Db& db) {
      records::NewTrial t;
      t.id = trial;
      t.study = c.id;
      t.participant = p->id;
      t.round = p->round;
      t.kind = kind;
      t.attempt = p->attempt;
      t.layout = r.layout;
      t.old_dynamics = old.value_or(overcooked::Layout::Load(r.layout).old_dynamics());
      t.horizon = steps;
      t.tick_ms = c.tick_ms;
      t.human_seat = r.human_seat;
      t.agent_type = r.agent_type;
      t.agent = r.agent;
      t.agent_seed = r.seed;
      t.game_seed = seed;
      t.position = r.position;
      t.plan_row = row;
      // A partner on a DDS worker ("dds:<name>") has no checkpoint on this machine to name.
      const bool remote = r.agent.rfind("dds:", 0) == 0;
      t.meta_json = json{{"action_selection", c.action_selection},
                         {"registry_name", r.agent},
                         {"checkpoint", remote ? "" : agents::CheckpointDir(r.agent)},
                         {"remote", remote},
                         {"protocol_version", kProtocolVersion}}
                        .dump();
      records::InsertTrial(db, t);
    });
    if (!started) return JsonError(409, "this round has ended; reload");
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
    spec.open_seat_timeout_s = options_.round_join_timeout_s;  // joining; a drop later has the grace
    const std::string participant = p->id;
    const int round = p->round, attempt = p->attempt;
    spec.recorder = store_.TrialRecorder(
        trial, participant,
        [this, cfg = &c, participant, trial, kind, round, attempt](
            Db& db, const std::string& reason, int n, double score) {
          FinishTrial(db, *cfg, participant, trial, kind, round, attempt, reason, n, score);
          std::lock_guard<std::mutex> l(mu_);
          auto found = live_.find(participant);
          if (found != live_.end() && found->second.trial_id == trial) live_.erase(found);
        });
    auto created = lobby_.CreateGame(std::move(spec));
    if (created.error) {
      store_.WriteSync([&](Db& db) { records::AbortTrial(db, trial, created.error->message); });
      log::Warn("study_round_not_started",
                {{"participant", participant}, {"error", created.error->message}});
      if (created.error->code == ErrorCode::kCapacity)
        return HttpResponse::Json(503, json{{"waiting", "capacity"}}.dump());
      return JsonError(500, "the round could not start; please try again");
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      live_[participant] = {created.live->id, key, trial, req.address, created.live};
    }
    return HttpResponse::Json(200, json{{"game_id", created.live->id}, {"key", key}}.dump());
  });
}

HttpResponse StudyService::Withdraw(const HttpRequest& req) {
  return AsParticipant(req, true, false, [&](Row* p, const StudyConfig*) {
    json body = json::parse(req.body, nullptr, false);
    if (!body.is_object() || body.size() != 1 || !body.contains("delete_data") ||
        !body["delete_data"].is_boolean())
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
      for (int i = 0; i < 200 && !live->over; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    store_.Flush();
    store_.WriteSync([&](Db& db) {
      records::End(db, p->id, "withdrawn", "withdrawn", "");
      records::SetWithdrawDelete(db, p->id, del);
      if (del) records::DeleteData(db, p->id);
    });
    return HttpResponse::Json(200, json{{"ok", true}}.dump());
  });
}

HttpResponse StudyService::Completion(const HttpRequest& req) {
  return AsParticipant(req, false, true, [&](Row* p, const StudyConfig* study) {
    const StudyConfig& c = *study;
    if (p->status != "completed" || p->completion_code.empty())
      return JsonError(409, "the study is not complete yet");
    return HttpResponse::Json(200,
                              json{{"code", p->completion_code},
                                   {"redirect_url", c.prolific.redirect_base + p->completion_code}}
                                  .dump());
  });
}

json StudyService::Progress() {
  return store_.Read([&](Db& db) {
    json out = json::array();
    for (const auto& c : studies_) {
      json s = {{"id", c.id},
                {"title", c.title},
                {"layouts", json::array()},
                {"participants", json::object()}};
      for (const auto& l : c.layouts)
        s["layouts"].push_back({{"name", l.name},
                                {"quota", l.quota},
                                {"completed", records::CompletedOnLayout(db, c.id, l.name)}});
      for (const auto& [key, n] : records::ParticipantsByStatusAndStage(db, c.id))
        s["participants"][key] = n;
      json trials = json::object();
      for (const auto& [status, n] : records::TrialsByStatus(db, c.id))
        trials[status] = {{"trials", n.trials}, {"steps", n.steps}};
      s["trials"] = trials;
      BalanceCounts counts;
      for (const std::string& plan : records::ActivePlans(db, c.id))
        counts.Add(Plan::FromJson(json::parse(plan)));
      s["balance"] = counts.ToJson();
      out.push_back(std::move(s));
    }
    return out;
  });
}

json StudyService::Participants(const std::string& study, int64_t offset, int64_t limit) {
  const int64_t now = NowMs();
  std::map<std::string, LiveRound> live;
  {
    std::lock_guard<std::mutex> lock(mu_);
    live = live_;
  }
  return store_.Read([&](Db& db) {
    json out = json::array();
    for (const records::AdminRow& a : records::AdminList(db, study, offset, limit)) {
      json row = {{"id", a.id},
                  {"status", a.status},
                  {"outcome", a.outcome},
                  {"stage", a.stage},
                  {"round", a.round},
                  {"attempt", a.attempt},
                  {"test", a.test},
                  {"idle_s", (now - a.last_activity_ms) / 1000},
                  {"exclusion", a.exclusion},
                  {"layout", a.layout},
                  {"main_rounds_done", a.main_rounds_done},
                  {"focus_losses", a.focus_losses}};
      auto it = live.find(a.id);
      if (it != live.end()) {
        if (auto g = it->second.live.lock(); g && !g->over) row["live_game"] = it->second.game_id;
      }
      out.push_back(std::move(row));
    }
    return json{{"total", records::CountParticipants(db, study)}, {"offset", offset}, {"limit", limit},
                {"participants", std::move(out)}};
  });
}

void StudyService::AddRoutes(RouteTable& routes) {
  const std::string static_dir = FindStaticDir(lobby_.config().static_dir);
  // Every route that touches the database runs on the service's workers; the I/O thread that
  // received the request only queues it (or answers 503 when the queue is full).
  auto on_workers = [this, &routes](std::string method, std::string pattern, RouteAuth auth, auto fn) {
    routes.Add({std::move(method), std::move(pattern), auth, [this, fn](const HttpRequest& req, HttpReply reply) {
                  auto task = [fn, req, reply] {
                    try {
                      reply(fn(req));
                    } catch (const std::exception& e) {
                      log::Error("study_request_failed", {{"path", req.path}, {"error", e.what()}});
                      reply(JsonError(500, "internal error; please try again"));
                    }
                  };
                  if (!workers_->Post(std::move(task)))
                    reply(HttpResponse::Json(503, json{{"waiting", "busy"}}.dump()));
                }});
  };
  on_workers("GET", "/study/{id}", RouteAuth::kPublic, [this](const HttpRequest& r) { return Enter(r); });
  routes.Get("/study/{id}/stage", [this, static_dir](const HttpRequest& r) {
    if (!Study(r.params.at("id")))
      return Page(404, "Study not found", "There is no study at this address.");
    return HttpResponse::File(static_dir, "study.html");
  });
  on_workers("GET", "/api/participant", RouteAuth::kPublic, [this](const HttpRequest& r) { return Participant(r); });
  on_workers("POST", "/api/participant/consent", RouteAuth::kPublic, [this](const HttpRequest& r) { return Consent(r); });
  on_workers("POST", "/api/participant/answers", RouteAuth::kPublic, [this](const HttpRequest& r) { return Answers(r); });
  on_workers("POST", "/api/participant/round", RouteAuth::kPublic, [this](const HttpRequest& r) { return Round(r); });
  on_workers("POST", "/api/participant/withdraw", RouteAuth::kPublic, [this](const HttpRequest& r) { return Withdraw(r); });
  on_workers("GET", "/api/participant/completion", RouteAuth::kPublic,
             [this](const HttpRequest& r) { return Completion(r); });
  on_workers("GET", "/api/admin/studies", RouteAuth::kAdmin,
             [this](const HttpRequest&) { return HttpResponse::Json(200, Progress().dump()); });
  on_workers("GET", "/api/admin/studies/{id}/participants", RouteAuth::kAdmin, [this](const HttpRequest& r) {
    if (!Study(r.params.at("id"))) return JsonError(404, "no such study");
    int64_t offset = 0, limit = 100;
    const auto q = ParseQuery(r.query);
    if (!q) return JsonError(400, "query: offset=N&limit=M");
    for (const auto& [k, v] : *q) {
      int64_t* field = k == "offset" ? &offset : k == "limit" ? &limit : nullptr;
      if (!field || v.empty() || v.size() > 9 || v.find_first_not_of("0123456789") != std::string::npos)
        return JsonError(400, "query: offset=N&limit=M (M at most 500)");
      *field = std::stoll(v);
    }
    if (limit < 1 || limit > 500) return JsonError(400, "limit: 1 to 500");
    return HttpResponse::Json(200, Participants(r.params.at("id"), offset, limit).dump());
  });
  routes.Get("/admin",
             [static_dir](const HttpRequest&) { return HttpResponse::File(static_dir, "admin.html"); });
}

}  // namespace goat::server::study
