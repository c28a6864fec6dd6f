// Comparisons of engine output with reference records.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "game/overcooked.h"

namespace goat::testing {

// Compact state JSON (engine §4.3) of the engine's state, as nlohmann JSON.
nlohmann::json CompactState(const overcooked::Layout& L, const overcooked::State& s);
// {"onion_pickup": [1], ...} of a step.
nlohmann::json EventsJson(const overcooked::StepResult& r, int num_players);
nlohmann::json PerAgent(const std::array<double, overcooked::kMaxPlayers>& v, int n);

// Compares the encodings of `s` with a reference encodings object (keys lossless, featurize,
// featurize_counter_goals, phi; any may be absent). `lossless_key` names the lossless entry.
// Returns "" or the first difference. Counts what was compared in *checked (optional).
struct EncodingCounts {
  long lossless = 0, featurize = 0, counter_goals = 0, phi = 0;
};
std::string CompareEncodings(const overcooked::Layout& L, const overcooked::State& s, int horizon,
                             const nlohmann::json& ref, const std::string& lossless_key,
                             EncodingCounts* counts);

}  // namespace goat::testing
