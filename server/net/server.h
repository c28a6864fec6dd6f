// The network face of the server: Boost.Beast HTTP (static files, /healthz, /api/lobby,
// replays) and the WebSocket endpoint /ws, one strand per connection and per game, a bounded
// send queue per connection (newest state wins, one write in flight), and a clean shutdown.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>

#include "server/core/config.h"
#include "server/core/http.h"
#include "server/core/lobby.h"
#include "server/core/metrics.h"

namespace goat::server {

class Lobby;

class Server {
 public:
  // agents: how the lobby builds AI seats (default: the registry's, embedded).
  explicit Server(ServerConfig config, AgentFactory agents = EmbeddedAgentFactory());
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  // Binds and starts accepting on `threads` threads (0: one per core). Throws InputError if the
  // address cannot be bound. Returns the bound port (useful with port 0).
  int Start();
  // Blocks until Stop() or SIGINT/SIGTERM (when `handle_signals`), then shuts down cleanly:
  // stops accepting, ends every game with `server_shutdown`, closes connections with 1001,
  // flushes replays.
  void Wait(bool handle_signals);
  void Stop();
  int port() const;
  Metrics& metrics();
  Lobby& lobby();
  // The HTTP routes; add more before Start() (e.g. a study's). Earlier routes win.
  RouteTable& routes();
  const ServerConfig& config() const;

 struct Impl;  // public so the connection classes of server.cc can name it

 private:
  std::unique_ptr<Impl> impl_;
};


}  // namespace goat::server
