// goat bench study: N simulated participants (a separate process, browser protocol over
// loopback: HTTP stages, rounds through /ws with keys) go through one study whose partners are
// trained network agents; reports whether every step was recorded, tick lateness, the
// database's size and write rate, and the server's CPU and memory. Bounded: it stops by itself.
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <thread>

#include "cli/bench_common.h"
#include "cli/commands.h"
#include "game/check.h"
#include "server/core/lobby.h"
#include "server/core/log.h"
#include "server/net/server.h"
#include "server/store/store.h"
#include "server/study/client.h"
#include "server/study/service.h"

namespace goat::cli {

namespace {

namespace st = goat::server::study;
using nlohmann::json;

struct StudyBenchArgs {
  int participants = 200;
  int steps = 200;
  int tick_ms = 150;
  int threads = 2;
  double arrivals_per_s = 40;
  std::string layout = "diverse_counter_circuit_6x5";
  std::vector<std::string> agents = {"goat:diverse_counter_circuit_6x5:seed1", "mep:diverse_counter_circuit_6x5:seed1"};
};

std::string BenchStudy(const StudyBenchArgs& a) {
  json agents = json::array();
  for (size_t i = 0; i < a.agents.size(); ++i)
    agents.push_back({{"type", "type" + std::to_string(i)}, {"pattern", a.agents[i]}, {"seeds", {1}}});
  if (agents.size() < 2) throw InputError("--agent: give at least two partners");
  return json{{"id", "bench"},
              {"title", "Load benchmark"},
              {"prolific", {{"completion_codes", {{"complete", "BENCH"}}}}},
              {"consent", "Benchmark."},
              {"instructions", {{{"title", "Go"}, {"text", "Play."}}}},
              {"layouts", {{{"name", a.layout}, {"quota", a.participants}, {"old_dynamics", true}}}},
              {"agents", agents},
              {"rounds", {{"steps", a.steps}, {"practice", nullptr}}},
              {"tick_ms", a.tick_ms},
              {"countdown_ms", 1000},
              {"seed_base", 1}}
      .dump();
}

int RunBenchStudy(const StudyBenchArgs& a) {
  namespace fs = std::filesystem;
  const st::StudyConfig config = st::ParseStudyConfig(BenchStudy(a), "bench");
  const double budget_s = a.participants / a.arrivals_per_s + config.main_rounds() * (a.steps * a.tick_ms / 1000.0 + 3) + 60;
  int to_child[2], to_parent[2];
  if (pipe(to_child) != 0 || pipe(to_parent) != 0) throw std::runtime_error("pipe failed");
  std::fflush(nullptr);
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error("fork failed");
  if (pid == 0) {
    close(to_child[1]);
    close(to_parent[0]);
    const std::string msg = ReadAll(to_child[0]);
    if (msg.empty()) _exit(3);
    const int port = std::stoi(msg);
    std::atomic<int> completed{0}, failed{0};
    std::string first_error;
    std::mutex mu;
    std::vector<std::thread> threads;
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < a.participants; ++i) {
      std::this_thread::sleep_until(t0 + std::chrono::microseconds(static_cast<int64_t>(i * 1e6 / a.arrivals_per_s)));
      threads.emplace_back([&, i] {
        try {
          st::SimParticipant p("127.0.0.1", port, "bench");
          p.Enter("PROLIFIC_PID=bench" + std::to_string(i) + "&SESSION_ID=s");
          uint64_t x = 0x9E3779B97F4A7C15ull * (i + 1);
          json end = p.RunToEnd(config, [&](const json&, int) {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            return static_cast<int>(x % 6);
          });
          (end["stage"] == "done" ? completed : failed)++;
        } catch (const std::exception& e) {
          failed++;
          std::lock_guard<std::mutex> lock(mu);
          if (first_error.empty()) first_error = e.what();
        }
      });
    }
    for (auto& t : threads) t.join();
    WriteAll(to_parent[1], json{{"completed", completed.load()}, {"failed", failed.load()}, {"first_error", first_error}}.dump());
    _exit(0);
  }
  close(to_child[0]);
  close(to_parent[1]);

