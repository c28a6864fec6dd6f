#include "server/store/store.h"

#include <algorithm>
#include <chrono>
#include <ctime>
#include <filesystem>
#include <set>
#include <thread>

#include "server/core/log.h"

namespace goat::server::store {
namespace {

constexpr const char* kSchema = R"SQL(
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
-- One row per participant of a study; `token` is the random value of their HttpOnly cookie.
CREATE TABLE IF NOT EXISTS participants(
  id TEXT PRIMARY KEY,
  study_id TEXT NOT NULL,
  token TEXT NOT NULL UNIQUE,
  csrf TEXT NOT NULL,
  status TEXT NOT NULL,          -- active | completed | withdrawn | abandoned | excluded | ended
  outcome TEXT,                  -- complete | no_consent | failed_quiz | withdrawn | timed_out | technical_problem
  stage TEXT NOT NULL,
  round INTEGER NOT NULL DEFAULT 0,
  attempt INTEGER NOT NULL DEFAULT 1,
  is_test INTEGER NOT NULL DEFAULT 0,
  created_at TEXT NOT NULL,
  consented_at TEXT,
  ended_at TEXT,
  last_activity_ms INTEGER NOT NULL,
  plan TEXT,
  quiz_attempts INTEGER NOT NULL DEFAULT 0,
  completion_code TEXT,
  withdraw_delete INTEGER,
  exclusion TEXT,
  client TEXT
);
CREATE INDEX IF NOT EXISTS participants_study ON participants(study_id, status);
-- Prolific identifiers, apart from everything else (left out of exports by default).
CREATE TABLE IF NOT EXISTS prolific(
  participant_id TEXT PRIMARY KEY REFERENCES participants(id) ON DELETE CASCADE,
  study_id TEXT NOT NULL,
  prolific_pid TEXT NOT NULL,
  prolific_study_id TEXT,
  session_ids TEXT NOT NULL,
  UNIQUE(study_id, prolific_pid)
);
CREATE TABLE IF NOT EXISTS trials(
  id TEXT PRIMARY KEY,
  study_id TEXT NOT NULL,
  participant_id TEXT NOT NULL REFERENCES participants(id) ON DELETE CASCADE,
  round INTEGER NOT NULL,
  kind TEXT NOT NULL,            -- practice | main
  attempt INTEGER NOT NULL,
  layout TEXT NOT NULL,
  old_dynamics INTEGER NOT NULL,
  horizon INTEGER NOT NULL,
  tick_ms INTEGER NOT NULL,
  human_seat INTEGER NOT NULL,
  agent_type TEXT NOT NULL,
  agent TEXT NOT NULL,
  agent_seed INTEGER NOT NULL,
  game_seed INTEGER NOT NULL,
  position INTEGER NOT NULL,
  plan_row INTEGER NOT NULL,
  status TEXT NOT NULL,          -- running | complete | interrupted | aborted | restarted
  started_at TEXT NOT NULL,
  ended_at TEXT,
  end_reason TEXT,
  steps INTEGER NOT NULL DEFAULT 0,
  score REAL NOT NULL DEFAULT 0,
  meta TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX IF NOT EXISTS trials_participant ON trials(participant_id, round);
CREATE INDEX IF NOT EXISTS trials_status ON trials(status);
-- One row per transition: the step record (server/core/record.h) as JSON.
CREATE TABLE IF NOT EXISTS steps(
  trial_id TEXT NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
  t INTEGER NOT NULL,
  record TEXT NOT NULL,
  PRIMARY KEY(trial_id, t)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS answers(
  participant_id TEXT NOT NULL REFERENCES participants(id) ON DELETE CASCADE,
  page TEXT NOT NULL,
  question_id TEXT NOT NULL,
  value TEXT NOT NULL,
  answered_at TEXT NOT NULL,
  PRIMARY KEY(participant_id, page, question_id)
);
CREATE TABLE IF NOT EXISTS events(
  id INTEGER PRIMARY KEY,
  participant_id TEXT REFERENCES participants(id) ON DELETE CASCADE,
  trial_id TEXT,
  kind TEXT NOT NULL,
  detail TEXT NOT NULL DEFAULT '{}',
  at TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS events_participant ON events(participant_id);
CREATE TABLE IF NOT EXISTS stages(
  participant_id TEXT NOT NULL REFERENCES participants(id) ON DELETE CASCADE,
  stage TEXT NOT NULL,
  round INTEGER NOT NULL,
  at TEXT NOT NULL
);
-- What happened without the data: deletions on withdrawal, exclusions.
CREATE TABLE IF NOT EXISTS audit(id INTEGER PRIMARY KEY, at TEXT NOT NULL, what TEXT NOT NULL);
)SQL";

}  // namespace

std::string IsoNow() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t s = std::chrono::system_clock::to_time_t(now);
  const int ms = static_cast<int>(
      std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000);
  std::tm tm{};
  gmtime_r(&s, &tm);
  char buf[40];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
  char out[48];
  std::snprintf(out, sizeof out, "%s.%03dZ", buf, ms);
  return out;
}

Store::Store(std::string path, size_t queue_capacity, StoreRetry retry)
    : path_(std::move(path)), capacity_(queue_capacity), retry_(retry) {
  namespace fs = std::filesystem;
  const fs::path parent = fs::path(path_).parent_path();
  std::error_code ec;
  if (!parent.empty()) fs::create_directories(parent, ec);
  writer_ = std::make_unique<Db>(path_);
  writer_->set_busy_timeout(retry_.busy_timeout_ms);
  writer_->Exec("BEGIN IMMEDIATE");
  writer_->Exec(kSchema);
  {
    Stmt s(*writer_, "INSERT OR IGNORE INTO meta(key, value) VALUES('schema_version', ?)");
    s.Bind(1, std::to_string(kSchemaVersion)).Run();
  }
  writer_->Exec("COMMIT");
  reader_ = std::make_unique<Db>(path_);
  thread_ = std::thread([this] { Loop(); });
}

Store::~Store() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void Store::Write(std::function<void(Db&)> fn, Done done, std::string trial, bool final_step, bool ends_trial) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    queue_.push_back({std::move(fn), std::move(done), std::move(trial), final_step, ends_trial});
  }
  cv_.notify_all();
}

