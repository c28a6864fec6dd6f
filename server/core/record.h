// What a game reports to whoever records it (spec server-and-study §4.8): one StepRecord per
// transition, and the game's end. The replay writer (server/core/replay) is one Recorder, the
// study database (server/store) another; the game knows neither.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "game/overcooked.h"

namespace goat::server {

// One transition s_t → s_{t+1}: the overcooked_ai human-data columns plus the project's extras.
struct StepRecord {
  const overcooked::Layout* layout = nullptr;  // the game's (outlives the record's use)
  overcooked::State state;                     // s_t, the state before the step
  int num_players = 2;
  std::array<uint8_t, overcooked::kMaxPlayers> joint{};  // action codes 0..5
  overcooked::StepResult result;                         // per-agent rewards and events
  int t = 0;                 // s_t's timestep (cur_gameloop = t + 1)
  double reward = 0;         // team sparse reward of this transition
  double score = 0;          // cumulative, this transition included
  double time_left = 0;      // seconds left after this step at the nominal tick
  double time_elapsed = 0;   // wall-clock seconds since the first tick, pauses excluded
  std::string trial_id;
  std::vector<std::string> player_ids;  // per seat
  std::vector<bool> is_human;           // per seat
  // Per seat: what the applied action came from — "key" (a queued press), "repeat" (a held
  // key), "none" (nothing queued: STAY), "agent", or "bot".
  std::vector<std::string> input;
  std::vector<double> input_age_ms;  // per seat: the applied input's age at the tick, -1 if none
  std::vector<double> agent_ms;      // per seat: the agent's inference time, -1 if not an agent
  bool agent_deadline_missed = false;
  double tick_late_ms = 0;
  int horizon = 0;
  int tick_ms = 0;
  uint64_t seed = 0;
};

// The record as one JSON object (no newline), the overcooked_ai human-data schema: state
// (to_dict of s_t), joint_action (Python form), reward, score, time_left, time_elapsed,
// cur_gameloop, layout (the terrain rows; `terrain_json` if given, else computed), layout_name,
// trial_id, player_k_id, player_k_is_human; then t, joint_action_codes, sparse_r_by_agent,
// shaped_r_by_agent, events, human_input, human_input_age_ms, agent_ms, agent_deadline_missed,
// tick_late_ms, old_dynamics, horizon, tick_ms, seed.
std::string StepRecordJson(const StepRecord& r, const std::string& terrain_json = "");
// The terrain matrix as JSON rows of one-character strings.
std::string TerrainJson(const overcooked::Layout& layout);
// ,"<codes_key>":[a0,a1],"sparse_r_by_agent":[..],"shaped_r_by_agent":[..],"events":{..}
void AppendStepDetail(std::string& out, const char* codes_key, const uint8_t* joint,
                      const overcooked::StepResult& r, int n);
// Appends a number as JSON (integers without a fraction; non-finite as null).
void AppendNumber(std::string& out, double x);

class Recorder {
 public:
  virtual ~Recorder() = default;
  // One step. Called on the game's context; must not block on the disk.
  virtual void Step(const StepRecord& step) = 0;
  // Whether every step reported so far is durable. A game does not send the next tick's state
  // while this is false (it waits, counted as lateness): a recorder that commits on its own
  // thread (the study database) makes each step durable before the participant sees the next.
  virtual bool Durable() const { return true; }
  // Whether a step could not be made durable (the store gave up on it after its retries): the
  // game then ends the round with reason "storage" instead of going on without it.
  virtual bool Failed() const { return false; }
  // Something happened in the game besides a step (pause, resume, a client's focus loss), as a
  // JSON object; recorders that keep events store it. Called on the game's context.
  virtual void Event(const std::string& kind, const std::string& detail_json) {
    (void)kind;
    (void)detail_json;
  }
  // The game ended; `durable` is called (on any thread) once the record is safe on disk, or has
  // failed to be (the failure is logged).
  virtual void End(const std::string& reason, int steps, double score,
                   std::function<void()> durable) = 0;
};

}  // namespace goat::server
