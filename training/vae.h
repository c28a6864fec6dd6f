// The VAE over partner policies (algorithms §2.4; GAMMA's generative model, reused by GOAT).
//
// Dataset: joint episodes of every ordered pair of a population's training members (self-pairs
// included) and, for logging only, of its held-out members. An episode is stored as its joint
// actions (the engine is deterministic, so the observations are re-encoded on the fly): a few
// hundred bytes instead of 400 × 2 egocentric grids.
//
// Model: encoder q(z | τ) and decoder p(a_t | o_≤t, z), both agents::LatentRecurrentActor
// (side input one-hot(a_t) and z). μ from the encoder's last step of a chunk; log σ a free
// z_dim-vector. Loss per minibatch of B sequences (chunks of L steps, both seats of each episode):
// −(1/B) Σ_b Σ_t log p(a_t | o_≤t, z_b) + β_e (1/B) Σ_b KL(N(μ_b, σ²) ‖ N(0, I)), z_b = μ_b + σ ⊙ ξ,
// β_e = β_0 + (e / E)(β_1 − β_0). Separate Adam optimisers for encoder and decoder.
//
// A VAE directory:
//   vae.json          config, layout, the members behind the data, dataset sizes
//   dataset.bin       the episodes
//   metrics.jsonl     one line per epoch: train loss / LL / KL / β, validation (and, every
//                     test_interval epochs, held-out) LL, accuracy, accuracy without STAY targets,
//                     decoder entropy, KL
//   checkpoints/ep_NNNN/ + latest   full state (weights, optimisers, epoch) for resume
//   models/ep_NNNN/   selected weights (vae.safetensors + config.json)
//   selection.json    per κ: the epoch with the best validation LL among those with validation
//                     KL < κ; and the epoch of the best validation accuracy
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "agents/policy.h"
#include "game/overcooked.h"
#include "game/rng.h"
#include "game/thread_pool.h"
#include "training/partners.h"
#include "training/population.h"
#include "training/stages.h"

namespace goat::training {

struct VaeConfig {
  std::string name;
  int hidden = 256, z_dim = 16;
  std::array<int, 3> conv = {32, 64, 32};
  // Dataset.
  int episodes_per_pair = 173;      // per ordered pair of training members
  int test_episodes_per_pair = 27;  // per ordered pair of held-out members
  int episode_length = 400;
  int envs = 200;                   // parallel environments while collecting
  // Training.
  int epochs = 500;
  int batch = 64;    // episodes per minibatch (2 sequences each)
  int chunk = 100;   // L
  double lr = 1e-3, adam_eps = 1e-5, weight_decay = 1e-4;
  double beta_start = 0.01, beta_end = 1.0;
  double val_fraction = 0.1;
  int test_interval = 10;
  int checkpoint_interval = 20;
  std::vector<double> kappas = {0.1, 0.2, 0.3, 0.5, 0.7, 1, 2, 3, 5, 7, 10, 15, 22, 32, 46, 68, 100};
  int threads = 2;
  double BetaAt(int epoch) const { return beta_start + (static_cast<double>(epoch) / epochs) * (beta_end - beta_start); }
};
// vae_paper, vae_fast, vae_smoke (training/presets) or a JSON file; strict keys.
VaeConfig LoadVaeConfig(const std::string& name_or_path);
std::string VaeConfigJson(const VaeConfig& c);

// ---- Dataset -----------------------------------------------------------------------------------

struct VaeEpisode {
  int32_t first = 0, second = 0;  // indices into VaeDataset::members (seat 0, seat 1)
  std::vector<uint8_t> actions;   // [T][2]
};
struct VaeDataset {
  std::string layout;
  bool old_dynamics = true;
  int horizon = 400;
  std::vector<std::string> members;  // names
  std::vector<VaeEpisode> train, test;
};
// Plays every ordered pair of `training` episodes_per_pair times (and of `held_out`
// test_episodes_per_pair times), stochastic actions, from the layout's start state.
VaeDataset CollectVaeDataset(const overcooked::Layout& layout, int horizon,
                             const std::vector<std::shared_ptr<PartnerPolicy>>& training,
                             const std::vector<std::shared_ptr<PartnerPolicy>>& held_out, const VaeConfig& c,
                             uint64_t seed, ThreadPool* pool);
void SaveVaeDataset(const std::filesystem::path& file, const VaeDataset& d);
VaeDataset LoadVaeDataset(const std::filesystem::path& file);

// Both seats' lossless encodings of steps [offset, offset + L) of an episode (the state before
// each action), out[(t·2 + seat)·size]; and the actions, actions_out[t·2 + seat].
void EncodeEpisodeChunk(const overcooked::Layout& layout, int horizon, const VaeEpisode& e, int offset, int L,
                        float* out, int* actions_out);

// ---- Model -------------------------------------------------------------------------------------

class VaeModel : public nn::Module {
 public:
  VaeModel(const VaeConfig& c, int width, int height);
  void Init(Rng& rng);
  agents::LatentRecurrentActor& encoder() { return *encoder_; }
  agents::LatentRecurrentActor& decoder() { return *decoder_; }
  nn::Parameter& log_sigma() { return *log_sigma_; }
  int z_dim() const { return z_dim_; }
  int width() const { return width_; }
  int height() const { return height_; }

