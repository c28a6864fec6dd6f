// Rollout collection over Cyclone DDS (issue 18), the transport half: versioned policy weights,
// work orders (one shard of a rollout, addressed to one worker) and their results (trajectories in
// the trainer's buffer layout), as plain C++ messages mirroring goat_dds.idl. This library knows
// nothing of the trainer: the CLI converts between these messages and training's shards, and gives
// the worker the function that runs an order (the engine and the network core).
//
// - RolloutClient (trainer side): publishes weights and orders, collects results on its own
//   thread, knows the rollout workers from their heartbeats.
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
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "agents/nn/tensor.h"
#include "server/dds/dds.h"

namespace goat::dds {

struct WeightsMsg {
  std::string key;
  uint64_t version = 0;
  std::string config_json;
  std::string safetensors;  // bytes
};

struct PartnerSpecMsg {
  std::string name, kind, spec;  // kind: "scripted" (spec = agent spec), "network", "latent", "latent_fixed" (spec = weights key)
  uint64_t version = 0;
};

struct OrderMsg {
  std::string run;
  int shard = 0;
  uint64_t job = 0;
  int attempt = 0;
  std::string worker;
  std::string layout;
  bool old_dynamics = false;
  int steps = 0, env_count = 0, env_begin = 0;
  uint64_t seed = 0;
  std::string policy;
  uint64_t policy_version = 0;
  std::vector<PartnerSpecMsg> partners;
  std::vector<int> seats;  // [env_count, 2]
  int z_dim = 0;
  std::vector<float> z;             // [env_count, 2, z_dim] or empty
  std::vector<std::string> starts;  // per environment, or empty
  double shaping_factor = 1, placement_bonus = 0;
  std::vector<float> id_planes;
  int chunk_length = 10;
  bool recurrent = true, record_actions = false;
};

struct OutcomeMsg {
  int seat0 = 0, seat1 = 0;
  double sparse = 0, shaped0 = 0, shaped1 = 0;
  int deliveries = 0;
  int delivered0 = 0, delivered1 = 0, potted0 = 0, potted1 = 0;
};

struct ResultMsg {
  std::string run;
  int shard = 0;
  uint64_t job = 0;
  int attempt = 0;
  std::string worker;
  std::string error;
  int steps = 0, columns = 0, chunk_length = 0, width = 0, height = 0, channels = 0, critic_channels = 0;
  std::vector<int> env, seat, partner;
  // Sent: the planes, [T·N, W, H, channels] and [T·N, W, H, critic_channels]. Received: packed
  // (UnpackObservations, once the header has been checked against the order).
  nn::Tensor obs, critic_obs;
  int obs_encoding = 0, critic_obs_encoding = 0;
  std::string obs_packed, critic_packed;
  std::vector<int> actions;
  std::vector<float> log_probs, values, rewards, next_mask, start_mask;
  int hidden_actor = 0, hidden_critic = 0;
  std::vector<float> h_actor, h_critic;
  std::vector<OutcomeMsg> outcomes;
  std::vector<uint8_t> joint_actions;
  double inference_s = 0, compute_s = 0;
  int64_t env_steps = 0;
  size_t wire_bytes = 0;  // the sample's packed observation bytes (set on receipt)
};

struct RolloutWorkerInfo {
  int threads = 0;
  uint64_t orders_done = 0;
  std::string gemm;  // its matrix-product kernel
};

// The planes of a received result into obs and critic_obs (sized here from the header); false
// when the packed bytes do not fit it.
bool UnpackObservations(const ResultMsg& r, nn::Tensor& obs, nn::Tensor& critic_obs);

class RolloutClient {
 public:
  RolloutClient(Domain& domain, std::string run);
  ~RolloutClient();
  RolloutClient(const RolloutClient&) = delete;
  RolloutClient& operator=(const RolloutClient&) = delete;
  const std::string& run() const { return run_; }
  void Publish(const WeightsMsg& w);
  void Send(const OrderMsg& o);
  // Results of other jobs are dropped on receipt (stragglers, forgeries); at most 1024 wait.
  void set_job(uint64_t job);
  // The results that came (of this run and job), waiting up to timeout_us for the first. A result
  // whose header does not fit its arrays comes with `error` set ("malformed result").
  std::vector<ResultMsg> Take(int64_t timeout_us);
  // Workers that execute rollouts, heard from within `within_ms`.
  std::map<std::string, RolloutWorkerInfo> Workers(int within_ms = 3000) const;
  uint64_t malformed() const { return malformed_.load(); }

 private:
  void Loop();
  Domain& domain_;
  std::string run_;
  int32_t weights_writer_ = 0, order_writer_ = 0, result_reader_ = 0, heartbeat_reader_ = 0, waitset_ = 0;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<ResultMsg> results_;
  std::atomic<uint64_t> job_{0};
  std::map<std::string, std::pair<int64_t, RolloutWorkerInfo>> workers_;  // at most 1024
  std::atomic<bool> stop_{false};
  std::atomic<uint64_t> malformed_{0};
  std::thread thread_;
};

// What a worker runs for an order: weights(key, version) gives the weights of that version (null
// if the worker has not got them). Throws to report an error in the result.
using WeightsLookup = std::function<const WeightsMsg*(const std::string& key, uint64_t version)>;
using RolloutHandler = std::function<ResultMsg(const OrderMsg& order, const WeightsLookup& weights)>;

class RolloutServer {
 public:
  RolloutServer(Domain& domain, std::string worker, RolloutHandler handler);
  ~RolloutServer();  // stops and joins
  RolloutServer(const RolloutServer&) = delete;
  RolloutServer& operator=(const RolloutServer&) = delete;
  uint64_t orders_done() const { return done_.load(); }
  uint64_t malformed() const { return malformed_.load(); }

 private:
  void Loop();
  Domain& domain_;
  std::string worker_;
  RolloutHandler handler_;
  int32_t weights_reader_ = 0, order_reader_ = 0, result_writer_ = 0;
  std::map<std::string, WeightsMsg> weights_;  // the newest per key
  std::vector<OrderMsg> pending_;
  std::atomic<bool> stop_{false};
  std::atomic<uint64_t> done_{0}, malformed_{0};
  std::thread thread_;
};

}  // namespace goat::dds
