// Long work in short stages: manifests, stops at iteration boundaries, latents moved out of the
// log; solo episodes for cooperators; the does-its-share check; the pipeline plan's strict file.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "game/check.h"
#include "game/files.h"
#include "tests/support/train_config.h"
#include "training/methods.h"
#include "training/pipeline.h"
#include "training/population.h"
#include "training/run.h"
#include "training/self_play.h"
#include "training/stages.h"

namespace goat::training {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

fs::path TempDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("goat_stages_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

void Touch(const fs::path& f, const std::string& text = "x") {
  fs::create_directories(f.parent_path());
  std::ofstream(f) << text;
}

TEST(Stages, GlobMatchesAcrossFolders) {
  EXPECT_TRUE(GlobMatch("pops/sp/members/*", "pops/sp/members/sp1_final/model.safetensors"));
  EXPECT_TRUE(GlobMatch("coop/*/checkpoints/it_*/config.json", "coop/x/checkpoints/it_000010/config.json"));
  EXPECT_FALSE(GlobMatch("coop/*/checkpoints/it_*/config.json", "coop/x/checkpoints/it_000010/trainer.json"));
  EXPECT_TRUE(GlobMatch("a", "a"));
  EXPECT_FALSE(GlobMatch("a", "ab"));
  EXPECT_TRUE(GlobMatch("*", ""));
}

TEST(Stages, ManifestKeepsOnlyWhatItNamesAndRecordsDigests) {
  const fs::path d = TempDir("manifest");
  Touch(d / "run/run.json", "{}");
  Touch(d / "run/metrics.jsonl", "a\n");
  Touch(d / "run/checkpoints/it_000001/trainer.safetensors");
  Touch(d / "other/file");  // not under the manifest's roots: untouched
  const json kept = ApplyManifest(d, StageManifest{{"run"}, {"run/run.json", "run/metrics.jsonl"}});
  EXPECT_EQ(kept.size(), 2u);
  EXPECT_TRUE(fs::exists(d / "run/run.json"));
  EXPECT_FALSE(fs::exists(d / "run/checkpoints"));  // emptied folders go too
  EXPECT_TRUE(fs::exists(d / "other/file"));
  // FNV-1a 64 of "{}" (hand-computed: the offset basis, then xor/multiply per byte).
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : std::string("{}")) h = (h ^ c) * 1099511628211ull;
  char hex[20];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(h));
  EXPECT_EQ(kept["run/run.json"], hex);
  fs::remove_all(d);
}

TEST(Stages, StageRunnerSkipsFinishedStagesAndCountsJobsOfStoppedOnes) {
  const fs::path d = TempDir("runner");
  int calls = 0;
  {
    StopPolicy stop;
    stop.set_max_stages(1);
    StageRunner r(d, &stop, nullptr);
    // The stage finishes (its marker is written), then the stage limit stops the job.
    EXPECT_THROW(r.Run("one", StageManifest{}, [&] {
      ++calls;
      return json{{"v", 1}};
    }), Stopped);
    EXPECT_TRUE(r.Done("one"));
    EXPECT_THROW(r.Run("two", StageManifest{}, [&] { return json(); }), Stopped);  // does not start
    EXPECT_FALSE(fs::exists(d / "stages/two.part.json"));
  }
  {
    StopPolicy stop;
    StageRunner r(d, &stop, nullptr);
    EXPECT_EQ(r.Run("one", StageManifest{}, [&] {
      ++calls;
      return json();
    })["v"], 1);
    EXPECT_EQ(calls, 1);  // finished: not run again
    EXPECT_THROW(r.Run("two", StageManifest{}, [&]() -> json { throw Stopped("inside"); }), Stopped);
    EXPECT_TRUE(fs::exists(d / "stages/two.part.json"));
    const json j = r.Run("two", StageManifest{}, [&] { return json{{"v", 2}}; });
    EXPECT_EQ(j["jobs"], 2);  // two jobs worked on it
    EXPECT_FALSE(fs::exists(d / "stages/two.part.json"));
  }
  fs::remove_all(d);
}

