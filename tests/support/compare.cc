#include "tests/support/compare.h"

#include <cmath>
#include <vector>

#include "game/encodings.h"
#include "game/state_json.h"
#include "tests/support/data.h"

namespace goat::testing {

using namespace goat::overcooked;

nlohmann::json CompactState(const Layout& L, const State& s) {
  return nlohmann::json::parse(StateToJson(L, s, StateFormat::kCompact));
}

nlohmann::json EventsJson(const StepResult& r, int num_players) {
  std::string out;
  AppendEventsJson(out, r, num_players);
  return nlohmann::json::parse(out);
}

nlohmann::json PerAgent(const std::array<double, kMaxPlayers>& v, int n) {
  nlohmann::json j = nlohmann::json::array();
  for (int i = 0; i < n; ++i) j.push_back(v[i]);
  return j;
}

std::string CompareEncodings(const Layout& L, const State& s, int horizon,
                             const nlohmann::json& ref, const std::string& lossless_key,
                             EncodingCounts* counts) {
  const int n = L.num_players();
  if (ref.contains(lossless_key) && !ref[lossless_key].is_null()) {
    const size_t per = LosslessSize(L);
    std::vector<int32_t> both(2 * per);
    EncodeLosslessBoth(L, s, horizon, both.data());
    std::vector<int32_t> single(per);
    for (int i = 0; i < 2; ++i) {
      const auto& r = ref[lossless_key][i];
      nlohmann::json shape = {L.width(), L.height(), 26};
      if (r["shape"] != shape) return "lossless shape " + r["shape"].dump();
      const auto& data = r["data"];
      if (data.size() != per) return "lossless size";
      EncodeLossless(L, s, i, horizon, single.data());
      for (size_t k = 0; k < per; ++k) {
        if (both[i * per + k] != data[k].get<int>() || single[k] != both[i * per + k]) {
          size_t x = k / (L.height() * 26), y = (k / 26) % L.height(), c = k % 26;
          return "lossless[" + std::to_string(i) + "] x=" + std::to_string(x) +
                 " y=" + std::to_string(y) + " channel " + std::to_string(c) + ": got " +
                 std::to_string(both[i * per + k]) + ", want " + data[k].dump();
        }
      }
    }
    if (counts) ++counts->lossless;
  }
  for (int mode = 0; mode < 2; ++mode) {
    const char* key = mode == 0 ? "featurize" : "featurize_counter_goals";
    if (!ref.contains(key) || ref[key].is_null()) continue;
    const int per = FeaturizeSize(n);
    std::vector<float> f(static_cast<size_t>(n) * per);
    Featurize(L, s, mode == 0 ? FeatureMode::kDefault : FeatureMode::kCounterGoals, f.data());
    for (int i = 0; i < n; ++i) {
      if (static_cast<int>(ref[key][i].size()) != per) return std::string(key) + " length";
      for (int k = 0; k < per; ++k)
        if (f[i * per + k] != ref[key][i][k].get<double>())
          return std::string(key) + "[" + std::to_string(i) + "][" + std::to_string(k) + "]: got " +
                 std::to_string(f[i * per + k]) + ", want " + ref[key][i][k].dump();
    }
    if (counts) ++(mode == 0 ? counts->featurize : counts->counter_goals);
  }
  if (ref.contains("phi") && !ref["phi"].is_null()) {
    double got = Potential(L, s), want = ref["phi"].get<double>();
    // The reference is reproduced bit for bit; the documented tolerance is 1e-9.
    if (!(std::fabs(got - want) <= 1e-9)) {
      char buf[128];
      std::snprintf(buf, sizeof buf, "phi: got %.17g, want %.17g", got, want);
      return buf;
    }
    if (counts) ++counts->phi;
  }
  return "";
}

}  // namespace goat::testing
