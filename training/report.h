// The Overcooked pipeline's report (report.md) and the data of its figures, from results.json and
// the pipeline directory: the method table on the test set (mean ± s.e. over seeds, per partner),
// who did the work (the cooperator's own soups), the probes (self, stay, random), the validation
// set, GOAT's paired difference with every method (95 % interval over the test partners), the
// orderings of algorithms §5.3 held or not, the VAE and its κ, the quality gate and stage times.
// The CLI only draws the figures (curves.png, matrix.png, per-run plots) and writes the file.
#pragma once

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace goat::training {

struct ReportSeries {
  std::string name;
  std::vector<double> x, y;
};

// Per method, the mean over seeds of its cooperators' in-training evaluation (the mean over the
// validation partners; greedy and bc_* aside) against env steps.
std::vector<ReportSeries> PipelineCurves(const std::filesystem::path& dir, const nlohmann::json& results);

struct ReportMatrix {
  std::vector<std::string> rows, cols;
  std::vector<std::vector<double>> mean, se;  // over seeds
};
// Methods × test partners.
ReportMatrix PipelineMatrix(const nlohmann::json& results);

// The figures the CLI drew (paths relative to the pipeline directory; empty: not drawn).
struct ReportFigures {
  std::string curves, matrix;
  std::map<std::string, std::string> latents;  // method → its seed-1 latent plot
  std::string error;                           // why figures are missing, if they are
};

std::string PipelineReport(const std::filesystem::path& dir, const nlohmann::json& results,
                           const ReportFigures& figures);

// "12.3 ± 4.5", "12.3 ± –" for one value.
std::string PlusMinus(double mean, double se, int n);

}  // namespace goat::training
