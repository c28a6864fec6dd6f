#include "server/store/export.h"

#include <cstring>

#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>

#include "game/check.h"

namespace goat::server::store {

using nlohmann::json;
namespace fs = std::filesystem;

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",;\"\t\n\r") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + "\"";
}

std::string InertText(const std::string& s) {
  std::string out;
  out.reserve(s.size() + 2);
  bool cell_start = true;  // the start of the value, or just after a separator a reader may split at
  for (char c : s) {
    if (cell_start && std::strchr("=+-@", c) && c != '\0') out += '\'';
    out += c;
    cell_start = std::strchr(",;\t\n\r", c) && c != '\0';
  }
  if (!out.empty() && (out[0] == '\t' || out[0] == '\r')) out.insert(0, 1, '\'');
  return out;
}

namespace {

void CsvRow(std::ofstream& out, const std::vector<std::string>& cells) {
  for (size_t i = 0; i < cells.size(); ++i) out << (i ? "," : "") << CsvField(cells[i]);
  out << "\n";
}

std::string Py(bool b) { return b ? "True" : "False"; }

std::string Num(const json& v) {
  if (v.is_null()) return "";
  if (v.is_number_float()) {
    const double d = v.get<double>();
    if (d == static_cast<double>(static_cast<int64_t>(d))) return std::to_string(static_cast<int64_t>(d));
  }
  return v.dump();
}

std::ofstream Open(const ExportOptions& o, const std::string& name, ExportSummary* s) {
  const fs::path p = fs::path(o.out_dir) / name;
  std::ofstream out(p);
  if (!out) throw InputError("cannot write " + p.string());
  s->files.push_back(p.string());
  return out;
}

}  // namespace

const std::vector<std::string>& StandardStepColumns() {
  static const std::vector<std::string> kCols = {
      "state", "joint_action", "reward", "score", "time_left", "time_elapsed", "cur_gameloop", "layout",
      "layout_name", "trial_id", "player_0_id", "player_1_id", "player_0_is_human", "player_1_is_human"};
  return kCols;
}

