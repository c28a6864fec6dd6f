#include "server/core/limits.h"

#include <sys/random.h>

#include <algorithm>
#include <cerrno>
#include <stdexcept>

namespace goat::server {

StepBudget::StepBudget(double rate_per_s, double burst)
    : rate_(rate_per_s), burst_(std::max(1.0, burst)), tokens_(std::max(1.0, burst)) {}

std::optional<BudgetClock::time_point> StepBudget::Take(BudgetClock::time_point now) {
  std::lock_guard<std::mutex> lock(mu_);
  if (started_ && now > last_) {
    tokens_ = std::min(burst_, tokens_ + rate_ * std::chrono::duration<double>(now - last_).count());
  }
  if (!started_ || now > last_) last_ = now;
  started_ = true;
  if (tokens_ >= 1.0) {
    tokens_ -= 1.0;
    return std::nullopt;
  }
  const double wait_s = (1.0 - tokens_) / rate_;
  return last_ + std::chrono::duration_cast<BudgetClock::duration>(std::chrono::duration<double>(wait_s)) +
         std::chrono::microseconds(1);
}

void StepBudget::Charge(BudgetClock::time_point now) {
  std::lock_guard<std::mutex> lock(mu_);
  if (started_ && now > last_) {
    tokens_ = std::min(burst_, tokens_ + rate_ * std::chrono::duration<double>(now - last_).count());
  }
  if (!started_ || now > last_) last_ = now;
  started_ = true;
  tokens_ = std::max(-burst_, tokens_ - 1.0);
}

AdminGuard::Result AdminGuard::Check(const std::string& given, const std::string& address,
                                     BudgetClock::time_point now) {
  if (token_.empty()) return Result::kNoToken;
  if (ConstantTimeEqual(given, token_)) return Result::kOk;
  std::lock_guard<std::mutex> lock(mu_);
  auto it = windows_.find(address);
  if (it == windows_.end()) {
    if (windows_.size() >= 4096) {
      // Full: the address with the fewest failures goes (the longest silent among them), so a
      // flood of one-off guesses from many addresses evicts itself, never a locked address.
      auto out = windows_.begin();
      for (auto w = windows_.begin(); w != windows_.end(); ++w)
        if (w->second.failures < out->second.failures ||
            (w->second.failures == out->second.failures && w->second.last < out->second.last))
          out = w;
      windows_.erase(out);
    }
    it = windows_.emplace(address, Window{now, now, 0}).first;
  }
  Window& w = it->second;
  if (now - w.start > std::chrono::minutes(1)) w = Window{now, now, 0};
  w.last = now;
  if (w.failures >= 10) return Result::kLocked;
  ++w.failures;
  return Result::kDenied;
}

size_t AdminGuard::followed() const {
  std::lock_guard<std::mutex> lock(mu_);
  return windows_.size();
}

std::string RandomHex128() {
  unsigned char bytes[16];
  size_t got = 0;
  while (got < sizeof bytes) {
    ssize_t n = getrandom(bytes + got, sizeof bytes - got, 0);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw std::runtime_error("getrandom failed");
    }
    got += static_cast<size_t>(n);
  }
  static const char* kHex = "0123456789abcdef";
  std::string out(32, '0');
  for (int i = 0; i < 16; ++i) {
    out[2 * i] = kHex[bytes[i] >> 4];
    out[2 * i + 1] = kHex[bytes[i] & 15];
  }
  return out;
}

bool ConstantTimeEqual(const std::string& a, const std::string& b) {
  unsigned char diff = a.size() == b.size() ? 0 : 1;
  const size_t n = std::max(a.size(), b.size());
  for (size_t i = 0; i < n; ++i) {
    unsigned char x = i < a.size() ? static_cast<unsigned char>(a[i]) : 0;
    unsigned char y = i < b.size() ? static_cast<unsigned char>(b[i]) : 0;
    diff |= static_cast<unsigned char>(x ^ y);
  }
  return diff == 0;
}

}  // namespace goat::server
