#include "training/comedi.h"

#include <array>
#include <chrono>

#include "game/check.h"
#include "game/encodings.h"

namespace goat::training {
namespace ov = goat::overcooked;

namespace {

constexpr int kCriticPlanes = 2 * static_cast<int>(ov::kLosslessChannels);
constexpr int kSpCritic = 0, kXpCritic = 1, kMpCritic = 2;
using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

struct SwitchingGroup : PartnerGroup {
  std::unique_ptr<PartnerGroup> self, other;
  std::vector<int> switch_at;
  int t = 0;
  std::vector<int> a, b;
};

}  // namespace

SwitchingPartner::SwitchingPartner(std::shared_ptr<PartnerPolicy> self, std::shared_ptr<PartnerPolicy> other)
    : self_(std::move(self)), other_(std::move(other)) {
  GOAT_CHECK(self_ && other_, "SwitchingPartner needs two policies");
}

std::unique_ptr<PartnerGroup> SwitchingPartner::Begin(const ov::Layout& layout, const std::vector<int>& seats,
                                                      const std::vector<std::vector<float>>& z) const {
  if (self_->observation() != other_->observation())
    throw InputError("mixed play: " + self_->name() + " and " + other_->name() + " look at different observations");
  if (!switch_steps_.empty() && switch_steps_.size() != seats.size())
    throw InputError("mixed play: " + std::to_string(switch_steps_.size()) + " switch steps for " +
                     std::to_string(seats.size()) + " seats");
  auto g = std::make_unique<SwitchingGroup>();
  g->self = self_->Begin(layout, seats, z);
  g->other = other_->Begin(layout, seats, z);
  g->switch_at = switch_steps_.empty() ? std::vector<int>(seats.size(), 0) : switch_steps_;
  return g;
}

void SwitchingPartner::Act(const PartnerStep& step, PartnerGroup& group, Rng& rng, int* actions) {
  auto& g = static_cast<SwitchingGroup&>(group);
  // All rows step together (one episode per environment): a first step starts the count again.
  if (step.masks && step.rows > 0 && step.masks[0] == 0) g.t = 0;
  g.a.assign(step.rows, 4);
  g.b.assign(step.rows, 4);
  self_->Act(step, *g.self, rng, g.a.data());
  other_->Act(step, *g.other, rng, g.b.data());
  for (int r = 0; r < step.rows; ++r)
    actions[r] = g.t < g.switch_at[r] && rng.Below(2) == 1 ? g.b[r] : g.a[r];
  ++g.t;
}

ComediTrainer::ComediTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed,
                             std::vector<std::shared_ptr<PartnerPolicy>> finished, const ComediOptions& options)
    : MappoTrainer(config, layout, seed, "comedi", kCriticPlanes, 3), finished_(std::move(finished)), options_(options) {
  if (config.recurrent) throw InputError("CoMeDi conventions are feed-forward (a *_sp preset)");
  for (size_t j = 0; j < finished_.size(); ++j) {
    if (!finished_[j]) throw InputError("CoMeDi: finished convention " + std::to_string(j) + " is missing");
    if (finished_[j]->z_dim() > 0 || finished_[j]->observation() != Observation::kLossless)
      throw InputError("CoMeDi: finished convention " + finished_[j]->name() + " is not a feed-forward network");
    finished_[j]->Begin(layout_, {0}, {});  // checked against the layout now
  }
  if (!finished_.empty()) {
    if (options_.xp_envs > 0 && options_.xp_envs < 2 * static_cast<int>(finished_.size()))
      throw InputError("CoMeDi: " + std::to_string(options_.xp_envs) + " cross-play environments cannot hold every "
                       "(convention, seat) pair of " + std::to_string(finished_.size()) + " conventions");
    const int xp = options_.xp_envs > 0 ? options_.xp_envs : std::max(config.envs, 2 * static_cast<int>(finished_.size()));
    const int mp = options_.mp_envs > 0 ? options_.mp_envs : config.envs;
    xp_engine_ = std::make_unique<RolloutEngine>(layout_, xp, config.episode_length, pool_.get());
    mp_engine_ = std::make_unique<RolloutEngine>(layout_, mp, config.episode_length, pool_.get());
  }
}

