// Cooperative Matrix Game payoffs and Cooperative Reaching Game rules and heuristics, checked
// against tests/data/{cmg,crg}/ and the algorithms spec §3.
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <set>

#include "game/check.h"
#include "game/cmg.h"
#include "game/crg.h"
#include "tests/support/data.h"

namespace goat {
namespace {

using nlohmann::json;

TEST(MatrixGame, PayoffsMatchTheDataFileCellByCell) {
  json data = json::parse(std::ifstream(testing::DataPath("cmg/payoff_matrices.json")));
  ASSERT_EQ(data.size(), 10u);
  ASSERT_EQ(cmg::MatrixGame::Names().size(), 10u);
  int matrices = 0;
  for (const auto& m : data) {
    cmg::MatrixGame g = cmg::MatrixGame::Named(m["name"].get<std::string>());
    ASSERT_EQ(g.num_actions(), m["n_actions"].get<int>());
    if (m.contains("k_m")) {
      ASSERT_TRUE(g.block_diagonal());
      EXPECT_EQ(g.block_sizes(), m["k_m"].get<std::vector<int>>());
      for (int b = 0; b < g.num_blocks(); ++b)
        EXPECT_DOUBLE_EQ(g.block_rewards()[b], m["r_m"][b].get<double>())
            << m["name"] << " block " << b;
    }
    if (!m.contains("payoff_matrix")) continue;
    ++matrices;
    const auto& P = m["payoff_matrix"];
    for (int r = 0; r < g.num_actions(); ++r)
      for (int c = 0; c < g.num_actions(); ++c)
        ASSERT_DOUBLE_EQ(g.Payoff(r, c), P[r][c].get<double>()) << m["name"];
  }
  EXPECT_EQ(matrices, 6);
}

TEST(MatrixGame, ExpectedPayoffAndPlay) {
  cmg::MatrixGame g = cmg::MatrixGame::Named("cmg_s_suboptimal");
  EXPECT_EQ(g.Play(40, 47), 1.2);  // block 6 is the global maximum
  EXPECT_EQ(g.Play(0, 8), 0.0);
  EXPECT_THROW(g.Play(64, 0), InputError);
  EXPECT_THROW(cmg::MatrixGame::Named("nope"), InputError);
  std::vector<double> p(64), q(64);
  Rng rng(3);
  double sp = 0, sq = 0;
  for (int i = 0; i < 64; ++i) {
    p[i] = rng.Uniform();
    q[i] = rng.Uniform();
    sp += p[i];
    sq += q[i];
  }
  for (int i = 0; i < 64; ++i) {
    p[i] /= sp;
    q[i] /= sq;
  }
  double brute = 0;
  for (int r = 0; r < 64; ++r)
    for (int c = 0; c < 64; ++c) brute += p[r] * g.Payoff(r, c) * q[c];
  EXPECT_NEAR(g.Expected(p.data(), q.data()), brute, 1e-12);
}

TEST(ReachingGame, RulesFollowTheSpec) {
  json spec = json::parse(std::ifstream(testing::DataPath("crg/spec.json")));
  const auto& v = spec["variants"]["brdiv_original"];
  ASSERT_EQ(v["goals"].size(), 4u);
  for (int g = 0; g < 4; ++g) {
    EXPECT_EQ(crg::kGoals[g].x, v["goals"][g]["pos"][0].get<int>());
    EXPECT_EQ(crg::kGoals[g].y, v["goals"][g]["pos"][1].get<int>());
    EXPECT_EQ(crg::kGoals[g].reward, v["goals"][g]["reward"].get<double>());
  }
  EXPECT_EQ(crg::kMaxSteps, v["max_episode_steps"].get<int>());
  Rng rng(1);
  std::set<std::pair<int, int>> starts;
  for (int k = 0; k < 500; ++k) {
    crg::State s = crg::Reset(rng);
    for (int i = 0; i < 2; ++i) {
      ASSERT_TRUE(s.x[i] >= 1 && s.x[i] <= 3 && s.y[i] >= 1 && s.y[i] <= 3);
      starts.insert({s.x[i], s.y[i]});
    }
  }
  EXPECT_EQ(starts.size(), 9u);
  crg::State s;
  s.x = {0, 1};
  s.y = {1, 0};
  EXPECT_EQ(crg::Step(s, crg::kLeft, crg::kUp), 0.0);  // both moves leave the grid: NONE
  EXPECT_EQ(s.x[0], 0);
  EXPECT_EQ(s.y[1], 0);
  EXPECT_EQ(crg::Step(s, crg::kUp, crg::kLeft), 1.0);  // both on (0,0)
  EXPECT_TRUE(s.done);
  EXPECT_THROW(crg::Step(s, 0, 0), InputError);
  crg::State t;
  t.x = {2, 2};
  t.y = {2, 2};  // sharing a non-corner cell: allowed, no reward
  EXPECT_EQ(crg::Step(t, crg::kNone, crg::kNone), 0.0);
  EXPECT_THROW(crg::Step(t, 5, 0), InputError);
  for (int k = 1; k < crg::kMaxSteps; ++k) crg::Step(t, crg::kNone, crg::kNone);
  EXPECT_TRUE(t.done);  // truncation after 50 steps
  crg::State u;
  u.x = {0, 4};
  u.y = {4, 0};
  EXPECT_EQ(crg::Step(u, crg::kNone, crg::kNone), 0.0);  // different corners pay nothing
  EXPECT_EQ(crg::Observe(u, 1), (std::array<int, 4>{4, 0, 0, 4}));
}

TEST(ReachingGame, MoveRulePriority) {
  EXPECT_EQ(crg::MoveToward(2, 2, 0, 0), crg::kLeft);
  EXPECT_EQ(crg::MoveToward(2, 2, 2, 0), crg::kUp);
  EXPECT_EQ(crg::MoveToward(2, 2, 4, 0), crg::kUp);
  EXPECT_EQ(crg::MoveToward(2, 2, 4, 4), crg::kRight);
  EXPECT_EQ(crg::MoveToward(2, 2, 2, 4), crg::kDown);
  EXPECT_EQ(crg::MoveToward(2, 2, 2, 2), crg::kNone);
}

// Target chosen by heuristic `id` sitting at (hx, hy) with the learner at (lx, ly).
std::map<int, int> Targets(int id, int hx, int hy, int lx, int ly, int trials = 400) {
  std::map<int, int> count;
  Rng rng(11);
  for (int k = 0; k < trials; ++k) {
    crg::Heuristic h(id);
    crg::State s;
    s.x = {lx, hx};
    s.y = {ly, hy};
    h.Act(s, 1, rng);
    count[h.target()]++;
  }
  return count;
}

TEST(ReachingGame, ElevenHeuristics) {
  // Goals: 0 (0,0) 1.0, 1 (4,4) 1.0, 2 (0,4) 0.75, 3 (4,0) 0.75.
  EXPECT_EQ(Targets(1, 1, 1, 3, 3), (std::map<int, int>{{0, 400}}));  // nearest
  EXPECT_EQ(Targets(2, 1, 1, 3, 3), (std::map<int, int>{{1, 400}}));  // farthest
  EXPECT_EQ(Targets(3, 3, 3, 1, 1), (std::map<int, int>{{1, 400}}));  // nearer 1.0
  EXPECT_EQ(Targets(4, 3, 3, 1, 1), (std::map<int, int>{{0, 400}}));  // farther 1.0
  EXPECT_EQ(Targets(5, 1, 3, 3, 1), (std::map<int, int>{{2, 400}}));  // nearer 0.75
  EXPECT_EQ(Targets(6, 1, 3, 3, 1), (std::map<int, int>{{3, 400}}));  // farther 0.75
  EXPECT_EQ(Targets(8, 1, 1, 3, 3), (std::map<int, int>{{1, 400}}));  // nearest to learner
  EXPECT_EQ(Targets(9, 1, 1, 1, 3).size(), 2u);                       // tie at the learner
  EXPECT_EQ(Targets(9, 3, 3, 1, 2), (std::map<int, int>{{0, 400}}));  // 1.0 goal nearest learner
  // Ties are broken uniformly at random.
  auto tie = Targets(1, 2, 2, 1, 1);  // all four corners at distance 4
  EXPECT_EQ(tie.size(), 4u);
  for (auto [g, c] : tie) EXPECT_NEAR(c, 100, 40) << g;
  auto h3tie = Targets(3, 1, 3, 2, 2);  // (0,0) and (4,4) both at distance 4
  EXPECT_EQ(h3tie.size(), 2u);
  auto h7 = Targets(7, 2, 2, 1, 1, 2000);
  EXPECT_EQ(h7.size(), 4u);
  for (auto [g, c] : h7) EXPECT_NEAR(c, 500, 100) << g;

  Rng rng(2);
  // H1..H7 keep their first target; H8 re-targets as the learner moves.
  crg::Heuristic h1(1), h8(8), h10(10), h11(11);
  crg::State s;
  s.x = {3, 1};
  s.y = {3, 1};
  EXPECT_EQ(h1.Act(s, 1, rng), crg::kLeft);
  EXPECT_EQ(h8.Act(s, 1, rng), crg::kRight);  // learner at (3,3): goal (4,4)
  s.x[0] = 1;                                 // learner now at (1,3): goal (0,4)
  EXPECT_EQ(h8.Act(s, 1, rng), crg::kLeft);
  EXPECT_EQ(h8.target(), 2);
  s.x[0] = 4;
  s.y[0] = 4;
  EXPECT_EQ(h1.Act(s, 1, rng), crg::kLeft);  // still (0,0)
  EXPECT_EQ(h1.target(), 0);
  EXPECT_EQ(h10.Act(s, 1, rng), crg::kRight);  // toward the learner at (4,4)
  s.x = {1, 1};
  s.y = {1, 1};
  EXPECT_EQ(h10.Act(s, 1, rng), crg::kNone);
  std::map<int, int> acts;
  for (int k = 0; k < 5000; ++k) acts[h11.Act(s, 1, rng)]++;
  EXPECT_EQ(acts.size(), 5u);
  for (auto [a, c] : acts) EXPECT_NEAR(c, 1000, 150) << a;
  EXPECT_THROW(crg::Heuristic(0), InputError);
  EXPECT_THROW(crg::Heuristic(12), InputError);
}

// A learner that walks to the heuristic's goal earns that goal's value with H1..H9.
TEST(ReachingGame, HeuristicsReachTheirGoals) {
  for (int id = 1; id <= 9; ++id) {
    Rng rng(100 + id);
    for (int ep = 0; ep < 20; ++ep) {
      crg::State s = crg::Reset(rng);
      crg::Heuristic h(id);
      double ret = 0;
      int goal = -1;
      while (!s.done) {
        int a1 = h.Act(s, 1, rng);
        if (goal < 0 || id >= 8) goal = h.target();
        int a0 = crg::MoveToward(s.x[0], s.y[0], crg::kGoals[goal].x, crg::kGoals[goal].y);
        ret += crg::Step(s, a0, a1);
      }
      EXPECT_GT(ret, 0) << "H" << id << " episode " << ep;
      EXPECT_LE(ret, 1.0);
    }
  }
}

}  // namespace
}  // namespace goat
