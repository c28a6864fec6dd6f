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
  // Who did the work, per episode: the agent's soups and pottings, and its partner's.
  std::vector<int> agent_delivered, partner_delivered, agent_potted, partner_potted;
};

struct PartnerEval {
  std::string partner;
  SeatEval seat[2];  // the agent in seat 0, in seat 1
  double mean = 0, stderr_ = 0;  // over both seats' episodes
  // Means per episode over both seats: soups delivered and ingredients potted by the agent and by
  // its partner (self-play: the agent's seat and the other).
  double agent_deliveries = 0, partner_deliveries = 0, agent_pottings = 0, partner_pottings = 0;
};

// `agent` may also appear among the partners (self-play evaluation).
std::vector<PartnerEval> EvaluateWith(const overcooked::Layout& layout, PartnerPolicy& agent,
                                      const std::vector<PartnerPolicy*>& partners, int episodes_per_seat,
                                      int horizon, uint64_t seed, ThreadPool* pool);

}  // namespace goat::training
