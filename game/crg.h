// The Cooperative Reaching Game (BRDiv definition, algorithms spec §3.2) and its 11 heuristic
// partners in BRDiv numbering.
#pragma once

#include <array>
#include <string>

#include "game/rng.h"

namespace goat::crg {

// Actions: 0 NONE, 1 LEFT (x−1), 2 RIGHT (x+1), 3 UP (y−1), 4 DOWN (y+1).
enum Action { kNone = 0, kLeft = 1, kRight = 2, kUp = 3, kDown = 4 };
constexpr int kNumActions = 5;
constexpr int kSize = 5;
constexpr int kMaxSteps = 50;

struct Goal {
  int x, y;
  double reward;
};
// Corners in spec order: (0,0) 1.0, (4,4) 1.0, (0,4) 0.75, (4,0) 0.75.
inline constexpr std::array<Goal, 4> kGoals = {Goal{0, 0, 1.0}, Goal{4, 4, 1.0}, Goal{0, 4, 0.75},
                                               Goal{4, 0, 0.75}};

struct State {
  std::array<int, 2> x{}, y{};
  int t = 0;
  bool done = false;
};

// Both players start uniformly on the interior {1,2,3}².
State Reset(Rng& rng);
// Simultaneous moves; a move off the grid is NONE. Returns the common reward: the corner's value
// when both players stand on the same corner (the episode then ends), else 0. The episode is
// also done after kMaxSteps steps. Throws InputError for bad actions or a finished episode.
double Step(State& s, int a0, int a1);
// [x_i, y_i, x_j, y_j], own position first.
std::array<int, 4> Observe(const State& s, int player);

// The move rule toward a target: LEFT, else UP, else RIGHT, else DOWN, else NONE.
int MoveToward(int x, int y, int tx, int ty);

// Heuristic partner H1..H11 (BRDiv numbering). Ties between equally good goals are broken
// uniformly at random with the rng given to Act.
class Heuristic {
 public:
  explicit Heuristic(int id);  // 1..11; throws InputError otherwise
  int id() const { return id_; }
  std::string name() const { return "H" + std::to_string(id_); }
  static std::string Describe(int id);
  void Reset() { target_ = -1; }
  // The action of `self` (0 or 1) in state s; the other player is the learner.
  int Act(const State& s, int self, Rng& rng);
  int target() const { return target_; }

 private:
  int PickGoal(int fx, int fy, bool farthest, int reward_filter, Rng& rng) const;
  int id_;
  int target_ = -1;
};

}  // namespace goat::crg
