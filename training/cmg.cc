#include "training/cmg.h"

#include <algorithm>
#include <cmath>

#include "agents/nn/heads.h"
#include "agents/nn/module.h"
#include "agents/nn/optim.h"
#include "agents/nn/tensor.h"
#include "game/rng.h"

namespace goat::training {
namespace {

std::vector<double> Softmax(const std::vector<double>& z) {
  const double mx = *std::max_element(z.begin(), z.end());
  std::vector<double> p(z.size());
  double sum = 0;
  for (size_t i = 0; i < z.size(); ++i) sum += (p[i] = std::exp(z[i] - mx));
  for (double& x : p) x /= sum;
  return p;
}

// The two logit vectors as parameters, so nn::Adam (PyTorch's formula) optimises them.
class Logits : public nn::Module {
 public:
  explicit Logits(int n) : row(AddParameter("row", {n})), col(AddParameter("col", {n})) {}
  nn::Parameter& row;
  nn::Parameter& col;
};

}  // namespace

std::vector<double> TabularPolicy::Row() const { return Softmax(row_logits); }
std::vector<double> TabularPolicy::Col() const { return Softmax(col_logits); }

CmgSelfPlayResult CmgSelfPlay(const cmg::MatrixGame& game, const CmgSelfPlayOptions& o) {
  const int n = game.num_actions();
  Logits theta(n);
  Rng rng(o.seed);
  for (int i = 0; i < n; ++i) theta.row.value[i] = static_cast<float>(o.init_std * nn::StandardNormal(rng));
  for (int i = 0; i < n; ++i) theta.col.value[i] = static_cast<float>(o.init_std * nn::StandardNormal(rng));
  nn::AdamOptions ao;
  ao.lr = static_cast<float>(o.lr);
  nn::Adam adam(theta.Parameters(), ao);
  CmgSelfPlayResult out;
  auto policy = [&] {
    TabularPolicy p;
    p.row_logits.assign(theta.row.value.data(), theta.row.value.data() + n);
    p.col_logits.assign(theta.col.value.data(), theta.col.value.data() + n);
    return p;
  };
  for (int step = 0; step < o.steps; ++step) {
    TabularPolicy cur = policy();
    const std::vector<double> p = cur.Row(), q = cur.Col();
    const double e = game.Expected(p.data(), q.data());
    // dE/dθ_r = p ⊙ (Pq − E), dE/dθ_c = q ⊙ (Pᵀp − E); Adam minimises, so store −gradient.
    theta.ZeroGrad();
    for (int i = 0; i < n; ++i) {
      double pq = 0, ptp = 0;
      for (int j = 0; j < n; ++j) {
        pq += game.Payoff(i, j) * q[j];
        ptp += game.Payoff(j, i) * p[j];
      }
      theta.row.grad[i] = static_cast<float>(-p[i] * (pq - e));
      theta.col.grad[i] = static_cast<float>(-q[i] * (ptp - e));
    }
    adam.Step();
    TabularPolicy next = policy();
    const std::vector<double> p2 = next.Row(), q2 = next.Col();
    out.expected_payoff.push_back(game.Expected(p2.data(), q2.data()));
  }
  out.policy = policy();
  return out;
}

}  // namespace goat::training
