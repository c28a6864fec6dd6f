#include "training/run.h"

#include <chrono>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "game/check.h"
#include "agents/eval.h"
#include "game/files.h"
#include "training/evaluation.h"

namespace goat::training {

namespace fs = std::filesystem;

RunDirectory RunDirectory::Create(const fs::path& dir, const nlohmann::json& info) {
  if (fs::exists(dir / "run.json")) throw InputError(dir.string() + " already holds a run; use --resume or another --out");
  if (!info.contains("config")) throw InputError("run.json needs the config");
  fs::create_directories(dir / "checkpoints");
  WriteAtomic(dir / "run.json", info.dump(2) + "\n");
  RunDirectory r;
  r.dir_ = dir;
  r.info_ = info;
  return r;
}

RunDirectory RunDirectory::Open(const fs::path& dir) {
  if (!fs::exists(dir / "run.json")) throw InputError(dir.string() + " has no run.json");
  nlohmann::json info = nlohmann::json::parse(ReadAll((dir / "run.json").string()), nullptr, false);
  if (info.is_discarded() || !info.is_object() || !info.contains("config"))
    throw InputError((dir / "run.json").string() + ": not a run description");
  fs::create_directories(dir / "checkpoints");
  RunDirectory r;
  r.dir_ = dir;
  r.info_ = info;
  return r;
}

TrainConfig RunDirectory::config() const {
  return ParseTrainConfig(info_["config"].dump(), (dir_ / "run.json").string());
}

std::string RunDirectory::Latest() const {
  std::string name = ReadAll((checkpoints() / "latest").string());
  while (!name.empty() && (name.back() == '\n' || name.back() == ' ')) name.pop_back();
  if (name.empty() || !fs::exists(checkpoints() / name)) return "";
  return (checkpoints() / name).string();
}

nlohmann::json EvaluateTrainer(Trainer& trainer, const std::vector<EvalPartner>& partners, ThreadPool* pool) {
  const TrainConfig& cfg = trainer.config();
  NetworkPartner self(CopyActor(trainer.policy()), "self");
  std::vector<PartnerPolicy*> list;
  for (const EvalPartner& p : partners) list.push_back(p.policy ? p.policy.get() : &self);
  const int per_seat = std::max(1, (cfg.eval_episodes + 1) / 2);
  const std::vector<PartnerEval> ev = EvaluateWith(trainer.layout(), self, list, per_seat, cfg.episode_length,
                                                   trainer.seed() + static_cast<uint64_t>(trainer.iteration()), pool);
  nlohmann::json by = nlohmann::json::object();
  std::vector<double> all;
  for (size_t j = 0; j < ev.size(); ++j) {
    auto seat_mean = [](const SeatEval& s) { return agents::Summarize(s.returns).mean; };
    by[partners[j].name] = {{"mean", ev[j].mean}, {"stderr", ev[j].stderr_},
                            {"seat0", seat_mean(ev[j].seat[0])}, {"seat1", seat_mean(ev[j].seat[1])},
                            {"episodes", 2 * per_seat},
                            {"agent_deliveries", ev[j].agent_deliveries},
                            {"partner_deliveries", ev[j].partner_deliveries}};
    for (const SeatEval& s : ev[j].seat) all.insert(all.end(), s.returns.begin(), s.returns.end());
  }
  const agents::Summary sm = agents::Summarize(all);
  return {{"iteration", trainer.iteration()}, {"env_steps", trainer.env_steps()}, {"eval_episodes", sm.n},
          {"eval_sparse_return", sm.mean},    {"eval_stderr", sm.stderr_},        {"eval", by}};
}

DriveResult Drive(RunDirectory& run, Trainer& trainer, const DriveOptions& o) {
  const fs::path ckpts = run.checkpoints();
  const fs::path metrics_path = run.dir() / "metrics.jsonl";
  auto log = [&](const std::string& line) {
    if (o.log) o.log(line);
  };
  char buf[512];
  const TrainConfig& cfg = trainer.config();
  const int64_t per_iter = cfg.StepsPerIteration();
  const int64_t total_iters = (cfg.env_steps + per_iter - 1) / per_iter;
  if (o.resume) {
    // From the newest complete checkpoint, or from the start when none was written; either way
    // the metrics of iterations past it are dropped (they are redone).
    const std::string latest = run.Latest();
    // A finished run whose optimiser state a stage's manifest already removed (a job killed
    // between the manifest and the stage's marker): nothing is left to train, so it is done.
    if (!latest.empty() && !fs::exists(fs::path(latest) / "trainer.safetensors") &&
        !fs::exists(fs::path(latest) / "member_0" / "trainer.safetensors")) {
      const nlohmann::json tj = nlohmann::json::parse(ReadAll(latest + "/trainer.json"), nullptr, false);
      const int64_t it = tj.is_object() ? tj.value("iteration", int64_t{-1}) : -1;
      if (it < total_iters || o.iterations > 0)
        throw InputError(run.dir().string() + ": the optimiser state of " + latest +
                         " was removed, so the run cannot train on from it");
      DriveResult done;
      done.iteration = it;
      done.env_steps = tj.value("env_steps", int64_t{0});
      done.checkpoint = latest;
      return done;
    }
    if (!latest.empty()) trainer.LoadState(latest);
    {
      std::stringstream kept;
      std::istringstream lines(ReadAll(metrics_path.string()));
      std::string line;
      while (std::getline(lines, line)) {
        nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
        if (!j.is_discarded() && j.value("iteration", int64_t{0}) <= trainer.iteration()) kept << line << "\n";
      }
      if (std::filesystem::exists(metrics_path)) WriteAtomic(metrics_path, kept.str());
      std::snprintf(buf, sizeof buf, "resuming %s from iteration %lld (%lld env steps)\n", run.dir().c_str(),
                    static_cast<long long>(trainer.iteration()), static_cast<long long>(trainer.env_steps()));
      log(buf);
    }
  }
  const int64_t stop = o.iterations > 0 ? std::min(total_iters, trainer.iteration() + o.iterations) : total_iters;
  std::ofstream metrics(metrics_path, std::ios::app);
  ThreadPool eval_pool(std::max(1, cfg.threads));
  const auto start = std::chrono::steady_clock::now();
  const int64_t start_iter = trainer.iteration();
  DriveResult res;
  int64_t saved_at = -1;
  auto save = [&]() {
    char name[32];
    std::snprintf(name, sizeof name, "it_%06lld", static_cast<long long>(trainer.iteration()));
    ReplaceDirectory(ckpts / name, [&](const std::string& tmp) { trainer.SaveState(tmp); });
    WriteAtomic(ckpts / "latest", std::string(name) + "\n");
    res.checkpoint = (ckpts / name).string();
    saved_at = trainer.iteration();
    for (const auto& e : fs::directory_iterator(ckpts)) {
      if (!e.is_directory() || e.path().filename() == name || e.path().filename().string().rfind("it_", 0) != 0)
        continue;
      // A checkpoint written only to resume a stopped job goes once a newer one exists, so a
      // stopped and resumed run keeps the same checkpoints as an uninterrupted one.
      if (o.keep == DriveOptions::Keep::kLatest || fs::exists(e.path() / kResumeOnly)) {
        fs::remove_all(e.path());
        continue;
      }
      std::vector<fs::path> drop;
      for (const auto& f : fs::recursive_directory_iterator(e.path())) {
        const std::string n = f.path().filename().string();
        if (f.is_regular_file() && n != "model.safetensors" && n != "config.json" && n != "trainer.json")
          drop.push_back(f.path());
      }
      for (const fs::path& f : drop) fs::remove(f);
    }
  };
  while (trainer.iteration() < stop) {
    IterationStats s = trainer.Iterate();
    metrics << s.Json() << "\n";
    metrics.flush();
    const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const double sps = static_cast<double>((trainer.iteration() - start_iter) * per_iter) / std::max(el, 1e-9);
    const double eta = static_cast<double>((stop - trainer.iteration()) * per_iter) / std::max(sps, 1e-9);
    if (o.tty || trainer.iteration() % cfg.log_interval == 0 || trainer.iteration() == stop) {
      // Soups by the learner's seats beside its partners' (pool / VAE methods).
      char who[96] = "";
      if (s.extra.contains("partner_deliveries"))
        std::snprintf(who, sizeof who, "  soups own %.2f partner %.2f", s.extra["own_deliveries"].get<double>(),
                      s.extra["partner_deliveries"].get<double>());
      std::snprintf(buf, sizeof buf, "%sit %lld/%lld  steps %lld  %.0f steps/s  ETA %.0f s  return %.1f%s  entropy %.2f%s",
                    o.tty ? "\r" : "", static_cast<long long>(trainer.iteration()), static_cast<long long>(stop),
                    static_cast<long long>(trainer.env_steps()), sps, eta, s.sparse_return, who, s.entropy,
                    o.tty ? "   " : "\n");
      log(buf);
    }
    const bool eval = !o.eval_partners.empty() && cfg.eval_episodes > 0 &&
                      (trainer.iteration() % cfg.eval_interval == 0 || trainer.iteration() == total_iters);
    if (trainer.iteration() % cfg.checkpoint_interval == 0 || trainer.iteration() == stop || eval ||
        trainer.iteration() <= o.checkpoint_first)
      save();
    if (eval) {
      const nlohmann::json ej = EvaluateTrainer(trainer, o.eval_partners, &eval_pool);
      metrics << ej.dump() << "\n";
      metrics.flush();
      std::snprintf(buf, sizeof buf, "%seval at it %lld: return %.1f ± %.1f over %d episodes\n", o.tty ? "\r" : "",
                    static_cast<long long>(trainer.iteration()), ej["eval_sparse_return"].get<double>(),
                    ej["eval_stderr"].get<double>(), ej["eval_episodes"].get<int>());
      log(buf);
    }
    if (o.stop && o.stop->Due() && trainer.iteration() < stop) {
      if (saved_at != trainer.iteration()) {
        save();
        WriteAtomic(ckpts / fs::path(res.checkpoint).filename() / kResumeOnly, "written when the job stopped\n");
      }
      metrics.flush();
      if (o.tty) log("\n");
      std::snprintf(buf, sizeof buf, "stopping %s at iteration %lld (checkpoint saved; it resumes from there)\n",
                    run.dir().c_str(), static_cast<long long>(trainer.iteration()));
      log(buf);
      throw Stopped(run.dir().string() + " at iteration " + std::to_string(trainer.iteration()));
    }
  }
  if (o.tty) log("\n");
  res.iteration = trainer.iteration();
  res.env_steps = trainer.env_steps();
  if (res.checkpoint.empty()) res.checkpoint = run.Latest();
  return res;
}

}  // namespace goat::training
