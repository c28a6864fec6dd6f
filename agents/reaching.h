// Agents for the Cooperative Reaching Game: the 11 BRDiv heuristic partners by name ("H1".."H11").
#pragma once

#include <memory>
#include <string>

#include "game/crg.h"

namespace goat::agents {

class ReachingAgent {
 public:
  virtual ~ReachingAgent() = default;
  virtual std::string name() const = 0;
  virtual void Reset() = 0;
  // Action 0..4 of the player in `seat` (the other seat is the learner).
  virtual int Act(const crg::State& s, int seat, Rng& rng) = 0;
};

// "H1".."H11"; throws InputError otherwise.
std::unique_ptr<ReachingAgent> MakeReachingAgent(const std::string& spec);

}  // namespace goat::agents
