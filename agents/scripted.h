// Scripted Overcooked agents: random, stay and a greedy human-like agent with the behaviour of
// overcooked_ai's GreedyHumanModel.
#pragma once

#include <vector>

#include "agents/agent.h"

namespace goat::agents {

class RandomAgent : public Agent {
 public:
  std::string name() const override { return "random"; }
  void Reset(const overcooked::Layout&, int) override {}
  int Act(const overcooked::State&, Rng& rng) override { return static_cast<int>(rng.Below(6)); }
};

class StayAgent : public Agent {
 public:
  std::string name() const override { return "stay"; }
  void Reset(const overcooked::Layout&, int) override {}
  int Act(const overcooked::State&, Rng&) override { return overcooked::kStay; }
};

struct GreedyOptions {
  bool hl_boltzmann = false;  // choose among motion goals by softmax(−cost · hl_temp)
  bool ll_boltzmann = false;  // at the goal cell, choose the move by softmax(−cost · ll_temp)
  double hl_temp = 1;
  double ll_temp = 1;
  bool auto_unstuck = true;  // when the poses repeat, take a random action that moves this player
};

// Each step: pick a medium-level task (fetch a dish when a soup is cooking or ready and the
// partner has none; start a full pot; fetch an onion; put the held ingredient in a pot; collect
// soup with a dish; deliver), list the poses from which the task's tiles can be used, and take the
// first move of the cheapest plan (counters are not motion goals, as with overcooked_ai's
// NO_COUNTERS_PARAMS). Beyond the original, which supports only a single three-onion order: the
// ingredient fetched and the pots filled are those that keep a pot on the way to some order.
class GreedyAgent : public Agent {
 public:
  explicit GreedyAgent(GreedyOptions options = {}, std::string name = "greedy");
  std::string name() const override { return name_; }
  void Reset(const overcooked::Layout& layout, int seat) override;
  int Act(const overcooked::State& state, Rng& rng) override;

  // The motion goals (poses) of the current task; exposed for tests.
  std::vector<int> MotionGoals(const overcooked::State& state) const;

 private:
  // Breadth-first search over poses from `start`: dist[pose] (−1 unreachable) and the first move
  // of a shortest path to it.
  void Search(int start, std::vector<int>& dist, std::vector<int>& first) const;
  void GoalsFor(const std::vector<overcooked::Pos>& tiles, std::vector<int>& out) const;

  GreedyOptions o_;
  std::string name_;
  const overcooked::Layout* layout_ = nullptr;
  int seat_ = 0;
  mutable std::vector<int> dist_, first_, queue_;
  bool has_prev_ = false;
  overcooked::State prev_;
};

}  // namespace goat::agents
