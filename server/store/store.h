// The study database (spec server-and-study §4.8, §5.2): SQLite in WAL mode with
// synchronous=FULL, `data/goat.db` by default. One writer thread commits everything queued in one
// transaction per batch (group commit; each item in its own savepoint, so one failing item does
// not take the others down); the tick path only enqueues. A step is durable before the game
// sends the next tick's state (TrialRecorder::Durable), a trial's last step and its `complete`
// status are committed in the same transaction, and answers, consent and stage changes are
// committed before the server acknowledges them (WriteSync). Reads use a second connection.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "server/core/record.h"
#include "server/store/sqlite.h"

namespace goat::server::store {

// How the writer treats a batch that failed for a reason that may pass (the database locked
// elsewhere, a full disk, an I/O error): it rolls the whole batch back and tries it again, backing
// off up to 1 s, for up to `retry_for_ms`; only then do its items fail (a trial's steps: the
// recorder reports Failed(), and the game ends the round with reason "storage"). Nothing is
// treated as written that was not committed.
struct StoreRetry {
  int busy_timeout_ms = 5000;  // SQLite's own wait for a lock, per attempt
  int retry_for_ms = 20000;
};

class Store {
 public:
  // Opens or creates the database (and its folder), creates the schema, starts the writer.
  // `queue_capacity`: above this many queued items `overloaded()` is true (callers then stop
  // starting new rounds); nothing queued is ever dropped.
  explicit Store(std::string path, size_t queue_capacity = 100000, StoreRetry retry = {});
  ~Store();  // commits everything queued, then stops
  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;

  using Done = std::function<void(bool ok, const std::string& error)>;
  // Runs `fn` on the writer thread in the next batch; `done` once that batch is committed.
  // `trial` / `final_step` / `ends_trial`: a trial's final step is never committed without the
  // end item that follows it.
  void Write(std::function<void(Db&)> fn, Done done = nullptr, std::string trial = "",
             bool final_step = false, bool ends_trial = false);
  // Write and wait for the commit; throws DbError if fn failed.
  void WriteSync(std::function<void(Db&)> fn);
  // Runs fn on the read connection (serialised with other reads).
  template <class F>
  auto Read(F fn) {
    std::lock_guard<std::mutex> lock(read_mu_);
    return fn(*reader_);
  }
  // Waits until everything queued so far is committed.
  void Flush();

  // A recorder writing one trial's steps into `steps` (the trial's row must exist). `finish`
  // runs in the transaction of the trial's end (after its last step): it sets the status.
  using Finish = std::function<void(Db&, const std::string& reason, int steps, double score)>;
  // Events of the game (pauses, focus loss) go to `events` under the participant.
  std::shared_ptr<Recorder> TrialRecorder(const std::string& trial_id, const std::string& participant_id,
                                          Finish finish);

  const std::string& path() const { return path_; }
  size_t queue_depth() const;
  bool overloaded() const { return queue_depth() > capacity_; }
  uint64_t commits() const { return commits_.load(); }
  uint64_t items_written() const { return items_.load(); }
  uint64_t failures() const { return failures_.load(); }
  uint64_t retries() const { return retries_.load(); }  // batches tried again
  double last_commit_ms() const { return last_commit_us_.load() / 1000.0; }

 private:
  struct Item {
    std::function<void(Db&)> fn;
    Done done;
    std::string trial;
    bool final_step = false;
    bool ends_trial = false;
  };
  void Loop();

  std::string path_;
  size_t capacity_;
  std::unique_ptr<Db> writer_, reader_;
  std::mutex read_mu_;
  mutable std::mutex mu_;
  std::condition_variable cv_, idle_cv_;
  std::deque<Item> queue_;
  bool busy_ = false;
  bool stop_ = false;
  StoreRetry retry_;
  std::atomic<uint64_t> commits_{0}, items_{0}, failures_{0}, retries_{0}, last_commit_us_{0};
  std::thread thread_;
};

// The schema version this build writes (meta.schema_version).
inline constexpr int kSchemaVersion = 1;

// UTC now as ISO 8601 with milliseconds ("2026-12-19T03:55:01.123Z").
std::string IsoNow();

}  // namespace goat::server::store
