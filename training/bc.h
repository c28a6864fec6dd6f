// Behaviour cloning (algorithms §2.2.5): the MLP on the 96-number featurization of each player,
// cross-entropy on the humans' actions with both players' state–action pairs pooled, Adam,
// a random validation split, and the checkpoint with the best validation accuracy kept.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "agents/checkpoint.h"
#include "training/human_data.h"

namespace goat::training {

struct BcOptions {
  int epochs = 100;
  int batch = 128;
  double lr = 1e-2;  // the paper's script value (code default 1e-3)
  double adam_eps = 1e-5;
  double val_fraction = 0.1;
  int hidden = 64;
  uint64_t seed = 1;
  // Which steps of each trial: all, first-half or second-half (the bc_train / bc_test split of
  // §2.2.5 for a single recorded game).
  std::string steps = "all";
  // Leave out steps where both players stay (the 2019 recordings hold long idle runs: 46% of
  // the cramped_room game), which otherwise make "always STAY" hard to beat.
  bool drop_idle = false;
};

struct BcSamples {
  std::vector<float> features;  // [n, 96]
  std::vector<int> actions;     // [n]
  size_t size() const { return actions.size(); }
};

// Verified steps only (a step whose replay mismatched is left out); both seats of each step.
BcSamples BuildBcSamples(const std::vector<HumanTrial>& trials, const std::string& steps,
                         bool drop_idle = false);

struct BcEpoch {
  int epoch = 0;
  double train_loss = 0, train_accuracy = 0, val_loss = 0, val_accuracy = 0;
  std::string Json() const;
};

struct BcResult {
  size_t train_samples = 0, val_samples = 0;
  int majority_action = 4;
  double majority_val_accuracy = 0;  // accuracy of always predicting the train set's majority
  BcEpoch best;                      // epoch with the best validation accuracy
  BcEpoch last;
  std::unique_ptr<agents::ActorNetwork> best_actor, last_actor;
};

// Trains on `samples` for `layout` (recorded in the checkpoint config); on_epoch sees each epoch.
BcResult TrainBc(const BcSamples& samples, const overcooked::Layout& layout, bool old_dynamics,
                 const BcOptions& options, const std::function<void(const BcEpoch&)>& on_epoch = {});

// A BC run directory (goat train bc and the pipeline's BC stage): reads `data`, keeps the games on
// `layout` (empty: any) with `dynamics` (any, old, new), trains, and writes run.json,
// metrics.jsonl, checkpoints/best and checkpoints/final, and result.json (returned). InputError
// when run already holds a run or no game matches.
nlohmann::json TrainBcRun(const std::filesystem::path& run, const std::string& data, const std::string& layout,
                          const std::string& dynamics, const BcOptions& options,
                          const std::function<void(const std::string&)>& log);

}  // namespace goat::training
