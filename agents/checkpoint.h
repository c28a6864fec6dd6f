// Checkpoints: a directory holding model.safetensors (parameters named "actor.<param>", optionally
// "critic.<param>") and config.json:
//   {"format": "goat-checkpoint", "version": 1,
//    "architecture": {"type": "recurrent" | "feedforward" | "mlp" | "latent", "width", "height",
//                     "channels", "hidden", "outputs", "conv", "z_dim" (latent)},
//    "z": [...] (latent: the fixed latent of a decoded partner, z_dim values),
//    "observation": "lossless" | "featurize", "layout": NAME, "old_dynamics": bool, "horizon": 400,
//    "algorithm": "sp" | ..., "seed": N, "steps": N, "metrics": {...}}
// Loading validates the config strictly and the tensors by name, shape and dtype.
#pragma once

#include <array>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "agents/agent.h"
#include "agents/policy.h"
#include "game/literal.h"

namespace goat::agents {

struct CheckpointConfig {
  // recurrent (CNN+GRU), feedforward (CNN), mlp (featurize MLP), latent (a VAE decoder with a fixed z:
  // a decoded partner)
  std::string type = "recurrent";
  int width = 0, height = 0, channels = 26, hidden = 64, outputs = 6;
  std::array<int, 3> conv = {32, 64, 32};  // CNN widths (recurrent / feedforward)
  std::string observation = "lossless";
  std::string layout;
  bool old_dynamics = false;
  int horizon = 400;
  std::string algorithm;
  int64_t seed = 0;
  int64_t steps = 0;
  std::string metrics_json = "{}";  // kept verbatim
  std::vector<float> z;             // latent: the decoder's fixed z
};

// The actor of a checkpoint: either a RecurrentNet (lossless) or an MlpPolicy (featurize).
class ActorNetwork {
 public:
  explicit ActorNetwork(const CheckpointConfig& c);
  const CheckpointConfig& config() const { return c_; }
  // What a checkpoint records about training (the architecture stays fixed).
  void set_steps(int64_t steps) { c_.steps = steps; }
  void set_metrics_json(std::string metrics) { c_.metrics_json = std::move(metrics); }
  nn::Module& module();
  RecurrentNet* recurrent() { return rnn_.get(); }
  MlpPolicy* mlp() { return mlp_.get(); }
  LatentRecurrentActor* latent() { return latent_.get(); }
  // One step of a decoded partner for a batch: obs [B, W, H, 26], h [B, hidden] (zeroed where
  // masks[b] == 0, then advanced) → logits [B, 6], with the config's z for every row.
  void LatentStep(const nn::Tensor& obs, nn::Tensor& h, const float* masks, nn::Tensor& out);
  void Init(Rng& rng);

 private:
  CheckpointConfig c_;
  std::unique_ptr<RecurrentNet> rnn_;
  std::unique_ptr<MlpPolicy> mlp_;
  std::unique_ptr<LatentRecurrentActor> latent_;
  nn::Tensor side_;
};

void SaveCheckpoint(const std::string& dir, ActorNetwork& actor);
// Throws InputError naming the file and the problem.
std::unique_ptr<ActorNetwork> LoadCheckpoint(const std::string& dir);
CheckpointConfig ParseCheckpointConfig(const Value& v, const std::string& source);
std::string CheckpointConfigJson(const CheckpointConfig& c);

// An agent that plays a checkpoint's actor: it encodes the state for its seat, carries its GRU
// state through the episode and samples (or, with greedy_actions, takes the most likely action).
// Read-only weights shared by many agents (e.g. every game of a server): layers keep per-call
// caches, so each thread that acts gets its own replica, cloned from the master on first use.
// N agents on T threads hold T copies of the weights, not N.
class SharedActor {
 public:
  explicit SharedActor(std::unique_ptr<ActorNetwork> master);
  const CheckpointConfig& config() const { return master_->config(); }
  ActorNetwork& ForThisThread();
  size_t replicas() const;

 private:
  std::unique_ptr<ActorNetwork> master_;
  mutable std::mutex mu_;
  std::map<std::thread::id, std::unique_ptr<ActorNetwork>> replicas_;
};

// Loads a checkpoint directory once per process and shares it while any agent uses it; a
// directory whose files changed since is loaded again.
std::shared_ptr<SharedActor> LoadSharedCheckpoint(const std::string& dir);

class NetworkAgent : public Agent {
 public:
  // An actor used from one thread at a time.
  NetworkAgent(std::shared_ptr<ActorNetwork> actor, std::string name, bool greedy_actions = false);
  // Shared weights (any thread).
  NetworkAgent(std::shared_ptr<SharedActor> actor, std::string name, bool greedy_actions = false);
  std::string name() const override { return name_; }
  // Refuses a layout other than the checkpoint's.
  void Reset(const overcooked::Layout& layout, int seat) override;
  int Act(const overcooked::State& state, Rng& rng) override;
  // Action log-probabilities of the last Act.
  const nn::Tensor& last_log_probs() const { return logp_; }

 private:
  ActorNetwork& Net() { return shared_ ? shared_->ForThisThread() : *actor_; }
  const CheckpointConfig& Config() const { return shared_ ? shared_->config() : actor_->config(); }
  std::shared_ptr<ActorNetwork> actor_;
  std::shared_ptr<SharedActor> shared_;
  std::string name_;
  bool greedy_;
  const overcooked::Layout* layout_ = nullptr;
  int seat_ = 0;
  nn::Tensor obs_, h_, out_, logp_;
};

}  // namespace goat::agents
