// Partner populations: init / mid / final extraction, MEP's population-entropy bonus (p̄ over the
// members as they were before the update, not part of the logged return), MEP resume, and the
// population directory.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include <unistd.h>

#include "agents/checkpoint.h"
#include "game/check.h"
#include "tests/support/train_config.h"
#include "training/population.h"

namespace goat::training {
namespace {

namespace fs = std::filesystem;

TEST(Extraction, PicksTheLoggedPointNearestEachTargetThenTheNearestCheckpoint) {
  // r_max = 100 at 8000 steps; the mid target 50 is nearest 45 (at 5000); init 0 at 1000 (the
  // earliest of the zeros).
  const std::vector<CurvePoint> curve = {{1000, 0}, {2000, 0}, {3000, 20}, {4000, 60},
                                         {5000, 45}, {6000, 80}, {7000, 70}, {8000, 100}, {9000, 90}};
  const std::vector<SavedCheckpoint> saved = {{2500, "a"}, {5500, "b"}, {8500, "c"}, {9000, "d"}};
  const std::vector<Extracted> e = ExtractInitMidFinal(curve, saved);
  ASSERT_EQ(e.size(), 3u);
  EXPECT_EQ(e[0].stage, "init");
  EXPECT_EQ(e[0].target, 0);
  EXPECT_EQ(e[0].logged.env_steps, 1000);
  EXPECT_EQ(e[0].saved.dir, "a");  // |2500 − 1000| is the smallest
  EXPECT_EQ(e[1].stage, "mid");
  EXPECT_EQ(e[1].target, 50);
  EXPECT_EQ(e[1].logged.env_steps, 5000);
  EXPECT_EQ(e[1].saved.dir, "b");  // 5500: 500 away (2500 is 2500 away)
  EXPECT_EQ(e[2].stage, "final");
  EXPECT_EQ(e[2].target, 100);
  EXPECT_EQ(e[2].logged.env_steps, 8000);
  EXPECT_EQ(e[2].saved.dir, "c");  // 8500: 500 away (9000 is 1000 away)
  EXPECT_THROW(ExtractInitMidFinal({}, saved), InputError);
  EXPECT_THROW(ExtractInitMidFinal(curve, {}), InputError);
}

std::unique_ptr<agents::ActorNetwork> Copy(agents::ActorNetwork& a) {
  auto c = std::make_unique<agents::ActorNetwork>(a.config());
  c->module().LoadState(a.module().State());
  return c;
}

bool Same(agents::ActorNetwork& a, agents::ActorNetwork& b) {
  auto sa = a.module().State(), sb = b.module().State();
  for (const auto& [name, t] : sa) {
    const nn::Tensor& u = sb.at(name);
    if (t.size() != u.size() || !std::equal(t.data(), t.data() + t.size(), u.data())) return false;
  }
  return true;
}

TEST(Mep, NegLogMeanProbMatchesAHandComputation) {
  TrainConfig cfg = goat::testing::TinyTrainConfig(false);
  MepTrainer t(cfg, "cramped_room", 3, MepOptions{3, 0.01});
  std::vector<agents::RecurrentNet*> nets;
  for (int k = 0; k < 3; ++k) nets.push_back(t.member(k).actor().recurrent());
  Rng rng(4);
  nn::Tensor obs({7, 5, 4, 26});
  for (int64_t i = 0; i < obs.size(); ++i) obs.data()[i] = rng.Below(3) == 0 ? 1.f : 0.f;
  std::vector<int> actions = {0, 1, 2, 3, 4, 5, 2};
  ThreadPool pool(2);
  const std::vector<float> got = PopulationNegLogMeanProb(nets, obs, actions, &pool);
  const std::vector<float> serial = PopulationNegLogMeanProb(nets, obs, actions, nullptr);
  EXPECT_EQ(got, serial);
  for (int i = 0; i < 7; ++i) {
    double p = 0;
    for (auto* n : nets) {
      nn::Tensor row = nn::Tensor::RowsView(obs, i, 1), h({1, 16}), out;
      n->Step(row, h, nullptr, out);
      double z = 0;
      for (int a = 0; a < 6; ++a) z += std::exp(double{out.data()[a]});
      p += std::exp(double{out.data()[actions[i]]}) / z / 3;
    }
    EXPECT_NEAR(got[i], -std::log(p), 1e-5) << "row " << i;
  }
}

TEST(Mep, BonusUsesThePreUpdateMembersAndStaysOutOfTheLoggedReturn) {
  TrainConfig cfg = goat::testing::TinyTrainConfig(false);
  MepTrainer plain(cfg, "cramped_room", 5, MepOptions{2, 0.0});
  MepTrainer bonus(cfg, "cramped_room", 5, MepOptions{2, 1.0});
  // Member 1 first gets trained at iteration 2: run one iteration (member 0 changes), then copy
  // both members as they are before member 1's update.
  plain.Iterate();
  bonus.Iterate();
  std::vector<std::unique_ptr<agents::ActorNetwork>> before;
  for (int k = 0; k < 2; ++k) before.push_back(Copy(bonus.member(k).actor()));
  const IterationStats a = plain.Iterate();
  const IterationStats b = bonus.Iterate();
  EXPECT_EQ(b.extra["member"], 1);
  // Same seeds, same episodes: the rollouts ran before any reward change.
  EXPECT_EQ(a.sparse_return, b.sparse_return);
  EXPECT_EQ(a.shaped_return, b.shaped_return);
  const TrajectoryBuffer& pb = plain.member(1).buffer();
  const TrajectoryBuffer& bb = bonus.member(1).buffer();
  std::vector<agents::RecurrentNet*> nets = {before[0]->recurrent(), before[1]->recurrent()};
  const std::vector<float> nlp = PopulationNegLogMeanProb(nets, bb.obs, bb.actions, nullptr);
  double mean = 0;
  for (size_t i = 0; i < nlp.size(); ++i) {
    ASSERT_NEAR(bb.rewards[i] - pb.rewards[i], nlp[i], 1e-4) << "sample " << i;
    EXPECT_GT(nlp[i], 0.f);
    mean += nlp[i] / static_cast<double>(nlp.size());
  }
  EXPECT_NEAR(b.extra["mep_bonus"].get<double>(), mean, 1e-4);
  EXPECT_EQ(a.extra["mep_bonus"].get<double>(), 0.0);
  // The members' weights moved after their updates, so "before" really was before.
  EXPECT_FALSE(Same(*before[1], bonus.member(1).actor()));
  EXPECT_TRUE(Same(*before[0], bonus.member(0).actor()));  // not trained at iteration 2
}

TEST(Mep, ResumesExactly) {
  TrainConfig cfg = goat::testing::TinyTrainConfig(false);
  const fs::path dir = fs::temp_directory_path() / ("goat_mep_resume_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  MepTrainer straight(cfg, "cramped_room", 9, MepOptions{3, 0.01});
  for (int i = 0; i < 4; ++i) straight.Iterate();
  MepTrainer first(cfg, "cramped_room", 9, MepOptions{3, 0.01});
  first.Iterate();
  first.Iterate();
  first.SaveState(dir.string());
  MepTrainer second(cfg, "cramped_room", 9, MepOptions{3, 0.01});
  second.LoadState(dir.string());
  EXPECT_EQ(second.iteration(), 2);
  second.Iterate();
  second.Iterate();
  EXPECT_EQ(second.env_steps(), straight.env_steps());
  for (int k = 0; k < 3; ++k) {
    EXPECT_TRUE(Same(straight.member(k).actor(), second.member(k).actor())) << "member " << k;
  }
  MepTrainer other(cfg, "cramped_room", 9, MepOptions{2, 0.01});
  EXPECT_THROW(other.LoadState(dir.string()), InputError);
  fs::remove_all(dir);
}

TEST(Mep, RefusesRecurrentMembersAndTinyPopulations) {
  EXPECT_THROW(MepTrainer(goat::testing::TinyTrainConfig(true), "cramped_room", 1, MepOptions{2, 0.01}), InputError);
  EXPECT_THROW(MepTrainer(goat::testing::TinyTrainConfig(false), "cramped_room", 1, MepOptions{1, 0.01}), InputError);
}

TEST(PopulationDir, LoadsWhatItSavesAndNamesTheBadKey) {
  const fs::path dir = fs::temp_directory_path() / ("goat_pop_dir_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "members" / "sp1_final");
  std::ofstream(dir / "members" / "sp1_final" / "config.json") << "{}";
  Population p;
  p.dir = dir;
  p.method = "sp";
  p.layout = "cramped_room";
  p.preset = "smoke_sp";
  p.seed = 1;
  p.members.push_back({"sp1_final", 1, "final", "pool", 10, 16000, 40, 40, "members/sp1_final"});
  SavePopulation(p);
  const Population q = LoadPopulation(dir);
  ASSERT_EQ(q.members.size(), 1u);
  EXPECT_EQ(q.members[0].name, "sp1_final");
  EXPECT_EQ(q.WithRole("pool").size(), 1u);
  EXPECT_EQ(q.WithRole("held_out").size(), 0u);
  EXPECT_EQ(q.AgentDir(q.members[0]), (dir / "members/sp1_final").string());
  auto expect_error = [&](const std::string& text, const std::string& says) {
    std::ofstream(dir / "population.json") << text;
    try {
      LoadPopulation(dir);
      ADD_FAILURE() << "accepted " << text;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(says), std::string::npos) << e.what();
    }
  };
  const std::string head = R"({"method":"sp","layout":"cramped_room","preset":"x","seed":1,"members":[)";
  const std::string m = R"("name":"a","seed":1,"stage":"final","iteration":1,"env_steps":1,"logged_return":0,"target":0)";
  expect_error(head + "{" + m + R"(,"role":"pool"}]})", "missing \"agent\"");
  expect_error(head + "{" + m + R"(,"role":"boss","agent":"members/sp1_final"}]})", "role must be");
  expect_error(head + "{" + m + R"(,"role":"pool","agent":"../x"}]})", "inside the population");
  expect_error(head + "{" + m + R"(,"role":"pool","agent":"members/none"}]})", "no checkpoint");
  expect_error(R"({"method":"sp"})", "missing \"layout\"");
  expect_error("[1,2", "not a JSON object");
  fs::remove_all(dir);
  EXPECT_THROW(LoadPopulation(dir), InputError);
}

}  // namespace
}  // namespace goat::training
