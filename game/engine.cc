// The transition function (engine §5).
#include <cstring>

#include "game/check.h"
#include "game/overcooked.h"

namespace goat::overcooked {

bool operator==(const State& a, const State& b) {
  if (a.timestep != b.timestep || a.num_players != b.num_players || a.num_objects != b.num_objects)
    return false;
  auto same = [](const Object& x, const Object& y) {
    if (x.kind != y.kind) return false;
    if (x.kind == ObjKind::kNone) return true;
    return x.x == y.x && x.y == y.y && x.num_ingredients == y.num_ingredients &&
           x.tomato_bits == y.tomato_bits && x.cooking_tick == y.cooking_tick &&
           x.has_explicit_cook_time == y.has_explicit_cook_time &&
           (!x.has_explicit_cook_time || x.explicit_cook_time == y.explicit_cook_time);
  };
  for (int i = 0; i < a.num_players; ++i) {
    const Player &p = a.players[i], &q = b.players[i];
    if (p.x != q.x || p.y != q.y || p.dir != q.dir || !same(p.held, q.held)) return false;
  }
  for (int i = 0; i < a.num_objects; ++i)
    if (!same(a.objects[i], b.objects[i])) return false;
  return true;
}

namespace {

// Pot classification of engine §5.3, computed once per step before the interact phase.
struct PotTable {
  int num_full = 0;  // cooking + ready + 3-items
  int num_ready = 0;
  int num_cooking = 0;
  int num_partial = 0;  // 1- and 2-items
};

PotTable ClassifyPots(const Layout& L, const State& s) {
  PotTable t;
  for (int i = 0; i < s.num_objects; ++i) {
    const Object& o = s.objects[i];
    if (o.kind != ObjKind::kSoup || L.pot_index(L.Cell(o.pos())) < 0) continue;
    if (L.SoupIdle(o)) {
      if (o.num_ingredients == 3) {
        ++t.num_full;
      } else if (o.num_ingredients > 0) {
        ++t.num_partial;
      }
    } else if (L.SoupReady(o)) {
      ++t.num_ready;
      ++t.num_full;
    } else {
      ++t.num_cooking;
      ++t.num_full;
    }
  }
  return t;
}

inline void Fire(StepResult& r, int player, Event e) { r.events[player] |= 1u << e; }

class Interactor {
 public:
  Interactor(const Layout& L, State& s, StepResult& r)
      : L_(L), s_(s), r_(r), pt_(ClassifyPots(L, s)) {
    two_players_ = s.num_players == 2;
    all_pots_full_ = pt_.num_full == static_cast<int>(L.pots().size());
  }

  void Interact(int i) {
    Player& p = s_.players[i];
    Pos f{static_cast<uint8_t>(p.x + kDx[p.dir]), static_cast<uint8_t>(p.y + kDy[p.dir])};
    Object& h = p.held;
    const bool empty = h.kind == ObjKind::kNone;
    switch (L_.terrain(f)) {
      case Terrain::kFloor:
        return;
      case Terrain::kCounter: {
        int at = s_.FindObject(f);
        if (!empty && at < 0) {
          DropEvents(i, h.kind);
          Object o = h;
          o.x = f.x;
          o.y = f.y;
          s_.AppendObject(o);
          h = Object{};
        } else if (empty && at >= 0) {
          PickupEvents(i, s_.objects[at].kind);
          h = s_.objects[at];
          h.x = p.x;
          h.y = p.y;
          s_.RemoveObject(at);
        }
        return;
      }
      case Terrain::kOnionDispenser:
        if (empty) {
          PickupEvents(i, ObjKind::kOnion);
          h = Object::Item(ObjKind::kOnion, p.pos());
        }
        return;
      case Terrain::kTomatoDispenser:
        if (empty) h = Object::Item(ObjKind::kTomato, p.pos());  // no event (engine §12.1)
        return;
      case Terrain::kDishDispenser:
        if (empty) {
          bool useful = DishPickupUseful();
          PickupEvents(i, ObjKind::kDish);
          if (useful) r_.shaped[i] += L_.shaping().dish_pickup;
          h = Object::Item(ObjKind::kDish, p.pos());
        }
        return;
      case Terrain::kPot:
        InteractPot(i, f);
        return;
      case Terrain::kServing:
        if (h.kind == ObjKind::kSoup) {
          r_.sparse[i] += L_.order_value(h.recipe());
          Fire(r_, i, kSoupDelivery);
          h = Object{};
        }
        return;
    }
  }

