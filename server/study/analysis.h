// The first analysis of a study (spec server-and-study §4.10): per layout and partner type the
// mean team score of the main rounds with its standard error across participants; the relative
// improvement of the reference type (GOAT) over each other; paired comparisons within
// participant (paired t-test, Wilcoxon signed-rank, Holm over the comparisons, 95 % confidence
// intervals t-based and by a participant-level bootstrap, Cohen's d_z); order and seat effects
// by a within-participant regression; per-seed means; the exclusions with their counts.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "agents/stats.h"
#include "server/store/sqlite.h"

namespace goat::server::study {

// Statistics (exposed for the tests; agents/stats.h).
using agents::StudentTCdf;
using agents::StudentTQuantile;
struct Test {
  double statistic = 0;
  double p = 1;
};
Test PairedT(const std::vector<double>& d);     // H0: mean(d) = 0, two-sided
// Two-sided; exact for n ≤ 25 without ties (zeros dropped), else the normal approximation with
// the tie correction.
Test WilcoxonSignedRank(const std::vector<double>& d);
std::vector<double> Holm(const std::vector<double>& p);  // adjusted p-values, same order

struct AnalysisOptions {
  std::string study;
  std::string reference = "goat";  // the type compared with every other
  double idle_threshold = 0.25;    // human button presses per step below which a round is idle
  int bootstrap = 2000;
  uint64_t seed = 1;
};

// Reads the study's trials and answers; returns analysis.json's content.
nlohmann::json AnalyzeStudy(store::Db& db, const AnalysisOptions& o);
// The Markdown summary of an analysis.
std::string AnalysisMarkdown(const nlohmann::json& a);

}  // namespace goat::server::study
