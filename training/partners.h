// Partners for rollouts (algorithms §2.3, §2.5, §2.6): policies that play seats of environments
// during an episode and are not trained there. A policy acts for a *group* of seats at once
// (batched inference); the group's per-episode state (recurrent state, scripted agents' memory,
// latents) lives in a PartnerGroup, one per policy and episode, so every seat's recurrent state is
// separate and the policy's weights are only read.
//   NetworkPartner   a frozen actor held in memory (population member, BC policy, a snapshot)
//   ScriptedPartner  agents::MakeAgent specs ("greedy", "random", "stay", …)
//   LatentPartner    a latent-conditioned decoder with one z per seat (the VAE decoder)
//   FixedLatentPartner  the decoder with one z for every seat (a decoded partner)
#pragma once

#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "agents/agent.h"
#include "agents/checkpoint.h"
#include "agents/nn/tensor.h"
#include "agents/policy.h"
#include "game/overcooked.h"
#include "game/rng.h"

namespace goat::training {

// What a policy looks at.
enum class Observation { kLossless, kFeaturize, kState };

// The per-episode state of one policy's seats.
class PartnerGroup {
 public:
  virtual ~PartnerGroup() = default;
};

// One step of a group: row r is (env[r], seat[r]).
struct PartnerStep {
  int rows = 0;
  const nn::Tensor* obs = nullptr;            // [rows, W, H, 26] or [rows, 96] by observation()
  const overcooked::State* const* states = nullptr;  // per row, the state before the step
  const float* masks = nullptr;               // per row: 0 at the episode's first step
};

class PartnerPolicy {
 public:
  virtual ~PartnerPolicy() = default;
  virtual std::string name() const = 0;
  virtual Observation observation() const = 0;
  // A new episode for `rows` seats (seats[r] is the player index); z is [rows, z_dim] for latent
  // policies and ignored by the others.
  virtual std::unique_ptr<PartnerGroup> Begin(const overcooked::Layout& layout, const std::vector<int>& seats,
                                              const std::vector<std::vector<float>>& z) const = 0;
  // Samples one action per row into actions[rows], using rng in row order.
  virtual void Act(const PartnerStep& step, PartnerGroup& group, Rng& rng, int* actions) = 0;
  // The dimension of z this policy needs (0: none).
  virtual int z_dim() const { return 0; }
};

// A frozen actor in memory. The network is used from one thread at a time.
class NetworkPartner : public PartnerPolicy {
 public:
  NetworkPartner(std::shared_ptr<agents::ActorNetwork> actor, std::string name);
  std::string name() const override { return name_; }
  Observation observation() const override;
  std::unique_ptr<PartnerGroup> Begin(const overcooked::Layout& layout, const std::vector<int>& seats,
                                      const std::vector<std::vector<float>>& z) const override;
  void Act(const PartnerStep& step, PartnerGroup& group, Rng& rng, int* actions) override;
  agents::ActorNetwork& actor() { return *actor_; }

 private:
  std::shared_ptr<agents::ActorNetwork> actor_;
  std::string name_;
  nn::Tensor logits_, logp_;
};

// Scripted agents built by spec, one instance per seat.
class ScriptedPartner : public PartnerPolicy {
 public:
  explicit ScriptedPartner(std::string spec);  // checked at once (InputError)
  std::string name() const override { return spec_; }
  Observation observation() const override { return Observation::kState; }
  std::unique_ptr<PartnerGroup> Begin(const overcooked::Layout& layout, const std::vector<int>& seats,
                                      const std::vector<std::vector<float>>& z) const override;
  void Act(const PartnerStep& step, PartnerGroup& group, Rng& rng, int* actions) override;

