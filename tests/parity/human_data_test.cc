// The recorded human-human games (tests/data/human/): replaying joint_actions[k] on states[k]
// gives states[k+1], both step by step and chained from states[0]; rewards land on exactly the
// recorded reward steps (reference-data §5).
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>

#include "game/overcooked.h"
#include "game/state_json.h"
#include "tests/support/data.h"

namespace goat::testing {
namespace {

using namespace goat::overcooked;
using nlohmann::json;

std::string Diff(const State& got, const State& want) { return RecordedStateDiff(got, want); }

class HumanDataTest : public ::testing::TestWithParam<std::string> {};

TEST_P(HumanDataTest, ReplaysStepwiseAndChained) {
  std::vector<json> lines = ReadJsonLines(GetParam());
  ASSERT_EQ(lines.size(), 1u);
  const json& g = lines[0];
  LayoutOptions o;
  o.old_dynamics = g["replay_check"]["old_dynamics"].get<bool>();
  Layout L = Layout::Load(g["engine_layout_name"].get<std::string>(), o);
  const int n = g["n_steps"];
  ASSERT_EQ(g["states"].size(), static_cast<size_t>(n));
  std::vector<State> states;
  for (const auto& s : g["states"])
    states.push_back(StateFromValue(L, ParseLiteral(s.dump(), Syntax::kJson, "state")));
  State chained = states[0];
  double engine_total = 0, recorded_total = 0;
  int reward_steps = 0;
  for (int k = 0; k + 1 < n; ++k) {
    uint8_t ja[2] = {g["joint_actions"][k][0].get<uint8_t>(),
                     g["joint_actions"][k][1].get<uint8_t>()};
    StepResult r;
    State next = Step(L, states[k], ja, r);
    ASSERT_EQ(Diff(next, states[k + 1]), "") << "stepwise, step " << k;
    StepResult rc;
    StepInPlace(L, chained, ja, rc);
    ASSERT_EQ(Diff(chained, states[k + 1]), "") << "chained, step " << k;
    double engine = r.sparse[0] + r.sparse[1];
    double recorded = g["rewards"][k].get<double>();
    ASSERT_EQ(engine > 0, recorded > 0) << "reward step " << k;
    if (g["year"] == 2020) {
      ASSERT_EQ(engine, recorded) << "2020 rewards equal the engine's, step " << k;
    } else {
      ASSERT_EQ(recorded, engine * 0.25)
          << "2019 rewards are a quarter of the engine's, step " << k;
    }
    engine_total += engine;
    recorded_total += recorded;
    reward_steps += engine > 0;
  }
  EXPECT_EQ(engine_total, g["replay_check"]["engine_sparse_total"].get<double>());
  std::printf("  %s: %d steps, %d reward steps, engine total %g\n",
              std::filesystem::path(GetParam()).filename().c_str(), n, reward_steps, engine_total);
}

INSTANTIATE_TEST_SUITE_P(Human, HumanDataTest,
                         ::testing::ValuesIn(ListFiles(DataPath("human"), ".jsonl.gz")),
                         [](const auto& p) { return FileTestName(p.param); });

}  // namespace
}  // namespace goat::testing
