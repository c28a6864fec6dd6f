// The MAPPO updater (algorithms §2.1.2–2.1.3): one actor with its Adam optimiser and one or more
// critics (each with its own optimiser and value normaliser). Advantages are a step of their own
// (GAE on de-normalised values, standardised over the buffer); the optimisation step then trains
// on one or several buffers at once — the actor on the sum of their clipped policy losses, each
// term's advantages scaled by its weight inside the clip (a negative weight is PPO towards lower
// returns, as CoMeDi's cross-play term is; the entropy bonus is unweighted), each critic on the
// buffers assigned to it.
//
// Schedule: the buffers' 10-step time slices ("chunks": recurrent chunks, or plain pieces for
// feed-forward nets) form the minibatches (all chunks when minibatches = 1, else a random
// partition per epoch); each minibatch is one Adam step of the actor and of each critic. A
// minibatch is split into two fixed shards of chunks (even / odd positions) run on two threads
// with network replicas; the shard gradients are summed in a fixed order, so the numbers do not
// depend on the thread count.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "agents/checkpoint.h"
#include "agents/nn/optim.h"
#include "agents/policy.h"
#include "game/thread_pool.h"
#include "training/buffer.h"
#include "training/config.h"
#include "training/ppo.h"
#include "training/rollout.h"

namespace goat::training {

struct MappoStats {
  double policy_loss = 0, value_loss = 0, entropy = 0, ratio = 0, clip_fraction = 0;
  double actor_grad_norm = 0, critic_grad_norm = 0;
};

struct UpdateTerm {
  TrajectoryBuffer* buffer = nullptr;
  int critic = 0;       // the critic that learns this buffer's returns
  double weight = 1.0;  // multiplies this buffer's advantages in the actor's clipped objective
};

class Mappo {
 public:
  // The actor is built from actor_config (its type decides recurrent or feed-forward); every
  // critic takes critic_channels input planes (52, or 54 with policy-id planes). Initialisation
  // draws from Rng(seed): the actor from Fork(1), critic k from Fork(2 + k).
  Mappo(const TrainConfig& config, const agents::CheckpointConfig& actor_config, int critic_channels,
        uint64_t seed, ThreadPool* pool, int critics = 1);

  agents::ActorNetwork& actor() { return *actor_; }
  agents::RecurrentNet& critic(int k = 0) { return *critics_[k].net; }
  int num_critics() const { return static_cast<int>(critics_.size()); }
  int critic_channels() const { return critic_channels_; }
  LearnerNets nets(int critic = 0) { return {actor_->recurrent(), critics_[critic].net.get()}; }
  const ValueNorm& value_norm(int k = 0) const { return critics_[k].norm; }

  // GAE on de-normalised values (critic k's normaliser), returns, standardised advantages.
  void ComputeAdvantages(TrajectoryBuffer& buffer, int critic = 0) const;
  // config.ppo_epochs epochs over the terms' buffers. Statistics are those of the first term
  // (grad norms: the actor's and the first term's critic); per-term ones in last_terms().
  MappoStats Update(const std::vector<UpdateTerm>& terms, double entropy_coef, Rng& rng);
  const std::vector<MappoStats>& last_terms() const { return last_terms_; }

  // Everything besides the actor's weights that a resumed run needs: critic parameters and every
  // optimiser's moments (tensors), the value normalisers (numbers).
  std::map<std::string, nn::Tensor> State() const;
  std::vector<std::array<double, 3>> ValueNormState() const;
  void LoadState(const std::map<std::string, nn::Tensor>& tensors, const std::vector<std::array<double, 3>>& norms);

 private:
  struct Critic {
    std::unique_ptr<agents::RecurrentNet> net, shard;
    std::unique_ptr<nn::Adam> opt;
    ValueNorm norm;
  };
  std::string CriticPrefix(int k) const { return k == 0 ? "critic" : "critic" + std::to_string(k); }

  TrainConfig config_;
  int critic_channels_;
  ThreadPool* pool_;
  std::unique_ptr<agents::ActorNetwork> actor_, actor_shard_;
  std::unique_ptr<nn::Adam> actor_opt_;
  std::vector<Critic> critics_;
  std::vector<MappoStats> last_terms_;
};

}  // namespace goat::training
