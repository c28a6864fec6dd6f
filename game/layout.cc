// Layout files (engine §2): parsing, validation, recipe values and cook times (engine §3).
#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include "game/check.h"
#include "game/motion.h"
#include "game/overcooked.h"
#include "game/state_json.h"

namespace goat::overcooked {

const char* ObjName(ObjKind k) {
  switch (k) {
    case ObjKind::kOnion:
      return "onion";
    case ObjKind::kTomato:
      return "tomato";
    case ObjKind::kDish:
      return "dish";
    case ObjKind::kSoup:
      return "soup";
    case ObjKind::kNone:
      break;
  }
  return "none";
}

const std::array<const char*, kNumEvents> kEventNames = {"tomato_pickup",
                                                         "useful_tomato_pickup",
                                                         "tomato_drop",
                                                         "useful_tomato_drop",
                                                         "potting_tomato",
                                                         "onion_pickup",
                                                         "useful_onion_pickup",
                                                         "onion_drop",
                                                         "useful_onion_drop",
                                                         "potting_onion",
                                                         "dish_pickup",
                                                         "useful_dish_pickup",
                                                         "dish_drop",
                                                         "useful_dish_drop",
                                                         "soup_pickup",
                                                         "soup_delivery",
                                                         "soup_drop",
                                                         "optimal_onion_potting",
                                                         "optimal_tomato_potting",
                                                         "viable_onion_potting",
                                                         "viable_tomato_potting",
                                                         "catastrophic_onion_potting",
                                                         "catastrophic_tomato_potting",
                                                         "useless_onion_potting",
                                                         "useless_tomato_potting"};

int RecipeIndex(int onions, int tomatoes) {
  for (int r = 0; r < kNumRecipes; ++r)
    if (kRecipeOnions[r] == onions && kRecipeTomatoes[r] == tomatoes) return r;
  return -1;
}

BestCompletion BestCompletionSearch(int start, const std::array<double, kNumRecipes>& score) {
  // Depth-first walk over "add one ingredient"; the visiting order decides ties (engine §3.4).
  int stack[64];
  int top = 0;
  if (start == kNoRecipe) {
    stack[top++] = RecipeIndex(1, 0);
    stack[top++] = RecipeIndex(0, 1);
  } else {
    stack[top++] = start;
  }
  bool visited[kNumRecipes] = {};
  BestCompletion best{start, 0.0};
  while (top > 0) {
    int r = stack[--top];
    if (visited[r]) continue;
    visited[r] = true;
    double s = score[r];
    if (s > best.score) {
      best.score = s;
      best.recipe = r;
    }
    int o = kRecipeOnions[r], t = kRecipeTomatoes[r];
    if (o + t < 3) {
      int with_onion = RecipeIndex(o + 1, t), with_tomato = RecipeIndex(o, t + 1);
      if (!visited[with_onion]) stack[top++] = with_onion;
      if (!visited[with_tomato]) stack[top++] = with_tomato;
    }
  }
  return best;
}

namespace {

[[noreturn]] void Fail(std::string_view source, const Value* at, const std::string& what) {
  std::string msg(source);
  if (at && at->line() > 0) msg += ":" + std::to_string(at->line());
  throw InputError(msg + ": " + what);
}

}  // namespace

class LayoutBuilder {
 public:
  LayoutBuilder(std::string_view name, std::string_view source, const LayoutOptions& options)
      : source_(source), options_(options) {
    layout_.name_ = std::string(name);
  }

