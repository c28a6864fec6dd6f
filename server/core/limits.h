// Per-address budgets and unguessable identifiers: the pieces the lobby and the network layer use
// so that one client cannot take more than its share of the server.
#pragma once

#include <chrono>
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

// 128 bits from the operating system (getrandom), as 32 lower-case hex digits.
std::string RandomHex128();

// Compares two secrets in time that depends only on their lengths.
bool ConstantTimeEqual(const std::string& a, const std::string& b);

}  // namespace goat::server
