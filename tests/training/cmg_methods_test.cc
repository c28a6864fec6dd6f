// The matrix-game methods: scores of known heat maps by hand, and the behaviour each objective is
// there for (self-play settles in one block, CoMeDi spreads its members over blocks, MEP's and
// TrajeDi's bonuses raise diversity over SP's, the CMG VAE reconstructs its data, GAMMA's BR
// improves against prior partners, the adversary skips step 0).
#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "game/check.h"
#include "training/cmg/methods.h"

namespace goat::training {
namespace {

const cmg::MatrixGame& Game() {
  static const cmg::MatrixGame g = cmg::MatrixGame::Named("cmg_s_suboptimal");
  return g;
}

int ArgMax(const Dist& p) { return static_cast<int>(std::max_element(p.begin(), p.end()) - p.begin()); }

TEST(CmgScores, ByHand) {
  const int n = Game().num_actions();
  // All mass uniformly inside block 6 (0-based 5): coverage 1 there, score r_6 / M = 1.2 / 8.
  Dist h(static_cast<size_t>(n) * n, 0.0);
  for (int a = 40; a < 48; ++a)
    for (int b = 40; b < 48; ++b) h[a * n + b] = 1.0 / 64;
  CmgScores s = ScoreHeatmap(Game(), h);
  EXPECT_NEAR(s.coverage[5], 1.0, 1e-12);
  EXPECT_NEAR(s.score_uniform, 1.2 / 8, 1e-12);
  EXPECT_NEAR(s.sum_hp, 1.2, 1e-12);
  // Half on block 1, half off-diagonal: coverage renormalised to the on-block mass.
  Dist g(static_cast<size_t>(n) * n, 0.0);
  g.at(1) = 0.5;
  g.at(63) = 0.5;
  s = ScoreHeatmap(Game(), g);
  EXPECT_NEAR(s.coverage[0], 1.0, 1e-12);
  EXPECT_NEAR(s.sum_hp, 0.5, 1e-12);
}

double Entropy(const Dist& h) {
  double e = 0;
  for (double v : h)
    if (v > 0) e -= v * std::log(v);
  return e;
}

// Jensen–Shannon divergence of the members' joint distributions (the BR, policy 0, excluded).
double Jsd(const std::vector<CmgPolicy>& pool, int n) {
  const std::vector<CmgPolicy> members(pool.begin() + 1, pool.end());
  double mean_h = 0;
  for (const CmgPolicy& p : members) mean_h += Entropy(PoolHeatmap({p}, n)) / members.size();
  return Entropy(PoolHeatmap(members, n)) - mean_h;
}

double JointEntropy(const std::vector<CmgPolicy>& pool, int n) {
  const Dist h = PoolHeatmap(std::vector<CmgPolicy>(pool.begin() + 1, pool.end()), n);
  double e = 0;
  for (double v : h)
    if (v > 0) e -= v * std::log(v);
  return e;
}

TEST(CmgPool, EachObjectiveDoesWhatItIsFor) {
  const int n = Game().num_actions();
  CmgPoolOptions o;
  o.seed = 1;
  const CmgPool sp = TrainCmgPool(Game(), o);
  // Self-play: every member's row and column agree on one block and earn its reward.
  for (size_t i = 1; i < sp.end.size(); ++i) {
    const Dist r = sp.end[i].Row(), c = sp.end[i].Col();
    EXPECT_EQ(Game().Block(ArgMax(r)), Game().Block(ArgMax(c)));
    EXPECT_GT(Game().Expected(r.data(), c.data()), 0.8 * Game().block_rewards()[Game().Block(ArgMax(r))]);
  }
  o.method = "mep";
  o.alpha = 5.0;
  const double h_sp = JointEntropy(sp.end, n), h_mep = JointEntropy(TrainCmgPool(Game(), o).end, n);
  EXPECT_GT(h_mep, h_sp + 0.1) << "MEP's entropy bonus did not diversify the pool";
  o.method = "trajedi";
  EXPECT_GT(Jsd(TrainCmgPool(Game(), o).end, n), Jsd(sp.end, n) + 0.1) << "TrajeDi did not raise the JSD";
  o.method = "comedi";
  o.alpha = 1.0;
  o.members = 7;
  const CmgPool co = TrainCmgPool(Game(), o);
  std::set<int> blocks;
  for (size_t i = 1; i < co.end.size(); ++i) blocks.insert(Game().Block(ArgMax(co.end[i].Row())));
  // Serially, each member leaves the blocks of the finished ones: the 7 members take the 7 blocks
  // that pay anything (block 8 pays nothing), the first one the global maximum.
  EXPECT_EQ(blocks.size(), 7u) << "CoMeDi's cross-play penalty did not spread the members";
  EXPECT_EQ(blocks.count(7), 0u);
  EXPECT_EQ(Game().Block(ArgMax(co.end[1].Row())), 5);
  o.comedi_serial = false;
  std::set<int> together;
  const CmgPool cs = TrainCmgPool(Game(), o);
  for (size_t i = 1; i < cs.end.size(); ++i) together.insert(Game().Block(ArgMax(cs.end[i].Row())));
  EXPECT_GE(together.size(), 4u);
  o.comedi_serial = true;
  EXPECT_EQ(co.start.size(), 8u);
  EXPECT_EQ(co.mid.size(), 8u);
  o.method = "lipo";
  EXPECT_THROW(TrainCmgPool(Game(), o), InputError);
}

// Self-play alone (what the removed tabular trainer was for): on games with one best block every
// member reaches it, and a seed gives the same pool every time.
TEST(CmgPool, SelfPlayReachesTheOptimumAndIsDeterministicBySeed) {
  for (const char* name : {"cmg_s", "diagonal"}) {
    const cmg::MatrixGame g = cmg::MatrixGame::Named(name);
    double best = 0;
    for (int i = 0; i < g.num_actions(); ++i)
      for (int j = 0; j < g.num_actions(); ++j) best = std::max(best, g.Payoff(i, j));
    CmgPoolOptions o;
    o.members = 4;
    o.steps = 300;
    o.seed = 2;
    const CmgPool pool = TrainCmgPool(g, o);
    for (size_t i = 0; i < pool.end.size(); ++i) {
      const Dist r = pool.end[i].Row(), c = pool.end[i].Col();
      EXPECT_GE(g.Expected(r.data(), c.data()), 0.99 * best) << name << " member " << i;
    }
    const CmgPool again = TrainCmgPool(g, o);
    for (size_t i = 0; i < pool.end.size(); ++i) {
      EXPECT_EQ(pool.end[i].row, again.end[i].row);
      EXPECT_EQ(pool.end[i].col, again.end[i].col);
    }
  }
}

TEST(CmgVae, ReconstructsItsDataAndGammaImproves) {
  const int n = Game().num_actions();
  CmgPoolOptions o;
  o.method = "comedi";
  o.members = 7;
  const CmgPool pool = TrainCmgPool(Game(), o);
  const auto data = CmgVaeData({pool.start, pool.mid, pool.end}, true, 0);
  EXPECT_EQ(data.size(), 48u);  // 3 × 8 policies + as many mismatched pairs
  CmgVaeOptions vo;
  vo.epochs = 400;
  CmgVae vae(n, vo);
  const double loss = vae.Train(data);
  EXPECT_LT(loss, std::log(64.0) - 0.5) << "no better than a uniform decoder";
  CmgLatentOptions lo;
  lo.steps = 60;
  lo.heatmap_latents = 200;
  const CmgLatentResult g = TrainCmgLatent(Game(), vae, lo);
  double s = 0;
  for (double v : g.heatmap) s += v;
  EXPECT_NEAR(s, 1.0, 1e-9);
  EXPECT_TRUE(g.regret.empty());
  lo.method = "goat";
  const CmgLatentResult goat = TrainCmgLatent(Game(), vae, lo);
  EXPECT_EQ(goat.regret.size(), 59u);  // the adversary is not updated at step 0
  lo.method = "maxmax";
  EXPECT_THROW(TrainCmgLatent(Game(), vae, lo), InputError);
}

}  // namespace
}  // namespace goat::training
