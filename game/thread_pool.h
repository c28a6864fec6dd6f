// A fixed pool of worker threads running one parallel-for at a time. The calling thread takes
// part, so a pool of T threads starts T - 1 workers. Hand-offs are spin-then-block: a worker
// spins briefly for the next job (batched stepping issues jobs back to back, every ~100 µs) and
// only then sleeps on a condition variable.
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace goat {

class ThreadPool {
 public:
  explicit ThreadPool(int num_threads, int spin_us = 200);
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int num_threads() const { return num_threads_; }

  // Runs fn(chunk) for chunk = 0 .. num_chunks-1 across the threads and waits for all of them.
  // Chunks are handed out statically (chunk k on thread k mod T), so the work a thread does is
  // deterministic. Not reentrant: one ParallelFor at a time.
  void ParallelFor(int num_chunks, const std::function<void(int)>& fn);

 private:
  void Worker(int index);

  // Set before any worker starts: workers must not read workers_ while it is being filled.
  int num_threads_;
  int spin_us_;
  std::vector<std::thread> workers_;
  std::mutex mu_;
  std::condition_variable start_cv_;
  const std::function<void(int)>* job_ = nullptr;
  int job_chunks_ = 0;
  // Separate cache lines: workers spin on generation_ while the caller spins on pending_.
  alignas(64) std::atomic<long> generation_{0};
  alignas(64) std::atomic<int> pending_{0};
  alignas(64) std::atomic<int> sleepers_{0};
  std::atomic<bool> stop_{false};
};

}  // namespace goat
