#include "training/trainer.h"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "agents/nn/gemm.h"
#include "agents/nn/safetensors.h"
#include "game/check.h"
#include "game/encodings.h"

namespace goat::training {
namespace ov = goat::overcooked;

namespace {
using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }
}  // namespace

std::string IterationStats::Json() const {
  nlohmann::json j = {{"iteration", iteration},         {"env_steps", env_steps},
                      {"shaping_factor", shaping_factor}, {"entropy_coef", entropy_coef},
                      {"sparse_return", sparse_return}, {"shaped_return", shaped_return},
                      {"deliveries", deliveries},       {"policy_loss", policy_loss},
                      {"value_loss", value_loss},       {"entropy", entropy},
                      {"ratio", ratio},                 {"clip_fraction", clip_fraction},
                      {"actor_grad_norm", actor_grad_norm}, {"critic_grad_norm", critic_grad_norm},
                      {"rollout_s", rollout_s},         {"inference_s", inference_s},
                      {"update_s", update_s}};
  for (auto it = extra.begin(); it != extra.end(); ++it) j[it.key()] = it.value();
  return j.dump();
}

agents::CheckpointConfig LearnerConfig(const TrainConfig& config, const ov::Layout& layout,
                                       const std::string& algorithm, uint64_t seed) {
  agents::CheckpointConfig ac;
  ac.type = config.recurrent ? "recurrent" : "feedforward";
  ac.width = layout.width();
  ac.height = layout.height();
  ac.hidden = config.hidden;
  if (config.conv_channels.size() != 3) throw InputError("conv_channels: three widths are needed");
  ac.conv = {config.conv_channels[0], config.conv_channels[1], config.conv_channels[2]};
  ac.layout = layout.name();
  ac.old_dynamics = config.old_dynamics;
  ac.horizon = config.episode_length;
  ac.algorithm = algorithm;
  ac.seed = static_cast<int64_t>(seed);
  return ac;
}

MappoTrainer::MappoTrainer(const TrainConfig& config, const std::string& layout, uint64_t seed,
                           const std::string& algorithm, int critic_channels, int critics)
    : config_(config),
      layout_(ov::Layout::Load(layout, ov::LayoutOptions{config.old_dynamics})),
      seed_(seed) {
  if (layout_.num_players() != 2) throw InputError("MAPPO training needs a two-player layout");
  if (config.episode_length % config.chunk_length != 0)
    throw InputError("episode_length must be a multiple of chunk_length");
  pool_ = std::make_unique<ThreadPool>(std::max(1, config.threads));
  mappo_ = std::make_unique<Mappo>(config, LearnerConfig(config, layout_, algorithm, seed), critic_channels, seed,
                                   pool_.get(), critics);
  engine_ = std::make_unique<RolloutEngine>(layout_, config.envs, config.episode_length, pool_.get());
  if (config.solo_envs > 0) {
    solo_engine_ = std::make_unique<RolloutEngine>(layout_, config.solo_envs, config.episode_length, pool_.get());
    for (const std::string& spec : config.solo_partners)
      solo_partners_.push_back(spec == "self" ? nullptr : std::make_unique<ScriptedPartner>(spec));
  }
}

std::unique_ptr<nn::ScopedGemmPrecision> MappoTrainer::ScopePrecision(IterationStats& st) {
  // The configured precision for this iteration's products (rollout inference and update), the
  // process's own (fp32) again afterwards.
  auto precision = std::make_unique<nn::ScopedGemmPrecision>(
      config_.matmul == "bf16" ? nn::GemmPrecision::kBf16 : nn::GemmPrecision::kFp32);
  if (config_.matmul != "fp32") {
    if (!precision->applied() && !warned_precision_) {
      std::fprintf(stderr, "warning: matmul \"%s\" needs AVX512_BF16, which this CPU lacks: training in fp32\n",
                   config_.matmul.c_str());
      warned_precision_ = true;
    }
    st.extra["matmul"] = nn::GemmPrecisionName(nn::CurrentGemmPrecision());
  }
  return precision;
}

RolloutOptions MappoTrainer::CurrentRolloutOptions(const std::vector<float>& id_planes) const {
  RolloutOptions ro;
  ro.shaping_factor = std::max(0.0, 1.0 - static_cast<double>(env_steps_) / config_.shaping_horizon);
  ro.placement_bonus = config_.placement_bonus;
  ro.id_planes = id_planes;
  ro.chunk_length = config_.chunk_length;
  ro.recurrent = config_.recurrent;
  return ro;
}

