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

#include "cli/commands.h"
#include "game/check.h"
#include "training/config.h"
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
  bool old_dynamics_flag = false;
};

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void WriteAtomic(const fs::path& path, const std::string& text) {
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << text;
    out.flush();
    if (!out) throw InputError("cannot write " + tmp.string());
  }
  fs::rename(tmp, path);
}

int RunTrainSp(const TrainArgs& a) {
  if (a.out.empty()) throw InputError("--out: a run directory is required");
  const fs::path run = a.out;
  const fs::path ckpts = run / "checkpoints";
  training::TrainConfig cfg;
  std::string layout = a.layout;
  uint64_t seed = a.seed;
  if (a.resume) {
    if (!fs::exists(run / "run.json")) throw InputError("--resume: " + run.string() + " has no run.json");
    nlohmann::json r = nlohmann::json::parse(ReadAll((run / "run.json").string()), nullptr, false);
    if (r.is_discarded()) throw InputError((run / "run.json").string() + ": not valid JSON");
    cfg = training::ParseTrainConfig(r["config"].dump(), (run / "run.json").string());
    layout = r["layout"].get<std::string>();
    seed = r["seed"].get<uint64_t>();
  } else {
    if (fs::exists(run / "run.json"))
      throw InputError(run.string() + " already holds a run; use --resume or another --out");
    cfg = training::LoadTrainConfig(a.preset);
    fs::create_directories(ckpts);
    nlohmann::json r = {{"command", "train sp"}, {"layout", layout}, {"seed", seed}, {"preset", a.preset},
                        {"config", nlohmann::json::parse(training::TrainConfigJson(cfg))}};
    WriteAtomic(run / "run.json", r.dump(2) + "\n");
  }
  if (a.threads > 0) cfg.threads = a.threads;
  training::SelfPlayTrainer trainer(cfg, layout, seed);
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
    const fs::path dir = ckpts / name, tmp = ckpts / (std::string(name) + ".tmp");
    fs::remove_all(tmp);
    trainer.SaveState(tmp.string());
    fs::remove_all(dir);
    fs::rename(tmp, dir);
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
    if (trainer.iteration() % cfg.checkpoint_interval == 0 || trainer.iteration() == stop) save();
  }
  if (tty) std::fprintf(stderr, "\n");
  std::printf("{\"run\":\"%s\",\"iterations\":%lld,\"env_steps\":%lld,\"checkpoint\":\"%s\"}\n", run.c_str(),
              static_cast<long long>(trainer.iteration()), static_cast<long long>(trainer.env_steps()),
              (ckpts / ReadAll((ckpts / "latest").string()).substr(0, 9)).c_str());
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
  return [args] { return RunTrainSp(*args); };
}

}  // namespace goat::cli
