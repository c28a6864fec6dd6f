#include "cli/bench_common.h"

#include <sys/resource.h>
#include <unistd.h>

#include <cstring>
#include <fstream>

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

double CpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec) / 1e6;
}

double StatusMb(const char* key) {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind(key, 0) == 0) return std::stod(line.substr(std::strlen(key))) / 1024.0;
  return 0;
}

bool WriteAll(int fd, const std::string& s) {
  size_t done = 0;
  while (done < s.size()) {
    ssize_t n = write(fd, s.data() + done, s.size() - done);
    if (n <= 0) return false;
    done += static_cast<size_t>(n);
  }
  return true;
}

std::string ReadAll(int fd) {
  std::string out;
  char buf[4096];
  for (;;) {
    ssize_t n = read(fd, buf, sizeof buf);
    if (n <= 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  return out;
}

}  // namespace goat::cli
