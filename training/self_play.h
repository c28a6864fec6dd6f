// Self-play MAPPO on Overcooked (algorithms §2.1, §2.2.1): one policy in both seats of E
// environments, on the training platform (rollout engine, trajectory buffer, MAPPO updater).
// Randomness of iteration k comes from Rng(seed).Fork(1000 + k) (rollout) and
// Rng(seed).Fork(2^30 | k) (minibatches), so a run is a function of its seed.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "training/trainer.h"

namespace goat::training {

class SelfPlayTrainer : public MappoTrainer {
 public:
  SelfPlayTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed);
  IterationStats Iterate() override;
};

// The population-based cooperator trainer (algorithms §2.3; FCP, MEP, CoMeDi baselines and
// BC+RL): in every environment, each episode, a partner drawn uniformly from the pool and the
// learner's seat drawn uniformly; the partners act with their own frozen policies; only the
// learner's seats are trained on. With policy-id planes (the spec's setting for pools) the
// critic sees (k+1)/n for pool member k of n and −1 for itself (54 input planes).
struct PoolOptions {
  std::string algorithm = "pool";  // recorded in the checkpoints ("fcp", "mep", "bcrl", …)
  bool id_planes = true;
};

class PoolTrainer : public MappoTrainer {
 public:
  PoolTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed,
              std::vector<std::shared_ptr<PartnerPolicy>> pool, const PoolOptions& options = {});
  IterationStats Iterate() override;
  const std::vector<std::shared_ptr<PartnerPolicy>>& pool() const { return pool_members_; }

 private:
  std::vector<std::shared_ptr<PartnerPolicy>> pool_members_;
  std::vector<float> id_planes_;
};

}  // namespace goat::training
