#include "training/self_play.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "agents/nn/heads.h"
#include "agents/nn/safetensors.h"
#include "game/check.h"
#include "game/encodings.h"
#include "game/env.h"

namespace goat::training {
namespace ov = goat::overcooked;

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// Copies rows [first, first + count) of a [rows, ...] tensor into `out` ([count, ...]).
void SliceRows(const nn::Tensor& src, int64_t first, int64_t count, nn::Tensor& out) {
  std::vector<int> shape = src.shape();
  const int64_t row = src.size() / shape[0];
  shape[0] = static_cast<int>(count);
  out.Resize(shape);
  std::copy(src.data() + first * row, src.data() + (first + count) * row, out.data());
}

}  // namespace

std::string IterationStats::Json() const {
  nlohmann::json j = {{"iteration", iteration},         {"env_steps", env_steps},
                      {"shaping_factor", shaping_factor}, {"entropy_coef", entropy_coef},
                      {"sparse_return", sparse_return},
                      {"shaped_return", shaped_return}, {"deliveries", deliveries},
                      {"policy_loss", policy_loss},     {"value_loss", value_loss},
                      {"entropy", entropy},             {"ratio", ratio},
                      {"clip_fraction", clip_fraction}, {"actor_grad_norm", actor_grad_norm},
                      {"critic_grad_norm", critic_grad_norm}, {"rollout_s", rollout_s},
                      {"inference_s", inference_s},     {"update_s", update_s}};
  return j.dump();
}

SelfPlayTrainer::SelfPlayTrainer(const TrainConfig& config, const std::string& layout,
                                 uint64_t seed, std::shared_ptr<agents::ActorNetwork> partner)
    : config_(config),
      layout_(ov::Layout::Load(layout, ov::LayoutOptions{config.old_dynamics})),
      seed_(seed),
      partner_(std::move(partner)) {
  if (layout_.num_players() != 2) throw InputError("self-play needs a two-player layout");
  if (partner_) {
    const agents::CheckpointConfig& pc = partner_->config();
    if (pc.layout != layout_.name() || pc.width != layout_.width() || pc.height != layout_.height())
      throw InputError("the partner checkpoint is for layout " + pc.layout + ", not " + layout_.name());
  }
  agents::CheckpointConfig ac;
  ac.type = config.recurrent ? "recurrent" : "feedforward";
  ac.width = layout_.width();
  ac.height = layout_.height();
  ac.hidden = config.hidden;
  ac.conv = {config.conv_channels[0], config.conv_channels[1], config.conv_channels[2]};
  ac.layout = layout_.name();
  ac.old_dynamics = config.old_dynamics;
  ac.horizon = config.episode_length;
  ac.algorithm = partner_ ? "bcrl" : "sp";
  ac.seed = static_cast<int64_t>(seed);
  actor_ = std::make_unique<agents::ActorNetwork>(ac);
  agents::NetConfig cc{layout_.width(), layout_.height(), 2 * ov::kLosslessChannels, config.hidden,
                       1, config.recurrent, 1.0f};
  cc.conv = ac.conv;
  critic_ = std::make_unique<agents::RecurrentNet>(cc);
  // Second shard of the update: replicas whose gradients are added to the masters' (below).
  actor_shard_ = std::make_unique<agents::ActorNetwork>(ac);
  critic_shard_ = std::make_unique<agents::RecurrentNet>(cc);
  Rng init(seed);
  Rng a = init.Fork(1), c = init.Fork(2);
  actor_->Init(a);
  critic_->Init(c);
  nn::AdamOptions ao;
  ao.lr = static_cast<float>(config.lr_actor);
  ao.eps = static_cast<float>(config.adam_eps);
  ao.weight_decay = static_cast<float>(config.weight_decay);
  actor_opt_ = std::make_unique<nn::Adam>(actor_->module().Parameters(), ao);
  ao.lr = static_cast<float>(config.lr_critic);
  critic_opt_ = std::make_unique<nn::Adam>(critic_->Parameters(), ao);
  pool_ = std::make_unique<ThreadPool>(std::max(1, config.threads));
  T_ = config.episode_length;
  N_ = partner_ ? config.envs : 2 * config.envs;
}