  Layout Build(std::string_view text) {
    Value doc = ParseLiteral(text, Syntax::kPython, source_);
    if (!doc.is_dict()) Fail(source_, &doc, "a layout file must hold one dictionary literal");
    static const char* kKnown[] = {"grid",
                                   "start_all_orders",
                                   "start_bonus_orders",
                                   "order_bonus",
                                   "rew_shaping_params",
                                   "old_dynamics",
                                   "num_items_for_soup",
                                   "start_state",
                                   "cook_time",
                                   "delivery_reward",
                                   "recipe_values",
                                   "recipe_times",
                                   "onion_value",
                                   "tomato_value",
                                   "onion_time",
                                   "tomato_time",
                                   "max_num_ingredients"};
    for (const auto& [key, v] : doc.as_dict()) {
      bool known = false;
      for (const char* k : kKnown) known |= key == k;
      if (!known) {
        std::string list;
        for (const char* k : kKnown) list += std::string(list.empty() ? "" : ", ") + k;
        Fail(source_, &v, "unknown key \"" + key + "\" (known keys: " + list + ")");
      }
    }
    const Value* grid = doc.Find("grid");
    if (!grid) Fail(source_, &doc, "missing key \"grid\"");
    ParseGrid(*grid);
    ParseOrders(doc);
    ParseShaping(doc.Find("rew_shaping_params"));
    ParseRecipes(doc);
    Layout& L = layout_;
    L.planner_ = std::make_shared<MotionPlanner>(L);
    // Standard start state (engine §4.5).
    L.start_state_ = State();
    L.start_state_.num_players = L.num_players();
    for (int i = 0; i < L.num_players(); ++i) {
      Player& p = L.start_state_.players[i];
      p.x = L.start_positions_[i].x;
      p.y = L.start_positions_[i].y;
      p.dir = 0;
      p.held = Object{};
    }
    if (const Value* ss = doc.Find("start_state"); ss && !ss->is_null()) {
      try {
        L.start_state_ = StateFromValue(L, *ss);
      } catch (const InputError& e) {
        Fail(source_, ss, std::string("start_state: ") + e.what());
      }
    }
    return std::move(layout_);
  }

