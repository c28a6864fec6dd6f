// One game of the server (spec server-and-study §1): seats bound to connections or embedded
// agents, the deadline-based tick, input queues, lockstep mode, messages to every viewer and the
// step record. No sockets and no clock reads: the caller passes `now` and wakes the game at
// NextWake(), so tests drive it with a fake clock. Not thread-safe; the caller serialises every
// call (the network layer runs each game on its own strand).
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "agents/agent.h"
#include "game/overcooked.h"
#include "game/rng.h"
#include "server/core/limits.h"
#include "server/core/metrics.h"
#include "server/core/record.h"

namespace goat::server {

using Clock = std::chrono::steady_clock;
using TimePoint = Clock::time_point;

// Receives a game's messages: a connection, or a fake in tests. Send is called on the game's
// context and must not block; `control` messages must never be dropped, non-control (`state`)
// messages may be coalesced so only the newest unsent one is kept.
class Viewer {
 public:
  virtual ~Viewer() = default;
  virtual void Send(std::shared_ptr<const std::string> message, bool control) = 0;
  // Another connection took this one's seat over (a second tab): a connection closes (4001).
  virtual void Superseded() {}
};

// An AI seat played inside the server. Begin starts the computation of the action for a state;
// Ready returns it once computed, without consuming it (an embedded agent is ready at once, a
// remote one later).
class SeatAgent {
 public:
  virtual ~SeatAgent() = default;
  virtual std::string name() const = 0;
  virtual void Reset(const overcooked::Layout& layout, int seat) = 0;
  virtual void Begin(const overcooked::State& state) = 0;
  virtual std::optional<int> Ready() const = 0;
  // Milliseconds the last Begin took to compute (-1: unknown, e.g. remote).
  virtual double compute_ms() const { return -1; }
};
// Wraps a registry agent; its random generator is seeded with `seed`.
std::unique_ptr<SeatAgent> MakeEmbeddedAgent(std::unique_ptr<agents::Agent> agent, uint64_t seed);

struct GameConfig {
  std::string id;
  std::shared_ptr<const overcooked::Layout> layout;
  int horizon = 400;
  int tick_ms = 150;
  int countdown_ms = 3000;
  int agent_grace_ms = 20;
  int lockstep_timeout_ms = 10000;
  int queue_capacity = 2;
  bool lockstep = false;
  uint64_t seed = 0;
  std::shared_ptr<Recorder> recorder;  // null: not recorded
  // The longest the game holds for a step to become durable; past it (or as soon as the
  // recorder reports Failed()) the game ends with reason "storage".
  int store_hold_limit_ms = 25000;
  std::string trial_id;  // defaults to id
  Metrics* metrics = nullptr;  // optional, shared by every game of a server
  // The creator address's step budget: lockstep steps wait for a token, real-time steps are
  // charged to it; null: unlimited.
  std::shared_ptr<StepBudget> step_budget;
  // A game still waiting for a player at this time ends with reason "expired".
  std::optional<TimePoint> join_deadline;
  // > 0: a keyed human seat whose connection drops pauses the game this long (then it ends
  // "interrupted"; all pauses of a game together at most twice this); 0: a dropped player ends
  // the game.
  int pause_grace_ms = 0;
  // A study's game: game_start names no agent and no seed.
  bool masked = false;
};

enum class SeatKind { kOpen, kHuman, kBot, kAgent };

struct SeatInit {
  SeatKind kind = SeatKind::kOpen;
  std::unique_ptr<SeatAgent> agent;  // kAgent
  std::shared_ptr<Viewer> viewer;    // kHuman / kBot
  bool detail = false;
  std::string player_id;  // recorded as player_k_id
  // kOpen: only a join presenting this key takes the seat (and may take it over, or rejoin a
  // paused game); "": anyone may join.
  std::string join_key;
};

enum class ActionOutcome { kQueued, kDropped, kStale, kDuplicate, kNotPlaying, kNotYourSeat };

class Game {
 public:
  Game(GameConfig config, std::vector<SeatInit> seats);
  ~Game();
  Game(const Game&) = delete;
  Game& operator=(const Game&) = delete;

  const std::string& id() const { return config_.id; }
  const GameConfig& config() const { return config_; }
  const overcooked::Layout& layout() const { return *config_.layout; }
  const overcooked::State& state() const { return state_; }
  int timestep() const { return state_.timestep; }
  double score() const { return score_; }
  bool waiting_for_players() const;
  // Waiting, with a seat any connection may join (no key).
  bool open_to_anyone() const;
  bool started() const { return phase_ != Phase::kWaiting; }
  bool over() const { return phase_ == Phase::kOver; }
  const std::string& over_reason() const { return over_reason_; }
  SeatKind seat_kind(int seat) const { return seats_[seat].kind; }
  const std::string& seat_agent_name(int seat) const { return seats_[seat].agent_name; }

