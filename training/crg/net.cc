#include "training/crg/net.h"

#include <algorithm>

#include "game/check.h"

namespace goat::training {

// ---- CrgNet ------------------------------------------------------------------------------------

CrgNet::CrgNet(int in, int side, int hidden, int out, bool recurrent, float head_gain)
    : in_(in), side_(side), hid_(hidden), out_(out), rec_(recurrent), head_gain_(head_gain), a1_(in, hidden),
      a2_(hidden, hidden), s1_(std::max(side, 1), hidden), s2_(hidden, hidden), fuse_(2 * hidden, hidden),
      head_(hidden, out), gru_(hidden, hidden) {
  AddModule("fc1", a1_);
  AddModule("fc2", a2_);
  if (side_ > 0) {
    AddModule("side1", s1_);
    AddModule("side2", s2_);
    AddModule("fuse", fuse_);
  }
  if (rec_) AddModule("gru", gru_);
  AddModule("head", head_);
}

void CrgNet::Init(Rng& rng) {
  const float root2 = std::sqrt(2.f);
  a1_.InitOrthogonal(root2, rng);
  a2_.InitOrthogonal(root2, rng);
  if (side_ > 0) {
    s1_.InitDefault(rng);
    s2_.InitDefault(rng);
    fuse_.InitDefault(rng);
  }
  if (rec_) gru_.InitOrthogonal(rng);
  head_.InitOrthogonal(head_gain_, rng);
}

const nn::Tensor& CrgNet::Trunk(const nn::Tensor& x, const nn::Tensor* side) {
  GOAT_CHECK(x.dim(-1) == in_, "CrgNet: input width");
  a1_.Forward(x, t_[0]);
  ra1_.Forward(t_[0], t_[1]);
  a2_.Forward(t_[1], t_[2]);
  ra2_.Forward(t_[2], t_[3]);
  if (side_ == 0) return t_[3];
  GOAT_CHECK(side && side->dim(-1) == side_ && side->size() / side_ == x.size() / in_, "CrgNet: side input");
  s1_.Forward(*side, t_[4]);
  rs1_.Forward(t_[4], t_[5]);
  s2_.Forward(t_[5], t_[6]);
  rs2_.Forward(t_[6], t_[7]);
  const int64_t n = x.size() / in_;
  t_[8].Resize({static_cast<int>(n), 2 * hid_});
  for (int64_t r = 0; r < n; ++r) {
    std::copy_n(t_[3].data() + r * hid_, hid_, t_[8].data() + r * 2 * hid_);
    std::copy_n(t_[7].data() + r * hid_, hid_, t_[8].data() + r * 2 * hid_ + hid_);
  }
  fuse_.Forward(t_[8], t_[9]);
  rf_.Forward(t_[9], t_[10]);
  return t_[10];
}

const nn::Tensor& CrgNet::Forward(const nn::Tensor& x, const nn::Tensor* side, int T) {
  const nn::Tensor& g = Trunk(x, side);
  const int n = static_cast<int>(x.size() / in_);
  GOAT_CHECK(T > 0 && n % T == 0, "CrgNet: rows must be T·B");
  T_ = T;
  if (!rec_) {
    head_.Forward(g, t_[14]);
    return t_[14];
  }
  const int B = n / T;
  t_[11] = g;
  t_[11].Resize({T, B, hid_});
  h0_.Resize({B, hid_});
  h0_.SetZero();
  gru_.ForwardSequence(t_[11], h0_, nullptr, t_[12], hl_);
  t_[13] = t_[12];
  t_[13].Resize({n, hid_});
  head_.Forward(t_[13], t_[14]);
  return t_[14];
}

void CrgNet::Backward(const nn::Tensor& dy, nn::Tensor* d_side) {
  head_.Backward(dy, &d_[13]);
  const nn::Tensor* dg = &d_[13];
  if (rec_) {
    const int n = d_[13].dim(0), B = n / T_;
    d_[12] = d_[13];
    d_[12].Resize({T_, B, hid_});
    gru_.BackwardSequence(d_[12], nullptr, &d_[11], nullptr);
    d_[11].Resize({n, hid_});
    dg = &d_[11];
  }
  const nn::Tensor* dphi = dg;
  if (side_ > 0) {
    rf_.Backward(*dg, d_[9]);
    fuse_.Backward(d_[9], &d_[8]);
    const int n = d_[8].dim(0);
    d_[3].Resize({n, hid_});
    d_[7].Resize({n, hid_});
    for (int r = 0; r < n; ++r) {
      std::copy_n(d_[8].data() + static_cast<int64_t>(r) * 2 * hid_, hid_, d_[3].data() + static_cast<int64_t>(r) * hid_);
      std::copy_n(d_[8].data() + static_cast<int64_t>(r) * 2 * hid_ + hid_, hid_, d_[7].data() + static_cast<int64_t>(r) * hid_);
    }
    rs2_.Backward(d_[7], d_[6]);
    s2_.Backward(d_[6], &d_[5]);
    rs1_.Backward(d_[5], d_[4]);
    s1_.Backward(d_[4], d_side);
    dphi = &d_[3];
  }
  ra2_.Backward(*dphi, d_[2]);
  a2_.Backward(d_[2], &d_[1]);
  ra1_.Backward(d_[1], d_[0]);
  a1_.Backward(d_[0], nullptr);
}

void CrgNet::Step(const nn::Tensor& x, const nn::Tensor* side, nn::Tensor* h, nn::Tensor& out) {
  const nn::Tensor& g = Trunk(x, side);
  if (!rec_) {
    head_.Forward(g, out);
    return;
  }
  GOAT_CHECK(h && h->size() == g.size(), "CrgNet::Step: hidden state");
  gru_.Step(g, *h, t_[15]);
  *h = t_[15];
  head_.Forward(*h, out);
}

void CrgObserve(const crg::State& s, int player, float* out) {
  const std::array<int, 4> o = crg::Observe(s, player);
  for (int i = 0; i < 4; ++i) out[i] = o[i] / 4.f;
}

}  // namespace goat::training
