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

}  // namespace goat::training
