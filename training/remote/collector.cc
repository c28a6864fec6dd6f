#include "training/remote/collector.h"

#include <algorithm>
#include <chrono>
#include <nlohmann/json.hpp>
#include <random>
#include <thread>

#include "agents/nn/gemm.h"
#include "agents/nn/safetensors.h"
#include "dds/entities.h"
#include "game/check.h"
#include "training/latent.h"
#include "training/remote/weights.h"

namespace goat::training::remote {

using nlohmann::json;

namespace {

using Clock = std::chrono::steady_clock;

// 16 random hex digits: this trainer's run id on the domain.
std::string RunId() {
  std::random_device rd;
  char buf[17];
  std::snprintf(buf, sizeof buf, "%08x%08x", rd(), rd());
  return buf;
}

}  // namespace

DdsCollector::DdsCollector(dds::Domain& domain, DdsCollectorOptions options)
    : client_(domain, "train-" + RunId()), options_(std::move(options)) {
  if (options_.workers < 1) throw InputError("--workers dds:N: N must be at least 1");
}

goat_dds_PartnerSpec DdsCollector::Describe(PartnerPolicy* p) {
  auto it = partners_.find(p);
  if (it != partners_.end()) return it->second;
  goat_dds_PartnerSpec spec{};
  dds::Copy(spec.name, p->name());
  const auto key = [&] { return client_.run() + "/partner/" + std::to_string(partner_keys_++); };
  if (auto* net = dynamic_cast<NetworkPartner*>(p)) {
    const std::string k = key();
    dds::Copy(spec.kind, "network");
    dds::Copy(spec.spec, k);
    spec.version = 1;
    client_.Publish(k, spec.version, agents::CheckpointConfigJson(net->actor().config()),
                    nn::SerializeSafetensors(Prefixed(net->actor().module(), "actor."), {}));
  } else if (auto* lat = dynamic_cast<LatentPartner*>(p); lat || dynamic_cast<FixedLatentPartner*>(p)) {
    // The VAE decoder, rebuilt on the worker from its architecture (per-seat z in the orders, or
    // the fixed z of a decoded partner in the config).
    auto* fixed = dynamic_cast<FixedLatentPartner*>(p);
    auto* dec = dynamic_cast<LatentActorDecoder*>((lat ? lat->decoder() : fixed->decoder()).get());
    if (!dec || !dec->architecture())
      throw InputError("partner " + p->name() + ": its decoder's architecture is unknown, so no worker can rebuild it");
    agents::CheckpointConfig c = *dec->architecture();
    if (fixed) c.z = fixed->z();
    const std::string k = key();
    dds::Copy(spec.kind, fixed ? "latent_fixed" : "latent");
    dds::Copy(spec.spec, k);
    spec.version = 1;
    client_.Publish(k, spec.version, agents::CheckpointConfigJson(c),
                    nn::SerializeSafetensors(Prefixed(dec->net(), "actor."), {}));
  } else if (dynamic_cast<ScriptedPartner*>(p)) {
    dds::Copy(spec.kind, "scripted");
    dds::Copy(spec.spec, p->name());
  } else {
    throw InputError("partner " + p->name() + " cannot run on a DDS worker (network, scripted and VAE partners can)");
  }
  partners_[p] = spec;
  return spec;
}

void DdsCollector::WaitForWorkers() {
  const auto start = Clock::now();
  auto last_log = start;
  for (;;) {
    const size_t up = client_.Workers(options_.dead_ms).size();
    const double waited = std::chrono::duration<double>(Clock::now() - start).count();
    if (up >= static_cast<size_t>(options_.workers) || (up > 0 && waited >= options_.wait_s)) {
      if (options_.log)
        options_.log("rollout workers: " + std::to_string(up) + " up (asked for " + std::to_string(options_.workers) +
                     ")\n");
      return;
    }
    if (waited >= options_.wait_s)
      throw InputError("no rollout worker answered on DDS within " + std::to_string(options_.wait_s) +
                       " s (start `goat worker --rollouts` on the same domain)");
    if (options_.log && std::chrono::duration<double>(Clock::now() - last_log).count() >= 10) {
      options_.log("waiting for rollout workers: " + std::to_string(up) + " of " + std::to_string(options_.workers) +
                   " up\n");
      last_log = Clock::now();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
}

std::vector<ShardOutput> DdsCollector::Collect(const CollectJob& job) {
  if (!job.layout || (job.actor != nullptr) != (job.critic != nullptr))
    throw InputError("rollout job: no layout, or an actor without a critic");
  const int K = static_cast<int>(job.orders.size());
  const uint64_t number = ++jobs_;
  // The learner's weights of this version (once per version).
  const std::string learner_key = client_.run() + "/learner";
  if (job.actor && (!published_ || *published_ != job.policy_version)) {
    std::map<std::string, nn::Tensor> tensors = Prefixed(job.actor->module(), "actor.");
    for (auto& [name, t] : Prefixed(*job.critic, "critic.")) tensors[name] = t;
    client_.Publish(learner_key, job.policy_version,
                    json{{"actor", agents::CheckpointConfigJson(job.actor->config())},
                         {"critic", NetConfigJson(job.critic->config())}}
                        .dump(),
                    nn::SerializeSafetensors(tensors, {}));
    published_ = job.policy_version;
  }
  std::vector<goat_dds_PartnerSpec> partners;
  for (size_t k = 0; k < job.partners.size(); ++k) partners.push_back(Describe(job.partners[k]));
  std::vector<OrderAddress> orders(K);
  for (int k = 0; k < K; ++k) {
    orders[k].job = number;
    orders[k].shard = k;
    orders[k].policy = job.actor ? learner_key : "";  // none: no learner seat
    orders[k].policy_version = job.policy_version;
  }
  if (!waited_) {
    WaitForWorkers();
    waited_ = true;
  }

  client_.set_job(number, &job);
  // Results of this job that come after it are dropped (no job 0 is ever sent).
  struct Forget {
    RolloutClient& client;
    ~Forget() { client.set_job(0, nullptr); }
  } forget{client_};
  std::vector<ShardOutput> outputs(K);
  std::vector<bool> done(K, false);
  std::vector<std::string> assigned(K);
  std::vector<int> failures(K, 0);
  std::vector<Clock::time_point> sent(K);
  std::deque<int> queue;
  // Back to the queue, counted: a silent or failed worker, or an order past its deadline.
  auto reissue = [&](int k, const std::string& why) {
    if (options_.log)
      options_.log("rollout " + why + ": shard " + std::to_string(k) + " of job " + std::to_string(number) +
                   " (policy version " + std::to_string(job.policy_version) + ") re-issued\n");
    assigned[k].clear();
    ++orders[k].attempt;
    ++stats_.reissued;
    queue.push_front(k);
  };
  for (int k = 0; k < K; ++k) queue.push_back(k);
  int remaining = K;
  auto no_worker_since = Clock::now();
  bool no_worker = false;
  while (remaining > 0) {
    const auto live = client_.Workers(options_.dead_ms);
    // Orders of workers that went silent, or that are past their deadline (a worker that beats
    // but does not answer), go back to the queue (front: they are the oldest).
    for (int k = K - 1; k >= 0; --k) {
      if (done[k] || assigned[k].empty()) continue;
      if (!live.count(assigned[k]))
        reissue(k, "worker " + assigned[k] + " is gone");
      else if (std::chrono::duration<double>(Clock::now() - sent[k]).count() > options_.order_timeout_s)
        reissue(k, "worker " + assigned[k] + " did not answer within " + std::to_string(options_.order_timeout_s) + " s");
    }
    for (const auto& [name, info] : live)
      if (info.gemm != nn::GemmKernel() && warned_gemm_.insert(name).second && options_.log)
        options_.log("warning: rollout worker " + name + " multiplies with the " + info.gemm + " kernel, this process with " +
                     nn::GemmKernel() + ": its shards may differ from a local run in the last bits\n");
    if (live.empty()) {
      if (!no_worker) no_worker_since = Clock::now();
      no_worker = true;
      if (std::chrono::duration<double>(Clock::now() - no_worker_since).count() >= options_.wait_s)
        throw InputError("no rollout worker up for " + std::to_string(options_.wait_s) + " s");
    } else {
      no_worker = false;
    }
    // Give each live worker up to per_worker orders, the least loaded first.
    std::map<std::string, int> load;
    for (const auto& [name, info] : live) load[name] = 0;
    for (int k = 0; k < K; ++k)
      if (!done[k] && !assigned[k].empty() && load.count(assigned[k])) ++load[assigned[k]];
    while (!queue.empty()) {
      auto best = std::min_element(load.begin(), load.end(), [](const auto& a, const auto& b) { return a.second < b.second; });
      if (best == load.end() || best->second >= options_.per_worker) break;
      const int k = queue.front();
      queue.pop_front();
      orders[k].worker = best->first;
      assigned[k] = best->first;
      sent[k] = Clock::now();
      client_.Send(orders[k], job, partners);
      ++stats_.orders;
      ++best->second;
    }
    for (Received& r : client_.Take(100000)) {
      if (r.shard < 0 || r.shard >= K || done[r.shard]) continue;
      // A failed or unusable result: another attempt (elsewhere if another worker is up), and the
      // run stops with the error after the third failure of one shard.
      const std::string& error = r.error;
      if (!error.empty()) {
        if (++failures[r.shard] >= 3)
          throw InputError("rollout shard " + std::to_string(r.shard) + " failed 3 times; last: " + error);
        if (assigned[r.shard] == r.worker || assigned[r.shard].empty()) {
          std::erase(queue, r.shard);
          reissue(r.shard, "result of worker " + r.worker + " unusable (" + error + ")");
        }
        continue;
      }
      outputs[r.shard] = std::move(r.output);
      done[r.shard] = true;
      --remaining;
      ++stats_.results;
      stats_.wire_mb += static_cast<double>(r.wire_bytes) / 1e6;
      ++stats_.shards_by_worker[r.worker];
      // A result from a worker other than the assignee (an earlier attempt) frees the assignee too.
      assigned[r.shard].clear();
    }
  }
  return outputs;
}

}  // namespace goat::training::remote
