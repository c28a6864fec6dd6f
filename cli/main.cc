// goat: the single command-line entry point; subcommands wire the components together.
#include <malloc.h>

#include <cstdio>
#include <exception>
#include <map>

#include "cli/commands.h"
#include "game/check.h"

int main(int argc, char** argv) {
  // Eigen's GEMM is only fast when glibc does not return and re-fault large blocks on every
  // product (docs/DESIGN.md: ~37 → ~140 GFLOP/s on one core).
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_TRIM_THRESHOLD, 512 << 20);
  mallopt(M_TOP_PAD, 64 << 20);
  CLI::App app{
      "goat-overcooked: an exact, fast Overcooked engine with a real-time game server, a "
      "human-study system and a trainer for GOAT and its baselines.",
      "goat"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "goat-overcooked 0.1.0");
  std::map<CLI::App*, goat::cli::Runner> runners;
  auto add = [&](goat::cli::Runner (*reg)(CLI::App&)) {
    size_t before = app.get_subcommands({}).size();
    goat::cli::Runner r = reg(app);
    auto subs = app.get_subcommands({});
    if (subs.size() > before) runners[subs.back()] = r;
  };
  add(goat::cli::RegisterSimulate);
  add(goat::cli::RegisterLayouts);
  add(goat::cli::RegisterBench);
  add(goat::cli::RegisterEval);
  add(goat::cli::RegisterAgents);
  add(goat::cli::RegisterServe);
  add(goat::cli::RegisterStudy);
  add(goat::cli::RegisterWorker);
  add(goat::cli::RegisterRender);
  add(goat::cli::RegisterTrain);
  add(goat::cli::RegisterVae);
  add(goat::cli::RegisterReproduce);
  add(goat::cli::RegisterImportHumanData);
  add(goat::cli::RegisterPlot);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    int rc = app.exit(e);
    return rc == 0 ? 0 : 2;
  }
  try {
    for (auto& [sub, run] : runners)
      if (sub->parsed()) return run();
  } catch (const goat::InputError& e) {
    std::fprintf(stderr, "goat: error: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "goat: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
