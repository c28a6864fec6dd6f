// goat train sp: self-play MAPPO into a run directory (config, metrics.jsonl, checkpoints),
// resumable after a kill.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include "agents/eval.h"
#include "cli/commands.h"
#include "cli/dds_rollouts.h"
#include "cli/files.h"
#include "game/check.h"
#include "training/bc.h"
#include "training/config.h"
#include "training/human_data.h"
#include "training/run.h"
#include "training/self_play.h"

namespace goat::cli {

namespace {

namespace fs = std::filesystem;

struct TrainArgs {
  std::string layout = "cramped_room";
  std::string preset;  // default: fast_sp (sp), fast (bcrl)
  uint64_t seed = 1;
  std::string out;
  bool resume = false;
  int64_t iterations = 0;  // 0: until the preset's env_steps
  int threads = 0;
  std::string matmul;   // empty: the preset's
  std::string partner;  // bcrl: the frozen partner's checkpoint
  // Rollouts on DDS workers.
  std::string workers;  // "", "dds" or "dds:N"
  int dds_domain = 0;
  std::string dds_config;
  int rollout_shards = -1;  // -1: the preset's (with --workers and none: N, or the next divisor of envs)
  int workers_wait = 60;
};

// "dds" → 1, "dds:N" → N; "" → 0.
int ParseWorkers(const std::string& w) {
  if (w.empty()) return 0;
  if (w == "dds") return 1;
  if (w.rfind("dds:", 0) == 0) {
    const std::string n = w.substr(4);
    if (!n.empty() && n.size() <= 4 && std::all_of(n.begin(), n.end(), ::isdigit) && std::stoi(n) >= 1)
      return std::stoi(n);
  }
  throw InputError("--workers " + w + ": expected dds or dds:N (N ≥ 1 workers)");
}

// The sharding of a new run: --rollout-shards, else with workers N (or the next divisor of envs).
void ChooseShards(training::TrainConfig& cfg, int requested, int workers) {
  if (requested >= 0) cfg.rollout_shards = requested;
  if (workers > 0 && cfg.rollout_shards == 0) {
    int k = workers;
    while (cfg.envs % k != 0) ++k;
    cfg.rollout_shards = k;
  }
  if (cfg.rollout_shards > 0 && cfg.envs % cfg.rollout_shards != 0)
    throw InputError("--rollout-shards " + std::to_string(cfg.rollout_shards) + " must divide envs (" +
                     std::to_string(cfg.envs) + ")");
}

int RunTrainSp(const TrainArgs& a) {
  if (a.out.empty()) throw InputError("--out: a run directory is required");
  const fs::path dir = a.out;
  const bool bcrl = !a.partner.empty() || (a.resume && fs::exists(dir / "run.json") &&
                                           nlohmann::json::parse(ReadAll((dir / "run.json").string()), nullptr, false)
                                                   .value("partner", std::string()) != "");
  training::RunDirectory run = [&] {
    if (a.resume) return training::RunDirectory::Open(dir);
    const std::string preset = !a.preset.empty() ? a.preset : bcrl ? "fast" : "fast_sp";
    training::TrainConfig cfg = training::LoadTrainConfig(preset);
    if (!a.matmul.empty()) cfg.matmul = a.matmul;
    ChooseShards(cfg, a.rollout_shards, ParseWorkers(a.workers));
    if (!a.partner.empty()) agents::LoadCheckpoint(a.partner);  // a bad partner fails before the run exists
    nlohmann::json r = {{"command", bcrl ? "train bcrl" : "train sp"}, {"layout", a.layout}, {"seed", a.seed},
                        {"preset", preset}, {"config", nlohmann::json::parse(training::TrainConfigJson(cfg))}};
    if (bcrl) r["partner"] = fs::absolute(a.partner).string();
    return training::RunDirectory::Create(dir, r);
  }();
  training::TrainConfig cfg = run.config();
  if (a.threads > 0) cfg.threads = a.threads;
  if (!a.matmul.empty() && a.matmul != cfg.matmul)
    throw InputError("--matmul " + a.matmul + ": the run in " + dir.string() + " trains with \"" + cfg.matmul +
                     "\" (part of its config; start a new run to change it)");
  if (a.resume && a.rollout_shards >= 0 && a.rollout_shards != cfg.rollout_shards)
    throw InputError("--rollout-shards " + std::to_string(a.rollout_shards) + ": the run in " + dir.string() +
                     " rolls out in " + std::to_string(cfg.rollout_shards) +
                     " shards (part of its config; start a new run to change it)");
  const int workers = ParseWorkers(a.workers);
  if (workers > 0 && cfg.rollout_shards == 0)
    throw InputError("--workers: the run in " + dir.string() +
                     " rolls out unsharded; start a new run (its shards are then part of its config)");
  if (workers > 0 && cfg.matmul != "fp32")
    throw InputError("--workers: rollouts on workers are fp32; the run trains with matmul \"" + cfg.matmul + "\"");
  const std::string layout = run.info()["layout"].get<std::string>();
  const uint64_t seed = run.info()["seed"].get<uint64_t>();
  std::unique_ptr<training::Trainer> trainer;
  training::DriveOptions o;
  o.iterations = a.iterations;
  o.resume = a.resume;
  o.tty = isatty(STDERR_FILENO);
  o.log = [](const std::string& line) { std::fputs(line.c_str(), stderr); };
  if (bcrl) {
    const std::string partner = run.info()["partner"].get<std::string>();
    auto partner_policy =
        std::make_shared<training::NetworkPartner>(std::shared_ptr<agents::ActorNetwork>(agents::LoadCheckpoint(partner)),
                                                   "partner");
    training::PoolOptions po;
    po.algorithm = "bcrl";
    po.id_planes = cfg.policy_id_planes;
    trainer = std::make_unique<training::PoolTrainer>(cfg, layout, seed,
                                                      std::vector<std::shared_ptr<training::PartnerPolicy>>{partner_policy}, po);
    o.eval_partners = {{"partner", partner_policy}};
  } else {
    trainer = std::make_unique<training::SelfPlayTrainer>(cfg, layout, seed);
    o.eval_partners = {{"self", nullptr}};
  }
  std::unique_ptr<dds::Domain> domain;
  std::unique_ptr<DdsCollector> collector;
  if (workers > 0) {
    domain = std::make_unique<dds::Domain>(a.dds_domain, ReadDdsConfig(a.dds_config));
    DdsCollectorOptions co;
    co.workers = workers;
    co.wait_s = a.workers_wait;
    co.log = o.log;
    collector = std::make_unique<DdsCollector>(*domain, co);
    static_cast<training::MappoTrainer&>(*trainer).set_collector(collector.get());
  }
  const training::DriveResult res = training::Drive(run, *trainer, o);
  nlohmann::json out = {{"run", dir.string()}, {"iterations", res.iteration}, {"env_steps", res.env_steps},
                        {"checkpoint", res.checkpoint}};
  if (collector) {
    const DdsCollectorStats& cs = collector->stats();
    nlohmann::json by = nlohmann::json::object();
    for (const auto& [w, n] : cs.shards_by_worker) by[w] = n;
    out["workers"] = {{"orders", cs.orders}, {"reissued", cs.reissued}, {"results", cs.results},
                      {"received_mb", cs.wire_mb}, {"shards_by_worker", by}};
  }
  std::printf("%s\n", out.dump().c_str());
  return 0;
}


struct BcArgs {
  std::string data;
  std::string out;
  std::string layout;
  std::string dynamics = "any";
  training::BcOptions options;
};

int RunTrainBc(const BcArgs& a) {
  const nlohmann::json result = training::TrainBcRun(a.out, a.data, a.layout, a.dynamics, a.options,
                                                     [](const std::string& s) { std::fputs(s.c_str(), stderr); });
  std::printf("%s\n", result.dump().c_str());
  return 0;
}

void AddWorkerOptions(CLI::App* c, TrainArgs& a) {
  c->add_option("--workers", a.workers,
                "collect rollouts on Cyclone DDS workers (`goat worker --rollouts`): dds, or dds:N to wait for N");
  c->add_option("--dds-domain", a.dds_domain, "DDS domain id of the workers")->capture_default_str()->check(CLI::Range(0, 230));
  c->add_option("--dds-config", a.dds_config, "Cyclone DDS XML (default: loopback only, no multicast)");
  c->add_option("--workers-wait", a.workers_wait, "seconds to wait for workers (and with none up, before failing)")
      ->capture_default_str()->check(CLI::Range(1, 86400));
  c->add_option("--rollout-shards", a.rollout_shards,
                "a new run's rollout shards K (each its own random stream; the same K gives the same numbers in-process "
                "or on workers; default: the preset's, or the worker count)")
      ->check(CLI::Range(0, 100000));
}

}  // namespace

Runner RegisterTrain(CLI::App& app) {
  auto args = std::make_shared<TrainArgs>();
  CLI::App* sub = app.add_subcommand("train", "Train agents offline (MAPPO)");
  sub->require_subcommand(1);
  CLI::App* sp = sub->add_subcommand(
      "sp", "Self-play: one policy in both seats; writes run.json, metrics.jsonl and checkpoints/ under --out");
  sp->add_option("--layout", args->layout, "layout (bundled name)")->capture_default_str();
  sp->add_option("--preset", args->preset,
                 "preset name (training/presets: fast_sp, paper_sp, smoke_sp, fast_selfplay, ...) or JSON file; "
                 "default fast_sp");
  sp->add_option("--seed", args->seed, "run seed")->capture_default_str();
  sp->add_option("--out", args->out, "run directory, e.g. runs/sp_cramped")->required();
  sp->add_flag("--resume", args->resume, "continue the run in --out from its newest checkpoint");
  sp->add_option("--iterations", args->iterations, "stop after this many more iterations (default: the preset's env_steps)")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
  sp->add_option("--threads", args->threads, "threads (default: the preset's)")->check(CLI::Range(1, 256));
  sp->add_option("--matmul", args->matmul,
                 "convolution products: fp32, or bf16 (bfloat16 operands, fp32 sums; AVX512_BF16 CPUs; default: the preset's)")
      ->check(CLI::IsMember({"fp32", "bf16"}));
  AddWorkerOptions(sp, *args);
  auto bcrl_args = std::make_shared<TrainArgs>();
  CLI::App* rl = sub->add_subcommand(
      "bcrl", "BC+RL: a cooperator trained with MAPPO against a frozen partner (e.g. a BC checkpoint), "
              "learner seat drawn per episode");
  rl->add_option("--layout", bcrl_args->layout, "layout (bundled name)")->capture_default_str();
  rl->add_option("--partner", bcrl_args->partner, "the frozen partner's checkpoint directory")->required();
  rl->add_option("--preset", bcrl_args->preset, "preset name (fast, paper, smoke, ...) or JSON file; default fast");
  rl->add_option("--seed", bcrl_args->seed, "run seed")->capture_default_str();
  rl->add_option("--out", bcrl_args->out, "run directory, e.g. runs/bcrl_cc")->required();
  rl->add_flag("--resume", bcrl_args->resume, "continue the run in --out from its newest checkpoint");
  rl->add_option("--iterations", bcrl_args->iterations, "stop after this many more iterations")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
  rl->add_option("--threads", bcrl_args->threads, "threads (default: the preset's)")->check(CLI::Range(1, 256));
  rl->add_option("--matmul", bcrl_args->matmul,
                 "convolution products: fp32, or bf16 (bfloat16 operands, fp32 sums; AVX512_BF16 CPUs; default: the preset's)")
      ->check(CLI::IsMember({"fp32", "bf16"}));
  AddWorkerOptions(rl, *bcrl_args);
  auto bc = std::make_shared<BcArgs>();
  CLI::App* b = sub->add_subcommand(
      "bc", "Behaviour cloning on human games: MLP on the 96 features, best validation accuracy kept");
  b->add_option("--data", bc->data, "dataset from `goat import-human-data` (or a data/human .jsonl)")
      ->required()->check(CLI::ExistingFile);
  b->add_option("--out", bc->out, "run directory, e.g. runs/bc_cc")->required();
  b->add_option("--layout", bc->layout, "use only the games on this layout");
  b->add_option("--dynamics", bc->dynamics, "use only the games with these dynamics: any, old, new")
      ->capture_default_str();
  b->add_option("--steps", bc->options.steps, "steps of each game: all, first-half (bc_train), second-half (bc_test)")
      ->capture_default_str();
  b->add_option("--epochs", bc->options.epochs, "epochs")->capture_default_str()->check(CLI::Range(1, 100000));
  b->add_option("--batch", bc->options.batch, "minibatch size")->capture_default_str()->check(CLI::Range(1, 1 << 20));
  b->add_option("--lr", bc->options.lr, "Adam learning rate")->capture_default_str()->check(CLI::PositiveNumber);
  b->add_option("--val-fraction", bc->options.val_fraction, "validation share of the samples")
      ->capture_default_str()->check(CLI::Range(0.01, 0.9));
  b->add_flag("--drop-idle", bc->options.drop_idle, "leave out steps where both players stay");
  b->add_option("--seed", bc->options.seed, "split, shuffle and initialisation seed")->capture_default_str();
  auto pop_runner = std::make_shared<Runner>();
  RegisterTrainPop(*sub, *pop_runner);
  auto coop_runner = std::make_shared<Runner>();
  RegisterTrainCoop(*sub, *coop_runner);
  auto latent_runner = std::make_shared<Runner>();
  RegisterTrainLatent(*sub, *latent_runner);
  return [args, bcrl_args, bc, b, rl, pop_runner, coop_runner, latent_runner] {
    if (const int rc = (*pop_runner)(); rc >= 0) return rc;
    if (const int rc = (*coop_runner)(); rc >= 0) return rc;
    if (const int rc = (*latent_runner)(); rc >= 0) return rc;
    if (b->parsed()) return RunTrainBc(*bc);
    return RunTrainSp(rl->parsed() ? *bcrl_args : *args);
  };
}

}  // namespace goat::cli
