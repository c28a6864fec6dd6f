// The VAE over partner policies: the loss's gradients against finite differences (through the
// reparameterised z into the encoder, and log σ), the β schedule, the dataset (every ordered pair,
// replayable from its actions, saved and loaded exactly, truncation refused).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include <unistd.h>

#include "game/check.h"
#include "game/encodings.h"
#include "agents/agent.h"
#include "agents/checkpoint.h"
#include "game/env.h"
#include "training/vae.h"

namespace goat::training {
namespace {

namespace fs = std::filesystem;
namespace ov = goat::overcooked;

VaeConfig Tiny() {
  VaeConfig c;
  c.hidden = 8;
  c.z_dim = 3;
  c.conv = {2, 3, 2};
  c.chunk = 4;
  c.episode_length = 12;
  c.envs = 3;
  c.episodes_per_pair = 2;
  c.test_episodes_per_pair = 1;
  return c;
}

TEST(Vae, BetaRisesLinearlyOverTheEpochs) {
  VaeConfig c;
  c.epochs = 500;
  EXPECT_DOUBLE_EQ(c.BetaAt(0), 0.01);
  EXPECT_NEAR(c.BetaAt(499), 0.01 + 499.0 / 500 * 0.99, 1e-12);
  EXPECT_NEAR(c.BetaAt(250), 0.505, 1e-12);
}

TEST(Vae, GradientsMatchFiniteDifferences) {
  const VaeConfig c = Tiny();
  const ov::Layout L = ov::Layout::Load("cramped_room");
  VaeModel m(c, L.width(), L.height());
  Rng init(3);
  m.Init(init);
  // Larger heads than the 0.01 initialisation, so that μ and the logits matter.
  for (auto& [name, p] : m.Parameters())
    if (name.find("head.weight") != std::string::npos) {
      for (int64_t i = 0; i < p->value.size(); ++i) p->value.data()[i] *= 60.f;
      p->Touch();
    }
  m.log_sigma().value.data()[1] = -0.4f;
  m.log_sigma().Touch();
  const int steps = 4, B = 3;
  nn::Tensor obs({steps * B, L.width(), L.height(), 26});
  Rng r(5);
  for (int64_t i = 0; i < obs.size(); ++i) obs.data()[i] = r.Below(4) == 0 ? 1.f : 0.f;
  std::vector<int> actions(steps * B);
  for (int& a : actions) a = static_cast<int>(r.Below(6));
  const double beta = 0.7;
  // The analytic gradient; ξ comes from the same stream in every call below.
  m.ZeroGrad();
  {
    Rng noise(11);
    VaeForwardBackward(m, obs, actions, steps, beta, true, noise);
  }
  // The training loss at perturbed parameters (its gradients are thrown away).
  auto train_loss = [&]() {
    Rng noise(11);
    std::vector<nn::Tensor> saved;
    for (auto& [n, p] : m.Parameters()) saved.push_back(p->grad);
    const double v = VaeForwardBackward(m, obs, actions, steps, beta, true, noise).loss;
    int k = 0;
    for (auto& [n, p] : m.Parameters()) p->grad = saved[k++];
    return v;
  };
  int checked = 0;
  for (auto& [name, p] : m.Parameters()) {
    const bool wanted = name == "log_sigma" || name == "encoder.head.weight" || name == "encoder.head.bias" ||
                        name == "decoder.head.weight" || name == "decoder.side1.weight" || name == "encoder.fuse.weight";
    if (!wanted) continue;
    const int64_t n = p->value.size();
    for (int64_t i = 0; i < n; i += std::max<int64_t>(1, n / 5)) {
      const float x = p->value.data()[i];
      const float h = 5e-4f * std::max(1.f, std::fabs(x));
      p->value.data()[i] = x + h;
      p->Touch();
      const double up = train_loss();
      p->value.data()[i] = x - h;
      p->Touch();
      const double down = train_loss();
      p->value.data()[i] = x;
      p->Touch();
      const double fd = (up - down) / (2 * h);
      const double an = p->grad.data()[i];
      EXPECT_NEAR(an, fd, 2e-2 * std::max(1.0, std::fabs(fd))) << name << "[" << i << "]";
      ++checked;
    }
  }
  EXPECT_GE(checked, 20);
}

TEST(Vae, HalfBatchGradientsAverageToTheFullBatchGradient) {
  // TrainVae splits a minibatch over two threads and averages the halves' gradients with their
  // shares of the sequences; that equals the full batch's gradient (z = μ, so no sampling noise).
  const VaeConfig c = Tiny();
  const ov::Layout L = ov::Layout::Load("cramped_room");
  VaeModel m(c, L.width(), L.height());
  Rng init(4);
  m.Init(init);
  const int steps = 4, B = 6;
  nn::Tensor obs({steps * B, L.width(), L.height(), 26});
  Rng r(9);
  for (int64_t i = 0; i < obs.size(); ++i) obs.data()[i] = r.Below(3) == 0 ? 1.f : 0.f;
  std::vector<int> actions(steps * B);
  for (int& a : actions) a = static_cast<int>(r.Below(6));
  auto grads = [&](const nn::Tensor& o, const std::vector<int>& a) {
    m.ZeroGrad();
    Rng unused(0);
    // train = false returns before the backward pass; use the training path with a zero σ so z = μ.
    m.log_sigma().value.Fill(-30.f);
    m.log_sigma().Touch();
    VaeForwardBackward(m, o, a, steps, 0.3, true, unused);
    std::vector<std::vector<float>> out;
    for (auto& [name, p] : m.Parameters())
      if (name != "log_sigma") out.emplace_back(p->grad.data(), p->grad.data() + p->grad.size());
    return out;
  };
  const auto full = grads(obs, actions);
  // Halves by sequence columns b < 4 and b ≥ 4 (time-major rows t·B + b).
  auto half = [&](int b0, int b1) {
    const int hb = b1 - b0;
    nn::Tensor o({steps * hb, L.width(), L.height(), 26});
    std::vector<int> a(steps * hb);
    const int64_t row = static_cast<int64_t>(L.width()) * L.height() * 26;
    for (int t = 0; t < steps; ++t)
      for (int b = b0; b < b1; ++b) {
        std::copy_n(obs.data() + (t * B + b) * row, row, o.data() + (t * hb + (b - b0)) * row);
        a[t * hb + (b - b0)] = actions[t * B + b];
      }
    return grads(o, a);
  };
  const auto g0 = half(0, 4), g1 = half(4, 6);
  for (size_t k = 0; k < full.size(); ++k)
    for (size_t j = 0; j < full[k].size(); ++j)
      ASSERT_NEAR(full[k][j], 4.0 / 6 * g0[k][j] + 2.0 / 6 * g1[k][j], 1e-4 + 1e-3 * std::fabs(full[k][j])) << k << " " << j;
}

TEST(Vae, KlAndLikelihoodOfAKnownPosterior) {
  // With μ = 0 (zero encoder head) and log σ = log 2 in every dimension: KL per sequence =
  // Σ_d ½(σ² − 1 − 2 log σ) = z_dim · ½(4 − 1 − 2 log 2); a zero decoder head gives uniform
  // actions, so LL per sequence = L · log(1/6).
  const VaeConfig c = Tiny();
  const ov::Layout L = ov::Layout::Load("cramped_room");
  VaeModel m(c, L.width(), L.height());
  Rng init(1);
  m.Init(init);
  for (auto& [name, p] : m.Parameters()) {
    if (name.rfind("encoder.head", 0) == 0 || name.rfind("decoder.head", 0) == 0) p->value.SetZero();
    if (name == "log_sigma") p->value.Fill(std::log(2.f));
    p->Touch();
  }
  nn::Tensor obs({4 * 2, L.width(), L.height(), 26});
  std::vector<int> actions = {0, 1, 2, 3, 4, 5, 4, 4};
  Rng rng(2);
  const VaeBatchStats s = VaeForwardBackward(m, obs, actions, 4, 0.5, false, rng);
  EXPECT_NEAR(s.kl, 3 * 0.5 * (4 - 1 - 2 * std::log(2.0)), 1e-5);
  EXPECT_NEAR(s.ll, 4 * std::log(1.0 / 6), 1e-5);
  EXPECT_NEAR(s.loss, -s.ll + 0.5 * s.kl, 1e-6);
  EXPECT_NEAR(s.entropy, std::log(6.0), 1e-5);
}

TEST(VaeDataset, EveryOrderedPairReplaysAndRoundTrips) {
  const VaeConfig c = Tiny();
  const ov::Layout L = ov::Layout::Load("cramped_room");
  std::vector<std::shared_ptr<PartnerPolicy>> train = {std::make_shared<ScriptedPartner>("random"),
                                                       std::make_shared<ScriptedPartner>("greedy")};
  std::vector<std::shared_ptr<PartnerPolicy>> held = {std::make_shared<ScriptedPartner>("stay")};
  ThreadPool pool(2);
  const VaeDataset d = CollectVaeDataset(L, c.episode_length, train, held, c, 4, &pool);
  ASSERT_EQ(d.train.size(), 2u * 2 * 2);
  ASSERT_EQ(d.test.size(), 1u);
  EXPECT_EQ(d.members, (std::vector<std::string>{"random", "greedy", "stay"}));
  int pairs[2][2] = {};
  for (const VaeEpisode& e : d.train) ++pairs[e.first][e.second];
  for (auto& row : pairs)
    for (int n : row) EXPECT_EQ(n, 2);
  EXPECT_EQ(d.test[0].first, 2);
  // The stay agent stays in every step of its seat.
  for (size_t t = 0; t < static_cast<size_t>(c.episode_length); ++t) EXPECT_EQ(d.test[0].actions[2 * t], 4);
  // Re-encoding a chunk matches stepping the engine by hand.
  std::vector<float> chunk(4 * 2 * ov::LosslessSize(L));
  std::vector<int> acts(8);
  EncodeEpisodeChunk(L, c.episode_length, d.train[3], 5, 4, chunk.data(), acts.data());
  ov::Env env(L, c.episode_length);
  for (int t = 0; t < 5; ++t) env.Step(d.train[3].actions.data() + 2 * t);
  std::vector<float> want(2 * ov::LosslessSize(L));
  ov::EncodeLosslessBoth(L, env.state(), c.episode_length, want.data());
  EXPECT_TRUE(std::equal(want.begin(), want.end(), chunk.begin()));
  EXPECT_EQ(acts[0], d.train[3].actions[10]);
  EXPECT_EQ(acts[1], d.train[3].actions[11]);
  EXPECT_THROW(EncodeEpisodeChunk(L, c.episode_length, d.train[3], 10, 4, chunk.data(), acts.data()), InputError);

  const fs::path file = fs::temp_directory_path() / ("goat_vae_ds_" + std::to_string(::getpid()) + ".bin");
  SaveVaeDataset(file, d);
  const VaeDataset back = LoadVaeDataset(file);
  EXPECT_EQ(back.members, d.members);
  ASSERT_EQ(back.train.size(), d.train.size());
  for (size_t i = 0; i < d.train.size(); ++i) {
    EXPECT_EQ(back.train[i].actions, d.train[i].actions);
    EXPECT_EQ(back.train[i].first, d.train[i].first);
  }
  // Truncated: refused with a clear message.
  fs::resize_file(file, fs::file_size(file) - 7);
  try {
    LoadVaeDataset(file);
    ADD_FAILURE() << "a truncated dataset loaded";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("truncated"), std::string::npos) << e.what();
  }
  fs::remove(file);
}

TEST(DecodedPartner, IsACheckpointThatActsLikeTheDecoderWithItsZ) {
  const VaeConfig c = Tiny();
  const ov::Layout L = ov::Layout::Load("cramped_room", ov::LayoutOptions{true});
  LoadedVae v;
  v.config = c;
  v.layout = "cramped_room";
  v.horizon = 12;
  v.model = std::make_shared<VaeModel>(c, L.width(), L.height());
  Rng init(8);
  v.model->Init(init);
  for (auto& [name, p] : v.model->decoder().Parameters())  // sharper than the 0.01 head, so logits differ
    if (name.rfind("head", 0) == 0) {
      for (int64_t i = 0; i < p->value.size(); ++i) p->value.data()[i] *= 100.f;
      p->Touch();
    }
  std::shared_ptr<agents::LatentRecurrentActor> dec(v.model, &v.model->decoder());
  v.decoder = std::make_shared<LatentActorDecoder>(dec, c.z_dim);
  const std::vector<float> z = {0.5f, -1.25f, 2.0f};
  const fs::path dir = fs::temp_directory_path() / ("goat_decoded_" + std::to_string(::getpid()));
  SaveDecodedPartner(v, z, dir.string(), "test");
  auto actor = agents::LoadCheckpoint(dir.string());
  EXPECT_EQ(actor->config().type, "latent");
  EXPECT_EQ(actor->config().z, z);
  // Three steps of an episode: the checkpoint's logits equal the decoder's with z.
  nn::Tensor obs({1, L.width(), L.height(), 26}), zt({1, 3}), h1({1, c.hidden}), h2({1, c.hidden}), o1, o2;
  std::copy(z.begin(), z.end(), zt.data());
  ov::Env env(L, 12);
  for (int t = 0; t < 3; ++t) {
    ov::EncodeLossless(L, env.state(), 0, 12, obs.data());
    actor->LatentStep(obs, h1, nullptr, o1);
    v.decoder->Step(obs, zt, h2, nullptr, o2);
    for (int a = 0; a < 6; ++a) EXPECT_FLOAT_EQ(o1.data()[a], o2.data()[a]) << "step " << t;
    const uint8_t joint[2] = {static_cast<uint8_t>(t % 4), 4};
    env.Step(joint);
  }
  // Through the registry, as the server and goat eval load it.
  auto agent = agents::MakeAgent(dir.string());
  agent->Reset(L, 1);
  Rng rng(1);
  const int act = agent->Act(env.state(), rng);
  EXPECT_GE(act, 0);
  EXPECT_LT(act, 6);
  // z of the wrong size is refused.
  EXPECT_THROW(SaveDecodedPartner(v, {1.f}, dir.string(), "test"), InputError);
  fs::remove_all(dir);
}

TEST(VaeConfig, PresetsParseAndBadKeysAreNamed) {
  const VaeConfig f = LoadVaeConfig("vae_fast");
  EXPECT_EQ(f.hidden, 128);
  EXPECT_EQ(f.epochs, 40);
  EXPECT_EQ(LoadVaeConfig("vae_paper").hidden, 256);
  EXPECT_EQ(LoadVaeConfig("vae_paper").kappas.size(), 17u);
  const fs::path file = fs::temp_directory_path() / ("goat_vae_cfg_" + std::to_string(::getpid()) + ".json");
  std::ofstream(file) << R"({"hidden": 8, "beta": 1})";
  try {
    LoadVaeConfig(file.string());
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("\"beta\""), std::string::npos) << e.what();
  }
  fs::remove(file);
  EXPECT_THROW(LoadVaeConfig("no_such_vae"), InputError);
}

}  // namespace
}  // namespace goat::training
