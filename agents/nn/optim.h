// Adam (PyTorch's algorithm, L2 weight decay added to the gradient) and global-norm clipping.
#pragma once

#include <vector>

#include "agents/nn/module.h"

namespace goat::nn {

struct AdamOptions {
  float lr = 1e-3f;
  float beta1 = 0.9f;
  float beta2 = 0.999f;
  float eps = 1e-8f;
  float weight_decay = 0.f;
};

class Adam {
 public:
  Adam(NamedParameters params, AdamOptions options);
  void Step();
  void set_lr(float lr) { o_.lr = lr; }
  int64_t steps() const { return t_; }
  const AdamOptions& options() const { return o_; }
  // Moments by parameter name ("<name>.exp_avg", "<name>.exp_avg_sq") plus "step", for resuming.
  std::map<std::string, Tensor> StateDict() const;
  void LoadStateDict(const std::map<std::string, Tensor>& state);

 private:
  NamedParameters params_;
  AdamOptions o_;
  std::vector<Tensor> m_, v_;
  int64_t t_ = 0;
};

// Scales all gradients so their global L2 norm is at most max_norm (PyTorch's clip_grad_norm_,
// coefficient max_norm / (norm + 1e-6)). Returns the norm before clipping.
float ClipGradNorm(const NamedParameters& params, float max_norm);
float GradNorm(const NamedParameters& params);

}  // namespace goat::nn
