#include "training/shards.h"

#include <algorithm>
#include <string_view>

#include "game/check.h"

namespace goat::training {

std::vector<ShardOrder> SplitPlan(const EpisodePlan& plan, int shards, Rng& rng) {
  const int E = static_cast<int>(plan.seats.size());
  if (shards < 1 || E % shards != 0)
    throw InputError("rollout_shards " + std::to_string(shards) + " must divide the " + std::to_string(E) +
                     " environments");
  const int n = E / shards;
  std::vector<ShardOrder> orders(shards);
  for (int k = 0; k < shards; ++k) {
    ShardOrder& o = orders[k];
    o.index = k;
    o.begin = k * n;
    o.seed = rng.Next();
    o.plan.seats.assign(plan.seats.begin() + o.begin, plan.seats.begin() + o.begin + n);
    if (!plan.z.empty()) o.plan.z.assign(plan.z.begin() + o.begin, plan.z.begin() + o.begin + n);
    if (!plan.starts.empty()) o.plan.starts.assign(plan.starts.begin() + o.begin, plan.starts.begin() + o.begin + n);
  }
  return orders;
}

ShardOutput RunShard(RolloutEngine& engine, const ShardOrder& order, const std::vector<PartnerPolicy*>& partners,
                     const LearnerNets* learner, const RolloutOptions& options) {
  ShardOutput out;
  Rng rng(order.seed);
  out.result = engine.Run(order.plan, partners, learner, &out.buffer, options, rng);
  return out;
}

RolloutResult MergeShards(std::vector<ShardOutput>& outputs, const std::vector<ShardOrder>& orders,
                          TrajectoryBuffer* buffer) {
  GOAT_CHECK(outputs.size() == orders.size(), "MergeShards: one output per order");
  RolloutResult r;
  int E = 0, N = 0, T = 0;
  const TrajectoryBuffer* first = nullptr;
  for (size_t k = 0; k < outputs.size(); ++k) {
    const RolloutResult& s = outputs[k].result;
    if (static_cast<int>(s.envs.size()) != static_cast<int>(orders[k].plan.seats.size()))
      throw InputError("rollout shard " + std::to_string(k) + ": " + std::to_string(s.envs.size()) +
                       " environments returned, " + std::to_string(orders[k].plan.seats.size()) + " ordered");
    r.envs.insert(r.envs.end(), s.envs.begin(), s.envs.end());
    r.inference_s += s.inference_s;
    r.env_steps += s.env_steps;
    E += static_cast<int>(s.envs.size());
    const TrajectoryBuffer& b = outputs[k].buffer;
    if (b.N == 0) continue;
    if (first && (b.T != first->T || b.chunk_length != first->chunk_length ||
                  b.obs.shape() != std::vector<int>{b.T * b.N, first->obs.dim(1), first->obs.dim(2), first->obs.dim(3)} ||
                  b.critic_obs.dim(3) != first->critic_obs.dim(3) || b.h_actor.size() != first->h_actor.size()))
      throw InputError("rollout shard " + std::to_string(k) + ": its buffer's layout differs from shard 0's");
    if (!first) first = &b;
    N += b.N;
    T = b.T;
  }
  // Recorded joint actions: [T][E][2], interleaved by step.
  if (!outputs.empty() && !outputs[0].result.actions.empty()) {
    const size_t steps = outputs[0].result.actions.size() / (2 * outputs[0].result.envs.size());
    r.actions.reserve(steps * E * 2);
    for (size_t t = 0; t < steps; ++t)
      for (const ShardOutput& o : outputs) {
        const size_t w = o.result.envs.size() * 2;
        r.actions.insert(r.actions.end(), o.result.actions.begin() + t * w, o.result.actions.begin() + (t + 1) * w);
      }
  }
  if (!buffer || N == 0) return r;
  const int W = first->obs.dim(1), H = first->obs.dim(2), C = first->critic_obs.dim(3);
  buffer->Allocate(T, N, W, H, C, first->chunk_length, !first->h_actor.empty());
  using B = TrajectoryBuffer;
  B::ForEachColumnArray([&](const char*, auto member) { (buffer->*member).clear(); });
  const size_t ob = static_cast<size_t>(first->obs.size() / (static_cast<int64_t>(T) * first->N));
  const size_t cb = static_cast<size_t>(first->critic_obs.size() / (static_cast<int64_t>(T) * first->N));
  int col = 0;
  for (size_t k = 0; k < outputs.size(); ++k) {
    const B& b = outputs[k].buffer;
    if (b.N == 0) continue;
    // Environment indices become the whole rollout's; seats and partners stay.
    B::ForEachColumnArray([&](const char* name, auto member) {
      const int shift = std::string_view(name) == "env" ? orders[k].begin : 0;
      for (int n = 0; n < b.N; ++n) (buffer->*member).push_back((b.*member)[n] + shift);
    });
    B::ForEachSampleArray([&](const char*, auto member, B::Rows rows, double) {
      for (int t = 0; t < b.RowsOf(rows); ++t)
        std::copy_n((b.*member).begin() + static_cast<size_t>(t) * b.N, b.N,
                    (buffer->*member).begin() + static_cast<size_t>(t) * N + col);
    });
    B::ForEachPlanes([&](const char*, auto member) {
      const size_t cell = member == &B::obs ? ob : cb;
      for (int t = 0; t < T; ++t)
        std::copy_n((b.*member).data() + static_cast<size_t>(t) * b.N * cell, b.N * cell,
                    (buffer->*member).data() + (static_cast<size_t>(t) * N + col) * cell);
    });
    B::ForEachHidden([&](const char*, auto member) {
      for (size_t c = 0; c < (b.*member).size(); ++c) {
        const nn::Tensor& src = (b.*member)[c];
        nn::Tensor& dst = (buffer->*member)[c];
        const int hidden = src.dim(1);
        if (dst.size() == 0) dst.Resize({N, hidden});
        std::copy_n(src.data(), static_cast<size_t>(b.N) * hidden, dst.data() + static_cast<size_t>(col) * hidden);
      }
    });
    col += b.N;
  }
  return r;
}

std::vector<ShardOutput> LocalCollector::Collect(const CollectJob& job) {
  std::vector<ShardOutput> out;
  out.reserve(job.orders.size());
  const LearnerNets nets{job.actor ? job.actor->recurrent() : nullptr, job.critic};
  const LearnerNets* learner = job.actor ? &nets : nullptr;
  for (const ShardOrder& o : job.orders) {
    const int n = static_cast<int>(o.plan.seats.size());
    auto& engine = engines_[n];
    if (!engine || &engine->layout() != job.layout || engine->horizon() != job.horizon)
      engine = std::make_unique<RolloutEngine>(*job.layout, n, job.horizon, pool_);
    out.push_back(RunShard(*engine, o, job.partners, learner, job.options));
  }
  return out;
}

}  // namespace goat::training
