#include "training/crg/cooperator.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "agents/nn/heads.h"
#include "game/check.h"
#include "training/latent.h"

namespace goat::training {
using nlohmann::json;

json ScoreCrgLearner(const CrgOptions& o, CrgPlayer& learner, CrgPool* held_out, uint64_t seed) {
  Rng rng(seed);
  std::vector<double> per(11);
  for (int h = 1; h <= 11; ++h) per[h - 1] = EvaluateCrgWithHeuristic(learner, h, o.eval_episodes, o.envs, rng);
  json j{{"per_heuristic", per}, {"average_score", std::accumulate(per.begin(), per.end(), 0.0) / 11}};
  if (held_out && held_out->size() > 0) {
    double sum = 0;
    int count = 0;
    for (int p = 0; p < held_out->size(); ++p) {
      for (int done = 0; done < o.eval_episodes / 2;) {
        const int n = std::min(o.envs, o.eval_episodes / 2 - done);
        const auto r = PlayCrgEpisodes(n, [&](int, int s) { return s == 0 ? &learner : held_out->players[p].get(); },
                                       [](int, int) { return false; }, nullptr, nullptr, rng);
        for (double x : r) sum += x, ++count;
        done += n;
      }
    }
    j["held_out_sp"] = sum / std::max(count, 1);
  }
  return j;
}

json TrainCrgCooperator(const CrgOptions& o, const std::string& method, int seed, CrgPool* pool, CrgVae* vae,
                        std::map<std::string, nn::Tensor>* actor_state, const CrgLog& log) {
  static const std::map<std::string, uint64_t> kMethodSeed = {{"sp", 1}, {"fcp", 2}, {"mep", 3}, {"gamma", 4}, {"goat", 5}, {"minimax", 6}};
  const uint64_t s = kMethodSeed.at(method) * 100003 + static_cast<uint64_t>(seed);
  CrgLearner learner(o, true, s);
  CrgNetPlayer me(learner.actor());
  Rng rng(s * 31 + 7), fresh(s * 31 + 8);
  std::unique_ptr<CrgNetPlayer> decoded;
  std::unique_ptr<Adversary> adv;
  std::unique_ptr<nn::Adam> adv_opt;
  const bool latent = method == "gamma" || method == "goat" || method == "minimax";
  if (latent) {
    GOAT_CHECK(vae, "latent cooperator without a VAE");
    decoded = std::make_unique<CrgNetPlayer>(vae->decoder(), vae->z_dim());
  } else if (method != "sp") {
    GOAT_CHECK(pool && pool->size() > 0, "population cooperator without a pool");
  }
  const bool self_play = method == "sp";
  if (method == "goat" || method == "minimax") {
    AdversaryOptions ao;
    ao.objective = method == "goat" ? "regret" : "minimax";
    ao.hidden = o.adversary_hidden;
    ao.lr = o.adversary_lr;
    ao.kl_coef = o.kl_coef;
    ao.mean_clip_bound = o.mean_clip;
    adv = std::make_unique<Adversary>(vae->z_dim(), ao);
    Rng ar(s * 31 + 9);
    adv->Init(ar);
    adv_opt = std::make_unique<nn::Adam>(adv->Parameters(), nn::AdamOptions{static_cast<float>(ao.lr), 0.9f, 0.999f,
                                                                           static_cast<float>(ao.adam_eps),
                                                                           static_cast<float>(ao.weight_decay)});
  }
  json curve = json::array();
  int64_t steps = 0;
  double ema = 0;
  std::vector<double> regrets, norms;
  for (int64_t it = 0; steps < o.coop_steps; ++it) {
    std::vector<int> member(o.envs, 0);
    std::vector<std::vector<float>> z, eps;
    std::vector<double> j_sp;
    if (!latent) {  // self-play needs no partner draw
      if (!self_play)
        for (int& m : member) m = static_cast<int>(rng.Below(static_cast<uint32_t>(pool->size())));
    } else if (method == "gamma") {
      z = CrgPriorSample(o.envs, vae->z_dim(), rng);
    } else {
      eps = CrgPriorSample(o.envs, vae->z_dim(), rng);
      const Adversary::Out out = adv->Forward(eps);
      z.assign(o.envs, std::vector<float>(vae->z_dim()));
      double norm = 0;
      for (int b = 0; b < o.envs; ++b) {
        double sq = 0;
        for (int d = 0; d < vae->z_dim(); ++d) {
          const int i = b * vae->z_dim() + d;
          z[b][d] = static_cast<float>(out.m[i] + out.sigma[i] * nn::StandardNormal(rng));
          sq += z[b][d] * z[b][d];
        }
        norm += std::sqrt(sq) / o.envs;
      }
      norms.push_back(norm);
      if (method == "goat") {
        decoded->SetLatents(z);
        j_sp = PlayCrgEpisodes(o.envs, [&](int, int) { return decoded.get(); }, [](int, int) { return false; }, nullptr,
                               nullptr, rng);
      }
    }
    if (latent) decoded->SetLatents(z);
    CrgBatch b;
    const auto j_xp = PlayCrgEpisodes(
        o.envs,
        [&](int e, int seat) -> CrgPlayer* {
          if (self_play || seat == e % 2) return &me;
          return latent ? static_cast<CrgPlayer*>(decoded.get()) : pool->players[member[e]].get();
        },
        [&](int e, int seat) { return self_play || seat == e % 2; }, &b, nullptr, rng);
    steps += self_play ? b.Valid() / 2 : b.Valid();
    if (adv) {
      std::vector<double> a;
      if (method == "goat") {
        std::vector<double> r(o.envs);
        double mean = 0;
        for (int e = 0; e < o.envs; ++e) r[e] = j_sp[e] - j_xp[e], mean += r[e] / o.envs;
        regrets.push_back(mean);
        a = StandardiseRegret(r);
      } else {
        a = StandardiseRegret(j_xp, -1.0);
      }
      AdversaryUpdate(*adv, *adv_opt, eps, z, a, fresh);
    }
    learner.Update(b);
    const double mean_xp = std::accumulate(j_xp.begin(), j_xp.end(), 0.0) / j_xp.size();
    ema = it == 0 ? mean_xp : 0.95 * ema + 0.05 * mean_xp;
    if (it % 50 == 0 || steps >= o.coop_steps) {
      json line{{"iteration", it}, {"steps", steps}, {"return", ema}};
      if (!regrets.empty()) line["regret"] = regrets.back();
      if (!norms.empty()) line["latent_norm"] = norms.back();
      curve.push_back(line);
    }
    if (it % 500 == 0)
      log(method + " seed " + std::to_string(seed) + CrgFmt(": %.0f steps, return with partners (EMA) %.3f\n", steps, ema));
  }
  *actor_state = learner.ActorState();
  json r{{"steps", steps}, {"curve", curve}};
  auto window = [](const std::vector<double>& v, bool early) {
    if (v.empty()) return 0.0;
    const size_t w = std::max<size_t>(1, v.size() / 10);
    const auto first = early ? v.begin() : v.end() - w;
    return std::accumulate(first, first + w, 0.0) / w;
  };
  if (!regrets.empty()) r["regret"] = {{"first_tenth", window(regrets, true)}, {"last_tenth", window(regrets, false)}};
  if (!norms.empty()) {
    r["latent_norm"] = {{"first_tenth", window(norms, true)}, {"last_tenth", window(norms, false)},
                        {"prior_mean", std::sqrt(2.0) * std::exp(std::lgamma((vae->z_dim() + 1) / 2.0) - std::lgamma(vae->z_dim() / 2.0))}};
  }
  return r;
}

}  // namespace goat::training