void SelfPlayTrainer::Rollout(Rng& rng, IterationStats& st) {
  const int E = config_.envs, T = T_, N = N_;
  const int W = layout_.width(), H = layout_.height();
  const size_t cell26 = ov::kLosslessChannels, one = ov::LosslessSize(layout_);
  const int hidden = config_.hidden;
  obs_.Resize({T * N, W, H, static_cast<int>(cell26)});
  cobs_.Resize({T * N, W, H, static_cast<int>(2 * cell26)});
  actions_.assign(static_cast<size_t>(T) * N, 4);
  logp_.assign(static_cast<size_t>(T) * N, 0);
  values_.assign(static_cast<size_t>(T + 1) * N, 0);
  rewards_.assign(static_cast<size_t>(T) * N, 0);
  next_mask_.assign(static_cast<size_t>(T) * N, 1);
  start_mask_.assign(static_cast<size_t>(T) * N, 1);
  const int L = config_.chunk_length;
  h_actor_.assign(config_.recurrent ? T / L : 0, nn::Tensor());
  h_critic_.assign(config_.recurrent ? T / L : 0, nn::Tensor());

  std::vector<ov::Env> envs;
  envs.reserve(E);
  if (config_.random_start) {
    // Random joint start positions (overcooked_ai's random_start_pos): distinct floor cells drawn
    // uniformly, players facing north, no objects.
    std::vector<int> floor;
    for (int y = 0; y < layout_.height(); ++y)
      for (int x = 0; x < layout_.width(); ++x)
        if (layout_.IsFloor(x, y)) floor.push_back(y * layout_.width() + x);
    for (int e = 0; e < E; ++e) {
      ov::State start = layout_.start_state();
      const uint32_t a = rng.Below(static_cast<uint32_t>(floor.size()));
      uint32_t b = rng.Below(static_cast<uint32_t>(floor.size() - 1));
      if (b >= a) ++b;
      const int cells[2] = {floor[a], floor[b]};
      for (int p = 0; p < 2; ++p) {
        start.players[p].x = static_cast<uint8_t>(cells[p] % layout_.width());
        start.players[p].y = static_cast<uint8_t>(cells[p] / layout_.width());
        start.players[p].dir = 0;
      }
      envs.emplace_back(layout_, T, &start);
    }
  } else {
    for (int e = 0; e < E; ++e) envs.emplace_back(layout_, T);
  }
  learner_seat_.assign(E, 0);
  if (partner_)
    for (int e = 0; e < E; ++e) learner_seat_[e] = static_cast<int>(rng.Below(2));
  // The partner's observations and recurrent state (lossless for CNN partners, the 96 features
  // for an MLP partner), one row per environment.
  const bool partner_mlp = partner_ && partner_->mlp();
  const int F = ov::FeaturizeSize(2);
  nn::Tensor p_obs, p_h, p_logits, p_logp;
  std::vector<int> partner_action(E, 4);
  if (partner_) {
    if (partner_mlp) p_obs.Resize({E, F});
    else p_obs.Resize({E, W, H, static_cast<int>(cell26)});
    p_h.Resize({E, partner_->config().hidden});
  }
  std::vector<std::vector<float>> feat_scratch(pool_->num_threads(), std::vector<float>(2 * static_cast<size_t>(F)));
  nn::Tensor h_a({N, hidden}), h_c({N, hidden}), obs_t, cobs_t, logits, logp_t, v_t;
  const double f = std::max(0.0, 1.0 - static_cast<double>(env_steps_) / config_.shaping_horizon);
  st.shaping_factor = f;
  double sparse_total = 0, shaped_total = 0, deliveries = 0;
  std::vector<float> masks(N, 0);
  double inference = 0;
  const int threads = pool_->num_threads();
  std::vector<std::vector<float>> scratch(threads, std::vector<float>(2 * one));
  for (int t = 0; t < T; ++t) {
    float* o = obs_.data() + static_cast<size_t>(t) * N * one;
    float* co = cobs_.data() + static_cast<size_t>(t) * N * 2 * one;
    // Encode every seat (own view) and the critic's [own, other] planes, in parallel.
    pool_->ParallelFor(threads, [&](int k) {
      std::vector<float>& buf = scratch[k];
      for (int e = k; e < E; e += threads) {
        ov::EncodeLosslessBoth(layout_, envs[e].state(), T, buf.data());
        for (int s = 0; s < 2; ++s) {
          if (partner_ && s != learner_seat_[e]) continue;
          const int n = partner_ ? e : 2 * e + s;
          const float* own = buf.data() + s * one;
          const float* other = buf.data() + (1 - s) * one;
          std::copy(own, own + one, o + n * one);
          float* c = co + n * 2 * one;
          for (size_t cell = 0; cell < one / cell26; ++cell) {
            std::copy(own + cell * cell26, own + (cell + 1) * cell26, c + cell * 2 * cell26);
            std::copy(other + cell * cell26, other + (cell + 1) * cell26, c + cell * 2 * cell26 + cell26);
          }
        }
        if (partner_) {
          const int ps = 1 - learner_seat_[e];
          if (partner_mlp) {
            std::vector<float>& fb = feat_scratch[k];
            ov::Featurize(layout_, envs[e].state(), ov::FeatureMode::kDefault, fb.data());
            std::copy(fb.begin() + ps * F, fb.begin() + (ps + 1) * F, p_obs.data() + static_cast<size_t>(e) * F);
          } else {
            std::copy(buf.data() + ps * one, buf.data() + (ps + 1) * one, p_obs.data() + e * one);
          }
        }
      }
    });
    if (config_.recurrent && t % L == 0) {
      h_actor_[t / L] = h_a;
      h_critic_[t / L] = h_c;
    }
    std::fill(masks.begin(), masks.end(), t == 0 ? 0.f : 1.f);
    for (int n = 0; n < N; ++n) start_mask_[static_cast<size_t>(t) * N + n] = masks[n];
    const auto ti = Clock::now();
    SliceRows(obs_, static_cast<int64_t>(t) * N, N, obs_t);
    SliceRows(cobs_, static_cast<int64_t>(t) * N, N, cobs_t);
    // Actor and critic are separate networks: one thread each.
    pool_->ParallelFor(2, [&](int k) {
      if (k == 0) actor_->recurrent()->Step(obs_t, h_a, masks.data(), logits);
      else critic_->Step(cobs_t, h_c, masks.data(), v_t);
    });
    if (partner_) {
      if (partner_mlp) p_logits = partner_->mlp()->Forward(p_obs);
      else partner_->recurrent()->Step(p_obs, p_h, masks.data(), p_logits);
      nn::MaskedLogSoftmax(p_logits, nullptr, p_logp);
      for (int e = 0; e < E; ++e) partner_action[e] = nn::SampleCategorical(p_logp.data() + e * 6, 6, rng);
    }
    inference += Since(ti);
    nn::MaskedLogSoftmax(logits, nullptr, logp_t);
    for (int n = 0; n < N; ++n) {
      const size_t i = static_cast<size_t>(t) * N + n;
      const int a = nn::SampleCategorical(logp_t.data() + n * 6, 6, rng);
      actions_[i] = a;
      logp_[i] = logp_t.data()[n * 6 + a];
      values_[i] = v_t.data()[n];
    }
    pool_->ParallelFor(threads, [&](int k) {
      for (int e = k; e < E; e += threads) {
        const size_t i = static_cast<size_t>(t) * N + (partner_ ? e : 2 * e);
        uint8_t joint[2];
        if (partner_) {
          joint[learner_seat_[e]] = static_cast<uint8_t>(actions_[i]);
          joint[1 - learner_seat_[e]] = static_cast<uint8_t>(partner_action[e]);
        } else {
          joint[0] = static_cast<uint8_t>(actions_[i]);
          joint[1] = static_cast<uint8_t>(actions_[i + 1]);
        }
        const ov::StepResult& r = envs[e].Step(joint);
        const double team = r.sparse[0] + r.sparse[1];
        for (int s = 0; s < 2; ++s) {
          if (partner_ && s != learner_seat_[e]) continue;
          double bonus = 0;
          if (config_.placement_bonus > 0 &&
              (r.events[s] & ((1u << ov::kPottingOnion) | (1u << ov::kPottingTomato))))
            bonus = config_.placement_bonus;
          const size_t j = partner_ ? i : i + s;
          rewards_[j] = static_cast<float>(team + f * r.shaped[s] + bonus);
          if (t == T - 1) next_mask_[j] = 0;
        }
      }
    });
  }
  for (int e = 0; e < E; ++e) {
    sparse_total += envs[e].total_sparse();
    shaped_total += partner_ ? 2 * envs[e].shaped_by_agent()[learner_seat_[e]]
                             : envs[e].shaped_by_agent()[0] + envs[e].shaped_by_agent()[1];
    deliveries += envs[e].total_sparse() / 20.0;
  }
  st.sparse_return = sparse_total / E;
  st.shaped_return = shaped_total / (2.0 * E);
  st.deliveries = deliveries / E;
  st.inference_s = inference;
  env_steps_ += static_cast<int64_t>(E) * T;
}

