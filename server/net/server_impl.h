// The server's shared state (Server::Impl) and a connection's place under the caps (internal to
// server/net: the listener, the HTTP session, the WebSocket connection and the server share it).
#pragma once

#include <algorithm>
#include <condition_variable>
#include <cstdlib>
#include <deque>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include "game/check.h"
#include "server/core/limits.h"
#include "server/core/lobby.h"
#include "server/core/log.h"
#include "server/core/session.h"

#include "server/net/beast.h"
#include "server/net/host.h"
#include "server/net/server.h"

namespace goat::server {

struct Server::Impl {
  Impl(ServerConfig c, AgentFactory agents)
      : config(std::move(c)), static_dir(FindStaticDir(config.static_dir)), acceptor(ioc) {
    lobby = std::make_unique<Lobby>(
        config,
        [this](std::function<void()> on_timer) -> std::shared_ptr<GameHost> {
          return std::make_shared<AsioHost>(ioc, std::move(on_timer));
        },
        [] { return Clock::now(); }, &metrics, std::move(agents));
    AddBuiltInRoutes();
  }

  std::string MetricsJson() const {
    const Metrics& m = metrics;
    auto& r = lobby->replays();
    nlohmann::json j = {
        {"games_live", m.games_live.load()},
        {"games_started", m.games_started.load()},
        {"games_finished", m.games_finished.load()},
        {"connections", m.connections.load()},
        {"ticks", m.ticks.load()},
        {"tick_lateness_ms", {{"p50", m.tick_lateness.Quantile(0.5)}, {"p99", m.tick_lateness.Quantile(0.99)},
                              {"max", m.tick_lateness.max_ms()}}},
        {"agent_deadline_misses", m.agent_deadline_misses.load()},
        {"dropped_inputs", m.dropped_inputs.load()},
        {"protocol_errors", m.protocol_errors.load()},
        {"refused", {{"connections", m.refused_connections.load()}, {"games", m.refused_games.load()},
                     {"auth", m.refused_auth.load()}, {"rate_limited", m.rate_limited.load()},
                     {"hello_timeouts", m.hello_timeouts.load()}, {"http_errors", m.http_errors.load()},
                     {"accept_backoffs", m.accept_backoffs.load()}, {"budget_waits", m.budget_waits.load()},
                     {"games_expired", m.games_expired.load()},
                     {"store_waits", m.store_waits.load()}}},
        {"replays", {{"written", r.written()}, {"failed", r.failed()}, {"bytes", r.bytes()},
                     {"quota_hits", r.quota_hits()}}}};
    return j.dump();
  }
  // The built-in routes: health, pages, lobby data, replays, admin metrics, static files.
  void AddBuiltInRoutes();

  void DoAccept();
  // Takes a connection slot for `ip` (a plain HTTP or WebSocket connection alike); `per_ip`
  // false: only the global cap (a trusted proxy, whose clients are counted once known).
  bool AdmitConnection(const std::string& ip, bool per_ip);
  void ReleaseConnection(const std::string& ip, bool per_ip);
  // Moves a slot from the proxy to the forwarded client address; false when that address is
  // at its cap (the slot is then released).
  bool RekeyConnection(const std::string& to);
  void ReleasePerIp(const std::string& ip);
  void Forget(uint64_t id);
  bool IsTrustedProxy(const std::string& ip) const {
    return std::find(config.trusted_proxies.begin(), config.trusted_proxies.end(), ip) !=
           config.trusted_proxies.end();
  }
  bool OriginAllowed(std::string_view origin) const {
    return std::find(origins.begin(), origins.end(), origin) != origins.end();
  }
  // Admin routes: the bearer token, through the lobby's AdminGuard (constant time; an address
  // with 10 wrong tokens in a minute gets kLocked for its wrong ones, never for the right one).
  enum class Auth { kOk, kNoToken, kDenied, kLocked };
  Auth CheckAdmin(std::string_view authorization, const std::string& ip);
  void Shutdown();

  ServerConfig config;
  std::string static_dir;
  Metrics metrics;
  // Declared before the io_context: handlers it still holds when it is destroyed may release
  // connection slots.
  std::mutex conn_mu;
  std::map<std::string, int> per_ip;
  std::map<uint64_t, std::weak_ptr<Connection>> connections;  // the open WebSocket connections
  int num_connections = 0;
  int max_connections = 0;  // config.max_connections, bounded by the descriptor limit
  std::atomic<uint64_t> next_conn_id{1};  // internal keys only; clients see RandomHex128 ids
  std::vector<std::string> origins;
  TimePoint last_backoff_log{};
  asio::io_context ioc;
  std::optional<asio::steady_timer> accept_backoff;
  std::optional<asio::executor_work_guard<asio::io_context::executor_type>> work;
  tcp::acceptor acceptor;
  std::vector<std::thread> threads;
  std::unique_ptr<Lobby> lobby;
  RouteTable routes;
  int port = 0;


  std::mutex stop_mu;
  std::condition_variable stop_cv;
  bool stop_requested = false;
  bool shut_down = false;
};

// One connection's place under the caps; released when the last owner goes.
class ConnSlot {
 public:
  // proxied: the peer is a trusted proxy; its clients are counted per address once each request
  // names them (Rekey).
  ConnSlot(Server::Impl& server, std::string ip, bool proxied)
      : server_(server), ip_(std::move(ip)), counted_(!proxied), proxied_(proxied) {}
  ~ConnSlot() { server_.ReleaseConnection(ip_, counted_); }
  ConnSlot(const ConnSlot&) = delete;
  ConnSlot& operator=(const ConnSlot&) = delete;
  const std::string& ip() const { return ip_; }
  bool proxied() const { return proxied_; }
  // Behind a trusted proxy: count the connection against the forwarded address of the current
  // request (a proxy may reuse one upstream connection for several clients).
  bool Rekey(const std::string& to) {
    if (!proxied_ || to.empty()) return true;
    if (counted_ && to == ip_) return true;
    if (!server_.RekeyConnection(to)) return false;
    if (counted_) server_.ReleasePerIp(ip_);
    ip_ = to;
    counted_ = true;
    return true;
  }

 private:
  Server::Impl& server_;
  std::string ip_;
  bool counted_;
  bool proxied_;
};

}  // namespace goat::server
