// The networks of the spec (algorithms §2.1.1, §2.2.5, §2.4.2), built from agents/nn layers:
//   * ConvTrunk: Conv 3×3 C→32→64→32 (ReLU) → flatten (C, X, Y) → 3 × [Linear → ReLU → LayerNorm];
//   * RecurrentNet: trunk → GRU → LayerNorm → Linear head (the cooperator actor with 6 logits, its
//     critic with 1 value); `recurrent = false` gives the feed-forward ("mlp") variant;
//   * MlpPolicy: LayerNorm(96) → 2 × [Linear → ReLU → LayerNorm] → Linear 6 (the BC policy);
//   * LatentRecurrentActor: the VAE encoder/decoder block: trunk features and a side-input MLP
//     fused, then GRU → LayerNorm → head.
// Observations are channels-last [N, X, Y, C] (the lossless encoding's own layout).
#pragma once

#include <array>
#include <memory>
#include <string>

#include "agents/nn/layers.h"

namespace goat::agents {

struct NetConfig {
  int width = 0, height = 0;  // grid X, Y
  int channels = 26;          // 26 actor, 52/54 critic
  int hidden = 64;
  int outputs = 6;
  bool recurrent = true;
  float head_gain = 0.01f;  // 0.01 for policy logits, 1 for a value head
  std::array<int, 3> conv = {32, 64, 32};  // CNN widths (the fast preset uses 16-32-16)
};

// Multiply-adds of one sample's forward pass through a RecurrentNet of this config (convolutions,
// the three FC layers, the GRU step and the head; activations and LayerNorms not counted), as
// algorithms §5.2 counts them: FLOP = 2 × MACs.
int64_t ForwardMacs(const NetConfig& c);

class ConvTrunk : public nn::Module {
 public:
  ConvTrunk(int channels, int width, int height, int hidden,
            std::array<int, 3> conv = {32, 64, 32});
  void Init(Rng& rng);
  // obs [N, X, Y, C] → features [N, hidden]; keeps what Backward needs.
  const nn::Tensor& Forward(const nn::Tensor& obs);
  // d_features [N, hidden] → gradients of all parameters (input gradient not needed).
  void Backward(const nn::Tensor& d_features);

 private:
  nn::Conv2d3x3 conv1_, conv2_, conv3_;
  nn::ReLU r1_, r2_, r3_, r4_, r5_, r6_;
  nn::FlattenChannelsFirst flat_;
  nn::Linear fc1_, fc2_, fc3_;
  nn::LayerNorm ln1_, ln2_, ln3_;
  nn::Tensor t_[16];
  nn::Tensor d_[16];
};

class RecurrentNet : public nn::Module {
 public:
  explicit RecurrentNet(const NetConfig& c);
  const NetConfig& config() const { return c_; }
  void Init(Rng& rng);
  // One step for a batch: obs [B, X, Y, C], h [B, hidden] (updated in place; ignored when not
  // recurrent), masks [B] (0 = episode start, h is zeroed first; may be null) → out [B, outputs].
  void Step(const nn::Tensor& obs, nn::Tensor& h, const float* masks, nn::Tensor& out);
  // Sequences for training: obs [T·B, X, Y, C] (time-major), h0 [B, hidden], masks [T, B] →
  // out [T·B, outputs]. Backward takes d_out and accumulates every parameter's gradient
  // (truncated at h0).
  const nn::Tensor& ForwardSequence(const nn::Tensor& obs, int T, const nn::Tensor& h0,
                                    const float* masks);
  void BackwardSequence(const nn::Tensor& d_out);

 private:
  NetConfig c_;
  ConvTrunk trunk_;
  nn::GRU gru_;
  nn::LayerNorm gru_ln_;
  nn::Linear head_;
  nn::Tensor seq_in_, seq_out_, h_last_, ln_out_, out_, d_ln_, d_seq_, d_feat_, d_head_;
  int T_ = 0;
};

class MlpPolicy : public nn::Module {
 public:
  MlpPolicy(int inputs = 96, int hidden = 64, int outputs = 6);
  void Init(Rng& rng);
  const nn::Tensor& Forward(const nn::Tensor& x);  // [N, inputs] → [N, outputs]
  void Backward(const nn::Tensor& d_out);

 private:
  nn::LayerNorm ln0_, ln1_, ln2_;
  nn::Linear fc1_, fc2_, head_;
  nn::ReLU r1_, r2_;
  nn::Tensor t_[8], d_[8];
};

// VAE encoder (side = one-hot action, head = μ) and decoder (side = z, head = 6 logits).
class LatentRecurrentActor : public nn::Module {
 public:
  LatentRecurrentActor(int channels, int width, int height, int side_dim, int outputs,
                       int hidden = 256, std::array<int, 3> conv = {32, 64, 32});
  void Init(Rng& rng);
  // obs [T·B, X, Y, C], side [T·B, side_dim] → out [T·B, outputs] from h0 = 0 (masks may be null).
  const nn::Tensor& ForwardSequence(const nn::Tensor& obs, const nn::Tensor& side, int T,
                                    const float* masks);
  // Accumulates every parameter's gradient; with d_side, also the side input's [T·B, side_dim]
  // (the VAE's path from the decoder back to the latent).
  void BackwardSequence(const nn::Tensor& d_out, nn::Tensor* d_side = nullptr);
  // One inference step with explicit recurrent state: obs [B, X, Y, C], side [B, side_dim], h
  // [B, hidden] (zeroed first where masks[b] == 0, then advanced) → out [B, outputs]. Reuses the
  // forward caches, so it must not fall between ForwardSequence and BackwardSequence.
  void Step(const nn::Tensor& obs, const nn::Tensor& side, nn::Tensor& h, const float* masks,
            nn::Tensor& out);
  int hidden() const { return hidden_; }

 private:
  // Trunk features and the side-input MLP fused: [N, hidden] (t_[8]).
  const nn::Tensor& Fused(const nn::Tensor& obs, const nn::Tensor& side);
  int hidden_;
  ConvTrunk trunk_;
  nn::Linear side1_, side2_, fuse_, head_;
  nn::ReLU sr1_, sr2_, fr_;
  nn::LayerNorm side_ln_, fuse_ln_, gru_ln_;
  nn::GRU gru_;
  int T_ = 0;
  // Forward temporaries: 0-3 side MLP, 4 η, 5 [φ; η], 6-7 fuse, 8 g, 9 g as [T, B, H], 10 GRU out,
  // 11 GRU out flat, 12 LayerNorm, 13 head; h0, h_last.
  nn::Tensor t_[14], h0_, hl_;
  nn::Tensor d_[14];
};

}  // namespace goat::agents
