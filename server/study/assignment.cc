#include "server/study/assignment.h"

#include <algorithm>
#include <climits>
#include <numeric>

#include "game/rng.h"

namespace goat::server::study {
namespace {

using nlohmann::json;

// FNV-1a of the id, mixed with the study's seed: the participant's own random stream.
Rng ParticipantRng(uint64_t seed_base, const std::string& id) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : id) h = (h ^ c) * 1099511628211ull;
  return Rng(h ^ (seed_base * 0x9E3779B97F4A7C15ull));
}

// The index among `n` candidates with the least score, ties broken at random.
template <class Score>
int LeastUsed(int n, Score score, Rng& rng) {
  int best = INT_MAX, chosen = -1, ties = 0;
  for (int i = 0; i < n; ++i) {
    const int s = score(i);
    if (s < best) {
      best = s;
      chosen = i;
      ties = 1;
    } else if (s == best && rng.Below(static_cast<uint32_t>(++ties)) == 0) {
      chosen = i;  // reservoir choice: each tied candidate equally likely
    }
  }
  return chosen;
}

template <class T>
void Shuffle(std::vector<T>& v, Rng& rng) {
  for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[rng.Below(static_cast<uint32_t>(i))]);
}

template <class K>
int Get(const std::map<K, int>& m, const K& k) {
  auto it = m.find(k);
  return it == m.end() ? 0 : it->second;
}

