// goat bench env: engine throughput, one JSON object on stdout.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "game/check.h"
#include "game/encodings.h"
#include "game/env.h"
#include "game/rng.h"

namespace goat::cli {

namespace {

using namespace goat::overcooked;
using Clock = std::chrono::steady_clock;

struct BenchArgs {
  std::string layout = "counter_circuit_o_1order";
  int threads = 2;
  double seconds = 1.0;
  int envs = 4096;
  bool old_dynamics = false;
};

// Random joint actions drawn in advance, so the timings measure the engine and not the RNG.
std::vector<uint8_t> RandomActions(size_t n, uint64_t seed) {
  Rng rng(seed);
  std::vector<uint8_t> a(n);
  for (auto& x : a) x = static_cast<uint8_t>(rng.Below(kNumActions));
  return a;
}

// Runs body(n) (which does about n units of work and returns how many it did) in growing batches
// until `seconds` have passed; returns units/s.
template <typename F>
double Rate(double seconds, F&& body) {
  body(1000);  // warm up
  int64_t done = 0;
  int64_t batch = 1000;
  auto start = Clock::now();
  double elapsed = 0;
  while (elapsed < seconds) {
    done += body(batch);
    elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    if (elapsed < seconds / 10) batch *= 2;
  }
  return static_cast<double>(done) / elapsed;
}

// This machine is shared and noisy: each figure is the best of kRounds short runs, and figures
// that are compared with each other are measured in alternation.
constexpr int kRounds = 3;

// Steps one environment `iters` times with pre-drawn actions, resetting at the horizon, and
// calls observe(state) after every step.
template <typename Observe>
double SingleEnvRate(const Layout& L, double seconds, const std::vector<uint8_t>& actions,
                     Observe&& observe) {
  const int n = L.num_players();
  const size_t mask = actions.size() / n - 1;  // actions.size()/n is a power of two
  State s = L.start_state();
  StepResult r;
  size_t k = 0;
  double sink = 0;
  double rate = Rate(seconds, [&](int64_t iters) {
    for (int64_t it = 0; it < iters; ++it) {
      StepInPlace(L, s, &actions[(k++ & mask) * n], r);
      sink += r.sparse[0];
      observe(s);
      if (s.timestep >= 400) s = L.start_state();
    }
    return iters;
  });
  if (sink < 0) std::fprintf(stderr, "%g\n", sink);  // keeps the loop from being optimised out
  return rate;
}

double BatchedRate(const Layout& L, int envs, int threads, double seconds,
                   const std::vector<uint8_t>& actions) {
  ThreadPool pool(threads);
  EnvBatch batch(L, envs, 400, &pool);
  std::vector<float> sparse(static_cast<size_t>(envs) * L.num_players());
  std::vector<uint8_t> done(envs);
  BatchBuffers out;
  out.sparse = sparse.data();
  out.done = done.data();
  batch.Reset(out);
  const size_t per_step = static_cast<size_t>(envs) * L.num_players();
  const size_t windows = actions.size() / per_step;
  size_t k = 0;
  return Rate(seconds, [&](int64_t iters) {
    int64_t calls = (iters + envs - 1) / envs;
    for (int64_t it = 0; it < calls; ++it) batch.Step(&actions[(k++ % windows) * per_step], out);
    return calls * envs;
  });
}

int RunBenchEnv(const BenchArgs& a) {
  LayoutOptions opts;
  if (a.old_dynamics) opts.old_dynamics = true;
  Layout L = Layout::Load(a.layout, opts);
  if (a.threads < 1 || a.threads > 256) throw InputError("--threads must be 1..256");
  if (a.seconds <= 0 || a.seconds > 600) throw InputError("--seconds must be in (0, 600]");
  if (a.envs < 1 || a.envs > (1 << 20)) throw InputError("--envs must be 1..1048576");
  const int n = L.num_players();
  std::vector<uint8_t> actions = RandomActions(static_cast<size_t>(1 << 16) * n, 12345);

  const double slice = a.seconds / kRounds;
  std::vector<float> buf(2 * LosslessSize(L));
  std::vector<float> feat(static_cast<size_t>(n) * FeaturizeSize(n));
  std::vector<uint8_t> batch_actions = RandomActions(static_cast<size_t>(a.envs) * n * 16, 777);
  double steps = 0, lossless = 0, featurize = 0, batched1 = 0, batchedT = 0;
  for (int round = 0; round < kRounds; ++round) {
    steps = std::max(steps, SingleEnvRate(L, slice, actions, [](const State&) {}));
    if (n == 2)
      lossless = std::max(lossless, SingleEnvRate(L, slice, actions, [&](const State& s) {
                            EncodeLosslessBoth(L, s, 400, buf.data());
                          }));
    featurize = std::max(featurize, SingleEnvRate(L, slice, actions, [&](const State& s) {
                           Featurize(L, s, FeatureMode::kDefault, feat.data());
                         }));
  }
  // Batched: 1 and T threads in many short alternating rounds, so both see the same machine.
  std::vector<double> ratios;
  const int pairs = 4 * kRounds;
  const double pair_slice = std::max(0.05, a.seconds / pairs);
  for (int round = 0; round < pairs; ++round) {
    double one = BatchedRate(L, a.envs, 1, pair_slice, batch_actions);
    double many =
        a.threads == 1 ? one : BatchedRate(L, a.envs, a.threads, pair_slice, batch_actions);
    batched1 = std::max(batched1, one);
    batchedT = std::max(batchedT, many);
    ratios.push_back(many / one);
  }
  std::sort(ratios.begin(), ratios.end());
  const double median_ratio = ratios[ratios.size() / 2];
  if (a.threads == 1) batchedT = batched1;

  std::printf(
      "{\"layout\":\"%s\",\"threads\":%d,\"seconds_per_measurement\":%g,\"rounds\":%d,\"envs\":%d,"
      "\"steps_per_s\":%.0f,\"steps_lossless_per_s\":%s,\"steps_featurize_per_s\":%.0f,"
      "\"batched_steps_per_s\":%.0f,\"batched_steps_per_s_1thread\":%.0f,"
      "\"batched_speedup\":%.3f,\"batched_speedup_median_of_pairs\":%.3f,"
      "\"python_anchor\":{\"steps_per_s\":65000,\"lossless_per_s\":11500,\"featurize_per_s\":3500,"
      "\"note\":\"overcooked_ai figures on this machine class, from the issue\"},"
      "\"ratio_vs_python\":{\"steps\":%.1f,\"lossless\":%.1f,\"featurize\":%.1f}}\n",
      L.name().c_str(), a.threads, a.seconds, kRounds, a.envs, steps,
      n == 2 ? std::to_string(static_cast<long long>(lossless)).c_str() : "null", featurize,
      batchedT, batched1, batchedT / batched1, median_ratio, steps / 65000.0, lossless / 11500.0,
      featurize / 3500.0);
  return 0;
}

}  // namespace

Runner RegisterBench(CLI::App& app) {
  auto args = std::make_shared<BenchArgs>();
  CLI::App* sub = app.add_subcommand("bench", "Benchmarks (one JSON object on stdout)");
  sub->require_subcommand(1);
  CLI::App* env = sub->add_subcommand("env", "Engine throughput (steps, encodings, batched)");
  env->footer(
      "Engine throughput with random joint actions: steps_per_s (step only, one core), "
      "steps_lossless_per_s (step + lossless encoding of both players), steps_featurize_per_s "
      "(step + featurization of both players), batched_steps_per_s (EnvBatch on --threads)");
  env->add_option("--layout", args->layout, "layout name or path")->capture_default_str();
  env->add_option("--threads", args->threads, "threads for batched stepping")
      ->capture_default_str();
  env->add_option("--seconds", args->seconds,
                  "time per measurement (best of 3 runs of a third each)")
      ->capture_default_str();
  env->add_option("--envs", args->envs, "environments in the batch")->capture_default_str();
  env->add_flag("--old-dynamics", args->old_dynamics, "old cooking rules");
  std::function<int()> nn_runner;
  RegisterBenchNn(*sub, nn_runner);
  std::function<int()> server_runner;
  RegisterBenchServer(*sub, server_runner);
  std::function<int()> study_runner;
  RegisterBenchStudy(*sub, study_runner);
  std::function<int()> dds_runner;
  RegisterBenchDds(*sub, dds_runner);
  std::function<int()> train_runner;
  RegisterBenchTrain(*sub, train_runner);
  std::function<int()> startup_runner;
  RegisterBenchStartup(*sub, startup_runner);
  CLI::App* server = sub->get_subcommand("server");
  CLI::App* study = sub->get_subcommand("study");
  CLI::App* dds = sub->get_subcommand("dds");
  CLI::App* train = sub->get_subcommand("train");
  CLI::App* startup = sub->get_subcommand("startup");
  return [args, env, server, study, dds, train, startup, nn_runner, server_runner, study_runner, dds_runner, train_runner,
          startup_runner] {
    if (env->parsed()) return RunBenchEnv(*args);
    if (dds->parsed()) return dds_runner();
    if (study->parsed()) return study_runner();
    if (train->parsed()) return train_runner();
    if (startup->parsed()) return startup_runner();
    return server->parsed() ? server_runner() : nn_runner();
  };
}

}  // namespace goat::cli
