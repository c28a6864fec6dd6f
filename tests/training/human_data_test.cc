// Human data import (CSV and JSONL, replay check, reward scale) and behaviour cloning.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "game/action_json.h"
#include "game/check.h"
#include "game/state_json.h"
#include "tests/support/data.h"
#include "training/bc.h"
#include "training/human_data.h"

namespace goat::training {
namespace {

namespace ov = goat::overcooked;
using nlohmann::json;

std::string HumanFile(const std::string& name) { return testing::DataPath("human/" + name + ".jsonl.gz"); }

TEST(Csv, QuotedFieldsDoubledQuotesAndNewlines) {
  auto rows = ParseCsv("a,b,c\r\n\"x, y\",\"say \"\"hi\"\"\",\"two\nlines\"\n1,,3", "t.csv");
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[1][0], "x, y");
  EXPECT_EQ(rows[1][1], "say \"hi\"");
  EXPECT_EQ(rows[1][2], "two\nlines");
  EXPECT_EQ(rows[2], (std::vector<std::string>{"1", "", "3"}));
  EXPECT_THROW(ParseCsv("a,\"open\n", "t.csv"), InputError);
  EXPECT_THROW(ParseCsv("a,b\"c\",d\n", "t.csv"), InputError);
}

TEST(JointAction, NumbersAndPythonForm) {
  EXPECT_EQ(ParseJointAction("[0, 5]", "x"), (std::array<uint8_t, 2>{0, 5}));
  EXPECT_EQ(ParseJointAction("[[0, -1], \"interact\"]", "x"), (std::array<uint8_t, 2>{0, 5}));
  EXPECT_EQ(ParseJointAction("[[1, 0], [0, 0]]", "x"), (std::array<uint8_t, 2>{2, 4}));
  EXPECT_EQ(ParseJointAction("[[-1, 0], 'interact']", "x"), (std::array<uint8_t, 2>{3, 5}));
  EXPECT_THROW(ParseJointAction("[[2, 0], 4]", "x"), InputError);
  EXPECT_THROW(ParseJointAction("[7, 0]", "x"), InputError);
  EXPECT_THROW(ParseJointAction("[1]", "x"), InputError);
}

// The conversion report's figures (reference-data §5.3), recomputed by the importer.
TEST(ImportHumanData, JsonlReplaysWithTheRecordedRewardScale) {
  json report = json::parse(std::ifstream(testing::DataPath("human/conversion_report.json")));
  int checked = 0;
  for (const json& e : report) {
    const std::string name = e["engine_layout_name"].get<std::string>() + "__" + std::to_string(e["year"].get<int>()) +
                             "__" + e["split"].get<std::string>();
    std::vector<HumanTrial> trials = ReadHumanData(HumanFile(name), ImportOptions{});
    ASSERT_EQ(trials.size(), 1u) << name;
    const HumanTrial& t = trials[0];
    EXPECT_EQ(t.old_dynamics, e["replay"]["old_dynamics"].get<bool>()) << name;
    EXPECT_TRUE(t.mismatch_steps.empty()) << name;
    EXPECT_EQ(t.chained_first_mismatch, -1) << name;
    EXPECT_EQ(t.engine_total, e["replay"]["engine_sparse_total"].get<double>()) << name;
    EXPECT_EQ(t.recorded_total, e["replay"]["recorded_reward_total"].get<double>()) << name;
    EXPECT_EQ(json(t.reward_ratios), e["replay"]["recorded_over_engine_reward_ratio"]) << name;
    EXPECT_TRUE(t.reward_steps_equal) << name;
    EXPECT_EQ(t.states.size(), e["n_steps"].get<size_t>()) << name;
    ++checked;
  }
  EXPECT_EQ(checked, 8);
}

// Auto dynamics without a replay_check: the 2019 game only replays under the old rules.
TEST(ImportHumanData, AutoDynamicsPicksTheRulesThatReplay) {
  std::vector<json> lines = testing::ReadJsonLines(HumanFile("cramped_room__2019__all_dummy_subset"));
  lines[0].erase("replay_check");
  const std::string path = ::testing::TempDir() + "/cr2019.jsonl";
  std::ofstream(path) << lines[0].dump() << "\n";
  HumanTrial t = ReadHumanData(path, ImportOptions{})[0];
  EXPECT_TRUE(t.old_dynamics);
  EXPECT_TRUE(t.mismatch_steps.empty());
  ImportOptions forced;
  forced.dynamics = Dynamics::kNew;
  HumanTrial n = ReadHumanData(path, forced)[0];
  EXPECT_FALSE(n.old_dynamics);
  EXPECT_FALSE(n.mismatch_steps.empty());  // new rules: a full pot does not start cooking
}

// A CSV in the overcooked_ai human-data schema (Python-form joint actions, rows shuffled and
// ordered back by cur_gameloop) gives the same game; a tampered action is reported as a mismatch
// at its step and left out of the BC samples.
TEST(ImportHumanData, CsvInTheOvercookedAiSchema) {
  HumanTrial ref = ReadHumanData(HumanFile("counter_circuit_o_1order__2019__all_dummy_subset"), ImportOptions{})[0];
  const ov::Layout L = ov::Layout::Load(ref.layout, ov::LayoutOptions{true});
  const char* dirs[] = {"[0, -1]", "[0, 1]", "[1, 0]", "[-1, 0]", "[0, 0]", "\"interact\""};
  auto quote = [](const std::string& s) {
    std::string q = "\"";
    for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
    return q + "\"";
  };
  std::vector<std::string> rows;
  const size_t n = 200;
  // Tamper with the first step where player 0 moves: STAY instead, so the next state no longer follows.
  size_t bad = 0;
  while (ref.states[bad + 1].players[0].pos() == ref.states[bad].players[0].pos()) ++bad;
  ASSERT_LT(bad, n / 2);
  for (size_t k = 0; k < n; ++k) {
    std::array<uint8_t, 2> a = ref.actions[k];
    if (k == bad) a[0] = 4;
    const std::string ja = std::string("[") + dirs[a[0]] + ", " + dirs[a[1]] + "]";
    rows.push_back(std::to_string(k) + "," + quote(ov::StateToJson(L, ref.states[k])) + "," + quote(ja) + "," +
                   std::to_string(ref.recorded_rewards[k]) + ",random3,trial7," + std::to_string(k) + ",True");
  }
  std::swap(rows[3], rows[40]);
  std::string text = ",state,joint_action,reward,layout_name,trial_id,cur_gameloop,player_0_is_human\n";
  for (auto& r : rows) text += r + "\n";
  const std::string path = ::testing::TempDir() + "/hh.csv";
  std::ofstream(path) << text;
  std::vector<HumanTrial> trials = ReadHumanData(path, ImportOptions{});
  ASSERT_EQ(trials.size(), 1u);
  const HumanTrial& t = trials[0];
  EXPECT_EQ(t.layout, "counter_circuit_o_1order");
  EXPECT_EQ(t.trial_id, "trial7");
  ASSERT_EQ(t.states.size(), n);
  for (size_t k = 0; k < n; ++k) {
    EXPECT_EQ(ov::RecordedStateDiff(t.states[k], ref.states[k]), "") << k;
    if (k != bad) {
      EXPECT_EQ(t.actions[k], ref.actions[k]) << k;
    }
  }
  EXPECT_TRUE(t.old_dynamics);
  EXPECT_EQ(t.mismatch_steps, std::vector<int>{static_cast<int>(bad)});
  EXPECT_FALSE(t.Verified(bad));
  EXPECT_FALSE(t.Verified(n - 1));  // no successor state
  EXPECT_EQ(BuildBcSamples(trials, "all").size(), 2 * (n - 2));
  EXPECT_EQ(BuildBcSamples(trials, "first-half").size(), 2 * (n / 2 - 1));
  EXPECT_THROW(BuildBcSamples(trials, "middle"), InputError);
}

// The 2019 study's names map to engine layouts; the 2020 study's counter_circuit is the 9×5
// onion-and-tomato layout of that name, and its trials replay there.
TEST(ImportHumanData, StudyLayoutNames) {
  EXPECT_EQ(EngineLayoutName("random3"), "counter_circuit_o_1order");
  EXPECT_EQ(EngineLayoutName("random0"), "forced_coordination");
  EXPECT_EQ(EngineLayoutName("counter_circuit"), "counter_circuit");
  EXPECT_EQ(EngineLayoutName("cramped_room"), "cramped_room");
  HumanTrial ref = ReadHumanData(HumanFile("counter_circuit__2020__all_dummy_subset"), ImportOptions{})[0];
  ASSERT_EQ(ref.layout, "counter_circuit");
  const ov::Layout L = ov::Layout::Load("counter_circuit", ov::LayoutOptions{ref.old_dynamics});
  std::string text = "state,joint_action,reward,layout_name,trial_id,cur_gameloop\n";
  auto quote = [](const std::string& s) {
    std::string q = "\"";
    for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
    return q + "\"";
  };
  for (size_t k = 0; k < 120; ++k)
    text += quote(ov::StateToJson(L, ref.states[k])) + "," +
            quote(ov::JointActionJson(ref.actions[k].data(), 2)) + "," + std::to_string(ref.recorded_rewards[k]) +
            ",counter_circuit,t1," + std::to_string(k) + "\n";
  const std::string path = ::testing::TempDir() + "/cc2020.csv";
  std::ofstream(path) << text;
  const std::vector<HumanTrial> trials = ReadHumanData(path, ImportOptions{});
  ASSERT_EQ(trials.size(), 1u);
  EXPECT_EQ(trials[0].layout, "counter_circuit");
  EXPECT_EQ(trials[0].old_dynamics, ref.old_dynamics);
  EXPECT_TRUE(trials[0].mismatch_steps.empty());
}

// One module writes and reads overcooked_ai's action form; every reader takes what the writers
// write, STAY as [0, 0] or "stay" alike.
TEST(JointAction, OneSchemaForWritersAndReaders) {
  for (int a = 0; a < 6; ++a) {
    const uint8_t joint[2] = {static_cast<uint8_t>(a), static_cast<uint8_t>(5 - a)};
    const std::string text = ov::JointActionJson(joint, 2);
    EXPECT_EQ(ParseJointAction(text, "t"), (std::array<uint8_t, 2>{joint[0], joint[1]})) << text;
  }
  EXPECT_EQ(std::string(ov::ActionJson(4)), "[0,0]");
  EXPECT_EQ(ParseJointAction("[\"stay\", \"STAY\"]", "t"), (std::array<uint8_t, 2>{4, 4}));
  EXPECT_EQ(ParseJointAction("[[0, 0], \"INTERACT\"]", "t"), (std::array<uint8_t, 2>{4, 5}));
  EXPECT_THROW(ParseJointAction("[[1, 1], 4]", "t"), InputError);
  EXPECT_THROW(ParseJointAction("[4]", "t"), InputError);
}

TEST(ImportHumanData, BadInputIsAnErrorNamingTheRecord) {
  const std::string path = ::testing::TempDir() + "/bad.csv";
  std::ofstream(path) << "state,joint_action,trial_id,layout_name\n\"{\"\"players\"\": 3}\",\"[4, 4]\",1,cramped_room\n";
  try {
    ReadHumanData(path, ImportOptions{});
    FAIL() << "accepted a bad state";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("record 2"), std::string::npos) << e.what();
  }
  std::ofstream(path) << "joint_action,trial_id\n\"[4, 4]\",1\n";
  EXPECT_THROW(ReadHumanData(path, ImportOptions{}), InputError);
  EXPECT_THROW(ReadHumanData(::testing::TempDir() + "/x.txt", ImportOptions{}), InputError);
}