 private:
  void ParseGrid(const Value& grid) {
    if (!grid.is_string()) Fail(source_, &grid, "\"grid\" must be a string");
    Layout& L = layout_;
    std::vector<std::string> rows;
    std::stringstream ss(grid.as_string());
    std::string line;
    while (std::getline(ss, line, '\n')) {
      size_t a = line.find_first_not_of(" \t\r\f\v");
      size_t b = line.find_last_not_of(" \t\r\f\v");
      rows.push_back(a == std::string::npos ? "" : line.substr(a, b - a + 1));
    }
    if (!grid.as_string().empty() && grid.as_string().back() == '\n') rows.push_back("");
    if (rows.empty() || rows[0].empty()) Fail(source_, &grid, "the grid is empty");
    auto row_error = [&](size_t r, const std::string& what) {
      Fail(source_, &grid, "grid row " + std::to_string(r + 1) + " (\"" + rows[r] + "\"): " + what);
    };
    int height = static_cast<int>(rows.size());
    int width = static_cast<int>(rows[0].size());
    if (width > kMaxSide || height > kMaxSide)
      Fail(source_, &grid,
           "grid is " + std::to_string(width) + "x" + std::to_string(height) +
               "; the engine supports at most " + std::to_string(kMaxSide) + " cells a side");
    for (size_t r = 0; r < rows.size(); ++r)
      if (static_cast<int>(rows[r].size()) != width)
        row_error(r, "has " + std::to_string(rows[r].size()) + " cells, row 1 has " +
                         std::to_string(width) + " (all rows must have equal length)");
    L.width_ = width;
    L.height_ = height;
    L.terrain_.assign(width * height, Terrain::kFloor);
    L.pot_index_.assign(width * height, -1);
    std::array<int, 10> digit_seen{};
    std::array<Pos, 10> digit_pos{};
    for (int y = 0; y < height; ++y) {
      for (int x = 0; x < width; ++x) {
        char c = rows[y][x];
        Terrain t = Terrain::kFloor;
        Pos p{static_cast<uint8_t>(x), static_cast<uint8_t>(y)};
        switch (c) {
          case 'X':
            t = Terrain::kCounter;
            L.counters_.push_back(p);
            break;
          case 'P':
            t = Terrain::kPot;
            L.pot_index_[y * width + x] = static_cast<int8_t>(L.pots_.size());
            L.pots_.push_back(p);
            break;
          case 'O':
            t = Terrain::kOnionDispenser;
            L.onion_dispensers_.push_back(p);
            break;
          case 'T':
            t = Terrain::kTomatoDispenser;
            L.tomato_dispensers_.push_back(p);
            break;
          case 'D':
            t = Terrain::kDishDispenser;
            L.dish_dispensers_.push_back(p);
            break;
          case 'S':
            t = Terrain::kServing;
            L.serving_.push_back(p);
            break;
          case ' ':
            break;
          default:
            if (c >= '1' && c <= '9') {
              int d = c - '0';
              if (digit_seen[d]++)
                row_error(y, std::string("player digit '") + c + "' appears more than once");
              digit_pos[d] = p;
            } else {
              row_error(y, std::string("unknown symbol '") + c + "' at column " +
                               std::to_string(x + 1) + " (allowed: X P O T D S, space, 1-9)");
            }
        }
        bool border = x == 0 || y == 0 || x == width - 1 || y == height - 1;
        if (border && t == Terrain::kFloor)
          row_error(y, "cell (" + std::to_string(x) + ", " + std::to_string(y) +
                           ") is on the outer border and must be one of X O P D S T");
        L.terrain_[y * width + x] = t;
      }
    }
    int n = 0;
    while (n + 1 <= 9 && digit_seen[n + 1]) ++n;
    if (n == 0) Fail(source_, &grid, "the grid has no player start positions (digits 1-9)");
    for (int d = n + 1; d <= 9; ++d)
      if (digit_seen[d])
        Fail(source_, &grid,
             "player digits must be 1..n without gaps; found " + std::to_string(d) + " but not " +
                 std::to_string(n + 1));
    if (n > kMaxPlayers) Fail(source_, &grid, "too many players");
    for (int d = 1; d <= n; ++d) L.start_positions_.push_back(digit_pos[d]);
    if (L.dish_dispensers_.empty()) Fail(source_, &grid, "the grid has no dish dispenser 'D'");
    if (L.serving_.empty()) Fail(source_, &grid, "the grid has no serving location 'S'");
    if (L.pots_.empty()) Fail(source_, &grid, "the grid has no pot 'P'");
    if (L.onion_dispensers_.empty() && L.tomato_dispensers_.empty())
      Fail(source_, &grid, "the grid has no onion 'O' or tomato 'T' dispenser");
    if (static_cast<int>(L.pots_.size()) > kMaxPots)
      Fail(source_, &grid,
           "the grid has " + std::to_string(L.pots_.size()) + " pots; at most " +
               std::to_string(kMaxPots) + " are supported");
    if (L.counters_.size() + L.pots_.size() > static_cast<size_t>(kMaxObjects))
      Fail(source_, &grid, "too many counters for the engine's object capacity");
    for (auto& r : rows)
      for (auto& c : r)
        if (c >= '1' && c <= '9') c = ' ';
    L.grid_rows_ = rows;
  }

  int ParseRecipe(const Value& v, const char* what) {
    if (!v.is_dict())
      Fail(source_, &v, std::string(what) + ": an order must be {\"ingredients\": [...]}");
    const Value* ing = v.Find("ingredients");
    if (!ing || !ing->is_list() || v.as_dict().size() != 1)
      Fail(source_, &v, std::string(what) + ": an order must be {\"ingredients\": [...]}");
    int o = 0, t = 0;
    for (const auto& i : ing->as_list()) {
      if (i.is_string() && i.as_string() == "onion") {
        ++o;
      } else if (i.is_string() && i.as_string() == "tomato") {
        ++t;
      } else {
        Fail(source_, &i, std::string(what) + ": ingredients must be \"onion\" or \"tomato\"");
      }
    }
    int r = RecipeIndex(o, t);
    if (r < 0) Fail(source_, &v, std::string(what) + ": a recipe has 1 to 3 ingredients");
    return r;
  }

