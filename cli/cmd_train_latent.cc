// goat train gamma|goat|minimax: cooperators against partners decoded from a trained VAE
// (algorithms §2.5–2.7), evaluated against held-out population members and scripted agents.
#include <unistd.h>

#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "game/check.h"
#include "training/latent.h"
#include "training/population.h"
#include "training/run.h"
#include "training/vae.h"

namespace goat::cli {

namespace {

using nlohmann::json;
namespace fs = std::filesystem;

struct LatentArgs {
  std::string method;  // gamma, goat, minimax
  std::string vae;
  double kappa = 46;
  std::string preset = "fast";
  uint64_t seed = 1;
  std::string out;
  bool resume = false;
  int64_t iterations = 0;
  int threads = 0;
  std::string matmul;
  std::vector<std::string> eval_pools, eval_agents;
  // Adversary.
  std::string adversary = "code";  // code (lr 1e-3, c_KL 0.003) or paper (lr 5e-4, c_KL 5.0)
  double entropy_coef = 0;
  bool no_mean_clip = false;
  bool faithful = false;  // minimax: the released code's (no KL/entropy gradient, no mean clipping)
};

training::AdversaryOptions AdversaryFrom(const json& j) {
  training::AdversaryOptions o;
  o.objective = j.at("objective").get<std::string>();
  o.lr = j.at("lr").get<double>();
  o.kl_coef = j.at("kl_coef").get<double>();
  o.entropy_coef = j.at("entropy_coef").get<double>();
  o.mean_clip = j.at("mean_clip").get<bool>();
  o.regularise = j.at("regularise").get<bool>();
  return o;
}

int RunTrainLatent(const LatentArgs& a) {
  const fs::path dir = a.out;
  training::RunDirectory run = [&] {
    if (a.resume) return training::RunDirectory::Open(dir);
    if (a.vae.empty()) throw InputError("--vae: a trained VAE directory is required");
    const training::LoadedVae v = training::LoadVae(a.vae, a.kappa);  // fails now on a bad VAE or κ
    training::TrainConfig cfg = training::LoadTrainConfig(a.preset);
    if (!a.matmul.empty()) cfg.matmul = a.matmul;
    if (v.old_dynamics != cfg.old_dynamics)
      throw InputError("--vae " + a.vae + " models " + (v.old_dynamics ? "old" : "new") + " dynamics, the preset trains with " +
                       (cfg.old_dynamics ? "old" : "new"));
    json eval_pools = json::array();
    size_t held_out = 0;
    for (const std::string& e : a.eval_pools) {
      const training::Population ep = training::LoadPopulation(e);
      if (ep.layout != v.layout) throw InputError("--eval-pool " + e + ": layout " + ep.layout + ", the VAE's is " + v.layout);
      held_out += ep.WithRole("held_out").size();
      eval_pools.push_back(fs::absolute(e).string());
    }
    for (const std::string& spec : a.eval_agents) training::ScriptedPartner check(spec);
    if (held_out == 0 && a.eval_agents.empty())
      throw InputError("no evaluation partners: give --eval-pool (a population with held-out members) or --eval-agent");
    json r = {{"command", "train " + a.method}, {"method", a.method},         {"layout", v.layout},
              {"seed", a.seed},                 {"preset", a.preset},         {"vae", fs::absolute(a.vae).string()},
              {"kappa", a.kappa},               {"vae_epoch", v.epoch},       {"eval_pools", eval_pools},
              {"eval_agents", a.eval_agents},   {"config", json::parse(training::TrainConfigJson(cfg))}};
    if (a.method != "gamma") {
      training::AdversaryOptions o;
      o.objective = a.method == "minimax" ? "minimax" : "regret";
      if (a.adversary == "paper") {
        o.lr = 5e-4;
        o.kl_coef = 5.0;
      }
      o.entropy_coef = a.entropy_coef;
      o.mean_clip = !a.no_mean_clip && !a.faithful;
      o.regularise = !a.faithful;
      r["adversary"] = {{"preset", a.adversary}, {"objective", o.objective},   {"lr", o.lr},
                        {"kl_coef", o.kl_coef},  {"entropy_coef", o.entropy_coef}, {"mean_clip", o.mean_clip},
                        {"regularise", o.regularise}};
    }
    return training::RunDirectory::Create(dir, r);
  }();
  const json& info = run.info();
  const std::string method = info.value("method", std::string());
  if (method != "gamma" && method != "goat" && method != "minimax")
    throw InputError(dir.string() + ": not a GAMMA, GOAT or MiniMax run");
  training::TrainConfig cfg = run.config();
  if (a.threads > 0) cfg.threads = a.threads;
  const training::LoadedVae v = training::LoadVae(info["vae"].get<std::string>(), info["kappa"].get<double>());
  std::vector<training::EvalPartner> eval;
  for (const auto& e : info["eval_pools"])
    for (auto& m : training::PopulationPartners(training::LoadPopulation(e.get<std::string>()), "held_out", {"mid", "final"}))
      eval.push_back({m->name(), m});
  for (const auto& spec : info["eval_agents"]) {
    const std::string s = spec.get<std::string>();
    eval.push_back({s, std::make_shared<training::ScriptedPartner>(s)});
  }
  std::unique_ptr<training::Trainer> trainer;
  const std::string layout = info["layout"].get<std::string>();
  const uint64_t seed = info["seed"].get<uint64_t>();
  if (method == "gamma")
    trainer = std::make_unique<training::GammaTrainer>(cfg, layout, seed, v.decoder, "gamma");
  else
    trainer = std::make_unique<training::GoatTrainer>(cfg, layout, seed, v.decoder, AdversaryFrom(info["adversary"]));
  training::DriveOptions o;
  o.iterations = a.iterations;
  o.resume = a.resume;
  o.tty = isatty(STDERR_FILENO);
  o.log = [](const std::string& line) { std::fputs(line.c_str(), stderr); };
  o.eval_partners = eval;
  const training::DriveResult res = training::Drive(run, *trainer, o);
  json names = json::array();
  for (const auto& e : eval) names.push_back(e.name);
  std::printf("%s\n", json{{"run", dir.string()}, {"method", method}, {"eval_partners", names},
                           {"iterations", res.iteration}, {"env_steps", res.env_steps}, {"checkpoint", res.checkpoint}}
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
    a->method = name;
    CLI::App* c = train.add_subcommand(name, help);
    c->add_option("--vae", a->vae, "trained VAE directory (goat vae train)");
    c->add_option("--kappa", a->kappa, "the VAE's KL threshold (GOAT: 46 on MSC, 32 on CC)")->capture_default_str()
        ->check(CLI::PositiveNumber);
    c->add_option("--preset", a->preset, "cooperator preset (fast, paper, smoke) or JSON file")->capture_default_str();
    c->add_option("--seed", a->seed, "run seed")->capture_default_str();
    c->add_option("--out", a->out, "run directory")->required();
    c->add_flag("--resume", a->resume, "continue the run in --out from its newest checkpoint");
    c->add_option("--iterations", a->iterations, "stop after this many more iterations")
        ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
    c->add_option("--threads", a->threads, "threads (default: the preset's)")->check(CLI::Range(1, 256));
    c->add_option("--matmul", a->matmul, "convolution products: fp32 or bf16 (default: the preset's)")
        ->check(CLI::IsMember({"fp32", "bf16"}));
    c->add_option("--eval-pool", a->eval_pools, "population whose held-out mid/final members evaluate (repeatable)");
    c->add_option("--eval-agent", a->eval_agents, "scripted evaluation partner, e.g. greedy (repeatable)");
    if (std::string(name) != "gamma") {
      c->add_option("--adversary", a->adversary,
                    "adversary settings: code (released script: lr 1e-3, c_KL 0.003) or paper (its table: lr 5e-4, c_KL 5.0)")
          ->capture_default_str()->check(CLI::IsMember({"code", "paper"}));
      c->add_option("--entropy-coef", a->entropy_coef, "the adversary's entropy bonus c_H")->capture_default_str()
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
