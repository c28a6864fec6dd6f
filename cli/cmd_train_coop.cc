// goat train coop|gamma|goat|minimax: a cooperator against a population's pool (algorithms §2.3:
// FCP, MEP, CoMeDi baselines) or against partners decoded from a trained VAE (§2.5–2.7), evaluated
// against held-out population members and scripted agents. Both kinds are one
// training::TrainCooperator call.
#include <unistd.h>

#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "cli/train_workers.h"
#include "game/check.h"
#include "training/cooperator.h"
#include "training/methods.h"
#include "training/population.h"

namespace goat::cli {

namespace {

using nlohmann::json;

struct CoopArgs {
  training::CooperatorSpec spec;
  std::string out;
  bool resume = false;
  int64_t iterations = 0;
  int threads = 0;
  bool no_mean_clip = false;
  bool faithful = false;  // minimax: the released code's (no KL/entropy gradient, no mean clipping)
  WorkerArgs w;           // rollouts on DDS workers
};

int RunCoop(const CoopArgs& a) {
  if (a.resume && !a.spec.matmul.empty())
    throw InputError("--matmul: part of the run's config; start a new run to change it");
  training::CooperatorSpec spec = a.spec;
  spec.mean_clip = !a.no_mean_clip && !a.faithful;
  spec.regularise = !a.faithful;
  if (!a.resume) {
    training::TrainConfig cfg = training::LoadTrainConfig(spec.preset);
    if (!spec.matmul.empty()) cfg.matmul = spec.matmul;
    ChooseShards(cfg, a.w);
    spec.rollout_shards = cfg.rollout_shards;
  } else if (a.w.rollout_shards >= 0) {
    throw InputError("--rollout-shards: part of the run's config; start a new run to change it");
  }
  if (!a.resume && spec.method.empty() && !spec.pool.empty()) {
    // fcp for a self-play population, else the population's own method.
    const std::string m = training::LoadPopulation(spec.pool).method;
    spec.method = m == "sp" ? "fcp" : m;
  }
  const auto log = [](const std::string& line) { std::fputs(line.c_str(), stderr); };
  const Workers workers = StartWorkers(a.w, log);
  training::CooperatorRunOptions ro;
  ro.threads = a.threads;
  ro.iterations = a.iterations;
  ro.log = log;
  ro.tty = isatty(STDERR_FILENO);
  ro.collector = workers.collector.get();
  const training::CooperatorResult r = training::TrainCooperator(a.out, a.resume ? nullptr : &spec, ro);
  json out = {{"run", a.out},           {"method", r.method},         {"eval_partners", r.eval_partners},
              {"iterations", r.iterations}, {"env_steps", r.env_steps}, {"checkpoint", r.checkpoint}};
  if (r.pool > 0) out["pool"] = r.pool;
  if (workers.collector) out["workers"] = workers.Stats();
  std::printf("%s\n", out.dump().c_str());
  return 0;
}

// The options every cooperator command takes.
void AddCommon(CLI::App* c, CoopArgs& a) {
  c->add_option("--preset", a.spec.preset, "cooperator preset (fast, paper, smoke) or JSON file")->capture_default_str();
  c->add_option("--seed", a.spec.seed, "run seed")->capture_default_str();
  c->add_option("--out", a.out, "run directory")->required();
  c->add_flag("--resume", a.resume, "continue the run in --out from its newest checkpoint");
  c->add_option("--iterations", a.iterations, "stop after this many more iterations")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
  c->add_option("--threads", a.threads, "threads (default: the preset's)")->check(CLI::Range(1, 256));
  c->add_option("--matmul", a.spec.matmul, "convolution products: fp32 or bf16 (default: the preset's)")
      ->check(CLI::IsMember({"fp32", "bf16"}));
  c->add_option("--eval-pool", a.spec.eval_pools,
                "population whose held-out mid/final members evaluate the cooperator (repeatable; a pool's own "
                "held-out members always do)");
  c->add_option("--eval-agent", a.spec.eval_agents, "scripted evaluation partner, e.g. greedy (repeatable)");
  c->add_option("--init-actor", a.spec.init_actor,
                "a new run's learner starts from this checkpoint's actor (same network and layout; e.g. a self-play run)");
  AddWorkerOptions(c, a.w);
}

}  // namespace

void RegisterTrainCoop(CLI::App& train, std::function<int()>& runner) {
  auto a = std::make_shared<CoopArgs>();
  CLI::App* c = train.add_subcommand(
      "coop", "A cooperator against a population's pool (FCP, MEP, CoMeDi baselines; algorithms 2.3): partner and seat "
              "drawn per environment and episode, critic with policy-id planes; evaluated against held-out members");
  c->add_option("--pool", a->spec.pool, "population directory (goat train pop) whose pool members are the partners");
  c->add_option("--method", a->spec.method,
                "name recorded in the checkpoints (default: fcp for an sp population, else its method)");
  AddCommon(c, *a);
  runner = [a, c] { return c->parsed() ? RunCoop(*a) : -1; };
}

void RegisterTrainLatent(CLI::App& train, std::function<int()>& runner) {
  std::vector<std::pair<CLI::App*, std::shared_ptr<CoopArgs>>> subs;
  // One command per latent method of the table (settings variants such as goat_paper are flags).
  for (const training::MethodInfo& mi : training::Methods()) {
    if (mi.source != training::PartnerSource::kVae || mi.adversary == "paper") continue;
    const char* name = mi.name.c_str();
    const std::string& help = mi.help;
    auto a = std::make_shared<CoopArgs>();
    a->spec.method = name;
    CLI::App* c = train.add_subcommand(name, help);
    c->add_option("--vae", a->spec.vae, "trained VAE directory (goat vae train)");
    c->add_option("--kappa", a->spec.kappa, "the VAE's KL threshold (GOAT: 46 on MSC, 32 on CC)")->capture_default_str()
        ->check(CLI::PositiveNumber);
    AddCommon(c, *a);
    if (std::string(name) != "gamma") {
      c->add_option("--adversary", a->spec.adversary,
                    "adversary settings: code (released script: lr 1e-3, c_KL 0.003) or paper (its table: lr 5e-4, c_KL 5.0)")
          ->capture_default_str()->check(CLI::IsMember({"code", "paper"}));
      c->add_option("--entropy-coef", a->spec.entropy_coef, "the adversary's entropy bonus c_H")->capture_default_str()
          ->check(CLI::Range(0.0, 100.0));
      c->add_flag("--no-mean-clip", a->no_mean_clip, "do not shift the batch's latent mean into [-0.2, 0.2]");
    }
    if (std::string(name) == "minimax")
      c->add_flag("--faithful", a->faithful,
                  "as the released code: KL and entropy terms without gradient, no mean clipping (use --kappa 32)");
    subs.push_back({c, a});
  }
  runner = [subs] {
    for (const auto& [c, a] : subs)
      if (c->parsed()) return RunCoop(*a);
    return -1;
  };
}

}  // namespace goat::cli
