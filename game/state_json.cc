#include "game/state_json.h"

#include <algorithm>

#include "game/check.h"

namespace goat::overcooked {

namespace {

[[noreturn]] void Bad(const std::string& field, const Value& at, const std::string& what) {
  std::string where = Where(at);
  throw InputError(field + ": " + what + (where.empty() ? "" : " (" + where + ")"));
}

const Value& Need(const Value& dict, const char* key, const std::string& field) {
  const Value* v = dict.Find(key);
  if (!v) Bad(field, dict, std::string("missing key \"") + key + "\"");
  return *v;
}

void OnlyKeys(const Value& dict, std::initializer_list<const char*> keys,
              const std::string& field) {
  for (const auto& [k, v] : dict.as_dict()) {
    bool ok = false;
    for (const char* key : keys) ok |= k == key;
    if (!ok) Bad(field, v, "unknown key \"" + k + "\"");
  }
}

int64_t Int(const Value& v, const std::string& field, int64_t lo, int64_t hi) {
  if (!v.is_int() && !(v.kind() == Value::Kind::kFloat &&
                       v.as_number() == static_cast<double>(static_cast<int64_t>(v.as_number()))))
    Bad(field, v, std::string("expected an integer, got ") + Value::KindName(v.kind()));
  int64_t i = v.is_int() ? v.as_int() : static_cast<int64_t>(v.as_number());
  if (i < lo || i > hi)
    Bad(field, v,
        "value " + std::to_string(i) + " is out of range [" + std::to_string(lo) + ", " +
            std::to_string(hi) + "]");
  return i;
}

Pos ReadPos(const Layout& layout, const Value& v, const std::string& field) {
  if (!v.is_list() || v.as_list().size() != 2) Bad(field, v, "expected [x, y]");
  int64_t x = Int(v.as_list()[0], field + "[0]", 0, 255);
  int64_t y = Int(v.as_list()[1], field + "[1]", 0, 255);
  if (!layout.InBounds(static_cast<int>(x), static_cast<int>(y)))
    Bad(field, v,
        "position [" + std::to_string(x) + ", " + std::to_string(y) + "] is outside the " +
            std::to_string(layout.width()) + "x" + std::to_string(layout.height()) + " grid of '" +
            layout.name() + "'");
  return Pos{static_cast<uint8_t>(x), static_cast<uint8_t>(y)};
}

int ReadDir(const Value& v, const std::string& field) {
  if (!v.is_list() || v.as_list().size() != 2) Bad(field, v, "expected [dx, dy]");
  int64_t dx = Int(v.as_list()[0], field + "[0]", -1, 1);
  int64_t dy = Int(v.as_list()[1], field + "[1]", -1, 1);
  for (int d = 0; d < 4; ++d)
    if (kDx[d] == dx && kDy[d] == dy) return d;
  Bad(field, v, "orientation must be one of [0, -1], [0, 1], [1, 0], [-1, 0]");
}

ObjKind IngredientKind(const Value& v, const std::string& field) {
  if (v.is_string() && v.as_string() == "onion") return ObjKind::kOnion;
  if (v.is_string() && v.as_string() == "tomato") return ObjKind::kTomato;
  Bad(field, v, "an ingredient must be \"onion\" or \"tomato\"");
}

void ReadOrders(const Value& v, const std::string& field) {
  if (!v.is_list()) Bad(field, v, "expected a list of orders");
  for (size_t i = 0; i < v.as_list().size(); ++i) {
    const Value& o = v.as_list()[i];
    std::string f = field + "[" + std::to_string(i) + "]";
    if (!o.is_dict()) Bad(f, o, "expected {\"ingredients\": [...]}");
    OnlyKeys(o, {"ingredients"}, f);
    const Value& ing = Need(o, "ingredients", f);
    if (!ing.is_list() || ing.as_list().empty() || ing.as_list().size() > 3)
      Bad(f + ".ingredients", ing, "expected a list of 1 to 3 ingredients");
    for (size_t k = 0; k < ing.as_list().size(); ++k)
      IngredientKind(ing.as_list()[k], f + ".ingredients[" + std::to_string(k) + "]");
  }
}

Object ReadObject(const Layout& layout, const Value& v, const std::string& field) {
  if (!v.is_dict()) Bad(field, v, "expected an object");
  const Value& name = Need(v, "name", field);
  if (!name.is_string()) Bad(field + ".name", name, "expected a string");
  Pos p = ReadPos(layout, Need(v, "position", field), field + ".position");
  const std::string& n = name.as_string();
  if (n == "onion" || n == "tomato" || n == "dish") {
    OnlyKeys(v, {"name", "position"}, field);
    return Object::Item(n == "onion"    ? ObjKind::kOnion
                        : n == "tomato" ? ObjKind::kTomato
                                        : ObjKind::kDish,
                        p);
  }
  if (n != "soup")
    Bad(field + ".name", name, "unknown object \"" + n + "\" (onion, tomato, dish, soup)");
  OnlyKeys(v,
           {"name", "position", "ingredients", "_ingredients", "cooking_tick", "_cooking_tick",
            "is_idle", "is_cooking", "is_ready", "cook_time", "state"},
           field);
  Object s = Object::Item(ObjKind::kSoup, p);
  for (const char* flag : {"is_idle", "is_cooking", "is_ready"})
    if (const Value* f = v.Find(flag); f && !f->is_bool())
      Bad(field + "." + flag, *f, "expected true or false");
  if (const Value* legacy = v.Find("state")) {
    // Legacy form [ingredient, count, time].
    if (!legacy->is_list() || legacy->as_list().size() != 3)
      Bad(field + ".state", *legacy, "expected [ingredient, count, time]");
    ObjKind k = IngredientKind(legacy->as_list()[0], field + ".state[0]");
    int64_t count = Int(legacy->as_list()[1], field + ".state[1]", 1, 3);
    int64_t time = Int(legacy->as_list()[2], field + ".state[2]", 0, 1 << 30);
    for (int64_t i = 0; i < count; ++i) s.AddIngredient(k);
    s.cooking_tick = time == 0 ? -1 : static_cast<int32_t>(time);
    if (time >= 20) {
      s.has_explicit_cook_time = 1;
      s.explicit_cook_time = static_cast<int32_t>(time);
    }
    return s;
  }
  const Value* names = v.Find("ingredients");
  const Value* objs = v.Find("_ingredients");
  if (!names && !objs) Bad(field, v, "a soup needs \"ingredients\" or \"_ingredients\"");
  std::vector<ObjKind> ing;
  if (objs) {
    if (!objs->is_list()) Bad(field + "._ingredients", *objs, "expected a list");
    for (size_t i = 0; i < objs->as_list().size(); ++i) {
      const Value& o = objs->as_list()[i];
      std::string f = field + "._ingredients[" + std::to_string(i) + "]";
      if (!o.is_dict()) Bad(f, o, "expected {\"name\", \"position\"}");
      OnlyKeys(o, {"name", "position"}, f);
      ing.push_back(IngredientKind(Need(o, "name", f), f + ".name"));
      if (const Value* ip = o.Find("position"); ip && !(ReadPos(layout, *ip, f + ".position") == p))
        Bad(f + ".position", *ip, "an ingredient's position must be its soup's position");
    }
  }
  if (names) {
    if (!names->is_list()) Bad(field + ".ingredients", *names, "expected a list");
    std::vector<ObjKind> from_names;
    for (size_t i = 0; i < names->as_list().size(); ++i)
      from_names.push_back(
          IngredientKind(names->as_list()[i], field + ".ingredients[" + std::to_string(i) + "]"));
    if (objs && from_names != ing)
      Bad(field + ".ingredients", *names, "differs from \"_ingredients\"");
    ing = from_names;
  }
  if (ing.empty() || ing.size() > 3)
    Bad(field, v, "a soup must hold 1 to 3 ingredients, not " + std::to_string(ing.size()));
  for (ObjKind k : ing) s.AddIngredient(k);
  // The tick comes from cooking_tick only; _cooking_tick is ignored (engine §4.4).
  if (const Value* t = v.Find("cooking_tick"))
    s.cooking_tick = static_cast<int32_t>(Int(*t, field + ".cooking_tick", -1, 1 << 30));
  if (const Value* ct = v.Find("cook_time")) {
    s.has_explicit_cook_time = 1;
    s.explicit_cook_time = static_cast<int32_t>(Int(*ct, field + ".cook_time", -1, 1 << 30));
  }
  return s;
}

void AppendPos(std::string& out, int x, int y) {
  out += '[';
  AppendJsonInt(out, x);
  out += ',';
  AppendJsonInt(out, y);
  out += ']';
}

void AppendObject(std::string& out, const Layout& layout, const Object& o, StateFormat format) {
  out += "{\"name\":\"";
  out += ObjName(o.kind);
  out += "\",\"position\":";
  AppendPos(out, o.x, o.y);
  if (o.kind == ObjKind::kSoup) {
    bool idle = layout.SoupIdle(o), ready = layout.SoupReady(o), cooking = layout.SoupCooking(o);
    auto ingredient = [&](int k) { return (o.tomato_bits >> k) & 1u ? "tomato" : "onion"; };
    if (format == StateFormat::kPackage) {
      out += ",\"_ingredients\":[";
      for (int k = 0; k < o.num_ingredients; ++k) {
        if (k) out += ',';
        out += "{\"name\":\"";
        out += ingredient(k);
        out += "\",\"position\":";
        AppendPos(out, o.x, o.y);
        out += '}';
      }
      out += "],\"cooking_tick\":";
    } else {
      out += ",\"ingredients\":[";
      for (int k = 0; k < o.num_ingredients; ++k) {
        if (k) out += ',';
        out += '"';
        out += ingredient(k);
        out += '"';
      }
      out += "],\"cooking_tick\":";
    }
    AppendJsonInt(out, o.cooking_tick);
    out += ",\"is_idle\":";
    out += idle ? "true" : "false";
    out += ",\"is_cooking\":";
    out += cooking ? "true" : "false";
    out += ",\"is_ready\":";
    out += ready ? "true" : "false";
    out += ",\"cook_time\":";
    AppendJsonInt(out, idle ? -1 : layout.SoupCookTime(o));
    if (format == StateFormat::kPackage) {
      out += ",\"_cooking_tick\":";
      AppendJsonInt(out, o.cooking_tick);
    }
  }
  out += '}';
}

void AppendOrders(std::string& out, const std::vector<int>& recipes) {
  std::vector<int> sorted = recipes;  // recipe numbers follow the canonical key order
  std::sort(sorted.begin(), sorted.end());
  out += '[';
  for (size_t i = 0; i < sorted.size(); ++i) {
    if (i) out += ',';
    out += "{\"ingredients\":[";
    int r = sorted[i], k = 0;
    for (int j = 0; j < kRecipeOnions[r]; ++j, ++k) out += k ? ",\"onion\"" : "\"onion\"";
    for (int j = 0; j < kRecipeTomatoes[r]; ++j, ++k) out += k ? ",\"tomato\"" : "\"tomato\"";
    out += "]}";
  }
  out += ']';
}

}  // namespace

State StateFromValue(const Layout& layout, const Value& v) {
  if (!v.is_dict()) Bad("state", v, "expected a JSON object");
  OnlyKeys(v, {"players", "objects", "timestep", "bonus_orders", "all_orders"}, "state");
  State s;
  const Value& players = Need(v, "players", "state");
  if (!players.is_list()) Bad("state.players", players, "expected a list");
  if (static_cast<int>(players.as_list().size()) != layout.num_players())
    Bad("state.players", players,
        "layout '" + layout.name() + "' has " + std::to_string(layout.num_players()) +
            " players, the state has " + std::to_string(players.as_list().size()));
  s.num_players = layout.num_players();
  for (int i = 0; i < s.num_players; ++i) {
    const Value& p = players.as_list()[i];
    std::string f = "state.players[" + std::to_string(i) + "]";
    if (!p.is_dict()) Bad(f, p, "expected an object");
    OnlyKeys(p, {"position", "orientation", "held_object"}, f);
    Pos pos = ReadPos(layout, Need(p, "position", f), f + ".position");
    Player& pl = s.players[i];
    pl.x = pos.x;
    pl.y = pos.y;
    pl.dir = static_cast<uint8_t>(ReadDir(Need(p, "orientation", f), f + ".orientation"));
    pl.held = Object{};
    if (const Value* h = p.Find("held_object"); h && !h->is_null()) {
      pl.held = ReadObject(layout, *h, f + ".held_object");
      if (!(pl.held.pos() == pos))
        Bad(f + ".held_object.position", *h, "a held object's position must be its holder's");
    }
  }
  if (const Value* objs = v.Find("objects")) {
    if (!objs->is_list()) Bad("state.objects", *objs, "expected a list");
    if (objs->as_list().size() > static_cast<size_t>(kMaxObjects))
      Bad("state.objects", *objs, "too many objects");
    for (size_t i = 0; i < objs->as_list().size(); ++i)
      s.AppendObject(
          ReadObject(layout, objs->as_list()[i], "state.objects[" + std::to_string(i) + "]"));
  }
  if (const Value* t = v.Find("timestep"))
    s.timestep = static_cast<int32_t>(Int(*t, "state.timestep", 0, 1 << 30));
  // Orders come from the layout (engine §4.3); the state's copies are only checked for form.
  if (const Value* o = v.Find("bonus_orders")) ReadOrders(*o, "state.bonus_orders");
  if (const Value* o = v.Find("all_orders")) ReadOrders(*o, "state.all_orders");
  ValidateState(layout, s);
  return s;
}

State StateFromJson(const Layout& layout, std::string_view json, std::string_view source) {
  return StateFromValue(layout, ParseLiteral(json, Syntax::kJson, source));
}

void AppendStateJson(std::string& out, const Layout& layout, const State& s, StateFormat format) {
  auto players = [&]() {
    out += "\"players\":[";
    for (int i = 0; i < s.num_players; ++i) {
      const Player& p = s.players[i];
      if (i) out += ',';
      out += "{\"position\":";
      AppendPos(out, p.x, p.y);
      out += ",\"orientation\":";
      AppendPos(out, kDx[p.dir], kDy[p.dir]);
      out += ",\"held_object\":";
      if (p.held.kind == ObjKind::kNone) {
        out += "null";
      } else {
        AppendObject(out, layout, p.held, format);
      }
      out += '}';
    }
    out += ']';
  };
  auto objects = [&]() {
    out += "\"objects\":[";
    for (int i = 0; i < s.num_objects; ++i) {
      if (i) out += ',';
      AppendObject(out, layout, s.objects[i], format);
    }
    out += ']';
  };
  out += '{';
  if (format == StateFormat::kPackage) {
    players();
    out += ',';
    objects();
    out += ",\"bonus_orders\":";
    AppendOrders(out, layout.bonus_orders());
    out += ",\"all_orders\":";
    if (layout.orders().empty()) {
      std::vector<int> all;
      for (int r = 0; r < kNumRecipes; ++r) all.push_back(r);
      AppendOrders(out, all);
    } else {
      AppendOrders(out, layout.orders());
    }
    out += ",\"timestep\":";
    AppendJsonInt(out, s.timestep);
  } else {
    out += "\"timestep\":";
    AppendJsonInt(out, s.timestep);
    out += ',';
    players();
    out += ',';
    objects();
  }
  out += '}';
}

std::string StateToJson(const Layout& layout, const State& s, StateFormat format) {
  std::string out;
  AppendStateJson(out, layout, s, format);
  return out;
}

void AppendEventsJson(std::string& out, const StepResult& r, int num_players) {
  out += '{';
  bool first = true;
  for (int e = 0; e < kNumEvents; ++e) {
    bool any = false;
    for (int i = 0; i < num_players; ++i) any |= (r.events[i] >> e) & 1u;
    if (!any) continue;
    if (!first) out += ',';
    first = false;
    out += '"';
    out += kEventNames[e];
    out += "\":[";
    bool f2 = true;
    for (int i = 0; i < num_players; ++i)
      if ((r.events[i] >> e) & 1u) {
        if (!f2) out += ',';
        f2 = false;
        AppendJsonInt(out, i);
      }
    out += ']';
  }
  out += '}';
}

std::string RecordedStateDiff(const State& got, const State& want) {
  auto same = [](const Object& a, const Object& b) {
    return a.kind == b.kind &&
           (a.kind == ObjKind::kNone ||
            (a.x == b.x && a.y == b.y && a.num_ingredients == b.num_ingredients &&
             a.tomato_bits == b.tomato_bits && a.cooking_tick == b.cooking_tick));
  };
  if (got.num_players != want.num_players) return "player count";
  for (int i = 0; i < got.num_players; ++i) {
    const Player &p = got.players[i], &q = want.players[i];
    if (p.x != q.x || p.y != q.y || p.dir != q.dir || !same(p.held, q.held))
      return "player " + std::to_string(i);
  }
  if (got.num_objects != want.num_objects) return "object count";
  for (int i = 0; i < got.num_objects; ++i) {
    const int j = want.FindObject(got.objects[i].pos());
    if (j < 0 || !same(got.objects[i], want.objects[j]))
      return "object at [" + std::to_string(got.objects[i].x) + ", " + std::to_string(got.objects[i].y) + "]";
  }
  return "";
}

}  // namespace goat::overcooked
