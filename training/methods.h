// The cooperator methods of the Overcooked pipeline (algorithms §2.3–2.7), in one table: where a
// method's partners come from and how its trainer is made. The pipeline, `goat reproduce` and the
// bundle read this table instead of comparing names.
#pragma once

#include <string>
#include <vector>

namespace goat::training {

enum class PartnerSource {
  kPool,      // the pool members of a population (pool_population: sp, mep or comedi)
  kVae,       // partners decoded from the VAE (GAMMA: prior draws; GOAT / MiniMax: an adversary)
  kBcProxy,   // one frozen behaviour-cloning partner (BC+RL)
};

struct MethodInfo {
  std::string name;             // as in --methods and in checkpoint names
  std::string label;            // as participants' researchers read it (report, lobby)
  PartnerSource source = PartnerSource::kPool;
  std::string pool_population;  // kPool: the population whose pool members partner it
  std::string trainer;          // coop (PoolTrainer), gamma (GammaTrainer), goat (GoatTrainer)
  std::string objective;        // goat trainer: regret or minimax
  std::string adversary;        // goat trainer: code or paper settings
  bool bundled = false;         // copied to checkpoints/ by --bundle (the study's partner types)
  std::string help;             // one line for --help (the commands that train it)
};

// Every method, in the report's order.
const std::vector<MethodInfo>& Methods();
// The method called `name`; InputError listing the names otherwise.
const MethodInfo& Method(const std::string& name);
// The methods' names joined by ", " (for help texts and errors).
std::string MethodNames();

}  // namespace goat::training
