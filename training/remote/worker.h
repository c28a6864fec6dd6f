// What a `goat worker --rollouts` runs for an order: the engine and the network core, through
// training::RunShard — the same code as a local sharded rollout, so the numbers are equal. The
// worker keeps its layouts, engines, the newest learner per key and the partners it built.
#pragma once

#include "training/remote/transport.h"

namespace goat::training::remote {

// The rollout handler of a worker with `threads` threads.
RolloutHandler MakeRolloutHandler(int threads);

}  // namespace goat::training::remote
