#include "game/encodings.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "game/check.h"
#include "game/motion.h"

namespace goat::overcooked {

// ---------------------------------------------------------------------------------------------
// Lossless encoding (engine §8)

namespace {

template <typename T>
void SetStaticAndObjects(const Layout& L, const State& s, int horizon, T* a) {
  const int H = L.height();
  const size_t n = LosslessSize(L);
  std::fill(a, a + n, T(0));
  auto at = [&](int x, int y, int c) -> T& { return a[(static_cast<size_t>(x) * H + y) * 26 + c]; };
  for (Pos p : L.pots()) at(p.x, p.y, 10) = 1;
  for (Pos p : L.counters()) at(p.x, p.y, 11) = 1;
  for (Pos p : L.onion_dispensers()) at(p.x, p.y, 12) = 1;
  for (Pos p : L.tomato_dispensers()) at(p.x, p.y, 13) = 1;
  for (Pos p : L.dish_dispensers()) at(p.x, p.y, 14) = 1;
  for (Pos p : L.serving()) at(p.x, p.y, 15) = 1;
  auto object = [&](const Object& o) {
    switch (o.kind) {
      case ObjKind::kSoup:
        if (L.terrain(o.pos()) == Terrain::kPot) {
          if (L.SoupIdle(o)) {
            at(o.x, o.y, 16) = static_cast<T>(o.onions());
            at(o.x, o.y, 17) = static_cast<T>(o.tomatoes());
          } else {
            at(o.x, o.y, 18) = static_cast<T>(o.onions());
            at(o.x, o.y, 19) = static_cast<T>(o.tomatoes());
            at(o.x, o.y, 20) = static_cast<T>(L.SoupCookTime(o) - o.cooking_tick);
            if (L.SoupReady(o)) at(o.x, o.y, 21) = 1;
          }
        } else {
          at(o.x, o.y, 18) = static_cast<T>(o.onions());
          at(o.x, o.y, 19) = static_cast<T>(o.tomatoes());
          at(o.x, o.y, 21) = 1;
        }
        break;
      case ObjKind::kDish:
        at(o.x, o.y, 22) = 1;
        break;
      case ObjKind::kOnion:
        at(o.x, o.y, 23) = 1;
        break;
      case ObjKind::kTomato:
        at(o.x, o.y, 24) = 1;
        break;
      case ObjKind::kNone:
        break;
    }
  };
  for (int i = 0; i < s.num_objects; ++i) object(s.objects[i]);
  for (int i = 0; i < s.num_players; ++i)
    if (s.players[i].held.kind != ObjKind::kNone) object(s.players[i].held);
  if (horizon - s.timestep < 40)
    for (size_t c = 25; c < n; c += 26) a[c] = 1;
}

template <typename T>
void SetPlayers(const Layout& L, const State& s, int primary, T* a, T value) {
  const int H = L.height();
  const Player& me = s.players[primary];
  const Player& other = s.players[1 - primary];
  T* pm = a + (static_cast<size_t>(me.x) * H + me.y) * 26;
  T* po = a + (static_cast<size_t>(other.x) * H + other.y) * 26;
  pm[0] = value;
  po[1] = value;
  pm[2 + me.dir] = value;
  po[6 + other.dir] = value;
}

}  // namespace

template <typename T>
void EncodeLossless(const Layout& L, const State& s, int primary, int horizon, T* out) {
  GOAT_CHECK(s.num_players == 2, "the lossless encoding is defined for 2 players");
  SetStaticAndObjects(L, s, horizon, out);
  SetPlayers(L, s, primary, out, T(1));
}

template <typename T>
void EncodeLosslessBoth(const Layout& L, const State& s, int horizon, T* out) {
  GOAT_CHECK(s.num_players == 2, "the lossless encoding is defined for 2 players");
  const size_t n = LosslessSize(L);
  SetStaticAndObjects(L, s, horizon, out);
  std::memcpy(out + n, out, n * sizeof(T));
  SetPlayers(L, s, 0, out, T(1));
  SetPlayers(L, s, 1, out + n, T(1));
}

template void EncodeLossless<float>(const Layout&, const State&, int, int, float*);
template void EncodeLossless<int32_t>(const Layout&, const State&, int, int, int32_t*);
template void EncodeLossless<uint8_t>(const Layout&, const State&, int, int, uint8_t*);
template void EncodeLosslessBoth<float>(const Layout&, const State&, int, float*);
template void EncodeLosslessBoth<int32_t>(const Layout&, const State&, int, int32_t*);
template void EncodeLosslessBoth<uint8_t>(const Layout&, const State&, int, uint8_t*);

// ---------------------------------------------------------------------------------------------
// Featurization (engine §9)

namespace {

struct Target {
  int cell = -1;
  uint16_t cost = kUnreachable;
  void Offer(int c, uint16_t k) {
    if (k < cost) {
      cost = k;
      cell = c;
    }
  }
};

template <typename T>
class Featurizer {
 public:
  Featurizer(const Layout& L, const State& s, FeatureMode mode)
      : L_(L), s_(s), mp_(L.planner()), counters_(mode == FeatureMode::kCounterGoals) {
    for (int i = 0; i < s.num_objects; ++i) {
      const Object& o = s.objects[i];
      if (o.kind != ObjKind::kSoup) continue;
      int k = L.pot_index(L.Cell(o.pos()));
      if (k >= 0) pot_soup_[k] = &o;
    }
  }

