#include "training/rollout.h"

#include <algorithm>
#include <chrono>

#include "agents/nn/heads.h"
#include "game/check.h"
#include "game/encodings.h"

namespace goat::training {
namespace ov = goat::overcooked;

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

constexpr uint32_t kPotting = (1u << ov::kPottingOnion) | (1u << ov::kPottingTomato);
constexpr uint32_t kDelivery = 1u << ov::kSoupDelivery;

struct Group {
  int policy = 0;
  std::vector<int> env, seat;
  std::unique_ptr<PartnerGroup> state;
  nn::Tensor obs;
  std::vector<const ov::State*> states;
  std::vector<int> actions;
};

}  // namespace

std::vector<ov::State> RandomStarts(const ov::Layout& layout, int envs, Rng& rng) {
  std::vector<int> floor;
  for (int y = 0; y < layout.height(); ++y)
    for (int x = 0; x < layout.width(); ++x)
      if (layout.IsFloor(x, y)) floor.push_back(y * layout.width() + x);
  if (floor.size() < 2) throw InputError("random starts need two floor cells on " + layout.name());
  std::vector<ov::State> out;
  out.reserve(envs);
  for (int e = 0; e < envs; ++e) {
    ov::State start = layout.start_state();
    const uint32_t a = rng.Below(static_cast<uint32_t>(floor.size()));
    uint32_t b = rng.Below(static_cast<uint32_t>(floor.size() - 1));
    if (b >= a) ++b;
    const int cells[2] = {floor[a], floor[b]};
    for (int p = 0; p < 2; ++p) {
      start.players[p].x = static_cast<uint8_t>(cells[p] % layout.width());
      start.players[p].y = static_cast<uint8_t>(cells[p] / layout.width());
      start.players[p].dir = 0;
    }
    out.push_back(start);
  }
  return out;
}

RolloutEngine::RolloutEngine(const ov::Layout& layout, int envs, int horizon, ThreadPool* pool)
    : layout_(layout),
      envs_(envs),
      horizon_(horizon),
      pool_(pool),
      batch_(layout, envs, horizon, pool, ov::FeatureMode::kDefault) {
  if (layout.num_players() != 2) throw InputError("rollouts need a two-player layout");
}

