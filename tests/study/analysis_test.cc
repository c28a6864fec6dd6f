// server/study analysis: the statistics against reference values (SciPy's), and a study's
// summary from a database written here.
#include <gtest/gtest.h>

#include <filesystem>
#include <unistd.h>

#include "server/store/store.h"
#include "server/study/analysis.h"

namespace goat::server::study {
namespace {

using nlohmann::json;

TEST(StudyAnalysis, StatisticsMatchReferenceValues) {
  // scipy.stats.ttest_1samp([1,2,3,4,5], 0): t = 4.242640687, p = 0.013236; t.ppf(0.975, 4) = 2.776445.
  auto t = PairedT({1, 2, 3, 4, 5});
  EXPECT_NEAR(t.statistic, 4.242640687, 1e-8);
  EXPECT_NEAR(t.p, 0.0132356, 1e-6);
  EXPECT_NEAR(StudentTQuantile(0.975, 4), 2.776445105, 1e-6);
  EXPECT_NEAR(StudentTCdf(0, 7), 0.5, 1e-12);
  EXPECT_NEAR(StudentTCdf(-2.0, 10), 0.036694, 1e-6);
  // scipy.stats.wilcoxon (exact): [1..5] → p = 0.0625; [1,-2,3,4,5,6] → W+ = 19, p = 0.09375.
  EXPECT_NEAR(WilcoxonSignedRank({1, 2, 3, 4, 5}).p, 0.0625, 1e-12);
  auto w = WilcoxonSignedRank({1, -2, 3, 4, 5, 6});
  EXPECT_EQ(w.statistic, 19);
  EXPECT_NEAR(w.p, 0.09375, 1e-12);
  EXPECT_EQ(WilcoxonSignedRank({0, 0}).p, 1);
  // Holm: [0.01, 0.04, 0.03] → [0.03, 0.06, 0.06].
  auto h = Holm({0.01, 0.04, 0.03});
  EXPECT_NEAR(h[0], 0.03, 1e-12);
  EXPECT_NEAR(h[1], 0.06, 1e-12);
  EXPECT_NEAR(h[2], 0.06, 1e-12);
}

TEST(StudyAnalysis, SummaryPairsWithinParticipantAndExcludesIdleRounds) {
  const std::string dir = testing::TempDir() + "/goat-analysis-" + std::to_string(getpid());
  std::filesystem::remove_all(dir);
  store::Store s(dir + "/goat.db");
  // Four participants; goat scores 40, 60, 80, 100, fcp 20 less each; participant 4 idles in a
  // round (no key presses) and is excluded; a fifth withdrew.
  s.WriteSync([](store::Db& db) {
    for (int p = 1; p <= 5; ++p) {
      store::Stmt q(db, "INSERT INTO participants(id, study_id, token, csrf, status, stage, created_at, last_activity_ms) VALUES(?, 's', ?, 'c', ?, 'done', 'now', 0)");
      q.Bind(1, "p" + std::to_string(p)).Bind(2, "tok" + std::to_string(p)).Bind(3, p == 5 ? "withdrawn" : "completed").Run();
      for (int k = 0; k < 2; ++k) {
        const std::string trial = "t" + std::to_string(p) + std::to_string(k);
        const double score = 20.0 * (p + 1) - (k == 1 ? 20 : 0);
        store::Stmt t(db, "INSERT INTO trials(id, study_id, participant_id, round, kind, attempt, layout, old_dynamics, horizon, tick_ms, human_seat, agent_type, agent, agent_seed, game_seed, position, plan_row, status, started_at, steps, score) VALUES(?, 's', ?, ?, 'main', 1, 'cramped_room', 0, 4, 150, ?, ?, 'x', 1, 0, ?, 0, 'complete', 'now', 4, ?)");
        t.Bind(1, trial).Bind(2, "p" + std::to_string(p)).Bind(3, k + 1).Bind(4, k).Bind(5, k == 0 ? "goat" : "fcp")
            .Bind(6, k).Bind(7, score).Run();
        for (int step = 0; step < 4; ++step) {
          const int human = p == 4 && k == 1 ? 4 : 2;  // p4's second round: STAY throughout
          json rec = {{"joint_action_codes", k == 0 ? json{human, 4} : json{4, human}}};
          store::Stmt st(db, "INSERT INTO steps(trial_id, t, record) VALUES(?, ?, ?)");
          st.Bind(1, trial).Bind(2, step).Bind(3, rec.dump()).Run();
        }
      }
    }
  });
  AnalysisOptions o;
  o.study = "s";
  json a = s.Read([&](store::Db& db) { return AnalyzeStudy(db, o); });
  EXPECT_EQ(a["participants"], 5);
  EXPECT_EQ(a["excluded"], 2);
  EXPECT_EQ(a["exclusion_reasons"]["idle main round"], 1);
  EXPECT_EQ(a["exclusion_reasons"]["withdrew"], 1);
  const json& L = a["layouts"]["cramped_room"];
  EXPECT_EQ(L["types"]["goat"]["n"], 3);
  EXPECT_DOUBLE_EQ(L["types"]["goat"]["mean"].get<double>(), 60);
  EXPECT_DOUBLE_EQ(L["types"]["fcp"]["mean"].get<double>(), 40);
  const json& c = L["comparisons"][0];
  EXPECT_EQ(c["baseline"], "fcp");
  EXPECT_DOUBLE_EQ(c["mean_difference"].get<double>(), 20);
  EXPECT_DOUBLE_EQ(c["relative_improvement"].get<double>(), 0.5);
  EXPECT_EQ(c["ci95_bootstrap"][0], 20);  // every pair differs by 20
  EXPECT_DOUBLE_EQ(L["order"]["slope_per_round"].get<double>(), -20);
  EXPECT_NE(AnalysisMarkdown(a).find("| goat | 3 | 60.00 |"), std::string::npos);
}

}  // namespace
}  // namespace goat::server::study
