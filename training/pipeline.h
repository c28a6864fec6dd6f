// The Overcooked pipeline of the paper (algorithms §1, §5.3): populations → VAE → cooperators
// (FCP, MEP, CoMeDi, GAMMA, GOAT × seeds; MiniMax; BC+RL) → evaluation on a fixed test set, in
// short stages that each declare what they keep (training/stages.h), so the directory can live in
// a git tree (results/overcooked/<layout>/<preset>/) and be continued from any fresh clone.
//
// A pipeline directory:
//   pipeline.json                   layout, preset, the plan (presets, members, seeds, κ)
//   stages/<stage>.json             {"done", "wall_s", "jobs", "kept": {file: digest}, …}
//   pops/sp, pops/mep, pops/comedi  populations: population.json, population_run.json,
//                                   members/<name>/ (actor + member.json), runs/<run>/ (run.json,
//                                   metrics.jsonl; checkpoints only while a stage runs)
//   vae/                            vae.json, selection.json, metrics.jsonl, models/ep_NNNN/
//                                   (dataset.bin and checkpoints only while the stage runs)
//   bc/train, bc/test               BC proxies (bcrl)
//   coop/<method>/seed<k>/          run.json, metrics.jsonl (+ latents.safetensors), the final
//                                   checkpoint's actor, evaluation.json (test and validation sets)
//   results.json                    per method: mean ± s.e. over seeds with the test partners,
//                                   per seed, and the stages' wall times
//
// The test set (nothing is chosen on it): the held-out SP seeds (mid and final), the held-out MEP
// member (mid and final), bc_test (when there are human games) and greedy. The validation set:
// the validation SP seeds (mid and final); cooperators' training curves are evaluated on it.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "training/stages.h"

namespace goat::training {

struct PipelinePlan {
  std::string layout, preset;  // preset: pipeline_<preset>.json in training/presets (smoke, fast, paper)
  std::string pop_preset, mep_preset, coop_preset, vae_preset;
  int sp_members = 4, sp_validation = 0, sp_held_out = 1;
  int mep_members = 4, mep_held_out = 0;
  int comedi_members = 4;  // CoMeDi conventions (pop_preset's budget each, SP + XP + MP steps)
  int seeds = 3;
  std::map<std::string, int> seeds_per_method;  // overrides of `seeds` (e.g. minimax: 1)
  double kappa = 46;
  int eval_episodes = 24;  // per partner and seat, final checkpoints
  double gate = 60;        // self-play return every population unit must reach (0: no gate)
  int64_t gate_steps = 0;  // steps per member a unit below the gate trains on to, once (0: no retry)
  std::vector<std::string> methods = {"fcp", "mep", "comedi", "gamma", "goat", "minimax"};
  // Human games of the layout (bcrl): BC proxies bc_train (first half of each game) and bc_test
  // (second half, a test partner of every method) are trained from them (§2.2.5).
  std::string human_data;
  int bc_epochs = 100;
  // Self-play steps of the cooperator's own network before it meets any partner (0: none): seed k
  // of every method starts from the actor of stage coop_init_seed<k> (issue 26: a cooperator that
  // first meets partners who cook by themselves learns to stay out of their way and never cooks).
  int64_t coop_init_steps = 0;
  int threads = 0;
  std::string matmul;
  // From training/presets/pipeline_<preset>.json (strict: unknown keys and wrong types fail).
  static PipelinePlan For(const std::string& layout, const std::string& preset);
  int SeedsOf(const std::string& method) const;
};

struct PipelineOptions {
  std::function<void(const std::string&)> log;
  bool tty = false;
  StopPolicy* stop = nullptr;  // --stop-after / --max-stages
};

// The stages of a plan, in the order they run.
std::vector<std::string> PipelineStages(const PipelinePlan& plan);

// Runs (or continues) every stage and returns results.json's content; when a stop falls due, the
// current stage is left resumable and {"stopped": true, "stage": …, "remaining": [...]} is returned
// (results.json is written only once every stage is done).
nlohmann::json RunOvercookedPipeline(const std::filesystem::path& dir, const PipelinePlan& plan,
                                     const PipelineOptions& options);

// Whether a cooperator does its share (issue 26), from its evaluation.json: it delivers soups with
// itself, with `stay` and with `random`, and at least a third of the team's soups with `greedy`.
// Returns what it fails ("" when it passes), with the numbers.
std::string ShareProblems(const nlohmann::json& evaluation);

// The test partners' mean of one run's evaluation (every test partner but greedy and bc_*).
double TestPartnerMean(const nlohmann::json& partners);

}  // namespace goat::training
