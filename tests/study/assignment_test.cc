// server/study: the study file's strict parsing and the assignment scheme's balance.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <set>

#include "game/check.h"
#include "server/study/assignment.h"
#include "server/study/config.h"

namespace goat::server::study {
namespace {

const std::string kReplica = std::string(GOAT_SOURCE_DIR) + "/studies/goat-replica.json";

TEST(StudyAssignment, WilliamsSquareForSixIsTheSpecsTable) {
  const std::vector<std::vector<int>> expected = {{0, 1, 5, 2, 4, 3}, {1, 2, 0, 3, 5, 4}, {2, 3, 1, 4, 0, 5},
                                                  {3, 4, 2, 5, 1, 0}, {4, 5, 3, 0, 2, 1}, {5, 0, 4, 1, 3, 2}};
  EXPECT_EQ(WilliamsSquare(6), expected);
}

TEST(StudyAssignment, WilliamsSquaresBalancePositionsAndNeighbours) {
  for (int n = 2; n <= 9; ++n) {
    const auto rows = WilliamsSquare(n);
    ASSERT_EQ(rows.size(), static_cast<size_t>(n % 2 ? 2 * n : n)) << n;
    std::map<std::pair<int, int>, int> at, pairs;
    for (const auto& r : rows) {
      ASSERT_EQ(std::set<int>(r.begin(), r.end()).size(), static_cast<size_t>(n));
      for (int p = 0; p < n; ++p) ++at[{p, r[p]}];
      for (int p = 0; p + 1 < n; ++p) ++pairs[{r[p], r[p + 1]}];
    }
    const int per_position = n % 2 ? 2 : 1;
    for (int p = 0; p < n; ++p)
      for (int c = 0; c < n; ++c) EXPECT_EQ((at[{p, c}]), per_position) << "n=" << n;
    for (int a = 0; a < n; ++a)
      for (int b = 0; b < n; ++b)
        if (a != b) {
          EXPECT_EQ((pairs[{a, b}]), per_position) << "n=" << n << " pair " << a << "," << b;
        }
  }
}

TEST(StudyAssignment, ThePlanIsDeterministicFromTheSeedAndTheParticipant) {
  StudyConfig c = LoadStudyConfig(kReplica);
  BalanceCounts counts;
  auto a = Assign(c, counts, "p-123"), b = Assign(c, counts, "p-123");
  ASSERT_TRUE(a && b);
  EXPECT_EQ(a->ToJson(), b->ToJson());
  EXPECT_EQ(Plan::FromJson(a->ToJson()).ToJson(), a->ToJson());
  ASSERT_EQ(a->rounds.size(), 6u);
  std::set<std::string> types;
  int seat0 = 0;
  for (const auto& r : a->rounds) {
    types.insert(r.agent_type);
    seat0 += r.human_seat == 0;
    EXPECT_EQ(r.layout, a->layout);
  }
  EXPECT_EQ(types.size(), 6u);  // each partner type exactly once
  EXPECT_EQ(seat0, 3);          // three rounds in each seat
  c.seed_base += 1;
  bool differs = false;
  for (int i = 0; i < 20 && !differs; ++i) {
    BalanceCounts none;
    const std::string id = "p-" + std::to_string(i);
    differs = Assign(c, none, id)->ToJson() != Assign(LoadStudyConfig(kReplica), none, id)->ToJson();
  }
  EXPECT_TRUE(differs);
}

// 40 and 400 completing participants with 20 % drop-outs: rows per layout differ by at most one,
// each type in each position within one (Latin square), seeds of a type within one, and the
// human's seat per type within one.
TEST(StudyAssignment, BalancedOver40And400ParticipantsWithDropOuts) {
  for (const char* order : {"latin_square", "least_used_position"}) {
    for (int n : {40, 400}) {
      StudyConfig c = LoadStudyConfig(kReplica);
      c.order = order;
      for (auto& l : c.layouts) l.quota = n / 2;
      for (uint64_t seed : {1, 2, 3}) {
        auto sim = SimulateAssignment(c, n, 0.2, seed);
        EXPECT_EQ(sim.completed, n);
        EXPECT_GT(sim.dropped, 0);
        auto imb = MeasureImbalance(c, sim.counts);
        EXPECT_EQ(imb.layouts, 0) << order << " n=" << n;
        EXPECT_LE(imb.rows, 1) << order << " n=" << n;
        // ZSC-Eval's greedy (least_used_position) fills positions one by one and its last
        // choices are forced: it keeps each type within 3 of the others per position (measured
        // 2–3 here), not within one; the Latin square is exact.
        EXPECT_LE(imb.positions, std::string(order) == "latin_square" ? 1 : 3) << order << " n=" << n;
        EXPECT_LE(imb.seeds, 1) << order << " n=" << n;
        EXPECT_LE(imb.seats, 1) << order << " n=" << n;
        for (const auto& l : c.layouts) EXPECT_EQ(sim.counts.per_layout[l.name], n / 2);
      }
    }
  }
  // With 20 per layout the six rows are used 4, 4, 3, 3, 3, 3 times (spec §4.4).
  StudyConfig c = LoadStudyConfig(kReplica);
  auto sim = SimulateAssignment(c, 40, 0.2, 9);
  for (const auto& l : c.layouts) {
    std::vector<int> rows;
    for (int r = 0; r < 6; ++r) rows.push_back(sim.counts.rows[{l.name, r}]);
    std::sort(rows.begin(), rows.end());
    EXPECT_EQ(rows, (std::vector<int>{3, 3, 3, 3, 4, 4}));
  }
}

TEST(StudyAssignment, FullQuotasAssignNobody) {
  StudyConfig c = LoadStudyConfig(kReplica);
  for (auto& l : c.layouts) l.quota = 2;
  auto sim = SimulateAssignment(c, 10, 0.0, 1);
  EXPECT_EQ(sim.completed, 4);
  EXPECT_FALSE(Assign(c, sim.counts, "late"));
}

TEST(StudyAssignment, RandomOrderIsAPermutation) {
  StudyConfig c = LoadStudyConfig(kReplica);
  c.order = "random";
  auto p = Assign(c, BalanceCounts{}, "x");
  ASSERT_TRUE(p);
  EXPECT_EQ(p->row, -1);
  std::set<std::string> types;
  for (const auto& r : p->rounds) types.insert(r.agent_type);
  EXPECT_EQ(types.size(), 6u);
}

std::string Minimal(const std::string& extra = "") {
  return R"({"id":"t","title":"T","prolific":{"completion_codes":{"complete":"C"}},"consent":"ok",
    "instructions":[{"title":"a","text":"b"}],
    "layouts":[{"name":"cramped_room","quota":2}],
    "agents":[{"type":"a","pattern":"stay","seeds":[0]},{"type":"b","pattern":"greedy","seeds":[0,1]}])" +
         extra + "}";
}

std::string ErrorOf(const std::string& text) {
  try {
    ParseStudyConfig(text, "s.json");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(StudyConfig, StrictParsingNamesTheKey) {
  EXPECT_EQ(ErrorOf(Minimal()), "");
  EXPECT_NE(ErrorOf(Minimal(R"(,"colour":1)")).find("key 'colour': unknown key"), std::string::npos);
  EXPECT_NE(ErrorOf(Minimal(R"(,"tick_ms":5)")).find("key 'tick_ms'"), std::string::npos);
  EXPECT_NE(ErrorOf(Minimal(R"(,"order":"sorted")")).find("key 'order': must be one of"), std::string::npos);
  EXPECT_NE(ErrorOf(Minimal(R"(,"rounds":{"steps":400,"practise":{}})")).find("key 'rounds.practise'"),
            std::string::npos);
  EXPECT_NE(ErrorOf(Minimal(R"(,"final_questions":[{"id":"q","text":"x","type":"likert","attention_expect":"Maybe"}])"))
                .find("key 'final_questions[0].attention_expect'"),
            std::string::npos);
  EXPECT_NE(ErrorOf(R"({"id":"Bad Id"})").find("key 'id'"), std::string::npos);
  EXPECT_NE(ErrorOf("[1]").find("must be an object"), std::string::npos);
  EXPECT_NE(ErrorOf("{").find("not valid JSON"), std::string::npos);
  StudyConfig c = ParseStudyConfig(Minimal(), "s.json");
  EXPECT_EQ(c.agents[1].agents.at("cramped_room"), (std::vector<std::string>{"greedy", "greedy"}));
  EXPECT_TRUE(c.practice.has_value());
}

TEST(StudyConfig, RemoteAgentsAreValidAndTheirLocalNamesStillChecked) {
  auto with = [](const std::string& pattern) {
    return R"({"id":"t","title":"T","prolific":{"completion_codes":{"complete":"C"}},"consent":"ok",
      "instructions":[{"title":"a","text":"b"}], "layouts":[{"name":"cramped_room","quota":2}],
      "agents":[{"type":"a","pattern":")" + pattern + R"(","seeds":[0]},{"type":"b","pattern":"greedy","seeds":[0]}]})";
  };
  // A worker's agent this machine does not know, and one it does: both fine.
  EXPECT_EQ(ValidateStudy(ParseStudyConfig(with("dds:only_on_the_worker"), "s.json"), "."), std::vector<std::string>{});
  EXPECT_EQ(ValidateStudy(ParseStudyConfig(with("dds:greedy"), "s.json"), "."), std::vector<std::string>{});
  // An embedded agent that does not exist is still a problem.
  EXPECT_EQ(ValidateStudy(ParseStudyConfig(with("no_such_agent"), "s.json"), ".").size(), 1u);
}

// Issue 28 item 13: the consent text is served to anyone, so consent_file names a file of the
// study file's folder only (no absolute path, no "..", no symlink out of it).
TEST(StudyConfig, TheConsentFileStaysInsideTheStudysFolder) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("goat-consent-" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "study" / "texts");
  std::ofstream(dir / "study" / "texts" / "consent.md") << "You may withdraw at any time.";
  std::ofstream(dir / "secret.txt") << "not for participants";
  fs::create_symlink(dir / "secret.txt", dir / "study" / "texts" / "link.md");
  auto with = [](const std::string& file) {
    return R"({"id":"t","title":"T","prolific":{"completion_codes":{"complete":"C"}},"consent_file":")" + file +
           R"(","instructions":[{"title":"a","text":"b"}],"layouts":[{"name":"cramped_room","quota":2}],
      "agents":[{"type":"a","pattern":"stay","seeds":[0]},{"type":"b","pattern":"greedy","seeds":[0]}]})";
  };
  const std::string base = (dir / "study").string();
  EXPECT_NE(ParseStudyConfig(with("texts/consent.md"), "s.json", base).consent.find("withdraw"), std::string::npos);
  for (const std::string& bad : std::vector<std::string>{"../secret.txt", "texts/../../secret.txt",
                                                         (dir / "secret.txt").string(), "texts/link.md",
                                                         "/etc/passwd", "."}) {
    try {
      ParseStudyConfig(with(bad), "s.json", base);
      ADD_FAILURE() << bad << " was accepted";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("consent_file"), std::string::npos) << e.what();
    }
  }
  fs::remove_all(dir);
}

TEST(StudyConfig, TheReplicaFileIsValid) {
  setenv("GOAT_CHECKPOINTS", (std::string(GOAT_SOURCE_DIR) + "/checkpoints").c_str(), 1);
  StudyConfig c = LoadStudyConfig(kReplica);
  EXPECT_EQ(c.id, "goat-replica");
  EXPECT_EQ(c.main_rounds(), 6);
  EXPECT_EQ(c.round_steps, 400);
  EXPECT_EQ(c.tick_ms, 150);
  EXPECT_NE(c.consent.find("Withdraw"), std::string::npos);
  EXPECT_EQ(ValidateStudy(c, std::string(GOAT_SOURCE_DIR) + "/web_static/instructions"), std::vector<std::string>{});
}

}  // namespace
}  // namespace goat::server::study
