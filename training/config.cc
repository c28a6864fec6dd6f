#include "training/config.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "game/check.h"

namespace goat::training {
namespace {

using nlohmann::json;

[[noreturn]] void Fail(const std::string& source, const std::string& key, const std::string& what) {
  throw InputError(source + ": key '" + key + "': " + what);
}

std::string PresetDir() {
#ifdef GOAT_PRESET_DIR
  return GOAT_PRESET_DIR;
#else
  return "training/presets";
#endif
}

}  // namespace

std::vector<std::string> PresetNames() {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(PresetDir(), ec))
    // vae_*.json are the VAE's presets (training/vae.h), not MAPPO ones.
    if (e.path().extension() == ".json" && e.path().stem().string().rfind("vae_", 0) != 0)
      out.push_back(e.path().stem().string());
  std::sort(out.begin(), out.end());
  return out;
}

TrainConfig ParseTrainConfig(const std::string& text, const std::string& source) {
  json j = json::parse(text, nullptr, false);
  if (j.is_discarded()) throw InputError(source + ": not valid JSON");
  if (!j.is_object()) throw InputError(source + ": a preset must be a JSON object");
  TrainConfig c;
  c.name = source;
  auto num = [&](const std::string& k, const json& v, double lo, double hi) {
    if (!v.is_number()) Fail(source, k, "must be a number");
    double x = v.get<double>();
    if (!(x >= lo && x <= hi)) Fail(source, k, "must be from " + json(lo).dump() + " to " + json(hi).dump());
    return x;
  };
  auto integer = [&](const std::string& k, const json& v, int64_t lo, int64_t hi) {
    if (!v.is_number_integer()) Fail(source, k, "must be an integer");
    int64_t x = v.get<int64_t>();
    if (x < lo || x > hi) Fail(source, k, "must be an integer from " + std::to_string(lo) + " to " + std::to_string(hi));
    return x;
  };
  auto boolean = [&](const std::string& k, const json& v) {
    if (!v.is_boolean()) Fail(source, k, "must be true or false");
    return v.get<bool>();
  };
  for (const auto& [k, v] : j.items()) {
    if (k == "description") {
      if (!v.is_string()) Fail(source, k, "must be a string");
    } else if (k == "envs") {
      c.envs = static_cast<int>(integer(k, v, 1, 100000));
    } else if (k == "episode_length") {
      c.episode_length = static_cast<int>(integer(k, v, 1, 100000));
    } else if (k == "old_dynamics") {
      c.old_dynamics = boolean(k, v);
    } else if (k == "solo_envs") {
      c.solo_envs = static_cast<int>(integer(k, v, 0, 100000));
    } else if (k == "solo_partners") {
      if (!v.is_array() || v.empty()) Fail(source, k, "must be a non-empty array of scripted agents");
      c.solo_partners.clear();
      for (const auto& x : v) {
        if (!x.is_string() || x.get<std::string>().empty()) Fail(source, k, "must hold scripted agent names");
        c.solo_partners.push_back(x.get<std::string>());
      }
    } else if (k == "rollout_shards") {
      c.rollout_shards = static_cast<int>(integer(k, v, 0, 100000));
    } else if (k == "random_start") {
      c.random_start = boolean(k, v);
    } else if (k == "placement_bonus") {
      c.placement_bonus = num(k, v, 0, 1000);
    } else if (k == "shaping_horizon") {
      c.shaping_horizon = num(k, v, 1, 1e12);
    } else if (k == "env_steps") {
      c.env_steps = integer(k, v, 1, int64_t{1} << 50);
    } else if (k == "conv_channels") {
      if (!v.is_array() || v.size() != 3) Fail(source, k, "must be a list of three channel counts");
      c.conv_channels.clear();
      for (const auto& x : v) c.conv_channels.push_back(static_cast<int>(integer(k, x, 1, 1024)));
    } else if (k == "hidden") {
      c.hidden = static_cast<int>(integer(k, v, 1, 4096));
    } else if (k == "recurrent") {
      c.recurrent = boolean(k, v);
    } else if (k == "ppo_epochs") {
      c.ppo_epochs = static_cast<int>(integer(k, v, 1, 1000));
    } else if (k == "minibatches") {
      c.minibatches = static_cast<int>(integer(k, v, 1, 1000));
    } else if (k == "chunk_length") {
      c.chunk_length = static_cast<int>(integer(k, v, 1, 100000));
    } else if (k == "lr_actor") {
      c.lr_actor = num(k, v, 0, 1);
    } else if (k == "lr_critic") {
      c.lr_critic = num(k, v, 0, 1);
    } else if (k == "adam_eps") {
      c.adam_eps = num(k, v, 0, 1);
    } else if (k == "weight_decay") {
      c.weight_decay = num(k, v, 0, 1);
    } else if (k == "clip") {
      c.clip = num(k, v, 0, 10);
    } else if (k == "value_clip") {
      c.value_clip = num(k, v, 0, 1e6);
    } else if (k == "entropy_coef") {
      c.entropy_coef = num(k, v, 0, 10);
    } else if (k == "entropy_final") {
      c.entropy_final = num(k, v, 0, 10);
    } else if (k == "huber_delta") {
      c.huber_delta = num(k, v, 1e-6, 1e6);
    } else if (k == "max_grad_norm") {
      c.max_grad_norm = num(k, v, 0, 1e6);
    } else if (k == "gamma") {
      c.gamma = num(k, v, 0, 1);
    } else if (k == "gae_lambda") {
      c.gae_lambda = num(k, v, 0, 1);
    } else if (k == "value_norm") {
      c.value_norm = boolean(k, v);
    } else if (k == "matmul") {
      if (!v.is_string() || (v.get<std::string>() != "fp32" && v.get<std::string>() != "bf16"))
        Fail(source, k, "must be \"fp32\" or \"bf16\"");
      c.matmul = v.get<std::string>();
    } else if (k == "policy_id_planes") {
      c.policy_id_planes = boolean(k, v);
    } else if (k == "log_interval") {
      c.log_interval = static_cast<int>(integer(k, v, 1, 1000000));
    } else if (k == "checkpoint_interval") {
      c.checkpoint_interval = static_cast<int>(integer(k, v, 1, 1000000));
    } else if (k == "eval_interval") {
      c.eval_interval = static_cast<int>(integer(k, v, 1, 1000000));
    } else if (k == "eval_episodes") {
      c.eval_episodes = static_cast<int>(integer(k, v, 0, 1000000));
    } else if (k == "threads") {
      c.threads = static_cast<int>(integer(k, v, 1, 256));
    } else {
      Fail(source, k, "unknown key");
    }
  }
  try {
    ValidateShards(c);
  } catch (const InputError&) {
    Fail(source, "rollout_shards", "must divide envs (" + std::to_string(c.envs) + ")");
  }
  if (c.episode_length % c.chunk_length != 0)
    Fail(source, "chunk_length", "must divide episode_length (" + std::to_string(c.episode_length) + ")");
  return c;
}

