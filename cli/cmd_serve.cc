// goat serve: the real-time game server (free play and bot games), until SIGINT/SIGTERM.
#include <cstdio>
#include <filesystem>
#include <memory>

#include "cli/commands.h"
#include "game/check.h"
#include "server/core/config.h"
#include "server/core/log.h"
#include "server/core/limits.h"
#include "cli/dds_wiring.h"
#include "server/net/server.h"
#include "server/store/store.h"
#include "server/study/service.h"

namespace goat::cli {

namespace {
struct ServeArgs {
  std::string host;
  int port = -1;
  std::string config;
  std::string static_dir;
  std::string replays_dir;
  int threads = -1;
  std::string log_level;
  std::string log_format;
  std::vector<std::string> studies;
  std::string db;
  bool secure_cookies = false;
};
}  // namespace

Runner RegisterServe(CLI::App& app) {
  auto args = std::make_shared<ServeArgs>();
  CLI::App* sub = app.add_subcommand(
      "serve",
      "Run the game server: lobby and play page on http://HOST:PORT/, WebSocket protocol on /ws, "
      "GET /healthz; free play and bot games on by default; stops cleanly on SIGINT/SIGTERM");
  sub->add_option("--host", args->host, "address to bind (default 127.0.0.1)");
  sub->add_option("--port", args->port, "TCP port (default 8080; 0 picks a free one)")->check(CLI::Range(0, 65535));
  sub->add_option("--config", args->config,
                  "server config JSON (layouts, agents, limits, tick_ms, ...; keys listed in README.md)");
  sub->add_option("--static", args->static_dir, "browser client folder (default: web_static/)");
  sub->add_option("--replays", args->replays_dir, "where finished games are saved (default data/replays)");
  sub->add_option("--threads", args->threads, "I/O threads (default: one per core)")->check(CLI::Range(1, 256));
  sub->add_option("--log-level", args->log_level, "debug, info (default), warn, error or off")
      ->check(CLI::IsMember({"debug", "info", "warn", "error", "off"}));
  sub->add_option("--log-format", args->log_format, "text (default) or json: one JSON object per line")
      ->check(CLI::IsMember({"text", "json"}));
  sub->add_option("--study", args->studies,
                  "run a study (studies/NAME.json; repeatable): participants enter at /study/ID; free play "
                  "and bots are off unless the config turns them on")
      ->check(CLI::ExistingFile);
  sub->add_option("--db", args->db, "the study database (default data/goat.db; config key db_path)");
  sub->add_flag("--secure-cookies", args->secure_cookies, "mark the participant cookie Secure (behind TLS)");
  return [args] {
    server::ServerConfig c = args->config.empty() ? server::DefaultServerConfig()
                                                  : server::LoadServerConfig(args->config);
    if (!args->host.empty()) c.host = args->host;
    if (args->port >= 0) c.port = args->port;
    if (!args->static_dir.empty()) c.static_dir = args->static_dir;
    if (!args->replays_dir.empty()) c.replays_dir = args->replays_dir;
    if (args->threads > 0) c.threads = args->threads;
    if (!args->log_level.empty()) c.log_level = args->log_level;
    if (!args->log_format.empty()) c.log_format = args->log_format;
    server::log::Configure(c.log_level, c.log_format);
    std::vector<server::study::StudyConfig> studies;
    for (const auto& f : args->studies) studies.push_back(server::study::LoadStudyConfig(f));
    for (const auto& st : studies)
      for (const auto& t : st.agents)
        for (const auto& [layout, names] : t.agents)
          for (const auto& n : names)
            if (n.rfind("dds:", 0) == 0 && c.dds_domain < 0)
              throw InputError("study " + st.id + ": agent " + n + " is remote, but the server config has no dds_domain");
    auto given = [&](const char* key) {
      return std::find(c.keys_set.begin(), c.keys_set.end(), key) != c.keys_set.end();
    };
    bool admin_made = false;
    if (!studies.empty()) {
      // A study deployment: no free play and no bots unless the config asks for them (§5.5).
      if (!given("free_play")) c.free_play = false;
      if (!given("bots")) c.bots = false;
      if (!args->db.empty()) c.db_path = args->db;
      if (c.admin_token.empty()) {
        c.admin_token = server::RandomHex128();
        admin_made = true;
      }
    }
    const std::string token_file = server::EnsureBotToken(c);
    std::unique_ptr<server::store::Store> db;
    if (!studies.empty()) db = std::make_unique<server::store::Store>(c.db_path);
    // Remote agents: `dds:<name>` seats are answered by `goat worker` processes on dds_domain.
    std::unique_ptr<dds::Domain> dds_domain;
    std::unique_ptr<dds::AgentClient> dds_client;
    server::AgentFactory factory = server::EmbeddedAgentFactory();
    if (c.dds_domain >= 0) {
      dds_domain = std::make_unique<dds::Domain>(c.dds_domain, ReadDdsConfig(c.dds_config));
      dds_client = std::make_unique<dds::AgentClient>(*dds_domain);
      factory = DdsAgentFactory(*dds_client);
    }
    server::Server s(c, factory);
    std::unique_ptr<server::study::StudyService> service;
    if (db) {
      server::study::ServiceOptions so;
      so.secure_cookies = args->secure_cookies;
      so.allowed_origins = c.allowed_origins;
      service = std::make_unique<server::study::StudyService>(std::move(studies), *db, s.lobby(), so);
      service->Recover();
      service->AddRoutes(s.routes());
    }
    int port = s.Start();
    std::fprintf(stderr,
                 "goat serve: listening on http://%s:%d/ (WebSocket ws://%s:%d/ws); static files "
                 "from %s; replays to %s; %zu layouts, %zu agents offered; Ctrl-C stops\n",
                 c.host.c_str(), port, c.host.c_str(), port,
                 server::FindStaticDir(c.static_dir).c_str(), c.replays_dir.c_str(),
                 c.layouts.size(), c.agents.size());
    if (service) {
      for (const auto& st : service->studies())
        std::fprintf(stderr, "goat serve: study '%s' at http://%s:%d/study/%s (database %s)\n", st.id.c_str(),
                     c.host.c_str(), port, st.id.c_str(), c.db_path.c_str());
      if (admin_made) {
        // Never on the terminal or in a log: a file only this user may read.
        const std::string file =
            (std::filesystem::path(c.db_path).parent_path() / "admin_token").string();
        server::WriteSecretFile(file, c.admin_token);
        std::fprintf(stderr,
                     "goat serve: the admin token of this run is in %s (mode 0600; set $GOAT_ADMIN_TOKEN or "
                     "admin_token_file to keep one)\n",
                     file.c_str());
      }
    }
    if (!token_file.empty())
      std::fprintf(stderr, "goat serve: bots authenticate with the token in %s (goat agents play reads it)\n",
                   token_file.c_str());
    s.Wait(/*handle_signals=*/true);
    if (db) db->Flush();  // every ended round's records committed before the service goes
    std::fprintf(stderr, "goat serve: stopped (%llu games played)\n",
                 static_cast<unsigned long long>(s.metrics().games_finished.load()));
    return 0;
  };
}

}  // namespace goat::cli
