#include "training/vae.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>

#include "agents/checkpoint.h"
#include "agents/nn/heads.h"
#include "agents/nn/optim.h"
#include "agents/nn/safetensors.h"
#include "game/check.h"
#include "game/encodings.h"
#include "game/env.h"
#include "game/files.h"
#include "training/rollout.h"

namespace goat::training {
namespace fs = std::filesystem;
namespace ov = goat::overcooked;
using nlohmann::json;

#ifndef GOAT_PRESET_DIR
#define GOAT_PRESET_DIR "training/presets"
#endif

// ---- Config --------------------------------------------------------------------------------------

namespace {

[[noreturn]] void BadKey(const std::string& source, const std::string& key, const std::string& what) {
  throw InputError(source + ": \"" + key + "\" " + what);
}

double Num(const std::string& src, const std::string& k, const json& v, double lo, double hi) {
  if (!v.is_number()) BadKey(src, k, "must be a number");
  const double x = v.get<double>();
  if (!(x >= lo && x <= hi)) BadKey(src, k, "must be from " + json(lo).dump() + " to " + json(hi).dump());
  return x;
}
int Int(const std::string& src, const std::string& k, const json& v, int lo, int hi) {
  if (!v.is_number_integer()) BadKey(src, k, "must be an integer");
  return static_cast<int>(Num(src, k, v, lo, hi));
}

VaeConfig ParseVaeConfig(const std::string& text, const std::string& src) {
  const json j = json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) throw InputError(src + ": not a JSON object");
  VaeConfig c;
  c.name = src;
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string& k = it.key();
    const json& v = it.value();
    if (k == "description") {
    } else if (k == "hidden") {
      c.hidden = Int(src, k, v, 1, 4096);
    } else if (k == "z_dim") {
      c.z_dim = Int(src, k, v, 1, 1024);
    } else if (k == "conv") {
      if (!v.is_array() || v.size() != 3) BadKey(src, k, "must be three channel counts");
      for (int i = 0; i < 3; ++i) c.conv[i] = Int(src, k, v[i], 1, 1024);
    } else if (k == "episodes_per_pair") {
      c.episodes_per_pair = Int(src, k, v, 1, 1000000);
    } else if (k == "test_episodes_per_pair") {
      c.test_episodes_per_pair = Int(src, k, v, 0, 1000000);
    } else if (k == "episode_length") {
      c.episode_length = Int(src, k, v, 1, 100000);
    } else if (k == "envs") {
      c.envs = Int(src, k, v, 1, 100000);
    } else if (k == "epochs") {
      c.epochs = Int(src, k, v, 1, 1000000);
    } else if (k == "batch") {
      c.batch = Int(src, k, v, 1, 1000000);
    } else if (k == "chunk") {
      c.chunk = Int(src, k, v, 1, 100000);
    } else if (k == "lr") {
      c.lr = Num(src, k, v, 0, 1);
    } else if (k == "adam_eps") {
      c.adam_eps = Num(src, k, v, 0, 1);
    } else if (k == "weight_decay") {
      c.weight_decay = Num(src, k, v, 0, 1);
    } else if (k == "beta_start") {
      c.beta_start = Num(src, k, v, 0, 1000);
    } else if (k == "beta_end") {
      c.beta_end = Num(src, k, v, 0, 1000);
    } else if (k == "val_fraction") {
      c.val_fraction = Num(src, k, v, 0.001, 0.9);
    } else if (k == "test_interval") {
      c.test_interval = Int(src, k, v, 1, 1000000);
    } else if (k == "checkpoint_interval") {
      c.checkpoint_interval = Int(src, k, v, 1, 1000000);
    } else if (k == "kappas") {
      if (!v.is_array() || v.empty()) BadKey(src, k, "must be a non-empty array of numbers");
      c.kappas.clear();
      for (const json& x : v) c.kappas.push_back(Num(src, k, x, 1e-9, 1e9));
      std::sort(c.kappas.begin(), c.kappas.end());
    } else if (k == "threads") {
      c.threads = Int(src, k, v, 1, 256);
    } else {
      BadKey(src, k, "is not a VAE setting");
    }
  }
  if (c.chunk > c.episode_length) BadKey(src, "chunk", "must not exceed episode_length");
  return c;
}

}  // namespace

VaeConfig LoadVaeConfig(const std::string& name_or_path) {
  const fs::path preset = fs::path(GOAT_PRESET_DIR) / (name_or_path + ".json");
  if (name_or_path.find('/') == std::string::npos && name_or_path.find(".json") == std::string::npos) {
    if (!fs::exists(preset)) throw InputError("no VAE preset named " + name_or_path + " (vae_paper, vae_fast, vae_smoke)");
    VaeConfig c = ParseVaeConfig(ReadAll(preset.string()), preset.string());
    c.name = name_or_path;
    return c;
  }
  if (!fs::exists(name_or_path)) throw InputError(name_or_path + ": no such VAE config file");
  return ParseVaeConfig(ReadAll(name_or_path), name_or_path);
}

std::string VaeConfigJson(const VaeConfig& c) {
  return json{{"hidden", c.hidden},
              {"z_dim", c.z_dim},
              {"conv", c.conv},
              {"episodes_per_pair", c.episodes_per_pair},
              {"test_episodes_per_pair", c.test_episodes_per_pair},
              {"episode_length", c.episode_length},
              {"envs", c.envs},
              {"epochs", c.epochs},
              {"batch", c.batch},
              {"chunk", c.chunk},
              {"lr", c.lr},
              {"adam_eps", c.adam_eps},
              {"weight_decay", c.weight_decay},
              {"beta_start", c.beta_start},
              {"beta_end", c.beta_end},
              {"val_fraction", c.val_fraction},
              {"test_interval", c.test_interval},
              {"checkpoint_interval", c.checkpoint_interval},
              {"kappas", c.kappas},
              {"threads", c.threads}}
      .dump(2);
}

// ---- Dataset -------------------------------------------------------------------------------------