void SelfPlayTrainer::Update(Rng& rng, IterationStats& st) {
  const int T = T_, N = N_;
  const size_t total = static_cast<size_t>(T) * N;
  // GAE on de-normalised values; the terminal value is masked out.
  std::vector<float> v_denorm(values_.size());
  for (size_t i = 0; i < values_.size(); ++i)
    v_denorm[i] = config_.value_norm ? value_norm_.Denormalize(values_[i]) : values_[i];
  adv_.assign(total, 0);
  returns_.assign(total, 0);
  ComputeGae(T, N, rewards_.data(), v_denorm.data(), next_mask_.data(),
             static_cast<float>(config_.gamma), static_cast<float>(config_.gae_lambda), adv_.data(),
             returns_.data());
  StandardizeAdvantages(adv_);
  // The batch is cut into 10-step time slices ("chunks": recurrent chunks, or plain pieces for
  // feed-forward nets); a minibatch is a set of chunks (all of them when minibatches = 1, else a
  // random partition per epoch) and gets one Adam step, its gradient accumulated chunk by chunk.
  const int L = config_.chunk_length;
  const int chunks = T / L;
  const int M = std::min(config_.minibatches, chunks);
  const double scale_all = 1.0 / static_cast<double>(chunks);
  std::vector<float> target(total), group_returns;
  auto actor_params = actor_->module().Parameters();
  auto critic_params = critic_->Parameters();
  auto actor_shard_params = actor_shard_->module().Parameters();
  auto critic_shard_params = critic_shard_->Parameters();
  auto sync = [](const nn::NamedParameters& from, const nn::NamedParameters& to) {
    for (size_t i = 0; i < from.size(); ++i)
      std::copy_n(from[i].second->value.data(), from[i].second->value.size(), to[i].second->value.data());
  };
  auto add_grads = [](const nn::NamedParameters& from, const nn::NamedParameters& to) {
    for (size_t i = 0; i < from.size(); ++i) {
      const float* g = from[i].second->grad.data();
      float* d = to[i].second->grad.data();
      for (int64_t j = 0; j < from[i].second->grad.size(); ++j) d[j] += g[j];
    }
  };
  double agn = 0, cgn = 0;
  nn::Tensor h0_zero({N, config_.hidden});
  std::vector<int> order(chunks);
  for (int c = 0; c < chunks; ++c) order[c] = c;
  const int64_t rows = static_cast<int64_t>(L) * N;
  // Each minibatch is split into two fixed shards of chunks (even / odd positions); shard k runs
  // the actor and the critic on its own replica, on thread k. The shard gradients are summed in
  // a fixed order, so the numbers do not depend on the thread count.
  struct Shard {
    nn::Tensor chunk_obs, chunk_cobs, d_out, d_outc;
    std::vector<float> d_v;
    double pl = 0, vl = 0, ent = 0, ratio = 0, clipf = 0;
  } shards[2];
  for (int epoch = 0; epoch < config_.ppo_epochs; ++epoch) {
    if (M > 1)
      for (int i = chunks - 1; i > 0; --i) std::swap(order[i], order[rng.Below(static_cast<uint32_t>(i + 1))]);
    std::vector<std::vector<int>> groups(M);
    for (int i = 0; i < chunks; ++i) groups[i * M / chunks].push_back(order[i]);
    for (const std::vector<int>& group : groups) {
      const double scale = 1.0 / static_cast<double>(group.size());
      // The value normaliser sees each minibatch's returns before its loss (§2.1.2).
      if (config_.value_norm) {
        group_returns.clear();
        for (int c : group)
          group_returns.insert(group_returns.end(), returns_.begin() + static_cast<int64_t>(c) * rows,
                               returns_.begin() + static_cast<int64_t>(c + 1) * rows);
        value_norm_.Update(group_returns.data(), group_returns.size());
      }
      for (int c : group)
        for (int64_t i = static_cast<int64_t>(c) * rows; i < static_cast<int64_t>(c + 1) * rows; ++i)
          target[i] = config_.value_norm ? value_norm_.Normalize(returns_[i]) : returns_[i];
      sync(actor_params, actor_shard_params);
      sync(critic_params, critic_shard_params);
      pool_->ParallelFor(2, [&](int k) {
        Shard& sh = shards[k];
        agents::RecurrentNet& actor = k == 0 ? *actor_->recurrent() : *actor_shard_->recurrent();
        agents::RecurrentNet& critic = k == 0 ? *critic_ : *critic_shard_;
        actor.ZeroGrad();
        critic.ZeroGrad();
        for (size_t g = static_cast<size_t>(k); g < group.size(); g += 2) {
          const int c = group[g];
          const int64_t first = static_cast<int64_t>(c) * rows;
          SliceRows(obs_, first, rows, sh.chunk_obs);
          const nn::Tensor& out = actor.ForwardSequence(sh.chunk_obs, L, config_.recurrent ? h_actor_[c] : h0_zero,
                                                        start_mask_.data() + first);
          sh.d_out.Resize({static_cast<int>(rows), 6});
          PolicyLossStats s = PolicyLoss(static_cast<int>(rows), 6, out.data(), actions_.data() + first,
                                         logp_.data() + first, adv_.data() + first, static_cast<float>(config_.clip),
                                         static_cast<float>(st.entropy_coef), sh.d_out.data());
          for (int64_t j = 0; j < sh.d_out.size(); ++j) sh.d_out.data()[j] *= static_cast<float>(scale);
          actor.BackwardSequence(sh.d_out);
          sh.pl += s.policy_loss * scale_all;
          sh.ent += s.entropy * scale_all;
          sh.ratio += s.ratio * scale_all;
          sh.clipf += s.clip_fraction * scale_all;

          SliceRows(cobs_, first, rows, sh.chunk_cobs);
          const nn::Tensor& v = critic.ForwardSequence(sh.chunk_cobs, L, config_.recurrent ? h_critic_[c] : h0_zero,
                                                       start_mask_.data() + first);
          sh.d_v.resize(static_cast<size_t>(rows));
          sh.vl += ValueLoss(static_cast<int>(rows), v.data(), values_.data() + first, target.data() + first,
                             static_cast<float>(config_.value_clip), static_cast<float>(config_.huber_delta),
                             sh.d_v.data()) * scale_all;
          sh.d_outc.Resize({static_cast<int>(rows), 1});
          for (int64_t j = 0; j < rows; ++j) sh.d_outc.data()[j] = static_cast<float>(sh.d_v[j] * scale);
          critic.BackwardSequence(sh.d_outc);
        }
      });
      add_grads(actor_shard_params, actor_params);
      add_grads(critic_shard_params, critic_params);
      agn += nn::ClipGradNorm(actor_params, static_cast<float>(config_.max_grad_norm)) / M;
      actor_opt_->Step();
      cgn += nn::ClipGradNorm(critic_params, static_cast<float>(config_.max_grad_norm)) / M;
      critic_opt_->Step();
    }
  }
  double pl = 0, vl = 0, ent = 0, ratio = 0, clipf = 0;
  for (const Shard& sh : shards) {
    pl += sh.pl;
    vl += sh.vl;
    ent += sh.ent;
    ratio += sh.ratio;
    clipf += sh.clipf;
  }
  const double inv = 1.0 / config_.ppo_epochs;
  st.policy_loss = pl * inv;
  st.value_loss = vl * inv;
  st.entropy = ent * inv;
  st.ratio = ratio * inv;
  st.clip_fraction = clipf * inv;
  st.actor_grad_norm = agn * inv;
  st.critic_grad_norm = cgn * inv;
}

