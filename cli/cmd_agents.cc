// goat eval and goat agents: headless evaluation and the agent registry.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "agents/agent.h"
#include "agents/eval.h"
#include "cli/commands.h"
#include "cli/draw.h"
#include "cli/files.h"
#include "server/net/bot.h"
#include "game/check.h"

namespace goat::cli {

namespace {

struct EvalArgs {
  std::string layout;
  std::vector<std::string> agents, partners;
  bool old_dynamics = false, new_dynamics = false;
  agents::EvalOptions options;
  bool json = false;
  std::string out, heatmap;
};

// A checkpoint's old_dynamics, if the spec names one (a directory or <algorithm>:<layout>:seed<k>).
std::optional<bool> CheckpointOldDynamics(const std::string& spec) {
  namespace fs = std::filesystem;
  const std::string dir = agents::CheckpointDir(spec);
  if (dir.empty()) return std::nullopt;
  const fs::path cfg = fs::path(dir) / "config.json";
  if (!fs::is_regular_file(cfg)) return std::nullopt;
  nlohmann::json j = nlohmann::json::parse(std::ifstream(cfg), nullptr, false);
  if (j.is_discarded() || !j.contains("old_dynamics") || !j["old_dynamics"].is_boolean()) return std::nullopt;
  return j["old_dynamics"].get<bool>();
}

// Dynamics: --old-dynamics / --new-dynamics, else the checkpoints' own (they must agree), else new.
bool ResolveOldDynamics(const EvalArgs& a) {
  if (a.old_dynamics && a.new_dynamics) throw InputError("--old-dynamics and --new-dynamics exclude each other");
  if (a.old_dynamics || a.new_dynamics) return a.old_dynamics;
  std::optional<bool> seen;
  std::vector<std::string> all = a.agents;
  all.insert(all.end(), a.partners.begin(), a.partners.end());
  for (const std::string& spec : all) {
    std::optional<bool> d = CheckpointOldDynamics(spec);
    if (!d) continue;
    if (seen && *seen != *d)
      throw InputError("the checkpoints were trained with different dynamics; pass --old-dynamics or --new-dynamics");
    seen = d;
  }
  return seen.value_or(false);
}

// "runs/sp_cc/checkpoints/it_000150" → "sp_cc/it_000150"; registry names stay as they are.
std::string ShortName(const std::string& spec) {
  namespace fs = std::filesystem;
  fs::path p(spec);
  while (!p.empty() && p.filename().empty()) p = p.parent_path();
  if (!fs::is_directory(p)) return spec;
  std::string name = p.filename().string();
  fs::path up = p.parent_path();
  if (up.filename() == "checkpoints") up = up.parent_path();
  return up.filename().empty() ? name : up.filename().string() + "/" + name;
}

nlohmann::json StatJson(const agents::Summary& s) { return {{"mean", s.mean}, {"stderr", s.stderr_}, {"n", s.n}}; }

// Agents × partners, both seat orders per cell.
int RunEvalMatrix(const EvalArgs& a, const overcooked::Layout& layout) {
  const std::vector<std::string>& partners = a.partners.empty() ? a.agents : a.partners;
  nlohmann::json matrix = nlohmann::json::array();
  std::vector<std::vector<double>> mean(a.agents.size()), se(a.agents.size());
  std::vector<std::string> rows, cols;
  for (const auto& x : a.agents) rows.push_back(ShortName(x));
  for (const auto& x : partners) cols.push_back(ShortName(x));
  if (!a.json)
    std::printf("%s (%s dynamics), horizon %d, %d episodes per seat order, seed %llu; rows agent, columns partner\n",
                layout.name().c_str(), layout.old_dynamics() ? "old" : "new", a.options.horizon, a.options.episodes,
                static_cast<unsigned long long>(a.options.seed));
  for (size_t i = 0; i < a.agents.size(); ++i) {
    nlohmann::json row = nlohmann::json::array();
    if (!a.json) std::printf("  %-28s", rows[i].c_str());
    for (size_t j = 0; j < partners.size(); ++j) {
      agents::EvalResult r = agents::Evaluate(layout, a.agents[i], partners[j], a.options);
      std::vector<double> all, own_soups, their_soups, own_pots, their_pots;
      nlohmann::json seats = nlohmann::json::array();
      for (size_t k = 0; k < r.orders.size(); ++k) {
        const auto& o = r.orders[k];
        all.insert(all.end(), o.returns.begin(), o.returns.end());
        seats.push_back({{"seat0", o.seat0}, {"seat1", o.seat1}, {"sparse_return", StatJson(agents::Summarize(o.returns))}});
        // The agent sits in seat 0 in the first order, in seat 1 in the second.
        const int me = static_cast<int>(k);
        const std::pair<std::vector<double>*, const std::vector<double>*> adds[] = {
            {&own_soups, &o.delivered[me]}, {&their_soups, &o.delivered[1 - me]},
            {&own_pots, &o.potted[me]}, {&their_pots, &o.potted[1 - me]}};
        for (const auto& [to, from] : adds) to->insert(to->end(), from->begin(), from->end());
        if (r.orders.size() == 1) {  // self-play: both seats are the agent
          own_soups.insert(own_soups.end(), o.delivered[1].begin(), o.delivered[1].end());
          own_pots.insert(own_pots.end(), o.potted[1].begin(), o.potted[1].end());
          their_soups = own_soups;
          their_pots = own_pots;
        }
      }
      const agents::Summary s = agents::Summarize(all);
      mean[i].push_back(s.mean);
      se[i].push_back(s.stderr_);
      const double mine = agents::Summarize(own_soups).mean, theirs = agents::Summarize(their_soups).mean;
      row.push_back({{"agent", a.agents[i]},
                     {"partner", partners[j]},
                     {"sparse_return", StatJson(s)},
                     {"agent_deliveries", StatJson(agents::Summarize(own_soups))},
                     {"partner_deliveries", StatJson(agents::Summarize(their_soups))},
                     {"agent_pottings", StatJson(agents::Summarize(own_pots))},
                     {"partner_pottings", StatJson(agents::Summarize(their_pots))},
                     {"orders", seats}});
      if (!a.json) {
        std::printf("  %7.1f ± %5.1f (own %4.1f of %4.1f soups)", s.mean, s.stderr_, mine,
                    r.orders.size() == 1 ? mine : mine + theirs);
        std::fflush(stdout);
      }
    }
    if (!a.json) std::printf("\n");
    matrix.push_back(std::move(row));
  }
  if (!a.json) {
    std::printf("  partners:");
    for (const auto& c : cols) std::printf(" %s", c.c_str());
    std::printf("\n");
  }
  nlohmann::json j = {{"layout", layout.name()},         {"old_dynamics", layout.old_dynamics()},
                      {"horizon", a.options.horizon},    {"seed", a.options.seed},
                      {"episodes_per_order", a.options.episodes}, {"agents", a.agents},
                      {"partners", partners},            {"matrix", matrix}};
  if (a.json) std::printf("%s\n", j.dump().c_str());
  if (!a.out.empty()) WriteAtomic(a.out, j.dump(2) + "\n");
  if (!a.heatmap.empty())
    cli::WriteHeatmap(a.heatmap, layout.name() + (layout.old_dynamics() ? " (old dynamics)" : ""), rows, cols, mean, se);
  return 0;
}

int RunEval(EvalArgs& a) {
  if (a.agents.empty()) throw InputError("--agents: at least one agent");
  overcooked::LayoutOptions lo;
  lo.old_dynamics = ResolveOldDynamics(a);
  overcooked::Layout layout = overcooked::Layout::Load(a.layout, lo);
  if (a.agents.size() != 2 || !a.partners.empty() || !a.out.empty() || !a.heatmap.empty())
    return RunEvalMatrix(a, layout);
  agents::EvalResult r = agents::Evaluate(layout, a.agents[0], a.agents[1], a.options);
  std::vector<double> all_ret, all_del;
  for (const auto& o : r.orders) {
    all_ret.insert(all_ret.end(), o.returns.begin(), o.returns.end());
    all_del.insert(all_del.end(), o.deliveries.begin(), o.deliveries.end());
  }
  auto sr = agents::Summarize(all_ret), sd = agents::Summarize(all_del);
  if (a.json) {
    nlohmann::json orders = nlohmann::json::array();
    for (const auto& o : r.orders)
      orders.push_back({{"seat0", o.seat0},
                        {"seat1", o.seat1},
                        {"sparse_return", StatJson(agents::Summarize(o.returns))},
                        {"deliveries", StatJson(agents::Summarize(o.deliveries))},
                        {"delivered_by_seat", {StatJson(agents::Summarize(o.delivered[0])),
                                               StatJson(agents::Summarize(o.delivered[1]))}},
                        {"potted_by_seat", {StatJson(agents::Summarize(o.potted[0])),
                                            StatJson(agents::Summarize(o.potted[1]))}}});
    const nlohmann::json j = {{"layout", layout.name()},
                              {"old_dynamics", layout.old_dynamics()},
                              {"horizon", a.options.horizon},
                              {"seed", a.options.seed},
                              {"episodes_per_order", a.options.episodes},
                              {"orders", orders},
                              {"sparse_return", StatJson(sr)},
                              {"deliveries", StatJson(sd)}};
    std::printf("%s\n", j.dump().c_str());
    return 0;
  }
  std::printf("%s (%s dynamics), horizon %d, %d episodes per seat order, seed %llu\n",
              layout.name().c_str(), layout.old_dynamics() ? "old" : "new", a.options.horizon,
              a.options.episodes, static_cast<unsigned long long>(a.options.seed));
  for (const auto& o : r.orders) {
    auto s1 = agents::Summarize(o.returns), s2 = agents::Summarize(o.deliveries);
    std::printf("  seat0 %-12s seat1 %-12s  return %7.2f ± %5.2f   deliveries %5.2f ± %4.2f   "
                "soups by seat %.2f / %.2f, potted %.2f / %.2f\n",
                o.seat0.c_str(), o.seat1.c_str(), s1.mean, s1.stderr_, s2.mean, s2.stderr_,
                agents::Summarize(o.delivered[0]).mean, agents::Summarize(o.delivered[1]).mean,
                agents::Summarize(o.potted[0]).mean, agents::Summarize(o.potted[1]).mean);
  }
  std::printf(
      "  all                                 return %7.2f ± %5.2f   deliveries %5.2f ± %4.2f  "
      "(mean ± s.e.)\n",
      sr.mean, sr.stderr_, sd.mean, sd.stderr_);
  return 0;
}

}  // namespace

Runner RegisterEval(CLI::App& app) {
  auto args = std::make_shared<EvalArgs>();
  CLI::App* sub = app.add_subcommand(
      "eval", "Play agents against partners headless (both seat orders): two agents give one pair; more, "
              "--partners, --out or --heatmap give the agent × partner matrix");
  sub->add_option("--layout", args->layout, "layout name or path")->required();
  sub->add_option("--agents", args->agents, "agent specs: registry names or checkpoint directories")
      ->required()
      ->expected(1, 1000);
  sub->add_option("--partners", args->partners, "partner specs (default: the agents themselves)")->expected(1, 1000);
  sub->add_option("--out", args->out, "write the matrix as JSON to this file");
  sub->add_option("--heatmap", args->heatmap, "write the matrix as a PNG heat map");
  sub->add_option("--episodes", args->options.episodes, "episodes per seat order")
      ->capture_default_str();
  sub->add_option("--horizon", args->options.horizon, "steps per episode")->capture_default_str();
  sub->add_option("--seed", args->options.seed, "run seed")->capture_default_str();
  sub->add_option("--threads", args->options.threads, "worker threads")->capture_default_str();
  sub->add_flag("--old-dynamics", args->old_dynamics, "old cooking rules (default: the checkpoints', else new)");
  sub->add_flag("--new-dynamics", args->new_dynamics, "new cooking rules even for old-dynamics checkpoints");
  sub->add_flag("--json", args->json, "one JSON object on stdout");
  return [args] { return RunEval(*args); };
}

Runner RegisterAgents(CLI::App& app) {
  CLI::App* sub = app.add_subcommand("agents", "The agent registry");
  sub->require_subcommand(1);
  sub->add_subcommand("list", "List the agents that can be built by name");
  auto play = std::make_shared<server::BotOptions>();
  auto play_json = std::make_shared<bool>(false);
  CLI::App* p = sub->add_subcommand(
      "play",
      "Play an agent of this process as a bot on a running server (WebSocket protocol): create "
      "a game against a server-side partner, or join an open game");
  p->add_option("--server", play->url, "server WebSocket URL (default ws://127.0.0.1:8080/ws)");
  p->add_option("--agent", play->agent, "the bot's agent (registry name, default greedy)");
  p->add_option("--layout", play->layout, "layout of the created game (default cramped_room)");
  p->add_option("--partner", play->partner,
                "server-side agent in the other seat (default greedy), or 'open' to wait for a "
                "person or bot to join");
  p->add_option("--join", play->join, "join this game id instead of creating a game");
  p->add_option("--seat", play->seat, "the bot's seat when creating (0 or 1)")->check(CLI::Range(0, 1));
  p->add_flag("--lockstep", play->lockstep, "lockstep: the server steps as soon as the bot acts");
  p->add_option("--horizon", play->horizon, "steps per game (default: the server's)")->check(CLI::Range(1, 100000));
  p->add_option("--tick-ms", play->tick_ms, "tick length (real time; 50-2000)")->check(CLI::Range(50, 2000));
  p->add_option("--seed", play->seed, "game seed (server-side agents)");
  p->add_option("--agent-seed", play->agent_seed, "the bot agent's own random seed");
  p->add_option("--games", play->games, "games to play in a row (default 1)")->check(CLI::Range(1, 1000000));
  auto token_file = std::make_shared<std::string>("data/bot_token");
  p->add_option("--token", play->token, "the server's bot token (default: read from --token-file)");
  p->add_option("--token-file", *token_file,
                "file holding the bot token (default data/bot_token, where `goat serve` writes it)");
  p->add_flag("--record", play->record, "ask the server to save the game as a replay");
  p->add_flag("--json", *play_json, "one JSON object per game on stdout");
  return [sub, p, play, play_json, token_file] {
    if (p->parsed()) {
      if (play->token.empty() && !token_file->empty()) {
        std::ifstream in(*token_file);
        std::getline(in, play->token);
      }
      if (!*play_json)
        play->on_game_id = [](const std::string& id) {
          std::fprintf(stderr, "game %s\n", id.c_str());
        };
      for (const auto& g : server::PlayAsBot(*play)) {
        if (*play_json) {
          std::printf(
              "{\"game_id\":\"%s\",\"layout\":\"%s\",\"seat\":%d,\"reason\":\"%s\","
              "\"steps\":%d,\"score\":%g,\"actions_sent\":%d}\n",
              g.game_id.c_str(), g.layout.c_str(), g.seat, g.reason.c_str(), g.steps, g.score,
              g.actions_sent);
        } else {
          std::printf("game %s on %s, seat %d: %s after %d steps, score %g\n", g.game_id.c_str(),
                      g.layout.c_str(), g.seat, g.reason.c_str(), g.steps, g.score);
        }
      }
      return 0;
    }
    (void)sub;
    std::printf("%-10s %-11s %s\n", "NAME", "GAME", "WHAT");
    for (const auto& a : agents::ListAgents())
      std::printf("%-10s %-11s %s\n", a.name.c_str(), a.game.c_str(), a.description.c_str());
    std::printf("%-10s %-11s %s\n", "DIR", "overcooked",
                "a checkpoint directory (config.json + model.safetensors)");
    std::printf("%-10s %-11s %s (under $GOAT_CHECKPOINTS, default ./checkpoints)\n", "ALG:L:sK",
                "overcooked", "a checkpoint by registry name <algorithm>:<layout>:seed<k>");
    return 0;
  };
}

}  // namespace goat::cli
