#include "training/crg/reproduce.h"

#include <algorithm>
#include <chrono>
#include <memory>

#include "agents/eval.h"
#include "agents/nn/safetensors.h"
#include "game/check.h"
#include "game/files.h"
#include "training/crg/cooperator.h"

namespace goat::training {
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

json ReadJsonFile(const fs::path& p) { return json::parse(ReadAll(p.string())); }

}  // namespace

json ReproduceCrg(const fs::path& out, const CrgOptions& o, const CrgLog& log) {
  for (const std::string& m : o.methods)
    if (m != "sp" && m != "fcp" && m != "mep" && m != "gamma" && m != "goat" && m != "minimax")
      throw InputError("unknown CRG method '" + m + "' (sp, fcp, mep, gamma, goat, minimax)");
  if (o.sp_seeds - o.sp_held_out < 1 || o.sp_held_out < 1)
    throw InputError("CRG: need at least one SP pool seed and one held-out seed");
  // Everything but the seed count and the method list must match what the directory was made with.
  const json fingerprint = {{"members", o.members}, {"sp_seeds", o.sp_seeds}, {"sp_held_out", o.sp_held_out},
                            {"member_steps", o.member_steps}, {"coop_steps", o.coop_steps}, {"envs", o.envs},
                            {"ppo_epochs", o.ppo_epochs}, {"hidden", o.hidden}, {"lr", o.lr},
                            {"entropy_coef", o.entropy_coef}, {"gamma", o.gamma}, {"lambda", o.lambda},
                            {"clip", o.clip}, {"max_grad_norm", o.max_grad_norm}, {"mep_alpha", o.mep_alpha},
                            {"z_dim", o.z_dim}, {"vae_epochs", o.vae_epochs}, {"vae_batch", o.vae_batch},
                            {"vae_episodes_per_pair", o.vae_episodes_per_pair}, {"vae_lr", o.vae_lr},
                            {"vae_kappa", o.vae_kappa}, {"vae_val_fraction", o.vae_val_fraction},
                            {"adversary_lr", o.adversary_lr}, {"kl_coef", o.kl_coef}, {"mean_clip", o.mean_clip},
                            {"adversary_hidden", o.adversary_hidden}, {"eval_episodes", o.eval_episodes}};
  const fs::path options_file = out / "crg.json";
  if (fs::exists(options_file)) {
    const json saved = json::parse(ReadAll(options_file.string()), nullptr, false);
    if (saved.is_discarded() || saved != fingerprint)
      throw InputError(out.string() + " holds a CRG reproduction with other settings (" + options_file.string() +
                       "); use another --out");
  } else {
    fs::create_directories(out);
    WriteAtomic(options_file, fingerprint.dump(1) + "\n");
  }
  fs::create_directories(out / "pops");
  fs::create_directories(out / "coop");
  const auto t0 = std::chrono::steady_clock::now();
  json timing;
  auto stage_time = [&](const std::string& name, std::chrono::steady_clock::time_point s) {
    timing[name] = std::chrono::duration<double>(std::chrono::steady_clock::now() - s).count();
  };
  // Populations.
  json pops = json::object();
  std::vector<std::vector<CrgSnapshots>> sp(o.sp_seeds);
  for (int k = 0; k < o.sp_seeds; ++k) {
    const fs::path f = out / "pops" / ("sp" + std::to_string(k) + ".safetensors");
    const fs::path fj = out / "pops" / ("sp" + std::to_string(k) + ".json");
    if (!fs::exists(fj)) {
      const auto s = std::chrono::steady_clock::now();
      std::vector<double> ret;
      auto snaps = TrainCrgPopulation(o, 1, 0.0, 100 + k, log, "sp" + std::to_string(k), &ret);
      SaveCrgSnapshots(f, snaps);
      stage_time("sp" + std::to_string(k), s);
      WriteAtomic(fj, json{{"self_play_final", ret[0]}, {"picked", snaps[0].picked},
                           {"seconds", timing["sp" + std::to_string(k)]}}.dump() + "\n");
    }
    sp[k] = LoadCrgSnapshots(f);
    pops["sp" + std::to_string(k)] = ReadJsonFile(fj);
  }
  std::vector<CrgSnapshots> mep;
  {
    const fs::path f = out / "pops" / "mep.safetensors", fj = out / "pops" / "mep.json";
    if (!fs::exists(fj)) {
      const auto s = std::chrono::steady_clock::now();
      std::vector<double> ret;
      auto snaps = TrainCrgPopulation(o, o.members, o.mep_alpha, 7, log, "mep", &ret);
      SaveCrgSnapshots(f, snaps);
      stage_time("mep", s);
      json picked = json::array();
      for (const CrgSnapshots& m : snaps) picked.push_back(m.picked);
      WriteAtomic(fj, json{{"self_play_final", ret}, {"picked", picked}, {"seconds", timing["mep"]}}.dump() + "\n");
    }
    mep = LoadCrgSnapshots(f);
    pops["mep"] = ReadJsonFile(fj);
  }
  const int pool_seeds = o.sp_seeds - o.sp_held_out;
  CrgPool fcp_pool, mep_pool, held_out;
  for (int k = 0; k < pool_seeds; ++k) fcp_pool.AddAll(o, sp[k]);
  for (int k = pool_seeds; k < o.sp_seeds; ++k) held_out.AddAll(o, sp[k]);
  mep_pool.AddAll(o, mep);
  CrgPool held_out_eval;  // mid and final of the held-out seeds
  for (int k = pool_seeds; k < o.sp_seeds; ++k) held_out_eval.Add(o, sp[k][0].mid), held_out_eval.Add(o, sp[k][0].final);
  // VAE.
  std::unique_ptr<CrgVae> vae;
  json vae_info;
  const bool need_vae = std::any_of(o.methods.begin(), o.methods.end(), [](const std::string& m) {
    return m == "gamma" || m == "goat" || m == "minimax";
  });
  if (need_vae) {
    const fs::path f = out / "vae.safetensors", fj = out / "vae.json";
    vae = std::make_unique<CrgVae>(o, 11);
    if (!fs::exists(fj)) {
      const auto s = std::chrono::steady_clock::now();
      CrgVaeBundle b = TrainCrgVae(o, mep_pool, held_out, 11, log);
      Rng rng(12);
      b.info["checks"] = CrgVaeChecks(o, *b.vae, mep_pool, rng);
      stage_time("vae", s);
      b.info["seconds"] = timing["vae"];
      nn::WriteSafetensors(f.string(), b.vae->State());
      WriteAtomic(fj, b.info.dump() + "\n");
    }
    vae->LoadState(nn::ReadSafetensors(f.string()).tensors);
    vae_info = ReadJsonFile(fj);
    log(CrgFmt("CRG VAE: epoch %.0f, val LL %.3f (marginal baseline %.3f), accuracy %.3f", vae_info["selected_epoch"].get<double>(),
            vae_info["validation"]["ll"].get<double>(), vae_info["marginal_baseline"]["validation_ll"].get<double>(),
            vae_info["validation"]["accuracy"].get<double>()) +
        CrgFmt(" (baseline %.3f); prior partners' self-play %.3f\n", vae_info["marginal_baseline"]["validation_accuracy"].get<double>(),
            vae_info["checks"]["prior_self_play"].get<double>()));
  }
  // Methods.
  json methods = json::object();
  for (const std::string& m : o.methods) {
    std::vector<double> avg, per_sum(11, 0.0);
    std::vector<std::vector<double>> per_seed;
    json runs = json::array();
    const int n = o.seeds;
    for (int k = 1; k <= n; ++k) {
      const fs::path dir = out / "coop" / m / ("seed" + std::to_string(k));
      const fs::path fj = dir / "result.json";
      if (!fs::exists(fj)) {
        fs::create_directories(dir);
        const auto s = std::chrono::steady_clock::now();
        std::map<std::string, nn::Tensor> actor;
        json r = TrainCrgCooperator(o, m, k, m == "fcp" ? &fcp_pool : m == "mep" ? &mep_pool : nullptr, vae.get(),
                                    &actor, log);
        nn::WriteSafetensors((dir / "actor.safetensors").string(), actor);
        auto net = CrgActorFrom(o, actor, true);
        CrgNetPlayer p(*net);
        r.update(ScoreCrgLearner(o, p, &held_out_eval, 1000 + k));
        r["seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - s).count();
        WriteAtomic(fj, r.dump() + "\n");
        log("CRG " + m + " seed " + std::to_string(k) + CrgFmt(": 11-heuristic average %.3f\n", r["average_score"].get<double>()));
      }
      json r = ReadJsonFile(fj);
      avg.push_back(r["average_score"].get<double>());
      per_seed.push_back(r["per_heuristic"].get<std::vector<double>>());
      r["seed"] = k;
      runs.push_back(r);
    }
    std::vector<double> per_mean(11), per_se(11);
    for (int h = 0; h < 11; ++h) {
      std::vector<double> v;
      for (const auto& p : per_seed) v.push_back(p[h]);
      const agents::Summary sv = agents::Summarize(v);
      per_mean[h] = sv.mean;
      per_se[h] = sv.stderr_;
    }
    const agents::Summary sa = agents::Summarize(avg);
    methods[m] = {{"average_score", sa.mean}, {"se", sa.stderr_}, {"seeds", avg}, {"per_heuristic", per_mean},
                  {"per_heuristic_se", per_se}, {"runs", runs}};
  }
  json result{{"game", "crg"}, {"variant", "brdiv_original"}, {"heuristic_numbering", "BRDiv"}, {"methods", methods},
              {"populations", pops}, {"seconds", std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()}};
  if (!vae_info.is_null()) {
    vae_info.erase("curve");
    result["vae"] = vae_info;
  }
  return result;
}

}  // namespace goat::training
