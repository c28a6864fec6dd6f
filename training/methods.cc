#include "training/methods.h"

#include "game/check.h"

namespace goat::training {

const std::vector<MethodInfo>& Methods() {
  static const std::vector<MethodInfo> table = {
      {"bcrl", "BC+RL", PartnerSource::kBcProxy, "", "coop", "", "", true},
      {"fcp", "FCP", PartnerSource::kPool, "sp", "coop", "", "", true},
      {"mep", "MEP", PartnerSource::kPool, "mep", "coop", "", "", true},
      {"comedi", "CoMeDi", PartnerSource::kPool, "comedi", "coop", "", "", true},
      {"gamma", "MEP+GAMMA", PartnerSource::kVae, "", "gamma", "", "", true},
      {"goat", "GOAT", PartnerSource::kVae, "", "goat", "regret", "code", true},
      {"goat_paper", "GOAT (paper's adversary settings)", PartnerSource::kVae, "", "goat", "regret", "paper", false},
      {"minimax", "MiniMax", PartnerSource::kVae, "", "goat", "minimax", "code", false},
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