void MappoTrainer::TallyRollout(const RolloutResult& r, IterationStats& st) {
  double sparse = 0, shaped = 0, deliveries = 0;
  double own_soups = 0, partner_soups = 0, own_pots = 0, partner_pots = 0;
  int learner_seats = 0, partner_seats = 0;
  for (const EnvOutcome& o : r.envs) {
    sparse += o.sparse;
    deliveries += o.deliveries;
    for (int s = 0; s < 2; ++s)
      if (o.seats[s] == kLearner) {
        shaped += o.shaped[s];
        own_soups += o.delivered[s];
        own_pots += o.potted[s];
        ++learner_seats;
      } else {
        partner_soups += o.delivered[s];
        partner_pots += o.potted[s];
        ++partner_seats;
      }
  }
  const double E = static_cast<double>(r.envs.size());
  st.sparse_return = sparse / E;
  st.shaped_return = learner_seats ? shaped / learner_seats : 0;
  st.deliveries = deliveries / E;
  // Who did the work (per seat and episode): the learner's own soups and pottings beside its
  // partners' (self-play: both seats are the learner's; no partner figures).
  st.extra["own_deliveries"] = learner_seats ? own_soups / learner_seats : 0.0;
  st.extra["own_pottings"] = learner_seats ? own_pots / learner_seats : 0.0;
  if (partner_seats) {
    st.extra["partner_deliveries"] = partner_soups / partner_seats;
    st.extra["partner_pottings"] = partner_pots / partner_seats;
  }
}

void MappoTrainer::TallyUpdate(const MappoStats& ms, IterationStats& st) {
  st.policy_loss = ms.policy_loss;
  st.value_loss = ms.value_loss;
  st.entropy = ms.entropy;
  st.ratio = ms.ratio;
  st.clip_fraction = ms.clip_fraction;
  st.actor_grad_norm = ms.actor_grad_norm;
  st.critic_grad_norm = ms.critic_grad_norm;
}

IterationStats MappoTrainer::IterateWith(const std::vector<PartnerPolicy*>& partners,
                                         const std::vector<float>& id_planes,
                                         const std::function<EpisodePlan(Rng&)>& plan_fn) {
  IterationStats st;
  const auto precision = ScopePrecision(st);
  st.entropy_coef = config_.EntropyCoefAt(static_cast<double>(env_steps_) / static_cast<double>(config_.env_steps));
  Rng rng = Rng(seed_).Fork(1000 + static_cast<uint64_t>(iteration_));
  const auto t0 = Clock::now();
  const EpisodePlan plan = plan_fn(rng);
  const RolloutOptions ro = CurrentRolloutOptions(id_planes);
  st.shaping_factor = ro.shaping_factor;
  const LearnerNets nets = mappo_->nets();
  if (config_.rollout_shards > 0) {
    last_ = RunSharded(plan, partners, true, &buffer_, ro, rng);
    st.extra["rollout_shards"] = config_.rollout_shards;
  } else {
    last_ = engine_->Run(plan, partners, &nets, &buffer_, ro, rng);
  }
  TallyRollout(last_, st);
  st.inference_s = last_.inference_s;
  env_steps_ += last_.env_steps;
  std::vector<UpdateTerm> terms = {UpdateTerm{&buffer_, 0, 1.0}};
  if (solo_engine_) {
    // Solo episodes: the learner with a scripted partner, its seat alternating; their own stream.
    Rng srng = Rng(seed_).Fork(0x534F4C4Full + (static_cast<uint64_t>(iteration_) << 32));  // "SOLO"
    EpisodePlan sp;
    const int n = static_cast<int>(solo_partners_.size());
    sp.seats.resize(config_.solo_envs);
    // "self": the learner in both seats (self-play); otherwise scripted partner k mod n.
    std::vector<PartnerPolicy*> solo;
    std::vector<int> index(n, -1);
    for (int k = 0; k < n; ++k)
      if (solo_partners_[k]) {
        index[k] = static_cast<int>(solo.size());
        solo.push_back(solo_partners_[k].get());
      }
    for (int e = 0; e < config_.solo_envs; ++e) {
      sp.seats[e][e % 2] = kLearner;
      sp.seats[e][1 - e % 2] = index[e % n] < 0 ? kLearner : index[e % n];
    }
    if (config_.random_start) sp.starts = RandomStarts(layout_, config_.solo_envs, srng);
    // Self-play only: one unseated placeholder keeps the critic's policy-id planes in the input.
    if (solo.empty() && !id_planes.empty()) {
      if (!solo_placeholder_) solo_placeholder_ = std::make_unique<ScriptedPartner>("stay");
      solo.push_back(solo_placeholder_.get());
    }
    RolloutOptions so = ro;
    if (!id_planes.empty()) so.id_planes.assign(solo.size(), 0.f);  // scripted partners: plane 0
    const RolloutResult r = solo_engine_->Run(sp, solo, &nets, &solo_buffer_, so, srng);
    double sparse = 0, own = 0;
    for (const EnvOutcome& o : r.envs) {
      sparse += o.sparse / r.envs.size();
      for (int s = 0; s < 2; ++s)
        if (o.seats[s] == kLearner) own += o.shaped[s] / r.envs.size();
    }
    st.extra["solo_sparse_return"] = sparse;
    st.extra["solo_shaped_return"] = own;
    st.inference_s += r.inference_s;
    env_steps_ += r.env_steps;
    terms.push_back(UpdateTerm{&solo_buffer_, 0, 1.0});
  }
  st.rollout_s = Since(t0);
  const auto t1 = Clock::now();
  if (before_update_) before_update_(buffer_, st);
  Rng update_rng = Rng(seed_).Fork(1u << 30 | static_cast<uint64_t>(iteration_));
  for (const UpdateTerm& u : terms) mappo_->ComputeAdvantages(*u.buffer);
  TallyUpdate(mappo_->Update(terms, st.entropy_coef, update_rng), st);
  st.update_s = Since(t1);
  ++iteration_;
  st.iteration = iteration_;
  st.env_steps = env_steps_;
  return st;
}