VaeDataset CollectVaeDataset(const ov::Layout& layout, int horizon,
                             const std::vector<std::shared_ptr<PartnerPolicy>>& training,
                             const std::vector<std::shared_ptr<PartnerPolicy>>& held_out, const VaeConfig& c,
                             uint64_t seed, ThreadPool* pool) {
  if (training.empty()) throw InputError("VAE dataset: no training members");
  VaeDataset d;
  d.layout = layout.name();
  d.old_dynamics = layout.old_dynamics();
  d.horizon = horizon;
  std::vector<PartnerPolicy*> partners;
  for (const auto& p : training) {
    d.members.push_back(p->name());
    partners.push_back(p.get());
  }
  for (const auto& p : held_out) {
    d.members.push_back(p->name());
    partners.push_back(p.get());
  }
  struct Job {
    int a, b;
    bool test;
  };
  std::vector<Job> jobs;
  const int M = static_cast<int>(training.size()), H = static_cast<int>(held_out.size());
  for (int i = 0; i < M; ++i)
    for (int j = 0; j < M; ++j)
      for (int r = 0; r < c.episodes_per_pair; ++r) jobs.push_back({i, j, false});
  for (int i = 0; i < H; ++i)
    for (int j = 0; j < H; ++j)
      for (int r = 0; r < c.test_episodes_per_pair; ++r) jobs.push_back({M + i, M + j, true});
  const int E = std::min<int>(c.envs, static_cast<int>(jobs.size()));
  RolloutEngine engine(layout, E, horizon, pool);
  RolloutOptions ro;
  ro.record_actions = true;
  ro.recurrent = false;
  for (size_t first = 0, block = 0; first < jobs.size(); first += E, ++block) {
    EpisodePlan plan;
    plan.seats.resize(E);
    for (int e = 0; e < E; ++e) {
      const Job& job = jobs[std::min(first + e, jobs.size() - 1)];  // the last block repeats its last job
      plan.seats[e] = {job.a, job.b};
    }
    Rng rng = Rng(seed).Fork(block);
    const RolloutResult r = engine.Run(plan, partners, nullptr, nullptr, ro, rng);
    for (int e = 0; e < E && first + e < jobs.size(); ++e) {
      VaeEpisode ep;
      ep.first = jobs[first + e].a;
      ep.second = jobs[first + e].b;
      ep.actions.resize(static_cast<size_t>(horizon) * 2);
      for (int t = 0; t < horizon; ++t)
        for (int s = 0; s < 2; ++s)
          ep.actions[t * 2 + s] = r.actions[(static_cast<size_t>(t) * E + e) * 2 + s];
      (jobs[first + e].test ? d.test : d.train).push_back(std::move(ep));
    }
  }
  return d;
}

namespace {
constexpr char kMagic[] = "GOATVAE1\n";
}

void SaveVaeDataset(const fs::path& file, const VaeDataset& d) {
  const json header = {{"layout", d.layout}, {"old_dynamics", d.old_dynamics}, {"horizon", d.horizon},
                       {"members", d.members}, {"train", d.train.size()},     {"test", d.test.size()}};
  std::string out(kMagic);
  const std::string h = header.dump();
  const uint64_t n = h.size();
  out.append(reinterpret_cast<const char*>(&n), sizeof n);
  out += h;
  for (const auto* part : {&d.train, &d.test})
    for (const VaeEpisode& e : *part) {
      GOAT_CHECK(static_cast<int>(e.actions.size()) == 2 * d.horizon, "VAE dataset: episode length");
      out.append(reinterpret_cast<const char*>(&e.first), sizeof e.first);
      out.append(reinterpret_cast<const char*>(&e.second), sizeof e.second);
      out.append(reinterpret_cast<const char*>(e.actions.data()), e.actions.size());
    }
  WriteAtomic(file, out);
}

VaeDataset LoadVaeDataset(const fs::path& file) {
  const std::string in = ReadAll(file.string());
  const std::string where = file.string() + ": ";
  const size_t m = sizeof kMagic - 1;
  if (in.size() < m + 8 || in.compare(0, m, kMagic) != 0) throw InputError(where + "not a VAE dataset");
  uint64_t n;
  std::memcpy(&n, in.data() + m, sizeof n);
  if (n > in.size() - m - 8) throw InputError(where + "truncated header");
  const json h = json::parse(in.substr(m + 8, n), nullptr, false);
  if (h.is_discarded() || !h.contains("horizon") || !h.contains("members")) throw InputError(where + "bad header");
  VaeDataset d;
  d.layout = h.at("layout").get<std::string>();
  d.old_dynamics = h.at("old_dynamics").get<bool>();
  d.horizon = h.at("horizon").get<int>();
  d.members = h.at("members").get<std::vector<std::string>>();
  const size_t train = h.at("train").get<size_t>(), test = h.at("test").get<size_t>();
  const size_t per = 8 + 2 * static_cast<size_t>(d.horizon);
  size_t pos = m + 8 + n;
  if (d.horizon <= 0 || in.size() - pos != (train + test) * per)
    throw InputError(where + "size does not match its header (truncated?)");
  for (size_t i = 0; i < train + test; ++i) {
    VaeEpisode e;
    std::memcpy(&e.first, in.data() + pos, 4);
    std::memcpy(&e.second, in.data() + pos + 4, 4);
    const int nm = static_cast<int>(d.members.size());
    if (e.first < 0 || e.first >= nm || e.second < 0 || e.second >= nm)
      throw InputError(where + "episode " + std::to_string(i) + " names no member");
    e.actions.assign(in.begin() + static_cast<std::ptrdiff_t>(pos + 8),
                     in.begin() + static_cast<std::ptrdiff_t>(pos + per));
    for (uint8_t a : e.actions)
      if (a > 5) throw InputError(where + "episode " + std::to_string(i) + " holds an action out of range");
    pos += per;
    (i < train ? d.train : d.test).push_back(std::move(e));
  }
  return d;
}

