// goat simulate: the engine's external test surface (docs/DESIGN.md). Reads joint actions as JSON
// lines on stdin and writes one JSON line per step.
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "game/check.h"
#include "game/encodings.h"
#include "game/env.h"
#include "game/state_json.h"

namespace goat::cli {

namespace {

using namespace goat::overcooked;

struct SimulateArgs {
  std::string layout;
  bool old_dynamics = false;
  int horizon = 400;
  std::string start_state;
  std::string encodings;
  bool emit_start = false;
};

struct Encodings {
  bool lossless = false, featurize = false, counter_goals = false, phi = false;
};

Encodings ParseEncodings(const std::string& list, const Layout& layout) {
  Encodings e;
  std::stringstream ss(list);
  std::string item;
  while (std::getline(ss, item, ',')) {
    if (item.empty()) continue;
    if (item == "lossless") {
      e.lossless = true;
    } else if (item == "featurize") {
      e.featurize = true;
    } else if (item == "featurize_counter_goals") {
      e.counter_goals = true;
    } else if (item == "phi") {
      e.phi = true;
    } else {
      throw InputError("--encodings: unknown encoding '" + item +
                       "' (known: lossless, featurize, featurize_counter_goals, phi)");
    }
  }
  if (e.lossless && layout.num_players() != 2)
    throw InputError("--encodings lossless: the lossless encoding needs 2 players; layout '" +
                     layout.name() + "' has " + std::to_string(layout.num_players()));
  return e;
}

void AppendNumbers(std::string& out, const std::vector<float>& v, size_t begin, size_t end) {
  out += '[';
  for (size_t k = begin; k < end; ++k) {
    if (k > begin) out += ',';
    AppendJsonNumber(out, v[k]);
  }
  out += ']';
}

void AppendEncodings(std::string& out, const Layout& L, const State& s, int horizon,
                     const Encodings& e, std::vector<float>& buf) {
  const int n = L.num_players();
  if (e.lossless) {
    const size_t per = LosslessSize(L);
    buf.resize(2 * per);
    EncodeLosslessBoth(L, s, horizon, buf.data());
    out += ",\"lossless\":[";
    for (int i = 0; i < 2; ++i) {
      if (i) out += ',';
      out += "{\"shape\":[" + std::to_string(L.width()) + "," + std::to_string(L.height()) +
             ",26],\"data\":";
      AppendNumbers(out, buf, i * per, (i + 1) * per);
      out += '}';
    }
    out += ']';
  }
  for (int mode = 0; mode < 2; ++mode) {
    if (!(mode == 0 ? e.featurize : e.counter_goals)) continue;
    const size_t per = static_cast<size_t>(FeaturizeSize(n));
    buf.resize(n * per);
    Featurize(L, s, mode == 0 ? FeatureMode::kDefault : FeatureMode::kCounterGoals, buf.data());
    out += mode == 0 ? ",\"featurize\":[" : ",\"featurize_counter_goals\":[";
    for (int i = 0; i < n; ++i) {
      if (i) out += ',';
      AppendNumbers(out, buf, i * per, (i + 1) * per);
    }
    out += ']';
  }
  if (e.phi) {
    out += ",\"phi\":";
    char tmp[40];
    std::snprintf(tmp, sizeof tmp, "%.17g", Potential(L, s));
    out += tmp;
  }
}

void AppendPerAgent(std::string& out, const char* key, const std::array<double, kMaxPlayers>& v,
                    int n) {
  out += ",\"";
  out += key;
  out += "\":[";
  for (int i = 0; i < n; ++i) {
    if (i) out += ',';
    AppendJsonNumber(out, v[i]);
  }
  out += ']';
}

// Parses one input line into a joint action; throws InputError with the problem.
std::vector<uint8_t> ParseJointAction(const std::string& line, const Layout& L) {
  Value v = ParseLiteral(line, Syntax::kJson, "input");
  if (!v.is_list())
    throw InputError("expected a JSON list of " + std::to_string(L.num_players()) +
                     " actions like [0, 4], got " + Value::KindName(v.kind()));
  std::vector<int64_t> acts;
  for (const auto& a : v.as_list()) {
    if (!a.is_int())
      throw InputError(std::string("actions must be integers 0..5, got ") +
                       Value::KindName(a.kind()));
    acts.push_back(a.as_int());
  }
  ValidateJointAction(L, acts);
  return std::vector<uint8_t>(acts.begin(), acts.end());
}

constexpr size_t kMaxLine = 1 << 16;
constexpr std::streamsize kMaxStateFile = 64 << 20;

// getline that stops storing after `limit` + 1 bytes (the rest of the line is skipped), so a
// stream without line breaks cannot exhaust memory.
bool ReadLine(std::istream& in, std::string& line, size_t limit) {
  line.clear();
  int c;
  bool any = false;
  while ((c = in.get()) != EOF) {
    any = true;
    if (c == '\n') return true;
    if (line.size() <= limit) line.push_back(static_cast<char>(c));
  }
  return any;
}

int RunSimulate(const SimulateArgs& a) {
  LayoutOptions opts;
  if (a.old_dynamics) opts.old_dynamics = true;
  Layout layout = Layout::Load(a.layout, opts);
  if (a.horizon <= 0) throw InputError("--horizon must be positive");
  State start = layout.start_state();
  if (!a.start_state.empty()) {
    std::ifstream in(a.start_state, std::ios::binary);
    if (!in) throw InputError("--start-state: cannot open '" + a.start_state + "'");
    in.seekg(0, std::ios::end);
    if (in.tellg() > kMaxStateFile)
      throw InputError("--start-state: '" + a.start_state + "' is larger than 64 MiB");
    in.seekg(0);
    std::stringstream ss;
    ss << in.rdbuf();
    try {
      start = StateFromJson(layout, ss.str(), a.start_state);
    } catch (const InputError& e) {
      throw InputError("--start-state " + a.start_state + ": " + e.what());
    }
  }
  Encodings enc = ParseEncodings(a.encodings, layout);
  Env env(layout, a.horizon, &start);
  const int n = layout.num_players();
  std::string out;
  std::vector<float> buf;
  if (a.emit_start) {
    out = "{\"start\":true,\"t\":null,\"state\":";
    AppendStateJson(out, layout, env.state(), StateFormat::kPackage);
    AppendEncodings(out, layout, env.state(), a.horizon, enc, buf);
    out += "}\n";
    std::fwrite(out.data(), 1, out.size(), stdout);
    std::fflush(stdout);
  }
  std::string line;
  long line_no = 0;
  while (ReadLine(std::cin, line, kMaxLine)) {
    ++line_no;
    if (line.size() > kMaxLine) {
      std::fprintf(
          stderr,
          "goat simulate: line %ld: longer than %zu bytes; a joint action is a short JSON list\n",
          line_no, kMaxLine);
      return 2;
    }
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    int t = env.state().timestep;
    const StepResult* r;
    try {
      std::vector<uint8_t> ja = ParseJointAction(line, layout);
      r = &env.Step(ja.data());
    } catch (const InputError& e) {
      std::fprintf(stderr, "goat simulate: line %ld: %s\n", line_no, e.what());
      return 2;
    }
    out.clear();
    out += "{\"t\":";
    AppendJsonInt(out, t);
    out += ",\"state\":";
    AppendStateJson(out, layout, env.state(), StateFormat::kPackage);
    AppendPerAgent(out, "sparse_r_by_agent", r->sparse, n);
    AppendPerAgent(out, "shaped_r_by_agent", r->shaped, n);
    out += ",\"events\":";
    AppendEventsJson(out, *r, n);
    AppendEncodings(out, layout, env.state(), a.horizon, enc, buf);
    out += "}\n";
    std::fwrite(out.data(), 1, out.size(), stdout);
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace

Runner RegisterSimulate(CLI::App& app) {
  auto args = std::make_shared<SimulateArgs>();
  CLI::App* sub = app.add_subcommand(
      "simulate", "Step the engine with joint actions from stdin; one JSON line per step");
  sub->footer(
      "Step the engine with joint actions read as JSON lines from stdin ([a0, a1], actions 0..5 "
      "= N, S, E, W, STAY, INTERACT); write one JSON line per step: t, state (overcooked_ai "
      "to_dict of the state after the step), sparse_r_by_agent, shaped_r_by_agent, events (only "
      "those that fired) and the requested encodings of the state after the step. A bad line is "
      "reported with its line number on stderr and exit status 2.");
  sub->add_option("--layout", args->layout, "bundled layout name or path to a .layout file")
      ->required();
  sub->add_flag("--old-dynamics", args->old_dynamics,
                "old cooking rules: a pot starts cooking by itself with 3 ingredients");
  sub->add_option("--horizon", args->horizon, "episode length (urgency channel and done)")
      ->capture_default_str();
  sub->add_option("--start-state", args->start_state,
                  "JSON file with the start state (to_dict or reference-trace form); default: the "
                  "layout's standard start state");
  sub->add_option("--encodings", args->encodings,
                  "comma-separated: lossless, featurize (also featurize_counter_goals, phi)");
  sub->add_flag("--emit-start-state", args->emit_start,
                "first print a record {\"start\": true, \"state\", encodings} for the start state");
  return [args] { return RunSimulate(*args); };
}

}  // namespace goat::cli
