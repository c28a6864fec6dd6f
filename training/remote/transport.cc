#include "training/remote/transport.h"

#include <algorithm>
#include <chrono>

#include "dds/entities.h"
#include "game/check.h"

namespace goat::training::remote {

using dds::Check;
using dds::Copy;
using dds::Str;
using dds::TakeAll;

namespace {

// Transient-local for weights and orders: a worker that joins after they were sent gets them.
// Large samples may block a writer until acknowledged: up to 30 s.
dds_qos_t* Qos(int depth, bool transient_local) { return dds::Qos(depth, transient_local, DDS_SECS(30)); }

}  // namespace

// ---- trainer side ----

RolloutClient::RolloutClient(dds::Domain& domain, std::string run) : run_(std::move(run)) {
  if (run_.empty() || run_.size() > 64) throw InputError("rollout run id: 1 to 64 characters");
  dds_qos_t* w = Qos(1, true);
  weights_writer_ = dds_create_writer(domain.participant(), domain.weights_topic(), w, nullptr);
  Check(weights_writer_, "create weights writer");
  order_writer_ = dds_create_writer(domain.participant(), domain.order_topic(), w, nullptr);
  Check(order_writer_, "create order writer");
  dds_delete_qos(w);
  dds_qos_t* r = Qos(8, false);
  result_reader_ = dds_create_reader(domain.participant(), domain.result_topic(), r, nullptr);
  Check(result_reader_, "create result reader");
  heartbeat_reader_ = dds_create_reader(domain.participant(), domain.heartbeat_topic(), r, nullptr);
  Check(heartbeat_reader_, "create heartbeat reader");
  dds_delete_qos(r);
  waitset_ = dds_create_waitset(domain.participant());
  Check(waitset_, "create waitset");
  Check(dds_waitset_attach(waitset_, dds_create_readcondition(result_reader_, DDS_ANY_STATE), result_reader_), "attach");
  Check(dds_waitset_attach(waitset_, dds_create_readcondition(heartbeat_reader_, DDS_ANY_STATE), heartbeat_reader_),
        "attach");
  thread_ = std::thread([this] { Loop(); });
}

RolloutClient::~RolloutClient() {
  stop_ = true;
  dds_waitset_set_trigger(waitset_, true);
  thread_.join();
  dds_delete(waitset_);
  dds_delete(weights_writer_);
  dds_delete(order_writer_);
  dds_delete(result_reader_);
  dds_delete(heartbeat_reader_);
}

void RolloutClient::Publish(const std::string& key, uint64_t version, const std::string& config_json,
                            const std::string& safetensors) {
  goat_dds_PolicyWeights w{};
  Copy(w.key, key);
  w.version = version;
  w.config_json = const_cast<char*>(config_json.c_str());
  w.safetensors._maximum = w.safetensors._length = static_cast<uint32_t>(safetensors.size());
  w.safetensors._buffer = reinterpret_cast<uint8_t*>(const_cast<char*>(safetensors.data()));
  w.safetensors._release = false;
  Check(dds_write(weights_writer_, &w), "write weights");
}

void RolloutClient::Send(OrderAddress address, const CollectJob& job, const std::vector<goat_dds_PartnerSpec>& partners) {
  address.run = run_;
  WriteOrder(order_writer_, address, job, partners);
}

std::vector<Received> RolloutClient::Take(int64_t timeout_us) {
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait_for(lock, std::chrono::microseconds(timeout_us), [&] { return !results_.empty(); });
  std::vector<Received> out(std::make_move_iterator(results_.begin()), std::make_move_iterator(results_.end()));
  results_.clear();
  return out;
}

std::map<std::string, RolloutWorkerInfo> RolloutClient::Workers(int within_ms) const {
  std::lock_guard<std::mutex> lock(mu_);
  std::map<std::string, RolloutWorkerInfo> out;
  const int64_t now = dds::NowUs();
  for (const auto& [name, w] : workers_)
    if (now - w.first <= int64_t{within_ms} * 1000) out[name] = w.second;
  return out;
}

void RolloutClient::set_job(uint64_t number, const CollectJob* job) {
  {
    std::lock_guard<std::mutex> lock(job_mu_);
    job_number_ = number;
    job_ = job;
  }
  std::lock_guard<std::mutex> lock(mu_);
  results_.clear();
}

void RolloutClient::Loop() {
  while (!stop_) {
    dds_attach_t triggered[2];
    dds_waitset_wait(waitset_, triggered, 2, DDS_MSECS(200));
    if (stop_) break;
    TakeAll<goat_dds_RolloutResult>(result_reader_, [&](const std::vector<const goat_dds_RolloutResult*>& batch) {
      std::vector<Received> got;
      {
        std::lock_guard<std::mutex> lock(job_mu_);
        for (const goat_dds_RolloutResult* r : batch) {
          if (Str(r->run) != run_ || r->job != job_number_) continue;  // another trainer's, or a straggler
          Received m;
          m.shard = r->shard;
          m.attempt = r->attempt;
          m.worker = Str(r->worker);
          m.error = Str(r->error);
          if (m.error.empty()) {
            // Checked against its order here, then unpacked into the trainer's buffer.
            try {
              if (!job_ || r->shard < 0 || r->shard >= static_cast<int>(job_->orders.size()))
                throw InputError("no order for shard " + std::to_string(r->shard));
              m.output = ReadResult(*r, job_->orders[r->shard], *job_);
              m.wire_bytes = r->obs._length + r->critic_obs._length;
            } catch (const std::exception& e) {
              // The trainer learns of it (the shard is re-issued), as of a worker's error.
              ++malformed_;
              m.output = ShardOutput{};
              m.error = "malformed result from worker " + m.worker + ": " + e.what();
            }
          }
          got.push_back(std::move(m));
        }
      }
      if (!got.empty()) {
        std::lock_guard<std::mutex> lock(mu_);
        for (auto& m : got)
          if (results_.size() < 1024) results_.push_back(std::move(m));
        cv_.notify_all();
      }
    });
    TakeAll<goat_dds_WorkerHeartbeat>(heartbeat_reader_, [&](const std::vector<const goat_dds_WorkerHeartbeat*>& beats) {
      std::lock_guard<std::mutex> lock(mu_);
      for (const goat_dds_WorkerHeartbeat* h : beats) {
        if (h->protocol != dds::kProtocol || !h->rollouts || h->threads < 1) continue;
        const std::string name = Str(h->worker);
        if (!workers_.count(name) && workers_.size() >= 1024) {
          // Forget the longest-silent one.
          auto oldest = std::min_element(workers_.begin(), workers_.end(),
                                         [](const auto& a, const auto& b) { return a.second.first < b.second.first; });
          workers_.erase(oldest);
        }
        workers_[name] = {dds::NowUs(), RolloutWorkerInfo{h->threads, h->orders_done, Str(h->gemm)}};
      }
    });
  }
}

// ---- worker side ----

RolloutServer::RolloutServer(dds::Domain& domain, std::string worker, RolloutHandler handler)
    : domain_(domain), worker_(std::move(worker)), handler_(std::move(handler)) {
  dds_qos_t* q = Qos(1, true);
  weights_reader_ = dds_create_reader(domain.participant(), domain.weights_topic(), q, nullptr);
  Check(weights_reader_, "create weights reader");
  order_reader_ = dds_create_reader(domain.participant(), domain.order_topic(), q, nullptr);
  Check(order_reader_, "create order reader");
  dds_delete_qos(q);
  dds_qos_t* r = Qos(8, false);
  result_writer_ = dds_create_writer(domain.participant(), domain.result_topic(), r, nullptr);
  Check(result_writer_, "create result writer");
  dds_delete_qos(r);
  thread_ = std::thread([this] { Loop(); });
}

RolloutServer::~RolloutServer() {
  stop_ = true;
  thread_.join();
  dds_delete(weights_reader_);
  dds_delete(order_reader_);
  dds_delete(result_writer_);
}

void RolloutServer::Loop() {
  const dds_entity_t ws = dds_create_waitset(domain_.participant());
  dds_waitset_attach(ws, dds_create_readcondition(weights_reader_, DDS_ANY_STATE), weights_reader_);
  dds_waitset_attach(ws, dds_create_readcondition(order_reader_, DDS_ANY_STATE), order_reader_);
  bool ran = false;
  while (!stop_) {
    dds_attach_t triggered[2];
    if (!ran) dds_waitset_wait(ws, triggered, 2, DDS_MSECS(100));
    ran = false;
    TakeAll<goat_dds_PolicyWeights>(weights_reader_, [&](const std::vector<const goat_dds_PolicyWeights*>& batch) {
      for (const goat_dds_PolicyWeights* w : batch) {
        const std::string key = Str(w->key);
        auto it = weights_.find(key);
        if (it != weights_.end() && it->second.version > w->version) continue;  // an older version
        if (it == weights_.end() && weights_.size() >= 256) {
          // A long-lived worker: forget the weights no waiting order needs.
          for (auto k = weights_.begin(); k != weights_.end();) {
            const bool needed = std::any_of(pending_.begin(), pending_.end(), [&](const WorkOrder& o) {
              if (o.address.policy == k->first) return true;
              return std::any_of(o.partners.begin(), o.partners.end(),
                                 [&](const goat_dds_PartnerSpec& p) { return Str(p.spec) == k->first; });
            });
            k = needed ? std::next(k) : weights_.erase(k);
          }
        }
        weights_[key] = Weights{w->version, Str(w->config_json),
                                std::string(reinterpret_cast<const char*>(w->safetensors._buffer), w->safetensors._length)};
      }
    });
    TakeAll<goat_dds_RolloutOrder>(order_reader_, [&](const std::vector<const goat_dds_RolloutOrder*>& batch) {
      for (const goat_dds_RolloutOrder* o : batch) {
        if (Str(o->worker) != worker_) continue;  // another worker's
        std::optional<WorkOrder> m = ReadOrder(*o);
        if (!m) {
          ++malformed_;
          continue;
        }
        // The newest order per (run, shard) stands.
        pending_.erase(std::remove_if(pending_.begin(), pending_.end(),
                                      [&](const WorkOrder& p) {
                                        return p.address.run == m->address.run && p.address.shard == m->address.shard;
                                      }),
                       pending_.end());
        if (pending_.size() >= 64) pending_.erase(pending_.begin());  // the oldest waits no more
        pending_.push_back(std::move(*m));
      }
    });
    const WeightsLookup lookup = [this](const std::string& key, uint64_t version) -> const Weights* {
      auto it = weights_.find(key);
      return it != weights_.end() && it->second.version == version ? &it->second : nullptr;
    };
    for (size_t k = 0; k < pending_.size() && !stop_;) {
      const WorkOrder& o = pending_[k];
      auto it = o.address.policy.empty() ? weights_.end() : weights_.find(o.address.policy);
      if (it != weights_.end() && it->second.version > o.address.policy_version) {
        pending_.erase(pending_.begin() + static_cast<long>(k));  // superseded: the trainer moved on
        continue;
      }
      bool ready = o.address.policy.empty() || (it != weights_.end() && it->second.version == o.address.policy_version);
      for (const auto& p : o.partners)
        if (Str(p.kind) != "scripted" && !lookup(Str(p.spec), p.version)) ready = false;
      if (!ready) {
        ++k;
        continue;
      }
      OrderAddress address = o.address;
      address.worker = worker_;
      const auto t0 = std::chrono::steady_clock::now();
      try {
        WorkDone done;
        std::string error;
        try {
          done = handler_(o, lookup);
        } catch (const std::exception& e) {
          error = std::string("worker ") + worker_ + ": " + e.what();
        }
        const double compute_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        WriteResult(result_writer_, address, error.empty() ? &done.output : nullptr, done.width, done.height, compute_s,
                    error);
      } catch (const std::exception&) {
        ++malformed_;
      }
      ++done_;
      pending_.erase(pending_.begin() + static_cast<long>(k));
      ran = true;
      break;  // take newer weights and orders before the next one
    }
  }
  dds_delete(ws);
}

}  // namespace goat::training::remote