void EncodeEpisodeChunk(const ov::Layout& layout, int horizon, const VaeEpisode& e, int offset, int L, float* out,
                        int* actions_out) {
  if (offset < 0 || L < 1 || offset + L > horizon || static_cast<int>(e.actions.size()) < 2 * horizon)
    throw InputError("VAE: chunk [" + std::to_string(offset) + ", " + std::to_string(offset + L) +
                     ") lies outside the " + std::to_string(horizon) + "-step episode");
  ov::Env env(layout, horizon);
  const size_t size = ov::LosslessSize(layout);
  for (int t = 0; t < offset + L; ++t) {
    if (t >= offset) {
      ov::EncodeLosslessBoth(layout, env.state(), horizon, out + static_cast<size_t>(t - offset) * 2 * size);
      for (int s = 0; s < 2; ++s) actions_out[(t - offset) * 2 + s] = e.actions[t * 2 + s];
    }
    env.Step(e.actions.data() + 2 * t);
  }
}

// ---- Model ---------------------------------------------------------------------------------------

VaeModel::VaeModel(const VaeConfig& c, int width, int height)
    : z_dim_(c.z_dim), width_(width), height_(height) {
  const int C = static_cast<int>(ov::kLosslessChannels);
  encoder_ = std::make_unique<agents::LatentRecurrentActor>(C, width, height, 6, c.z_dim, c.hidden, c.conv);
  decoder_ = std::make_unique<agents::LatentRecurrentActor>(C, width, height, c.z_dim, 6, c.hidden, c.conv);
  AddModule("encoder", *encoder_);
  AddModule("decoder", *decoder_);
  log_sigma_ = &AddParameter("log_sigma", {c.z_dim});
}

void VaeModel::Init(Rng& rng) {
  encoder_->Init(rng);
  decoder_->Init(rng);
  log_sigma_->value.SetZero();
  log_sigma_->Touch();
}

namespace {

// Sequences of L steps in obs rows t·B + b: the encoder's μ for each b (its last step).
const nn::Tensor& EncoderOut(VaeModel& m, const nn::Tensor& obs, const std::vector<int>& actions, int L,
                             nn::Tensor& side) {
  const int N = obs.dim(0);
  side.Resize({N, 6});
  side.SetZero();
  for (int n = 0; n < N; ++n) side.data()[static_cast<int64_t>(n) * 6 + actions[n]] = 1.f;
  return m.encoder().ForwardSequence(obs, side, L, nullptr);
}

}  // namespace

std::vector<std::vector<float>> VaeEncode(VaeModel& m, const nn::Tensor& obs, const std::vector<int>& actions, int L) {
  nn::Tensor side;
  const nn::Tensor& eo = EncoderOut(m, obs, actions, L, side);
  const int B = obs.dim(0) / L, Z = m.z_dim();
  std::vector<std::vector<float>> mu(B, std::vector<float>(Z));
  for (int b = 0; b < B; ++b)
    std::copy_n(eo.data() + (static_cast<int64_t>(L - 1) * B + b) * Z, Z, mu[b].data());
  return mu;
}

VaeBatchStats VaeForwardBackward(VaeModel& m, const nn::Tensor& obs, const std::vector<int>& actions, int L,
                                 double beta, bool train, Rng& rng) {
  const int N = obs.dim(0);
  GOAT_CHECK(L > 0 && N % L == 0 && static_cast<int>(actions.size()) == N, "VaeForwardBackward: shapes");
  const int B = N / L, Z = m.z_dim();
  nn::Tensor side_e, side_d, d_logits, d_side, d_eo;
  const nn::Tensor& eo = EncoderOut(m, obs, actions, L, side_e);
  std::vector<double> mu(static_cast<size_t>(B) * Z), xi(static_cast<size_t>(B) * Z, 0.0);
  std::vector<double> sigma(Z), log_sigma(Z);
  for (int d = 0; d < Z; ++d) {
    log_sigma[d] = m.log_sigma().value.data()[d];
    sigma[d] = std::exp(log_sigma[d]);
  }
  side_d.Resize({N, Z});
  for (int b = 0; b < B; ++b)
    for (int d = 0; d < Z; ++d) {
      const size_t i = static_cast<size_t>(b) * Z + d;
      mu[i] = eo.data()[(static_cast<int64_t>(L - 1) * B + b) * Z + d];
      if (train) xi[i] = nn::StandardNormal(rng);
    }
  for (int t = 0; t < L; ++t)
    for (int b = 0; b < B; ++b)
      for (int d = 0; d < Z; ++d) {
        const size_t i = static_cast<size_t>(b) * Z + d;
        side_d.data()[(static_cast<int64_t>(t) * B + b) * Z + d] = static_cast<float>(mu[i] + sigma[d] * xi[i]);
      }
  const nn::Tensor& logits = m.decoder().ForwardSequence(obs, side_d, L, nullptr);
  VaeBatchStats st;
  if (train) d_logits.Resize({N, 6});
  double ll = 0, ent = 0;
  int64_t hits = 0, non_stay = 0, non_stay_hits = 0;
  for (int n = 0; n < N; ++n) {
    const float* l = logits.data() + static_cast<int64_t>(n) * 6;
    const float mx = *std::max_element(l, l + 6);
    double z = 0;
    for (int a = 0; a < 6; ++a) z += std::exp(static_cast<double>(l[a] - mx));
    const double lz = std::log(z) + mx;
    const int a = actions[n];
    ll += l[a] - lz;
    int arg = 0;
    for (int k = 1; k < 6; ++k)
      if (l[k] > l[arg]) arg = k;
    hits += arg == a;
    if (a != 4) {  // STAY
      ++non_stay;
      non_stay_hits += arg == a;
    }
    for (int k = 0; k < 6; ++k) {
      const double p = std::exp(l[k] - lz);
      ent -= p * (l[k] - lz);
      if (train) d_logits.data()[static_cast<int64_t>(n) * 6 + k] = static_cast<float>((p - (k == a)) / B);
    }
  }
  double kl = 0;
  for (int b = 0; b < B; ++b)
    for (int d = 0; d < Z; ++d) {
      const double u = mu[static_cast<size_t>(b) * Z + d];
      kl += 0.5 * (u * u + sigma[d] * sigma[d] - 1.0 - 2.0 * log_sigma[d]);
    }
  st.ll = ll / B;
  st.kl = kl / B;
  st.loss = -st.ll + beta * st.kl;
  st.steps = N;
  st.non_stay = non_stay;
  st.accuracy = static_cast<double>(hits) / N;
  st.accuracy_no_stay = non_stay ? static_cast<double>(non_stay_hits) / non_stay : 0.0;
  st.entropy = ent / N;
  if (!train) return st;
  m.decoder().BackwardSequence(d_logits, &d_side);
  d_eo.Resize({N, Z});
  d_eo.SetZero();
  float* dls = m.log_sigma().grad.data();
  for (int b = 0; b < B; ++b)
    for (int d = 0; d < Z; ++d) {
      double dz = 0;
      for (int t = 0; t < L; ++t) dz += d_side.data()[(static_cast<int64_t>(t) * B + b) * Z + d];
      const size_t i = static_cast<size_t>(b) * Z + d;
      d_eo.data()[(static_cast<int64_t>(L - 1) * B + b) * Z + d] = static_cast<float>(dz + beta * mu[i] / B);
      dls[d] += static_cast<float>(dz * sigma[d] * xi[i] + beta * (sigma[d] * sigma[d] - 1.0) / B);
    }
  m.encoder().BackwardSequence(d_eo);
  return st;
}

