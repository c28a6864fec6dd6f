// Headless evaluation: two agents play whole episodes in both seat orders, episodes spread over a
// thread pool; every episode has its own seed derived from the run seed, so results do not
// depend on the number of threads.
#pragma once

#include <string>
#include <vector>

#include "game/overcooked.h"

namespace goat::agents {

struct EvalOptions {
  int episodes = 10;  // per seat order
  int horizon = 400;
  uint64_t seed = 0;
  int threads = 1;
};

struct Summary {
  int n = 0;
  double mean = 0, stderr_ = 0;  // standard error of the mean
};
Summary Summarize(const std::vector<double>& v);

struct SeatOrderResult {
  std::string seat0, seat1;
  std::vector<double> returns;     // sparse team return per episode
  std::vector<double> deliveries;  // soups delivered per episode
  // Who did the work, per episode: soups delivered and ingredients potted by each seat.
  std::vector<double> delivered[2], potted[2];
};

struct EvalResult {
  std::vector<SeatOrderResult> orders;  // (a, b) then (b, a); one entry when a == b
};

EvalResult Evaluate(const overcooked::Layout& layout, const std::string& agent_a,
                    const std::string& agent_b, const EvalOptions& options);

}  // namespace goat::agents
