#include "training/population.h"

#include "training/comedi.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "game/check.h"
#include "game/files.h"
#include "training/run.h"

namespace goat::training {
namespace fs = std::filesystem;

// ---- Extraction ----------------------------------------------------------------------------------

std::vector<Extracted> ExtractInitMidFinal(const std::vector<CurvePoint>& curve,
                                           const std::vector<SavedCheckpoint>& saved) {
  if (curve.empty()) throw InputError("checkpoint extraction: the run logged no self-play return");
  if (saved.empty()) throw InputError("checkpoint extraction: the run saved no checkpoint");
  double r_max = curve[0].sparse_return;
  for (const CurvePoint& p : curve) r_max = std::max(r_max, p.sparse_return);
  std::vector<Extracted> out;
  const std::pair<const char*, double> targets[] = {{"init", 0.0}, {"mid", 0.5 * r_max}, {"final", r_max}};
  for (const auto& [stage, target] : targets) {
    Extracted e;
    e.stage = stage;
    e.target = target;
    size_t best = 0;
    for (size_t i = 1; i < curve.size(); ++i)
      if (std::fabs(curve[i].sparse_return - target) < std::fabs(curve[best].sparse_return - target)) best = i;
    e.logged = curve[best];
    size_t near = 0;
    for (size_t i = 1; i < saved.size(); ++i)
      if (std::llabs(saved[i].env_steps - e.logged.env_steps) < std::llabs(saved[near].env_steps - e.logged.env_steps))
        near = i;
    e.saved = saved[near];
    out.push_back(e);
  }
  return out;
}

// ---- MEP -----------------------------------------------------------------------------------------

std::vector<float> PopulationNegLogMeanProb(const std::vector<agents::RecurrentNet*>& members, const nn::Tensor& obs,
                                            const std::vector<int>& actions, ThreadPool* pool) {
  GOAT_CHECK(!members.empty(), "PopulationNegLogMeanProb: no members");
  const int64_t rows = obs.dim(0);
  GOAT_CHECK(static_cast<int64_t>(actions.size()) == rows, "PopulationNegLogMeanProb: one action per row");
  const int N = static_cast<int>(members.size());
  for (agents::RecurrentNet* m : members)
    GOAT_CHECK(!m->config().recurrent, "MEP members are feed-forward (algorithms §2.2.2)");
  // probs[k][i] = π_k(a_i | o_i), member k's rows computed on one thread.
  std::vector<std::vector<double>> probs(N, std::vector<double>(static_cast<size_t>(rows)));
  constexpr int64_t kBlock = 1024;
  auto run_member = [&](int k) {
    nn::Tensor h({1, members[k]->config().hidden}), out, block;
    for (int64_t r0 = 0; r0 < rows; r0 += kBlock) {
      const int64_t n = std::min(kBlock, rows - r0);
      block = nn::Tensor::RowsView(obs, r0, n);
      members[k]->Step(block, h, nullptr, out);
      const int A = out.dim(1);
      for (int64_t i = 0; i < n; ++i) {
        const float* l = out.data() + i * A;
        const float mx = *std::max_element(l, l + A);
        double z = 0;
        for (int a = 0; a < A; ++a) z += std::exp(static_cast<double>(l[a] - mx));
        probs[k][r0 + i] = std::exp(static_cast<double>(l[actions[r0 + i]] - mx)) / z;
      }
    }
  };
  if (pool && pool->num_threads() > 1) {
    const int chunks = std::min(N, pool->num_threads());
    pool->ParallelFor(chunks, [&](int c) {
      for (int k = c; k < N; k += chunks) run_member(k);
    });
  } else {
    for (int k = 0; k < N; ++k) run_member(k);
  }
  std::vector<float> out(static_cast<size_t>(rows));
  for (int64_t i = 0; i < rows; ++i) {
    double p = 0;
    for (int k = 0; k < N; ++k) p += probs[k][i];
    out[i] = static_cast<float>(-std::log(p / N));
  }
  return out;
}

uint64_t MepTrainer::MemberSeed(uint64_t seed, int k) {
  // 63 bits: checkpoints record seeds as non-negative 64-bit integers.
  return Rng(seed).Fork(0x4D4550ull + static_cast<uint64_t>(k)).Next() >> 1;  // "MEP" + k
}

MepTrainer::MepTrainer(const TrainConfig& member_config, const std::string& layout, uint64_t seed,
                       const MepOptions& options)
    : config_(member_config), seed_(seed), options_(options) {
  if (options.members < 2) throw InputError("MEP needs at least 2 members");
  if (member_config.recurrent) throw InputError("MEP members are feed-forward (algorithms §2.2.2): set recurrent false");
  if (!(options.alpha >= 0)) throw InputError("MEP alpha must be >= 0");
  config_.env_steps = member_config.env_steps * options.members;
  for (int k = 0; k < options.members; ++k)
    members_.push_back(std::make_unique<SelfPlayTrainer>(member_config, layout, MemberSeed(seed, k)));
  pool_ = std::make_unique<ThreadPool>(std::max(1, member_config.threads));
}

int64_t MepTrainer::env_steps() const {
  int64_t s = 0;
  for (const auto& m : members_) s += m->env_steps();
  return s;
}

IterationStats MepTrainer::Iterate() {
  const int j = static_cast<int>(iteration_ % members());
  SelfPlayTrainer& m = *members_[j];
  m.set_before_update([&](TrajectoryBuffer& b, IterationStats& st) {
    // Every member as it is now (before member j's update), π_j included.
    std::vector<agents::RecurrentNet*> nets;
    for (auto& x : members_) nets.push_back(x->actor().recurrent());
    const std::vector<float> nlp = PopulationNegLogMeanProb(nets, b.obs, b.actions, pool_.get());
    double sum = 0;
    for (size_t i = 0; i < nlp.size(); ++i) {
      const float bonus = static_cast<float>(options_.alpha) * nlp[i];
      b.rewards[i] += bonus;
      sum += bonus;
    }
    st.extra["mep_bonus"] = nlp.empty() ? 0.0 : sum / static_cast<double>(nlp.size());
  });
  IterationStats st = m.Iterate();
  m.set_before_update(nullptr);
  last_ = j;
  ++iteration_;
  st.extra["member"] = j;
  st.extra["member_iteration"] = m.iteration();
  st.extra["member_env_steps"] = m.env_steps();
  st.iteration = iteration_;
  st.env_steps = env_steps();
  return st;
}

void MepTrainer::SaveState(const std::string& dir) {
  fs::create_directories(dir);
  for (int k = 0; k < members(); ++k) members_[k]->SaveState(dir + "/member_" + std::to_string(k));
  const nlohmann::json j = {{"iteration", iteration_}, {"last", last_}, {"members", members()},
                            {"alpha", options_.alpha}, {"seed", seed_}};
  WriteAtomic(fs::path(dir) / "trainer.json", j.dump(2) + "\n");
}

void MepTrainer::LoadState(const std::string& dir) {
  const std::string path = dir + "/trainer.json";
  const nlohmann::json j = nlohmann::json::parse(ReadAll(path), nullptr, false);
  if (j.is_discarded() || !j.contains("iteration") || !j.contains("members"))
    throw InputError(path + ": not a MEP trainer state");
  if (j["members"].get<int>() != members())
    throw InputError(path + ": " + std::to_string(j["members"].get<int>()) + " members, the run has " +
                     std::to_string(members()));
  for (int k = 0; k < members(); ++k) members_[k]->LoadState(dir + "/member_" + std::to_string(k));
  iteration_ = j["iteration"].get<int64_t>();
  last_ = j.value("last", 0);
}

// ---- Population directories ----------------------------------------------------------------------

std::vector<const PopulationMember*> Population::WithRole(const std::string& role) const {
  std::vector<const PopulationMember*> out;
  for (const PopulationMember& m : members)
    if (m.role == role) out.push_back(&m);
  return out;
}

namespace {

[[noreturn]] void Bad(const fs::path& file, const std::string& what) { throw InputError(file.string() + ": " + what); }

template <typename T>
T Field(const nlohmann::json& j, const char* key, const fs::path& file, const std::string& where) {
  if (!j.contains(key)) Bad(file, where + "missing \"" + key + "\"");
  try {
    return j.at(key).get<T>();
  } catch (const nlohmann::json::exception&) {
    Bad(file, where + "\"" + key + "\" has the wrong type");
  }
}

}  // namespace

Population LoadPopulation(const fs::path& dir) {
  const fs::path file = dir / "population.json";
  if (!fs::exists(file)) throw InputError(dir.string() + ": not a population directory (no population.json)");
  const nlohmann::json j = nlohmann::json::parse(ReadAll(file.string()), nullptr, false);
  if (j.is_discarded() || !j.is_object()) Bad(file, "not a JSON object");
  Population p;
  p.dir = dir;
  p.method = Field<std::string>(j, "method", file, "");
  p.layout = Field<std::string>(j, "layout", file, "");
  p.preset = Field<std::string>(j, "preset", file, "");
  p.seed = Field<int64_t>(j, "seed", file, "");
  if (!j.contains("members") || !j["members"].is_array()) Bad(file, "\"members\" must be an array");
  for (size_t i = 0; i < j["members"].size(); ++i) {
    const nlohmann::json& m = j["members"][i];
    const std::string where = "members[" + std::to_string(i) + "]: ";
    if (!m.is_object()) Bad(file, where + "not an object");
    PopulationMember x;
    x.name = Field<std::string>(m, "name", file, where);
    x.seed = Field<int64_t>(m, "seed", file, where);
    x.stage = Field<std::string>(m, "stage", file, where);
    x.role = Field<std::string>(m, "role", file, where);
    x.iteration = Field<int64_t>(m, "iteration", file, where);
    x.env_steps = Field<int64_t>(m, "env_steps", file, where);
    x.logged_return = Field<double>(m, "logged_return", file, where);
    x.target = Field<double>(m, "target", file, where);
    x.agent = Field<std::string>(m, "agent", file, where);
    if (x.role != "pool" && x.role != "held_out") Bad(file, where + "role must be pool or held_out");
    if (x.agent.empty() || fs::path(x.agent).is_absolute() || x.agent.find("..") != std::string::npos)
      Bad(file, where + "agent must be a folder inside the population directory");
    if (!fs::exists(dir / x.agent / "config.json")) Bad(file, where + "no checkpoint in " + (dir / x.agent).string());
    p.members.push_back(x);
  }
  return p;
}

void SavePopulation(const Population& p) {
  nlohmann::json members = nlohmann::json::array();
  for (const PopulationMember& m : p.members)
    members.push_back({{"name", m.name},
                       {"seed", m.seed},
                       {"stage", m.stage},
                       {"role", m.role},
                       {"iteration", m.iteration},
                       {"env_steps", m.env_steps},
                       {"logged_return", m.logged_return},
                       {"target", m.target},
                       {"agent", m.agent}});
  const nlohmann::json j = {{"method", p.method}, {"layout", p.layout}, {"preset", p.preset},
                            {"seed", p.seed},     {"members", members}};
  WriteAtomic(p.dir / "population.json", j.dump(2) + "\n");
}

std::vector<std::shared_ptr<PartnerPolicy>> PopulationPartners(const Population& p, const std::string& role,
                                                              const std::vector<std::string>& stages) {
  std::vector<std::shared_ptr<PartnerPolicy>> out;
  for (const PopulationMember* m : p.WithRole(role)) {
    if (!stages.empty() && std::find(stages.begin(), stages.end(), m->stage) == stages.end()) continue;
    std::shared_ptr<agents::ActorNetwork> actor(agents::LoadCheckpoint(p.AgentDir(*m)));
    out.push_back(std::make_shared<NetworkPartner>(std::move(actor), m->name));
  }
  return out;
}

std::vector<SavedCheckpoint> RunCheckpoints(const fs::path& run, int member) {
  std::vector<SavedCheckpoint> out;
  const fs::path dir = run / "checkpoints";
  if (!fs::exists(dir)) return out;
  std::vector<fs::path> its;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_directory() && e.path().filename().string().rfind("it_", 0) == 0) its.push_back(e.path());
  std::sort(its.begin(), its.end());
  for (const fs::path& it : its) {
    const fs::path d = member >= 0 ? it / ("member_" + std::to_string(member)) : it;
    const fs::path tj = d / "trainer.json";
    if (!fs::exists(tj)) continue;
    const nlohmann::json j = nlohmann::json::parse(ReadAll(tj.string()), nullptr, false);
    if (j.is_discarded() || !j.contains("env_steps")) continue;
    out.push_back({j["env_steps"].get<int64_t>(), d.string(), j.value("iteration", int64_t{0})});
  }
  return out;
}