  // The 46-number block of player i (engine §9.1).
  void Block(int i, T* b) {
    const Player& p = s_.players[i];
    const int pose = mp_.Pose(p.pos(), p.dir);
    GOAT_CHECK(pose >= 0, "player off the floor");
    std::fill(b, b + 46, T(0));
    b[p.dir] = 1;
    ObjKind h = p.held.kind;
    if (h == ObjKind::kOnion) b[4] = 1;
    if (h == ObjKind::kSoup) b[5] = 1;
    if (h == ObjKind::kDish) b[6] = 1;
    if (h == ObjKind::kTomato) b[7] = 1;
    auto delta = [&](int cell, T* d) {
      if (cell < 0) return;
      d[0] = static_cast<T>(cell % L_.width() - p.x);
      d[1] = static_cast<T>(cell / L_.width() - p.y);
    };
    auto item = [&](ObjKind kind, const MotionPlanner::Nearest& dispenser, T* d) {
      if (h == kind) return;  // (0, 0)
      Target t{dispenser.cell, dispenser.cost};
      if (counters_) OfferCounterObjects(kind, pose, t);
      delta(t.cell, d);
    };
    item(ObjKind::kOnion, mp_.nearest_onion_dispenser(pose), b + 8);
    item(ObjKind::kTomato, mp_.nearest_tomato_dispenser(pose), b + 10);
    item(ObjKind::kDish, mp_.nearest_dish_dispenser(pose), b + 12);
    if (h == ObjKind::kSoup) {
      b[16] = static_cast<T>(p.held.onions());
      b[17] = static_cast<T>(p.held.tomatoes());
    } else if (counters_) {
      Target t;
      const Object* soup = OfferCounterObjects(ObjKind::kSoup, pose, t);
      delta(t.cell, b + 14);
      if (soup) {
        b[16] = static_cast<T>(soup->onions());
        b[17] = static_cast<T>(soup->tomatoes());
      }
    }
    delta(mp_.nearest_serving(pose).cell, b + 18);
    if (counters_) {
      Target t;
      for (Pos c : L_.counters())
        if (s_.FindObject(c) < 0) t.Offer(L_.Cell(c), mp_.TileCost(pose, L_.Cell(c)));
      delta(t.cell, b + 20);
    }
    for (int k = 0; k < 2; ++k) {
      int idx = mp_.pot_rank(pose, k);
      if (idx < 0) continue;
      T* q = b + 22 + 10 * k;
      const Object* soup = pot_soup_[idx];
      q[0] = 1;
      if (!soup) {
        q[1] = 1;
      } else {
        bool idle = L_.SoupIdle(*soup), ready = L_.SoupReady(*soup),
             cooking = L_.SoupCooking(*soup);
        q[2] = (cooking || ready || (idle && soup->num_ingredients == 3)) ? 1 : 0;
        q[3] = cooking ? 1 : 0;
        q[4] = ready ? 1 : 0;
        q[5] = static_cast<T>(soup->onions());
        q[6] = static_cast<T>(soup->tomatoes());
        q[7] = idle ? 0 : static_cast<T>(std::max(0, L_.SoupCookTime(*soup) - soup->cooking_tick));
      }
      Pos pp = L_.pots()[idx];
      q[8] = static_cast<T>(pp.x - p.x);
      q[9] = static_cast<T>(pp.y - p.y);
    }
    for (int d = 0; d < 4; ++d) b[42 + d] = L_.IsFloor(p.x + kDx[d], p.y + kDy[d]) ? 0 : 1;
  }

