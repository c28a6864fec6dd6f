// Every method of the paper on the Cooperative Reaching Game (algorithms §3.2), under the project's
// protocol of §3.2.3 (the paper and the public code give none):
//   populations   MEP (N feed-forward members, α·(−log p̄) on the pre-update members, round robin)
//                 and SP seeds (the last `sp_held_out` kept out of every pool); each member's
//                 init / mid / final actors picked by self-play return as §2.2.1 does (closest to 0,
//                 ½·r_max, r_max among snapshots logged every 10 iterations);
//   SP            a recurrent learner (the cooperators' network) in self-play, both seats' samples,
//                 the cooperators' step budget in env steps;
//   FCP, MEP      a recurrent cooperator trained against the SP (FCP) or MEP pool, one member per
//                 environment and episode, drawn uniformly;
//   VAE           encoder / decoder (MLP 64-64, side MLP, fuse, GRU 64), whole episodes as masked
//                 chunks, z_dim 8, β 0.01 → 1; per κ the best validation log-likelihood under the KL
//                 threshold (all κ recorded, vae_kappa used; none under it: the lowest-KL epoch);
//   GAMMA         the cooperator against decoded partners, z ~ N(0, I) per environment and episode;
//   GOAT          z' from training::Adversary maximising regret (the partner's self-play return −
//                 its cross-play return with the cooperator, standardised), one Adam step per
//                 iteration, then the cooperator's PPO step on the cross-play batch;
//   MiniMax       the same adversary minimising the cross-play return.
// Evaluation: the learner as player 0 with each heuristic H1..H11 (BRDiv numbering) as player 1,
// stochastic actions; the 11-average per seed, mean ± s.e. over seeds.
//
// PPO (§3.2.3): one episode (≤ 50 steps) per environment per iteration, padded steps masked out of
// every loss; GAE (γ, λ) with the episode end as terminal; advantages standardised over the valid
// samples; the clipped policy loss with entropy bonus and the clipped value loss of training/ppo.h
// on the raw return; separate Adam optimisers, global-norm clipping at 10.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "agents/nn/layers.h"
#include "agents/nn/optim.h"
#include "game/crg.h"
#include "game/rng.h"

namespace goat::training {

struct CrgOptions {
  int seeds = 5;                 // seeds per method
  int members = 8;               // MEP population
  int sp_seeds = 10, sp_held_out = 2;
  int64_t member_steps = 500000, coop_steps = 2000000;
  int envs = 64, ppo_epochs = 10, hidden = 64;
  double lr = 5e-4, entropy_coef = 0.01, gamma = 0.99, lambda = 0.95, clip = 0.2, max_grad_norm = 10;
  double mep_alpha = 0.01;
  // VAE.
  int z_dim = 8, vae_epochs = 200, vae_batch = 64, vae_episodes_per_pair = 8;
  double vae_lr = 1e-3, vae_kappa = 10, vae_val_fraction = 0.1;
  // Adversary (GOAT, MiniMax): batch = envs.
  double adversary_lr = 1e-3, kl_coef = 0.003, mean_clip = 0.2;
  int adversary_hidden = 128;
  int eval_episodes = 200;  // per heuristic
  std::vector<std::string> methods = {"sp", "fcp", "mep", "gamma", "goat", "minimax"};
  // full (§3.2.3), fast (§5.3: 1M cooperator steps, 5 PPO epochs, 0.5M per member) or smoke.
  static CrgOptions Preset(const std::string& name);
};

// A network of the CRG: input MLP (in → h → h, ReLU), optionally a side-input MLP (side → h → h,
// ReLU) fused with it (Linear 2h → h, ReLU), optionally a GRU(h) over time, then a linear head.
// Rows are time-major (t·B + b) for sequences of T steps from a zero hidden state.
class CrgNet : public nn::Module {
 public:
  CrgNet(int in, int side, int hidden, int out, bool recurrent, float head_gain);
  void Init(Rng& rng);
  const nn::Tensor& Forward(const nn::Tensor& x, const nn::Tensor* side, int T);
  // Accumulates parameter gradients for the last Forward; with d_side, also the side input's.
  void Backward(const nn::Tensor& dy, nn::Tensor* d_side = nullptr);
  // One step with explicit hidden states h [B, hidden] (recurrent nets; ignored otherwise).
  void Step(const nn::Tensor& x, const nn::Tensor* side, nn::Tensor* h, nn::Tensor& out);
  bool recurrent() const { return rec_; }
  int hidden() const { return hid_; }

