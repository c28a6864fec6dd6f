#include <map>
#include "server/core/config.h"

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include "agents/agent.h"
#include "server/core/limits.h"
#include "game/check.h"
#include "game/overcooked.h"

namespace goat::server {
namespace {

using nlohmann::json;

[[noreturn]] void Fail(const std::string& source, const std::string& key, const std::string& what) {
  throw InputError(source + ": key '" + key + "': " + what);
}

int Int(const json& v, const std::string& source, const std::string& key, int lo, int hi) {
  if (!v.is_number_integer() || v.get<int64_t>() < lo || v.get<int64_t>() > hi)
    Fail(source, key, "must be an integer from " + std::to_string(lo) + " to " + std::to_string(hi));
  return static_cast<int>(v.get<int64_t>());
}
bool Bool(const json& v, const std::string& source, const std::string& key) {
  if (!v.is_boolean()) Fail(source, key, "must be true or false");
  return v.get<bool>();
}
std::string Str(const json& v, const std::string& source, const std::string& key) {
  if (!v.is_string()) Fail(source, key, "must be a string");
  return v.get<std::string>();
}

bool IsBundled(const std::string& name) { return overcooked::BundledLayoutText(name) != nullptr; }

}  // namespace

std::string FindStaticDir(const std::string& configured) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!configured.empty()) return configured;
  if (const char* env = std::getenv("GOAT_WEB_STATIC"); env && *env) return env;
#ifdef GOAT_DEFAULT_STATIC_DIR
  if (fs::is_directory(GOAT_DEFAULT_STATIC_DIR, ec)) return GOAT_DEFAULT_STATIC_DIR;
#endif
  return "web_static";
}

// Readable names of the training methods for the lobby ("goat" → "GOAT").
std::string MethodLabel(const std::string& method) {
  static const std::map<std::string, std::string> kLabels = {
      {"goat", "GOAT"},   {"gamma", "MEP+GAMMA"}, {"mep", "MEP"},         {"fcp", "FCP"},
      {"comedi", "CoMeDi"}, {"bcrl", "BC+RL"},    {"minimax", "MiniMax"}, {"sp", "Self-play"}};
  auto it = kLabels.find(method);
  return it != kLabels.end() ? it->second : method;
}

ServerConfig DefaultServerConfig() {
  ServerConfig c;
  c.layouts = {{"counter_circuit_o_1order", true},
               {"diverse_counter_circuit_6x5", true},
               {"cramped_room", std::nullopt}};
  c.agents = {{"greedy", "Greedy chef (scripted)", {}},
              {"random", "Random (scripted)", {}},
              {"stay", "Stays put (scripted)", {}}};
  // Every bundled checkpoint: <root>/<layout>/<algorithm>/seed<k>/config.json.
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path root = agents::CheckpointRoot();
  if (fs::is_directory(root, ec)) {
    std::vector<AgentOffer> found;
    for (const auto& layout : fs::directory_iterator(root, ec)) {
      if (!layout.is_directory() || !IsBundled(layout.path().filename().string())) continue;
      for (const auto& algo : fs::directory_iterator(layout.path(), ec)) {
        if (!algo.is_directory()) continue;
        for (const auto& seed : fs::directory_iterator(algo.path(), ec)) {
          if (!fs::is_regular_file(seed.path() / "config.json", ec)) continue;
          const std::string l = layout.path().filename().string();
          const std::string a = algo.path().filename().string();
          const std::string s = seed.path().filename().string();
          found.push_back({a + ":" + l + ":" + s, MethodLabel(a) + " (seed " + s.substr(4) + ")", {l}});
        }
      }
    }
    std::sort(found.begin(), found.end(),
              [](const AgentOffer& x, const AgentOffer& y) { return x.name < y.name; });
    c.agents.insert(c.agents.end(), found.begin(), found.end());
  }
  if (const char* t = std::getenv("GOAT_ADMIN_TOKEN"); t && *t) {
    if (std::strlen(t) < 32) throw InputError("$GOAT_ADMIN_TOKEN must be at least 32 random characters");
    c.admin_token = t;
  }
  if (const char* t = std::getenv("GOAT_BOT_TOKEN"); t && *t) {
    if (std::strlen(t) < 32) throw InputError("$GOAT_BOT_TOKEN must be at least 32 random characters");
    c.bot_token = t;
  }
  return c;
}

