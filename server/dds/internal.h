// Helpers of the server/dds sources (not part of the library's interface): return-code checks,
// QoS, and the generated types' bounded strings.
#pragma once

#include <dds/dds.h>

#include <algorithm>
#include <cstring>
#include <string>

#include "game/check.h"

namespace goat::dds::internal {

inline void Check(dds_return_t rc, const char* what) {
  if (rc < 0) throw InputError(std::string("Cyclone DDS: ") + what + ": " + dds_strretcode(rc));
}

// Reliable, the newest `depth` samples per instance; transient-local keeps them for readers that
// match later. The caller deletes it.
inline dds_qos_t* Qos(int depth, bool transient_local, dds_duration_t max_blocking) {
  dds_qos_t* q = dds_create_qos();
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, max_blocking);
  dds_qset_history(q, DDS_HISTORY_KEEP_LAST, depth);
  if (transient_local) dds_qset_durability(q, DDS_DURABILITY_TRANSIENT_LOCAL);
  return q;
}

template <size_t N>
void Copy(char (&dst)[N], const std::string& s) {
  const size_t n = std::min(s.size(), N - 1);
  std::memcpy(dst, s.data(), n);
  dst[n] = '\0';
}

template <size_t N>
std::string Str(const char (&src)[N]) {
  return std::string(src, strnlen(src, N));
}

inline std::string Str(const char* s) { return s ? std::string(s) : std::string(); }

}  // namespace goat::dds::internal
