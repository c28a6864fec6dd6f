// Rollouts in shards (issue 18): a rollout's environments split into K equal shards, each with its
// own random stream drawn from the iteration's, so a shard's result is a function of its order, the
// learner's weights and the partners — whether it runs in this process or on a DDS worker.
//
// The trainer's side of remote rollout collection is the RolloutCollector interface: the CLI wires
// a Cyclone DDS implementation into it (`goat train … --workers dds[:N]`); LocalCollector runs the
// shards here. training/ never depends on server/.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "agents/checkpoint.h"
#include "training/buffer.h"
#include "training/partners.h"
#include "training/rollout.h"

namespace goat::training {

// One shard: environments [begin, begin + plan.seats.size()) of the whole rollout.
struct ShardOrder {
  int index = 0;
  int begin = 0;
  uint64_t seed = 0;  // the shard's random stream: Rng(seed)
  EpisodePlan plan;   // the shard's slice of the plan
};

struct ShardOutput {
  RolloutResult result;
  TrajectoryBuffer buffer;  // the learner's columns of the shard (env indices local to the shard)
};

// Splits a plan into `shards` equal slices (shards must divide the environments), drawing one
// seed per shard from rng in shard order.
std::vector<ShardOrder> SplitPlan(const EpisodePlan& plan, int shards, Rng& rng);

// Runs one shard on an engine of the shard's size.
ShardOutput RunShard(RolloutEngine& engine, const ShardOrder& order, const std::vector<PartnerPolicy*>& partners,
                     const LearnerNets* learner, const RolloutOptions& options);

// The shards' outputs as one rollout: environments and buffer columns in order (env indices made
// global), time-major arrays interleaved, chunk hidden states stacked; inference time summed.
RolloutResult MergeShards(std::vector<ShardOutput>& outputs, const std::vector<ShardOrder>& orders,
                          TrajectoryBuffer* buffer);

// One iteration's rollout work: the learner's weights of one version, the partners, the options.
struct CollectJob {
  uint64_t policy_version = 0;  // bumped by every update (the iteration count)
  agents::ActorNetwork* actor = nullptr;   // null: no learner seat (e.g. a partner's own self-play)
  agents::RecurrentNet* critic = nullptr;
  std::vector<PartnerPolicy*> partners;
  RolloutOptions options;
  const overcooked::Layout* layout = nullptr;
  int horizon = 0;
  std::vector<ShardOrder> orders;
};

class RolloutCollector {
 public:
  virtual ~RolloutCollector() = default;
  // Every order's output, in order.
  virtual std::vector<ShardOutput> Collect(const CollectJob& job) = 0;
};

// The shards one after another in this process (each on the pool's threads).
class LocalCollector : public RolloutCollector {
 public:
  explicit LocalCollector(ThreadPool* pool) : pool_(pool) {}
  std::vector<ShardOutput> Collect(const CollectJob& job) override;

 private:
  ThreadPool* pool_;
  std::map<int, std::unique_ptr<RolloutEngine>> engines_;  // by shard size
};

}  // namespace goat::training
