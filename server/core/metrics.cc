#include "server/core/metrics.h"

#include <algorithm>
#include <cmath>

namespace goat::server {

void LatenessHistogram::Add(double ms) {
  if (!(ms >= 0)) ms = 0;
  int b = static_cast<int>(ms / kBucketMs);
  b = std::min(b, kBuckets);
  buckets_[b].fetch_add(1, std::memory_order_relaxed);
  count_.fetch_add(1, std::memory_order_relaxed);
  auto us = static_cast<uint64_t>(std::llround(ms * 1000.0));
  uint64_t prev = max_us_.load(std::memory_order_relaxed);
  while (us > prev && !max_us_.compare_exchange_weak(prev, us, std::memory_order_relaxed)) {
  }
}

double LatenessHistogram::Quantile(double q) const {
  const uint64_t n = count();
  if (n == 0) return 0;
  const auto rank = static_cast<uint64_t>(std::ceil(q * static_cast<double>(n)));
  uint64_t seen = 0;
  for (int b = 0; b <= kBuckets; ++b) {
    seen += buckets_[b].load(std::memory_order_relaxed);
    if (seen >= std::max<uint64_t>(rank, 1)) return b == kBuckets ? max_ms() : (b + 1) * kBucketMs;
  }
  return max_ms();
}

void LatenessHistogram::Clear() {
  for (auto& b : buckets_) b.store(0, std::memory_order_relaxed);
  count_.store(0);
  max_us_.store(0);
}

}  // namespace goat::server
