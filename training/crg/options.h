// The Cooperative Reaching Game methods' settings (algorithms §3.2.3) and the log they write to.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace goat::training {

struct CrgOptions {
  int seeds = 5;                 // seeds per method
  int members = 8;               // MEP population
  int sp_seeds = 10, sp_held_out = 2;
  int64_t member_steps = 500000, coop_steps = 2000000;
  int envs = 64, ppo_epochs = 10, hidden = 64;
  double lr = 5e-4, entropy_coef = 0.01, gamma = 0.99, lambda = 0.95, clip = 0.2, max_grad_norm = 10;
  double mep_alpha = 0.01;
  // VAE.
  int z_dim = 8, vae_epochs = 200, vae_batch = 64, vae_episodes_per_pair = 8;
  double vae_lr = 1e-3, vae_kappa = 10, vae_val_fraction = 0.1;
  // Adversary (GOAT, MiniMax): batch = envs.
  double adversary_lr = 1e-3, kl_coef = 0.003, mean_clip = 0.2;
  int adversary_hidden = 128;
  int eval_episodes = 200;  // per heuristic
  std::vector<std::string> methods = {"sp", "fcp", "mep", "gamma", "goat", "minimax"};
  // full (§3.2.3), fast (§5.3: 1M cooperator steps, 5 PPO epochs, 0.5M per member) or smoke.
  static CrgOptions Preset(const std::string& name);
};

using CrgLog = std::function<void(const std::string&)>;
// printf-style formatting of up to four numbers, for log lines.
std::string CrgFmt(const char* format, double a, double b = 0, double c = 0, double d = 0);

}  // namespace goat::training
