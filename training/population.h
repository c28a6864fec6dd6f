// Partner populations (algorithms §2.2): self-play seeds and MEP members trained on the platform,
// the init / mid / final checkpoint extraction of §2.2.1, and the population directory that the
// cooperator trainers (§2.3), the VAE dataset (§2.4) and evaluation read.
//
// A population directory:
//   population.json     {"method", "layout", "preset", "seed", "members": [{"name", "seed",
//                        "stage" (init|mid|final), "role" (pool|validation|held_out), "iteration",
//                        "env_steps", "logged_return", "target", "agent" (folder, relative)}]}
//   runs/<run>/         the run directories that trained the members (resumable)
//   members/<name>/     each member's actor checkpoint (model.safetensors + config.json)
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "agents/checkpoint.h"
#include "game/thread_pool.h"
#include "training/partners.h"
#include "training/run.h"
#include "training/stages.h"
#include "training/self_play.h"
#include "training/trainer.h"

namespace goat::training {

// ---- Checkpoint extraction (§2.2.1) ------------------------------------------------------------

struct CurvePoint {
  int64_t env_steps = 0;  // of the policy, after the logged iteration
  double sparse_return = 0;
};
struct SavedCheckpoint {
  int64_t env_steps = 0;  // of the policy, when saved
  std::string dir;
  int64_t iteration = 0;  // of the policy (its own trainer.json)
};
struct Extracted {
  std::string stage;        // init, mid, final
  double target = 0;        // 0, r_max / 2, r_max
  CurvePoint logged;        // the logged point closest to the target (earliest on ties)
  SavedCheckpoint saved;    // the checkpoint closest in steps to that point (earliest on ties)
};
// From a run's logged self-play sparse returns: r_max = the largest; for the targets 0, r_max/2 and
// r_max the closest logged point, then the saved checkpoint nearest it. InputError when either
// list is empty.
std::vector<Extracted> ExtractInitMidFinal(const std::vector<CurvePoint>& curve,
                                           const std::vector<SavedCheckpoint>& saved);

// ---- MEP (§2.2.2) ------------------------------------------------------------------------------

// −log p̄(a_i | o_i) with p̄ = (1/N) Σ_k π_k(a_i | o_i) over the given feed-forward members, for
// every row of obs ([R, W, H, 26]) and its action. Members are evaluated in blocks of rows, each
// member on one thread at a time.
std::vector<float> PopulationNegLogMeanProb(const std::vector<agents::RecurrentNet*>& members, const nn::Tensor& obs,
                                            const std::vector<int>& actions, ThreadPool* pool);

struct MepOptions {
  int members = 8;      // N
  double alpha = 0.01;  // population-entropy weight
};

// N feed-forward self-play members trained round robin: iteration k trains member k mod N on its
// own self-play episodes, whose rewards get α·(−log p̄) with p̄ over all N members as they were
// before the update. Logged returns are the game's (without the bonus); the bonus's mean per
// sample is logged as "mep_bonus". The config's env_steps is per member.
class MepTrainer : public Trainer {
 public:
  MepTrainer(const TrainConfig& member_config, const std::string& layout, uint64_t seed, const MepOptions& options);
  IterationStats Iterate() override;
  int64_t iteration() const override { return iteration_; }
  int64_t env_steps() const override;
  const TrainConfig& config() const override { return config_; }  // env_steps = N × per member
  const overcooked::Layout& layout() const override { return members_[0]->layout(); }
  uint64_t seed() const override { return seed_; }
  // The member trained last (member 0 before the first iteration).
  agents::ActorNetwork& policy() override { return members_[last_]->actor(); }
  void SaveState(const std::string& dir) override;  // dir/trainer.json + dir/member_<k>/
  void LoadState(const std::string& dir) override;

  int members() const { return static_cast<int>(members_.size()); }
  SelfPlayTrainer& member(int k) { return *members_[k]; }
  static uint64_t MemberSeed(uint64_t seed, int k);

