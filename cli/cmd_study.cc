// goat study validate|simulate-assignment|export|report: human-study files and data.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>

#include "cli/commands.h"
#include "game/check.h"
#include "server/core/config.h"
#include "server/study/assignment.h"
#include "server/study/analysis.h"
#include "cli/draw.h"
#include "server/study/config.h"
#include "server/store/export.h"
#include "server/store/sqlite.h"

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

struct ExportArgs {
  std::string db = "data/goat.db";
  std::string study;
  std::string format = "all";
  std::string out;
  bool strict = false, prolific = false, test = false, incomplete = false;
};

int Export(const ExportArgs& a) {
  namespace store = goat::server::store;
  if (!std::filesystem::exists(a.db)) throw InputError("no database at " + a.db);
  store::Db db(a.db, /*read_only=*/true);
  store::ExportOptions o;
  o.study = a.study;
  o.out_dir = a.out.empty() ? "studies/" + a.study + "/export" : a.out;
  o.csv = a.format != "jsonl";
  o.jsonl = a.format != "csv";
  o.strict_schema = a.strict;
  o.include_prolific_ids = a.prolific;
  o.include_test = a.test;
  o.include_incomplete = a.incomplete;
  auto summary = store::ExportStudy(db, o);
  // balance.json: the plans of completed and active participants (as the assignment counts them).
  st::BalanceCounts counts;
  {
    store::Stmt q(db, "SELECT plan FROM participants WHERE study_id = ? AND plan IS NOT NULL AND is_test = 0 AND "
                      "status IN ('completed', 'active')");
    q.Bind(1, a.study);
    while (q.Step()) counts.Add(st::Plan::FromJson(json::parse(q.Text(0))));
  }
  const std::string balance = o.out_dir + "/balance.json";
  std::ofstream(balance) << counts.ToJson().dump(2) << "\n";
  summary.files.push_back(balance);
  if (summary.trials == 0) std::fprintf(stderr, "goat study export: study '%s' has no exportable trials in %s\n", a.study.c_str(), a.db.c_str());
  std::printf("%s\n", json{{"study", a.study}, {"participants", summary.participants}, {"trials", summary.trials},
                           {"steps", summary.steps}, {"files", summary.files}}.dump(2).c_str());
  return 0;
}

struct ReportArgs {
  std::string db = "data/goat.db";
  std::string study;
  std::string out;
  std::string reference = "goat";
  double idle = 0.25;
  bool no_plots = false;
};

int Report(const ReportArgs& a) {
  namespace store = goat::server::store;
  if (!std::filesystem::exists(a.db)) throw InputError("no database at " + a.db);
  store::Db db(a.db, /*read_only=*/true);
  st::AnalysisOptions o;
  o.study = a.study;
  o.reference = a.reference;
  o.idle_threshold = a.idle;
  const json analysis = st::AnalyzeStudy(db, o);
  const std::string out = a.out.empty() ? "studies/" + a.study + "/analysis" : a.out;
  std::filesystem::create_directories(out);
  std::ofstream(out + "/analysis.json") << analysis.dump(2) << "\n";
  std::ofstream(out + "/summary.md") << st::AnalysisMarkdown(analysis);
  json files = {out + "/analysis.json", out + "/summary.md"};
  if (!a.no_plots) {
    std::vector<plot::Panel> panels;
    for (const auto& [layout, L] : analysis["layouts"].items()) {
      std::vector<std::string> names;
      std::vector<double> mean, se;
      for (const auto& [type, t] : L["types"].items()) {
        names.push_back(type);
        mean.push_back(t["mean"].get<double>());
        se.push_back(t["sem"].get<double>());
      }
      const std::string png = out + "/scores_" + layout + ".png";
      goat::cli::WriteBars(png, layout + " (mean ± SEM)", "team score", names, mean, se);
      files.push_back(png);
      plot::Panel p;
      p.title = layout + ": score by round position (learning)";
      p.x_label = "round";
      plot::Series sr;
      sr.name = "mean score";
      for (const auto& e : L["order"]["per_position"]) {
        sr.x.push_back(e["position"].get<double>());
        sr.y.push_back(e["mean"].get<double>());
      }
      p.series.push_back(sr);
      panels.push_back(p);
    }
    if (!panels.empty()) {
      goat::cli::WriteLineCharts(out + "/positions.png", panels);
      files.push_back(out + "/positions.png");
    }
  }
  std::printf("%s\n", json{{"study", a.study}, {"participants", analysis["participants"]},
                           {"excluded", analysis["excluded"]}, {"files", files}}.dump(2).c_str());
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
  CLI::App* sub = app.add_subcommand("study", "Human-study files and data (validate, simulate-assignment, export, report)");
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
  auto e = std::make_shared<ExportArgs>();
  CLI::App* exp = sub->add_subcommand(
      "export", "Write a study's data: steps.csv (overcooked_ai human-data columns), trials.jsonl (re-importable "
                "by goat import-human-data), trials.csv, participants.csv, answers.csv, balance.json");
  exp->add_option("--db", e->db, "the study database (default data/goat.db)");
  exp->add_option("--study", e->study, "study id")->required();
  exp->add_option("--format", e->format, "csv, jsonl or all (default)")->check(CLI::IsMember({"csv", "jsonl", "all"}));
  exp->add_option("--out", e->out, "output folder (default studies/ID/export)");
  exp->add_flag("--strict-schema", e->strict, "steps.csv with only the 14 standard columns");
  exp->add_flag("--include-prolific-ids", e->prolific, "also write bonus.csv (Prolific id, total score)");
  exp->add_flag("--include-test", e->test, "keep test participants");
  exp->add_flag("--include-incomplete", e->incomplete, "keep interrupted trials");
  auto r = std::make_shared<ReportArgs>();
  CLI::App* rep = sub->add_subcommand(
      "report", "Analyse a study: mean ± SEM per partner type and layout, paired comparisons of the reference "
                "type (t-test, Wilcoxon, Holm, CIs, d_z), order and seat effects; analysis.json, summary.md, PNGs");
  rep->add_option("--db", r->db, "the study database (default data/goat.db)");
  rep->add_option("--study", r->study, "study id")->required();
  rep->add_option("--out", r->out, "output folder (default studies/ID/analysis)");
  rep->add_option("--reference", r->reference, "partner type compared with every other (default goat)");
  rep->add_option("--idle-threshold", r->idle, "button presses per step below which a main round is idle (0.25)");
  rep->add_flag("--no-plots", r->no_plots, "write no PNG");
  return [a, e, r, validate, sim, exp, rep] {
    if (rep->parsed()) return Report(*r);
    if (exp->parsed()) return Export(*e);
    if (validate->parsed()) return Validate(a->file);
    if (sim->parsed()) return Simulate(a->file, a->participants, a->dropout, a->seed);
    return 2;
  };
}

}  // namespace goat::cli
