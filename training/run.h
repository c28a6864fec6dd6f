// Run management (algorithms §2.1.5, §2.9): a run directory, resume, the evaluation and
// checkpoint cadence and the metrics log, for any Trainer. cli/ only parses flags and wires.
//
// A run directory:
//   run.json                 command, layout, seed, preset, the full config, and what the caller
//                            adds (partners, pool members, …)
//   metrics.jsonl            one line per iteration; evaluation lines ("eval_sparse_return",
//                            "eval": {partner: {mean, stderr, seat0, seat1}}) of their own
//   checkpoints/it_NNNNNN/   Trainer::SaveState, each written to a temporary and renamed
//   checkpoints/latest       the name of the newest complete checkpoint
// A resumed run continues from `latest`; metrics lines past it are dropped (they are redone), so a
// stopped and resumed run ends with the same weights and metrics as an uninterrupted one.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "training/config.h"
#include "training/partners.h"
#include "training/stages.h"
#include "training/trainer.h"

namespace goat::training {

class RunDirectory {
 public:
  // A new run: writes run.json (info must hold "config"); refuses a directory that holds a run.
  static RunDirectory Create(const std::filesystem::path& dir, const nlohmann::json& info);
  // An existing run; InputError when it has no valid run.json.
  static RunDirectory Open(const std::filesystem::path& dir);

  const std::filesystem::path& dir() const { return dir_; }
  const nlohmann::json& info() const { return info_; }
  TrainConfig config() const;
  // The newest complete checkpoint's directory, or "" when there is none.
  std::string Latest() const;
  std::filesystem::path checkpoints() const { return dir_ / "checkpoints"; }

 private:
  std::filesystem::path dir_;
  nlohmann::json info_;
};

// A held-out evaluation partner; a null policy means the trained policy itself (self-play).
struct EvalPartner {
  std::string name;
  std::shared_ptr<PartnerPolicy> policy;
};

struct DriveOptions {
  int64_t iterations = 0;  // stop after this many more iterations (0: at the config's env_steps)
  bool resume = false;     // load `latest` first (when there is one)
  std::vector<EvalPartner> eval_partners;  // none: no evaluation
  std::function<void(const std::string&)> log;  // progress lines (e.g. to stderr); may be empty
  bool tty = false;                             // progress rewritten in place
  // Also checkpoint after each of the first this-many iterations (population members: their
  // "init" checkpoint is then the policy after its first update, §2.2.1).
  int checkpoint_first = 0;
  // Stop at the next iteration boundary once this says so: a checkpoint to resume from is saved
  // first, then Stopped is thrown (training/stages.h).
  const StopPolicy* stop = nullptr;
  // What older checkpoints keep once a newer one is written: everything; only the actor and the
  // step count (model.safetensors, config.json, trainer.json: enough to extract members from); or
  // nothing (only the newest checkpoint stays).
  enum class Keep { kAll, kActors, kLatest };
  Keep keep = Keep::kAll;
};

struct DriveResult {
  int64_t iteration = 0, env_steps = 0;
  std::string checkpoint;  // the latest checkpoint's directory
};

// A file in a checkpoint that was written only because a job stopped there (--stop-after): it is
// resumed from but never extracted, and removed once a newer checkpoint is written.
inline constexpr const char* kResumeOnly = "resume_only";

// Iterates the trainer to the stop point: one metrics line per iteration, a checkpoint every
// checkpoint_interval iterations, at every evaluation and at the end, and an evaluation every
// eval_interval iterations and at the last iteration of the budget.
DriveResult Drive(RunDirectory& run, Trainer& trainer, const DriveOptions& options);

// The trained policy with each partner, both seats, on policies in memory (algorithms §2.9):
// ceil(eval_episodes / 2) episodes per seat, seeded by the run seed and the iteration.
nlohmann::json EvaluateTrainer(Trainer& trainer, const std::vector<EvalPartner>& partners, ThreadPool* pool);

}  // namespace goat::training
