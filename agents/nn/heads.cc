#include "agents/nn/heads.h"

#include <cmath>

#include "game/check.h"

namespace goat::nn {

void MaskedLogSoftmax(const Tensor& logits, const uint8_t* mask, Tensor& logp) {
  const int A = logits.dim(-1);
  const int64_t B = logits.size() / A;
  logp.Resize(logits.shape());
  for (int64_t b = 0; b < B; ++b) {
    const float* z = logits.data() + b * A;
    float* o = logp.data() + b * A;
    float mx = -INFINITY;
    for (int a = 0; a < A; ++a) {
      o[a] = (mask && !mask[b * A + a]) ? kMaskedLogit : z[a];
      mx = std::max(mx, o[a]);
    }
    double sum = 0;
    for (int a = 0; a < A; ++a) sum += std::exp(static_cast<double>(o[a] - mx));
    float lse = mx + static_cast<float>(std::log(sum));
    for (int a = 0; a < A; ++a) o[a] -= lse;
  }
}

void CategoricalStats(const Tensor& logp, const int* actions, float* logp_a, float* entropy) {
  const int A = logp.dim(-1);
  const int64_t B = logp.size() / A;
  for (int64_t b = 0; b < B; ++b) {
    const float* l = logp.data() + b * A;
    if (logp_a) {
      GOAT_CHECK(actions[b] >= 0 && actions[b] < A, "action out of range");
      logp_a[b] = l[actions[b]];
    }
    if (entropy) {
      double h = 0;
      for (int a = 0; a < A; ++a) h -= std::exp(static_cast<double>(l[a])) * l[a];
      entropy[b] = static_cast<float>(h);
    }
  }
}

void CategoricalBackward(const Tensor& logp, const int* actions, const float* d_logp_a,
                         const float* d_entropy, Tensor& dlogits) {
  const int A = logp.dim(-1);
  const int64_t B = logp.size() / A;
  dlogits.Resize(logp.shape());
  for (int64_t b = 0; b < B; ++b) {
    const float* l = logp.data() + b * A;
    float* d = dlogits.data() + b * A;
    double h = 0;
    for (int a = 0; a < A; ++a) h -= std::exp(static_cast<double>(l[a])) * l[a];
    for (int a = 0; a < A; ++a) {
      double p = std::exp(static_cast<double>(l[a]));
      double g = 0;
      if (d_logp_a) g += d_logp_a[b] * ((a == actions[b] ? 1.0 : 0.0) - p);
      if (d_entropy && p > 0) g += d_entropy[b] * (-p * (l[a] + h));
      d[a] = static_cast<float>(g);
    }
  }
}

int SampleCategorical(const float* logp, int num_actions, Rng& rng) {
  double u = rng.Uniform(), c = 0;
  for (int a = 0; a < num_actions; ++a) {
    c += std::exp(static_cast<double>(logp[a]));
    if (u < c) return a;
  }
  for (int a = num_actions - 1; a >= 0; --a)  // rounding: the last action with mass
    if (logp[a] > kMaskedLogit / 2) return a;
  return num_actions - 1;
}

int ArgMax(const float* v, int n) {
  int best = 0;
  for (int i = 1; i < n; ++i)
    if (v[i] > v[best]) best = i;
  return best;
}

float StandardNormal(Rng& rng) {
  double u1 = rng.Uniform(), u2 = rng.Uniform();
  if (u1 < 1e-300) u1 = 1e-300;
  return static_cast<float>(std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2));
}

namespace {
constexpr double kHalfLog2Pi = 0.91893853320467274178;
}

void GaussianStats(const Tensor& mean, const Tensor& log_std, const Tensor& x, float* log_prob,
                   float* entropy) {
  const int D = mean.dim(-1);
  const int64_t B = mean.size() / D;
  for (int64_t b = 0; b < B; ++b) {
    double lp = 0, h = 0;
    for (int d = 0; d < D; ++d) {
      int64_t k = b * D + d;
      double s = std::exp(static_cast<double>(log_std[k]));
      double e = (x[k] - mean[k]) / s;
      lp += -0.5 * e * e - log_std[k] - kHalfLog2Pi;
      h += log_std[k] + 0.5 + kHalfLog2Pi;
    }
    if (log_prob) log_prob[b] = static_cast<float>(lp);
    if (entropy) entropy[b] = static_cast<float>(h);
  }
}

void GaussianBackward(const Tensor& mean, const Tensor& log_std, const Tensor& x,
                      const float* d_log_prob, const float* d_entropy, Tensor& d_mean,
                      Tensor& d_log_std) {
  const int D = mean.dim(-1);
  const int64_t B = mean.size() / D;
  d_mean.Resize(mean.shape());
  d_log_std.Resize(log_std.shape());
  for (int64_t b = 0; b < B; ++b)
    for (int d = 0; d < D; ++d) {
      int64_t k = b * D + d;
      double s2 = std::exp(2.0 * log_std[k]);
      double diff = x[k] - mean[k];
      double gl = d_log_prob ? d_log_prob[b] : 0.0;
      d_mean[k] = static_cast<float>(gl * diff / s2);
      d_log_std[k] =
          static_cast<float>(gl * (diff * diff / s2 - 1.0) + (d_entropy ? d_entropy[b] : 0.0));
    }
}

void SampleGaussian(const Tensor& mean, const Tensor& log_std, Rng& rng, Tensor& x) {
  x.Resize(mean.shape());
  for (int64_t k = 0; k < mean.size(); ++k)
    x[k] = mean[k] + std::exp(log_std[k]) * StandardNormal(rng);
}

}  // namespace goat::nn
