#include "server/study/config.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "agents/agent.h"
#include "agents/checkpoint.h"
#include "game/check.h"
#include "game/overcooked.h"

namespace goat::server::study {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;

// Strict reading of one JSON object: every key must be read, else Done() names the first
// unknown one. Errors say "<file>: key '<path>': <what>".
class Obj {
 public:
  Obj(const json& j, std::string source, std::string path) : j_(j), source_(std::move(source)), path_(std::move(path)) {
    if (!j_.is_object()) Fail(path_.empty() ? "(top level)" : path_, "must be an object");
  }
  [[noreturn]] void Fail(const std::string& key, const std::string& what) const {
    throw InputError(source_ + ": key '" + key + "': " + what);
  }
  std::string Key(const std::string& k) const { return path_.empty() ? k : path_ + "." + k; }
  const json* Get(const std::string& k) {
    seen_.insert(k);
    auto it = j_.find(k);
    return it == j_.end() ? nullptr : &*it;
  }
  const json& Need(const std::string& k) {
    const json* v = Get(k);
    if (!v) Fail(Key(k), "missing");
    return *v;
  }
  std::string Str(const std::string& k, std::optional<std::string> fallback = std::nullopt, size_t max_len = 100000) {
    const json* v = Get(k);
    if (!v) {
      if (!fallback) Fail(Key(k), "missing");
      return *fallback;
    }
    if (!v->is_string()) Fail(Key(k), "must be a string");
    std::string s = v->get<std::string>();
    if (s.size() > max_len) Fail(Key(k), "at most " + std::to_string(max_len) + " characters");
    return s;
  }
  std::string OneOf(const std::string& k, std::initializer_list<const char*> values, const std::string& fallback) {
    std::string s = Str(k, fallback);
    std::string list;
    for (const char* v : values) {
      if (s == v) return s;
      list += (list.empty() ? "" : ", ") + std::string(v);
    }
    Fail(Key(k), "must be one of " + list + " (got '" + s + "')");
  }
  int64_t Int(const std::string& k, int64_t lo, int64_t hi, std::optional<int64_t> fallback = std::nullopt) {
    const json* v = Get(k);
    if (!v) {
      if (!fallback) Fail(Key(k), "missing");
      return *fallback;
    }
    if (!v->is_number_integer() || v->get<int64_t>() < lo || v->get<int64_t>() > hi)
      Fail(Key(k), "must be an integer from " + std::to_string(lo) + " to " + std::to_string(hi));
    return v->get<int64_t>();
  }
  double Num(const std::string& k, double lo, double hi, std::optional<double> fallback = std::nullopt) {
    const json* v = Get(k);
    if (!v) {
      if (!fallback) Fail(Key(k), "missing");
      return *fallback;
    }
    if (!v->is_number() || v->get<double>() < lo || v->get<double>() > hi)
      Fail(Key(k), "must be a number from " + std::to_string(lo) + " to " + std::to_string(hi));
    return v->get<double>();
  }
  bool Bool(const std::string& k, bool fallback) {
    const json* v = Get(k);
    if (!v) return fallback;
    if (!v->is_boolean()) Fail(Key(k), "must be true or false");
    return v->get<bool>();
  }
  std::vector<std::string> Strings(const std::string& k, bool required) {
    const json* v = Get(k);
    if (!v) {
      if (required) Fail(Key(k), "missing");
      return {};
    }
    if (!v->is_array()) Fail(Key(k), "must be a list of strings");
    std::vector<std::string> out;
    for (const auto& e : *v) {
      if (!e.is_string()) Fail(Key(k), "must be a list of strings");
      out.push_back(e.get<std::string>());
    }
    return out;
  }
  void Done() const {
    for (const auto& [k, v] : j_.items())
      if (!seen_.count(k)) Fail(Key(k), "unknown key");
  }
  const std::string& source() const { return source_; }

