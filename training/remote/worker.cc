#include "training/remote/worker.h"

#include <memory>
#include <nlohmann/json.hpp>
#include <tuple>

#include "agents/nn/safetensors.h"
#include "dds/entities.h"
#include "game/check.h"
#include "game/literal.h"
#include "game/state_json.h"
#include "training/latent.h"
#include "training/remote/weights.h"

namespace goat::training::remote {

namespace ov = goat::overcooked;
using nlohmann::json;

RolloutHandler MakeRolloutHandler(int threads) {
  struct Learner {
    uint64_t version = 0;
    std::unique_ptr<agents::ActorNetwork> actor;
    std::unique_ptr<agents::RecurrentNet> critic;
  };
  struct State {
    std::unique_ptr<ThreadPool> pool;
    std::map<std::pair<std::string, bool>, std::unique_ptr<ov::Layout>> layouts;
    std::map<std::tuple<const ov::Layout*, int, int>, std::unique_ptr<RolloutEngine>> engines;
    std::map<std::string, Learner> learners;  // by key: the newest version
    std::map<std::pair<std::string, uint64_t>, std::shared_ptr<PartnerPolicy>> partners;
  };
  auto st = std::make_shared<State>();
  st->pool = std::make_unique<ThreadPool>(std::max(1, threads));
  return [st](const WorkOrder& w, const WeightsLookup& weights) -> WorkDone {
    const OrderAddress& o = w.address;
    if (!ov::BundledLayoutText(w.layout)) throw InputError("unknown layout " + w.layout);
    auto& L = st->layouts[{w.layout, w.old_dynamics}];
    if (!L) L = std::make_unique<ov::Layout>(ov::Layout::Load(w.layout, ov::LayoutOptions{w.old_dynamics}));
    if (L->num_players() != 2) throw InputError("rollouts need a two-player layout");
    // The learner of this version (none: no learner seat).
    Learner none;
    if (st->learners.size() > 16 && !st->learners.count(o.policy)) st->learners.clear();
    Learner& learner = o.policy.empty() ? none : st->learners[o.policy];
    if (!o.policy.empty() && (!learner.actor || learner.version != o.policy_version)) {
      const Weights* lw = weights(o.policy, o.policy_version);
      if (!lw) throw InputError("no weights " + o.policy + " version " + std::to_string(o.policy_version));
      const json cfg = json::parse(lw->config_json);
      const std::string actor_cfg = cfg.at("actor").get<std::string>();
      auto actor = std::make_unique<agents::ActorNetwork>(
          agents::ParseCheckpointConfig(ParseLiteral(actor_cfg, Syntax::kJson, "weights"), "weights"));
      auto critic = std::make_unique<agents::RecurrentNet>(ParseNetConfig(cfg.at("critic")));
      const nn::SafetensorsFile f = nn::ParseSafetensors(lw->safetensors, "weights " + o.policy);
      actor->module().LoadState(Unprefixed(f.tensors, "actor."));
      critic->LoadState(Unprefixed(f.tensors, "critic."));
      if (!actor->recurrent()) throw InputError("the learner must be a recurrent or feed-forward CNN actor");
      learner.actor = std::move(actor);
      learner.critic = std::move(critic);
      learner.version = o.policy_version;
    }
    // The partners.
    std::vector<std::shared_ptr<PartnerPolicy>> held;
    std::vector<PartnerPolicy*> partners;
    for (const goat_dds_PartnerSpec& spec : w.partners) {
      const std::string kind = dds::Str(spec.kind), key = dds::Str(spec.spec), name = dds::Str(spec.name);
      if (st->partners.size() > 256) st->partners.clear();  // a long-lived worker serves many runs
      auto& slot = st->partners[{kind + ":" + key, kind == "scripted" ? 0 : spec.version}];
      if (!slot) {
        if (kind == "scripted") {
          slot = std::make_shared<ScriptedPartner>(key);
        } else {
          const Weights* pw = weights(key, spec.version);
          if (!pw) throw InputError("no weights " + key + " version " + std::to_string(spec.version));
          auto actor = std::make_shared<agents::ActorNetwork>(
              agents::ParseCheckpointConfig(ParseLiteral(pw->config_json, Syntax::kJson, "weights"), "weights"));
          actor->module().LoadState(Unprefixed(nn::ParseSafetensors(pw->safetensors, "weights " + key).tensors, "actor."));
          if (kind == "network") {
            slot = std::make_shared<NetworkPartner>(actor, name);
          } else {
            if (!actor->latent()) throw InputError("partner " + name + ": not a latent decoder");
            const std::vector<float> z = actor->config().z;
            auto dec = std::make_shared<LatentActorDecoder>(
                std::shared_ptr<agents::LatentRecurrentActor>(actor, actor->latent()), static_cast<int>(z.size()));
            if (kind == "latent")
              slot = std::make_shared<LatentPartner>(dec, name);
            else
              slot = std::make_shared<FixedLatentPartner>(dec, z, name);
          }
        }
      }
      held.push_back(slot);
      partners.push_back(slot.get());
    }
    // The shard.
    ShardOrder order = w.order;
    for (const auto& s : w.starts) order.plan.starts.push_back(ov::StateFromJson(*L, s, "order start"));
    const int env_count = static_cast<int>(order.plan.seats.size());
    if (st->engines.size() > 16 && !st->engines.count({L.get(), env_count, w.steps})) st->engines.clear();
    auto& engine = st->engines[{L.get(), env_count, w.steps}];
    if (!engine) engine = std::make_unique<RolloutEngine>(*L, env_count, w.steps, st->pool.get());
    const LearnerNets nets{learner.actor ? learner.actor->recurrent() : nullptr, learner.critic.get()};
    WorkDone done;
    done.output = RunShard(*engine, order, partners, learner.actor ? &nets : nullptr, w.options);
    done.width = L->width();
    done.height = L->height();
    return done;
  };
}

}  // namespace goat::training::remote
