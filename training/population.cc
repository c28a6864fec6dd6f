#include "training/population.h"

#include "training/comedi.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "game/check.h"
#include "game/files.h"
#include "training/evaluation.h"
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

namespace {

// One member record (population.json's entries, member.json), checked strictly; its folder must
// hold a checkpoint inside the population directory.
PopulationMember MemberFromJson(const nlohmann::json& m, const fs::path& dir, const fs::path& file,
                                const std::string& where) {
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
  if (x.role != "pool" && x.role != "held_out" && x.role != "validation")
    Bad(file, where + "role must be pool, validation or held_out");
  if (x.agent.empty() || fs::path(x.agent).is_absolute() || x.agent.find("..") != std::string::npos)
    Bad(file, where + "agent must be a folder inside the population directory");
  if (!fs::exists(dir / x.agent / "config.json")) Bad(file, where + "no checkpoint in " + (dir / x.agent).string());
  return x;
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
    p.members.push_back(MemberFromJson(m, dir, file, where));
  }
  return p;
}

nlohmann::json MemberJson(const PopulationMember& m) {
  return {{"name", m.name},
          {"seed", m.seed},
          {"stage", m.stage},
          {"role", m.role},
          {"iteration", m.iteration},
          {"env_steps", m.env_steps},
          {"logged_return", m.logged_return},
          {"target", m.target},
          {"agent", m.agent}};
}

void SavePopulation(const Population& p) {
  nlohmann::json members = nlohmann::json::array();
  for (const PopulationMember& m : p.members) members.push_back(MemberJson(m));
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
    if (!fs::exists(tj) || fs::exists(it / kResumeOnly)) continue;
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
          {"members", r.members}, {"held_out", r.held_out}, {"validation", r.validation},
          {"alpha", r.alpha},   {"w_xp", r.w_xp},         {"w_mp", r.w_mp},
          {"seed", r.seed},     {"config", nlohmann::json::parse(TrainConfigJson(cfg))}};
}

// Copies a trainer checkpoint's actor (model.safetensors + config.json) into a member folder, with
// the member's record (member.json) beside it.
void CopyActor(const std::string& from, const fs::path& to, const PopulationMember& m) {
  ReplaceDirectory(to, [&](const std::string& tmp) {
    fs::create_directories(tmp);
    for (const char* f : {"model.safetensors", "config.json"}) fs::copy_file(fs::path(from) / f, fs::path(tmp) / f);
    WriteAtomic(fs::path(tmp) / "member.json", MemberJson(m).dump(2) + "\n");
  });
}

// The member names a unit extracts.
std::vector<std::string> UnitMembers(const PopulationJob& job, int k) {
  const PopulationRequest& r = job.request;
  if (r.method == "sp") return {job.unit_name(k) + "_init", job.unit_name(k) + "_mid", job.unit_name(k) + "_final"};
  if (r.method == "comedi") return {job.unit_name(k) + "_final"};
  std::vector<std::string> out;
  for (int m = 0; m < r.members; ++m)
    for (const char* st : {"_init", "_mid", "_final"}) out.push_back("mep" + std::to_string(m + 1) + st);
  return out;
}

std::string RoleOf(const PopulationRequest& r, int k) {
  if (k >= r.members - r.held_out) return "held_out";
  if (k >= r.members - r.held_out - r.validation) return "validation";
  return "pool";
}

// Raises a run's budget to `steps` per member (run.json), so Drive trains on to it.
void ExtendRun(const fs::path& run_dir, int64_t steps) {
  const fs::path rj = run_dir / "run.json";
  nlohmann::json j = nlohmann::json::parse(ReadAll(rj.string()));
  j["config"]["env_steps"] = steps;
  WriteAtomic(rj, j.dump(2) + "\n");
}

}  // namespace

double SelfPlayOf(const std::string& checkpoint_dir, int episodes, ThreadPool* pool) {
  std::shared_ptr<agents::ActorNetwork> actor(agents::LoadCheckpoint(checkpoint_dir));
  const overcooked::Layout L = overcooked::Layout::Load(actor->config().layout,
                                                        overcooked::LayoutOptions{actor->config().old_dynamics});
  NetworkPartner np(actor, "self");
  return EvaluateWith(L, np, {&np}, episodes, actor->config().horizon, 7, pool)[0].mean;
}