 private:
  const nn::Tensor& Trunk(const nn::Tensor& x, const nn::Tensor* side);
  int in_, side_, hid_, out_;
  bool rec_;
  float head_gain_;
  nn::Linear a1_, a2_, s1_, s2_, fuse_, head_;
  nn::ReLU ra1_, ra2_, rs1_, rs2_, rf_;
  nn::GRU gru_;
  int T_ = 1;
  nn::Tensor t_[16], d_[16], h0_, hl_;
};

// The observation of a player, [x_i, y_i, x_j, y_j] / 4.
void CrgObserve(const crg::State& s, int player, float* out);

// ---- PPO learners ------------------------------------------------------------------------------

// One seat's trajectories of a set of episodes, time-major [T][B] (B sequences).
struct CrgBatch {
  int T = 0, B = 0;
  std::vector<float> obs;      // [T][B][4]
  std::vector<int> actions;    // [T][B]
  std::vector<float> rewards;  // [T][B] (PPO rewards: bonuses included)
  std::vector<float> valid;    // [T][B] 1 for a played step
  int64_t Valid() const;
};

struct CrgPpoStats {
  double policy_loss = 0, value_loss = 0, entropy = 0, clip_fraction = 0;
};

// An actor-critic (feed-forward or recurrent) with its two Adam optimisers.
class CrgLearner {
 public:
  CrgLearner(const CrgOptions& o, bool recurrent, uint64_t seed);
  CrgNet& actor() { return actor_; }
  CrgNet& critic() { return critic_; }
  CrgPpoStats Update(const CrgBatch& b);
  std::map<std::string, nn::Tensor> ActorState() { return actor_.State(); }

 private:
  const CrgOptions& o_;
  CrgNet actor_, critic_;
  std::unique_ptr<nn::Adam> actor_opt_, critic_opt_;
  nn::NamedParameters actor_params_, critic_params_;
};

// The MEP bonus: rewards of the played steps += α·(−log p̄(a | o)), p̄ the mean probability of the
// action under `members` (the population before the update).
void AddMepBonus(const std::vector<CrgNet*>& members, double alpha, CrgBatch& b);

// ---- Players -----------------------------------------------------------------------------------

// A stochastic controller of one seat in many environments at once. Begin(n) starts n episodes
// (recurrent state zeroed); Act chooses the actions of the (env, seat) pairs listed.
class CrgPlayer {
 public:
  virtual ~CrgPlayer() = default;
  virtual void Begin(int n) { (void)n; }
  virtual void Act(const std::vector<crg::State>& s, const std::vector<int>& envs, const std::vector<int>& seats,
                   std::vector<int>& out, Rng& rng) = 0;
};

// A network actor, feed-forward or recurrent (its own hidden state per environment and seat). Its
// weights are read at each call, so a learner's actor plays as it trains. With z_dim > 0 it is a
// decoded partner: the side input is the latent of its environment (SetLatents before Begin).
class CrgNetPlayer : public CrgPlayer {
 public:
  explicit CrgNetPlayer(CrgNet& actor, int z_dim = 0) : net_(actor), z_dim_(z_dim) {}
  void SetLatents(std::vector<std::vector<float>> z) { z_ = std::move(z); }
  void Begin(int n) override;
  void Act(const std::vector<crg::State>& s, const std::vector<int>& envs, const std::vector<int>& seats,
           std::vector<int>& out, Rng& rng) override;

