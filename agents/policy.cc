#include "agents/policy.h"

#include <cmath>

#include "game/check.h"

namespace goat::agents {

using nn::Tensor;

namespace {
const float kSqrt2 = std::sqrt(2.f);

// Copies src into dst with a new shape of the same size (keeps layer caches pointing at
// distinct tensors).
void Reshaped(const Tensor& src, std::vector<int> shape, Tensor& dst) {
  dst.Resize(std::move(shape));
  GOAT_CHECK(dst.size() == src.size(), "reshape changes the size");
  std::copy(src.data(), src.data() + src.size(), dst.data());
}
}  // namespace

ConvTrunk::ConvTrunk(int channels, int width, int height, int hidden, std::array<int, 3> conv)
    : conv1_(channels, conv[0]),
      conv2_(conv[0], conv[1]),
      conv3_(conv[1], conv[2]),
      fc1_(conv[2] * width * height, hidden),
      fc2_(hidden, hidden),
      fc3_(hidden, hidden),
      ln1_(hidden),
      ln2_(hidden),
      ln3_(hidden) {
  AddModule("conv1", conv1_);
  AddModule("conv2", conv2_);
  AddModule("conv3", conv3_);
  AddModule("fc1", fc1_);
  AddModule("ln1", ln1_);
  AddModule("fc2", fc2_);
  AddModule("ln2", ln2_);
  AddModule("fc3", fc3_);
  AddModule("ln3", ln3_);
}

void ConvTrunk::Init(Rng& rng) {
  conv1_.InitOrthogonal(kSqrt2, rng);
  conv2_.InitOrthogonal(kSqrt2, rng);
  conv3_.InitOrthogonal(kSqrt2, rng);
  fc1_.InitOrthogonal(kSqrt2, rng);
  fc2_.InitOrthogonal(kSqrt2, rng);
  fc3_.InitOrthogonal(kSqrt2, rng);
}

const Tensor& ConvTrunk::Forward(const Tensor& obs) {
  conv1_.Forward(obs, t_[0]);
  r1_.Forward(t_[0], t_[1]);
  conv2_.Forward(t_[1], t_[2]);
  r2_.Forward(t_[2], t_[3]);
  conv3_.Forward(t_[3], t_[4]);
  r3_.Forward(t_[4], t_[5]);
  flat_.Forward(t_[5], t_[6]);
  fc1_.Forward(t_[6], t_[7]);
  r4_.Forward(t_[7], t_[8]);
  ln1_.Forward(t_[8], t_[9]);
  fc2_.Forward(t_[9], t_[10]);
  r5_.Forward(t_[10], t_[11]);
  ln2_.Forward(t_[11], t_[12]);
  fc3_.Forward(t_[12], t_[13]);
  r6_.Forward(t_[13], t_[14]);
  ln3_.Forward(t_[14], t_[15]);
  return t_[15];
}

void ConvTrunk::Backward(const Tensor& d) {
  ln3_.Backward(d, d_[14]);
  r6_.Backward(d_[14], d_[13]);
  fc3_.Backward(d_[13], &d_[12]);
  ln2_.Backward(d_[12], d_[11]);
  r5_.Backward(d_[11], d_[10]);
  fc2_.Backward(d_[10], &d_[9]);
  ln1_.Backward(d_[9], d_[8]);
  r4_.Backward(d_[8], d_[7]);
  fc1_.Backward(d_[7], &d_[6]);
  flat_.Backward(d_[6], d_[5]);
  r3_.Backward(d_[5], d_[4]);
  conv3_.Backward(d_[4], &d_[3]);
  r2_.Backward(d_[3], d_[2]);
  conv2_.Backward(d_[2], &d_[1]);
  r1_.Backward(d_[1], d_[0]);
  conv1_.Backward(d_[0], nullptr);
}

// ---------------------------------------------------------------------------------------------

RecurrentNet::RecurrentNet(const NetConfig& c)
    : c_(c),
      trunk_(c.channels, c.width, c.height, c.hidden, c.conv),
      gru_(c.hidden, c.hidden),
      gru_ln_(c.hidden),
      head_(c.hidden, c.outputs) {
  if (c.width < 1 || c.height < 1 || c.channels < 1 || c.hidden < 1 || c.outputs < 1)
    throw InputError(
        "network config: width, height, channels, hidden and outputs must be positive");
  AddModule("trunk", trunk_);
  if (c.recurrent) {
    AddModule("gru", gru_);
    AddModule("gru_ln", gru_ln_);
  }
  AddModule("head", head_);
}

void RecurrentNet::Init(Rng& rng) {
  trunk_.Init(rng);
  if (c_.recurrent) gru_.InitOrthogonal(rng);
  head_.InitOrthogonal(c_.head_gain, rng);
}

void RecurrentNet::Step(const Tensor& obs, Tensor& h, const float* masks, Tensor& out) {
  const int B = obs.dim(0);
  const Tensor& f = trunk_.Forward(obs);
  if (!c_.recurrent) {
    head_.Forward(f, out);
    return;
  }
  GOAT_CHECK(h.size() == static_cast<int64_t>(B) * c_.hidden,
             "RecurrentNet::Step: hidden state shape");
  if (masks)
    for (int b = 0; b < B; ++b)
      if (masks[b] == 0.f)
        std::fill(h.data() + static_cast<int64_t>(b) * c_.hidden, h.data() + (b + 1) * c_.hidden,
                  0.f);
  gru_.Step(f, h, h_last_);
  std::copy(h_last_.data(), h_last_.data() + h_last_.size(), h.data());
  gru_ln_.Forward(h_last_, ln_out_);
  head_.Forward(ln_out_, out);
}

const Tensor& RecurrentNet::ForwardSequence(const Tensor& obs, int T, const Tensor& h0,
                                            const float* masks) {
  const int N = obs.dim(0);
  GOAT_CHECK(T > 0 && N % T == 0, "ForwardSequence: batch must be T x B");
  const int B = N / T;
  T_ = T;
  const Tensor& f = trunk_.Forward(obs);
  if (!c_.recurrent) {
    head_.Forward(f, out_);
    return out_;
  }
  Reshaped(f, {T, B, c_.hidden}, seq_in_);
  gru_.ForwardSequence(seq_in_, h0, masks, seq_out_, h_last_);
  Reshaped(seq_out_, {N, c_.hidden}, d_feat_);  // reused as the flat GRU output
  gru_ln_.Forward(d_feat_, ln_out_);
  head_.Forward(ln_out_, out_);
  return out_;
}

void RecurrentNet::BackwardSequence(const Tensor& d_out) {
  if (!c_.recurrent) {
    head_.Backward(d_out, &d_head_);
    trunk_.Backward(d_head_);
    return;
  }
  head_.Backward(d_out, &d_head_);
  gru_ln_.Backward(d_head_, d_ln_);
  const int N = d_ln_.dim(0), B = N / T_;
  Reshaped(d_ln_, {T_, B, c_.hidden}, d_seq_);
  gru_.BackwardSequence(d_seq_, nullptr, &d_ln_, nullptr);
  Reshaped(d_ln_, {N, c_.hidden}, d_seq_);
  trunk_.Backward(d_seq_);
}

// ---------------------------------------------------------------------------------------------

MlpPolicy::MlpPolicy(int inputs, int hidden, int outputs)
    : ln0_(inputs),
      ln1_(hidden),
      ln2_(hidden),
      fc1_(inputs, hidden),
      fc2_(hidden, hidden),
      head_(hidden, outputs) {
  AddModule("ln0", ln0_);
  AddModule("fc1", fc1_);
  AddModule("ln1", ln1_);
  AddModule("fc2", fc2_);
  AddModule("ln2", ln2_);
  AddModule("head", head_);
}

void MlpPolicy::Init(Rng& rng) {
  fc1_.InitOrthogonal(kSqrt2, rng);
  fc2_.InitOrthogonal(kSqrt2, rng);
  head_.InitOrthogonal(0.01f, rng);
}

const Tensor& MlpPolicy::Forward(const Tensor& x) {
  ln0_.Forward(x, t_[0]);
  fc1_.Forward(t_[0], t_[1]);
  r1_.Forward(t_[1], t_[2]);
  ln1_.Forward(t_[2], t_[3]);
  fc2_.Forward(t_[3], t_[4]);
  r2_.Forward(t_[4], t_[5]);
  ln2_.Forward(t_[5], t_[6]);
  head_.Forward(t_[6], t_[7]);
  return t_[7];
}

void MlpPolicy::Backward(const Tensor& d) {
  head_.Backward(d, &d_[6]);
  ln2_.Backward(d_[6], d_[5]);
  r2_.Backward(d_[5], d_[4]);
  fc2_.Backward(d_[4], &d_[3]);
  ln1_.Backward(d_[3], d_[2]);
  r1_.Backward(d_[2], d_[1]);
  fc1_.Backward(d_[1], &d_[0]);
  ln0_.Backward(d_[0], d_[7]);
}

// ---------------------------------------------------------------------------------------------

int64_t ForwardMacs(const NetConfig& c) {
  const int64_t cells = static_cast<int64_t>(c.width) * c.height, h = c.hidden;
  int64_t macs = cells * 9 * (static_cast<int64_t>(c.channels) * c.conv[0] + static_cast<int64_t>(c.conv[0]) * c.conv[1] +
                              static_cast<int64_t>(c.conv[1]) * c.conv[2]);
  macs += cells * c.conv[2] * h + 2 * h * h;  // fc1, fc2, fc3
  if (c.recurrent) macs += 3 * (h * h + h * h);  // GRU: input and hidden products of three gates
  macs += h * c.outputs;
  return macs;
}

LatentRecurrentActor::LatentRecurrentActor(int channels, int width, int height, int side_dim,
                                           int outputs, int hidden, std::array<int, 3> conv)
    : hidden_(hidden),
      trunk_(channels, width, height, hidden, conv),
      side1_(side_dim, hidden),
      side2_(hidden, hidden),
      fuse_(2 * hidden, hidden),
      head_(hidden, outputs),
      side_ln_(hidden),
      fuse_ln_(hidden),
      gru_ln_(hidden),
      gru_(hidden, hidden) {
  AddModule("trunk", trunk_);
  AddModule("side1", side1_);
  AddModule("side2", side2_);
  AddModule("side_ln", side_ln_);
  AddModule("fuse", fuse_);
  AddModule("fuse_ln", fuse_ln_);
  AddModule("gru", gru_);
  AddModule("gru_ln", gru_ln_);
  AddModule("head", head_);
}

void LatentRecurrentActor::Init(Rng& rng) {
  trunk_.Init(rng);
  side1_.InitDefault(rng);
  side2_.InitDefault(rng);
  fuse_.InitDefault(rng);
  gru_.InitOrthogonal(rng);
  head_.InitOrthogonal(0.01f, rng);
}

const Tensor& LatentRecurrentActor::Fused(const Tensor& obs, const Tensor& side) {
  const int N = obs.dim(0), H = hidden_;
  const Tensor& phi = trunk_.Forward(obs);
  side1_.Forward(side, t_[0]);
  sr1_.Forward(t_[0], t_[1]);
  side2_.Forward(t_[1], t_[2]);
  sr2_.Forward(t_[2], t_[3]);
  side_ln_.Forward(t_[3], t_[4]);
  Tensor& cat = t_[5];
  cat.Resize({N, 2 * H});
  for (int n = 0; n < N; ++n) {
    std::copy(phi.data() + static_cast<int64_t>(n) * H, phi.data() + static_cast<int64_t>(n + 1) * H,
              cat.data() + static_cast<int64_t>(n) * 2 * H);
    std::copy(t_[4].data() + static_cast<int64_t>(n) * H, t_[4].data() + static_cast<int64_t>(n + 1) * H,
              cat.data() + static_cast<int64_t>(n) * 2 * H + H);
  }
  fuse_.Forward(cat, t_[6]);
  fr_.Forward(t_[6], t_[7]);
  fuse_ln_.Forward(t_[7], t_[8]);
  return t_[8];
}

const Tensor& LatentRecurrentActor::ForwardSequence(const Tensor& obs, const Tensor& side, int T,
                                                    const float* masks) {
  const int N = obs.dim(0), H = hidden_;
  GOAT_CHECK(T > 0 && N % T == 0 && side.dim(0) == N, "LatentRecurrentActor: batch must be T x B");
  const int B = N / T;
  T_ = T;
  Fused(obs, side);
  Reshaped(t_[8], {T, B, H}, t_[9]);
  h0_.Resize({B, H});
  h0_.SetZero();
  gru_.ForwardSequence(t_[9], h0_, masks, t_[10], hl_);
  Reshaped(t_[10], {N, H}, t_[11]);
  gru_ln_.Forward(t_[11], t_[12]);
  head_.Forward(t_[12], t_[13]);
  return t_[13];
}

void LatentRecurrentActor::Step(const Tensor& obs, const Tensor& side, Tensor& h, const float* masks,
                                Tensor& out) {
  const int B = obs.dim(0), H = hidden_;
  GOAT_CHECK(side.dim(0) == B && h.size() == static_cast<int64_t>(B) * H,
             "LatentRecurrentActor::Step: batch shapes");
  const Tensor& fused = Fused(obs, side);
  if (masks)
    for (int b = 0; b < B; ++b)
      if (masks[b] == 0.f) std::fill(h.data() + static_cast<int64_t>(b) * H, h.data() + static_cast<int64_t>(b + 1) * H, 0.f);
  gru_.Step(fused, h, hl_);
  std::copy(hl_.data(), hl_.data() + hl_.size(), h.data());
  gru_ln_.Forward(hl_, t_[12]);
  head_.Forward(t_[12], out);
}

void LatentRecurrentActor::BackwardSequence(const Tensor& d_out, Tensor* d_side) {
  const int H = hidden_, N = d_out.dim(0), B = N / T_;
  head_.Backward(d_out, &d_[12]);
  gru_ln_.Backward(d_[12], d_[11]);
  Reshaped(d_[11], {T_, B, H}, d_[10]);
  gru_.BackwardSequence(d_[10], nullptr, &d_[9], nullptr);
  Reshaped(d_[9], {N, H}, d_[8]);
  fuse_ln_.Backward(d_[8], d_[7]);
  fr_.Backward(d_[7], d_[6]);
  fuse_.Backward(d_[6], &d_[5]);
  // Split d[φ; η].
  d_[4].Resize({N, H});
  d_[13].Resize({N, H});
  for (int n = 0; n < N; ++n) {
    const float* row = d_[5].data() + static_cast<int64_t>(n) * 2 * H;
    std::copy(row, row + H, d_[13].data() + static_cast<int64_t>(n) * H);
    std::copy(row + H, row + 2 * H, d_[4].data() + static_cast<int64_t>(n) * H);
  }
  side_ln_.Backward(d_[4], d_[3]);
  sr2_.Backward(d_[3], d_[2]);
  side2_.Backward(d_[2], &d_[1]);
  sr1_.Backward(d_[1], d_[0]);
  side1_.Backward(d_[0], d_side);
  trunk_.Backward(d_[13]);
}

}  // namespace goat::agents
