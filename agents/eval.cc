#include "agents/eval.h"

#include <array>
#include <cmath>
#include <memory>

#include "agents/agent.h"
#include "game/check.h"
#include "game/thread_pool.h"

namespace goat::agents {

using namespace goat::overcooked;

Summary Summarize(const std::vector<double>& v) {
  Summary s;
  s.n = static_cast<int>(v.size());
  if (v.empty()) return s;
  for (double x : v) s.mean += x;
  s.mean /= s.n;
  if (s.n > 1) {
    double ss = 0;
    for (double x : v) ss += (x - s.mean) * (x - s.mean);
    s.stderr_ = std::sqrt(ss / (s.n - 1) / s.n);
  }
  return s;
}

EvalResult Evaluate(const Layout& layout, const std::string& agent_a, const std::string& agent_b,
                    const EvalOptions& o) {
  if (layout.num_players() != 2)
    throw InputError("evaluation pairs two agents; layout '" + layout.name() + "' has " +
                     std::to_string(layout.num_players()) + " players");
  if (o.episodes < 1 || o.episodes > 1000000) throw InputError("--episodes must be 1..1000000");
  if (o.horizon < 1) throw InputError("--horizon must be positive");
  if (o.threads < 1 || o.threads > 256) throw InputError("--threads must be 1..256");
  MakeAgent(agent_a);  // validate both specs before starting threads
  MakeAgent(agent_b);
  EvalResult result;
  result.orders.push_back({agent_a, agent_b, {}, {}, {}, {}});
  if (agent_a != agent_b) result.orders.push_back({agent_b, agent_a, {}, {}, {}, {}});
  const int orders = static_cast<int>(result.orders.size());
  const int total = orders * o.episodes;
  std::vector<double> ret(total), soups(total);
  std::vector<std::array<double, 4>> by_seat(total);  // delivered 0, 1, potted 0, 1
  ThreadPool pool(o.threads);
  pool.ParallelFor(o.threads, [&](int chunk) {
    // Agents are built once per thread and seat order (a checkpoint is read once, not per
    // episode); Reset starts each episode afresh.
    std::vector<std::array<std::unique_ptr<Agent>, 2>> agents(orders);
    for (int e = chunk; e < total; e += o.threads) {
      const SeatOrderResult& so = result.orders[e / o.episodes];
      auto& seat = agents[e / o.episodes];
      if (!seat[0]) seat = {MakeAgent(so.seat0), MakeAgent(so.seat1)};
      Rng rng(o.seed * 0x9E3779B97F4A7C15ull + static_cast<uint64_t>(e) + 1);
      seat[0]->Reset(layout, 0);
      seat[1]->Reset(layout, 1);
      State s = layout.start_state();
      StepResult r;
      double total_r = 0, delivered = 0;
      while (s.timestep < o.horizon) {
        uint8_t a[2] = {static_cast<uint8_t>(seat[0]->Act(s, rng)),
                        static_cast<uint8_t>(seat[1]->Act(s, rng))};
        StepInPlace(layout, s, a, r);
        for (int i = 0; i < 2; ++i) {
          total_r += r.sparse[i];
          const double d = (r.events[i] >> kSoupDelivery) & 1u;
          delivered += d;
          by_seat[e][i] += d;
          by_seat[e][2 + i] += ((r.events[i] >> kPottingOnion) & 1u) + ((r.events[i] >> kPottingTomato) & 1u);
        }
      }
      ret[e] = total_r;
      soups[e] = delivered;
    }
  });
  for (int e = 0; e < total; ++e) {
    result.orders[e / o.episodes].returns.push_back(ret[e]);
    result.orders[e / o.episodes].deliveries.push_back(soups[e]);
    for (int i = 0; i < 2; ++i) {
      result.orders[e / o.episodes].delivered[i].push_back(by_seat[e][i]);
      result.orders[e / o.episodes].potted[i].push_back(by_seat[e][2 + i]);
    }
  }
  return result;
}

}  // namespace goat::agents
