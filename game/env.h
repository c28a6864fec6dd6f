// Episodes (engine §6) and batched stepping into caller-owned buffers.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "game/encodings.h"
#include "game/overcooked.h"
#include "game/thread_pool.h"

namespace goat::overcooked {

// One environment: a horizon on top of the engine. done ⇔ timestep ≥ horizon.
class Env {
 public:
  Env(const Layout& layout, int horizon, const State* start = nullptr);

  void Reset();
  // Throws InputError when the episode is already done or the action is invalid.
  const StepResult& Step(const uint8_t* joint_action);
  bool done() const { return state_.timestep >= horizon_; }
  const State& state() const { return state_; }
  const Layout& layout() const { return layout_; }
  int horizon() const { return horizon_; }

  // Episode summary (engine §6).
  double total_sparse() const { return total_sparse_; }
  const std::array<double, kMaxPlayers>& sparse_by_agent() const { return sparse_by_agent_; }
  const std::array<double, kMaxPlayers>& shaped_by_agent() const { return shaped_by_agent_; }
  // Timesteps (of the state before the step) at which event e fired for player i.
  const std::vector<int>& event_times(int e, int i) const {
    return event_times_[e * kMaxPlayers + i];
  }

 private:
  const Layout& layout_;
  int horizon_;
  State start_;
  State state_;
  StepResult last_;
  double total_sparse_ = 0;
  std::array<double, kMaxPlayers> sparse_by_agent_{}, shaped_by_agent_{};
  std::vector<std::vector<int>> event_times_;
};

// Shapes of the buffers an EnvBatch writes (EnvPool-style spec).
struct BatchSpec {
  int num_envs = 0;
  int num_players = 0;
  int width = 0, height = 0;
  size_t lossless_per_player = 0;  // width * height * 26
  int featurize_per_player = 0;    // 96 for 2 players
};

// Caller-owned outputs; null pointers are skipped. Layouts ([env][player] first):
//   lossless  float[num_envs][num_players][width][height][26]
//   featurize float[num_envs][num_players][featurize_per_player]
//   sparse, shaped float[num_envs][num_players]; events uint32[num_envs][num_players]
//   done uint8[num_envs]; episode_sparse float[num_envs] (total of the episode that just ended)
struct BatchBuffers {
  float* lossless = nullptr;
  float* featurize = nullptr;
  float* sparse = nullptr;
  float* shaped = nullptr;
  uint32_t* events = nullptr;
  uint8_t* done = nullptr;
  float* episode_sparse = nullptr;
};

// Many environments of one layout stepped together; an environment that reaches the horizon is
// reset at once and its observation is that of the new episode's start state.
class EnvBatch {
 public:
  EnvBatch(const Layout& layout, int num_envs, int horizon, ThreadPool* pool = nullptr,
           FeatureMode mode = FeatureMode::kDefault);

  const BatchSpec& spec() const { return spec_; }
  // Starts every environment anew: from starts[e] when given (num_envs states, validated), else
  // from the layout's start state.
  void Reset(const BatchBuffers& out, const State* starts = nullptr);
  // actions: uint8[num_envs][num_players], each 0..5 (checked).
  void Step(const uint8_t* actions, const BatchBuffers& out);
  const State& state(int env) const { return states_[env]; }
  int64_t steps() const { return steps_; }

 private:
  void Observe(int env, const BatchBuffers& out) const;
  void StepRange(int begin, int end, const uint8_t* actions, const BatchBuffers& out);

  const Layout& layout_;
  int horizon_;
  ThreadPool* pool_;
  FeatureMode mode_;
  BatchSpec spec_;
  std::vector<State> states_;
  std::vector<float> episode_sparse_;
  int64_t steps_ = 0;
};

}  // namespace goat::overcooked