// ---- Training ------------------------------------------------------------------------------------

namespace {

struct VaeInfo {
  VaeConfig config;
  uint64_t seed = 1;
  std::string layout;
  bool old_dynamics = true;
  int horizon = 400;
};

VaeInfo ReadInfo(const fs::path& dir) {
  const fs::path file = dir / "vae.json";
  if (!fs::exists(file)) throw InputError(dir.string() + ": not a VAE directory (no vae.json)");
  const json j = json::parse(ReadAll(file.string()), nullptr, false);
  if (j.is_discarded() || !j.contains("config")) throw InputError(file.string() + ": not a VAE description");
  VaeInfo v;
  v.config = ParseVaeConfig(j["config"].dump(), file.string());
  if (j.contains("preset") && j.at("preset").is_string()) v.config.name = j.at("preset").get<std::string>();
  v.seed = j.at("seed").get<uint64_t>();
  v.layout = j.at("layout").get<std::string>();
  v.old_dynamics = j.at("old_dynamics").get<bool>();
  v.horizon = j.at("horizon").get<int>();
  return v;
}

// One minibatch of episodes (both seats each) as time-major sequences.
void Assemble(const ov::Layout& layout, int horizon, const std::vector<const VaeEpisode*>& eps,
              const std::vector<int>& offsets, int L, ThreadPool* pool, nn::Tensor& obs, std::vector<int>& actions) {
  const int K = static_cast<int>(eps.size()), B = 2 * K;
  const size_t size = ov::LosslessSize(layout);
  obs.Resize({L * B, layout.width(), layout.height(), static_cast<int>(ov::kLosslessChannels)});
  actions.assign(static_cast<size_t>(L) * B, 0);
  auto one = [&](int k) {
    std::vector<float> chunk(static_cast<size_t>(L) * 2 * size);
    std::vector<int> acts(static_cast<size_t>(L) * 2);
    EncodeEpisodeChunk(layout, horizon, *eps[k], offsets[k], L, chunk.data(), acts.data());
    for (int t = 0; t < L; ++t)
      for (int s = 0; s < 2; ++s) {
        const int64_t row = static_cast<int64_t>(t) * B + 2 * k + s;
        std::copy_n(chunk.data() + (static_cast<size_t>(t) * 2 + s) * size, size, obs.data() + row * size);
        actions[row] = acts[t * 2 + s];
      }
  };
  if (pool && pool->num_threads() > 1) {
    const int T = pool->num_threads();
    pool->ParallelFor(T, [&](int c) {
      for (int k = c; k < K; k += T) one(k);
    });
  } else {
    for (int k = 0; k < K; ++k) one(k);
  }
}

struct SplitStats {
  double ll = 0, kl = 0, accuracy = 0, accuracy_no_stay = 0, entropy = 0;
  json Json() const {
    return {{"ll", ll}, {"kl", kl}, {"accuracy", accuracy}, {"accuracy_no_stay", accuracy_no_stay}, {"entropy", entropy}};
  }
};

// LL / KL per sequence and accuracies per step over a set of episodes, z = μ, fixed offsets.
SplitStats Evaluate(VaeModel& m, const ov::Layout& layout, int horizon, const std::vector<const VaeEpisode*>& eps,
                    const std::vector<int>& offsets, const VaeConfig& c, ThreadPool* pool) {
  SplitStats s;
  if (eps.empty()) return s;
  double seqs = 0, steps = 0, non_stay = 0, acc_ns = 0;
  nn::Tensor obs;
  std::vector<int> actions;
  Rng unused(0);
  for (size_t i = 0; i < eps.size(); i += c.batch) {
    const size_t n = std::min<size_t>(c.batch, eps.size() - i);
    std::vector<const VaeEpisode*> part(eps.begin() + i, eps.begin() + i + n);
    std::vector<int> off(offsets.begin() + i, offsets.begin() + i + n);
    Assemble(layout, horizon, part, off, c.chunk, pool, obs, actions);
    const VaeBatchStats b = VaeForwardBackward(m, obs, actions, c.chunk, 0.0, false, unused);
    const double B = 2.0 * n;
    s.ll += b.ll * B;
    s.kl += b.kl * B;
    s.accuracy += b.accuracy * b.steps;
    s.entropy += b.entropy * b.steps;
    acc_ns += b.accuracy_no_stay * b.non_stay;
    seqs += B;
    steps += b.steps;
    non_stay += b.non_stay;
  }
  s.ll /= seqs;
  s.kl /= seqs;
  s.accuracy /= steps;
  s.entropy /= steps;
  s.accuracy_no_stay = non_stay > 0 ? acc_ns / non_stay : 0;
  return s;
}

std::string EpochName(int epoch) {
  char b[32];
  std::snprintf(b, sizeof b, "ep_%04d", epoch);
  return b;
}

std::string KappaKey(double k) {
  std::ostringstream o;
  o << k;
  return o.str();
}

void SaveModelFiles(const std::string& dir, VaeModel& m, const VaeInfo& info, int epoch) {
  fs::create_directories(dir);
  nn::WriteSafetensors(dir + "/vae.safetensors", m.State(), {});
  const json cfg = {{"type", "vae"},
                    {"layout", info.layout},
                    {"old_dynamics", info.old_dynamics},
                    {"horizon", info.horizon},
                    {"width", m.width()},
                    {"height", m.height()},
                    {"epoch", epoch},
                    {"config", json::parse(VaeConfigJson(info.config))}};
  WriteAtomic(fs::path(dir) / "config.json", cfg.dump(2) + "\n");
}

}  // namespace

