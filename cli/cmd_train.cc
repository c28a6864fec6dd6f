// goat train sp: self-play MAPPO into a run directory (config, metrics.jsonl, checkpoints),
// resumable after a kill.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include "agents/eval.h"
#include "cli/commands.h"
#include "cli/files.h"
#include "game/check.h"
#include "training/bc.h"
#include "training/config.h"
#include "training/human_data.h"
#include "training/self_play.h"

namespace goat::cli {

namespace {

namespace fs = std::filesystem;

struct TrainArgs {
  std::string layout = "cramped_room";
  std::string preset = "fast";
  uint64_t seed = 1;
  std::string out;
  bool resume = false;
  int64_t iterations = 0;  // 0: until the preset's env_steps
  int threads = 0;
  std::string partner;  // bcrl: the frozen partner's checkpoint
};

int RunTrainSp(const TrainArgs& a) {
  if (a.out.empty()) throw InputError("--out: a run directory is required");
  const fs::path run = a.out;
  const fs::path ckpts = run / "checkpoints";
  training::TrainConfig cfg;
  std::string layout = a.layout;
  uint64_t seed = a.seed;
  std::string partner = a.partner;
  if (a.resume) {
    if (!fs::exists(run / "run.json")) throw InputError("--resume: " + run.string() + " has no run.json");
    nlohmann::json r = nlohmann::json::parse(ReadAll((run / "run.json").string()), nullptr, false);
    if (r.is_discarded()) throw InputError((run / "run.json").string() + ": not valid JSON");
    cfg = training::ParseTrainConfig(r["config"].dump(), (run / "run.json").string());
    layout = r["layout"].get<std::string>();
    seed = r["seed"].get<uint64_t>();
    partner = r.value("partner", std::string());
  } else {
    if (fs::exists(run / "run.json"))
      throw InputError(run.string() + " already holds a run; use --resume or another --out");
    cfg = training::LoadTrainConfig(a.preset);
    fs::create_directories(ckpts);
    std::shared_ptr<agents::ActorNetwork> check = partner.empty() ? nullptr : agents::LoadCheckpoint(partner);
    nlohmann::json r = {{"command", partner.empty() ? "train sp" : "train bcrl"}, {"layout", layout}, {"seed", seed},
                        {"preset", a.preset}, {"config", nlohmann::json::parse(training::TrainConfigJson(cfg))}};
    if (!partner.empty()) r["partner"] = fs::absolute(partner).string();
    WriteAtomic(run / "run.json", r.dump(2) + "\n");
  }
  if (a.threads > 0) cfg.threads = a.threads;
  std::shared_ptr<agents::ActorNetwork> partner_net;
  if (!partner.empty()) partner_net = agents::LoadCheckpoint(partner);
  training::SelfPlayTrainer trainer(cfg, layout, seed, partner_net);
  // Resume from the newest complete checkpoint; metrics past it are dropped (they are redone).
  if (a.resume && fs::exists(ckpts / "latest")) {
    std::string name = ReadAll((ckpts / "latest").string());
    while (!name.empty() && (name.back() == '\n' || name.back() == ' ')) name.pop_back();
    trainer.LoadState((ckpts / name).string());
    std::stringstream kept;
    std::istringstream lines(ReadAll((run / "metrics.jsonl").string()));
    std::string line;
    while (std::getline(lines, line)) {
      nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
      if (!j.is_discarded() && j.value("iteration", int64_t{0}) <= trainer.iteration()) kept << line << "\n";
    }
    WriteAtomic(run / "metrics.jsonl", kept.str());
    std::fprintf(stderr, "resuming %s from iteration %lld (%lld env steps)\n", run.c_str(),
                 static_cast<long long>(trainer.iteration()), static_cast<long long>(trainer.env_steps()));
  }
  const int64_t per_iter = static_cast<int64_t>(cfg.envs) * cfg.episode_length;
  const int64_t total_iters = (cfg.env_steps + per_iter - 1) / per_iter;
  const int64_t stop = a.iterations > 0 ? std::min(total_iters, trainer.iteration() + a.iterations) : total_iters;
  std::ofstream metrics(run / "metrics.jsonl", std::ios::app);
  const bool tty = isatty(STDERR_FILENO);
  const auto start = std::chrono::steady_clock::now();
  const int64_t start_iter = trainer.iteration();
  auto save = [&]() {
    char name[32];
    std::snprintf(name, sizeof name, "it_%06lld", static_cast<long long>(trainer.iteration()));
    ReplaceDirectory(ckpts / name, [&](const std::string& tmp) { trainer.SaveState(tmp); });
    WriteAtomic(ckpts / "latest", std::string(name) + "\n");
  };
  while (trainer.iteration() < stop) {
    training::IterationStats s = trainer.Iterate();
    metrics << s.Json() << "\n";
    metrics.flush();
    const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const double sps = static_cast<double>((trainer.iteration() - start_iter) * per_iter) / el;
    const double eta = static_cast<double>((stop - trainer.iteration()) * per_iter) / std::max(sps, 1e-9);
    if (tty || trainer.iteration() % cfg.log_interval == 0 || trainer.iteration() == stop)
      std::fprintf(stderr, "%sit %lld/%lld  steps %lld  %.0f steps/s  ETA %.0f s  return %.1f  entropy %.2f%s",
                   tty ? "\r" : "", static_cast<long long>(trainer.iteration()),
                   static_cast<long long>(stop), static_cast<long long>(trainer.env_steps()), sps, eta,
                   s.sparse_return, s.entropy, tty ? "   " : "\n");
    const bool eval = cfg.eval_episodes > 0 &&
                      (trainer.iteration() % cfg.eval_interval == 0 || trainer.iteration() == total_iters);
    if (trainer.iteration() % cfg.checkpoint_interval == 0 || trainer.iteration() == stop || eval) save();
    if (eval) {
      // Evaluation (algorithms §2.9): the checkpoint with its partner (itself in self-play), both
      // seats, stochastic actions, full episodes; one metrics line of its own.
      char name[32];
      std::snprintf(name, sizeof name, "it_%06lld", static_cast<long long>(trainer.iteration()));
      const std::string ckpt = (ckpts / name).string();
      agents::EvalOptions eo;
      eo.episodes = std::max(1, (cfg.eval_episodes + 1) / 2);
      eo.horizon = cfg.episode_length;
      eo.seed = seed + static_cast<uint64_t>(trainer.iteration());
      eo.threads = cfg.threads;
      agents::EvalResult er = agents::Evaluate(trainer.layout(), ckpt, partner.empty() ? ckpt : partner, eo);
      std::vector<double> all;
      for (const auto& o : er.orders) all.insert(all.end(), o.returns.begin(), o.returns.end());
      const agents::Summary sm = agents::Summarize(all);
      nlohmann::json ej = {{"iteration", trainer.iteration()},
                           {"env_steps", trainer.env_steps()},
                           {"eval_partner", partner.empty() ? "self" : partner},
                           {"eval_episodes", sm.n},
                           {"eval_sparse_return", sm.mean},
                           {"eval_stderr", sm.stderr_}};
      metrics << ej.dump() << "\n";
      metrics.flush();
      std::fprintf(stderr, "%seval at it %lld: return %.1f ± %.1f over %d episodes\n", tty ? "\r" : "",
                   static_cast<long long>(trainer.iteration()), sm.mean, sm.stderr_, sm.n);
    }
  }
  if (tty) std::fprintf(stderr, "\n");
  std::printf("{\"run\":\"%s\",\"iterations\":%lld,\"env_steps\":%lld,\"checkpoint\":\"%s\"}\n", run.c_str(),
              static_cast<long long>(trainer.iteration()), static_cast<long long>(trainer.env_steps()),
              (ckpts / ReadAll((ckpts / "latest").string()).substr(0, 9)).c_str());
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
  const fs::path run = a.out;
  if (fs::exists(run / "run.json")) throw InputError(run.string() + " already holds a run; use another --out");
  std::vector<training::HumanTrial> trials = training::ReadHumanData(a.data, training::ImportOptions{});
  if (a.dynamics != "any" && a.dynamics != "old" && a.dynamics != "new")
    throw InputError("--dynamics must be any, old or new");
  {
    std::vector<training::HumanTrial> keep;
    for (auto& t : trials)
      if ((a.layout.empty() || t.layout == a.layout) &&
          (a.dynamics == "any" || t.old_dynamics == (a.dynamics == "old")))
        keep.push_back(std::move(t));
    trials = std::move(keep);
  }
  if (trials.empty()) throw InputError(a.data + ": no games match --layout / --dynamics");
  for (const auto& t : trials)
    if (t.layout != trials[0].layout || t.old_dynamics != trials[0].old_dynamics)
      throw InputError(a.data + ": games on several layouts or dynamics; pick one with --layout and --dynamics");
  const overcooked::Layout L =
      overcooked::Layout::Load(trials[0].layout, overcooked::LayoutOptions{trials[0].old_dynamics});
  training::BcSamples samples = training::BuildBcSamples(trials, a.options.steps, a.options.drop_idle);
  const training::BcOptions& o = a.options;
  fs::create_directories(run / "checkpoints");
  nlohmann::json r = {{"command", "train bc"}, {"data", a.data},       {"layout", L.name()},
                      {"old_dynamics", trials[0].old_dynamics}, {"trials", trials.size()},
                      {"samples", samples.size()}, {"steps", o.steps}, {"epochs", o.epochs},
                      {"batch", o.batch},         {"lr", o.lr},         {"adam_eps", o.adam_eps},
                      {"val_fraction", o.val_fraction}, {"drop_idle", o.drop_idle}, {"hidden", o.hidden}, {"seed", o.seed}};
  WriteAtomic(run / "run.json", r.dump(2) + "\n");
  std::ofstream metrics(run / "metrics.jsonl", std::ios::trunc);
  training::BcResult res = training::TrainBc(samples, L, trials[0].old_dynamics, o, [&](const training::BcEpoch& e) {
    metrics << e.Json() << "\n";
    metrics.flush();
    if (e.epoch % 10 == 0 || e.epoch == o.epochs)
      std::fprintf(stderr, "epoch %d/%d  train loss %.3f acc %.3f  val loss %.3f acc %.3f\n", e.epoch, o.epochs,
                   e.train_loss, e.train_accuracy, e.val_loss, e.val_accuracy);
  });
  nlohmann::json result = {{"train_samples", res.train_samples},
                           {"val_samples", res.val_samples},
                           {"majority_action", overcooked::kActionNames[res.majority_action]},
                           {"majority_val_accuracy", res.majority_val_accuracy},
                           {"best", nlohmann::json::parse(res.best.Json())},
                           {"last", nlohmann::json::parse(res.last.Json())}};
  auto save = [&](agents::ActorNetwork& actor, const std::string& name) {
    agents::CheckpointConfig c = actor.config();
    agents::ActorNetwork copy([&] {
      c.metrics_json = result.dump();
      c.steps = static_cast<int64_t>(res.train_samples);
      return c;
    }());
    copy.module().LoadState(actor.module().State());
    ReplaceDirectory(run / "checkpoints" / name,
                     [&](const std::string& tmp) { agents::SaveCheckpoint(tmp, copy); });
  };
  save(*res.best_actor, "best");
  save(*res.last_actor, "final");
  result["checkpoint"] = (run / "checkpoints" / "best").string();
  WriteAtomic(run / "result.json", result.dump(2) + "\n");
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
  sp->add_option("--preset", args->preset, "preset name (training/presets: fast, paper) or JSON file")
      ->capture_default_str();
  sp->add_option("--seed", args->seed, "run seed")->capture_default_str();
  sp->add_option("--out", args->out, "run directory, e.g. runs/sp_cramped")->required();
  sp->add_flag("--resume", args->resume, "continue the run in --out from its newest checkpoint");
  sp->add_option("--iterations", args->iterations, "stop after this many more iterations (default: the preset's env_steps)")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
  sp->add_option("--threads", args->threads, "threads (default: the preset's)")->check(CLI::Range(1, 256));
  auto bcrl_args = std::make_shared<TrainArgs>();
  CLI::App* rl = sub->add_subcommand(
      "bcrl", "BC+RL: a cooperator trained with MAPPO against a frozen partner (e.g. a BC checkpoint), "
              "learner seat drawn per episode");
  rl->add_option("--layout", bcrl_args->layout, "layout (bundled name)")->capture_default_str();
  rl->add_option("--partner", bcrl_args->partner, "the frozen partner's checkpoint directory")->required();
  rl->add_option("--preset", bcrl_args->preset, "preset name (fast, paper) or JSON file")->capture_default_str();
  rl->add_option("--seed", bcrl_args->seed, "run seed")->capture_default_str();
  rl->add_option("--out", bcrl_args->out, "run directory, e.g. runs/bcrl_cc")->required();
  rl->add_flag("--resume", bcrl_args->resume, "continue the run in --out from its newest checkpoint");
  rl->add_option("--iterations", bcrl_args->iterations, "stop after this many more iterations")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
  rl->add_option("--threads", bcrl_args->threads, "threads (default: the preset's)")->check(CLI::Range(1, 256));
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
  return [args, bcrl_args, bc, b, rl] {
    if (b->parsed()) return RunTrainBc(*bc);
    return RunTrainSp(rl->parsed() ? *bcrl_args : *args);
  };
}

}  // namespace goat::cli
