// Human game data (reference-data §5): reading the public overcooked_ai human-data CSV and the
// JSONL form of data/human/ (one game per line), checking every step by replaying it in the
// engine, and writing a dataset (JSONL in the data/human shape with engine-scale rewards and the
// replay report) that `goat train bc` reads.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "game/overcooked.h"

namespace goat::training {

struct HumanTrial {
  std::string source;           // input file
  std::string trial_id;
  std::string layout;           // engine layout name
  std::string study_layout;     // name used in the study (e.g. random3)
  std::string player_ids[2];
  bool old_dynamics = true;
  std::vector<overcooked::State> states;            // states[k] before actions[k]
  std::vector<std::array<uint8_t, 2>> actions;
  std::vector<double> recorded_rewards;             // as recorded (2019: 5 per soup)
  // Filled by Validate.
  std::vector<double> engine_rewards;               // team sparse reward of step k (0 for the last)
  std::vector<int> mismatch_steps;                  // k where Step(states[k]) ≠ states[k+1]
  int chained_first_mismatch = -1;                  // first k where the chained replay diverges
  double engine_total = 0, recorded_total = 0;
  std::vector<double> reward_ratios;                // distinct recorded / engine on reward steps
  bool reward_steps_equal = true;                   // reward steps coincide (up to the ratio)
  // Whether step k's state-action pairs are verified samples (k < n − 1 and no mismatch).
  bool Verified(size_t k) const;
};

enum class Dynamics { kAuto, kOld, kNew };

struct ImportOptions {
  Dynamics dynamics = Dynamics::kAuto;  // auto: the file's replay_check, else whichever replays
  std::string layout;                   // overrides the file's layout name
};

// Reads every trial of a .csv, .jsonl or .jsonl.gz file and validates it. Throws InputError
// naming the file, row or field on malformed input.
std::vector<HumanTrial> ReadHumanData(const std::string& path, const ImportOptions& options);

// Replays the trial (step by step and chained from states[0]) and fills the report fields.
void Validate(const overcooked::Layout& layout, HumanTrial& t);

// The study names of the 2019 layouts mapped to engine layouts (random3 → counter_circuit_o_1order,
// random0 → forced_coordination, random1 → coordination_ring); every other name is the engine's
// own. The 2020 study's `counter_circuit` is the 9×5 onion-and-tomato layout of that name, not
// Counter Circuit (`counter_circuit_o_1order`).
std::string EngineLayoutName(const std::string& study_name);

// One dataset line (JSON, no newline) and the summary object of a trial's replay.
std::string TrialJson(const overcooked::Layout& layout, const HumanTrial& t);
std::string TrialReportJson(const HumanTrial& t);

// Joint-action cell: [a0, a1] action numbers or overcooked_ai's Python form
// ([[0, -1], "interact"]); throws InputError.
std::array<uint8_t, 2> ParseJointAction(const std::string& text, const std::string& where);

// RFC 4180 records (quoted fields, doubled quotes, newlines inside quotes).
std::vector<std::vector<std::string>> ParseCsv(const std::string& text, const std::string& source);

// Reads a file, inflating it when the name ends in .gz.
std::string ReadMaybeGzip(const std::string& path);

}  // namespace goat::training
