#include "training/latent.h"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>

#include "agents/nn/heads.h"
#include "agents/nn/safetensors.h"
#include "game/check.h"
#include "game/encodings.h"

namespace goat::training {
namespace ov = goat::overcooked;

namespace {
constexpr int kCriticPlanes = 2 * static_cast<int>(ov::kLosslessChannels);
constexpr double kLog2Pi = 1.8378770664093453;

double Round4(double x) { return std::round(x * 1e4) / 1e4; }
}  // namespace

// ---- GAMMA ---------------------------------------------------------------------------------------

GammaTrainer::GammaTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed,
                           std::shared_ptr<LatentDecoder> decoder, const std::string& algorithm)
    : MappoTrainer(config, layout, seed, algorithm, kCriticPlanes + (config.policy_id_planes ? 2 : 0)) {
  if (!decoder) throw InputError(algorithm + ": no decoder");
  if (config.placement_bonus != 0)
    throw InputError(algorithm + ": placement_bonus must be 0 (the regret is the game's shaped return)");
  partner_ = std::make_shared<LatentPartner>(std::move(decoder), "vae");
}

EpisodePlan GammaTrainer::LatentPlan(const std::vector<std::vector<float>>& z) const {
  EpisodePlan plan;
  plan.seats.resize(config_.envs);
  plan.z.resize(config_.envs);
  for (int e = 0; e < config_.envs; ++e) {
    const int learner = e % 2;
    plan.seats[e][learner] = kLearner;
    plan.seats[e][1 - learner] = 0;
    plan.z[e][1 - learner] = z[e];
  }
  return plan;
}

IterationStats GammaTrainer::Iterate() {
  const std::vector<float> planes = config_.policy_id_planes ? std::vector<float>{-1.f} : std::vector<float>{};
  return IterateWith({partner_.get()}, planes, [&](Rng& rng) {
    std::vector<std::vector<float>> z(config_.envs, std::vector<float>(partner_->z_dim()));
    for (auto& v : z)
      for (float& x : v) x = nn::StandardNormal(rng);
    EpisodePlan plan = LatentPlan(z);
    if (config_.random_start) plan.starts = RandomStarts(layout_, config_.envs, rng);
    return plan;
  });
}

// ---- Adversary -----------------------------------------------------------------------------------

Adversary::Adversary(int z_dim, const AdversaryOptions& o)
    : z_(z_dim), o_(o), l1_(z_dim, o.hidden), l2_(o.hidden, o.hidden), l3_(o.hidden, o.hidden), l4_(o.hidden, 2 * z_dim) {
  if (o.objective != "regret" && o.objective != "minimax")
    throw InputError("adversary objective: regret or minimax, not " + o.objective);
  AddModule("fc1", l1_);
  AddModule("fc2", l2_);
  AddModule("fc3", l3_);
  AddModule("out", l4_);
}

void Adversary::Init(Rng& rng) {
  l1_.InitDefault(rng);
  l2_.InitDefault(rng);
  l3_.InitDefault(rng);
  l4_.InitDefault(rng);
}

Adversary::Out Adversary::Forward(const std::vector<std::vector<float>>& eps) {
  const int B = static_cast<int>(eps.size());
  x_.Resize({B, z_});
  for (int b = 0; b < B; ++b) {
    GOAT_CHECK(static_cast<int>(eps[b].size()) == z_, "Adversary: noise dimension");
    std::copy(eps[b].begin(), eps[b].end(), x_.data() + static_cast<int64_t>(b) * z_);
  }
  l1_.Forward(x_, t_[0]);
  r1_.Forward(t_[0], t_[1]);
  l2_.Forward(t_[1], t_[2]);
  r2_.Forward(t_[2], t_[3]);
  l3_.Forward(t_[3], t_[4]);
  r3_.Forward(t_[4], t_[5]);
  l4_.Forward(t_[5], t_[6]);
  Out out;
  out.m.resize(static_cast<size_t>(B) * z_);
  out.sigma.resize(out.m.size());
  u_.resize(out.m.size());
  double mean = 0;
  for (int b = 0; b < B; ++b)
    for (int d = 0; d < z_; ++d) mean += t_[6].data()[static_cast<int64_t>(b) * 2 * z_ + d];
  mean /= static_cast<double>(out.m.size());
  double shift = 0;
  shifted_ = false;
  if (o_.mean_clip && std::fabs(mean) > o_.mean_clip_bound) {
    shift = (mean > 0 ? o_.mean_clip_bound : -o_.mean_clip_bound) - mean;
    shifted_ = true;
  }
  for (int b = 0; b < B; ++b)
    for (int d = 0; d < z_; ++d) {
      const float* row = t_[6].data() + static_cast<int64_t>(b) * 2 * z_;
      const size_t i = static_cast<size_t>(b) * z_ + d;
      out.m[i] = static_cast<float>(row[d] + shift);
      u_[i] = row[z_ + d];
      const double ell = 4.0 * std::tanh(u_[i]) + 1.0;
      out.sigma[i] = static_cast<float>(std::exp(ell) + 1e-6);
    }
  return out;
}