  // Binds an open seat (the given one, or the first open) to a connection; returns the seat or
  // -1 if none is open.
  int Join(std::shared_ptr<Viewer> viewer, std::optional<int> seat, bool detail, SeatKind kind,
           const std::string& player_id, const std::string& key = "");
  void AddSpectator(std::shared_ptr<Viewer> viewer);
  // Starts the round: game_start to every viewer, countdown (none in lockstep).
  void Start(TimePoint now);
  // Input from the connection `viewer` (queue rules §1.3, lockstep rules §1.2).
  ActionOutcome OnAction(const Viewer* viewer, int action, bool repeat, std::optional<int64_t> t,
                         TimePoint now);
  // A client_event from a player's connection (focus, blur, hidden, visible): handed to the
  // recorder with the timestep.
  void OnClientEvent(const Viewer* viewer, const std::string& kind, const std::string& detail_json);
  // When the caller must call OnWake next; nullopt while nothing is scheduled.
  std::optional<TimePoint> NextWake() const;
  // Does whatever is due at `now` (a tick, an agent grace expiry, a lockstep time-out).
  void OnWake(TimePoint now);
  // A connection left or dropped: a player's departure ends the game (`left` to it if it asked,
  // `partner_left` to the others); a spectator is just removed. Returns true if it was in the game.
  // With `now` and pause_grace_ms, a keyed human seat's drop pauses the game instead.
  bool RemoveViewer(const Viewer* viewer, bool send_left, std::optional<TimePoint> now = std::nullopt);
  bool paused() const { return paused_; }
  int pauses() const { return pauses_; }
  double total_pause_ms() const { return total_pause_ms_; }
  // Ends the game now with `reason` (e.g. "server_shutdown", "aborted").
  void End(const std::string& reason);
  bool HasViewer(const Viewer* viewer) const;
  int num_viewers() const { return static_cast<int>(viewers_.size()); }

  bool recording() const { return config_.recorder != nullptr; }
  // Tick lateness of every realtime step so far, milliseconds.
  const std::vector<float>& lateness_ms() const { return lateness_ms_; }
  int deadline_misses() const { return deadline_misses_; }
  int dropped_inputs() const { return dropped_inputs_; }
  int store_waits() const { return store_waits_; }

  // Called once when the game is over (game_over may still wait for the replay's fsync).
  std::function<void(Game&)> on_over;
  // Called once game_over has been handed to every viewer (possibly on the replay store's thread).
  std::function<void()> on_delivered;

 private:
  enum class Phase { kWaiting, kRunning, kOver };
  struct QueuedInput {
    int action = 4;
    bool repeat = false;
    TimePoint at{};  // arrival
  };
  struct Seat {
    SeatKind kind = SeatKind::kOpen;
    std::unique_ptr<SeatAgent> agent;
    std::string agent_name;
    std::string player_id;
    std::deque<QueuedInput> queue;   // realtime input queue
    std::optional<int> lockstep_action;
    std::string join_key;
  };
  struct ViewerEntry {
    std::shared_ptr<Viewer> viewer;
    std::vector<int> seats;
    bool detail = false;
  };

  void Broadcast(const std::string& plain, const std::string& detailed, bool control);
  void SendGameStart(ViewerEntry& v);
  std::string GameStartJson(const std::vector<int>& you, bool resumed) const;
  void Pause(TimePoint now);
  void Resume(TimePoint now);
  void DoStep(TimePoint now, double late_ms);
  void BeginAgents();
  bool LockstepComplete() const;
  // Steps a complete lockstep set now if the step budget allows, else waits for it.
  void LockstepStep(TimePoint now);
  // True (and a wake in 1 ms) while the recorder's steps so far are not durable yet.
  bool HoldForStore(TimePoint now);
  std::string SeatKindsText() const;  // "human,agent"
  // reason: what game_over says; record_reason (default: reason): what the replay and the log
  // say ("leave" or "disconnect" where the players hear "left").
  void Finish(const std::string& reason, const Viewer* leaver, const std::string& record_reason = "");
  ViewerEntry* FindViewer(const Viewer* v);
  const ViewerEntry* FindViewer(const Viewer* v) const;

  GameConfig config_;
  std::vector<Seat> seats_;
  std::vector<ViewerEntry> viewers_;
  std::string layout_json_;   // {"name", "title", ...} of game_start
  std::string terrain_json_;  // the terrain matrix
  overcooked::State state_;
  double score_ = 0;
  Phase phase_ = Phase::kWaiting;
  std::string over_reason_;
  TimePoint t0_{};             // end of the countdown (realtime) or start (lockstep)
  TimePoint next_tick_{};      // deadline of the next realtime tick / lockstep time-out
  std::optional<TimePoint> grace_until_;  // waiting for a late agent
  double pending_late_ms_ = 0;
  int lockstep_timeouts_ = 0;
  std::optional<TimePoint> budget_wait_;  // lockstep: the step budget's next token
  std::optional<TimePoint> store_wait_;   // the recorder's steps are not durable yet
  std::optional<TimePoint> store_hold_since_;  // since when the game has held for the recorder
  // A step's state (plain, detailed), held back until the step is durable: no client sees a
  // state whose step a crash could still lose.
  std::optional<std::pair<std::string, std::string>> pending_state_;
  void SendPendingState(TimePoint now);
  int late_ticks_ = 0;                    // ticks later than a third of the tick
  TimePoint last_late_log_{};
  std::vector<float> lateness_ms_;
  int deadline_misses_ = 0;
  int dropped_inputs_ = 0;
  double paused_ms_ = 0;  // time spent paused (and resuming) since t0_ (excluded from time_elapsed)
  bool paused_ = false;
  int pauses_ = 0;
  double total_pause_ms_ = 0;
  int client_events_ = 0;
  TimePoint pause_started_{}, pause_deadline_{}, resume_at_{};
  int store_waits_ = 0;   // ticks held back until the recorder's steps were durable
};

// "Counter Circuit" for counter_circuit_o_1order, "Multi-Strategy Counter" for
// diverse_counter_circuit_6x5, else the name title-cased.
std::string LayoutTitle(const std::string& name);
// "all_orders" → "All Orders" (Python's str.title() after replacing '_' by ' ').
std::string TitleCase(const std::string& name);
// The layout object of game_start: {name, title, width, height, terrain, old_dynamics}.
std::string LayoutJson(const overcooked::Layout& layout);

}  // namespace goat::server