void Store::WriteSync(std::function<void(Db&)> fn) {
  std::mutex m;
  std::condition_variable cv;
  bool finished = false, ok = false;
  std::string error;
  Write(std::move(fn), [&](bool o, const std::string& e) {
    std::lock_guard<std::mutex> lock(m);
    finished = true;
    ok = o;
    error = e;
    cv.notify_all();
  });
  std::unique_lock<std::mutex> lock(m);
  cv.wait(lock, [&] { return finished; });
  if (!ok) throw DbError(error);
}

void Store::Flush() {
  std::unique_lock<std::mutex> lock(mu_);
  idle_cv_.wait(lock, [&] { return queue_.empty() && !busy_; });
}

size_t Store::queue_depth() const {
  std::lock_guard<std::mutex> lock(mu_);
  return queue_.size();
}

void Store::Loop() {
  for (;;) {
    std::deque<Item> batch;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [&] { return stop_ || !queue_.empty(); });
      if (queue_.empty() && stop_) return;
      batch.swap(queue_);
      busy_ = true;  // Flush() must not see an idle store while this batch waits for an end item
      // A trial's final step waits (briefly) for the end item that follows it, so the trial is
      // complete in the transaction that commits its last step.
      auto open_ends = [&] {
        std::set<std::string> waiting;
        for (const auto& it : batch) {
          if (it.final_step) waiting.insert(it.trial);
          if (it.ends_trial) waiting.erase(it.trial);
        }
        return waiting;
      };
      const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(200);
      while (!open_ends().empty() && !stop_) {
        if (queue_.empty() && cv_.wait_until(lock, deadline) == std::cv_status::timeout) break;
        while (!queue_.empty()) {
          batch.push_back(std::move(queue_.front()));
          queue_.pop_front();
        }
      }
      busy_ = true;
    }
    const auto start = std::chrono::steady_clock::now();
    std::vector<std::pair<bool, std::string>> results;
    bool committed = false;
    std::string batch_error;
    for (int attempt = 0;; ++attempt) {
      results.assign(batch.size(), {true, ""});
      bool transient = false;
      try {
        writer_->Exec("BEGIN IMMEDIATE");
        for (size_t i = 0; i < batch.size(); ++i) {
          writer_->Exec("SAVEPOINT item");
          try {
            batch[i].fn(*writer_);
            writer_->Exec("RELEASE item");
          } catch (const DbError& e) {
            // A failure that may pass fails the whole batch, to be tried again as a whole.
            if (e.transient()) throw;
            results[i] = {false, e.what()};
            writer_->Exec("ROLLBACK TO item");
            writer_->Exec("RELEASE item");
          } catch (const std::exception& e) {
            results[i] = {false, e.what()};
            writer_->Exec("ROLLBACK TO item");
            writer_->Exec("RELEASE item");
          }
        }
        writer_->Exec("COMMIT");
        committed = true;
      } catch (const std::exception& e) {
        batch_error = e.what();
        const auto* db = dynamic_cast<const DbError*>(&e);
        transient = db && db->transient();
        try {
          writer_->Exec("ROLLBACK");
        } catch (...) {
        }
      }
      if (committed) break;
      const double waited = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
      if (!transient || waited >= retry_.retry_for_ms) {
        failures_.fetch_add(batch.size());
        log::Error("store_commit_failed", {{"error", batch_error}, {"items", batch.size()}, {"attempts", attempt + 1},
                                           {"gave_up_after_ms", static_cast<int64_t>(waited)}});
        break;
      }
      retries_.fetch_add(1);
      if (attempt == 0) log::Error("store_commit_retrying", {{"error", batch_error}, {"items", batch.size()}});
      std::this_thread::sleep_for(std::chrono::milliseconds(std::min(1000, 50 << std::min(attempt, 5))));
    }
    if (committed)
      for (const auto& [ok, error] : results)
        if (!ok) {
          failures_.fetch_add(1);
          log::Error("store_write_failed", {{"error", error}});
        }
    commits_.fetch_add(1);
    items_.fetch_add(batch.size());
    last_commit_us_ = static_cast<uint64_t>(
        std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now() - start).count());
    for (size_t i = 0; i < batch.size(); ++i) {
      if (!batch[i].done) continue;
      if (committed) {
        batch[i].done(results[i].first, results[i].second);
      } else {
        batch[i].done(false, batch_error);
      }
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      busy_ = false;
    }
    idle_cv_.notify_all();
  }
}

