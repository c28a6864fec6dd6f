// The one-step Cooperative Matrix Game (algorithms spec §3.1): two players pick actions at once
// and both receive P[row, col] from a block-diagonal common-payoff matrix.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace goat::cmg {

class MatrixGame {
 public:
  // Block m covers rows and columns [k_1 + … + k_{m−1}, k_1 + … + k_m) and pays r_m; every
  // off-block cell pays 0.
  static MatrixGame FromBlocks(std::string name, std::vector<int> block_sizes,
                               std::vector<double> block_rewards);
  // A game with an explicit n x n payoff (row-major), without block structure.
  static MatrixGame FromMatrix(std::string name, int n, std::vector<double> payoff);
  // The games of the CMG and LIPO code bases: cmg_s, cmg_s_suboptimal (the paper's Fig. 2 game),
  // cmg_s_negative, cmg_needle, cmg_needle_h, cmg_h, cmg_ht, diagonal, lipo_cmg_s, lipo_cmg_h
  // (data/cmg/payoff_matrices.json).
  static MatrixGame Named(std::string_view name);
  static std::vector<std::string> Names();

  const std::string& name() const { return name_; }
  int num_actions() const { return n_; }
  bool block_diagonal() const { return blocks_; }
  int num_blocks() const { return static_cast<int>(sizes_.size()); }
  const std::vector<int>& block_sizes() const { return sizes_; }
  const std::vector<double>& block_rewards() const { return rewards_; }
  // Block of an action, 0-based.
  int Block(int action) const { return block_of_[action]; }
  double Payoff(int row, int col) const { return payoff_[static_cast<size_t>(row) * n_ + col]; }
  // One episode: throws InputError for actions outside [0, n).
  double Play(int row, int col) const;
  // Exact expected payoff pᵀ P q of mixed strategies p (row) and q (column).
  double Expected(const double* p, const double* q) const;

 private:
  std::string name_;
  int n_ = 0;
  std::vector<int> sizes_;
  std::vector<double> rewards_;
  std::vector<int> block_of_;
  std::vector<double> payoff_;
  bool blocks_ = true;
};

}  // namespace goat::cmg