RolloutResult RolloutEngine::Run(const EpisodePlan& plan, const std::vector<PartnerPolicy*>& partners,
                                 const LearnerNets* learner, TrajectoryBuffer* buffer,
                                 const RolloutOptions& opt, Rng& rng) {
  const int E = envs_, T = horizon_, W = layout_.width(), H = layout_.height();
  const int P = static_cast<int>(partners.size());
  if (static_cast<int>(plan.seats.size()) != E)
    throw InputError("rollout plan: " + std::to_string(plan.seats.size()) + " environments planned, " +
                     std::to_string(E) + " run");
  if (!plan.starts.empty() && static_cast<int>(plan.starts.size()) != E)
    throw InputError("rollout plan: one start state per environment is needed");
  if (!plan.z.empty() && static_cast<int>(plan.z.size()) != E)
    throw InputError("rollout plan: one latent pair per environment is needed");
  const bool ids = !opt.id_planes.empty();
  if (ids && static_cast<int>(opt.id_planes.size()) != P)
    throw InputError("rollout: one policy-id value per partner policy is needed");

  // Learner columns (by env, then seat) and partner groups (by policy, rows by env then seat).
  std::vector<int> col_env, col_seat, col_partner;
  std::vector<Group> groups(P);
  for (int p = 0; p < P; ++p) groups[p].policy = p;
  bool need_lossless = false, need_features = false;
  for (int e = 0; e < E; ++e)
    for (int s = 0; s < 2; ++s) {
      const int who = plan.seats[e][s];
      if (who == kLearner) {
        col_env.push_back(e);
        col_seat.push_back(s);
        const int other = plan.seats[e][1 - s];
        col_partner.push_back(other == kLearner ? kSelfPartner : other);
      } else {
        if (who < 0 || who >= P)
          throw InputError("rollout plan: seat " + std::to_string(s) + " of environment " + std::to_string(e) +
                           " names policy " + std::to_string(who) + " of " + std::to_string(P));
        groups[who].env.push_back(e);
        groups[who].seat.push_back(s);
      }
    }
  const int N = static_cast<int>(col_env.size());
  if (N > 0 && (!learner || !buffer)) throw InputError("rollout plan: learner seats but no learner");
  if (N > 0) need_lossless = true;
  const size_t one = ov::LosslessSize(layout_), cell26 = ov::kLosslessChannels;
  const int F = ov::FeaturizeSize(2);
  for (Group& g : groups) {
    if (g.env.empty()) continue;
    const PartnerPolicy& pol = *partners[g.policy];
    std::vector<std::vector<float>> z;
    if (pol.z_dim() > 0) {
      if (plan.z.empty()) throw InputError("rollout plan: latent policy " + pol.name() + " but no latents");
      for (size_t r = 0; r < g.env.size(); ++r) z.push_back(plan.z[g.env[r]][g.seat[r]]);
    }
    g.state = pol.Begin(layout_, g.seat, z);
    const int rows = static_cast<int>(g.env.size());
    switch (pol.observation()) {
      case Observation::kLossless:
        need_lossless = true;
        g.obs.Resize({rows, W, H, static_cast<int>(cell26)});
        break;
      case Observation::kFeaturize:
        need_features = true;
        g.obs.Resize({rows, F});
        break;
      case Observation::kState:
        break;
    }
    g.states.resize(rows);
    g.actions.assign(rows, 4);
  }

  const int cc = ids ? 2 * static_cast<int>(cell26) + 2 : 2 * static_cast<int>(cell26);
  const int L = opt.chunk_length;
  if (N > 0) {
    buffer->Allocate(T, N, W, H, cc, L, opt.recurrent);
    buffer->env = col_env;
    buffer->seat = col_seat;
    buffer->partner = col_partner;
  }
  lossless_.assign(need_lossless ? static_cast<size_t>(E) * 2 * one : 0, 0.f);
  featurize_.assign(need_features ? static_cast<size_t>(E) * 2 * F : 0, 0.f);
  sparse_.assign(static_cast<size_t>(E) * 2, 0.f);
  shaped_.assign(static_cast<size_t>(E) * 2, 0.f);
  events_.assign(static_cast<size_t>(E) * 2, 0);
  ov::BatchBuffers out;
  out.lossless = need_lossless ? lossless_.data() : nullptr;
  out.featurize = need_features ? featurize_.data() : nullptr;
  out.sparse = sparse_.data();
  out.shaped = shaped_.data();
  out.events = events_.data();
  batch_.Reset(out, plan.starts.empty() ? nullptr : plan.starts.data());

  RolloutResult res;
  res.envs.resize(E);
  if (opt.record_actions) res.actions.reserve(static_cast<size_t>(T) * E * 2);
  for (int e = 0; e < E; ++e) res.envs[e].seats = plan.seats[e];
  const int hidden = learner && learner->actor ? learner->actor->config().hidden : 0;
  nn::Tensor h_a, h_c, obs_t, cobs_t, logits, logp_t, v_t;
  if (N > 0) {
    h_a.Resize({N, hidden});
    h_c.Resize({N, learner->critic->config().hidden});
    obs_t.Resize({N, W, H, static_cast<int>(cell26)});
    cobs_t.Resize({N, W, H, cc});
  }
  std::vector<float> masks(static_cast<size_t>(std::max(N, 2 * E)), 0.f);
  std::vector<uint8_t> joint(static_cast<size_t>(E) * 2, 4);
  const int threads = pool_ ? pool_->num_threads() : 1;
  auto parallel = [&](const std::function<void(int)>& fn) {
    if (pool_ && threads > 1) pool_->ParallelFor(threads, fn);
    else fn(0);
  };
  const float own_id = -1.f;
  double inference = 0;
  for (int t = 0; t < T; ++t) {
    // The learner's observations: its own view, and the critic's [own, (id), other, (id)] planes.
    if (N > 0)
      parallel([&](int k) {
        for (int n = k; n < N; n += threads) {
          const int e = col_env[n], s = col_seat[n];
          const float* own = lossless_.data() + (static_cast<size_t>(e) * 2 + s) * one;
          const float* other = lossless_.data() + (static_cast<size_t>(e) * 2 + 1 - s) * one;
          std::copy(own, own + one, obs_t.data() + static_cast<size_t>(n) * one);
          float* c = cobs_t.data() + static_cast<size_t>(n) * (one / cell26) * cc;
          const float other_id = col_partner[n] == kSelfPartner ? own_id : (ids ? opt.id_planes[col_partner[n]] : 0.f);
          for (size_t cell = 0; cell < one / cell26; ++cell) {
            float* dst = c + cell * cc;
            dst = std::copy(own + cell * cell26, own + (cell + 1) * cell26, dst);
            if (ids) *dst++ = own_id;
            dst = std::copy(other + cell * cell26, other + (cell + 1) * cell26, dst);
            if (ids) *dst = other_id;
          }
        }
      });
    for (Group& g : groups) {
      const int rows = static_cast<int>(g.env.size());
      if (rows == 0) continue;
      const Observation o = partners[g.policy]->observation();
      for (int r = 0; r < rows; ++r) {
        const size_t k = static_cast<size_t>(g.env[r]) * 2 + g.seat[r];
        if (o == Observation::kLossless)
          std::copy(lossless_.data() + k * one, lossless_.data() + (k + 1) * one, g.obs.data() + r * one);
        else if (o == Observation::kFeaturize)
          std::copy(featurize_.data() + k * F, featurize_.data() + (k + 1) * F, g.obs.data() + static_cast<size_t>(r) * F);
        g.states[r] = &batch_.state(g.env[r]);
      }
    }
    if (N > 0 && opt.recurrent && t % L == 0) {
      buffer->h_actor[t / L] = h_a;
      buffer->h_critic[t / L] = h_c;
    }
    std::fill(masks.begin(), masks.end(), t == 0 ? 0.f : 1.f);
    const auto ti = Clock::now();
    if (N > 0) {
      // Actor and critic are separate networks: one thread each.
      auto both = [&](int k) {
        if (k == 0) learner->actor->Step(obs_t, h_a, masks.data(), logits);
        else learner->critic->Step(cobs_t, h_c, masks.data(), v_t);
      };
      if (pool_ && threads > 1) pool_->ParallelFor(2, both);
      else {
        both(0);
        both(1);
      }
    }
    for (Group& g : groups) {
      const int rows = static_cast<int>(g.env.size());
      if (rows == 0) continue;
      PartnerStep step;
      step.rows = rows;
      step.obs = &g.obs;
      step.states = g.states.data();
      step.masks = masks.data();
      partners[g.policy]->Act(step, *g.state, rng, g.actions.data());
      for (int r = 0; r < rows; ++r) {
        GOAT_CHECK(g.actions[r] >= 0 && g.actions[r] < ov::kNumActions, "partner action out of range");
        joint[static_cast<size_t>(g.env[r]) * 2 + g.seat[r]] = static_cast<uint8_t>(g.actions[r]);
      }
    }
    inference += Since(ti);
    if (N > 0) {
      nn::MaskedLogSoftmax(logits, nullptr, logp_t);
      const size_t base = static_cast<size_t>(t) * N;
      std::copy(obs_t.data(), obs_t.data() + obs_t.size(), buffer->obs.data() + base * one);
      std::copy(cobs_t.data(), cobs_t.data() + cobs_t.size(), buffer->critic_obs.data() + base * (one / cell26) * cc);
      for (int n = 0; n < N; ++n) {
        const size_t i = base + n;
        const int a = nn::SampleCategorical(logp_t.data() + n * 6, 6, rng);
        buffer->actions[i] = a;
        buffer->log_probs[i] = logp_t.data()[n * 6 + a];
        buffer->values[i] = v_t.data()[n];
        buffer->start_mask[i] = masks[n];
        joint[static_cast<size_t>(col_env[n]) * 2 + col_seat[n]] = static_cast<uint8_t>(a);
      }
    }
    if (opt.record_actions) res.actions.insert(res.actions.end(), joint.begin(), joint.end());
    batch_.Step(joint.data(), out);
    for (int e = 0; e < E; ++e) {
      EnvOutcome& o = res.envs[e];
      o.sparse += static_cast<double>(sparse_[2 * e]) + sparse_[2 * e + 1];
      for (int s = 0; s < 2; ++s) {
        o.shaped[s] += shaped_[2 * e + s];
        if (events_[2 * e + s] & kDelivery) {
          ++o.deliveries;
          ++o.delivered[s];
        }
        o.potted[s] += __builtin_popcount(events_[2 * e + s] & kPotting);
      }
    }
    if (N > 0) {
      const size_t base = static_cast<size_t>(t) * N;
      for (int n = 0; n < N; ++n) {
        const int e = col_env[n], s = col_seat[n];
        const double team = static_cast<double>(sparse_[2 * e]) + sparse_[2 * e + 1];
        const double bonus = opt.placement_bonus > 0 && (events_[2 * e + s] & kPotting) ? opt.placement_bonus : 0.0;
        buffer->rewards[base + n] = static_cast<float>(team + opt.shaping_factor * shaped_[2 * e + s] + bonus);
        if (t == T - 1) buffer->next_mask[base + n] = 0;
      }
    }
  }
  res.inference_s = inference;
  res.env_steps = static_cast<int64_t>(E) * T;
  return res;
}

}  // namespace goat::training
