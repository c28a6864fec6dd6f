// Numbers pinned across restructurings: tiny self-play and BC+RL runs must end with the very
// weights recorded in tests/data/golden/training_digests.json (one digest per GEMM kernel, since
// the kernels sum in different orders). The digests were recorded from the trainer as it was
// before the training platform (rollout / buffer / mappo / run) replaced SelfPlayTrainer; a
// change that alters any number of these runs must say so and record new digests on purpose:
//   GOAT_WRITE_DIGESTS=1 GOAT_GEMM=<kernel> build/tests/training_unit_tests --gtest_filter='Digest*'
// (the sanitizer build's digests were recorded the same way from that trainer's sanitizer build).
// Changes recorded on purpose since: the GRU's orthogonal initialisation now covers each whole
// stacked [3H, cols] matrix as the released code's torch.nn.init.orthogonal_ does (it was one
// block per gate): the recurrent cases (sp_rnn, bcrl_rnn_partner_rnn) changed, the feed-forward
// ones did not.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "agents/nn/gemm.h"
#include "tests/support/data.h"
#include "tests/support/train_config.h"
#include "training/self_play.h"

namespace goat::training {
namespace {

TrainConfig Tiny(bool recurrent, int threads) { return goat::testing::TinyTrainConfig(recurrent, threads); }

uint64_t Fnv(uint64_t h, const void* p, size_t n) {
  const auto* b = static_cast<const unsigned char*>(p);
  for (size_t i = 0; i < n; ++i) h = (h ^ b[i]) * 1099511628211ull;
  return h;
}

std::string Hex(uint64_t h) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

std::shared_ptr<agents::ActorNetwork> Partner(bool mlp) {
  agents::CheckpointConfig pc;
  pc.layout = "cramped_room";
  pc.width = 5;
  pc.height = 4;
  pc.old_dynamics = true;
  pc.hidden = 16;
  if (mlp) {
    pc.type = "mlp";
    pc.observation = "featurize";
    pc.channels = 96;
  } else {
    pc.type = "recurrent";
    pc.conv = {4, 8, 4};
  }
  auto p = std::make_shared<agents::ActorNetwork>(pc);
  Rng r(mlp ? 3 : 4);
  p->Init(r);
  return p;
}

// Runs one pinned case for two iterations; the digest covers actor and critic parameters and the
// rollouts' sparse returns.
std::string RunCase(const std::string& name, int threads) {
  TrainConfig c = Tiny(name.find("rnn") != std::string::npos, threads);
  std::shared_ptr<agents::ActorNetwork> partner;
  uint64_t seed = 7;
  if (name == "sp_ff_mb3_random_start_bonus") {
    c.episode_length = 40;
    c.minibatches = 3;
    c.random_start = true;
    c.placement_bonus = 5;
    c.entropy_final = 0.001;
    c.env_steps = 240;
    seed = 11;
  } else if (name == "bcrl_mlp_partner") {
    partner = Partner(true);
    seed = 9;
  } else if (name == "bcrl_rnn_partner_rnn") {
    partner = Partner(false);
    seed = 10;
  }
  std::unique_ptr<MappoTrainer> trainer;
  if (partner) {
    // BC+RL as it was before policy-id planes existed: a pool of one, 52 critic planes.
    PoolOptions po;
    po.algorithm = "bcrl";
    po.id_planes = false;
    trainer = std::make_unique<PoolTrainer>(
        c, "cramped_room", seed,
        std::vector<std::shared_ptr<PartnerPolicy>>{std::make_shared<NetworkPartner>(partner, "partner")}, po);
  } else {
    trainer = std::make_unique<SelfPlayTrainer>(c, "cramped_room", seed);
  }
  MappoTrainer& t = *trainer;
  uint64_t h = 1469598103934665603ull;
  for (int i = 0; i < 2; ++i) {
    const double r = t.Iterate().sparse_return;
    h = Fnv(h, &r, sizeof r);
  }
  for (auto& [k, p] : t.actor().module().Parameters()) h = Fnv(h, p->value.data(), sizeof(float) * p->value.size());
  for (auto& [k, p] : t.critic().Parameters()) h = Fnv(h, p->value.data(), sizeof(float) * p->value.size());
  return Hex(h);
}

const char* kCases[] = {"sp_ff", "sp_rnn", "sp_ff_mb3_random_start_bonus", "bcrl_mlp_partner",
                        "bcrl_rnn_partner_rnn"};

std::string GoldenPath() { return goat::testing::DataPath("golden/training_digests.json"); }

// The GEMM kernels sum in different orders, and the optimisation level decides which a·b + c the
// compiler fuses, so digests are kept per kernel for the two builds `make test` runs: Release
// ("avx512", …) and the sanitizer build at -O1 ("sanitize/avx512", …).
std::string DigestKey() {
  const std::string flavour = GOAT_BUILD_FLAVOUR;
  return flavour == "release" ? std::string(nn::GemmKernel()) : flavour + "/" + nn::GemmKernel();
}

TEST(Digest, TinyRunsEndWithTheRecordedWeightsOnAnyThreadCount) {
  const std::string flavour = GOAT_BUILD_FLAVOUR;
  if (flavour != "release" && flavour != "sanitize")
    GTEST_SKIP() << "digests are pinned for the Release and sanitizer builds, not for this " << flavour << " build";
  const std::string kernel = DigestKey();
  if (std::getenv("GOAT_WRITE_DIGESTS")) {
    nlohmann::json all = nlohmann::json::object();
    if (std::filesystem::exists(GoldenPath())) all = nlohmann::json::parse(std::ifstream(GoldenPath()));
    for (const char* name : kCases) all[kernel][name] = RunCase(name, 1);
    std::ofstream(GoldenPath()) << all.dump(2) << "\n";
    GTEST_SKIP() << "wrote digests for kernel " << kernel << " to " << GoldenPath();
  }
  const nlohmann::json all = nlohmann::json::parse(std::ifstream(GoldenPath()));
  ASSERT_TRUE(all.contains(kernel)) << "no digests recorded for GEMM kernel " << kernel;
  for (const char* name : kCases)
    for (int threads : {1, 2})
      EXPECT_EQ(RunCase(name, threads), all[kernel][name].get<std::string>()) << name << ", " << threads << " threads";
}

}  // namespace
}  // namespace goat::training
