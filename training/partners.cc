#include "training/partners.h"

#include "agents/nn/heads.h"
#include "game/check.h"

namespace goat::training {

namespace {

struct HiddenGroup : PartnerGroup {
  nn::Tensor h;  // [rows, hidden]
};

struct LatentGroup : PartnerGroup {
  nn::Tensor h, z;
};

struct ScriptedGroup : PartnerGroup {
  std::vector<std::unique_ptr<agents::Agent>> agents;
};

void Sample(const nn::Tensor& logits, nn::Tensor& logp, int rows, Rng& rng, int* actions) {
  nn::MaskedLogSoftmax(logits, nullptr, logp);
  for (int r = 0; r < rows; ++r) actions[r] = nn::SampleCategorical(logp.data() + r * 6, 6, rng);
}

}  // namespace

NetworkPartner::NetworkPartner(std::shared_ptr<agents::ActorNetwork> actor, std::string name)
    : actor_(std::move(actor)), name_(std::move(name)) {
  GOAT_CHECK(actor_ != nullptr, "NetworkPartner: no network");
}

Observation NetworkPartner::observation() const {
  return actor_->mlp() ? Observation::kFeaturize : Observation::kLossless;
}

std::unique_ptr<PartnerGroup> NetworkPartner::Begin(const overcooked::Layout& layout, const std::vector<int>& seats,
                                                    const std::vector<std::vector<float>>&) const {
  const agents::CheckpointConfig& c = actor_->config();
  if (c.layout != layout.name() || c.width != layout.width() || c.height != layout.height())
    throw InputError("partner " + name_ + " is for layout " + c.layout + ", not " + layout.name());
  auto g = std::make_unique<HiddenGroup>();
  g->h.Resize({static_cast<int>(seats.size()), c.hidden});
  return g;
}

void NetworkPartner::Act(const PartnerStep& step, PartnerGroup& group, Rng& rng, int* actions) {
  auto& g = static_cast<HiddenGroup&>(group);
  if (actor_->mlp()) logits_ = actor_->mlp()->Forward(*step.obs);
  else if (actor_->latent()) actor_->LatentStep(*step.obs, g.h, step.masks, logits_);
  else actor_->recurrent()->Step(*step.obs, g.h, step.masks, logits_);
  Sample(logits_, logp_, step.rows, rng, actions);
}

ScriptedPartner::ScriptedPartner(std::string spec) : spec_(std::move(spec)) { agents::MakeAgent(spec_); }

std::unique_ptr<PartnerGroup> ScriptedPartner::Begin(const overcooked::Layout& layout, const std::vector<int>& seats,
                                                     const std::vector<std::vector<float>>&) const {
  auto g = std::make_unique<ScriptedGroup>();
  for (int seat : seats) {
    g->agents.push_back(agents::MakeAgent(spec_));
    g->agents.back()->Reset(layout, seat);
  }
  return g;
}

void ScriptedPartner::Act(const PartnerStep& step, PartnerGroup& group, Rng& rng, int* actions) {
  auto& g = static_cast<ScriptedGroup&>(group);
  for (int r = 0; r < step.rows; ++r) actions[r] = g.agents[r]->Act(*step.states[r], rng);
}

LatentPartner::LatentPartner(std::shared_ptr<LatentDecoder> decoder, std::string name)
    : decoder_(std::move(decoder)), name_(std::move(name)) {
  GOAT_CHECK(decoder_ != nullptr, "LatentPartner: no decoder");
}

std::unique_ptr<PartnerGroup> LatentPartner::Begin(const overcooked::Layout&, const std::vector<int>& seats,
                                                   const std::vector<std::vector<float>>& z) const {
  const int rows = static_cast<int>(seats.size()), d = decoder_->z_dim();
  if (static_cast<int>(z.size()) != rows)
    throw InputError("latent partner " + name_ + ": one z per seat is needed");
  auto g = std::make_unique<LatentGroup>();
  g->h.Resize({rows, decoder_->hidden()});
  g->z.Resize({rows, d});
  for (int r = 0; r < rows; ++r) {
    if (static_cast<int>(z[r].size()) != d)
      throw InputError("latent partner " + name_ + ": z has " + std::to_string(z[r].size()) +
                       " values, the decoder takes " + std::to_string(d));
    std::copy(z[r].begin(), z[r].end(), g->z.data() + static_cast<int64_t>(r) * d);
  }
  return g;
}

void LatentPartner::Act(const PartnerStep& step, PartnerGroup& group, Rng& rng, int* actions) {
  auto& g = static_cast<LatentGroup&>(group);
  decoder_->Step(*step.obs, g.z, g.h, step.masks, logits_);
  Sample(logits_, logp_, step.rows, rng, actions);
}

FixedLatentPartner::FixedLatentPartner(std::shared_ptr<LatentDecoder> decoder, std::vector<float> z, std::string name)
    : inner_(decoder, std::move(name)), z_(std::move(z)) {
  if (static_cast<int>(z_.size()) != decoder->z_dim())
    throw InputError("decoded partner " + inner_.name() + ": z has " + std::to_string(z_.size()) +
                     " values, the decoder takes " + std::to_string(decoder->z_dim()));
}

std::unique_ptr<PartnerGroup> FixedLatentPartner::Begin(const overcooked::Layout& layout, const std::vector<int>& seats,
                                                        const std::vector<std::vector<float>>&) const {
  return inner_.Begin(layout, seats, std::vector<std::vector<float>>(seats.size(), z_));
}

std::shared_ptr<agents::ActorNetwork> CopyActor(agents::ActorNetwork& actor) {
  auto copy = std::make_shared<agents::ActorNetwork>(actor.config());
  copy->module().LoadState(actor.module().State());
  return copy;
}

}  // namespace goat::training
