// One cooperator run (goat train coop|gamma|goat|minimax and the pipeline's cooperator stages):
// the run directory from a spec (every input checked first), the trainer its method's table entry
// says (training/methods.h), and Drive to the budget.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "training/run.h"
#include "training/shards.h"
#include "training/population.h"
#include "training/stages.h"

namespace goat::training {

// ---- One cooperator run (goat train coop|gamma|goat|minimax and the pipeline) -------------------

struct CooperatorSpec {
  std::string method;  // fcp, mep, comedi, … (against a pool) or gamma, goat, minimax (against the VAE)
  std::string pool;    // population directory (pool methods)
  std::string vae;     // VAE directory (latent methods)
  double kappa = 46;
  std::string preset = "fast";
  uint64_t seed = 1;
  std::vector<std::string> eval_pools;   // their held-out mid/final members evaluate
  std::string eval_role = "held_out";    // which members of the pools evaluate during training
  std::vector<std::string> eval_agents;  // scripted specs
  std::string partner;                   // bcrl: the frozen partner's checkpoint (a BC proxy)
  // A checkpoint whose actor the learner starts from (same architecture; e.g. a self-play run of
  // the cooperator's network, so that it can cook before it meets partners who cook without it).
  std::string init_actor;
  // Checkpoints that evaluate too (e.g. bc_test): name → checkpoint directory.
  std::vector<std::pair<std::string, std::string>> eval_checkpoints;
  std::string matmul;                    // empty: the preset's
  int rollout_shards = -1;               // -1: the preset's (config rollout_shards)
  // goat / minimax: "code" or "paper" settings, the entropy bonus, mean clipping, and whether
  // the KL/entropy terms carry gradient (false: the released MiniMax).
  std::string adversary = "code";
  double entropy_coef = 0;
  bool mean_clip = true, regularise = true;
};

struct CooperatorResult {
  std::string method;
  std::vector<std::string> eval_partners;
  int pool = 0;  // pool members (pool methods)
  int64_t iterations = 0, env_steps = 0;
  std::string checkpoint;
};

struct CooperatorRunOptions {
  int threads = 0;          // 0: the run's
  int64_t iterations = 0;   // stop after this many more iterations (0: at the budget)
  std::function<void(const std::string&)> log;
  bool tty = false;
  // Where the sharded rollouts run (null: in this process); the run must be sharded.
  RolloutCollector* collector = nullptr;
  const StopPolicy* stop = nullptr;                    // stop at an iteration boundary (Stopped)
  DriveOptions::Keep keep = DriveOptions::Keep::kAll;  // what older checkpoints keep
};

// Creates the run in dir from spec (validating everything first: nothing is written for a bad
// request), or with spec == nullptr continues the run there; then trains to the budget or for
// `iterations` more iterations.
CooperatorResult TrainCooperator(const std::filesystem::path& dir, const CooperatorSpec* spec,
                                 const CooperatorRunOptions& options);

// The held-out partners of a population with a role (mid and final members), as evaluation partners.
std::vector<EvalPartner> PopulationEvalPartners(const Population& p, const std::string& role);

}  // namespace goat::training

