// Layers with forward and backward passes. Conventions:
//   * activations are row-major tensors with the batch first; images are channels-last
//     [N, X, Y, C] (the lossless encoding's own [x][y][c] order);
//   * parameters use PyTorch's names and layouts (Linear weight [out, in], Conv2d weight
//     [out, in, kx, ky], GRU weight_ih [3H, in] with gates r, z, n), so checkpoints are
//     interchangeable with torch;
//   * Forward remembers its input (by pointer: it must stay alive and unchanged until Backward)
//     and Backward accumulates parameter gradients and writes the input gradient.
#pragma once

#include "agents/nn/module.h"
#include "game/rng.h"

namespace goat::nn {

// Initialisations named by the spec.
void InitOrthogonal(Tensor& w, float gain, Rng& rng);  // rows × (product of the other dims)
void InitUniform(Tensor& t, float bound, Rng& rng);    // U(−bound, bound)

class Linear : public Module {
 public:
  Linear(int in, int out, bool bias = true);
  // x [N, in] → y [N, out]
  void Forward(const Tensor& x, Tensor& y);
  // dx may be null (first layer).
  void Backward(const Tensor& dy, Tensor* dx);
  // Orthogonal weight with `gain`, zero bias.
  void InitOrthogonal(float gain, Rng& rng);
  // PyTorch's default: U(±1/√in) for weight and bias.
  void InitDefault(Rng& rng);
  int in() const { return in_; }
  int out() const { return out_; }
  Parameter& weight() { return *w_; }
  Parameter* bias() { return b_; }

 private:
  int in_, out_;
  Parameter* w_;
  Parameter* b_ = nullptr;
  const Tensor* x_ = nullptr;
};

// 3×3 convolution, stride 1, zero padding 1 (the cooperator CNN), channels-last.
class Conv2d3x3 : public Module {
 public:
  Conv2d3x3(int in, int out);
  // x [N, X, Y, in] → y [N, X, Y, out]
  void Forward(const Tensor& x, Tensor& y);
  void Backward(const Tensor& dy, Tensor* dx);
  void InitOrthogonal(float gain, Rng& rng);
  int in() const { return in_; }
  int out() const { return out_; }

 private:
  // im2col of samples [n0, n1): [(n1 − n0)·X·Y, 9·in], tap-major columns (kx·3+ky, channel) so
  // each tap is one contiguous copy.
  void Im2Col(const Tensor& x, int n0, int n1, Matrix& col) const;
  static int SamplesPerBlock(const Tensor& x);
  int in_, out_;
  Parameter* w_;
  Parameter* b_;
  // The weight permuted to tap-major order ([out, 9·in] and its transpose), rebuilt when the
  // weight's version moves; one block's im2col and its gradient (reused buffers).
  Matrix w_tap_, w_kt_, dw_tap_;
  uint64_t tap_version_ = ~uint64_t{0};
  const float* tap_source_ = nullptr;
  std::vector<float> tap_check_;  // debug builds: the weight the cache was built from
  Matrix col_, dcol_;
  const Tensor* x_ = nullptr;
};

class ReLU {
 public:
  void Forward(const Tensor& x, Tensor& y);
  void Backward(const Tensor& dy, Tensor& dx);  // uses the remembered output

 private:
  const Tensor* y_ = nullptr;
};

class Tanh {
 public:
  void Forward(const Tensor& x, Tensor& y);
  void Backward(const Tensor& dy, Tensor& dx);

 private:
  const Tensor* y_ = nullptr;
};

// Normalises over the last dimension; weight (γ) and bias (β) of that size; ε = 1e-5.
class LayerNorm : public Module {
 public:
  explicit LayerNorm(int features, float eps = 1e-5f);
  void Forward(const Tensor& x, Tensor& y);
  void Backward(const Tensor& dy, Tensor& dx);

 private:
  int n_;
  float eps_;
  Parameter* g_;
  Parameter* b_;
  Tensor xhat_;
  std::vector<float> rstd_;
};

// [N, X, Y, C] → [N, C·X·Y] in PyTorch's flatten order of a (C, X, Y) tensor.
class FlattenChannelsFirst {
 public:
  void Forward(const Tensor& x, Tensor& y);
  void Backward(const Tensor& dy, Tensor& dx);

 private:
  std::vector<int> shape_;
};

// Single-layer GRU in PyTorch's formulation:
//   r = σ(W_r x + b_r + U_r h + c_r), z = σ(W_z x + b_z + U_z h + c_z),
//   n = tanh(W_n x + b_n + r ⊙ (U_n h + c_n)), h' = (1 − z) ⊙ n + z ⊙ h.
class GRU : public Module {
 public:
  GRU(int in, int hidden);
  int hidden() const { return h_; }
  int in() const { return in_; }
  // One step for a batch, no gradient bookkeeping: x [B, in], h [B, H] → h_out [B, H].
  void Step(const Tensor& x, const Tensor& h, Tensor& h_out);
  // A sequence x [T, B, in] from h0 [B, H]; masks [T, B] (0 = an episode starts at step t: the
  // hidden state is zeroed before that step; nullptr = all ones). Writes y [T, B, H] (the hidden
  // state after each step) and h_last [B, H]. Keeps what Backward needs.
  void ForwardSequence(const Tensor& x, const Tensor& h0, const float* masks, Tensor& y,
                       Tensor& h_last);
  // dy [T, B, H] (may be empty) and dh_last [B, H] (may be null) → dx [T, B, in] (may be null),
  // dh0 [B, H] (may be null). Truncated BPTT: gradients stop at h0.
  void BackwardSequence(const Tensor& dy, const Tensor* dh_last, Tensor* dx, Tensor* dh0);
  // Orthogonal (gain 1) on each whole stacked [3·hidden, cols] weight (as torch.nn.init.orthogonal_
  // on weight_ih_l0 / weight_hh_l0), zero biases.
  void InitOrthogonal(Rng& rng);

 private:
  int in_, h_;
  Parameter *w_ih_, *w_hh_, *b_ih_, *b_hh_;
  // Cache of the last ForwardSequence.
  int T_ = 0, B_ = 0;
  const Tensor* x_ = nullptr;
  const float* masks_ = nullptr;
  std::vector<float> mask_copy_;
  Tensor hprev_;  // [T, B, H] masked previous hidden state per step
  Tensor gates_;  // [T, B, 3H]: r, z, n
  Tensor ghn_;    // [T, B, H]: U_n h + c_n
  Matrix step_gi_, step_gh_;
};

}  // namespace goat::nn
