// goat plot: training curves of a run directory (metrics.jsonl) as a PNG (drawn by the plug-in).
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "cli/commands.h"
#include "cli/draw.h"
#include "game/check.h"
#include "plot/plot.h"
#include "training/latent.h"
#include "training/stages.h"

namespace goat::cli {

namespace {

namespace fs = std::filesystem;

struct PlotArgs {
  std::string run;
  std::string out;
};

}  // namespace

nlohmann::json PlotRunDirectory(const std::string& run, const std::string& out_png) {
  PlotArgs a{run, out_png};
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
  // Latents moved out of the log (latents.safetensors) go back into their lines.
  if (fs::exists(fs::path(a.run) / "latents.safetensors")) {
    std::map<int64_t, nlohmann::json> lat;
    for (auto& [it, l] : training::ReadLatents(a.run)) lat[it] = std::move(l);
    for (auto& r : rows)
      if (r.contains("latents_rows") && lat.count(r.value("iteration", int64_t{0})))
        r["latents"] = lat[r.value("iteration", int64_t{0})];
  }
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
  const training::LatentTrace lt = training::ReadLatentTrace(rows);
  if (!lt.iterations.empty()) {
    // GOAT / MiniMax: the adversary's figures and latents.
    plot::Panel regret{"adversary: returns of the generated partners", "iteration", {}};
    plot::Series sp{"self-play J_SP", {}, {}}, xp{"cross-play J_XP", {}, {}}, rg{"raw regret", {}, {}};
    plot::Series norm{"mean |z'|", {}, {}}, prior{"prior E|z|", {}, {}}, out_ball{"share outside the prior's 95% ball", {}, {}};
    for (const auto& r : rows) {
      if (!r.contains("adversary")) continue;
      const double it = r["iteration"].get<double>();
      const nlohmann::json& ad = r["adversary"];
      if (ad["vae_vs_vae_reward"].is_number()) sp.x.push_back(it), sp.y.push_back(ad["vae_vs_vae_reward"].get<double>());
      xp.x.push_back(it), xp.y.push_back(ad["xp_reward"].get<double>());
      if (ad["raw_regret"].is_number()) rg.x.push_back(it), rg.y.push_back(ad["raw_regret"].get<double>());
    }
    for (size_t i = 0; i < lt.iterations.size(); ++i) {
      norm.x.push_back(static_cast<double>(lt.iterations[i]));
      norm.y.push_back(lt.mean_norm[i]);
      prior.x.push_back(static_cast<double>(lt.iterations[i]));
      prior.y.push_back(lt.prior_mean_norm);
      out_ball.x.push_back(static_cast<double>(lt.iterations[i]));
      out_ball.y.push_back(lt.outside_ball[i]);
    }
    for (plot::Series* s : {&sp, &xp, &rg})
      if (!s->x.empty()) regret.series.push_back(*s);
    panels.push_back(regret);
    panels.push_back({"latent norm", "iteration", {norm, prior}});
    panels.push_back({"latents outside N(0, I)'s 95% ball", "iteration", {out_ball}});
    plot::Scatter sc;
    sc.title = "adversary's latents z' over training (2 principal directions)";
    sc.x_label = "PC 1";
    sc.y_label = "PC 2";
    sc.color_label = "iteration " + std::to_string(lt.iterations.front()) + " (blue) to " +
                     std::to_string(lt.iterations.back()) + " (red)";
    sc.circle_label = "95% of N(0, I) projected";
    sc.radius = 2.4477;  // sqrt(chi2_2(0.95))
    sc.x = lt.x;
    sc.y = lt.y;
    const double first = static_cast<double>(lt.iterations.front()), last = static_cast<double>(lt.iterations.back());
    for (int64_t it : lt.iteration) sc.t.push_back(last > first ? (static_cast<double>(it) - first) / (last - first) : 0.0);
    cli::WriteScatter((fs::path(a.run) / "latents.png").string(), sc);
  }
  cli::WriteLineCharts(out, panels);
  nlohmann::json res = {{"png", out}, {"points", rows.size()}};
  if (!lt.iterations.empty()) {
    res["latents_png"] = (fs::path(a.run) / "latents.png").string();
    res["latent_mean_norm"] = {{"first", lt.mean_norm.front()}, {"last", lt.mean_norm.back()}, {"prior", lt.prior_mean_norm}};
    res["latent_outside_prior_ball"] = {{"first", lt.outside_ball.front()}, {"last", lt.outside_ball.back()}};
  }
  return res;
}

namespace {

int RunPlot(const PlotArgs& a) {
  std::printf("%s\n", PlotRunDirectory(a.run, a.out).dump().c_str());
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
