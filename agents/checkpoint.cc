#include "agents/checkpoint.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "agents/nn/heads.h"
#include "agents/nn/safetensors.h"
#include "game/check.h"
#include "game/encodings.h"

namespace goat::agents {

using namespace goat::overcooked;

ActorNetwork::ActorNetwork(const CheckpointConfig& c) : c_(c) {
  if (c.type == "recurrent" || c.type == "feedforward") {
    NetConfig nc{c.width, c.height, c.channels, c.hidden, c.outputs, c.type == "recurrent", 0.01f};
    nc.conv = c.conv;
    rnn_ = std::make_unique<RecurrentNet>(nc);
  } else if (c.type == "mlp") {
    mlp_ = std::make_unique<MlpPolicy>(c.channels, c.hidden, c.outputs);
  } else if (c.type == "latent") {
    if (c.z.empty()) throw InputError("a latent actor needs its z");
    latent_ = std::make_unique<LatentRecurrentActor>(c.channels, c.width, c.height, static_cast<int>(c.z.size()),
                                                     c.outputs, c.hidden, c.conv);
  } else {
    throw InputError("architecture.type '" + c.type + "' is unknown (recurrent, feedforward, mlp, latent)");
  }
}

nn::Module& ActorNetwork::module() {
  if (rnn_) return *rnn_;
  if (latent_) return *latent_;
  return *mlp_;
}

void ActorNetwork::Init(Rng& rng) {
  if (rnn_) rnn_->Init(rng);
  if (mlp_) mlp_->Init(rng);
  if (latent_) latent_->Init(rng);
}

void ActorNetwork::LatentStep(const nn::Tensor& obs, nn::Tensor& h, const float* masks, nn::Tensor& out) {
  GOAT_CHECK(latent_, "LatentStep on a network without a latent");
  const int B = obs.dim(0), Z = static_cast<int>(c_.z.size());
  side_.Resize({B, Z});
  for (int b = 0; b < B; ++b) std::copy(c_.z.begin(), c_.z.end(), side_.data() + static_cast<int64_t>(b) * Z);
  latent_->Step(obs, side_, h, masks, out);
}

std::string CheckpointConfigJson(const CheckpointConfig& c) {
  std::string out =
      "{\n  \"format\": \"goat-checkpoint\",\n  \"version\": 1,\n  \"architecture\": {\"type\": ";
  AppendJsonString(out, c.type);
  out += ", \"width\": " + std::to_string(c.width) + ", \"height\": " + std::to_string(c.height) +
         ", \"channels\": " + std::to_string(c.channels) +
         ", \"hidden\": " + std::to_string(c.hidden) +
         ", \"outputs\": " + std::to_string(c.outputs);
  if (c.type != "mlp")
    out += ", \"conv\": [" + std::to_string(c.conv[0]) + ", " + std::to_string(c.conv[1]) + ", " +
           std::to_string(c.conv[2]) + "]";
  if (c.type == "latent") out += ", \"z_dim\": " + std::to_string(c.z.size());
  out += "},\n  \"observation\": ";
  AppendJsonString(out, c.observation);
  out += ",\n  \"layout\": ";
  AppendJsonString(out, c.layout);
  out += ",\n  \"old_dynamics\": " + std::string(c.old_dynamics ? "true" : "false") +
         ",\n  \"horizon\": " + std::to_string(c.horizon) + ",\n  \"algorithm\": ";
  AppendJsonString(out, c.algorithm);
  out += ",\n  \"seed\": " + std::to_string(c.seed) + ",\n  \"steps\": " + std::to_string(c.steps);
  if (c.type == "latent") {
    out += ",\n  \"z\": [";
    for (size_t i = 0; i < c.z.size(); ++i) {
      char b[32];
      std::snprintf(b, sizeof b, "%s%.9g", i ? ", " : "", static_cast<double>(c.z[i]));
      out += b;
    }
    out += "]";
  }
  out += ",\n  \"metrics\": " + c.metrics_json + "\n}\n";
  return out;
}

CheckpointConfig ParseCheckpointConfig(const Value& v, const std::string& source) {
  auto fail = [&](const std::string& what) -> void { throw InputError(source + ": " + what); };
  if (!v.is_dict()) fail("config must be a JSON object");
  static const char* kKeys[] = {"format", "version",      "architecture", "observation",
                                "layout", "old_dynamics", "horizon",      "algorithm",
                                "seed",   "steps",        "metrics",      "z"};
  for (const auto& [k, val] : v.as_dict()) {
    bool ok = false;
    for (const char* key : kKeys) ok |= k == key;
    if (!ok) fail("unknown key \"" + k + "\"");
  }
  auto need = [&](const Value& d, const char* key) -> const Value& {
    const Value* x = d.Find(key);
    if (!x) fail(std::string("missing key \"") + key + "\"");
    return *x;
  };
  auto str = [&](const Value& d, const char* key) {
    const Value& x = need(d, key);
    if (!x.is_string()) fail(std::string("\"") + key + "\" must be a string");
    return x.as_string();
  };
  auto integer = [&](const Value& d, const char* key, int64_t lo, int64_t hi) {
    const Value& x = need(d, key);
    if (!x.is_int() || x.as_int() < lo || x.as_int() > hi)
      fail(std::string("\"") + key + "\" must be an integer in [" + std::to_string(lo) + ", " +
           std::to_string(hi) + "]");
    return x.as_int();
  };
  CheckpointConfig c;
  if (str(v, "format") != "goat-checkpoint") fail("\"format\" must be \"goat-checkpoint\"");
  if (integer(v, "version", 1, 1) != 1) fail("unsupported version");
  const Value& a = need(v, "architecture");
  if (!a.is_dict()) fail("\"architecture\" must be an object");
  for (const auto& [k, val] : a.as_dict())
    if (k != "type" && k != "width" && k != "height" && k != "channels" && k != "hidden" &&
        k != "outputs" && k != "conv" && k != "z_dim")
      fail("architecture: unknown key \"" + k + "\"");
  c.type = str(a, "type");
  c.width = static_cast<int>(integer(a, "width", 1, kMaxSide));
  c.height = static_cast<int>(integer(a, "height", 1, kMaxSide));
  c.channels = static_cast<int>(integer(a, "channels", 1, 1024));
  c.hidden = static_cast<int>(integer(a, "hidden", 1, 4096));
  c.outputs = static_cast<int>(integer(a, "outputs", 1, 4096));
  if (const Value* conv = a.Find("conv")) {  // absent: the paper's 32-64-32
    if (!conv->is_list() || conv->as_list().size() != 3)
      fail("architecture.conv must be a list of three channel counts");
    for (int i = 0; i < 3; ++i) {
      const Value& w = conv->as_list()[i];
      if (!w.is_int() || w.as_int() < 1 || w.as_int() > 1024)
        fail("architecture.conv entries must be integers from 1 to 1024");
      c.conv[i] = static_cast<int>(w.as_int());
    }
  }
  c.observation = str(v, "observation");
  if (c.observation != "lossless" && c.observation != "featurize")
    fail("\"observation\" must be lossless or featurize");
  if ((c.type == "mlp") != (c.observation == "featurize"))
    fail("an mlp actor reads featurize, a CNN actor lossless");
  if (c.observation == "lossless" && c.channels != 26)
    fail("a lossless actor has 26 input channels");
  if (c.outputs != kNumActions) fail("an Overcooked actor has 6 outputs");
  c.layout = str(v, "layout");
  const Value& od = need(v, "old_dynamics");
  if (!od.is_bool()) fail("\"old_dynamics\" must be true or false");
  c.old_dynamics = od.as_bool();
  c.horizon = static_cast<int>(integer(v, "horizon", 1, 1 << 30));
  c.algorithm = str(v, "algorithm");
  c.seed = integer(v, "seed", 0, INT64_MAX);
  c.steps = integer(v, "steps", 0, INT64_MAX);
  if (c.type == "latent") {
    const int64_t zd = integer(a, "z_dim", 1, 1024);
    const Value& z = need(v, "z");
    if (!z.is_list() || static_cast<int64_t>(z.as_list().size()) != zd)
      fail("\"z\" must be a list of architecture.z_dim numbers");
    for (const Value& x : z.as_list()) {
      if (!x.is_number()) fail("\"z\" must hold numbers");
      const double d = x.as_number();
      if (!std::isfinite(d)) fail("\"z\" must hold finite numbers");
      c.z.push_back(static_cast<float>(d));
    }
  } else if (v.Find("z") || a.Find("z_dim")) {
    fail("only a latent actor has \"z\" and architecture.z_dim");
  }
  const Value& m = need(v, "metrics");
  if (!m.is_dict()) fail("\"metrics\" must be an object");
  c.metrics_json = ToJson(m, true);
  return c;
}

void SaveCheckpoint(const std::string& dir, ActorNetwork& actor) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw InputError("cannot create checkpoint directory '" + dir + "': " + ec.message());
  std::map<std::string, nn::Tensor> tensors;
  for (auto& [name, t] : actor.module().State()) tensors["actor." + name] = t;
  nn::WriteSafetensors(dir + "/model.safetensors", tensors,
                       {{"format", "pt"}, {"goat", "checkpoint v1"}});
  std::string tmp = dir + "/config.json.tmp";
  {
    std::ofstream out(tmp);
    out << CheckpointConfigJson(actor.config());
    if (!out) throw InputError("cannot write '" + tmp + "'");
  }
  std::filesystem::rename(tmp, dir + "/config.json", ec);
  if (ec) throw InputError("cannot write '" + dir + "/config.json': " + ec.message());
}

