// Checkpoint directories: save → load → same actions; strict config and tensor validation; the
// registry resolves paths and registry names; a checkpoint refuses another layout.
#include "agents/checkpoint.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <thread>
#include <sstream>

#include "agents/eval.h"
#include "agents/nn/safetensors.h"
#include "game/check.h"

namespace goat::agents {
namespace {

using namespace goat::overcooked;
namespace fs = std::filesystem;

CheckpointConfig CcConfig() {
  CheckpointConfig c;
  c.width = 8;
  c.height = 5;
  c.layout = "counter_circuit_o_1order";
  c.old_dynamics = true;
  c.algorithm = "sp";
  c.seed = 3;
  return c;
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string Dir(const std::string& name) {
  std::string d = ::testing::TempDir() + "/ckpt_" + name;
  fs::remove_all(d);
  return d;
}

// The fast preset's narrow CNN (16-32-16) round-trips, and a config without "conv" means the
// paper's 32-64-32.
TEST(Checkpoint, ConvWidthsRoundTrip) {
  CheckpointConfig c = CcConfig();
  c.type = "feedforward";
  c.conv = {16, 32, 16};
  ActorNetwork actor(c);
  Rng rng(2);
  actor.Init(rng);
  EXPECT_EQ(actor.module().State().at("trunk.conv1.weight").shape()[0], 16);
  std::string dir = Dir("narrow");
  SaveCheckpoint(dir, actor);
  auto loaded = LoadCheckpoint(dir);
  EXPECT_EQ(loaded->config().conv, (std::array<int, 3>{16, 32, 16}));
  auto a = actor.module().State(), b = loaded->module().State();
  ASSERT_EQ(a.size(), b.size());
  for (auto& [name, t] : a)
    for (int64_t i = 0; i < t.size(); ++i) ASSERT_EQ(t.data()[i], b.at(name).data()[i]) << name;
  std::string cfg = ReadFile(dir + "/config.json");
  size_t at = cfg.find(", \"conv\": [16, 32, 16]");
  ASSERT_NE(at, std::string::npos) << cfg;
  cfg.erase(at, std::string(", \"conv\": [16, 32, 16]").size());
  CheckpointConfig plain = ParseCheckpointConfig(ParseLiteral(cfg, Syntax::kJson, "cfg"), "cfg");
  EXPECT_EQ(plain.conv, (std::array<int, 3>{32, 64, 32}));
}

// Shared weights: many agents on several threads act exactly as one private copy would, with one
// replica per thread and one load per directory.
TEST(Checkpoint, SharedWeightsActLikePrivateOnesOnAnyThread) {
  ActorNetwork actor(CcConfig());
  Rng rng(3);
  actor.Init(rng);
  std::string dir = Dir("shared");
  SaveCheckpoint(dir, actor);
  auto shared = LoadSharedCheckpoint(dir);
  EXPECT_EQ(LoadSharedCheckpoint(dir).get(), shared.get());  // cached while in use
  Layout L = Layout::Load("counter_circuit_o_1order", LayoutOptions{true});
  auto play = [&](Agent& agent, uint64_t seed) {
    agent.Reset(L, 0);
    Rng r(seed);
    State s = L.start_state();
    std::vector<int> actions;
    for (int t = 0; t < 40; ++t) {
      int a = agent.Act(s, r);
      actions.push_back(a);
      uint8_t j[2] = {static_cast<uint8_t>(a), static_cast<uint8_t>((t * 5) % 6)};
      StepResult res;
      StepInPlace(L, s, j, res);
    }
    return actions;
  };
  NetworkAgent reference(std::shared_ptr<ActorNetwork>(LoadCheckpoint(dir)), "ref");
  std::vector<std::vector<int>> want;
  for (uint64_t seed = 0; seed < 4; ++seed) want.push_back(play(reference, seed));
  std::vector<std::vector<int>> got(4);
  std::vector<std::thread> threads;
  for (int k = 0; k < 4; ++k)
    threads.emplace_back([&, k] {
      NetworkAgent agent(shared, "shared");
      got[k] = play(agent, static_cast<uint64_t>(k));
    });
  for (auto& t : threads) t.join();
  for (int k = 0; k < 4; ++k) EXPECT_EQ(got[k], want[k]) << "thread " << k;
  EXPECT_LE(shared->replicas(), 4u);
  EXPECT_GE(shared->replicas(), 1u);
  // The registry shares them too.
  auto a = MakeAgent(dir);
  auto b = MakeAgent(dir);
  EXPECT_EQ(play(*a, 1), want[1]);
  EXPECT_EQ(play(*b, 2), want[2]);
}

TEST(Checkpoint, SaveLoadPlaysIdentically) {
  ActorNetwork actor(CcConfig());
  Rng rng(1);
  actor.Init(rng);
  std::string dir = Dir("roundtrip");
  SaveCheckpoint(dir, actor);
  EXPECT_TRUE(fs::exists(dir + "/model.safetensors"));
  auto loaded = LoadCheckpoint(dir);
  EXPECT_EQ(loaded->config().layout, "counter_circuit_o_1order");
  Layout L = Layout::Load("counter_circuit_o_1order", LayoutOptions{true});
  NetworkAgent a(std::make_shared<ActorNetwork>(CcConfig()), "a"),
      b(std::shared_ptr<ActorNetwork>(std::move(loaded)), "b");
  // Same weights in a: copy from the saved state.
  {
    Rng r2(1);
    auto fresh = std::make_shared<ActorNetwork>(CcConfig());
    fresh->Init(r2);
    a = NetworkAgent(fresh, "a");
  }
  a.Reset(L, 1);
  b.Reset(L, 1);
  Rng ra(5), rb(5);
  State s = L.start_state();
  for (int t = 0; t < 30; ++t) {
    int x = a.Act(s, ra), y = b.Act(s, rb);
    ASSERT_EQ(x, y);
    for (int k = 0; k < 6; ++k) ASSERT_EQ(a.last_log_probs()[k], b.last_log_probs()[k]);
    uint8_t j[2] = {static_cast<uint8_t>(t % 6), static_cast<uint8_t>(x)};
    StepResult r;
    StepInPlace(L, s, j, r);
  }
  // Through the registry by path, and a whole evaluation.
  auto agent = MakeAgent(dir);
  EXPECT_EQ(agent->name(), dir);
  EvalResult er = Evaluate(L, dir, "greedy", EvalOptions{2, 50, 1, 1});
  EXPECT_EQ(er.orders.size(), 2u);
}

TEST(Checkpoint, RefusesAnotherLayout) {
  ActorNetwork actor(CcConfig());
  std::string dir = Dir("layout");
  SaveCheckpoint(dir, actor);
  auto agent = MakeAgent(dir);
  Layout other = Layout::Load("cramped_room");
  try {
    agent->Reset(other, 0);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("trained on layout 'counter_circuit_o_1order'"),
              std::string::npos);
  }
}

TEST(Checkpoint, RefusesAnotherArchitecture) {
  // Weights of an MSC (6x5) actor under a config that says 8x5.
  CheckpointConfig msc = CcConfig();
  msc.width = 6;
  msc.layout = "diverse_counter_circuit_6x5";
  ActorNetwork actor(msc);
  std::string dir = Dir("arch");
  SaveCheckpoint(dir, actor);
  std::ofstream(dir + "/config.json") << CheckpointConfigJson(CcConfig());
  try {
    LoadCheckpoint(dir);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("does not fit the architecture"), std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("trunk.fc1.weight"), std::string::npos) << e.what();
  }
}

TEST(Checkpoint, MalformedConfigsAndFiles) {
  ActorNetwork actor(CcConfig());
  std::string dir = Dir("bad");
  SaveCheckpoint(dir, actor);
  std::string good = ReadFile(dir + "/config.json");
  auto with = [&](const std::string& from, const std::string& to) {
    std::string s = good;
    size_t at = s.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    s.replace(at, from.size(), to);
    std::ofstream(dir + "/config.json") << s;
  };
  struct Case {
    std::string from, to, expect;
  } cases[] = {
      {"\"goat-checkpoint\"", "\"other\"", "\"format\""},
      {"\"version\": 1", "\"version\": 2", "\"version\""},
      {"\"recurrent\"", "\"transformer\"", "unknown (recurrent"},
      {"\"width\": 8", "\"width\": 0", "\"width\""},
      {"\"observation\": \"lossless\"", "\"observation\": \"pixels\"", "\"observation\""},
      {"\"old_dynamics\": true", "\"old_dynamics\": 1", "old_dynamics"},
      {"\"seed\": 3", "\"seed\": -3", "\"seed\""},
      {"\"metrics\": {}", "\"metrics\": []", "\"metrics\""},
      {"\"steps\": 0", "\"steps\": 0, \"extra\": 1", "unknown key \"extra\""},
      {"{\n", "[\n", "config.json:2:"},
      {"\"outputs\": 6", "\"outputs\": 5", "6 outputs"},
  };
  for (const auto& c : cases) {
    with(c.from, c.to);
    try {
      LoadCheckpoint(dir);
      ADD_FAILURE() << c.expect;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(c.expect), std::string::npos) << e.what();
    }
  }
  std::ofstream(dir + "/config.json") << good;
  EXPECT_NO_THROW(LoadCheckpoint(dir));
  // A truncated weights file.
  std::string weights = ReadFile(dir + "/model.safetensors");
  std::ofstream(dir + "/model.safetensors", std::ios::binary)
      << weights.substr(0, weights.size() / 2);
  try {
    LoadCheckpoint(dir);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("model.safetensors"), std::string::npos) << e.what();
  }
  EXPECT_THROW(LoadCheckpoint(dir + "/nope"), InputError);
}

