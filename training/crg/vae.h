// The Cooperative Reaching Game's VAE (algorithms §3.2.3): the model, its training on pool
// episodes with the per-κ selection of §2.4.3, and the decoded-partner checks.
#pragma once

#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "training/crg/population.h"

namespace goat::training {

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


struct CrgVaeBundle {
  std::unique_ptr<CrgVae> vae;
  nlohmann::json info;
};

// Trains a VAE on episodes of every ordered pair of train_pool (test_pool's pairs are the test set)
// and keeps the epoch the selection rule picks; info holds the selection, the curves and the baseline.
CrgVaeBundle TrainCrgVae(const CrgOptions& o, CrgPool& train_pool, CrgPool& test_pool, uint64_t seed, const CrgLog& log);
// Decoded-partner checks: prior samples' self-play, and each final member's encoded z against the
// member's own self-play.
nlohmann::json CrgVaeChecks(const CrgOptions& o, CrgVae& vae, CrgPool& train_pool, Rng& rng);
// n latents from N(0, I).
std::vector<std::vector<float>> CrgPriorSample(int n, int z_dim, Rng& rng);

}  // namespace goat::training
