// server/store: group commit, a trial's last step committed with its status, the recorder's
// durability signal, and no durable step lost when the process is killed with SIGKILL at
// random moments.
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <random>
#include <thread>

#include "game/overcooked.h"
#include "server/store/export.h"
#include "server/store/store.h"

namespace goat::server::store {
namespace {

namespace fs = std::filesystem;
namespace ov = goat::overcooked;

std::string TempDb(const std::string& name) {
  const fs::path d = fs::path(testing::TempDir()) / ("goat-store-" + name + "-" + std::to_string(getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return (d / "goat.db").string();
}

void AddTrial(Store& s, const std::string& trial) {
  s.WriteSync([&](Db& db) {
    Stmt p(db, "INSERT OR IGNORE INTO participants(id, study_id, token, csrf, status, stage, created_at, last_activity_ms) VALUES('p1','s','tok','c','active','round','now',0)");
    p.Run();
    Stmt t(db, "INSERT INTO trials(id, study_id, participant_id, round, kind, attempt, layout, old_dynamics, horizon, tick_ms, human_seat, agent_type, agent, agent_seed, game_seed, position, plan_row, status, started_at) VALUES(?, 's', 'p1', 1, 'main', 1, 'cramped_room', 0, ?, 150, 0, 'x', 'stay', 0, 0, 0, 0, 'running', 'now')");
    t.Bind(1, trial).Bind(2, 1000000).Run();
  });
}

StepRecord Record(const ov::Layout& L, int t, int horizon) {
  StepRecord r;
  r.layout = &L;
  r.state = L.start_state();
  r.t = t;
  r.horizon = horizon;
  r.trial_id = "tr";
  r.player_ids = {"p1", "ai:stay"};
  r.is_human = {true, false};
  return r;
}

int64_t Count(Store& s, const std::string& sql) {
  return s.Read([&](Db& db) {
    Stmt q(db, sql);
    q.Step();
    return q.Int(0);
  });
}

TEST(StudyStore, StepsBecomeDurableAndTheLastOneCommitsWithTheTrialsStatus) {
  const ov::Layout L = ov::Layout::Load("cramped_room");
  const std::string path = TempDb("durable");
  {
    Store s(path);
    AddTrial(s, "tr");
    auto rec = s.TrialRecorder("tr", "p1", [](Db& db, const std::string& reason, int steps, double score) {
      Stmt u(db, "UPDATE trials SET status = ?, steps = ?, score = ? WHERE id = 'tr'");
      u.Bind(1, reason == "horizon" ? "complete" : "interrupted").Bind(2, steps).Bind(3, score).Run();
    });
    for (int t = 0; t < 50; ++t) rec->Step(Record(L, t, 50));
    bool durable = false;
    rec->End("horizon", 50, 40, [&] { durable = true; });
    s.Flush();
    EXPECT_TRUE(rec->Durable());
    EXPECT_TRUE(durable);
    EXPECT_EQ(Count(s, "SELECT COUNT(*) FROM steps WHERE trial_id = 'tr'"), 50);
    EXPECT_EQ(Count(s, "SELECT COUNT(*) FROM trials WHERE status = 'complete' AND steps = 50"), 1);
    EXPECT_LT(s.commits(), 52u);  // group commit: fewer transactions than items
    EXPECT_EQ(s.failures(), 0u);
  }
  // Reopening keeps everything; the schema is created once.
  Store again(path);
  EXPECT_EQ(Count(again, "SELECT COUNT(*) FROM steps"), 50);
  EXPECT_EQ(Count(again, "SELECT value FROM meta WHERE key = 'schema_version'"), kSchemaVersion);
}

TEST(StudyStore, AFailingItemDoesNotTakeTheBatchDown) {
  Store s(TempDb("fail"));
  AddTrial(s, "tr");
  std::atomic<int> ok{0}, bad{0};
  for (int i = 0; i < 10; ++i)
    s.Write([i](Db& db) {
      if (i == 5) throw DbError("boom");
      Stmt e(db, "INSERT INTO events(participant_id, kind, at) VALUES('p1', 'x', 'now')");
      e.Run();
    }, [&](bool o, const std::string&) { (o ? ok : bad)++; });
  s.Flush();
  EXPECT_EQ(ok.load(), 9);
  EXPECT_EQ(bad.load(), 1);
  EXPECT_EQ(Count(s, "SELECT COUNT(*) FROM events"), 9);
  EXPECT_THROW(s.WriteSync([](Db&) { throw DbError("sync boom"); }), DbError);
}

// A child process records steps as fast as it can and writes each step's number to a pipe once
// the recorder says it is durable; the parent kills it with SIGKILL at a random moment. Every
// step the child reported durable must be in the database, ten times over.
TEST(StudyStore, KillNineLosesNoDurableStep) {
  std::mt19937 rng(12345);
  for (int round = 0; round < 10; ++round) {
    const std::string path = TempDb("kill" + std::to_string(round));
    { Store s(path); AddTrial(s, "tr"); }
    int fds[2];
    ASSERT_EQ(pipe(fds), 0);
    const pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      close(fds[0]);
      const ov::Layout L = ov::Layout::Load("cramped_room");
      Store s(path);
      auto rec = s.TrialRecorder("tr", "p1", [](Db&, const std::string&, int, double) {});
      for (int t = 0;; ++t) {
        rec->Step(Record(L, t, 1000000));
        while (!rec->Durable()) std::this_thread::sleep_for(std::chrono::microseconds(100));
        if (write(fds[1], &t, sizeof t) != sizeof t) _exit(3);
      }
    }
    close(fds[1]);
    const int wait_ms = std::uniform_int_distribution<int>(50, 400)(rng);
    std::this_thread::sleep_for(std::chrono::milliseconds(wait_ms));
    kill(pid, SIGKILL);
    int status = 0;
    waitpid(pid, &status, 0);
    int last = -1, t = 0;
    while (read(fds[0], &t, sizeof t) == sizeof t) last = t;
    close(fds[0]);
    ASSERT_GE(last, 0) << "the child recorded nothing in " << wait_ms << " ms";
    Store s(path);
    const int64_t present = Count(s, "SELECT COUNT(*) FROM steps WHERE trial_id = 'tr'");
    const int64_t max_t = Count(s, "SELECT COALESCE(MAX(t), -1) FROM steps WHERE trial_id = 'tr'");
    EXPECT_GE(present, last + 1) << "round " << round << " after " << wait_ms << " ms";
    EXPECT_EQ(present, max_t + 1) << "no gaps";
  }
}

}  // namespace
}  // namespace goat::server::store

namespace goat::server::store {
namespace {

// Issue 28 item 5: a database locked elsewhere (or a full disk) is waited out: the batch is tried
// again and no step is lost; a step the store cannot write within its retry bound fails the
// recorder, which is then never durable again.
TEST(StudyStore, ALockHeldElsewhereIsWaitedOutAndAStepBeyondTheBoundFailsTheRecorder) {
  const ov::Layout L = ov::Layout::Load("cramped_room");
  const std::string path = TempDb("retry");
  auto finish = [](Db&, const std::string&, int, double) {};
  {
    Store s(path, 100000, StoreRetry{20, 5000});
    AddTrial(s, "tr");
    auto rec = s.TrialRecorder("tr", "p1", finish);
    Db other(path);
    other.Exec("BEGIN EXCLUSIVE");
    for (int t = 0; t < 20; ++t) rec->Step(Record(L, t, 400));
    std::this_thread::sleep_for(std::chrono::milliseconds(600));
    EXPECT_FALSE(rec->Durable());
    EXPECT_FALSE(rec->Failed());
    other.Exec("COMMIT");
    s.Flush();
    EXPECT_TRUE(rec->Durable());
    EXPECT_EQ(Count(s, "SELECT COUNT(*) FROM steps WHERE trial_id = 'tr'"), 20);
    EXPECT_GT(s.retries(), 0u);
    EXPECT_EQ(s.failures(), 0u);
  }
  Store s(path, 100000, StoreRetry{20, 300});
  AddTrial(s, "tr2");
  auto rec = s.TrialRecorder("tr2", "p1", finish);
  Db other(path);
  other.Exec("BEGIN EXCLUSIVE");
  rec->Step(Record(L, 0, 400));
  for (int i = 0; i < 200 && !rec->Failed(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  EXPECT_TRUE(rec->Failed());
  EXPECT_FALSE(rec->Durable());
  other.Exec("COMMIT");
  rec->Step(Record(L, 1, 400));
  s.Flush();
  EXPECT_FALSE(rec->Durable());  // the lost step stays lost: the game must end the round
  EXPECT_EQ(Count(s, "SELECT COUNT(*) FROM steps WHERE trial_id = 'tr2' AND t = 0"), 0);
}

// answers.csv (issue 28 item 12): free text with a separator, tab or line break is quoted, and a
// formula start after any of them is made inert as at the start of the value.
TEST(StudyExport, FreeTextIsQuotedAndItsFormulaStartsAreInert) {
  EXPECT_EQ(CsvField(InertText("x;=cmd|' /C calc'!A0")), "\"x;'=cmd|' /C calc'!A0\"");
  EXPECT_EQ(CsvField(InertText("x\t=1+1")), "\"x\t'=1+1\"");
  EXPECT_EQ(CsvField(InertText("=1+1")), "'=1+1");
  EXPECT_EQ(CsvField(InertText("a,@SUM(A1)")), "\"a,'@SUM(A1)\"");
  EXPECT_EQ(CsvField(InertText("line\n-2")), "\"line\n'-2\"");
  EXPECT_EQ(CsvField(InertText("\tx")), "\"'\tx\"");
  EXPECT_EQ(CsvField(InertText("say \"hi\"")), "\"say \"\"hi\"\"\"");
  EXPECT_EQ(CsvField(InertText("plain text - fine")), "plain text - fine");
  EXPECT_EQ(CsvField(InertText("")), "");
}

}  // namespace
}  // namespace goat::server::store
