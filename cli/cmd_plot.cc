// goat plot: training curves of a run directory (metrics.jsonl) as a PNG (drawn by the plug-in).
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "cli/commands.h"
#include "cli/draw.h"
#include "game/check.h"
#include "plot/plot.h"

namespace goat::cli {

namespace {

namespace fs = std::filesystem;

struct PlotArgs {
  std::string run;
  std::string out;
};

int RunPlot(const PlotArgs& a) {
  const fs::path metrics = fs::path(a.run) / "metrics.jsonl";
  std::ifstream in(metrics);
  if (!in) throw InputError(metrics.string() + ": no metrics (is " + a.run + " a run directory?)");
  std::vector<nlohmann::json> rows;
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty()) continue;
    nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.is_object())
      throw InputError(metrics.string() + ":" + std::to_string(lineno) + ": not a JSON object");
    rows.push_back(std::move(j));
  }
  if (rows.empty()) throw InputError(metrics.string() + ": empty");
  const bool bc = rows[0].contains("epoch");
  const std::string xkey = bc ? "epoch" : "env_steps";
  auto series = [&](const std::string& key, const std::string& name, double scale = 1) {
    plot::Series s;
    s.name = name;
    for (const auto& r : rows)
      if (r.contains(key) && r[key].is_number() && r.contains(xkey)) {
        s.x.push_back(r[xkey].get<double>());
        s.y.push_back(r[key].get<double>() * scale);
      }
    return s;
  };
  std::vector<plot::Panel> panels;
  if (bc) {
    plot::Panel acc{"accuracy", "epoch", {series("train_accuracy", "train"), series("val_accuracy", "validation")}};
    std::ifstream rf(fs::path(a.run) / "result.json");
    nlohmann::json res = nlohmann::json::parse(rf, nullptr, false);
    if (!res.is_discarded() && res.contains("majority_val_accuracy")) {
      plot::Series m{"majority action (validation)", {}, {}};
      for (const auto& r : rows) {
        m.x.push_back(r["epoch"].get<double>());
        m.y.push_back(res["majority_val_accuracy"].get<double>());
      }
      acc.series.push_back(m);
    }
    panels.push_back(acc);
    panels.push_back({"cross-entropy", "epoch", {series("train_loss", "train"), series("val_loss", "validation")}});
  } else {
    panels.push_back({"sparse return per episode (team)", "env steps",
                      {series("sparse_return", "rollouts"), series("eval_sparse_return", "evaluation")}});
    panels.push_back({"shaped return per seat (before annealing)", "env steps", {series("shaped_return", "")}});
    panels.push_back({"policy entropy", "env steps", {series("entropy", "")}});
    panels.push_back({"value loss", "env steps", {series("value_loss", "")}});
    panels.push_back({"policy loss", "env steps", {series("policy_loss", "")}});
    panels.push_back({"clip fraction", "env steps", {series("clip_fraction", "")}});
    // Drop series that never occur (e.g. evaluation in runs without it).
    for (auto& p : panels) {
      std::vector<plot::Series> keep;
      for (auto& s : p.series)
        if (!s.x.empty()) keep.push_back(std::move(s));
      p.series = std::move(keep);
      if (p.series.size() == 1) p.series[0].name.clear();
    }
  }
  const std::string out = a.out.empty() ? (fs::path(a.run) / "curves.png").string() : a.out;
  cli::WriteLineCharts(out, panels);
  std::printf("{\"png\":\"%s\",\"points\":%zu}\n", out.c_str(), rows.size());
  return 0;
}

}  // namespace

Runner RegisterPlot(CLI::App& app) {
  auto args = std::make_shared<PlotArgs>();
  CLI::App* sub = app.add_subcommand("plot", "Draw a run's training curves (metrics.jsonl) as a PNG");
  sub->add_option("run", args->run, "run directory, e.g. runs/sp_cramped")->required();
  sub->add_option("--out", args->out, "PNG to write (default: RUN/curves.png)");
  return [args] { return RunPlot(*args); };
}

}  // namespace goat::cli
