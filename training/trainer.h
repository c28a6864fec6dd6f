// What a run drives: a Trainer iterates (one rollout + one update), saves and loads its whole
// state, and exposes the policy it trains. MappoTrainer is the shared base of the MAPPO
// algorithms (self-play, pools, BC+RL, and the population and latent methods built on them): it
// owns the layout, the thread pool, the rollout engine, the MAPPO updater and one buffer, and
// saves them in one checkpoint directory:
//   model.safetensors + config.json   the actor (an ordinary agent checkpoint; config.json's
//                                     "steps" is the env steps it was trained for)
//   trainer.safetensors               critics and optimiser moments
//   trainer.json                      iteration, env steps, seed, value normalisers, extra state
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "agents/checkpoint.h"
#include "agents/nn/gemm.h"
#include "game/overcooked.h"
#include "game/thread_pool.h"
#include "training/buffer.h"
#include "training/config.h"
#include "training/mappo.h"
#include "training/rollout.h"
#include "training/shards.h"

namespace goat::training {

struct IterationStats {
  int64_t iteration = 0;      // 1-based, after this iteration
  int64_t env_steps = 0;      // cumulative, counted in the budget
  double shaping_factor = 0;  // f at the start of the iteration
  double entropy_coef = 0;    // the entropy bonus's coefficient in this iteration's update
  double sparse_return = 0;   // mean team sparse return per episode
  double shaped_return = 0;   // mean per-seat shaped return of the learner's seats (before f)
  double deliveries = 0;      // mean soups delivered per episode (delivery events)
  double policy_loss = 0, value_loss = 0, entropy = 0, ratio = 0, clip_fraction = 0;
  double actor_grad_norm = 0, critic_grad_norm = 0;
  double rollout_s = 0, inference_s = 0, update_s = 0;
  nlohmann::json extra = nlohmann::json::object();  // algorithm-specific figures
  std::string Json() const;
};

class Trainer {
 public:
  virtual ~Trainer() = default;
  virtual IterationStats Iterate() = 0;
  virtual int64_t iteration() const = 0;
  virtual int64_t env_steps() const = 0;
  virtual const TrainConfig& config() const = 0;
  virtual const overcooked::Layout& layout() const = 0;
  virtual uint64_t seed() const = 0;
  // The policy being trained (read between iterations, e.g. for evaluation).
  virtual agents::ActorNetwork& policy() = 0;
  virtual void SaveState(const std::string& dir) = 0;
  virtual void LoadState(const std::string& dir) = 0;
};

class MappoTrainer : public Trainer {
 public:
  // critic_channels: 52, or 54 with policy-id planes.
  MappoTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed, const std::string& algorithm,
               int critic_channels, int critics = 1);

  int64_t iteration() const override { return iteration_; }
  int64_t env_steps() const override { return env_steps_; }
  const TrainConfig& config() const override { return config_; }
  const overcooked::Layout& layout() const override { return layout_; }
  uint64_t seed() const override { return seed_; }
  agents::ActorNetwork& policy() override { return mappo_->actor(); }
  agents::ActorNetwork& actor() { return mappo_->actor(); }
  agents::RecurrentNet& critic() { return mappo_->critic(); }
  Mappo& mappo() { return *mappo_; }
  const TrajectoryBuffer& buffer() const { return buffer_; }
  // The last rollout's per-environment outcomes (seats, returns, deliveries).
  const RolloutResult& last_rollout() const { return last_; }
  void SaveState(const std::string& dir) override;
  void LoadState(const std::string& dir) override;
  // Called after each rollout and before advantages, with the filled buffer (rewards may be
  // changed, e.g. MEP's population-entropy bonus) and the iteration's stats (for extra figures).
  using BufferHook = std::function<void(TrajectoryBuffer&, IterationStats&)>;
  void set_before_update(BufferHook hook) { before_update_ = std::move(hook); }
  // Where sharded rollouts (config rollout_shards > 0) run: null = in this process. The collector
  // must outlive the trainer's iterations. Algorithms with rollouts of their own (CoMeDi, the GOAT
  // partner's self-play) run those here.
  // InputError unless the run can use it: rollouts sharded (rollout_shards > 0) and fp32 (the
  // workers' products) — the one copy of these checks.
  void set_collector(RolloutCollector* collector);

 protected:
  // One iteration around a plan: rollout with the learner, advantages, update, counters.
  IterationStats IterateWith(const std::vector<PartnerPolicy*>& partners, const std::vector<float>& id_planes,
                             const std::function<EpisodePlan(Rng&)>& plan);
  // The pieces of an iteration, for algorithms with rollouts of their own (CoMeDi): the matmul
  // precision for this iteration (noted in the stats), the rollout options at the current env
  // steps, the returns of a rollout, the updater's figures.
  std::unique_ptr<nn::ScopedGemmPrecision> ScopePrecision(IterationStats& st);
  RolloutOptions CurrentRolloutOptions(const std::vector<float>& id_planes) const;
  static void TallyRollout(const RolloutResult& r, IterationStats& st);
  // A rollout in config rollout_shards shards (> 0) through the collector (or in-process): the
  // shards' streams drawn from rng. learner may be null (no learner seat: buffer unused).
  RolloutResult RunSharded(const EpisodePlan& plan, const std::vector<PartnerPolicy*>& partners, bool with_learner,
                           TrajectoryBuffer* buffer, const RolloutOptions& options, Rng& rng);
  static void TallyUpdate(const MappoStats& ms, IterationStats& st);
  // Extra state an algorithm keeps in trainer.json.
  virtual nlohmann::json ExtraState() const { return nlohmann::json::object(); }
  virtual void LoadExtraState(const nlohmann::json&) {}

  TrainConfig config_;
  overcooked::Layout layout_;
  uint64_t seed_;
  std::unique_ptr<ThreadPool> pool_;
  std::unique_ptr<Mappo> mappo_;
  std::unique_ptr<RolloutEngine> engine_;
  TrajectoryBuffer buffer_;
  RolloutResult last_;
  int64_t iteration_ = 0;
  int64_t env_steps_ = 0;
  bool warned_precision_ = false;
  BufferHook before_update_;
  // Solo episodes (config solo_envs): their engine, scripted partners and buffer.
  std::unique_ptr<RolloutEngine> solo_engine_;
  std::vector<std::unique_ptr<PartnerPolicy>> solo_partners_;  // null: "self"
  std::unique_ptr<PartnerPolicy> solo_placeholder_;
  TrajectoryBuffer solo_buffer_;
  RolloutCollector* collector_ = nullptr;
  std::unique_ptr<LocalCollector> local_;
};

// The actor checkpoint config a MAPPO trainer builds for a layout.
agents::CheckpointConfig LearnerConfig(const TrainConfig& config, const overcooked::Layout& layout,
                                       const std::string& algorithm, uint64_t seed);

}  // namespace goat::training
