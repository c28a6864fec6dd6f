// goat worker: joins a Cyclone DDS domain, advertises the agents it runs, and serves the
// server's agent requests for them — and, with --rollouts, executes trainers' rollout work orders —
// until SIGINT/SIGTERM.
#include <chrono>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <thread>

#include "cli/commands.h"
#include "game/check.h"
#include "server/core/limits.h"
#include "dds/agents.h"
#include "training/remote/worker.h"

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
    bool rollouts = false;
    int threads = 1;
    bool verbose = false;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "worker", "Serve agents to goat servers over Cyclone DDS (a server agent `dds:NAME` is answered by a worker "
                "running NAME) and, with --rollouts, trainers' rollouts (`goat train … --workers dds`); stops on "
                "SIGINT/SIGTERM");
  sub->add_option("--domain", a->domain, "DDS domain id (0..230; the server's dds_domain)")->check(CLI::Range(0, 230));
  sub->add_option("--agent", a->agents, "an agent to serve (registry name, repeatable), e.g. greedy or goat:LAYOUT:seed1");
  sub->add_flag("--rollouts", a->rollouts, "also execute rollout work orders of trainers on this domain");
  sub->add_option("--threads", a->threads, "rollout threads")->capture_default_str()->check(CLI::Range(1, 256));
  sub->add_flag("--verbose", a->verbose, "a line on stderr as each rollout order starts and ends");
  sub->add_option("--name", a->name, "this worker's name in heartbeats (default: worker-<random>)");
  sub->add_option("--dds-config", a->config,
                  "Cyclone DDS XML (default: loopback only, no multicast; for other machines list their peers)");
  return [a] {
    if (a->agents.empty() && !a->rollouts) throw InputError("--agent or --rollouts: give the worker something to serve");
    dds::Domain domain(a->domain, ReadConfig(a->config));
    const std::string name = a->name.empty() ? "worker-" + server::RandomHex128().substr(0, 8) : a->name;
    dds::AgentWorker worker(domain, name, a->agents);
    std::unique_ptr<training::remote::RolloutServer> rollouts;
    if (a->rollouts) {
      training::remote::RolloutHandler handler = training::remote::MakeRolloutHandler(a->threads);
      if (a->verbose)
        handler = [handler](const training::remote::WorkOrder& w, const training::remote::WeightsLookup& weights) {
          const training::remote::OrderAddress& o = w.address;
          std::fprintf(stderr, "order %s shard %d job %llu (policy version %llu) attempt %d: start\n", o.run.c_str(), o.shard,
                       static_cast<unsigned long long>(o.job), static_cast<unsigned long long>(o.policy_version), o.attempt);
          const auto t0 = std::chrono::steady_clock::now();
          training::remote::WorkDone done = handler(w, weights);
          std::fprintf(stderr, "order %s shard %d job %llu (policy version %llu) attempt %d: done in %.3f s\n", o.run.c_str(), o.shard,
                       static_cast<unsigned long long>(o.job), static_cast<unsigned long long>(o.policy_version), o.attempt,
                       std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
          return done;
        };
      rollouts = std::make_unique<training::remote::RolloutServer>(domain, name, std::move(handler));
      training::remote::RolloutServer* r = rollouts.get();
      worker.set_rollouts(a->threads, [r] { return r->orders_done(); });
    }
    g_worker = &worker;
    std::signal(SIGINT, OnSignal);
    std::signal(SIGTERM, OnSignal);
    std::fprintf(stderr, "goat worker %s: domain %d, serving", name.c_str(), a->domain);
    for (const auto& x : a->agents) std::fprintf(stderr, " %s", x.c_str());
    if (a->rollouts) std::fprintf(stderr, "%s rollouts on %d thread%s", a->agents.empty() ? "" : ",", a->threads,
                                  a->threads == 1 ? "" : "s");
    std::fprintf(stderr, "; Ctrl-C stops\n");
    worker.Run();
    g_worker = nullptr;
    const auto s = worker.stats();
    const uint64_t orders = rollouts ? rollouts->orders_done() : 0;
    const uint64_t bad_orders = rollouts ? rollouts->malformed() : 0;
    rollouts.reset();
    std::fprintf(stderr,
                 "goat worker %s: stopped (%llu requests served, %llu malformed ignored; %llu rollout orders done, "
                 "%llu malformed ignored)\n",
                 name.c_str(), static_cast<unsigned long long>(s.served), static_cast<unsigned long long>(s.malformed),
                 static_cast<unsigned long long>(orders), static_cast<unsigned long long>(bad_orders));
    return 0;
  };
}

}  // namespace goat::cli