TEST(Stages, LatentsMoveOutOfTheLogAndComeBack) {
  const fs::path d = TempDir("latents");
  const json l1 = {{"iteration", 1}, {"latents", {{"z", {{0.5, -1.0}, {2.0, 0.25}}}, {"eps", {{1, 2}, {3, 4}}}, {"log_prob", {-1.5, -2.5}}}}};
  const json l2 = {{"iteration", 2}, {"sparse_return", 3.0}};
  const json l3 = {{"iteration", 3}, {"latents", {{"z", {{1.0, 1.0}}}, {"eps", {{0, 0}}}, {"log_prob", {-0.5}}}}};
  WriteAtomic(d / "metrics.jsonl", l1.dump() + "\n" + l2.dump() + "\n" + l3.dump() + "\n");
  CompactMetrics(d);
  CompactMetrics(d);  // idempotent
  EXPECT_EQ(ReadAll((d / "metrics.jsonl").string()).find("\"latents\""), std::string::npos);
  const auto back = ReadLatents(d);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].first, 1);
  EXPECT_EQ(back[0].second["z"], l1["latents"]["z"]);
  EXPECT_EQ(back[0].second["log_prob"], l1["latents"]["log_prob"]);
  EXPECT_EQ(back[1].second["z"], l3["latents"]["z"]);
  fs::remove_all(d);
}

TEST(Stages, DriveStopsAtAnIterationBoundaryWithACheckpointNeverExtracted) {
  const fs::path d = TempDir("drive");
  TrainConfig c = goat::testing::TinyTrainConfig(false, 1);
  c.checkpoint_interval = 100;
  c.eval_episodes = 0;
  SelfPlayTrainer t(c, "cramped_room", 3);
  RunDirectory run = RunDirectory::Create(d / "run", json{{"config", json::parse(TrainConfigJson(c))}});
  StopPolicy stop = StopPolicy::After(0);  // due at once: one iteration, then stop
  DriveOptions o;
  o.stop = &stop;
  EXPECT_THROW(Drive(run, t, o), Stopped);
  EXPECT_EQ(t.iteration(), 1);
  const std::string latest = run.Latest();
  ASSERT_FALSE(latest.empty());
  EXPECT_TRUE(fs::exists(fs::path(latest) / kResumeOnly));
  EXPECT_TRUE(RunCheckpoints(d / "run").empty());  // resumable from, but never a member
  // Resumed without a stop, it trains on; the resume-only checkpoint goes once a newer one exists.
  SelfPlayTrainer t2(c, "cramped_room", 3);
  DriveOptions o2;
  o2.resume = true;
  o2.iterations = 2;
  Drive(run, t2, o2);
  EXPECT_EQ(t2.iteration(), 3);
  EXPECT_FALSE(fs::exists(latest));
  EXPECT_EQ(RunCheckpoints(d / "run").size(), 1u);
  fs::remove_all(d);
}

TEST(Stages, AFinishedRunWithoutItsOptimiserStateIsDoneNotRetrained) {
  // A job killed between a stage's manifest (which drops trainer.safetensors) and its marker
  // runs the stage again: the finished run must come back as done.
  const fs::path d = TempDir("finished");
  TrainConfig c = goat::testing::TinyTrainConfig(false, 1);
  c.env_steps = 2 * c.StepsPerIteration();
  c.eval_episodes = 0;
  RunDirectory run = RunDirectory::Create(d / "run", json{{"config", json::parse(TrainConfigJson(c))}});
  {
    SelfPlayTrainer t(c, "cramped_room", 3);
    Drive(run, t, DriveOptions{});
  }
  fs::remove(fs::path(run.Latest()) / "trainer.safetensors");
  SelfPlayTrainer t2(c, "cramped_room", 3);
  DriveOptions o;
  o.resume = true;
  const DriveResult r = Drive(run, t2, o);
  EXPECT_EQ(r.iteration, 2);
  EXPECT_EQ(r.checkpoint, run.Latest());
  o.iterations = 1;  // asked to train on: refused with the reason
  EXPECT_THROW(Drive(run, t2, o), InputError);
  fs::remove_all(d);
}

