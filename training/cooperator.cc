#include "training/cooperator.h"

#include <memory>

#include "agents/eval.h"
#include "game/check.h"
#include "game/files.h"
#include "training/latent.h"
#include "training/methods.h"
#include "training/population.h"
#include "training/self_play.h"
#include "training/vae.h"

namespace goat::training {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// Paths in run.json are relative to the run directory, so a run moves with its tree (a fresh
// clone elsewhere resumes it); absolute ones (older runs) are read as they are.
std::string Stored(const fs::path& run_dir, const std::string& p) {
  return fs::relative(fs::absolute(p), fs::absolute(run_dir)).generic_string();
}
std::string Resolve(const fs::path& run_dir, const std::string& p) {
  return fs::path(p).is_absolute() ? p : (run_dir / p).lexically_normal().string();
}

// The run.json of a new cooperator run in `dir`, after checking every input.
json CooperatorInfo(const fs::path& dir, const CooperatorSpec& s) {
  if (s.method.empty()) throw InputError("a cooperator needs a method");
  const MethodInfo& m = Method(s.method);
  TrainConfig cfg = LoadTrainConfig(s.preset);
  if (!s.matmul.empty()) cfg.matmul = s.matmul;
  if (s.rollout_shards >= 0) {
    cfg.rollout_shards = s.rollout_shards;
    ValidateShards(cfg);
  }
  json r = {{"command", "train " + (m.source == PartnerSource::kVae ? m.trainer == "goat" ? m.objective == "minimax"
                                                                                                   ? std::string("minimax")
                                                                                                   : std::string("goat")
                                                                                              : m.trainer
                                                                    : std::string("coop"))},
            {"method", s.method},
            {"seed", s.seed},
            {"preset", s.preset}};
  std::string layout;
  size_t held_out = 0;
  if (s.eval_role != "held_out" && s.eval_role != "validation")
    throw InputError("evaluation role: held_out or validation, not " + s.eval_role);
  if (m.source == PartnerSource::kVae) {
    if (s.vae.empty()) throw InputError("--vae: a trained VAE directory is required");
    const LoadedVae v = LoadVae(s.vae, s.kappa);
    if (v.old_dynamics != cfg.old_dynamics)
      throw InputError("--vae " + s.vae + " models " + (v.old_dynamics ? "old" : "new") +
                       " dynamics, the preset trains with " + (cfg.old_dynamics ? "old" : "new"));
    if (cfg.placement_bonus != 0)
      throw InputError(s.preset + ": placement_bonus must be 0 for " + s.method +
                       " (the regret and the cooperator's return are the game's shaped reward)");
    layout = v.layout;
    r["vae"] = Stored(dir, s.vae);
    r["kappa"] = s.kappa;
    r["vae_epoch"] = v.epoch;
    if (m.trainer == "goat") {
      const std::string preset = m.adversary == "paper" ? "paper" : s.adversary;
      if (preset != "code" && preset != "paper") throw InputError("--adversary: code or paper, not " + preset);
      AdversaryOptions o;
      o.objective = m.objective;
      if (preset == "paper") {
        o.lr = 5e-4;
        o.kl_coef = 5.0;
      }
      r["adversary"] = {{"preset", preset},             {"objective", o.objective}, {"lr", o.lr},
                        {"kl_coef", o.kl_coef},         {"entropy_coef", s.entropy_coef},
                        {"mean_clip", s.mean_clip},     {"regularise", s.regularise}};
    }
  } else if (m.source == PartnerSource::kBcProxy) {
    if (s.partner.empty()) throw InputError(s.method + ": the BC partner's checkpoint is required");
    std::unique_ptr<agents::ActorNetwork> partner(agents::LoadCheckpoint(s.partner));
    layout = partner->config().layout;
    r["partner"] = Stored(dir, s.partner);
  } else {
    if (s.pool.empty()) throw InputError("--pool: a population directory is required");
    const Population pool = LoadPopulation(s.pool);
    if (pool.WithRole("pool").empty()) throw InputError(s.pool + ": the population has no pool members");
    layout = pool.layout;
    held_out += pool.WithRole(s.eval_role).size();
    r["pool"] = Stored(dir, s.pool);
  }
  r["layout"] = layout;
  r["eval_role"] = s.eval_role;
  if (!s.init_actor.empty()) {
    std::unique_ptr<agents::ActorNetwork> a(agents::LoadCheckpoint(s.init_actor));
    const agents::CheckpointConfig& c = a->config();
    if (c.layout != layout || (c.type == "recurrent") != cfg.recurrent || c.hidden != cfg.hidden ||
        c.conv != std::array<int, 3>{cfg.conv_channels[0], cfg.conv_channels[1], cfg.conv_channels[2]})
      throw InputError("--init-actor " + s.init_actor + ": not the run's network on " + layout);
    r["init_actor"] = Stored(dir, s.init_actor);
  }
  json eval_pools = json::array();
  for (const std::string& e : s.eval_pools) {
    const Population ep = LoadPopulation(e);
    if (ep.layout != layout) throw InputError("--eval-pool " + e + ": layout " + ep.layout + ", the run's is " + layout);
    if (!s.pool.empty() && fs::absolute(e) == fs::absolute(s.pool)) continue;  // counted with the pool
    held_out += ep.WithRole(s.eval_role).size();
    eval_pools.push_back(Stored(dir, e));
  }
  for (const std::string& spec : s.eval_agents) ScriptedPartner check(spec);
  json eval_checkpoints = json::array();
  for (const auto& [name, c] : s.eval_checkpoints) {
    std::unique_ptr<agents::ActorNetwork> a(agents::LoadCheckpoint(c));
    if (a->config().layout != layout)
      throw InputError("evaluation checkpoint " + c + ": layout " + a->config().layout + ", the run's is " + layout);
    eval_checkpoints.push_back({{"name", name}, {"checkpoint", Stored(dir, c)}});
    ++held_out;
  }
  r["eval_checkpoints"] = eval_checkpoints;
  if (held_out == 0 && s.eval_agents.empty())
    throw InputError("no evaluation partners: give --eval-pool (a population with held-out members) or --eval-agent");
  r["eval_pools"] = eval_pools;
  r["eval_agents"] = s.eval_agents;
  r["config"] = json::parse(TrainConfigJson(cfg));
  return r;
}

AdversaryOptions AdversaryFrom(const json& j) {
  AdversaryOptions o;
  o.objective = j.at("objective").get<std::string>();
  o.lr = j.at("lr").get<double>();
  o.kl_coef = j.at("kl_coef").get<double>();
  o.entropy_coef = j.at("entropy_coef").get<double>();
  o.mean_clip = j.at("mean_clip").get<bool>();
  o.regularise = j.at("regularise").get<bool>();
  return o;
}

}  // namespace

