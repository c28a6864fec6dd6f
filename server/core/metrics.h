// Server-wide counters shared by every game and connection (lock-free; read by `goat bench
// server` and the health route).
#pragma once

#include <array>
#include <atomic>
#include <cstdint>

namespace goat::server {

// Tick lateness in 50-µs buckets up to 200 ms, plus the maximum.
class LatenessHistogram {
 public:
  static constexpr int kBuckets = 4000;
  static constexpr double kBucketMs = 0.05;
  void Add(double ms);
  uint64_t count() const { return count_.load(std::memory_order_relaxed); }
  double max_ms() const { return static_cast<double>(max_us_.load(std::memory_order_relaxed)) / 1000.0; }
  // The q-quantile (0..1) in milliseconds, the upper edge of its bucket.
  double Quantile(double q) const;
  void Clear();

 private:
  std::array<std::atomic<uint64_t>, kBuckets + 1> buckets_{};
  std::atomic<uint64_t> count_{0};
  std::atomic<uint64_t> max_us_{0};
};

struct Metrics {
  LatenessHistogram tick_lateness;
  std::atomic<uint64_t> ticks{0};
  std::atomic<uint64_t> games_started{0};
  std::atomic<uint64_t> games_finished{0};
  std::atomic<int64_t> games_live{0};
  std::atomic<int64_t> connections{0};
  std::atomic<uint64_t> agent_deadline_misses{0};
  std::atomic<uint64_t> dropped_inputs{0};
  std::atomic<uint64_t> states_coalesced{0};
  std::atomic<uint64_t> protocol_errors{0};
  // Refusals and limits hit (each also logged).
  std::atomic<uint64_t> budget_waits{0};          // lockstep steps held back by the step budget
  std::atomic<uint64_t> store_waits{0};           // ticks held back until recorded steps were durable
  std::atomic<uint64_t> refused_connections{0};   // connection caps (per address or global)
  std::atomic<uint64_t> refused_games{0};         // game caps (per address or global)
  std::atomic<uint64_t> refused_auth{0};          // bad or missing tokens
  std::atomic<uint64_t> rate_limited{0};          // messages dropped by a rate limit
  std::atomic<uint64_t> hello_timeouts{0};
  std::atomic<uint64_t> games_expired{0};         // open seats nobody joined
  std::atomic<uint64_t> http_errors{0};           // 400s for framing errors
  std::atomic<uint64_t> accept_backoffs{0};       // EMFILE and friends
};

}  // namespace goat::server