  void ParseOrders(const Value& doc) {
    Layout& L = layout_;
    if (const Value* v = doc.Find("start_all_orders"); v && !v->is_null()) {
      if (!v->is_list()) Fail(source_, v, "\"start_all_orders\" must be a list");
      for (const auto& o : v->as_list()) L.orders_.push_back(ParseRecipe(o, "start_all_orders"));
    }
    L.order_mask_ = 0;
    for (int r : L.orders_) L.order_mask_ |= 1u << r;
    if (L.orders_.empty()) L.order_mask_ = (1u << kNumRecipes) - 1;
    if (const Value* v = doc.Find("start_bonus_orders"); v && !v->is_null()) {
      if (!v->is_list()) Fail(source_, v, "\"start_bonus_orders\" must be a list");
      for (const auto& o : v->as_list()) {
        int r = ParseRecipe(o, "start_bonus_orders");
        if (!L.is_order(r))
          Fail(source_, &o, "start_bonus_orders: a bonus order must also be an order");
        if ((L.bonus_mask_ >> r) & 1u)
          Fail(source_, &o, "start_bonus_orders: duplicate bonus order");
        L.bonus_mask_ |= 1u << r;
        L.bonus_orders_.push_back(r);
      }
    }
    if (const Value* v = doc.Find("order_bonus"); v && !v->is_null()) {
      if (!v->is_number()) Fail(source_, v, "\"order_bonus\" must be a number");
      L.order_bonus_ = v->as_number();
    }
    if (const Value* v = doc.Find("old_dynamics"); v && !v->is_null()) {
      if (!v->is_bool()) Fail(source_, v, "\"old_dynamics\" must be True or False");
      L.old_dynamics_ = v->as_bool();
    }
    if (options_.old_dynamics) L.old_dynamics_ = *options_.old_dynamics;
    if (L.old_dynamics_)
      for (int r = 0; r < kNumRecipes; ++r)
        if (L.is_order(r) && kRecipeOnions[r] + kRecipeTomatoes[r] != 3)
          Fail(source_, doc.Find("start_all_orders") ? doc.Find("start_all_orders") : &doc,
               "old dynamics need every order to have exactly 3 ingredients" +
                   std::string(L.orders_.empty() ? " (an empty order list means all 9 recipes)"
                                                 : ""));
  }

  void ParseShaping(const Value* v) {
    if (!v || v->is_null()) return;
    if (!v->is_dict()) Fail(source_, v, "\"rew_shaping_params\" must be a dictionary or None");
    Shaping& s = layout_.shaping_;
    struct Key {
      const char* name;
      double* field;
      bool required;
    } keys[] = {{"PLACEMENT_IN_POT_REW", &s.placement_in_pot, true},
                {"DISH_PICKUP_REWARD", &s.dish_pickup, true},
                {"SOUP_PICKUP_REWARD", &s.soup_pickup, true},
                {"DISH_DISP_DISTANCE_REW", &s.dish_disp_distance, false},
                {"POT_DISTANCE_REW", &s.pot_distance, false},
                {"SOUP_DISTANCE_REW", &s.soup_distance, false}};
    for (const auto& [k, val] : v->as_dict()) {
      bool found = false;
      for (auto& key : keys)
        if (k == key.name) {
          if (!val.is_number())
            Fail(source_, &val, "rew_shaping_params." + k + " must be a number");
          *key.field = val.as_number();
          found = true;
        }
      if (!found) Fail(source_, &val, "rew_shaping_params: unknown key \"" + k + "\"");
    }
    for (auto& key : keys)
      if (key.required && !v->Find(key.name))
        Fail(source_, v, std::string("rew_shaping_params: missing key \"") + key.name + "\"");
  }