std::string PopulationJob::unit_name(int k) const {
  if (request.method == "sp") return "sp" + std::to_string(request.seed + static_cast<uint64_t>(k));
  if (request.method == "comedi") return "comedi" + std::to_string(k + 1);
  return "mep";
}

PopulationJob OpenPopulation(const fs::path& dir, const PopulationRequest& request, bool resume) {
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
    r.validation = j.value("validation", 0);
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
    if (r.validation < 0) throw InputError("--validation must be >= 0");
    if (r.method != "sp" && r.validation != 0) throw InputError("--validation: only self-play seeds validate");
    if (r.held_out + r.validation >= r.members)
      throw InputError("--held-out and --validation must leave at least one member in the pool");
    if (r.method == "comedi" && r.held_out != 0)
      throw InputError("--held-out: comedi conventions are all pool members (0)");
    if (r.preset.empty()) r.preset = r.method == "mep" ? "fast_mep" : "fast_sp";
    cfg = LoadTrainConfig(r.preset);
    if (!r.matmul.empty()) cfg.matmul = r.matmul;
    if (cfg.recurrent) throw InputError(r.preset + ": population members are feed-forward (a *_sp preset)");
    overcooked::Layout::Load(r.layout, overcooked::LayoutOptions{cfg.old_dynamics});  // a bad layout fails now
    fs::create_directories(dir);
    WriteAtomic(req_file, RequestJson(r, cfg).dump(2) + "\n");
  }
  if (request.threads > 0) cfg.threads = request.threads;
  return PopulationJob{r, cfg};
}

bool PopulationUnitDone(const fs::path& dir, const PopulationJob& job, int k) {
  for (const std::string& m : UnitMembers(job, k))
    if (!fs::exists(dir / "members" / m / "member.json")) return false;
  return true;
}