std::vector<EvalPartner> PopulationEvalPartners(const Population& p, const std::string& role) {
  std::vector<EvalPartner> out;
  for (auto& m : PopulationPartners(p, role, {"mid", "final"})) out.push_back({m->name(), m});
  return out;
}

CooperatorResult TrainCooperator(const fs::path& dir, const CooperatorSpec* spec, const CooperatorRunOptions& opt) {
  RunDirectory run = spec ? RunDirectory::Create(dir, CooperatorInfo(dir, *spec)) : RunDirectory::Open(dir);
  const json& info = run.info();
  const std::string method = info.value("method", std::string());
  if (method.empty() || !info.contains("eval_agents")) throw InputError(dir.string() + ": not a cooperator run");
  const MethodInfo& m = Method(method);
  TrainConfig cfg = run.config();
  if (opt.threads > 0) cfg.threads = opt.threads;
  const std::string layout = info.at("layout").get<std::string>();
  const uint64_t seed = info.at("seed").get<uint64_t>();
  const std::string role = info.value("eval_role", std::string("held_out"));
  auto path = [&](const char* key) { return Resolve(dir, info.at(key).get<std::string>()); };
  std::vector<EvalPartner> eval;
  std::unique_ptr<MappoTrainer> trainer;
  int pool_size = 0;
  if (m.source == PartnerSource::kVae) {
    const LoadedVae v = LoadVae(path("vae"), info.at("kappa").get<double>());
    if (m.trainer == "gamma")
      trainer = std::make_unique<GammaTrainer>(cfg, layout, seed, v.decoder, "gamma");
    else
      trainer = std::make_unique<GoatTrainer>(cfg, layout, seed, v.decoder, AdversaryFrom(info.at("adversary")));
  } else if (m.source == PartnerSource::kBcProxy) {
    auto partner = std::make_shared<NetworkPartner>(
        std::shared_ptr<agents::ActorNetwork>(agents::LoadCheckpoint(path("partner"))), "bc_train");
    PoolOptions po;
    po.algorithm = method;
    po.id_planes = cfg.policy_id_planes;
    pool_size = 1;
    trainer = std::make_unique<PoolTrainer>(cfg, layout, seed, std::vector<std::shared_ptr<PartnerPolicy>>{partner}, po);
  } else {
    const Population pool = LoadPopulation(path("pool"));
    for (EvalPartner& e : PopulationEvalPartners(pool, role)) eval.push_back(e);
    PoolOptions po;
    po.algorithm = method;
    po.id_planes = cfg.policy_id_planes;
    auto members = PopulationPartners(pool, "pool");
    pool_size = static_cast<int>(members.size());
    trainer = std::make_unique<PoolTrainer>(cfg, layout, seed, members, po);
  }
  for (const auto& e : info.at("eval_pools"))
    for (EvalPartner& p : PopulationEvalPartners(LoadPopulation(Resolve(dir, e.get<std::string>())), role))
      eval.push_back(p);
  for (const auto& e : info.at("eval_agents")) {
    const std::string s = e.get<std::string>();
    eval.push_back({s, std::make_shared<ScriptedPartner>(s)});
  }
  if (info.contains("eval_checkpoints"))
    for (const auto& e : info.at("eval_checkpoints")) {
      const std::string name = e.at("name").get<std::string>();
      std::shared_ptr<agents::ActorNetwork> a(
          agents::LoadCheckpoint(Resolve(dir, e.at("checkpoint").get<std::string>())));
      eval.push_back({name, std::make_shared<NetworkPartner>(a, name)});
    }
  if (opt.collector) trainer->set_collector(opt.collector);  // checks the run can use it
  if (spec && !spec->init_actor.empty()) {
    std::unique_ptr<agents::ActorNetwork> a(agents::LoadCheckpoint(spec->init_actor));
    trainer->actor().module().LoadState(a->module().State());
  }
  DriveOptions o;
  o.iterations = opt.iterations;
  o.resume = spec == nullptr;
  o.tty = opt.tty;
  o.log = opt.log;
  o.eval_partners = eval;
  o.stop = opt.stop;
  o.keep = opt.keep;
  const DriveResult d = Drive(run, *trainer, o);
  CooperatorResult res;
  res.method = method;
  res.pool = pool_size;
  for (const EvalPartner& e : eval) res.eval_partners.push_back(e.name);
  res.iterations = d.iteration;
  res.env_steps = d.env_steps;
  res.checkpoint = d.checkpoint;
  return res;
}

}  // namespace goat::training
