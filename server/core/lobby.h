// The lobby: every live game of a server, game creation and joining (free play, bots, agent vs
// agent), per-game serial contexts, and the hand-off of finished games to the replay writer.
// Thread-safe. Games run on a GameHost each (a strand and a timer in the network layer, a
// manual loop in tests).
#pragma once

#include <atomic>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "server/core/config.h"
#include "server/core/game.h"
#include "server/core/metrics.h"
#include "server/core/protocol.h"
#include "server/core/replay.h"

namespace goat::server {

// A serial execution context for one game.
class GameHost {
 public:
  virtual ~GameHost() = default;
  // Runs fn on the game's context (never concurrently with other work of this game).
  virtual void Post(std::function<void()> fn) = 0;
  // Called on the context: (re)arms the game's timer, nullopt disarms; on expiry the host runs
  // the on_timer callback it was made with, on the context.
  virtual void Arm(std::optional<TimePoint> at) = 0;
};
using HostFactory = std::function<std::shared_ptr<GameHost>(std::function<void()> on_timer)>;

struct LiveGame {
  std::string id;
  std::shared_ptr<Game> game;
  std::shared_ptr<GameHost> host;
  std::atomic<bool> over{false};
  std::atomic<bool> delivered{false};  // game_over has gone out to every viewer
  bool open_for_join = false;  // has open seats (read under the lobby mutex)
  std::string layout;
  std::string address;  // the creator's address (its game budget)
};

class Lobby {
 public:
  Lobby(ServerConfig config, HostFactory hosts, std::function<TimePoint()> clock,
        Metrics* metrics);
  ~Lobby();

  const ServerConfig& config() const { return config_; }
  TimePoint now() const { return clock_(); }
  Metrics* metrics() const { return metrics_; }

  struct Created {
    std::shared_ptr<LiveGame> live;
    std::optional<ProtocolError> error;
  };
  // A `create` message from `creator` at `address` (seats of kind "me" are bound to it, as a
  // bot or a human). The server's config decides the bounds of horizon and tick, whether the
  // game is recorded, and each address's budget of concurrent games and lockstep steps.
  Created Create(const ClientMessage& m, const std::shared_ptr<Viewer>& creator, bool creator_is_bot,
                 const std::string& player_id, const std::string& address);
  std::shared_ptr<LiveGame> Find(const std::string& id) const;
  // Runs fn on the game's context, then re-arms its timer.
  void Run(const std::shared_ptr<LiveGame>& live, std::function<void(Game&)> fn);
  // Ends every game with `reason` and waits (up to `wait`) until each has run its end.
  void EndAll(const std::string& reason);
  size_t num_games() const;
  // Open games (waiting for a partner), for the lobby page: {id, layout}.
  std::vector<std::pair<std::string, std::string>> OpenGames() const;
  // The offered layouts and agents as JSON, for GET /api/lobby.
  std::string LobbyJson() const;
  ReplayStore& replays() { return *replays_; }

 private:
  std::shared_ptr<const overcooked::Layout> LayoutFor(const std::string& name,
                                                      std::optional<bool> old_dynamics,
                                                      std::string* error);
  void OnOver(const std::shared_ptr<LiveGame>& live);
  std::string NewGameId();

  ServerConfig config_;
  HostFactory hosts_;
  std::function<TimePoint()> clock_;
  Metrics* metrics_;
  std::unique_ptr<ReplayStore> replays_;
  mutable std::mutex mu_;
  std::map<std::string, std::shared_ptr<LiveGame>> games_;
  std::map<std::pair<std::string, int>, std::shared_ptr<const overcooked::Layout>> layouts_;
  Rng id_rng_;  // game seeds only; ids come from the OS (RandomHex128)
  std::map<std::string, int> games_per_address_;
  std::map<std::string, std::weak_ptr<StepBudget>> budgets_;
};

}  // namespace goat::server
