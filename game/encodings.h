// Observations written into caller-owned buffers: the lossless W×H×26 grid encoding (engine §8),
// the 96-number featurization (engine §9) and the potential function φ (engine §10).
#pragma once

#include <cstddef>
#include <cstdint>

#include "game/overcooked.h"

namespace goat::overcooked {

// Number of values of one player's lossless encoding: width * height * 26.
inline size_t LosslessSize(const Layout& L) {
  return static_cast<size_t>(L.width()) * L.height() * kLosslessChannels;
}
// Writes player `primary`'s encoding ([x][y][c], c fastest) into out[LosslessSize]. Two players
// only. `horizon` sets the urgency channel.
template <typename T>
void EncodeLossless(const Layout& L, const State& s, int primary, int horizon, T* out);
// Both players' encodings: out[0 .. 2*LosslessSize) (player 0 first). Cheaper than two calls.
template <typename T>
void EncodeLosslessBoth(const Layout& L, const State& s, int horizon, T* out);

enum class FeatureMode { kDefault, kCounterGoals };
// Length of one player's featurization: n·(22 + 10·2 + 4) + 2(n − 1) + 2 (96 for 2 players).
inline int FeaturizeSize(int num_players) { return num_players * 46 + 2 * (num_players - 1) + 2; }
// Writes every player's featurization: out[num_players * FeaturizeSize(num_players)].
template <typename T>
void Featurize(const Layout& L, const State& s, FeatureMode mode, T* out);

// φ(s) with γ = 0.99; IEEE double, bit-exact with overcooked_ai.
double Potential(const Layout& L, const State& s);

// The order of the partially filled pots in CPython's set (engine Appendix A): `cells` holds the
// positions in insertion order; returns the number written to `order`.
int PythonSetOrder(const Pos* cells, int n, Pos* order);

}  // namespace goat::overcooked