ServerConfig ParseServerConfig(const std::string& text, const std::string& source) {
  json j = json::parse(text, nullptr, false);
  if (j.is_discarded()) throw InputError(source + ": not valid JSON");
  if (!j.is_object()) throw InputError(source + ": the config must be a JSON object");
  ServerConfig c = DefaultServerConfig();
  for (const auto& [k, v] : j.items()) {
    c.keys_set.push_back(k);
    if (k == "host") {
      c.host = Str(v, source, k);
    } else if (k == "port") {
      c.port = Int(v, source, k, 0, 65535);
    } else if (k == "free_play") {
      c.free_play = Bool(v, source, k);
    } else if (k == "bots") {
      c.bots = Bool(v, source, k);
    } else if (k == "bot_token") {
      c.bot_token = Str(v, source, k);
      if (c.bot_token.size() < 32) Fail(source, k, "must be at least 32 random characters");
    } else if (k == "admin_token_file") {
      // A file only the server's user may read (spec §5.5): the admin token on its first line.
      const std::string path = Str(v, source, k);
      struct stat st{};
      if (::stat(path.c_str(), &st) != 0) Fail(source, k, "cannot read " + path);
      if ((st.st_mode & 077) != 0) Fail(source, k, path + " must not be readable by group or others (chmod 600)");
      std::ifstream in(path);
      std::string token;
      if (!std::getline(in, token)) Fail(source, k, "cannot read " + path);
      c.admin_token = token;
    } else if (k == "bot_token_file") {
      c.bot_token_file = Str(v, source, k);
    } else if (k == "min_tick_ms") {
      c.min_tick_ms = Int(v, source, k, 50, 2000);
    } else if (k == "max_tick_ms") {
      c.max_tick_ms = Int(v, source, k, 50, 2000);
    } else if (k == "max_horizon") {
      c.max_horizon = Int(v, source, k, 1, 100000);
    } else if (k == "max_games_per_ip") {
      c.max_games_per_ip = Int(v, source, k, 1, 100000);
    } else if (k == "max_steps_per_s_per_ip") {
      c.max_steps_per_s_per_ip = Int(v, source, k, 1, 10000000);
    } else if (k == "hello_timeout_ms") {
      c.hello_timeout_ms = Int(v, source, k, 100, 600000);
    } else if (k == "open_seat_timeout_s") {
      c.open_seat_timeout_s = Int(v, source, k, 1, 86400);
    } else if (k == "idle_timeout_s") {
      c.idle_timeout_s = Int(v, source, k, 1, 86400);
    } else if (k == "max_game_minutes") {
      c.max_game_minutes = Int(v, source, k, 1, 24 * 60);
    } else if (k == "http_timeout_ms") {
      c.http_timeout_ms = Int(v, source, k, 100, 600000);
    } else if (k == "trusted_proxies" || k == "allowed_origins") {
      if (!v.is_array()) Fail(source, k, "must be a list of strings");
      std::vector<std::string> list;
      for (const auto& x : v) list.push_back(Str(x, source, k));
      (k == "trusted_proxies" ? c.trusted_proxies : c.allowed_origins) = list;
    } else if (k == "record_bot_games") {
      c.record_bot_games = Bool(v, source, k);
    } else if (k == "replays_quota_mb") {
      c.replays_quota_mb = Int(v, source, k, 0, 100000000);
    } else if (k == "log_level") {
      c.log_level = Str(v, source, k);
      if (c.log_level != "debug" && c.log_level != "info" && c.log_level != "warn" &&
          c.log_level != "error" && c.log_level != "off")
        Fail(source, k, "must be one of debug, info, warn, error, off");
    } else if (k == "log_format") {
      c.log_format = Str(v, source, k);
      if (c.log_format != "text" && c.log_format != "json") Fail(source, k, "must be text or json");
    } else if (k == "tick_ms") {
      c.tick_ms = Int(v, source, k, 50, 2000);
    } else if (k == "horizon") {
      c.horizon = Int(v, source, k, 1, 100000);
    } else if (k == "countdown_ms") {
      c.countdown_ms = Int(v, source, k, 0, 60000);
    } else if (k == "agent_grace_ms") {
      c.agent_grace_ms = Int(v, source, k, 0, 2000);
    } else if (k == "lockstep_timeout_ms") {
      c.lockstep_timeout_ms = Int(v, source, k, 10, 600000);
    } else if (k == "max_games") {
      c.max_games = Int(v, source, k, 1, 100000);
    } else if (k == "max_connections") {
      c.max_connections = Int(v, source, k, 1, 200000);
    } else if (k == "max_connections_per_ip") {
      c.max_connections_per_ip = Int(v, source, k, 1, 200000);
    } else if (k == "threads") {
      c.threads = Int(v, source, k, 0, 256);
    } else if (k == "record_free_play") {
      c.record_free_play = Bool(v, source, k);
    } else if (k == "dds_domain") {
      c.dds_domain = Int(v, source, k, -1, 230);
    } else if (k == "dds_config") {
      c.dds_config = Str(v, source, k);
    } else if (k == "db_path") {
      c.db_path = Str(v, source, k);
    } else if (k == "replays_dir") {
      c.replays_dir = Str(v, source, k);
    } else if (k == "static_dir") {
      c.static_dir = Str(v, source, k);
    } else if (k == "layouts") {
      if (!v.is_array() || v.empty()) Fail(source, k, "must be a non-empty list");
      c.layouts.clear();
      for (size_t i = 0; i < v.size(); ++i) {
        const std::string key = k + "[" + std::to_string(i) + "]";
        LayoutOffer o;
        if (v[i].is_string()) {
          o.name = v[i].get<std::string>();
        } else if (v[i].is_object()) {
          for (const auto& [lk, lv] : v[i].items()) {
            if (lk == "name") {
              o.name = Str(lv, source, key + ".name");
            } else if (lk == "old_dynamics") {
              o.old_dynamics = Bool(lv, source, key + ".old_dynamics");
            } else {
              Fail(source, key + "." + lk, "unknown key (known: name, old_dynamics)");
            }
          }
        } else {
          Fail(source, key, "must be a layout name or {\"name\", \"old_dynamics\"}");
        }
        if (!IsBundled(o.name)) Fail(source, key, "'" + o.name + "' is not a bundled layout");
        c.layouts.push_back(o);
      }
    } else if (k == "agents") {
      if (!v.is_array() || v.empty()) Fail(source, k, "must be a non-empty list");
      c.agents.clear();
      for (size_t i = 0; i < v.size(); ++i) {
        const std::string key = k + "[" + std::to_string(i) + "]";
        AgentOffer o;
        if (v[i].is_string()) {
          o.name = v[i].get<std::string>();
        } else if (v[i].is_object()) {
          for (const auto& [ak, av] : v[i].items()) {
            if (ak == "name") {
              o.name = Str(av, source, key + ".name");
            } else if (ak == "label") {
              o.label = Str(av, source, key + ".label");
            } else if (ak == "layouts") {
              if (!av.is_array()) Fail(source, key + ".layouts", "must be a list of layout names");
              for (const auto& l : av) {
                std::string name = Str(l, source, key + ".layouts");
                if (!IsBundled(name))
                  Fail(source, key + ".layouts", "'" + name + "' is not a bundled layout");
                o.layouts.push_back(name);
              }
            } else {
              Fail(source, key + "." + ak, "unknown key (known: name, label, layouts)");
            }
          }
        } else {
          Fail(source, key, "must be an agent name or {\"name\", \"label\", \"layouts\"}");
        }
        if (o.name.empty()) Fail(source, key + ".name", "missing");
        // A remote agent (`dds:<name>`) is run by a worker: its name is checked there.
        if (o.name.rfind("dds:", 0) == 0) {
          if (o.name.size() == 4) Fail(source, key, "'dds:' names no agent");
        } else {
          try {
            (void)agents::MakeAgent(o.name);  // resolvable now, not at the first game
          } catch (const InputError& e) {
            Fail(source, key, e.what());
          }
        }
        if (o.label.empty()) o.label = o.name;
        c.agents.push_back(o);
      }
    } else {
      Fail(source, k,
           "unknown key (known: host, port, free_play, bots, bot_token, admin_token_file, tick_ms, horizon, "
           "bot_token_file, min_tick_ms, max_tick_ms, max_horizon, countdown_ms, agent_grace_ms, "
           "lockstep_timeout_ms, max_games, max_connections, max_connections_per_ip, "
           "max_games_per_ip, max_steps_per_s_per_ip, hello_timeout_ms, open_seat_timeout_s, "
           "idle_timeout_s, max_game_minutes, "
           "http_timeout_ms, trusted_proxies, allowed_origins, threads, record_free_play, db_path, dds_domain, dds_config, "
           "record_bot_games, replays_quota_mb, replays_dir, static_dir, log_level, log_format, "
           "layouts, agents)");
    }
  }
  if (c.min_tick_ms > c.max_tick_ms) Fail(source, "min_tick_ms", "must not exceed max_tick_ms");
  if (c.tick_ms < c.min_tick_ms || c.tick_ms > c.max_tick_ms)
    Fail(source, "tick_ms", "must lie within min_tick_ms..max_tick_ms");
  if (c.horizon > c.max_horizon) Fail(source, "horizon", "must not exceed max_horizon");
  if (!c.admin_token.empty() && c.admin_token.size() < 32)
    Fail(source, "admin_token_file", "the admin token must be at least 32 random characters");
  for (const auto& a : c.agents)
    if (a.name.rfind("dds:", 0) == 0 && c.dds_domain < 0)
      Fail(source, "agents", "agent '" + a.name + "' is remote: set dds_domain (and run goat worker there)");
  return c;
}

