// The Overcooked pipeline of the paper (algorithms §1, §5.3): populations → quality gate → VAE →
// cooperators (FCP, MEP, GAMMA, GOAT × seeds; MiniMax) → evaluation against held-out partners and
// the scripted `greedy` agent. Every stage is resumable (its runs resume from their checkpoints)
// and marks itself done in stages/<stage>.json with its wall time, so a run killed at any point
// continues where it stopped.
//
// A pipeline directory:
//   pipeline.json                   layout, preset, the plan (presets, members, seeds, κ)
//   stages/<stage>.json             {"done", "wall_s", …} per finished stage
//   pops/sp, pops/mep               populations (goat train pop)
//   vae/                            the VAE (goat vae train)
//   bc/train, bc/test               BC proxies (goat train bc), when bcrl is among the methods
//   coop/<method>/seed<k>/          cooperator runs
//   results.json                    per method: final-checkpoint return with each evaluation
//                                   partner (mean ± s.e. over seeds), per seed, and the stages'
//                                   wall times
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "training/shards.h"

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
  std::vector<std::string> eval_agents;  // scripted specs
  std::string partner;                   // bcrl: the frozen partner's checkpoint (a BC proxy)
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

// Creates the run in dir from spec (validating everything first: nothing is written for a bad
// request), or with spec == nullptr continues the run there; then trains to the budget or for
// `iterations` more iterations.
// collector: where the sharded rollouts run (null: in this process); the run must be sharded.
CooperatorResult TrainCooperator(const std::filesystem::path& dir, const CooperatorSpec* spec, int threads,
                                 int64_t iterations, const std::function<void(const std::string&)>& log, bool tty,
                                 RolloutCollector* collector = nullptr);

// ---- The pipeline ----------------------------------------------------------------------------------

struct PipelinePlan {
  std::string layout, preset;  // preset: smoke, fast or paper
  std::string pop_preset, mep_preset, coop_preset, vae_preset;
  int sp_members = 4, sp_held_out = 1, mep_members = 4;
  int comedi_members = 4;  // CoMeDi conventions (pop_preset's budget each, SP + XP + MP steps)
  int seeds = 3, minimax_seeds = 1;
  double kappa = 46;
  int eval_episodes = 24;      // per partner and seat, final checkpoints
  double gate = 60;            // self-play return the SP and MEP finals must reach (0: no gate)
  int64_t gate_steps = 0;      // population steps per member after a failed gate (0: no retry)
  std::vector<std::string> methods = {"fcp", "mep", "comedi", "gamma", "goat", "minimax"};
  // Human games of the layout (bcrl): BC proxies bc_train (first half of each game) and bc_test
  // (second half, an evaluation partner of every method) are trained from them (§2.2.5).
  std::string human_data;
  int bc_epochs = 100;
  int threads = 0;
  std::string matmul;
  static PipelinePlan For(const std::string& layout, const std::string& preset);
};

struct PipelineOptions {
  std::function<void(const std::string&)> log;
  bool tty = false;
};

// Runs (or continues) every stage; returns results.json's content.
nlohmann::json RunOvercookedPipeline(const std::filesystem::path& dir, const PipelinePlan& plan,
                                     const PipelineOptions& options);

}  // namespace goat::training
