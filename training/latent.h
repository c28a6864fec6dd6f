// Cooperators trained against partners decoded from the VAE's latent space (algorithms §2.5–2.7):
//   GAMMA    z_e ~ N(0, I) per environment and episode;
//   GOAT     z'_e from an adversary over the latent space that maximises regret (the partner's
//            self-play return − its cross-play return with the cooperator), REINFORCE with a KL
//            term, alternating with the cooperator's MAPPO update;
//   MiniMax  the same adversary minimising the cooperator's cross-play return (the ablation).
// The cooperator sits in seat e mod 2 of environment e; the decoder (frozen) plays the other seat
// with its own GRU state carried over the whole episode; the critic's policy-id plane is −1.
#pragma once

#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "agents/nn/layers.h"
#include "agents/nn/optim.h"
#include "training/partners.h"
#include "training/trainer.h"

namespace goat::training {

class GammaTrainer : public MappoTrainer {
 public:
  GammaTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed,
               std::shared_ptr<LatentDecoder> decoder, const std::string& algorithm = "gamma");
  IterationStats Iterate() override;

 protected:
  // The plan for latents z (one per environment): the learner in seat e mod 2, the decoder with
  // z[e] in the other.
  EpisodePlan LatentPlan(const std::vector<std::vector<float>>& z) const;
  std::shared_ptr<LatentPartner> partner_;
};

// ---- The adversary (§2.6.1) --------------------------------------------------------------------

struct AdversaryOptions {
  std::string objective = "regret";  // regret (GOAT) or minimax
  int hidden = 128;
  double lr = 1e-3, weight_decay = 1e-4, adam_eps = 1e-8;
  double kl_coef = 0.003;      // c_KL (the paper's table: 5.0)
  double entropy_coef = 0;     // c_H
  bool mean_clip = true;       // shift the batch's mean into [−bound, bound]
  double mean_clip_bound = 0.2;
  // false: the KL and entropy terms carry no gradient (the released MiniMax code, pitfall 8).
  bool regularise = true;
};

// ε → (m, ℓ): Linear z→h, ReLU, h→h, ReLU, h→h, ReLU, h→2z; m = the first z outputs shifted by
// one scalar so that the batch's mean lies in [−bound, bound]; ℓ = 4·tanh(u) + 1, σ = exp(ℓ) + 1e-6.
class Adversary : public nn::Module {
 public:
  Adversary(int z_dim, const AdversaryOptions& o);
  void Init(Rng& rng);
  struct Out {
    std::vector<float> m, sigma;  // [B][z], after the mean shift
  };
  // Forward for a batch of ε [B][z] (keeps what Backward needs).
  Out Forward(const std::vector<std::vector<float>>& eps);
  // Gradients of a loss given dL/dm and dL/dσ (after the shift) for the last Forward.
  void Backward(const std::vector<float>& d_m, const std::vector<float>& d_sigma);
  int z_dim() const { return z_; }
  const AdversaryOptions& options() const { return o_; }

 private:
  int z_;
  AdversaryOptions o_;
  nn::Linear l1_, l2_, l3_, l4_;
  nn::ReLU r1_, r2_, r3_;
  nn::Tensor x_, t_[7], d_[7];
  std::vector<double> u_;  // pre-tanh
  bool shifted_ = false;
};

struct AdversaryStep {
  double loss = 0, kl = 0, mean_log_prob = 0, weighted_log_prob = 0;
  double entropy_after = 0;  // mean per-dimension entropy of N(m, σ²) after the step, same ε
  double policy_update_kl = 0;  // KL(before ‖ after) on fresh noise, mean per sample
};

// The adversary's loss over one batch (§2.6.2 step 4), its gradient and one Adam step:
// L = −(1/B) Σ_b A_b Σ_d log N(z'_bd; m_bd, σ_bd) + c_KL (1/(zB)) Σ KL(N(m, σ²) ‖ N(0, 1))
//     − c_H (1/(zB)) Σ ½ log(2πe σ²), at the stored ε and z' (the parameters have not moved
// since they were sampled). advantages = the standardised regret (or −J_XP for MiniMax).
AdversaryStep AdversaryUpdate(Adversary& adv, nn::Adam& opt, const std::vector<std::vector<float>>& eps,
                              const std::vector<std::vector<float>>& z, const std::vector<double>& advantages,
                              Rng& fresh);
// The loss at the adversary's current parameters, its gradient accumulated into them (zeroed first).
double AdversaryGradient(Adversary& adv, const std::vector<std::vector<float>>& eps,
                         const std::vector<std::vector<float>>& z, const std::vector<double>& advantages);
// The loss alone (for tests: finite differences).
double AdversaryLoss(Adversary& adv, const std::vector<std::vector<float>>& eps, const std::vector<std::vector<float>>& z,
                     const std::vector<double>& advantages);
// (x − mean) / (std + 1e-8) with the unbiased (N − 1) std (§6 pitfall 33); sign −1 negates.
std::vector<double> StandardiseRegret(const std::vector<double>& x, double sign = 1.0);

// ---- GOAT and MiniMax (§2.6.2, §2.7) --------------------------------------------------------------

class GoatTrainer : public GammaTrainer {
 public:
  GoatTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed,
              std::shared_ptr<LatentDecoder> decoder, const AdversaryOptions& adversary);
  IterationStats Iterate() override;
  void SaveState(const std::string& dir) override;
  void LoadState(const std::string& dir) override;
  Adversary& adversary() { return *adversary_; }
  int64_t partner_self_play_steps() const { return sp_steps_; }

 protected:
  nlohmann::json ExtraState() const override { return {{"partner_self_play_steps", sp_steps_}}; }
  void LoadExtraState(const nlohmann::json& j) override { sp_steps_ = j.value("partner_self_play_steps", int64_t{0}); }

 private:
  std::unique_ptr<Adversary> adversary_;
  std::unique_ptr<nn::Adam> opt_;
  int64_t sp_steps_ = 0;  // decoder-only steps, not counted in the budget
};

// ---- The adversary's latents over training (Fig. 4) ------------------------------------------------

// Every iteration's z' from a run's metrics lines ("latents"), projected on the two principal
// directions of all of them (uncentred, so the prior's N(0, I) stays a unit circle around the
// origin), and per iteration the mean ‖z'‖ and the share outside the prior's 95 % ball
// (‖z‖² > χ²₁₆(0.95)).
struct LatentTrace {
  std::vector<int64_t> iteration;   // per point
  std::vector<double> x, y;         // per point, projected
  std::vector<int64_t> iterations;  // per iteration
  std::vector<double> mean_norm, outside_ball;
  int z_dim = 0;
  double prior_mean_norm = 0;       // E‖z‖ for z ~ N(0, I)
};
LatentTrace ReadLatentTrace(const std::vector<nlohmann::json>& metrics_lines);

}  // namespace goat::training