IterationStats ComediTrainer::Iterate() {
  if (finished_.empty()) {  // the first convention: self-play only
    return IterateWith({}, {}, [&](Rng& rng) {
      EpisodePlan plan;
      if (config_.random_start) plan.starts = RandomStarts(layout_, config_.envs, rng);
      plan.seats.assign(config_.envs, {kLearner, kLearner});
      return plan;
    });
  }
  IterationStats st;
  const auto precision = ScopePrecision(st);
  st.entropy_coef = config_.EntropyCoefAt(static_cast<double>(env_steps_) / static_cast<double>(config_.env_steps));
  Rng rng = Rng(seed_).Fork(1000 + static_cast<uint64_t>(iteration_));
  const auto t0 = Clock::now();
  const RolloutOptions ro = CurrentRolloutOptions({});
  st.shaping_factor = ro.shaping_factor;
  const int T = config_.episode_length;

  // Self-play.
  EpisodePlan sp;
  if (config_.random_start) sp.starts = RandomStarts(layout_, config_.envs, rng);
  sp.seats.assign(config_.envs, {kLearner, kLearner});
  const LearnerNets sp_nets = mappo_->nets(kSpCritic);
  last_ = engine_->Run(sp, {}, &sp_nets, &buffer_, ro, rng);
  TallyRollout(last_, st);
  int64_t steps = last_.env_steps;
  double inference = last_.inference_s;

  // Cross-play with every finished convention, both seats, the pairs spread evenly.
  const int J = static_cast<int>(finished_.size()), Ex = xp_engine_->envs();
  EpisodePlan xp;
  if (config_.random_start) xp.starts = RandomStarts(layout_, Ex, rng);
  xp.seats.resize(Ex);
  for (int e = 0; e < Ex; ++e) {  // every (convention, seat) pair in turn
    const int p = e % (2 * J), j = p / 2, seat = p % 2;
    xp.seats[e][seat] = kLearner;
    xp.seats[e][1 - seat] = j;
  }
  std::vector<PartnerPolicy*> conventions;
  for (auto& f : finished_) conventions.push_back(f.get());
  const LearnerNets xp_nets = mappo_->nets(kXpCritic);
  last_xp_ = xp_engine_->Run(xp, conventions, &xp_nets, &xp_buffer_, ro, rng);
  const RolloutResult& xr = last_xp_;
  steps += xr.env_steps;
  inference += xr.inference_s;
  // Per convention and learner seat: the mean return; j* maximises the sum over the two seats.
  std::vector<std::array<double, 2>> xp_sum(J, {0, 0});
  std::vector<std::array<int, 2>> xp_n(J, {0, 0});
  for (int e = 0; e < Ex; ++e) {
    const int seat = xp.seats[e][0] == kLearner ? 0 : 1;
    const int j = xp.seats[e][1 - seat];
    xp_sum[j][seat] += xr.envs[e].sparse;
    ++xp_n[j][seat];
  }
  best_ = 0;
  double best_score = -1e300;
  nlohmann::json xp_returns = nlohmann::json::object();
  for (int j = 0; j < J; ++j) {
    const double m = xp_sum[j][0] / std::max(1, xp_n[j][0]) + xp_sum[j][1] / std::max(1, xp_n[j][1]);
    xp_returns[finished_[j]->name()] = m;
    if (m > best_score) {
      best_score = m;
      best_ = j;
    }
  }

  // Mixed play: the partner seat is this iteration's policy (a frozen copy) or j* at random until
  // the switch step, then the copy; the switch steps cover the episode evenly (a random offset),
  // the learner's seat alternates.
  auto copy = std::make_shared<agents::ActorNetwork>(mappo_->actor().config());
  copy->module().LoadState(mappo_->actor().module().State());
  SwitchingPartner mixed(std::make_shared<NetworkPartner>(copy, "self"), finished_[best_]);
  const int Em = mp_engine_->envs();
  EpisodePlan mp;
  if (config_.random_start) mp.starts = RandomStarts(layout_, Em, rng);
  mp.seats.resize(Em);
  std::vector<int> switch_at(Em);
  const int offset = static_cast<int>(rng.Below(static_cast<uint32_t>(T)));
  for (int e = 0; e < Em; ++e) {
    const int seat = e % 2;
    mp.seats[e][seat] = kLearner;
    mp.seats[e][1 - seat] = 0;
    switch_at[e] = static_cast<int>((static_cast<int64_t>(e) * T / Em + offset) % T);  // rows: environment order
  }
  mixed.set_switch_steps(switch_at);
  const LearnerNets mp_nets = mappo_->nets(kMpCritic);
  last_mp_ = mp_engine_->Run(mp, {&mixed}, &mp_nets, &mp_buffer_, ro, rng);
  const RolloutResult& mr = last_mp_;
  steps += mr.env_steps;
  inference += mr.inference_s;
  double mp_return = 0;
  for (const EnvOutcome& o : mr.envs) mp_return += o.sparse;
  mp_return /= Em;

  st.inference_s = inference;
  env_steps_ += steps;
  st.rollout_s = Since(t0);
  const auto t1 = Clock::now();

  // One combined update: + SP, − w_xp · XP with j* (both seats), + w_mp · MP.
  std::vector<int> cols;
  for (int c = 0; c < xp_buffer_.N; ++c)
    if (xp_buffer_.partner[c] == best_) cols.push_back(c);
  xp_best_ = xp_buffer_.SelectColumns(cols);
  mappo_->ComputeAdvantages(buffer_, kSpCritic);
  mappo_->ComputeAdvantages(xp_best_, kXpCritic);
  mappo_->ComputeAdvantages(mp_buffer_, kMpCritic);
  // Mixed play trains on the steps from the switch on only.
  for (int c = 0; c < mp_buffer_.N; ++c)
    for (int t = 0; t < switch_at[mp_buffer_.env[c]]; ++t)
      mp_buffer_.advantages[static_cast<size_t>(t) * mp_buffer_.N + c] = 0.f;
  Rng update_rng = Rng(seed_).Fork(1u << 30 | static_cast<uint64_t>(iteration_));
  TallyUpdate(mappo_->Update({UpdateTerm{&buffer_, kSpCritic, 1.0}, UpdateTerm{&xp_best_, kXpCritic, -options_.w_xp},
                              UpdateTerm{&mp_buffer_, kMpCritic, options_.w_mp}},
                             st.entropy_coef, update_rng),
              st);
  const auto& terms = mappo_->last_terms();
  st.extra["xp_returns"] = xp_returns;
  st.extra["best_match"] = finished_[best_]->name();
  st.extra["xp_best_return"] = best_score;
  st.extra["mp_return"] = mp_return;
  if (terms.size() == 3) {
    st.extra["xp_policy_loss"] = terms[1].policy_loss;
    st.extra["mp_policy_loss"] = terms[2].policy_loss;
    st.extra["xp_value_loss"] = terms[1].value_loss;
    st.extra["mp_value_loss"] = terms[2].value_loss;
  }
  st.update_s = Since(t1);
  ++iteration_;
  st.iteration = iteration_;
  st.env_steps = env_steps_;
  return st;
}

}  // namespace goat::training
