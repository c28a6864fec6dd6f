// CoMeDi on Overcooked (algorithms §2.2.3): conventions trained serially, each against the
// finished ones. Convention k's iteration rolls out
//   self-play      π_k / π_k in the trainer's E environments;
//   cross-play     (π_k, π_j) and (π_j, π_k) for every finished j (E_xp environments, the pairs
//                  spread evenly over them, both seats);
//   mixed-play     the partner seat is played by π_k (a frozen copy of this iteration's policy)
//                  until a switch step and by j* from then on, one environment per switch step
//                  spread evenly over the episode (E_mp environments, the learner's seat
//                  alternating);
// picks j* = argmax_j of the mean cross-play return of (π_k, π_j) and (π_j, π_k), and makes one
// combined update: L = L_PPO(SP) − w_xp · L_PPO(XP with j*) + w_mp · L_PPO(MP), each rollout type
// with a critic of its own (0: SP, 1: XP, 2: MP). The first convention is plain self-play.
// Conventions are feed-forward (the population presets).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "training/trainer.h"

namespace goat::training {

// A partner seat whose control switches from `before` to `after` at a per-environment step:
// rows (environments) are told their switch steps before each rollout, in the order the rollout
// engine groups them (by environment).
class SwitchingPartner : public PartnerPolicy {
 public:
  SwitchingPartner(std::shared_ptr<PartnerPolicy> before, std::shared_ptr<PartnerPolicy> after);
  std::string name() const override { return before_->name() + "->" + after_->name(); }
  Observation observation() const override { return before_->observation(); }
  std::unique_ptr<PartnerGroup> Begin(const overcooked::Layout& layout, const std::vector<int>& seats,
                                      const std::vector<std::vector<float>>& z) const override;
  // Both policies act on every row (in that order, from rng); each row keeps the action of the
  // policy in control at this step.
  void Act(const PartnerStep& step, PartnerGroup& group, Rng& rng, int* actions) override;
  // The switch step of each row of the next episode (row r switches at steps[r]).
  void set_switch_steps(std::vector<int> steps) { switch_steps_ = std::move(steps); }
  void set_after(std::shared_ptr<PartnerPolicy> after) { after_ = std::move(after); }

 private:
  std::shared_ptr<PartnerPolicy> before_, after_;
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

 private:
  std::vector<std::shared_ptr<PartnerPolicy>> finished_;
  ComediOptions options_;
  std::unique_ptr<RolloutEngine> xp_engine_, mp_engine_;
  TrajectoryBuffer xp_buffer_, mp_buffer_, xp_best_;
  int best_ = -1;
};

}  // namespace goat::training