IterationStats SelfPlayTrainer::Iterate() {
  IterationStats st;
  st.entropy_coef = config_.EntropyCoefAt(static_cast<double>(env_steps_) / static_cast<double>(config_.env_steps));
  Rng rng = Rng(seed_).Fork(1000 + static_cast<uint64_t>(iteration_));
  const auto t0 = Clock::now();
  Rollout(rng, st);
  st.rollout_s = Since(t0);
  const auto t1 = Clock::now();
  Rng update_rng = Rng(seed_).Fork(1u << 30 | static_cast<uint64_t>(iteration_));
  Update(update_rng, st);
  st.update_s = Since(t1);
  ++iteration_;
  st.iteration = iteration_;
  st.env_steps = env_steps_;
  return st;
}

void SelfPlayTrainer::SaveState(const std::string& dir) {
  namespace fs = std::filesystem;
  fs::create_directories(dir);
  agents::CheckpointConfig ac = actor_->config();
  ac.steps = env_steps_;
  std::map<std::string, nn::Tensor> state;
  for (auto& [k, t] : critic_->State()) state["critic." + k] = t;
  for (auto& [k, t] : actor_opt_->StateDict()) state["actor_opt." + k] = t;
  for (auto& [k, t] : critic_opt_->StateDict()) state["critic_opt." + k] = t;
  agents::SaveCheckpoint(dir, *actor_);
  nn::WriteSafetensors(dir + "/trainer.safetensors", state, {});
  nlohmann::json j = {{"iteration", iteration_},
                      {"env_steps", env_steps_},
                      {"seed", seed_},
                      {"value_norm", {value_norm_.running_mean(), value_norm_.running_mean_sq(), value_norm_.debias()}}};
  std::ofstream(dir + "/trainer.json") << j.dump(2) << "\n";
}

