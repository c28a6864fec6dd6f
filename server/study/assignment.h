// Assignment and counterbalancing (spec server-and-study §4.4): which layout, which order of
// partner types, which seed of each type and which seat a participant gets. Deterministic from
// the study's seed_base and the participant id, given the counts of the participants who hold
// slots (completed and active ones); the caller reads the counts and stores the plan in one
// transaction, so two arrivals never take the same last slot.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/study/config.h"

namespace goat::server::study {

// The rows of a balanced Latin square (Williams design) over n conditions: for even n, n rows,
// the first 0, 1, n−1, 2, n−2, … and row r adding r mod n; for odd n, those n rows and their
// reversals. Every condition appears once in every position of each square; every ordered
// pair of neighbours appears once (even n) or twice over the 2n rows (odd n).
std::vector<std::vector<int>> WilliamsSquare(int n);

struct RoundPlan {
  std::string layout;
  std::string agent_type;
  int seed = 0;           // the type's seed (an index into its seeds list's values)
  std::string agent;      // the registry name played
  int human_seat = 0;
  int position = 0;       // 0-based position in the participant's order
};

struct Plan {
  std::string layout;     // one_layout_per_participant: the layout; both_layouts: the first block's
  int row = -1;           // order row (latin_square), -1 otherwise
  std::vector<RoundPlan> rounds;
  nlohmann::json ToJson() const;
  static Plan FromJson(const nlohmann::json& j);
};

// What balance is computed from: the plans of completed and active participants.
struct BalanceCounts {
  std::map<std::string, int> per_layout;                              // participants
  std::map<std::pair<std::string, int>, int> rows;                    // (layout, row)
  std::map<std::tuple<std::string, int, std::string>, int> positions; // (layout, position, type)
  std::map<std::tuple<std::string, std::string, int>, int> seeds;     // (layout, type, seed)
  std::map<std::tuple<std::string, std::string, int>, int> seats;     // (layout, type, human seat)
  std::map<std::string, int> block_orders;                            // both_layouts: first layout
  void Add(const Plan& plan, int sign = 1);
  nlohmann::json ToJson() const;  // balance.json
};

// The participant's plan, or nullopt when every layout's quota is full.
std::optional<Plan> Assign(const StudyConfig& config, const BalanceCounts& counts,
                           const std::string& participant_id);

// `goat study simulate-assignment`: arrivals until `participants` have completed (each arrival
// drops out with probability `dropout`, releasing its slot) or the quotas are full.
struct Simulation {
  BalanceCounts counts;
  int arrivals = 0;
  int dropped = 0;
  int completed = 0;
};
Simulation SimulateAssignment(const StudyConfig& config, int participants, double dropout, uint64_t seed);

// max − min over the cells the scheme balances (0 or 1 when balanced): rows per layout,
// positions of each type per layout, seeds of each type per layout, seats of each type.
struct Imbalance {
  int rows = 0, positions = 0, seeds = 0, seats = 0, layouts = 0;
};
Imbalance MeasureImbalance(const StudyConfig& config, const BalanceCounts& counts);

}  // namespace goat::server::study
