// Rollout collection over Cyclone DDS (issue 18), the transport: versioned policy weights, work
// orders (one shard of a rollout, addressed to one worker) and their results, on the topics of
// dds/domain.h, written and read through training/remote/wire.h.
//
// - RolloutClient (trainer side): publishes weights and orders, receives results on its own
//   thread (each checked against its order there and turned into the trainer's shard output),
//   knows the rollout workers from their heartbeats.
// - RolloutServer (worker side): keeps the newest weights per key, runs each order addressed to
//   it once the weights of its version are there (an order whose version is superseded is
//   dropped), publishes the result; runs beside an AgentWorker on its own thread.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "dds/domain.h"
#include "training/remote/wire.h"

namespace goat::training::remote {

struct RolloutWorkerInfo {
  int threads = 0;
  uint64_t orders_done = 0;
  std::string gemm;  // its matrix-product kernel
};

// A result as the trainer receives it: its shard's output, or the error (the worker's, or why the
// result did not fit its order).
struct Received {
  int shard = 0, attempt = 0;
  std::string worker, error;
  ShardOutput output;
  size_t wire_bytes = 0;  // its packed observation bytes
};

class RolloutClient {
 public:
  RolloutClient(dds::Domain& domain, std::string run);
  ~RolloutClient();
  RolloutClient(const RolloutClient&) = delete;
  RolloutClient& operator=(const RolloutClient&) = delete;
  const std::string& run() const { return run_; }
  void Publish(const std::string& key, uint64_t version, const std::string& config_json, const std::string& safetensors);
  // The order of job.orders[address.shard] (address.run is this client's).
  void Send(OrderAddress address, const CollectJob& job, const std::vector<goat_dds_PartnerSpec>& partners);
  // From now on only results of collection `number` are kept, each checked against `job`'s orders
  // (null: none expected; every result is then malformed); others are dropped on receipt
  // (stragglers, forgeries). `job` must outlive the next set_job. At most 1024 wait.
  void set_job(uint64_t number, const CollectJob* job);
  // The results that came, waiting up to timeout_us for the first. A result that does not fit its
  // order comes with `error` set ("malformed result …") and counts in malformed().
  std::vector<Received> Take(int64_t timeout_us);
  // Workers that execute rollouts, heard from within `within_ms`.
  std::map<std::string, RolloutWorkerInfo> Workers(int within_ms = 3000) const;
  uint64_t malformed() const { return malformed_.load(); }

 private:
  void Loop();
  std::string run_;
  int32_t weights_writer_ = 0, order_writer_ = 0, result_reader_ = 0, heartbeat_reader_ = 0, waitset_ = 0;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Received> results_;
  std::mutex job_mu_;  // the job the receiving thread checks against
  uint64_t job_number_ = 0;
  const CollectJob* job_ = nullptr;
  std::map<std::string, std::pair<int64_t, RolloutWorkerInfo>> workers_;  // at most 1024
  std::atomic<bool> stop_{false};
  std::atomic<uint64_t> malformed_{0};
  std::thread thread_;
};

// A worker's copy of one weights key (the newest version it got).
struct Weights {
  uint64_t version = 0;
  std::string config_json;
  std::string safetensors;  // bytes
};
// What a worker runs for an order: weights(key, version) gives the weights of that version (null
// if the worker has not got them). Throws to report an error in the result.
using WeightsLookup = std::function<const Weights*(const std::string& key, uint64_t version)>;
struct WorkDone {
  ShardOutput output;
  int width = 0, height = 0;  // the layout's
};
using RolloutHandler = std::function<WorkDone(const WorkOrder& order, const WeightsLookup& weights)>;

class RolloutServer {
 public:
  RolloutServer(dds::Domain& domain, std::string worker, RolloutHandler handler);
  ~RolloutServer();  // stops and joins
  RolloutServer(const RolloutServer&) = delete;
  RolloutServer& operator=(const RolloutServer&) = delete;
  uint64_t orders_done() const { return done_.load(); }
  uint64_t malformed() const { return malformed_.load(); }

 private:
  void Loop();
  dds::Domain& domain_;
  std::string worker_;
  RolloutHandler handler_;
  int32_t weights_reader_ = 0, order_reader_ = 0, result_writer_ = 0;
  std::map<std::string, Weights> weights_;  // the newest per key
  std::vector<WorkOrder> pending_;
  std::atomic<bool> stop_{false};
  std::atomic<uint64_t> done_{0}, malformed_{0};
  std::thread thread_;
};

}  // namespace goat::training::remote
