// goat bench dds: the round trip of one remote agent request on loopback (the server's
// AgentClient → a goat worker → the reply), p50/p99 over many requests, with a worker in a
// separate process. Rollout work orders over DDS are not built yet; the JSON says so.
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <thread>

#include "cli/commands.h"
#include "game/overcooked.h"
#include "game/state_json.h"
#include "server/dds/dds.h"

namespace goat::cli {

namespace {

struct DdsBenchArgs {
  int requests = 2000;
  int domain = 0;  // 0: one derived from the process id
  std::string agent = "greedy";
  std::string layout = "cramped_room";
};

int RunBenchDds(const DdsBenchArgs& a) {
  const int domain = a.domain > 0 ? a.domain : static_cast<int>(1 + getpid() % 200);
  std::fflush(nullptr);
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error("fork failed");
  if (pid == 0) {
    dds::Domain d(domain);
    dds::AgentWorker w(d, "bench-worker", {a.agent});
    static dds::AgentWorker* self = &w;
    std::signal(SIGTERM, [](int) { self->Stop(); });
    w.Run();
    _exit(0);
  }
  dds::Domain d(domain);
  dds::AgentClient client(d);
  const auto wait_until = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (!client.Served(a.agent) && std::chrono::steady_clock::now() < wait_until)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const bool up = client.Served(a.agent);
  const overcooked::Layout L = overcooked::Layout::Load(a.layout);
  const std::string state = overcooked::StateToJson(L, L.start_state());
  std::vector<double> rtt;
  int lost = 0;
  for (int i = 0; up && i < a.requests + 100; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    client.Request("gbench", 1, static_cast<uint64_t>(i), a.agent, a.layout, L.old_dynamics(), state, dds::NowUs() + 100000);
    const std::optional<dds::Reply> r = client.Wait("gbench", 1, static_cast<uint64_t>(i), 200000);
    if (!r) {
      ++lost;
      continue;
    }
    if (i >= 100) rtt.push_back(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count());
  }
  kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
  std::sort(rtt.begin(), rtt.end());
  auto q = [&](double f) { return rtt.empty() ? 0.0 : rtt[static_cast<size_t>(f * (rtt.size() - 1))]; };
  nlohmann::json out = {
      {"bench", "dds"},
      {"agent", a.agent},
      {"layout", a.layout},
      {"domain", domain},
      {"worker_up", up},
      {"requests", rtt.size()},
      {"lost", lost},
      {"agent_round_trip_us", {{"p50", q(0.5)}, {"p99", q(0.99)}, {"max", rtt.empty() ? 0.0 : rtt.back()}}},
      {"goal_p99_us", 1000},
      {"threads", 1},
      {"rollout_env_steps_per_s", nullptr},
      {"note", "one request in flight at a time, worker in another process; rollout work orders "
               "over DDS are not built yet"}};
  std::printf("%s\n", out.dump(2).c_str());
  return up ? 0 : 1;
}

}  // namespace

void RegisterBenchDds(CLI::App& bench, std::function<int()>& runner) {
  auto a = std::make_shared<DdsBenchArgs>();
  CLI::App* sub = bench.add_subcommand("dds", "Remote agent round trip over Cyclone DDS on loopback (JSON)");
  sub->add_option("--requests", a->requests, "requests timed (2000, after 100 warm-up)")->check(CLI::Range(1, 1000000));
  sub->add_option("--domain", a->domain, "DDS domain id (default: derived from the process id)")->check(CLI::Range(0, 230));
  sub->add_option("--agent", a->agent, "agent the worker runs (greedy)");
  sub->add_option("--layout", a->layout, "layout (cramped_room)");
  runner = [a] { return RunBenchDds(*a); };
}

}  // namespace goat::cli
