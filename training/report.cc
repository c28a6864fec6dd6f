#include "training/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "agents/eval.h"
#include "agents/stats.h"
#include "game/files.h"
#include "training/latent.h"
#include "training/methods.h"
#include "training/pipeline.h"
#include "training/stages.h"
#include "training/vae.h"

namespace goat::training {
namespace fs = std::filesystem;
using nlohmann::json;

std::string PlusMinus(double mean, double se, int n) {
  char b[64];
  if (n > 1) std::snprintf(b, sizeof b, "%.1f ± %.1f", mean, se);
  else std::snprintf(b, sizeof b, "%.1f ± –", mean);
  return b;
}

namespace {

std::vector<json> Lines(const fs::path& file) {
  std::vector<json> out;
  std::istringstream in(ReadAll(file.string()));
  std::string line;
  while (std::getline(in, line)) {
    json j = json::parse(line, nullptr, false);
    if (!j.is_discarded()) out.push_back(std::move(j));
  }
  return out;
}

std::string Seed(const json& s) { return "seed" + std::to_string(s["seed"].get<int>()); }

// Mean ± s.e. over seeds of one value per seed (key path inside each seed entry).
agents::Summary OverSeeds(const json& seeds, const std::function<double(const json&)>& f) {
  std::vector<double> v;
  for (const json& s : seeds) v.push_back(f(s));
  return agents::Summarize(v);
}


double MeanOf(const json& m, const std::string& partner, const char* set = "partners") {
  std::vector<double> v;
  for (const json& s : m["seeds"])
    if (s[set].contains(partner)) v.push_back(s[set][partner]["mean"].get<double>());
  return agents::Summarize(v).mean;
}

}  // namespace

std::vector<ReportSeries> PipelineCurves(const fs::path& dir, const json& results) {
  std::vector<ReportSeries> out;
  for (auto it = results["methods"].begin(); it != results["methods"].end(); ++it) {
    std::map<int64_t, std::vector<double>> at;
    for (const auto& s : it.value()["seeds"]) {
      for (const json& j : Lines(dir / "coop" / it.key() / Seed(s) / "metrics.jsonl")) {
        if (!j.contains("eval")) continue;
        double h = 0;
        int n = 0;
        for (auto p = j["eval"].begin(); p != j["eval"].end(); ++p)
          if (p.key() != "greedy" && p.key().rfind("bc_", 0) != 0) {
            h += p.value()["mean"].get<double>();
            ++n;
          }
        if (n) at[j["env_steps"].get<int64_t>()].push_back(h / n);
      }
    }
    ReportSeries s{it.key(), {}, {}};
    for (const auto& [x, ys] : at) {
      s.x.push_back(static_cast<double>(x));
      s.y.push_back(agents::Summarize(ys).mean);
    }
    out.push_back(s);
  }
  return out;
}

ReportMatrix PipelineMatrix(const json& results) {
  ReportMatrix m;
  for (auto it = results["methods"].begin(); it != results["methods"].end(); ++it) {
    const json& seeds = it.value()["seeds"];
    if (seeds.empty()) continue;
    if (m.cols.empty())
      for (auto p = seeds[0]["partners"].begin(); p != seeds[0]["partners"].end(); ++p) m.cols.push_back(p.key());
    m.rows.push_back(it.key());
    std::vector<double> mr, sr;
    for (const std::string& c : m.cols) {
      const agents::Summary s = OverSeeds(seeds, [&](const json& x) { return x["partners"][c]["mean"].get<double>(); });
      mr.push_back(s.mean);
      sr.push_back(s.stderr_);
    }
    m.mean.push_back(mr);
    m.se.push_back(sr);
  }
  return m;
}

std::string PipelineReport(const fs::path& dir, const json& r, const ReportFigures& fig) {
  std::ostringstream md;
  const json& methods = r["methods"];
  bool bc = false, val = false;
  for (auto it = methods.begin(); it != methods.end(); ++it) {
    bc = bc || it.value().contains("bc_test");
    val = val || it.value().contains("validation");
  }
  const json plan = json::parse(ReadAll((dir / "pipeline.json").string()), nullptr, false);
  md << "# Overcooked pipeline: " << r["layout"].get<std::string>() << ", preset " << r["preset"].get<std::string>()
     << "\n\nFinal checkpoints; each seed's mean team return (both seats, stochastic actions, "
     << (plan.is_object() ? plan.value("eval_episodes", 0) : 0)
     << " episodes a seat per partner), then mean ± s.e. over seeds. **Test partners** (fixed before any "
        "cooperator trained, never used for a choice): the held-out self-play seeds and MEP member (mid and "
        "final checkpoints)"
     << (bc ? ", the BC test proxy (bc_test)" : "")
     << " and the scripted `greedy`. \"Test\" is the mean over the network test partners (greedy and bc_test "
        "aside). **Validation**: other held-out self-play seeds, for choosing settings.\n\n";
  // 1. The method table.
  md << "| method | seeds | test | greedy |" << (bc ? " bc_test |" : "") << (val ? " validation |" : "")
     << " own soups with greedy |\n|---|---|---|---|" << (bc ? "---|" : "") << (val ? "---|" : "") << "---|\n";
  for (auto it = methods.begin(); it != methods.end(); ++it) {
    const json& m = it.value();
    const int n = static_cast<int>(m["seeds"].size());
    md << "| " << m.value("label", it.key()) << " (`" << it.key() << "`) | " << n << " | "
       << PlusMinus(m["held_out"]["mean"].get<double>(), m["held_out"]["se"].get<double>(), n) << " | "
       << PlusMinus(m["greedy"]["mean"].get<double>(), m["greedy"]["se"].get<double>(), n) << " |";
    if (bc)
      md << " " << (m.contains("bc_test") ? PlusMinus(m["bc_test"]["mean"].get<double>(), m["bc_test"]["se"].get<double>(), n) : "–")
         << " |";
    if (val)
      md << " " << (m.contains("validation") ? PlusMinus(m["validation"]["mean"].get<double>(), m["validation"]["se"].get<double>(), n) : "–")
         << " |";
    const agents::Summary own = OverSeeds(m["seeds"], [](const json& s) {
      const json& g = s["partners"]["greedy"];
      const double a = g.value("agent_deliveries", 0.0), p = g.value("partner_deliveries", 0.0);
      return a + p > 0 ? a / (a + p) : 0.0;
    });
    char b[64];
    std::snprintf(b, sizeof b, " %.0f %% |", 100 * own.mean);
    md << b << "\n";
  }
  // 2. Probes: who can cook.
  md << "\nProbes — can the partner cook? Return with itself, with `stay` and with `random`, and its own soups "
        "per episode with `stay` (mean over seeds):\n\n| method | self | stay | random | own soups with stay |\n|---|---|---|---|---|\n";
  for (auto it = methods.begin(); it != methods.end(); ++it) {
    const json& m = it.value();
    if (m["seeds"].empty() || !m["seeds"][0].contains("probes")) continue;
    const int n = static_cast<int>(m["seeds"].size());
    md << "| " << it.key();
    for (const char* p : {"self", "stay", "random"}) {
      const agents::Summary s = OverSeeds(m["seeds"], [&](const json& x) { return x["probes"][p]["mean"].get<double>(); });
      md << " | " << PlusMinus(s.mean, s.stderr_, n);
    }
    const agents::Summary s =
        OverSeeds(m["seeds"], [&](const json& x) { return x["probes"]["stay"].value("agent_deliveries", 0.0); });
    char b[32];
    std::snprintf(b, sizeof b, "%.2f", s.mean);
    md << " | " << b << " |\n";
  }
  // 3. Per test partner.
  const ReportMatrix mx = PipelineMatrix(r);
  if (!mx.rows.empty()) {
    md << "\nPer test partner (mean ± s.e. over seeds):\n\n| method |";
    for (const std::string& c : mx.cols) md << " " << c << " |";
    md << "\n|---|";
    for (size_t c = 0; c < mx.cols.size(); ++c) md << "---|";
    md << "\n";
    for (size_t i = 0; i < mx.rows.size(); ++i) {
      const int n = static_cast<int>(methods[mx.rows[i]]["seeds"].size());
      md << "| " << mx.rows[i] << " |";
      for (size_t c = 0; c < mx.cols.size(); ++c) md << " " << PlusMinus(mx.mean[i][c], mx.se[i][c], n) << " |";
      md << "\n";
    }
  }
  // 4. GOAT's paired difference with every method, over the test partners.
  if (methods.contains("goat") && !mx.cols.empty()) {
    md << "\nGOAT's paired difference with each method: per test partner, GOAT's mean over seeds minus the "
          "method's; mean over the " << mx.cols.size() << " test partners with a 95 % t interval.\n\n"
          "| GOAT minus | difference | 95 % interval |\n|---|---|---|\n";
    for (auto it = methods.begin(); it != methods.end(); ++it) {
      if (it.key() == "goat") continue;
      std::vector<double> d;
      for (const std::string& c : mx.cols) d.push_back(MeanOf(methods["goat"], c) - MeanOf(it.value(), c));
      const agents::Summary s = agents::Summarize(d);
      char b[128];
      if (s.n > 1) {
        const double h = agents::StudentTQuantile(0.975, s.n - 1) * s.stderr_;
        std::snprintf(b, sizeof b, "| %s | %+.1f | [%+.1f, %+.1f] |\n", it.key().c_str(), s.mean, s.mean - h, s.mean + h);
      } else {
        std::snprintf(b, sizeof b, "| %s | %+.1f | – |\n", it.key().c_str(), s.mean);
      }
      md << b;
    }
  }
  // 5. The orderings of algorithms §5.3, on the test mean.
  {
    struct Order {
      const char *a, *b;
      bool strict;
    };
    const Order orders[] = {{"goat", "gamma", false}, {"gamma", "fcp", false}, {"goat", "mep", false},
                            {"goat", "minimax", true}, {"goat", "fcp", false}};
    std::ostringstream o;
    for (const Order& x : orders) {
      if (!methods.contains(x.a) || !methods.contains(x.b)) continue;
      const double ma = methods[x.a]["held_out"]["mean"].get<double>(), mb = methods[x.b]["held_out"]["mean"].get<double>();
      const double se = std::max(methods[x.a]["held_out"]["se"].get<double>(), methods[x.b]["held_out"]["se"].get<double>());
      const bool held = x.strict ? ma > mb : ma >= mb;
      const char* verdict = held ? "held" : (!x.strict && mb - ma <= se) ? "not held (a tie within one s.e.)" : "not held";
      char b[200];
      std::snprintf(b, sizeof b, "| %s %s %s | %.1f vs %.1f | %s |\n", x.a, x.strict ? ">" : "≥", x.b, ma, mb, verdict);
      o << b;
    }
    if (!o.str().empty())
      md << "\nOrderings of algorithms §5.3 (test mean over seeds):\n\n| ordering | test means | |\n|---|---|---|\n"
         << o.str();
  }
  // 6. The adversary's latents and regret (seed 1 of each latent method).
  for (auto it = methods.begin(); it != methods.end(); ++it) {
    const MethodInfo* mi = nullptr;
    for (const MethodInfo& m : Methods())
      if (m.name == it.key()) mi = &m;
    if (!mi || mi->trainer != "goat") continue;
    const fs::path run = dir / "coop" / it.key() / "seed1";
    if (!fs::exists(run / "metrics.jsonl")) continue;
    std::vector<json> rows = Lines(run / "metrics.jsonl");
    std::map<int64_t, json> lat;
    for (auto& [i, l] : ReadLatents(run)) lat[i] = l;
    std::vector<double> regret;
    for (json& j : rows) {
      const int64_t i = j.value("iteration", int64_t{0});
      if (lat.count(i) && !j.contains("latents")) j["latents"] = lat[i];
      if (j.contains("adversary") && j["adversary"]["raw_regret"].is_number())
        regret.push_back(j["adversary"]["raw_regret"].get<double>());
    }
    const LatentTrace t = ReadLatentTrace(rows);
    if (t.iterations.empty()) continue;
    auto third = [&](const std::vector<double>& v, int k) {
      const size_t a = v.size() * k / 3, b = v.size() * (k + 1) / 3;
      double pos = 0;
      for (size_t i = a; i < b; ++i) pos += v[i] > 0;
      return b > a ? pos / static_cast<double>(b - a) : 0.0;
    };
    char b[400];
    std::snprintf(b, sizeof b,
                  "\n%s seed 1: mean |z'| %.2f in the first iteration, %.2f in the last (prior E|z| %.2f); share "
                  "outside the prior's 95%% ball %.2f -> %.2f",
                  it.key().c_str(), t.mean_norm.front(), t.mean_norm.back(), t.prior_mean_norm, t.outside_ball.front(),
                  t.outside_ball.back());
    md << b;
    if (!regret.empty()) {
      std::snprintf(b, sizeof b, "; raw regret positive in %.0f %% / %.0f %% / %.0f %% of the iterations of each third",
                    100 * third(regret, 0), 100 * third(regret, 1), 100 * third(regret, 2));
      md << b;
    }
    md << ".\n";
    if (fig.latents.count(it.key())) md << "\n![" << it.key() << " latents](" << fig.latents.at(it.key()) << ")\n";
  }
  // 7. The VAE with its κ.
  if (fs::exists(dir / "vae" / "selection.json") && plan.is_object()) {
    const json sel = json::parse(ReadAll((dir / "vae" / "selection.json").string()), nullptr, false);
    const double k = SelectedKappa(dir / "vae", plan.value("kappa", 46.0));
    if (!sel.is_discarded() && k >= 0) {
      const json& e = sel["kappa"][KappaLabel(k)];
      char b[320];
      std::snprintf(b, sizeof b,
                    "\nVAE (kappa %s): epoch %d, validation LL %.1f per 100-step sequence, KL %.2f, accuracy %.3f",
                    KappaLabel(k).c_str(), e["epoch"].get<int>(), e["val_ll"].get<double>(), e["val_kl"].get<double>(),
                    e["val_accuracy"].get<double>());
      md << b;
      if (sel.contains("marginal_baseline")) {
        std::snprintf(b, sizeof b, "; the marginal-action baseline: LL %.1f, accuracy %.3f",
                      sel["marginal_baseline"]["val_ll"].get<double>(),
                      sel["marginal_baseline"]["val_accuracy"].get<double>());
        md << b;
      }
      md << ".\n";
    }
  }
  // 8. The gate and the stages.
  const json& g = r["gate"];
  md << "\nQuality gate (self-play of the population finals, 8 episodes a seat): ";
  char b[160];
  if (g.contains("sp_finals")) {
    std::snprintf(b, sizeof b, "SP %.1f", g["sp_finals"].get<double>());
    md << b;
  }
  if (g.contains("mep_finals")) {
    std::snprintf(b, sizeof b, ", MEP %.1f", g["mep_finals"].get<double>());
    md << b;
  }
  std::snprintf(b, sizeof b, " (gate %.0f: %s).\n", g["gate"].get<double>(), g["passed"].get<bool>() ? "passed" : "FAILED");
  md << b;
  md << "\n| stage | wall time (s) | jobs | env steps | env steps/s |\n|---|---|---|---|---|\n";
  double longest = 0;
  std::string longest_name;
  for (auto it = r["stages_wall_s"].begin(); it != r["stages_wall_s"].end(); ++it) {
    const json st = json::parse(ReadAll((dir / "stages" / (it.key() + ".json")).string()), nullptr, false);
    const int jobs = st.is_discarded() ? 1 : st.value("jobs", 1);
    const int64_t steps = !st.is_discarded() && st.contains("env_steps") && st["env_steps"].is_number_integer()
                              ? st["env_steps"].get<int64_t>()
                              : 0;
    const double wall = it.value().get<double>();
    if (steps > 0 && wall > 0)
      std::snprintf(b, sizeof b, "| %s | %.0f | %d | %lld | %.0f |\n", it.key().c_str(), wall, jobs,
                    static_cast<long long>(steps), steps / wall);
    else
      std::snprintf(b, sizeof b, "| %s | %.0f | %d | – | – |\n", it.key().c_str(), wall, jobs);
    md << b;
    if (it.value().get<double>() > longest) longest = it.value().get<double>(), longest_name = it.key();
  }
  if (!longest_name.empty()) {
    std::snprintf(b, sizeof b, "\nLongest stage: %s, %.1f min (over all its jobs).\n", longest_name.c_str(), longest / 60);
    md << b;
  }
  if (!fig.curves.empty()) md << "\n![learning curves](" << fig.curves << ")\n";
  if (!fig.matrix.empty()) md << "\n![evaluation matrix](" << fig.matrix << ")\n";
  if (!fig.error.empty()) md << "\n(figures not drawn: " << fig.error << ")\n";
  return md.str();
}

}  // namespace goat::training
