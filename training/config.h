// Training configuration: presets in training/presets/*.json (`paper`, `fast`) or a file, parsed
// strictly — an unknown key or a bad value is an InputError naming the key.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace goat::training {

struct TrainConfig {
  std::string name;  // preset name or file
  // Environment.
  int envs = 200;               // parallel environments E
  int episode_length = 400;     // T (no early termination)
  bool old_dynamics = true;
  bool random_start = false;    // random joint start positions every episode
  double placement_bonus = 0;   // extra constant reward per ingredient put in a pot (SP pool: 5)
  double shaping_horizon = 100e6;  // f_t = max(0, 1 − n_t / H)
  int64_t env_steps = 150000000;
  // Networks.
  std::vector<int> conv_channels = {32, 64, 32};
  int hidden = 64;
  bool recurrent = true;
  // PPO.
  int ppo_epochs = 15;
  int minibatches = 1;          // Adam steps per epoch (MAPPO num_mini_batch; the paper: 1)
  int chunk_length = 10;
  double lr_actor = 5e-4, lr_critic = 5e-4;
  double adam_eps = 1e-5, weight_decay = 0;
  double clip = 0.2;
  double value_clip = 0.2;
  double entropy_coef = 0.01;              // at the start
  std::optional<double> entropy_final;     // linearly to this at env_steps; unset: constant
  double huber_delta = 10;
  double max_grad_norm = 10;
  double gamma = 0.99, gae_lambda = 0.95;
  bool value_norm = true;
  // Matrix products of the convolutions during training (rollout inference and update): "fp32",
  // or "bf16" (bfloat16 operands, fp32 sums; AVX512_BF16 CPUs only — elsewhere fp32 with a warning).
  std::string matmul = "fp32";
  // Pool training (§2.1.1): the critic sees each seat's policy id as a constant plane ((k+1)/n for
  // pool member k of n, −1 for the learner): 54 input planes instead of 52.
  bool policy_id_planes = true;
  // Rollouts in shards (issue 18): 0 = one rollout over all environments with the iteration's
  // random stream (the default); K > 0 = K equal shards of environments, each with its own stream
  // drawn from the iteration's, run in-process or on DDS workers (`--workers`) — the same K gives
  // the same numbers wherever the shards run. K must divide envs.
  int rollout_shards = 0;
  // Solo episodes for cooperators (issue 26): each iteration also rolls out solo_envs environments
  // in which the learner's partner is one of solo_partners (environment k gets partner k mod n; the
  // learner's seat alternates): a scripted agent, or "self" (the learner in both seats), and
  // updates on them with the main buffer.
  // Against partners who cook by themselves, a learner otherwise learns to stay out of the way
  // and never cooks; these episodes pay only for its own cooking. They count in env_steps.
  int solo_envs = 0;
  std::vector<std::string> solo_partners = {"stay"};
  // Bookkeeping.
  int log_interval = 10;         // iterations
  int checkpoint_interval = 25;  // iterations
  int eval_interval = 25;        // iterations
  int eval_episodes = 48;
  int threads = 2;

  // The entropy bonus's coefficient at `progress` = env steps done / env_steps (clamped to [0, 1]).
  double EntropyCoefAt(double progress) const;
  // Env steps of one iteration: (envs + solo_envs) × episode_length.
  int64_t StepsPerIteration() const { return static_cast<int64_t>(envs + solo_envs) * episode_length; }
};

// Names of the bundled presets.
std::vector<std::string> PresetNames();
// A bundled preset by name, or a JSON file by path; keys absent from the file keep the `paper`
// defaults above.
TrainConfig LoadTrainConfig(const std::string& name_or_path);
TrainConfig ParseTrainConfig(const std::string& json, const std::string& source);
// InputError unless rollout_shards is 0 or divides envs (the one copy of this rule).
void ValidateShards(const TrainConfig& c);
std::string TrainConfigJson(const TrainConfig& c);

}  // namespace goat::training
