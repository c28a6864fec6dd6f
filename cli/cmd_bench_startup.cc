// goat bench startup: how long whole `goat` processes take from spawn to exit, and their peak
// memory, for commands that do not draw, one that draws, and /bin/true as the floor. Each
// command runs --runs times (posix_spawn, wait4's rusage for the peak RSS); min, median and max.
#include <fcntl.h>
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "game/check.h"

extern char** environ;

namespace goat::cli {

namespace {

namespace fs = std::filesystem;

struct StartupArgs {
  int runs = 10;
};

struct Sample {
  double ms = 0;
  double rss_mib = 0;
};

// One run of argv with stdin from /dev/null and stdout/stderr to it; the exit status must be 0.
Sample RunOnce(const std::vector<std::string>& argv) {
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
  pid_t pid = 0;
  const auto t0 = std::chrono::steady_clock::now();
  const int rc = posix_spawn(&pid, args[0], &fa, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  if (rc != 0) throw InputError("cannot start " + argv[0]);
  int status = 0;
  rusage ru{};
  if (wait4(pid, &status, 0, &ru) < 0) throw InputError("wait4 failed for " + argv[0]);
  const auto t1 = std::chrono::steady_clock::now();
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    std::string cmd;
    for (const std::string& a : argv) cmd += (cmd.empty() ? "" : " ") + a;
    throw InputError("`" + cmd + "` failed (status " + std::to_string(status) + ")");
  }
  return {std::chrono::duration<double, std::milli>(t1 - t0).count(), static_cast<double>(ru.ru_maxrss) / 1024.0};
}

nlohmann::json Summary(const std::vector<std::string>& argv, int runs) {
  std::vector<double> ms, rss;
  RunOnce(argv);  // warm the page cache
  for (int i = 0; i < runs; ++i) {
    const Sample s = RunOnce(argv);
    ms.push_back(s.ms);
    rss.push_back(s.rss_mib);
  }
  std::sort(ms.begin(), ms.end());
  std::sort(rss.begin(), rss.end());
  auto median = [](const std::vector<double>& v) {
    const size_t n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  };
  std::string cmd;
  for (size_t i = 0; i < argv.size(); ++i) cmd += (i ? " " : "") + (i == 0 ? fs::path(argv[0]).filename().string() : argv[i]);
  return {{"command", cmd},
          {"wall_ms", {{"min", ms.front()}, {"median", median(ms)}, {"max", ms.back()}}},
          {"peak_rss_mib", {{"min", rss.front()}, {"median", median(rss)}, {"max", rss.back()}}}};
}

int RunBenchStartup(const StartupArgs& a) {
  if (a.runs < 1 || a.runs > 1000) throw InputError("--runs must be 1..1000");
  std::error_code ec;
  const std::string self = fs::read_symlink("/proc/self/exe", ec).string();
  if (ec) throw InputError("cannot find the goat binary (/proc/self/exe)");
  const fs::path tmp = fs::temp_directory_path() / ("goat-bench-startup-" + std::to_string(getpid()));
  fs::create_directories(tmp);
  // A tiny run directory for the drawing command.
  {
    FILE* f = std::fopen((tmp / "metrics.jsonl").c_str(), "w");
    if (!f) throw InputError("cannot write " + (tmp / "metrics.jsonl").string());
    for (int i = 1; i <= 5; ++i)
      std::fprintf(f, "{\"iteration\":%d,\"env_steps\":%d,\"sparse_return\":%d,\"entropy\":1.7}\n", i, 1600 * i, 4 * i);
    std::fclose(f);
  }
  const std::vector<std::vector<std::string>> cmds = {
      {"/bin/true"},
      {self, "--help"},
      {self, "layouts"},
      {self, "agents", "list"},
      {self, "simulate", "--layout", "cramped_room", "--horizon", "1"},
      {self, "plot", tmp.string(), "--out", (tmp / "curves.png").string()},
  };
  nlohmann::json out = nlohmann::json::array();
  for (const auto& c : cmds) out.push_back(Summary(c, a.runs));
  fs::remove_all(tmp, ec);
  nlohmann::json j = {{"runs", a.runs}, {"commands", out},
                      {"note", "goat plot draws: it loads the OpenCV plug-in; the others must not"}};
  std::printf("%s\n", j.dump().c_str());
  return 0;
}

}  // namespace

void RegisterBenchStartup(CLI::App& bench, std::function<int()>& runner) {
  auto args = std::make_shared<StartupArgs>();
  CLI::App* s = bench.add_subcommand("startup", "Whole-process start-up time and peak memory of goat commands");
  s->footer(
      "Keys: runs, commands [{command, wall_ms {min, median, max}, peak_rss_mib {min, median, max}}] for /bin/true "
      "(the floor), goat --help, goat layouts, goat agents list, a one-step goat simulate and goat plot (the one that "
      "draws). Every command reads /dev/null as stdin. peak_rss_mib is wait4's high-water mark, which "
      "includes the spawning process's pages before exec: the /bin/true row shows that floor (about 5 MiB).");
  s->add_option("--runs", args->runs, "runs per command (after one warm-up)")->capture_default_str();
  runner = [args, s] { return s->parsed() ? RunBenchStartup(*args) : -1; };
}

}  // namespace goat::cli