 private:
  void InteractPot(int i, Pos f) {
    Player& p = s_.players[i];
    Object& h = p.held;
    int at = s_.FindObject(f);
    if (h.kind == ObjKind::kNone) {
      if (!L_.old_dynamics() && at >= 0) {
        Object& soup = s_.objects[at];
        if (L_.SoupIdle(soup) && soup.num_ingredients >= 1) soup.cooking_tick = 0;
      }
    } else if (h.kind == ObjKind::kDish) {
      if (at >= 0 && L_.SoupReady(s_.objects[at])) {
        Fire(r_, i, kSoupPickup);
        h = s_.objects[at];
        h.x = p.x;
        h.y = p.y;
        s_.RemoveObject(at);
        r_.shaped[i] += L_.shaping().soup_pickup;
      }
    } else if (h.kind == ObjKind::kOnion || h.kind == ObjKind::kTomato) {
      if (at < 0) {
        s_.AppendObject(Object::Item(ObjKind::kSoup, f));
        at = s_.num_objects - 1;
      }
      Object& soup = s_.objects[at];
      if (L_.SoupFull(soup)) return;
      int before = soup.recipe();
      ObjKind g = h.kind;
      soup.AddIngredient(g);
      h = Object{};
      r_.shaped[i] += L_.shaping().placement_in_pot;
      double b = L_.best_order_score(before), a = L_.best_order_score(soup.recipe());
      bool tomato = g == ObjKind::kTomato;
      Fire(r_, i, tomato ? kPottingTomato : kPottingOnion);
      if (a == b) Fire(r_, i, tomato ? kOptimalTomatoPotting : kOptimalOnionPotting);
      if (b > 0 && a == 0)
        Fire(r_, i, tomato ? kCatastrophicTomatoPotting : kCatastrophicOnionPotting);
      if (a > 0) Fire(r_, i, tomato ? kViableTomatoPotting : kViableOnionPotting);
      if (b == 0) Fire(r_, i, tomato ? kUselessTomatoPotting : kUselessOnionPotting);
    }
  }

  const Player& Other(int i) const { return s_.players[1 - i]; }

  bool IngredientPickupUseful(int i) const {
    return two_players_ && !(all_pots_full_ && Other(i).held.kind != ObjKind::kDish);
  }
  bool IngredientDropUseful(int i) const {
    return two_players_ && all_pots_full_ && Other(i).held.kind != ObjKind::kDish;
  }
  bool DishPickupUseful() const {
    if (!two_players_) return false;
    for (int k = 0; k < s_.num_objects; ++k) {
      const Object& o = s_.objects[k];
      if (o.kind == ObjKind::kDish && L_.terrain(o.pos()) == Terrain::kCounter) return false;
    }
    int held_dishes = 0;
    for (int k = 0; k < s_.num_players; ++k)
      held_dishes += s_.players[k].held.kind == ObjKind::kDish;
    return held_dishes < pt_.num_ready + pt_.num_cooking + pt_.num_partial;
  }
  bool DishDropUseful(int i) const {
    return two_players_ && pt_.num_full == 0 && Other(i).held.kind != ObjKind::kOnion;
  }

  void PickupEvents(int i, ObjKind k) {
    switch (k) {
      case ObjKind::kOnion:
        Fire(r_, i, kOnionPickup);
        if (IngredientPickupUseful(i)) Fire(r_, i, kUsefulOnionPickup);
        break;
      case ObjKind::kTomato:
        Fire(r_, i, kTomatoPickup);
        if (IngredientPickupUseful(i)) Fire(r_, i, kUsefulTomatoPickup);
        break;
      case ObjKind::kDish:
        Fire(r_, i, kDishPickup);
        if (DishPickupUseful()) Fire(r_, i, kUsefulDishPickup);
        break;
      case ObjKind::kSoup:
        Fire(r_, i, kSoupPickup);
        break;
      case ObjKind::kNone:
        break;
    }
  }

  void DropEvents(int i, ObjKind k) {
    switch (k) {
      case ObjKind::kOnion:
        Fire(r_, i, kOnionDrop);
        if (IngredientDropUseful(i)) Fire(r_, i, kUsefulOnionDrop);
        break;
      case ObjKind::kTomato:
        Fire(r_, i, kTomatoDrop);
        if (IngredientDropUseful(i)) Fire(r_, i, kUsefulTomatoDrop);
        break;
      case ObjKind::kDish:
        Fire(r_, i, kDishDrop);
        if (DishDropUseful(i)) Fire(r_, i, kUsefulDishDrop);
        break;
      case ObjKind::kSoup:
        Fire(r_, i, kSoupDrop);
        break;
      case ObjKind::kNone:
        break;
    }
  }

