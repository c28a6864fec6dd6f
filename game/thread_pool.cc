#include "game/thread_pool.h"

#include "game/check.h"

namespace goat {

ThreadPool::ThreadPool(int num_threads) {
  GOAT_CHECK(num_threads >= 1, "a thread pool needs at least one thread");
  for (int i = 1; i < num_threads; ++i) workers_.emplace_back([this, i] { Worker(i); });
}

ThreadPool::~ThreadPool() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  start_cv_.notify_all();
  for (auto& t : workers_) t.join();
}

void ThreadPool::ParallelFor(int num_chunks, const std::function<void(int)>& fn) {
  const int T = num_threads();
  if (T == 1 || num_chunks <= 1) {
    for (int c = 0; c < num_chunks; ++c) fn(c);
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    job_ = &fn;
    job_chunks_ = num_chunks;
    pending_ = T - 1;
    ++generation_;
  }
  start_cv_.notify_all();
  for (int c = 0; c < num_chunks; c += T) fn(c);
  std::unique_lock<std::mutex> lock(mu_);
  done_cv_.wait(lock, [this] { return pending_ == 0; });
  job_ = nullptr;
}

void ThreadPool::Worker(int index) {
  long seen = 0;
  const int T = num_threads();
  while (true) {
    const std::function<void(int)>* job;
    int chunks;
    {
      std::unique_lock<std::mutex> lock(mu_);
      start_cv_.wait(lock, [&] { return stop_ || generation_ != seen; });
      if (stop_) return;
      seen = generation_;
      job = job_;
      chunks = job_chunks_;
    }
    for (int c = index; c < chunks; c += T) (*job)(c);
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (--pending_ == 0) done_cv_.notify_one();
    }
  }
}

}  // namespace goat