TEST(Solo, SoloEpisodesJoinTheUpdateAndCountInTheBudget) {
  TrainConfig c = goat::testing::TinyTrainConfig(true, 1);
  c.solo_envs = 2;
  c.solo_partners = {"stay", "self"};
  EXPECT_EQ(c.StepsPerIteration(), static_cast<int64_t>(c.envs + 2) * c.episode_length);
  PoolOptions po;
  po.id_planes = true;
  PoolTrainer t(c, "cramped_room", 5, {std::make_shared<ScriptedPartner>("random")}, po);
  const IterationStats s = t.Iterate();
  EXPECT_EQ(t.env_steps(), c.StepsPerIteration());
  EXPECT_TRUE(s.extra.contains("solo_sparse_return"));
  EXPECT_TRUE(s.extra.contains("own_deliveries") && s.extra.contains("partner_pottings"));
  // Deterministic by seed.
  PoolTrainer u(c, "cramped_room", 5, {std::make_shared<ScriptedPartner>("random")}, po);
  const IterationStats v = u.Iterate();
  EXPECT_EQ(s.policy_loss, v.policy_loss);
  EXPECT_EQ(s.extra["solo_shaped_return"], v.extra["solo_shaped_return"]);
  // Keys are strict.
  EXPECT_THROW(ParseTrainConfig(R"({"solo_partners": []})", "t"), InputError);
  EXPECT_THROW(ParseTrainConfig(R"({"solo_envs": -1})", "t"), InputError);
  const TrainConfig p = ParseTrainConfig(R"({"solo_envs": 4, "solo_partners": ["self", "stay"]})", "t");
  EXPECT_EQ(p.solo_envs, 4);
  EXPECT_EQ(ParseTrainConfig(TrainConfigJson(p), "t").solo_partners, (std::vector<std::string>{"self", "stay"}));
}

TEST(Share, ACooperatorMustCookAloneAndDoAThirdWithGreedy) {
  auto probe = [](double soups) { return json{{"mean", 20 * soups}, {"agent_deliveries", soups}}; };
  json ev = {{"probes", {{"self", probe(3)}, {"stay", probe(1)}, {"random", probe(0.5)}}},
             {"test", {{"greedy", {{"mean", 100}, {"agent_deliveries", 2.0}, {"partner_deliveries", 3.0}}}}}};
  EXPECT_EQ(ShareProblems(ev), "");
  ev["probes"]["stay"] = probe(0);
  EXPECT_NE(ShareProblems(ev).find("no soup with stay"), std::string::npos);
  ev["probes"]["stay"] = probe(1);
  ev["test"]["greedy"]["agent_deliveries"] = 1.0;  // 1 of 4 < a third
  EXPECT_NE(ShareProblems(ev).find("less than a third"), std::string::npos);
  EXPECT_NE(ShareProblems(json::object()).find("no evaluation with self"), std::string::npos);
}

TEST(PipelinePlanFile, PresetsAreStrictAndTheMethodTableIsTheOnlyList) {
  const PipelinePlan fast = PipelinePlan::For("counter_circuit_o_1order", "fast");
  EXPECT_EQ(fast.kappa, 32);
  EXPECT_EQ(PipelinePlan::For("diverse_counter_circuit_6x5", "fast").kappa, 46);
  EXPECT_EQ(fast.sp_members, 8);
  EXPECT_EQ(fast.sp_validation, 2);
  EXPECT_EQ(fast.sp_held_out, 2);
  EXPECT_EQ(fast.mep_held_out, 1);
  EXPECT_EQ(fast.SeedsOf("minimax"), 1);
  EXPECT_EQ(fast.SeedsOf("goat"), 3);
  const PipelinePlan smoke = PipelinePlan::For("cramped_room", "smoke");
  EXPECT_EQ(smoke.bc_epochs, 2);
  EXPECT_THROW(PipelinePlan::For("cramped_room", "nosuch"), InputError);
  EXPECT_THROW(PipelinePlan::For("cramped_room", "../x"), InputError);
  EXPECT_THROW(Method("nosuch"), InputError);
  EXPECT_EQ(Method("gamma").label, "MEP+GAMMA");
  EXPECT_EQ(Method("goat_paper").adversary, "paper");
  // Stage names: one per SP seed and cooperator seed.
  PipelinePlan p = smoke;
  p.methods = {"fcp"};
  EXPECT_EQ(PipelineStages(p),
            (std::vector<std::string>{"pop_sp_sp1", "pop_sp_sp2", "pop_sp", "coop_init_seed1", "coop_fcp_seed1"}));
}

}  // namespace
}  // namespace goat::training
