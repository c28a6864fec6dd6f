// A small pool of threads for request handlers that may block (database work, waits): the
// network's I/O threads, which also run the games, hand such work over and never wait themselves
// (issue 28 items 6, 8). The queue is bounded; past it Post refuses, so a flood is answered at once
// (503) instead of piling up.
#pragma once

#include <condition_variable>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace goat::server {

class BlockingWorkers {
 public:
  BlockingWorkers(int threads, size_t max_queued);
  ~BlockingWorkers();  // runs what is queued, then joins
  BlockingWorkers(const BlockingWorkers&) = delete;
  BlockingWorkers& operator=(const BlockingWorkers&) = delete;
  // Queues fn; false (fn not queued) when max_queued tasks already wait.
  bool Post(std::function<void()> fn);
  size_t queued() const;

 private:
  void Loop();
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> queue_;
  size_t max_queued_;
  bool stop_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace goat::server
