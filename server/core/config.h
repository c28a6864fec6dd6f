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
  // Every bot must present this token. From the config, else $GOAT_BOT_TOKEN; when both are
  // empty, `goat serve` makes a random one and writes it to bot_token_file (mode 0600).
  std::string bot_token;
  std::string bot_token_file = "data/bot_token";
  std::string admin_token;  // from $GOAT_ADMIN_TOKEN; admin/spectator features off when empty
  int tick_ms = 150;    // default of a game
  int horizon = 400;    // default of a game
  // What a client may ask for in `create`: the server's bounds.
  int min_tick_ms = 50;
  int max_tick_ms = 2000;
  int max_horizon = 2000;
  int countdown_ms = 3000;
  int agent_grace_ms = 20;
  int lockstep_timeout_ms = 10000;
  int max_games = 64;
  int max_connections = 512;
  int max_connections_per_ip = 16;
  int max_games_per_ip = 4;          // concurrent games created from one address
  int max_steps_per_s_per_ip = 4000;  // lockstep steps of one address's games, all together
  int hello_timeout_ms = 5000;        // a WebSocket that says no hello in time is closed
  int open_seat_timeout_s = 120;      // a game whose open seat nobody joins ends ("expired")
  int idle_timeout_s = 300;           // a connection in no game that sends nothing is closed
  int max_game_minutes = 30;          // horizon × tick of a created game
  int http_timeout_ms = 5000;         // reading one HTTP request (headers and body), and keep-alive idle
  std::vector<std::string> trusted_proxies;  // peers whose X-Forwarded-For names the client
  // Origins a browser page may open /ws from; empty: http://127.0.0.1|localhost|[::1]:PORT and
  // http://HOST:PORT of the bound address.
  std::vector<std::string> allowed_origins;
  int threads = 0;  // 0: one per core
  bool record_free_play = true;  // games with a human seat
  bool record_bot_games = false;  // games created by bots
  int64_t replays_quota_mb = 1024;  // recording stops (logged) once the replay folder holds this
  std::string replays_dir = "data/replays";
  std::string db_path = "data/goat.db";  // the study database (SQLite, WAL)
  int dds_domain = -1;      // ≥ 0: `dds:<name>` agents are served by workers on this DDS domain
  std::string dds_config;   // Cyclone DDS XML file ("": loopback only)
  std::vector<std::string> keys_set;     // the keys the config file gave (the rest are defaults)
  std::string log_level = "info";   // debug | info | warn | error | off
  std::string log_format = "text";  // text | json (one JSON object per line)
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
// When bots are on and no bot token is configured: reads the token from bot_token_file, or
// makes a random one (128 bits) and writes it there (mode 0600, folder created). Returns the
// file's path, or "" when the config already had a token. Throws InputError if it cannot.
std::string EnsureBotToken(ServerConfig& config);
// Writes `secret` and a newline to `path` (mode 0600, atomically, folder created); throws
// InputError if it cannot.
void WriteSecretFile(const std::string& path, const std::string& secret);

}  // namespace goat::server
