// The game host of the network server: a game's strand and timer on the io_context (the core's
// GameHost, server/core/lobby.h). Internal to server/net.
#pragma once

#include "server/net/beast.h"
#include <functional>
#include <memory>
#include <optional>

#include "server/core/lobby.h"

namespace goat::server {

// A game's strand and timer.
class AsioHost final : public GameHost, public std::enable_shared_from_this<AsioHost> {
 public:
  AsioHost(asio::io_context& ioc, std::function<void()> on_timer)
      : strand_(asio::make_strand(ioc)), timer_(strand_), on_timer_(std::move(on_timer)) {}
  void Post(std::function<void()> fn) override { asio::post(strand_, std::move(fn)); }
  void Arm(std::optional<TimePoint> at) override {
    if (!at) {
      ++generation_;
      armed_ = false;
      timer_.cancel();
      return;
    }
    if (armed_ && armed_at_ == *at) return;  // already waiting for this very instant
    const uint64_t gen = ++generation_;
    armed_at_ = *at;
    armed_ = true;
    timer_.expires_at(*at);
    timer_.async_wait([self = shared_from_this(), gen](beast::error_code ec) {
      if (ec || gen != self->generation_) return;
      self->armed_ = false;
      self->on_timer_();
    });
  }

 private:
  asio::strand<asio::io_context::executor_type> strand_;
  asio::steady_timer timer_;
  std::function<void()> on_timer_;
  uint64_t generation_ = 0;
  TimePoint armed_at_{};
  bool armed_ = false;
};

}  // namespace goat::server