nlohmann::json TrainPopulationUnit(const fs::path& dir, const PopulationJob& job, int k,
                                   const PopulationUnitOptions& o) {
  const PopulationRequest& r = job.request;
  const TrainConfig& cfg = job.config;
  if (k < 0 || k >= job.units()) throw InputError("population unit " + std::to_string(k) + " out of range");
  nlohmann::json record = {{"unit", job.unit_name(k)}, {"members", UnitMembers(job, k)}};
  if (PopulationUnitDone(dir, job, k)) return record;
  const std::string name = job.unit_name(k);
  const fs::path run_dir = dir / "runs" / name;
  auto info = [&](uint64_t seed) {
    return nlohmann::json{{"command", "train pop"}, {"population", r.method}, {"member", name},
                          {"layout", r.layout},     {"seed", seed},          {"preset", r.preset},
                          {"config", nlohmann::json::parse(TrainConfigJson(cfg))}};
  };
  auto drive = [&](Trainer& trainer, const nlohmann::json& i) {
    const bool exists = fs::exists(run_dir / "run.json");
    RunDirectory run = exists ? RunDirectory::Open(run_dir) : RunDirectory::Create(run_dir, i);
    // The budget is the run's own (a gate may have raised it).
    DriveOptions d;
    d.resume = exists;
    d.tty = o.tty;
    d.log = o.log;
    d.eval_partners = {{"self", nullptr}};
    d.checkpoint_first = r.method == "mep" ? r.members : 1;  // each member's first update
    d.stop = o.stop;
    d.keep = o.keep;
    Drive(run, trainer, d);
  };
  auto budget = [&] { return RunDirectory::Open(run_dir).config().env_steps; };
  char buf[320];
  ThreadPool eval_pool(std::max(1, cfg.threads));
  if (r.method == "sp") {
    const uint64_t seed = r.seed + static_cast<uint64_t>(k);
    if (o.log) o.log("population member " + name + " (" + std::to_string(k + 1) + "/" + std::to_string(r.members) + ")\n");
    for (int attempt = 0; attempt < 2; ++attempt) {
      TrainConfig c = fs::exists(run_dir / "run.json") ? RunDirectory::Open(run_dir).config() : cfg;
      if (cfg.threads > 0) c.threads = cfg.threads;
      SelfPlayTrainer trainer(c, r.layout, seed);
      drive(trainer, info(seed));
      if (o.gate <= 0) break;
      const double sp = SelfPlayOf(RunDirectory::Open(run_dir).Latest(), 8, &eval_pool);
      record["gate"] = {{"gate", o.gate}, {"self_play", sp}, {"env_steps", budget()}};
      std::snprintf(buf, sizeof buf, "%s: self-play %.1f at %lld steps (gate %.0f)\n", name.c_str(), sp,
                    static_cast<long long>(budget()), o.gate);
      if (o.log) o.log(buf);
      if (sp >= o.gate || budget() >= o.gate_steps) break;
      if (o.log) o.log(name + ": below the gate, training on to " + std::to_string(o.gate_steps) + " steps\n");
      ExtendRun(run_dir, o.gate_steps);
    }
  } else if (r.method == "comedi") {
    // Convention k trains against the final members of conventions 1..k-1 (S ← S ∪ {π_k}).
    std::vector<std::shared_ptr<PartnerPolicy>> finished;
    for (int j = 0; j < k; ++j) {
      const fs::path m = dir / "members" / (job.unit_name(j) + "_final");
      if (!fs::exists(m / "member.json"))
        throw InputError(dir.string() + ": convention " + job.unit_name(k) + " needs " + job.unit_name(j) + " first");
      std::shared_ptr<agents::ActorNetwork> actor(agents::LoadCheckpoint(m.string()));
      finished.push_back(std::make_shared<NetworkPartner>(std::move(actor), job.unit_name(j)));
    }
    const uint64_t seed = r.seed + static_cast<uint64_t>(k);
    if (o.log) o.log("convention " + name + " (" + std::to_string(k + 1) + "/" + std::to_string(r.members) + ")\n");
    ComediOptions co;
    co.w_xp = r.w_xp;
    co.w_mp = r.w_mp;
    ComediTrainer trainer(cfg, r.layout, seed, finished, co);
    nlohmann::json i = info(seed);
    i["comedi"] = {{"convention", k + 1}, {"w_xp", r.w_xp}, {"w_mp", r.w_mp}};
    drive(trainer, i);
  } else {
    for (int attempt = 0; attempt < 2; ++attempt) {
      TrainConfig c = fs::exists(run_dir / "run.json") ? RunDirectory::Open(run_dir).config() : cfg;
      if (cfg.threads > 0) c.threads = cfg.threads;
      MepTrainer trainer(c, r.layout, r.seed, MepOptions{r.members, r.alpha});
      nlohmann::json i = info(r.seed);
      i["member"] = "all";
      i["mep"] = {{"members", r.members}, {"alpha", r.alpha}};
      drive(trainer, i);
      if (o.gate <= 0) break;
      double sum = 0;
      nlohmann::json per = nlohmann::json::object();
      const std::string latest = RunDirectory::Open(run_dir).Latest();
      for (int m = 0; m < r.members; ++m) {
        const double v = SelfPlayOf(latest + "/member_" + std::to_string(m), 8, &eval_pool);
        per["mep" + std::to_string(m + 1)] = v;
        sum += v;
      }
      const double mean = sum / r.members;
      record["gate"] = {{"gate", o.gate}, {"self_play", mean}, {"per_member", per}, {"env_steps", budget()}};
      std::snprintf(buf, sizeof buf, "mep: members' self-play %.1f at %lld steps each (gate %.0f)\n", mean,
                    static_cast<long long>(budget()), o.gate);
      if (o.log) o.log(buf);
      if (mean >= o.gate || budget() >= o.gate_steps) break;
      if (o.log) o.log("mep: below the gate, training on to " + std::to_string(o.gate_steps) + " steps per member\n");
      ExtendRun(run_dir, o.gate_steps);
    }
  }
  // Extraction.
  auto add = [&](const std::string& prefix, int64_t seed, const std::string& role, int member) {
    const std::vector<Extracted> picked = ExtractInitMidFinal(RunCurve(run_dir, member), RunCheckpoints(run_dir, member));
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
      CopyActor(e.saved.dir, dir / m.agent, m);
      std::snprintf(buf, sizeof buf, "%s: %s at %lld steps (logged return %.1f, target %.1f)\n", m.name.c_str(),
                    fs::path(e.saved.dir).lexically_relative(dir).c_str(), static_cast<long long>(m.env_steps),
                    m.logged_return, m.target);
      if (o.log) o.log(buf);
    }
  };
  // The unit's env steps (the run's last logged line), for the stage's steps per second.
  {
    std::istringstream lines(ReadAll((run_dir / "metrics.jsonl").string()));
    std::string line;
    int64_t steps = 0;
    while (std::getline(lines, line)) {
      const nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
      if (!j.is_discarded() && j.contains("env_steps") && j["env_steps"].is_number_integer())
        steps = std::max(steps, j["env_steps"].get<int64_t>());
    }
    record["env_steps"] = steps;
  }
  if (r.method == "sp") {
    add(name, static_cast<int64_t>(r.seed + static_cast<uint64_t>(k)), RoleOf(r, k), -1);
  } else if (r.method == "comedi") {
    // The convention as training left it: the run's last checkpoint.
    const std::vector<SavedCheckpoint> saved = RunCheckpoints(run_dir);
    if (saved.empty()) throw InputError(run_dir.string() + ": no checkpoint");
    PopulationMember m;
    m.name = name + "_final";
    m.seed = static_cast<int64_t>(r.seed + static_cast<uint64_t>(k));
    m.stage = "final";
    m.role = "pool";
    m.env_steps = saved.back().env_steps;
    m.iteration = saved.back().iteration;
    const std::vector<CurvePoint> curve = RunCurve(run_dir);
    m.logged_return = curve.empty() ? 0 : curve.back().sparse_return;
    m.target = m.logged_return;
    m.agent = "members/" + m.name;
    CopyActor(saved.back().dir, dir / m.agent, m);
  } else {
    // The last held_out members are kept out of the pool (and so out of the VAE's data).
    for (int m = 0; m < r.members; ++m)
      add("mep" + std::to_string(m + 1), static_cast<int64_t>(r.seed), RoleOf(r, m), m);
  }
  return record;
}

