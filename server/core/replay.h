// Recording a game as it runs to a replay file: each step's record (server/core/record.h) becomes
// one JSON line (the overcooked_ai human-data schema plus extras).
// ReplayStore writes each recorded game to its own file in the replay folder:
//   - steps are appended (write(2)) as the game runs to NAME.jsonl.part, so kill -9 loses at most
//     the step in flight and memory does not grow with the horizon;
//   - at the end a last line {"game_over": {reason, steps, score, truncated}} is appended, the
//     file is fsync'd, renamed to NAME.jsonl and the folder fsync'd, on a background thread, and
//     only then is the game told the replay is durable (the game sends game_over after that);
//   - start-up recovers every NAME.jsonl.part left by a crash (complete lines kept, the end
//     reason "interrupted") and removes temporary files of older versions, saying so in the log;
//   - recording stops at a disk quota with a logged error; the replay says it was truncated.
// Readers of replays skip lines without a "state" (the game_over line).
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <map>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "server/core/record.h"

namespace goat::server {

class ReplayStore {
 public:
  // quota_bytes 0: no recording at all.
  ReplayStore(std::string dir, uint64_t quota_bytes);
  ~ReplayStore();  // finishes every queued finalisation, then stops
  ReplayStore(const ReplayStore&) = delete;
  ReplayStore& operator=(const ReplayStore&) = delete;

  // Recovers or removes what a crashed run left in the folder (logged), and indexes the
  // finished replays. Called once at start-up.
  void Recover();
  // A recorder writing the replay `name` (a plain file name ending in .jsonl) as the game runs
  // (the file is created at its first step); null when the quota is reached (logged).
  std::shared_ptr<Recorder> Open(const std::string& name);
  // Finished replays, newest first (names start with a UTC time stamp), at most n.
  std::vector<std::string> Newest(size_t n) const;
  bool Has(const std::string& name) const;
  // The newest n finished replays with what a list shows: layout, the players (human or
  // "ai:<agent>"), steps, final score, end reason, date (from the name). Read from each file's
  // first and last line once, then cached.
  struct Summary {
    std::string name, layout, date, reason;
    std::vector<std::string> players;
    int steps = 0;
    double score = 0;
  };
  std::vector<Summary> Summaries(size_t n) const;
  // Blocks until every queued finalisation is done.
  void Flush();
  const std::string& dir() const { return dir_; }
  uint64_t written() const { return written_.load(); }
  uint64_t failed() const { return failed_.load(); }
  uint64_t bytes() const { return bytes_.load(); }
  uint64_t quota_hits() const { return quota_hits_.load(); }

 private:
  friend class FileRecorder;
  struct Job {
    int fd = -1;
    std::string name;
    std::string end_line;
    std::function<void()> durable;
  };
  void Loop();
  void Queue(Job job);
  // Reserves n bytes of the quota; false (and one logged error) when it is used up.
  bool Reserve(uint64_t n, const std::string& name);
  void Finalise(Job& job);

  std::string dir_;
  uint64_t quota_;
  std::atomic<uint64_t> bytes_{0}, written_{0}, failed_{0}, quota_hits_{0};
  std::atomic<bool> quota_logged_{false};
  mutable std::mutex mu_;
  std::condition_variable cv_, done_cv_;
  std::deque<Job> queue_;
  std::set<std::string> index_;
  mutable std::map<std::string, Summary> summaries_;
  bool stop_ = false;
  int busy_ = 0;
  std::thread thread_;
};

}  // namespace goat::server
