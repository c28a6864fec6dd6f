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
#include "cli/train_workers.h"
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
  WorkerArgs w;  // rollouts on DDS workers
};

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
    ChooseShards(cfg, a.w);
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
  CheckShards(cfg, a.w, dir.string());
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
  const Workers workers = StartWorkers(a.w, o.log);
  if (workers.collector) static_cast<training::MappoTrainer&>(*trainer).set_collector(workers.collector.get());
  const training::DriveResult res = training::Drive(run, *trainer, o);
  nlohmann::json out = {{"run", dir.string()}, {"iterations", res.iteration}, {"env_steps", res.env_steps},
                        {"checkpoint", res.checkpoint}};
  if (workers.collector) out["workers"] = workers.Stats();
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
  AddWorkerOptions(sp, args->w);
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
  AddWorkerOptions(rl, bcrl_args->w);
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
