#include "game/crg.h"

#include <cstdlib>

#include "game/check.h"

namespace goat::crg {

State Reset(Rng& rng) {
  State s;
  for (int i = 0; i < 2; ++i) {
    s.x[i] = 1 + static_cast<int>(rng.Below(3));
    s.y[i] = 1 + static_cast<int>(rng.Below(3));
  }
  return s;
}

double Step(State& s, int a0, int a1) {
  if (s.done) throw InputError("the reaching-game episode is over");
  int a[2] = {a0, a1};
  for (int i = 0; i < 2; ++i) {
    if (a[i] < 0 || a[i] >= kNumActions)
      throw InputError("reaching-game action " + std::to_string(a[i]) + " of player " +
                       std::to_string(i) + " is out of range (0..4: NONE, LEFT, RIGHT, UP, DOWN)");
    int nx = s.x[i], ny = s.y[i];
    if (a[i] == kLeft) --nx;
    if (a[i] == kRight) ++nx;
    if (a[i] == kUp) --ny;
    if (a[i] == kDown) ++ny;
    if (nx >= 0 && nx < kSize && ny >= 0 && ny < kSize) {
      s.x[i] = nx;
      s.y[i] = ny;
    }
  }
  ++s.t;
  double reward = 0;
  if (s.x[0] == s.x[1] && s.y[0] == s.y[1])
    for (const Goal& g : kGoals)
      if (g.x == s.x[0] && g.y == s.y[0]) {
        reward = g.reward;
        s.done = true;
      }
  if (s.t >= kMaxSteps) s.done = true;
  return reward;
}

std::array<int, 4> Observe(const State& s, int player) {
  int o = 1 - player;
  return {s.x[player], s.y[player], s.x[o], s.y[o]};
}

int MoveToward(int x, int y, int tx, int ty) {
  if (tx < x) return kLeft;
  if (ty < y) return kUp;
  if (tx > x) return kRight;
  if (ty > y) return kDown;
  return kNone;
}

Heuristic::Heuristic(int id) : id_(id) {
  if (id < 1 || id > 11)
    throw InputError("reaching-game heuristics are H1..H11, got H" + std::to_string(id));
}

std::string Heuristic::Describe(int id) {
  static const char* kText[] = {"",
                                "goal nearest to its own start",
                                "goal farthest from its own start",
                                "nearer of the two 1.0 goals",
                                "farther of the two 1.0 goals",
                                "nearer of the two 0.75 goals",
                                "farther of the two 0.75 goals",
                                "one goal uniformly at random",
                                "every step, the goal nearest to the learner",
                                "every step, the 1.0 goal nearest to the learner",
                                "every step, toward the learner",
                                "uniformly random action"};
  return id >= 1 && id <= 11 ? kText[id] : "";
}

// reward_filter: 0 any goal, 1 only 1.0-goals, 2 only the others.
int Heuristic::PickGoal(int fx, int fy, bool farthest, int reward_filter, Rng& rng) const {
  int best = -1;
  int candidates[4];
  int num = 0;
  for (int g = 0; g < 4; ++g) {
    bool optimal = kGoals[g].reward == 1.0;
    if ((reward_filter == 1 && !optimal) || (reward_filter == 2 && optimal)) continue;
    int d = std::abs(kGoals[g].x - fx) + std::abs(kGoals[g].y - fy);
    if (num == 0 || (farthest ? d > best : d < best)) {
      best = d;
      num = 0;
    }
    if (d == best) candidates[num++] = g;
  }
  GOAT_CHECK(num > 0, "no goal candidates");
  return candidates[num == 1 ? 0 : rng.Below(static_cast<uint32_t>(num))];
}

int Heuristic::Act(const State& s, int self, Rng& rng) {
  GOAT_CHECK(self == 0 || self == 1, "seat must be 0 or 1");
  const int x = s.x[self], y = s.y[self];
  const int lx = s.x[1 - self], ly = s.y[1 - self];
  if (id_ <= 7 && target_ < 0) {
    switch (id_) {
      case 1:
        target_ = PickGoal(x, y, false, 0, rng);
        break;
      case 2:
        target_ = PickGoal(x, y, true, 0, rng);
        break;
      case 3:
        target_ = PickGoal(x, y, false, 1, rng);
        break;
      case 4:
        target_ = PickGoal(x, y, true, 1, rng);
        break;
      case 5:
        target_ = PickGoal(x, y, false, 2, rng);
        break;
      case 6:
        target_ = PickGoal(x, y, true, 2, rng);
        break;
      case 7:
        target_ = static_cast<int>(rng.Below(4));
        break;
    }
  }
  switch (id_) {
    case 8:
      target_ = PickGoal(lx, ly, false, 0, rng);
      break;
    case 9:
      target_ = PickGoal(lx, ly, false, 1, rng);
      break;
    case 10:
      return MoveToward(x, y, lx, ly);
    case 11:
      return static_cast<int>(rng.Below(kNumActions));
    default:
      break;
  }
  return MoveToward(x, y, kGoals[target_].x, kGoals[target_].y);
}

}  // namespace goat::crg
