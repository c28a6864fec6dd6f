// Motion distances between poses (engine §7), precomputed once per layout.
#pragma once

#include <cstdint>
#include <vector>

#include "game/overcooked.h"

namespace goat::overcooked {

constexpr uint16_t kUnreachable = 0xFFFF;

class MotionPlanner {
 public:
  explicit MotionPlanner(const Layout& layout);

  // Pose index of a floor position and direction, or -1 when the position is not floor.
  int Pose(Pos p, int dir) const {
    int f = floor_index_[p.y * width_ + p.x];
    return f < 0 ? -1 : f * 4 + dir;
  }
  // 1 + min over goal poses of `cell` of dist(pose, goal): the cost of reaching and interacting
  // with the feature tile at `cell` (engine §7); kUnreachable if none. Counters report their
  // counter-goals-mode cost; default-mode callers must treat counters as unreachable.
  uint16_t TileCost(int pose, int cell) const { return tile_cost_[pose * num_cells_ + cell]; }
  int num_poses() const { return num_poses_; }
  // The pose reached from `pose` by moving in direction d (turning in place when blocked).
  int Successor(int pose, int d) const { return next_[pose * 4 + d]; }
  Pos PoseCell(int pose) const { return floor_[pose / 4]; }
  static int PoseDir(int pose) { return pose % 4; }

  // Static nearest-target tables for the default featurization mode (argmin with the list-order
  // tie-break). -1 / kUnreachable when nothing is reachable.
  struct Nearest {
    int16_t cell = -1;
    uint16_t cost = kUnreachable;
  };
  const Nearest& nearest_onion_dispenser(int pose) const { return near_onion_[pose]; }
  const Nearest& nearest_tomato_dispenser(int pose) const { return near_tomato_[pose]; }
  const Nearest& nearest_dish_dispenser(int pose) const { return near_dish_[pose]; }
  const Nearest& nearest_serving(int pose) const { return near_serving_[pose]; }
  // Indices into layout.pots() of the nearest and second-nearest reachable pots, or -1.
  int8_t pot_rank(int pose, int k) const { return pot_rank_[pose * 2 + k]; }

  // min_cost of engine §7 over a list of cells: the minimum and the first cell attaining it.
  Nearest MinCost(int pose, const std::vector<Pos>& tiles, int width) const;

 private:
  int width_;
  int num_cells_;
  int num_poses_;
  std::vector<int> floor_index_;
  std::vector<Pos> floor_;
  std::vector<int> next_;
  std::vector<uint16_t> tile_cost_;
  std::vector<Nearest> near_onion_, near_tomato_, near_dish_, near_serving_;
  std::vector<int8_t> pot_rank_;
};

}  // namespace goat::overcooked