void Adversary::Backward(const std::vector<float>& d_m, const std::vector<float>& d_sigma) {
  const int B = x_.dim(0);
  double mean_dm = 0;
  if (shifted_) {
    for (float g : d_m) mean_dm += g;
    mean_dm /= static_cast<double>(d_m.size());
  }
  d_[6].Resize({B, 2 * z_});
  for (int b = 0; b < B; ++b)
    for (int d = 0; d < z_; ++d) {
      const size_t i = static_cast<size_t>(b) * z_ + d;
      float* row = d_[6].data() + static_cast<int64_t>(b) * 2 * z_;
      row[d] = static_cast<float>(d_m[i] - mean_dm);  // the shift depends on every m: ∂shift/∂m = −1/(Bz)
      const double th = std::tanh(u_[i]);
      row[z_ + d] = static_cast<float>(d_sigma[i] * std::exp(4.0 * th + 1.0) * 4.0 * (1.0 - th * th));
    }
  l4_.Backward(d_[6], &d_[5]);
  r3_.Backward(d_[5], d_[4]);
  l3_.Backward(d_[4], &d_[3]);
  r2_.Backward(d_[3], d_[2]);
  l2_.Backward(d_[2], &d_[1]);
  r1_.Backward(d_[1], d_[0]);
  l1_.Backward(d_[0], nullptr);
}

std::vector<double> StandardiseRegret(const std::vector<double>& x, double sign) {
  const size_t n = x.size();
  std::vector<double> out(n, 0.0);
  if (n == 0) return out;
  double mean = 0;
  for (double v : x) mean += v;
  mean /= static_cast<double>(n);
  double var = 0;
  for (double v : x) var += (v - mean) * (v - mean);
  const double sd = n > 1 ? std::sqrt(var / static_cast<double>(n - 1)) : 0.0;
  for (size_t i = 0; i < n; ++i) out[i] = sign * (x[i] - mean) / (sd + 1e-8);
  return out;
}

namespace {

struct LossParts {
  double loss = 0, kl = 0, mean_log_prob = 0, weighted_log_prob = 0;
};

// The loss at `out` and, when d_m / d_sigma are given, its gradient with respect to m and σ.
LossParts Loss(const Adversary& adv, const Adversary::Out& out, const std::vector<std::vector<float>>& z,
               const std::vector<double>& A, std::vector<float>* d_m, std::vector<float>* d_sigma) {
  const int Z = adv.z_dim(), B = static_cast<int>(z.size());
  const AdversaryOptions& o = adv.options();
  LossParts p;
  if (d_m) {
    d_m->assign(static_cast<size_t>(B) * Z, 0.f);
    d_sigma->assign(static_cast<size_t>(B) * Z, 0.f);
  }
  const double nb = B, nz = static_cast<double>(B) * Z;
  double reinforce = 0, kl = 0, ent = 0;
  for (int b = 0; b < B; ++b) {
    double lp = 0;
    for (int d = 0; d < Z; ++d) {
      const size_t i = static_cast<size_t>(b) * Z + d;
      const double m = out.m[i], s = out.sigma[i], x = z[b][d], r = (x - m) / s;
      lp += -0.5 * r * r - std::log(s) - 0.5 * kLog2Pi;
      kl += 0.5 * (s * s + m * m - 1.0) - std::log(s);
      ent += 0.5 * (kLog2Pi + 1.0 + 2.0 * std::log(s));
      if (d_m) {
        double gm = -(A[b] / nb) * (x - m) / (s * s);
        double gs = -(A[b] / nb) * ((x - m) * (x - m) / (s * s * s) - 1.0 / s);
        if (o.regularise) {
          gm += o.kl_coef * m / nz;
          gs += o.kl_coef * (s - 1.0 / s) / nz - o.entropy_coef / (nz * s);
        }
        (*d_m)[i] = static_cast<float>(gm);
        (*d_sigma)[i] = static_cast<float>(gs);
      }
    }
    reinforce += A[b] * lp;
    p.mean_log_prob += lp / nb;
  }
  p.weighted_log_prob = reinforce / nb;
  p.kl = kl / nz;
  p.loss = -reinforce / nb + o.kl_coef * kl / nz - o.entropy_coef * ent / nz;
  return p;
}

double MeanEntropy(const Adversary::Out& o) {
  double e = 0;
  for (float s : o.sigma) e += 0.5 * (kLog2Pi + 1.0 + 2.0 * std::log(static_cast<double>(s)));
  return o.sigma.empty() ? 0.0 : e / static_cast<double>(o.sigma.size());
}

}  // namespace

