// What every user of the DDS entities shares: return-code checks, QoS, the generated types'
// bounded strings and sequences, and the take loop every reader runs.
#pragma once

#include <dds/dds.h>

#include <algorithm>
#include <cstring>
#include <string>
#include <type_traits>
#include <vector>

#include "game/check.h"

namespace goat::dds {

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

// A sequence field pointing at a vector's storage (not owned: written before the vector goes).
template <class Seq, class T>
void View(Seq& s, const std::vector<T>& v) {
  using E = std::remove_pointer_t<decltype(s._buffer)>;
  static_assert(sizeof(E) == sizeof(T));
  s._maximum = s._length = static_cast<uint32_t>(v.size());
  s._buffer = reinterpret_cast<E*>(const_cast<T*>(v.data()));
  s._release = false;
}

// A sequence's elements as a vector.
template <class T, class Seq>
std::vector<T> Vec(const Seq& s) {
  std::vector<T> v(s._length);
  for (uint32_t i = 0; i < s._length; ++i) v[i] = static_cast<T>(s._buffer[i]);
  return v;
}

// The take loop of every reader: takes what waits in `reader`, kMax samples at a time, and hands
// each batch's valid samples to on_batch; the loan is returned after it (also when it throws).
// Returns the number of samples taken.
template <class T, int kMax = 16, class F>
int TakeAll(dds_entity_t reader, F&& on_batch) {
  void* samples[kMax];
  dds_sample_info_t infos[kMax];
  int total = 0;
  for (;;) {
    std::fill(samples, samples + kMax, nullptr);
    const int n = dds_take(reader, samples, infos, kMax, kMax);
    if (n <= 0) break;
    struct Loan {
      dds_entity_t reader;
      void** samples;
      int n;
      ~Loan() { dds_return_loan(reader, samples, n); }
    } loan{reader, samples, n};
    std::vector<const T*> valid;
    valid.reserve(n);
    for (int i = 0; i < n; ++i)
      if (infos[i].valid_data) valid.push_back(static_cast<const T*>(samples[i]));
    on_batch(valid);
    total += n;
  }
  return total;
}

}  // namespace goat::dds
