// Observation planes on the wire (issue 18): the lossless encoding's counts and flags and the
// critic's policy-id planes take few distinct values and are mostly zero, so a result packs them:
//   kZeroRuns  an octet n (1..255), n distinct non-zero float32 values, then for each non-zero
//              value a varint count of the zeros before it and its index (1..n) in the table;
//              zeros fill up to the length the header implies
//   kFloat32   float32 little-endian (more than 255 distinct non-zero values)
//   kFromCritic (obs only) not sent: each cell's first `channels` critic planes are the actor's
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "agents/nn/tensor.h"

namespace goat::training::remote {

enum PlaneEncoding { kFloat32 = 0, kZeroRuns = 2, kFromCritic = 3 };

// Packs t into bytes; returns the encoding used (kZeroRuns or kFloat32).
int PackPlanes(const nn::Tensor& t, std::vector<uint8_t>& bytes);
// Unpacks `length` bytes of `encoding` into out, already sized to `count` values; false when the
// bytes do not fit.
bool UnpackPlanes(int encoding, const uint8_t* data, size_t length, size_t count, nn::Tensor& out);
// Whether every one of `cells` cells' first `channels` critic planes are the actor's planes.
bool ObsInCritic(const nn::Tensor& obs, const nn::Tensor& critic, size_t cells, int channels, int critic_channels);

}  // namespace goat::training::remote