double AdversaryLoss(Adversary& adv, const std::vector<std::vector<float>>& eps, const std::vector<std::vector<float>>& z,
                     const std::vector<double>& advantages) {
  const Adversary::Out out = adv.Forward(eps);
  return Loss(adv, out, z, advantages, nullptr, nullptr).loss;
}

double AdversaryGradient(Adversary& adv, const std::vector<std::vector<float>>& eps,
                         const std::vector<std::vector<float>>& z, const std::vector<double>& advantages) {
  const Adversary::Out out = adv.Forward(eps);
  std::vector<float> dm, ds;
  const LossParts p = Loss(adv, out, z, advantages, &dm, &ds);
  adv.ZeroGrad();
  adv.Backward(dm, ds);
  return p.loss;
}

AdversaryStep AdversaryUpdate(Adversary& adv, nn::Adam& opt, const std::vector<std::vector<float>>& eps,
                              const std::vector<std::vector<float>>& z, const std::vector<double>& advantages,
                              Rng& fresh) {
  GOAT_CHECK(eps.size() == z.size() && z.size() == advantages.size(), "AdversaryUpdate: batch sizes");
  const int B = static_cast<int>(eps.size()), Z = adv.z_dim();
  std::vector<std::vector<float>> noise(B, std::vector<float>(Z));
  for (auto& v : noise)
    for (float& x : v) x = nn::StandardNormal(fresh);
  const Adversary::Out before = adv.Forward(noise);
  const Adversary::Out out = adv.Forward(eps);
  std::vector<float> dm, ds;
  const LossParts p = Loss(adv, out, z, advantages, &dm, &ds);
  adv.ZeroGrad();
  adv.Backward(dm, ds);
  opt.Step();
  AdversaryStep st;
  st.loss = p.loss;
  st.kl = p.kl;
  st.mean_log_prob = p.mean_log_prob;
  st.weighted_log_prob = p.weighted_log_prob;
  st.entropy_after = MeanEntropy(adv.Forward(eps));
  const Adversary::Out after = adv.Forward(noise);
  double kl = 0;
  for (size_t i = 0; i < before.m.size(); ++i) {
    const double s0 = before.sigma[i], s1 = after.sigma[i], dmu = before.m[i] - after.m[i];
    kl += std::log(s1 / s0) + (s0 * s0 + dmu * dmu) / (2 * s1 * s1) - 0.5;
  }
  st.policy_update_kl = B ? kl / B : 0.0;
  return st;
}

// ---- GOAT / MiniMax ------------------------------------------------------------------------------

GoatTrainer::GoatTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed,
                         std::shared_ptr<LatentDecoder> decoder, const AdversaryOptions& adversary)
    : GammaTrainer(config, layout, seed, decoder, adversary.objective == "minimax" ? "minimax" : "goat") {
  adversary_ = std::make_unique<Adversary>(partner_->z_dim(), adversary);
  Rng init = Rng(seed).Fork(0x414456ull);  // "ADV"
  adversary_->Init(init);
  opt_ = std::make_unique<nn::Adam>(adversary_->Parameters(),
                                    nn::AdamOptions{static_cast<float>(adversary.lr), 0.9f, 0.999f,
                                                    static_cast<float>(adversary.adam_eps),
                                                    static_cast<float>(adversary.weight_decay)});
}

