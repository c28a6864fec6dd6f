// Long work in short stages (issue 25): a pipeline directory that lives in a git tree, filled by
// stages of at most ~30 minutes, each of which declares what it keeps. A job may be stopped at
// any moment (a 3-hour cluster limit, a preempted instance): what a finished stage kept is never
// rewritten, and a stage in progress keeps its resumable state (its latest checkpoint) on disk,
// so a fresh clone of the tree continues where the last commit left it.
//
//   stages/<name>.json   {"done", "wall_s", "wall_s_parts", "kept": {file: digest}, …}
//   stages/<name>.part.json  an unfinished stage: wall time spent so far, in how many jobs
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace goat::training {

// When a job must stop: a wall-clock deadline (--stop-after MINUTES) and/or a number of stages
// (tests). Checked at iteration boundaries (training), epoch boundaries (the VAE) and between
// stages.
class StopPolicy {
 public:
  using Clock = std::chrono::steady_clock;
  StopPolicy() = default;
  static StopPolicy After(double minutes);
  void set_max_stages(int n) { max_stages_ = n; }
  // True once the deadline has passed.
  bool Due() const;
  // Counts a finished stage; true when no further stage may start.
  bool StageFinished();
  bool stages_exhausted() const { return max_stages_ > 0 && stages_done_ >= max_stages_; }
  bool active() const { return has_deadline_; }

 private:
  bool has_deadline_ = false;
  Clock::time_point deadline_{};
  int max_stages_ = 0, stages_done_ = 0;
};

// Thrown at a boundary once a stop is due, after everything of the current iteration is written
// and a checkpoint to resume from has been saved.
class Stopped : public std::runtime_error {
 public:
  explicit Stopped(const std::string& where) : std::runtime_error("stopped: " + where) {}
};

// What a stage leaves in the tree: every file under `roots` (relative to the pipeline directory)
// that matches no `keep` pattern is removed when the stage is done. Patterns are relative paths
// where `*` matches any run of characters, '/' included.
struct StageManifest {
  std::vector<std::string> roots;
  std::vector<std::string> keep;
};

bool GlobMatch(const std::string& pattern, const std::string& path);

// 64-bit FNV-1a of a file's bytes, as 16 hex digits.
std::string FileDigest(const std::filesystem::path& file);

// Applies the manifest under dir: removes what it does not keep (and folders left empty) and
// returns {relative path: digest} of what stays.
nlohmann::json ApplyManifest(const std::filesystem::path& dir, const StageManifest& m);

// A run's metrics.jsonl with its bulky per-iteration arrays ("latents": z, eps, log_prob) moved to
// latents.safetensors beside it (float32, one row block per iteration; the line keeps
// "latents_row"). Idempotent. Readers get them back with ReadLatents.
void CompactMetrics(const std::filesystem::path& run_dir);
// Per metrics line that had latents (by iteration): {"z": [[..]], "eps": .., "log_prob": [..]}; from
// the lines themselves or from latents.safetensors.
std::vector<std::pair<int64_t, nlohmann::json>> ReadLatents(const std::filesystem::path& run_dir);

// Runs named stages in a pipeline directory. A stage whose marker says done is skipped (its
// result returned); otherwise it runs, its manifest is applied, and its marker is written. A
// Stopped from inside leaves the stage unfinished: its time is added to its .part.json.
class StageRunner {
 public:
  StageRunner(std::filesystem::path dir, StopPolicy* stop, std::function<void(const std::string&)> log);
  // Declares the plan's stages in order (for "stage k of N" and the estimate of what is left).
  void Plan(const std::vector<std::string>& names) { planned_ = names; }
  bool Done(const std::string& name) const;
  nlohmann::json Run(const std::string& name, const StageManifest& manifest, const std::function<nlohmann::json()>& fn);
  const nlohmann::json& walls() const { return walls_; }

 private:
  std::filesystem::path dir_;
  StopPolicy* stop_;
  std::function<void(const std::string&)> log_;
  std::vector<std::string> planned_;
  nlohmann::json walls_ = nlohmann::json::object();
  double ran_s_ = 0;
  int ran_ = 0;
};

}  // namespace goat::training
