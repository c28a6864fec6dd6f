#include "training/crg/population.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "agents/nn/safetensors.h"
#include "game/check.h"

namespace goat::training {
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

// A snapshot taken before an update with the mean return of the episodes it just played.
struct Logged {
  int64_t steps;
  double ret;
  std::map<std::string, nn::Tensor> actor;
};

// Init / mid / final as §2.2.1 picks them: r_max the best logged return; for the targets 0,
// ½·r_max and r_max the logged snapshot closest in return (ties: the earliest for init and mid,
// the latest for final).
void PickByReturn(const std::vector<Logged>& log, CrgSnapshots& s) {
  GOAT_CHECK(!log.empty(), "PickByReturn: nothing logged");
  double r_max = 0;
  for (const Logged& l : log) r_max = std::max(r_max, l.ret);
  auto closest = [&](double target, bool latest) {
    size_t best = 0;
    double bd = 1e300;
    for (size_t i = 0; i < log.size(); ++i) {
      const double d = std::fabs(log[i].ret - target);
      if (d < bd || (latest && d <= bd)) bd = d, best = i;
    }
    return best;
  };
  const size_t i0 = closest(0, false), i1 = closest(0.5 * r_max, false), i2 = closest(r_max, true);
  s.init = log[i0].actor;
  s.mid = log[i1].actor;
  s.final = log[i2].actor;
  auto at = [&](size_t i) { return json{{"steps", log[i].steps}, {"return", log[i].ret}}; };
  s.picked = {{"r_max", r_max}, {"init", at(i0)}, {"mid", at(i1)}, {"final", at(i2)}};
}

}  // namespace

std::vector<CrgSnapshots> TrainCrgPopulation(const CrgOptions& o, int N, double alpha, uint64_t seed, const CrgLog& log,
                                          const std::string& name, std::vector<double>* final_return) {
  std::vector<std::unique_ptr<CrgLearner>> L;
  std::vector<std::unique_ptr<CrgNetPlayer>> P;
  for (int i = 0; i < N; ++i) {
    L.push_back(std::make_unique<CrgLearner>(o, false, seed * 1000 + i + 1));
    P.push_back(std::make_unique<CrgNetPlayer>(L[i]->actor()));
  }
  std::vector<std::vector<Logged>> logged(N);
  std::vector<int64_t> steps(N, 0), iters(N, 0);
  std::vector<double> recent(N, 0.0);
  Rng rng(seed * 7919 + 17);
  bool any = true;
  for (int64_t k = 0; any; ++k) {
    any = false;
    for (int j = 0; j < N; ++j) {
      if (steps[j] >= o.member_steps) continue;
      any = true;
      CrgBatch b;
      const auto ret = PlayCrgEpisodes(o.envs, [&](int, int) { return P[j].get(); }, [](int, int) { return true; }, &b,
                                       nullptr, rng);
      const double mean_ret = std::accumulate(ret.begin(), ret.end(), 0.0) / ret.size();
      if (iters[j]++ % 10 == 0) logged[j].push_back({steps[j], mean_ret, L[j]->ActorState()});
      const int64_t env_steps = b.Valid() / 2;
      if (alpha > 0) {
        std::vector<CrgNet*> members;
        for (auto& l : L) members.push_back(&l->actor());
        AddMepBonus(members, alpha, b);
      }
      L[j]->Update(b);
      steps[j] += env_steps;
      recent[j] = k == 0 ? mean_ret : 0.9 * recent[j] + 0.1 * mean_ret;
      if (k % 200 == 0 || steps[j] >= o.member_steps)
        log(name + " member " + std::to_string(j) + CrgFmt(": %.0f steps, self-play return (EMA) %.3f\n", steps[j], recent[j]));
    }
  }
  std::vector<CrgSnapshots> snaps(N);
  for (int i = 0; i < N; ++i) {
    // The last actor, with the return of a fresh evaluation, is a candidate too.
    double sum = 0;
    for (int r = 0; r < 2; ++r) {
      const auto ret = PlayCrgEpisodes(o.envs, [&](int, int) { return P[i].get(); }, [](int, int) { return false; },
                                       nullptr, nullptr, rng);
      sum += std::accumulate(ret.begin(), ret.end(), 0.0) / ret.size();
    }
    logged[i].push_back({steps[i], sum / 2, L[i]->ActorState()});
    PickByReturn(logged[i], snaps[i]);
    L[i]->actor().LoadState(snaps[i].final);
  }
  if (final_return) {
    final_return->assign(N, 0.0);
    for (int i = 0; i < N; ++i) {
      double sum = 0;
      const int reps = 4;
      for (int r = 0; r < reps; ++r) {
        const auto ret = PlayCrgEpisodes(o.envs, [&](int, int) { return P[i].get(); }, [](int, int) { return false; },
                                         nullptr, nullptr, rng);
        sum += std::accumulate(ret.begin(), ret.end(), 0.0) / ret.size();
      }
      (*final_return)[i] = sum / reps;
    }
  }
  return snaps;
}

void SaveCrgSnapshots(const fs::path& file, const std::vector<CrgSnapshots>& s) {
  std::map<std::string, nn::Tensor> all;
  for (size_t i = 0; i < s.size(); ++i)
    for (const auto& [tag, m] : {std::pair{"init", &s[i].init}, {"mid", &s[i].mid}, {"final", &s[i].final}})
      for (const auto& [k, v] : *m) all["m" + std::to_string(i) + "." + tag + "." + k] = v;
  nn::WriteSafetensors(file.string(), all, {{"members", std::to_string(s.size())}});
}

std::vector<CrgSnapshots> LoadCrgSnapshots(const fs::path& file) {
  const nn::SafetensorsFile f = nn::ReadSafetensors(file.string());
  const int n = std::stoi(f.metadata.at("members"));
  std::vector<CrgSnapshots> s(n);
  for (const auto& [k, v] : f.tensors) {
    const size_t d1 = k.find('.'), d2 = k.find('.', d1 + 1);
    const int i = std::stoi(k.substr(1, d1 - 1));
    const std::string tag = k.substr(d1 + 1, d2 - d1 - 1), rest = k.substr(d2 + 1);
    GOAT_CHECK(i >= 0 && i < n, "CRG population file: member index");
    (tag == "init" ? s[i].init : tag == "mid" ? s[i].mid : s[i].final)[rest] = v;
  }
  return s;
}

std::unique_ptr<CrgNet> CrgActorFrom(const CrgOptions& o, const std::map<std::string, nn::Tensor>& state, bool recurrent) {
  auto net = std::make_unique<CrgNet>(4, 0, o.hidden, crg::kNumActions, recurrent, 0.01f);
  net->LoadState(state);
  return net;
}

}  // namespace goat::training
