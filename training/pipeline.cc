#include "training/pipeline.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>

#include "agents/eval.h"
#include "game/check.h"
#include "game/files.h"
#include "training/bc.h"
#include "training/evaluation.h"
#include "training/latent.h"
#include "training/population.h"
#include "training/run.h"
#include "training/self_play.h"
#include "training/vae.h"

namespace goat::training {
namespace fs = std::filesystem;
namespace ov = goat::overcooked;
using nlohmann::json;

// ---- One cooperator run --------------------------------------------------------------------------

namespace {

bool LatentMethod(const std::string& m) { return m == "gamma" || m == "goat" || m == "minimax"; }

// The run.json of a new cooperator run, after checking every input.
json CooperatorInfo(const CooperatorSpec& s) {
  if (s.method.empty()) throw InputError("a cooperator needs a method");
  TrainConfig cfg = LoadTrainConfig(s.preset);
  if (!s.matmul.empty()) cfg.matmul = s.matmul;
  if (s.rollout_shards >= 0) {
    if (s.rollout_shards > 0 && cfg.envs % s.rollout_shards != 0)
      throw InputError("rollout_shards " + std::to_string(s.rollout_shards) + " must divide envs (" +
                       std::to_string(cfg.envs) + ")");
    cfg.rollout_shards = s.rollout_shards;
  }
  json r = {{"command", "train " + (LatentMethod(s.method) ? s.method : std::string("coop"))},
            {"method", s.method},
            {"seed", s.seed},
            {"preset", s.preset}};
  std::string layout;
  size_t held_out = 0;
  if (LatentMethod(s.method)) {
    if (s.vae.empty()) throw InputError("--vae: a trained VAE directory is required");
    const LoadedVae v = LoadVae(s.vae, s.kappa);
    if (v.old_dynamics != cfg.old_dynamics)
      throw InputError("--vae " + s.vae + " models " + (v.old_dynamics ? "old" : "new") +
                       " dynamics, the preset trains with " + (cfg.old_dynamics ? "old" : "new"));
    if (cfg.placement_bonus != 0)
      throw InputError(s.preset + ": placement_bonus must be 0 for " + s.method +
                       " (the regret and the cooperator's return are the game's shaped reward)");
    layout = v.layout;
    r["vae"] = fs::absolute(s.vae).string();
    r["kappa"] = s.kappa;
    r["vae_epoch"] = v.epoch;
    if (s.method != "gamma") {
      AdversaryOptions o;
      if (s.adversary != "code" && s.adversary != "paper")
        throw InputError("--adversary: code or paper, not " + s.adversary);
      o.objective = s.method == "minimax" ? "minimax" : "regret";
      if (s.adversary == "paper") {
        o.lr = 5e-4;
        o.kl_coef = 5.0;
      }
      r["adversary"] = {{"preset", s.adversary},        {"objective", o.objective}, {"lr", o.lr},
                        {"kl_coef", o.kl_coef},         {"entropy_coef", s.entropy_coef},
                        {"mean_clip", s.mean_clip},     {"regularise", s.regularise}};
    }
  } else if (s.method == "bcrl") {
    if (s.partner.empty()) throw InputError("bcrl: the BC partner's checkpoint is required");
    std::unique_ptr<agents::ActorNetwork> partner(agents::LoadCheckpoint(s.partner));
    layout = partner->config().layout;
    r["partner"] = fs::absolute(s.partner).string();
  } else {
    if (s.pool.empty()) throw InputError("--pool: a population directory is required");
    const Population pool = LoadPopulation(s.pool);
    if (pool.WithRole("pool").empty()) throw InputError(s.pool + ": the population has no pool members");
    layout = pool.layout;
    held_out += pool.WithRole("held_out").size();
    r["pool"] = fs::absolute(s.pool).string();
  }
  r["layout"] = layout;
  json eval_pools = json::array();
  for (const std::string& e : s.eval_pools) {
    const Population ep = LoadPopulation(e);
    if (ep.layout != layout) throw InputError("--eval-pool " + e + ": layout " + ep.layout + ", the run's is " + layout);
    if (!s.pool.empty() && fs::absolute(e) == fs::absolute(s.pool)) continue;  // counted with the pool
    held_out += ep.WithRole("held_out").size();
    eval_pools.push_back(fs::absolute(e).string());
  }
  for (const std::string& spec : s.eval_agents) ScriptedPartner check(spec);
  json eval_checkpoints = json::array();
  for (const auto& [name, c] : s.eval_checkpoints) {
    std::unique_ptr<agents::ActorNetwork> a(agents::LoadCheckpoint(c));
    if (a->config().layout != layout)
      throw InputError("evaluation checkpoint " + c + ": layout " + a->config().layout + ", the run's is " + layout);
    eval_checkpoints.push_back({{"name", name}, {"checkpoint", fs::absolute(c).string()}});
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

std::vector<EvalPartner> HeldOutPartners(const Population& p) {
  std::vector<EvalPartner> out;
  for (auto& m : PopulationPartners(p, "held_out", {"mid", "final"})) out.push_back({m->name(), m});
  return out;
}

}  // namespace

CooperatorResult TrainCooperator(const fs::path& dir, const CooperatorSpec* spec, int threads, int64_t iterations,
                                 const std::function<void(const std::string&)>& log, bool tty,
                                 RolloutCollector* collector) {
  RunDirectory run = spec ? RunDirectory::Create(dir, CooperatorInfo(*spec)) : RunDirectory::Open(dir);
  const json& info = run.info();
  const std::string method = info.value("method", std::string());
  if (method.empty() || !info.contains("eval_agents")) throw InputError(dir.string() + ": not a cooperator run");
  TrainConfig cfg = run.config();
  if (threads > 0) cfg.threads = threads;
  const std::string layout = info.at("layout").get<std::string>();
  const uint64_t seed = info.at("seed").get<uint64_t>();
  std::vector<EvalPartner> eval;
  std::unique_ptr<Trainer> trainer;
  int pool_size = 0;
  if (LatentMethod(method)) {
    const LoadedVae v = LoadVae(info.at("vae").get<std::string>(), info.at("kappa").get<double>());
    if (method == "gamma")
      trainer = std::make_unique<GammaTrainer>(cfg, layout, seed, v.decoder, "gamma");
    else
      trainer = std::make_unique<GoatTrainer>(cfg, layout, seed, v.decoder, AdversaryFrom(info.at("adversary")));
  } else if (method == "bcrl") {
    auto partner = std::make_shared<NetworkPartner>(
        std::shared_ptr<agents::ActorNetwork>(agents::LoadCheckpoint(info.at("partner").get<std::string>())), "bc_train");
    PoolOptions po;
    po.algorithm = "bcrl";
    po.id_planes = cfg.policy_id_planes;
    pool_size = 1;
    trainer = std::make_unique<PoolTrainer>(cfg, layout, seed, std::vector<std::shared_ptr<PartnerPolicy>>{partner}, po);
  } else {
    const Population pool = LoadPopulation(info.at("pool").get<std::string>());
    for (EvalPartner& e : HeldOutPartners(pool)) eval.push_back(e);
    PoolOptions po;
    po.algorithm = method;
    po.id_planes = cfg.policy_id_planes;
    auto members = PopulationPartners(pool, "pool");
    pool_size = static_cast<int>(members.size());
    trainer = std::make_unique<PoolTrainer>(cfg, layout, seed, members, po);
  }
  for (const auto& e : info.at("eval_pools"))
    for (EvalPartner& p : HeldOutPartners(LoadPopulation(e.get<std::string>()))) eval.push_back(p);
  for (const auto& e : info.at("eval_agents")) {
    const std::string s = e.get<std::string>();
    eval.push_back({s, std::make_shared<ScriptedPartner>(s)});
  }
  if (info.contains("eval_checkpoints"))
    for (const auto& e : info.at("eval_checkpoints")) {
      const std::string name = e.at("name").get<std::string>();
      std::shared_ptr<agents::ActorNetwork> a(agents::LoadCheckpoint(e.at("checkpoint").get<std::string>()));
      eval.push_back({name, std::make_shared<NetworkPartner>(a, name)});
    }
  if (collector) {
    if (cfg.rollout_shards == 0)
      throw InputError(dir.string() + " rolls out unsharded: rollouts on workers need a run with rollout_shards");
    if (cfg.matmul != "fp32")
      throw InputError("rollouts on workers are fp32; the run in " + dir.string() + " trains with matmul " + cfg.matmul);
    static_cast<MappoTrainer&>(*trainer).set_collector(collector);
  }
  DriveOptions o;
  o.iterations = iterations;
  o.resume = spec == nullptr;
  o.tty = tty;
  o.log = log;
  o.eval_partners = eval;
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

// ---- The pipeline ----------------------------------------------------------------------------------

PipelinePlan PipelinePlan::For(const std::string& layout, const std::string& preset) {
  PipelinePlan p;
  p.layout = layout;
  p.preset = preset;
  p.kappa = layout == "counter_circuit_o_1order" ? 32 : 46;  // GOAT's choices (§2.4.3)
  if (preset == "smoke") {
    p.pop_preset = "smoke_sp";
    p.mep_preset = "smoke_mep";
    p.coop_preset = "smoke";
    p.vae_preset = "vae_smoke";
    p.sp_members = 2;
    p.sp_held_out = 1;
    p.mep_members = 2;
    p.comedi_members = 2;
    p.seeds = 1;
    p.minimax_seeds = 1;
    p.eval_episodes = 2;
    p.gate = 0;
    p.kappa = 1e9;  // the smoke VAE is barely trained: any epoch
  } else if (preset == "fast") {
    p.pop_preset = "fast_sp";
    p.mep_preset = "fast_mep";
    p.coop_preset = "fast";
    p.vae_preset = "vae_fast";
    p.sp_members = 4;
    p.sp_held_out = 1;
    p.mep_members = 4;
    p.comedi_members = 4;
    p.seeds = 3;
    p.minimax_seeds = 1;
    p.eval_episodes = 24;
    p.gate = 60;
    p.gate_steps = 2000000;
  } else if (preset == "paper") {
    p.pop_preset = "paper_sp";
    p.mep_preset = "paper_mep";
    p.coop_preset = "paper";
    p.vae_preset = "vae_paper";
    p.sp_members = 10;
    p.sp_held_out = 2;
    p.mep_members = 8;
    p.comedi_members = 8;
    p.seeds = 5;
    p.minimax_seeds = 5;
    p.eval_episodes = 288;
    p.gate = 0;
  } else {
    throw InputError("--preset: smoke, fast or paper, not " + preset);
  }
  return p;
}

namespace {

using Clock = std::chrono::steady_clock;

json PlanJson(const PipelinePlan& p) {
  return {{"layout", p.layout},         {"preset", p.preset},           {"pop_preset", p.pop_preset}, {"mep_preset", p.mep_preset},
          {"coop_preset", p.coop_preset}, {"vae_preset", p.vae_preset}, {"sp_members", p.sp_members},
          {"sp_held_out", p.sp_held_out}, {"mep_members", p.mep_members},
          {"comedi_members", p.comedi_members}, {"seeds", p.seeds},
          {"minimax_seeds", p.minimax_seeds}, {"kappa", p.kappa},       {"eval_episodes", p.eval_episodes},
          {"gate", p.gate},             {"gate_steps", p.gate_steps},   {"methods", p.methods},
          {"human_data", p.human_data}, {"bc_epochs", p.bc_epochs}};
}

// Raises every run of a population to `steps` per member and drops its extracted members, so
// resuming the population trains on to the new budget.
void ExtendPopulation(const fs::path& pop, int64_t steps) {
  const fs::path req = pop / "population_run.json";
  json r = json::parse(ReadAll(req.string()));
  r["config"]["env_steps"] = steps;
  WriteAtomic(req, r.dump(2) + "\n");
  if (fs::exists(pop / "runs"))
    for (const auto& e : fs::directory_iterator(pop / "runs")) {
      const fs::path rj = e.path() / "run.json";
      if (!fs::exists(rj)) continue;
      json j = json::parse(ReadAll(rj.string()));
      j["config"]["env_steps"] = steps;
      WriteAtomic(rj, j.dump(2) + "\n");
    }
  fs::remove(pop / "population.json");
}

// Mean self-play return of a population's final members (both seats, `episodes` per seat).
double FinalsSelfPlay(const Population& p, int episodes, ThreadPool* pool, json& per) {
  double sum = 0;
  int n = 0;
  for (const PopulationMember& m : p.members) {
    if (m.stage != "final") continue;
    std::shared_ptr<agents::ActorNetwork> actor(agents::LoadCheckpoint(p.AgentDir(m)));
    const ov::Layout L = ov::Layout::Load(p.layout, ov::LayoutOptions{actor->config().old_dynamics});
    NetworkPartner np(actor, m.name);
    const double r = EvaluateWith(L, np, {&np}, episodes, actor->config().horizon, 7, pool)[0].mean;
    per[m.name] = r;
    sum += r;
    ++n;
  }
  return n ? sum / n : 0.0;
}

}  // namespace

json RunOvercookedPipeline(const fs::path& dir, const PipelinePlan& plan_in, const PipelineOptions& o) {
  auto log = [&](const std::string& s) {
    if (o.log) o.log(s);
  };
  PipelinePlan plan = plan_in;
  const fs::path plan_file = dir / "pipeline.json";
  if (fs::exists(plan_file)) {
    const json saved = json::parse(ReadAll(plan_file.string()), nullptr, false);
    if (saved.is_discarded() || saved.value("layout", "") != plan.layout || saved.value("preset", "") != plan.preset)
      throw InputError(dir.string() + " holds a pipeline for another layout or preset (" + plan_file.string() + ")");
  } else {
    ov::Layout::Load(plan.layout);  // a bad layout fails before anything is written
    fs::create_directories(dir / "stages");
    WriteAtomic(plan_file, PlanJson(plan).dump(2) + "\n");
  }
  fs::create_directories(dir / "stages");
  json walls = json::object();
  auto stage = [&](const std::string& name, const std::function<json()>& fn) {
    const fs::path marker = dir / "stages" / (name + ".json");
    if (fs::exists(marker)) {
      const json j = json::parse(ReadAll(marker.string()), nullptr, false);
      if (!j.is_discarded() && j.value("done", false)) {
        walls[name] = j.value("wall_s", 0.0);
        return j;
      }
    }
    log("== stage " + name + "\n");
    const auto t0 = Clock::now();
    json j = fn();
    j["done"] = true;
    j["wall_s"] = std::chrono::duration<double>(Clock::now() - t0).count();
    // Earlier attempts of a stage that was interrupted add nothing here: its runs resumed.
    WriteAtomic(marker, j.dump(2) + "\n");
    walls[name] = j["wall_s"];
    return j;
  };
  const fs::path sp_dir = dir / "pops" / "sp", mep_dir = dir / "pops" / "mep", vae_dir = dir / "vae";
  const fs::path comedi_dir = dir / "pops" / "comedi";
  auto population = [&](const fs::path& pdir, const std::string& method, int members, int held_out) {
    PopulationRequest r;
    r.method = method;
    r.layout = plan.layout;
    r.preset = method == "mep" ? plan.mep_preset : plan.pop_preset;
    r.members = members;
    r.held_out = held_out;
    r.seed = method == "sp" ? 1 : method == "mep" ? 101 : 201;
    r.threads = plan.threads;
    r.matmul = plan.matmul;
    const Population p = TrainPopulation(pdir, r, fs::exists(pdir / "population_run.json"), o.log, o.tty);
    return json{{"members", p.members.size()}, {"pool", p.WithRole("pool").size()}};
  };
  stage("pop_sp", [&] { return population(sp_dir, "sp", plan.sp_members, plan.sp_held_out); });
  auto uses = [&](std::initializer_list<const char*> ms) {
    for (const char* m : ms)
      if (std::find(plan.methods.begin(), plan.methods.end(), m) != plan.methods.end()) return true;
    return false;
  };
  // The MEP population trains the MEP cooperator and the VAE; the VAE the latent methods.
  const bool need_vae = uses({"gamma", "goat", "minimax"}), need_mep = need_vae || uses({"mep"});
  if (need_mep) stage("pop_mep", [&] { return population(mep_dir, "mep", plan.mep_members, 0); });
  if (uses({"comedi"})) stage("pop_comedi", [&] { return population(comedi_dir, "comedi", plan.comedi_members, 0); });
  stage("gate", [&] {
    ThreadPool pool(2);
    json per = json::object();
    json out = json::object();
    int64_t extended = 0;
    for (int attempt = 0; attempt < 2; ++attempt) {
      const double sp = FinalsSelfPlay(LoadPopulation(sp_dir), 8, &pool, per);
      const double mep = need_mep ? FinalsSelfPlay(LoadPopulation(mep_dir), 8, &pool, per) : sp;
      out = {{"gate", plan.gate}, {"sp_finals", sp}, {"per_member", per}, {"attempt", attempt}};
      if (need_mep) out["mep_finals"] = mep;
      char buf[200];
      std::snprintf(buf, sizeof buf, "quality gate: SP finals %.1f, MEP finals %.1f in self-play (gate %.0f)\n", sp, mep,
                    plan.gate);
      log(buf);
      const bool pass = plan.gate <= 0 || (sp >= plan.gate && mep >= plan.gate);
      out["passed"] = pass;
      if (pass || attempt == 1 || plan.gate_steps <= 0) break;
      log("quality gate failed: training the populations on to " + std::to_string(plan.gate_steps) +
          " steps per member\n");
      ExtendPopulation(sp_dir, plan.gate_steps);
      population(sp_dir, "sp", plan.sp_members, plan.sp_held_out);
      if (need_mep) {
        ExtendPopulation(mep_dir, plan.gate_steps);
        population(mep_dir, "mep", plan.mep_members, 0);
      }
      extended = plan.gate_steps;
    }
    if (extended > 0) out["extended_to"] = extended;
    return out;
  });
  if (need_vae) stage("vae", [&] {
    if (!fs::exists(vae_dir / "vae.json")) {
      VaeConfig c = LoadVaeConfig(plan.vae_preset);
      if (plan.threads > 0) c.threads = plan.threads;
      const Population sp = LoadPopulation(sp_dir);
      CreateVae(vae_dir, LoadPopulation(mep_dir), &sp, c, 1, o.log);
    }
    VaeTrainOptions vo;
    vo.log = o.log;
    return json{{"selection", TrainVae(vae_dir, vo)}};
  });
  // BC proxies (bcrl): bc_train on the first half of each human game, bc_test on the second.
  const bool bcrl = uses({"bcrl"});
  const fs::path bc_train = dir / "bc" / "train" / "checkpoints" / "best", bc_test = dir / "bc" / "test" / "checkpoints" / "best";
  if (bcrl) {
    if (plan.human_data.empty()) throw InputError("bcrl needs human games of the layout (--human-data)");
    stage("bc", [&] {
      json out;
      for (const auto& [name, half] : {std::pair{"train", "first-half"}, {"test", "second-half"}}) {
        const fs::path run = dir / "bc" / name;
        if (fs::exists(run / "result.json")) {
          out[name] = json::parse(ReadAll((run / "result.json").string()));
          continue;
        }
        fs::remove_all(run);  // an interrupted BC run restarts (it takes seconds)
        BcOptions bo;
        bo.steps = half;
        bo.epochs = plan.bc_epochs;
        bo.seed = std::string(name) == "train" ? 1 : 2;
        out[name] = TrainBcRun(run, plan.human_data, plan.layout, "any", bo, o.log);
      }
      return out;
    });
  }
  // Cooperators.
  struct Run {
    std::string method;
    int seed;
    fs::path dir;
  };
  std::vector<Run> runs;
  for (const std::string& m : plan.methods) {
    const int n = m == "minimax" ? plan.minimax_seeds : plan.seeds;
    for (int k = 1; k <= n; ++k) runs.push_back({m, k, dir / "coop" / m / ("seed" + std::to_string(k))});
  }
  for (const Run& r : runs)
    stage("coop_" + r.method + "_seed" + std::to_string(r.seed), [&] {
      CooperatorSpec s;
      s.method = r.method;
      s.seed = static_cast<uint64_t>(r.seed);
      s.preset = plan.coop_preset;
      s.matmul = plan.matmul;
      s.eval_pools = {sp_dir.string()};
      s.eval_agents = {"greedy"};
      if (bcrl) s.eval_checkpoints = {{"bc_test", bc_test.string()}};
      if (r.method == "bcrl") s.partner = bc_train.string();
      if (r.method == "fcp") s.pool = sp_dir.string();
      if (r.method == "mep") s.pool = mep_dir.string();
      if (r.method == "comedi") s.pool = comedi_dir.string();
      s.vae = vae_dir.string();
      s.kappa = plan.kappa;
      const bool exists = fs::exists(r.dir / "run.json");
      const CooperatorResult res = TrainCooperator(r.dir, exists ? nullptr : &s, plan.threads, 0, o.log, o.tty);
      return json{{"iterations", res.iterations}, {"env_steps", res.env_steps}, {"checkpoint", res.checkpoint}};
    });
  // Evaluation of every final checkpoint against the held-out SP members and greedy.
  const json ev = stage("evaluate", [&] {
    const Population sp = LoadPopulation(sp_dir);
    std::vector<std::shared_ptr<PartnerPolicy>> partners = PopulationPartners(sp, "held_out", {"mid", "final"});
    partners.push_back(std::make_shared<ScriptedPartner>("greedy"));
    if (bcrl)
      partners.push_back(std::make_shared<NetworkPartner>(
          std::shared_ptr<agents::ActorNetwork>(agents::LoadCheckpoint(bc_test.string())), "bc_test"));
    std::vector<PartnerPolicy*> raw;
    for (auto& p : partners) raw.push_back(p.get());
    ThreadPool pool(2);
    json per_run = json::object();
    for (const Run& r : runs) {
      const RunDirectory run = RunDirectory::Open(r.dir);
      const std::string latest = run.Latest();
      std::shared_ptr<agents::ActorNetwork> actor(agents::LoadCheckpoint(latest));
      const ov::Layout L = ov::Layout::Load(plan.layout, ov::LayoutOptions{actor->config().old_dynamics});
      NetworkPartner agent(actor, r.method);
      const std::vector<PartnerEval> res =
          EvaluateWith(L, agent, raw, plan.eval_episodes, actor->config().horizon, 1000 + r.seed, &pool);
      json j = json::object();
      for (const PartnerEval& e : res) j[e.partner] = {{"mean", e.mean}, {"stderr", e.stderr_}};
      per_run[r.method + "/seed" + std::to_string(r.seed)] = {{"checkpoint", latest}, {"partners", j}};
    }
    return json{{"runs", per_run}};
  });
  // Aggregate: per method, mean ± s.e. over seeds of (a) the mean over the held-out SP partners,
  // (b) greedy and (c) bc_test when there is one.
  json methods = json::object();
  for (const std::string& m : plan.methods) {
    std::vector<double> held, greedy, bc;
    json seeds = json::array();
    for (const Run& r : runs) {
      if (r.method != m) continue;
      const json& p = ev["runs"][m + "/seed" + std::to_string(r.seed)]["partners"];
      double h = 0;
      int n = 0;
      for (auto it = p.begin(); it != p.end(); ++it)
        if (it.key() != "greedy" && it.key().rfind("bc_", 0) != 0) {
          h += it.value()["mean"].get<double>();
          ++n;
        }
      held.push_back(n ? h / n : 0.0);
      greedy.push_back(p.contains("greedy") ? p["greedy"]["mean"].get<double>() : 0.0);
      json seed = {{"seed", r.seed}, {"held_out", held.back()}, {"greedy", greedy.back()}, {"partners", p}};
      if (p.contains("bc_test")) {
        bc.push_back(p["bc_test"]["mean"].get<double>());
        seed["bc_test"] = bc.back();
      }
      seeds.push_back(seed);
    }
    const agents::Summary hs = agents::Summarize(held), gs = agents::Summarize(greedy);
    methods[m] = {{"held_out", {{"mean", hs.mean}, {"se", hs.stderr_}}},
                  {"greedy", {{"mean", gs.mean}, {"se", gs.stderr_}}},
                  {"seeds", seeds}};
    if (!bc.empty()) {
      const agents::Summary bs = agents::Summarize(bc);
      methods[m]["bc_test"] = {{"mean", bs.mean}, {"se", bs.stderr_}};
    }
  }
  const json results = {{"layout", plan.layout}, {"preset", plan.preset}, {"methods", methods},
                        {"stages_wall_s", walls}, {"gate", json::parse(ReadAll((dir / "stages" / "gate.json").string()))}};
  WriteAtomic(dir / "results.json", results.dump(2) + "\n");
  return results;
}

}  // namespace goat::training