 private:
  std::string spec_;
};

// A latent-conditioned recurrent policy: logits = decoder(obs, z, h). The interface the VAE
// decoder implements (and a stand-in in tests).
class LatentDecoder {
 public:
  virtual ~LatentDecoder() = default;
  virtual int z_dim() const = 0;
  virtual int hidden() const = 0;
  // obs [B, W, H, 26], z [B, z_dim], h [B, hidden] (updated; zeroed first where masks[b] == 0)
  // → logits [B, 6].
  virtual void Step(const nn::Tensor& obs, const nn::Tensor& z, nn::Tensor& h, const float* masks,
                    nn::Tensor& logits) = 0;
};

// The VAE decoder block (agents::LatentRecurrentActor with side input z) as a LatentDecoder.
class LatentActorDecoder : public LatentDecoder {
 public:
  // architecture: the decoder as a checkpoint config of type "latent" (its z ignored), so that it
  // can be rebuilt elsewhere (a DDS worker); empty when unknown.
  LatentActorDecoder(std::shared_ptr<agents::LatentRecurrentActor> net, int z_dim,
                     std::optional<agents::CheckpointConfig> architecture = std::nullopt)
      : net_(std::move(net)), z_dim_(z_dim), architecture_(std::move(architecture)) {}
  int z_dim() const override { return z_dim_; }
  agents::LatentRecurrentActor& net() { return *net_; }
  const std::optional<agents::CheckpointConfig>& architecture() const { return architecture_; }
  int hidden() const override { return net_->hidden(); }
  // Serialised: the network keeps per-call caches, and several partners (e.g. decoded partners with
  // different z) may share one decoder within a rollout.
  void Step(const nn::Tensor& obs, const nn::Tensor& z, nn::Tensor& h, const float* masks,
            nn::Tensor& logits) override {
    std::lock_guard<std::mutex> lock(*mu_);
    net_->Step(obs, z, h, masks, logits);
  }

 private:
  std::shared_ptr<agents::LatentRecurrentActor> net_;
  int z_dim_;
  std::optional<agents::CheckpointConfig> architecture_;
  std::shared_ptr<std::mutex> mu_ = std::make_shared<std::mutex>();
};

class LatentPartner : public PartnerPolicy {
 public:
  LatentPartner(std::shared_ptr<LatentDecoder> decoder, std::string name);
  std::string name() const override { return name_; }
  Observation observation() const override { return Observation::kLossless; }
  int z_dim() const override { return decoder_->z_dim(); }
  const std::shared_ptr<LatentDecoder>& decoder() const { return decoder_; }
  std::unique_ptr<PartnerGroup> Begin(const overcooked::Layout& layout, const std::vector<int>& seats,
                                      const std::vector<std::vector<float>>& z) const override;
  void Act(const PartnerStep& step, PartnerGroup& group, Rng& rng, int* actions) override;

 private:
  std::shared_ptr<LatentDecoder> decoder_;
  std::string name_;
  nn::Tensor logits_, logp_;
};

// A decoded partner with one fixed z: an ordinary (latent-free) policy, so it can be a pool
// member, an evaluation partner or a GOAT partner's self-play copy.
class FixedLatentPartner : public PartnerPolicy {
 public:
  FixedLatentPartner(std::shared_ptr<LatentDecoder> decoder, std::vector<float> z, std::string name);
  std::string name() const override { return inner_.name(); }
  Observation observation() const override { return Observation::kLossless; }
  std::unique_ptr<PartnerGroup> Begin(const overcooked::Layout& layout, const std::vector<int>& seats,
                                      const std::vector<std::vector<float>>& z) const override;
  void Act(const PartnerStep& step, PartnerGroup& group, Rng& rng, int* actions) override {
    inner_.Act(step, group, rng, actions);
  }
  const std::vector<float>& z() const { return z_; }
  const std::shared_ptr<LatentDecoder>& decoder() const { return inner_.decoder(); }

 private:
  LatentPartner inner_;
  std::vector<float> z_;
};

// A deep copy of an actor (weights and config): a frozen snapshot of a learner.
std::shared_ptr<agents::ActorNetwork> CopyActor(agents::ActorNetwork& actor);

}  // namespace goat::training
