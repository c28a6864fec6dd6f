// Tabular policies on the Cooperative Matrix Game (algorithms §3.1.2): a policy holds row and
// column logits and plays softmax of each; objectives use exact expected payoffs pᵀPq, optimised
// with Adam (lr 0.05). Self-play is the first method; the population methods build on it.
#pragma once

#include <cstdint>
#include <vector>

#include "game/cmg.h"

namespace goat::training {

struct TabularPolicy {
  std::vector<double> row_logits, col_logits;
  std::vector<double> Row() const;  // softmax
  std::vector<double> Col() const;
};

struct CmgSelfPlayOptions {
  int steps = 200;
  double lr = 0.05;
  double init_std = 0.01;
  uint64_t seed = 0;
};

struct CmgSelfPlayResult {
  TabularPolicy policy;
  std::vector<double> expected_payoff;  // E after each step
};

// Maximises E(softmax θ_r, softmax θ_c) by exact gradient ascent with Adam.
CmgSelfPlayResult CmgSelfPlay(const cmg::MatrixGame& game, const CmgSelfPlayOptions& options);

}  // namespace goat::training
