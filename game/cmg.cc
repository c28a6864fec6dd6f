#include "game/cmg.h"

#include <cmath>

#include "game/check.h"

namespace goat::cmg {

MatrixGame MatrixGame::FromBlocks(std::string name, std::vector<int> block_sizes,
                                  std::vector<double> block_rewards) {
  if (block_sizes.empty() || block_sizes.size() != block_rewards.size())
    throw InputError("a matrix game needs as many block rewards as block sizes (got " +
                     std::to_string(block_sizes.size()) + " sizes, " +
                     std::to_string(block_rewards.size()) + " rewards)");
  MatrixGame g;
  g.name_ = std::move(name);
  for (size_t m = 0; m < block_sizes.size(); ++m) {
    if (block_sizes[m] <= 0 || block_sizes[m] > 4096)
      throw InputError("block " + std::to_string(m + 1) + " size must be 1..4096");
    for (int k = 0; k < block_sizes[m]; ++k) g.block_of_.push_back(static_cast<int>(m));
  }
  g.n_ = static_cast<int>(g.block_of_.size());
  if (g.n_ > 4096) throw InputError("a matrix game has at most 4096 actions");
  g.sizes_ = std::move(block_sizes);
  g.rewards_ = std::move(block_rewards);
  g.payoff_.assign(static_cast<size_t>(g.n_) * g.n_, 0.0);
  for (int r = 0; r < g.n_; ++r)
    for (int c = 0; c < g.n_; ++c)
      if (g.block_of_[r] == g.block_of_[c])
        g.payoff_[static_cast<size_t>(r) * g.n_ + c] = g.rewards_[g.block_of_[r]];
  return g;
}

MatrixGame MatrixGame::FromMatrix(std::string name, int n, std::vector<double> payoff) {
  if (n <= 0 || n > 4096 || payoff.size() != static_cast<size_t>(n) * n)
    throw InputError("a payoff matrix must be n x n with 1 <= n <= 4096");
  MatrixGame g;
  g.name_ = std::move(name);
  g.n_ = n;
  g.sizes_ = {n};
  g.rewards_ = {0.0};
  g.block_of_.assign(n, 0);
  g.payoff_ = std::move(payoff);
  g.blocks_ = false;
  return g;
}

namespace {
// Three decimals, ties to even, as the generator's Python rounding does (0.0625 -> 0.062).
double Round3(double x) { return std::nearbyint(x * 1000.0) / 1000.0; }
}  // namespace

std::vector<std::string> MatrixGame::Names() {
  return {"cmg_s", "cmg_s_suboptimal", "cmg_s_negative", "cmg_needle", "cmg_needle_h",
          "cmg_h", "cmg_ht",           "diagonal",       "lipo_cmg_s", "lipo_cmg_h"};
}

MatrixGame MatrixGame::Named(std::string_view name) {
  std::vector<int> eight(8, 8);
  if (name == "cmg_s" || name == "cmg_s_negative") {
    std::vector<double> r;
    bool neg = name == "cmg_s_negative";
    for (int m = 0; m < 8; ++m)
      r.push_back(Round3(neg ? -1.0 + 2.0 * m / 7.0 : 0.5 + 0.5 * m / 7.0));
    return FromBlocks(std::string(name), eight, r);
  }
  if (name == "cmg_s_suboptimal")
    return FromBlocks(std::string(name), eight, {1.0, 1.0, 0.1, 0.1, 0.3, 1.2, 0.2, 0.0});
  if (name == "cmg_needle")
    return FromBlocks(std::string(name), eight, {0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 10.0});
  if (name == "cmg_needle_h")
    return FromBlocks(std::string(name), {8, 8, 8, 8, 8, 8, 8, 2},
                      {0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 5.0});
  if (name == "cmg_h" || name == "cmg_ht" || name == "lipo_cmg_h") {
    std::vector<int> sizes;
    std::vector<double> r;
    for (int k = 1; k <= 32; ++k) {
      sizes.push_back(name == "lipo_cmg_h" ? 33 - k : k);
      r.push_back(name == "cmg_ht" ? Round3(1.0 / k) : 1.0);
    }
    return FromBlocks(std::string(name), sizes, r);
  }
  if (name == "lipo_cmg_s")
    return FromBlocks(std::string(name), std::vector<int>(32, 8), std::vector<double>(32, 1.0));
  if (name == "diagonal") {
    // Identity payoff, except that row 1 pays on column 0 instead of column 1.
    const int n = 20;
    std::vector<double> p(static_cast<size_t>(n) * n, 0.0);
    for (int i = 0; i < n; ++i) p[static_cast<size_t>(i) * n + i] = 1.0;
    p[1 * n + 1] = 0.0;
    p[1 * n + 0] = 1.0;
    return FromMatrix(std::string(name), n, p);
  }
  std::string known;
  for (const auto& n : Names()) known += (known.empty() ? "" : ", ") + n;
  throw InputError("unknown matrix game '" + std::string(name) + "'; known: " + known);
}

double MatrixGame::Play(int row, int col) const {
  if (row < 0 || row >= n_ || col < 0 || col >= n_)
    throw InputError("matrix game actions must be in [0, " + std::to_string(n_) + "), got (" +
                     std::to_string(row) + ", " + std::to_string(col) + ")");
  return Payoff(row, col);
}

double MatrixGame::Expected(const double* p, const double* q) const {
  if (!blocks_) {
    double total = 0;
    for (int r = 0; r < n_; ++r)
      for (int c = 0; c < n_; ++c) total += p[r] * Payoff(r, c) * q[c];
    return total;
  }
  // Block structure: pᵀPq = Σ_m r_m (Σ_{i∈m} p_i)(Σ_{j∈m} q_j).
  double total = 0;
  int start = 0;
  for (size_t m = 0; m < sizes_.size(); ++m) {
    double sp = 0, sq = 0;
    for (int k = start; k < start + sizes_[m]; ++k) {
      sp += p[k];
      sq += q[k];
    }
    total += rewards_[m] * sp * sq;
    start += sizes_[m];
  }
  return total;
}

}  // namespace goat::cmg
