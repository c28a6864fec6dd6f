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
#include "server/core/limits.h"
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

// Builds the AI of a seat from its name (a registry name today; remote agents later), its random
// generator seeded with `seed`. Throws InputError for a name it cannot make.
using AgentFactory = std::function<std::unique_ptr<SeatAgent>(const std::string& name, uint64_t seed)>;
// The registry's agents (agents::MakeAgent), run inside the server.
AgentFactory EmbeddedAgentFactory();
// The dynamics a checkpoint agent was trained with (its config.json), nullopt for other agents.
std::optional<bool> TrainedDynamics(const std::string& agent);
// The kitchen's cooking rule in words, for players before a game.
std::string CookingRule(bool old_dynamics);

// One seat of a server-side plan.
struct SeatPlan {
  SeatKind kind = SeatKind::kOpen;
  std::string agent;               // kAgent: the agent's name for the factory
  std::shared_ptr<Viewer> viewer;  // kHuman / kBot: the connection bound now
  bool detail = false;
  std::string player_id;  // recorded as player_k_id ("" for an agent: "ai:<name>")
  std::string join_key;   // kOpen: only a join with this key takes the seat
};

// A game the server decides on (free play turns a client's `create` into one after checking it
// against the config; a study makes one from a participant's plan).
struct GameSpec {
  std::string layout;                 // a bundled layout name
  std::optional<bool> old_dynamics;   // default: the server's offer, else the layout file's
  std::vector<SeatPlan> seats;
  int horizon = 400;
  int tick_ms = 150;
  std::optional<int> countdown_ms;    // default: the server's
  bool lockstep = false;
  std::optional<uint64_t> seed;       // default: random
  bool record_replay = false;         // write a replay file (server/core/replay)
  std::shared_ptr<Recorder> recorder; // or record elsewhere (e.g. the study database)
  std::string trial_id;               // default: the game id
  std::string address;                // whose budgets it counts against
  std::shared_ptr<Viewer> spectator;  // watches from the start (e.g. the creator of agent vs agent)
  std::optional<int> open_seat_timeout_s;  // default: the server's (when a seat is open)
  int pause_grace_ms = 0;             // see GameConfig
  bool masked = false;                // see GameConfig
};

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
        Metrics* metrics, AgentFactory agent_factory = EmbeddedAgentFactory());
  ~Lobby();

  const ServerConfig& config() const { return config_; }
  TimePoint now() const { return clock_(); }
  Metrics* metrics() const { return metrics_; }
  // The admin token check of the HTTP routes and the WebSocket hello (one lockout table).
  AdminGuard& admin_guard() { return admin_guard_; }

  struct Created {
    std::shared_ptr<LiveGame> live;
    std::optional<ProtocolError> error;
  };
  // A `create` message from `creator` at `address` (seats of kind "me" are bound to it, as a
  // bot or a human). The server's config decides the bounds of horizon and tick, whether the
  // game is recorded, and each address's budget of concurrent games and lockstep steps.
  Created Create(const ClientMessage& m, const std::shared_ptr<Viewer>& creator, bool creator_is_bot,
                 const std::string& player_id, const std::string& address);
  // Makes a game from a server-side plan, under the server's game caps (`capacity` when full;
  // `bad_agent` / `bad_layout` naming what is wrong).
  Created CreateGame(GameSpec spec, std::optional<int64_t> ref = std::nullopt);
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
  // The game caps (server, address): true and `*error` set when full.
  bool Full(const std::string& address, std::optional<ProtocolError>* error, std::optional<int64_t> ref);
  std::shared_ptr<const overcooked::Layout> LayoutFor(const std::string& name,
                                                      std::optional<bool> old_dynamics,
                                                      std::string* error);
  void OnOver(const std::shared_ptr<LiveGame>& live);
  std::string NewGameId();

  ServerConfig config_;
  HostFactory hosts_;
  std::function<TimePoint()> clock_;
  AgentFactory agent_factory_;
  Metrics* metrics_;
  AdminGuard admin_guard_;
  std::unique_ptr<ReplayStore> replays_;
  mutable std::mutex mu_;
  std::map<std::string, std::shared_ptr<LiveGame>> games_;
  std::map<std::pair<std::string, int>, std::shared_ptr<const overcooked::Layout>> layouts_;
  Rng id_rng_;  // game seeds only; ids come from the OS (RandomHex128)
  std::map<std::string, int> games_per_address_;
  std::map<std::string, std::weak_ptr<StepBudget>> budgets_;
};

}  // namespace goat::server
