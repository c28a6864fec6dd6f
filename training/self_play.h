// Self-play MAPPO on Overcooked (algorithms §2.1, §2.2.1): one policy in both seats of E
// environments, batched inference over all 2E seats, shaped rewards annealed by
// f = max(0, 1 − n/H), GAE on de-normalised values, 10-step recurrent chunks (or plain
// feed-forward batches), separate actor and critic Adam steps once per epoch on the whole batch.
// Randomness of iteration k comes from Rng(seed).Fork(k), so a run is a function of its seed.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "agents/checkpoint.h"
#include "agents/nn/optim.h"
#include "agents/policy.h"
#include "game/overcooked.h"
#include "game/thread_pool.h"
#include "training/config.h"
#include "training/ppo.h"

namespace goat::training {

struct IterationStats {
  int64_t iteration = 0;      // 1-based, after this iteration
  int64_t env_steps = 0;      // cumulative
  double shaping_factor = 0;  // f at the start of the iteration
  double entropy_coef = 0;    // the entropy bonus's coefficient in this iteration's update
  double sparse_return = 0;   // mean team sparse return per episode
  double shaped_return = 0;   // mean per-seat shaped return per episode (before f)
  double deliveries = 0;      // mean soups per episode
  double policy_loss = 0, value_loss = 0, entropy = 0, ratio = 0, clip_fraction = 0;
  double actor_grad_norm = 0, critic_grad_norm = 0;
  double rollout_s = 0, inference_s = 0, update_s = 0;
  std::string Json() const;
};

// With a partner (BC+RL, algorithms §2.3), the learner plays one seat of every environment
// (drawn at random per episode) and the frozen partner the other; only the learner's samples
// are trained on.
class SelfPlayTrainer {
 public:
  SelfPlayTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed,
                  std::shared_ptr<agents::ActorNetwork> partner = nullptr);
  IterationStats Iterate();
  int64_t iteration() const { return iteration_; }
  int64_t env_steps() const { return env_steps_; }
  const overcooked::Layout& layout() const { return layout_; }
  agents::ActorNetwork& actor() { return *actor_; }
  agents::RecurrentNet& critic() { return *critic_; }
  const TrainConfig& config() const { return config_; }
  // Everything a resumed run needs besides the seed: parameters, optimiser moments, value
  // normaliser, counters.
  void SaveState(const std::string& dir);
  void LoadState(const std::string& dir);

 private:
  void Rollout(Rng& rng, IterationStats& st);
  void Update(Rng& rng, IterationStats& st);

  TrainConfig config_;
  overcooked::Layout layout_;
  uint64_t seed_;
  std::unique_ptr<agents::ActorNetwork> actor_;
  std::unique_ptr<agents::RecurrentNet> critic_;
  std::unique_ptr<agents::ActorNetwork> actor_shard_;   // replicas for the update's second shard
  std::unique_ptr<agents::RecurrentNet> critic_shard_;
  std::unique_ptr<nn::Adam> actor_opt_, critic_opt_;
  ValueNorm value_norm_;
  std::unique_ptr<ThreadPool> pool_;
  std::shared_ptr<agents::ActorNetwork> partner_;
  int64_t iteration_ = 0;
  int64_t env_steps_ = 0;
  // Iteration buffers, time-major [T, N]: self-play N = 2E (seat s of env e is n = 2e + s);
  // with a partner N = E (env e's learner seat is learner_seat_[e]).
  int T_ = 0, N_ = 0;
  nn::Tensor obs_, cobs_;              // [T·N, W, H, 26], [T·N, W, H, 52]
  std::vector<int> actions_, learner_seat_;
  std::vector<float> logp_, values_, rewards_, next_mask_, adv_, returns_, start_mask_;
  std::vector<nn::Tensor> h_actor_, h_critic_;  // hidden state at each chunk start [N, hidden]
};

}  // namespace goat::training
