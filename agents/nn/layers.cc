#include "agents/nn/layers.h"

#include <Eigen/QR>
#include <algorithm>
#include <cmath>

#include "agents/nn/gemm.h"
#include "agents/nn/heads.h"
#include "game/check.h"

namespace goat::nn {

namespace {

inline float Sigmoid(float v) { return 1.f / (1.f + std::exp(-v)); }

}  // namespace

void InitOrthogonal(Tensor& w, float gain, Rng& rng) {
  const int rows = w.dim(0);
  const int64_t cols = w.size() / rows;
  const bool transpose = rows < cols;
  const int64_t r = transpose ? cols : rows, c = transpose ? rows : cols;
  Eigen::MatrixXd a(r, c);
  for (int64_t i = 0; i < r; ++i)
    for (int64_t j = 0; j < c; ++j) a(i, j) = StandardNormal(rng);
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(a);
  Eigen::MatrixXd q = qr.householderQ() * Eigen::MatrixXd::Identity(r, c);
  Eigen::MatrixXd rr = qr.matrixQR().topLeftCorner(c, c).triangularView<Eigen::Upper>();
  for (int64_t j = 0; j < c; ++j)
    if (rr(j, j) < 0) q.col(j) *= -1;  // the sign convention of torch.nn.init.orthogonal_
  MatrixMap m = w.Mat(rows);
  for (int i = 0; i < rows; ++i)
    for (int64_t j = 0; j < cols; ++j)
      m(i, j) = static_cast<float>(gain * (transpose ? q(j, i) : q(i, j)));
}

void InitUniform(Tensor& t, float bound, Rng& rng) {
  for (int64_t i = 0; i < t.size(); ++i) t[i] = static_cast<float>((2 * rng.Uniform() - 1) * bound);
}

// ---------------------------------------------------------------------------------------------

Linear::Linear(int in, int out, bool bias) : in_(in), out_(out) {
  w_ = &AddParameter("weight", {out, in});
  if (bias) b_ = &AddParameter("bias", {out});
}

void Linear::Forward(const Tensor& x, Tensor& y) {
  GOAT_CHECK(x.dim(-1) == in_,
             "Linear: input width " + std::to_string(x.dim(-1)) + " != " + std::to_string(in_));
  const int64_t n = x.size() / in_;
  std::vector<int> shape = x.shape();
  shape.back() = out_;
  y.Resize(shape);
  Gemm(false, true, static_cast<int>(n), out_, in_, x.data(), w_->value.data(), y.data(), false);
  if (b_) y.Mat(n).rowwise() += Eigen::Map<const Eigen::RowVectorXf>(b_->value.data(), out_);
  x_ = &x;
}

void Linear::Backward(const Tensor& dy, Tensor* dx) {
  GOAT_CHECK(x_, "Linear::Backward without Forward");
  const int64_t n = x_->size() / in_;
  ConstMatrixMap dY = dy.Mat(n);
  Gemm(true, false, out_, in_, static_cast<int>(n), dy.data(), x_->data(), w_->grad.data(), true);
  if (b_) Eigen::Map<Eigen::RowVectorXf>(b_->grad.data(), out_) += dY.colwise().sum();
  if (dx) {
    dx->Resize(x_->shape());
    Gemm(false, false, static_cast<int>(n), in_, out_, dy.data(), w_->value.data(), dx->data(),
         false);
  }
}

void Linear::InitOrthogonal(float gain, Rng& rng) {
  nn::InitOrthogonal(w_->value, gain, rng);
  if (b_) b_->value.SetZero();
}

void Linear::InitDefault(Rng& rng) {
  float bound = 1.f / std::sqrt(static_cast<float>(in_));
  InitUniform(w_->value, bound, rng);
  if (b_) InitUniform(b_->value, bound, rng);
}

// ---------------------------------------------------------------------------------------------

Conv2d3x3::Conv2d3x3(int in, int out) : in_(in), out_(out) {
  w_ = &AddParameter("weight", {out, in, 3, 3});
  b_ = &AddParameter("bias", {out});
}

void Conv2d3x3::InitOrthogonal(float gain, Rng& rng) {
  nn::InitOrthogonal(w_->value, gain, rng);
  b_->value.SetZero();
  w_->Touch();
  b_->Touch();
}

namespace {

// The im2col matrix is built and consumed a block of whole samples at a time (about this many grid
// cells), so it stays in L2 instead of streaming a 9×-the-activations matrix through memory; the
// backward pass rebuilds each block from the input rather than keeping the forward's copy.
constexpr int kBlockCells = 256;

}  // namespace

int Conv2d3x3::SamplesPerBlock(const Tensor& x) {
  return std::max(1, kBlockCells / (x.dim(1) * x.dim(2)));
}

void Conv2d3x3::Im2Col(const Tensor& x, int n0, int n1, Matrix& col) const {
  // Row by row with contiguous writes: for each output cell copy its nine taps (zeros outside the
  // grid) tap by tap. This is the hot spot of a batch-1 action.
  const int X = x.dim(1), Y = x.dim(2), C = in_;
  col.resize(static_cast<int64_t>(n1 - n0) * X * Y, 9 * C);
  const float* src = x.data();
  float* row = col.data();
  // The three ky taps of one kx are neighbouring cells of one grid row, so the in-grid ones are
  // one contiguous run of the input (channels-last) and of the column row: one copy each.
  for (int n = n0; n < n1; ++n)
    for (int i = 0; i < X; ++i)
      for (int j = 0; j < Y; ++j) {
        const int lo = j == 0 ? 1 : 0, hi = j == Y - 1 ? 2 : 3;  // in-grid ky in [lo, hi)
        for (int kx = 0; kx < 3; ++kx, row += 3 * C) {
          const int si = i + kx - 1;
          if (si < 0 || si >= X) {
            std::fill_n(row, 3 * C, 0.f);
            continue;
          }
          if (lo > 0) std::fill_n(row, C, 0.f);
          std::copy_n(src + ((static_cast<int64_t>(n) * X + si) * Y + (j - 1 + lo)) * C, (hi - lo) * C, row + lo * C);
          if (hi < 3) std::fill_n(row + 2 * C, C, 0.f);
        }
      }
}

void Conv2d3x3::Forward(const Tensor& x, Tensor& y) {
  GOAT_CHECK(x.rank() == 4 && x.dim(3) == in_,
             "Conv2d3x3: input must be [N, X, Y, " + std::to_string(in_) + "]");
  // The stored weight is [out, in·9] in PyTorch's (channel, kx, ky) order; the GEMMs want taps
  // first. Both layouts are kept: [out, taps·in] for the input gradient, [taps·in, out] here.
  const int C = in_;
  const float* w = w_->value.data();
  if (tap_version_ != w_->version || tap_source_ != w) {
    // Rebuilt only when the weight moved (every optimiser step; once for inference).
    w_tap_.resize(out_, 9 * C);
    w_kt_.resize(9 * C, out_);
    for (int o = 0; o < out_; ++o)
      for (int c = 0; c < C; ++c)
        for (int k = 0; k < 9; ++k)
          w_kt_(k * C + c, o) = w_tap_(o, k * C + c) = w[(static_cast<int64_t>(o) * C + c) * 9 + k];
    tap_version_ = w_->version;
    tap_source_ = w;
#ifndef NDEBUG
    tap_check_.assign(w, w + w_->value.size());
  } else {
    GOAT_CHECK(std::equal(tap_check_.begin(), tap_check_.end(), w),
               "Conv2d3x3: the weight changed without Parameter::Touch()");
#endif
  }
  const int N = x.dim(0), cells = x.dim(1) * x.dim(2), per = SamplesPerBlock(x);
  y.Resize({N, x.dim(1), x.dim(2), out_});
  for (int n0 = 0; n0 < N; n0 += per) {
    const int n1 = std::min(N, n0 + per);
    Im2Col(x, n0, n1, col_);
    Gemm(false, false, static_cast<int>(col_.rows()), out_, 9 * C, col_.data(), w_kt_.data(),
         y.data() + static_cast<int64_t>(n0) * cells * out_, false);
  }
  y.Mat(static_cast<int64_t>(N) * cells).rowwise() +=
      Eigen::Map<const Eigen::RowVectorXf>(b_->value.data(), out_);
  x_ = &x;
}

void Conv2d3x3::Backward(const Tensor& dy, Tensor* dx) {
  GOAT_CHECK(x_, "Conv2d3x3::Backward without Forward");
  const Tensor& x = *x_;
  const int N = x.dim(0), X = x.dim(1), Y = x.dim(2), cells = X * Y, per = SamplesPerBlock(x);
  const int C = in_;
  if (dx) {
    dx->Resize(x.shape());
    dx->SetZero();
  }
  dw_tap_.resize(out_, 9 * C);
  if (N == 0) dw_tap_.setZero();
  for (int n0 = 0; n0 < N; n0 += per) {
    const int n1 = std::min(N, n0 + per);
    Im2Col(x, n0, n1, col_);
    const int rows = static_cast<int>(col_.rows());
    const float* dyb = dy.data() + static_cast<int64_t>(n0) * cells * out_;
    Gemm(true, false, out_, 9 * C, rows, dyb, col_.data(), dw_tap_.data(), n0 > 0);
    if (!dx) continue;
    dcol_.resize(rows, 9 * C);
    Gemm(false, false, rows, 9 * C, out_, dyb, w_tap_.data(), dcol_.data(), false);
    float* d = dx->data();
    const float* src = dcol_.data();
    // Each (cell, kx) adds its in-grid ky taps to neighbouring input cells: one run of (hi − lo)·C
    // sums (every input element still receives its terms in the same order).
    int64_t row = 0;
    for (int n = n0; n < n1; ++n)
      for (int i = 0; i < X; ++i)
        for (int j = 0; j < Y; ++j, ++row) {
          const int lo = j == 0 ? 1 : 0, hi = j == Y - 1 ? 2 : 3;
          for (int kx = 0; kx < 3; ++kx) {
            const int si = i + kx - 1;
            if (si < 0 || si >= X) continue;
            const float* r = src + row * 9 * C + static_cast<int64_t>(kx * 3 + lo) * C;
            float* t = d + ((static_cast<int64_t>(n) * X + si) * Y + (j - 1 + lo)) * C;
            const int len = (hi - lo) * C;
            for (int c = 0; c < len; ++c) t[c] += r[c];
          }
        }
  }
  float* gw = w_->grad.data();
  for (int o = 0; o < out_; ++o)
    for (int c = 0; c < C; ++c)
      for (int k = 0; k < 9; ++k) gw[(static_cast<int64_t>(o) * C + c) * 9 + k] += dw_tap_(o, k * C + c);
  Eigen::Map<Eigen::RowVectorXf>(b_->grad.data(), out_) +=
      dy.Mat(static_cast<int64_t>(N) * cells).colwise().sum();
}

// ---------------------------------------------------------------------------------------------

void ReLU::Forward(const Tensor& x, Tensor& y) {
  y.Resize(x.shape());
  // Branch-free on raw pointers so the loops vectorise (signs are random: a branch mispredicts).
  const float* in = x.data();
  float* out = y.data();
  const int64_t n = x.size();
  for (int64_t i = 0; i < n; ++i) {
    const float v = in[i];
    out[i] = v > 0 ? v : 0.f;
  }
  y_ = &y;
}

void ReLU::Backward(const Tensor& dy, Tensor& dx) {
  dx.Resize(y_->shape());
  const float* y = y_->data();
  const float* g = dy.data();
  float* out = dx.data();
  const int64_t n = dy.size();
  for (int64_t i = 0; i < n; ++i) {
    const float gi = g[i];
    out[i] = y[i] > 0 ? gi : 0.f;
  }
}

void Tanh::Forward(const Tensor& x, Tensor& y) {
  y.Resize(x.shape());
  for (int64_t i = 0; i < x.size(); ++i) y[i] = std::tanh(x[i]);
  y_ = &y;
}

void Tanh::Backward(const Tensor& dy, Tensor& dx) {
  dx.Resize(y_->shape());
  for (int64_t i = 0; i < dy.size(); ++i) dx[i] = dy[i] * (1.f - (*y_)[i] * (*y_)[i]);
}

// ---------------------------------------------------------------------------------------------

LayerNorm::LayerNorm(int features, float eps) : n_(features), eps_(eps) {
  g_ = &AddParameter("weight", {features});
  b_ = &AddParameter("bias", {features});
  g_->value.Fill(1.f);
}

void LayerNorm::Forward(const Tensor& x, Tensor& y) {
  GOAT_CHECK(x.dim(-1) == n_, "LayerNorm: width mismatch");
  const int64_t rows = x.size() / n_;
  y.Resize(x.shape());
  xhat_.Resize(x.shape());
  rstd_.resize(rows);
  const float* g = g_->value.data();
  const float* b = b_->value.data();
  for (int64_t r = 0; r < rows; ++r) {
    const float* xr = x.data() + r * n_;
    double mean = 0, var = 0;
    for (int i = 0; i < n_; ++i) mean += xr[i];
    mean /= n_;
    for (int i = 0; i < n_; ++i) var += (xr[i] - mean) * (xr[i] - mean);
    var /= n_;
    float rs = static_cast<float>(1.0 / std::sqrt(var + eps_));
    rstd_[r] = rs;
    float* xh = xhat_.data() + r * n_;
    float* yr = y.data() + r * n_;
    for (int i = 0; i < n_; ++i) {
      xh[i] = static_cast<float>(xr[i] - mean) * rs;
      yr[i] = xh[i] * g[i] + b[i];
    }
  }
}

void LayerNorm::Backward(const Tensor& dy, Tensor& dx) {
  const int64_t rows = dy.size() / n_;
  dx.Resize(dy.shape());
  const float* g = g_->value.data();
  float* gg = g_->grad.data();
  float* gb = b_->grad.data();
  for (int64_t r = 0; r < rows; ++r) {
    const float* d = dy.data() + r * n_;
    const float* xh = xhat_.data() + r * n_;
    double m1 = 0, m2 = 0;
    for (int i = 0; i < n_; ++i) {
      float dxh = d[i] * g[i];
      m1 += dxh;
      m2 += dxh * xh[i];
      gg[i] += d[i] * xh[i];
      gb[i] += d[i];
    }
    m1 /= n_;
    m2 /= n_;
    float* o = dx.data() + r * n_;
    for (int i = 0; i < n_; ++i)
      o[i] = rstd_[r] * static_cast<float>(d[i] * g[i] - m1 - xh[i] * m2);
  }
}

// ---------------------------------------------------------------------------------------------

void FlattenChannelsFirst::Forward(const Tensor& x, Tensor& y) {
  GOAT_CHECK(x.rank() == 4, "FlattenChannelsFirst: input must be [N, X, Y, C]");
  shape_ = x.shape();
  const int N = x.dim(0), X = x.dim(1), Y = x.dim(2), C = x.dim(3);
  y.Resize({N, C * X * Y});
  for (int n = 0; n < N; ++n)
    for (int i = 0; i < X; ++i)
      for (int j = 0; j < Y; ++j) {
        const float* s = x.data() + ((static_cast<int64_t>(n) * X + i) * Y + j) * C;
        float* t = y.data() + static_cast<int64_t>(n) * C * X * Y + i * Y + j;
        for (int c = 0; c < C; ++c) t[static_cast<int64_t>(c) * X * Y] = s[c];
      }
}

void FlattenChannelsFirst::Backward(const Tensor& dy, Tensor& dx) {
  const int N = shape_[0], X = shape_[1], Y = shape_[2], C = shape_[3];
  dx.Resize(shape_);
  for (int n = 0; n < N; ++n)
    for (int i = 0; i < X; ++i)
      for (int j = 0; j < Y; ++j) {
        float* t = dx.data() + ((static_cast<int64_t>(n) * X + i) * Y + j) * C;
        const float* s = dy.data() + static_cast<int64_t>(n) * C * X * Y + i * Y + j;
        for (int c = 0; c < C; ++c) t[c] = s[static_cast<int64_t>(c) * X * Y];
      }
}

// ---------------------------------------------------------------------------------------------

GRU::GRU(int in, int hidden) : in_(in), h_(hidden) {
  w_ih_ = &AddParameter("weight_ih_l0", {3 * hidden, in});
  w_hh_ = &AddParameter("weight_hh_l0", {3 * hidden, hidden});
  b_ih_ = &AddParameter("bias_ih_l0", {3 * hidden});
  b_hh_ = &AddParameter("bias_hh_l0", {3 * hidden});
}

void GRU::InitOrthogonal(Rng& rng) {
  // Like torch.nn.init.orthogonal_ on weight_ih_l0 and weight_hh_l0 as the released MAPPO code
  // does: each whole stacked [3·hidden, cols] matrix at once (its columns orthonormal), not each
  // gate's block (which would start every gate √3 larger).
  for (Parameter* p : {w_ih_, w_hh_}) nn::InitOrthogonal(p->value, 1.f, rng);
  b_ih_->value.SetZero();
  b_hh_->value.SetZero();
}

void GRU::Step(const Tensor& x, const Tensor& h, Tensor& h_out) {
  const int B = x.dim(0);
  Matrix& gi = step_gi_;
  Matrix& gh = step_gh_;
  gi.resize(B, 3 * h_);
  gh.resize(B, 3 * h_);
  Gemm(false, true, B, 3 * h_, in_, x.data(), w_ih_->value.data(), gi.data(), false);
  gi.rowwise() += Eigen::Map<const Eigen::RowVectorXf>(b_ih_->value.data(), 3 * h_);
  Gemm(false, true, B, 3 * h_, h_, h.data(), w_hh_->value.data(), gh.data(), false);
  gh.rowwise() += Eigen::Map<const Eigen::RowVectorXf>(b_hh_->value.data(), 3 * h_);
  h_out.Resize({B, h_});
  for (int b = 0; b < B; ++b)
    for (int k = 0; k < h_; ++k) {
      float r = Sigmoid(gi(b, k) + gh(b, k));
      float z = Sigmoid(gi(b, h_ + k) + gh(b, h_ + k));
      float n = std::tanh(gi(b, 2 * h_ + k) + r * gh(b, 2 * h_ + k));
      h_out[static_cast<int64_t>(b) * h_ + k] =
          (1 - z) * n + z * h[static_cast<int64_t>(b) * h_ + k];
    }
}

void GRU::ForwardSequence(const Tensor& x, const Tensor& h0, const float* masks, Tensor& y,
                          Tensor& h_last) {
  const int T = x.dim(0), B = x.dim(1);
  GOAT_CHECK(x.dim(2) == in_ && h0.size() == static_cast<int64_t>(B) * h_, "GRU: shape mismatch");
  T_ = T;
  B_ = B;
  x_ = &x;
  mask_copy_.assign(masks ? masks : nullptr, masks ? masks + static_cast<int64_t>(T) * B : nullptr);
  masks_ = masks ? mask_copy_.data() : nullptr;
  y.Resize({T, B, h_});
  hprev_.Resize({T, B, h_});
  gates_.Resize({T, B, 3 * h_});
  ghn_.Resize({T, B, h_});
  // Input projections for all steps at once.
  Matrix gi(static_cast<int64_t>(T) * B, 3 * h_);
  Gemm(false, true, T * B, 3 * h_, in_, x.data(), w_ih_->value.data(), gi.data(), false);
  gi.rowwise() += Eigen::Map<const Eigen::RowVectorXf>(b_ih_->value.data(), 3 * h_);
  Matrix gh(B, 3 * h_);
  const float* prev = h0.data();
  for (int t = 0; t < T; ++t) {
    float* hp = hprev_.data() + static_cast<int64_t>(t) * B * h_;
    for (int b = 0; b < B; ++b) {
      float m = masks_ ? masks_[static_cast<int64_t>(t) * B + b] : 1.f;
      for (int k = 0; k < h_; ++k) hp[b * h_ + k] = prev[b * h_ + k] * m;
    }
    Gemm(false, true, B, 3 * h_, h_, hp, w_hh_->value.data(), gh.data(), false);
    gh.rowwise() += Eigen::Map<const Eigen::RowVectorXf>(b_hh_->value.data(), 3 * h_);
    float* gt = gates_.data() + static_cast<int64_t>(t) * B * 3 * h_;
    float* gn = ghn_.data() + static_cast<int64_t>(t) * B * h_;
    float* yt = y.data() + static_cast<int64_t>(t) * B * h_;
    for (int b = 0; b < B; ++b) {
      const float* gir = gi.data() + (static_cast<int64_t>(t) * B + b) * 3 * h_;
      for (int k = 0; k < h_; ++k) {
        float r = Sigmoid(gir[k] + gh(b, k));
        float z = Sigmoid(gir[h_ + k] + gh(b, h_ + k));
        float hn = gh(b, 2 * h_ + k);
        float n = std::tanh(gir[2 * h_ + k] + r * hn);
        gt[b * 3 * h_ + k] = r;
        gt[b * 3 * h_ + h_ + k] = z;
        gt[b * 3 * h_ + 2 * h_ + k] = n;
        gn[b * h_ + k] = hn;
        yt[b * h_ + k] = (1 - z) * n + z * hp[b * h_ + k];
      }
    }
    prev = yt;
  }
  h_last.Resize({B, h_});
  std::copy(prev, prev + static_cast<int64_t>(B) * h_, h_last.data());
}

void GRU::BackwardSequence(const Tensor& dy, const Tensor* dh_last, Tensor* dx, Tensor* dh0) {
  GOAT_CHECK(x_, "GRU::BackwardSequence without ForwardSequence");
  const int T = T_, B = B_, H = h_;
  Matrix dgi(static_cast<int64_t>(T) * B, 3 * H);
  Matrix dgh(B, 3 * H);
  Matrix dh = Matrix::Zero(B, H);
  if (dh_last) dh = dh_last->Mat(B);
  MatrixMap Whh = w_hh_->value.Mat(3 * H);
  MatrixMap dWhh = w_hh_->grad.Mat(3 * H);
  Eigen::Map<Eigen::RowVectorXf> dbhh(b_hh_->grad.data(), 3 * H);
  for (int t = T - 1; t >= 0; --t) {
    if (dy.size() > 0) dh += ConstMatrixMap(dy.data() + static_cast<int64_t>(t) * B * H, B, H);
    const float* gt = gates_.data() + static_cast<int64_t>(t) * B * 3 * H;
    const float* gn = ghn_.data() + static_cast<int64_t>(t) * B * H;
    const float* hp = hprev_.data() + static_cast<int64_t>(t) * B * H;
    Matrix dprev(B, H);
    for (int b = 0; b < B; ++b) {
      float* dgir = dgi.data() + (static_cast<int64_t>(t) * B + b) * 3 * H;
      for (int k = 0; k < H; ++k) {
        float r = gt[b * 3 * H + k], z = gt[b * 3 * H + H + k], n = gt[b * 3 * H + 2 * H + k];
        float d = dh(b, k);
        float dn = d * (1 - z);
        float dz = d * (hp[b * H + k] - n);
        float dn_pre = dn * (1 - n * n);
        float dr = dn_pre * gn[b * H + k];
        float dr_pre = dr * r * (1 - r);
        float dz_pre = dz * z * (1 - z);
        dgir[k] = dr_pre;
        dgir[H + k] = dz_pre;
        dgir[2 * H + k] = dn_pre;
        dgh(b, k) = dr_pre;
        dgh(b, H + k) = dz_pre;
        dgh(b, 2 * H + k) = dn_pre * r;
        dprev(b, k) = d * z;
      }
    }
    Gemm(true, false, 3 * H, H, B, dgh.data(), hp, dWhh.data(), true);
    dbhh += dgh.colwise().sum();
    Gemm(false, false, B, H, 3 * H, dgh.data(), Whh.data(), dprev.data(), true);
    // The previous hidden state was masked before use.
    for (int b = 0; b < B; ++b) {
      float m = masks_ ? masks_[static_cast<int64_t>(t) * B + b] : 1.f;
      for (int k = 0; k < H; ++k) dh(b, k) = dprev(b, k) * m;
    }
  }
  Gemm(true, false, 3 * H, in_, T * B, dgi.data(), x_->data(), w_ih_->grad.data(), true);
  Eigen::Map<Eigen::RowVectorXf>(b_ih_->grad.data(), 3 * H) += dgi.colwise().sum();
  if (dx) {
    dx->Resize(x_->shape());
    Gemm(false, false, T * B, in_, 3 * H, dgi.data(), w_ih_->value.data(), dx->data(), false);
  }
  if (dh0) {
    dh0->Resize({B, H});
    dh0->Mat(B) = dh;
  }
}

}  // namespace goat::nn
