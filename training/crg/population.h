// Populations of the Cooperative Reaching Game (algorithms §3.2.3): MEP and SP seeds trained in
// round robin, each member's init / mid / final actors picked by self-play return (§2.2.1), and the
// pools of frozen actors the cooperators and the VAE play with.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "training/crg/episodes.h"

namespace goat::training {

// A population member's actor snapshots and the returns they were picked by.
struct CrgSnapshots {
  std::map<std::string, nn::Tensor> init, mid, final;
  nlohmann::json picked;  // {"r_max", "init": {"steps", "return"}, "mid": …, "final": …}
};

// Trains N feed-forward members by self-play in round robin, with the MEP bonus when alpha > 0
// (p̄ over all N pre-update members, added to the PPO reward only). Every 10th iteration of a
// member logs its snapshot with the (bonus-free) return of the episodes it played; init / mid /
// final are picked from those by return (§2.2.1). Also returns each picked final's self-play
// return.
std::vector<CrgSnapshots> TrainCrgPopulation(const CrgOptions& o, int N, double alpha, uint64_t seed, const CrgLog& log,
                                             const std::string& name, std::vector<double>* final_return);
void SaveCrgSnapshots(const std::filesystem::path& file, const std::vector<CrgSnapshots>& s);
std::vector<CrgSnapshots> LoadCrgSnapshots(const std::filesystem::path& file);
// A feed-forward actor with the given weights.
std::unique_ptr<CrgNet> CrgActorFrom(const CrgOptions& o, const std::map<std::string, nn::Tensor>& state, bool recurrent);

// Frozen actors and a player for each.
struct CrgPool {
  std::vector<std::unique_ptr<CrgNet>> nets;
  std::vector<std::unique_ptr<CrgNetPlayer>> players;
  void Add(const CrgOptions& o, const std::map<std::string, nn::Tensor>& state) {
    nets.push_back(CrgActorFrom(o, state, false));
    players.push_back(std::make_unique<CrgNetPlayer>(*nets.back()));
  }
  void AddAll(const CrgOptions& o, const std::vector<CrgSnapshots>& s) {
    for (const CrgSnapshots& m : s) {
      Add(o, m.init);
      Add(o, m.mid);
      Add(o, m.final);
    }
  }
  int size() const { return static_cast<int>(players.size()); }
};

}  // namespace goat::training