std::vector<CurvePoint> RunCurve(const fs::path& run, int member) {
  std::vector<CurvePoint> out;
  std::istringstream lines(ReadAll((run / "metrics.jsonl").string()));
  std::string line;
  while (std::getline(lines, line)) {
    const nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.contains("sparse_return")) continue;
    if (member >= 0) {
      if (j.value("member", -1) != member) continue;
      out.push_back({j.value("member_env_steps", int64_t{0}), j["sparse_return"].get<double>()});
    } else {
      out.push_back({j.value("env_steps", int64_t{0}), j["sparse_return"].get<double>()});
    }
  }
  return out;
}

// ---- Training a population ------------------------------------------------------------------------

namespace {

nlohmann::json RequestJson(const PopulationRequest& r, const TrainConfig& cfg) {
  return {{"method", r.method}, {"layout", r.layout},     {"preset", r.preset},
          {"members", r.members}, {"held_out", r.held_out}, {"alpha", r.alpha},
          {"w_xp", r.w_xp},     {"w_mp", r.w_mp},
          {"seed", r.seed},     {"config", nlohmann::json::parse(TrainConfigJson(cfg))}};
}

// Copies a trainer checkpoint's actor (model.safetensors + config.json) into a member folder.
void CopyActor(const std::string& from, const fs::path& to) {
  ReplaceDirectory(to, [&](const std::string& tmp) {
    fs::create_directories(tmp);
    for (const char* f : {"model.safetensors", "config.json"}) fs::copy_file(fs::path(from) / f, fs::path(tmp) / f);
  });
}

}  // namespace

