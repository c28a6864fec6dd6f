// Every method of the paper on the Cooperative Matrix Game (algorithms §3.1), with exact expected
// payoffs and analytic gradients on tabular softmax policies:
//   populations with a best response (policy 0) trained against them: SP, MEP (α·H(π̄)), TrajeDi
//   (α·[H(π̄) − mean H(π_i)]), CoMeDi (simplified: −SP_i + α·max_j XP(i, j), no mixed-play);
//   the CMG VAE over the CoMeDi pools' (row, column) pairs; GAMMA (the BR against q(z), z ~ N(0, I));
//   GOAT as released ("faithful": one scalar regret, log-density at the reparameterised sample)
//   and corrected (per-sample standardised regret, REINFORCE at a detached z'); MiniMax (the
//   corrected GOAT minimising the cooperator's cross-play payoff).
// Each method yields a normalised 64×64 partner-distribution heat map and the scores of §3.1.6.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "game/cmg.h"

namespace goat::training {

using Dist = std::vector<double>;  // a probability vector over n actions

struct CmgPolicy {
  std::vector<double> row, col;  // logits
  Dist Row() const;
  Dist Col() const;
};

struct CmgPoolOptions {
  std::string method = "sp";  // sp, mep, trajedi, comedi
  int members = 8;            // population members beside the BR (CoMeDi: 7, so its pool of 8 includes the BR)
  int steps = 200;
  double lr = 0.05, alpha = 1.0, init_std = 0.01;
  uint64_t seed = 0;
  // CoMeDi: the penalty's gradient also reaches the partner j* (one summed loss differentiated
  // as a whole) instead of only member i's own parameters.
  bool comedi_joint_gradient = false;
  // CoMeDi's serial schedule: each member trains in turn against the finished ones, then the BR
  // against the finished pool (false: all simultaneously, the max over the members' current
  // policies).
  bool comedi_serial = true;
};

struct CmgPool {
  // Snapshots of all policies (index 0 the BR): before any update, after the update with 0-based
  // step 100, after the last update.
  std::vector<CmgPolicy> start, mid, end;
};

CmgPool TrainCmgPool(const cmg::MatrixGame& game, const CmgPoolOptions& o);

// ---- VAE (§3.1.3) ----------------------------------------------------------------------------------

struct CmgVaeOptions {
  int z_dim = 4, hidden = 128, epochs = 2000, batch = 64;
  double beta = 0.1, lr = 1e-2;
  bool augment = true;  // + one mismatched (row of i, column of j ≠ i) pair per policy
  uint64_t seed = 0;
};

class CmgVae {
 public:
  CmgVae(int n, const CmgVaeOptions& o);
  ~CmgVae();
  // Trains on (row, column) distribution pairs; returns the final epoch's loss.
  double Train(const std::vector<std::pair<Dist, Dist>>& data);
  // q(z) = softmax(decoder(z)), and its gradient: dL/dz given dL/dq.
  Dist Decode(const std::vector<double>& z);
  std::vector<double> DecodeBackward(const std::vector<double>& z, const Dist& d_q);
  int z_dim() const { return o_.z_dim; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  CmgVaeOptions o_;
  int n_;
};

// The training pairs of §3.1.3: every policy of the stored pools as (row, column), plus (if
// augment) one mismatched pair per policy.
std::vector<std::pair<Dist, Dist>> CmgVaeData(const std::vector<std::vector<CmgPolicy>>& pools, bool augment,
                                              uint64_t seed);

// ---- Latent cooperators (§3.1.4) --------------------------------------------------------------------

struct CmgLatentOptions {
  std::string method = "gamma";  // gamma, goat_faithful, goat, minimax
  int steps = 200, batch = 16;
  double lr = 0.05;            // the BR's Adam
  double adversary_lr = 0.05, adversary_eps = 1e-5;
  double kl_coef = 0.0005, entropy_coef = 0.004;
  int adversary_hidden = 64;
  int heatmap_latents = 10000;
  uint64_t seed = 0;
};

struct CmgLatentResult {
  CmgPolicy br;
  Dist heatmap;                        // n×n, sums to 1: mean of q(z) ⊗ q(z) over the final latents
  std::vector<std::vector<double>> latents;  // the final latent sample used for the heat map (first 1000)
  std::vector<double> regret;          // per step (GOAT variants), the raw batch-mean regret
};

CmgLatentResult TrainCmgLatent(const cmg::MatrixGame& game, CmgVae& vae, const CmgLatentOptions& o);

// ---- Scores (§3.1.5, §3.1.6) --------------------------------------------------------------------------

// The mean joint distribution of a pool (every policy's row ⊗ column), n×n.
Dist PoolHeatmap(const std::vector<CmgPolicy>& pool, int n);
struct CmgScores {
  std::vector<double> coverage;  // per block, normalised to sum 1
  double score_uniform = 0;      // (1/M) Σ_m c'_m r_m
  double sum_hp = 0;             // Σ H ⊙ P
};
CmgScores ScoreHeatmap(const cmg::MatrixGame& game, const Dist& heatmap);

// goat reproduce cmg: every method over `seeds` seeds; heat maps of seed 0; results.json content
// (heat maps under "heatmaps", n×n row-major).
struct CmgReproduceOptions {
  int seeds = 4;
  int comedi_members = 7;     // beside its BR (the released pool of 8 includes the BR)
  double comedi_alpha = 1.0;
  bool comedi_joint_gradient = false;
  bool comedi_serial = true;
};
nlohmann::json ReproduceCmg(const std::string& game_name, const CmgReproduceOptions& o,
                            const std::function<void(const std::string&)>& log);

}  // namespace goat::training
