#include "game/env.h"

#include <algorithm>

#include "game/check.h"

namespace goat::overcooked {

Env::Env(const Layout& layout, int horizon, const State* start)
    : layout_(layout), horizon_(horizon), start_(start ? *start : layout.start_state()) {
  if (horizon <= 0)
    throw InputError("the horizon must be positive, got " + std::to_string(horizon));
  ValidateState(layout, start_);
  event_times_.resize(static_cast<size_t>(kNumEvents) * kMaxPlayers);
  Reset();
}

void Env::Reset() {
  state_ = start_;
  total_sparse_ = 0;
  sparse_by_agent_.fill(0);
  shaped_by_agent_.fill(0);
  for (auto& v : event_times_) v.clear();
}

const StepResult& Env::Step(const uint8_t* a) {
  if (done())
    throw InputError("the episode is done (timestep " + std::to_string(state_.timestep) +
                     " reached the horizon " + std::to_string(horizon_) + ")");
  for (int i = 0; i < layout_.num_players(); ++i)
    if (a[i] >= kNumActions)
      throw InputError("action " + std::to_string(a[i]) + " of player " + std::to_string(i) +
                       " is out of range (0..5)");
  int t = state_.timestep;
  StepInPlace(layout_, state_, a, last_);
  for (int i = 0; i < layout_.num_players(); ++i) {
    total_sparse_ += last_.sparse[i];
    sparse_by_agent_[i] += last_.sparse[i];
    shaped_by_agent_[i] += last_.shaped[i];
    for (uint32_t ev = last_.events[i]; ev; ev &= ev - 1)
      event_times_[std::countr_zero(ev) * kMaxPlayers + i].push_back(t);
  }
  return last_;
}

EnvBatch::EnvBatch(const Layout& layout, int num_envs, int horizon, ThreadPool* pool,
                   FeatureMode mode)
    : layout_(layout), horizon_(horizon), pool_(pool), mode_(mode) {
  if (num_envs <= 0) throw InputError("an EnvBatch needs at least one environment");
  if (horizon <= 0) throw InputError("the horizon must be positive");
  spec_.num_envs = num_envs;
  spec_.num_players = layout.num_players();
  spec_.width = layout.width();
  spec_.height = layout.height();
  spec_.lossless_per_player = LosslessSize(layout);
  spec_.featurize_per_player = FeaturizeSize(layout.num_players());
  states_.assign(num_envs, layout.start_state());
  episode_sparse_.assign(num_envs, 0.f);
}

void EnvBatch::Observe(int env, const BatchBuffers& out) const {
  const int n = spec_.num_players;
  if (out.lossless) {
    GOAT_CHECK(n == 2, "the lossless encoding needs 2 players");
    EncodeLosslessBoth(layout_, states_[env], horizon_,
                       out.lossless + static_cast<size_t>(env) * n * spec_.lossless_per_player);
  }
  if (out.featurize)
    Featurize(layout_, states_[env], mode_,
              out.featurize + static_cast<size_t>(env) * n * spec_.featurize_per_player);
}

void EnvBatch::Reset(const BatchBuffers& out, const State* starts) {
  if (starts)
    for (int e = 0; e < spec_.num_envs; ++e) ValidateState(layout_, starts[e]);
  for (int e = 0; e < spec_.num_envs; ++e) {
    states_[e] = starts ? starts[e] : layout_.start_state();
    episode_sparse_[e] = 0;
    Observe(e, out);
    if (out.done) out.done[e] = 0;
  }
}

void EnvBatch::StepRange(int begin, int end, const uint8_t* actions, const BatchBuffers& out) {
  const int n = spec_.num_players;
  StepResult r;
  for (int e = begin; e < end; ++e) {
    const uint8_t* a = actions + static_cast<size_t>(e) * n;
    StepInPlace(layout_, states_[e], a, r);
    float total = 0;
    for (int i = 0; i < n; ++i) {
      size_t k = static_cast<size_t>(e) * n + i;
      if (out.sparse) out.sparse[k] = static_cast<float>(r.sparse[i]);
      if (out.shaped) out.shaped[k] = static_cast<float>(r.shaped[i]);
      if (out.events) out.events[k] = r.events[i];
      total += static_cast<float>(r.sparse[i]);
    }
    episode_sparse_[e] += total;
    bool done = states_[e].timestep >= horizon_;
    if (out.done) out.done[e] = done;
    if (done) {
      if (out.episode_sparse) out.episode_sparse[e] = episode_sparse_[e];
      episode_sparse_[e] = 0;
      states_[e] = layout_.start_state();
    }
    Observe(e, out);
  }
}

void EnvBatch::Step(const uint8_t* actions, const BatchBuffers& out) {
  const size_t total = static_cast<size_t>(spec_.num_envs) * spec_.num_players;
  uint8_t worst = 0;
  for (size_t k = 0; k < total; ++k) worst = std::max(worst, actions[k]);  // vectorizes
  if (worst >= kNumActions)
    for (size_t k = 0; k < total; ++k)
      if (actions[k] >= kNumActions)
        throw InputError("action " + std::to_string(actions[k]) + " at index " + std::to_string(k) +
                         " is out of range (0..5)");
  if (!pool_ || pool_->num_threads() == 1) {
    StepRange(0, spec_.num_envs, actions, out);
  } else {
    const int chunks = pool_->num_threads();
    const int per = (spec_.num_envs + chunks - 1) / chunks;
    pool_->ParallelFor(chunks, [&](int c) {
      int b = c * per, e = std::min(spec_.num_envs, b + per);
      if (b < e) StepRange(b, e, actions, out);
    });
  }
  steps_ += spec_.num_envs;
}

}  // namespace goat::overcooked
