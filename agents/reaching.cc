#include "agents/reaching.h"

#include "game/check.h"

namespace goat::agents {

namespace {

class HeuristicAgent : public ReachingAgent {
 public:
  explicit HeuristicAgent(int id) : h_(id) {}
  std::string name() const override { return h_.name(); }
  void Reset() override { h_.Reset(); }
  int Act(const crg::State& s, int seat, Rng& rng) override { return h_.Act(s, seat, rng); }

 private:
  crg::Heuristic h_;
};

}  // namespace

std::unique_ptr<ReachingAgent> MakeReachingAgent(const std::string& spec) {
  if (spec.size() >= 2 && spec.size() <= 3 && spec[0] == 'H') {
    int id = 0;
    for (size_t i = 1; i < spec.size(); ++i) {
      if (spec[i] < '0' || spec[i] > '9') id = -1000;
      id = id * 10 + (spec[i] - '0');
    }
    if (id >= 1 && id <= 11) return std::make_unique<HeuristicAgent>(id);
  }
  throw InputError("unknown reaching-game agent '" + spec +
                   "'; known: H1 .. H11 (BRDiv heuristics)");
}

}  // namespace goat::agents
