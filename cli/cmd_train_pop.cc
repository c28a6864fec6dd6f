// goat train pop: a partner population (algorithms §2.2) — independent self-play seeds (FCP's
// pool) or MEP — trained into --out, then init / mid / final extracted per member.
#include <unistd.h>

#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "game/check.h"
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
                                     {"validation", p.WithRole("validation").size()},
                                     {"members", members}}
                          .dump()
                          .c_str());
  return 0;
}

}  // namespace

void RegisterTrainPop(CLI::App& train, std::function<int()>& runner) {
  auto a = std::make_shared<PopArgs>();
  CLI::App* p = train.add_subcommand(
      "pop", "A partner population: self-play seeds (FCP pool) or MEP; runs under --out/runs, members under "
             "--out/members, index in --out/population.json");
  p->add_option("--method", a->request.method, "sp (independent self-play seeds), mep (maximum-entropy population) or comedi (conventions "
                "trained serially with cross-play minimisation and mixed play)")
      ->capture_default_str()->check(CLI::IsMember({"sp", "mep", "comedi"}));
  p->add_option("--layout", a->request.layout, "layout (bundled name)");
  p->add_option("--preset", a->request.preset,
                 "population preset (sp: fast_sp, paper_sp, smoke_sp; mep: fast_mep, paper_mep, smoke_mep) or JSON file; "
                 "default fast_sp / fast_mep");
  p->add_option("--members", a->request.members, "sp: seeds; mep: members N")->capture_default_str()
      ->check(CLI::Range(1, 64));
  p->add_option("--held-out", a->request.held_out,
                 "sp, mep: the last members kept out of the pool (and the VAE's data) as test partners (default: sp 1, "
                 "mep 0)")
      ->check(CLI::Range(0, 63));
  p->add_option("--validation", a->request.validation,
                 "sp: seeds before the held-out ones kept out of the pool for choosing settings (role validation)")
      ->capture_default_str()->check(CLI::Range(0, 63));
  p->add_option("--w-xp", a->request.w_xp, "comedi: weight of the cross-play term (it enters negated)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 100.0));
  p->add_option("--w-mp", a->request.w_mp, "comedi: weight of the mixed-play term")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 100.0));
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
