// goat reproduce overcooked: the paper's Overcooked pipeline (populations → VAE → cooperators →
// evaluation), resumable stage by stage, with a Markdown + PNG report.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include "cli/commands.h"
#include "cli/draw.h"
#include "cli/files.h"
#include "game/check.h"
#include "training/cmg/methods.h"
#include "training/crg/reproduce.h"
#include "training/methods.h"
#include "training/pipeline.h"
#include "training/report.h"
#include "training/run.h"

namespace goat::cli {

namespace {

using nlohmann::json;
namespace fs = std::filesystem;

struct ReproduceArgs {
  std::string layout = "diverse_counter_circuit_6x5";
  std::string preset = "fast";
  std::string out;
  int threads = 0;
  std::string matmul;
  int seeds = 0;
  std::vector<std::string> methods;
  double gate = -1;       // <0: the preset's
  int64_t gate_steps = -1;
  std::string bundle;     // copy the final cooperators under this checkpoint root
  std::string human_data;
  double stop_after = -1;  // minutes (<0: run to the end)
  int max_stages = 0;      // stop after this many stages of this job (0: no limit)
  bool bundle_unchecked = false;  // bundle cooperators that fail the does-its-share check
};

// The methods bundled for the server: the study's partner types (training/methods.cc).
bool Bundled(const std::string& method) { return training::Method(method).bundled; }

// index.json of a checkpoint root: every <layout>/<method>/seed<k>/config.json under it.
void WriteCheckpointIndex(const fs::path& root) {
  json list = json::array();
  std::vector<fs::path> dirs;
  for (const auto& layout : fs::directory_iterator(root))
    if (layout.is_directory())
      for (const auto& method : fs::directory_iterator(layout.path()))
        if (method.is_directory())
          for (const auto& seed : fs::directory_iterator(method.path()))
            if (fs::is_regular_file(seed.path() / "config.json")) dirs.push_back(seed.path());
  std::sort(dirs.begin(), dirs.end());
  for (const fs::path& d : dirs) {
    const std::string layout = d.parent_path().parent_path().filename().string();
    const std::string method = d.parent_path().filename().string(), seed = d.filename().string();
    if (seed.rfind("seed", 0) != 0) continue;
    list.push_back({{"layout", layout}, {"method", method}, {"seed", std::stoi(seed.substr(4))},
                    {"agent", method + ":" + layout + ":" + seed}});
  }
  WriteAtomic(root / "index.json", json{{"checkpoints", list}}.dump(1) + "\n");
}

// Copies each bundled method's final checkpoint with the command, config, metrics and evaluation
// beside it: <root>/<layout>/<method>/seed<k>/{model.safetensors, config.json, training.json,
// metrics.jsonl, evaluation.json}; then rewrites <root>/index.json.
void BundleCooperators(const fs::path& dir, const json& r, const ReproduceArgs& a, const fs::path& root) {
  const std::string layout = r["layout"].get<std::string>();
  // A partner that leaves the cooking to its partner is no partner: each cooperator must do its
  // share (training::ShareProblems) before anything is copied.
  std::string refused;
  std::map<fs::path, std::string> problems;  // run → what it fails ("" when it does its share)
  for (auto it = r["methods"].begin(); it != r["methods"].end(); ++it) {
    if (!Bundled(it.key())) continue;
    for (const json& sd : it.value()["seeds"]) {
      const fs::path run = dir / "coop" / it.key() / ("seed" + std::to_string(sd["seed"].get<int>()));
      const std::string p = training::ShareProblems(json::parse(ReadAll((run / "evaluation.json").string())));
      problems[run] = p;
      if (!p.empty()) refused += "\n  " + it.key() + " seed " + std::to_string(sd["seed"].get<int>()) + ": " + p;
    }
  }
  if (!refused.empty() && !a.bundle_unchecked)
    throw InputError("--bundle: cooperators that do not do their share are not bundled:" + refused +
                     "\n(--bundle-unchecked bundles them anyway, marked so in training.json)");
  for (auto it = r["methods"].begin(); it != r["methods"].end(); ++it) {
    if (!Bundled(it.key())) continue;
    for (const json& sd : it.value()["seeds"]) {
      const std::string seed = "seed" + std::to_string(sd["seed"].get<int>());
      const fs::path run = dir / "coop" / it.key() / seed;
      const fs::path src = training::RunDirectory::Open(run).Latest();
      if (src.empty() || !fs::is_regular_file(src / "model.safetensors"))
        throw InputError("--bundle: no final checkpoint in " + run.string());
      const std::string latest = src.filename().string();
      const fs::path dst = root / layout / it.key() / seed;
      fs::create_directories(dst.parent_path());
      ReplaceDirectory(dst, [&](const std::string& tmp) {
        fs::create_directories(tmp);
        fs::copy_file(src / "model.safetensors", fs::path(tmp) / "model.safetensors");
        fs::copy_file(src / "config.json", fs::path(tmp) / "config.json");
        fs::copy_file(run / "metrics.jsonl", fs::path(tmp) / "metrics.jsonl");
        if (fs::exists(run / "latents.safetensors"))
          fs::copy_file(run / "latents.safetensors", fs::path(tmp) / "latents.safetensors");
        std::string cmd = "goat reproduce overcooked --layout " + layout + " --preset " + r["preset"].get<std::string>() +
                          " --out " + a.out;
        if (a.seeds > 0) cmd += " --seeds " + std::to_string(a.seeds);
        if (!a.human_data.empty()) cmd += " --human-data " + a.human_data;
        const std::string& fails = problems.at(run);
        const json training = {{"pipeline_command", cmd},
                               {"does_its_share", fails.empty() ? json(true) : json(fails)},
                               {"stage", "coop_" + it.key() + "_" + seed},
                               {"checkpoint", latest},
                               {"run", json::parse(ReadAll((run / "run.json").string()))},
                               {"pipeline", json::parse(ReadAll((dir / "pipeline.json").string()))}};
        WriteAtomic(fs::path(tmp) / "training.json", training.dump(2) + "\n");
        json ev = json::parse(ReadAll((run / "evaluation.json").string()));
        ev["held_out_mean"] = sd["held_out"];
        ev["greedy"] = sd["greedy"];
        ev["label"] = training::Method(it.key()).label + " (seed " + std::to_string(sd["seed"].get<int>()) + ")";
        WriteAtomic(fs::path(tmp) / "evaluation.json", ev.dump(2) + "\n");
      });
      std::fprintf(stderr, "bundled %s\n", dst.c_str());
    }
  }
  WriteCheckpointIndex(root);
}

// Draws the report's figures from training::PipelineCurves / PipelineMatrix and the runs' own
// plots (seed 1 of each method; GOAT's and MiniMax's latents), then writes report.md.
void WriteReport(const fs::path& dir, const json& r) {
  training::ReportFigures fig;
  try {
    for (auto it = r["methods"].begin(); it != r["methods"].end(); ++it) {
      const fs::path run = dir / "coop" / it.key() / "seed1";
      if (!fs::exists(run / "metrics.jsonl")) continue;
      const json p = PlotRunDirectory(run.string());
      if (p.contains("latents_png")) fig.latents[it.key()] = fs::relative(run / "latents.png", dir).string();
    }
    std::vector<plot::Series> curves;
    for (const training::ReportSeries& s : training::PipelineCurves(dir, r)) curves.push_back({s.name, s.x, s.y});
    WriteLineCharts((dir / "curves.png").string(),
                    {plot::Panel{"validation partners (mean over seeds)", "env steps", curves}});
    fig.curves = "curves.png";
    const training::ReportMatrix m = training::PipelineMatrix(r);
    if (!m.rows.empty()) {
      WriteHeatmap((dir / "matrix.png").string(), "final checkpoints x test partners", m.rows, m.cols, m.mean, m.se);
      fig.matrix = "matrix.png";
    }
  } catch (const InputError& e) {
    fig.error = e.what();
  }
  WriteAtomic(dir / "report.md", training::PipelineReport(dir, r, fig));
}

int RunReproduceOvercooked(const ReproduceArgs& a) {
  training::PipelinePlan plan = training::PipelinePlan::For(a.layout, a.preset);
  plan.threads = a.threads;
  plan.matmul = a.matmul;
  if (a.seeds > 0) {
    plan.seeds = a.seeds;
    plan.seeds_per_method.clear();
  }
  if (a.gate >= 0) plan.gate = a.gate;
  if (a.gate_steps >= 0) plan.gate_steps = a.gate_steps;
  if (!a.methods.empty()) plan.methods = a.methods;
  else if (!a.human_data.empty()) plan.methods.insert(plan.methods.begin(), "bcrl");
  plan.human_data = a.human_data;
  for (const std::string& m : plan.methods) training::Method(m);
  if (std::find(plan.methods.begin(), plan.methods.end(), "bcrl") != plan.methods.end() && a.human_data.empty() &&
      !fs::exists(fs::path(a.out) / "pipeline.json"))
    throw InputError("--methods bcrl needs --human-data (human games of the layout, as goat train bc reads them)");
  training::StopPolicy stop = a.stop_after >= 0 ? training::StopPolicy::After(a.stop_after) : training::StopPolicy();
  stop.set_max_stages(a.max_stages);
  training::PipelineOptions o;
  o.log = [](const std::string& s) { std::fputs(s.c_str(), stderr); };
  o.tty = isatty(STDERR_FILENO);
  o.stop = &stop;
  const json r = training::RunOvercookedPipeline(a.out, plan, o);
  if (r.contains("stopped") && r["stopped"] == json(true)) {
    std::printf("%s\n", r.dump().c_str());
    return 3;  // stopped, resumable: run the same command again
  }
  WriteReport(a.out, r);
  if (!a.bundle.empty()) BundleCooperators(a.out, r, a, a.bundle);
  std::printf("%s\n", r.dump().c_str());
  return 0;
}

struct CmgArgs {
  std::string game = "cmg_s_suboptimal";
  training::CmgReproduceOptions o;
  std::string out;
};

int RunReproduceCmg(const CmgArgs& a) {
  const json r = training::ReproduceCmg(a.game, a.o, [](const std::string& s) { std::fputs(s.c_str(), stderr); });
  fs::create_directories(a.out);
  json results = r;
  results.erase("heatmaps");
  WriteAtomic(fs::path(a.out) / "results.json", results.dump(2) + "\n");
  WriteAtomic(fs::path(a.out) / "heatmaps.json", json{{"n", r["n"]}, {"heatmaps", r["heatmaps"]}}.dump() + "\n");
  const std::vector<std::string> order = {"sp", "mep", "trajedi", "comedi", "gamma", "goat", "goat_faithful", "minimax"};
  std::vector<plot::MatrixImage> panels;
  std::vector<std::string> names;
  std::vector<double> mean, se;
  for (const std::string& m : order) {
    if (!r["methods"].contains(m)) continue;
    panels.push_back({m, r["n"].get<int>(), r["heatmaps"][m].get<std::vector<double>>()});
    names.push_back(m);
    mean.push_back(r["methods"][m]["expected_reward"].get<double>());
    se.push_back(r["methods"][m]["se"].get<double>());
  }
  cli::WriteMatrixImages((fs::path(a.out) / "heatmaps.png").string(), panels);
  cli::WriteBars((fs::path(a.out) / "expected_reward.png").string(),
            "expected reward with a uniform partner block (" + a.game + ", " + std::to_string(a.o.seeds) + " seeds)",
            "mean +/- s.e.", names, mean, se);
  std::printf("%s\n", results.dump().c_str());
  return 0;
}


struct CrgArgs {
  std::string preset = "fast";
  std::string out;
  int seeds = 0;
  std::vector<std::string> methods;
};

int RunReproduceCrg(const CrgArgs& a) {
  training::CrgOptions o = training::CrgOptions::Preset(a.preset);
  if (a.seeds > 0) o.seeds = a.seeds;
  if (!a.methods.empty()) o.methods = a.methods;
  const json r = training::ReproduceCrg(a.out, o, [](const std::string& s) { std::fputs(s.c_str(), stderr); });
  const fs::path out(a.out);
  json results = r;
  for (auto& [m, v] : results["methods"].items())
    for (auto& run : v["runs"]) run.erase("curve");
  WriteAtomic(out / "results.json", results.dump(2) + "\n");
  std::vector<std::string> names, cols;
  std::vector<double> mean, se;
  std::vector<std::vector<double>> cells, cells_se;
  std::vector<plot::Series> curves;
  for (int h = 1; h <= 11; ++h) cols.push_back("H" + std::to_string(h));
  for (const std::string& m : o.methods) {
    const json& v = r["methods"][m];
    names.push_back(m);
    mean.push_back(v["average_score"].get<double>());
    se.push_back(v["se"].get<double>());
    cells.push_back(v["per_heuristic"].get<std::vector<double>>());
    cells_se.push_back(v["per_heuristic_se"].get<std::vector<double>>());
    // Mean learning curve over seeds (cooperators only), on the first seed's step grid.
    const json& runs = v["runs"];
    if (runs.empty() || !runs[0].contains("curve")) continue;
    plot::Series s{m, {}, {}};
    for (size_t i = 0; i < runs[0]["curve"].size(); ++i) {
      double y = 0;
      int n = 0;
      for (const json& run : runs)
        if (i < run["curve"].size()) y += run["curve"][i]["return"].get<double>(), ++n;
      s.x.push_back(runs[0]["curve"][i]["steps"].get<double>());
      s.y.push_back(y / n);
    }
    curves.push_back(s);
  }
  WriteBars((out / "average_score.png").string(),
            "CRG: average return over the 11 heuristic partners (" + a.preset + ", mean over seeds)", "mean +/- s.e.",
            names, mean, se);
  WriteHeatmap((out / "per_heuristic.png").string(), "CRG: return with each heuristic (BRDiv numbering)", names, cols,
               cells, cells_se);
  if (!curves.empty())
    WriteLineCharts((out / "curves.png").string(),
                    {plot::Panel{"CRG cooperators: return with their training partners (EMA, mean over seeds)", "env steps",
                                 curves}});
  std::printf("%s\n", json{{"methods", [&] {
                              json m = json::object();
                              for (const auto& [k, v] : r["methods"].items())
                                m[k] = {{"average_score", v["average_score"]}, {"se", v["se"]}};
                              return m;
                            }()}}.dump().c_str());
  return 0;
}

}  // namespace

Runner RegisterReproduce(CLI::App& app) {
  auto a = std::make_shared<ReproduceArgs>();
  CLI::App* sub = app.add_subcommand("reproduce", "Reproduce the paper's experiments");
  sub->require_subcommand(1);
  CLI::App* oc = sub->add_subcommand(
      "overcooked", "Populations -> VAE -> FCP / MEP / GAMMA / GOAT / MiniMax cooperators -> evaluation; resumable "
                    "stage by stage (run it again to continue); writes results.json and report.md (+ PNG)");
  oc->add_option("--layout", a->layout, "layout")->capture_default_str();
  oc->add_option("--preset", a->preset, "smoke (minutes), fast (hours on 2 cores) or paper")->capture_default_str()
      ->check(CLI::IsMember({"smoke", "fast", "paper"}));
  oc->add_option("--out", a->out, "pipeline directory")->required();
  oc->add_option("--threads", a->threads, "threads (default: the presets')")->check(CLI::Range(1, 256));
  oc->add_option("--matmul", a->matmul, "convolution products: fp32 or bf16 (default: the presets')")
      ->check(CLI::IsMember({"fp32", "bf16"}));
  oc->add_option("--seeds", a->seeds, "cooperator seeds per method (default: the preset's)")->check(CLI::Range(1, 100));
  oc->add_option("--methods", a->methods, "cooperator methods (default: fcp mep comedi gamma goat minimax; also bcrl, goat_paper)")->delimiter(',');
  oc->add_option("--gate", a->gate,
                 "self-play return the SP and MEP finals must reach before cooperators train (default: the preset's; "
                 "0: none)")->check(CLI::Range(0.0, 1e6));
  oc->add_option("--gate-steps", a->gate_steps,
                 "steps per member the populations train on to, once, when the gate fails (default: the preset's; 0: "
                 "no retry)")->check(CLI::Range(int64_t{0}, int64_t{1} << 40));
  oc->add_option("--human-data", a->human_data,
                 "human games of the layout (.csv, .jsonl, .jsonl.gz): adds BC proxies (bc_train: first half of each "
                 "game, bc_test: second half, an evaluation partner of every method) and the BC+RL cooperator")
      ->check(CLI::ExistingFile);
  oc->add_option("--stop-after", a->stop_after,
                 "stop at the next iteration (or VAE epoch) boundary after this many minutes, everything written and "
                 "the stage resumable; exit status 3 (run the same command again to continue)")
      ->check(CLI::Range(0.0, 1e7));
  oc->add_option("--max-stages", a->max_stages, "stop after this many stages of this job (exit status 3)")
      ->check(CLI::Range(1, 100000));
  oc->add_option("--bundle", a->bundle,
                 "after the evaluation, copy the final GOAT / MEP+GAMMA / MEP / FCP / BC+RL cooperators (with their command, "
                 "config, metrics and evaluation) under this checkpoint root and rewrite its index.json");
  oc->add_flag("--bundle-unchecked", a->bundle_unchecked,
              "bundle cooperators even when they do not do their share (no soup with themselves, stay or random, or "
              "under a third of the soups with greedy); training.json says so");
  auto c = std::make_shared<CmgArgs>();
  CLI::App* cm = sub->add_subcommand(
      "cmg", "The Cooperative Matrix Game (algorithms 3.1): SP, MEP, TrajeDi, CoMeDi, the CMG VAE, GAMMA, GOAT (corrected "
             "and as released) and MiniMax over --seeds seeds; writes results.json, heatmaps.json, heatmaps.png and "
             "expected_reward.png under --out");
  cm->add_option("--game", c->game, "matrix game (data/cmg/payoff_matrices.json)")->capture_default_str();
  cm->add_option("--seeds", c->o.seeds, "seeds per method")->capture_default_str()->check(CLI::Range(1, 100));
  cm->add_option("--comedi-members", c->o.comedi_members, "CoMeDi members beside its BR (the VAE's data)")
      ->capture_default_str()->check(CLI::Range(1, 64));
  cm->add_option("--comedi-alpha", c->o.comedi_alpha, "CoMeDi's cross-play penalty weight")->capture_default_str()
      ->check(CLI::Range(0.0, 100.0));
  cm->add_flag("--comedi-simultaneous{false}", c->o.comedi_serial,
               "CoMeDi members all train at once against each other's current policies (default: serially, each "
               "against the finished ones, as CoMeDi does)");
  cm->add_flag("--comedi-joint-gradient", c->o.comedi_joint_gradient,
               "CoMeDi's penalty also moves the partner it names (one summed loss), not only the member itself");
  cm->add_option("--out", c->out, "output directory")->required();
  auto r = std::make_shared<CrgArgs>();
  CLI::App* cr = sub->add_subcommand(
      "crg", "The Cooperative Reaching Game (algorithms 3.2, project protocol 3.2.3): SP and MEP populations, then SP, FCP, "
             "MEP, GAMMA, GOAT and MiniMax cooperators (the CRG VAE for the latent ones), each scored with the 11 heuristic partners; resumable "
             "(finished stages are kept under --out); writes results.json, average_score.png, per_heuristic.png and "
             "curves.png");
  cr->add_option("--preset", r->preset, "full (3.2.3), fast (5.3: 1M cooperator steps, 5 PPO epochs) or smoke")
      ->capture_default_str()->check(CLI::IsMember({"full", "fast", "smoke"}));
  cr->add_option("--seeds", r->seeds, "seeds per method (default: the preset's)")->check(CLI::Range(1, 100));
  cr->add_option("--methods", r->methods, "methods (default: sp fcp mep gamma goat minimax)")->delimiter(',');
  cr->add_option("--out", r->out, "output directory")->required();
  return [a, oc, c, cm, r, cr] {
    if (cm->parsed()) return RunReproduceCmg(*c);
    if (cr->parsed()) return RunReproduceCrg(*r);
    return oc->parsed() ? RunReproduceOvercooked(*a) : -1;
  };
}

}  // namespace goat::cli
