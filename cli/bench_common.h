// Measurement helpers the `goat bench` subcommands share.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

#include "agents/policy.h"
#include "game/overcooked.h"
#include "game/rng.h"
#include "game/thread_pool.h"

namespace goat::cli {

// Calls fn once to warm up, then repeatedly for `seconds`; returns units_per_call × calls / s.
template <typename F>
double Rate(double seconds, double units_per_call, F&& fn) {
  using Clock = std::chrono::steady_clock;
  fn();
  int64_t n = 0;
  const auto t0 = Clock::now();
  double el = 0;
  while (el < seconds) {
    fn();
    ++n;
    el = std::chrono::duration<double>(Clock::now() - t0).count();
  }
  return static_cast<double>(n) * units_per_call / el;
}

// GFLOP/s of the layers' own product C = A·Bᵀ (m×k times (n×k)ᵀ) through the dispatched kernel, on
// one thread.
double GemmGflops(int m, int k, int n, double seconds);
// The machine's GEMM peak on `pool`'s threads: every thread runs its own 256³ product at once;
// the sum of their rates.
double GemmPeakGflops(ThreadPool& pool, double seconds);

struct Latency {
  double mean_us = 0, p99_us = 0;
};
// One action at batch 1 as a server agent takes it: encode the state, one recurrent step of the
// actor, sample (3000 calls, the first 500 dropped as warm-up).
Latency Batch1Latency(const overcooked::Layout& layout, agents::RecurrentNet& actor, Rng& rng);

// This process's CPU time (user + system), seconds; a /proc/self/status field in MB ("VmRSS:").
double CpuSeconds();
double StatusMb(const char* key);
// Pipes between a benchmark and the client process it forks.
bool WriteAll(int fd, const std::string& s);
std::string ReadAll(int fd);

}  // namespace goat::cli
