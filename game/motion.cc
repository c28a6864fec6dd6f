#include "game/motion.h"

#include <algorithm>

namespace goat::overcooked {

MotionPlanner::MotionPlanner(const Layout& layout)
    : width_(layout.width()), num_cells_(layout.num_cells()) {
  floor_index_.assign(num_cells_, -1);
  std::vector<Pos>& floor = floor_;
  for (int y = 0; y < layout.height(); ++y)
    for (int x = 0; x < width_; ++x)
      if (layout.IsFloor(x, y)) {
        floor_index_[y * width_ + x] = static_cast<int>(floor.size());
        floor.push_back(Pos{static_cast<uint8_t>(x), static_cast<uint8_t>(y)});
      }
  num_poses_ = static_cast<int>(floor.size()) * 4;

  // Successors of each pose: one per direction (engine §7).
  std::vector<int>& next = next_;
  next.resize(static_cast<size_t>(num_poses_) * 4);
  for (int f = 0; f < static_cast<int>(floor.size()); ++f)
    for (int o = 0; o < 4; ++o)
      for (int d = 0; d < 4; ++d) {
        int nx = floor[f].x + kDx[d], ny = floor[f].y + kDy[d];
        int nf = layout.IsFloor(nx, ny) ? floor_index_[ny * width_ + nx] : f;
        next[(f * 4 + o) * 4 + d] = nf * 4 + d;
      }

  // Goal poses of every feature tile: stand next to it, facing it.
  std::vector<std::vector<int>> goals(num_cells_);
  for (int cell = 0; cell < num_cells_; ++cell) {
    if (layout.terrain_at(cell) == Terrain::kFloor) continue;
    int cx = cell % width_, cy = cell / width_;
    for (int d = 0; d < 4; ++d) {
      int ax = cx + kDx[d], ay = cy + kDy[d];
      if (layout.IsFloor(ax, ay))
        goals[cell].push_back(floor_index_[ay * width_ + ax] * 4 + kOpposite[d]);
    }
  }

  // Breadth-first search from every pose; only the tile costs are kept.
  tile_cost_.assign(static_cast<size_t>(num_poses_) * num_cells_, kUnreachable);
  std::vector<int> queue(num_poses_);
  std::vector<uint16_t> dist(num_poses_);
  for (int s = 0; s < num_poses_; ++s) {
    std::fill(dist.begin(), dist.end(), kUnreachable);
    int head = 0, tail = 0;
    dist[s] = 0;
    queue[tail++] = s;
    while (head < tail) {
      int u = queue[head++];
      for (int d = 0; d < 4; ++d) {
        int v = next[u * 4 + d];
        if (dist[v] == kUnreachable) {
          dist[v] = static_cast<uint16_t>(dist[u] + 1);
          queue[tail++] = v;
        }
      }
    }
    uint16_t* row = &tile_cost_[static_cast<size_t>(s) * num_cells_];
    for (int cell = 0; cell < num_cells_; ++cell) {
      uint16_t best = kUnreachable;
      for (int g : goals[cell]) best = std::min(best, dist[g]);
      if (best != kUnreachable) row[cell] = static_cast<uint16_t>(best + 1);
    }
  }

  near_onion_.resize(num_poses_);
  near_tomato_.resize(num_poses_);
  near_dish_.resize(num_poses_);
  near_serving_.resize(num_poses_);
  pot_rank_.assign(static_cast<size_t>(num_poses_) * 2, -1);
  for (int s = 0; s < num_poses_; ++s) {
    near_onion_[s] = MinCost(s, layout.onion_dispensers(), width_);
    near_tomato_[s] = MinCost(s, layout.tomato_dispensers(), width_);
    near_dish_[s] = MinCost(s, layout.dish_dispensers(), width_);
    near_serving_[s] = MinCost(s, layout.serving(), width_);
    // Nearest pot, then the nearest of the rest (engine §9.1 pot rule).
    int first = -1;
    for (int k = 0; k < 2; ++k) {
      uint16_t best = kUnreachable;
      int arg = -1;
      for (int p = 0; p < static_cast<int>(layout.pots().size()); ++p) {
        if (p == first) continue;
        uint16_t c = TileCost(s, layout.Cell(layout.pots()[p]));
        if (c < best) {
          best = c;
          arg = p;
        }
      }
      pot_rank_[s * 2 + k] = static_cast<int8_t>(arg);
      if (arg < 0) break;
      first = arg;
    }
  }
}

MotionPlanner::Nearest MotionPlanner::MinCost(int pose, const std::vector<Pos>& tiles,
                                              int width) const {
  Nearest n;
  for (Pos p : tiles) {
    int cell = p.y * width + p.x;
    uint16_t c = TileCost(pose, cell);
    if (c < n.cost) {
      n.cost = c;
      n.cell = static_cast<int16_t>(cell);
    }
  }
  return n;
}

}  // namespace goat::overcooked
