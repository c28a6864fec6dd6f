// The trainer's remote rollouts (`goat train … --workers dds[:N]`): a RolloutCollector that
// spreads an iteration's shards over the rollout workers that are up, re-issuing the orders of
// workers that go silent, miss their deadline or send an unusable result.
//
// Weights are versioned: the learner's are published under "<run>/learner" with the iteration
// count as version before each iteration's orders; network partners once under
// "<run>/partner/<k>". A worker not heard from for `dead_ms` has its orders re-issued to another
// (the first result of a shard wins; every attempt gives the same numbers).
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>

#include "goat_dds.h"
#include "training/remote/transport.h"
#include "training/shards.h"

namespace goat::training::remote {

struct DdsCollectorOptions {
  int workers = 1;      // wait (up to wait_s) for this many workers before the first iteration
  int wait_s = 60;      // with no worker up for this long, Collect fails
  int dead_ms = 3000;   // a worker silent this long is gone: its orders are re-issued
  int per_worker = 2;   // orders outstanding per worker (the next one queued while one runs)
  int order_timeout_s = 1800;  // an order unanswered this long by a live worker is re-issued
  std::function<void(const std::string&)> log;
};

struct DdsCollectorStats {
  uint64_t orders = 0, reissued = 0, results = 0;
  double wire_mb = 0;  // observation bytes received
  std::map<std::string, uint64_t> shards_by_worker;
};

class DdsCollector : public RolloutCollector {
 public:
  DdsCollector(dds::Domain& domain, DdsCollectorOptions options);
  std::vector<ShardOutput> Collect(const CollectJob& job) override;
  const DdsCollectorStats& stats() const { return stats_; }
  const std::string& run() const { return client_.run(); }

 private:
  goat_dds_PartnerSpec Describe(PartnerPolicy* p);
  void WaitForWorkers();
  RolloutClient client_;
  DdsCollectorOptions options_;
  DdsCollectorStats stats_;
  bool waited_ = false;
  uint64_t jobs_ = 0;
  std::optional<uint64_t> published_;  // the learner version last published
  uint64_t partner_keys_ = 0;          // partners get fresh weights keys, never reused
  std::set<std::string> warned_gemm_;  // Collect calls: each one's orders and results carry its number
  std::map<const PartnerPolicy*, goat_dds_PartnerSpec> partners_;
};

}  // namespace goat::training::remote
