#include "server/dds/rollout.h"

#include <dds/dds.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <unordered_map>

#include "game/check.h"
#include "goat_dds.h"
#include "server/dds/internal.h"

namespace goat::dds {

namespace {

constexpr size_t kMaxElements = size_t{1} << 31;  // a result's arrays; past it a sample is malformed

using internal::Check;
using internal::Copy;
using internal::Str;

// Transient-local for weights and orders: a worker that joins after they were sent gets them.
// Large samples may block a writer until acknowledged: up to 30 s.
dds_qos_t* Qos(int depth, bool transient_local) { return internal::Qos(depth, transient_local, DDS_SECS(30)); }



// A sequence field pointing at a vector's storage (not owned: written before the vector goes).
template <class Seq, class T>
void View(Seq& s, const std::vector<T>& v) {
  using E = std::remove_pointer_t<decltype(s._buffer)>;
  static_assert(sizeof(E) == sizeof(T));
  s._maximum = s._length = static_cast<uint32_t>(v.size());
  s._buffer = reinterpret_cast<E*>(const_cast<T*>(v.data()));
  s._release = false;
}

template <class T, class Seq>
std::vector<T> Vec(const Seq& s) {
  std::vector<T> v(s._length);
  for (uint32_t i = 0; i < s._length; ++i) v[i] = static_cast<T>(s._buffer[i]);
  return v;
}

// Observation planes, packed (the lossless encoding's counts and flags, and the critic's
// policy-id planes, take few distinct values and are mostly zero):
//   2  zero runs over a table: an octet n (1..255), n distinct non-zero float32 values, then for
//      each non-zero value a varint count of the zeros before it and its index (1..n) in the table;
//      zeros fill up to the length the header implies
//   0  float32 little-endian (more than 255 distinct non-zero values)
//   3  (obs only) not sent: each cell's first `channels` critic planes are the actor's planes
constexpr int kFloat32 = 0, kZeroRuns = 2, kFromCritic = 3;

int Pack(const nn::Tensor& t, std::vector<uint8_t>& bytes) {
  const float* v = t.data();
  const size_t n = static_cast<size_t>(t.size());
  std::vector<uint32_t> table;                  // bit patterns of the distinct non-zero values
  std::unordered_map<uint32_t, uint8_t> index;  // bits → 1 + position in the table
  bool small = true;
  for (size_t i = 0; i < n && small; ++i) {
    if (v[i] == 0) continue;
    uint32_t bits;
    std::memcpy(&bits, v + i, 4);
    if (index.count(bits)) continue;
    if (table.size() == 255) {
      small = false;
    } else {
      table.push_back(bits);
      index[bits] = static_cast<uint8_t>(table.size());
    }
  }
  bytes.clear();
  if (!small) {
    bytes.resize(n * sizeof(float));
    std::memcpy(bytes.data(), v, bytes.size());
    return kFloat32;
  }
  bytes.reserve(n / 8 + 16 + 4 * table.size());
  bytes.push_back(static_cast<uint8_t>(table.size()));
  for (uint32_t bits : table)
    for (int k = 0; k < 4; ++k) bytes.push_back(static_cast<uint8_t>(bits >> (8 * k)));
  uint64_t zeros = 0;
  uint32_t last_bits = 0;
  uint8_t last_index = 0;
  for (size_t i = 0; i < n; ++i) {
    if (v[i] == 0) {
      ++zeros;
      continue;
    }
    uint32_t bits;
    std::memcpy(&bits, v + i, 4);
    if (last_index == 0 || bits != last_bits) {
      last_bits = bits;
      last_index = index[bits];
    }
    for (; zeros >= 0x80; zeros >>= 7) bytes.push_back(static_cast<uint8_t>(zeros | 0x80));
    bytes.push_back(static_cast<uint8_t>(zeros));
    bytes.push_back(last_index);
    zeros = 0;
  }
  return kZeroRuns;
}

// Into out, already sized to `count` values.
bool Unpack(int encoding, const dds_sequence_octet& s, size_t count, nn::Tensor& out) {
  if (static_cast<size_t>(out.size()) != count) return false;
  if (encoding == kZeroRuns) {
    out.SetZero();
    if (s._length < 1) return false;
    const size_t entries = s._buffer[0];
    if (s._length < 1 + 4 * entries) return false;
    float table[256] = {0};
    for (size_t k = 0; k < entries; ++k) {
      uint32_t bits = 0;
      for (int b = 0; b < 4; ++b) bits |= static_cast<uint32_t>(s._buffer[1 + 4 * k + b]) << (8 * b);
      std::memcpy(&table[k + 1], &bits, 4);
    }
    size_t at = 0;
    for (uint32_t i = static_cast<uint32_t>(1 + 4 * entries); i < s._length;) {
      uint64_t zeros = 0;
      int shift = 0;
      for (;;) {
        if (i >= s._length || shift > 56) return false;
        const uint8_t b = s._buffer[i++];
        zeros |= static_cast<uint64_t>(b & 0x7f) << shift;
        shift += 7;
        if (!(b & 0x80)) break;
      }
      if (i >= s._length || zeros >= count - at) return false;
      const uint8_t index = s._buffer[i++];
      if (index < 1 || index > entries) return false;
      at += zeros;
      out.data()[at++] = table[index];
    }
    return true;
  }
  if (encoding != kFloat32 || s._length != count * sizeof(float)) return false;
  if (count) std::memcpy(out.data(), s._buffer, count * sizeof(float));
  return true;
}

// Whether every cell's first `channels` critic planes are the actor's planes.
bool ObsInCritic(const nn::Tensor& obs, const nn::Tensor& critic, size_t cells, int channels, int critic_channels) {
  if (channels > critic_channels || static_cast<size_t>(obs.size()) != cells * channels ||
      static_cast<size_t>(critic.size()) != cells * critic_channels)
    return false;
  for (size_t c = 0; c < cells; ++c)
    if (!std::equal(obs.data() + c * channels, obs.data() + (c + 1) * channels, critic.data() + c * critic_channels))
      return false;
  return true;
}

}  // namespace

// ---- trainer side ----

RolloutClient::RolloutClient(Domain& domain, std::string run) : domain_(domain), run_(std::move(run)) {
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

void RolloutClient::Publish(const WeightsMsg& m) {
  goat_dds_PolicyWeights w{};
  Copy(w.key, m.key);
  w.version = m.version;
  w.config_json = const_cast<char*>(m.config_json.c_str());
  w.safetensors._maximum = w.safetensors._length = static_cast<uint32_t>(m.safetensors.size());
  w.safetensors._buffer = reinterpret_cast<uint8_t*>(const_cast<char*>(m.safetensors.data()));
  w.safetensors._release = false;
  Check(dds_write(weights_writer_, &w), "write weights");
}

void RolloutClient::Send(const OrderMsg& m) {
  goat_dds_RolloutOrder o{};
  Copy(o.run, m.run);
  o.shard = m.shard;
  o.job = m.job;
  o.attempt = m.attempt;
  Copy(o.worker, m.worker);
  Copy(o.layout, m.layout);
  o.old_dynamics = m.old_dynamics;
  o.steps = m.steps;
  o.env_count = m.env_count;
  o.env_begin = m.env_begin;
  o.seed = m.seed;
  Copy(o.policy, m.policy);
  o.policy_version = m.policy_version;
  std::vector<goat_dds_PartnerSpec> partners(m.partners.size());
  for (size_t i = 0; i < partners.size(); ++i) {
    Copy(partners[i].name, m.partners[i].name);
    Copy(partners[i].kind, m.partners[i].kind);
    Copy(partners[i].spec, m.partners[i].spec);
    partners[i].version = m.partners[i].version;
  }
  View(o.partners, partners);
  View(o.seats, m.seats);
  o.z_dim = m.z_dim;
  View(o.z, m.z);
  std::vector<char*> starts;
  for (const auto& s : m.starts) starts.push_back(const_cast<char*>(s.c_str()));
  View(o.starts, starts);
  o.shaping_factor = m.shaping_factor;
  o.placement_bonus = m.placement_bonus;
  View(o.id_planes, m.id_planes);
  o.chunk_length = m.chunk_length;
  o.recurrent = m.recurrent;
  o.record_actions = m.record_actions;
  Check(dds_write(order_writer_, &o), "write order");
}

std::vector<ResultMsg> RolloutClient::Take(int64_t timeout_us) {
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait_for(lock, std::chrono::microseconds(timeout_us), [&] { return !results_.empty(); });
  std::vector<ResultMsg> out(std::make_move_iterator(results_.begin()), std::make_move_iterator(results_.end()));
  results_.clear();
  return out;
}

std::map<std::string, RolloutWorkerInfo> RolloutClient::Workers(int within_ms) const {
  std::lock_guard<std::mutex> lock(mu_);
  std::map<std::string, RolloutWorkerInfo> out;
  const int64_t now = NowUs();
  for (const auto& [name, w] : workers_)
    if (now - w.first <= int64_t{within_ms} * 1000) out[name] = w.second;
  return out;
}

namespace {

// A received result, checked: every array has the length its header implies.
std::optional<ResultMsg> ReadResult(const goat_dds_RolloutResult& r) {
  ResultMsg m;
  m.run = Str(r.run);
  m.shard = r.shard;
  m.job = r.job;
  m.attempt = r.attempt;
  m.worker = Str(r.worker);
  m.error = Str(r.error);
  if (!m.error.empty()) return m;
  // Every dimension bounded first (so no product below can overflow), then every array's length.
  if (r.steps <= 0 || r.steps > 100000 || r.columns < 0 || r.columns > 100000 || r.chunk_length <= 0 ||
      r.width <= 0 || r.width > 64 || r.height <= 0 || r.height > 64 || r.channels <= 0 || r.channels > 256 ||
      r.critic_channels <= 0 || r.critic_channels > 512 || r.hidden_actor < 0 || r.hidden_actor > 4096 ||
      r.hidden_critic < 0 || r.hidden_critic > 4096 || r.steps % r.chunk_length != 0 ||
      r.obs_encoding < 0 || r.critic_obs_encoding < 0)
    return std::nullopt;
  m.steps = r.steps;
  m.columns = r.columns;
  m.chunk_length = r.chunk_length;
  m.width = r.width;
  m.height = r.height;
  m.channels = r.channels;
  m.critic_channels = r.critic_channels;
  m.hidden_actor = r.hidden_actor;
  m.hidden_critic = r.hidden_critic;
  const size_t N = static_cast<size_t>(r.columns), TN = static_cast<size_t>(r.steps) * N;
  const size_t cells = static_cast<size_t>(r.width) * r.height;
  if (TN * cells * static_cast<size_t>(r.critic_channels) > kMaxElements) return std::nullopt;
  const size_t chunks = static_cast<size_t>(r.steps / r.chunk_length);
  if (r.env._length != N || r.seat._length != N || r.partner._length != N || r.actions._length != TN ||
      r.log_probs._length != TN || r.values._length != TN + N || r.rewards._length != TN ||
      r.next_mask._length != TN || r.start_mask._length != TN ||
      (r.h_actor._length != 0 && r.h_actor._length != chunks * N * r.hidden_actor) ||
      (r.h_critic._length != 0 && r.h_critic._length != chunks * N * r.hidden_critic) ||
      (r.h_actor._length == 0) != (r.h_critic._length == 0) || r.outcomes._length > 100000 ||
      r.joint_actions._length > kMaxElements)
    return std::nullopt;
  // The planes stay packed until the trainer has checked the header against its order.
  m.obs_encoding = r.obs_encoding;
  m.critic_obs_encoding = r.critic_obs_encoding;
  m.obs_packed.assign(reinterpret_cast<const char*>(r.obs._buffer), r.obs._length);
  m.critic_packed.assign(reinterpret_cast<const char*>(r.critic_obs._buffer), r.critic_obs._length);
  m.wire_bytes = r.obs._length + r.critic_obs._length;
  m.env = Vec<int>(r.env);
  m.seat = Vec<int>(r.seat);
  m.partner = Vec<int>(r.partner);
  m.actions = Vec<int>(r.actions);
  m.log_probs = Vec<float>(r.log_probs);
  m.values = Vec<float>(r.values);
  m.rewards = Vec<float>(r.rewards);
  m.next_mask = Vec<float>(r.next_mask);
  m.start_mask = Vec<float>(r.start_mask);
  m.h_actor = Vec<float>(r.h_actor);
  m.h_critic = Vec<float>(r.h_critic);
  for (uint32_t i = 0; i < r.outcomes._length; ++i) {
    const goat_dds_EnvOutcome& o = r.outcomes._buffer[i];
    m.outcomes.push_back(
        {o.seat0, o.seat1, o.sparse, o.shaped0, o.shaped1, o.deliveries, o.delivered0, o.delivered1, o.potted0, o.potted1});
  }
  m.joint_actions = Vec<uint8_t>(r.joint_actions);
  m.inference_s = r.inference_s;
  m.compute_s = r.compute_s;
  m.env_steps = r.env_steps;
  return m;
}

}  // namespace

bool UnpackObservations(const ResultMsg& r, nn::Tensor& obs, nn::Tensor& critic_obs) {
  const size_t TN = static_cast<size_t>(r.steps) * r.columns, cells = static_cast<size_t>(r.width) * r.height;
  const int rows = static_cast<int>(TN);
  critic_obs.Resize({rows, r.width, r.height, r.critic_channels});
  obs.Resize({rows, r.width, r.height, r.channels});
  auto seq = [](const std::string& bytes) {
    dds_sequence_octet s{};
    s._buffer = reinterpret_cast<uint8_t*>(const_cast<char*>(bytes.data()));
    s._length = s._maximum = static_cast<uint32_t>(bytes.size());
    return s;
  };
  if (!Unpack(r.critic_obs_encoding, seq(r.critic_packed), TN * cells * r.critic_channels, critic_obs)) return false;
  if (r.obs_encoding == kFromCritic) {
    if (r.channels > r.critic_channels || !r.obs_packed.empty()) return false;
    for (size_t c = 0; c < TN * cells; ++c)
      std::copy_n(critic_obs.data() + c * r.critic_channels, r.channels, obs.data() + c * r.channels);
    return true;
  }
  return Unpack(r.obs_encoding, seq(r.obs_packed), TN * cells * r.channels, obs);
}

void RolloutClient::set_job(uint64_t job) {
  job_ = job;
  std::lock_guard<std::mutex> lock(mu_);
  results_.clear();
}

void RolloutClient::Loop() {
  constexpr int kMax = 16;
  void* samples[kMax];
  dds_sample_info_t infos[kMax];
  while (!stop_) {
    dds_attach_t triggered[2];
    dds_waitset_wait(waitset_, triggered, 2, DDS_MSECS(200));
    if (stop_) break;
    for (;;) {
      std::fill(samples, samples + kMax, nullptr);
      const int n = dds_take(result_reader_, samples, infos, kMax, kMax);
      if (n <= 0) break;
      std::vector<ResultMsg> got;
      for (int i = 0; i < n; ++i) {
        if (!infos[i].valid_data) continue;
        const auto* r = static_cast<const goat_dds_RolloutResult*>(samples[i]);
        if (Str(r->run) != run_ || r->job != job_.load()) continue;  // another trainer's, or a straggler
        std::optional<ResultMsg> m;
        try {
          m = ReadResult(*r);
        } catch (const std::exception&) {
          m.reset();  // e.g. no memory for a huge sample
        }
        if (!m) {
          ++malformed_;
          // The trainer learns of it (the shard is re-issued), as of a worker's error.
          m = ResultMsg{};
          m->run = run_;
          m->shard = r->shard;
          m->job = r->job;
          m->attempt = r->attempt;
          m->worker = Str(r->worker);
          m->error = "malformed result from worker " + m->worker;
        }
        got.push_back(std::move(*m));
      }
      dds_return_loan(result_reader_, samples, n);
      if (!got.empty()) {
        std::lock_guard<std::mutex> lock(mu_);
        for (auto& m : got)
          if (results_.size() < 1024) results_.push_back(std::move(m));
        cv_.notify_all();
      }
    }
    for (;;) {
      std::fill(samples, samples + kMax, nullptr);
      const int n = dds_take(heartbeat_reader_, samples, infos, kMax, kMax);
      if (n <= 0) break;
      {
        std::lock_guard<std::mutex> lock(mu_);
        for (int i = 0; i < n; ++i) {
          if (!infos[i].valid_data) continue;
          const auto* h = static_cast<const goat_dds_WorkerHeartbeat*>(samples[i]);
          if (h->protocol != kProtocol || !h->rollouts || h->threads < 1) continue;
          const std::string name = Str(h->worker);
          if (!workers_.count(name) && workers_.size() >= 1024) {
            // Forget the longest-silent one.
            auto oldest = std::min_element(workers_.begin(), workers_.end(),
                                           [](const auto& a, const auto& b) { return a.second.first < b.second.first; });
            workers_.erase(oldest);
          }
          workers_[name] = {NowUs(), RolloutWorkerInfo{h->threads, h->orders_done, Str(h->gemm)}};
        }
      }
      dds_return_loan(heartbeat_reader_, samples, n);
    }
  }
}

// ---- worker side ----

RolloutServer::RolloutServer(Domain& domain, std::string worker, RolloutHandler handler)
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

namespace {

std::optional<OrderMsg> ReadOrder(const goat_dds_RolloutOrder& o) {
  OrderMsg m;
  m.run = Str(o.run);
  m.shard = o.shard;
  m.job = o.job;
  m.attempt = o.attempt;
  m.worker = Str(o.worker);
  m.layout = Str(o.layout);
  m.old_dynamics = o.old_dynamics;
  m.steps = o.steps;
  m.env_count = o.env_count;
  m.env_begin = o.env_begin;
  m.seed = o.seed;
  m.policy = Str(o.policy);
  m.policy_version = o.policy_version;
  m.z_dim = o.z_dim;
  m.shaping_factor = o.shaping_factor;
  m.placement_bonus = o.placement_bonus;
  m.chunk_length = o.chunk_length;
  m.recurrent = o.recurrent;
  m.record_actions = o.record_actions;
  const size_t E = o.env_count > 0 ? static_cast<size_t>(o.env_count) : 0;
  if (m.run.empty() || o.shard < 0 || o.steps <= 0 || o.steps > 100000 || E == 0 || E > 100000 ||
      o.chunk_length <= 0 || o.steps % o.chunk_length != 0 || o.seats._length != 2 * E || o.z_dim < 0 ||
      o.z_dim > 1024 || (o.z._length != 0 && o.z._length != 2 * E * static_cast<size_t>(o.z_dim)) ||
      (o.starts._length != 0 && o.starts._length != E) || !std::isfinite(o.shaping_factor) ||
      !std::isfinite(o.placement_bonus) || o.partners._length > 4096 || o.id_planes._length > 4096)
    return std::nullopt;
  for (uint32_t i = 0; i < o.partners._length; ++i) {
    const goat_dds_PartnerSpec& p = o.partners._buffer[i];
    m.partners.push_back({Str(p.name), Str(p.kind), Str(p.spec), p.version});
    const std::string& kind = m.partners.back().kind;
    if (kind != "scripted" && kind != "network" && kind != "latent" && kind != "latent_fixed") return std::nullopt;
  }
  m.seats = Vec<int>(o.seats);
  for (int s : m.seats)
    if (s < -1 || s >= static_cast<int>(m.partners.size())) return std::nullopt;
  m.z = Vec<float>(o.z);
  for (uint32_t i = 0; i < o.starts._length; ++i) m.starts.push_back(Str(o.starts._buffer[i]));
  m.id_planes = Vec<float>(o.id_planes);
  return m;
}

void WriteResult(dds_entity_t writer, const ResultMsg& m) {
  goat_dds_RolloutResult r{};
  Copy(r.run, m.run);
  r.shard = m.shard;
  r.job = m.job;
  r.attempt = m.attempt;
  Copy(r.worker, m.worker);
  r.error = const_cast<char*>(m.error.c_str());
  if (!m.error.empty()) {
    r.steps = r.chunk_length = 1;
    Check(dds_write(writer, &r), "write result");
    return;
  }
  r.steps = m.steps;
  r.columns = m.columns;
  r.chunk_length = m.chunk_length;
  r.width = m.width;
  r.height = m.height;
  r.channels = m.channels;
  r.critic_channels = m.critic_channels;
  View(r.env, m.env);
  View(r.seat, m.seat);
  View(r.partner, m.partner);
  std::vector<uint8_t> obs, cobs;
  const size_t cells = static_cast<size_t>(m.steps) * m.columns * m.width * m.height;
  r.obs_encoding = ObsInCritic(m.obs, m.critic_obs, cells, m.channels, m.critic_channels) ? kFromCritic : Pack(m.obs, obs);
  r.critic_obs_encoding = Pack(m.critic_obs, cobs);
  View(r.obs, obs);
  View(r.critic_obs, cobs);
  View(r.actions, m.actions);
  View(r.log_probs, m.log_probs);
  View(r.values, m.values);
  View(r.rewards, m.rewards);
  View(r.next_mask, m.next_mask);
  View(r.start_mask, m.start_mask);
  r.hidden_actor = m.hidden_actor;
  r.hidden_critic = m.hidden_critic;
  View(r.h_actor, m.h_actor);
  View(r.h_critic, m.h_critic);
  std::vector<goat_dds_EnvOutcome> outcomes;
  for (const auto& o : m.outcomes)
    outcomes.push_back(
        {o.seat0, o.seat1, o.sparse, o.shaped0, o.shaped1, o.deliveries, o.delivered0, o.delivered1, o.potted0, o.potted1});
  View(r.outcomes, outcomes);
  View(r.joint_actions, m.joint_actions);
  r.inference_s = m.inference_s;
  r.env_steps = m.env_steps;
  r.compute_s = m.compute_s;
  Check(dds_write(writer, &r), "write result");
}

}  // namespace

void RolloutServer::Loop() {
  const dds_entity_t ws = dds_create_waitset(domain_.participant());
  dds_waitset_attach(ws, dds_create_readcondition(weights_reader_, DDS_ANY_STATE), weights_reader_);
  dds_waitset_attach(ws, dds_create_readcondition(order_reader_, DDS_ANY_STATE), order_reader_);
  constexpr int kMax = 16;
  void* samples[kMax];
  dds_sample_info_t infos[kMax];
  bool ran = false;
  while (!stop_) {
    dds_attach_t triggered[2];
    if (!ran) dds_waitset_wait(ws, triggered, 2, DDS_MSECS(100));
    ran = false;
    for (;;) {
      std::fill(samples, samples + kMax, nullptr);
      const int n = dds_take(weights_reader_, samples, infos, kMax, kMax);
      if (n <= 0) break;
      for (int i = 0; i < n; ++i) {
        if (!infos[i].valid_data) continue;
        const auto* w = static_cast<const goat_dds_PolicyWeights*>(samples[i]);
        const std::string key = Str(w->key);
        auto it = weights_.find(key);
        if (it != weights_.end() && it->second.version > w->version) continue;  // an older version
        if (it == weights_.end() && weights_.size() >= 256) {
          // A long-lived worker: forget the weights no waiting order needs.
          for (auto k = weights_.begin(); k != weights_.end();) {
            const bool needed = std::any_of(pending_.begin(), pending_.end(), [&](const OrderMsg& o) {
              if (o.policy == k->first) return true;
              return std::any_of(o.partners.begin(), o.partners.end(), [&](const PartnerSpecMsg& p) { return p.spec == k->first; });
            });
            k = needed ? std::next(k) : weights_.erase(k);
          }
        }
        WeightsMsg m{key, w->version, Str(w->config_json),
                     std::string(reinterpret_cast<const char*>(w->safetensors._buffer), w->safetensors._length)};
        weights_[key] = std::move(m);
      }
      dds_return_loan(weights_reader_, samples, n);
    }
    for (;;) {
      std::fill(samples, samples + kMax, nullptr);
      const int n = dds_take(order_reader_, samples, infos, kMax, kMax);
      if (n <= 0) break;
      for (int i = 0; i < n; ++i) {
        if (!infos[i].valid_data) continue;
        const auto* o = static_cast<const goat_dds_RolloutOrder*>(samples[i]);
        if (Str(o->worker) != worker_) continue;  // another worker's
        std::optional<OrderMsg> m = ReadOrder(*o);
        if (!m) {
          ++malformed_;
          continue;
        }
        // The newest order per (run, shard) stands.
        pending_.erase(std::remove_if(pending_.begin(), pending_.end(),
                                      [&](const OrderMsg& p) { return p.run == m->run && p.shard == m->shard; }),
                       pending_.end());
        if (pending_.size() >= 64) pending_.erase(pending_.begin());  // the oldest waits no more
        pending_.push_back(std::move(*m));
      }
      dds_return_loan(order_reader_, samples, n);
    }
    const WeightsLookup lookup = [this](const std::string& key, uint64_t version) -> const WeightsMsg* {
      auto it = weights_.find(key);
      return it != weights_.end() && it->second.version == version ? &it->second : nullptr;
    };
    for (size_t k = 0; k < pending_.size() && !stop_;) {
      const OrderMsg& o = pending_[k];
      auto it = o.policy.empty() ? weights_.end() : weights_.find(o.policy);
      if (it != weights_.end() && it->second.version > o.policy_version) {
        pending_.erase(pending_.begin() + static_cast<long>(k));  // superseded: the trainer moved on
        continue;
      }
      bool ready = o.policy.empty() || (it != weights_.end() && it->second.version == o.policy_version);
      for (const auto& p : o.partners)
        if (p.kind != "scripted" && !lookup(p.spec, p.version)) ready = false;
      if (!ready) {
        ++k;
        continue;
      }
      ResultMsg r;
      try {
        r = handler_(o, lookup);
      } catch (const std::exception& e) {
        r = ResultMsg{};
        r.error = std::string("worker ") + worker_ + ": " + e.what();
      }
      r.run = o.run;
      r.shard = o.shard;
      r.job = o.job;
      r.attempt = o.attempt;
      r.worker = worker_;
      try {
        WriteResult(result_writer_, r);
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

}  // namespace goat::dds
