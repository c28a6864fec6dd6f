#include "game/thread_pool.h"

#include <chrono>

#include "game/check.h"

namespace goat {

namespace {
inline void CpuRelax() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#endif
}
}  // namespace

ThreadPool::ThreadPool(int num_threads, int spin_us) : num_threads_(num_threads), spin_us_(spin_us) {
  GOAT_CHECK(num_threads >= 1, "a thread pool needs at least one thread");
  for (int i = 1; i < num_threads; ++i) workers_.emplace_back([this, i] { Worker(i); });
}

ThreadPool::~ThreadPool() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_.store(true);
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
  job_ = &fn;
  job_chunks_ = num_chunks;
  pending_.store(T - 1);
  generation_.fetch_add(1);  // publishes job_ and job_chunks_ (seq_cst)
  if (sleepers_.load() > 0) {
    std::lock_guard<std::mutex> lock(mu_);
    start_cv_.notify_all();
  }
  for (int c = 0; c < num_chunks; c += T) fn(c);
  for (int spins = 0; pending_.load(std::memory_order_acquire) != 0; ++spins) {
    if (spins < 4096) {
      CpuRelax();
    } else {
      std::this_thread::yield();
    }
  }
  job_ = nullptr;
}

void ThreadPool::Worker(int index) {
  long seen = 0;
  const int T = num_threads();
  using Clock = std::chrono::steady_clock;
  while (true) {
    // Spin for the next job, then sleep.
    auto deadline = Clock::now() + std::chrono::microseconds(spin_us_);
    int k = 0;
    while (generation_.load(std::memory_order_acquire) == seen &&
           !stop_.load(std::memory_order_relaxed)) {
      CpuRelax();
      if ((++k & 255) == 0 && Clock::now() > deadline) {
        std::unique_lock<std::mutex> lock(mu_);
        sleepers_.fetch_add(1);
        start_cv_.wait(lock, [&] { return stop_.load() || generation_.load() != seen; });
        sleepers_.fetch_sub(1);
        break;
      }
    }
    if (stop_.load()) return;
    seen = generation_.load(std::memory_order_acquire);
    const std::function<void(int)>* job = job_;
    const int chunks = job_chunks_;
    for (int c = index; c < chunks; c += T) (*job)(c);
    pending_.fetch_sub(1, std::memory_order_release);
  }
}

}  // namespace goat
