// Action distributions: a categorical head over (masked) logits and a diagonal Gaussian, with the
// gradients a policy-gradient loss needs.
#pragma once

#include <cstdint>

#include "agents/nn/tensor.h"
#include "game/rng.h"

namespace goat::nn {

// Masked entries (mask 0) get logit −1e10 before the softmax, as the MAPPO code does.
constexpr float kMaskedLogit = -1e10f;

// logits [B, A] → log-probabilities [B, A]; mask [B, A] may be null.
void MaskedLogSoftmax(const Tensor& logits, const uint8_t* mask, Tensor& logp);
// Per row: log π(a_b) and the entropy.
void CategoricalStats(const Tensor& logp, const int* actions, float* logp_a, float* entropy);
// dL/dlogits for a loss L with dL/d(log π(a_b)) = d_logp_a[b] and dL/dH_b = d_entropy[b]
// (either may be null).
void CategoricalBackward(const Tensor& logp, const int* actions, const float* d_logp_a,
                         const float* d_entropy, Tensor& dlogits);
int SampleCategorical(const float* logp, int num_actions, Rng& rng);
int ArgMax(const float* v, int n);

// Diagonal Gaussian with mean [B, D] and log-std [B, D].
void GaussianStats(const Tensor& mean, const Tensor& log_std, const Tensor& x, float* log_prob,
                   float* entropy);
void GaussianBackward(const Tensor& mean, const Tensor& log_std, const Tensor& x,
                      const float* d_log_prob, const float* d_entropy, Tensor& d_mean,
                      Tensor& d_log_std);
void SampleGaussian(const Tensor& mean, const Tensor& log_std, Rng& rng, Tensor& x);
float StandardNormal(Rng& rng);

}  // namespace goat::nn