void CreateVae(const fs::path& dir, const Population& population, const Population* test_population,
               const VaeConfig& c, uint64_t seed, const std::function<void(const std::string&)>& log) {
  if (fs::exists(dir / "vae.json")) throw InputError(dir.string() + " already holds a VAE; use another --out");
  const auto training = PopulationPartners(population, "pool");
  auto held_out = PopulationPartners(population, "held_out");
  std::vector<const PopulationMember*> held_members = population.WithRole("held_out");
  if (test_population) {
    if (test_population->layout != population.layout)
      throw InputError(test_population->dir.string() + ": layout " + test_population->layout + ", the population's is " +
                       population.layout);
    for (auto& p : PopulationPartners(*test_population, "held_out")) held_out.push_back(p);
    for (const auto* m : test_population->WithRole("held_out")) held_members.push_back(m);
  }
  if (training.empty()) throw InputError(population.dir.string() + ": no pool members to learn from");
  // The members' checkpoints say which dynamics they were trained with; all must agree.
  const bool old = agents::LoadCheckpoint(population.AgentDir(*population.WithRole("pool")[0]))->config().old_dynamics;
  auto check = [&](const Population& p) {
    for (const PopulationMember& m : p.members)
      if (agents::LoadCheckpoint(p.AgentDir(m))->config().old_dynamics != old)
        throw InputError(p.AgentDir(m) + ": trained with other cooking dynamics than the population's first member");
  };
  check(population);
  if (test_population) check(*test_population);
  const ov::Layout layout = ov::Layout::Load(population.layout, ov::LayoutOptions{old});
  ThreadPool pool(std::max(1, c.threads));
  if (log)
    log("collecting " + std::to_string(training.size() * training.size() * c.episodes_per_pair) + " training and " +
        std::to_string(held_out.size() * held_out.size() * c.test_episodes_per_pair) + " held-out episodes\n");
  const VaeDataset d = CollectVaeDataset(layout, c.episode_length, training, held_out, c, seed, &pool);
  fs::create_directories(dir);
  SaveVaeDataset(dir / "dataset.bin", d);
  json members = json::array();
  for (const auto* m : population.WithRole("pool")) members.push_back(m->name);
  json test_members = json::array();
  for (const auto* m : held_members) test_members.push_back(m->name);
  const json j = {{"preset", c.name},
                  {"seed", seed},
                  {"layout", population.layout},
                  {"old_dynamics", old},
                  {"horizon", c.episode_length},
                  {"population", fs::absolute(population.dir).string()},
                  {"training_members", members},
                  {"held_out_members", test_members},
                  {"train_episodes", d.train.size()},
                  {"test_episodes", d.test.size()},
                  {"dataset_digest", FileDigest(dir / "dataset.bin")},
                  {"config", json::parse(VaeConfigJson(c))}};
  WriteAtomic(dir / "vae.json", j.dump(2) + "\n");
}

void RebuildVaeDataset(const fs::path& dir, const Population& population, const Population* test_population,
                       const std::function<void(const std::string&)>& log) {
  const fs::path info_file = dir / "vae.json";
  const json info = json::parse(ReadAll(info_file.string()), nullptr, false);
  if (info.is_discarded() || !info.contains("config") || !info.contains("seed"))
    throw InputError(info_file.string() + ": not a VAE description");
  VaeConfig c = ParseVaeConfig(info["config"].dump(), info_file.string());
  const fs::path tmp = dir.string() + ".rebuild";
  fs::remove_all(tmp);
  if (log) log("rebuilding the VAE's dataset (not kept in the tree) from its populations\n");
  CreateVae(tmp, population, test_population, c, info["seed"].get<uint64_t>(), log);
  const json fresh = json::parse(ReadAll((tmp / "vae.json").string()));
  if (info.contains("dataset_digest") && fresh["dataset_digest"] != info["dataset_digest"]) {
    fs::remove_all(tmp);
    throw InputError(dir.string() + ": the rebuilt dataset differs from the one the VAE was trained on (digest " +
                     fresh["dataset_digest"].get<std::string>() + ", recorded " +
                     info["dataset_digest"].get<std::string>() + ")");
  }
  fs::rename(tmp / "dataset.bin", dir / "dataset.bin");
  fs::remove_all(tmp);
}

