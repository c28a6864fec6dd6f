// `goat train … --workers dds[:N]`: the options every training command takes for rollouts on DDS
// workers, and the domain and collector they start.
#pragma once

#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "dds/domain.h"
#include "training/remote/collector.h"
#include "training/config.h"

namespace CLI {
class App;
}

namespace goat::cli {

struct WorkerArgs {
  std::string workers;  // "", "dds" or "dds:N"
  int dds_domain = 0;
  std::string dds_config;
  int rollout_shards = -1;  // -1: the preset's (with --workers and none: N, or the next divisor of envs)
  int workers_wait = 60;
};

void AddWorkerOptions(CLI::App* c, WorkerArgs& a);
// "dds" → 1, "dds:N" → N; "" → 0; else InputError.
int ParseWorkers(const std::string& w);
// The shard count of a new run: --rollout-shards, else with N workers N (or the next divisor of envs).
void ChooseShards(training::TrainConfig& cfg, const WorkerArgs& a);
// The sharding of an existing run against the flags (InputError when they disagree).
void CheckShards(const training::TrainConfig& cfg, const WorkerArgs& a, const std::string& dir);

struct Workers {
  std::unique_ptr<dds::Domain> domain;
  std::unique_ptr<training::remote::DdsCollector> collector;  // null without --workers
  nlohmann::json Stats() const;             // null without --workers
};
Workers StartWorkers(const WorkerArgs& a, const std::function<void(const std::string&)>& log);

}  // namespace goat::cli
