// goat train gamma|goat|minimax: cooperators against partners decoded from a trained VAE
// (algorithms §2.5–2.7), evaluated against held-out population members and scripted agents.
#include <unistd.h>

#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "game/check.h"
#include "training/pipeline.h"

namespace goat::cli {

namespace {

using nlohmann::json;
namespace fs = std::filesystem;

struct LatentArgs {
  training::CooperatorSpec spec;
  std::string out;
  bool resume = false;
  int64_t iterations = 0;
  int threads = 0;
  bool no_mean_clip = false;
  bool faithful = false;  // minimax: the released code's (no KL/entropy gradient, no mean clipping)
};

int RunTrainLatent(const LatentArgs& a) {
  if (a.resume && !a.spec.matmul.empty())
    throw InputError("--matmul: part of the run's config; start a new run to change it");
  training::CooperatorSpec spec = a.spec;
  spec.mean_clip = !a.no_mean_clip && !a.faithful;
  spec.regularise = !a.faithful;
  const training::CooperatorResult r = training::TrainCooperator(
      a.out, a.resume ? nullptr : &spec, a.threads, a.iterations,
      [](const std::string& line) { std::fputs(line.c_str(), stderr); }, isatty(STDERR_FILENO));
  std::printf("%s\n", json{{"run", a.out}, {"method", r.method}, {"eval_partners", r.eval_partners},
                           {"iterations", r.iterations}, {"env_steps", r.env_steps}, {"checkpoint", r.checkpoint}}
                          .dump()
                          .c_str());
  return 0;
}

}  // namespace

void RegisterTrainLatent(CLI::App& train, std::function<int()>& runner) {
  std::vector<std::pair<CLI::App*, std::shared_ptr<LatentArgs>>> subs;
  const std::pair<const char*, const char*> methods[] = {
      {"gamma", "GAMMA (MEP+GAMMA): a cooperator against VAE partners with z ~ N(0, I) per environment and episode"},
      {"goat", "GOAT: a cooperator against VAE partners whose latents an adversary picks to maximise regret "
               "(partner self-play return - cross-play return)"},
      {"minimax", "MiniMax ablation: GOAT's adversary minimising the cooperator's cross-play return"}};
  for (const auto& [name, help] : methods) {
    auto a = std::make_shared<LatentArgs>();
    a->spec.method = name;
    CLI::App* c = train.add_subcommand(name, help);
    c->add_option("--vae", a->spec.vae, "trained VAE directory (goat vae train)");
    c->add_option("--kappa", a->spec.kappa, "the VAE's KL threshold (GOAT: 46 on MSC, 32 on CC)")->capture_default_str()
        ->check(CLI::PositiveNumber);
    c->add_option("--preset", a->spec.preset, "cooperator preset (fast, paper, smoke) or JSON file")->capture_default_str();
    c->add_option("--seed", a->spec.seed, "run seed")->capture_default_str();
    c->add_option("--out", a->out, "run directory")->required();
    c->add_flag("--resume", a->resume, "continue the run in --out from its newest checkpoint");
    c->add_option("--iterations", a->iterations, "stop after this many more iterations")
        ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
    c->add_option("--threads", a->threads, "threads (default: the preset's)")->check(CLI::Range(1, 256));
    c->add_option("--matmul", a->spec.matmul, "convolution products: fp32 or bf16 (default: the preset's)")
        ->check(CLI::IsMember({"fp32", "bf16"}));
    c->add_option("--eval-pool", a->spec.eval_pools, "population whose held-out mid/final members evaluate (repeatable)");
    c->add_option("--eval-agent", a->spec.eval_agents, "scripted evaluation partner, e.g. greedy (repeatable)");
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
      if (c->parsed()) return RunTrainLatent(*a);
    return -1;
  };
}

}  // namespace goat::cli