Population TrainPopulation(const fs::path& dir, const PopulationRequest& request, bool resume,
                           const std::function<void(const std::string&)>& log, bool tty) {
  const fs::path req_file = dir / "population_run.json";
  PopulationRequest r = request;
  TrainConfig cfg;
  if (resume) {
    if (!fs::exists(req_file)) throw InputError(dir.string() + ": no population to resume (no population_run.json)");
    const nlohmann::json j = nlohmann::json::parse(ReadAll(req_file.string()), nullptr, false);
    if (j.is_discarded() || !j.contains("config")) throw InputError(req_file.string() + ": not a population request");
    r.method = j.at("method").get<std::string>();
    r.layout = j.at("layout").get<std::string>();
    r.preset = j.at("preset").get<std::string>();
    r.members = j.at("members").get<int>();
    r.held_out = j.at("held_out").get<int>();
    r.alpha = j.at("alpha").get<double>();
    r.w_xp = j.value("w_xp", 0.25);
    r.w_mp = j.value("w_mp", 0.5);
    r.seed = j.at("seed").get<uint64_t>();
    cfg = ParseTrainConfig(j["config"].dump(), req_file.string());
  } else {
    if (fs::exists(req_file) || fs::exists(dir / "population.json"))
      throw InputError(dir.string() + " already holds a population; use --resume or another --out");
    if (r.method != "sp" && r.method != "mep" && r.method != "comedi")
      throw InputError("--method: sp, mep or comedi, not " + r.method);
    if (r.layout.empty()) throw InputError("--layout: a layout is required");
    if (r.members < 1 || (r.method != "sp" && r.members < 2))
      throw InputError("--members: at least " + std::string(r.method != "sp" ? "2" : "1"));
    if (r.held_out < 0) r.held_out = r.method == "sp" && r.members > 1 ? 1 : 0;
    if (r.held_out >= r.members)
      throw InputError("--held-out must leave at least one member in the pool");
    if (r.method != "sp" && r.held_out != 0)
      throw InputError("--held-out: " + r.method + " members are all pool members (0)");
    if (r.preset.empty()) r.preset = r.method == "mep" ? "fast_mep" : "fast_sp";
    cfg = LoadTrainConfig(r.preset);
    if (!r.matmul.empty()) cfg.matmul = r.matmul;
    if (cfg.recurrent) throw InputError(r.preset + ": population members are feed-forward (a *_sp preset)");
    overcooked::Layout::Load(r.layout, overcooked::LayoutOptions{cfg.old_dynamics});  // a bad layout fails now
    fs::create_directories(dir);
    WriteAtomic(req_file, RequestJson(r, cfg).dump(2) + "\n");
  }
  if (request.threads > 0) cfg.threads = request.threads;
  char buf[256];
  auto drive = [&](const fs::path& run_dir, Trainer& trainer, const nlohmann::json& info) {
    const bool exists = fs::exists(run_dir / "run.json");
    RunDirectory run = exists ? RunDirectory::Open(run_dir) : RunDirectory::Create(run_dir, info);
    DriveOptions o;
    o.resume = exists;
    o.tty = tty;
    o.log = log;
    o.eval_partners = {{"self", nullptr}};
    o.checkpoint_first = r.method == "mep" ? r.members : 1;  // each member's first update
    Drive(run, trainer, o);
  };
  Population pop;
  pop.dir = dir;
  pop.method = r.method;
  pop.layout = r.layout;
  pop.preset = r.preset;
  pop.seed = static_cast<int64_t>(r.seed);
  auto add = [&](const std::string& prefix, int64_t seed, const std::string& role, const fs::path& run, int member) {
    const std::vector<Extracted> picked = ExtractInitMidFinal(RunCurve(run, member), RunCheckpoints(run, member));
    for (const Extracted& e : picked) {
      PopulationMember m;
      m.name = prefix + "_" + e.stage;
      m.seed = seed;
      m.stage = e.stage;
      m.role = role;
      m.env_steps = e.saved.env_steps;
      m.iteration = e.saved.iteration;
      m.logged_return = e.logged.sparse_return;
      m.target = e.target;
      m.agent = "members/" + m.name;
      CopyActor(e.saved.dir, dir / m.agent);
      pop.members.push_back(m);
      std::snprintf(buf, sizeof buf, "%s: %s at %lld steps (logged return %.1f, target %.1f)\n", m.name.c_str(),
                    fs::path(e.saved.dir).lexically_relative(dir).c_str(), static_cast<long long>(m.env_steps),
                    m.logged_return, m.target);
      if (log) log(buf);
    }
  };
  auto info = [&](const std::string& what, uint64_t seed) {
    return nlohmann::json{{"command", "train pop"}, {"population", r.method}, {"member", what},
                          {"layout", r.layout},     {"seed", seed},          {"preset", r.preset},
                          {"config", nlohmann::json::parse(TrainConfigJson(cfg))}};
  };
  if (r.method == "sp") {
    for (int k = 0; k < r.members; ++k) {
      const uint64_t seed = r.seed + static_cast<uint64_t>(k);
      const std::string name = "sp" + std::to_string(seed);
      if (log) log("population member " + name + " (" + std::to_string(k + 1) + "/" + std::to_string(r.members) + ")\n");
      SelfPlayTrainer trainer(cfg, r.layout, seed);
      drive(dir / "runs" / name, trainer, info(name, seed));
    }
    for (int k = 0; k < r.members; ++k) {
      const uint64_t seed = r.seed + static_cast<uint64_t>(k);
      const std::string name = "sp" + std::to_string(seed);
      add(name, static_cast<int64_t>(seed), k >= r.members - r.held_out ? "held_out" : "pool", dir / "runs" / name, -1);
    }
  } else if (r.method == "comedi") {
    // Serially: convention k trains against the final checkpoints of conventions 1..k-1.
    ComediOptions co;
    co.w_xp = r.w_xp;
    co.w_mp = r.w_mp;
    std::vector<std::shared_ptr<PartnerPolicy>> finished;
    for (int k = 0; k < r.members; ++k) {
      const uint64_t seed = r.seed + static_cast<uint64_t>(k);
      const std::string name = "comedi" + std::to_string(k + 1);
      if (log) log("convention " + name + " (" + std::to_string(k + 1) + "/" + std::to_string(r.members) + ")\n");
      {
        ComediTrainer trainer(cfg, r.layout, seed, finished, co);
        nlohmann::json i = info(name, seed);
        i["comedi"] = {{"convention", k + 1}, {"w_xp", r.w_xp}, {"w_mp", r.w_mp}};
        drive(dir / "runs" / name, trainer, i);
      }
      // The convention as training left it (S ← S ∪ {π_k}): the run's last checkpoint.
      const std::vector<SavedCheckpoint> saved = RunCheckpoints(dir / "runs" / name);
      if (saved.empty()) throw InputError((dir / "runs" / name).string() + ": no checkpoint");
      PopulationMember m;
      m.name = name + "_final";
      m.seed = static_cast<int64_t>(seed);
      m.stage = "final";
      m.role = "pool";
      m.env_steps = saved.back().env_steps;
      m.iteration = saved.back().iteration;
      const std::vector<CurvePoint> curve = RunCurve(dir / "runs" / name);
      m.logged_return = curve.empty() ? 0 : curve.back().sparse_return;
      m.target = m.logged_return;
      m.agent = "members/" + m.name;
      CopyActor(saved.back().dir, dir / m.agent);
      pop.members.push_back(m);
      std::shared_ptr<agents::ActorNetwork> actor(agents::LoadCheckpoint(pop.AgentDir(pop.members.back())));
      finished.push_back(std::make_shared<NetworkPartner>(std::move(actor), name));
    }
  } else {
    MepTrainer trainer(cfg, r.layout, r.seed, MepOptions{r.members, r.alpha});
    nlohmann::json i = info("all", r.seed);
    i["mep"] = {{"members", r.members}, {"alpha", r.alpha}};
    drive(dir / "runs" / "mep", trainer, i);
    for (int k = 0; k < r.members; ++k)
      add("mep" + std::to_string(k + 1), static_cast<int64_t>(r.seed), "pool",
          dir / "runs" / "mep", k);
  }
  SavePopulation(pop);
  return pop;
}

}  // namespace goat::training