ExportSummary ExportStudy(Db& db, const ExportOptions& o) {
  ExportSummary s;
  std::error_code ec;
  fs::create_directories(o.out_dir, ec);
  const std::string who = o.include_test ? "1" : "p.is_test = 0";
  const std::string which = o.include_incomplete ? "t.status IN ('complete', 'interrupted')" : "t.status = 'complete'";
  // Trials (with their participant's flags).
  std::vector<json> trials;
  {
    Stmt q(db, "SELECT t.id, t.participant_id, t.round, t.kind, t.attempt, t.layout, t.old_dynamics, t.horizon, "
               "t.tick_ms, t.human_seat, t.agent_type, t.agent, t.agent_seed, t.game_seed, t.position, t.plan_row, "
               "t.status, t.started_at, COALESCE(t.ended_at, ''), COALESCE(t.end_reason, ''), t.steps, t.score, t.meta, "
               "COALESCE(p.exclusion, '') FROM trials t JOIN participants p ON p.id = t.participant_id "
               "WHERE t.study_id = ? AND " + who + " AND " + which + " ORDER BY t.started_at");
    q.Bind(1, o.study);
    while (q.Step()) {
      trials.push_back({{"trial_id", q.Text(0)}, {"participant_id", q.Text(1)}, {"round", q.Int(2)},
                        {"kind", q.Text(3)}, {"attempt", q.Int(4)}, {"layout_name", q.Text(5)},
                        {"old_dynamics", q.Int(6) != 0}, {"horizon", q.Int(7)}, {"tick_ms", q.Int(8)},
                        {"human_seat", q.Int(9)}, {"agent_type", q.Text(10)}, {"agent", q.Text(11)},
                        {"agent_seed", q.Int(12)}, {"game_seed", q.Int(13)}, {"position", q.Int(14)},
                        {"plan_row", q.Int(15)}, {"status", q.Text(16)}, {"started_at", q.Text(17)},
                        {"ended_at", q.Text(18)}, {"end_reason", q.Text(19)}, {"steps", q.Int(20)},
                        {"score", q.Real(21)}, {"extra", json::parse(q.Text(22), nullptr, false)},
                        {"exclusion", q.Text(23)}});
    }
  }
  std::ofstream steps_csv, trials_jsonl;
  std::vector<std::string> step_cols = StandardStepColumns();
  if (!o.strict_schema) {
    for (const char* c : {"t", "sparse_r_by_agent", "events", "human_seat", "human_input", "human_input_age_ms",
                          "agent_ms", "agent_deadline_missed", "tick_late_ms", "cur_gameloop_total", "score_total",
                          "button_press", "button_press_total", "button_presses_per_timestep",
                          "button_presses_per_timstep", "timesteps_since_interact"})
      step_cols.push_back(c);
  }
  if (o.csv) {
    steps_csv = Open(o, "steps.csv", &s);
    CsvRow(steps_csv, step_cols);
  }
  if (o.jsonl) trials_jsonl = Open(o, "trials.jsonl", &s);
  Stmt st(db, "SELECT record FROM steps WHERE trial_id = ? ORDER BY t");
  for (const json& t : trials) {
    std::vector<json> records;
    st.Bind(1, t["trial_id"].get<std::string>());
    while (st.Step()) records.push_back(json::parse(st.Text(0)));
    st.Reset();
    ++s.trials;
    s.steps += static_cast<int>(records.size());
    const int human = t["human_seat"].get<int>();
    int presses_total = 0;
    for (const auto& r : records) presses_total += r["joint_action_codes"][human].get<int>() != 4;
    const double final_score = records.empty() ? 0.0 : records.back()["score"].get<double>();
    if (o.csv) {
      int presses = 0, since_interact = 0;
      for (const auto& r : records) {
        const int a = r["joint_action_codes"][human].get<int>();
        const bool press = a != 4;
        presses += press;
        since_interact = a == 5 ? 0 : since_interact + 1;
        std::vector<std::string> row = {r["state"].dump(), r["joint_action"].dump(), Num(r["reward"]), Num(r["score"]),
                                        Num(r["time_left"]), Num(r["time_elapsed"]), Num(r["cur_gameloop"]),
                                        r["layout"].dump(), r["layout_name"].get<std::string>(),
                                        r["trial_id"].get<std::string>(), r["player_0_id"].get<std::string>(),
                                        r["player_1_id"].get<std::string>(), Py(r["player_0_is_human"].get<bool>()),
                                        Py(r["player_1_is_human"].get<bool>())};
        if (!o.strict_schema) {
          const std::vector<std::string> extra = {
              Num(r["t"]), r["sparse_r_by_agent"].dump(), r["events"].dump(), std::to_string(human),
              r.value("human_input", json::array()).dump(), r.value("human_input_age_ms", json::array()).dump(),
              r.value("agent_ms", json::array()).dump(), Py(r.value("agent_deadline_missed", false)),
              Num(r["tick_late_ms"]), std::to_string(records.size()), Num(json(final_score)), press ? "1" : "0",
              std::to_string(presses_total),
              Num(json(records.empty() ? 0.0 : static_cast<double>(presses_total) / records.size())),
              Num(json(records.empty() ? 0.0 : static_cast<double>(presses_total) / records.size())),
              std::to_string(since_interact)};
          row.insert(row.end(), extra.begin(), extra.end());
        }
        CsvRow(steps_csv, row);
      }
    }
    if (o.jsonl) {
      json states = json::array(), actions = json::array(), rewards = json::array(), scores = json::array(),
           loop = json::array(), left = json::array(), elapsed = json::array();
      for (const auto& r : records) {
        states.push_back(r["state"]);
        actions.push_back(r["joint_action_codes"]);
        rewards.push_back(r["reward"]);
        scores.push_back(r["score"]);
        loop.push_back(r["cur_gameloop"]);
        left.push_back(r["time_left"]);
        elapsed.push_back(r["time_elapsed"]);
      }
      json terrain = records.empty() ? json::array() : records.front()["layout"];
      json rows = json::array();
      for (const auto& row : terrain) {
        std::string line;
        for (const auto& c : row) line += c.get<std::string>();
        rows.push_back(line);
      }
      json meta = t;
      meta["button_presses"] = presses_total;
      meta["button_presses_per_timestep"] = records.empty() ? 0.0 : static_cast<double>(presses_total) / records.size();
      json line = {{"source", "goat-overcooked-study"},
                   {"year", 2026},
                   {"split", o.study},
                   {"layout_name", t["layout_name"]},
                   {"engine_layout_name", t["layout_name"]},
                   {"trial_id", t["trial_id"]},
                   {"player_0_id", records.empty() ? "" : records.front()["player_0_id"]},
                   {"player_1_id", records.empty() ? "" : records.front()["player_1_id"]},
                   {"player_0_is_human", human == 0},
                   {"player_1_is_human", human == 1},
                   {"layout", rows},
                   {"old_dynamics", t["old_dynamics"]},
                   {"n_steps", records.size()},
                   {"cur_gameloop", loop},
                   {"joint_actions", actions},
                   {"rewards", rewards},
                   {"scores", scores},
                   {"score_total", final_score},
                   {"time_left", left},
                   {"time_elapsed", elapsed},
                   {"states", states},
                   {"meta", meta}};
      trials_jsonl << line.dump() << "\n";
    }
  }
  if (o.csv) {
    auto tc = Open(o, "trials.csv", &s);
    const std::vector<std::string> cols = {"trial_id", "participant_id", "round", "kind", "attempt", "layout_name",
                                           "old_dynamics", "horizon", "tick_ms", "human_seat", "agent_type", "agent",
                                           "agent_seed", "game_seed", "position", "plan_row", "status", "started_at",
                                           "ended_at", "end_reason", "steps", "score", "exclusion"};
    CsvRow(tc, cols);
    for (const json& t : trials) {
      std::vector<std::string> row;
      for (const auto& c : cols) row.push_back(t[c].is_string() ? t[c].get<std::string>() : t[c].is_boolean() ? Py(t[c].get<bool>()) : Num(t[c]));
      CsvRow(tc, row);
    }
    auto pc = Open(o, "participants.csv", &s);
    CsvRow(pc, {"participant_id", "status", "outcome", "stage", "round", "is_test", "created_at", "consented_at",
                "ended_at", "quiz_attempts", "exclusion", "withdraw_delete", "plan"});
    Stmt p(db, "SELECT id, status, COALESCE(outcome, ''), stage, round, is_test, created_at, COALESCE(consented_at, ''), "
               "COALESCE(ended_at, ''), quiz_attempts, COALESCE(exclusion, ''), COALESCE(withdraw_delete, ''), "
               "COALESCE(plan, '') FROM participants p WHERE study_id = ? AND " + who + " ORDER BY created_at");
    p.Bind(1, o.study);
    while (p.Step()) {
      ++s.participants;
      std::vector<std::string> row;
      for (int i = 0; i < 13; ++i) row.push_back(p.Text(i));
      CsvRow(pc, row);
    }
    auto ac = Open(o, "answers.csv", &s);
    CsvRow(ac, {"participant_id", "page", "question_id", "value", "answered_at"});
    Stmt a(db, "SELECT a.participant_id, a.page, a.question_id, a.value, a.answered_at FROM answers a JOIN participants p "
               "ON p.id = a.participant_id WHERE p.study_id = ? AND " + who + " ORDER BY a.participant_id, a.answered_at");
    a.Bind(1, o.study);
    while (a.Step()) CsvRow(ac, {a.Text(0), a.Text(1), a.Text(2), InertText(a.Text(3)), a.Text(4)});
    if (o.include_prolific_ids) {
      auto bc = Open(o, "bonus.csv", &s);
      CsvRow(bc, {"prolific_pid", "participant_id", "total_score"});
      Stmt b(db, "SELECT r.prolific_pid, p.id, COALESCE((SELECT SUM(score) FROM trials t WHERE t.participant_id = p.id AND "
                 "t.kind = 'main' AND t.status = 'complete'), 0) FROM participants p JOIN prolific r ON r.participant_id = p.id "
                 "WHERE p.study_id = ? AND p.status = 'completed' AND " + who);
      b.Bind(1, o.study);
      while (b.Step()) CsvRow(bc, {b.Text(0), b.Text(1), Num(json(b.Real(2)))});
    }
  }
  return s;
}

}  // namespace goat::server::store
