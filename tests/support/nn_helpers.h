// Helpers shared by the network tests.
#pragma once

#include "agents/nn/heads.h"
#include "agents/nn/tensor.h"

namespace goat::testing {

// Fills t with scale · N(0, 1) draws.
inline void Randomize(nn::Tensor& t, Rng& rng, float scale = 1.f) {
  for (int64_t i = 0; i < t.size(); ++i) t[i] = scale * nn::StandardNormal(rng);
}

// Σ y ⊙ r in double: a scalar loss whose gradient with respect to y is r.
inline double Dot(const nn::Tensor& y, const nn::Tensor& r) {
  double s = 0;
  for (int64_t i = 0; i < y.size(); ++i) s += static_cast<double>(y[i]) * r[i];
  return s;
}

}  // namespace goat::testing
