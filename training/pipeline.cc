#include "training/pipeline.h"

#include <algorithm>
#include <cmath>
#include <memory>

#include "agents/eval.h"
#include "game/check.h"
#include "game/files.h"
#include "training/bc.h"
#include "training/cooperator.h"
#include "training/evaluation.h"
#include "training/methods.h"
#include "training/population.h"
#include "training/run.h"
#include "training/self_play.h"
#include "training/vae.h"

namespace goat::training {
namespace fs = std::filesystem;
namespace ov = goat::overcooked;
using nlohmann::json;

// ---- The plan ----------------------------------------------------------------------------------------

namespace {

[[noreturn]] void BadPlan(const std::string& src, const std::string& key, const std::string& what) {
  throw InputError(src + ": key '" + key + "': " + what);
}

}  // namespace

PipelinePlan PipelinePlan::For(const std::string& layout, const std::string& preset) {
  if (preset.empty() || preset.find('/') != std::string::npos || preset.find('.') != std::string::npos)
    throw InputError("--preset: smoke, fast or paper, not " + preset);
  const fs::path file = fs::path(GOAT_PRESET_DIR) / ("pipeline_" + preset + ".json");
  if (!fs::exists(file)) throw InputError("--preset: smoke, fast or paper, not " + preset);
  const std::string src = file.string();
  const json j = json::parse(ReadAll(src), nullptr, false);
  if (j.is_discarded() || !j.is_object()) throw InputError(src + ": not a JSON object");
  PipelinePlan p;
  p.layout = layout;
  p.preset = preset;
  auto str = [&](const std::string& k, const json& v) {
    if (!v.is_string() || v.get<std::string>().empty()) BadPlan(src, k, "must be a non-empty string");
    return v.get<std::string>();
  };
  auto integer = [&](const std::string& k, const json& v, int64_t lo, int64_t hi) {
    if (!v.is_number_integer()) BadPlan(src, k, "must be an integer");
    const int64_t x = v.get<int64_t>();
    if (x < lo || x > hi) BadPlan(src, k, "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
    return x;
  };
  auto number = [&](const std::string& k, const json& v, double lo) {
    if (!v.is_number()) BadPlan(src, k, "must be a number");
    const double x = v.get<double>();
    if (!(x >= lo)) BadPlan(src, k, "must be >= " + std::to_string(lo));
    return x;
  };
  bool kappa_set = false;
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string& k = it.key();
    const json& v = it.value();
    if (k == "description") str(k, v);
    else if (k == "pop_preset") p.pop_preset = str(k, v);
    else if (k == "mep_preset") p.mep_preset = str(k, v);
    else if (k == "coop_preset") p.coop_preset = str(k, v);
    else if (k == "vae_preset") p.vae_preset = str(k, v);
    else if (k == "sp_members") p.sp_members = static_cast<int>(integer(k, v, 1, 1000));
    else if (k == "sp_validation") p.sp_validation = static_cast<int>(integer(k, v, 0, 1000));
    else if (k == "sp_held_out") p.sp_held_out = static_cast<int>(integer(k, v, 0, 1000));
    else if (k == "mep_members") p.mep_members = static_cast<int>(integer(k, v, 2, 1000));
    else if (k == "mep_held_out") p.mep_held_out = static_cast<int>(integer(k, v, 0, 1000));
    else if (k == "comedi_members") p.comedi_members = static_cast<int>(integer(k, v, 2, 1000));
    else if (k == "seeds") p.seeds = static_cast<int>(integer(k, v, 1, 100));
    else if (k == "seeds_per_method") {
      if (!v.is_object()) BadPlan(src, k, "must be an object of method: seeds");
      for (auto m = v.begin(); m != v.end(); ++m) {
        Method(m.key());
        p.seeds_per_method[m.key()] = static_cast<int>(integer(k + "." + m.key(), m.value(), 1, 100));
      }
    } else if (k == "kappa") {
      if (!v.is_object() || !v.contains("default")) BadPlan(src, k, "must be an object of layout: κ with a default");
      p.kappa = number(k + ".default", v["default"], 0);
      if (v.contains(layout)) p.kappa = number(k + "." + layout, v[layout], 0);
      kappa_set = true;
    } else if (k == "eval_episodes") p.eval_episodes = static_cast<int>(integer(k, v, 1, 100000));
    else if (k == "gate") p.gate = number(k, v, 0);
    else if (k == "gate_steps") p.gate_steps = integer(k, v, 0, int64_t{1} << 40);
    else if (k == "bc_epochs") p.bc_epochs = static_cast<int>(integer(k, v, 1, 100000));
    else if (k == "coop_init_steps") p.coop_init_steps = integer(k, v, 0, int64_t{1} << 40);
    else BadPlan(src, k, "unknown key");
  }
  for (const char* k : {"pop_preset", "mep_preset", "coop_preset", "vae_preset"})
    if (!j.contains(k)) BadPlan(src, k, "missing");
  if (!kappa_set) BadPlan(src, "kappa", "missing");
  if (p.sp_validation + p.sp_held_out >= p.sp_members) BadPlan(src, "sp_members", "must leave pool members");
  if (p.mep_held_out >= p.mep_members) BadPlan(src, "mep_members", "must leave pool members");
  return p;
}

int PipelinePlan::SeedsOf(const std::string& method) const {
  const auto it = seeds_per_method.find(method);
  return it == seeds_per_method.end() ? seeds : it->second;
}

namespace {

json PlanJson(const PipelinePlan& p) {
  return {{"layout", p.layout},         {"preset", p.preset},           {"pop_preset", p.pop_preset},
          {"mep_preset", p.mep_preset}, {"coop_preset", p.coop_preset}, {"vae_preset", p.vae_preset},
          {"sp_members", p.sp_members}, {"sp_validation", p.sp_validation}, {"sp_held_out", p.sp_held_out},
          {"mep_members", p.mep_members}, {"mep_held_out", p.mep_held_out},
          {"comedi_members", p.comedi_members}, {"seeds", p.seeds},   {"seeds_per_method", p.seeds_per_method},
          {"kappa", p.kappa},           {"eval_episodes", p.eval_episodes},
          {"gate", p.gate},             {"gate_steps", p.gate_steps},   {"methods", p.methods},
          {"human_data", p.human_data}, {"bc_epochs", p.bc_epochs}, {"coop_init_steps", p.coop_init_steps}};
}

bool Uses(const PipelinePlan& p, PartnerSource s, const std::string& population = "") {
  for (const std::string& m : p.methods) {
    const MethodInfo& mi = Method(m);
    if (mi.source == s && (population.empty() || mi.pool_population == population)) return true;
  }
  return false;
}

struct Needs {
  bool mep, comedi, vae, bc;
};
Needs NeedsOf(const PipelinePlan& p) {
  Needs n;
  n.vae = Uses(p, PartnerSource::kVae);
  n.mep = n.vae || Uses(p, PartnerSource::kPool, "mep") || p.mep_held_out > 0;
  n.comedi = Uses(p, PartnerSource::kPool, "comedi");
  n.bc = Uses(p, PartnerSource::kBcProxy) || !p.human_data.empty();
  return n;
}

PopulationRequest PopRequest(const PipelinePlan& plan, const std::string& method) {
  PopulationRequest r;
  r.method = method;
  r.layout = plan.layout;
  r.preset = method == "mep" ? plan.mep_preset : plan.pop_preset;
  r.members = method == "sp" ? plan.sp_members : method == "mep" ? plan.mep_members : plan.comedi_members;
  r.held_out = method == "sp" ? plan.sp_held_out : method == "mep" ? plan.mep_held_out : 0;
  r.validation = method == "sp" ? plan.sp_validation : 0;
  r.seed = method == "sp" ? 1 : method == "mep" ? 101 : 201;
  r.threads = plan.threads;
  r.matmul = plan.matmul;
  return r;
}

std::string CoopStage(const std::string& method, int seed) { return "coop_" + method + "_seed" + std::to_string(seed); }

int MaxSeeds(const PipelinePlan& p) {
  int n = 0;
  for (const std::string& m : p.methods) n = std::max(n, p.SeedsOf(m));
  return n;
}

}  // namespace

std::vector<std::string> PipelineStages(const PipelinePlan& plan) {
  const Needs n = NeedsOf(plan);
  std::vector<std::string> s;
  // As RunOvercookedPipeline names them: one per unit, then the population (one stage for MEP).
  auto population = [&](const std::string& method) {
    const PopulationJob job{PopRequest(plan, method), TrainConfig{}};
    if (job.units() > 1)
      for (int k = 0; k < job.units(); ++k) s.push_back("pop_" + method + "_" + job.unit_name(k));
    s.push_back("pop_" + method);
  };
  population("sp");
  if (n.mep) population("mep");
  if (n.comedi) population("comedi");
  if (n.vae) s.push_back("vae");
  if (n.bc) s.push_back("bc");
  if (plan.coop_init_steps > 0)
    for (int k = 1; k <= MaxSeeds(plan); ++k) s.push_back("coop_init_seed" + std::to_string(k));
  for (const std::string& m : plan.methods)
    for (int k = 1; k <= plan.SeedsOf(m); ++k) s.push_back(CoopStage(m, k));
  return s;
}

double TestPartnerMean(const json& partners) {
  double h = 0;
  int n = 0;
  for (auto it = partners.begin(); it != partners.end(); ++it)
    if (it.key() != "greedy" && it.key().rfind("bc_", 0) != 0) {
      h += it.value()["mean"].get<double>();
      ++n;
    }
  return n ? h / n : 0.0;
}

std::string ShareProblems(const json& ev) {
  std::string out;
  char b[160];
  for (const char* p : {"self", "stay", "random"}) {
    if (!ev.contains("probes") || !ev["probes"].contains(p)) {
      out += std::string(out.empty() ? "" : "; ") + "no evaluation with " + p;
      continue;
    }
    const json& e = ev["probes"][p];
    if (e.value("agent_deliveries", 0.0) <= 0) {
      std::snprintf(b, sizeof b, "delivers no soup with %s (return %.1f)", p, e["mean"].get<double>());
      out += std::string(out.empty() ? "" : "; ") + b;
    }
  }
  if (ev.contains("test") && ev["test"].contains("greedy")) {
    const json& g = ev["test"]["greedy"];
    const double a = g.value("agent_deliveries", 0.0), q = g.value("partner_deliveries", 0.0);
    if (a + q <= 0 || a < (a + q) / 3) {
      std::snprintf(b, sizeof b, "delivers %.2f of the team's %.2f soups with greedy (less than a third)", a, a + q);
      out += std::string(out.empty() ? "" : "; ") + b;
    }
  }
  return out;
}

// ---- The pipeline ----------------------------------------------------------------------------------

json RunOvercookedPipeline(const fs::path& dir, const PipelinePlan& plan_in, const PipelineOptions& o) {
  auto log = [&](const std::string& s) {
    if (o.log) o.log(s);
  };
  PipelinePlan plan = plan_in;
  for (const std::string& m : plan.methods) Method(m);
  if (Uses(plan, PartnerSource::kBcProxy) && plan.human_data.empty())
    throw InputError("bcrl needs human games of the layout (--human-data)");
  const fs::path plan_file = dir / "pipeline.json";
  if (fs::exists(plan_file)) {
    const json saved = json::parse(ReadAll(plan_file.string()), nullptr, false);
    if (saved.is_discarded() || saved.value("layout", "") != plan.layout || saved.value("preset", "") != plan.preset)
      throw InputError(dir.string() + " holds a pipeline for another layout or preset (" + plan_file.string() + ")");
    // The stored plan decides what the members and the test set are; methods may be added.
    for (const char* k : {"sp_members", "sp_validation", "sp_held_out", "mep_members", "mep_held_out"})
      if (saved.contains(k) && saved[k] != PlanJson(plan)[k])
        throw InputError(plan_file.string() + ": '" + k + "' is " + saved[k].dump() +
                         " there; a pipeline's populations cannot change (use another --out)");
    if (plan.human_data.empty()) plan.human_data = saved.value("human_data", "");
    std::vector<std::string> methods = saved.value("methods", std::vector<std::string>{});
    for (const std::string& m : plan.methods)
      if (std::find(methods.begin(), methods.end(), m) == methods.end()) methods.push_back(m);
    if (!plan_in.methods.empty()) plan.methods = methods;
    WriteAtomic(plan_file, PlanJson(plan).dump(2) + "\n");
  } else {
    ov::Layout::Load(plan.layout);  // a bad layout fails before anything is written
    fs::create_directories(dir / "stages");
    WriteAtomic(plan_file, PlanJson(plan).dump(2) + "\n");
  }
  const Needs need = NeedsOf(plan);
  StageRunner runner(dir, o.stop, o.log);
  const std::vector<std::string> planned = PipelineStages(plan);
  runner.Plan(planned);
  const fs::path sp_dir = dir / "pops" / "sp", mep_dir = dir / "pops" / "mep", comedi_dir = dir / "pops" / "comedi";
  const fs::path vae_dir = dir / "vae";
  const fs::path bc_train = dir / "bc" / "train" / "checkpoints" / "best", bc_test = dir / "bc" / "test" / "checkpoints" / "best";
  json results;
  try {
    // Populations: one stage per unit (an SP seed, a CoMeDi convention, the MEP population), then
    // the population file. A unit keeps its members and its run's curve.
    // population.json, and the finals' self-play (the quality gate's figure).
    auto assemble = [&](const fs::path& pdir, const PopulationJob& job) {
      const Population p = AssemblePopulation(pdir, job);
      json per = json::object();
      ThreadPool pool(2);
      const double finals = FinalsSelfPlay(p, 8, &pool, per);
      return json{{"members", p.members.size()}, {"pool", p.WithRole("pool").size()},
                  {"finals_self_play", finals}, {"per_member", per}};
    };
    auto population = [&](const fs::path& pdir, const std::string& method, const std::string& stage) {
      const std::string rel = pdir.lexically_relative(dir).generic_string();
      const PopulationJob job = OpenPopulation(pdir, PopRequest(plan, method), fs::exists(pdir / "population_run.json"));
      for (int k = 0; k < job.units(); ++k) {
        const std::string unit = job.unit_name(k);
        const std::string name = job.units() == 1 ? stage : stage + "_" + unit;
        StageManifest m;
        m.roots = {rel + "/runs/" + unit, rel + "/members"};
        m.keep = {rel + "/runs/" + unit + "/run.json", rel + "/runs/" + unit + "/metrics.jsonl", rel + "/members/*"};
        runner.Run(name, m, [&] {
          PopulationUnitOptions uo;
          uo.log = o.log;
          uo.tty = o.tty;
          uo.stop = o.stop;
          uo.keep = DriveOptions::Keep::kActors;
          uo.gate = plan.gate;
          uo.gate_steps = plan.gate_steps;
          json rec = TrainPopulationUnit(pdir, job, k, uo);
          if (job.units() == 1) rec.update(assemble(pdir, job));
          return rec;
        });
      }
      if (job.units() > 1) runner.Run(stage, StageManifest{}, [&] { return assemble(pdir, job); });
    };
    population(sp_dir, "sp", "pop_sp");
    if (need.mep) population(mep_dir, "mep", "pop_mep");
    if (need.comedi) population(comedi_dir, "comedi", "pop_comedi");
    if (need.vae)
      runner.Run("vae",
                 StageManifest{{"vae"}, {"vae/vae.json", "vae/selection.json", "vae/metrics.jsonl", "vae/models/*"}},
                 [&] {
                   const Population sp = LoadPopulation(sp_dir), mep = LoadPopulation(mep_dir);
                   if (!fs::exists(vae_dir / "vae.json")) {
                     VaeConfig c = LoadVaeConfig(plan.vae_preset);
                     if (plan.threads > 0) c.threads = plan.threads;
                     CreateVae(vae_dir, mep, &sp, c, 1, o.log);
                   } else if (!fs::exists(vae_dir / "dataset.bin")) {
                     RebuildVaeDataset(vae_dir, mep, &sp, o.log);
                   }
                   VaeTrainOptions vo;
                   vo.log = o.log;
                   vo.stop = o.stop;
                   const json sel = TrainVae(vae_dir, vo);
                   const double k = SelectedKappa(vae_dir, plan.kappa);
                   json out = {{"selection", sel}};
                   if (k >= 0) out["kappa"] = {{"asked", plan.kappa}, {"used", k}, {"epoch", sel["kappa"][KappaLabel(k)]["epoch"]}};
                   return out;
                 });
    // BC proxies (bcrl): bc_train on the first half of each human game, bc_test on the second.
    if (need.bc)
      runner.Run("bc",
                 StageManifest{{"bc"},
                               {"bc/*/run.json", "bc/*/result.json", "bc/*/metrics.jsonl", "bc/*/checkpoints/best/*"}},
                 [&] {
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

    // Evaluation sets, fixed before any cooperator trains.
    std::vector<std::shared_ptr<PartnerPolicy>> test, validation, probes;
    {
      const Population sp = LoadPopulation(sp_dir);
      for (auto& p : PopulationPartners(sp, "held_out", {"mid", "final"})) test.push_back(p);
      for (auto& p : PopulationPartners(sp, "validation", {"mid", "final"})) validation.push_back(p);
      if (need.mep)
        for (auto& p : PopulationPartners(LoadPopulation(mep_dir), "held_out", {"mid", "final"})) test.push_back(p);
      if (need.bc)
        test.push_back(std::make_shared<NetworkPartner>(
            std::shared_ptr<agents::ActorNetwork>(agents::LoadCheckpoint(bc_test.string())), "bc_test"));
      test.push_back(std::make_shared<ScriptedPartner>("greedy"));
      probes.push_back(std::make_shared<ScriptedPartner>("stay"));
      probes.push_back(std::make_shared<ScriptedPartner>("random"));
    }
    auto evaluate = [&](const fs::path& run_dir, uint64_t seed) {
      const RunDirectory run = RunDirectory::Open(run_dir);
      const std::string latest = run.Latest();
      std::shared_ptr<agents::ActorNetwork> actor(agents::LoadCheckpoint(latest));
      const ov::Layout L = ov::Layout::Load(plan.layout, ov::LayoutOptions{actor->config().old_dynamics});
      NetworkPartner agent(actor, "agent");
      ThreadPool pool(2);
      auto set = [&](const std::vector<std::shared_ptr<PartnerPolicy>>& ps, bool self) {
        std::vector<PartnerPolicy*> raw;
        for (auto& p : ps) raw.push_back(p.get());
        if (self) raw.push_back(&agent);
        json j = json::object();
        if (raw.empty()) return j;
        for (const PartnerEval& e : EvaluateWith(L, agent, raw, plan.eval_episodes, actor->config().horizon, 1000 + seed, &pool))
          j[e.partner == "agent" ? std::string("self") : e.partner] = {
              {"mean", e.mean},
              {"stderr", e.stderr_},
              {"agent_deliveries", e.agent_deliveries},
              {"partner_deliveries", e.partner_deliveries},
              {"agent_pottings", e.agent_pottings},
              {"partner_pottings", e.partner_pottings}};
        return j;
      };
      return json{{"checkpoint", fs::path(latest).lexically_relative(dir).generic_string()},
                  {"episodes_per_seat", plan.eval_episodes},
                  {"test", set(test, false)},
                  {"validation", set(validation, false)},
                  {"probes", set(probes, true)},
                  {"protocol", "final checkpoint, stochastic actions, both seats, " +
                                   std::to_string(actor->config().horizon) + "-step episodes, " +
                                   (actor->config().old_dynamics ? "old" : "new") + " dynamics"}};
    };
    // The cooperators' self-play start (one per seed, shared by every method's seed k).
    auto init_dir = [&](int k) { return dir / "coop_init" / ("seed" + std::to_string(k)); };
    if (plan.coop_init_steps > 0)
      for (int k = 1; k <= MaxSeeds(plan); ++k) {
        const std::string rel = init_dir(k).lexically_relative(dir).generic_string();
        StageManifest m;
        m.roots = {rel};
        m.keep = {rel + "/run.json", rel + "/metrics.jsonl", rel + "/checkpoints/latest",
                  rel + "/checkpoints/it_*/model.safetensors", rel + "/checkpoints/it_*/config.json",
                  rel + "/checkpoints/it_*/trainer.json"};
        runner.Run("coop_init_seed" + std::to_string(k), m, [&] {
          TrainConfig c = LoadTrainConfig(plan.coop_preset);
          if (!plan.matmul.empty()) c.matmul = plan.matmul;
          if (plan.threads > 0) c.threads = plan.threads;
          c.solo_envs = 0;
          c.env_steps = plan.coop_init_steps;
          const uint64_t seed = 5000 + static_cast<uint64_t>(k);
          const bool exists = fs::exists(init_dir(k) / "run.json");
          RunDirectory run = exists ? RunDirectory::Open(init_dir(k))
                                    : RunDirectory::Create(init_dir(k), json{{"command", "train sp"},
                                                                             {"purpose", "the cooperators' self-play start"},
                                                                             {"layout", plan.layout},
                                                                             {"seed", seed},
                                                                             {"preset", plan.coop_preset},
                                                                             {"config", json::parse(TrainConfigJson(c))}});
          SelfPlayTrainer trainer(run.config(), plan.layout, seed);
          DriveOptions d;
          d.resume = exists;
          d.log = o.log;
          d.tty = o.tty;
          d.stop = o.stop;
          d.keep = DriveOptions::Keep::kLatest;
          d.eval_partners = {{"self", nullptr}};
          const DriveResult res = Drive(run, trainer, d);
          return json{{"env_steps", res.env_steps},
                      {"checkpoint", fs::path(res.checkpoint).lexically_relative(dir).generic_string()}};
        });
      }
    for (const std::string& method : plan.methods) {
      const MethodInfo& mi = Method(method);
      for (int k = 1; k <= plan.SeedsOf(method); ++k) {
        const fs::path run_dir = dir / "coop" / method / ("seed" + std::to_string(k));
        const std::string rel = run_dir.lexically_relative(dir).generic_string();
        StageManifest m;
        m.roots = {rel};
        m.keep = {rel + "/run.json",         rel + "/metrics.jsonl",      rel + "/latents.safetensors",
                  rel + "/evaluation.json",  rel + "/checkpoints/latest", rel + "/checkpoints/it_*/model.safetensors",
                  rel + "/checkpoints/it_*/config.json", rel + "/checkpoints/it_*/trainer.json"};
        runner.Run(CoopStage(method, k), m, [&] {
          CooperatorSpec s;
          s.method = method;
          s.seed = static_cast<uint64_t>(k);
          s.preset = plan.coop_preset;
          s.matmul = plan.matmul;
          s.eval_pools = {sp_dir.string()};
          s.eval_role = "validation";
          s.eval_agents = {"greedy"};
          if (mi.source == PartnerSource::kBcProxy) s.partner = bc_train.string();
          if (mi.source == PartnerSource::kPool)
            s.pool = (mi.pool_population == "sp" ? sp_dir : mi.pool_population == "mep" ? mep_dir : comedi_dir).string();
          s.vae = vae_dir.string();
          s.kappa = plan.kappa;
          if (plan.coop_init_steps > 0) s.init_actor = RunDirectory::Open(init_dir(k)).Latest();
          CooperatorRunOptions ro;
          ro.threads = plan.threads;
          ro.log = o.log;
          ro.tty = o.tty;
          ro.stop = o.stop;
          ro.keep = DriveOptions::Keep::kLatest;
          const bool exists = fs::exists(run_dir / "run.json");
          const CooperatorResult res = TrainCooperator(run_dir, exists ? nullptr : &s, ro);
          CompactMetrics(run_dir);
          const json ev = evaluate(run_dir, static_cast<uint64_t>(k));
          WriteAtomic(run_dir / "evaluation.json", ev.dump(2) + "\n");
          // Only the final checkpoint's actor stays (the manifest drops the optimiser state).
          return json{{"iterations", res.iterations}, {"env_steps", res.env_steps},
                      {"checkpoint", fs::path(res.checkpoint).lexically_relative(dir).generic_string()},
                      {"test_mean", TestPartnerMean(ev["test"])}};
        });
      }
    }
  } catch (const Stopped& s) {
    std::vector<std::string> remaining;
    for (const std::string& n : planned)
      if (!runner.Done(n)) remaining.push_back(n);
    log(std::string(s.what()) + "; " + std::to_string(remaining.size()) + " of " + std::to_string(planned.size()) +
        " stages left (run the same command again to continue)\n");
    return json{{"stopped", true}, {"at", s.what()}, {"remaining", remaining}, {"stages_wall_s", runner.walls()}};
  }

  // Aggregate: per method, mean ± s.e. over seeds of (a) the mean over the test network partners,
  // (b) greedy, (c) bc_test when there is one, (d) the validation partners' mean; every partner.
  json methods = json::object();
  for (const std::string& m : plan.methods) {
    std::vector<double> held, greedy, bc, val;
    json seeds = json::array();
    for (int k = 1; k <= plan.SeedsOf(m); ++k) {
      const json ev = json::parse(ReadAll((dir / "coop" / m / ("seed" + std::to_string(k)) / "evaluation.json").string()));
      const json& p = ev["test"];
      held.push_back(TestPartnerMean(p));
      greedy.push_back(p.contains("greedy") ? p["greedy"]["mean"].get<double>() : 0.0);
      if (!ev["validation"].empty()) val.push_back(TestPartnerMean(ev["validation"]));
      json seed = {{"seed", k},     {"held_out", held.back()}, {"greedy", greedy.back()},
                   {"partners", p}, {"validation", ev["validation"]}, {"probes", ev["probes"]}};
      if (p.contains("bc_test")) {
        bc.push_back(p["bc_test"]["mean"].get<double>());
        seed["bc_test"] = bc.back();
      }
      seeds.push_back(seed);
    }
    const agents::Summary hs = agents::Summarize(held), gs = agents::Summarize(greedy);
    methods[m] = {{"label", Method(m).label},
                  {"held_out", {{"mean", hs.mean}, {"se", hs.stderr_}}},
                  {"greedy", {{"mean", gs.mean}, {"se", gs.stderr_}}},
                  {"seeds", seeds}};
    if (!bc.empty()) {
      const agents::Summary bs = agents::Summarize(bc);
      methods[m]["bc_test"] = {{"mean", bs.mean}, {"se", bs.stderr_}};
    }
    if (!val.empty()) {
      const agents::Summary vs = agents::Summarize(val);
      methods[m]["validation"] = {{"mean", vs.mean}, {"se", vs.stderr_}};
    }
  }
  // The quality gate as the populations' finals played themselves.
  auto stage_json = [&](const std::string& n) {
    return json::parse(ReadAll((dir / "stages" / (n + ".json")).string()), nullptr, false);
  };
  json gate = {{"gate", plan.gate}};
  bool passed = true;
  for (const auto& [key, stage] : {std::pair{"sp_finals", "pop_sp"}, {"mep_finals", "pop_mep"}}) {
    const json j = stage_json(stage);
    if (j.is_discarded() || !j.contains("finals_self_play")) continue;
    gate[key] = j["finals_self_play"];
    for (auto it = j["per_member"].begin(); it != j["per_member"].end(); ++it) gate["per_member"][it.key()] = it.value();
    passed = passed && (plan.gate <= 0 || j["finals_self_play"].get<double>() >= plan.gate);
  }
  gate["passed"] = passed;
  results = {{"layout", plan.layout}, {"preset", plan.preset}, {"methods", methods},
             {"stages_wall_s", runner.walls()}, {"gate", gate}};
  WriteAtomic(dir / "results.json", results.dump(2) + "\n");
  return results;
}

}  // namespace goat::training