  const Layout& L_;
  State& s_;
  StepResult& r_;
  PotTable pt_;
  bool two_players_;
  bool all_pots_full_;
};

}  // namespace

void StepInPlace(const Layout& L, State& s, const uint8_t* a, StepResult& r) {
  const int n = s.num_players;
  for (int i = 0; i < n; ++i) {
    r.sparse[i] = 0;
    r.shaped[i] = 0;
    r.events[i] = 0;
  }
  // 1. The transition works on a copy, which drops explicit cook times (engine §4.4).
  for (int i = 0; i < s.num_objects; ++i) s.objects[i].has_explicit_cook_time = 0;
  for (int i = 0; i < n; ++i) s.players[i].held.has_explicit_cook_time = 0;

  // 2-3. Interact phase, players in order, against the pre-interaction pot table.
  bool any_interact = false;
  for (int i = 0; i < n; ++i) any_interact |= a[i] == kInteract;
  if (any_interact) {
    Interactor in(L, s, r);
    for (int i = 0; i < n; ++i)
      if (a[i] == kInteract) in.Interact(i);
  }

  // 4. Movement with all-or-nothing collision handling (engine §5.5).
  Pos old_pos[kMaxPlayers], want[kMaxPlayers];
  bool moved = false;
  for (int i = 0; i < n; ++i) {
    Player& p = s.players[i];
    old_pos[i] = p.pos();
    want[i] = old_pos[i];
    if (a[i] < 4) {
      p.dir = a[i];
      int nx = p.x + kDx[a[i]], ny = p.y + kDy[a[i]];
      if (L.terrain_at(ny * L.width() + nx) == Terrain::kFloor) {
        want[i] = Pos{static_cast<uint8_t>(nx), static_cast<uint8_t>(ny)};
        moved = true;
      }
    }
  }
  if (moved) {
    bool collision = false;
    for (int i = 0; i < n && !collision; ++i)
      for (int j = i + 1; j < n; ++j)
        if (want[i] == want[j] || (want[i] == old_pos[j] && want[j] == old_pos[i])) {
          collision = true;
          break;
        }
    if (!collision)
      for (int i = 0; i < n; ++i) {
        Player& p = s.players[i];
        p.x = want[i].x;
        p.y = want[i].y;
        p.held.x = p.x;
        p.held.y = p.y;
      }
  }

  // 5. Environment phase: time advances and every soup lying in the objects cooks.
  ++s.timestep;
  for (int i = 0; i < s.num_objects; ++i) {
    Object& o = s.objects[i];
    if (o.kind != ObjKind::kSoup) continue;
    if (L.old_dynamics() && o.cooking_tick < 0 && o.num_ingredients == 3) o.cooking_tick = 0;
    if (o.cooking_tick >= 0 && o.cooking_tick < L.cook_time(o.recipe())) ++o.cooking_tick;
  }
}

State Step(const Layout& L, const State& s, const uint8_t* a, StepResult& r) {
  State next = s;
  StepInPlace(L, next, a, r);
  return next;
}

void ValidateJointAction(const Layout& L, const std::vector<int64_t>& actions) {
  if (static_cast<int>(actions.size()) != L.num_players())
    throw InputError("a joint action needs " + std::to_string(L.num_players()) +
                     " actions (one per player), got " + std::to_string(actions.size()));
  for (size_t i = 0; i < actions.size(); ++i)
    if (actions[i] < 0 || actions[i] >= kNumActions)
      throw InputError("action " + std::to_string(actions[i]) + " of player " + std::to_string(i) +
                       " is out of range (0..5: N, S, E, W, STAY, INTERACT)");
}

void ValidateState(const Layout& L, const State& s) {
  auto where = [](Pos p) { return "[" + std::to_string(p.x) + ", " + std::to_string(p.y) + "]"; };
  if (s.num_players != L.num_players())
    throw InputError("state has " + std::to_string(s.num_players) + " players, layout '" +
                     L.name() + "' has " + std::to_string(L.num_players()));
  if (s.timestep < 0) throw InputError("state.timestep must not be negative");
  auto check_soup = [&](const Object& o, const std::string& field) {
    if (o.kind != ObjKind::kSoup) return;
    if (o.num_ingredients < 1 || o.num_ingredients > 3)
      throw InputError(field + ": a soup must hold 1 to 3 ingredients");
    if (o.cooking_tick < -1) throw InputError(field + ": cooking_tick must be -1 or more");
  };
  for (int i = 0; i < s.num_players; ++i) {
    const Player& p = s.players[i];
    std::string f = "state.players[" + std::to_string(i) + "]";
    if (!L.IsFloor(p.x, p.y))
      throw InputError(f + ".position " + where(p.pos()) + " is not a floor cell of layout '" +
                       L.name() + "'");
    if (p.dir > 3) throw InputError(f + ".orientation is invalid");
    for (int j = 0; j < i; ++j)
      if (s.players[j].pos() == p.pos())
        throw InputError(f + ".position " + where(p.pos()) + " is occupied by player " +
                         std::to_string(j));
    if (p.held.kind != ObjKind::kNone && !(p.held.pos() == p.pos()))
      throw InputError(f + ".held_object must be at its holder's position");
    check_soup(p.held, f + ".held_object");
  }
  for (int i = 0; i < s.num_objects; ++i) {
    const Object& o = s.objects[i];
    std::string f = "state.objects[" + std::to_string(i) + "]";
    if (!L.InBounds(o.x, o.y))
      throw InputError(f + ".position " + where(o.pos()) + " is outside the grid");
    Terrain t = L.terrain(o.pos());
    if (o.kind == ObjKind::kSoup ? (t != Terrain::kCounter && t != Terrain::kPot)
                                 : t != Terrain::kCounter)
      throw InputError(f + ": a " + ObjName(o.kind) + " cannot lie at " + where(o.pos()) +
                       (o.kind == ObjKind::kSoup ? " (soups lie on counters or pots)"
                                                 : " (items lie on counters only)"));
    for (int j = 0; j < i; ++j)
      if (s.objects[j].pos() == o.pos()) throw InputError(f + ": two objects at " + where(o.pos()));
    check_soup(o, f);
  }
}

}  // namespace goat::overcooked
