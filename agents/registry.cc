#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "agents/agent.h"
#include "agents/checkpoint.h"
#include "agents/scripted.h"
#include "game/check.h"
#include "game/crg.h"

namespace goat::agents {

namespace {

// "name:key=value,key=value" → name and options.
std::pair<std::string, std::vector<std::pair<std::string, std::string>>> SplitSpec(
    const std::string& spec) {
  size_t colon = spec.find(':');
  std::string name = spec.substr(0, colon);
  std::vector<std::pair<std::string, std::string>> opts;
  if (colon != std::string::npos) {
    std::stringstream ss(spec.substr(colon + 1));
    std::string item;
    while (std::getline(ss, item, ',')) {
      size_t eq = item.find('=');
      if (eq == std::string::npos || eq == 0)
        throw InputError("agent '" + spec + "': option '" + item + "' must be key=value");
      opts.emplace_back(item.substr(0, eq), item.substr(eq + 1));
    }
  }
  return {name, opts};
}

double Number(const std::string& spec, const std::string& key, const std::string& v, double lo,
              double hi) {
  char* end = nullptr;
  double d = std::strtod(v.c_str(), &end);
  if (v.empty() || end != v.c_str() + v.size() || !(d >= lo && d <= hi))
    throw InputError("agent '" + spec + "': " + key + "=" + v + " must be a number in [" +
                     std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return d;
}

}  // namespace

std::string CheckpointRoot() {
  const char* env = std::getenv("GOAT_CHECKPOINTS");
  return env && *env ? env : "checkpoints";
}

std::string CheckpointDir(const std::string& spec) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::is_regular_file(fs::path(spec) / "config.json", ec)) return spec;
  // A run's checkpoints/latest: a file naming the newest checkpoint folder beside it.
  if (fs::path(spec).filename() == "latest" && fs::is_regular_file(spec, ec)) {
    std::ifstream in(spec);
    std::string name;
    std::getline(in, name);
    const fs::path dir = fs::path(spec).parent_path() / name;
    if (name.empty() || name.find('/') != std::string::npos || name[0] == '.' ||
        !fs::is_regular_file(dir / "config.json", ec))
      throw InputError(spec + " names no checkpoint folder beside it ('" + name.substr(0, 64) + "')");
    return dir.string();
  }
  // <algorithm>:<layout>:seed<k>
  size_t a = spec.find(':'), b = spec.rfind(':');
  if (a == std::string::npos || a == b || spec.compare(b + 1, 4, "seed") != 0) return "";
  fs::path dir = fs::path(CheckpointRoot()) / spec.substr(a + 1, b - a - 1) / spec.substr(0, a) /
                 spec.substr(b + 1);
  if (fs::is_regular_file(dir / "config.json", ec)) return dir.string();
  throw InputError("checkpoint '" + spec + "' not found (looked in " + dir.string() + ")");
}

std::vector<AgentInfo> ListAgents() {
  std::vector<AgentInfo> out = {
      {"random", "overcooked", "uniformly random action (all six actions)"},
      {"stay", "overcooked", "always STAY"},
      {"greedy", "overcooked",
       "overcooked_ai's GreedyHumanModel: fetch, cook and deliver greedily; options "
       "hl_boltzmann=0|1, "
       "hl_temp=T, ll_boltzmann=0|1, ll_temp=T, auto_unstuck=0|1 (e.g. "
       "greedy:hl_boltzmann=1,hl_temp=2)"},
  };
  for (int id = 1; id <= 11; ++id) {
    std::string name = "H", what = "BRDiv heuristic: ";
    name += std::to_string(id);
    what += crg::Heuristic::Describe(id);
    out.push_back({name, "reaching", what});
  }
  return out;
}

std::unique_ptr<Agent> MakeAgent(const std::string& spec) {
  // A checkpoint: a directory path, or "<algorithm>:<layout>:seed<k>" under the checkpoint root.
  if (std::string dir = CheckpointDir(spec); !dir.empty())
    return std::make_unique<NetworkAgent>(LoadSharedCheckpoint(dir), spec);
  auto [name, opts] = SplitSpec(spec);
  if (name == "random" || name == "stay") {
    if (!opts.empty()) throw InputError("agent '" + name + "' takes no options");
    if (name == "random") return std::make_unique<RandomAgent>();
    return std::make_unique<StayAgent>();
  }
  if (name == "greedy") {
    GreedyOptions o;
    for (const auto& [k, v] : opts) {
      if (k == "hl_boltzmann") {
        o.hl_boltzmann = Number(spec, k, v, 0, 1) != 0;
      } else if (k == "ll_boltzmann") {
        o.ll_boltzmann = Number(spec, k, v, 0, 1) != 0;
      } else if (k == "hl_temp") {
        o.hl_temp = Number(spec, k, v, 0, 1e6);
      } else if (k == "ll_temp") {
        o.ll_temp = Number(spec, k, v, 0, 1e6);
      } else if (k == "auto_unstuck") {
        o.auto_unstuck = Number(spec, k, v, 0, 1) != 0;
      } else {
        throw InputError("agent '" + spec + "': unknown option '" + k +
                         "' (hl_boltzmann, hl_temp, ll_boltzmann, ll_temp, auto_unstuck)");
      }
    }
    return std::make_unique<GreedyAgent>(o, spec);
  }
  std::string known;
  for (const auto& a : ListAgents())
    if (a.game == "overcooked") known += (known.empty() ? "" : ", ") + a.name;
  throw InputError("unknown agent '" + spec + "'; known agents: " + known +
                   ", a checkpoint directory, or <algorithm>:<layout>:seed<k> under " +
                   CheckpointRoot());
}

}  // namespace goat::agents
