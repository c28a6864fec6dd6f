#include "cli/bench_common.h"

#include <algorithm>
#include <atomic>
#include <vector>

#include "agents/nn/gemm.h"
#include "agents/nn/heads.h"
#include "game/encodings.h"

namespace goat::cli {

using Clock = std::chrono::steady_clock;

double GemmGflops(int m, int k, int n, double seconds) {
  nn::Matrix a = nn::Matrix::Random(m, k), b = nn::Matrix::Random(n, k), c(m, n);
  return Rate(seconds, 2.0 * m * k * n / 1e9,
              [&] { nn::Gemm(false, true, m, n, k, a.data(), b.data(), c.data(), false); });
}

double GemmPeakGflops(ThreadPool& pool, double seconds) {
  const int T = pool.num_threads();
  std::vector<double> rates(T, 0.0);
  pool.ParallelFor(T, [&](int t) { rates[t] = GemmGflops(256, 256, 256, seconds); });
  double sum = 0;
  for (double r : rates) sum += r;
  return sum;
}

Latency Batch1Latency(const overcooked::Layout& L, agents::RecurrentNet& actor, Rng& rng) {
  const int W = L.width(), H = L.height();
  overcooked::State s = L.start_state();
  nn::Tensor obs1({1, W, H, 26}), h1({1, actor.config().hidden}), out1, logp1;
  std::vector<double> lat;
  for (int k = 0; k < 3000; ++k) {
    const auto t0 = Clock::now();
    overcooked::EncodeLossless(L, s, 0, 400, obs1.data());
    actor.Step(obs1, h1, nullptr, out1);
    nn::MaskedLogSoftmax(out1, nullptr, logp1);
    (void)nn::SampleCategorical(logp1.data(), 6, rng);
    lat.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
  }
  lat.erase(lat.begin(), lat.begin() + 500);
  Latency r;
  for (double x : lat) r.mean_us += x;
  r.mean_us /= static_cast<double>(lat.size());
  std::sort(lat.begin(), lat.end());
  r.p99_us = lat[static_cast<size_t>(0.99 * static_cast<double>(lat.size()))];
  return r;
}

}  // namespace goat::cli
