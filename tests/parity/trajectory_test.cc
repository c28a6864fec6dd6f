// Replays every reference episode (tests/data/reference/trajectories/) from its start state and
// compares state, rewards, events, encodings and φ at every step (chained replay).
#include <gtest/gtest.h>

#include <filesystem>

#include "game/check.h"
#include "game/env.h"
#include "game/state_json.h"
#include "tests/support/compare.h"
#include "tests/support/data.h"

namespace goat::testing {
namespace {

using namespace goat::overcooked;
using nlohmann::json;

json OrdersJson(const std::vector<int>& recipes) {
  json out = json::array();
  for (int r : recipes) {
    json ing = json::array();
    for (int k = 0; k < kRecipeOnions[r]; ++k) ing.push_back("onion");
    for (int k = 0; k < kRecipeTomatoes[r]; ++k) ing.push_back("tomato");
    out.push_back({{"ingredients", ing}});
  }
  return out;
}

// Multiset form of an order list, for comparison with the file's own spelling.
std::vector<int> RecipeList(const json& orders) {
  std::vector<int> out;
  for (const auto& o : orders) {
    int on = 0, t = 0;
    for (const auto& i : o["ingredients"]) (i == "onion" ? on : t)++;
    out.push_back(RecipeIndex(on, t));
  }
  std::sort(out.begin(), out.end());
  return out;
}

void CheckHeader(const Layout& L, const json& ep) {
  EXPECT_EQ(json(L.grid_rows()), ep["grid"]);
  EXPECT_EQ(L.width(), ep["width"]);
  EXPECT_EQ(L.height(), ep["height"]);
  EXPECT_EQ(L.num_players(), ep["num_players"]);
  json starts = json::array();
  for (Pos p : L.start_positions()) starts.push_back({p.x, p.y});
  EXPECT_EQ(starts, ep["start_player_positions"]);
  std::vector<int> orders = L.orders(), bonus = L.bonus_orders();
  std::sort(orders.begin(), orders.end());
  std::sort(bonus.begin(), bonus.end());
  EXPECT_EQ(orders, RecipeList(ep["start_all_orders"]));
  EXPECT_EQ(bonus, RecipeList(ep["start_bonus_orders"]));
  EXPECT_EQ(L.order_bonus(), ep["order_bonus"].get<double>());
  EXPECT_EQ(L.old_dynamics(), ep["old_dynamics"].get<bool>());
  EXPECT_EQ(JsonDiff(json::parse(ToJson(L.ShapingValue())), ep["rew_shaping_params"]), "");
  EXPECT_EQ(JsonDiff(json::parse(ToJson(L.recipe_config())), ep["recipe_config"]), "");
  (void)OrdersJson;
}

class TrajectoryTest : public ::testing::TestWithParam<std::string> {};

TEST_P(TrajectoryTest, ChainedReplayMatchesEveryStep) {
  std::vector<json> recs = ReadJsonLines(GetParam());
  ASSERT_FALSE(recs.empty());
  std::optional<Layout> layout;
  std::optional<Env> env;
  EncodingCounts counts;
  int episodes = 0, steps = 0;
  std::string first_diff;
  int horizon = 400;
  double total_sparse = 0;
  std::array<double, kMaxPlayers> total_shaped{};
  for (const json& r : recs) {
    const std::string type = r["type"];
    if (type == "episode") {
      ++episodes;
      LayoutOptions o;
      o.old_dynamics = r["old_dynamics"].get<bool>();
      layout.emplace(Layout::Load(r["layout_name"].get<std::string>(), o));
      CheckHeader(*layout, r);
      horizon = r["horizon"];
      env.emplace(*layout, horizon);
      // The recorded start state is the engine's standard start state.
      ASSERT_EQ(
          JsonDiff(CompactState(*layout, layout->start_state()), r["start_state"], "start_state"),
          "");
      // Reading the recorded form gives the same state back.
      State parsed = StateFromJson(*layout, r["start_state"].dump(), "start_state");
      ASSERT_TRUE(parsed == layout->start_state());
      if (r.contains("start_encodings")) {
        ASSERT_EQ(CompareEncodings(*layout, env->state(), horizon, r["start_encodings"], "lossless",
                                   &counts),
                  "")
            << "start encodings, episode " << r["ep"];
      }
      total_sparse = 0;
      total_shaped.fill(0);
    } else if (type == "step") {
      ASSERT_TRUE(env.has_value());
      ASSERT_EQ(env->state().timestep, r["t"].get<int>());
      ASSERT_FALSE(env->done());
      std::vector<uint8_t> ja;
      for (const auto& a : r["joint_action"]) ja.push_back(a.get<uint8_t>());
      const StepResult& res = env->Step(ja.data());
      const int n = layout->num_players();
      ++steps;
      std::string ctx = "episode " + r["ep"].dump() + " t " + r["t"].dump();
      std::string d = JsonDiff(CompactState(*layout, env->state()), r["state"], "state");
      if (d.empty())
        d = JsonDiff(PerAgent(res.sparse, n), r["sparse_r_by_agent"], "sparse_r_by_agent");
      if (d.empty())
        d = JsonDiff(PerAgent(res.shaped, n), r["shaped_r_by_agent"], "shaped_r_by_agent");
      if (d.empty()) d = JsonDiff(EventsJson(res, n), r["events"], "events");
      if (d.empty() && r.contains("encodings") && !r["encodings"].is_null())
        d = CompareEncodings(*layout, env->state(), horizon, r["encodings"], "lossless", &counts);
      ASSERT_EQ(d, "") << ctx;
      for (int i = 0; i < n; ++i) {
        total_sparse += res.sparse[i];
        total_shaped[i] += res.shaped[i];
      }
    } else if (type == "episode_end") {
      ASSERT_TRUE(env->done()) << "done exactly after the last step";
      EXPECT_EQ(env->state().timestep, r["final_timestep"].get<int>());
      EXPECT_EQ(total_sparse, r["total_sparse"].get<double>());
      EXPECT_EQ(env->total_sparse(), r["total_sparse"].get<double>());
      EXPECT_EQ(JsonDiff(PerAgent(total_shaped, layout->num_players()), r["total_shaped_by_agent"]),
                "");
      EXPECT_EQ(JsonDiff(PerAgent(env->shaped_by_agent(), layout->num_players()),
                         r["total_shaped_by_agent"]),
                "");
      // A done environment refuses further steps.
      uint8_t stay[kMaxPlayers] = {4, 4, 4, 4, 4, 4, 4, 4, 4};
      EXPECT_THROW(env->Step(stay), InputError);
    }
  }
  EXPECT_GT(episodes, 0);
  EXPECT_EQ(steps, episodes * 400);
  RecordProperty("steps", steps);
  std::printf(
      "  %s: %d episodes, %d steps; encodings checked: lossless %ld, featurize %ld, "
      "counter-goals %ld, phi %ld\n",
      std::filesystem::path(GetParam()).filename().c_str(), episodes, steps, counts.lossless,
      counts.featurize, counts.counter_goals, counts.phi);
}

INSTANTIATE_TEST_SUITE_P(Reference, TrajectoryTest,
                         ::testing::ValuesIn(ListFiles(DataPath("reference/trajectories"),
                                                       ".jsonl.gz")),
                         [](const auto& p) { return FileTestName(p.param); });

TEST(TrajectoryFiles, AllTwentyTwoPresent) {
  EXPECT_EQ(ListFiles(DataPath("reference/trajectories"), ".jsonl.gz").size(), 22u);
}

}  // namespace
}  // namespace goat::testing
