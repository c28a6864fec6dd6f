// The Agent interface shared by the server, evaluation and training: an agent sits in one seat
// of an Overcooked game and picks an action for the state it sees. Recurrent state lives inside
// the agent instance; Reset starts a new episode.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "game/overcooked.h"
#include "game/rng.h"

namespace goat::agents {

class Agent {
 public:
  virtual ~Agent() = default;
  // The registry spec this agent was built from, e.g. "greedy" or "stay".
  virtual std::string name() const = 0;
  // A new episode on `layout` with the agent in `seat` (player index). The layout must outlive
  // the episode.
  virtual void Reset(const overcooked::Layout& layout, int seat) = 0;
  // The action (0..5) for `state`, the state before the joint step.
  virtual int Act(const overcooked::State& state, Rng& rng) = 0;
};

// Builds agents by spec: "random", "stay", "greedy" (options: "greedy:hl_temp=2,ll_boltzmann=1").
// Throws InputError for an unknown name or a bad option, listing what is known.
std::unique_ptr<Agent> MakeAgent(const std::string& spec);

// Where registry names of checkpoints are resolved: $GOAT_CHECKPOINTS, else "checkpoints".
std::string CheckpointRoot();
// The checkpoint directory a spec names (a directory with config.json, a run's
// checkpoints/latest file — the folder it names beside it —, or "<algorithm>:<layout>:seed<k>" →
// <root>/<layout>/<algorithm>/seed<k>), "" if it names none.
std::string CheckpointDir(const std::string& spec);

struct AgentInfo {
  std::string name;
  std::string game;  // "overcooked" or "reaching" (the Cooperative Reaching Game)
  std::string description;
};
std::vector<AgentInfo> ListAgents();

}  // namespace goat::agents