 private:
  // Offers counter objects of `kind` (insertion order) to `t`; returns the chosen object if one
  // of them won.
  const Object* OfferCounterObjects(ObjKind kind, int pose, Target& t) {
    const Object* won = nullptr;
    for (int i = 0; i < s_.num_objects; ++i) {
      const Object& o = s_.objects[i];
      if (o.kind != kind || L_.terrain(o.pos()) != Terrain::kCounter) continue;
      int cell = L_.Cell(o.pos());
      uint16_t c = mp_.TileCost(pose, cell);
      if (c < t.cost) {
        t.cost = c;
        t.cell = cell;
        won = &o;
      }
    }
    return won;
  }

  const Layout& L_;
  const State& s_;
  const MotionPlanner& mp_;
  bool counters_;
  const Object* pot_soup_[kMaxPots] = {};
};

}  // namespace

template <typename T>
void Featurize(const Layout& L, const State& s, FeatureMode mode, T* out) {
  const int n = s.num_players;
  const int len = FeaturizeSize(n);
  T blocks[kMaxPlayers][46];
  Featurizer<T> f(L, s, mode);
  for (int i = 0; i < n; ++i) f.Block(i, blocks[i]);
  for (int i = 0; i < n; ++i) {
    T* o = out + static_cast<size_t>(i) * len;
    std::memcpy(o, blocks[i], sizeof blocks[i]);
    o += 46;
    for (int j = 0; j < n; ++j)
      if (j != i) {
        std::memcpy(o, blocks[j], sizeof blocks[j]);
        o += 46;
      }
    const Player& me = s.players[i];
    for (int j = 0; j < n; ++j)
      if (j != i) {
        *o++ = static_cast<T>(s.players[j].x - me.x);
        *o++ = static_cast<T>(s.players[j].y - me.y);
      }
    *o++ = static_cast<T>(me.x);
    *o++ = static_cast<T>(me.y);
  }
}

template void Featurize<float>(const Layout&, const State&, FeatureMode, float*);
template void Featurize<double>(const Layout&, const State&, FeatureMode, double*);
template void Featurize<int32_t>(const Layout&, const State&, FeatureMode, int32_t*);

// ---------------------------------------------------------------------------------------------
// Potential φ (engine §10)

int PythonSetOrder(const Pos* cells, int n, Pos* order) {
  GOAT_CHECK(n <= 4, "the set-order emulation holds for up to 4 elements");
  constexpr uint64_t kP1 = 11400714785074694791ull, kP2 = 14029467366897019727ull,
                     kP5 = 2870177450012600261ull;
  int slot_of[8];
  bool used[8] = {};
  int stored = 0;
  for (int e = 0; e < n; ++e) {
    bool dup = false;
    for (int k = 0; k < e; ++k) dup |= cells[k] == cells[e];
    if (dup) continue;
    uint64_t acc = kP5;
    for (uint64_t v : {static_cast<uint64_t>(cells[e].x), static_cast<uint64_t>(cells[e].y)}) {
      acc += v * kP2;
      acc = (acc << 31) | (acc >> 33);
      acc *= kP1;
    }
    acc += 2ull ^ kP5 ^ 3527539ull;
    if (acc == ~0ull) acc = 1546275796ull;
    uint64_t i = acc & 7u, perturb = acc;
    while (used[i]) {
      perturb >>= 5;
      i = (5 * i + 1 + perturb) & 7u;
    }
    used[i] = true;
    slot_of[i] = e;
    ++stored;
  }
  int w = 0;
  for (int i = 0; i < 8; ++i)
    if (used[i]) order[w++] = cells[slot_of[i]];
  GOAT_CHECK(w == stored, "set emulation lost an element");
  return w;
}

double Potential(const Layout& L, const State& s) {
  const double g = 0.99;
  auto P = [g](double k) { return std::pow(g, k); };
  int MD = 10, MP = 10, SO = 10, ST = 10;
  if (L.name() == "mdp_test_tomato") {
    MD = 4;
    MP = 4;
    SO = 5;
    ST = 6;
  }
  const double TV = L.phi_tomato_value(), OV = L.phi_onion_value();
  const MotionPlanner& mp = L.planner();
  constexpr int kInf = kUnreachable;

  // dscore_b(r) over all recipes for a base b.
  auto dscores = [&](int base) {
    std::array<double, kNumRecipes> sc{};
    int bo = base == kNoRecipe ? 0 : kRecipeOnions[base];
    int bt = base == kNoRecipe ? 0 : kRecipeTomatoes[base];
    for (int r = 0; r < kNumRecipes; ++r) {
      int mo = kRecipeOnions[r] - bo, mt = kRecipeTomatoes[r] - bt;
      if (mo < 0 || mt < 0) continue;  // never visited from this base
      sc[r] = ((P(L.cook_time(r)) * P(SO * mo)) * P(ST * mt)) * L.order_value(r);
    }
    return sc;
  };

  // 1. Steady-state value of an empty kitchen.
  BestCompletion top = BestCompletionSearch(kNoRecipe, dscores(kNoRecipe));
  double phi = 0;
  if (top.recipe != kNoRecipe && L.order_value(top.recipe) != 0) {
    double v = L.order_value(top.recipe);
    double q = top.score / v;
    phi = (q / (1 - q)) * v;
  }

  // 2. Pot table of s.
  const int num_pots = static_cast<int>(L.pots().size());
  const Object* soup_in[kMaxPots] = {};
  for (int i = 0; i < s.num_objects; ++i) {
    const Object& o = s.objects[i];
    if (o.kind != ObjKind::kSoup) continue;
    int k = L.pot_index(L.Cell(o.pos()));
    if (k >= 0) soup_in[k] = &o;
  }
  auto items = [&](int k) {
    return soup_in[k] && L.SoupIdle(*soup_in[k]) ? soup_in[k]->num_ingredients : 0;
  };

  // 3. Idle soups: 3-item pots row-major, then partially filled pots in CPython set order.
  struct Idle {
    const Object* soup;
    int completion;
    double score;
  };
  Idle idle[kMaxPots];
  int num_idle = 0;
  for (int k = 0; k < num_pots; ++k)
    if (items(k) == 3) idle[num_idle++] = Idle{soup_in[k], 0, 0};
  Pos partial[kMaxPots], partial_order[kMaxPots];
  int num_partial = 0;
  for (int want : {1, 2})
    for (int k = 0; k < num_pots; ++k)
      if (items(k) == want) partial[num_partial++] = L.pots()[k];
  int num_ordered = PythonSetOrder(partial, num_partial, partial_order);
  for (int k = 0; k < num_ordered; ++k)
    idle[num_idle++] = Idle{soup_in[L.pot_index(L.Cell(partial_order[k]))], 0, 0};
  for (int k = 0; k < num_idle; ++k) {
    int r = idle[k].soup->recipe();
    BestCompletion b = BestCompletionSearch(r, dscores(r));
    idle[k].completion = b.recipe;
    idle[k].score = b.score;
  }
  std::stable_sort(idle, idle + num_idle,
                   [](const Idle& a, const Idle& b) { return a.score > b.score; });

  // 4. Cooking then ready soups in pots, each with its value.
  const Object* busy[kMaxPots];
  double V[kMaxPots];
  int num_busy = 0;
  for (bool want_ready : {false, true})
    for (int k = 0; k < num_pots; ++k) {
      const Object* o = soup_in[k];
      if (!o || L.SoupIdle(*o) || L.SoupReady(*o) != want_ready) continue;
      busy[num_busy] = o;
      V[num_busy] = P(MD + std::max(MP, L.SoupCookTime(*o) - o->cooking_tick)) *
                    std::max(L.order_value(o->recipe()), 1.0);
      ++num_busy;
    }

  // 5. Player groups, in player order.
  int pose[kMaxPlayers];
  bool in_tomato[kMaxPlayers] = {}, in_onion[kMaxPlayers] = {}, in_empty[kMaxPlayers] = {};
  for (int i = 0; i < s.num_players; ++i) {
    pose[i] = mp.Pose(s.players[i].pos(), s.players[i].dir);
    ObjKind h = s.players[i].held.kind;
    in_tomato[i] = h == ObjKind::kTomato;
    in_onion[i] = h == ObjKind::kOnion;
    in_empty[i] = h == ObjKind::kNone;
  }
  auto cost_to = [&](int i, const Object& soup) -> int {
    return mp.TileCost(pose[i], L.Cell(soup.pos()));
  };

  // 6. Soups in hand go to the nearest serving tile.
  for (int i = 0; i < s.num_players; ++i) {
    const Object& h = s.players[i].held;
    if (h.kind != ObjKind::kSoup) continue;
    int d = mp.nearest_serving(pose[i]).cost;
    phi += P(std::min(d, MD)) * std::max(L.order_value(h.recipe()), 1.0);
  }
  // 7. Dish holders raise the value of the soup they would collect.
  for (int i = 0; i < s.num_players; ++i) {
    if (s.players[i].held.kind != ObjKind::kDish) continue;
    int best = -1;
    double bv = 0;
    for (int k = 0; k < num_busy; ++k) {
      int pd = cost_to(i, *busy[k]);
      double u = pd < kInf ? 1 : 0;
      double psv = P(MD) * std::max(L.order_value(busy[k]->recipe()), 1.0);
      double pv =
          (P(std::max(L.SoupCookTime(*busy[k]) - busy[k]->cooking_tick, std::min(pd, MP))) * psv) *
          u;
      if (pd < kInf && pv > bv) {
        best = k;
        bv = pv;
      }
    }
    if (best >= 0) V[best] = std::max(V[best], bv);
  }
  // 8.
  for (int k = 0; k < num_busy; ++k) phi += V[k];
  // 9. Idle soups, consuming the ingredient holders that would complete them.
  for (int k = 0; k < num_idle; ++k) {
    const Object& soup = *idle[k].soup;
    int r0 = idle[k].completion;
    int missing_onions = kRecipeOnions[r0] - soup.onions();
    int missing_tomatoes = kRecipeTomatoes[r0] - soup.tomatoes();
    double disc = P(std::max(MP, L.cook_time(r0)) + MD);
    auto take = [&](bool* group, int K) {
      int who = -1, dist = kInf;
      for (int i = 0; i < s.num_players; ++i) {
        if (!group[i]) continue;
        int c = cost_to(i, soup);
        if (c < dist) {
          dist = c;
          who = i;
        }
      }
      disc = disc * P(std::min(dist, K));
      if (who >= 0) group[who] = false;
    };
    for (int m = 0; m < missing_onions; ++m) take(in_onion, SO);
    for (int m = 0; m < missing_tomatoes; ++m) take(in_tomato, ST);
    if (missing_onions + missing_tomatoes > 0) {
      disc = disc * g;
    } else {
      int cd = kInf;
      for (int i = 0; i < s.num_players; ++i)
        if (in_empty[i]) cd = std::min(cd, cost_to(i, soup));
      disc = disc * P(std::min(cd, MP));
    }
    phi += disc * std::max(L.order_value(r0), 1.0);
  }
  // 10-11. Remaining ingredient holders head for an empty pot.
  auto to_empty_pot = [&](int i) {
    int d = kInf;
    for (int k = 0; k < num_pots; ++k)
      if (!soup_in[k]) d = std::min(d, static_cast<int>(mp.TileCost(pose[i], L.Cell(L.pots()[k]))));
    return d;
  };
  for (int i = 0; i < s.num_players; ++i)
    if (in_tomato[i]) {
      int d = to_empty_pot(i);
      double u = d < kInf ? 1 : 0;
      phi += (P(std::min(ST, d) + MP + MD) * u) * TV;
    }
  for (int i = 0; i < s.num_players; ++i)
    if (in_onion[i]) {
      int d = to_empty_pot(i);
      double u = d < kInf ? 1 : 0;
      phi += (P(std::min(SO, d) + MP + MD) * u) * OV;
    }
  return phi;
}

}  // namespace goat::overcooked
