// Abusive clients for `goat bench server --abuse`: every attack of the server's security review,
// run at once from a few loopback addresses (127.0.0.2, ...) until a deadline. Blocking sockets,
// one thread per attack and address; each attack counts what it tried and what the server did.
#pragma once

#include <cstdint>
#include <map>
#include <string>

namespace goat::server {

struct AbuseOptions {
  int port = 8080;
  int addresses = 4;          // loopback addresses per attack (127.0.0.2 and up, each attack its own)
  double seconds = 120;
  std::string bot_token;      // an insider bot's token (the lockstep attacks need one)
  int half_open_per_address = 1100;
};

struct AbuseReport {
  // attack -> {"tries", "refused", ...}: what each attack did and how the server answered.
  std::map<std::string, std::map<std::string, uint64_t>> attacks;
  double seconds = 0;
};

AbuseReport RunAbuse(const AbuseOptions& options);

}  // namespace goat::server
