#include "cli/dds_rollouts.h"

#include <algorithm>
#include <chrono>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "agents/nn/gemm.h"
#include "agents/nn/safetensors.h"
#include "game/check.h"
#include "game/literal.h"
#include "game/state_json.h"
#include "server/core/limits.h"

namespace goat::cli {

namespace ov = goat::overcooked;
using nlohmann::json;

namespace {

using Clock = std::chrono::steady_clock;

json NetConfigJson(const agents::NetConfig& c) {
  return {{"width", c.width},     {"height", c.height},       {"channels", c.channels},
          {"hidden", c.hidden},   {"outputs", c.outputs},     {"recurrent", c.recurrent},
          {"head_gain", c.head_gain}, {"conv", {c.conv[0], c.conv[1], c.conv[2]}}};
}

agents::NetConfig ParseNetConfig(const json& j) {
  agents::NetConfig c;
  c.width = j.at("width").get<int>();
  c.height = j.at("height").get<int>();
  c.channels = j.at("channels").get<int>();
  c.hidden = j.at("hidden").get<int>();
  c.outputs = j.at("outputs").get<int>();
  c.recurrent = j.at("recurrent").get<bool>();
  c.head_gain = j.at("head_gain").get<float>();
  for (int i = 0; i < 3; ++i) c.conv[i] = j.at("conv").at(i).get<int>();
  if (c.width < 1 || c.height < 1 || c.width > 64 || c.height > 64 || c.channels < 1 || c.channels > 512 ||
      c.hidden < 1 || c.hidden > 4096 || c.outputs < 1 || c.outputs > 64)
    throw InputError("critic configuration out of range");
  return c;
}

std::map<std::string, nn::Tensor> Prefixed(nn::Module& m, const std::string& prefix) {
  std::map<std::string, nn::Tensor> out;
  for (auto& [name, t] : m.State()) out[prefix + name] = t;
  return out;
}

std::map<std::string, nn::Tensor> Unprefixed(const std::map<std::string, nn::Tensor>& all, const std::string& prefix) {
  std::map<std::string, nn::Tensor> out;
  for (const auto& [name, t] : all)
    if (name.rfind(prefix, 0) == 0) out[name.substr(prefix.size())] = t;
  return out;
}

// A worker's result → the trainer's shard output, checked against what was ordered (the columns
// the plan's learner seats give, the episode length, the layout's size, the networks' sizes)
// before its planes are unpacked. Throws InputError naming what differs.
training::ShardOutput ToShard(dds::ResultMsg& r, const training::ShardOrder& order, const training::CollectJob& job) {
  const std::string who = "worker " + r.worker + ", shard " + std::to_string(order.index) + ": ";
  const int E = static_cast<int>(order.plan.seats.size());
  std::vector<int> env, seat, partner;
  for (int e = 0; e < E; ++e)
    for (int s = 0; s < 2; ++s)
      if (order.plan.seats[e][s] == training::kLearner) {
        env.push_back(e);
        seat.push_back(s);
        const int other = order.plan.seats[e][1 - s];
        partner.push_back(other == training::kLearner ? training::kSelfPartner : other);
      }
  const int N = static_cast<int>(env.size());
  if (static_cast<int>(r.outcomes.size()) != E)
    throw InputError(who + std::to_string(r.outcomes.size()) + " environments returned, " + std::to_string(E) + " ordered");
  training::ShardOutput out;
  for (int e = 0; e < E; ++e) {
    const dds::OutcomeMsg& o = r.outcomes[e];
    if (o.seat0 != order.plan.seats[e][0] || o.seat1 != order.plan.seats[e][1])
      throw InputError(who + "environment " + std::to_string(e) + " was played with other seats");
    training::EnvOutcome x;
    x.seats = {o.seat0, o.seat1};
    x.sparse = o.sparse;
    x.shaped = {o.shaped0, o.shaped1};
    x.deliveries = o.deliveries;
    x.delivered = {o.delivered0, o.delivered1};
    x.potted = {o.potted0, o.potted1};
    out.result.envs.push_back(x);
  }
  const size_t joint = job.options.record_actions ? static_cast<size_t>(job.horizon) * E * 2 : 0;
  if (r.joint_actions.size() != joint) throw InputError(who + "recorded actions of the wrong length");
  out.result.inference_s = r.inference_s;
  out.result.env_steps = r.env_steps;
  out.result.actions = std::move(r.joint_actions);
  if (r.columns != N) throw InputError(who + std::to_string(r.columns) + " columns, the plan has " + std::to_string(N));
  if (N == 0) return out;
  const int critic_channels = job.critic ? job.critic->config().channels : 0;
  const int hidden_actor = job.actor ? job.actor->config().hidden : 0;
  const int hidden_critic = job.critic ? job.critic->config().hidden : 0;
  if (r.steps != job.horizon || r.chunk_length != job.options.chunk_length || r.width != job.layout->width() ||
      r.height != job.layout->height() || r.channels != static_cast<int>(ov::kLosslessChannels) ||
      r.critic_channels != critic_channels || r.env != env || r.seat != seat || r.partner != partner ||
      (job.options.recurrent && (r.hidden_actor != hidden_actor || r.hidden_critic != hidden_critic ||
                                 r.h_actor.empty())) ||
      (!job.options.recurrent && !r.h_actor.empty()))
    throw InputError(who + "its buffer does not have the ordered layout");
  training::TrajectoryBuffer& b = out.buffer;
  const int T = r.steps;
  b.Allocate(T, N, r.width, r.height, r.critic_channels, r.chunk_length, !r.h_actor.empty());
  if (!dds::UnpackObservations(r, b.obs, b.critic_obs)) throw InputError(who + "its observation planes do not unpack");
  b.env = r.env;
  b.seat = r.seat;
  b.partner = r.partner;
  b.actions = r.actions;
  b.log_probs = r.log_probs;
  b.values = r.values;
  b.rewards = r.rewards;
  b.next_mask = r.next_mask;
  b.start_mask = r.start_mask;
  for (size_t c = 0; c < b.h_actor.size(); ++c) {
    b.h_actor[c].Resize({N, r.hidden_actor});
    std::copy_n(r.h_actor.begin() + static_cast<long>(c * N * r.hidden_actor), N * r.hidden_actor, b.h_actor[c].data());
    b.h_critic[c].Resize({N, r.hidden_critic});
    std::copy_n(r.h_critic.begin() + static_cast<long>(c * N * r.hidden_critic), N * r.hidden_critic,
                b.h_critic[c].data());
  }
  for (int a : b.actions)
    if (a < 0 || a > 5) throw InputError(who + "an action out of range");
  return out;
}

// The shard output → a result message (the worker side).
dds::ResultMsg FromShard(training::ShardOutput& s, const ov::Layout& layout) {
  dds::ResultMsg r;
  for (const auto& e : s.result.envs)
    r.outcomes.push_back({e.seats[0], e.seats[1], e.sparse, e.shaped[0], e.shaped[1], e.deliveries, e.delivered[0],
                          e.delivered[1], e.potted[0], e.potted[1]});
  r.inference_s = s.result.inference_s;
  r.env_steps = s.result.env_steps;
  r.joint_actions = s.result.actions;
  training::TrajectoryBuffer& b = s.buffer;
  r.steps = b.T > 0 ? b.T : 1;
  r.chunk_length = b.T > 0 ? b.chunk_length : 1;
  r.columns = b.N;
  r.width = layout.width();
  r.height = layout.height();
  r.channels = static_cast<int>(ov::kLosslessChannels);
  r.critic_channels = b.N > 0 ? b.critic_obs.dim(3) : 2 * r.channels;
  if (b.N == 0) return r;
  r.env = b.env;
  r.seat = b.seat;
  r.partner = b.partner;
  r.obs = std::move(s.buffer.obs);
  r.critic_obs = std::move(s.buffer.critic_obs);
  r.actions = b.actions;
  r.log_probs = b.log_probs;
  r.values = b.values;
  r.rewards = b.rewards;
  r.next_mask = b.next_mask;
  r.start_mask = b.start_mask;
  if (!b.h_actor.empty()) {
    r.hidden_actor = b.h_actor[0].dim(1);
    r.hidden_critic = b.h_critic[0].dim(1);
    for (size_t c = 0; c < b.h_actor.size(); ++c) {
      r.h_actor.insert(r.h_actor.end(), b.h_actor[c].data(), b.h_actor[c].data() + b.h_actor[c].size());
      r.h_critic.insert(r.h_critic.end(), b.h_critic[c].data(), b.h_critic[c].data() + b.h_critic[c].size());
    }
  }
  return r;
}

}  // namespace

// ---- trainer side ----

DdsCollector::DdsCollector(dds::Domain& domain, DdsCollectorOptions options)
    : client_(domain, "train-" + server::RandomHex128().substr(0, 16)), options_(std::move(options)) {
  if (options_.workers < 1) throw InputError("--workers dds:N: N must be at least 1");
}

dds::PartnerSpecMsg DdsCollector::Describe(training::PartnerPolicy* p) {
  auto it = partners_.find(p);
  if (it != partners_.end()) return it->second;
  dds::PartnerSpecMsg spec;
  spec.name = p->name();
  if (auto* net = dynamic_cast<training::NetworkPartner*>(p)) {
    spec.kind = "network";
    spec.spec = client_.run() + "/partner/" + std::to_string(partner_keys_++);
    spec.version = 1;
    dds::WeightsMsg w;
    w.key = spec.spec;
    w.version = spec.version;
    w.config_json = agents::CheckpointConfigJson(net->actor().config());
    w.safetensors = nn::SerializeSafetensors(Prefixed(net->actor().module(), "actor."), {});
    client_.Publish(w);
  } else if (auto* lat = dynamic_cast<training::LatentPartner*>(p); lat || dynamic_cast<training::FixedLatentPartner*>(p)) {
    // The VAE decoder, rebuilt on the worker from its architecture (per-seat z in the orders, or
    // the fixed z of a decoded partner in the config).
    auto* fixed = dynamic_cast<training::FixedLatentPartner*>(p);
    auto* dec = dynamic_cast<training::LatentActorDecoder*>((lat ? lat->decoder() : fixed->decoder()).get());
    if (!dec || !dec->architecture())
      throw InputError("partner " + p->name() + ": its decoder's architecture is unknown, so no worker can rebuild it");
    agents::CheckpointConfig c = *dec->architecture();
    if (fixed) c.z = fixed->z();
    spec.kind = fixed ? "latent_fixed" : "latent";
    spec.spec = client_.run() + "/partner/" + std::to_string(partner_keys_++);
    spec.version = 1;
    dds::WeightsMsg w;
    w.key = spec.spec;
    w.version = spec.version;
    w.config_json = agents::CheckpointConfigJson(c);
    w.safetensors = nn::SerializeSafetensors(Prefixed(dec->net(), "actor."), {});
    client_.Publish(w);
  } else if (dynamic_cast<training::ScriptedPartner*>(p)) {
    spec.kind = "scripted";
    spec.spec = p->name();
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

std::vector<training::ShardOutput> DdsCollector::Collect(const training::CollectJob& job) {
  if (!job.layout || (job.actor != nullptr) != (job.critic != nullptr))
    throw InputError("rollout job: no layout, or an actor without a critic");
  const int K = static_cast<int>(job.orders.size());
  const uint64_t number = ++jobs_;
  // The learner's weights of this version (once per version).
  dds::WeightsMsg w;
  w.key = client_.run() + "/learner";
  w.version = job.policy_version;
  if (job.actor && (!published_ || *published_ != job.policy_version)) {
    w.config_json = json{{"actor", agents::CheckpointConfigJson(job.actor->config())},
                         {"critic", NetConfigJson(job.critic->config())}}
                        .dump();
    std::map<std::string, nn::Tensor> tensors = Prefixed(job.actor->module(), "actor.");
    for (auto& [name, t] : Prefixed(*job.critic, "critic.")) tensors[name] = t;
    w.safetensors = nn::SerializeSafetensors(tensors, {});
    client_.Publish(w);
    published_ = job.policy_version;
  }
  std::vector<dds::PartnerSpecMsg> partners;
  for (size_t k = 0; k < job.partners.size(); ++k) partners.push_back(Describe(job.partners[k]));
  std::vector<dds::OrderMsg> orders(K);
  for (int k = 0; k < K; ++k) {
    const training::ShardOrder& s = job.orders[k];
    dds::OrderMsg& o = orders[k];
    o.run = client_.run();
    o.shard = k;
    o.job = number;
    o.layout = job.layout->name();
    o.old_dynamics = job.layout->old_dynamics();
    o.steps = job.horizon;
    o.env_count = static_cast<int>(s.plan.seats.size());
    o.env_begin = s.begin;
    o.seed = s.seed;
    o.policy = job.actor ? w.key : "";  // none: no learner seat
    o.policy_version = w.version;
    o.partners = partners;
    for (const auto& seats : s.plan.seats) o.seats.insert(o.seats.end(), seats.begin(), seats.end());
    if (!s.plan.z.empty()) {
      // Seats without a latent (the learner's, a network partner's) travel as zeros: only latent
      // policies read their seat's z.
      for (const auto& pair : s.plan.z)
        for (const auto& z : pair) o.z_dim = std::max(o.z_dim, static_cast<int>(z.size()));
      for (const auto& pair : s.plan.z)
        for (const auto& z : pair) {
          if (!z.empty() && static_cast<int>(z.size()) != o.z_dim)
            throw InputError("rollout plan: latents of unequal length");
          o.z.insert(o.z.end(), z.begin(), z.end());
          o.z.insert(o.z.end(), o.z_dim - z.size(), 0.f);
        }
    }
    for (const auto& st : s.plan.starts) o.starts.push_back(ov::StateToJson(*job.layout, st));
    o.shaping_factor = job.options.shaping_factor;
    o.placement_bonus = job.options.placement_bonus;
    o.id_planes = job.options.id_planes;
    o.chunk_length = job.options.chunk_length;
    o.recurrent = job.options.recurrent;
    o.record_actions = job.options.record_actions;
  }
  if (!waited_) {
    WaitForWorkers();
    waited_ = true;
  }

  client_.set_job(number);
  std::vector<training::ShardOutput> outputs(K);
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
      client_.Send(orders[k]);
      ++stats_.orders;
      ++best->second;
    }
    for (dds::ResultMsg& r : client_.Take(100000)) {
      if (r.job != number || r.shard < 0 || r.shard >= K || done[r.shard]) continue;
      // A failed or unusable result: another attempt (elsewhere if another worker is up), and the
      // run stops with the error after the third failure of one shard.
      std::string error = r.error;
      if (error.empty()) {
        try {
          outputs[r.shard] = ToShard(r, job.orders[r.shard], job);
        } catch (const std::exception& e) {
          error = e.what();
        }
      }
      if (!error.empty()) {
        if (++failures[r.shard] >= 3)
          throw InputError("rollout shard " + std::to_string(r.shard) + " failed 3 times; last: " + error);
        if (assigned[r.shard] == r.worker || assigned[r.shard].empty()) {
          std::erase(queue, r.shard);
          reissue(r.shard, "result of worker " + r.worker + " unusable (" + error + ")");
        }
        continue;
      }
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

// ---- worker side ----

dds::RolloutHandler MakeRolloutHandler(int threads) {
  struct Learner {
    uint64_t version = 0;
    std::unique_ptr<agents::ActorNetwork> actor;
    std::unique_ptr<agents::RecurrentNet> critic;
  };
  struct State {
    std::unique_ptr<ThreadPool> pool;
    std::map<std::pair<std::string, bool>, std::unique_ptr<ov::Layout>> layouts;
    std::map<std::tuple<const ov::Layout*, int, int>, std::unique_ptr<training::RolloutEngine>> engines;
    std::map<std::string, Learner> learners;  // by key: the newest version
    std::map<std::pair<std::string, uint64_t>, std::shared_ptr<training::PartnerPolicy>> partners;
  };
  auto st = std::make_shared<State>();
  st->pool = std::make_unique<ThreadPool>(std::max(1, threads));
  return [st](const dds::OrderMsg& o, const dds::WeightsLookup& weights) -> dds::ResultMsg {
    const auto t0 = Clock::now();
    if (!ov::BundledLayoutText(o.layout)) throw InputError("unknown layout " + o.layout);
    auto& L = st->layouts[{o.layout, o.old_dynamics}];
    if (!L) L = std::make_unique<ov::Layout>(ov::Layout::Load(o.layout, ov::LayoutOptions{o.old_dynamics}));
    if (L->num_players() != 2) throw InputError("rollouts need a two-player layout");
    // The learner of this version (none: no learner seat).
    Learner none;
    if (st->learners.size() > 16 && !st->learners.count(o.policy)) st->learners.clear();
    Learner& learner = o.policy.empty() ? none : st->learners[o.policy];
    if (!o.policy.empty() && (!learner.actor || learner.version != o.policy_version)) {
      const dds::WeightsMsg* w = weights(o.policy, o.policy_version);
      if (!w) throw InputError("no weights " + o.policy + " version " + std::to_string(o.policy_version));
      const json cfg = json::parse(w->config_json);
      const std::string actor_cfg = cfg.at("actor").get<std::string>();
      auto actor = std::make_unique<agents::ActorNetwork>(
          agents::ParseCheckpointConfig(ParseLiteral(actor_cfg, Syntax::kJson, "weights"), "weights"));
      auto critic = std::make_unique<agents::RecurrentNet>(ParseNetConfig(cfg.at("critic")));
      const nn::SafetensorsFile f = nn::ParseSafetensors(w->safetensors, "weights " + o.policy);
      actor->module().LoadState(Unprefixed(f.tensors, "actor."));
      critic->LoadState(Unprefixed(f.tensors, "critic."));
      if (!actor->recurrent()) throw InputError("the learner must be a recurrent or feed-forward CNN actor");
      learner.actor = std::move(actor);
      learner.critic = std::move(critic);
      learner.version = o.policy_version;
    }
    // The partners.
    std::vector<std::shared_ptr<training::PartnerPolicy>> held;
    std::vector<training::PartnerPolicy*> partners;
    for (const auto& p : o.partners) {
      if (st->partners.size() > 256) st->partners.clear();  // a long-lived worker serves many runs
      auto& slot = st->partners[{p.kind + ":" + p.spec, p.kind == "scripted" ? 0 : p.version}];
      if (!slot) {
        if (p.kind == "scripted") {
          slot = std::make_shared<training::ScriptedPartner>(p.spec);
        } else {
          const dds::WeightsMsg* w = weights(p.spec, p.version);
          if (!w) throw InputError("no weights " + p.spec + " version " + std::to_string(p.version));
          auto actor = std::make_shared<agents::ActorNetwork>(
              agents::ParseCheckpointConfig(ParseLiteral(w->config_json, Syntax::kJson, "weights"), "weights"));
          actor->module().LoadState(Unprefixed(nn::ParseSafetensors(w->safetensors, "weights " + p.spec).tensors, "actor."));
          if (p.kind == "network") {
            slot = std::make_shared<training::NetworkPartner>(actor, p.name);
          } else {
            if (!actor->latent()) throw InputError("partner " + p.name + ": not a latent decoder");
            const std::vector<float> z = actor->config().z;
            auto dec = std::make_shared<training::LatentActorDecoder>(
                std::shared_ptr<agents::LatentRecurrentActor>(actor, actor->latent()), static_cast<int>(z.size()));
            if (p.kind == "latent")
              slot = std::make_shared<training::LatentPartner>(dec, p.name);
            else
              slot = std::make_shared<training::FixedLatentPartner>(dec, z, p.name);
          }
        }
      }
      held.push_back(slot);
      partners.push_back(slot.get());
    }
    // The shard.
    training::ShardOrder order;
    order.index = o.shard;
    order.begin = o.env_begin;
    order.seed = o.seed;
    order.plan.seats.resize(o.env_count);
    for (int e = 0; e < o.env_count; ++e) order.plan.seats[e] = {o.seats[2 * e], o.seats[2 * e + 1]};
    if (!o.z.empty()) {
      order.plan.z.resize(o.env_count);
      for (int e = 0; e < o.env_count; ++e)
        for (int s = 0; s < 2; ++s) {
          const auto from = o.z.begin() + static_cast<long>((2 * e + s) * o.z_dim);
          order.plan.z[e][s].assign(from, from + o.z_dim);
        }
    }
    for (const auto& s : o.starts) order.plan.starts.push_back(ov::StateFromJson(*L, s, "order start"));
    training::RolloutOptions ro;
    ro.shaping_factor = o.shaping_factor;
    ro.placement_bonus = o.placement_bonus;
    ro.id_planes = o.id_planes;
    ro.chunk_length = o.chunk_length;
    ro.recurrent = o.recurrent;
    ro.record_actions = o.record_actions;
    if (st->engines.size() > 16 && !st->engines.count({L.get(), o.env_count, o.steps})) st->engines.clear();
    auto& engine = st->engines[{L.get(), o.env_count, o.steps}];
    if (!engine) engine = std::make_unique<training::RolloutEngine>(*L, o.env_count, o.steps, st->pool.get());
    const training::LearnerNets nets{learner.actor ? learner.actor->recurrent() : nullptr, learner.critic.get()};
    training::ShardOutput out = training::RunShard(*engine, order, partners, learner.actor ? &nets : nullptr, ro);
    dds::ResultMsg r = FromShard(out, *L);
    r.compute_s = std::chrono::duration<double>(Clock::now() - t0).count();
    return r;
  };
}

}  // namespace goat::cli
