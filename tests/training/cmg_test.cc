// Self-play on the Cooperative Matrix Game reaches the optimal joint payoff.
#include <gtest/gtest.h>

#include <algorithm>

#include "training/cmg.h"

namespace goat::training {
namespace {

TEST(CmgSelfPlayTest, ReachesTheOptimalJointPayoff) {
  // cmg_s: 8 blocks of 8, rewards 0.5 … 1.0; the best block pays 1.0.
  for (const char* name : {"cmg_s", "diagonal"}) {
    const cmg::MatrixGame g = cmg::MatrixGame::Named(name);
    double best = 0;
    for (int i = 0; i < g.num_actions(); ++i)
      for (int j = 0; j < g.num_actions(); ++j) best = std::max(best, g.Payoff(i, j));
    for (uint64_t seed = 0; seed < 4; ++seed) {
      CmgSelfPlayOptions o;
      o.seed = seed;
      o.steps = 300;
      CmgSelfPlayResult r = CmgSelfPlay(g, o);
      EXPECT_GE(r.expected_payoff.back(), 0.99 * best) << name << " seed " << seed;
      // Monotone enough: the last value is the best seen within a small tolerance.
      EXPECT_GE(r.expected_payoff.back() + 1e-3,
                *std::max_element(r.expected_payoff.begin(), r.expected_payoff.end()));
    }
  }
}

TEST(CmgSelfPlayTest, DeterministicBySeed) {
  const cmg::MatrixGame g = cmg::MatrixGame::Named("cmg_s_suboptimal");
  CmgSelfPlayOptions o;
  o.seed = 3;
  EXPECT_EQ(CmgSelfPlay(g, o).expected_payoff, CmgSelfPlay(g, o).expected_payoff);
}

}  // namespace
}  // namespace goat::training
