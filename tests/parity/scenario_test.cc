// Every single-step scenario (tests/data/reference/transition_scenarios.jsonl.gz): the encodings
// of the scenario state, then each of the 36 joint actions applied to it.
#include <gtest/gtest.h>

#include <map>

#include "game/encodings.h"
#include "game/state_json.h"
#include "tests/support/compare.h"
#include "tests/support/data.h"

namespace goat::testing {
namespace {

using namespace goat::overcooked;
using nlohmann::json;

TEST(ScenarioTest, AllOutcomesMatch) {
  std::vector<json> recs = ReadJsonLines(DataPath("reference/transition_scenarios.jsonl.gz"));
  std::map<int, Layout> layouts;
  int scenarios = 0, outcomes = 0;
  EncodingCounts counts;
  for (const json& r : recs) {
    if (r["type"] == "layout") {
      LayoutOptions o;
      o.old_dynamics = r["old_dynamics"].get<bool>();
      Layout L = Layout::Load(r["layout_name"].get<std::string>(), o);
      EXPECT_EQ(json(L.grid_rows()), r["grid"]);
      EXPECT_EQ(JsonDiff(json::parse(ToJson(L.recipe_config())), r["recipe_config"]), "");
      layouts.emplace(r["layout_index"].get<int>(), std::move(L));
      continue;
    }
    ASSERT_EQ(r["type"], "scenario");
    const Layout& L = layouts.at(r["layout_index"].get<int>());
    std::string ctx = "layout " + r["layout_index"].dump() + " k " + r["k"].dump();
    State s = StateFromJson(L, r["state"].dump(), "scenario");
    ASSERT_EQ(JsonDiff(CompactState(L, s), r["state"], "state"), "") << ctx;
    json enc = {{"lossless", r["lossless_horizon400"]},
                {"featurize", r["featurize"]},
                {"featurize_counter_goals", r["featurize_counter_goals"]}};
    ASSERT_EQ(CompareEncodings(L, s, 400, enc, "lossless", &counts), "") << ctx;
    ASSERT_EQ(r["outcomes"].size(), 36u);
    for (size_t k = 0; k < 36; ++k) {
      const json& o = r["outcomes"][k];
      uint8_t ja[2] = {static_cast<uint8_t>(k / 6), static_cast<uint8_t>(k % 6)};
      ASSERT_EQ(o["joint_action"], json({ja[0], ja[1]}));
      StepResult res;
      State next = Step(L, s, ja, res);
      std::string d = JsonDiff(CompactState(L, next), o["next_state"], "next_state");
      if (d.empty())
        d = JsonDiff(PerAgent(res.sparse, 2), o["sparse_r_by_agent"], "sparse_r_by_agent");
      if (d.empty())
        d = JsonDiff(PerAgent(res.shaped, 2), o["shaped_r_by_agent"], "shaped_r_by_agent");
      if (d.empty()) d = JsonDiff(EventsJson(res, 2), o["events"], "events");
      ASSERT_EQ(d, "") << ctx << " joint action " << o["joint_action"];
      // Step is pure: the input state is untouched.
      ASSERT_EQ(JsonDiff(CompactState(L, s), r["state"]), "");
      ++outcomes;
    }
    ++scenarios;
  }
  EXPECT_EQ(layouts.size(), 14u);
  EXPECT_EQ(scenarios, 700);
  EXPECT_EQ(outcomes, 25200);
  EXPECT_EQ(counts.lossless, 700);
  EXPECT_EQ(counts.counter_goals, 700);
}

}  // namespace
}  // namespace goat::testing
