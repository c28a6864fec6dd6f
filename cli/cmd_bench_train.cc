// goat bench train: the cooperator's MAPPO iteration (rollout with batched inference + PPO
// update, algorithms §2.1.3) on the paper's layouts, for the paper network and the fast one,
// against the machine's limit (the GEMM peak measured in the same run × the FLOPs per environment
// step of §5.2) and against PyTorch tuned as its users tune it (OpenBLAS OpenMP + jemalloc): the
// shared anchor script for the paper network on Counter Circuit, and tools/bench_train_torch.py
// (the same network work, any size) for every case. The batch-1 action latency of the paper actor
// is measured in the same run.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "cli/bench_common.h"
#include "cli/commands.h"
#include "agents/nn/gemm.h"
#include "cli/files.h"
#include "game/check.h"
#include "training/config.h"
#include "training/partners.h"
#include "training/run.h"
#include "training/trainer.h"
#include "training/self_play.h"

namespace goat::cli {

namespace {

namespace fs = std::filesystem;

struct BenchTrainArgs {
  int threads = 2;
  std::vector<std::string> layouts = {"counter_circuit_o_1order", "diverse_counter_circuit_6x5"};
  std::vector<std::string> networks = {"paper", "fast"};
  int paper_envs = 50;
  int fast_envs = 0;  // 0: the preset's
  int iterations = 1;
  int warmup = 1;
  bool torch = true;
  bool bf16 = true;        // also measure with bfloat16 products where the CPU has them
  std::string anchor_dir;  // the shared torch-anchor folder
  bool real = true;        // also the real case (fast network against a pool, with evaluation)
  int pool = 9;            // its pool: feed-forward members of the fast population preset
  std::string real_preset = "fast";
};

std::string DefaultAnchorDir() {
  return (fs::path(GOAT_SOURCE_DIR) / ".." / "shared" / "tools" / "torch-anchor").lexically_normal().string();
}

// The tuned libraries (OpenBLAS OpenMP build, jemalloc) that the anchor's setup.sh unpacks; empty
// when they cannot be had.
struct TunedLibs {
  std::string blas_dir, jemalloc;
  bool ok() const { return !blas_dir.empty() && !jemalloc.empty(); }
};

TunedLibs FindTunedLibs(const std::string& anchor_dir) {
  TunedLibs t;
  const std::string setup = anchor_dir + "/setup.sh";
  if (!fs::exists(setup)) return t;
  FILE* p = popen(("bash " + setup + " 2>/dev/null").c_str(), "r");
  if (!p) return t;
  std::string out;
  char buf[1024];
  while (fgets(buf, sizeof buf, p)) out += buf;
  if (pclose(p) != 0) return t;
  std::istringstream lines(out);
  std::getline(lines, t.blas_dir);
  std::getline(lines, t.jemalloc);
  if (!fs::exists(t.blas_dir) || !fs::exists(t.jemalloc)) t = TunedLibs{};
  return t;
}

std::string TunedEnv(const TunedLibs& libs) {
  return "LD_LIBRARY_PATH=" + libs.blas_dir + " LD_PRELOAD=" + libs.jemalloc +
         " MALLOC_CONF=dirty_decay_ms:-1,muzzy_decay_ms:-1 OMP_NUM_THREADS=";
}

// tools/bench_train_torch.py for the same network work (cooperator: one learner seat per env).
nlohmann::json TorchSameWork(const training::TrainConfig& c, int threads, int width, int height, const TunedLibs& libs) {
  const std::string script = std::string(GOAT_TOOLS_DIR) + "/bench_train_torch.py";
  char conv[64];
  std::snprintf(conv, sizeof conv, "%d,%d,%d", c.conv_channels[0], c.conv_channels[1], c.conv_channels[2]);
  const std::string cmd = TunedEnv(libs) + std::to_string(threads) + " /usr/bin/python3 " + script + " --threads " +
                          std::to_string(threads) + " --width " + std::to_string(width) + " --height " +
                          std::to_string(height) + " --envs " + std::to_string(c.envs) + " --episode-length " +
                          std::to_string(c.episode_length) + " --conv " + conv + " --hidden " +
                          std::to_string(c.hidden) + " --recurrent " + std::to_string(c.recurrent ? 1 : 0) +
                          " --epochs " + std::to_string(c.ppo_epochs) + " --minibatches " +
                          std::to_string(c.minibatches) + " --chunk " + std::to_string(c.chunk_length) +
                          " --seats 1 --critic-planes 54 2>/dev/null";
  return RunJsonTool(cmd);
}

// The shared anchor (paper network as GAMMA builds it, Counter Circuit, 200 envs).
nlohmann::json Anchor(const std::string& dir, int threads, const TunedLibs& libs) {
  const std::string script = dir + "/torch_mappo.py";
  if (!fs::exists(script)) return nullptr;
  const std::string cmd = "/usr/bin/python3 " + script + " --arch gamma --threads " + std::to_string(threads) +
                          " --seconds 2 --blas-dir " + libs.blas_dir + " --jemalloc " + libs.jemalloc + " 2>/dev/null";
  nlohmann::json j = RunJsonTool(cmd);
  if (!j.is_object() || !j.contains("mappo_env_steps_per_s")) return nullptr;
  return {{"mappo_env_steps_per_s", j["mappo_env_steps_per_s"]},
          {"train_samples_per_s", j.value("train_samples_per_s", 0.0)},
          {"act_latency_us_batch1", j.value("act_latency_us_batch1", nlohmann::json())},
          {"blas", j.value("blas_backend", "")},
          {"allocator", j.value("allocator", "")},
          {"other_processes_cpu_cores_avg", j.value("other_processes_cpu_cores_avg", 0.0)}};
}

nlohmann::json Measure(const std::string& layout, const std::string& net, const BenchTrainArgs& a, double peak,
                       const TunedLibs& libs, const std::string& matmul) {
  training::TrainConfig c = training::LoadTrainConfig(net);
  c.matmul = matmul;
  const int envs = net == "paper" ? a.paper_envs : a.fast_envs;
  if (envs > 0) c.envs = envs;
  c.threads = a.threads;
  c.eval_episodes = 0;
  // The cooperator's iteration: one learner seat per environment, a partner in the other (a
  // scripted random agent, so the figures are the learner's work), critic with policy-id planes.
  training::PoolOptions po;
  po.algorithm = "bench";
  po.id_planes = true;
  training::PoolTrainer trainer(c, layout, 1, {std::make_shared<training::ScriptedPartner>("random")}, po);
  // One untimed iteration first: it touches every buffer's pages (about 1 GB for the paper
  // cooperator at 200 environments), which later iterations reuse.
  for (int i = 0; i < a.warmup; ++i) trainer.Iterate();
  double rollout = 0, inference = 0, update = 0;
  for (int i = 0; i < a.iterations; ++i) {
    const training::IterationStats s = trainer.Iterate();
    rollout += s.rollout_s;
    inference += s.inference_s;
    update += s.update_s;
  }
  const double n = a.iterations;
  const double steps = static_cast<double>(c.envs) * c.episode_length;
  const int64_t macs = agents::ForwardMacs(trainer.actor().recurrent()->config()) +
                       agents::ForwardMacs(trainer.critic().config());
  const double flops_per_step = 2.0 * static_cast<double>(macs) * (1 + 3 * c.ppo_epochs);
  const double network_rate = steps * n / (inference + update);
  const double achieved = flops_per_step * network_rate / 1e9;
  nlohmann::json j = {{"envs", c.envs},
                      {"episode_length", c.episode_length},
                      {"conv", c.conv_channels},
                      {"recurrent", c.recurrent},
                      {"ppo_epochs", c.ppo_epochs},
                      {"minibatches", c.minibatches},
                      {"iterations", a.iterations},
                      {"warmup_iterations", a.warmup},
                      {"mflop_per_env_step", flops_per_step / 1e6},
                      {"env_steps_per_s", steps * n / (rollout + update)},
                      {"network_env_steps_per_s", network_rate},
                      {"achieved_gflops", achieved},
                      {"limit_env_steps_per_s", peak * 1e9 / flops_per_step},
                      {"fraction_of_limit", achieved / peak},
                      {"rollout_s", rollout / n},
                      {"inference_s", inference / n},
                      {"env_s", (rollout - inference) / n},
                      {"update_s", update / n}};
  if (matmul == "fp32" && a.torch && libs.ok()) {
    const overcooked::Layout& L = trainer.layout();
    nlohmann::json t = TorchSameWork(c, a.threads, L.width(), L.height(), libs);
    j["torch_same_work"] = t;
    if (t.is_object()) j["ratio_to_torch_same_work"] = network_rate / t["env_steps_per_s"].get<double>();
  }
  return j;
}

// The real case (issue 25): the fast cooperator as the pipeline runs it — against `pool` network
// partners drawn per environment (feed-forward members of the fast population preset, as FCP's
// pool), solo episodes as the preset has them, and the preset's evaluation (every eval_interval
// iterations, eval_episodes with each of two network partners and greedy), timed over one
// evaluation period. Its env_steps_per_s counts training steps only, over all of the time.
nlohmann::json MeasureReal(const std::string& layout, const BenchTrainArgs& a) {
  training::TrainConfig c = training::LoadTrainConfig(a.real_preset);
  c.threads = a.threads;
  const training::TrainConfig pop = training::LoadTrainConfig("fast_sp");
  const overcooked::Layout L = overcooked::Layout::Load(layout, overcooked::LayoutOptions{c.old_dynamics});
  std::vector<std::shared_ptr<training::PartnerPolicy>> members;
  std::vector<training::EvalPartner> eval;
  Rng rng(7);
  for (int k = 0; k < a.pool + 2; ++k) {
    auto actor = std::make_shared<agents::ActorNetwork>(training::LearnerConfig(pop, L, "sp", 100 + k));
    actor->Init(rng);
    auto p = std::make_shared<training::NetworkPartner>(actor, "member" + std::to_string(k));
    if (k < a.pool) members.push_back(p);
    else eval.push_back({p->name(), p});
  }
  eval.push_back({"greedy", std::make_shared<training::ScriptedPartner>("greedy")});
  training::PoolOptions po;
  po.algorithm = "fcp";
  po.id_planes = c.policy_id_planes;
  training::PoolTrainer trainer(c, layout, 1, members, po);
  trainer.Iterate();  // warm-up
  ThreadPool eval_pool(std::max(1, c.threads));
  double rollout = 0, inference = 0, update = 0;
  int64_t steps = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < c.eval_interval; ++i) {
    const training::IterationStats s = trainer.Iterate();
    rollout += s.rollout_s;
    inference += s.inference_s;
    update += s.update_s;
    steps += c.StepsPerIteration();
  }
  const auto t1 = std::chrono::steady_clock::now();
  if (c.eval_episodes > 0) training::EvaluateTrainer(trainer, eval, &eval_pool);
  const auto t2 = std::chrono::steady_clock::now();
  const double train_s = std::chrono::duration<double>(t1 - t0).count();
  const double eval_s = std::chrono::duration<double>(t2 - t1).count();
  return {{"pool", a.pool},
          {"envs", c.envs},
          {"solo_envs", c.solo_envs},
          {"eval_interval", c.eval_interval},
          {"eval_episodes", c.eval_episodes},
          {"eval_partners", eval.size()},
          {"iterations", c.eval_interval},
          {"env_steps_per_s", static_cast<double>(steps) / (train_s + eval_s)},
          {"env_steps_per_s_without_eval", static_cast<double>(steps) / train_s},
          {"per_iteration_s",
           {{"rollout", rollout / c.eval_interval},
            {"inference", inference / c.eval_interval},
            {"env", (rollout - inference) / c.eval_interval},
            {"update", update / c.eval_interval},
            {"other", (train_s - rollout - update) / c.eval_interval},
            {"evaluation_amortised", eval_s / c.eval_interval}}},
          {"eval_s", eval_s}};
}

int RunBenchTrain(const BenchTrainArgs& a) {
  if (a.threads < 1 || a.threads > 64) throw InputError("--threads must be 1..64");
  for (const std::string& n : a.networks)
    if (n != "paper" && n != "fast") throw InputError("--networks: paper or fast, not " + n);
  ThreadPool pool(a.threads);
  const double peak = GemmPeakGflops(pool, 1.0);
  const TunedLibs libs = a.torch ? FindTunedLibs(a.anchor_dir) : TunedLibs{};
  nlohmann::json out = {{"threads", a.threads},
                        {"gemm_peak_gflops", peak},
                        {"gemm_kernel", nn::GemmKernel()},
                        {"bf16_supported", nn::Bf16Supported()}};
  // The server's path in the same run: the paper actor at batch 1 (Counter Circuit).
  {
    const overcooked::Layout L = overcooked::Layout::Load("counter_circuit_o_1order");
    agents::RecurrentNet actor(agents::NetConfig{L.width(), L.height(), 26, 64, 6, true, 0.01f});
    Rng rng(1);
    actor.Init(rng);
    const Latency lat = Batch1Latency(L, actor, rng);
    out["act_latency_us_batch1"] = {{"mean", lat.mean_us}, {"p99", lat.p99_us}};
  }
  nlohmann::json anchor = nullptr;
  if (a.torch && libs.ok()) anchor = Anchor(a.anchor_dir, a.threads, libs);
  out["torch_anchor"] = anchor;
  if (a.torch && !libs.ok())
    out["torch_note"] = "no tuned PyTorch: needs /usr/bin/python3 with torch and " + a.anchor_dir + "/setup.sh";
  for (const std::string& layout : a.layouts) {
    nlohmann::json per = nlohmann::json::object();
    for (const std::string& net : a.networks) {
      per[net] = Measure(layout, net, a, peak, libs, "fp32");
      if (a.bf16 && nn::Bf16Supported()) {
        nlohmann::json b = Measure(layout, net, a, peak, libs, "bf16");
        b["speedup_over_fp32"] =
            b["network_env_steps_per_s"].get<double>() / per[net]["network_env_steps_per_s"].get<double>();
        per[net]["bf16"] = b;
      }
      const bool anchored = net == "paper" && layout == "counter_circuit_o_1order" && anchor.is_object();
      for (nlohmann::json* m : {&per[net], per[net].contains("bf16") ? &per[net]["bf16"] : nullptr})
        if (anchored && m)
          (*m)["ratio_to_anchor"] =
              (*m)["network_env_steps_per_s"].get<double>() / anchor["mappo_env_steps_per_s"].get<double>();
    }
    if (a.real) {
      per["real"] = MeasureReal(layout, a);
      if (per.contains("fast"))
        per["real"]["ratio_to_fast_iteration"] =
            per["real"]["env_steps_per_s"].get<double>() / per["fast"]["env_steps_per_s"].get<double>();
    }
    out[layout] = per;
  }
  std::printf("%s\n", out.dump().c_str());
  return 0;
}

}  // namespace