IterationStats GoatTrainer::Iterate() {
  const int E = config_.envs, Z = partner_->z_dim();
  const bool regret = adversary_->options().objective == "regret";
  Rng arng = Rng(seed_).Fork(0x474F4154ull + (static_cast<uint64_t>(iteration_) << 32));  // "GOAT"
  // 1. Latents: ε → (m, σ) → z' ~ N(m, σ²), one per environment.
  std::vector<std::vector<float>> eps(E, std::vector<float>(Z)), z(E, std::vector<float>(Z));
  for (auto& v : eps)
    for (float& x : v) x = nn::StandardNormal(arng);
  const Adversary::Out out = adversary_->Forward(eps);
  std::vector<double> log_prob(E, 0.0);
  for (int b = 0; b < E; ++b)
    for (int d = 0; d < Z; ++d) {
      const size_t i = static_cast<size_t>(b) * Z + d;
      const double eta = nn::StandardNormal(arng);
      z[b][d] = static_cast<float>(out.m[i] + out.sigma[i] * eta);
      log_prob[b] += -0.5 * eta * eta - std::log(static_cast<double>(out.sigma[i])) - 0.5 * kLog2Pi;
    }
  const double f = std::max(0.0, 1.0 - static_cast<double>(env_steps_) / config_.shaping_horizon);
  auto team = [f](const EnvOutcome& o) { return o.sparse + f * 0.5 * (o.shaped[0] + o.shaped[1]); };
  // 2. The generated partner's self-play (both seats the decoder with z'; not counted in the budget).
  std::vector<double> j_sp(E, 0.0);
  if (regret) {
    EpisodePlan sp;
    sp.seats.assign(E, {0, 0});
    sp.z.resize(E);
    for (int e = 0; e < E; ++e) sp.z[e] = {z[e], z[e]};
    Rng srng = Rng(seed_).Fork(0x5350ull + (static_cast<uint64_t>(iteration_) << 32));  // "SP"
    if (config_.random_start) sp.starts = RandomStarts(layout_, E, srng);
    RolloutOptions ro;
    ro.shaping_factor = f;
    ro.recurrent = config_.recurrent;
    const RolloutResult r = config_.rollout_shards > 0 ? RunSharded(sp, {partner_.get()}, false, nullptr, ro, srng)
                                                      : engine_->Run(sp, {partner_.get()}, nullptr, nullptr, ro, srng);
    for (int e = 0; e < E; ++e) j_sp[e] = team(r.envs[e]);
    sp_steps_ += r.env_steps;
  }
  // 3.–5. Cross-play with the cooperator (its PPO data); the adversary's step runs between the
  // rollout and the cooperator's update, from the stored ε and z'.
  set_before_update([&](TrajectoryBuffer&, IterationStats& st) {
    std::vector<double> j_xp(E), raw(E);
    double msp = 0, mxp = 0, mr = 0;
    for (int e = 0; e < E; ++e) {
      j_xp[e] = team(last_.envs[e]);
      raw[e] = regret ? j_sp[e] - j_xp[e] : -j_xp[e];
      msp += j_sp[e] / E;
      mxp += j_xp[e] / E;
      mr += (j_sp[e] - j_xp[e]) / E;
    }
    const std::vector<double> A = regret ? StandardiseRegret(raw) : StandardiseRegret(j_xp, -1.0);
    Rng fresh = Rng(seed_).Fork(0x465245ull + (static_cast<uint64_t>(iteration_) << 32));
    const AdversaryStep as = AdversaryUpdate(*adversary_, *opt_, eps, z, A, fresh);
    double zm = 0, zs = 0;
    for (const auto& v : z)
      for (float x : v) zm += x;
    zm /= static_cast<double>(E) * Z;
    for (const auto& v : z)
      for (float x : v) zs += (x - zm) * (x - zm);
    zs = std::sqrt(zs / (static_cast<double>(E) * Z));
    double mlp = 0;
    for (double l : log_prob) mlp += l / E;
    st.extra["adversary"] = {{"objective", adversary_->options().objective},
                             {"lr", adversary_->options().lr},
                             {"vae_vs_vae_reward", regret ? nlohmann::json(msp) : nlohmann::json(nullptr)},
                             {"xp_reward", mxp},
                             {"raw_regret", regret ? nlohmann::json(mr) : nlohmann::json(nullptr)},
                             {"loss", as.loss},
                             {"kl", as.kl},
                             {"entropy_after", as.entropy_after},
                             {"weighted_log_prob", as.weighted_log_prob},
                             {"log_prob", mlp},
                             {"z_mean", zm},
                             {"z_std", zs},
                             {"policy_update", as.policy_update_kl}};
    nlohmann::json lz = nlohmann::json::array(), le = nlohmann::json::array(), ll = nlohmann::json::array();
    for (int e = 0; e < E; ++e) {
      nlohmann::json a = nlohmann::json::array(), b = nlohmann::json::array();
      for (int d = 0; d < Z; ++d) {
        a.push_back(Round4(z[e][d]));
        b.push_back(Round4(eps[e][d]));
      }
      lz.push_back(a);
      le.push_back(b);
      ll.push_back(Round4(log_prob[e]));
    }
    st.extra["latents"] = {{"z", lz}, {"eps", le}, {"log_prob", ll}};
  });
  const std::vector<float> planes = config_.policy_id_planes ? std::vector<float>{-1.f} : std::vector<float>{};
  IterationStats st = IterateWith({partner_.get()}, planes, [&](Rng& rng) {
    EpisodePlan plan = LatentPlan(z);
    if (config_.random_start) plan.starts = RandomStarts(layout_, config_.envs, rng);
    return plan;
  });
  set_before_update(nullptr);
  st.extra["partner_self_play_steps"] = sp_steps_;
  return st;
}

