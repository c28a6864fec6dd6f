// The one rollout engine (algorithms §2.1.3, §2.3, §2.5, §2.6, §2.9): plays one episode in every
// environment of an overcooked::EnvBatch, with a plan that says who plays each seat — the learner
// or one of a list of partner policies (each with its own per-seat state and, for latent
// policies, its own z per seat). The learner's seats are recorded into a TrajectoryBuffer;
// partners are batched per policy. Used for self-play, pools, BC+RL, GAMMA/GOAT cross-play, the
// GOAT partner's own self-play (no learner) and evaluation (no learner).
//
// Randomness: the plan's draws are the caller's; within a step, partner actions are sampled
// policy by policy (rows in environment order), then the learner's columns in order, all from the
// caller's rng, so a rollout is a function of its inputs whatever the thread count.
#pragma once

#include <array>
#include <memory>
#include <vector>

#include "agents/policy.h"
#include "game/env.h"
#include "game/thread_pool.h"
#include "training/buffer.h"
#include "training/partners.h"

namespace goat::training {

constexpr int kLearner = -1;  // a seat the learner plays

struct EpisodePlan {
  // Per environment, the policy of each seat: an index into the partner list, or kLearner.
  std::vector<std::array<int, 2>> seats;
  // Optional, per environment and seat: the latent of a latent policy's seat.
  std::vector<std::array<std::vector<float>, 2>> z;
  // Optional: per-environment start states (empty: the layout's start state).
  std::vector<overcooked::State> starts;
};

// The learner's networks (used from the rollout's threads: the actor on one, the critic on
// another).
struct LearnerNets {
  agents::RecurrentNet* actor = nullptr;
  agents::RecurrentNet* critic = nullptr;
};

struct RolloutOptions {
  double shaping_factor = 1;   // f: reward = sparse team + f·shaped own (+ bonus)
  double placement_bonus = 0;  // per ingredient the seat puts in a pot
  // The critic's policy-id planes (algorithms §2.0): empty = off (52 channels); else one value per
  // partner policy ((k+1)/n for pool members, −1 for VAE partners); the learner's own plane is −1
  // and so is a self-play partner's.
  std::vector<float> id_planes;
  int chunk_length = 10;
  bool recurrent = true;  // the learner keeps chunk-start hidden states
  bool record_actions = false;  // keep every joint action (RolloutResult::actions)
};

struct EnvOutcome {
  std::array<int, 2> seats{};  // as planned
  double sparse = 0;           // team sparse return of the episode
  std::array<double, 2> shaped{};  // per seat, before f
  int deliveries = 0;          // soups delivered (delivery events)
  std::array<int, 2> delivered{}, potted{};  // per seat: soups delivered, ingredients potted
};

struct RolloutResult {
  std::vector<EnvOutcome> envs;
  double inference_s = 0;  // learner and partner networks
  int64_t env_steps = 0;
  // With record_actions: the joint actions, [T][envs][2] (step t of env e, seat s at
  // (t·envs + e)·2 + s).
  std::vector<uint8_t> actions;
};

class RolloutEngine {
 public:
  RolloutEngine(const overcooked::Layout& layout, int envs, int horizon, ThreadPool* pool);
  int envs() const { return envs_; }
  int horizon() const { return horizon_; }
  const overcooked::Layout& layout() const { return layout_; }

  // learner and buffer may be null when no seat is the learner's.
  RolloutResult Run(const EpisodePlan& plan, const std::vector<PartnerPolicy*>& partners,
                    const LearnerNets* learner, TrajectoryBuffer* buffer, const RolloutOptions& options,
                    Rng& rng);

 private:
  const overcooked::Layout& layout_;
  int envs_, horizon_;
  ThreadPool* pool_;
  overcooked::EnvBatch batch_;
  std::vector<float> lossless_, featurize_, sparse_, shaped_;
  std::vector<uint32_t> events_;
};

// Draws random joint start positions (overcooked_ai's random_start_pos): two distinct floor
// cells uniformly, players facing north, no objects.
std::vector<overcooked::State> RandomStarts(const overcooked::Layout& layout, int envs, Rng& rng);

}  // namespace goat::training
