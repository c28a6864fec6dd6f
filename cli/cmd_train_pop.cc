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
#include "training/pipeline.h"
#include "training/population.h"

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
  training::CooperatorSpec spec;
  std::string out;
  bool resume = false;
  int64_t iterations = 0;
  int threads = 0;
};

int RunTrainCoop(const CoopArgs& a) {
  if (a.resume && !a.spec.matmul.empty())
    throw InputError("--matmul: part of the run's config; start a new run to change it");
  training::CooperatorSpec spec = a.spec;
  if (!a.resume && spec.method.empty() && !spec.pool.empty()) {
    // fcp for a self-play population, else the population's own method.
    const std::string m = training::LoadPopulation(spec.pool).method;
    spec.method = m == "sp" ? "fcp" : m;
  }
  const training::CooperatorResult r = training::TrainCooperator(
      a.out, a.resume ? nullptr : &spec, a.threads, a.iterations,
      [](const std::string& line) { std::fputs(line.c_str(), stderr); }, isatty(STDERR_FILENO));
  std::printf("%s\n", nlohmann::json{{"run", a.out}, {"method", r.method}, {"pool", r.pool},
                                     {"eval_partners", r.eval_partners}, {"iterations", r.iterations}, {"env_steps", r.env_steps},
                                     {"checkpoint", r.checkpoint}}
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
  c->add_option("--pool", a->spec.pool, "population directory (goat train pop) whose pool members are the partners");
  c->add_option("--method", a->spec.method,
                "name recorded in the checkpoints (default: fcp for an sp population, else its method)");
  c->add_option("--preset", a->spec.preset, "cooperator preset (fast, paper, smoke) or JSON file")->capture_default_str();
  c->add_option("--seed", a->spec.seed, "run seed")->capture_default_str();
  c->add_option("--out", a->out, "run directory")->required();
  c->add_flag("--resume", a->resume, "continue the run in --out from its newest checkpoint");
  c->add_option("--iterations", a->iterations, "stop after this many more iterations")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
  c->add_option("--threads", a->threads, "threads (default: the preset's)")->check(CLI::Range(1, 256));
  c->add_option("--matmul", a->spec.matmul, "convolution products: fp32 or bf16 (default: the preset's)")
      ->check(CLI::IsMember({"fp32", "bf16"}));
  c->add_option("--eval-pool", a->spec.eval_pools,
                "population whose held-out mid/final members evaluate the cooperator (repeatable; the pool's own "
                "held-out members always do)");
  c->add_option("--eval-agent", a->spec.eval_agents, "scripted evaluation partner, e.g. greedy (repeatable)");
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
  p->add_option("--preset", a->request.preset,
                 "population preset (sp: fast_sp, paper_sp, smoke_sp; mep: fast_mep, paper_mep, smoke_mep) or JSON file; "
                 "default fast_sp / fast_mep");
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
