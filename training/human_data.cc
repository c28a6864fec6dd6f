#include "training/human_data.h"

#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "game/action_json.h"
#include "game/check.h"
#include "game/literal.h"
#include "game/state_json.h"

namespace goat::training {
namespace ov = goat::overcooked;
using nlohmann::json;

namespace {

bool EndsWith(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

// A cell holding JSON or a Python literal (True/False, single quotes).
Value ParseCell(const std::string& text, const std::string& where) {
  try {
    return ParseLiteral(text, Syntax::kJson, where);
  } catch (const InputError&) {
    return ParseLiteral(text, Syntax::kPython, where);
  }
}

std::string Scalar(const json& j) { return j.is_string() ? j.get<std::string>() : j.dump(); }

// The same document as the engine's literal Value, converted in place (no second parse).
Value ToValue(const json& j) {
  switch (j.type()) {
    case json::value_t::boolean: return Value::Bool(j.get<bool>());
    case json::value_t::number_integer: return Value::Int(j.get<int64_t>());
    case json::value_t::number_unsigned: return Value::Int(static_cast<int64_t>(j.get<uint64_t>()));
    case json::value_t::number_float: return Value::Float(j.get<double>());
    case json::value_t::string: return Value::String(j.get<std::string>());
    case json::value_t::array: {
      Value::List l;
      l.reserve(j.size());
      for (const json& e : j) l.push_back(ToValue(e));
      return Value::MakeList(std::move(l));
    }
    case json::value_t::object: {
      Value::Dict d;
      d.reserve(j.size());
      for (const auto& [k, e] : j.items()) d.emplace_back(k, ToValue(e));
      return Value::MakeDict(std::move(d));
    }
    default: return Value::Null();
  }
}

// A state cell, with errors prefixed by where it came from.
ov::State ReadState(const ov::Layout& L, const Value& v, const std::string& where) {
  try {
    return ov::StateFromValue(L, v);
  } catch (const InputError& e) {
    throw InputError(where + ": " + e.what());
  }
}

ov::Layout LoadLayout(const std::string& name, bool old_dynamics) {
  return ov::Layout::Load(name, ov::LayoutOptions{old_dynamics});
}

// Whether a layout can be played with the old dynamics at all (every order of 3 ingredients; the
// 2020 study's counter_circuit has tomato orders of other sizes).
bool OldDynamicsAllowed(const std::string& name) {
  try {
    LoadLayout(name, true);
    return true;
  } catch (const InputError&) {
    return false;
  }
}

// Validates under the requested dynamics, or under auto picks the dynamics with fewer mismatches
// (old first: the 2019 data is old-dynamics; new only where old is impossible).
void ValidateWith(HumanTrial& t, Dynamics d, std::optional<bool> file_old) {
  if (d == Dynamics::kAuto && !file_old && !OldDynamicsAllowed(t.layout)) file_old = false;
  if (d == Dynamics::kOld || d == Dynamics::kNew || file_old) {
    t.old_dynamics = d == Dynamics::kAuto ? *file_old : d == Dynamics::kOld;
    Validate(LoadLayout(t.layout, t.old_dynamics), t);
    return;
  }
  HumanTrial other = t;
  t.old_dynamics = true;
  Validate(LoadLayout(t.layout, true), t);
  if (t.mismatch_steps.empty()) return;
  other.old_dynamics = false;
  Validate(LoadLayout(other.layout, false), other);
  if (other.mismatch_steps.size() < t.mismatch_steps.size()) t = std::move(other);
}

std::vector<HumanTrial> ReadJsonl(const std::string& path, const std::string& text, const ImportOptions& o) {
  std::vector<HumanTrial> out;
  std::istringstream in(text);
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = path + ":" + std::to_string(lineno);
    const json g = json::parse(line, nullptr, false);
    if (g.is_discarded() || !g.is_object()) throw InputError(where + ": not a JSON object");
    for (const char* k : {"states", "joint_actions"})
      if (!g.contains(k) || !g[k].is_array()) throw InputError(where + ": missing list \"" + k + "\"");
    HumanTrial t;
    t.source = path;
    t.trial_id = g.contains("trial_id") ? Scalar(g["trial_id"]) : std::to_string(lineno);
    if (const auto it = g.find("layout_name"); it != g.end() && it->is_string()) t.study_layout = it->get<std::string>();
    t.layout = !o.layout.empty() ? o.layout
               : g.contains("engine_layout_name") ? g["engine_layout_name"].get<std::string>()
                                                  : EngineLayoutName(t.study_layout);
    if (t.layout.empty()) throw InputError(where + ": no layout name (use --layout)");
    if (g.contains("player_0_id")) t.player_ids[0] = Scalar(g["player_0_id"]);
    if (g.contains("player_1_id")) t.player_ids[1] = Scalar(g["player_1_id"]);
    std::optional<bool> file_old;
    if (g.contains("replay_check") && g["replay_check"].contains("old_dynamics"))
      file_old = g["replay_check"]["old_dynamics"].get<bool>();
    else if (g.contains("old_dynamics") && g["old_dynamics"].is_boolean())
      file_old = g["old_dynamics"].get<bool>();
    const size_t n = g["states"].size();
    if (g["joint_actions"].size() != n)
      throw InputError(where + ": " + std::to_string(g["joint_actions"].size()) + " joint actions for " +
                       std::to_string(n) + " states");
    // States need a layout to be read; its dynamics do not matter for parsing.
    const ov::Layout L = LoadLayout(t.layout, file_old.value_or(true) && OldDynamicsAllowed(t.layout));
    for (size_t k = 0; k < n; ++k) {
      const std::string w = where + ": states[" + std::to_string(k) + "]";
      t.states.push_back(ReadState(L, ToValue(g["states"][k]), w));
      const std::vector<uint8_t> ja = ov::JointActionFromValue(ToValue(g["joint_actions"][k]), 2,
                                                               where + ": joint_actions[" + std::to_string(k) + "]");
      t.actions.push_back({ja[0], ja[1]});
      double r = 0;
      if (g.contains("recorded_rewards")) r = g["recorded_rewards"].at(k).get<double>();
      else if (g.contains("rewards")) r = g["rewards"].at(k).get<double>();
      t.recorded_rewards.push_back(r);
    }
    ValidateWith(t, o.dynamics, file_old);
    out.push_back(std::move(t));
  }
  return out;
}

std::vector<HumanTrial> ReadCsv(const std::string& path, const std::string& text, const ImportOptions& o) {
  std::vector<std::vector<std::string>> rows = ParseCsv(text, path);
  if (rows.empty()) throw InputError(path + ": empty CSV");
  std::map<std::string, size_t> col;
  for (size_t i = 0; i < rows[0].size(); ++i) col[rows[0][i]] = i;
  for (const char* k : {"state", "joint_action", "trial_id"})
    if (!col.count(k)) throw InputError(path + ": no \"" + std::string(k) + "\" column");
  if (!col.count("layout_name") && o.layout.empty())
    throw InputError(path + ": no \"layout_name\" column (use --layout)");
  auto cell = [&](const std::vector<std::string>& r, const std::string& k) -> std::string {
    auto it = col.find(k);
    return it == col.end() || it->second >= r.size() ? std::string() : r[it->second];
  };
  // Rows grouped by trial in order of first appearance, each trial in cur_gameloop order.
  std::vector<std::string> order;
  std::map<std::string, std::vector<size_t>> by_trial;
  for (size_t i = 1; i < rows.size(); ++i) {
    if (rows[i].size() == 1 && rows[i][0].empty()) continue;
    if (rows[i].size() != rows[0].size())
      throw InputError(path + ": record " + std::to_string(i + 1) + " has " + std::to_string(rows[i].size()) +
                       " fields, the header " + std::to_string(rows[0].size()));
    const std::string id = cell(rows[i], "trial_id");
    if (!by_trial.count(id)) order.push_back(id);
    by_trial[id].push_back(i);
  }
  auto loop = [&](size_t i) {
    const std::string s = cell(rows[i], "cur_gameloop");
    return s.empty() ? 0.0 : std::atof(s.c_str());
  };
  std::vector<HumanTrial> out;
  for (const std::string& id : order) {
    std::vector<size_t>& idx = by_trial[id];
    std::stable_sort(idx.begin(), idx.end(), [&](size_t a, size_t b) { return loop(a) < loop(b); });
    HumanTrial t;
    t.source = path;
    t.trial_id = id;
    t.study_layout = cell(rows[idx[0]], "layout_name");
    t.layout = !o.layout.empty() ? o.layout : EngineLayoutName(t.study_layout);
    t.player_ids[0] = cell(rows[idx[0]], "player_0_id");
    t.player_ids[1] = cell(rows[idx[0]], "player_1_id");
    const ov::Layout L = LoadLayout(t.layout, o.dynamics != Dynamics::kNew && OldDynamicsAllowed(t.layout));
    for (size_t i : idx) {
      const std::string where = path + ": record " + std::to_string(i + 1);
      t.states.push_back(ReadState(L, ParseCell(cell(rows[i], "state"), where + " state"), where + " state"));
      t.actions.push_back(ParseJointAction(cell(rows[i], "joint_action"), where + " joint_action"));
      const std::string r = cell(rows[i], "reward");
      t.recorded_rewards.push_back(r.empty() ? 0.0 : std::atof(r.c_str()));
    }
    ValidateWith(t, o.dynamics, std::nullopt);
    out.push_back(std::move(t));
  }
  return out;
}

json ListOf(const std::vector<double>& v) {
  json j = json::array();
  for (double x : v) j.push_back(x);
  return j;
}

}  // namespace

bool HumanTrial::Verified(size_t k) const {
  return k + 1 < states.size() && !std::binary_search(mismatch_steps.begin(), mismatch_steps.end(), static_cast<int>(k));
}

std::string EngineLayoutName(const std::string& study_name) {
  static const std::map<std::string, std::string> kNames = {
      {"random0", "forced_coordination"}, {"random1", "coordination_ring"},
      {"random3", "counter_circuit_o_1order"}};
  auto it = kNames.find(study_name);
  return it == kNames.end() ? study_name : it->second;
}

void Validate(const ov::Layout& layout, HumanTrial& t) {
  const size_t n = t.states.size();
  t.engine_rewards.assign(n, 0);
  t.mismatch_steps.clear();
  t.chained_first_mismatch = -1;
  t.engine_total = t.recorded_total = 0;
  t.reward_ratios.clear();
  t.reward_steps_equal = true;
  if (n == 0) return;
  ov::State chained = t.states[0];
  for (size_t k = 0; k + 1 < n; ++k) {
    ov::StepResult r, rc;
    const ov::State next = ov::Step(layout, t.states[k], t.actions[k].data(), r);
    if (!ov::RecordedStateDiff(next, t.states[k + 1]).empty()) t.mismatch_steps.push_back(static_cast<int>(k));
    if (t.chained_first_mismatch < 0) {
      ov::StepInPlace(layout, chained, t.actions[k].data(), rc);
      if (!ov::RecordedStateDiff(chained, t.states[k + 1]).empty()) t.chained_first_mismatch = static_cast<int>(k);
    }
    double engine = 0;
    for (int p = 0; p < layout.num_players(); ++p) engine += r.sparse[p];
    t.engine_rewards[k] = engine;
    t.engine_total += engine;
    const double rec = t.recorded_rewards[k];
    if ((engine > 0) != (rec > 0)) t.reward_steps_equal = false;
    if (engine > 0 && rec > 0) {
      const double ratio = rec / engine;
      bool seen = false;
      for (double x : t.reward_ratios) seen |= std::fabs(x - ratio) < 1e-9;
      if (!seen) t.reward_ratios.push_back(ratio);
    }
  }
  for (double r : t.recorded_rewards) t.recorded_total += r;
  if (t.reward_ratios.size() > 1) t.reward_steps_equal = false;
}

std::string TrialReportJson(const HumanTrial& t) {
  json j = {{"source", t.source},
            {"trial_id", t.trial_id},
            {"layout", t.layout},
            {"old_dynamics", t.old_dynamics},
            {"n_steps", t.states.size()},
            {"stepwise_mismatch_steps", t.mismatch_steps},
            {"chained_replay_first_mismatch", t.chained_first_mismatch < 0 ? json(nullptr) : json(t.chained_first_mismatch)},
            {"engine_sparse_total", t.engine_total},
            {"recorded_reward_total", t.recorded_total},
            {"recorded_over_engine_reward_ratio", ListOf(t.reward_ratios)},
            {"reward_steps_equal_up_to_ratio", t.reward_steps_equal}};
  return j.dump();
}

std::string TrialJson(const ov::Layout& layout, const HumanTrial& t) {
  json j = {{"source", t.source},
            {"trial_id", t.trial_id},
            {"layout_name", t.study_layout},
            {"engine_layout_name", t.layout},
            {"player_0_id", t.player_ids[0]},
            {"player_1_id", t.player_ids[1]},
            {"old_dynamics", t.old_dynamics},
            {"n_steps", t.states.size()}};
  json states = json::array(), actions = json::array();
  for (const ov::State& s : t.states) states.push_back(json::parse(ov::StateToJson(layout, s)));
  for (const auto& a : t.actions) actions.push_back({a[0], a[1]});
  j["states"] = std::move(states);
  j["joint_actions"] = std::move(actions);
  j["rewards"] = ListOf(t.engine_rewards);  // engine scale (20 per soup)
  j["recorded_rewards"] = ListOf(t.recorded_rewards);
  j["replay_check"] = json::parse(TrialReportJson(t));
  return j.dump();
}

std::array<uint8_t, 2> ParseJointAction(const std::string& text, const std::string& where) {
  const std::vector<uint8_t> ja = ov::JointActionFromValue(ParseCell(text, where), 2, where);
  return {ja[0], ja[1]};
}

std::vector<std::vector<std::string>> ParseCsv(const std::string& text, const std::string& source) {
  std::vector<std::vector<std::string>> rows;
  std::vector<std::string> row;
  std::string field;
  bool quoted = false, any = false;
  int line = 1;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (quoted) {
      if (c == '"') {
        if (i + 1 < text.size() && text[i + 1] == '"') {
          field += '"';
          ++i;
        } else {
          quoted = false;
        }
      } else {
        if (c == '\n') ++line;
        field += c;
      }
      continue;
    }
    if (c == '"') {
      if (!field.empty()) throw InputError(source + ":" + std::to_string(line) + ": quote inside an unquoted field");
      quoted = any = true;
    } else if (c == ',') {
      row.push_back(std::move(field));
      field.clear();
      any = true;
    } else if (c == '\n' || c == '\r') {
      if (c == '\r' && i + 1 < text.size() && text[i + 1] == '\n') ++i;
      if (any || !field.empty()) {
        row.push_back(std::move(field));
        rows.push_back(std::move(row));
      }
      field.clear();
      row.clear();
      any = false;
      ++line;
    } else {
      field += c;
      any = true;
    }
  }
  if (quoted) throw InputError(source + ": unterminated quoted field");
  if (any || !field.empty()) {
    row.push_back(std::move(field));
    rows.push_back(std::move(row));
  }
  return rows;
}

std::string ReadMaybeGzip(const std::string& path) {
  std::string text;
  if (EndsWith(path, ".gz")) {
    gzFile f = gzopen(path.c_str(), "rb");
    if (!f) throw InputError(path + ": cannot open");
    char buf[1 << 16];
    int n;
    while ((n = gzread(f, buf, sizeof buf)) > 0) text.append(buf, static_cast<size_t>(n));
    const bool bad = n < 0;
    gzclose(f);
    if (bad) throw InputError(path + ": not a valid gzip file");
    return text;
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<HumanTrial> ReadHumanData(const std::string& path, const ImportOptions& options) {
  const std::string text = ReadMaybeGzip(path);
  std::string base = EndsWith(path, ".gz") ? path.substr(0, path.size() - 3) : path;
  if (EndsWith(base, ".csv")) return ReadCsv(path, text, options);
  if (EndsWith(base, ".jsonl") || EndsWith(base, ".json")) return ReadJsonl(path, text, options);
  throw InputError(path + ": expected a .csv, .jsonl or .jsonl.gz file");
}

}  // namespace goat::training