void WriteSecretFile(const std::string& path, const std::string& secret) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::path(path).has_parent_path()) fs::create_directories(fs::path(path).parent_path(), ec);
  const std::string tmp = path + ".tmp";
  int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC | O_NOFOLLOW, 0600);
  const std::string line = secret + "\n";
  bool ok = fd >= 0 && ::fchmod(fd, 0600) == 0 &&
            ::write(fd, line.data(), line.size()) == static_cast<ssize_t>(line.size()) && ::fsync(fd) == 0;
  if (fd >= 0) ::close(fd);
  if (ok) {
    fs::rename(tmp, path, ec);
    ok = !ec;
  }
  if (!ok) throw InputError("cannot write the secret file " + path);
}

std::string EnsureBotToken(ServerConfig& config) {
  if (!config.bots || !config.bot_token.empty()) return "";
  namespace fs = std::filesystem;
  const std::string& path = config.bot_token_file;
  if (path.empty()) throw InputError("bots are on but neither bot_token nor bot_token_file is set");
  struct stat st{};
  if (::stat(path.c_str(), &st) == 0) {
    if ((st.st_mode & 077) != 0)
      throw InputError("the bot token file " + path + " must not be readable by group or others (chmod 600)");
    std::ifstream in(path);
    std::string token;
    if (in && std::getline(in, token) && token.size() >= 32) {
      config.bot_token = token;
      return path;
    }
  }
  const std::string token = RandomHex128();
  WriteSecretFile(path, token);
  config.bot_token = token;
  return path;
}

ServerConfig LoadServerConfig(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot read config file " + path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ParseServerConfig(ss.str(), path);
}

}  // namespace goat::server
