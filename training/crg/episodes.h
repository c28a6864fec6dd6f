// Episodes of the Cooperative Reaching Game (players, the episode recorder, heuristic evaluation)
// and the PPO learner that trains on them (algorithms §3.2.3).
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "agents/nn/optim.h"
#include "training/crg/net.h"
#include "training/crg/options.h"

namespace goat::training {

// ---- PPO learners ------------------------------------------------------------------------------

// One seat's trajectories of a set of episodes, time-major [T][B] (B sequences).
struct CrgBatch {
  int T = 0, B = 0;
  std::vector<float> obs;      // [T][B][4]
  std::vector<int> actions;    // [T][B]
  std::vector<float> rewards;  // [T][B] (PPO rewards: bonuses included)
  std::vector<float> valid;    // [T][B] 1 for a played step
  int64_t Valid() const;
};

struct CrgPpoStats {
  double policy_loss = 0, value_loss = 0, entropy = 0, clip_fraction = 0;
};

// An actor-critic (feed-forward or recurrent) with its two Adam optimisers.
class CrgLearner {
 public:
  CrgLearner(const CrgOptions& o, bool recurrent, uint64_t seed);
  CrgNet& actor() { return actor_; }
  CrgNet& critic() { return critic_; }
  CrgPpoStats Update(const CrgBatch& b);
  std::map<std::string, nn::Tensor> ActorState() { return actor_.State(); }

 private:
  const CrgOptions& o_;
  CrgNet actor_, critic_;
  std::unique_ptr<nn::Adam> actor_opt_, critic_opt_;
  nn::NamedParameters actor_params_, critic_params_;
};

// The MEP bonus: rewards of the played steps += α·(−log p̄(a | o)), p̄ the mean probability of the
// action under `members` (the population before the update).
void AddMepBonus(const std::vector<CrgNet*>& members, double alpha, CrgBatch& b);

// ---- Players -----------------------------------------------------------------------------------

// A stochastic controller of one seat in many environments at once. Begin(n) starts n episodes
// (recurrent state zeroed); Act chooses the actions of the (env, seat) pairs listed.
class CrgPlayer {
 public:
  virtual ~CrgPlayer() = default;
  virtual void Begin(int n) { (void)n; }
  virtual void Act(const std::vector<crg::State>& s, const std::vector<int>& envs, const std::vector<int>& seats,
                   std::vector<int>& out, Rng& rng) = 0;
};

// A network actor, feed-forward or recurrent (its own hidden state per environment and seat). Its
// weights are read at each call, so a learner's actor plays as it trains. With z_dim > 0 it is a
// decoded partner: the side input is the latent of its environment (SetLatents before Begin).
class CrgNetPlayer : public CrgPlayer {
 public:
  explicit CrgNetPlayer(CrgNet& actor, int z_dim = 0) : net_(actor), z_dim_(z_dim) {}
  void SetLatents(std::vector<std::vector<float>> z) { z_ = std::move(z); }
  void Begin(int n) override;
  void Act(const std::vector<crg::State>& s, const std::vector<int>& envs, const std::vector<int>& seats,
           std::vector<int>& out, Rng& rng) override;

 private:
  CrgNet& net_;
  int z_dim_;
  std::vector<std::vector<float>> z_;
  nn::Tensor h_, x_, side_, hb_, out_, logp_;  // h_ [n·2, hidden]
};
// Heuristic Hk in every environment.
std::unique_ptr<CrgPlayer> MakeHeuristicPlayer(int id);

struct CrgEpisode {
  std::array<int, 4> start{};    // x0, y0, x1, y1
  std::vector<uint8_t> actions;  // [t][2]
};

// Plays one episode in each of `n` environments; who(e, seat) names the player of each seat.
// Records the seats where record(e, seat) into batch (sequence order: env-major, seat 0 first),
// the joint episodes into episodes (either may be null), and returns each environment's return.
std::vector<double> PlayCrgEpisodes(int n, const std::function<CrgPlayer*(int, int)>& who,
                                    const std::function<bool(int, int)>& record, CrgBatch* batch,
                                    std::vector<CrgEpisode>* episodes, Rng& rng);

// Mean return of `learner` as player 0 with heuristic Hk as player 1 over `episodes` episodes.
double EvaluateCrgWithHeuristic(CrgPlayer& learner, int heuristic, int episodes, int envs, Rng& rng);

}  // namespace goat::training