 private:
  TrainConfig config_;
  uint64_t seed_;
  MepOptions options_;
  std::vector<std::unique_ptr<SelfPlayTrainer>> members_;
  std::unique_ptr<ThreadPool> pool_;
  int64_t iteration_ = 0;
  int last_ = 0;
};

// ---- Population directories --------------------------------------------------------------------

struct PopulationMember {
  std::string name;   // e.g. sp3_mid, mep2_final
  int64_t seed = 0;
  std::string stage;  // init, mid, final
  std::string role;   // pool, held_out
  int64_t iteration = 0, env_steps = 0;
  double logged_return = 0, target = 0;
  std::string agent;  // folder relative to the population directory
};

struct Population {
  std::filesystem::path dir;
  std::string method, layout, preset;
  int64_t seed = 0;
  std::vector<PopulationMember> members;
  // The members with this role, in index order.
  std::vector<const PopulationMember*> WithRole(const std::string& role) const;
  std::string AgentDir(const PopulationMember& m) const { return (dir / m.agent).string(); }
};

// Reads population.json strictly (InputError naming the file and key); every member's folder
// must exist.
Population LoadPopulation(const std::filesystem::path& dir);
// Writes population.json atomically.
void SavePopulation(const Population& p);
// One member as population.json (and a member's member.json) records it.
nlohmann::json MemberJson(const PopulationMember& m);

// The members of a population with a role (and, when stages is not empty, one of those stages) as
// frozen partners in memory, named "<member>".
std::vector<std::shared_ptr<PartnerPolicy>> PopulationPartners(const Population& p, const std::string& role,
                                                              const std::vector<std::string>& stages = {});

// The checkpoints a run directory (or, for MEP, one member of it: member ≥ 0) saved, and its
// logged self-play curve, in the policy's own env steps.
std::vector<SavedCheckpoint> RunCheckpoints(const std::filesystem::path& run, int member = -1);
std::vector<CurvePoint> RunCurve(const std::filesystem::path& run, int member = -1);

// ---- Training a population ------------------------------------------------------------------------

struct PopulationRequest {
  std::string method = "sp";      // sp (independent self-play seeds; FCP's pool), mep, or comedi
                                   // (conventions trained serially, §2.2.3; each member the last
                                   // checkpoint of its run)
  std::string layout;
  std::string preset;              // preset name or JSON file; empty: fast_sp (sp), fast_mep (mep)
  int members = 4;                 // sp: seeds seed .. seed+members-1; mep: N
  int held_out = -1;               // sp and mep: the last members, kept out of the pool for testing
                                   // (−1: 1 for sp, 0 for mep and comedi)
  int validation = 0;              // sp: the members before the held-out ones, kept out of the pool
                                   // for choosing settings (role "validation")
  double alpha = 0.01;             // mep
  double w_xp = 0.25, w_mp = 0.5;  // comedi
  uint64_t seed = 1;
  int threads = 0;                 // 0: the preset's
  std::string matmul;              // empty: the preset's
};

// How a unit (one SP member, one CoMeDi convention, the MEP population) trains.
struct PopulationUnitOptions {
  std::function<void(const std::string&)> log;
  bool tty = false;
  const StopPolicy* stop = nullptr;     // stop at an iteration boundary (Stopped)
  DriveOptions::Keep keep = DriveOptions::Keep::kAll;  // kActors: older checkpoints lose their optimiser state
  // Quality gate: when the unit's final members play themselves (8 episodes a seat) below `gate`
  // and its budget is below gate_steps per member, the run trains on to gate_steps, once.
  double gate = 0;
  int64_t gate_steps = 0;
};

// A population's request as stored in dir/population_run.json: created from `request` (checked;
// nothing is written for a bad one) or, with resume, read back (only threads may change).
struct PopulationJob {
  PopulationRequest request;
  TrainConfig config;
  int units() const { return request.method == "mep" ? 1 : request.members; }
  std::string unit_name(int k) const;  // sp<seed>, comedi<k+1>, mep
};
PopulationJob OpenPopulation(const std::filesystem::path& dir, const PopulationRequest& request, bool resume);

// Trains (or continues) unit k's run under dir/runs/ and extracts its members (init / mid / final,
// or a convention's final) into dir/members/<name>/ with member.json beside each actor. A unit
// whose members are extracted is not trained again; a killed call loses at most one iteration.
// Returns the unit's record: {"members": [names], "gate": {...}}.
nlohmann::json TrainPopulationUnit(const std::filesystem::path& dir, const PopulationJob& job, int k,
                                   const PopulationUnitOptions& options);
bool PopulationUnitDone(const std::filesystem::path& dir, const PopulationJob& job, int k);

// population.json from every unit's extracted members (in unit order).
Population AssemblePopulation(const std::filesystem::path& dir, const PopulationJob& job);

// Every unit, then the population: goat train pop.
Population TrainPopulation(const std::filesystem::path& dir, const PopulationRequest& request, bool resume,
                           const std::function<void(const std::string&)>& log, bool tty);

// A checkpoint's self-play return (both seats, `episodes` per seat, evaluation seed 7).
double SelfPlayOf(const std::string& checkpoint_dir, int episodes, ThreadPool* pool);
// Mean self-play return of a population's final members (both seats, `episodes` per seat); each
// member's in `per`.
double FinalsSelfPlay(const Population& p, int episodes, ThreadPool* pool, nlohmann::json& per);

}  // namespace goat::training
