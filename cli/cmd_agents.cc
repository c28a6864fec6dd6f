// goat eval and goat agents: headless evaluation and the agent registry.
#include <cstdio>
#include <string>
#include <vector>

#include "agents/agent.h"
#include "agents/eval.h"
#include "cli/commands.h"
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
  CLI::App* list = sub->add_subcommand("list", "List the agents that can be built by name");
  (void)list;
  return [] {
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
