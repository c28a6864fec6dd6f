#include "training/ppo.h"

#include <algorithm>
#include <cmath>

namespace goat::training {

void ComputeGae(int T, int N, const float* r, const float* v, const float* m, float gamma,
                float lambda, float* adv, float* ret) {
  for (int n = 0; n < N; ++n) {
    double a = 0;
    for (int t = T - 1; t >= 0; --t) {
      const size_t i = static_cast<size_t>(t) * N + n;
      const double mask = m[i];
      const double delta = r[i] + gamma * v[i + N] * mask - v[i];
      a = delta + gamma * lambda * mask * a;
      adv[i] = static_cast<float>(a);
      ret[i] = static_cast<float>(a + v[i]);
    }
  }
}

void StandardizeAdvantages(std::vector<float>& adv) {
  if (adv.empty()) return;
  double mean = 0;
  for (float x : adv) mean += x;
  mean /= static_cast<double>(adv.size());
  double var = 0;
  for (float x : adv) var += (x - mean) * (x - mean);
  var /= static_cast<double>(adv.size());
  const double inv = 1.0 / (std::sqrt(var) + 1e-5);
  for (float& x : adv) x = static_cast<float>((x - mean) * inv);
}

void ValueNorm::Update(const float* y, size_t n) {
  if (n == 0) return;
  double m = 0, sq = 0;
  for (size_t i = 0; i < n; ++i) {
    m += y[i];
    sq += static_cast<double>(y[i]) * y[i];
  }
  m /= static_cast<double>(n);
  sq /= static_cast<double>(n);
  mean_ = beta_ * mean_ + (1 - beta_) * m;
  mean_sq_ = beta_ * mean_sq_ + (1 - beta_) * sq;
  debias_ = beta_ * debias_ + (1 - beta_) * 1.0;
}

double ValueNorm::mean() const { return mean_ / std::max(debias_, 1e-5); }
double ValueNorm::var() const {
  const double d = std::max(debias_, 1e-5);
  const double mu = mean_ / d;
  return std::max(mean_sq_ / d - mu * mu, 1e-2);
}
float ValueNorm::Normalize(float y) const {
  return static_cast<float>((y - mean()) / std::sqrt(var()));
}
float ValueNorm::Denormalize(float v) const {
  return static_cast<float>(v * std::sqrt(var()) + mean());
}

PolicyLossStats PolicyLoss(int B, int A, const float* logits, const int* actions,
                           const float* old_logp, const float* adv, float clip, float entropy_coef,
                           float* d_logits) {
  PolicyLossStats s;
  std::vector<double> p(A), logp(A);
  const double inv_b = 1.0 / B;
  for (int b = 0; b < B; ++b) {
    const float* z = logits + static_cast<size_t>(b) * A;
    double mx = z[0];
    for (int k = 1; k < A; ++k) mx = std::max(mx, static_cast<double>(z[k]));
    double sum = 0;
    for (int k = 0; k < A; ++k) sum += std::exp(z[k] - mx);
    const double lse = mx + std::log(sum);
    double h = 0;
    for (int k = 0; k < A; ++k) {
      logp[k] = z[k] - lse;
      p[k] = std::exp(logp[k]);
      h -= p[k] * logp[k];
    }
    const int a = actions[b];
    const double ratio = std::exp(logp[a] - old_logp[b]);
    const double clipped = std::clamp(ratio, 1.0 - clip, 1.0 + clip);
    const double surr1 = ratio * adv[b], surr2 = clipped * adv[b];
    const bool unclipped_active = surr1 <= surr2;
    s.policy_loss -= std::min(surr1, surr2) * inv_b;
    s.entropy += h * inv_b;
    s.ratio += ratio * inv_b;
    s.clip_fraction += (std::fabs(ratio - 1.0) > clip ? 1.0 : 0.0) * inv_b;
    // d(−min)/dz: through ρ only when the unclipped term is the minimum (or both are equal);
    // the clipped term has zero gradient outside [1−ε, 1+ε] and equals surr1 inside it.
    const double g_ratio = unclipped_active ? -adv[b] * ratio * inv_b : 0.0;
    float* d = d_logits + static_cast<size_t>(b) * A;
    for (int k = 0; k < A; ++k) {
      const double dlogp = (k == a ? 1.0 : 0.0) - p[k];
      // −c·H/B: dH/dz_k = −p_k (log p_k + H).
      const double d_ent = entropy_coef * p[k] * (logp[k] + h) * inv_b;
      d[k] = static_cast<float>(g_ratio * dlogp + d_ent);
    }
  }
  s.loss = s.policy_loss - entropy_coef * s.entropy;
  return s;
}

double ValueLoss(int B, const float* v, const float* v_old, const float* target, float clip,
                 float delta, float* d_v) {
  double loss = 0;
  const double inv_b = 1.0 / B;
  for (int b = 0; b < B; ++b) {
    const double diff = static_cast<double>(v[b]) - v_old[b];
    const bool inside = diff > -clip && diff < clip;
    const double v_clip = v_old[b] + std::clamp(diff, static_cast<double>(-clip), static_cast<double>(clip));
    const double e1 = target[b] - v[b], e2 = target[b] - v_clip;
    const double h1 = Huber(e1, delta), h2 = Huber(e2, delta);
    if (h1 >= h2) {
      loss += h1 * inv_b;
      d_v[b] = static_cast<float>(-HuberGrad(e1, delta) * inv_b);
    } else {
      loss += h2 * inv_b;
      d_v[b] = static_cast<float>(inside ? -HuberGrad(e2, delta) * inv_b : 0.0);
    }
  }
  return loss;
}

}  // namespace goat::training
