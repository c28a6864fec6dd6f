// Random-play conformance over every bundled layout, both dynamics where the layout allows them:
// no crash, invariants hold after every step, and the same seed gives the same trajectory.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>

#include "game/check.h"
#include "game/encodings.h"
#include "game/env.h"
#include "game/rng.h"
#include "game/state_json.h"

namespace goat::overcooked {
namespace {

struct Case {
  std::string layout;
  bool old_dynamics;
};
void PrintTo(const Case& c, std::ostream* os) {
  *os << c.layout << (c.old_dynamics ? " (old dynamics)" : "");
}

std::vector<Case> Cases() {
  std::vector<Case> out;
  for (const auto& n : BundledLayoutNames()) {
    out.push_back({n, false});
    try {
      Layout::Load(n, LayoutOptions{true});
      out.push_back({n, true});
    } catch (const InputError&) {
      // Orders without exactly 3 ingredients: old dynamics refuse the layout (engine §2.3).
    }
  }
  return out;
}

void CheckInvariants(const Layout& L, const State& before, const State& s, const StepResult& r) {
  ValidateState(L, s);
  ASSERT_EQ(s.timestep, before.timestep + 1);
  ASSERT_LE(s.num_objects, static_cast<int>(L.counters().size() + L.pots().size()));
  int soups_before = 0, soups_after = 0;
  auto count = [](const State& st) {
    int n = 0;
    for (int i = 0; i < st.num_objects; ++i) n += st.objects[i].kind == ObjKind::kSoup;
    for (int i = 0; i < st.num_players; ++i) n += st.players[i].held.kind == ObjKind::kSoup;
    return n;
  };
  soups_before = count(before);
  soups_after = count(s);
  int deliveries = 0, new_soups = 0;
  for (int i = 0; i < s.num_players; ++i) {
    bool delivered = r.events[i] & (1u << kSoupDelivery);
    deliveries += delivered;
    ASSERT_TRUE(r.sparse[i] == 0 || delivered) << "sparse reward without a delivery";
    ASSERT_GE(r.sparse[i], 0);
    ASSERT_GE(r.shaped[i], 0);
    // Players never leave the floor, move at most one cell, and held objects travel along.
    const Player &p = s.players[i], &q = before.players[i];
    ASSERT_LE(std::abs(p.x - q.x) + std::abs(p.y - q.y), 1);
    if (p.held.kind != ObjKind::kNone) {
      ASSERT_TRUE(p.held.pos() == p.pos());
    }
  }
  for (int i = 0; i < s.num_objects; ++i)
    if (s.objects[i].kind == ObjKind::kSoup && before.FindObject(s.objects[i].pos()) < 0)
      new_soups += L.terrain(s.objects[i].pos()) == Terrain::kPot;
  // Soups appear only in pots (when potting starts one) and vanish only by delivery.
  ASSERT_EQ(soups_after, soups_before - deliveries + new_soups);
  for (int i = 0; i < s.num_objects; ++i) {
    const Object& o = s.objects[i];
    if (o.kind == ObjKind::kSoup) {
      ASSERT_GE(o.num_ingredients, 1);
      ASSERT_LE(o.cooking_tick, L.cook_time(o.recipe()));
      if (L.old_dynamics() && o.num_ingredients < 3) {
        ASSERT_EQ(o.cooking_tick, -1);
      }
    }
  }
}

uint64_t Play(const Layout& L, uint64_t seed, int steps, bool check) {
  Rng rng(seed);
  State s = L.start_state();
  const int n = L.num_players();
  std::vector<float> lossless(2 * LosslessSize(L)), feat(static_cast<size_t>(n) * FeaturizeSize(n));
  std::hash<std::string> h;
  uint64_t digest = 0;
  for (int t = 0; t < steps; ++t) {
    uint8_t a[kMaxPlayers];
    for (int i = 0; i < n; ++i)
      a[i] = static_cast<uint8_t>(rng.Below(3) == 0 ? uint32_t{kInteract} : rng.Below(6));
    StepResult r;
    State next = Step(L, s, a, r);
    std::string json = StateToJson(L, next);
    digest = digest * 1000003 ^ h(json);
    if (check) {
      CheckInvariants(L, s, next, r);
      State back = StateFromJson(L, json, "roundtrip");
      for (int i = 0; i < back.num_objects; ++i) back.objects[i].has_explicit_cook_time = 0;
      for (int i = 0; i < back.num_players; ++i) back.players[i].held.has_explicit_cook_time = 0;
      EXPECT_TRUE(back == next) << L.name() << " t " << t;
      if (n == 2) EncodeLosslessBoth(L, next, 400, lossless.data());
      Featurize(L, next, FeatureMode::kDefault, feat.data());
      Featurize(L, next, FeatureMode::kCounterGoals, feat.data());
      double phi = Potential(L, next);
      if (L.name() != "tutorial_3") {
        EXPECT_TRUE(std::isfinite(phi)) << L.name();
      }
    }
    s = next.timestep >= 400 ? L.start_state() : next;
  }
  return digest;
}

class Conformance : public ::testing::TestWithParam<Case> {};

TEST_P(Conformance, RandomPlayKeepsInvariantsAndIsDeterministic) {
  const Case& c = GetParam();
  Layout L = Layout::Load(c.layout, LayoutOptions{c.old_dynamics});
  uint64_t a = Play(L, 42, 1200, true);
  if (HasFatalFailure()) return;
  EXPECT_EQ(a, Play(L, 42, 1200, false)) << "same seed, same trajectory";
  EXPECT_NE(a, Play(L, 43, 1200, false)) << "another seed, another trajectory";
}

INSTANTIATE_TEST_SUITE_P(EveryLayout, Conformance, ::testing::ValuesIn(Cases()),
                         [](const ::testing::TestParamInfo<Case>& i) {
                           return i.param.layout + (i.param.old_dynamics ? "_old" : "_new");
                         });

}  // namespace
}  // namespace goat::overcooked
