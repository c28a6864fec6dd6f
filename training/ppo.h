// The MAPPO arithmetic of algorithms §2.1.2: GAE on de-normalised values, advantage
// standardisation, the running value normaliser (ValueNorm), the clipped policy loss with its
// entropy bonus and the clipped Huber value loss, each with its gradient. Pure functions on
// float arrays, so they are tested against hand-computed values.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace goat::training {

// Time-major [T, N]. rewards[t·N+n] is r_t, values has T+1 rows (V(s_0..s_T)), next_mask[t·N+n]
// is m_{t+1} (0 when the episode ends after step t: no bootstrapping). Writes advantages A_t and
// returns R_t = A_t + V(s_t).
void ComputeGae(int T, int N, const float* rewards, const float* values, const float* next_mask,
                float gamma, float lambda, float* advantages, float* returns);

// Â = (A − mean) / (std + 1e-5), population std over all n entries.
void StandardizeAdvantages(std::vector<float>& adv);

// ValueNorm (β = 0.99999): running mean, mean of squares and debias weight.
class ValueNorm {
 public:
  explicit ValueNorm(double beta = 0.99999) : beta_(beta) {}
  void Update(const float* y, size_t n);
  float Normalize(float y) const;
  float Denormalize(float v) const;
  double mean() const;
  double var() const;
  // Exact state for checkpoints.
  double running_mean() const { return mean_; }
  double running_mean_sq() const { return mean_sq_; }
  double debias() const { return debias_; }
  void SetState(double mean, double mean_sq, double debias) {
    mean_ = mean;
    mean_sq_ = mean_sq;
    debias_ = debias;
  }

 private:
  double beta_;
  double mean_ = 0, mean_sq_ = 0, debias_ = 0;
};

struct PolicyLossStats {
  double loss = 0;        // −mean min(ρÂ, clip(ρ)Â) − c·mean H
  double policy_loss = 0; // without the entropy term
  double entropy = 0;     // mean H
  double ratio = 0;       // mean ρ
  double clip_fraction = 0;
};

// logits [B, A]; actions, old_logp, adv [B]. Writes d loss / d logits into d_logits [B, A].
PolicyLossStats PolicyLoss(int B, int A, const float* logits, const int* actions,
                           const float* old_logp, const float* adv, float clip, float entropy_coef,
                           float* d_logits);

// Huber with threshold δ and its derivative.
inline double Huber(double e, double delta) {
  const double a = e < 0 ? -e : e;
  return a <= delta ? 0.5 * e * e : delta * (a - 0.5 * delta);
}
inline double HuberGrad(double e, double delta) {
  return e > delta ? delta : (e < -delta ? -delta : e);
}

// v (normalised prediction), v_old (at collection), target = N(R) [B]:
// mean max(huber(target − v), huber(target − v_clip)); d loss / d v into d_v [B].
double ValueLoss(int B, const float* v, const float* v_old, const float* target, float clip,
                 float huber_delta, float* d_v);

}  // namespace goat::training
