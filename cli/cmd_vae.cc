// goat vae train|sample|encode: the VAE over partner policies (algorithms §2.4).
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <nlohmann/json.hpp>

#include "agents/checkpoint.h"
#include "cli/commands.h"
#include "game/check.h"
#include "training/evaluation.h"
#include "training/population.h"
#include "training/vae.h"

namespace goat::cli {

namespace {

using nlohmann::json;

struct VaeArgs {
  // train
  std::string population, test_population, out, preset = "vae_fast";
  uint64_t seed = 1;
  bool resume = false;
  int epochs = 0, threads = 0;
  // sample / encode
  std::string vae, agent, write;  // write: folder for decoded-partner checkpoints
  double kappa = 46;
  int n = 4, episodes = 8, eval_episodes = 0;
};

void Log(const std::string& s) { std::fputs(s.c_str(), stderr); }

int RunVaeTrain(const VaeArgs& a) {
  namespace fs = std::filesystem;
  if (!a.resume) {
    if (a.population.empty()) throw InputError("--population: the population directory the VAE learns from");
    training::VaeConfig c = training::LoadVaeConfig(a.preset);
    if (a.threads > 0) c.threads = a.threads;
    std::optional<training::Population> test;
    if (!a.test_population.empty()) test = training::LoadPopulation(a.test_population);
    training::CreateVae(a.out, training::LoadPopulation(a.population), test ? &*test : nullptr, c, a.seed, Log);
  } else if (!fs::exists(fs::path(a.out) / "vae.json")) {
    throw InputError(a.out + ": no VAE to resume (no vae.json)");
  }
  training::VaeTrainOptions o;
  o.log = Log;
  o.epochs = a.epochs;
  const json sel = training::TrainVae(a.out, o);
  std::printf("%s\n", json{{"vae", a.out}, {"selection", sel}}.dump().c_str());
  return 0;
}

// The decoder with z in both seats: mean team return over both seats' episodes.
double DecodedSelfPlay(const training::LoadedVae& v, const std::vector<float>& z, int episodes, uint64_t seed,
                       ThreadPool* pool) {
  const overcooked::Layout layout = overcooked::Layout::Load(v.layout, overcooked::LayoutOptions{v.old_dynamics});
  training::FixedLatentPartner p(v.decoder, z, "decoded");
  return training::EvaluateWith(layout, p, {&p}, episodes, v.horizon, seed, pool)[0].mean;
}

int RunVaeSample(const VaeArgs& a) {
  const training::LoadedVae v = training::LoadVae(a.vae, a.kappa);
  Rng rng(a.seed);
  const auto zs = training::SamplePrior(a.n, v.model->z_dim(), rng);
  json out = {{"vae", a.vae}, {"kappa", v.kappa}, {"epoch", v.epoch}, {"z", zs}};
  if (!a.write.empty()) {
    json dirs = json::array();
    for (size_t i = 0; i < zs.size(); ++i) {
      const std::string d = (std::filesystem::path(a.write) / ("z" + std::to_string(i + 1))).string();
      training::SaveDecodedPartner(v, zs[i], d, std::filesystem::absolute(a.vae).string());
      dirs.push_back(d);
    }
    out["checkpoints"] = dirs;
  }
  if (a.eval_episodes > 0) {
    ThreadPool pool(2);
    json returns = json::array();
    for (size_t i = 0; i < zs.size(); ++i) returns.push_back(DecodedSelfPlay(v, zs[i], a.eval_episodes, a.seed + i, &pool));
    out["self_play_return"] = returns;
  }
  std::printf("%s\n", out.dump().c_str());
  return 0;
}

int RunVaeEncode(const VaeArgs& a) {
  const training::LoadedVae v = training::LoadVae(a.vae, a.kappa);
  std::shared_ptr<agents::ActorNetwork> actor(agents::LoadCheckpoint(a.agent));
  if (actor->config().layout != v.layout)
    throw InputError("--agent " + a.agent + " plays " + actor->config().layout + ", the VAE models " + v.layout);
  auto policy = std::make_shared<training::NetworkPartner>(actor, "agent");
  ThreadPool pool(2);
  const std::vector<float> z = training::EncodePolicy(v, policy, a.episodes, a.seed, &pool);
  json out = {{"vae", a.vae}, {"kappa", v.kappa}, {"epoch", v.epoch}, {"agent", a.agent}, {"z", z}};
  if (!a.write.empty()) {
    training::SaveDecodedPartner(v, z, a.write, std::filesystem::absolute(a.vae).string());
    out["checkpoint"] = a.write;
  }
  if (a.eval_episodes > 0) {
    const overcooked::Layout layout = overcooked::Layout::Load(v.layout, overcooked::LayoutOptions{v.old_dynamics});
    out["agent_self_play_return"] =
        training::EvaluateWith(layout, *policy, {policy.get()}, a.eval_episodes, v.horizon, a.seed + 1, &pool)[0].mean;
    out["decoded_self_play_return"] = DecodedSelfPlay(v, z, a.eval_episodes, a.seed + 1, &pool);
  }
  std::printf("%s\n", out.dump().c_str());
  return 0;
}

}  // namespace

Runner RegisterVae(CLI::App& app) {
  auto a = std::make_shared<VaeArgs>();
  CLI::App* sub = app.add_subcommand("vae", "The VAE over partner policies (GAMMA's generative model, used by GOAT)");
  sub->require_subcommand(1);
  CLI::App* t = sub->add_subcommand(
      "train", "Collect the dataset from a population (pool members: training and validation; held-out: test) and "
               "train; resumable; writes metrics.jsonl, selection.json and the selected models under --out");
  t->add_option("--population", a->population, "population directory (goat train pop)");
  t->add_option("--test-population", a->test_population,
                "another population whose held-out members join the test set (e.g. the SP population's for a MEP VAE)");
  t->add_option("--out", a->out, "VAE directory")->required();
  t->add_option("--preset", a->preset, "vae_fast, vae_paper, vae_smoke or a JSON file")->capture_default_str();
  t->add_option("--seed", a->seed, "seed")->capture_default_str();
  t->add_flag("--resume", a->resume, "continue the VAE in --out from its latest checkpoint");
  t->add_option("--epochs", a->epochs, "stop after this many more epochs")->check(CLI::Range(1, 1000000));
  t->add_option("--threads", a->threads, "threads (default: the preset's)")->check(CLI::Range(1, 256));
  auto common = [&](CLI::App* c) {
    c->add_option("--vae", a->vae, "trained VAE directory")->required();
    c->add_option("--kappa", a->kappa, "KL threshold of the model selection (GOAT: 46 on MSC, 32 on CC)")
        ->capture_default_str()->check(CLI::PositiveNumber);
    c->add_option("--seed", a->seed, "seed")->capture_default_str();
    c->add_option("--eval-episodes", a->eval_episodes, "also play the decoded partner in self-play, episodes per seat")
        ->check(CLI::Range(0, 100000));
    c->add_option("--out", a->write,
                  "write the decoded partner(s) as checkpoint directories (sample: OUT/z1, OUT/z2, ...; encode: OUT), "
                  "playable by goat eval and the server");
  };
  CLI::App* s = sub->add_subcommand("sample", "Latents from the prior N(0, I) (JSON)");
  common(s);
  s->add_option("--n", a->n, "how many")->capture_default_str()->check(CLI::Range(1, 100000));
  CLI::App* e = sub->add_subcommand("encode", "A policy's mean posterior latent from its self-play episodes (JSON)");
  common(e);
  e->add_option("--agent", a->agent, "checkpoint directory")->required();
  e->add_option("--episodes", a->episodes, "self-play episodes to encode")->capture_default_str()
      ->check(CLI::Range(1, 100000));
  return [a, t, s, e] {
    if (t->parsed()) return RunVaeTrain(*a);
    if (s->parsed()) return RunVaeSample(*a);
    return RunVaeEncode(*a);
  };
}

}  // namespace goat::cli
