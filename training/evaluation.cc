#include "training/evaluation.h"

#include "agents/eval.h"
#include "game/check.h"
#include "training/rollout.h"

namespace goat::training {

std::vector<PartnerEval> EvaluateWith(const overcooked::Layout& layout, PartnerPolicy& agent,
                                      const std::vector<PartnerPolicy*>& partners, int episodes_per_seat,
                                      int horizon, uint64_t seed, ThreadPool* pool) {
  if (episodes_per_seat < 1) throw InputError("evaluation needs at least one episode per seat");
  if (partners.empty()) return {};
  // Policy 0 is the agent; partner j is policy j + 1 unless it is the agent itself.
  std::vector<PartnerPolicy*> policies = {&agent};
  std::vector<int> index;
  for (PartnerPolicy* p : partners) {
    if (p == &agent) {
      index.push_back(0);
    } else {
      index.push_back(static_cast<int>(policies.size()));
      policies.push_back(p);
    }
  }
  const int P = static_cast<int>(partners.size());
  const int E = P * 2 * episodes_per_seat;
  EpisodePlan plan;
  plan.seats.resize(E);
  for (int j = 0; j < P; ++j)
    for (int s = 0; s < 2; ++s)
      for (int k = 0; k < episodes_per_seat; ++k) {
        std::array<int, 2>& seats = plan.seats[(j * 2 + s) * episodes_per_seat + k];
        seats[s] = 0;
        seats[1 - s] = index[j];
      }
  RolloutEngine engine(layout, E, horizon, pool);
  Rng rng(seed);
  RolloutOptions ro;
  const RolloutResult r = engine.Run(plan, policies, nullptr, nullptr, ro, rng);
  std::vector<PartnerEval> out(P);
  for (int j = 0; j < P; ++j) {
    PartnerEval& pe = out[j];
    pe.partner = partners[j]->name();
    std::vector<double> all;
    for (int s = 0; s < 2; ++s) {
      SeatEval& se = pe.seat[s];
      se.partner = pe.partner;
      se.agent_seat = s;
      for (int k = 0; k < episodes_per_seat; ++k) {
        const EnvOutcome& o = r.envs[(j * 2 + s) * episodes_per_seat + k];
        se.returns.push_back(o.sparse);
        se.deliveries.push_back(o.deliveries);
        se.agent_delivered.push_back(o.delivered[s]);
        se.partner_delivered.push_back(o.delivered[1 - s]);
        se.agent_potted.push_back(o.potted[s]);
        se.partner_potted.push_back(o.potted[1 - s]);
        all.push_back(o.sparse);
        const double n = 2.0 * episodes_per_seat;
        pe.agent_deliveries += o.delivered[s] / n;
        pe.partner_deliveries += o.delivered[1 - s] / n;
        pe.agent_pottings += o.potted[s] / n;
        pe.partner_pottings += o.potted[1 - s] / n;
      }
    }
    const agents::Summary sm = agents::Summarize(all);
    pe.mean = sm.mean;
    pe.stderr_ = sm.stderr_;
  }
  return out;
}

}  // namespace goat::training
