#include "training/remote/planes.h"

#include <algorithm>
#include <cstring>
#include <unordered_map>

namespace goat::training::remote {

int PackPlanes(const nn::Tensor& t, std::vector<uint8_t>& bytes) {
  const float* v = t.data();
  const size_t n = static_cast<size_t>(t.size());
  std::vector<uint32_t> table;                  // bit patterns of the distinct non-zero values
  std::unordered_map<uint32_t, uint8_t> index;  // bits → 1 + position in the table
  bool small = true;
  for (size_t i = 0; i < n && small; ++i) {
    if (v[i] == 0) continue;
    uint32_t bits;
    std::memcpy(&bits, v + i, 4);
    if (index.count(bits)) continue;
    if (table.size() == 255) {
      small = false;
    } else {
      table.push_back(bits);
      index[bits] = static_cast<uint8_t>(table.size());
    }
  }
  bytes.clear();
  if (!small) {
    bytes.resize(n * sizeof(float));
    std::memcpy(bytes.data(), v, bytes.size());
    return kFloat32;
  }
  bytes.reserve(n / 8 + 16 + 4 * table.size());
  bytes.push_back(static_cast<uint8_t>(table.size()));
  for (uint32_t bits : table)
    for (int k = 0; k < 4; ++k) bytes.push_back(static_cast<uint8_t>(bits >> (8 * k)));
  uint64_t zeros = 0;
  uint32_t last_bits = 0;
  uint8_t last_index = 0;
  for (size_t i = 0; i < n; ++i) {
    if (v[i] == 0) {
      ++zeros;
      continue;
    }
    uint32_t bits;
    std::memcpy(&bits, v + i, 4);
    if (last_index == 0 || bits != last_bits) {
      last_bits = bits;
      last_index = index[bits];
    }
    for (; zeros >= 0x80; zeros >>= 7) bytes.push_back(static_cast<uint8_t>(zeros | 0x80));
    bytes.push_back(static_cast<uint8_t>(zeros));
    bytes.push_back(last_index);
    zeros = 0;
  }
  return kZeroRuns;
}

bool UnpackPlanes(int encoding, const uint8_t* data, size_t length, size_t count, nn::Tensor& out) {
  if (static_cast<size_t>(out.size()) != count) return false;
  if (encoding == kZeroRuns) {
    out.SetZero();
    if (length < 1) return false;
    const size_t entries = data[0];
    if (length < 1 + 4 * entries) return false;
    float table[256] = {0};
    for (size_t k = 0; k < entries; ++k) {
      uint32_t bits = 0;
      for (int b = 0; b < 4; ++b) bits |= static_cast<uint32_t>(data[1 + 4 * k + b]) << (8 * b);
      std::memcpy(&table[k + 1], &bits, 4);
    }
    size_t at = 0;
    for (uint32_t i = static_cast<uint32_t>(1 + 4 * entries); i < length;) {
      uint64_t zeros = 0;
      int shift = 0;
      for (;;) {
        if (i >= length || shift > 56) return false;
        const uint8_t b = data[i++];
        zeros |= static_cast<uint64_t>(b & 0x7f) << shift;
        shift += 7;
        if (!(b & 0x80)) break;
      }
      if (i >= length || zeros >= count - at) return false;
      const uint8_t index = data[i++];
      if (index < 1 || index > entries) return false;
      at += zeros;
      out.data()[at++] = table[index];
    }
    return true;
  }
  if (encoding != kFloat32 || length != count * sizeof(float)) return false;
  if (count) std::memcpy(out.data(), data, count * sizeof(float));
  return true;
}

bool ObsInCritic(const nn::Tensor& obs, const nn::Tensor& critic, size_t cells, int channels, int critic_channels) {
  if (channels > critic_channels || static_cast<size_t>(obs.size()) != cells * channels ||
      static_cast<size_t>(critic.size()) != cells * critic_channels)
    return false;
  for (size_t c = 0; c < cells; ++c)
    if (!std::equal(obs.data() + c * channels, obs.data() + (c + 1) * channels, critic.data() + c * critic_channels))
      return false;
  return true;
}

}  // namespace goat::training::remote
