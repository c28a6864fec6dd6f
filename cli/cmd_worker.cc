// goat worker: joins a Cyclone DDS domain, advertises the agents it runs, and serves the
// server's agent requests for them until SIGINT/SIGTERM.
#include <csignal>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <thread>

#include "cli/commands.h"
#include "game/check.h"
#include "server/core/limits.h"
#include "server/dds/dds.h"

namespace goat::cli {

namespace {

std::atomic<dds::AgentWorker*> g_worker{nullptr};
void OnSignal(int) {
  if (auto* w = g_worker.load()) w->Stop();
}

std::string ReadConfig(const std::string& path) {
  if (path.empty()) return "";
  std::ifstream in(path);
  if (!in) throw InputError("cannot read the DDS configuration " + path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace

std::string ReadDdsConfig(const std::string& path) { return ReadConfig(path); }

Runner RegisterWorker(CLI::App& app) {
  struct Args {
    int domain = 0;
    std::string name;
    std::vector<std::string> agents;
    std::string config;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "worker", "Serve agents to goat servers over Cyclone DDS (a server agent `dds:NAME` is answered by a worker "
                "running NAME); stops on SIGINT/SIGTERM");
  sub->add_option("--domain", a->domain, "DDS domain id (0..230; the server's dds_domain)")->check(CLI::Range(0, 230));
  sub->add_option("--agent", a->agents, "an agent to serve (registry name, repeatable), e.g. greedy or goat:LAYOUT:seed1")
      ->required();
  sub->add_option("--name", a->name, "this worker's name in heartbeats (default: worker-<random>)");
  sub->add_option("--dds-config", a->config,
                  "Cyclone DDS XML (default: loopback only, no multicast; for other machines list their peers)");
  return [a] {
    dds::Domain domain(a->domain, ReadConfig(a->config));
    const std::string name = a->name.empty() ? "worker-" + server::RandomHex128().substr(0, 8) : a->name;
    dds::AgentWorker worker(domain, name, a->agents);
    g_worker = &worker;
    std::signal(SIGINT, OnSignal);
    std::signal(SIGTERM, OnSignal);
    std::fprintf(stderr, "goat worker %s: domain %d, serving", name.c_str(), a->domain);
    for (const auto& x : a->agents) std::fprintf(stderr, " %s", x.c_str());
    std::fprintf(stderr, "; Ctrl-C stops\n");
    worker.Run();
    g_worker = nullptr;
    const auto s = worker.stats();
    std::fprintf(stderr, "goat worker %s: stopped (%llu requests served, %llu malformed ignored)\n", name.c_str(),
                 static_cast<unsigned long long>(s.served), static_cast<unsigned long long>(s.malformed));
    return 0;
  };
}

}  // namespace goat::cli
