// goat bench nn: throughput and latency of the network core, one JSON object on stdout; with
// Debian's python3-torch present, PyTorch's figures for the same shapes and threads beside them.
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "agents/nn/gemm.h"
#include "agents/nn/heads.h"
#include "agents/nn/optim.h"
#include "agents/policy.h"
#include "cli/bench_common.h"
#include "cli/commands.h"
#include "cli/files.h"
#include "game/check.h"
#include "game/encodings.h"
#include "game/thread_pool.h"

namespace goat::cli {

namespace {

using Clock = std::chrono::steady_clock;
using agents::NetConfig;
using agents::RecurrentNet;
using nn::Tensor;

struct NnArgs {
  int threads = 1;
  double seconds = 1.0;
  std::string layout = "counter_circuit_o_1order";
  bool torch = true;
};

void Fill(Tensor& t, Rng& rng) {
  for (int64_t i = 0; i < t.size(); ++i) t[i] = static_cast<float>(rng.Uniform());
}

// One network per thread (layers keep per-call caches), the batch split between them.
struct Replicas {
  std::vector<std::unique_ptr<RecurrentNet>> nets;
  Replicas(const NetConfig& c, int threads, Rng& rng) {
    for (int t = 0; t < threads; ++t) nets.push_back(std::make_unique<RecurrentNet>(c));
    nets[0]->Init(rng);
    for (int t = 1; t < threads; ++t) nets[t]->LoadState(nets[0]->State());
  }
};

std::string RunTorch(const NnArgs& a, int width, int height) {
  std::string cmd = "/usr/bin/python3 " + std::string(GOAT_TOOLS_DIR) + "/bench_torch.py --threads " + std::to_string(a.threads) +
                    " --width " + std::to_string(width) + " --height " + std::to_string(height) +
                    " --seconds " + std::to_string(a.seconds) + " 2>/dev/null";
  const nlohmann::json j = RunJsonTool(cmd);
  return j.is_null() ? "" : j.dump();
}

int RunBenchNn(const NnArgs& a) {
  if (a.threads < 1 || a.threads > 64) throw InputError("--threads must be 1..64");
  if (a.seconds <= 0 || a.seconds > 600) throw InputError("--seconds must be in (0, 600]");
  overcooked::Layout L = overcooked::Layout::Load(a.layout);
  if (L.num_players() != 2) throw InputError("bench nn needs a 2-player layout");
  const int W = L.width(), H = L.height();
  NetConfig cfg{W, H, 26, 64, 6, true, 0.01f};
  Rng rng(1);
  ThreadPool pool(a.threads);
  Replicas rep(cfg, a.threads, rng);

  double gemm256 = GemmGflops(256, 256, 256, a.seconds);
  // The cooperator's own GEMM shapes at batch 256 (conv layers as im2col products).
  const int B = 256, P = W * H;
  double g_conv1 = GemmGflops(B * P, 9 * 26, 32, a.seconds / 4);
  double g_conv2 = GemmGflops(B * P, 9 * 32, 64, a.seconds / 4);
  double g_conv3 = GemmGflops(B * P, 9 * 64, 32, a.seconds / 4);
  double g_fc1 = GemmGflops(B, 32 * P, 64, a.seconds / 4);
  double g_gru = GemmGflops(B, 64, 3 * 64, a.seconds / 4);

  // Latency of one action at batch 1: encode the state, one recurrent step, sample.
  const Latency lat = Batch1Latency(L, *rep.nets[0], rng);
  const double lat_mean = lat.mean_us, lat_p99 = lat.p99_us;

  // Batched forward (one recurrent step for a batch), split over the threads.
  auto forward_rate = [&](int batch) {
    const int T = a.threads, per = (batch + T - 1) / T;
    std::vector<Tensor> obs(T), h(T), out(T);
    for (int t = 0; t < T; ++t) {
      int n = std::min(per, batch - t * per);
      obs[t].Resize({n, W, H, 26});
      Fill(obs[t], rng);
      h[t].Resize({n, 64});
    }
    return Rate(a.seconds, batch, [&] {
      pool.ParallelFor(T, [&](int t) { rep.nets[t]->Step(obs[t], h[t], nullptr, out[t]); });
    });
  };
  double fwd256 = forward_rate(256), fwd4096 = forward_rate(4096);

  // Training: 10-step chunks, 26 chunks per thread (260 samples), forward + backward of a
  // policy-gradient-shaped loss, gradients summed over threads, one Adam step.
  const int T = 10, Bc = 26;
  std::vector<Tensor> tobs(a.threads), th0(a.threads), dlog(a.threads), tlogp(a.threads);
  std::vector<std::vector<int>> acts(a.threads);
  for (int t = 0; t < a.threads; ++t) {
    tobs[t].Resize({T * Bc, W, H, 26});
    Fill(tobs[t], rng);
    th0[t].Resize({Bc, 64});
    for (int k = 0; k < T * Bc; ++k) acts[t].push_back(static_cast<int>(rng.Below(6)));
  }
  nn::Adam adam(rep.nets[0]->Parameters(), nn::AdamOptions{5e-4f, 0.9f, 0.999f, 1e-5f, 0.f});
  std::vector<float> coef(T * Bc, -1.f / (T * Bc * a.threads));
  double train = Rate(a.seconds, static_cast<double>(T * Bc * a.threads), [&] {
    pool.ParallelFor(a.threads, [&](int t) {
      RecurrentNet& net = *rep.nets[t];
      net.ZeroGrad();
      const Tensor& logits = net.ForwardSequence(tobs[t], T, th0[t], nullptr);
      nn::MaskedLogSoftmax(logits, nullptr, tlogp[t]);
      nn::CategoricalBackward(tlogp[t], acts[t].data(), coef.data(), nullptr, dlog[t]);
      net.BackwardSequence(dlog[t]);
    });
    auto p0 = rep.nets[0]->Parameters();
    for (int t = 1; t < a.threads; ++t) {
      auto pt = rep.nets[t]->Parameters();
      for (size_t i = 0; i < p0.size(); ++i)
        for (int64_t k = 0; k < p0[i].second->grad.size(); ++k)
          p0[i].second->grad[k] += pt[i].second->grad[k];
    }
    nn::ClipGradNorm(p0, 10.f);
    adam.Step();
    for (int t = 1; t < a.threads; ++t) rep.nets[t]->LoadState(rep.nets[0]->State());
  });

  std::string torch = a.torch ? RunTorch(a, W, H) : "";
  std::printf(
      "{\"layout\":\"%s\",\"threads\":%d,\"gemm_kernel\":\"%s\",\"network\":\"cooperator actor "
      "(CNN 26-32-64-32, 3xFC 64, "
      "GRU 64), "
      "%lld "
      "parameters\",\"gemm_256_gflops\":%.1f,\"gemm_cooperator_b256_gflops\":{\"conv1\":%.1f,"
      "\"conv2\":%.1f,"
      "\"conv3\":%.1f,\"fc1\":%.1f,\"gru\":%.1f},\"act_latency_us_batch1\":{\"mean\":%.1f,\"p99\":%"
      ".1f},"
      "\"forward_samples_per_s_b256\":%.0f,\"forward_samples_per_s_b4096\":%.0f,\"train_samples_"
      "per_s\":%.0f,"
      "\"torch\":%s}\n",
      L.name().c_str(), a.threads, nn::GemmKernel(),
      static_cast<long long>(rep.nets[0]->NumParameters()), gemm256, g_conv1, g_conv2, g_conv3,
      g_fc1, g_gru, lat_mean, lat_p99, fwd256, fwd4096, train,
      torch.empty() ? "null" : torch.c_str());
  return 0;
}

}  // namespace

void RegisterBenchNn(CLI::App& bench, std::function<int()>& runner) {
  auto args = std::make_shared<NnArgs>();
  CLI::App* nn =
      bench.add_subcommand("nn", "Network core: GEMM, action latency, batched forward, training");
  nn->footer(
      "Keys: gemm_256_gflops (one thread), gemm_cooperator_b256_gflops (the cooperator's own "
      "product shapes), "
      "act_latency_us_batch1 {mean, p99} (encode + recurrent step + sample), "
      "forward_samples_per_s_b256/b4096, "
      "train_samples_per_s (10-step chunks, forward + backward + Adam), threads; \"torch\" holds "
      "PyTorch's figures "
      "for the same shapes and threads when /usr/bin/python3 has torch (tools/bench_torch.py), "
      "else null.");
  nn->add_option("--threads", args->threads, "threads")->capture_default_str();
  nn->add_option("--seconds", args->seconds, "time per measurement")->capture_default_str();
  nn->add_option("--layout", args->layout, "layout (sets the grid size)")->capture_default_str();
  nn->add_flag("!--no-torch", args->torch, "skip the PyTorch comparison");
  runner = [args, nn] { return nn->parsed() ? RunBenchNn(*args) : -1; };
}

}  // namespace goat::cli
