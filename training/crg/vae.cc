#include "training/crg/vae.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <numeric>

#include "agents/nn/heads.h"
#include "game/check.h"

namespace goat::training {
using nlohmann::json;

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

namespace {

// Dataset of ordered pairs of `a` (and, as the test set, of `b`), episodes_per_pair each.
std::vector<CrgEpisode> PairEpisodes(const CrgOptions& o, CrgPool& pool, int per_pair, Rng& rng) {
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

}  // namespace

std::vector<std::vector<float>> CrgPriorSample(int n, int z_dim, Rng& rng) {
  std::vector<std::vector<float>> z(n, std::vector<float>(z_dim));
  for (auto& v : z)
    for (float& x : v) x = nn::StandardNormal(rng);
  return z;
}

CrgVaeBundle TrainCrgVae(const CrgOptions& o, CrgPool& train_pool, CrgPool& test_pool, uint64_t seed, const CrgLog& log) {
  Rng rng(seed);
  std::vector<CrgEpisode> all = PairEpisodes(o, train_pool, o.vae_episodes_per_pair, rng);
  std::vector<CrgEpisode> test = PairEpisodes(o, test_pool, o.vae_episodes_per_pair, rng);
  for (size_t i = all.size(); i > 1; --i) std::swap(all[i - 1], all[rng.Below(static_cast<uint32_t>(i))]);
  const size_t nval = std::max<size_t>(1, static_cast<size_t>(all.size() * o.vae_val_fraction));
  std::vector<CrgEpisode> val(all.begin(), all.begin() + nval), train(all.begin() + nval, all.end());
  const auto [base_ll, base_acc] = MarginalBaseline(train, val);
  CrgVaeBundle out;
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
      log(CrgFmt("CRG VAE epoch %.0f: train loss %.3f, val LL %.3f, val KL %.3f", e, loss / std::max(batches, 1), v.ll, v.kl) +
          CrgFmt(", val accuracy %.3f\n", v.accuracy));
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
    log(CrgFmt("CRG VAE: no epoch had validation KL < %.2f; keeping the lowest-KL epoch %.0f\n", o.vae_kappa, lowest_epoch));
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
json CrgVaeChecks(const CrgOptions& o, CrgVae& vae, CrgPool& train_pool, Rng& rng) {
  json j;
  double prior = 0;
  const int reps = std::max(1, 256 / o.envs);
  for (int r = 0; r < reps; ++r) prior += SelfPlayOfLatents(vae, CrgPriorSample(o.envs, vae.z_dim(), rng), rng);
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

}  // namespace goat::training