void GoatTrainer::SaveState(const std::string& dir) {
  MappoTrainer::SaveState(dir);
  nn::WriteSafetensors(dir + "/adversary.safetensors", adversary_->State(), {});
  nn::WriteSafetensors(dir + "/adversary_adam.safetensors", opt_->StateDict(), {});
}

void GoatTrainer::LoadState(const std::string& dir) {
  MappoTrainer::LoadState(dir);
  adversary_->LoadState(nn::ReadSafetensors(dir + "/adversary.safetensors").tensors);
  opt_->LoadStateDict(nn::ReadSafetensors(dir + "/adversary_adam.safetensors").tensors);
}

// ---- Latent traces ---------------------------------------------------------------------------------

namespace {
// χ²_k 95 % quantile (Wilson–Hilferty), good to < 0.5 % for k ≥ 2.
double ChiSquare95(int k) {
  const double a = 2.0 / (9.0 * k), zq = 1.6448536269514722;
  return k * std::pow(1 - a + zq * std::sqrt(a), 3);
}
}  // namespace

LatentTrace ReadLatentTrace(const std::vector<nlohmann::json>& lines) {
  LatentTrace t;
  std::vector<std::vector<double>> pts;
  for (const auto& j : lines) {
    if (!j.contains("latents") || !j["latents"].contains("z")) continue;
    const int64_t it = j.value("iteration", int64_t{0});
    double norm_sum = 0;
    int outside = 0, n = 0;
    for (const auto& z : j["latents"]["z"]) {
      std::vector<double> v = z.get<std::vector<double>>();
      if (t.z_dim == 0) t.z_dim = static_cast<int>(v.size());
      if (static_cast<int>(v.size()) != t.z_dim) throw InputError("latents of different dimensions in one run");
      double sq = 0;
      for (double x : v) sq += x * x;
      norm_sum += std::sqrt(sq);
      outside += sq > ChiSquare95(t.z_dim);
      ++n;
      pts.push_back(std::move(v));
      t.iteration.push_back(it);
    }
    if (n) {
      t.iterations.push_back(it);
      t.mean_norm.push_back(norm_sum / n);
      t.outside_ball.push_back(static_cast<double>(outside) / n);
    }
  }
  if (pts.empty()) return t;
  const int D = t.z_dim;
  Eigen::MatrixXd m = Eigen::MatrixXd::Zero(D, D);
  for (const auto& v : pts) {
    const Eigen::Map<const Eigen::VectorXd> x(v.data(), D);
    m += x * x.transpose();
  }
  m /= static_cast<double>(pts.size());
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(m);
  const Eigen::VectorXd a = es.eigenvectors().col(D - 1), b = D > 1 ? es.eigenvectors().col(D - 2).eval() : a;
  for (const auto& v : pts) {
    const Eigen::Map<const Eigen::VectorXd> x(v.data(), D);
    t.x.push_back(a.dot(x));
    t.y.push_back(b.dot(x));
  }
  // E‖z‖ = √2 Γ((k+1)/2) / Γ(k/2).
  t.prior_mean_norm = std::sqrt(2.0) * std::exp(std::lgamma((D + 1) / 2.0) - std::lgamma(D / 2.0));
  return t;
}

}  // namespace goat::training