void SelfPlayTrainer::LoadState(const std::string& dir) {
  auto loaded = agents::LoadCheckpoint(dir);
  actor_->module().LoadState(loaded->module().State());
  nn::SafetensorsFile f = nn::ReadSafetensors(dir + "/trainer.safetensors");
  std::map<std::string, nn::Tensor> critic, aopt, copt;
  for (auto& [k, t] : f.tensors) {
    if (k.rfind("critic.", 0) == 0) critic[k.substr(7)] = t;
    else if (k.rfind("actor_opt.", 0) == 0) aopt[k.substr(10)] = t;
    else if (k.rfind("critic_opt.", 0) == 0) copt[k.substr(11)] = t;
  }
  critic_->LoadState(critic);
  actor_opt_->LoadStateDict(aopt);
  critic_opt_->LoadStateDict(copt);
  std::ifstream in(dir + "/trainer.json");
  std::stringstream ss;
  ss << in.rdbuf();
  nlohmann::json j = nlohmann::json::parse(ss.str(), nullptr, false);
  if (j.is_discarded() || !j.contains("iteration")) throw InputError(dir + "/trainer.json: not a trainer state");
  iteration_ = j["iteration"].get<int64_t>();
  env_steps_ = j["env_steps"].get<int64_t>();
  value_norm_.SetState(j["value_norm"][0].get<double>(), j["value_norm"][1].get<double>(),
                       j["value_norm"][2].get<double>());
}

}  // namespace goat::training
