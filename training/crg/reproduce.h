// Every method of the paper on the Cooperative Reaching Game (algorithms §3.2), under the project's
// protocol of §3.2.3 (the paper and the public code give none):
//   populations   MEP (N feed-forward members, α·(−log p̄) on the pre-update members, round robin)
//                 and SP seeds (the last `sp_held_out` kept out of every pool); each member's
//                 init / mid / final actors picked by self-play return as §2.2.1 does (closest to 0,
//                 ½·r_max, r_max among snapshots logged every 10 iterations);
//   SP            a recurrent learner (the cooperators' network) in self-play, both seats' samples,
//                 the cooperators' step budget in env steps;
//   FCP, MEP      a recurrent cooperator trained against the SP (FCP) or MEP pool, one member per
//                 environment and episode, drawn uniformly;
//   VAE           encoder / decoder (MLP 64-64, side MLP, fuse, GRU 64), whole episodes as masked
//                 chunks, z_dim 8, β 0.01 → 1; per κ the best validation log-likelihood under the KL
//                 threshold (all κ recorded, vae_kappa used; none under it: the lowest-KL epoch);
//   GAMMA         the cooperator against decoded partners, z ~ N(0, I) per environment and episode;
//   GOAT          z' from training::Adversary maximising regret (the partner's self-play return −
//                 its cross-play return with the cooperator, standardised), one Adam step per
//                 iteration, then the cooperator's PPO step on the cross-play batch;
//   MiniMax       the same adversary minimising the cross-play return.
// Evaluation: the learner as player 0 with each heuristic H1..H11 (BRDiv numbering) as player 1,
// stochastic actions; the 11-average per seed, mean ± s.e. over seeds.
//
// PPO (§3.2.3): one episode (≤ 50 steps) per environment per iteration, padded steps masked out of
// every loss; GAE (γ, λ) with the episode end as terminal; advantages standardised over the valid
// samples; the clipped policy loss with entropy bonus and the clipped value loss of training/ppo.h
#pragma once

#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>

#include "training/crg/options.h"

namespace goat::training {

// ---- goat reproduce crg --------------------------------------------------------------------------

// Runs every method (resumable: each population, the VAE and each cooperator run is kept under
// out/ once finished and not redone; out/crg.json records the settings, and a directory made with
// other settings is refused) and returns results.json's content:
// {"methods": {"<m>": {"average_score", "se", "seeds": [...], "per_heuristic": [11], ...}}, ...}.
nlohmann::json ReproduceCrg(const std::filesystem::path& out, const CrgOptions& o,
                            const std::function<void(const std::string&)>& log);

}  // namespace goat::training
