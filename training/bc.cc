#include "training/bc.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <numeric>

#include "agents/nn/heads.h"
#include "agents/nn/optim.h"
#include "game/check.h"
#include "game/encodings.h"
#include "game/files.h"

namespace goat::training {
namespace ov = goat::overcooked;
namespace fs = std::filesystem;

BcSamples BuildBcSamples(const std::vector<HumanTrial>& trials, const std::string& steps, bool drop_idle) {
  if (steps != "all" && steps != "first-half" && steps != "second-half")
    throw InputError("--steps must be all, first-half or second-half, not \"" + steps + "\"");
  BcSamples out;
  const int F = ov::FeaturizeSize(2);
  std::vector<float> both(2 * static_cast<size_t>(F));
  for (const HumanTrial& t : trials) {
    const ov::Layout L = ov::Layout::Load(t.layout, ov::LayoutOptions{t.old_dynamics});
    if (L.num_players() != 2) throw InputError(t.source + ": BC needs two-player games");
    const size_t n = t.states.size(), half = n / 2;
    const size_t first = steps == "second-half" ? half : 0, last = steps == "first-half" ? half : n;
    for (size_t k = first; k < last; ++k) {
      if (!t.Verified(k)) continue;
      if (drop_idle && t.actions[k][0] == 4 && t.actions[k][1] == 4) continue;
      ov::Featurize(L, t.states[k], ov::FeatureMode::kDefault, both.data());
      out.features.insert(out.features.end(), both.begin(), both.end());
      out.actions.push_back(t.actions[k][0]);
      out.actions.push_back(t.actions[k][1]);
    }
  }
  return out;
}

std::string BcEpoch::Json() const {
  return nlohmann::json({{"epoch", epoch},
                         {"train_loss", train_loss},
                         {"train_accuracy", train_accuracy},
                         {"val_loss", val_loss},
                         {"val_accuracy", val_accuracy}})
      .dump();
}

namespace {

// Mean cross-entropy and accuracy of `actor` on rows `idx`; with `train`, also back-propagates
// the mean loss (gradients accumulate in the actor).
void Batch(agents::MlpPolicy& mlp, const BcSamples& s, const std::vector<size_t>& idx, size_t from, size_t to,
           bool train, double& loss, double& correct) {
  const int F = ov::FeaturizeSize(2), B = static_cast<int>(to - from);
  nn::Tensor x({B, F}), logp, d({B, ov::kNumActions});
  for (int b = 0; b < B; ++b)
    std::copy_n(s.features.data() + idx[from + b] * F, F, x.data() + static_cast<size_t>(b) * F);
  const nn::Tensor& logits = mlp.Forward(x);
  nn::MaskedLogSoftmax(logits, nullptr, logp);
  for (int b = 0; b < B; ++b) {
    const float* lp = logp.data() + b * ov::kNumActions;
    const int a = s.actions[idx[from + b]];
    loss -= lp[a];
    correct += nn::ArgMax(lp, ov::kNumActions) == a;
    for (int j = 0; j < ov::kNumActions; ++j)
      d.data()[b * ov::kNumActions + j] = (std::exp(lp[j]) - (j == a ? 1.f : 0.f)) / static_cast<float>(B);
  }
  if (train) mlp.Backward(d);
}

void Measure(agents::MlpPolicy& mlp, const BcSamples& s, const std::vector<size_t>& idx, double& loss,
             double& acc) {
  loss = acc = 0;
  for (size_t from = 0; from < idx.size(); from += 512)
    Batch(mlp, s, idx, from, std::min(idx.size(), from + 512), false, loss, acc);
  if (!idx.empty()) {
    loss /= static_cast<double>(idx.size());
    acc /= static_cast<double>(idx.size());
  }
}

std::unique_ptr<agents::ActorNetwork> Copy(agents::ActorNetwork& a) {
  auto out = std::make_unique<agents::ActorNetwork>(a.config());
  out->module().LoadState(a.module().State());
  return out;
}

}  // namespace

BcResult TrainBc(const BcSamples& samples, const ov::Layout& layout, bool old_dynamics, const BcOptions& o,
                 const std::function<void(const BcEpoch&)>& on_epoch) {
  if (samples.size() < 10) throw InputError("BC needs at least 10 verified samples, got " + std::to_string(samples.size()));
  if (o.epochs < 1 || o.batch < 1 || !(o.lr > 0) || !(o.val_fraction > 0 && o.val_fraction < 1))
    throw InputError("BC options: epochs ≥ 1, batch ≥ 1, lr > 0 and 0 < val_fraction < 1");
  Rng rng(o.seed);
  std::vector<size_t> order(samples.size());
  std::iota(order.begin(), order.end(), 0);
  for (size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[rng.Below(static_cast<uint32_t>(i))]);
  const size_t n_val = std::max<size_t>(1, static_cast<size_t>(std::lround(o.val_fraction * samples.size())));
  std::vector<size_t> val(order.begin(), order.begin() + static_cast<long>(n_val));
  std::vector<size_t> train(order.begin() + static_cast<long>(n_val), order.end());

  BcResult res;
  res.train_samples = train.size();
  res.val_samples = val.size();
  std::map<int, size_t> counts;
  for (size_t i : train) ++counts[samples.actions[i]];
  res.majority_action = std::max_element(counts.begin(), counts.end(), [](auto& a, auto& b) {
                          return a.second < b.second;
                        })->first;
  size_t hits = 0;
  for (size_t i : val) hits += samples.actions[i] == res.majority_action;
  res.majority_val_accuracy = static_cast<double>(hits) / static_cast<double>(val.size());

  agents::CheckpointConfig c;
  c.type = "mlp";
  c.observation = "featurize";
  c.channels = ov::FeaturizeSize(2);
  c.hidden = o.hidden;
  c.width = layout.width();
  c.height = layout.height();
  c.layout = layout.name();
  c.old_dynamics = old_dynamics;
  c.algorithm = "bc";
  c.seed = static_cast<int64_t>(o.seed);
  agents::ActorNetwork actor(c);
  Rng init = rng.Fork(1);
  actor.Init(init);
  agents::MlpPolicy& mlp = *actor.mlp();
  nn::AdamOptions ao;
  ao.lr = static_cast<float>(o.lr);
  ao.eps = static_cast<float>(o.adam_eps);
  nn::Adam opt(actor.module().Parameters(), ao);
  res.best.val_accuracy = -1;
  for (int epoch = 1; epoch <= o.epochs; ++epoch) {
    for (size_t i = train.size(); i > 1; --i) std::swap(train[i - 1], train[rng.Below(static_cast<uint32_t>(i))]);
    BcEpoch e;
    e.epoch = epoch;
    for (size_t from = 0; from < train.size(); from += static_cast<size_t>(o.batch)) {
      actor.module().ZeroGrad();
      Batch(mlp, samples, train, from, std::min(train.size(), from + static_cast<size_t>(o.batch)), true,
            e.train_loss, e.train_accuracy);
      opt.Step();
    }
    e.train_loss /= static_cast<double>(train.size());
    e.train_accuracy /= static_cast<double>(train.size());
    Measure(mlp, samples, val, e.val_loss, e.val_accuracy);
    if (e.val_accuracy > res.best.val_accuracy) {
      res.best = e;
      res.best_actor = Copy(actor);
    }
    res.last = e;
    if (on_epoch) on_epoch(e);
  }
  res.last_actor = Copy(actor);
  return res;
}

nlohmann::json TrainBcRun(const fs::path& run, const std::string& data, const std::string& layout,
                          const std::string& dynamics, const BcOptions& o, const std::function<void(const std::string&)>& log) {
  if (fs::exists(run / "run.json")) throw InputError(run.string() + " already holds a run; use another --out");
  std::vector<HumanTrial> trials = ReadHumanData(data, ImportOptions{});
  if (dynamics != "any" && dynamics != "old" && dynamics != "new")
    throw InputError("--dynamics must be any, old or new");
  {
    std::vector<HumanTrial> keep;
    for (auto& t : trials)
      if ((layout.empty() || t.layout == layout) &&
          (dynamics == "any" || t.old_dynamics == (dynamics == "old")))
        keep.push_back(std::move(t));
    trials = std::move(keep);
  }
  if (trials.empty()) throw InputError(data + ": no games match --layout / --dynamics");
  for (const auto& t : trials)
    if (t.layout != trials[0].layout || t.old_dynamics != trials[0].old_dynamics)
      throw InputError(data + ": games on several layouts or dynamics; pick one with --layout and --dynamics");
  const overcooked::Layout L =
      overcooked::Layout::Load(trials[0].layout, overcooked::LayoutOptions{trials[0].old_dynamics});
  BcSamples samples = BuildBcSamples(trials, o.steps, o.drop_idle);
  fs::create_directories(run / "checkpoints");
  nlohmann::json r = {{"command", "train bc"}, {"data", data},       {"layout", L.name()},
                      {"old_dynamics", trials[0].old_dynamics}, {"trials", trials.size()},
                      {"samples", samples.size()}, {"steps", o.steps}, {"epochs", o.epochs},
                      {"batch", o.batch},         {"lr", o.lr},         {"adam_eps", o.adam_eps},
                      {"val_fraction", o.val_fraction}, {"drop_idle", o.drop_idle}, {"hidden", o.hidden}, {"seed", o.seed}};
  WriteAtomic(run / "run.json", r.dump(2) + "\n");
  std::ofstream metrics(run / "metrics.jsonl", std::ios::trunc);
  BcResult res = TrainBc(samples, L, trials[0].old_dynamics, o, [&](const BcEpoch& e) {
    metrics << e.Json() << "\n";
    metrics.flush();
    if ((e.epoch % 10 == 0 || e.epoch == o.epochs) && log) {
      char b[200];
      std::snprintf(b, sizeof b, "epoch %d/%d  train loss %.3f acc %.3f  val loss %.3f acc %.3f\n", e.epoch, o.epochs,
                    e.train_loss, e.train_accuracy, e.val_loss, e.val_accuracy);
      log(b);
    }
  });
  nlohmann::json result = {{"train_samples", res.train_samples},
                           {"val_samples", res.val_samples},
                           {"majority_action", overcooked::kActionNames[res.majority_action]},
                           {"majority_val_accuracy", res.majority_val_accuracy},
                           {"best", nlohmann::json::parse(res.best.Json())},
                           {"last", nlohmann::json::parse(res.last.Json())}};
  auto save = [&](agents::ActorNetwork& actor, const std::string& name) {
    agents::CheckpointConfig c = actor.config();
    agents::ActorNetwork copy([&] {
      c.metrics_json = result.dump();
      c.steps = static_cast<int64_t>(res.train_samples);
      return c;
    }());
    copy.module().LoadState(actor.module().State());
    ReplaceDirectory(run / "checkpoints" / name,
                     [&](const std::string& tmp) { agents::SaveCheckpoint(tmp, copy); });
  };
  save(*res.best_actor, "best");
  save(*res.last_actor, "final");
  result["checkpoint"] = (run / "checkpoints" / "best").string();
  WriteAtomic(run / "result.json", result.dump(2) + "\n");
  return result;
}


}  // namespace goat::training