std::unique_ptr<ActorNetwork> LoadCheckpoint(const std::string& dir) {
  std::string cfg_path = dir + "/config.json";
  std::ifstream in(cfg_path);
  if (!in) throw InputError("checkpoint '" + dir + "': cannot open config.json");
  std::stringstream ss;
  ss << in.rdbuf();
  CheckpointConfig c =
      ParseCheckpointConfig(ParseLiteral(ss.str(), Syntax::kJson, cfg_path), cfg_path);
  auto actor = std::make_unique<ActorNetwork>(c);
  nn::SafetensorsFile f = nn::ReadSafetensors(dir + "/model.safetensors");
  std::map<std::string, nn::Tensor> params;
  for (auto& [name, t] : f.tensors)
    if (name.rfind("actor.", 0) == 0) {
      params[name.substr(6)] = std::move(t);
    } else if (name.rfind("critic.", 0) != 0) {
      throw InputError(dir + "/model.safetensors: tensor '" + name +
                       "' is neither actor.* nor critic.*");
    }
  try {
    actor->module().LoadState(params);
  } catch (const InputError& e) {
    throw InputError(dir + "/model.safetensors does not fit the architecture in config.json (" +
                     c.type + ", " + std::to_string(c.width) + "x" + std::to_string(c.height) +
                     "): " + e.what());
  }
  return actor;
}

