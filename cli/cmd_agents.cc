// goat eval and goat agents: headless evaluation and the agent registry.
#include <cstdio>
#include <string>
#include <vector>

#include "agents/agent.h"
#include "agents/eval.h"
#include "cli/commands.h"
#include "server/net/bot.h"
#include "game/check.h"
#include "game/literal.h"

namespace goat::cli {

namespace {

struct EvalArgs {
  std::string layout;
  std::vector<std::string> agents;
  bool old_dynamics = false;
  agents::EvalOptions options;
  bool json = false;
};

int RunEval(EvalArgs& a) {
  if (a.agents.size() != 2) throw InputError("--agents takes exactly two agent names");
  overcooked::LayoutOptions lo;
  if (a.old_dynamics) lo.old_dynamics = true;
  overcooked::Layout layout = overcooked::Layout::Load(a.layout, lo);
  agents::EvalResult r = agents::Evaluate(layout, a.agents[0], a.agents[1], a.options);
  std::vector<double> all_ret, all_del;
  for (const auto& o : r.orders) {
    all_ret.insert(all_ret.end(), o.returns.begin(), o.returns.end());
    all_del.insert(all_del.end(), o.deliveries.begin(), o.deliveries.end());
  }
  auto sr = agents::Summarize(all_ret), sd = agents::Summarize(all_del);
  if (a.json) {
    std::string out = "{\"layout\":";
    AppendJsonString(out, layout.name());
    out += ",\"old_dynamics\":" + std::string(layout.old_dynamics() ? "true" : "false") +
           ",\"horizon\":" + std::to_string(a.options.horizon) +
           ",\"seed\":" + std::to_string(a.options.seed) +
           ",\"episodes_per_order\":" + std::to_string(a.options.episodes) + ",\"orders\":[";
    auto stat = [&](const agents::Summary& s) {
      std::string t = "{\"mean\":";
      AppendJsonNumber(t, s.mean);
      t += ",\"stderr\":";
      AppendJsonNumber(t, s.stderr_);
      t += ",\"n\":" + std::to_string(s.n) + "}";
      return t;
    };
    for (size_t k = 0; k < r.orders.size(); ++k) {
      const auto& o = r.orders[k];
      if (k) out += ',';
      out += "{\"seat0\":";
      AppendJsonString(out, o.seat0);
      out += ",\"seat1\":";
      AppendJsonString(out, o.seat1);
      out += ",\"sparse_return\":" + stat(agents::Summarize(o.returns)) +
             ",\"deliveries\":" + stat(agents::Summarize(o.deliveries)) + "}";
    }
    out += "],\"sparse_return\":" + stat(sr) + ",\"deliveries\":" + stat(sd) + "}\n";
    std::fputs(out.c_str(), stdout);
    return 0;
  }
  std::printf("%s (%s dynamics), horizon %d, %d episodes per seat order, seed %llu\n",
              layout.name().c_str(), layout.old_dynamics() ? "old" : "new", a.options.horizon,
              a.options.episodes, static_cast<unsigned long long>(a.options.seed));
  for (const auto& o : r.orders) {
    auto s1 = agents::Summarize(o.returns), s2 = agents::Summarize(o.deliveries);
    std::printf("  seat0 %-12s seat1 %-12s  return %7.2f ± %5.2f   deliveries %5.2f ± %4.2f\n",
                o.seat0.c_str(), o.seat1.c_str(), s1.mean, s1.stderr_, s2.mean, s2.stderr_);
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
  CLI::App* sub =
      app.add_subcommand("eval", "Play two agents against each other headless (both seat orders)");
  sub->add_option("--layout", args->layout, "layout name or path")->required();
  sub->add_option("--agents", args->agents, "two agent specs (see `goat agents list`)")
      ->required()
      ->expected(2);
  sub->add_option("--episodes", args->options.episodes, "episodes per seat order")
      ->capture_default_str();
  sub->add_option("--horizon", args->options.horizon, "steps per episode")->capture_default_str();
  sub->add_option("--seed", args->options.seed, "run seed")->capture_default_str();
  sub->add_option("--threads", args->options.threads, "worker threads")->capture_default_str();
  sub->add_flag("--old-dynamics", args->old_dynamics, "old cooking rules");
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
  p->add_option("--token", play->token, "bot token, if the server requires one");
  p->add_flag("--record", play->record, "ask the server to save the game as a replay");
  p->add_flag("--json", *play_json, "one JSON object per game on stdout");
  return [sub, p, play, play_json] {
    if (p->parsed()) {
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
