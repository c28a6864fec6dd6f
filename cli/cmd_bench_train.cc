// goat bench train: environment steps per second of whole MAPPO iterations (rollout with batched
// inference + PPO update) for the paper architecture and the fast preset, with the time split,
// and PyTorch's time for the same network work (tools/bench_train_torch.py) when Debian's
// python3-torch is installed.
#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "cli/commands.h"
#include "cli/files.h"
#include "game/check.h"
#include "training/config.h"
#include "training/self_play.h"

namespace goat::cli {

namespace {

struct BenchTrainArgs {
  int threads = 2;
  std::string layout = "cramped_room";
  int paper_envs = 4;
  int fast_envs = 0;  // 0: the preset's
  int iterations = 1;
  bool torch = true;
};

nlohmann::json Torch(const training::TrainConfig& c, int threads, int width, int height) {
  const std::string script = std::string(GOAT_TOOLS_DIR) + "/bench_train_torch.py";
  char conv[64];
  std::snprintf(conv, sizeof conv, "%d,%d,%d", c.conv_channels[0], c.conv_channels[1], c.conv_channels[2]);
  const std::string cmd = "/usr/bin/python3 " + script + " --threads " + std::to_string(threads) + " --width " +
                          std::to_string(width) + " --height " + std::to_string(height) + " --envs " +
                          std::to_string(c.envs) + " --episode-length " + std::to_string(c.episode_length) +
                          " --conv " + conv + " --hidden " + std::to_string(c.hidden) + " --recurrent " +
                          std::to_string(c.recurrent ? 1 : 0) + " --epochs " + std::to_string(c.ppo_epochs) +
                          " --minibatches " + std::to_string(c.minibatches) + " --chunk " +
                          std::to_string(c.chunk_length) + " 2>/dev/null";
  return RunJsonTool(cmd);
}

nlohmann::json Measure(const std::string& preset, int envs, const BenchTrainArgs& a) {
  training::TrainConfig c = training::LoadTrainConfig(preset);
  if (envs > 0) c.envs = envs;
  c.threads = a.threads;
  training::SelfPlayTrainer trainer(c, a.layout, 1);
  double rollout = 0, inference = 0, update = 0;
  for (int i = 0; i < a.iterations; ++i) {
    training::IterationStats s = trainer.Iterate();
    rollout += s.rollout_s;
    inference += s.inference_s;
    update += s.update_s;
  }
  const double n = a.iterations;
  const double steps = static_cast<double>(c.envs) * c.episode_length;
  nlohmann::json j = {{"envs", c.envs},
                      {"episode_length", c.episode_length},
                      {"conv", c.conv_channels},
                      {"hidden", c.hidden},
                      {"recurrent", c.recurrent},
                      {"ppo_epochs", c.ppo_epochs},
                      {"minibatches", c.minibatches},
                      {"iterations", a.iterations},
                      {"env_steps_per_iteration", steps},
                      {"env_steps_per_s", steps * n / (rollout + update)},
                      {"rollout_s", rollout / n},
                      {"inference_s", inference / n},
                      {"env_s", (rollout - inference) / n},
                      {"update_s", update / n}};
  if (a.torch) {
    nlohmann::json t = Torch(c, a.threads, trainer.layout().width(), trainer.layout().height());
    j["torch"] = t;
    if (t.is_object()) {
      j["speedup_vs_torch"] = j["env_steps_per_s"].get<double>() / t["env_steps_per_s"].get<double>();
      j["speedup_vs_torch_network_only"] =
          (t["inference_s"].get<double>() + t["update_s"].get<double>()) / ((inference + update) / n);
    }
  }
  return j;
}

int RunBenchTrain(const BenchTrainArgs& a) {
  if (a.threads < 1 || a.threads > 64) throw InputError("--threads must be 1..64");
  nlohmann::json out = {{"layout", a.layout}, {"threads", a.threads}};
  out["paper"] = Measure("paper", a.paper_envs, a);
  out["fast"] = Measure("fast", a.fast_envs, a);
  std::printf("%s\n", out.dump().c_str());
  return 0;
}

}  // namespace

void RegisterBenchTrain(CLI::App& bench, std::function<int()>& runner) {
  auto args = std::make_shared<BenchTrainArgs>();
  CLI::App* t = bench.add_subcommand("train", "MAPPO iterations: env steps/s, rollout / inference / update split");
  t->footer(
      "Keys: threads, paper and fast, each with env_steps_per_s (envs x episode_length / (rollout_s + update_s)), "
      "rollout_s (environment, encoding and inference), inference_s, env_s, update_s (PPO epochs), the settings used, "
      "and torch: PyTorch's inference_s, update_s and env_steps_per_s for the same network work "
      "(tools/bench_train_torch.py; environment not stepped) with speedup_vs_torch, or null without python3-torch. "
      "The paper preset runs its architecture and hyperparameters on --paper-envs environments (the rate per "
      "environment step does not depend on the count).");
  t->add_option("--threads", args->threads, "threads")->capture_default_str();
  t->add_option("--layout", args->layout, "layout")->capture_default_str();
  t->add_option("--paper-envs", args->paper_envs, "environments for the paper preset")->capture_default_str()
      ->check(CLI::Range(1, 1000));
  t->add_option("--fast-envs", args->fast_envs, "environments for the fast preset (default: the preset's)")
      ->check(CLI::Range(1, 1000));
  t->add_option("--iterations", args->iterations, "iterations per preset (mean reported)")->capture_default_str()
      ->check(CLI::Range(1, 100));
  t->add_flag("!--no-torch", args->torch, "skip the PyTorch comparison");
  runner = [args, t] { return t->parsed() ? RunBenchTrain(*args) : -1; };
}

}  // namespace goat::cli