// One block: the order of the partner types on `layout`, their seeds and the human's seats.
std::vector<RoundPlan> Block(const StudyConfig& c, const BalanceCounts& counts, const std::string& layout,
                             int first_position, int* row, Rng& rng) {
  const int n = static_cast<int>(c.agents.size());
  std::vector<int> order;
  if (c.order == "latin_square") {
    const auto rows = WilliamsSquare(n);
    *row = LeastUsed(static_cast<int>(rows.size()), [&](int r) { return Get(counts.rows, {layout, r}); }, rng);
    order = rows[*row];
  } else if (c.order == "least_used_position") {
    std::vector<bool> placed(n, false);
    for (int pos = 0; pos < n; ++pos) {
      const int pick = LeastUsed(n, [&](int t) {
        return placed[t] ? INT_MAX - 1 : Get(counts.positions, {layout, first_position + pos, c.agents[t].type});
      }, rng);
      placed[pick] = true;
      order.push_back(pick);
    }
  } else {
    order.resize(n);
    std::iota(order.begin(), order.end(), 0);
    Shuffle(order, rng);
  }
  std::vector<int> seat(n, 0);  // by type index
  if (c.seat == "fixed") {
    std::fill(seat.begin(), seat.end(), c.fixed_seat);
  } else if (c.seat == "random") {
    for (int& s : seat) s = static_cast<int>(rng.Below(2));
  } else {
    // Balanced: half of the rounds in each seat (odd: the extra one at random); seat 0 goes to
    // the types that have been played least in seat 0 on this layout, ties at random.
    const int zeros = n / 2 + (n % 2 == 1 ? static_cast<int>(rng.Below(2)) : 0);
    std::vector<int> types(n);
    std::iota(types.begin(), types.end(), 0);
    Shuffle(types, rng);
    std::stable_sort(types.begin(), types.end(), [&](int a, int b) {
      auto diff = [&](int t) {
        return Get(counts.seats, {layout, c.agents[t].type, 0}) - Get(counts.seats, {layout, c.agents[t].type, 1});
      };
      return diff(a) < diff(b);
    });
    for (int i = 0; i < n; ++i) seat[types[i]] = i < zeros ? 0 : 1;
  }
  std::vector<RoundPlan> out;
  for (int pos = 0; pos < n; ++pos) {
    const AgentType& t = c.agents[order[pos]];
    const auto& names = t.agents.at(layout);
    const int k = c.seed == "balanced"
                      ? LeastUsed(static_cast<int>(t.seeds.size()),
                                  [&](int i) { return Get(counts.seeds, {layout, t.type, t.seeds[i]}); }, rng)
                      : static_cast<int>(rng.Below(static_cast<uint32_t>(t.seeds.size())));
    RoundPlan r;
    r.layout = layout;
    r.agent_type = t.type;
    r.seed = t.seeds[k];
    r.agent = names[k];
    r.human_seat = seat[order[pos]];
    r.position = first_position + pos;
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace

std::vector<std::vector<int>> WilliamsSquare(int n) {
  std::vector<std::vector<int>> rows;
  if (n <= 0) return rows;
  std::vector<int> first;
  for (int i = 0, lo = 1, hi = n - 1; i < n; ++i) {
    if (i == 0) {
      first.push_back(0);
    } else if (i % 2 == 1) {
      first.push_back(lo++);
    } else {
      first.push_back(hi--);
    }
  }
  for (int r = 0; r < n; ++r) {
    std::vector<int> row;
    for (int x : first) row.push_back((x + r) % n);
    rows.push_back(std::move(row));
  }
  if (n % 2 == 1)
    for (int r = 0; r < n; ++r) rows.emplace_back(rows[r].rbegin(), rows[r].rend());
  return rows;
}

json Plan::ToJson() const {
  json rs = json::array();
  for (const auto& r : rounds)
    rs.push_back({{"layout", r.layout}, {"agent_type", r.agent_type}, {"seed", r.seed}, {"agent", r.agent},
                  {"human_seat", r.human_seat}, {"position", r.position}});
  return {{"layout", layout}, {"row", row}, {"rounds", rs}};
}

Plan Plan::FromJson(const json& j) {
  Plan p;
  p.layout = j.at("layout").get<std::string>();
  p.row = j.at("row").get<int>();
  for (const auto& r : j.at("rounds")) {
    RoundPlan rp;
    rp.layout = r.at("layout").get<std::string>();
    rp.agent_type = r.at("agent_type").get<std::string>();
    rp.seed = r.at("seed").get<int>();
    rp.agent = r.at("agent").get<std::string>();
    rp.human_seat = r.at("human_seat").get<int>();
    rp.position = r.at("position").get<int>();
    p.rounds.push_back(std::move(rp));
  }
  return p;
}

void BalanceCounts::Add(const Plan& plan, int sign) {
  per_layout[plan.layout] += sign;
  if (plan.row >= 0) rows[{plan.layout, plan.row}] += sign;
  if (!plan.rounds.empty()) block_orders[plan.rounds.front().layout] += sign;
  for (const auto& r : plan.rounds) {
    positions[{r.layout, r.position, r.agent_type}] += sign;
    seeds[{r.layout, r.agent_type, r.seed}] += sign;
    seats[{r.layout, r.agent_type, r.human_seat}] += sign;
  }
}

json BalanceCounts::ToJson() const {
  json j;
  j["participants_per_layout"] = per_layout;
  json rs = json::array(), ps = json::array(), ss = json::array(), st = json::array();
  for (const auto& [k, v] : rows) rs.push_back({{"layout", k.first}, {"row", k.second}, {"count", v}});
  for (const auto& [k, v] : positions)
    ps.push_back({{"layout", std::get<0>(k)}, {"position", std::get<1>(k)}, {"agent_type", std::get<2>(k)}, {"count", v}});
  for (const auto& [k, v] : seeds)
    ss.push_back({{"layout", std::get<0>(k)}, {"agent_type", std::get<1>(k)}, {"seed", std::get<2>(k)}, {"count", v}});
  for (const auto& [k, v] : seats)
    st.push_back({{"layout", std::get<0>(k)}, {"agent_type", std::get<1>(k)}, {"human_seat", std::get<2>(k)}, {"count", v}});
  j["rows"] = rs;
  j["positions"] = ps;
  j["seeds"] = ss;
  j["seats"] = st;
  return j;
}

std::optional<Plan> Assign(const StudyConfig& c, const BalanceCounts& counts, const std::string& participant_id) {
  Rng rng = ParticipantRng(c.seed_base, participant_id);
  const int nl = static_cast<int>(c.layouts.size());
  const int pick = LeastUsed(nl, [&](int i) {
    const int used = Get(counts.per_layout, c.layouts[i].name);
    return c.design == "both_layouts" ? Get(counts.block_orders, c.layouts[i].name)
                                      : (used >= c.layouts[i].quota ? INT_MAX - 1 : used);
  }, rng);
  if (c.design != "both_layouts" && Get(counts.per_layout, c.layouts[pick].name) >= c.layouts[pick].quota)
    return std::nullopt;
  Plan plan;
  plan.layout = c.layouts[pick].name;
  if (c.design == "both_layouts") {
    // Blocks in the configured order, starting from the least-used first layout.
    int total = 0;
    for (const auto& [l, n] : counts.per_layout) total = std::max(total, n);
    if (total >= c.layouts[0].quota) return std::nullopt;
    for (int b = 0; b < nl; ++b) {
      const std::string& layout = c.layouts[(pick + b) % nl].name;
      int row = -1;
      auto block = Block(c, counts, layout, b * static_cast<int>(c.agents.size()), &row, rng);
      if (b == 0) plan.row = row;
      plan.rounds.insert(plan.rounds.end(), block.begin(), block.end());
    }
  } else {
    plan.rounds = Block(c, counts, plan.layout, 0, &plan.row, rng);
  }
  return plan;
}

Simulation SimulateAssignment(const StudyConfig& c, int participants, double dropout, uint64_t seed) {
  Simulation sim;
  Rng rng(seed);
  while (sim.completed < participants) {
    const std::string id = "sim-" + std::to_string(seed) + "-" + std::to_string(sim.arrivals++);
    auto plan = Assign(c, sim.counts, id);
    if (!plan) break;
    if (rng.Uniform() < dropout) {
      ++sim.dropped;  // held a slot while active, then released it
      continue;
    }
    sim.counts.Add(*plan);
    ++sim.completed;
  }
  return sim;
}

Imbalance MeasureImbalance(const StudyConfig& c, const BalanceCounts& counts) {
  Imbalance m;
  auto spread = [](const std::vector<int>& v) {
    if (v.empty()) return 0;
    auto [lo, hi] = std::minmax_element(v.begin(), v.end());
    return *hi - *lo;
  };
  const int n = static_cast<int>(c.agents.size());
  std::vector<int> per_layout;
  for (const auto& l : c.layouts) {
    per_layout.push_back(Get(counts.per_layout, l.name));
    if (c.order == "latin_square") {
      std::vector<int> rows;
      for (int r = 0; r < static_cast<int>(WilliamsSquare(n).size()); ++r) rows.push_back(Get(counts.rows, {l.name, r}));
      m.rows = std::max(m.rows, spread(rows));
    }
    const int positions = c.design == "both_layouts" ? n * static_cast<int>(c.layouts.size()) : n;
    for (int p = 0; p < positions; ++p) {
      std::vector<int> types;
      for (const auto& t : c.agents) types.push_back(Get(counts.positions, {l.name, p, t.type}));
      if (c.design != "both_layouts") m.positions = std::max(m.positions, spread(types));
    }
    for (const auto& t : c.agents) {
      std::vector<int> seeds;
      for (int s : t.seeds) seeds.push_back(Get(counts.seeds, {l.name, t.type, s}));
      m.seeds = std::max(m.seeds, spread(seeds));
      m.seats = std::max(m.seats, std::abs(Get(counts.seats, {l.name, t.type, 0}) - Get(counts.seats, {l.name, t.type, 1})));
    }
  }
  m.layouts = spread(per_layout);
  return m;
}

}  // namespace goat::server::study
