#include "training/buffer.h"

#include "game/check.h"
#include "game/encodings.h"

namespace goat::training {

void TrajectoryBuffer::Allocate(int steps, int columns, int width, int height, int critic_channels,
                                int chunk, bool recurrent) {
  GOAT_CHECK(steps > 0 && columns > 0 && chunk > 0 && steps % chunk == 0,
             "TrajectoryBuffer: the episode length must be a multiple of the chunk length");
  T = steps;
  N = columns;
  chunk_length = chunk;
  const size_t n = samples();
  obs.Resize({T * N, width, height, static_cast<int>(overcooked::kLosslessChannels)});
  critic_obs.Resize({T * N, width, height, critic_channels});
  actions.assign(n, 4);
  log_probs.assign(n, 0);
  values.assign(n + static_cast<size_t>(N), 0);
  rewards.assign(n, 0);
  next_mask.assign(n, 1);
  start_mask.assign(n, 1);
  h_actor.assign(recurrent ? chunks() : 0, nn::Tensor());
  h_critic.assign(recurrent ? chunks() : 0, nn::Tensor());
  advantages.clear();
  returns.clear();
}

TrajectoryBuffer TrajectoryBuffer::SelectColumns(const std::vector<int>& cols) const {
  GOAT_CHECK(!cols.empty(), "TrajectoryBuffer::SelectColumns: no columns");
  TrajectoryBuffer b;
  b.T = T;
  b.N = static_cast<int>(cols.size());
  b.chunk_length = chunk_length;
  const auto& os = obs.shape();
  const auto& cs = critic_obs.shape();
  b.obs.Resize({T * b.N, os[1], os[2], os[3]});
  b.critic_obs.Resize({T * b.N, cs[1], cs[2], cs[3]});
  const size_t ob = static_cast<size_t>(os[1]) * os[2] * os[3], cb = static_cast<size_t>(cs[1]) * cs[2] * cs[3];
  const size_t n = b.samples();
  b.actions.resize(n);
  b.log_probs.resize(n);
  b.rewards.resize(n);
  b.next_mask.resize(n);
  b.start_mask.resize(n);
  b.values.assign(n + static_cast<size_t>(b.N), 0);
  for (int c : cols) {
    GOAT_CHECK(c >= 0 && c < N, "TrajectoryBuffer::SelectColumns: no such column");
    b.env.push_back(env[c]);
    b.seat.push_back(seat[c]);
    b.partner.push_back(partner[c]);
  }
  for (int t = 0; t <= T; ++t)
    for (int k = 0; k < b.N; ++k) {
      const size_t from = static_cast<size_t>(t) * N + cols[k], to = static_cast<size_t>(t) * b.N + k;
      b.values[to] = values[from];
      if (t == T) continue;
      b.actions[to] = actions[from];
      b.log_probs[to] = log_probs[from];
      b.rewards[to] = rewards[from];
      b.next_mask[to] = next_mask[from];
      b.start_mask[to] = start_mask[from];
      std::copy(obs.data() + from * ob, obs.data() + (from + 1) * ob, b.obs.data() + to * ob);
      std::copy(critic_obs.data() + from * cb, critic_obs.data() + (from + 1) * cb, b.critic_obs.data() + to * cb);
    }
  for (const auto* hs : {&h_actor, &h_critic}) {
    auto& out = hs == &h_actor ? b.h_actor : b.h_critic;
    for (const nn::Tensor& h : *hs) {
      nn::Tensor sel;
      const int hidden = h.shape()[1];
      sel.Resize({b.N, hidden});
      for (int k = 0; k < b.N; ++k)
        std::copy(h.data() + static_cast<size_t>(cols[k]) * hidden, h.data() + static_cast<size_t>(cols[k] + 1) * hidden,
                  sel.data() + static_cast<size_t>(k) * hidden);
      out.push_back(std::move(sel));
    }
  }
  return b;
}

}  // namespace goat::training