TEST(Checkpoint, RegistryNames) {
  std::string root = ::testing::TempDir() + "/ckroot";
  fs::remove_all(root);
  ActorNetwork actor(CcConfig());
  SaveCheckpoint(root + "/counter_circuit_o_1order/sp/seed3", actor);
  setenv("GOAT_CHECKPOINTS", root.c_str(), 1);
  EXPECT_EQ(MakeAgent("sp:counter_circuit_o_1order:seed3")->name(),
            "sp:counter_circuit_o_1order:seed3");
  EXPECT_THROW(MakeAgent("sp:counter_circuit_o_1order:seed4"), InputError);
  unsetenv("GOAT_CHECKPOINTS");
  // A run's checkpoints/latest names the newest checkpoint beside it (issue 31 item 12).
  const std::string run = ::testing::TempDir() + "/ckrun/checkpoints";
  fs::remove_all(run);
  SaveCheckpoint(run + "/it_000032", actor);
  std::ofstream(run + "/latest") << "it_000032\n";
  EXPECT_EQ(CheckpointDir(run + "/latest"), run + "/it_000032");
  EXPECT_EQ(MakeAgent(run + "/latest")->name(), run + "/latest");
  std::ofstream(run + "/latest") << "../../etc\n";
  EXPECT_THROW(MakeAgent(run + "/latest"), InputError);
}

}  // namespace
}  // namespace goat::agents
