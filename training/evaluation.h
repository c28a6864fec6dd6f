// Evaluation on policies in memory (algorithms §2.9): an agent plays each partner in both seats,
// `episodes` full episodes per seat, stochastic actions, all in one batch of environments (so a
// population's cross-play matrix never goes through disk). Episode randomness comes from the
// seed alone, whatever the thread count.
#pragma once

#include <string>
#include <vector>

#include "game/overcooked.h"
#include "game/thread_pool.h"
#include "training/partners.h"

namespace goat::training {

struct SeatEval {
  std::string partner;
  int agent_seat = 0;
  std::vector<double> returns;  // team sparse return per episode
  std::vector<int> deliveries;
};

struct PartnerEval {
  std::string partner;
  SeatEval seat[2];  // the agent in seat 0, in seat 1
  double mean = 0, stderr_ = 0;  // over both seats' episodes
};

// `agent` may also appear among the partners (self-play evaluation).
std::vector<PartnerEval> EvaluateWith(const overcooked::Layout& layout, PartnerPolicy& agent,
                                      const std::vector<PartnerPolicy*>& partners, int episodes_per_seat,
                                      int horizon, uint64_t seed, ThreadPool* pool);

}  // namespace goat::training