 private:
  const json& j_;
  std::string source_, path_;
  std::set<std::string> seen_;
};

Question ParseQuestion(const json& j, const std::string& source, const std::string& path, bool quiz) {
  Obj o(j, source, path);
  Question q;
  q.id = o.Str("id", std::nullopt, 64);
  if (q.id.empty() || q.id.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789_") != std::string::npos)
    o.Fail(o.Key("id"), "must be lower-case letters, digits and '_'");
  const std::string type = quiz ? o.OneOf("type", {"choice"}, "choice")
                                : o.OneOf("type", {"choice", "likert", "number", "text"}, "choice");
  q.text = o.Str("text", std::nullopt, 2000);
  q.required = o.Bool("required", true);
  if (type == "choice") {
    q.type = Question::Type::kChoice;
    q.choices = o.Strings("choices", true);
    if (q.choices.size() < 2) o.Fail(o.Key("choices"), "needs at least two choices");
  } else if (type == "likert") {
    q.type = Question::Type::kLikert;
    q.choices = o.Strings("choices", false);
    if (q.choices.empty())
      q.choices = {"Strongly disagree", "Disagree", "Neither agree nor disagree", "Agree", "Strongly agree"};
  } else if (type == "number") {
    q.type = Question::Type::kNumber;
    q.min = o.Num("min", -1e9, 1e9);
    q.max = o.Num("max", q.min, 1e9);
  } else {
    q.type = Question::Type::kText;
    q.max_chars = static_cast<int>(o.Int("max_chars", 1, 500, 500));
  }
  if (const json* a = o.Get("attention_expect")) {
    if (!a->is_string()) o.Fail(o.Key("attention_expect"), "must be a string");
    q.attention_expect = a->get<std::string>();
    if (std::find(q.choices.begin(), q.choices.end(), *q.attention_expect) == q.choices.end())
      o.Fail(o.Key("attention_expect"), "must be one of the item's choices");
  }
  if (quiz) {
    q.correct = o.Str("correct");
    if (std::find(q.choices.begin(), q.choices.end(), *q.correct) == q.choices.end())
      o.Fail(o.Key("correct"), "must be one of the item's choices");
    q.instruction_page = static_cast<int>(o.Int("instruction_page", 0, 100, 0));
  }
  o.Done();
  return q;
}

std::vector<Question> ParseQuestions(Obj& parent, const std::string& key, bool quiz) {
  std::vector<Question> out;
  const json* v = parent.Get(key);
  if (!v) return out;
  if (!v->is_array()) parent.Fail(parent.Key(key), "must be a list of questions");
  std::set<std::string> ids;
  for (size_t i = 0; i < v->size(); ++i) {
    out.push_back(ParseQuestion((*v)[i], parent.source(), parent.Key(key) + "[" + std::to_string(i) + "]", quiz));
    if (!ids.insert(out.back().id).second)
      parent.Fail(parent.Key(key) + "[" + std::to_string(i) + "].id", "repeats '" + out.back().id + "'");
  }
  return out;
}

bool ValidId(const std::string& s) {
  return !s.empty() && s.size() <= 64 &&
         s.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789-_") == std::string::npos;
}

std::string Expand(std::string pattern, const std::string& layout, int k) {
  for (size_t p; (p = pattern.find("{layout}")) != std::string::npos;) pattern.replace(p, 8, layout);
  for (size_t p; (p = pattern.find("{k}")) != std::string::npos;) pattern.replace(p, 3, std::to_string(k));
  return pattern;
}

}  // namespace

int StudyConfig::main_rounds() const {
  const int n = static_cast<int>(agents.size());
  return design == "both_layouts" ? n * static_cast<int>(layouts.size()) : n;
}

const AgentType* StudyConfig::FindType(const std::string& type) const {
  for (const auto& a : agents)
    if (a.type == type) return &a;
  return nullptr;
}

StudyConfig ParseStudyConfig(const std::string& text, const std::string& source, const std::string& base_dir) {
  json j = json::parse(text, nullptr, false);
  if (j.is_discarded()) throw InputError(source + ": not valid JSON");
  Obj o(j, source, "");
  StudyConfig c;
  c.source = source;
  c.id = o.Str("id");
  if (!ValidId(c.id)) o.Fail("id", "must be 1–64 lower-case letters, digits, '-' and '_'");
  c.title = o.Str("title", std::nullopt, 200);
  if (const json* p = o.Get("prolific")) {
    Obj po(*p, source, "prolific");
    c.prolific.study_id = po.Str("study_id", "", 64);
    c.prolific.redirect_base = po.Str("redirect_base", c.prolific.redirect_base, 500);
    if (const json* codes = po.Get("completion_codes")) {
      Obj co(*codes, source, "prolific.completion_codes");
      for (const char* outcome :
           {"complete", "no_consent", "failed_quiz", "withdrawn", "timed_out", "technical_problem", "full"}) {
        std::string code = co.Str(outcome, "", 64);
        if (!code.empty()) c.prolific.codes[outcome] = code;
      }
      co.Done();
    }
    po.Done();
  }
  if (!c.prolific.codes.count("complete")) o.Fail("prolific.completion_codes.complete", "missing");
  {
    const std::string consent = o.Str("consent", "", 20000);
    const std::string file = o.Str("consent_file", "", 500);
    if (consent.empty() == file.empty()) o.Fail("consent", "give exactly one of 'consent' and 'consent_file'");
    if (!file.empty()) {
      // The consent text is served to anonymous participants: only a file of the study file's
      // own folder (or below it) may be named, symlinks resolved.
      const fs::path path = fs::path(base_dir) / file;
      std::error_code ec;
      const fs::path root = fs::weakly_canonical(fs::path(base_dir).empty() ? fs::path(".") : fs::path(base_dir), ec);
      const fs::path real = fs::weakly_canonical(path, ec);
      const auto [end, at] = std::mismatch(root.begin(), root.end(), real.begin(), real.end());
      if (fs::path(file).is_absolute() || ec || end != root.end() || real == root)
        o.Fail("consent_file", "'" + file + "' is not a file inside the study file's folder " + root.string());
      std::ifstream in(path);
      if (!in) o.Fail("consent_file", "cannot read " + path.string());
      std::stringstream ss;
      ss << in.rdbuf();
      c.consent = ss.str();
    } else {
      c.consent = consent;
    }
  }
  if (const json* v = o.Get("instructions")) {
    if (!v->is_array() || v->empty()) o.Fail("instructions", "must be a non-empty list of pages");
    for (size_t i = 0; i < v->size(); ++i) {
      Obj io((*v)[i], source, "instructions[" + std::to_string(i) + "]");
      InstructionPage page;
      page.title = io.Str("title", std::nullopt, 200);
      page.text = io.Str("text", std::nullopt, 5000);
      page.image = io.Str("image", "", 200);
      if (page.image.find('/') != std::string::npos || page.image.find("..") != std::string::npos)
        io.Fail(io.Key("image"), "a file name of the instruction images folder");
      io.Done();
      c.instructions.push_back(std::move(page));
    }
  } else {
    o.Fail("instructions", "missing");
  }
  c.quiz = ParseQuestions(o, "quiz", true);
  for (size_t i = 0; i < c.quiz.size(); ++i)
    if (c.quiz[i].instruction_page >= static_cast<int>(c.instructions.size()))
      o.Fail("quiz[" + std::to_string(i) + "].instruction_page", "no such instruction page");
  c.quiz_attempts = static_cast<int>(o.Int("quiz_attempts", 1, 10, 2));
  c.background_questions = ParseQuestions(o, "background_questions", false);
  c.post_round_questions = ParseQuestions(o, "post_round_questions", false);
  c.final_questions = ParseQuestions(o, "final_questions", false);
  if (const json* a = o.Get("attention")) {
    Obj ao(*a, source, "attention");
    c.attention.engagement_threshold = ao.Num("engagement_threshold", 0, 1, 0.25);
    c.attention.on_fail = ao.OneOf("on_fail", {"exclude", "keep"}, "exclude");
    ao.Done();
  }
  {
    const json& ls = o.Need("layouts");
    if (!ls.is_array() || ls.empty()) o.Fail("layouts", "must be a non-empty list");
    for (size_t i = 0; i < ls.size(); ++i) {
      Obj lo(ls[i], source, "layouts[" + std::to_string(i) + "]");
      LayoutQuota q;
      q.name = lo.Str("name");
      if (!overcooked::BundledLayoutText(q.name)) lo.Fail(lo.Key("name"), "unknown layout '" + q.name + "'");
      q.quota = static_cast<int>(lo.Int("quota", 0, 100000));
      if (const json* d = lo.Get("old_dynamics")) {
        if (!d->is_boolean()) lo.Fail(lo.Key("old_dynamics"), "must be true or false");
        q.old_dynamics = d->get<bool>();
      }
      lo.Done();
      for (const auto& other : c.layouts)
        if (other.name == q.name) lo.Fail(lo.Key("name"), "repeats '" + q.name + "'");
      c.layouts.push_back(std::move(q));
    }
  }
  {
    const json& as = o.Need("agents");
    if (!as.is_array() || as.size() < 2) o.Fail("agents", "must list at least two partner types");
    for (size_t i = 0; i < as.size(); ++i) {
      Obj ao(as[i], source, "agents[" + std::to_string(i) + "]");
      AgentType t;
      t.type = ao.Str("type", std::nullopt, 64);
      if (!ValidId(t.type)) ao.Fail(ao.Key("type"), "must be lower-case letters, digits, '-' and '_'");
      t.label = ao.Str("label", t.type, 100);
      const std::string pattern = ao.Str("pattern", "", 200);
      const json* per_layout = ao.Get("per_layout");
      if (pattern.empty() == (per_layout == nullptr))
        ao.Fail(ao.Key("pattern"), "give exactly one of 'pattern' (with 'seeds') and 'per_layout'");
      if (!pattern.empty()) {
        const json& seeds = ao.Need("seeds");
        if (!seeds.is_array() || seeds.empty()) ao.Fail(ao.Key("seeds"), "must be a non-empty list of integers");
        for (const auto& s : seeds) {
          if (!s.is_number_integer() || s.get<int64_t>() < 0 || s.get<int64_t>() > 1000)
            ao.Fail(ao.Key("seeds"), "must be integers from 0 to 1000");
          t.seeds.push_back(s.get<int>());
        }
        for (const auto& l : c.layouts)
          for (int k : t.seeds) t.agents[l.name].push_back(Expand(pattern, l.name, k));
      } else {
        Obj po(*per_layout, source, ao.Key("per_layout"));
        size_t n = 0;
        for (const auto& l : c.layouts) {
          auto names = po.Strings(l.name, true);
          if (names.empty()) po.Fail(po.Key(l.name), "needs at least one agent");
          if (n && names.size() != n) po.Fail(po.Key(l.name), "needs as many agents (seeds) as the other layouts");
          n = names.size();
          t.agents[l.name] = std::move(names);
        }
        po.Done();
        for (size_t k = 0; k < n; ++k) t.seeds.push_back(static_cast<int>(k));
      }
      ao.Done();
      if (c.FindType(t.type)) ao.Fail(ao.Key("type"), "repeats '" + t.type + "'");
      c.agents.push_back(std::move(t));
    }
  }
  c.design = o.OneOf("design", {"one_layout_per_participant", "both_layouts"}, c.design);
  if (const json* r = o.Get("rounds")) {
    Obj ro(*r, source, "rounds");
    c.round_steps = static_cast<int>(ro.Int("steps", 10, 2000, c.round_steps));
    if (const json* p = ro.Get("practice")) {
      if (!p->is_null()) {
        Obj pr(*p, source, "rounds.practice");
        StudyConfig::Practice practice;
        practice.layout = pr.Str("layout", practice.layout);
        if (!overcooked::BundledLayoutText(practice.layout))
          pr.Fail(pr.Key("layout"), "unknown layout '" + practice.layout + "'");
        practice.partner = pr.Str("partner", practice.partner, 200);
        practice.steps = static_cast<int>(pr.Int("steps", 10, 2000, practice.steps));
        practice.repeat_if_no_soup = pr.Bool("repeat_if_no_soup", practice.repeat_if_no_soup);
        pr.Done();
        c.practice = practice;
      }
    } else {
      c.practice = StudyConfig::Practice{};
    }
    ro.Done();
  } else {
    c.practice = StudyConfig::Practice{};
  }
  c.tick_ms = static_cast<int>(o.Int("tick_ms", 50, 2000, c.tick_ms));
  c.countdown_ms = static_cast<int>(o.Int("countdown_ms", 0, 10000, c.countdown_ms));
  c.order = o.OneOf("order", {"latin_square", "least_used_position", "random"}, c.order);
  c.seat = o.OneOf("seat", {"balanced", "random", "fixed"}, c.seat);
  c.fixed_seat = static_cast<int>(o.Int("fixed_seat", 0, 1, 0));
  c.seed = o.OneOf("seed", {"balanced", "uniform"}, c.seed);
  c.action_selection = o.OneOf("action_selection", {"sample", "argmax"}, c.action_selection);
  if (const json* in = o.Get("input")) {
    Obj io(*in, source, "input");
    c.queue_capacity = static_cast<int>(io.Int("queue_capacity", 1, 8, c.queue_capacity));
    c.hold_to_repeat = io.Bool("hold_to_repeat", c.hold_to_repeat);
    io.Done();
  }
  c.disconnect_grace_s = static_cast<int>(o.Int("disconnect_grace_s", 0, 600, c.disconnect_grace_s));
  c.on_interrupt = o.OneOf("on_interrupt", {"restart_round", "skip", "end_study"}, c.on_interrupt);
  c.pause_on_hidden = o.Bool("pause_on_hidden", c.pause_on_hidden);
  c.time_limit_min = static_cast<int>(o.Int("time_limit_min", 1, 600, c.time_limit_min));
  c.inactivity_min = static_cast<int>(o.Int("inactivity_min", 1, 600, c.inactivity_min));
  c.seed_base = static_cast<uint64_t>(o.Int("seed_base", 0, int64_t{1} << 53, 0));
  o.Str("$comment", "", 100000);  // free text for the reader of the file
  o.Done();
  if (c.design == "both_layouts" && c.order != "random" && c.order != "latin_square")
    o.Fail("order", "both_layouts supports latin_square and random");
  return c;
}

StudyConfig LoadStudyConfig(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError("cannot read study file " + path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ParseStudyConfig(ss.str(), path, fs::path(path).parent_path().string());
}

std::vector<std::string> ValidateStudy(const StudyConfig& c, const std::string& images_dir) {
  std::vector<std::string> problems;
  // A participant turned away (the study full when they reach the rounds, a technical problem)
  // must get a code to tell Prolific, as Prolific expects.
  if (!c.prolific.study_id.empty() && !c.prolific.codes.count("full") && !c.prolific.codes.count("technical_problem"))
    problems.push_back(
        "prolific.completion_codes: neither 'full' nor 'technical_problem' is set, so a participant turned away "
        "(study full, technical problem) would get no code");
  for (const auto& page : c.instructions)
    if (!page.image.empty() && !fs::is_regular_file(fs::path(images_dir) / page.image))
      problems.push_back("instruction image '" + page.image + "' is not in " + images_dir);
  auto check_agent = [&](const std::string& spec, const LayoutQuota* layout) {
    // A remote agent (`dds:<name>`) is run by a `goat worker`, perhaps on another machine: its
    // name is checked here only when this machine can build it too.
    const bool remote = spec.rfind("dds:", 0) == 0;
    const std::string name = remote ? spec.substr(4) : spec;
    if (remote && name.empty()) {
      problems.push_back("agent 'dds:' names no agent");
      return;
    }
    try {
      agents::MakeAgent(name);
    } catch (const std::exception& e) {
      if (remote) return;  // a worker's own agent
      problems.push_back("agent '" + name + "': " + e.what());
      return;
    }
    const std::string dir = agents::CheckpointDir(name);
    if (dir.empty() || !layout) return;
    try {
      std::ifstream in(fs::path(dir) / "config.json");
      json cfg = json::parse(in);
      const std::string trained_on = cfg.value("layout", "");
      if (trained_on != layout->name)
        problems.push_back("agent '" + name + "' was trained on " + trained_on + ", not " + layout->name);
      const bool old = cfg.value("old_dynamics", false);
      if (layout->old_dynamics && *layout->old_dynamics != old)
        problems.push_back("agent '" + name + "' was trained with " + (old ? "old" : "new") +
                           " dynamics, but the study plays " + layout->name + " with " +
                           (*layout->old_dynamics ? "old" : "new") + " dynamics");
    } catch (const std::exception& e) {
      problems.push_back("agent '" + name + "': cannot read its config.json: " + e.what());
    }
  };
  for (const auto& t : c.agents)
    for (const auto& l : c.layouts) {
      auto it = t.agents.find(l.name);
      if (it == t.agents.end()) continue;
      for (const auto& name : it->second) check_agent(name, &l);
    }
  if (c.practice) check_agent(c.practice->partner, nullptr);
  return problems;
}

}  // namespace goat::server::study
