#include "training/crg_methods.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <numeric>

#include "agents/nn/heads.h"
#include "agents/nn/safetensors.h"
#include "game/check.h"
#include "game/files.h"
#include "training/latent.h"
#include "training/ppo.h"

namespace goat::training {
using nlohmann::json;
namespace fs = std::filesystem;

CrgOptions CrgOptions::Preset(const std::string& name) {
  CrgOptions o;
  if (name == "full") return o;
  if (name == "fast") {
    o.coop_steps = 1000000;
    o.ppo_epochs = 5;
    o.member_steps = 500000;
    return o;
  }
  if (name == "smoke") {
    o.seeds = 2;
    o.members = 2;
    o.sp_seeds = 3;
    o.sp_held_out = 1;
    o.member_steps = 4000;
    o.coop_steps = 6000;
    o.envs = 16;
    o.ppo_epochs = 2;
    o.vae_epochs = 3;
    o.vae_batch = 16;
    o.vae_episodes_per_pair = 2;
    o.eval_episodes = 8;
    return o;
  }
  throw InputError("unknown CRG preset '" + name + "' (full, fast, smoke)");
}

// ---- CrgNet ------------------------------------------------------------------------------------

CrgNet::CrgNet(int in, int side, int hidden, int out, bool recurrent, float head_gain)
    : in_(in), side_(side), hid_(hidden), out_(out), rec_(recurrent), head_gain_(head_gain), a1_(in, hidden),
      a2_(hidden, hidden), s1_(std::max(side, 1), hidden), s2_(hidden, hidden), fuse_(2 * hidden, hidden),
      head_(hidden, out), gru_(hidden, hidden) {
  AddModule("fc1", a1_);
  AddModule("fc2", a2_);
  if (side_ > 0) {
    AddModule("side1", s1_);
    AddModule("side2", s2_);
    AddModule("fuse", fuse_);
  }
  if (rec_) AddModule("gru", gru_);
  AddModule("head", head_);
}

void CrgNet::Init(Rng& rng) {
  const float root2 = std::sqrt(2.f);
  a1_.InitOrthogonal(root2, rng);
  a2_.InitOrthogonal(root2, rng);
  if (side_ > 0) {
    s1_.InitDefault(rng);
    s2_.InitDefault(rng);
    fuse_.InitDefault(rng);
  }
  if (rec_) gru_.InitOrthogonal(rng);
  head_.InitOrthogonal(head_gain_, rng);
}

const nn::Tensor& CrgNet::Trunk(const nn::Tensor& x, const nn::Tensor* side) {
  GOAT_CHECK(x.dim(-1) == in_, "CrgNet: input width");
  a1_.Forward(x, t_[0]);
  ra1_.Forward(t_[0], t_[1]);
  a2_.Forward(t_[1], t_[2]);
  ra2_.Forward(t_[2], t_[3]);
  if (side_ == 0) return t_[3];
  GOAT_CHECK(side && side->dim(-1) == side_ && side->size() / side_ == x.size() / in_, "CrgNet: side input");
  s1_.Forward(*side, t_[4]);
  rs1_.Forward(t_[4], t_[5]);
  s2_.Forward(t_[5], t_[6]);
  rs2_.Forward(t_[6], t_[7]);
  const int64_t n = x.size() / in_;
  t_[8].Resize({static_cast<int>(n), 2 * hid_});
  for (int64_t r = 0; r < n; ++r) {
    std::copy_n(t_[3].data() + r * hid_, hid_, t_[8].data() + r * 2 * hid_);
    std::copy_n(t_[7].data() + r * hid_, hid_, t_[8].data() + r * 2 * hid_ + hid_);
  }
  fuse_.Forward(t_[8], t_[9]);
  rf_.Forward(t_[9], t_[10]);
  return t_[10];
}

const nn::Tensor& CrgNet::Forward(const nn::Tensor& x, const nn::Tensor* side, int T) {
  const nn::Tensor& g = Trunk(x, side);
  const int n = static_cast<int>(x.size() / in_);
  GOAT_CHECK(T > 0 && n % T == 0, "CrgNet: rows must be T·B");
  T_ = T;
  if (!rec_) {
    head_.Forward(g, t_[14]);
    return t_[14];
  }
  const int B = n / T;
  t_[11] = g;
  t_[11].Resize({T, B, hid_});
  h0_.Resize({B, hid_});
  h0_.SetZero();
  gru_.ForwardSequence(t_[11], h0_, nullptr, t_[12], hl_);
  t_[13] = t_[12];
  t_[13].Resize({n, hid_});
  head_.Forward(t_[13], t_[14]);
  return t_[14];
}

void CrgNet::Backward(const nn::Tensor& dy, nn::Tensor* d_side) {
  head_.Backward(dy, &d_[13]);
  const nn::Tensor* dg = &d_[13];
  if (rec_) {
    const int n = d_[13].dim(0), B = n / T_;
    d_[12] = d_[13];
    d_[12].Resize({T_, B, hid_});
    gru_.BackwardSequence(d_[12], nullptr, &d_[11], nullptr);
    d_[11].Resize({n, hid_});
    dg = &d_[11];
  }
  const nn::Tensor* dphi = dg;
  if (side_ > 0) {
    rf_.Backward(*dg, d_[9]);
    fuse_.Backward(d_[9], &d_[8]);
    const int n = d_[8].dim(0);
    d_[3].Resize({n, hid_});
    d_[7].Resize({n, hid_});
    for (int r = 0; r < n; ++r) {
      std::copy_n(d_[8].data() + static_cast<int64_t>(r) * 2 * hid_, hid_, d_[3].data() + static_cast<int64_t>(r) * hid_);
      std::copy_n(d_[8].data() + static_cast<int64_t>(r) * 2 * hid_ + hid_, hid_, d_[7].data() + static_cast<int64_t>(r) * hid_);
    }
    rs2_.Backward(d_[7], d_[6]);
    s2_.Backward(d_[6], &d_[5]);
    rs1_.Backward(d_[5], d_[4]);
    s1_.Backward(d_[4], d_side);
    dphi = &d_[3];
  }
  ra2_.Backward(*dphi, d_[2]);
  a2_.Backward(d_[2], &d_[1]);
  ra1_.Backward(d_[1], d_[0]);
  a1_.Backward(d_[0], nullptr);
}

void CrgNet::Step(const nn::Tensor& x, const nn::Tensor* side, nn::Tensor* h, nn::Tensor& out) {
  const nn::Tensor& g = Trunk(x, side);
  if (!rec_) {
    head_.Forward(g, out);
    return;
  }
  GOAT_CHECK(h && h->size() == g.size(), "CrgNet::Step: hidden state");
  gru_.Step(g, *h, t_[15]);
  *h = t_[15];
  head_.Forward(*h, out);
}

void CrgObserve(const crg::State& s, int player, float* out) {
  const std::array<int, 4> o = crg::Observe(s, player);
  for (int i = 0; i < 4; ++i) out[i] = o[i] / 4.f;
}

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

// ---- The VAE -------------------------------------------------------------------------------------

CrgVae::CrgVae(const CrgOptions& o, uint64_t seed)
    : z_(o.z_dim), sigma_holder_(o.z_dim), log_sigma_(sigma_holder_.p),
      enc_(4, crg::kNumActions, o.hidden, o.z_dim, true, 0.01f), dec_(4, o.z_dim, o.hidden, crg::kNumActions, true, 0.01f) {
  Rng rng(seed);
  enc_.Init(rng);
  dec_.Init(rng);
  log_sigma_->value.SetZero();
  const nn::AdamOptions ao{static_cast<float>(o.vae_lr), 0.9f, 0.999f, 1e-5f, 1e-4f};
  nn::NamedParameters ep = enc_.Parameters();
  ep.push_back({"log_sigma", log_sigma_});
  enc_opt_ = std::make_unique<nn::Adam>(ep, ao);
  dec_opt_ = std::make_unique<nn::Adam>(dec_.Parameters(), ao);
}

int CrgVae::Inputs(const std::vector<CrgEpisode>& eps, const std::vector<std::pair<int, int>>& seqs, nn::Tensor& obs,
                   nn::Tensor& onehot, std::vector<int>& actions, std::vector<int>& length) {
  const int B = static_cast<int>(seqs.size());
  int T = 1;
  length.assign(B, 0);
  for (int b = 0; b < B; ++b) {
    length[b] = static_cast<int>(eps[seqs[b].first].actions.size() / 2);
    GOAT_CHECK(length[b] > 0, "CRG VAE: an empty episode");
    T = std::max(T, length[b]);
  }
  obs.Resize({T * B, 4});
  obs.SetZero();
  onehot.Resize({T * B, crg::kNumActions});
  onehot.SetZero();
  actions.assign(static_cast<size_t>(T) * B, -1);
  for (int b = 0; b < B; ++b) {
    const CrgEpisode& e = eps[seqs[b].first];
    const int seat = seqs[b].second;
    crg::State st;
    st.x = {e.start[0], e.start[2]};
    st.y = {e.start[1], e.start[3]};
    for (int t = 0; t < length[b]; ++t) {
      const int row = t * B + b, a = e.actions[2 * t + seat];
      CrgObserve(st, seat, obs.data() + static_cast<int64_t>(row) * 4);
      onehot[static_cast<int64_t>(row) * crg::kNumActions + a] = 1.f;
      actions[row] = a;
      crg::Step(st, e.actions[2 * t], e.actions[2 * t + 1]);
    }
  }
  return T;
}

CrgVae::Stats CrgVae::Batch(const std::vector<CrgEpisode>& eps, const std::vector<std::pair<int, int>>& seqs,
                            double beta, bool train, Rng& rng) {
  if (!train) return Pass(eps, seqs, beta, false, rng);
  const Stats s = Pass(eps, seqs, beta, true, rng);
  enc_opt_->Step();
  dec_opt_->Step();
  log_sigma_->Touch();
  return s;
}

CrgVae::Stats CrgVae::Gradient(const std::vector<CrgEpisode>& eps, const std::vector<std::pair<int, int>>& seqs,
                               double beta, Rng& rng) {
  return Pass(eps, seqs, beta, true, rng);
}

CrgVae::Stats CrgVae::Pass(const std::vector<CrgEpisode>& eps, const std::vector<std::pair<int, int>>& seqs,
                           double beta, bool train, Rng& rng) {
  nn::Tensor obs, onehot;
  std::vector<int> actions, length;
  const int T = Inputs(eps, seqs, obs, onehot, actions, length);
  const int B = static_cast<int>(seqs.size()), Z = z_, A = crg::kNumActions, N = T * B;
  const nn::Tensor& mu_all = enc_.Forward(obs, &onehot, T);
  std::vector<float> mu(static_cast<size_t>(B) * Z), xi(static_cast<size_t>(B) * Z, 0.f), sigma(Z);
  for (int d = 0; d < Z; ++d) sigma[d] = std::exp(log_sigma_->value[d]);
  for (int b = 0; b < B; ++b)
    std::copy_n(mu_all.data() + static_cast<int64_t>((length[b] - 1) * B + b) * Z, Z, mu.data() + static_cast<int64_t>(b) * Z);
  nn::Tensor side({N, Z});
  for (int b = 0; b < B; ++b) {
    std::vector<float> z(Z);
    for (int d = 0; d < Z; ++d) {
      if (train) xi[b * Z + d] = nn::StandardNormal(rng);
      z[d] = mu[b * Z + d] + (train ? sigma[d] * xi[b * Z + d] : 0.f);
    }
    for (int t = 0; t < T; ++t) std::copy(z.begin(), z.end(), side.data() + static_cast<int64_t>(t * B + b) * Z);
  }
  nn::Tensor logp;
  nn::MaskedLogSoftmax(dec_.Forward(obs, &side, T), nullptr, logp);
  Stats s;
  s.sequences = B;
  double ll = 0, kl = 0;
  int64_t correct = 0, steps = 0;
  for (int i = 0; i < N; ++i) {
    if (actions[i] < 0) continue;
    ll += logp[static_cast<int64_t>(i) * A + actions[i]];
    correct += nn::ArgMax(logp.data() + static_cast<int64_t>(i) * A, A) == actions[i];
    ++steps;
  }
  for (int b = 0; b < B; ++b)
    for (int d = 0; d < Z; ++d) {
      const double m = mu[b * Z + d], sg = sigma[d];
      kl += 0.5 * (sg * sg + m * m - 1) - std::log(sg);
    }
  s.ll = ll / B;
  s.kl = kl / B;
  s.loss = -s.ll + beta * s.kl;
  s.steps = steps;
  s.accuracy = steps ? static_cast<double>(correct) / steps : 0;
  if (!train) return s;
  // Decoder: d(−LL/B)/dlogits = (p − onehot(a)) / B on played steps.
  nn::Tensor dlogits({N, A});
  for (int i = 0; i < N; ++i) {
    if (actions[i] < 0) continue;
    for (int k = 0; k < A; ++k)
      dlogits[static_cast<int64_t>(i) * A + k] = (std::exp(logp[static_cast<int64_t>(i) * A + k]) - (k == actions[i] ? 1.f : 0.f)) / B;
  }
  dec_.ZeroGrad();
  nn::Tensor dside;
  dec_.Backward(dlogits, &dside);
  // Encoder: dz_b = Σ_t dside; dμ = dz + β μ / B; d log σ = Σ_b dz ξ σ + β (σ² − 1) / B · B.
  nn::Tensor dmu({N, Z});
  enc_.ZeroGrad();
  log_sigma_->grad.SetZero();
  for (int b = 0; b < B; ++b) {
    const int64_t row = static_cast<int64_t>((length[b] - 1) * B + b) * Z;
    for (int d = 0; d < Z; ++d) {
      double dz = 0;
      for (int t = 0; t < T; ++t) dz += dside[static_cast<int64_t>(t * B + b) * Z + d];
      const double m = mu[b * Z + d];
      dmu[row + d] = static_cast<float>(dz + beta * m / B);
      log_sigma_->grad[d] += static_cast<float>(dz * xi[b * Z + d] * sigma[d] + beta * (sigma[d] * sigma[d] - 1.0) / B);
    }
  }
  enc_.Backward(dmu, nullptr);
  return s;
}

std::vector<std::vector<float>> CrgVae::Encode(const std::vector<CrgEpisode>& eps,
                                               const std::vector<std::pair<int, int>>& seqs) {
  nn::Tensor obs, onehot;
  std::vector<int> actions, length;
  const int T = Inputs(eps, seqs, obs, onehot, actions, length);
  const int B = static_cast<int>(seqs.size());
  const nn::Tensor& mu_all = enc_.Forward(obs, &onehot, T);
  std::vector<std::vector<float>> out(B);
  for (int b = 0; b < B; ++b) {
    const float* m = mu_all.data() + static_cast<int64_t>((length[b] - 1) * B + b) * z_;
    out[b].assign(m, m + z_);
  }
  return out;
}

std::map<std::string, nn::Tensor> CrgVae::State() {
  std::map<std::string, nn::Tensor> s;
  for (auto& [k, v] : enc_.State()) s["encoder." + k] = v;
  for (auto& [k, v] : dec_.State()) s["decoder." + k] = v;
  s["log_sigma"] = log_sigma_->value;
  return s;
}

void CrgVae::LoadState(const std::map<std::string, nn::Tensor>& s) {
  std::map<std::string, nn::Tensor> e, d;
  for (const auto& [k, v] : s) {
    if (k.rfind("encoder.", 0) == 0) e[k.substr(8)] = v;
    else if (k.rfind("decoder.", 0) == 0) d[k.substr(8)] = v;
  }
  enc_.LoadState(e);
  dec_.LoadState(d);
  const auto it = s.find("log_sigma");
  if (it == s.end() || it->second.size() != z_) throw InputError("CRG VAE state: log_sigma missing or of the wrong size");
  std::copy_n(it->second.data(), z_, log_sigma_->value.data());
  log_sigma_->Touch();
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

// ---- Populations, cooperators and the reproduction ------------------------------------------------

namespace {

using Log = std::function<void(const std::string&)>;

std::string Fmt(const char* f, double a, double b = 0, double c = 0, double d = 0) {
  char buf[256];
  std::snprintf(buf, sizeof buf, f, a, b, c, d);
  return buf;
}

// A population member's actor snapshots and the returns they were picked by.
struct Snapshots {
  std::map<std::string, nn::Tensor> init, mid, final;
  json picked;  // {"r_max", "init": {"steps", "return"}, "mid": …, "final": …}
};

// A snapshot taken before an update with the mean return of the episodes it just played.
struct Logged {
  int64_t steps;
  double ret;
  std::map<std::string, nn::Tensor> actor;
};

// Init / mid / final as §2.2.1 picks them: r_max the best logged return; for the targets 0,
// ½·r_max and r_max the logged snapshot closest in return (ties: the earliest for init and mid,
// the latest for final).
void PickByReturn(const std::vector<Logged>& log, Snapshots& s) {
  GOAT_CHECK(!log.empty(), "PickByReturn: nothing logged");
  double r_max = 0;
  for (const Logged& l : log) r_max = std::max(r_max, l.ret);
  auto closest = [&](double target, bool latest) {
    size_t best = 0;
    double bd = 1e300;
    for (size_t i = 0; i < log.size(); ++i) {
      const double d = std::fabs(log[i].ret - target);
      if (d < bd || (latest && d <= bd)) bd = d, best = i;
    }
    return best;
  };
  const size_t i0 = closest(0, false), i1 = closest(0.5 * r_max, false), i2 = closest(r_max, true);
  s.init = log[i0].actor;
  s.mid = log[i1].actor;
  s.final = log[i2].actor;
  auto at = [&](size_t i) { return json{{"steps", log[i].steps}, {"return", log[i].ret}}; };
  s.picked = {{"r_max", r_max}, {"init", at(i0)}, {"mid", at(i1)}, {"final", at(i2)}};
}

// Trains N feed-forward members by self-play in round robin, with the MEP bonus when alpha > 0
// (p̄ over all N pre-update members, added to the PPO reward only). Every 10th iteration of a
// member logs its snapshot with the (bonus-free) return of the episodes it played; init / mid /
// final are picked from those by return (§2.2.1). Also returns each picked final's self-play
// return.
std::vector<Snapshots> TrainCrgPopulation(const CrgOptions& o, int N, double alpha, uint64_t seed, const Log& log,
                                          const std::string& name, std::vector<double>* final_return) {
  std::vector<std::unique_ptr<CrgLearner>> L;
  std::vector<std::unique_ptr<CrgNetPlayer>> P;
  for (int i = 0; i < N; ++i) {
    L.push_back(std::make_unique<CrgLearner>(o, false, seed * 1000 + i + 1));
    P.push_back(std::make_unique<CrgNetPlayer>(L[i]->actor()));
  }
  std::vector<std::vector<Logged>> logged(N);
  std::vector<int64_t> steps(N, 0), iters(N, 0);
  std::vector<double> recent(N, 0.0);
  Rng rng(seed * 7919 + 17);
  bool any = true;
  for (int64_t k = 0; any; ++k) {
    any = false;
    for (int j = 0; j < N; ++j) {
      if (steps[j] >= o.member_steps) continue;
      any = true;
      CrgBatch b;
      const auto ret = PlayCrgEpisodes(o.envs, [&](int, int) { return P[j].get(); }, [](int, int) { return true; }, &b,
                                       nullptr, rng);
      const double mean_ret = std::accumulate(ret.begin(), ret.end(), 0.0) / ret.size();
      if (iters[j]++ % 10 == 0) logged[j].push_back({steps[j], mean_ret, L[j]->ActorState()});
      const int64_t env_steps = b.Valid() / 2;
      if (alpha > 0) {
        std::vector<CrgNet*> members;
        for (auto& l : L) members.push_back(&l->actor());
        AddMepBonus(members, alpha, b);
      }
      L[j]->Update(b);
      steps[j] += env_steps;
      recent[j] = k == 0 ? mean_ret : 0.9 * recent[j] + 0.1 * mean_ret;
      if (k % 200 == 0 || steps[j] >= o.member_steps)
        log(name + " member " + std::to_string(j) + Fmt(": %.0f steps, self-play return (EMA) %.3f\n", steps[j], recent[j]));
    }
  }
  std::vector<Snapshots> snaps(N);
  for (int i = 0; i < N; ++i) {
    // The last actor, with the return of a fresh evaluation, is a candidate too.
    double sum = 0;
    for (int r = 0; r < 2; ++r) {
      const auto ret = PlayCrgEpisodes(o.envs, [&](int, int) { return P[i].get(); }, [](int, int) { return false; },
                                       nullptr, nullptr, rng);
      sum += std::accumulate(ret.begin(), ret.end(), 0.0) / ret.size();
    }
    logged[i].push_back({steps[i], sum / 2, L[i]->ActorState()});
    PickByReturn(logged[i], snaps[i]);
    L[i]->actor().LoadState(snaps[i].final);
  }
  if (final_return) {
    final_return->assign(N, 0.0);
    for (int i = 0; i < N; ++i) {
      double sum = 0;
      const int reps = 4;
      for (int r = 0; r < reps; ++r) {
        const auto ret = PlayCrgEpisodes(o.envs, [&](int, int) { return P[i].get(); }, [](int, int) { return false; },
                                         nullptr, nullptr, rng);
        sum += std::accumulate(ret.begin(), ret.end(), 0.0) / ret.size();
      }
      (*final_return)[i] = sum / reps;
    }
  }
  return snaps;
}

void SaveSnapshots(const fs::path& file, const std::vector<Snapshots>& s) {
  std::map<std::string, nn::Tensor> all;
  for (size_t i = 0; i < s.size(); ++i)
    for (const auto& [tag, m] : {std::pair{"init", &s[i].init}, {"mid", &s[i].mid}, {"final", &s[i].final}})
      for (const auto& [k, v] : *m) all["m" + std::to_string(i) + "." + tag + "." + k] = v;
  nn::WriteSafetensors(file.string(), all, {{"members", std::to_string(s.size())}});
}

std::vector<Snapshots> LoadSnapshots(const fs::path& file) {
  const nn::SafetensorsFile f = nn::ReadSafetensors(file.string());
  const int n = std::stoi(f.metadata.at("members"));
  std::vector<Snapshots> s(n);
  for (const auto& [k, v] : f.tensors) {
    const size_t d1 = k.find('.'), d2 = k.find('.', d1 + 1);
    const int i = std::stoi(k.substr(1, d1 - 1));
    const std::string tag = k.substr(d1 + 1, d2 - d1 - 1), rest = k.substr(d2 + 1);
    GOAT_CHECK(i >= 0 && i < n, "CRG population file: member index");
    (tag == "init" ? s[i].init : tag == "mid" ? s[i].mid : s[i].final)[rest] = v;
  }
  return s;
}

std::unique_ptr<CrgNet> ActorFrom(const CrgOptions& o, const std::map<std::string, nn::Tensor>& state, bool recurrent) {
  auto net = std::make_unique<CrgNet>(4, 0, o.hidden, crg::kNumActions, recurrent, 0.01f);
  net->LoadState(state);
  return net;
}

struct Pool {
  std::vector<std::unique_ptr<CrgNet>> nets;
  std::vector<std::unique_ptr<CrgNetPlayer>> players;
  void Add(const CrgOptions& o, const std::map<std::string, nn::Tensor>& state) {
    nets.push_back(ActorFrom(o, state, false));
    players.push_back(std::make_unique<CrgNetPlayer>(*nets.back()));
  }
  void AddAll(const CrgOptions& o, const std::vector<Snapshots>& s) {
    for (const Snapshots& m : s) {
      Add(o, m.init);
      Add(o, m.mid);
      Add(o, m.final);
    }
  }
  int size() const { return static_cast<int>(players.size()); }
};

// The 11 per-heuristic means and the held-out SP score of a learner.
json ScoreLearner(const CrgOptions& o, CrgPlayer& learner, Pool* held_out, uint64_t seed) {
  Rng rng(seed);
  std::vector<double> per(11);
  for (int h = 1; h <= 11; ++h) per[h - 1] = EvaluateCrgWithHeuristic(learner, h, o.eval_episodes, o.envs, rng);
  json j{{"per_heuristic", per}, {"average_score", std::accumulate(per.begin(), per.end(), 0.0) / 11}};
  if (held_out && held_out->size() > 0) {
    double sum = 0;
    int count = 0;
    for (int p = 0; p < held_out->size(); ++p) {
      for (int done = 0; done < o.eval_episodes / 2;) {
        const int n = std::min(o.envs, o.eval_episodes / 2 - done);
        const auto r = PlayCrgEpisodes(n, [&](int, int s) { return s == 0 ? &learner : held_out->players[p].get(); },
                                       [](int, int) { return false; }, nullptr, nullptr, rng);
        for (double x : r) sum += x, ++count;
        done += n;
      }
    }
    j["held_out_sp"] = sum / std::max(count, 1);
  }
  return j;
}

struct VaeBundle {
  std::unique_ptr<CrgVae> vae;
  json info;
};

// Dataset of ordered pairs of `a` (and, as the test set, of `b`), episodes_per_pair each.
std::vector<CrgEpisode> PairEpisodes(const CrgOptions& o, Pool& pool, int per_pair, Rng& rng) {
  std::vector<std::pair<int, int>> pairs;
  for (int i = 0; i < pool.size(); ++i)
    for (int j = 0; j < pool.size(); ++j)
      for (int k = 0; k < per_pair; ++k) pairs.push_back({i, j});
  std::vector<CrgEpisode> out;
  for (size_t first = 0; first < pairs.size(); first += o.envs) {
    const int n = static_cast<int>(std::min<size_t>(o.envs, pairs.size() - first));
    std::vector<CrgEpisode> eps;
    PlayCrgEpisodes(n, [&](int e, int s) { return pool.players[s == 0 ? pairs[first + e].first : pairs[first + e].second].get(); },
                    [](int, int) { return false; }, nullptr, &eps, rng);
    for (auto& e : eps) out.push_back(std::move(e));
  }
  return out;
}

std::vector<std::pair<int, int>> BothSeats(int first, int count) {
  std::vector<std::pair<int, int>> s;
  for (int e = first; e < first + count; ++e) s.push_back({e, 0}), s.push_back({e, 1});
  return s;
}

CrgVae::Stats VaeEvaluate(CrgVae& vae, const std::vector<CrgEpisode>& eps, Rng& rng) {
  CrgVae::Stats total;
  double acc = 0;
  for (int first = 0; first < static_cast<int>(eps.size()); first += 256) {
    const int n = std::min<int>(256, static_cast<int>(eps.size()) - first);
    const CrgVae::Stats s = vae.Batch(eps, BothSeats(first, n), 0.0, false, rng);
    total.ll += s.ll * s.sequences;
    total.kl += s.kl * s.sequences;
    acc += s.accuracy * s.steps;
    total.sequences += s.sequences;
    total.steps += s.steps;
  }
  total.ll /= std::max<int64_t>(total.sequences, 1);
  total.kl /= std::max<int64_t>(total.sequences, 1);
  total.accuracy = acc / std::max<int64_t>(total.steps, 1);
  return total;
}

// The marginal-action baseline: the training episodes' action frequencies as a fixed policy.
std::pair<double, double> MarginalBaseline(const std::vector<CrgEpisode>& train, const std::vector<CrgEpisode>& val) {
  std::array<double, 5> f{};
  double total = 0;
  for (const auto& e : train)
    for (uint8_t a : e.actions) f[a] += 1, total += 1;
  for (double& x : f) x = std::max(x / total, 1e-9);
  const int best = static_cast<int>(std::max_element(f.begin(), f.end()) - f.begin());
  double ll = 0, correct = 0, steps = 0;
  for (const auto& e : val)
    for (uint8_t a : e.actions) ll += std::log(f[a]), correct += a == best, steps += 1;
  return {ll / (2.0 * std::max<size_t>(val.size(), 1)), correct / std::max(steps, 1.0)};
}

double SelfPlayOfLatents(CrgVae& vae, const std::vector<std::vector<float>>& z, Rng& rng) {
  CrgNetPlayer p(vae.decoder(), vae.z_dim());
  p.SetLatents(z);
  const auto r = PlayCrgEpisodes(static_cast<int>(z.size()), [&](int, int) { return &p; }, [](int, int) { return false; },
                                 nullptr, nullptr, rng);
  return std::accumulate(r.begin(), r.end(), 0.0) / r.size();
}

std::vector<std::vector<float>> PriorSample(int n, int z_dim, Rng& rng) {
  std::vector<std::vector<float>> z(n, std::vector<float>(z_dim));
  for (auto& v : z)
    for (float& x : v) x = nn::StandardNormal(rng);
  return z;
}

VaeBundle TrainCrgVae(const CrgOptions& o, Pool& train_pool, Pool& test_pool, uint64_t seed, const Log& log) {
  Rng rng(seed);
  std::vector<CrgEpisode> all = PairEpisodes(o, train_pool, o.vae_episodes_per_pair, rng);
  std::vector<CrgEpisode> test = PairEpisodes(o, test_pool, o.vae_episodes_per_pair, rng);
  for (size_t i = all.size(); i > 1; --i) std::swap(all[i - 1], all[rng.Below(static_cast<uint32_t>(i))]);
  const size_t nval = std::max<size_t>(1, static_cast<size_t>(all.size() * o.vae_val_fraction));
  std::vector<CrgEpisode> val(all.begin(), all.begin() + nval), train(all.begin() + nval, all.end());
  const auto [base_ll, base_acc] = MarginalBaseline(train, val);
  VaeBundle out;
  out.vae = std::make_unique<CrgVae>(o, seed + 1);
  CrgVae& vae = *out.vae;
  // Per κ (§2.4.3): the epoch with the best validation LL among those with validation KL < κ; and
  // the lowest-KL epoch, the fallback when no epoch is under the chosen κ.
  const std::vector<double> kappas = {0.1, 0.2, 0.3, 0.5, 0.7, 1, 2, 3, 5, 7, 10, 15, 22, 32, 46, 68, 100};
  struct Best {
    double ll = -1e300, kl = 0;
    int epoch = -1;
  };
  std::vector<Best> per(kappas.size());
  std::map<std::string, nn::Tensor> chosen, lowest_kl;
  int chosen_epoch = -1, lowest_epoch = -1;
  double chosen_ll = -1e300, lowest = 1e300;
  json curve = json::array();
  for (int e = 0; e < o.vae_epochs; ++e) {
    const double beta = 0.01 + (static_cast<double>(e) / o.vae_epochs) * (1.0 - 0.01);
    for (size_t i = train.size(); i > 1; --i) std::swap(train[i - 1], train[rng.Below(static_cast<uint32_t>(i))]);
    double loss = 0;
    int batches = 0;
    for (int first = 0; first < static_cast<int>(train.size()); first += o.vae_batch, ++batches)
      loss += vae.Batch(train, BothSeats(first, std::min<int>(o.vae_batch, static_cast<int>(train.size()) - first)), beta,
                        true, rng).loss;
    const CrgVae::Stats v = VaeEvaluate(vae, val, rng);
    json line{{"epoch", e}, {"beta", beta}, {"train_loss", loss / std::max(batches, 1)}, {"val_ll", v.ll}, {"val_kl", v.kl},
              {"val_accuracy", v.accuracy}};
    if (e % 10 == 9 || e + 1 == o.vae_epochs) {
      const CrgVae::Stats t = VaeEvaluate(vae, test, rng);
      line["test_ll"] = t.ll;
      line["test_accuracy"] = t.accuracy;
    }
    curve.push_back(line);
    for (size_t k = 0; k < kappas.size(); ++k)
      if (v.kl < kappas[k] && v.ll > per[k].ll) per[k] = {v.ll, v.kl, e};
    if (v.kl < o.vae_kappa && v.ll > chosen_ll) chosen_ll = v.ll, chosen_epoch = e, chosen = vae.State();
    if (v.kl < lowest) lowest = v.kl, lowest_epoch = e, lowest_kl = vae.State();
    if (e % 10 == 0 || e + 1 == o.vae_epochs)
      log(Fmt("CRG VAE epoch %.0f: train loss %.3f, val LL %.3f, val KL %.3f", e, loss / std::max(batches, 1), v.ll, v.kl) +
          Fmt(", val accuracy %.3f\n", v.accuracy));
  }
  json selection = json::object();
  for (size_t k = 0; k < kappas.size(); ++k)
    if (per[k].epoch >= 0) {
      char key[16];
      std::snprintf(key, sizeof key, "%g", kappas[k]);
      selection[key] = {{"epoch", per[k].epoch}, {"val_ll", per[k].ll}, {"val_kl", per[k].kl}};
    }
  int best_epoch = chosen_epoch;
  if (chosen_epoch < 0) {
    log(Fmt("CRG VAE: no epoch had validation KL < %.2f; keeping the lowest-KL epoch %.0f\n", o.vae_kappa, lowest_epoch));
    best_epoch = lowest_epoch;
    vae.LoadState(lowest_kl);
  } else {
    vae.LoadState(chosen);
  }
  const CrgVae::Stats v = VaeEvaluate(vae, val, rng), t = VaeEvaluate(vae, test, rng);
  out.info = {{"episodes", {{"train", train.size()}, {"validation", val.size()}, {"test", test.size()}}},
              {"kappa", o.vae_kappa}, {"selected_epoch", best_epoch}, {"selection", selection},
              {"validation", {{"ll", v.ll}, {"kl", v.kl}, {"accuracy", v.accuracy}}},
              {"test", {{"ll", t.ll}, {"accuracy", t.accuracy}}},
              {"marginal_baseline", {{"validation_ll", base_ll}, {"validation_accuracy", base_acc}}},
              {"curve", curve}};
  return out;
}

// Decoded-partner checks: prior samples' self-play, and each final member's encoded z against the
// member's own self-play.
json VaeChecks(const CrgOptions& o, CrgVae& vae, Pool& train_pool, Rng& rng) {
  json j;
  double prior = 0;
  const int reps = std::max(1, 256 / o.envs);
  for (int r = 0; r < reps; ++r) prior += SelfPlayOfLatents(vae, PriorSample(o.envs, vae.z_dim(), rng), rng);
  j["prior_self_play"] = prior / reps;
  json members = json::array();
  for (int i = 2; i < train_pool.size(); i += 3) {  // the finals
    std::vector<CrgEpisode> eps;
    PlayCrgEpisodes(o.envs, [&](int, int) { return train_pool.players[i].get(); }, [](int, int) { return false; }, nullptr,
                    &eps, rng);
    const auto enc = vae.Encode(eps, BothSeats(0, static_cast<int>(eps.size())));
    std::vector<float> mean(vae.z_dim(), 0.f);
    for (const auto& z : enc)
      for (int d = 0; d < vae.z_dim(); ++d) mean[d] += z[d] / enc.size();
    const auto r = PlayCrgEpisodes(o.envs, [&](int, int) { return train_pool.players[i].get(); },
                                   [](int, int) { return false; }, nullptr, nullptr, rng);
    const double member = std::accumulate(r.begin(), r.end(), 0.0) / r.size();
    const double decoded = SelfPlayOfLatents(vae, std::vector<std::vector<float>>(o.envs, mean), rng);
    members.push_back({{"member", i / 3}, {"self_play", member}, {"decoded_self_play", decoded}});
  }
  j["members"] = members;
  return j;
}

// One cooperator run. Partners: "sp" itself (both seats' samples; the budget counts env steps);
// "fcp"/"mep" a pool; "gamma" prior latents; "goat"/"minimax" the adversary's latents.
json TrainCrgCooperator(const CrgOptions& o, const std::string& method, int seed, Pool* pool, CrgVae* vae,
                        std::map<std::string, nn::Tensor>* actor_state, const Log& log) {
  static const std::map<std::string, uint64_t> kMethodSeed = {{"sp", 1}, {"fcp", 2}, {"mep", 3}, {"gamma", 4}, {"goat", 5}, {"minimax", 6}};
  const uint64_t s = kMethodSeed.at(method) * 100003 + static_cast<uint64_t>(seed);
  CrgLearner learner(o, true, s);
  CrgNetPlayer me(learner.actor());
  Rng rng(s * 31 + 7), fresh(s * 31 + 8);
  std::unique_ptr<CrgNetPlayer> decoded;
  std::unique_ptr<Adversary> adv;
  std::unique_ptr<nn::Adam> adv_opt;
  const bool latent = method == "gamma" || method == "goat" || method == "minimax";
  if (latent) {
    GOAT_CHECK(vae, "latent cooperator without a VAE");
    decoded = std::make_unique<CrgNetPlayer>(vae->decoder(), vae->z_dim());
  } else if (method != "sp") {
    GOAT_CHECK(pool && pool->size() > 0, "population cooperator without a pool");
  }
  const bool self_play = method == "sp";
  if (method == "goat" || method == "minimax") {
    AdversaryOptions ao;
    ao.objective = method == "goat" ? "regret" : "minimax";
    ao.hidden = o.adversary_hidden;
    ao.lr = o.adversary_lr;
    ao.kl_coef = o.kl_coef;
    ao.mean_clip_bound = o.mean_clip;
    adv = std::make_unique<Adversary>(vae->z_dim(), ao);
    Rng ar(s * 31 + 9);
    adv->Init(ar);
    adv_opt = std::make_unique<nn::Adam>(adv->Parameters(), nn::AdamOptions{static_cast<float>(ao.lr), 0.9f, 0.999f,
                                                                           static_cast<float>(ao.adam_eps),
                                                                           static_cast<float>(ao.weight_decay)});
  }
  json curve = json::array();
  int64_t steps = 0;
  double ema = 0;
  std::vector<double> regrets, norms;
  for (int64_t it = 0; steps < o.coop_steps; ++it) {
    std::vector<int> member(o.envs, 0);
    std::vector<std::vector<float>> z, eps;
    std::vector<double> j_sp;
    if (!latent) {  // self-play needs no partner draw
      if (!self_play)
        for (int& m : member) m = static_cast<int>(rng.Below(static_cast<uint32_t>(pool->size())));
    } else if (method == "gamma") {
      z = PriorSample(o.envs, vae->z_dim(), rng);
    } else {
      eps = PriorSample(o.envs, vae->z_dim(), rng);
      const Adversary::Out out = adv->Forward(eps);
      z.assign(o.envs, std::vector<float>(vae->z_dim()));
      double norm = 0;
      for (int b = 0; b < o.envs; ++b) {
        double sq = 0;
        for (int d = 0; d < vae->z_dim(); ++d) {
          const int i = b * vae->z_dim() + d;
          z[b][d] = static_cast<float>(out.m[i] + out.sigma[i] * nn::StandardNormal(rng));
          sq += z[b][d] * z[b][d];
        }
        norm += std::sqrt(sq) / o.envs;
      }
      norms.push_back(norm);
      if (method == "goat") {
        decoded->SetLatents(z);
        j_sp = PlayCrgEpisodes(o.envs, [&](int, int) { return decoded.get(); }, [](int, int) { return false; }, nullptr,
                               nullptr, rng);
      }
    }
    if (latent) decoded->SetLatents(z);
    CrgBatch b;
    const auto j_xp = PlayCrgEpisodes(
        o.envs,
        [&](int e, int seat) -> CrgPlayer* {
          if (self_play || seat == e % 2) return &me;
          return latent ? static_cast<CrgPlayer*>(decoded.get()) : pool->players[member[e]].get();
        },
        [&](int e, int seat) { return self_play || seat == e % 2; }, &b, nullptr, rng);
    steps += self_play ? b.Valid() / 2 : b.Valid();
    if (adv) {
      std::vector<double> a;
      if (method == "goat") {
        std::vector<double> r(o.envs);
        double mean = 0;
        for (int e = 0; e < o.envs; ++e) r[e] = j_sp[e] - j_xp[e], mean += r[e] / o.envs;
        regrets.push_back(mean);
        a = StandardiseRegret(r);
      } else {
        a = StandardiseRegret(j_xp, -1.0);
      }
      AdversaryUpdate(*adv, *adv_opt, eps, z, a, fresh);
    }
    learner.Update(b);
    const double mean_xp = std::accumulate(j_xp.begin(), j_xp.end(), 0.0) / j_xp.size();
    ema = it == 0 ? mean_xp : 0.95 * ema + 0.05 * mean_xp;
    if (it % 50 == 0 || steps >= o.coop_steps) {
      json line{{"iteration", it}, {"steps", steps}, {"return", ema}};
      if (!regrets.empty()) line["regret"] = regrets.back();
      if (!norms.empty()) line["latent_norm"] = norms.back();
      curve.push_back(line);
    }
    if (it % 500 == 0)
      log(method + " seed " + std::to_string(seed) + Fmt(": %.0f steps, return with partners (EMA) %.3f\n", steps, ema));
  }
  *actor_state = learner.ActorState();
  json r{{"steps", steps}, {"curve", curve}};
  auto window = [](const std::vector<double>& v, bool early) {
    if (v.empty()) return 0.0;
    const size_t w = std::max<size_t>(1, v.size() / 10);
    const auto first = early ? v.begin() : v.end() - w;
    return std::accumulate(first, first + w, 0.0) / w;
  };
  if (!regrets.empty()) r["regret"] = {{"first_tenth", window(regrets, true)}, {"last_tenth", window(regrets, false)}};
  if (!norms.empty()) {
    r["latent_norm"] = {{"first_tenth", window(norms, true)}, {"last_tenth", window(norms, false)},
                        {"prior_mean", std::sqrt(2.0) * std::exp(std::lgamma((vae->z_dim() + 1) / 2.0) - std::lgamma(vae->z_dim() / 2.0))}};
  }
  return r;
}

double Mean(const std::vector<double>& v) { return std::accumulate(v.begin(), v.end(), 0.0) / std::max<size_t>(v.size(), 1); }
double StdErr(const std::vector<double>& v) {
  if (v.size() < 2) return 0;
  const double m = Mean(v);
  double s = 0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / (v.size() - 1) / v.size());
}

json ReadJsonFile(const fs::path& p) { return json::parse(ReadAll(p.string())); }

}  // namespace

json ReproduceCrg(const fs::path& out, const CrgOptions& o, const Log& log) {
  for (const std::string& m : o.methods)
    if (m != "sp" && m != "fcp" && m != "mep" && m != "gamma" && m != "goat" && m != "minimax")
      throw InputError("unknown CRG method '" + m + "' (sp, fcp, mep, gamma, goat, minimax)");
  if (o.sp_seeds - o.sp_held_out < 1 || o.sp_held_out < 1)
    throw InputError("CRG: need at least one SP pool seed and one held-out seed");
  // Everything but the seed count and the method list must match what the directory was made with.
  const json fingerprint = {{"members", o.members}, {"sp_seeds", o.sp_seeds}, {"sp_held_out", o.sp_held_out},
                            {"member_steps", o.member_steps}, {"coop_steps", o.coop_steps}, {"envs", o.envs},
                            {"ppo_epochs", o.ppo_epochs}, {"hidden", o.hidden}, {"lr", o.lr},
                            {"entropy_coef", o.entropy_coef}, {"gamma", o.gamma}, {"lambda", o.lambda},
                            {"clip", o.clip}, {"max_grad_norm", o.max_grad_norm}, {"mep_alpha", o.mep_alpha},
                            {"z_dim", o.z_dim}, {"vae_epochs", o.vae_epochs}, {"vae_batch", o.vae_batch},
                            {"vae_episodes_per_pair", o.vae_episodes_per_pair}, {"vae_lr", o.vae_lr},
                            {"vae_kappa", o.vae_kappa}, {"vae_val_fraction", o.vae_val_fraction},
                            {"adversary_lr", o.adversary_lr}, {"kl_coef", o.kl_coef}, {"mean_clip", o.mean_clip},
                            {"adversary_hidden", o.adversary_hidden}, {"eval_episodes", o.eval_episodes}};
  const fs::path options_file = out / "crg.json";
  if (fs::exists(options_file)) {
    const json saved = json::parse(ReadAll(options_file.string()), nullptr, false);
    if (saved.is_discarded() || saved != fingerprint)
      throw InputError(out.string() + " holds a CRG reproduction with other settings (" + options_file.string() +
                       "); use another --out");
  } else {
    fs::create_directories(out);
    WriteAtomic(options_file, fingerprint.dump(1) + "\n");
  }
  fs::create_directories(out / "pops");
  fs::create_directories(out / "coop");
  const auto t0 = std::chrono::steady_clock::now();
  json timing;
  auto stage_time = [&](const std::string& name, std::chrono::steady_clock::time_point s) {
    timing[name] = std::chrono::duration<double>(std::chrono::steady_clock::now() - s).count();
  };
  // Populations.
  json pops = json::object();
  std::vector<std::vector<Snapshots>> sp(o.sp_seeds);
  for (int k = 0; k < o.sp_seeds; ++k) {
    const fs::path f = out / "pops" / ("sp" + std::to_string(k) + ".safetensors");
    const fs::path fj = out / "pops" / ("sp" + std::to_string(k) + ".json");
    if (!fs::exists(fj)) {
      const auto s = std::chrono::steady_clock::now();
      std::vector<double> ret;
      auto snaps = TrainCrgPopulation(o, 1, 0.0, 100 + k, log, "sp" + std::to_string(k), &ret);
      SaveSnapshots(f, snaps);
      stage_time("sp" + std::to_string(k), s);
      WriteAtomic(fj, json{{"self_play_final", ret[0]}, {"picked", snaps[0].picked},
                           {"seconds", timing["sp" + std::to_string(k)]}}.dump() + "\n");
    }
    sp[k] = LoadSnapshots(f);
    pops["sp" + std::to_string(k)] = ReadJsonFile(fj);
  }
  std::vector<Snapshots> mep;
  {
    const fs::path f = out / "pops" / "mep.safetensors", fj = out / "pops" / "mep.json";
    if (!fs::exists(fj)) {
      const auto s = std::chrono::steady_clock::now();
      std::vector<double> ret;
      auto snaps = TrainCrgPopulation(o, o.members, o.mep_alpha, 7, log, "mep", &ret);
      SaveSnapshots(f, snaps);
      stage_time("mep", s);
      json picked = json::array();
      for (const Snapshots& m : snaps) picked.push_back(m.picked);
      WriteAtomic(fj, json{{"self_play_final", ret}, {"picked", picked}, {"seconds", timing["mep"]}}.dump() + "\n");
    }
    mep = LoadSnapshots(f);
    pops["mep"] = ReadJsonFile(fj);
  }
  const int pool_seeds = o.sp_seeds - o.sp_held_out;
  Pool fcp_pool, mep_pool, held_out;
  for (int k = 0; k < pool_seeds; ++k) fcp_pool.AddAll(o, sp[k]);
  for (int k = pool_seeds; k < o.sp_seeds; ++k) held_out.AddAll(o, sp[k]);
  mep_pool.AddAll(o, mep);
  Pool held_out_eval;  // mid and final of the held-out seeds
  for (int k = pool_seeds; k < o.sp_seeds; ++k) held_out_eval.Add(o, sp[k][0].mid), held_out_eval.Add(o, sp[k][0].final);
  // VAE.
  std::unique_ptr<CrgVae> vae;
  json vae_info;
  const bool need_vae = std::any_of(o.methods.begin(), o.methods.end(), [](const std::string& m) {
    return m == "gamma" || m == "goat" || m == "minimax";
  });
  if (need_vae) {
    const fs::path f = out / "vae.safetensors", fj = out / "vae.json";
    vae = std::make_unique<CrgVae>(o, 11);
    if (!fs::exists(fj)) {
      const auto s = std::chrono::steady_clock::now();
      VaeBundle b = TrainCrgVae(o, mep_pool, held_out, 11, log);
      Rng rng(12);
      b.info["checks"] = VaeChecks(o, *b.vae, mep_pool, rng);
      stage_time("vae", s);
      b.info["seconds"] = timing["vae"];
      nn::WriteSafetensors(f.string(), b.vae->State());
      WriteAtomic(fj, b.info.dump() + "\n");
    }
    vae->LoadState(nn::ReadSafetensors(f.string()).tensors);
    vae_info = ReadJsonFile(fj);
    log(Fmt("CRG VAE: epoch %.0f, val LL %.3f (marginal baseline %.3f), accuracy %.3f", vae_info["selected_epoch"].get<double>(),
            vae_info["validation"]["ll"].get<double>(), vae_info["marginal_baseline"]["validation_ll"].get<double>(),
            vae_info["validation"]["accuracy"].get<double>()) +
        Fmt(" (baseline %.3f); prior partners' self-play %.3f\n", vae_info["marginal_baseline"]["validation_accuracy"].get<double>(),
            vae_info["checks"]["prior_self_play"].get<double>()));
  }
  // Methods.
  json methods = json::object();
  for (const std::string& m : o.methods) {
    std::vector<double> avg, per_sum(11, 0.0);
    std::vector<std::vector<double>> per_seed;
    json runs = json::array();
    const int n = o.seeds;
    for (int k = 1; k <= n; ++k) {
      const fs::path dir = out / "coop" / m / ("seed" + std::to_string(k));
      const fs::path fj = dir / "result.json";
      if (!fs::exists(fj)) {
        fs::create_directories(dir);
        const auto s = std::chrono::steady_clock::now();
        std::map<std::string, nn::Tensor> actor;
        json r = TrainCrgCooperator(o, m, k, m == "fcp" ? &fcp_pool : m == "mep" ? &mep_pool : nullptr, vae.get(),
                                    &actor, log);
        nn::WriteSafetensors((dir / "actor.safetensors").string(), actor);
        auto net = ActorFrom(o, actor, true);
        CrgNetPlayer p(*net);
        r.update(ScoreLearner(o, p, &held_out_eval, 1000 + k));
        r["seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - s).count();
        WriteAtomic(fj, r.dump() + "\n");
        log("CRG " + m + " seed " + std::to_string(k) + Fmt(": 11-heuristic average %.3f\n", r["average_score"].get<double>()));
      }
      json r = ReadJsonFile(fj);
      avg.push_back(r["average_score"].get<double>());
      per_seed.push_back(r["per_heuristic"].get<std::vector<double>>());
      r["seed"] = k;
      runs.push_back(r);
    }
    std::vector<double> per_mean(11), per_se(11);
    for (int h = 0; h < 11; ++h) {
      std::vector<double> v;
      for (const auto& p : per_seed) v.push_back(p[h]);
      per_mean[h] = Mean(v);
      per_se[h] = StdErr(v);
    }
    methods[m] = {{"average_score", Mean(avg)}, {"se", StdErr(avg)}, {"seeds", avg}, {"per_heuristic", per_mean},
                  {"per_heuristic_se", per_se}, {"runs", runs}};
  }
  json result{{"game", "crg"}, {"variant", "brdiv_original"}, {"heuristic_numbering", "BRDiv"}, {"methods", methods},
              {"populations", pops}, {"seconds", std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()}};
  if (!vae_info.is_null()) {
    vae_info.erase("curve");
    result["vae"] = vae_info;
  }
  return result;
}

}  // namespace goat::training
