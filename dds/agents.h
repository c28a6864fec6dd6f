// Remote agents over Cyclone DDS (issue 18): the server asks a worker for every action of a seat.
// Not on server/core and not on training; the CLI wires it into the server (a SeatAgent adapter)
// and runs `goat worker`.
//
// - AgentClient (server side): publishes one AgentRequest per tick and seat, collects the
//   replies on its own thread; Poll() says whether the reply for a request has come. Workers are
//   known from their heartbeats.
// - AgentWorker (`goat worker`): serves the requests for the agents it runs (one agent instance
//   per game and seat, reset at seq 0), ignores and counts malformed ones, sends a heartbeat a
//   second.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "dds/domain.h"

namespace goat::dds {

struct Reply {
  int action = 4;
  double log_prob = 0;
  double latency_us = 0;
  std::string worker;
  int64_t round_trip_us = 0;
};

class AgentClient {
 public:
  explicit AgentClient(Domain& domain);
  ~AgentClient();
  AgentClient(const AgentClient&) = delete;
  AgentClient& operator=(const AgentClient&) = delete;
  // Publishes a request; returns its seq (per game and seat, from 0).
  uint64_t Request(const std::string& game_id, int seat, uint64_t seq, const std::string& agent,
                   const std::string& layout, bool old_dynamics, const std::string& state_json,
                   int64_t deadline_us);
  // The reply to (game, seat, seq) once it has come (taken: a second call gives nullopt).
  std::optional<Reply> Poll(const std::string& game_id, int seat, uint64_t seq);
  // Poll, waiting up to `timeout_us` for the reply (woken when it comes).
  std::optional<Reply> Wait(const std::string& game_id, int seat, uint64_t seq, int64_t timeout_us);
  // Forget a game's pending replies (its end).
  void Forget(const std::string& game_id);
  // Workers heard from within the last `within_ms`, and the agents they run.
  std::map<std::string, std::vector<std::string>> Workers(int within_ms = 3000) const;
  bool Served(const std::string& agent, int within_ms = 3000) const;
  uint64_t malformed() const { return malformed_.load(); }
  uint64_t late_replies() const { return late_.load(); }

 private:
  void Loop();
  Domain& domain_;
  int32_t writer_ = 0, reply_reader_ = 0, heartbeat_reader_ = 0, waitset_ = 0, guard_ = 0;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  struct Pending {
    uint64_t seq = 0;
    int64_t sent_us = 0;
    std::optional<Reply> reply;
  };
  std::map<std::pair<std::string, int>, Pending> pending_;
  std::map<std::string, std::pair<int64_t, std::vector<std::string>>> workers_;
  std::atomic<bool> stop_{false};
  std::atomic<uint64_t> malformed_{0}, late_{0};
  std::thread thread_;
};

struct WorkerStats {
  uint64_t served = 0, malformed = 0, ignored = 0;
};

class AgentWorker {
 public:
  // agents: registry names (what `dds:<name>` asks for); each is built once to check it.
  AgentWorker(Domain& domain, std::string name, std::vector<std::string> agents);
  ~AgentWorker();
  AgentWorker(const AgentWorker&) = delete;
  AgentWorker& operator=(const AgentWorker&) = delete;
  // Serves until Stop() (from any thread).
  void Run();
  void Stop() { stop_ = true; }
  WorkerStats stats() const;
  const std::string& name() const { return name_; }
  // Advertise rollout work (a RolloutServer runs beside this worker) in the heartbeats.
  void set_rollouts(int threads, std::function<uint64_t()> orders_done) {
    std::lock_guard<std::mutex> lock(beat_mu_);
    rollout_threads_ = threads;
    orders_done_ = std::move(orders_done);
  }

 private:
  void Heartbeat();
  Domain& domain_;
  std::string name_;
  std::vector<std::string> agents_;
  int32_t request_reader_ = 0, reply_writer_ = 0, heartbeat_writer_ = 0;
  std::atomic<bool> stop_{false};
  std::atomic<uint64_t> served_{0}, malformed_{0}, ignored_{0};
  struct Seat;
  static constexpr size_t kMaxSeats = 4096;  // games × seats it keeps agent state for
  std::map<std::pair<std::string, int>, std::unique_ptr<Seat>> seats_;
  std::mutex beat_mu_;
  int rollout_threads_ = 0;
  std::function<uint64_t()> orders_done_;
};

}  // namespace goat::dds