namespace {

class TrialRecorderImpl final : public Recorder, public std::enable_shared_from_this<TrialRecorderImpl> {
 public:
  TrialRecorderImpl(Store& store, std::string trial, std::string participant, Store::Finish finish)
      : store_(store), trial_(std::move(trial)), participant_(std::move(participant)), finish_(std::move(finish)) {}

  void Step(const StepRecord& step) override {
    if (terrain_.empty()) terrain_ = TerrainJson(*step.layout);
    std::string json = StepRecordJson(step, terrain_);
    ++queued_;
    auto self = shared_from_this();
    const int t = step.t;
    store_.Write(
        [trial = trial_, t, json = std::move(json)](Db& db) {
          // A trial deleted meanwhile (a withdrawal asking for deletion) takes no more steps.
          Stmt s(db, "INSERT INTO steps(trial_id, t, record) SELECT ?1, ?2, ?3 WHERE EXISTS (SELECT 1 FROM trials WHERE id = ?1)");
          s.Bind(1, trial).Bind(2, t).Bind(3, json).Run();
          Stmt u(db, "UPDATE trials SET steps = ? WHERE id = ?");
          u.Bind(1, t + 1).Bind(2, trial).Run();
        },
        [self](bool ok, const std::string& error) {
          if (!ok) {
            self->failed_.fetch_add(1);
            log::Error("step_not_recorded", {{"trial", self->trial_}, {"error", error}});
          }
          self->settled_.fetch_add(1, std::memory_order_release);
        },
        trial_, step.t + 1 >= step.horizon, false);
  }

  // A step that failed is never durable: the game holds, and ends the round ("storage") once
  // Failed() says the store gave up on it.
  bool Durable() const override {
    return failed_.load(std::memory_order_acquire) == 0 && settled_.load(std::memory_order_acquire) >= queued_;
  }
  bool Failed() const override { return failed_.load(std::memory_order_acquire) > 0; }

  void Event(const std::string& kind, const std::string& detail) override {
    store_.Write([trial = trial_, participant = participant_, kind, detail, at = IsoNow()](Db& db) {
      // Not for a trial deleted meanwhile (a withdrawal asking for deletion).
      Stmt e(db, "INSERT INTO events(participant_id, trial_id, kind, detail, at) SELECT ?1, ?2, ?3, ?4, ?5 "
                 "WHERE EXISTS (SELECT 1 FROM trials WHERE id = ?2)");
      e.Bind(1, participant).Bind(2, trial).Bind(3, kind).Bind(4, detail).Bind(5, at).Run();
    });
  }

  void End(const std::string& reason, int steps, double score, std::function<void()> durable) override {
    auto self = shared_from_this();
    store_.Write([self, reason, steps, score](Db& db) { self->finish_(db, reason, steps, score); },
                 [self, durable = std::move(durable)](bool ok, const std::string& error) {
                   if (!ok) log::Error("trial_end_not_recorded", {{"trial", self->trial_}, {"error", error}});
                   if (durable) durable();
                 },
                 trial_, false, true);
  }

 private:
  Store& store_;
  std::string trial_, participant_;
  Store::Finish finish_;
  std::string terrain_;
  uint64_t queued_ = 0;  // the game's context only
  std::atomic<uint64_t> settled_{0}, failed_{0};
};

}  // namespace

std::shared_ptr<Recorder> Store::TrialRecorder(const std::string& trial_id, const std::string& participant_id,
                                               Finish finish) {
  return std::make_shared<TrialRecorderImpl>(*this, trial_id, participant_id, std::move(finish));
}

}  // namespace goat::server::store
