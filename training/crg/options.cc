#include "training/crg/options.h"

#include <cstdio>

#include "game/check.h"

namespace goat::training {

CrgOptions CrgOptions::Preset(const std::string& name) {
  CrgOptions o;
  if (name == "full") return o;
  if (name == "fast") {
    o.coop_steps = 1000000;
    o.ppo_epochs = 5;
    o.member_steps = 500000;
    return o;
  }
  if (name == "smoke") {
    o.seeds = 2;
    o.members = 2;
    o.sp_seeds = 3;
    o.sp_held_out = 1;
    o.member_steps = 4000;
    o.coop_steps = 6000;
    o.envs = 16;
    o.ppo_epochs = 2;
    o.vae_epochs = 3;
    o.vae_batch = 16;
    o.vae_episodes_per_pair = 2;
    o.eval_episodes = 8;
    return o;
  }
  throw InputError("unknown CRG preset '" + name + "' (full, fast, smoke)");
}

std::string CrgFmt(const char* f, double a, double b, double c, double d) {
  char buf[256];
  std::snprintf(buf, sizeof buf, f, a, b, c, d);
  return buf;
}

}  // namespace goat::training
