#include "training/mappo.h"

#include <algorithm>
#include <set>

#include "game/check.h"
#include "game/encodings.h"

namespace goat::training {

namespace {

void Sync(const nn::NamedParameters& from, const nn::NamedParameters& to) {
  for (size_t i = 0; i < from.size(); ++i) {
    std::copy_n(from[i].second->value.data(), from[i].second->value.size(), to[i].second->value.data());
    to[i].second->Touch();
  }
}

void AddGrads(const nn::NamedParameters& from, const nn::NamedParameters& to) {
  for (size_t i = 0; i < from.size(); ++i) {
    const float* g = from[i].second->grad.data();
    float* d = to[i].second->grad.data();
    for (int64_t j = 0; j < from[i].second->grad.size(); ++j) d[j] += g[j];
  }
}

}  // namespace

Mappo::Mappo(const TrainConfig& config, const agents::CheckpointConfig& actor_config, int critic_channels,
             uint64_t seed, ThreadPool* pool, int critics)
    : config_(config), critic_channels_(critic_channels), pool_(pool) {
  GOAT_CHECK(pool_ != nullptr && critics >= 1, "Mappo: a thread pool and at least one critic");
  if (actor_config.type == "mlp") throw InputError("MAPPO trains CNN actors (recurrent or feedforward)");
  actor_ = std::make_unique<agents::ActorNetwork>(actor_config);
  actor_shard_ = std::make_unique<agents::ActorNetwork>(actor_config);
  agents::NetConfig cc{actor_config.width, actor_config.height, critic_channels, config.hidden, 1,
                       config.recurrent, 1.0f};
  cc.conv = actor_config.conv;
  Rng init(seed);
  Rng a = init.Fork(1);
  actor_->Init(a);
  nn::AdamOptions ao;
  ao.lr = static_cast<float>(config.lr_actor);
  ao.eps = static_cast<float>(config.adam_eps);
  ao.weight_decay = static_cast<float>(config.weight_decay);
  actor_opt_ = std::make_unique<nn::Adam>(actor_->module().Parameters(), ao);
  ao.lr = static_cast<float>(config.lr_critic);
  critics_.resize(critics);
  for (int k = 0; k < critics; ++k) {
    Critic& c = critics_[k];
    c.net = std::make_unique<agents::RecurrentNet>(cc);
    c.shard = std::make_unique<agents::RecurrentNet>(cc);
    Rng r = init.Fork(2 + static_cast<uint64_t>(k));
    c.net->Init(r);
    c.opt = std::make_unique<nn::Adam>(c.net->Parameters(), ao);
  }
}

void Mappo::ComputeAdvantages(TrajectoryBuffer& b, int critic) const {
  const ValueNorm& norm = critics_[critic].norm;
  std::vector<float> v_denorm(b.values.size());
  for (size_t i = 0; i < b.values.size(); ++i)
    v_denorm[i] = config_.value_norm ? norm.Denormalize(b.values[i]) : b.values[i];
  b.advantages.assign(b.samples(), 0);
  b.returns.assign(b.samples(), 0);
  ComputeGae(b.T, b.N, b.rewards.data(), v_denorm.data(), b.next_mask.data(), static_cast<float>(config_.gamma),
             static_cast<float>(config_.gae_lambda), b.advantages.data(), b.returns.data());
  StandardizeAdvantages(b.advantages);
}

MappoStats Mappo::Update(const std::vector<UpdateTerm>& terms, double entropy_coef, Rng& rng) {
  GOAT_CHECK(!terms.empty(), "Mappo::Update: no buffers");
  const int L = config_.chunk_length;
  const int chunks = terms[0].buffer->chunks();
  for (const UpdateTerm& u : terms) {
    GOAT_CHECK(u.buffer && u.buffer->chunks() == chunks && u.buffer->chunk_length == L,
               "Mappo::Update: buffers of one update need the same chunks");
    GOAT_CHECK(u.critic >= 0 && u.critic < num_critics(), "Mappo::Update: no such critic");
    GOAT_CHECK(u.buffer->advantages.size() == u.buffer->samples(), "Mappo::Update: advantages not computed");
    GOAT_CHECK(u.buffer->critic_obs.dim(3) == critic_channels_, "Mappo::Update: critic input planes");
  }
  std::set<int> used;
  for (const UpdateTerm& u : terms) used.insert(u.critic);
  const int M = std::min(config_.minibatches, chunks);
  const double scale_all = 1.0 / static_cast<double>(chunks);
  const size_t K = terms.size();
  std::vector<std::vector<float>> target(K);
  for (size_t k = 0; k < K; ++k) target[k].assign(terms[k].buffer->samples(), 0);
  std::vector<float> group_returns;
  auto actor_params = actor_->module().Parameters();
  auto actor_shard_params = actor_shard_->module().Parameters();
  std::vector<nn::NamedParameters> critic_params(critics_.size()), critic_shard_params(critics_.size());
  for (size_t c = 0; c < critics_.size(); ++c) {
    critic_params[c] = critics_[c].net->Parameters();
    critic_shard_params[c] = critics_[c].shard->Parameters();
  }
  std::vector<int> order(chunks);
  for (int c = 0; c < chunks; ++c) order[c] = c;
  struct Shard {
    nn::Tensor chunk_obs, chunk_cobs, d_out, d_outc, h0_zero;
    std::vector<float> d_v, adv;
    std::vector<MappoStats> terms;
  } shards[2];
  for (Shard& sh : shards) sh.terms.assign(K, MappoStats());
  double agn = 0;
  std::vector<double> cgn(critics_.size(), 0.0);
  for (int epoch = 0; epoch < config_.ppo_epochs; ++epoch) {
    if (M > 1)
      for (int i = chunks - 1; i > 0; --i) std::swap(order[i], order[rng.Below(static_cast<uint32_t>(i + 1))]);
    std::vector<std::vector<int>> groups(M);
    for (int i = 0; i < chunks; ++i) groups[i * M / chunks].push_back(order[i]);
    for (const std::vector<int>& group : groups) {
      const double scale = 1.0 / static_cast<double>(group.size());
      for (size_t k = 0; k < K; ++k) {
        const TrajectoryBuffer& b = *terms[k].buffer;
        const int64_t rows = static_cast<int64_t>(L) * b.N;
        ValueNorm& norm = critics_[terms[k].critic].norm;
        // The value normaliser sees each minibatch's returns before its loss (§2.1.2).
        if (config_.value_norm) {
          group_returns.clear();
          for (int c : group)
            group_returns.insert(group_returns.end(), b.returns.begin() + static_cast<int64_t>(c) * rows,
                                 b.returns.begin() + static_cast<int64_t>(c + 1) * rows);
          norm.Update(group_returns.data(), group_returns.size());
        }
        for (int c : group)
          for (int64_t i = static_cast<int64_t>(c) * rows; i < static_cast<int64_t>(c + 1) * rows; ++i)
            target[k][i] = config_.value_norm ? norm.Normalize(b.returns[i]) : b.returns[i];
      }
      Sync(actor_params, actor_shard_params);
      for (int c : used) Sync(critic_params[c], critic_shard_params[c]);
      pool_->ParallelFor(2, [&](int s) {
        Shard& sh = shards[s];
        agents::RecurrentNet& actor = s == 0 ? *actor_->recurrent() : *actor_shard_->recurrent();
        actor.ZeroGrad();
        for (int c : used) (s == 0 ? *critics_[c].net : *critics_[c].shard).ZeroGrad();
        for (size_t k = 0; k < K; ++k) {
          const UpdateTerm& u = terms[k];
          const TrajectoryBuffer& b = *u.buffer;
          agents::RecurrentNet& critic = s == 0 ? *critics_[u.critic].net : *critics_[u.critic].shard;
          const int64_t rows = static_cast<int64_t>(L) * b.N;
          MappoStats& ts = sh.terms[k];
          if (!config_.recurrent) sh.h0_zero.Resize({b.N, config_.hidden});
          for (size_t g = static_cast<size_t>(s); g < group.size(); g += 2) {
            const int c = group[g];
            const int64_t first = static_cast<int64_t>(c) * rows;
            sh.chunk_obs = nn::Tensor::RowsView(b.obs, first, rows);  // no copy
            const nn::Tensor& out = actor.ForwardSequence(sh.chunk_obs, L, config_.recurrent ? b.h_actor[c] : sh.h0_zero,
                                                          b.start_mask.data() + first);
            sh.d_out.Resize({static_cast<int>(rows), 6});
            // The term's weight scales its advantages inside the clipped objective (a negative
            // weight is PPO towards lower returns, with the trust region intact); the entropy
            // bonus is the same for every term.
            const float* adv = b.advantages.data() + first;
            if (u.weight != 1.0) {
              sh.adv.assign(adv, adv + rows);
              for (float& x : sh.adv) x *= static_cast<float>(u.weight);
              adv = sh.adv.data();
            }
            PolicyLossStats ps = PolicyLoss(static_cast<int>(rows), 6, out.data(), b.actions.data() + first,
                                            b.log_probs.data() + first, adv, static_cast<float>(config_.clip),
                                            static_cast<float>(entropy_coef), sh.d_out.data());
            const float w = static_cast<float>(scale);
            for (int64_t j = 0; j < sh.d_out.size(); ++j) sh.d_out.data()[j] *= w;
            actor.BackwardSequence(sh.d_out);
            ts.policy_loss += ps.policy_loss * scale_all;
            ts.entropy += ps.entropy * scale_all;
            ts.ratio += ps.ratio * scale_all;
            ts.clip_fraction += ps.clip_fraction * scale_all;

            sh.chunk_cobs = nn::Tensor::RowsView(b.critic_obs, first, rows);
            const nn::Tensor& v = critic.ForwardSequence(sh.chunk_cobs, L, config_.recurrent ? b.h_critic[c] : sh.h0_zero,
                                                         b.start_mask.data() + first);
            sh.d_v.resize(static_cast<size_t>(rows));
            ts.value_loss += ValueLoss(static_cast<int>(rows), v.data(), b.values.data() + first,
                                       target[k].data() + first, static_cast<float>(config_.value_clip),
                                       static_cast<float>(config_.huber_delta), sh.d_v.data()) *
                             scale_all;
            sh.d_outc.Resize({static_cast<int>(rows), 1});
            for (int64_t j = 0; j < rows; ++j) sh.d_outc.data()[j] = static_cast<float>(sh.d_v[j] * scale);
            critic.BackwardSequence(sh.d_outc);
          }
        }
      });
      AddGrads(actor_shard_params, actor_params);
      for (int c : used) AddGrads(critic_shard_params[c], critic_params[c]);
      agn += nn::ClipGradNorm(actor_params, static_cast<float>(config_.max_grad_norm)) / M;
      actor_opt_->Step();
      for (int c : used) {
        cgn[c] += nn::ClipGradNorm(critic_params[c], static_cast<float>(config_.max_grad_norm)) / M;
        critics_[c].opt->Step();
      }
    }
  }
  const double inv = 1.0 / config_.ppo_epochs;
  last_terms_.assign(K, MappoStats());
  for (size_t k = 0; k < K; ++k) {
    MappoStats& t = last_terms_[k];
    for (const Shard& sh : shards) {
      t.policy_loss += sh.terms[k].policy_loss;
      t.value_loss += sh.terms[k].value_loss;
      t.entropy += sh.terms[k].entropy;
      t.ratio += sh.terms[k].ratio;
      t.clip_fraction += sh.terms[k].clip_fraction;
    }
    t.policy_loss *= inv;
    t.value_loss *= inv;
    t.entropy *= inv;
    t.ratio *= inv;
    t.clip_fraction *= inv;
    t.actor_grad_norm = agn * inv;
    t.critic_grad_norm = cgn[terms[k].critic] * inv;
  }
  return last_terms_[0];
}

std::map<std::string, nn::Tensor> Mappo::State() const {
  std::map<std::string, nn::Tensor> state;
  for (size_t c = 0; c < critics_.size(); ++c) {
    const std::string p = CriticPrefix(static_cast<int>(c));
    for (auto& [k, t] : critics_[c].net->State()) state[p + "." + k] = t;
    for (auto& [k, t] : critics_[c].opt->StateDict()) state[p + "_opt." + k] = t;
  }
  for (auto& [k, t] : actor_opt_->StateDict()) state["actor_opt." + k] = t;
  return state;
}

std::vector<std::array<double, 3>> Mappo::ValueNormState() const {
  std::vector<std::array<double, 3>> out;
  for (const Critic& c : critics_) out.push_back({c.norm.running_mean(), c.norm.running_mean_sq(), c.norm.debias()});
  return out;
}

void Mappo::LoadState(const std::map<std::string, nn::Tensor>& tensors,
                      const std::vector<std::array<double, 3>>& norms) {
  if (norms.size() != critics_.size())
    throw InputError("trainer state has " + std::to_string(norms.size()) + " value normalisers, the trainer " +
                     std::to_string(critics_.size()));
  std::map<std::string, nn::Tensor> aopt;
  std::vector<std::map<std::string, nn::Tensor>> net(critics_.size()), opt(critics_.size());
  for (const auto& [k, t] : tensors) {
    if (k.rfind("actor_opt.", 0) == 0) {
      aopt[k.substr(10)] = t;
      continue;
    }
    bool matched = false;
    for (size_t c = 0; c < critics_.size() && !matched; ++c) {
      const std::string p = CriticPrefix(static_cast<int>(c));
      if (k.rfind(p + ".", 0) == 0) net[c][k.substr(p.size() + 1)] = t, matched = true;
      else if (k.rfind(p + "_opt.", 0) == 0) opt[c][k.substr(p.size() + 5)] = t, matched = true;
    }
    if (!matched) throw InputError("trainer state: unexpected tensor " + k);
  }
  actor_opt_->LoadStateDict(aopt);
  for (size_t c = 0; c < critics_.size(); ++c) {
    critics_[c].net->LoadState(net[c]);
    critics_[c].opt->LoadStateDict(opt[c]);
    critics_[c].norm.SetState(norms[c][0], norms[c][1], norms[c][2]);
  }
}

}  // namespace goat::training
