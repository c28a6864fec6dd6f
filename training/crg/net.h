// The Cooperative Reaching Game's network and observation (algorithms §3.2.3).
#pragma once

#include "agents/nn/layers.h"
#include "game/crg.h"
#include "game/rng.h"

namespace goat::training {

// A network of the CRG: input MLP (in → h → h, ReLU), optionally a side-input MLP (side → h → h,
// ReLU) fused with it (Linear 2h → h, ReLU), optionally a GRU(h) over time, then a linear head.
// Rows are time-major (t·B + b) for sequences of T steps from a zero hidden state.
class CrgNet : public nn::Module {
 public:
  CrgNet(int in, int side, int hidden, int out, bool recurrent, float head_gain);
  void Init(Rng& rng);
  const nn::Tensor& Forward(const nn::Tensor& x, const nn::Tensor* side, int T);
  // Accumulates parameter gradients for the last Forward; with d_side, also the side input's.
  void Backward(const nn::Tensor& dy, nn::Tensor* d_side = nullptr);
  // One step with explicit hidden states h [B, hidden] (recurrent nets; ignored otherwise).
  void Step(const nn::Tensor& x, const nn::Tensor* side, nn::Tensor* h, nn::Tensor& out);
  bool recurrent() const { return rec_; }
  int hidden() const { return hid_; }

 private:
  const nn::Tensor& Trunk(const nn::Tensor& x, const nn::Tensor* side);
  int in_, side_, hid_, out_;
  bool rec_;
  float head_gain_;
  nn::Linear a1_, a2_, s1_, s2_, fuse_, head_;
  nn::ReLU ra1_, ra2_, rs1_, rs2_, rf_;
  nn::GRU gru_;
  int T_ = 1;
  nn::Tensor t_[16], d_[16], h0_, hl_;
};

// The observation of a player, [x_i, y_i, x_j, y_j] / 4.
void CrgObserve(const crg::State& s, int player, float* out);

}  // namespace goat::training
