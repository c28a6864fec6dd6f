// goat study validate|simulate-assignment|export|report: human-study files and data.
#include <cstdio>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>

#include "cli/commands.h"
#include "game/check.h"
#include "server/core/config.h"
#include "server/study/assignment.h"
#include "server/study/config.h"

namespace goat::cli {

namespace {

namespace st = goat::server::study;
using nlohmann::json;

int Validate(const std::string& file) {
  st::StudyConfig c = st::LoadStudyConfig(file);
  const std::string images = server::FindStaticDir() + "/instructions";
  auto problems = st::ValidateStudy(c, images);
  json agents = json::object();
  for (const auto& t : c.agents) agents[t.type] = t.agents;
  json out = {{"study", c.id},
              {"valid", problems.empty()},
              {"layouts", json::array()},
              {"main_rounds", c.main_rounds()},
              {"agents", agents},
              {"problems", problems}};
  for (const auto& l : c.layouts) out["layouts"].push_back({{"name", l.name}, {"quota", l.quota}});
  std::printf("%s\n", out.dump(2).c_str());
  for (const auto& p : problems) std::fprintf(stderr, "%s: %s\n", file.c_str(), p.c_str());
  return problems.empty() ? 0 : 1;
}

int Simulate(const std::string& file, int participants, double dropout, uint64_t seed) {
  st::StudyConfig c = st::LoadStudyConfig(file);
  if (dropout < 0 || dropout >= 1) throw InputError("--dropout must be in [0, 1)");
  auto sim = st::SimulateAssignment(c, participants, dropout, seed);
  auto imb = st::MeasureImbalance(c, sim.counts);
  json out = {{"study", c.id},
              {"arrivals", sim.arrivals},
              {"dropped", sim.dropped},
              {"completed", sim.completed},
              {"balance", sim.counts.ToJson()},
              {"max_minus_min", {{"layouts", imb.layouts},
                                 {"rows_per_layout", imb.rows},
                                 {"type_per_position", imb.positions},
                                 {"seed_per_type", imb.seeds},
                                 {"seat_per_type", imb.seats}}}};
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}

}  // namespace

Runner RegisterStudy(CLI::App& app) {
  struct Args {
    std::string file;
    int participants = 40;
    double dropout = 0.2;
    uint64_t seed = 1;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand("study", "Human-study files and data (validate, simulate-assignment)");
  sub->require_subcommand(1);
  CLI::App* validate = sub->add_subcommand(
      "validate", "Check a study file: strict keys, every agent buildable, checkpoints on their layout and dynamics");
  validate->add_option("file", a->file, "study configuration (studies/NAME.json)")->required()->check(CLI::ExistingFile);
  CLI::App* sim = sub->add_subcommand(
      "simulate-assignment", "Run the study's assignment scheme offline and print the balance counts (JSON)");
  sim->add_option("--study", a->file, "study configuration")->required()->check(CLI::ExistingFile);
  sim->add_option("--participants", a->participants, "participants who complete")->check(CLI::Range(1, 100000));
  sim->add_option("--dropout", a->dropout, "probability that an arrival drops out (its slot is released)");
  sim->add_option("--seed", a->seed, "seed of the drop-outs");
  return [a, validate, sim] {
    if (validate->parsed()) return Validate(a->file);
    if (sim->parsed()) return Simulate(a->file, a->participants, a->dropout, a->seed);
    return 2;
  };
}

}  // namespace goat::cli