json TrainVae(const fs::path& dir, const VaeTrainOptions& o) {
  const VaeInfo info = ReadInfo(dir);
  const VaeConfig& c = info.config;
  const VaeDataset data = LoadVaeDataset(dir / "dataset.bin");
  const ov::Layout layout = ov::Layout::Load(info.layout, ov::LayoutOptions{info.old_dynamics});
  if (data.horizon < c.chunk) throw InputError("VAE: episodes are shorter than a chunk");
  auto log = [&](const std::string& s) {
    if (o.log) o.log(s);
  };
  // Validation split: a seeded permutation of the training-member episodes.
  std::vector<int> perm(data.train.size());
  for (size_t i = 0; i < perm.size(); ++i) perm[i] = static_cast<int>(i);
  {
    Rng r = Rng(info.seed).Fork(7);
    for (size_t i = perm.size(); i > 1; --i) std::swap(perm[i - 1], perm[r.Below(static_cast<uint32_t>(i))]);
  }
  const size_t n_val = std::max<size_t>(1, static_cast<size_t>(std::ceil(c.val_fraction * perm.size())));
  if (perm.size() < n_val + 1) throw InputError("VAE: too few episodes for a validation split");
  std::vector<const VaeEpisode*> val, train, test;
  for (size_t i = 0; i < perm.size(); ++i) (i < n_val ? val : train).push_back(&data.train[perm[i]]);
  for (const VaeEpisode& e : data.test) test.push_back(&e);
  const int max_off = data.horizon - c.chunk;
  auto fixed_offsets = [&](size_t n, uint64_t stream) {
    Rng r = Rng(info.seed).Fork(stream);
    std::vector<int> off(n);
    for (int& x : off) x = static_cast<int>(r.Below(static_cast<uint32_t>(max_off + 1)));
    return off;
  };
  const std::vector<int> val_off = fixed_offsets(val.size(), 8), test_off = fixed_offsets(test.size(), 9);
  // The marginal-action baseline (§2.4 acceptance): the training episodes' action frequencies as a
  // predictor of the validation chunks — LL per sequence and accuracy of the most frequent action.
  json baseline;
  {
    std::array<double, 6> freq{};
    double total = 0;
    for (const VaeEpisode* e : train)
      for (uint8_t a : e->actions) freq[a] += 1, total += 1;
    int top = 0;
    for (int a = 0; a < 6; ++a) {
      freq[a] = (freq[a] + 1) / (total + 6);  // add-one so that no action has probability 0
      if (freq[a] > freq[top]) top = a;
    }
    double ll = 0, hits = 0, steps = 0;
    for (size_t i = 0; i < val.size(); ++i)
      for (int t = val_off[i]; t < val_off[i] + c.chunk; ++t)
        for (int seat = 0; seat < 2; ++seat) {
          const int a = val[i]->actions[t * 2 + seat];
          ll += std::log(freq[a]);
          hits += a == top;
          steps += 1;
        }
    baseline = {{"val_ll", val.empty() ? 0.0 : ll / (2.0 * val.size())}, {"val_accuracy", steps ? hits / steps : 0.0},
                {"most_frequent_action", top}};
  }

  auto model = std::make_shared<VaeModel>(c, layout.width(), layout.height());
  {
    Rng init = Rng(info.seed).Fork(1);
    model->Init(init);
  }
  nn::NamedParameters enc = model->encoder().Parameters();
  enc.push_back({"log_sigma", &model->log_sigma()});
  const nn::NamedParameters dec = model->decoder().Parameters();
  const nn::AdamOptions ao{static_cast<float>(c.lr), 0.9f, 0.999f, static_cast<float>(c.adam_eps),
                           static_cast<float>(c.weight_decay)};
  nn::Adam enc_opt(enc, ao), dec_opt(dec, ao);
  ThreadPool pool(std::max(1, c.threads));
  // The second thread's copy of the model (data-parallel minibatches).
  std::unique_ptr<VaeModel> replica;
  if (pool.num_threads() > 1) replica = std::make_unique<VaeModel>(c, layout.width(), layout.height());

  // Selection so far: κ → {epoch, ll, kl}; plus best accuracy.
  json selection = {{"kappa", json::object()}, {"best_accuracy", nullptr}};
  int start = 0;
  const fs::path ckpts = dir / "checkpoints", metrics_path = dir / "metrics.jsonl";
  if (fs::exists(ckpts / "latest")) {
    std::string name = ReadAll((ckpts / "latest").string());
    name.erase(name.find_last_not_of(" \n\r\t") + 1);
    const fs::path ck = ckpts / name;
    model->LoadState(nn::ReadSafetensors((ck / "vae.safetensors").string()).tensors);
    enc_opt.LoadStateDict(nn::ReadSafetensors((ck / "encoder_adam.safetensors").string()).tensors);
    dec_opt.LoadStateDict(nn::ReadSafetensors((ck / "decoder_adam.safetensors").string()).tensors);
    const json st = json::parse(ReadAll((ck / "state.json").string()));
    start = st.at("next_epoch").get<int>();
    selection = st.at("selection");
    // Metrics of epochs past the checkpoint are redone.
    std::stringstream kept;
    std::istringstream lines(fs::exists(metrics_path) ? ReadAll(metrics_path.string()) : "");
    std::string line;
    while (std::getline(lines, line)) {
      const json j = json::parse(line, nullptr, false);
      if (!j.is_discarded() && j.value("epoch", 1 << 30) < start) kept << line << "\n";
    }
    WriteAtomic(metrics_path, kept.str());
    log("resuming the VAE at epoch " + std::to_string(start) + "\n");
  }
  const int stop = o.epochs > 0 ? std::min(c.epochs, start + o.epochs) : c.epochs;
  std::ofstream metrics(metrics_path, std::ios::app);
  auto write_selection_models = [&](int epoch) {
    // Models referenced by the selection; others are removed.
    std::set<int> keep;
    for (auto it = selection["kappa"].begin(); it != selection["kappa"].end(); ++it) keep.insert(it.value()["epoch"].get<int>());
    if (selection["best_accuracy"].is_object()) keep.insert(selection["best_accuracy"]["epoch"].get<int>());
    if (keep.count(epoch) && !fs::exists(dir / "models" / EpochName(epoch)))
      ReplaceDirectory(dir / "models" / EpochName(epoch),
                       [&](const std::string& tmp) { SaveModelFiles(tmp, *model, info, epoch); });
    if (fs::exists(dir / "models"))
      for (const auto& e : fs::directory_iterator(dir / "models")) {
        const std::string n = e.path().filename().string();
        if (n.rfind("ep_", 0) == 0 && n.size() == 7 && !keep.count(std::stoi(n.substr(3)))) fs::remove_all(e.path());
      }
    WriteAtomic(dir / "selection.json", selection.dump(2) + "\n");
  };
  char buf[512];
  for (int epoch = start; epoch < stop; ++epoch) {
    const double beta = c.BetaAt(epoch);
    Rng rng = Rng(info.seed).Fork(1000 + static_cast<uint64_t>(epoch));
    std::vector<const VaeEpisode*> order = train;
    for (size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[rng.Below(static_cast<uint32_t>(i))]);
    std::vector<int> offsets(order.size());
    for (int& x : offsets) x = static_cast<int>(rng.Below(static_cast<uint32_t>(max_off + 1)));
    double loss = 0, ll = 0, kl = 0, acc = 0;
    int batches = 0;
    nn::Tensor obs[2];
    std::vector<int> actions[2];
    for (size_t i = 0; i < order.size(); i += c.batch) {
      const size_t n = std::min<size_t>(c.batch, order.size() - i);
      // Two threads: each half of the minibatch's episodes on its own copy of the model; the
      // gradients are averaged with the halves' weights.
      const size_t shards = replica && n > 1 ? 2 : 1;
      const size_t half = shards == 2 ? (n + 1) / 2 : n;
      for (size_t h = 0; h < shards; ++h) {
        const size_t a0 = i + h * half, a1 = h == 0 ? i + half : i + n;
        std::vector<const VaeEpisode*> part(order.begin() + a0, order.begin() + a1);
        std::vector<int> off(offsets.begin() + a0, offsets.begin() + a1);
        Assemble(layout, data.horizon, part, off, c.chunk, &pool, obs[h], actions[h]);
      }
      model->ZeroGrad();
      VaeBatchStats b;
      if (shards == 1) {
        b = VaeForwardBackward(*model, obs[0], actions[0], c.chunk, beta, true, rng);
      } else {
        replica->LoadState(model->State());
        replica->ZeroGrad();
        Rng rs[2] = {rng.Fork(2 * i), rng.Fork(2 * i + 1)};
        VaeBatchStats bs[2];
        pool.ParallelFor(2, [&](int h) {
          bs[h] = VaeForwardBackward(h == 0 ? *model : *replica, obs[h], actions[h], c.chunk, beta, true, rs[h]);
        });
        const double w0 = static_cast<double>(half) / n, w1 = 1.0 - w0;
        auto mp = model->Parameters(), rp = replica->Parameters();
        for (size_t k = 0; k < mp.size(); ++k) {
          float* g = mp[k].second->grad.data();
          const float* r = rp[k].second->grad.data();
          for (int64_t j = 0; j < mp[k].second->grad.size(); ++j)
            g[j] = static_cast<float>(w0 * g[j] + w1 * r[j]);
        }
        b.loss = w0 * bs[0].loss + w1 * bs[1].loss;
        b.ll = w0 * bs[0].ll + w1 * bs[1].ll;
        b.kl = w0 * bs[0].kl + w1 * bs[1].kl;
        b.accuracy = w0 * bs[0].accuracy + w1 * bs[1].accuracy;
      }
      enc_opt.Step();
      dec_opt.Step();
      loss += b.loss;
      ll += b.ll;
      kl += b.kl;
      acc += b.accuracy;
      ++batches;
    }
    const SplitStats v = Evaluate(*model, layout, data.horizon, val, val_off, c, &pool);
    json line = {{"epoch", epoch},
                 {"beta", beta},
                 {"train", {{"loss", loss / batches}, {"ll", ll / batches}, {"kl", kl / batches}, {"accuracy", acc / batches}}},
                 {"val", v.Json()},
                 {"log_sigma_mean", [&] {
                    double s = 0;
                    for (int d = 0; d < c.z_dim; ++d) s += model->log_sigma().value.data()[d];
                    return s / c.z_dim;
                  }()}};
    if (!test.empty() && ((epoch + 1) % c.test_interval == 0 || epoch + 1 == c.epochs))
      line["test"] = Evaluate(*model, layout, data.horizon, test, test_off, c, &pool).Json();
    metrics << line.dump() << "\n";
    metrics.flush();
    for (double k : c.kappas) {
      const std::string key = KappaKey(k);
      if (!(v.kl < k)) continue;
      if (!selection["kappa"].contains(key) || v.ll > selection["kappa"][key]["val_ll"].get<double>())
        selection["kappa"][key] = {{"epoch", epoch}, {"val_ll", v.ll}, {"val_kl", v.kl}, {"val_accuracy", v.accuracy}};
    }
    if (!selection["best_accuracy"].is_object() || v.accuracy > selection["best_accuracy"]["val_accuracy"].get<double>())
      selection["best_accuracy"] = {{"epoch", epoch}, {"val_ll", v.ll}, {"val_kl", v.kl}, {"val_accuracy", v.accuracy}};
    write_selection_models(epoch);
    std::snprintf(buf, sizeof buf, "epoch %d/%d  beta %.3f  train LL %.1f KL %.2f  val LL %.1f KL %.2f acc %.3f\n",
                  epoch + 1, c.epochs, beta, ll / batches, kl / batches, v.ll, v.kl, v.accuracy);
    log(buf);
    const bool stopping = o.stop && o.stop->Due() && epoch + 1 < stop;
    if ((epoch + 1) % c.checkpoint_interval == 0 || epoch + 1 == stop || stopping) {
      const std::string name = EpochName(epoch + 1);
      ReplaceDirectory(ckpts / name, [&](const std::string& tmp) {
        fs::create_directories(tmp);
        nn::WriteSafetensors(tmp + "/vae.safetensors", model->State(), {});
        nn::WriteSafetensors(tmp + "/encoder_adam.safetensors", enc_opt.StateDict(), {});
        nn::WriteSafetensors(tmp + "/decoder_adam.safetensors", dec_opt.StateDict(), {});
        WriteAtomic(fs::path(tmp) / "state.json", json{{"next_epoch", epoch + 1}, {"selection", selection}}.dump(2) + "\n");
      });
      WriteAtomic(ckpts / "latest", name + "\n");
      // Only the newest checkpoint is needed to resume.
      for (const auto& e : fs::directory_iterator(ckpts))
        if (e.is_directory() && e.path().filename() != name && e.path().filename().string().rfind("ep_", 0) == 0)
          fs::remove_all(e.path());
    }
    if (stopping) {
      log("stopping the VAE after epoch " + std::to_string(epoch + 1) + " (checkpoint saved; it resumes from there)\n");
      throw Stopped(dir.string() + " after epoch " + std::to_string(epoch + 1));
    }
  }
  selection["marginal_baseline"] = baseline;
  WriteAtomic(dir / "selection.json", selection.dump(2) + "\n");
  return selection;
}

