#include "training/buffer.h"

#include <type_traits>

#include "game/check.h"
#include "game/encodings.h"

namespace goat::training {

void TrajectoryBuffer::Allocate(int steps, int columns, int width, int height, int critic_channels,
                                int chunk, bool recurrent) {
  GOAT_CHECK(steps > 0 && columns > 0 && chunk > 0 && steps % chunk == 0,
             "TrajectoryBuffer: the episode length must be a multiple of the chunk length");
  T = steps;
  N = columns;
  chunk_length = chunk;
  obs.Resize({T * N, width, height, static_cast<int>(overcooked::kLosslessChannels)});
  critic_obs.Resize({T * N, width, height, critic_channels});
  ForEachSampleArray([&](const char*, auto member, Rows rows, double fill) {
    auto& v = this->*member;
    using E = typename std::decay_t<decltype(v)>::value_type;
    v.assign(static_cast<size_t>(RowsOf(rows)) * N, static_cast<E>(fill));
  });
  ForEachHidden([&](const char*, auto member) { (this->*member).assign(recurrent ? chunks() : 0, nn::Tensor()); });
  advantages.clear();
  returns.clear();
}

TrajectoryBuffer TrajectoryBuffer::SelectColumns(const std::vector<int>& cols) const {
  GOAT_CHECK(!cols.empty(), "TrajectoryBuffer::SelectColumns: no columns");
  for (int c : cols) GOAT_CHECK(c >= 0 && c < N, "TrajectoryBuffer::SelectColumns: no such column");
  TrajectoryBuffer b;
  b.T = T;
  b.N = static_cast<int>(cols.size());
  b.chunk_length = chunk_length;
  const int bn = b.N;
  ForEachColumnArray([&](const char*, auto member) {
    for (int c : cols) (b.*member).push_back((this->*member)[c]);
  });
  ForEachSampleArray([&](const char*, auto member, Rows rows, double) {
    const auto& from = this->*member;
    auto& to = b.*member;
    const int R = RowsOf(rows);
    to.resize(static_cast<size_t>(R) * bn);
    for (int t = 0; t < R; ++t)
      for (int k = 0; k < bn; ++k) to[static_cast<size_t>(t) * bn + k] = from[static_cast<size_t>(t) * N + cols[k]];
  });
  ForEachPlanes([&](const char*, auto member) {
    const nn::Tensor& from = this->*member;
    nn::Tensor& to = b.*member;
    const auto& s = from.shape();
    to.Resize({T * bn, s[1], s[2], s[3]});
    const size_t cell = static_cast<size_t>(s[1]) * s[2] * s[3];
    for (int t = 0; t < T; ++t)
      for (int k = 0; k < bn; ++k) {
        const size_t f = static_cast<size_t>(t) * N + cols[k], d = static_cast<size_t>(t) * bn + k;
        std::copy(from.data() + f * cell, from.data() + (f + 1) * cell, to.data() + d * cell);
      }
  });
  ForEachHidden([&](const char*, auto member) {
    for (const nn::Tensor& h : this->*member) {
      nn::Tensor sel;
      const int hidden = h.shape()[1];
      sel.Resize({bn, hidden});
      for (int k = 0; k < bn; ++k)
        std::copy(h.data() + static_cast<size_t>(cols[k]) * hidden, h.data() + static_cast<size_t>(cols[k] + 1) * hidden,
                  sel.data() + static_cast<size_t>(k) * hidden);
      (b.*member).push_back(std::move(sel));
    }
  });
  return b;
}

}  // namespace goat::training
