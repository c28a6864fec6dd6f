// Load generator for `goat bench server`: N asynchronous bot clients on one io_context, each
// creating one real-time game against a server-side agent and answering every state with an
// action (random moves), as a lightweight bot would.
#pragma once

#include <cstdint>
#include <string>

namespace goat::server {

struct LoadOptions {
  std::string host = "127.0.0.1";
  int port = 8080;
  int clients = 100;
  std::string layout = "counter_circuit_o_1order";
  std::string partner = "greedy";
  int horizon = 400;
  int tick_ms = 150;
  int connects_per_s = 400;  // ramp
  double max_seconds = 600;  // hard stop
  uint64_t seed = 1;
  std::string token;  // the server's bot token
  // > 0: clients come from loopback addresses 127.0.1.1, 127.0.1.2, ... this many per address
  // (so per-address limits apply to each group as to real participants).
  int clients_per_address = 0;
};

struct LoadReport {
  int connected = 0;
  int games_started = 0;
  int games_over = 0;
  uint64_t states = 0;
  uint64_t actions = 0;
  uint64_t errors = 0;                  // errors while a game was on
  uint64_t errors_after_game_over = 0;  // "not in a game" for actions that crossed game_over
  uint64_t connect_failures = 0;
  std::string first_error;  // the first error message the server sent, if any
  std::string first_connect_error;
  double seconds = 0;
};

// Runs until every client's connection ended (the server ends the games) or max_seconds.
LoadReport RunLoad(const LoadOptions& options);

}  // namespace goat::server