// BC on the recorded Counter Circuit game beats always predicting the majority action.
TEST(Bc, ValidationAccuracyAboveTheMajorityBaseline) {
  std::vector<HumanTrial> trials =
      ReadHumanData(HumanFile("counter_circuit_o_1order__2019__all_dummy_subset"), ImportOptions{});
  BcSamples s = BuildBcSamples(trials, "all");
  EXPECT_EQ(s.size(), 2u * 1203);
  const ov::Layout L = ov::Layout::Load(trials[0].layout, ov::LayoutOptions{true});
  BcOptions o;
  o.epochs = 30;
  int epochs = 0;
  BcResult r = TrainBc(s, L, true, o, [&](const BcEpoch&) { ++epochs; });
  EXPECT_EQ(epochs, 30);
  EXPECT_EQ(r.val_samples + r.train_samples, s.size());
  EXPECT_EQ(r.majority_action, 4);  // STAY
  EXPECT_GT(r.best.val_accuracy, r.majority_val_accuracy + 0.03);
  ASSERT_TRUE(r.best_actor);
  EXPECT_EQ(r.best_actor->config().type, "mlp");
  EXPECT_EQ(r.best_actor->config().algorithm, "bc");
  // Same seed, same model.
  BcResult again = TrainBc(s, L, true, o);
  EXPECT_EQ(again.best.val_accuracy, r.best.val_accuracy);
  EXPECT_EQ(again.last.train_loss, r.last.train_loss);
}

}  // namespace
}  // namespace goat::training
