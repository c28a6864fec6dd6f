#include "training/crg/episodes.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "agents/nn/heads.h"
#include "game/check.h"
#include "training/ppo.h"

namespace goat::training {

int64_t CrgBatch::Valid() const {
  return static_cast<int64_t>(std::accumulate(valid.begin(), valid.end(), 0.0));
}

// ---- Players -----------------------------------------------------------------------------------

void CrgNetPlayer::Begin(int n) {
  if (net_.recurrent()) {
    h_.Resize({2 * n, net_.hidden()});
    h_.SetZero();
  }
}

void CrgNetPlayer::Act(const std::vector<crg::State>& s, const std::vector<int>& envs, const std::vector<int>& seats,
                       std::vector<int>& out, Rng& rng) {
  const int m = static_cast<int>(envs.size());
  out.resize(m);
  if (m == 0) return;
  x_.Resize({m, 4});
  for (int i = 0; i < m; ++i) CrgObserve(s[envs[i]], seats[i], x_.data() + 4 * i);
  if (z_dim_ > 0) {
    side_.Resize({m, z_dim_});
    for (int i = 0; i < m; ++i) {
      GOAT_CHECK(envs[i] < static_cast<int>(z_.size()), "CrgNetPlayer: no latent for an environment");
      std::copy_n(z_[envs[i]].data(), z_dim_, side_.data() + static_cast<int64_t>(i) * z_dim_);
    }
  }
  const nn::Tensor* side = z_dim_ > 0 ? &side_ : nullptr;
  if (net_.recurrent()) {
    const int H = net_.hidden();
    hb_.Resize({m, H});
    for (int i = 0; i < m; ++i) std::copy_n(h_.data() + static_cast<int64_t>(envs[i] * 2 + seats[i]) * H, H, hb_.data() + static_cast<int64_t>(i) * H);
    net_.Step(x_, side, &hb_, out_);
    for (int i = 0; i < m; ++i) std::copy_n(hb_.data() + static_cast<int64_t>(i) * H, H, h_.data() + static_cast<int64_t>(envs[i] * 2 + seats[i]) * H);
  } else {
    net_.Step(x_, side, nullptr, out_);
  }
  nn::MaskedLogSoftmax(out_, nullptr, logp_);
  for (int i = 0; i < m; ++i) out[i] = nn::SampleCategorical(logp_.data() + 5 * i, 5, rng);
}

namespace {

class HeuristicPlayer : public CrgPlayer {
 public:
  explicit HeuristicPlayer(int id) : id_(id) { crg::Heuristic check(id); }
  void Begin(int n) override { h_.assign(n, crg::Heuristic(id_)); }
  void Act(const std::vector<crg::State>& s, const std::vector<int>& envs, const std::vector<int>& seats,
           std::vector<int>& out, Rng& rng) override {
    out.resize(envs.size());
    for (size_t i = 0; i < envs.size(); ++i) out[i] = h_[envs[i]].Act(s[envs[i]], seats[i], rng);
  }

