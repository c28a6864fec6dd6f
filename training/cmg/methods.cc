#include "training/cmg/methods.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <map>

#include "agents/eval.h"
#include "agents/nn/heads.h"
#include "agents/nn/layers.h"
#include "agents/nn/module.h"
#include "agents/nn/optim.h"
#include "game/check.h"
#include "game/rng.h"
#include "training/latent.h"

namespace goat::training {
using nlohmann::json;

namespace {

Dist Softmax(const double* z, int n) {
  const double mx = *std::max_element(z, z + n);
  Dist p(n);
  double s = 0;
  for (int i = 0; i < n; ++i) s += (p[i] = std::exp(z[i] - mx));
  for (double& x : p) x /= s;
  return p;
}
Dist Softmax(const std::vector<double>& z) { return Softmax(z.data(), static_cast<int>(z.size())); }

// ∂J/∂θ for p = softmax(θ) from g = ∂J/∂p.
std::vector<double> SoftmaxBack(const Dist& p, const std::vector<double>& g) {
  double pg = 0;
  for (size_t i = 0; i < p.size(); ++i) pg += p[i] * g[i];
  std::vector<double> out(p.size());
  for (size_t i = 0; i < p.size(); ++i) out[i] = p[i] * (g[i] - pg);
  return out;
}

struct Game {
  const cmg::MatrixGame& g;
  int n;
  // P q and Pᵀ p.
  std::vector<double> Pq(const Dist& q) const {
    std::vector<double> out(n, 0.0);
    for (int a = 0; a < n; ++a)
      for (int b = 0; b < n; ++b) out[a] += g.Payoff(a, b) * q[b];
    return out;
  }
  std::vector<double> PTp(const Dist& p) const {
    std::vector<double> out(n, 0.0);
    for (int a = 0; a < n; ++a)
      for (int b = 0; b < n; ++b) out[b] += g.Payoff(a, b) * p[a];
    return out;
  }
  double E(const Dist& p, const Dist& q) const { return g.Expected(p.data(), q.data()); }
};

void Axpy(std::vector<double>& y, double a, const std::vector<double>& x) {
  for (size_t i = 0; i < y.size(); ++i) y[i] += a * x[i];
}

// Logits of a tabular policy as parameters, for nn::Adam.
class Logits : public nn::Module {
 public:
  explicit Logits(int n) : row(AddParameter("row", {n})), col(AddParameter("col", {n})) {}
  nn::Parameter& row;
  nn::Parameter& col;
  CmgPolicy Get() const {
    CmgPolicy p;
    p.row.assign(row.value.data(), row.value.data() + row.value.size());
    p.col.assign(col.value.data(), col.value.data() + col.value.size());
    return p;
  }
  // Ascent on J: Adam minimises, so the gradient is stored negated.
  void SetAscent(const std::vector<double>& d_row, const std::vector<double>& d_col) {
    for (size_t i = 0; i < d_row.size(); ++i) row.grad.data()[i] = static_cast<float>(-d_row[i]);
    for (size_t i = 0; i < d_col.size(); ++i) col.grad.data()[i] = static_cast<float>(-d_col[i]);
  }
};

void InitLogits(Logits& l, double std, Rng& rng) {
  for (int64_t i = 0; i < l.row.value.size(); ++i) l.row.value.data()[i] = static_cast<float>(std * nn::StandardNormal(rng));
  for (int64_t i = 0; i < l.col.value.size(); ++i) l.col.value.data()[i] = static_cast<float>(std * nn::StandardNormal(rng));
  l.row.Touch();
  l.col.Touch();
}

// A 3-layer ReLU MLP (PyTorch default init) with an input-gradient path.
class Mlp : public nn::Module {
 public:
  Mlp(int in, int hidden, int out) : l1(in, hidden), l2(hidden, hidden), l3(hidden, out) {
    AddModule("l1", l1);
    AddModule("l2", l2);
    AddModule("l3", l3);
  }
  void Init(Rng& rng) {
    l1.InitDefault(rng);
    l2.InitDefault(rng);
    l3.InitDefault(rng);
  }
  const nn::Tensor& Forward(const nn::Tensor& x) {
    l1.Forward(x, t[0]);
    r1.Forward(t[0], t[1]);
    l2.Forward(t[1], t[2]);
    r2.Forward(t[2], t[3]);
    l3.Forward(t[3], t[4]);
    return t[4];
  }
  void Backward(const nn::Tensor& dy, nn::Tensor* dx) {
    l3.Backward(dy, &d[3]);
    r2.Backward(d[3], d[2]);
    l2.Backward(d[2], &d[1]);
    r1.Backward(d[1], d[0]);
    l1.Backward(d[0], dx);
  }
  nn::Linear l1, l2, l3;
  nn::ReLU r1, r2;
  nn::Tensor t[5], d[4];
};

nn::Tensor Row(const std::vector<double>& v) {
  nn::Tensor t({1, static_cast<int>(v.size())});
  for (size_t i = 0; i < v.size(); ++i) t.data()[i] = static_cast<float>(v[i]);
  return t;
}


}  // namespace

Dist CmgPolicy::Row() const { return Softmax(row); }
Dist CmgPolicy::Col() const { return Softmax(col); }

// ---- Populations -----------------------------------------------------------------------------------

CmgPool TrainCmgPool(const cmg::MatrixGame& game, const CmgPoolOptions& o) {
  const std::string& m = o.method;
  if (m != "sp" && m != "mep" && m != "trajedi" && m != "comedi") throw InputError("CMG pool method: " + m);
  const int n = game.num_actions(), N = o.members, K = N + 1;
  const Game G{game, n};
  std::vector<std::unique_ptr<Logits>> pol;
  std::vector<std::unique_ptr<nn::Adam>> opt;
  Rng rng(o.seed);
  nn::AdamOptions ao;
  ao.lr = static_cast<float>(o.lr);
  for (int k = 0; k < K; ++k) {
    pol.push_back(std::make_unique<Logits>(n));
    InitLogits(*pol.back(), o.init_std, rng);
    opt.push_back(std::make_unique<nn::Adam>(pol.back()->Parameters(), ao));
  }
  auto snapshot = [&] {
    std::vector<CmgPolicy> s;
    for (auto& p : pol) s.push_back(p->Get());
    return s;
  };
  CmgPool out;
  out.start = snapshot();
  if (m == "comedi" && o.comedi_serial) {
    // CoMeDi's own schedule (§2.2.3): member k trains alone for `steps` steps against the finished
    // members 1..k−1 (−SP_k + α·max_j XP(k, j)); then the BR trains against the finished pool.
    std::vector<CmgPolicy> mid = out.start;
    for (int k = 1; k < K; ++k)
      for (int step = 0; step < o.steps; ++step) {
        const CmgPolicy ck = pol[k]->Get();
        const Dist pk = ck.Row(), qk = ck.Col();
        std::vector<double> gp = G.Pq(qk), gq = G.PTp(pk);
        int best = -1;
        double bx = -1e300;
        std::vector<Dist> pj(K), qj(K);
        for (int j = 1; j < k; ++j) {
          const CmgPolicy cj = pol[j]->Get();
          pj[j] = cj.Row();
          qj[j] = cj.Col();
          const double xp = G.E(pk, qj[j]) + G.E(pj[j], qk);
          if (xp > bx) bx = xp, best = j;
        }
        if (best > 0) {
          Axpy(gp, -o.alpha, G.Pq(qj[best]));
          Axpy(gq, -o.alpha, G.PTp(pj[best]));
        }
        pol[k]->SetAscent(SoftmaxBack(pk, gp), SoftmaxBack(qk, gq));
        opt[k]->Step();
        if (step == 100) mid[k] = pol[k]->Get();
      }
    std::vector<Dist> p(K), q(K);
    for (int k = 1; k < K; ++k) {
      const CmgPolicy c = pol[k]->Get();
      p[k] = c.Row();
      q[k] = c.Col();
    }
    for (int step = 0; step < o.steps; ++step) {
      const CmgPolicy c0 = pol[0]->Get();
      const Dist p0 = c0.Row(), q0 = c0.Col();
      std::vector<double> gp = G.Pq(q0), gq = G.PTp(p0);
      for (int i = 1; i < K; ++i) {
        Axpy(gp, 1.0, G.Pq(q[i]));
        Axpy(gq, 1.0, G.PTp(p[i]));
      }
      pol[0]->SetAscent(SoftmaxBack(p0, gp), SoftmaxBack(q0, gq));
      opt[0]->Step();
      if (step == 100) mid[0] = pol[0]->Get();
    }
    out.mid = mid;
    out.end = snapshot();
    return out;
  }
  for (int step = 0; step < o.steps; ++step) {
    std::vector<Dist> p(K), q(K);
    for (int k = 0; k < K; ++k) {
      const CmgPolicy c = pol[k]->Get();
      p[k] = c.Row();
      q[k] = c.Col();
    }
    std::vector<std::vector<double>> gp(K), gq(K);
    // π̄ over the members (the BR excluded) and −log π̄ − 1.
    std::vector<double> L;
    if (m == "mep" || m == "trajedi") {
      std::vector<double> bar(static_cast<size_t>(n) * n, 0.0);
      for (int k = 1; k < K; ++k)
        for (int a = 0; a < n; ++a)
          for (int b = 0; b < n; ++b) bar[static_cast<size_t>(a) * n + b] += p[k][a] * q[k][b] / N;
      L.resize(bar.size());
      for (size_t i = 0; i < bar.size(); ++i) L[i] = -std::log(std::max(bar[i], 1e-300)) - 1.0;
    }
    for (int i = 1; i < K; ++i) {
      gp[i].assign(n, 0.0);
      gq[i].assign(n, 0.0);
    }
    for (int i = 1; i < K; ++i) {
      Axpy(gp[i], 1.0, G.Pq(q[i]));
      Axpy(gq[i], 1.0, G.PTp(p[i]));
      if (!L.empty()) {
        for (int a = 0; a < n; ++a)
          for (int b = 0; b < n; ++b) {
            const double l = L[static_cast<size_t>(a) * n + b] * o.alpha / N;
            gp[i][a] += l * q[i][b];
            gq[i][b] += l * p[i][a];
          }
      }
      if (m == "trajedi")  // − α/N · ∂H(p_i ⊗ q_i): H(p ⊗ q) = H(p) + H(q), ∂H(p)/∂p = −(log p + 1)
        for (int a = 0; a < n; ++a) {
          gp[i][a] += o.alpha / N * (std::log(std::max(p[i][a], 1e-300)) + 1.0);
          gq[i][a] += o.alpha / N * (std::log(std::max(q[i][a], 1e-300)) + 1.0);
        }
      if (m == "comedi" && K > 2) {
        int best = -1;
        double bx = -1e300;
        for (int j = 1; j < K; ++j) {
          if (j == i) continue;
          const double xp = G.E(p[i], q[j]) + G.E(p[j], q[i]);
          if (xp > bx) bx = xp, best = j;
        }
        Axpy(gp[i], -o.alpha, G.Pq(q[best]));
        Axpy(gq[i], -o.alpha, G.PTp(p[best]));
        if (o.comedi_joint_gradient) {
          Axpy(gp[best], -o.alpha, G.Pq(q[i]));
          Axpy(gq[best], -o.alpha, G.PTp(p[i]));
        }
      }
    }
    // The BR: its own self-play plus cross-play with every member in both roles.
    gp[0] = G.Pq(q[0]);
    gq[0] = G.PTp(p[0]);
    for (int i = 1; i < K; ++i) {
      Axpy(gp[0], 1.0, G.Pq(q[i]));
      Axpy(gq[0], 1.0, G.PTp(p[i]));
    }
    for (int k = 0; k < K; ++k) {
      pol[k]->SetAscent(SoftmaxBack(p[k], gp[k]), SoftmaxBack(q[k], gq[k]));
      opt[k]->Step();
    }
    if (step == 100) out.mid = snapshot();
  }
  out.end = snapshot();
  if (out.mid.empty()) out.mid = out.end;
  return out;
}

// ---- VAE ---------------------------------------------------------------------------------------------

// Encoder [p_row; p_col] → Linear→H, ReLU → Linear H→H, ReLU → (μ, log σ²); decoder z → H → H → n.
struct CmgVae::Impl : nn::Module {
  nn::Linear e1, e2, mu, logvar;
  nn::ReLU r1, r2;
  Mlp dec;
  nn::Tensor t[4], d[4];
  Impl(int n, const CmgVaeOptions& o)
      : e1(2 * n, o.hidden), e2(o.hidden, o.hidden), mu(o.hidden, o.z_dim), logvar(o.hidden, o.z_dim),
        dec(o.z_dim, o.hidden, n) {
    AddModule("e1", e1);
    AddModule("e2", e2);
    AddModule("mu", mu);
    AddModule("logvar", logvar);
    AddModule("dec", dec);
  }
};

CmgVae::CmgVae(int n, const CmgVaeOptions& o) : impl_(std::make_unique<Impl>(n, o)), o_(o), n_(n) {
  Rng rng(o.seed + 17);
  impl_->e1.InitDefault(rng);
  impl_->e2.InitDefault(rng);
  impl_->mu.InitDefault(rng);
  impl_->logvar.InitDefault(rng);
  impl_->dec.Init(rng);
}
CmgVae::~CmgVae() = default;

std::vector<std::pair<Dist, Dist>> CmgVaeData(const std::vector<std::vector<CmgPolicy>>& pools, bool augment,
                                              uint64_t seed) {
  std::vector<std::pair<Dist, Dist>> out;
  std::vector<CmgPolicy> all;
  for (const auto& pool : pools)
    for (const CmgPolicy& p : pool) all.push_back(p);
  for (const CmgPolicy& p : all) out.push_back({p.Row(), p.Col()});
  if (augment && all.size() > 1) {
    Rng rng(seed + 5);
    for (size_t i = 0; i < all.size(); ++i) {
      size_t j = rng.Below(static_cast<uint32_t>(all.size() - 1));
      if (j >= i) ++j;
      out.push_back({all[i].Row(), all[j].Col()});
    }
  }
  return out;
}

double CmgVae::Train(const std::vector<std::pair<Dist, Dist>>& data) {
  Impl& m = *impl_;
  const int Z = o_.z_dim, n = n_;
  nn::Adam adam(m.Parameters(), nn::AdamOptions{static_cast<float>(o_.lr), 0.9f, 0.999f, 1e-8f, 0.f});
  Rng rng(o_.seed + 3);
  std::vector<size_t> order(data.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  double last = 0;
  for (int epoch = 0; epoch < o_.epochs; ++epoch) {
    for (size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[rng.Below(static_cast<uint32_t>(i))]);
    double epoch_loss = 0;
    for (size_t s = 0; s < order.size(); s += o_.batch) {
      const int B = static_cast<int>(std::min<size_t>(o_.batch, order.size() - s));
      nn::Tensor x({B, 2 * n});
      for (int b = 0; b < B; ++b) {
        const auto& [row, col] = data[order[s + b]];
        for (int a = 0; a < n; ++a) {
          x.data()[static_cast<int64_t>(b) * 2 * n + a] = static_cast<float>(row[a]);
          x.data()[static_cast<int64_t>(b) * 2 * n + n + a] = static_cast<float>(col[a]);
        }
      }
      m.ZeroGrad();
      m.e1.Forward(x, m.t[0]);
      m.r1.Forward(m.t[0], m.t[1]);
      m.e2.Forward(m.t[1], m.t[2]);
      m.r2.Forward(m.t[2], m.t[3]);
      nn::Tensor mu, lv;
      m.mu.Forward(m.t[3], mu);
      m.logvar.Forward(m.t[3], lv);
      nn::Tensor z({B, Z});
      std::vector<double> xi(static_cast<size_t>(B) * Z);
      for (int i = 0; i < B * Z; ++i) {
        xi[i] = nn::StandardNormal(rng);
        z.data()[i] = static_cast<float>(mu.data()[i] + std::exp(0.5 * lv.data()[i]) * xi[i]);
      }
      const nn::Tensor& logits = m.dec.Forward(z);
      nn::Tensor dlog({B, n});
      double loss = 0;
      for (int b = 0; b < B; ++b) {
        const Dist q = Softmax(std::vector<double>(logits.data() + static_cast<int64_t>(b) * n,
                                                   logits.data() + static_cast<int64_t>(b + 1) * n));
        const Dist& target = data[order[s + b]].first;
        for (int a = 0; a < n; ++a) {
          loss -= target[a] * std::log(std::max(q[a], 1e-300)) / B;
          dlog.data()[static_cast<int64_t>(b) * n + a] = static_cast<float>((q[a] - target[a]) / B);
        }
      }
      double kl = 0;
      for (int i = 0; i < B * Z; ++i) kl += 0.5 * (mu.data()[i] * mu.data()[i] + std::exp(lv.data()[i]) - 1.0 - lv.data()[i]) / B;
      loss += o_.beta * kl;
      nn::Tensor dz;
      m.dec.Backward(dlog, &dz);
      nn::Tensor dmu({B, Z}), dlv({B, Z});
      for (int i = 0; i < B * Z; ++i) {
        dmu.data()[i] = static_cast<float>(dz.data()[i] + o_.beta * mu.data()[i] / B);
        dlv.data()[i] = static_cast<float>(dz.data()[i] * xi[i] * 0.5 * std::exp(0.5 * lv.data()[i]) +
                                           o_.beta * 0.5 * (std::exp(lv.data()[i]) - 1.0) / B);
      }
      nn::Tensor d1, d2;
      m.mu.Backward(dmu, &d1);
      m.logvar.Backward(dlv, &d2);
      for (int64_t i = 0; i < d1.size(); ++i) d1.data()[i] += d2.data()[i];
      m.r2.Backward(d1, m.d[2]);
      m.e2.Backward(m.d[2], &m.d[1]);
      m.r1.Backward(m.d[1], m.d[0]);
      m.e1.Backward(m.d[0], nullptr);
      adam.Step();
      epoch_loss += loss;
    }
    last = epoch_loss;
  }
  return last;
}

Dist CmgVae::Decode(const std::vector<double>& z) {
  const nn::Tensor& logits = impl_->dec.Forward(Row(z));
  return Softmax(std::vector<double>(logits.data(), logits.data() + n_));
}

std::vector<double> CmgVae::DecodeBackward(const std::vector<double>& z, const Dist& d_q) {
  const Dist q = Decode(z);
  const std::vector<double> dl = SoftmaxBack(q, d_q);
  nn::Tensor dt = Row(dl), dz;
  impl_->dec.Backward(dt, &dz);
  return std::vector<double>(dz.data(), dz.data() + z.size());
}

// ---- Latent cooperators ------------------------------------------------------------------------------

CmgLatentResult TrainCmgLatent(const cmg::MatrixGame& game, CmgVae& vae, const CmgLatentOptions& o) {
  const std::string& method = o.method;
  const bool adversarial = method != "gamma";
  if (method != "gamma" && method != "goat_faithful" && method != "goat" && method != "minimax")
    throw InputError("CMG latent method: " + method);
  const int n = game.num_actions(), Z = vae.z_dim(), B = o.batch;
  const Game G{game, n};
  Rng rng(o.seed * 7919 + 11);
  Logits br(n);
  InitLogits(br, 0.01, rng);
  nn::AdamOptions bo;
  bo.lr = static_cast<float>(o.lr);
  nn::Adam br_opt(br.Parameters(), bo);
  Mlp mean_net(Z, o.adversary_hidden, Z), std_net(Z, o.adversary_hidden, Z);
  mean_net.Init(rng);
  std_net.Init(rng);
  struct Both : nn::Module {
    Both(Mlp& a, Mlp& b) {
      AddModule("mean", a);
      AddModule("log_std", b);
    }
  } both(mean_net, std_net);
  nn::Adam adv_opt(both.Parameters(), nn::AdamOptions{static_cast<float>(o.adversary_lr), 0.9f, 0.999f,
                                                      static_cast<float>(o.adversary_eps), 0.f});
  // Latents of a batch: (ε, m, ℓ (clamped), raw ℓ, z').
  struct Batch {
    nn::Tensor eps;
    std::vector<double> m, ell, raw, z;
  };
  auto sample = [&](Rng& r) {
    Batch b;
    b.eps = nn::Tensor({B, Z});
    for (int i = 0; i < B * Z; ++i) b.eps.data()[i] = nn::StandardNormal(r);
    b.m.resize(B * Z);
    b.ell.resize(B * Z);
    b.raw.resize(B * Z);
    b.z.resize(B * Z);
    if (!adversarial) {
      for (int i = 0; i < B * Z; ++i) b.z[i] = b.eps.data()[i];
      return b;
    }
    const nn::Tensor& mo = mean_net.Forward(b.eps);
    for (int i = 0; i < B * Z; ++i) b.m[i] = mo.data()[i];
    const nn::Tensor& so = std_net.Forward(b.eps);
    for (int i = 0; i < B * Z; ++i) {
      b.raw[i] = so.data()[i];
      b.ell[i] = std::clamp(b.raw[i], -20.0, 2.0);
      b.z[i] = b.m[i] + std::exp(b.ell[i]) * nn::StandardNormal(r);
    }
    return b;
  };
  auto zrow = [&](const Batch& b, int k) { return std::vector<double>(b.z.begin() + k * Z, b.z.begin() + (k + 1) * Z); };
  CmgLatentResult out;
  for (int step = 0; step < o.steps; ++step) {
    const Batch b = sample(rng);
    std::vector<Dist> q(B);
    for (int k = 0; k < B; ++k) q[k] = vae.Decode(zrow(b, k));
    // The BR against the decoded partners (detached), both roles.
    {
      const CmgPolicy c = br.Get();
      const Dist p0 = c.Row(), q0 = c.Col();
      std::vector<double> gp(n, 0.0), gq(n, 0.0);
      for (int k = 0; k < B; ++k) {
        Axpy(gp, 1.0 / B, G.Pq(q[k]));
        Axpy(gq, 1.0 / B, G.PTp(q[k]));
      }
      br.SetAscent(SoftmaxBack(p0, gp), SoftmaxBack(q0, gq));
      br_opt.Step();
    }
    if (!adversarial || step == 0) continue;  // the adversary is not updated at step 0
    // Regret with the updated BR.
    const CmgPolicy c = br.Get();
    const Dist p0 = c.Row(), q0 = c.Col();
    std::vector<double> sp(B), xp(B);
    for (int k = 0; k < B; ++k) {
      sp[k] = G.E(q[k], q[k]);
      xp[k] = 0.5 * (G.E(q[k], q0) + G.E(p0, q[k]));
    }
    std::vector<double> dm(B * Z, 0.0), dell(B * Z, 0.0);
    double raw_regret = 0;
    if (method == "goat_faithful") {
      // One scalar regret (cross-play in both roles against self-play once); the log-density at
      // the reparameterised sample gives m no gradient and ℓ a constant one (pitfall 9).
      double msp = 0, mxp = 0;
      for (int k = 0; k < B; ++k) {
        msp += sp[k] / B;
        mxp += 2 * xp[k] / B;
      }
      raw_regret = msp - mxp;
      for (int i = 0; i < B * Z; ++i) dell[i] += raw_regret / B;
    } else {
      std::vector<double> r(B);
      for (int k = 0; k < B; ++k) r[k] = method == "minimax" ? -xp[k] : sp[k] - xp[k];
      for (int k = 0; k < B; ++k) raw_regret += (sp[k] - xp[k]) / B;
      const std::vector<double> A = StandardiseRegret(r);
      for (int k = 0; k < B; ++k)
        for (int d = 0; d < Z; ++d) {
          const int i = k * Z + d;
          const double s = std::exp(b.ell[i]), u = (b.z[i] - b.m[i]) / s;
          dm[i] += -(A[k] / B) * u / s;
          dell[i] += -(A[k] / B) * (u * u - 1.0);
        }
    }
    for (int i = 0; i < B * Z; ++i) {
      const double s = std::exp(b.ell[i]);
      dm[i] += o.kl_coef * b.m[i] / (B * Z);
      dell[i] += o.kl_coef * (s * s - 1.0) / (B * Z) - o.entropy_coef / (B * Z);
      if (b.raw[i] < -20.0 || b.raw[i] > 2.0) dell[i] = 0;  // clamped
    }
    out.regret.push_back(raw_regret);
    both.ZeroGrad();
    nn::Tensor tdm({B, Z}), tdl({B, Z});
    for (int i = 0; i < B * Z; ++i) {
      tdm.data()[i] = static_cast<float>(dm[i]);
      tdl.data()[i] = static_cast<float>(dell[i]);
    }
    mean_net.Forward(b.eps);
    mean_net.Backward(tdm, nullptr);
    std_net.Forward(b.eps);
    std_net.Backward(tdl, nullptr);
    adv_opt.Step();
  }
  out.br = br.Get();
  // The partner distribution: mean of q(z) ⊗ q(z) over the final latents.
  out.heatmap.assign(static_cast<size_t>(n) * n, 0.0);
  Rng hr(o.seed + 99);
  int drawn = 0;
  while (drawn < o.heatmap_latents) {
    const Batch b = sample(hr);
    for (int k = 0; k < B && drawn < o.heatmap_latents; ++k, ++drawn) {
      const Dist q = vae.Decode(zrow(b, k));
      for (int a = 0; a < n; ++a)
        for (int c2 = 0; c2 < n; ++c2) out.heatmap[static_cast<size_t>(a) * n + c2] += q[a] * q[c2];
      if (out.latents.size() < 1000) out.latents.push_back(zrow(b, k));
    }
  }
  double s = 0;
  for (double v : out.heatmap) s += v;
  for (double& v : out.heatmap) v /= s;
  return out;
}

// ---- Scores --------------------------------------------------------------------------------------------

Dist PoolHeatmap(const std::vector<CmgPolicy>& pool, int n) {
  Dist h(static_cast<size_t>(n) * n, 0.0);
  for (const CmgPolicy& p : pool) {
    const Dist r = p.Row(), c = p.Col();
    for (int a = 0; a < n; ++a)
      for (int b = 0; b < n; ++b) h[static_cast<size_t>(a) * n + b] += r[a] * c[b] / pool.size();
  }
  return h;
}

CmgScores ScoreHeatmap(const cmg::MatrixGame& game, const Dist& h) {
  const int n = game.num_actions(), M = game.num_blocks();
  CmgScores s;
  s.coverage.assign(M, 0.0);
  for (int a = 0; a < n; ++a)
    for (int b = 0; b < n; ++b) {
      const double v = h[static_cast<size_t>(a) * n + b];
      s.sum_hp += v * game.Payoff(a, b);
      if (game.Block(a) == game.Block(b)) s.coverage[game.Block(a)] += v;
    }
  double tot = 0;
  for (double c : s.coverage) tot += c;
  for (double& c : s.coverage) c = tot > 0 ? c / tot : 0.0;
  for (int m = 0; m < M; ++m) s.score_uniform += s.coverage[m] * game.block_rewards()[m] / M;
  return s;
}

// ---- goat reproduce cmg ----------------------------------------------------------------------------------

json ReproduceCmg(const std::string& game_name, const CmgReproduceOptions& ro,
                  const std::function<void(const std::string&)>& log) {
  const int seeds = ro.seeds;
  const cmg::MatrixGame game = cmg::MatrixGame::Named(game_name);
  if (!game.block_diagonal()) throw InputError(game_name + ": the scores need a block-diagonal game");
  const int n = game.num_actions();
  const Game G{game, n};
  auto say = [&](const std::string& s) {
    if (log) log(s);
  };
  json methods = json::object(), heatmaps = json::object();
  std::map<std::string, std::vector<CmgScores>> scores;
  std::map<std::string, std::vector<CmgPolicy>> brs;
  std::map<std::string, std::vector<std::vector<CmgPolicy>>> members;  // end pools without the BR
  std::vector<std::vector<CmgPolicy>> comedi_seed0;
  for (const std::string m : {"sp", "mep", "trajedi", "comedi"}) {
    for (int s = 0; s < seeds; ++s) {
      CmgPoolOptions po;
      po.method = m;
      po.members = m == "comedi" ? ro.comedi_members : 8;
      if (m == "comedi") {
        po.alpha = ro.comedi_alpha;
        po.comedi_joint_gradient = ro.comedi_joint_gradient;
        po.comedi_serial = ro.comedi_serial;
      }
      po.seed = static_cast<uint64_t>(s);
      const CmgPool pool = TrainCmgPool(game, po);
      const Dist h = PoolHeatmap(pool.end, n);
      scores[m].push_back(ScoreHeatmap(game, h));
      brs[m].push_back(pool.end[0]);
      members[m].push_back(std::vector<CmgPolicy>(pool.end.begin() + 1, pool.end.end()));
      if (s == 0) heatmaps[m] = h;
      if (m == "comedi" && s == 0) comedi_seed0 = {pool.start, pool.mid, pool.end};
    }
    say(m + ": done\n");
  }
  CmgVae vae(n, CmgVaeOptions{});
  const double vae_loss = vae.Train(CmgVaeData(comedi_seed0, true, 0));
  say("vae: final loss " + std::to_string(vae_loss) + "\n");
  json regrets = json::object();
  for (const std::string m : {"gamma", "goat", "goat_faithful", "minimax"}) {
    for (int s = 0; s < seeds; ++s) {
      CmgLatentOptions lo;
      lo.method = m;
      lo.seed = static_cast<uint64_t>(s);
      const CmgLatentResult r = TrainCmgLatent(game, vae, lo);
      scores[m].push_back(ScoreHeatmap(game, r.heatmap));
      brs[m].push_back(r.br);
      if (s == 0) {
        heatmaps[m] = r.heatmap;
        if (!r.regret.empty()) regrets[m] = r.regret;
      }
    }
    say(m + ": done\n");
  }
  // Cooperator evaluation (§3.1.5): each method's BR against (a) the members of every other
  // method's pools, (b) 1,000 partners from the VAE prior, (c) uniform block partners; both roles.
  std::vector<Dist> prior;
  {
    Rng r(12345);
    for (int i = 0; i < 1000; ++i) {
      std::vector<double> z(vae.z_dim());
      for (double& x : z) x = nn::StandardNormal(r);
      prior.push_back(vae.Decode(z));
    }
  }
  auto vs = [&](const CmgPolicy& br, const Dist& row, const Dist& col) {
    return 0.5 * (G.E(br.Row(), col) + G.E(row, br.Col()));
  };
  for (auto& [m, sc] : scores) {
    std::vector<double> score, hp, other, vprior;
    std::vector<std::vector<double>> blocks(game.num_blocks());
    for (size_t s = 0; s < sc.size(); ++s) {
      score.push_back(sc[s].score_uniform);
      hp.push_back(sc[s].sum_hp);
      const CmgPolicy& br = brs[m][s];
      double o = 0;
      int no = 0;
      for (auto& [m2, pools] : members)
        if (m2 != m)
          for (const auto& pool : pools)
            for (const CmgPolicy& p : pool) {
              o += vs(br, p.Row(), p.Col());
              ++no;
            }
      other.push_back(no ? o / no : 0.0);
      double pr = 0;
      for (const Dist& q : prior) pr += vs(br, q, q) / prior.size();
      vprior.push_back(pr);
      int start = 0;
      for (int b = 0; b < game.num_blocks(); ++b) {
        Dist u(n, 0.0);
        for (int a = start; a < start + game.block_sizes()[b]; ++a) u[a] = 1.0 / game.block_sizes()[b];
        blocks[b].push_back(vs(br, u, u));
        start += game.block_sizes()[b];
      }
    }
    const agents::Summary ss = agents::Summarize(score), hs = agents::Summarize(hp), os = agents::Summarize(other),
                          ps = agents::Summarize(vprior);
    json bl = json::array();
    for (const auto& v : blocks) bl.push_back(agents::Summarize(v).mean);
    methods[m] = {{"expected_reward", ss.mean},
                  {"se", ss.stderr_},
                  {"sum_hp", hs.mean},
                  {"sum_hp_se", hs.stderr_},
                  {"coverage_seed0", sc[0].coverage},
                  {"seeds", static_cast<int>(sc.size())},
                  {"br_vs_other_pools", {{"mean", os.mean}, {"se", os.stderr_}}},
                  {"br_vs_vae_prior", {{"mean", ps.mean}, {"se", ps.stderr_}}},
                  {"br_vs_blocks", bl}};
  }
  return {{"game", game_name},        {"n", n},         {"block_rewards", game.block_rewards()},
          {"options", {{"seeds", seeds}, {"comedi_members", ro.comedi_members}, {"comedi_alpha", ro.comedi_alpha},
                       {"comedi_joint_gradient", ro.comedi_joint_gradient},
                       {"comedi_serial", ro.comedi_serial}}},
          {"methods", methods},       {"vae_loss", vae_loss},
          {"heatmaps", heatmaps},     {"adversary_regret_seed0", regrets}};
}

}  // namespace goat::training
