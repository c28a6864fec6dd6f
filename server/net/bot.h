// A registry agent playing through the WebSocket protocol as a bot (spec §2.5): create a game
// against a server-side agent (or with an open seat), or join one, in real time or lockstep.
// Used by `goat agents play`, the protocol tests and the load benchmark.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace goat::server {

struct BotOptions {
  std::string url = "ws://127.0.0.1:8080/ws";
  std::string agent = "greedy";        // the bot's own agent (runs in this process)
  std::string layout = "cramped_room";
  std::string partner = "greedy";      // server-side agent for the other seat, or "open"
  std::string join;                    // join this game id instead of creating one
  int seat = 0;                        // the bot's seat when creating
  bool lockstep = false;
  std::optional<int> horizon;
  std::optional<int> tick_ms;
  std::optional<uint64_t> seed;        // the game's seed (server side)
  uint64_t agent_seed = 0;             // the bot agent's own random seed
  std::optional<bool> old_dynamics;
  std::string token;
  bool record = false;                 // ask the server to save the game as a replay
  int games = 1;
  bool keep_trace = false;             // keep every state and joint action (tests)
  int read_timeout_ms = 30000;
  // Called with each game id once it is known (e.g. to tell a human to join).
  std::function<void(const std::string&)> on_game_id;
};

struct BotGame {
  std::string game_id;
  std::string layout;
  bool old_dynamics = false;
  int seat = 0;
  uint64_t seed = 0;
  std::string reason;  // game_over reason
  int steps = 0;
  double score = 0;
  int actions_sent = 0;
  std::vector<std::string> states;               // keep_trace: state JSON, start state first
  std::vector<std::vector<int>> joint_actions;   // keep_trace: joint action of each step
};

// Plays `options.games` games; throws InputError with the server's error message if the server
// refuses (bad layout, bad agent, capacity...).
std::vector<BotGame> PlayAsBot(const BotOptions& options);

}  // namespace goat::server
