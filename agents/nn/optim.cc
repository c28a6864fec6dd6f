#include "agents/nn/optim.h"

#include <cmath>

#include "game/check.h"

namespace goat::nn {

Adam::Adam(NamedParameters params, AdamOptions options) : params_(std::move(params)), o_(options) {
  for (auto& [name, p] : params_) {
    m_.emplace_back(p->value.shape());
    v_.emplace_back(p->value.shape());
  }
}

void Adam::Step() {
  ++t_;
  const double bc1 = 1.0 - std::pow(static_cast<double>(o_.beta1), static_cast<double>(t_));
  const double bc2 = 1.0 - std::pow(static_cast<double>(o_.beta2), static_cast<double>(t_));
  const float step_size = static_cast<float>(o_.lr / bc1);
  const float bc2_sqrt = static_cast<float>(std::sqrt(bc2));
  for (size_t i = 0; i < params_.size(); ++i) {
    Parameter& p = *params_[i].second;
    float* w = p.value.data();
    const float* g = p.grad.data();
    float* m = m_[i].data();
    float* v = v_[i].data();
    for (int64_t k = 0; k < p.value.size(); ++k) {
      float gk = g[k] + o_.weight_decay * w[k];
      m[k] = o_.beta1 * m[k] + (1 - o_.beta1) * gk;
      v[k] = o_.beta2 * v[k] + (1 - o_.beta2) * gk * gk;
      float denom = std::sqrt(v[k]) / bc2_sqrt + o_.eps;
      w[k] -= step_size * m[k] / denom;
    }
    p.Touch();
  }
}

std::map<std::string, Tensor> Adam::StateDict() const {
  std::map<std::string, Tensor> out;
  for (size_t i = 0; i < params_.size(); ++i) {
    out[params_[i].first + ".exp_avg"] = m_[i];
    out[params_[i].first + ".exp_avg_sq"] = v_[i];
  }
  Tensor step({1});
  step[0] = static_cast<float>(t_);
  out["step"] = step;
  return out;
}

void Adam::LoadStateDict(const std::map<std::string, Tensor>& state) {
  auto get = [&](const std::string& key, const std::vector<int>& shape) -> const Tensor& {
    auto it = state.find(key);
    if (it == state.end()) throw InputError("optimizer state: missing '" + key + "'");
    if (it->second.shape() != shape)
      throw InputError("optimizer state: '" + key + "' has the wrong shape");
    return it->second;
  };
  for (size_t i = 0; i < params_.size(); ++i) {
    const Tensor& m = get(params_[i].first + ".exp_avg", m_[i].shape());
    const Tensor& v = get(params_[i].first + ".exp_avg_sq", v_[i].shape());
    std::copy(m.data(), m.data() + m.size(), m_[i].data());
    std::copy(v.data(), v.data() + v.size(), v_[i].data());
  }
  t_ = static_cast<int64_t>(get("step", {1})[0]);
}

float GradNorm(const NamedParameters& params) {
  double s = 0;
  for (const auto& [name, p] : params)
    for (int64_t k = 0; k < p->grad.size(); ++k) s += static_cast<double>(p->grad[k]) * p->grad[k];
  return static_cast<float>(std::sqrt(s));
}

float ClipGradNorm(const NamedParameters& params, float max_norm) {
  float norm = GradNorm(params);
  float coef = max_norm / (norm + 1e-6f);
  if (coef < 1.f)
    for (const auto& [name, p] : params)
      for (int64_t k = 0; k < p->grad.size(); ++k) p->grad[k] *= coef;
  return norm;
}

}  // namespace goat::nn
