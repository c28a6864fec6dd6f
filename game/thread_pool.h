// A fixed pool of worker threads running one parallel-for at a time. The calling thread takes
// part, so a pool of T threads starts T - 1 workers.
#pragma once

#include <condition_variable>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace goat {

class ThreadPool {
 public:
  explicit ThreadPool(int num_threads);
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int num_threads() const { return static_cast<int>(workers_.size()) + 1; }

  // Runs fn(chunk) for chunk = 0 .. num_chunks-1 across the threads and waits for all of them.
  // Chunks are handed out statically (chunk k on thread k mod T), so the work a thread does is
  // deterministic.
  void ParallelFor(int num_chunks, const std::function<void(int)>& fn);

 private:
  void Worker(int index);

  std::vector<std::thread> workers_;
  std::mutex mu_;
  std::condition_variable start_cv_, done_cv_;
  const std::function<void(int)>* job_ = nullptr;
  int job_chunks_ = 0;
  long generation_ = 0;
  int pending_ = 0;
  bool stop_ = false;
};

}  // namespace goat