  void ParseRecipes(const Value& doc) {
    Layout& L = layout_;
    auto num = [&](const char* key) -> std::optional<double> {
      const Value* v = doc.Find(key);
      if (!v || v->is_null()) return std::nullopt;
      if (!v->is_number()) Fail(source_, v, std::string("\"") + key + "\" must be a number");
      return v->as_number();
    };
    auto integer = [&](const char* key) -> std::optional<int> {
      const Value* v = doc.Find(key);
      if (!v || v->is_null()) return std::nullopt;
      if (!v->is_int() || v->as_int() < 0 || v->as_int() > 100000)
        Fail(source_, v,
             std::string("\"") + key + "\" must be a whole number of ticks (0..100000)");
      return static_cast<int>(v->as_int());
    };
    auto list = [&](const char* key, bool want_int) -> std::vector<double> {
      std::vector<double> out;
      const Value* v = doc.Find(key);
      if (!v || v->is_null()) return out;
      if (!v->is_list()) Fail(source_, v, std::string("\"") + key + "\" must be a list");
      for (const auto& e : v->as_list()) {
        if (want_int ? !(e.is_int() && e.as_int() >= 0 && e.as_int() <= 100000) : !e.is_number())
          Fail(source_, &e,
               std::string("\"") + key + "\" entries must be " +
                   (want_int ? "whole numbers of ticks" : "numbers"));
        out.push_back(e.as_number());
      }
      if (L.orders_.empty() || out.size() != L.orders_.size())
        Fail(source_, v,
             std::string("\"") + key +
                 "\" needs a non-empty start_all_orders of the same length (" +
                 std::to_string(out.size()) + " entries, " + std::to_string(L.orders_.size()) +
                 " orders)");
      return out;
    };
    std::optional<double> delivery_reward = num("delivery_reward");
    std::optional<double> onion_value = num("onion_value"), tomato_value = num("tomato_value");
    std::optional<int> cook_time = integer("cook_time");
    std::optional<int> onion_time = integer("onion_time"), tomato_time = integer("tomato_time");
    if (const Value* v = doc.Find("max_num_ingredients");
        v && !v->is_null() && !(v->is_int() && v->as_int() == 3))
      Fail(source_, v, "\"max_num_ingredients\": only 3 is supported");
    if (const Value* v = doc.Find("num_items_for_soup"); v && !v->is_null() && !v->is_int())
      Fail(source_, v, "\"num_items_for_soup\" must be an integer");
    bool has_values = doc.Find("recipe_values") != nullptr;
    bool has_times = doc.Find("recipe_times") != nullptr;
    if (onion_time.has_value() != tomato_time.has_value())
      Fail(source_, &doc, "\"onion_time\" and \"tomato_time\" must be given together");
    if (onion_value.has_value() != tomato_value.has_value())
      Fail(source_, &doc, "\"onion_value\" and \"tomato_value\" must be given together");
    if ((delivery_reward.has_value() + has_values + onion_value.has_value()) > 1)
      Fail(source_, &doc,
           "\"delivery_reward\", \"recipe_values\" and onion/tomato values are mutually exclusive");
    if ((cook_time.has_value() + has_times + onion_time.has_value()) > 1)
      Fail(source_, &doc,
           "\"cook_time\", \"recipe_times\" and onion/tomato times are mutually exclusive");
    std::vector<double> values = list("recipe_values", false);
    std::vector<double> times = list("recipe_times", true);
    for (int r = 0; r < kNumRecipes; ++r) {
      int o = kRecipeOnions[r], t = kRecipeTomatoes[r];
      auto order_slot = [&]() {
        for (size_t k = 0; k < L.orders_.size(); ++k)
          if (L.orders_[k] == r) return static_cast<int>(k);
        return -1;
      };
      // Zero counts as unset (engine §3.2).
      double value = 20;
      if (delivery_reward && *delivery_reward != 0) {
        value = *delivery_reward;
      } else if (!values.empty() && order_slot() >= 0) {
        value = values[order_slot()];
      } else if (onion_value && *onion_value != 0 && *tomato_value != 0) {
        value = *tomato_value * t + *onion_value * o;
      }
      int time = 20;
      if (cook_time && *cook_time != 0) {
        time = *cook_time;
      } else if (!times.empty() && order_slot() >= 0) {
        time = static_cast<int>(times[order_slot()]);
      } else if (onion_time && *onion_time != 0 && *tomato_time != 0) {
        time = *onion_time * o + *tomato_time * t;
      }
      L.value_[r] = value;
      L.cook_time_[r] = time;
      L.order_value_[r] = !L.is_order(r) ? 0.0 : L.is_bonus(r) ? L.order_bonus_ * value : value;
    }
    for (int s = 0; s <= kNumRecipes; ++s)
      L.best_order_score_[s] = BestCompletionSearch(s, L.order_value_).score;
    if (onion_value && *onion_value != 0) L.phi_onion_value_ = *onion_value;
    if (tomato_value && *tomato_value != 0) L.phi_tomato_value_ = *tomato_value;

    // The recipe configuration as overcooked_ai records it.
    Value::Dict cfg;
    const Value* nis = doc.Find("num_items_for_soup");
    cfg.emplace_back("num_items_for_soup", nis && !nis->is_null() ? *nis : Value::Int(3));
    Value::List orders;
    if (const Value* v = doc.Find("start_all_orders"); v && v->is_list()) orders = v->as_list();
    cfg.emplace_back("all_orders", Value::MakeList(orders));
    for (const char* key :
         {"cook_time", "delivery_reward", "recipe_values", "recipe_times", "onion_value",
          "tomato_value", "onion_time", "tomato_time", "max_num_ingredients"})
      if (const Value* v = doc.Find(key)) cfg.emplace_back(key, *v);
    L.recipe_config_ = Value::MakeDict(std::move(cfg));
  }

