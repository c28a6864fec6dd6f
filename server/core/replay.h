// Saves finished games as JSON lines (one step per line, overcooked_ai human-data schema plus
// extras) on a background thread, so a tick never waits for the disk. Files are written to a
// temporary name, flushed and renamed, so a crash never leaves a half replay under the final
// name.
#pragma once

#include <condition_variable>
#include <deque>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace goat::server {

class ReplayWriter {
 public:
  explicit ReplayWriter(std::string dir);
  ~ReplayWriter();  // writes everything queued, then stops
  // Queues a replay; `name` is the file name (no directory parts).
  void Save(std::string name, std::vector<std::string> lines);
  // Blocks until everything queued so far is on disk.
  void Flush();
  const std::string& dir() const { return dir_; }
  uint64_t written() const;
  uint64_t failed() const;

 private:
  void Loop();
  std::string dir_;
  mutable std::mutex mu_;
  std::condition_variable cv_, done_cv_;
  std::deque<std::pair<std::string, std::vector<std::string>>> queue_;
  bool stop_ = false;
  int busy_ = 0;
  uint64_t written_ = 0, failed_ = 0;
  std::thread thread_;
};

}  // namespace goat::server
