// goat train pop: a partner population (algorithms §2.2) — independent self-play seeds (FCP's
// pool) or MEP — trained into --out, then init / mid / final extracted per member.
// goat train coop: a cooperator against a population's pool (§2.3: FCP, MEP, CoMeDi baselines),
// evaluated against held-out members and scripted agents.
#include <unistd.h>

#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "game/check.h"
#include "training/population.h"
#include "training/run.h"
#include "training/self_play.h"

namespace goat::cli {

namespace {

struct PopArgs {
  training::PopulationRequest request;
  std::string out;
  bool resume = false;
};

int RunTrainPop(const PopArgs& a) {
  const training::Population p = training::TrainPopulation(
      a.out, a.request, a.resume, [](const std::string& line) { std::fputs(line.c_str(), stderr); },
      isatty(STDERR_FILENO));
  nlohmann::json members = nlohmann::json::array();
  for (const training::PopulationMember& m : p.members)
    members.push_back({{"name", m.name}, {"role", m.role}, {"env_steps", m.env_steps}, {"logged_return", m.logged_return}});
  std::printf("%s\n", nlohmann::json{{"population", a.out}, {"method", p.method}, {"layout", p.layout},
                                     {"pool", p.WithRole("pool").size()}, {"held_out", p.WithRole("held_out").size()},
                                     {"members", members}}
                          .dump()
                          .c_str());
  return 0;
}

struct CoopArgs {
  std::string pool;                     // population directory
  std::string method;                   // default: fcp for an sp population, else its method
  std::string preset = "fast";
  uint64_t seed = 1;
  std::string out;
  bool resume = false;
  int64_t iterations = 0;
  int threads = 0;
  std::string matmul;
  std::vector<std::string> eval_pools;   // populations whose held-out mid/final members evaluate
  std::vector<std::string> eval_agents;  // scripted specs, e.g. greedy
};

std::string DefaultMethod(const std::string& population_method) {
  return population_method == "sp" ? "fcp" : population_method;
}

int RunTrainCoop(const CoopArgs& a) {
  namespace fs = std::filesystem;
  const fs::path dir = a.out;
  training::RunDirectory run = [&] {
    if (a.resume) return training::RunDirectory::Open(dir);
    if (a.pool.empty()) throw InputError("--pool: a population directory is required");
    const training::Population pool = training::LoadPopulation(a.pool);
    training::TrainConfig cfg = training::LoadTrainConfig(a.preset);
    if (!a.matmul.empty()) cfg.matmul = a.matmul;
    nlohmann::json eval_pools = nlohmann::json::array();
    for (const std::string& e : a.eval_pools) {
      const training::Population ep = training::LoadPopulation(e);
      if (ep.layout != pool.layout)
        throw InputError("--eval-pool " + e + ": layout " + ep.layout + ", the pool's is " + pool.layout);
      eval_pools.push_back(fs::absolute(e).string());
    }
    for (const std::string& spec : a.eval_agents) training::ScriptedPartner check(spec);
    size_t held_out = pool.WithRole("held_out").size();
    for (const std::string& e : a.eval_pools) held_out += training::LoadPopulation(e).WithRole("held_out").size();
    if (held_out == 0 && a.eval_agents.empty())
      throw InputError("no evaluation partners: give --eval-pool (a population with held-out members) or --eval-agent");
    const std::string method = a.method.empty() ? DefaultMethod(pool.method) : a.method;
    nlohmann::json r = {{"command", "train coop"}, {"method", method},
                        {"layout", pool.layout},   {"seed", a.seed},
                        {"preset", a.preset},      {"pool", fs::absolute(a.pool).string()},
                        {"eval_pools", eval_pools}, {"eval_agents", a.eval_agents},
                        {"config", nlohmann::json::parse(training::TrainConfigJson(cfg))}};
    return training::RunDirectory::Create(dir, r);
  }();
  const nlohmann::json& info = run.info();
  if (info.value("command", "") != "train coop") throw InputError(dir.string() + ": not a cooperator run");
  training::TrainConfig cfg = run.config();
  if (a.threads > 0) cfg.threads = a.threads;
  if (!a.matmul.empty() && a.matmul != cfg.matmul)
    throw InputError("--matmul " + a.matmul + ": the run trains with \"" + cfg.matmul + "\"");
  const training::Population pool = training::LoadPopulation(info["pool"].get<std::string>());
  auto partners = training::PopulationPartners(pool, "pool");
  if (partners.empty()) throw InputError(pool.dir.string() + ": the population has no pool members");
  std::vector<training::EvalPartner> eval;
  auto add_held_out = [&](const training::Population& p) {
    for (auto& m : training::PopulationPartners(p, "held_out", {"mid", "final"})) eval.push_back({m->name(), m});
  };
  add_held_out(pool);
  for (const auto& e : info["eval_pools"]) {
    const training::Population ep = training::LoadPopulation(e.get<std::string>());
    if (ep.dir != pool.dir) add_held_out(ep);
  }
  for (const auto& spec : info["eval_agents"]) {
    const std::string s = spec.get<std::string>();
    eval.push_back({s, std::make_shared<training::ScriptedPartner>(s)});
  }
  if (eval.empty())
    throw InputError("no evaluation partners: give --eval-pool (a population with held-out members) or --eval-agent");
  training::PoolOptions po;
  po.algorithm = info["method"].get<std::string>();
  po.id_planes = cfg.policy_id_planes;
  training::PoolTrainer trainer(cfg, info["layout"].get<std::string>(), info["seed"].get<uint64_t>(), partners, po);
  training::DriveOptions o;
  o.iterations = a.iterations;
  o.resume = a.resume;
  o.tty = isatty(STDERR_FILENO);
  o.log = [](const std::string& line) { std::fputs(line.c_str(), stderr); };
  o.eval_partners = eval;
  const training::DriveResult res = training::Drive(run, trainer, o);
  nlohmann::json names = nlohmann::json::array();
  for (const auto& e : eval) names.push_back(e.name);
  std::printf("%s\n", nlohmann::json{{"run", dir.string()}, {"method", po.algorithm}, {"pool", partners.size()},
                                     {"eval_partners", names}, {"iterations", res.iteration},
                                     {"env_steps", res.env_steps}, {"checkpoint", res.checkpoint}}
                          .dump()
                          .c_str());
  return 0;
}

}  // namespace

void RegisterTrainCoop(CLI::App& train, std::function<int()>& runner) {
  auto a = std::make_shared<CoopArgs>();
  CLI::App* c = train.add_subcommand(
      "coop", "A cooperator against a population's pool (FCP, MEP, CoMeDi baselines; algorithms 2.3): partner and seat "
              "drawn per environment and episode, critic with policy-id planes; evaluated against held-out members");
  c->add_option("--pool", a->pool, "population directory (goat train pop) whose pool members are the partners");
  c->add_option("--method", a->method, "name recorded in the checkpoints (default: fcp for an sp population, else its method)");
  c->add_option("--preset", a->preset, "cooperator preset (fast, paper, smoke) or JSON file")->capture_default_str();
  c->add_option("--seed", a->seed, "run seed")->capture_default_str();
  c->add_option("--out", a->out, "run directory")->required();
  c->add_flag("--resume", a->resume, "continue the run in --out from its newest checkpoint");
  c->add_option("--iterations", a->iterations, "stop after this many more iterations")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
  c->add_option("--threads", a->threads, "threads (default: the preset's)")->check(CLI::Range(1, 256));
  c->add_option("--matmul", a->matmul, "convolution products: fp32 or bf16 (default: the preset's)")
      ->check(CLI::IsMember({"fp32", "bf16"}));
  c->add_option("--eval-pool", a->eval_pools,
                "population whose held-out mid/final members evaluate the cooperator (repeatable; the pool's own "
                "held-out members always do)");
  c->add_option("--eval-agent", a->eval_agents, "scripted evaluation partner, e.g. greedy (repeatable)");
  runner = [a, c] { return c->parsed() ? RunTrainCoop(*a) : -1; };
}

void RegisterTrainPop(CLI::App& train, std::function<int()>& runner) {
  auto a = std::make_shared<PopArgs>();
  CLI::App* p = train.add_subcommand(
      "pop", "A partner population: self-play seeds (FCP pool) or MEP; runs under --out/runs, members under "
             "--out/members, index in --out/population.json");
  p->add_option("--method", a->request.method, "sp (independent self-play seeds) or mep (maximum-entropy population)")
      ->capture_default_str()->check(CLI::IsMember({"sp", "mep"}));
  p->add_option("--layout", a->request.layout, "layout (bundled name)");
  p->add_option("--preset", a->request.preset, "population preset (fast_sp, paper_sp, smoke_sp) or JSON file")
      ->capture_default_str();
  p->add_option("--members", a->request.members, "sp: seeds; mep: members N")->capture_default_str()
      ->check(CLI::Range(1, 64));
  p->add_option("--held-out", a->request.held_out,
                 "sp: the last seeds kept out of the pool for evaluation (default 1; mep: 0)")
      ->check(CLI::Range(0, 63));
  p->add_option("--alpha", a->request.alpha, "mep: population-entropy weight")->capture_default_str()
      ->check(CLI::Range(0.0, 10.0));
  p->add_option("--seed", a->request.seed, "seed (sp: the first member's)")->capture_default_str();
  p->add_option("--out", a->out, "population directory")->required();
  p->add_flag("--resume", a->resume, "continue the population in --out (its runs resume from their checkpoints)");
  p->add_option("--threads", a->request.threads, "threads (default: the preset's)")->check(CLI::Range(1, 256));
  p->add_option("--matmul", a->request.matmul, "convolution products: fp32 or bf16 (default: the preset's)")
      ->check(CLI::IsMember({"fp32", "bf16"}));
  runner = [a, p] { return p->parsed() ? RunTrainPop(*a) : -1; };
}

}  // namespace goat::cli
