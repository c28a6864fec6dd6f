#include "training/methods.h"

#include "game/check.h"

namespace goat::training {

const std::vector<MethodInfo>& Methods() {
  static const std::vector<MethodInfo> table = {
      {"bcrl", "BC+RL", PartnerSource::kBcProxy, "", "coop", "", "", true,
       "BC+RL: a cooperator against one frozen behaviour-cloning partner"},
      {"fcp", "FCP", PartnerSource::kPool, "sp", "coop", "", "", true,
       "FCP: a cooperator against the init/mid/final checkpoints of self-play seeds"},
      {"mep", "MEP", PartnerSource::kPool, "mep", "coop", "", "", true,
       "MEP: a cooperator against a maximum-entropy population"},
      {"comedi", "CoMeDi", PartnerSource::kPool, "comedi", "coop", "", "", true,
       "CoMeDi: a cooperator against conventions trained for cross-play diversity"},
      {"gamma", "MEP+GAMMA", PartnerSource::kVae, "", "gamma", "", "", true,
       "GAMMA (MEP+GAMMA): a cooperator against VAE partners with z ~ N(0, I) per environment and episode"},
      {"goat", "GOAT", PartnerSource::kVae, "", "goat", "regret", "code", true,
       "GOAT: a cooperator against VAE partners whose latents an adversary picks to maximise regret (partner "
       "self-play return - cross-play return)"},
      {"goat_paper", "GOAT (paper's adversary settings)", PartnerSource::kVae, "", "goat", "regret", "paper", false,
       "GOAT with the paper's adversary settings (lr 5e-4, c_KL 5.0; goat train goat --adversary paper)"},
      {"minimax", "MiniMax", PartnerSource::kVae, "", "goat", "minimax", "code", false,
       "MiniMax ablation: GOAT's adversary minimising the cooperator's cross-play return"},
  };
  return table;
}

std::string MethodNames() {
  std::string s;
  for (const MethodInfo& m : Methods()) s += (s.empty() ? "" : ", ") + m.name;
  return s;
}

const MethodInfo& Method(const std::string& name) {
  for (const MethodInfo& m : Methods())
    if (m.name == name) return m;
  throw InputError("unknown method '" + name + "' (methods: " + MethodNames() + ")");
}

}  // namespace goat::training