RolloutResult MappoTrainer::RunSharded(const EpisodePlan& plan, const std::vector<PartnerPolicy*>& partners,
                                       bool with_learner, TrajectoryBuffer* buffer, const RolloutOptions& options,
                                       Rng& rng) {
  CollectJob job;
  job.policy_version = static_cast<uint64_t>(iteration_);
  if (with_learner) {
    job.actor = &mappo_->actor();
    job.critic = mappo_->nets().critic;
  }
  job.partners = partners;
  job.options = options;
  job.layout = &layout_;
  job.horizon = config_.episode_length;
  job.orders = SplitPlan(plan, config_.rollout_shards, rng);
  if (!collector_ && !local_) local_ = std::make_unique<LocalCollector>(pool_.get());
  std::vector<ShardOutput> outputs = (collector_ ? collector_ : local_.get())->Collect(job);
  return MergeShards(outputs, job.orders, with_learner ? buffer : nullptr);
}

void MappoTrainer::set_collector(RolloutCollector* collector) {
  if (collector && config_.rollout_shards == 0)
    throw InputError("this run rolls out unsharded: rollouts on workers need a run with rollout_shards");
  if (collector && config_.matmul != "fp32")
    throw InputError("rollouts on workers are fp32; this run trains with matmul \"" + config_.matmul + "\"");
  collector_ = collector;
}

void MappoTrainer::SaveState(const std::string& dir) {
  std::filesystem::create_directories(dir);
  mappo_->actor().set_steps(env_steps_);
  agents::SaveCheckpoint(dir, mappo_->actor());
  nn::WriteSafetensors(dir + "/trainer.safetensors", mappo_->State(), {});
  nlohmann::json norms = nlohmann::json::array();
  for (const auto& n : mappo_->ValueNormState()) norms.push_back({n[0], n[1], n[2]});
  nlohmann::json j = {{"iteration", iteration_}, {"env_steps", env_steps_}, {"seed", seed_},
                      {"value_norm", norms[0]},  {"value_norms", norms},    {"extra", ExtraState()}};
  std::ofstream out(dir + "/trainer.json");
  out << j.dump(2) << "\n";
  if (!out) throw InputError("cannot write " + dir + "/trainer.json");
}

void MappoTrainer::LoadState(const std::string& dir) {
  auto loaded = agents::LoadCheckpoint(dir);
  mappo_->actor().module().LoadState(loaded->module().State());
  std::ifstream in(dir + "/trainer.json");
  std::stringstream ss;
  ss << in.rdbuf();
  nlohmann::json j = nlohmann::json::parse(ss.str(), nullptr, false);
  if (j.is_discarded() || !j.contains("iteration")) throw InputError(dir + "/trainer.json: not a trainer state");
  std::vector<std::array<double, 3>> norms;
  const nlohmann::json& nj = j.contains("value_norms") ? j["value_norms"] : nlohmann::json::array({j["value_norm"]});
  for (const auto& n : nj) norms.push_back({n[0].get<double>(), n[1].get<double>(), n[2].get<double>()});
  nn::SafetensorsFile f = nn::ReadSafetensors(dir + "/trainer.safetensors");
  mappo_->LoadState(f.tensors, norms);
  iteration_ = j["iteration"].get<int64_t>();
  env_steps_ = j["env_steps"].get<int64_t>();
  mappo_->actor().set_steps(env_steps_);
  if (j.contains("extra")) LoadExtraState(j["extra"]);
}

}  // namespace goat::training