double SelectKappa(const VaeConfig& c, const json& selection, double kappa) {
  double best = -1;
  if (!selection.is_object() || !selection.contains("kappa")) return best;
  for (double k : c.kappas)
    if (k <= kappa + 1e-12 && selection["kappa"].contains(KappaKey(k))) best = k;
  return best;
}

std::string KappaLabel(double kappa) { return KappaKey(kappa); }

double SelectedKappa(const fs::path& dir, double kappa) {
  const json sel = json::parse(ReadAll((dir / "selection.json").string()), nullptr, false);
  return sel.is_discarded() ? -1 : SelectKappa(ReadInfo(dir).config, sel, kappa);
}

LoadedVae LoadVae(const fs::path& dir, double kappa) {
  const VaeInfo info = ReadInfo(dir);
  const fs::path sel_file = dir / "selection.json";
  if (!fs::exists(sel_file)) throw InputError(dir.string() + ": the VAE has not been trained (no selection.json)");
  const json sel = json::parse(ReadAll(sel_file.string()), nullptr, false);
  if (sel.is_discarded() || !sel.contains("kappa")) throw InputError(sel_file.string() + ": not a VAE selection");
  const double best = SelectKappa(info.config, sel, kappa);
  if (best < 0) throw InputError(dir.string() + ": no epoch had a validation KL below " + KappaKey(kappa));
  LoadedVae v;
  v.config = info.config;
  v.layout = info.layout;
  v.old_dynamics = info.old_dynamics;
  v.horizon = info.horizon;
  v.kappa = best;
  v.epoch = sel["kappa"][KappaKey(best)]["epoch"].get<int>();
  const ov::Layout layout = ov::Layout::Load(info.layout, ov::LayoutOptions{info.old_dynamics});
  v.model = std::make_shared<VaeModel>(info.config, layout.width(), layout.height());
  v.model->LoadState(nn::ReadSafetensors((dir / "models" / EpochName(v.epoch) / "vae.safetensors").string()).tensors);
  std::shared_ptr<agents::LatentRecurrentActor> dec(v.model, &v.model->decoder());
  v.decoder = std::make_shared<LatentActorDecoder>(dec, v.model->z_dim(),
                                                   DecoderConfig(v, std::vector<float>(v.model->z_dim(), 0.f), dir.string()));
  return v;
}