void RegisterBenchTrain(CLI::App& bench, std::function<int()>& runner) {
  auto args = std::make_shared<BenchTrainArgs>();
  CLI::App* t = bench.add_subcommand("train", "The cooperator's MAPPO iteration against the machine's limit and PyTorch");
  t->footer(
      "Keys: threads, gemm_kernel, gemm_peak_gflops (256^3 products, one per thread at once), act_latency_us_batch1 "
      "{mean, p99} (paper actor, Counter Circuit, encode + step + sample), torch_anchor (the shared tuned anchor's "
      "mappo_env_steps_per_s: paper network as GAMMA builds it, Counter Circuit, 200 envs; null without PyTorch), "
      "and per layout and network (paper, fast): mflop_per_env_step (actor + critic forward x (1 + 3 epochs)), "
      "env_steps_per_s (whole iteration: environment, encoding, inference, update), network_env_steps_per_s "
      "(inference + update only, as PyTorch is measured), achieved_gflops, limit_env_steps_per_s and "
      "fraction_of_limit (against gemm_peak_gflops), rollout_s, inference_s, env_s, update_s, torch_same_work "
      "(tools/bench_train_torch.py with OpenBLAS-OpenMP + jemalloc, same sizes) and ratio_to_torch_same_work, and "
      "for the paper network on Counter Circuit ratio_to_anchor. One learner seat per environment (a scripted "
      "random partner in the other), critic with policy-id planes. Where the CPU has AVX512_BF16, each network "
      "is measured again with \"matmul\": \"bf16\" (the same keys under \"bf16\", with speedup_over_fp32; its "
      "fraction_of_limit is still against the fp32 GEMM peak, so it can pass 1). \"real\" per layout: the fast "
      "cooperator as the pipeline runs it (a pool of --pool feed-forward network partners drawn per environment, the "
      "preset's solo episodes and its evaluation amortised over one evaluation period): env_steps_per_s over all "
      "of the time, per_iteration_s {rollout, inference, env, update, other, evaluation_amortised}, and "
      "ratio_to_fast_iteration (against the fast case's env_steps_per_s above).");
  t->add_option("--threads", args->threads, "threads")->capture_default_str();
  t->add_option("--layouts", args->layouts, "layouts")->capture_default_str()->delimiter(',');
  t->add_option("--networks", args->networks, "paper and/or fast")->capture_default_str()->delimiter(',');
  t->add_option("--paper-envs", args->paper_envs, "environments for the paper network")->capture_default_str()
      ->check(CLI::Range(1, 1000));
  t->add_option("--fast-envs", args->fast_envs, "environments for the fast network (default: the preset's)")
      ->check(CLI::Range(1, 1000));
  t->add_option("--iterations", args->iterations, "iterations per case (mean reported)")->capture_default_str()
      ->check(CLI::Range(1, 100));
  args->anchor_dir = DefaultAnchorDir();
  t->add_option("--warmup", args->warmup, "untimed iterations before the timed ones")->capture_default_str()
      ->check(CLI::Range(0, 100));
  t->add_option("--torch-anchor", args->anchor_dir, "folder of the tuned PyTorch anchor (torch_mappo.py, setup.sh)")
      ->capture_default_str();
  t->add_flag("!--no-torch", args->torch, "skip the PyTorch comparisons");
  t->add_flag("!--no-bf16", args->bf16, "skip the bfloat16 measurements");
  t->add_flag("!--no-real", args->real, "skip the real case (fast cooperator against a network pool, with evaluation)");
  t->add_option("--pool", args->pool, "the real case's pool size")->capture_default_str()->check(CLI::Range(1, 64));
  t->add_option("--real-preset", args->real_preset, "the real case's cooperator preset (name or JSON file)")
      ->capture_default_str();
  runner = [args, t] { return t->parsed() ? RunBenchTrain(*args) : -1; };
}

}  // namespace goat::cli
