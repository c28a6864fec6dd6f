// A tiny MAPPO config for tests: seconds per iteration on cramped_room.
#pragma once

#include "training/config.h"

namespace goat::testing {

inline training::TrainConfig TinyTrainConfig(bool recurrent, int threads = 1, int envs = 3) {
  training::TrainConfig c;
  c.envs = envs;
  c.episode_length = 20;
  c.chunk_length = 10;
  c.ppo_epochs = 2;
  c.conv_channels = {4, 8, 4};
  c.hidden = 16;
  c.recurrent = recurrent;
  c.threads = threads;
  c.shaping_horizon = 1000;
  return c;
}

}  // namespace goat::testing
