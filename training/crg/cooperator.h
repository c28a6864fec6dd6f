// Cooperators of the Cooperative Reaching Game (algorithms §3.2.3): SP, FCP, MEP, GAMMA, GOAT and
// MiniMax, and their scores against the heuristics and the held-out SP seeds.
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "training/crg/vae.h"

namespace goat::training {

// The 11 per-heuristic means and the held-out SP score of a learner.
nlohmann::json ScoreCrgLearner(const CrgOptions& o, CrgPlayer& learner, CrgPool* held_out, uint64_t seed);

// One cooperator run. Partners: "sp" itself (both seats' samples; the budget counts env steps);
// "fcp"/"mep" a pool; "gamma" prior latents; "goat"/"minimax" the adversary's latents.
nlohmann::json TrainCrgCooperator(const CrgOptions& o, const std::string& method, int seed, CrgPool* pool, CrgVae* vae,
                                  std::map<std::string, nn::Tensor>* actor_state, const CrgLog& log);

}  // namespace goat::training
