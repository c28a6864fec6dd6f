// States as JSON: overcooked_ai's OvercookedState.to_dict() ("package" form, engine §4.4) and the
// compact form of the reference traces (engine §4.3). Reading accepts both.
#pragma once

#include <string>
#include <string_view>

#include "game/literal.h"
#include "game/overcooked.h"

namespace goat::overcooked {

enum class StateFormat {
  kPackage,  // to_dict(): players, objects (soups with _ingredients), bonus_orders, all_orders,
             // timestep
  kCompact,  // reference traces: timestep, players, objects (soups with ingredients)
};

// Builds a state from a parsed JSON value and validates it against the layout; throws InputError
// naming the offending field.
State StateFromValue(const Layout& layout, const Value& v);
State StateFromJson(const Layout& layout, std::string_view json, std::string_view source);

void AppendStateJson(std::string& out, const Layout& layout, const State& s, StateFormat format);
std::string StateToJson(const Layout& layout, const State& s,
                        StateFormat format = StateFormat::kPackage);

// Compares what recordings pin down (reference-data §5): players and objects, objects as a set
// keyed by position; timestep and orders are left out. "" when equal, else what differs.
std::string RecordedStateDiff(const State& got, const State& want);

// {"onion_pickup": [1], ...}: only the events that fired, canonical order, ascending players.
void AppendEventsJson(std::string& out, const StepResult& r, int num_players);

}  // namespace goat::overcooked