 private:
  int z_dim_, width_, height_;
  std::unique_ptr<agents::LatentRecurrentActor> encoder_, decoder_;
  nn::Parameter* log_sigma_;
};

struct VaeBatchStats {
  double loss = 0, ll = 0, kl = 0;  // per sequence (LL summed over its L steps)
  double accuracy = 0, accuracy_no_stay = 0, entropy = 0;  // per step
  int64_t steps = 0, non_stay = 0;
};

// One minibatch: obs [L·B, W, H, 26] time-major (row t·B + b), actions [L·B]. With train, the
// gradients of the loss (β-weighted KL) are accumulated into the model's parameters and z is
// sampled; otherwise z = μ. Returns the batch's statistics.
VaeBatchStats VaeForwardBackward(VaeModel& m, const nn::Tensor& obs, const std::vector<int>& actions, int L,
                                 double beta, bool train, Rng& rng);

// μ for sequences of L steps (obs as above): [B][z_dim].
std::vector<std::vector<float>> VaeEncode(VaeModel& m, const nn::Tensor& obs, const std::vector<int>& actions, int L);

// ---- Training ----------------------------------------------------------------------------------

struct VaeTrainOptions {
  std::function<void(const std::string&)> log;
  int epochs = 0;  // stop after this many more epochs (0: the config's)
  // Stop after the epoch during which this falls due (a checkpoint is written, then Stopped).
  const StopPolicy* stop = nullptr;
};

// A new VAE directory: collects the dataset from the population (pool members train, held-out
// members test), writes vae.json and dataset.bin. InputError when dir already holds one.
// test_population (may be null): more held-out members for the test set (e.g. the SP population's
// when the VAE learns from MEP).
void CreateVae(const std::filesystem::path& dir, const Population& population, const Population* test_population,
               const VaeConfig& c, uint64_t seed, const std::function<void(const std::string&)>& log);
// dataset.bin of an existing VAE directory collected again from the same populations (the
// dataset is not kept in a results tree); InputError when it differs from the recorded digest.
void RebuildVaeDataset(const std::filesystem::path& dir, const Population& population,
                       const Population* test_population, const std::function<void(const std::string&)>& log);
// Trains the VAE in dir to its epoch budget, resuming from the latest checkpoint; writes the
// selected models and selection.json. Returns selection.json's content.
nlohmann::json TrainVae(const std::filesystem::path& dir, const VaeTrainOptions& o);

struct LoadedVae {
  VaeConfig config;
  std::string layout;
  bool old_dynamics = true;
  int horizon = 400;
  int epoch = 0;        // the selected epoch
  double kappa = 0;     // the threshold it was selected under
  std::shared_ptr<VaeModel> model;
  std::shared_ptr<LatentDecoder> decoder;  // the model's decoder (one per loaded VAE: it serialises its calls)
};
// The model selected under threshold κ (the largest listed κ ≤ the one asked for; InputError when
// no epoch qualifies).
LoadedVae LoadVae(const std::filesystem::path& dir, double kappa);
// The one κ rule: the largest of the config's thresholds not above `kappa` that selected an epoch
// (−1: none). SelectedKappa reads a trained VAE directory's config and selection.json.
double SelectKappa(const VaeConfig& c, const nlohmann::json& selection, double kappa);
double SelectedKappa(const std::filesystem::path& dir, double kappa);
// A threshold as selection.json spells its key.
std::string KappaLabel(double kappa);

// The mean posterior μ of a policy: its self-play episodes cut into the VAE's chunks (both
// seats), encoded, averaged.
std::vector<float> EncodePolicy(const LoadedVae& vae, const std::shared_ptr<PartnerPolicy>& policy, int episodes,
                                uint64_t seed, ThreadPool* pool);
// Writes a decoded partner — the VAE's decoder with a fixed z — as an ordinary checkpoint
// directory (architecture type "latent"), so goat eval, the server and the trainers load it like
// any other agent.
// The decoder with a fixed z as a checkpoint config (architecture type "latent").
agents::CheckpointConfig DecoderConfig(const LoadedVae& vae, const std::vector<float>& z, const std::string& source);
void SaveDecodedPartner(const LoadedVae& vae, const std::vector<float>& z, const std::string& dir,
                        const std::string& source);
// Draws from the prior N(0, I).
std::vector<std::vector<float>> SamplePrior(int n, int z_dim, Rng& rng);

}  // namespace goat::training