 private:
  int id_;
  std::vector<crg::Heuristic> h_;
};

}  // namespace

std::unique_ptr<CrgPlayer> MakeHeuristicPlayer(int id) { return std::make_unique<HeuristicPlayer>(id); }

std::vector<double> PlayCrgEpisodes(int n, const std::function<CrgPlayer*(int, int)>& who,
                                    const std::function<bool(int, int)>& record, CrgBatch* batch,
                                    std::vector<CrgEpisode>* episodes, Rng& rng) {
  std::vector<crg::State> st(n);
  std::vector<CrgPlayer*> players;
  std::vector<std::array<CrgPlayer*, 2>> seat(n);
  std::vector<std::pair<int, int>> recorded;
  for (int e = 0; e < n; ++e) {
    st[e] = crg::Reset(rng);
    for (int s = 0; s < 2; ++s) {
      seat[e][s] = who(e, s);
      GOAT_CHECK(seat[e][s], "PlayCrgEpisodes: no player");
      if (std::find(players.begin(), players.end(), seat[e][s]) == players.end()) players.push_back(seat[e][s]);
      if (batch && record(e, s)) recorded.push_back({e, s});
    }
  }
  if (episodes) {
    episodes->assign(n, {});
    for (int e = 0; e < n; ++e) (*episodes)[e].start = {st[e].x[0], st[e].y[0], st[e].x[1], st[e].y[1]};
  }
  for (CrgPlayer* p : players) p->Begin(n);
  const int B = static_cast<int>(recorded.size());
  if (batch) {
    batch->B = B;
    batch->obs.assign(static_cast<size_t>(crg::kMaxSteps) * B * 4, 0.f);
    batch->actions.assign(static_cast<size_t>(crg::kMaxSteps) * B, 0);
    batch->rewards.assign(static_cast<size_t>(crg::kMaxSteps) * B, 0.f);
    batch->valid.assign(static_cast<size_t>(crg::kMaxSteps) * B, 0.f);
  }
  std::vector<double> ret(n, 0.0);
  std::vector<std::array<int, 2>> act(n);
  std::vector<int> envs, seats, out;
  int T = 0;
  for (int t = 0; t < crg::kMaxSteps; ++t) {
    bool any = false;
    for (int e = 0; e < n; ++e) any = any || !st[e].done;
    if (!any) break;
    for (CrgPlayer* p : players) {
      envs.clear();
      seats.clear();
      for (int e = 0; e < n; ++e)
        for (int s = 0; s < 2; ++s)
          if (!st[e].done && seat[e][s] == p) envs.push_back(e), seats.push_back(s);
      p->Act(st, envs, seats, out, rng);
      for (size_t i = 0; i < envs.size(); ++i) act[envs[i]][seats[i]] = out[i];
    }
    for (int b = 0; b < B; ++b) {
      const auto [e, s] = recorded[b];
      if (st[e].done) continue;
      CrgObserve(st[e], s, batch->obs.data() + (static_cast<size_t>(t) * B + b) * 4);
      batch->actions[static_cast<size_t>(t) * B + b] = act[e][s];
      batch->valid[static_cast<size_t>(t) * B + b] = 1.f;
    }
    std::vector<double> r(n, 0.0);
    for (int e = 0; e < n; ++e) {
      if (st[e].done) continue;
      if (episodes) {
        (*episodes)[e].actions.push_back(static_cast<uint8_t>(act[e][0]));
        (*episodes)[e].actions.push_back(static_cast<uint8_t>(act[e][1]));
      }
      r[e] = crg::Step(st[e], act[e][0], act[e][1]);
      ret[e] += r[e];
    }
    for (int b = 0; b < B; ++b)
      if (batch->valid[static_cast<size_t>(t) * B + b] > 0) batch->rewards[static_cast<size_t>(t) * B + b] = static_cast<float>(r[recorded[b].first]);
    T = t + 1;
  }
  if (batch) {
    batch->T = T;
    batch->obs.resize(static_cast<size_t>(T) * B * 4);
    batch->actions.resize(static_cast<size_t>(T) * B);
    batch->rewards.resize(static_cast<size_t>(T) * B);
    batch->valid.resize(static_cast<size_t>(T) * B);
  }
  return ret;
}

double EvaluateCrgWithHeuristic(CrgPlayer& learner, int heuristic, int episodes, int envs, Rng& rng) {
  auto h = MakeHeuristicPlayer(heuristic);
  double sum = 0;
  for (int done = 0; done < episodes;) {
    const int n = std::min(envs, episodes - done);
    const auto r = PlayCrgEpisodes(n, [&](int, int s) { return s == 0 ? &learner : h.get(); },
                                   [](int, int) { return false; }, nullptr, nullptr, rng);
    for (double x : r) sum += x;
    done += n;
  }
  return sum / episodes;
}

// ---- PPO -----------------------------------------------------------------------------------------

CrgLearner::CrgLearner(const CrgOptions& o, bool recurrent, uint64_t seed)
    : o_(o), actor_(4, 0, o.hidden, crg::kNumActions, recurrent, 0.01f), critic_(4, 0, o.hidden, 1, recurrent, 1.f) {
  Rng rng(seed);
  actor_.Init(rng);
  critic_.Init(rng);
  const nn::AdamOptions ao{static_cast<float>(o.lr), 0.9f, 0.999f, 1e-5f, 0.f};
  actor_opt_ = std::make_unique<nn::Adam>(actor_.Parameters(), ao);
  critic_opt_ = std::make_unique<nn::Adam>(critic_.Parameters(), ao);
}

CrgPpoStats CrgLearner::Update(const CrgBatch& b) {
  const int T = b.T, B = b.B, N = T * B, A = crg::kNumActions;
  CrgPpoStats st;
  if (N == 0) return st;
  nn::Tensor obs({N, 4});
  std::copy(b.obs.begin(), b.obs.end(), obs.data());
  std::vector<int> idx;
  for (int i = 0; i < N; ++i)
    if (b.valid[i] > 0) idx.push_back(i);
  const int M = static_cast<int>(idx.size());
  // Values and log-probabilities at collection.
  std::vector<float> values(static_cast<size_t>(T + 1) * B, 0.f), next_mask(N, 0.f), adv(N), ret(N);
  {
    const nn::Tensor& v = critic_.Forward(obs, nullptr, T);
    for (int i = 0; i < N; ++i) values[i] = v[i];
  }
  for (int t = 0; t + 1 < T; ++t)
    for (int j = 0; j < B; ++j) next_mask[t * B + j] = b.valid[(t + 1) * B + j];
  ComputeGae(T, B, b.rewards.data(), values.data(), next_mask.data(), static_cast<float>(o_.gamma),
             static_cast<float>(o_.lambda), adv.data(), ret.data());
  nn::Tensor logp;
  nn::MaskedLogSoftmax(actor_.Forward(obs, nullptr, T), nullptr, logp);
  std::vector<float> adv_c(M), old_c(M), ret_c(M), vold_c(M), d_c(static_cast<size_t>(M) * A), dv_c(M);
  std::vector<int> act_c(M);
  for (int k = 0; k < M; ++k) {
    const int i = idx[k];
    adv_c[k] = adv[i];
    act_c[k] = b.actions[i];
    old_c[k] = logp[static_cast<int64_t>(i) * A + act_c[k]];
    ret_c[k] = ret[i];
    vold_c[k] = values[i];
  }
  StandardizeAdvantages(adv_c);
  nn::Tensor lc({M, A}), dl({N, A}), dv({N, 1});
  std::vector<float> vc(M);
  const nn::NamedParameters& ap = actor_params_.empty() ? (actor_params_ = actor_.Parameters()) : actor_params_;
  const nn::NamedParameters& cp = critic_params_.empty() ? (critic_params_ = critic_.Parameters()) : critic_params_;
  for (int epoch = 0; epoch < o_.ppo_epochs; ++epoch) {
    const nn::Tensor& logits = actor_.Forward(obs, nullptr, T);
    for (int k = 0; k < M; ++k) std::copy_n(logits.data() + static_cast<int64_t>(idx[k]) * A, A, lc.data() + static_cast<int64_t>(k) * A);
    const PolicyLossStats ps = PolicyLoss(M, A, lc.data(), act_c.data(), old_c.data(), adv_c.data(),
                                          static_cast<float>(o_.clip), static_cast<float>(o_.entropy_coef), d_c.data());
    dl.SetZero();
    for (int k = 0; k < M; ++k) std::copy_n(d_c.data() + static_cast<int64_t>(k) * A, A, dl.data() + static_cast<int64_t>(idx[k]) * A);
    actor_.ZeroGrad();
    actor_.Backward(dl);
    nn::ClipGradNorm(ap, static_cast<float>(o_.max_grad_norm));
    actor_opt_->Step();
    const nn::Tensor& v = critic_.Forward(obs, nullptr, T);
    for (int k = 0; k < M; ++k) vc[k] = v[idx[k]];
    st.value_loss = ValueLoss(M, vc.data(), vold_c.data(), ret_c.data(), static_cast<float>(o_.clip), 10.f, dv_c.data());
    dv.SetZero();
    for (int k = 0; k < M; ++k) dv[idx[k]] = dv_c[k];
    critic_.ZeroGrad();
    critic_.Backward(dv);
    nn::ClipGradNorm(cp, static_cast<float>(o_.max_grad_norm));
    critic_opt_->Step();
    st.policy_loss = ps.policy_loss;
    st.entropy = ps.entropy;
    st.clip_fraction = ps.clip_fraction;
  }
  return st;
}

void AddMepBonus(const std::vector<CrgNet*>& members, double alpha, CrgBatch& b) {
  const int NN = b.T * b.B, N = static_cast<int>(members.size());
  if (NN == 0 || N == 0) return;
  nn::Tensor obs({NN, 4});
  std::copy(b.obs.begin(), b.obs.end(), obs.data());
  std::vector<double> pbar(NN, 0.0);
  nn::Tensor logp;
  for (CrgNet* m : members) {
    GOAT_CHECK(!m->recurrent(), "AddMepBonus: members are feed-forward");
    nn::MaskedLogSoftmax(m->Forward(obs, nullptr, 1), nullptr, logp);
    for (int r = 0; r < NN; ++r) pbar[r] += std::exp(static_cast<double>(logp[static_cast<int64_t>(r) * crg::kNumActions + b.actions[r]])) / N;
  }
  for (int r = 0; r < NN; ++r)
    if (b.valid[r] > 0) b.rewards[r] += static_cast<float>(alpha * -std::log(std::max(pbar[r], 1e-300)));
}

}  // namespace goat::training
