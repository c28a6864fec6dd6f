// Per-address budgets and unguessable identifiers: the pieces the lobby and the network layer use
// so that one client cannot take more than its share of the server.
#pragma once

#include <chrono>
#include <map>
#include <mutex>
#include <optional>
#include <string>

namespace goat::server {

using BudgetClock = std::chrono::steady_clock;

// A token bucket: `rate` tokens a second, at most `burst` saved up. Thread-safe; shared by every
// game of one address.
class StepBudget {
 public:
  StepBudget(double rate_per_s, double burst);
  // Takes one token at `now`: nullopt if there was one, else the time the next one is due (and
  // nothing is taken).
  std::optional<BudgetClock::time_point> Take(BudgetClock::time_point now);
  // Takes one token whatever there is (a real-time step, which is never delayed), down to at
  // most one burst of debt: the address's lockstep steps then wait the longer.
  void Charge(BudgetClock::time_point now);

 private:
  std::mutex mu_;
  double rate_, burst_, tokens_;
  BudgetClock::time_point last_{};
  bool started_ = false;
};

// The admin token check shared by the HTTP admin routes and the WebSocket admin hello (issue 28
// item 10). The token is compared in constant time. An address with 10 wrong tokens in a minute is
// locked for the rest of that minute: its wrong tokens are answered kLocked (429) and no longer
// logged one by one. The right token is accepted even from a locked address — the token is at
// least 128 random bits, so it cannot be guessed, and a lockout that refused it too would let
// anyone behind the admin's address (a NAT, a campus proxy) lock the admin out. At most 4,096
// addresses are followed; a new one then replaces one with the fewest failures (a flood of one-off
// guesses from many addresses evicts itself and never frees a locked address).
class AdminGuard {
 public:
  enum class Result { kOk, kNoToken, kDenied, kLocked };
  explicit AdminGuard(std::string token) : token_(std::move(token)) {}
  Result Check(const std::string& given, const std::string& address, BudgetClock::time_point now);
  size_t followed() const;  // addresses with failures in their current window (for tests)

 private:
  struct Window {
    BudgetClock::time_point start{}, last{};
    int failures = 0;
  };
  std::string token_;
  mutable std::mutex mu_;
  std::map<std::string, Window> windows_;
};

// 128 bits from the operating system (getrandom), as 32 lower-case hex digits.
std::string RandomHex128();

// Compares two secrets in time that depends only on their lengths.
bool ConstantTimeEqual(const std::string& a, const std::string& b);

}  // namespace goat::server
