// goat bench server: N bot clients (a separate process on loopback), each holding one real-time
// game with an embedded agent; reports games held, tick lateness, CPU and memory of the server.
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <thread>

#include "agents/checkpoint.h"
#include "cli/bench_common.h"
#include "cli/commands.h"
#include "game/check.h"
#include "server/core/limits.h"
#include "server/core/lobby.h"
#include "server/core/log.h"
#include "server/net/abuse.h"
#include "server/net/load.h"
#include "server/net/server.h"

namespace goat::cli {

namespace {

struct ServerBenchArgs {
  int games = 500;
  std::string agent = "greedy";
  std::string layout = "counter_circuit_o_1order";
  double seconds = 20;
  int threads = 2;
  int tick_ms = 150;
  int connects_per_s = 400;
  bool abuse = false;
};

int FdCount() {
  int n = 0;
  std::error_code ec;
  for (auto it = std::filesystem::directory_iterator("/proc/self/fd", ec);
       it != std::filesystem::directory_iterator(); it.increment(ec))
    ++n;
  return n;
}





int RunBenchServer(const ServerBenchArgs& a) {
  namespace fs = std::filesystem;
  const double ramp_s = static_cast<double>(a.games) / a.connects_per_s + 3.0 + 3.0;  // + countdown
  const int horizon = static_cast<int>((ramp_s + a.seconds + 10) * 1000 / a.tick_ms);
  int to_child[2], to_parent[2];
  if (pipe(to_child) != 0 || pipe(to_parent) != 0) throw std::runtime_error("pipe failed");
  std::fflush(nullptr);
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error("fork failed");
  if (pid == 0) {
    // The clients' process: wait for the port, run the load, report.
    close(to_child[1]);
    close(to_parent[0]);
    // "PORT\nTOKEN\nAGENT": the agent name is known only once the parent has made the checkpoint.
    std::string msg = ReadAll(to_child[0]);
    const size_t nl = msg.find('\n');
    const size_t nl2 = nl == std::string::npos ? nl : msg.find('\n', nl + 1);
    if (msg.empty() || nl2 == std::string::npos) _exit(3);
    server::LoadOptions lo;
    lo.port = std::stoi(msg.substr(0, nl));
    lo.token = msg.substr(nl + 1, nl2 - nl - 1);
    lo.clients = a.games;
    lo.layout = a.layout;
    lo.partner = msg.substr(nl2 + 1);
    lo.horizon = horizon;
    lo.tick_ms = a.tick_ms;
    lo.connects_per_s = a.connects_per_s;
    lo.max_seconds = ramp_s + a.seconds + 60;
    if (a.abuse) lo.clients_per_address = 4;
    server::LoadReport r = server::RunLoad(lo);
    nlohmann::json j = {{"connected", r.connected},   {"games_started", r.games_started},
                        {"games_over", r.games_over}, {"states_received", r.states},
                        {"actions_sent", r.actions},  {"errors", r.errors},
                        {"errors_after_game_over", r.errors_after_game_over},
                        {"connect_failures", r.connect_failures},
                        {"first_error", r.first_error}, {"first_connect_error", r.first_connect_error}};
    WriteAll(to_parent[1], j.dump());
    _exit(0);
  }
  close(to_child[0]);
  close(to_parent[1]);

  // --abuse: the attackers' process, started (told the port) once every bystander plays.
  int abuse_in[2] = {-1, -1}, abuse_out[2] = {-1, -1};
  pid_t abuse_pid = -1;
  if (a.abuse) {
    if (pipe(abuse_in) != 0 || pipe(abuse_out) != 0) throw std::runtime_error("pipe failed");
    std::fflush(nullptr);
    abuse_pid = fork();
    if (abuse_pid < 0) throw std::runtime_error("fork failed");
    if (abuse_pid == 0) {
      close(abuse_in[1]);
      close(abuse_out[0]);
      close(to_child[1]);  // the load process reads its pipe to the end: not held open here
      close(to_parent[0]);
      std::string msg = ReadAll(abuse_in[0]);  // "PORT\nTOKEN"
      const size_t nl = msg.find('\n');
      if (nl == std::string::npos) _exit(3);
      server::AbuseOptions ao;
      ao.port = std::stoi(msg.substr(0, nl));
      ao.bot_token = msg.substr(nl + 1);
      ao.seconds = a.seconds;
      server::AbuseReport r = server::RunAbuse(ao);
      nlohmann::json j = r.attacks;
      WriteAll(abuse_out[1], j.dump());
      _exit(0);
    }
    close(abuse_in[0]);
    close(abuse_out[1]);
  }

  server::ServerConfig c = server::DefaultServerConfig();
  c.port = 0;
  c.threads = a.threads;
  c.max_games = a.games + 16;
  c.max_connections = a.games + 64;
  c.max_connections_per_ip = a.games + 64;
  c.record_free_play = false;
  c.bot_token = server::RandomHex128();
  c.max_games_per_ip = a.games + 16;
  c.max_horizon = std::max(c.max_horizon, horizon);
  c.log_level = "warn";
  if (a.abuse) {
    // The default limits; bystanders come from addresses of their own, 4 games each.
    c.max_games = a.games + 64;
    c.max_connections = a.games + 256;
    c.max_connections_per_ip = server::DefaultServerConfig().max_connections_per_ip;
    c.max_games_per_ip = server::DefaultServerConfig().max_games_per_ip;
    c.record_free_play = true;
    c.open_seat_timeout_s = 10;
    c.log_level = "error";
  }
  server::log::Configure(c.log_level, "text");
  // A folder of this run's own (removed at the end): bytes written are this run's.
  c.replays_dir = (fs::temp_directory_path() / ("goat-bench-replays-" + std::to_string(getpid()))).string();
  fs::remove_all(c.replays_dir);
  std::string agent_name = a.agent;
  std::string tmp_ckpt;
  if (a.agent == "network") {
    // A freshly initialised cooperator actor (paper sizes) for the layout: the inference cost
    // of a trained checkpoint, before any are bundled.
    overcooked::LayoutOptions lo;
    lo.old_dynamics = true;
    const overcooked::Layout L = overcooked::Layout::Load(a.layout, lo);
    agents::CheckpointConfig cc;
    cc.width = L.width();
    cc.height = L.height();
    cc.layout = a.layout;
    cc.old_dynamics = true;
    cc.algorithm = "bench";
    agents::ActorNetwork net(cc);
    Rng rng(1);
    net.Init(rng);
    tmp_ckpt = (fs::temp_directory_path() / ("goat-bench-ckpt-" + std::to_string(getpid()))).string();
    agents::SaveCheckpoint(tmp_ckpt, net);
    agent_name = tmp_ckpt;
  }
  c.agents = {{agent_name, a.agent, {}}};
  if (a.abuse && agent_name != "greedy") c.agents.push_back({"greedy", "greedy", {}});
  c.layouts = {{a.layout, true}};
  server::Server s(c);
  const int port = s.Start();
  WriteAll(to_child[1], std::to_string(port) + "\n" + c.bot_token + "\n" + agent_name);
  close(to_child[1]);

  server::Metrics& m = s.metrics();
  const auto t_start = std::chrono::steady_clock::now();
  while (m.games_live.load() < a.games &&
         std::chrono::steady_clock::now() - t_start < std::chrono::duration<double>(ramp_s + 30))
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  // Let the last countdowns end, then measure a steady window.
  std::this_thread::sleep_for(std::chrono::milliseconds(3500));
  m.tick_lateness.Clear();
  const uint64_t misses0 = m.agent_deadline_misses.load(), ticks0 = m.ticks.load();
  const double cpu0 = CpuSeconds();
  const auto w0 = std::chrono::steady_clock::now();
  int64_t held_min = m.games_live.load(), held_max = held_min;
  if (a.abuse) {
    WriteAll(abuse_in[1], std::to_string(port) + "\n" + c.bot_token);
    close(abuse_in[1]);
  }
  nlohmann::json samples = nlohmann::json::array();
  auto sample = [&](double t) {
    samples.push_back({{"t_s", std::round(t * 10) / 10},
                       {"rss_mb", StatusMb("VmRSS:")},
                       {"fds", FdCount()},
                       {"connections", m.connections.load()},
                       {"games_live", m.games_live.load()},
                       {"replay_bytes", s.lobby().replays().bytes()}});
  };
  sample(0);
  double next_sample = 5;
  while (std::chrono::steady_clock::now() - w0 < std::chrono::duration<double>(a.seconds)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    held_min = std::min<int64_t>(held_min, m.games_live.load());
    held_max = std::max<int64_t>(held_max, m.games_live.load());
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
    if (t >= next_sample) {
      sample(t);
      next_sample += 5;
    }
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
  const double cpu = CpuSeconds() - cpu0;
  const uint64_t ticks = m.ticks.load() - ticks0;
  nlohmann::json out;
  out["bench"] = "server";
  out["games_target"] = a.games;
  out["games_held"] = held_min;
  out["games_held_max"] = held_max;
  out["agent"] = a.agent;
  out["layout"] = a.layout;
  out["tick_ms"] = a.tick_ms;
  out["server_threads"] = a.threads;
  out["seconds"] = wall;
  out["ticks"] = ticks;
  out["ticks_per_s"] = static_cast<double>(ticks) / wall;
  out["expected_ticks_per_s"] = static_cast<double>(held_min) * 1000.0 / a.tick_ms;
  out["tick_lateness_ms"] = {{"p50", m.tick_lateness.Quantile(0.5)},
                             {"p99", m.tick_lateness.Quantile(0.99)},
                             {"max", m.tick_lateness.max_ms()},
                             {"samples", m.tick_lateness.count()}};
  out["agent_deadline_misses"] = m.agent_deadline_misses.load() - misses0;
  out["server_cpu_cores"] = cpu / wall;
  out["server_rss_mb"] = StatusMb("VmRSS:");
  out["server_peak_rss_mb"] = StatusMb("VmHWM:");
  out["states_coalesced"] = m.states_coalesced.load();
  if (a.abuse) {
    out["samples"] = samples;
    out["replay_bytes_written"] = s.lobby().replays().bytes();
    out["refused"] = {{"connections", m.refused_connections.load()}, {"games", m.refused_games.load()},
                      {"auth", m.refused_auth.load()}, {"rate_limited", m.rate_limited.load()},
                      {"hello_timeouts", m.hello_timeouts.load()}, {"http_errors", m.http_errors.load()},
                      {"accept_backoffs", m.accept_backoffs.load()}, {"budget_waits", m.budget_waits.load()},
                      {"games_expired", m.games_expired.load()}};
    std::string attacks = ReadAll(abuse_out[0]);
    int st = 0;
    waitpid(abuse_pid, &st, 0);
    out["attacks"] = attacks.empty() ? nlohmann::json(nullptr) : nlohmann::json::parse(attacks, nullptr, false);
    double rss_min = 1e9, rss_max = 0;
    for (const auto& x : samples) {
      rss_min = std::min(rss_min, x["rss_mb"].get<double>());
      rss_max = std::max(rss_max, x["rss_mb"].get<double>());
    }
    out["rss_mb_min_max"] = {rss_min, rss_max};
  }
  s.Stop();
  s.Wait(false);
  std::string child = ReadAll(to_parent[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  out["clients"] = child.empty() ? nlohmann::json(nullptr) : nlohmann::json::parse(child, nullptr, false);
  out["machine_cores"] = std::thread::hardware_concurrency();
  out["note"] = a.abuse
      ? "bystanders (one bot client per real-time game, 4 games per loopback address) run in a second "
        "process, the attackers (addresses 127.0.0.2-5: every attack of the security review at once, "
        "see 'attacks') in a third, all on the same cores; tick lateness covers every real-time game "
        "of the window; CPU and memory are the server process's"
      : "clients run in a second process on the same cores (1 thread); CPU and memory are the server process's";
  if (a.abuse) {
    const nlohmann::json& cl = out["clients"];
    out["goals"] = {{"p99_under_10ms", out["tick_lateness_ms"]["p99"].get<double>() < 10},
                    {"no_bystander_error", cl.is_object() && cl.value("errors", 1) == 0},
                    {"bystanders_held", held_min >= a.games}};
  }
  if (!tmp_ckpt.empty()) fs::remove_all(tmp_ckpt);
  fs::remove_all(c.replays_dir);
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}

}  // namespace

void RegisterBenchServer(CLI::App& bench, std::function<int()>& runner) {
  auto args = std::make_shared<ServerBenchArgs>();
  CLI::App* sub = bench.add_subcommand(
      "server",
      "Game server load: N bot clients on 127.0.0.1, each a real-time game with an embedded "
      "agent; bounded, stops by itself");
  sub->footer(
      "Keys: games_held (fewest concurrent games during the window), tick_lateness_ms {p50, p99, "
      "max}, ticks_per_s vs expected_ticks_per_s, agent_deadline_misses, server_cpu_cores, "
      "server_rss_mb, clients {connected, states_received, errors, ...}.");
  sub->add_option("--games", args->games, "concurrent games (one bot client each)")
      ->check(CLI::Range(1, 5000))->capture_default_str();
  sub->add_option("--agent", args->agent,
                  "embedded agent: greedy, random, stay, or 'network' (a freshly initialised "
                  "paper-size cooperator actor)")->capture_default_str();
  sub->add_option("--layout", args->layout, "layout")->capture_default_str();
  sub->add_option("--seconds", args->seconds, "measured window after all games started")
      ->check(CLI::Range(1.0, 600.0))->capture_default_str();
  sub->add_option("--threads", args->threads, "server I/O threads")->check(CLI::Range(1, 64))->capture_default_str();
  sub->add_option("--tick-ms", args->tick_ms, "tick length")->check(CLI::Range(50, 2000))->capture_default_str();
  sub->add_flag("--abuse", args->abuse,
                "also run every attack of the security review at once from 4 addresses while the "
                "games play (default then: 300 games, 120 s); adds samples of RSS and descriptors, "
                "replay bytes, refusals and attacks");
  runner = [args, sub] {
    if (args->abuse) {
      if (sub->count("--games") == 0) args->games = 300;
      if (sub->count("--seconds") == 0) args->seconds = 120;
    }
    return RunBenchServer(*args);
  };
}

}  // namespace goat::cli
