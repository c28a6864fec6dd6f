#include "training/remote/wire.h"

#include <algorithm>
#include <cmath>
#include <string_view>
#include <type_traits>

#include "game/check.h"
#include "game/encodings.h"
#include "game/state_json.h"
#include "training/remote/planes.h"

namespace goat::training::remote {

namespace ov = goat::overcooked;
using dds::Copy;
using dds::Str;
using dds::Vec;
using dds::View;
using B = TrajectoryBuffer;

namespace {

// The result's sequence of each of the buffer's integer and float arrays, by the buffer's names.
template <class R>
auto* IntSequence(R& r, std::string_view name) {
  if (name == "env") return &r.env;
  if (name == "seat") return &r.seat;
  if (name == "partner") return &r.partner;
  GOAT_CHECK(name == "actions", "the DDS result has no integer array " + std::string(name));
  return &r.actions;
}

template <class R>
auto* FloatSequence(R& r, std::string_view name) {
  if (name == "log_probs") return &r.log_probs;
  if (name == "values") return &r.values;
  if (name == "rewards") return &r.rewards;
  if (name == "next_mask") return &r.next_mask;
  GOAT_CHECK(name == "start_mask", "the DDS result has no float array " + std::string(name));
  return &r.start_mask;
}

template <class R, class V>
auto* SequenceOf(R& r, std::string_view name, const V&) {
  if constexpr (std::is_same_v<typename V::value_type, int>)
    return IntSequence(r, name);
  else
    return FloatSequence(r, name);
}

void Header(goat_dds_RolloutResult& r, const OrderAddress& a) {
  Copy(r.run, a.run);
  r.shard = a.shard;
  r.job = a.job;
  r.attempt = a.attempt;
  Copy(r.worker, a.worker);
}

}  // namespace

// ---- orders --------------------------------------------------------------------------------------

void WriteOrder(dds_entity_t writer, const OrderAddress& a, const CollectJob& job,
                const std::vector<goat_dds_PartnerSpec>& partners) {
  GOAT_CHECK(a.shard >= 0 && a.shard < static_cast<int>(job.orders.size()), "WriteOrder: no such shard");
  const ShardOrder& s = job.orders[a.shard];
  goat_dds_RolloutOrder o{};
  Copy(o.run, a.run);
  o.shard = a.shard;
  o.job = a.job;
  o.attempt = a.attempt;
  Copy(o.worker, a.worker);
  Copy(o.layout, job.layout->name());
  o.old_dynamics = job.layout->old_dynamics();
  o.steps = job.horizon;
  o.env_count = static_cast<int>(s.plan.seats.size());
  o.env_begin = s.begin;
  o.seed = s.seed;
  Copy(o.policy, a.policy);
  o.policy_version = a.policy_version;
  View(o.partners, partners);
  std::vector<int> seats;
  for (const auto& pair : s.plan.seats) seats.insert(seats.end(), pair.begin(), pair.end());
  View(o.seats, seats);
  // Seats without a latent (the learner's, a network partner's) travel as zeros: only latent
  // policies read their seat's z.
  std::vector<float> z;
  int z_dim = 0;
  for (const auto& pair : s.plan.z)
    for (const auto& v : pair) z_dim = std::max(z_dim, static_cast<int>(v.size()));
  for (const auto& pair : s.plan.z)
    for (const auto& v : pair) {
      if (!v.empty() && static_cast<int>(v.size()) != z_dim) throw InputError("rollout plan: latents of unequal length");
      z.insert(z.end(), v.begin(), v.end());
      z.insert(z.end(), z_dim - v.size(), 0.f);
    }
  o.z_dim = z_dim;
  View(o.z, z);
  std::vector<std::string> starts;
  for (const auto& st : s.plan.starts) starts.push_back(ov::StateToJson(*job.layout, st));
  std::vector<char*> start_ptrs;
  for (const auto& st : starts) start_ptrs.push_back(const_cast<char*>(st.c_str()));
  View(o.starts, start_ptrs);
  const RolloutOptions& ro = job.options;
  o.shaping_factor = ro.shaping_factor;
  o.placement_bonus = ro.placement_bonus;
  View(o.id_planes, ro.id_planes);
  o.chunk_length = ro.chunk_length;
  o.recurrent = ro.recurrent;
  o.record_actions = ro.record_actions;
  dds::Check(dds_write(writer, &o), "write order");
}

std::optional<WorkOrder> ReadOrder(const goat_dds_RolloutOrder& o) {
  const size_t E = o.env_count > 0 ? static_cast<size_t>(o.env_count) : 0;
  if (Str(o.run).empty() || o.shard < 0 || o.steps <= 0 || o.steps > 100000 || E == 0 || E > 100000 ||
      o.chunk_length <= 0 || o.steps % o.chunk_length != 0 || o.seats._length != 2 * E || o.z_dim < 0 ||
      o.z_dim > 1024 || (o.z._length != 0 && o.z._length != 2 * E * static_cast<size_t>(o.z_dim)) ||
      (o.starts._length != 0 && o.starts._length != E) || !std::isfinite(o.shaping_factor) ||
      !std::isfinite(o.placement_bonus) || o.partners._length > 4096 || o.id_planes._length > 4096)
    return std::nullopt;
  WorkOrder w;
  w.address = {Str(o.run), o.job, o.shard, o.attempt, Str(o.worker), Str(o.policy), o.policy_version};
  w.layout = Str(o.layout);
  w.old_dynamics = o.old_dynamics;
  w.steps = o.steps;
  for (uint32_t i = 0; i < o.partners._length; ++i) {
    goat_dds_PartnerSpec p = o.partners._buffer[i];
    // Bounded strings arrive terminated by idlc's deserialiser; terminate them again all the same.
    p.name[sizeof p.name - 1] = p.kind[sizeof p.kind - 1] = p.spec[sizeof p.spec - 1] = '\0';
    const std::string kind = Str(p.kind);
    if (kind != "scripted" && kind != "network" && kind != "latent" && kind != "latent_fixed") return std::nullopt;
    w.partners.push_back(p);
  }
  const int partners = static_cast<int>(w.partners.size());
  ShardOrder& s = w.order;
  s.index = o.shard;
  s.begin = o.env_begin;
  s.seed = o.seed;
  s.plan.seats.resize(E);
  for (size_t e = 0; e < E; ++e)
    for (int k = 0; k < 2; ++k) {
      const int seat = o.seats._buffer[2 * e + k];
      if (seat < -1 || seat >= partners) return std::nullopt;
      s.plan.seats[e][k] = seat;
    }
  if (o.z._length != 0) {
    s.plan.z.resize(E);
    for (size_t e = 0; e < E; ++e)
      for (int k = 0; k < 2; ++k) {
        const float* from = o.z._buffer + (2 * e + k) * static_cast<size_t>(o.z_dim);
        s.plan.z[e][k].assign(from, from + o.z_dim);
      }
  }
  for (uint32_t i = 0; i < o.starts._length; ++i) w.starts.push_back(Str(o.starts._buffer[i]));
  RolloutOptions& ro = w.options;
  ro.shaping_factor = o.shaping_factor;
  ro.placement_bonus = o.placement_bonus;
  ro.id_planes = Vec<float>(o.id_planes);
  ro.chunk_length = o.chunk_length;
  ro.recurrent = o.recurrent;
  ro.record_actions = o.record_actions;
  return w;
}

// ---- results -------------------------------------------------------------------------------------

void WriteResult(dds_entity_t writer, const OrderAddress& a, const ShardOutput* out, int width, int height,
                 double compute_s, const std::string& error) {
  goat_dds_RolloutResult r{};
  Header(r, a);
  r.error = const_cast<char*>(error.c_str());
  if (!out) {
    r.steps = r.chunk_length = 1;
    dds::Check(dds_write(writer, &r), "write result");
    return;
  }
  const B& b = out->buffer;
  std::vector<goat_dds_EnvOutcome> outcomes;
  for (const auto& e : out->result.envs)
    outcomes.push_back({e.seats[0], e.seats[1], e.sparse, e.shaped[0], e.shaped[1], e.deliveries, e.delivered[0],
                        e.delivered[1], e.potted[0], e.potted[1]});
  View(r.outcomes, outcomes);
  View(r.joint_actions, out->result.actions);
  r.inference_s = out->result.inference_s;
  r.env_steps = out->result.env_steps;
  r.compute_s = compute_s;
  r.steps = b.T > 0 ? b.T : 1;
  r.chunk_length = b.T > 0 ? b.chunk_length : 1;
  r.columns = b.N;
  r.width = width;
  r.height = height;
  r.channels = static_cast<int>(ov::kLosslessChannels);
  r.critic_channels = b.N > 0 ? b.critic_obs.dim(3) : 2 * r.channels;
  B::ForEachColumnArray([&](const char* name, auto member) { View(*IntSequence(r, name), b.*member); });
  B::ForEachSampleArray([&](const char* name, auto member, B::Rows, double) {
    View(*SequenceOf(r, name, b.*member), b.*member);
  });
  std::vector<uint8_t> packed[2];
  const size_t cells = static_cast<size_t>(r.steps) * r.columns * r.width * r.height;
  int k = 0;
  B::ForEachPlanes([&](const char*, auto member) {
    const bool actor = member == &B::obs;
    int32_t& encoding = actor ? r.obs_encoding : r.critic_obs_encoding;
    if (actor && ObsInCritic(b.obs, b.critic_obs, cells, r.channels, r.critic_channels))
      encoding = kFromCritic;
    else
      encoding = PackPlanes(b.*member, packed[k]);
    View(actor ? r.obs : r.critic_obs, packed[k]);
    ++k;
  });
  std::vector<float> hidden[2];
  k = 0;
  B::ForEachHidden([&](const char*, auto member) {
    const std::vector<nn::Tensor>& chunks = b.*member;
    if (!chunks.empty()) (member == &B::h_actor ? r.hidden_actor : r.hidden_critic) = chunks[0].dim(1);
    for (const nn::Tensor& h : chunks) hidden[k].insert(hidden[k].end(), h.data(), h.data() + h.size());
    View(member == &B::h_actor ? r.h_actor : r.h_critic, hidden[k]);
    ++k;
  });
  dds::Check(dds_write(writer, &r), "write result");
}

ShardOutput ReadResult(const goat_dds_RolloutResult& r, const ShardOrder& order, const CollectJob& job) {
  const std::string who = "worker " + Str(r.worker) + ", shard " + std::to_string(order.index) + ": ";
  const int E = static_cast<int>(order.plan.seats.size());
  // The columns the plan gives: the learner's seats, by environment then seat.
  B expect;
  for (int e = 0; e < E; ++e)
    for (int s = 0; s < 2; ++s)
      if (order.plan.seats[e][s] == kLearner) {
        expect.env.push_back(e);
        expect.seat.push_back(s);
        const int other = order.plan.seats[e][1 - s];
        expect.partner.push_back(other == kLearner ? kSelfPartner : other);
      }
  const int N = static_cast<int>(expect.env.size());
  if (r.outcomes._length != static_cast<uint32_t>(E))
    throw InputError(who + std::to_string(r.outcomes._length) + " environments returned, " + std::to_string(E) +
                     " ordered");
  ShardOutput out;
  for (int e = 0; e < E; ++e) {
    const goat_dds_EnvOutcome& o = r.outcomes._buffer[e];
    if (o.seat0 != order.plan.seats[e][0] || o.seat1 != order.plan.seats[e][1])
      throw InputError(who + "environment " + std::to_string(e) + " was played with other seats");
    EnvOutcome x;
    x.seats = {o.seat0, o.seat1};
    x.sparse = o.sparse;
    x.shaped = {o.shaped0, o.shaped1};
    x.deliveries = o.deliveries;
    x.delivered = {o.delivered0, o.delivered1};
    x.potted = {o.potted0, o.potted1};
    out.result.envs.push_back(x);
  }
  const size_t joint = job.options.record_actions ? static_cast<size_t>(job.horizon) * E * 2 : 0;
  if (r.joint_actions._length != joint) throw InputError(who + "recorded actions of the wrong length");
  out.result.inference_s = r.inference_s;
  out.result.env_steps = r.env_steps;
  out.result.actions = Vec<uint8_t>(r.joint_actions);
  if (r.columns != N) throw InputError(who + std::to_string(r.columns) + " columns, the plan has " + std::to_string(N));
  if (N == 0) return out;
  // Every dimension must be the ordered one, so every length below is one the trainer chose.
  const int T = job.horizon, W = job.layout->width(), H = job.layout->height();
  const int critic_channels = job.critic ? job.critic->config().channels : 0;
  const int hidden_actor = job.actor ? job.actor->config().hidden : 0;
  const int hidden_critic = job.critic ? job.critic->config().hidden : 0;
  const bool recurrent = job.options.recurrent;
  const size_t chunks = static_cast<size_t>(T / std::max(1, job.options.chunk_length));
  if (r.steps != T || r.chunk_length != job.options.chunk_length || r.width != W || r.height != H ||
      r.channels != static_cast<int>(ov::kLosslessChannels) || r.critic_channels != critic_channels ||
      (recurrent && (r.hidden_actor != hidden_actor || r.hidden_critic != hidden_critic ||
                     r.h_actor._length != chunks * N * hidden_actor || r.h_critic._length != chunks * N * hidden_critic)) ||
      (!recurrent && (r.h_actor._length != 0 || r.h_critic._length != 0)))
    throw InputError(who + "its buffer does not have the ordered layout");
  bool fits = true;
  B::ForEachColumnArray([&](const char* name, auto member) {
    const auto* seq = IntSequence(r, name);
    fits = fits && seq->_length == static_cast<uint32_t>(N) && std::equal(seq->_buffer, seq->_buffer + N, (expect.*member).begin());
  });
  B::ForEachSampleArray([&](const char* name, auto member, B::Rows rows, double) {
    fits = fits && SequenceOf(r, name, expect.*member)->_length ==
                       static_cast<uint32_t>((rows == B::Rows::kSteps ? T : T + 1) * N);
  });
  if (!fits) throw InputError(who + "its buffer does not have the ordered layout");
  B& b = out.buffer;
  b.Allocate(T, N, W, H, critic_channels, job.options.chunk_length, recurrent);
  B::ForEachColumnArray([&](const char* name, auto member) { b.*member = Vec<int>(*IntSequence(r, name)); });
  B::ForEachSampleArray([&](const char* name, auto member, B::Rows, double) {
    using V = typename std::decay_t<decltype(b.*member)>::value_type;
    b.*member = Vec<V>(*SequenceOf(r, name, b.*member));
  });
  // The critic's planes first: the actor's may be its first channels.
  const size_t cells = static_cast<size_t>(T) * N * W * H;
  if (!UnpackPlanes(r.critic_obs_encoding, r.critic_obs._buffer, r.critic_obs._length, cells * critic_channels,
                    b.critic_obs))
    throw InputError(who + "its observation planes do not unpack");
  const int channels = r.channels;
  if (r.obs_encoding == kFromCritic) {
    if (channels > critic_channels || r.obs._length != 0) throw InputError(who + "its observation planes do not unpack");
    for (size_t c = 0; c < cells; ++c)
      std::copy_n(b.critic_obs.data() + c * critic_channels, channels, b.obs.data() + c * channels);
  } else if (!UnpackPlanes(r.obs_encoding, r.obs._buffer, r.obs._length, cells * channels, b.obs)) {
    throw InputError(who + "its observation planes do not unpack");
  }
  B::ForEachHidden([&](const char*, auto member) {
    const bool actor = member == &B::h_actor;
    const dds_sequence_float& seq = actor ? r.h_actor : r.h_critic;
    const int hidden = actor ? r.hidden_actor : r.hidden_critic;
    for (size_t c = 0; c < (b.*member).size(); ++c) {
      (b.*member)[c].Resize({N, hidden});
      std::copy_n(seq._buffer + c * N * hidden, static_cast<size_t>(N) * hidden, (b.*member)[c].data());
    }
  });
  for (int x : b.actions)
    if (x < 0 || x > 5) throw InputError(who + "an action out of range");
  return out;
}

}  // namespace goat::training::remote