  const fs::path dir = fs::temp_directory_path() / ("goat-bench-study-" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  server::log::Configure("warn", "text");
  server::ServerConfig c = server::DefaultServerConfig();
  c.port = 0;
  c.threads = a.threads;
  c.free_play = false;
  c.bots = false;
  c.max_games = a.participants + 16;
  c.max_connections = 4 * a.participants + 64;
  c.max_connections_per_ip = 4 * a.participants + 64;
  c.replays_dir = (dir / "replays").string();
  auto store = std::make_unique<server::store::Store>((dir / "goat.db").string());
  auto srv = std::make_unique<server::Server>(c);
  auto service = std::make_unique<st::StudyService>(std::vector<st::StudyConfig>{config}, *store, srv->lobby());
  service->Recover();
  service->AddRoutes(srv->routes());
  const int port = srv->Start();
  const double cpu0 = CpuSeconds();
  const auto t0 = std::chrono::steady_clock::now();
  WriteAll(to_child[1], std::to_string(port));
  close(to_child[1]);
  // Wait for the participants (bounded).
  std::string report;
  std::thread reader([&] { report = ReadAll(to_parent[0]); });
  int status = 0;
  bool done = false;
  while (!done) {
    const pid_t r = waitpid(pid, &status, WNOHANG);
    if (r == pid) done = true;
    else if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > budget_s) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      done = true;
    } else {
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
  }
  reader.join();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double cpu = CpuSeconds() - cpu0;
  const double rss = StatusMb("VmRSS:"), hwm = StatusMb("VmHWM:");
  store->Flush();
  auto& m = srv->metrics();
  const double p50 = m.tick_lateness.Quantile(0.5), p99 = m.tick_lateness.Quantile(0.99), max = m.tick_lateness.max_ms();
  const uint64_t ticks = m.ticks.load(), store_waits = m.store_waits.load(), misses = m.agent_deadline_misses.load();
  auto count = [&](const std::string& sql) {
    return store->Read([&](server::store::Db& db) {
      server::store::Stmt q(db, sql);
      q.Step();
      return q.Int(0);
    });
  };
  const int64_t steps_db = count("SELECT COUNT(*) FROM steps");
  const int64_t trials_complete = count("SELECT COUNT(*) FROM trials WHERE status = 'complete'");
  const int64_t steps_claimed = count("SELECT COALESCE(SUM(steps), 0) FROM trials");
  const uint64_t items = store->items_written(), commits = store->commits();
  srv->Stop();
  srv->Wait(false);
  service.reset();
  srv.reset();
  store.reset();
  uint64_t db_bytes = 0;
  for (const char* f : {"goat.db", "goat.db-wal", "goat.db-shm"}) {
    std::error_code ec;
    const auto n = fs::file_size(dir / f, ec);
    if (!ec) db_bytes += n;
  }
  fs::remove_all(dir);
  json clients = json::parse(report.empty() ? "{}" : report, nullptr, false);
  const int64_t expected = static_cast<int64_t>(a.participants) * config.main_rounds() * a.steps;
  json out = {{"bench", "study"},
              {"participants", a.participants},
              {"rounds_per_participant", config.main_rounds()},
              {"steps_per_round", a.steps},
              {"tick_ms", a.tick_ms},
              {"agents", a.agents},
              {"threads", a.threads},
              {"completed", clients.value("completed", 0)},
              {"failed", clients.value("failed", 0)},
              {"first_error", clients.value("first_error", "")},
              {"steps_expected", expected},
              {"steps_recorded", steps_db},
              {"lost_steps", steps_claimed - steps_db},
              {"trials_complete", trials_complete},
              {"ticks", ticks},
              {"tick_lateness_ms", {{"p50", p50}, {"p99", p99}, {"max", max}}},
              {"goal_p99_ms", 10},
              {"store_waits", store_waits},
              {"agent_deadline_misses", misses},
              {"db_bytes", db_bytes},
              {"db_bytes_per_step", steps_db ? static_cast<double>(db_bytes) / steps_db : 0.0},
              {"write_rate", {{"items_per_s", items / wall}, {"commits_per_s", commits / wall},
                              {"steps_per_s", steps_db / wall}}},
              {"wall_s", wall},
              {"server_cpu_s", cpu},
              {"server_cpu_cores", cpu / wall},
              {"server_rss_mb", rss},
              {"server_peak_rss_mb", hwm}};
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}

}  // namespace

void RegisterBenchStudy(CLI::App& bench, std::function<int()>& runner) {
  auto a = std::make_shared<StudyBenchArgs>();
  CLI::App* sub = bench.add_subcommand(
      "study", "Simulated participants (a separate process, browser protocol on loopback) through one study with "
               "network agents: lost steps, tick lateness, database size and write rate (JSON)");
  sub->add_option("--participants", a->participants, "simultaneous participants (200)")->check(CLI::Range(1, 2000));
  sub->add_option("--steps", a->steps, "steps per round (200)")->check(CLI::Range(10, 2000));
  sub->add_option("--tick-ms", a->tick_ms, "tick (150)")->check(CLI::Range(50, 2000));
  sub->add_option("--threads", a->threads, "server I/O threads (2)")->check(CLI::Range(1, 64));
  sub->add_option("--arrivals-per-s", a->arrivals_per_s, "participants arriving per second (40)");
  sub->add_option("--layout", a->layout, "layout (diverse_counter_circuit_6x5)");
  sub->add_option("--agent", a->agents, "partner agents, one round each (default: bundled GOAT and MEP seed 1)");
  runner = [a] { return RunBenchStudy(*a); };
}

}  // namespace goat::cli