Population AssemblePopulation(const fs::path& dir, const PopulationJob& job) {
  Population pop;
  pop.dir = dir;
  pop.method = job.request.method;
  pop.layout = job.request.layout;
  pop.preset = job.request.preset;
  pop.seed = static_cast<int64_t>(job.request.seed);
  for (int k = 0; k < job.units(); ++k)
    for (const std::string& name : UnitMembers(job, k)) {
      const fs::path f = dir / "members" / name / "member.json";
      const nlohmann::json j = nlohmann::json::parse(ReadAll(f.string()), nullptr, false);
      if (j.is_discarded() || !j.is_object())
        throw InputError(f.string() + ": missing or not a member record (train the population first)");
      pop.members.push_back(MemberFromJson(j, dir, f, ""));
    }
  SavePopulation(pop);
  return LoadPopulation(dir);
}

Population TrainPopulation(const fs::path& dir, const PopulationRequest& request, bool resume,
                           const std::function<void(const std::string&)>& log, bool tty) {
  const PopulationJob job = OpenPopulation(dir, request, resume);
  PopulationUnitOptions o;
  o.log = log;
  o.tty = tty;
  for (int k = 0; k < job.units(); ++k) TrainPopulationUnit(dir, job, k, o);
  return AssemblePopulation(dir, job);
}

double FinalsSelfPlay(const Population& p, int episodes, ThreadPool* pool, nlohmann::json& per) {
  double sum = 0;
  int n = 0;
  for (const PopulationMember& m : p.members) {
    if (m.stage != "final") continue;
    const double r = SelfPlayOf(p.AgentDir(m), episodes, pool);
    per[m.name] = r;
    sum += r;
    ++n;
  }
  return n ? sum / n : 0.0;
}

}  // namespace goat::training
