// goat import-human-data: reads human games (overcooked_ai CSV or data/human JSONL), checks every
// step by replaying it, and writes a dataset for `goat train bc`.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "cli/files.h"
#include "game/check.h"
#include "training/human_data.h"

namespace goat::cli {

namespace {

struct ImportArgs {
  std::vector<std::string> inputs;
  std::string out;
  std::string dynamics = "auto";
  std::string layout;
};

int RunImport(const ImportArgs& a) {
  training::ImportOptions o;
  if (a.dynamics == "old") o.dynamics = training::Dynamics::kOld;
  else if (a.dynamics == "new") o.dynamics = training::Dynamics::kNew;
  else if (a.dynamics != "auto") throw InputError("--dynamics must be auto, old or new");
  o.layout = a.layout;
  nlohmann::json report = nlohmann::json::array();
  std::string lines;
  size_t steps = 0, verified = 0, mismatched = 0;
  for (const std::string& in : a.inputs) {
    for (const training::HumanTrial& t : training::ReadHumanData(in, o)) {
      const overcooked::Layout L = overcooked::Layout::Load(t.layout, overcooked::LayoutOptions{t.old_dynamics});
      lines += training::TrialJson(L, t) + "\n";
      report.push_back(nlohmann::json::parse(training::TrialReportJson(t)));
      steps += t.states.size();
      for (size_t k = 0; k < t.states.size(); ++k) verified += t.Verified(k);
      mismatched += t.mismatch_steps.size();
      std::string ratio;
      for (double r : t.reward_ratios) ratio += (ratio.empty() ? "" : ", ") + std::to_string(r);
      std::fprintf(stderr, "%s trial %s (%s, %s dynamics): %zu steps, %zu mismatching, engine reward %g, recorded %g%s%s\n",
                   in.c_str(), t.trial_id.c_str(), t.layout.c_str(), t.old_dynamics ? "old" : "new",
                   t.states.size(), t.mismatch_steps.size(), t.engine_total, t.recorded_total,
                   ratio.empty() ? "" : ", recorded/engine ", ratio.c_str());
      if (!t.mismatch_steps.empty())
        std::fprintf(stderr, "  warning: steps whose replay differs from the next recorded state (left out of BC): first %d\n",
                     t.mismatch_steps.front());
    }
  }
  namespace fs = std::filesystem;
  const fs::path out = a.out;
  if (out.has_parent_path()) fs::create_directories(out.parent_path());
  WriteAtomic(out, lines);
  nlohmann::json summary = {{"out", a.out},          {"trials", report.size()},
                            {"steps", steps},        {"verified_steps", verified},
                            {"mismatched_steps", mismatched}, {"trials_report", report}};
  std::printf("%s\n", summary.dump().c_str());
  return 0;
}

}  // namespace

Runner RegisterImportHumanData(CLI::App& app) {
  auto args = std::make_shared<ImportArgs>();
  CLI::App* sub = app.add_subcommand(
      "import-human-data",
      "Read human games (overcooked_ai human-data CSV, or JSONL as in data/human), replay every step in the "
      "engine, and write a dataset (JSONL, engine-scale rewards) for `goat train bc`");
  sub->add_option("inputs", args->inputs, ".csv, .jsonl or .jsonl.gz files")->required()->check(CLI::ExistingFile);
  sub->add_option("--out", args->out, "dataset file to write, e.g. data/human_cc.jsonl")->required();
  sub->add_option("--dynamics", args->dynamics,
                  "auto (the file's replay_check, else whichever dynamics replays the game), old or new")
      ->capture_default_str();
  sub->add_option("--layout", args->layout, "engine layout for every game (default: from the file)");
  return [args] { return RunImport(*args); };
}

}  // namespace goat::cli
