// The trajectory buffer (algorithms §2.1.3): one iteration's samples of the learner, time-major
// [T, N] with one column ("row" n) per (environment, seat) the learner played. PPO trains on it;
// the VAE dataset is built from it. Columns are ordered by environment, then seat.
#pragma once

#include <cstdint>
#include <vector>

#include "agents/nn/tensor.h"

namespace goat::training {

// The partner-id value of a column whose other seat is the learner itself (self-play).
constexpr int kSelfPartner = -1;

struct TrajectoryBuffer {
  int T = 0;              // steps per column (the episode length)
  int N = 0;              // columns
  int chunk_length = 10;  // recurrent chunks of this many steps start at t = 0, L, 2L, …
  std::vector<int> env, seat, partner;  // per column: environment, learner seat, partner id
  nn::Tensor obs;                       // [T·N, W, H, 26]   the learner's egocentric encoding
  nn::Tensor critic_obs;                // [T·N, W, H, C]    C = 52, or 54 with policy-id planes
  std::vector<int> actions;             // [T·N]
  std::vector<float> log_probs;         // [T·N]  log π_old(a | o)
  std::vector<float> values;            // [(T+1)·N]  normalised critic outputs; row T is 0
  std::vector<float> rewards;           // [T·N]  sparse team + f·shaped (+ bonus) of the column's seat
  std::vector<float> next_mask;         // [T·N]  m_{t+1}: 0 after the episode's last step
  std::vector<float> start_mask;        // [T·N]  0 at an episode's first step
  std::vector<nn::Tensor> h_actor, h_critic;  // per chunk: hidden state at its first step [N, hidden]
  // Filled by Mappo::ComputeAdvantages.
  std::vector<float> advantages, returns;  // [T·N]

  // The buffer's description, each field listed once as a member pointer (allocation, column
  // selection, shard merging and the DDS packing and checks loop over it):
  //   per-sample arrays: f(name, member, rows, fill), rows T (kSteps) or T + 1 (kStepsPlusOne)
  //     per column, time-major; fill the value Allocate gives them;
  //   per-column arrays: f(name, member);
  //   observation planes: f(name, member), [T·N, W, H, channels];
  //   recurrent states: f(name, member), per chunk a tensor [N, hidden].
  enum class Rows { kSteps, kStepsPlusOne };
  template <class F>
  static void ForEachSampleArray(F&& f) {
    f("actions", &TrajectoryBuffer::actions, Rows::kSteps, 4);
    f("log_probs", &TrajectoryBuffer::log_probs, Rows::kSteps, 0);
    f("values", &TrajectoryBuffer::values, Rows::kStepsPlusOne, 0);
    f("rewards", &TrajectoryBuffer::rewards, Rows::kSteps, 0);
    f("next_mask", &TrajectoryBuffer::next_mask, Rows::kSteps, 1);
    f("start_mask", &TrajectoryBuffer::start_mask, Rows::kSteps, 1);
  }
  template <class F>
  static void ForEachColumnArray(F&& f) {
    f("env", &TrajectoryBuffer::env);
    f("seat", &TrajectoryBuffer::seat);
    f("partner", &TrajectoryBuffer::partner);
  }
  template <class F>
  static void ForEachPlanes(F&& f) {
    f("obs", &TrajectoryBuffer::obs);
    f("critic_obs", &TrajectoryBuffer::critic_obs);
  }
  template <class F>
  static void ForEachHidden(F&& f) {
    f("h_actor", &TrajectoryBuffer::h_actor);
    f("h_critic", &TrajectoryBuffer::h_critic);
  }
  // The rows of a per-sample array.
  int RowsOf(Rows r) const { return r == Rows::kSteps ? T : T + 1; }

  int chunks() const { return T / chunk_length; }
  size_t samples() const { return static_cast<size_t>(T) * N; }
  // Sizes every array for T steps of N columns (contents unspecified but masks 1, values 0).
  void Allocate(int steps, int columns, int width, int height, int critic_channels, int chunk,
                bool recurrent);
  // A buffer of the given columns only (in that order), every array copied; advantages and
  // returns are left empty (compute them for the selection).
  TrajectoryBuffer SelectColumns(const std::vector<int>& columns) const;
};

}  // namespace goat::training
