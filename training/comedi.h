// CoMeDi on Overcooked (algorithms §2.2.3): conventions trained serially, each against the
// finished ones. Convention k's iteration rolls out
//   self-play      π_k / π_k in the trainer's E environments;
//   cross-play     (π_k, π_j) and (π_j, π_k) for every finished j (E_xp environments, the pairs
//                  spread evenly over them, both seats);
//   mixed-play     the partner seat is played, step by step, by π_k (a frozen copy of this
//                  iteration's policy) or j* with probability 1/2 each until a switch step, and by
//                  π_k from then on (self-play from states that cross-play reaches); the learner
//                  is trained on the steps from the switch on only (earlier advantages are 0).
//                  One environment per switch step, spread evenly over the episode with a random
//                  offset per iteration (E_mp environments, the learner's seat alternating);
// picks j* = argmax_j of mean XP(π_k, π_j) + mean XP(π_j, π_k) (per seat), and makes one combined
// update: PPO on SP + PPO on XP with j* with its advantages times −w_xp (inside the clip) + PPO on
// MP with advantages times w_mp, each rollout type with a critic of its own (0: SP, 1: XP, 2: MP).
// The first convention is plain self-play. Conventions are feed-forward (the population presets).
// [R] XP and MP steps count in the convention's step budget.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "training/trainer.h"

namespace goat::training {

// CoMeDi's mixed-play partner seat: until a per-environment switch step each step is played by
// `self` or `other` with probability 1/2, from then on by `self`. Rows (environments) are told
// their switch steps before each rollout, in the order the rollout engine groups them (by
// environment).
class SwitchingPartner : public PartnerPolicy {
 public:
  SwitchingPartner(std::shared_ptr<PartnerPolicy> self, std::shared_ptr<PartnerPolicy> other);
  std::string name() const override { return "mixed(" + self_->name() + "," + other_->name() + ")"; }
  Observation observation() const override { return self_->observation(); }
  std::unique_ptr<PartnerGroup> Begin(const overcooked::Layout& layout, const std::vector<int>& seats,
                                      const std::vector<std::vector<float>>& z) const override;
  // Both policies act on every row (in that order, from rng), then one coin per row before its
  // switch step picks whose action it plays.
  void Act(const PartnerStep& step, PartnerGroup& group, Rng& rng, int* actions) override;
  // The switch step of each row of the next episode (row r switches at steps[r]).
  void set_switch_steps(std::vector<int> steps) { switch_steps_ = std::move(steps); }

 private:
  std::shared_ptr<PartnerPolicy> self_, other_;
  std::vector<int> switch_steps_;
};

struct ComediOptions {
  double w_xp = 0.25;  // weight of the cross-play term (it enters with a negative sign)
  double w_mp = 0.5;   // weight of the mixed-play term
  int xp_envs = 0;     // 0: the trainer's environment count
  int mp_envs = 0;     // 0: the trainer's environment count
};

class ComediTrainer : public MappoTrainer {
 public:
  // finished: the conventions trained before this one (feed-forward, lossless observations).
  ComediTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed,
                std::vector<std::shared_ptr<PartnerPolicy>> finished, const ComediOptions& options = {});
  IterationStats Iterate() override;
  int best_match() const { return best_; }  // j* of the last iteration (−1 before any)
  // The last iteration's cross-play and mixed-play rollouts (seats as planned, returns).
  const RolloutResult& last_cross_play() const { return last_xp_; }
  const RolloutResult& last_mixed_play() const { return last_mp_; }
  const TrajectoryBuffer& mixed_play_buffer() const { return mp_buffer_; }

 private:
  std::vector<std::shared_ptr<PartnerPolicy>> finished_;
  ComediOptions options_;
  std::unique_ptr<RolloutEngine> xp_engine_, mp_engine_;
  TrajectoryBuffer xp_buffer_, mp_buffer_, xp_best_;
  RolloutResult last_xp_, last_mp_;
  int best_ = -1;
};

}  // namespace goat::training