  std::string source_;
  LayoutOptions options_;
  Layout layout_;
};

Value Layout::ShapingValue() const {
  Value::Dict d;
  d.emplace_back("PLACEMENT_IN_POT_REW", Value::Float(shaping_.placement_in_pot));
  d.emplace_back("DISH_PICKUP_REWARD", Value::Float(shaping_.dish_pickup));
  d.emplace_back("SOUP_PICKUP_REWARD", Value::Float(shaping_.soup_pickup));
  d.emplace_back("DISH_DISP_DISTANCE_REW", Value::Float(shaping_.dish_disp_distance));
  d.emplace_back("POT_DISTANCE_REW", Value::Float(shaping_.pot_distance));
  d.emplace_back("SOUP_DISTANCE_REW", Value::Float(shaping_.soup_distance));
  return Value::MakeDict(std::move(d));
}

Layout Layout::FromText(std::string_view text, std::string_view name, std::string_view source,
                        const LayoutOptions& options) {
  LayoutBuilder b(name, source, options);
  return b.Build(text);
}

Layout Layout::Load(std::string_view name_or_path, const LayoutOptions& options) {
  std::string arg(name_or_path);
  bool looks_like_path = arg.find('/') != std::string::npos || arg.ends_with(".layout");
  if (!looks_like_path) {
    if (const char* text = BundledLayoutText(arg))
      return FromText(text, arg, arg + ".layout", options);
  }
  std::ifstream in(arg, std::ios::binary);
  if (!in) {
    if (looks_like_path) throw InputError("cannot open layout file '" + arg + "'");
    std::string known;
    for (const auto& n : BundledLayoutNames()) known += (known.empty() ? "" : ", ") + n;
    throw InputError("layout '" + arg + "' not found; known layouts: " + known);
  }
  std::stringstream ss;
  ss << in.rdbuf();
  std::string stem = arg.substr(arg.find_last_of('/') + 1);
  if (stem.ends_with(".layout")) stem.resize(stem.size() - 7);
  return FromText(ss.str(), stem, arg, options);
}

}  // namespace goat::overcooked