 private:
  CrgNet& net_;
  int z_dim_;
  std::vector<std::vector<float>> z_;
  nn::Tensor h_, x_, side_, hb_, out_, logp_;  // h_ [n·2, hidden]
};
// Heuristic Hk in every environment.
std::unique_ptr<CrgPlayer> MakeHeuristicPlayer(int id);

struct CrgEpisode {
  std::array<int, 4> start{};    // x0, y0, x1, y1
  std::vector<uint8_t> actions;  // [t][2]
};

// Plays one episode in each of `n` environments; who(e, seat) names the player of each seat.
// Records the seats where record(e, seat) into batch (sequence order: env-major, seat 0 first),
// the joint episodes into episodes (either may be null), and returns each environment's return.
std::vector<double> PlayCrgEpisodes(int n, const std::function<CrgPlayer*(int, int)>& who,
                                    const std::function<bool(int, int)>& record, CrgBatch* batch,
                                    std::vector<CrgEpisode>* episodes, Rng& rng);

// ---- The VAE -----------------------------------------------------------------------------------

class CrgVae {
 public:
  CrgVae(const CrgOptions& o, uint64_t seed);
  CrgNet& encoder() { return enc_; }
  CrgNet& decoder() { return dec_; }
  nn::Parameter& log_sigma() { return *log_sigma_; }
  int z_dim() const { return z_; }
  struct Stats {
    double loss = 0, ll = 0, kl = 0, accuracy = 0;  // LL and KL per sequence, accuracy per step
    int64_t sequences = 0, steps = 0;
  };
  // Sequences (episode, seat) of a minibatch; with train, accumulates the gradients of −LL + β·KL
  // (z sampled) and takes one Adam step for each of encoder and decoder; otherwise z = μ.
  Stats Batch(const std::vector<CrgEpisode>& eps, const std::vector<std::pair<int, int>>& seqs, double beta,
              bool train, Rng& rng);
  // The training loss at a sampled ξ (drawn from rng) with its gradient in every parameter (grads
  // zeroed first), without an optimiser step.
  Stats Gradient(const std::vector<CrgEpisode>& eps, const std::vector<std::pair<int, int>>& seqs, double beta, Rng& rng);
  // μ of each sequence.
  std::vector<std::vector<float>> Encode(const std::vector<CrgEpisode>& eps, const std::vector<std::pair<int, int>>& seqs);
  std::map<std::string, nn::Tensor> State();
  void LoadState(const std::map<std::string, nn::Tensor>& s);

 private:
  Stats Pass(const std::vector<CrgEpisode>& eps, const std::vector<std::pair<int, int>>& seqs, double beta, bool train,
             Rng& rng);
  // Builds the time-major inputs of the sequences: obs [T·B, 4], one-hot actions [T·B, 5].
  int Inputs(const std::vector<CrgEpisode>& eps, const std::vector<std::pair<int, int>>& seqs, nn::Tensor& obs,
             nn::Tensor& onehot, std::vector<int>& actions, std::vector<int>& length);
  int z_;
  class Holder : public nn::Module {
   public:
    explicit Holder(int z) : p(&AddParameter("log_sigma", {z})) {}
    nn::Parameter* p;
  } sigma_holder_;
  nn::Parameter* log_sigma_;
  CrgNet enc_, dec_;
  std::unique_ptr<nn::Adam> enc_opt_, dec_opt_;
};

// ---- goat reproduce crg --------------------------------------------------------------------------

// Runs every method (resumable: each population, the VAE and each cooperator run is kept under
// out/ once finished and not redone; out/crg.json records the settings, and a directory made with
// other settings is refused) and returns results.json's content:
// {"methods": {"<m>": {"average_score", "se", "seeds": [...], "per_heuristic": [11], ...}}, ...}.
nlohmann::json ReproduceCrg(const std::filesystem::path& out, const CrgOptions& o,
                            const std::function<void(const std::string&)>& log);

// Mean return of `learner` as player 0 with heuristic Hk as player 1 over `episodes` episodes.
double EvaluateCrgWithHeuristic(CrgPlayer& learner, int heuristic, int episodes, int envs, Rng& rng);

}  // namespace goat::training