std::vector<float> EncodePolicy(const LoadedVae& vae, const std::shared_ptr<PartnerPolicy>& policy, int episodes,
                                uint64_t seed, ThreadPool* pool) {
  if (episodes < 1) throw InputError("encode: at least one episode");
  const ov::Layout layout = ov::Layout::Load(vae.layout, ov::LayoutOptions{vae.old_dynamics});
  VaeConfig c = vae.config;
  c.episodes_per_pair = episodes;
  c.envs = std::min(episodes, 64);
  const VaeDataset d = CollectVaeDataset(layout, vae.horizon, {policy}, {}, c, seed, pool);
  std::vector<const VaeEpisode*> eps;
  std::vector<int> offsets;
  for (const VaeEpisode& e : d.train)
    for (int off = 0; off + c.chunk <= vae.horizon; off += c.chunk) {
      eps.push_back(&e);
      offsets.push_back(off);
    }
  std::vector<double> sum(vae.model->z_dim(), 0.0);
  double n = 0;
  nn::Tensor obs;
  std::vector<int> actions;
  for (size_t i = 0; i < eps.size(); i += c.batch) {
    const size_t k = std::min<size_t>(c.batch, eps.size() - i);
    std::vector<const VaeEpisode*> part(eps.begin() + i, eps.begin() + i + k);
    std::vector<int> off(offsets.begin() + i, offsets.begin() + i + k);
    Assemble(layout, vae.horizon, part, off, c.chunk, pool, obs, actions);
    for (const auto& mu : VaeEncode(*vae.model, obs, actions, c.chunk)) {
      for (size_t d2 = 0; d2 < mu.size(); ++d2) sum[d2] += mu[d2];
      n += 1;
    }
  }
  std::vector<float> z(sum.size());
  for (size_t d2 = 0; d2 < z.size(); ++d2) z[d2] = static_cast<float>(sum[d2] / n);
  return z;
}

agents::CheckpointConfig DecoderConfig(const LoadedVae& vae, const std::vector<float>& z, const std::string& source) {
  agents::CheckpointConfig c;
  c.type = "latent";
  c.width = vae.model->width();
  c.height = vae.model->height();
  c.channels = static_cast<int>(ov::kLosslessChannels);
  c.hidden = vae.config.hidden;
  c.outputs = 6;
  c.conv = vae.config.conv;
  c.layout = vae.layout;
  c.old_dynamics = vae.old_dynamics;
  c.horizon = vae.horizon;
  c.algorithm = "vae";
  c.z = z;
  c.metrics_json = json{{"vae", source}, {"kappa", vae.kappa}, {"epoch", vae.epoch}}.dump();
  return c;
}

void SaveDecodedPartner(const LoadedVae& vae, const std::vector<float>& z, const std::string& dir,
                        const std::string& source) {
  if (static_cast<int>(z.size()) != vae.model->z_dim())
    throw InputError("decoded partner: z has " + std::to_string(z.size()) + " values, the VAE's z_dim is " +
                     std::to_string(vae.model->z_dim()));
  agents::ActorNetwork a(DecoderConfig(vae, z, source));
  a.module().LoadState(vae.model->decoder().State());
  ReplaceDirectory(dir, [&](const std::string& tmp) { agents::SaveCheckpoint(tmp, a); });
}

std::vector<std::vector<float>> SamplePrior(int n, int z_dim, Rng& rng) {
  std::vector<std::vector<float>> out(n, std::vector<float>(z_dim));
  for (auto& z : out)
    for (float& x : z) x = nn::StandardNormal(rng);
  return out;
}

}  // namespace goat::training