// ---------------------------------------------------------------------------------------------

NetworkAgent::NetworkAgent(std::shared_ptr<ActorNetwork> actor, std::string name,
                           bool greedy_actions)
    : actor_(std::move(actor)), name_(std::move(name)), greedy_(greedy_actions) {}

NetworkAgent::NetworkAgent(std::shared_ptr<SharedActor> actor, std::string name,
                           bool greedy_actions)
    : shared_(std::move(actor)), name_(std::move(name)), greedy_(greedy_actions) {}

SharedActor::SharedActor(std::unique_ptr<ActorNetwork> master) : master_(std::move(master)) {}

ActorNetwork& SharedActor::ForThisThread() {
  std::lock_guard<std::mutex> lock(mu_);
  auto& r = replicas_[std::this_thread::get_id()];
  if (!r) {
    r = std::make_unique<ActorNetwork>(master_->config());
    r->module().LoadState(master_->module().State());
  }
  return *r;
}

size_t SharedActor::replicas() const {
  std::lock_guard<std::mutex> lock(mu_);
  return replicas_.size();
}

std::shared_ptr<SharedActor> LoadSharedCheckpoint(const std::string& dir) {
  namespace fs = std::filesystem;
  struct Entry {
    std::weak_ptr<SharedActor> actor;
    fs::file_time_type model_time, config_time;
  };
  static std::mutex mu;
  static std::map<std::string, Entry> cache;
  std::error_code ec;
  const fs::path key = fs::weakly_canonical(dir, ec);
  const auto mt = fs::last_write_time(fs::path(dir) / "model.safetensors", ec);
  const auto ct = fs::last_write_time(fs::path(dir) / "config.json", ec);
  std::lock_guard<std::mutex> lock(mu);
  auto it = cache.find(key.string());
  if (it != cache.end() && it->second.model_time == mt && it->second.config_time == ct)
    if (auto a = it->second.actor.lock()) return a;
  auto a = std::make_shared<SharedActor>(LoadCheckpoint(dir));
  cache[key.string()] = Entry{a, mt, ct};
  return a;
}

void NetworkAgent::Reset(const Layout& layout, int seat) {
  const CheckpointConfig& c = Config();
  if (layout.name() != c.layout ||
      (c.type != "mlp" && (layout.width() != c.width || layout.height() != c.height)))
    throw InputError("agent '" + name_ + "' was trained on layout '" + c.layout + "' (" +
                     std::to_string(c.width) + "x" + std::to_string(c.height) +
                     ") and cannot play '" + layout.name() + "'");
  if (layout.num_players() != 2) throw InputError("network agents play 2-player layouts");
  layout_ = &layout;
  seat_ = seat;
  h_.Resize({1, c.hidden});
  h_.SetZero();
}

int NetworkAgent::Act(const State& s, Rng& rng) {
  GOAT_CHECK(layout_, "NetworkAgent::Act before Reset");
  const CheckpointConfig& c = Config();
  ActorNetwork& actor = Net();
  if (RecurrentNet* net = actor.recurrent()) {
    obs_.Resize({1, layout_->width(), layout_->height(), kLosslessChannels});
    EncodeLossless(*layout_, s, seat_, c.horizon, obs_.data());
    net->Step(obs_, h_, nullptr, out_);
  } else if (actor.latent()) {
    obs_.Resize({1, layout_->width(), layout_->height(), kLosslessChannels});
    EncodeLossless(*layout_, s, seat_, c.horizon, obs_.data());
    actor.LatentStep(obs_, h_, nullptr, out_);
  } else {
    // Featurize writes every player's vector; keep this seat's.
    std::vector<float> all(2 * static_cast<size_t>(FeaturizeSize(2)));
    Featurize(*layout_, s, FeatureMode::kDefault, all.data());
    obs_.Resize({1, FeaturizeSize(2)});
    std::copy(all.begin() + seat_ * FeaturizeSize(2), all.begin() + (seat_ + 1) * FeaturizeSize(2),
              obs_.data());
    out_ = actor.mlp()->Forward(obs_);
  }
  nn::MaskedLogSoftmax(out_, nullptr, logp_);
  return greedy_ ? nn::ArgMax(logp_.data(), kNumActions)
                 : nn::SampleCategorical(logp_.data(), kNumActions, rng);
}

}  // namespace goat::agents
