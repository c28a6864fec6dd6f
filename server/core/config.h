// The server configuration (`goat serve --config FILE`): JSON, parsed strictly — unknown keys and
// out-of-range values are errors naming the key.
#pragma once

#include <optional>
#include <string>
#include <vector>

namespace goat::server {

struct LayoutOffer {
  std::string name;
  std::optional<bool> old_dynamics;  // default: the layout file's setting
};

struct AgentOffer {
  std::string name;   // registry name: "greedy", "stay", "sp:cramped_room:seed0", ...
  std::string label;  // shown in the lobby
  std::vector<std::string> layouts;  // empty: every layout
};

struct ServerConfig {
  std::string host = "127.0.0.1";
  int port = 8080;
  bool free_play = true;
  bool bots = true;
  std::string bot_token;    // required from bots when non-empty
  std::string admin_token;  // from $GOAT_ADMIN_TOKEN; admin/spectator features off when empty
  int tick_ms = 150;
  int horizon = 400;
  int countdown_ms = 3000;
  int agent_grace_ms = 20;
  int lockstep_timeout_ms = 10000;
  int max_games = 64;
  int max_connections = 512;
  int max_connections_per_ip = 16;
  int threads = 0;  // 0: one per core
  bool record_free_play = true;
  std::string replays_dir = "data/replays";
  std::string static_dir;  // default: the source tree's web_static/
  std::vector<LayoutOffer> layouts;
  std::vector<AgentOffer> agents;
};

// Where the browser client (and its sprites) live: `configured` if set, else $GOAT_WEB_STATIC,
// else the source tree's web_static/ (compiled in), else ./web_static.
std::string FindStaticDir(const std::string& configured = "");

// The defaults: the two paper layouts (old dynamics) and cramped_room; the scripted partners and
// every checkpoint bundled under the checkpoint root.
ServerConfig DefaultServerConfig();
// Reads a config file over the defaults (keys absent from the file keep their default); throws
// InputError naming the key.
ServerConfig LoadServerConfig(const std::string& path);
ServerConfig ParseServerConfig(const std::string& text, const std::string& source);

}  // namespace goat::server
