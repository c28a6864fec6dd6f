#include "cli/train_workers.h"

#include <CLI/CLI.hpp>
#include <algorithm>

#include "cli/commands.h"
#include "game/check.h"

namespace goat::cli {

void AddWorkerOptions(CLI::App* c, WorkerArgs& a) {
  c->add_option("--workers", a.workers,
                "collect rollouts on Cyclone DDS workers (`goat worker --rollouts`): dds, or dds:N to wait for N");
  c->add_option("--dds-domain", a.dds_domain, "DDS domain id of the workers")->capture_default_str()->check(CLI::Range(0, 230));
  c->add_option("--dds-config", a.dds_config, "Cyclone DDS XML (default: loopback only, no multicast)");
  c->add_option("--workers-wait", a.workers_wait, "seconds to wait for workers (and with none up, before failing)")
      ->capture_default_str()->check(CLI::Range(1, 86400));
  c->add_option("--rollout-shards", a.rollout_shards,
                "a new run's rollout shards K (each its own random stream; the same K gives the same numbers in-process "
                "or on workers; default: the preset's, or the worker count)")
      ->check(CLI::Range(0, 100000));
}

int ParseWorkers(const std::string& w) {
  if (w.empty()) return 0;
  if (w == "dds") return 1;
  if (w.rfind("dds:", 0) == 0) {
    const std::string n = w.substr(4);
    if (!n.empty() && n.size() <= 4 && std::all_of(n.begin(), n.end(), ::isdigit) && std::stoi(n) >= 1)
      return std::stoi(n);
  }
  throw InputError("--workers " + w + ": expected dds or dds:N (N ≥ 1 workers)");
}

void ChooseShards(training::TrainConfig& cfg, const WorkerArgs& a) {
  const int workers = ParseWorkers(a.workers);
  if (workers > 0 && cfg.matmul != "fp32")
    throw InputError("--workers: rollouts on workers are fp32; this run would train with matmul \"" + cfg.matmul + "\"");
  if (a.rollout_shards >= 0) cfg.rollout_shards = a.rollout_shards;
  if (workers > 0 && cfg.rollout_shards == 0) {
    int k = std::min(workers, cfg.envs);
    while (cfg.envs % k != 0) ++k;  // ends at envs at the latest
    cfg.rollout_shards = k;
  }
  training::ValidateShards(cfg);
}

void CheckShards(const training::TrainConfig& cfg, const WorkerArgs& a, const std::string& dir) {
  if (a.rollout_shards >= 0 && a.rollout_shards != cfg.rollout_shards)
    throw InputError("--rollout-shards " + std::to_string(a.rollout_shards) + ": the run in " + dir + " rolls out in " +
                     std::to_string(cfg.rollout_shards) + " shards (part of its config; start a new run to change it)");
  if (ParseWorkers(a.workers) > 0 && cfg.rollout_shards == 0)
    throw InputError("--workers: the run in " + dir +
                     " rolls out unsharded; start a new run (its shards are then part of its config)");
  if (ParseWorkers(a.workers) > 0 && cfg.matmul != "fp32")
    throw InputError("--workers: rollouts on workers are fp32; the run trains with matmul \"" + cfg.matmul + "\"");
}

Workers StartWorkers(const WorkerArgs& a, const std::function<void(const std::string&)>& log) {
  Workers w;
  const int n = ParseWorkers(a.workers);
  if (n == 0) return w;
  w.domain = std::make_unique<dds::Domain>(a.dds_domain, ReadDdsConfig(a.dds_config));
  training::remote::DdsCollectorOptions co;
  co.workers = n;
  co.wait_s = a.workers_wait;
  co.log = log;
  w.collector = std::make_unique<training::remote::DdsCollector>(*w.domain, co);
  return w;
}

nlohmann::json Workers::Stats() const {
  if (!collector) return nullptr;
  const training::remote::DdsCollectorStats& cs = collector->stats();
  nlohmann::json by = nlohmann::json::object();
  for (const auto& [name, n] : cs.shards_by_worker) by[name] = n;
  return {{"orders", cs.orders},      {"reissued", cs.reissued},  {"results", cs.results},
          {"received_mb", cs.wire_mb}, {"shards_by_worker", by}};
}

}  // namespace goat::cli
