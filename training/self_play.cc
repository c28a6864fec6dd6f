#include "training/self_play.h"

#include "game/check.h"
#include "game/encodings.h"

namespace goat::training {
namespace ov = goat::overcooked;

namespace {
constexpr int kCriticPlanes = 2 * static_cast<int>(ov::kLosslessChannels);
}  // namespace

SelfPlayTrainer::SelfPlayTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed)
    : MappoTrainer(config, layout, seed, "sp", kCriticPlanes) {}

IterationStats SelfPlayTrainer::Iterate() {
  return IterateWith({}, {}, [&](Rng& rng) {
    EpisodePlan plan;
    if (config_.random_start) plan.starts = RandomStarts(layout_, config_.envs, rng);
    plan.seats.assign(config_.envs, {kLearner, kLearner});
    return plan;
  });
}

PoolTrainer::PoolTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed,
                         std::vector<std::shared_ptr<PartnerPolicy>> pool, const PoolOptions& options)
    : MappoTrainer(config, layout, seed, options.algorithm, kCriticPlanes + (options.id_planes ? 2 : 0)),
      pool_members_(std::move(pool)) {
  if (pool_members_.empty()) throw InputError("a pool trainer needs at least one partner");
  const int n = static_cast<int>(pool_members_.size());
  for (int k = 0; k < n; ++k) {
    if (!pool_members_[k]) throw InputError("pool member " + std::to_string(k) + " is missing");
    if (pool_members_[k]->z_dim() > 0) throw InputError("pool member " + pool_members_[k]->name() + " needs a latent");
    // Checks the member against the layout now rather than at the first rollout.
    pool_members_[k]->Begin(layout_, {0}, {});
    if (options.id_planes) id_planes_.push_back(static_cast<float>(k + 1) / static_cast<float>(n));
  }
}

IterationStats PoolTrainer::Iterate() {
  std::vector<PartnerPolicy*> partners;
  for (auto& p : pool_members_) partners.push_back(p.get());
  const uint32_t n = static_cast<uint32_t>(pool_members_.size());
  return IterateWith(partners, id_planes_, [&](Rng& rng) {
    EpisodePlan plan;
    if (config_.random_start) plan.starts = RandomStarts(layout_, config_.envs, rng);
    plan.seats.resize(config_.envs);
    for (int e = 0; e < config_.envs; ++e) {
      // An ordered pair drawn uniformly: the member (no draw for a pool of one), then the seat.
      const int member = n > 1 ? static_cast<int>(rng.Below(n)) : 0;
      const int seat = static_cast<int>(rng.Below(2));
      plan.seats[e][seat] = kLearner;
      plan.seats[e][1 - seat] = member;
    }
    return plan;
  });
}

}  // namespace goat::training