void ValidateShards(const TrainConfig& c) {
  if (c.rollout_shards < 0) throw InputError("rollout_shards must be >= 0");
  if (c.rollout_shards > 0 && c.envs % c.rollout_shards != 0)
    throw InputError("rollout_shards " + std::to_string(c.rollout_shards) + " must divide envs (" +
                     std::to_string(c.envs) + ")");
}

TrainConfig LoadTrainConfig(const std::string& name_or_path) {
  namespace fs = std::filesystem;
  std::string path = name_or_path;
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) {
    path = PresetDir() + "/" + name_or_path + ".json";
    if (name_or_path.find('/') != std::string::npos || !fs::is_regular_file(path, ec)) {
      std::string known;
      for (const auto& n : PresetNames()) known += (known.empty() ? "" : ", ") + n;
      throw InputError("unknown preset '" + name_or_path + "' (bundled: " + known + "; or a JSON file)");
    }
  }
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  TrainConfig c = ParseTrainConfig(ss.str(), path);
  c.name = name_or_path;
  return c;
}

std::string TrainConfigJson(const TrainConfig& c) {
  json j = {{"envs", c.envs},
            {"episode_length", c.episode_length},
            {"old_dynamics", c.old_dynamics},
            {"random_start", c.random_start},
            {"placement_bonus", c.placement_bonus},
            {"shaping_horizon", c.shaping_horizon},
            {"env_steps", c.env_steps},
            {"conv_channels", c.conv_channels},
            {"hidden", c.hidden},
            {"recurrent", c.recurrent},
            {"ppo_epochs", c.ppo_epochs},
            {"minibatches", c.minibatches},
            {"chunk_length", c.chunk_length},
            {"lr_actor", c.lr_actor},
            {"lr_critic", c.lr_critic},
            {"adam_eps", c.adam_eps},
            {"weight_decay", c.weight_decay},
            {"clip", c.clip},
            {"value_clip", c.value_clip},
            {"entropy_coef", c.entropy_coef},
            {"huber_delta", c.huber_delta},
            {"max_grad_norm", c.max_grad_norm},
            {"gamma", c.gamma},
            {"gae_lambda", c.gae_lambda},
            {"value_norm", c.value_norm},
            {"matmul", c.matmul},
            {"policy_id_planes", c.policy_id_planes},
            {"log_interval", c.log_interval},
            {"checkpoint_interval", c.checkpoint_interval},
            {"eval_interval", c.eval_interval},
            {"eval_episodes", c.eval_episodes},
            {"threads", c.threads}};
  if (c.entropy_final) j["entropy_final"] = *c.entropy_final;
  if (c.rollout_shards > 0) j["rollout_shards"] = c.rollout_shards;
  if (c.solo_envs > 0) {
    j["solo_envs"] = c.solo_envs;
    j["solo_partners"] = c.solo_partners;
  }
  return j.dump(2);
}

double TrainConfig::EntropyCoefAt(double progress) const {
  const double end = entropy_final.value_or(entropy_coef);
  return entropy_coef + (end - entropy_coef) * std::clamp(progress, 0.0, 1.0);
}

}  // namespace goat::training
