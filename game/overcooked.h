// The Overcooked engine: layouts, states and the transition function, behaving exactly like the
// Python overcooked_ai package (docs: ../spec/overcooked-engine.md, cited as "engine §n").
//
// Model/data split: a Layout is immutable and built once; a State is a small copyable value; Step
// is a pure function of (layout, state, joint action). The hot path (StepInPlace) neither
// allocates nor makes virtual calls.
#pragma once

#include <array>
#include <bit>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "game/literal.h"

namespace goat::overcooked {

constexpr int kMaxPlayers = 9;
constexpr int kMaxPots = 4;  // the set-order emulation of engine Appendix A holds up to 4 pots
constexpr int kMaxObjects = 128;
constexpr int kMaxSide = 32;  // bounds the per-pose distance tables
constexpr int kNumActions = 6;
constexpr int kNumRecipes = 9;
constexpr int kLosslessChannels = 26;
constexpr int kNumEvents = 25;
constexpr int kNoRecipe = 9;  // "EMPTY" in the best-completion search

enum Action : uint8_t { kNorth = 0, kSouth = 1, kEast = 2, kWest = 3, kStay = 4, kInteract = 5 };
inline constexpr std::array<const char*, kNumActions> kActionNames = {"NORTH", "SOUTH", "EAST",
                                                                      "WEST",  "STAY",  "INTERACT"};
// Direction d in N, S, E, W order (engine §1).
inline constexpr std::array<int, 4> kDx = {0, 0, 1, -1};
inline constexpr std::array<int, 4> kDy = {-1, 1, 0, 0};
inline constexpr std::array<int, 4> kOpposite = {1, 0, 3, 2};

enum class Terrain : uint8_t {
  kFloor,
  kCounter,
  kPot,
  kOnionDispenser,
  kTomatoDispenser,
  kDishDispenser,
  kServing
};

enum class ObjKind : uint8_t { kNone = 0, kOnion, kTomato, kDish, kSoup };
const char* ObjName(ObjKind k);

// Events in their canonical order (engine §5.4).
enum Event : uint8_t {
  kTomatoPickup,
  kUsefulTomatoPickup,
  kTomatoDrop,
  kUsefulTomatoDrop,
  kPottingTomato,
  kOnionPickup,
  kUsefulOnionPickup,
  kOnionDrop,
  kUsefulOnionDrop,
  kPottingOnion,
  kDishPickup,
  kUsefulDishPickup,
  kDishDrop,
  kUsefulDishDrop,
  kSoupPickup,
  kSoupDelivery,
  kSoupDrop,
  kOptimalOnionPotting,
  kOptimalTomatoPotting,
  kViableOnionPotting,
  kViableTomatoPotting,
  kCatastrophicOnionPotting,
  kCatastrophicTomatoPotting,
  kUselessOnionPotting,
  kUselessTomatoPotting,
};
extern const std::array<const char*, kNumEvents> kEventNames;

// Recipes are multisets of 1-3 onions/tomatoes, numbered in the canonical key order of engine
// §3.1: [o] [o,o] [o,o,o] [t] [t,t] [t,t,t] [o,t] [o,o,t] [o,t,t].
inline constexpr std::array<int, kNumRecipes> kRecipeOnions = {1, 2, 3, 0, 0, 0, 1, 2, 1};
inline constexpr std::array<int, kNumRecipes> kRecipeTomatoes = {0, 0, 0, 1, 2, 3, 1, 1, 2};
// Recipe index of (onions, tomatoes), or -1.
int RecipeIndex(int onions, int tomatoes);

struct Pos {
  uint8_t x = 0;
  uint8_t y = 0;
  friend bool operator==(Pos a, Pos b) { return a.x == b.x && a.y == b.y; }
};

// An object on a tile or in a hand. Trivial on purpose: a State holds an array of them and must
// not pay to construct unused slots.
struct Object {
  uint8_t x;
  uint8_t y;
  ObjKind kind;
  uint8_t num_ingredients;  // soups: 0..3
  uint8_t tomato_bits;      // soups: bit k set = k-th added ingredient is a tomato
  uint8_t has_explicit_cook_time;
  int32_t cooking_tick;        // soups: -1 = not started
  int32_t explicit_cook_time;  // only from loaded JSON; dropped by every transition (engine §4.4)

  static Object Item(ObjKind kind, Pos p) { return Object{p.x, p.y, kind, 0, 0, 0, -1, 0}; }
  Pos pos() const { return Pos{x, y}; }
  int tomatoes() const { return std::popcount(static_cast<unsigned>(tomato_bits)); }
  int onions() const { return num_ingredients - tomatoes(); }
  int recipe() const { return num_ingredients ? RecipeIndex(onions(), tomatoes()) : kNoRecipe; }
  void AddIngredient(ObjKind k) {
    if (k == ObjKind::kTomato) tomato_bits |= static_cast<uint8_t>(1u << num_ingredients);
    ++num_ingredients;
  }
};

struct Player {
  uint8_t x = 0;
  uint8_t y = 0;
  uint8_t dir = 0;  // 0..3, N S E W
  Object held{};    // kind kNone when empty-handed
  Pos pos() const { return Pos{x, y}; }
};

// A game state: timestep, players and the objects on tiles in insertion order (engine §4.1).
class State {
 public:
  State() = default;
  State(const State& o) { *this = o; }
  State& operator=(const State& o) {
    timestep = o.timestep;
    num_players = o.num_players;
    num_objects = o.num_objects;
    for (int i = 0; i < num_players; ++i) players[i] = o.players[i];
    for (int i = 0; i < num_objects; ++i) objects[i] = o.objects[i];
    return *this;
  }

  int FindObject(Pos p) const {
    for (int i = 0; i < num_objects; ++i)
      if (objects[i].x == p.x && objects[i].y == p.y) return i;
    return -1;
  }
  void RemoveObject(int i) {
    for (int k = i + 1; k < num_objects; ++k) objects[k - 1] = objects[k];
    --num_objects;
  }
  void AppendObject(const Object& o) { objects[num_objects++] = o; }

  int32_t timestep = 0;
  int num_players = 0;
  int num_objects = 0;
  std::array<Player, kMaxPlayers> players{};
  Object objects[kMaxObjects];
};

bool operator==(const State& a, const State& b);

struct Shaping {
  double placement_in_pot = 3;
  double dish_pickup = 3;
  double soup_pickup = 5;
  double dish_disp_distance = 0;  // recorded, never used (as in overcooked_ai)
  double pot_distance = 0;
  double soup_distance = 0;
};

// Overrides a caller may apply when building a layout (engine §2.3).
struct LayoutOptions {
  std::optional<bool> old_dynamics;
};

class MotionPlanner;

// An immutable kitchen: terrain, recipes, rewards, dynamics and precomputed distance tables.
class Layout {
 public:
  // Builds from the text of a `.layout` file; `source` names it in error messages.
  static Layout FromText(std::string_view text, std::string_view name, std::string_view source,
                         const LayoutOptions& options = {});
  // A bundled layout name (see BundledLayoutNames) or a path to a `.layout` file.
  static Layout Load(std::string_view name_or_path, const LayoutOptions& options = {});

  const std::string& name() const { return name_; }
  int width() const { return width_; }
  int height() const { return height_; }
  int num_cells() const { return width_ * height_; }
  int num_players() const { return static_cast<int>(start_positions_.size()); }
  int Cell(Pos p) const { return p.y * width_ + p.x; }
  Terrain terrain(Pos p) const { return terrain_[Cell(p)]; }
  Terrain terrain_at(int cell) const { return terrain_[cell]; }
  bool InBounds(int x, int y) const { return x >= 0 && y >= 0 && x < width_ && y < height_; }
  bool IsFloor(int x, int y) const {
    return InBounds(x, y) && terrain_[y * width_ + x] == Terrain::kFloor;
  }
  const std::vector<std::string>& grid_rows() const { return grid_rows_; }  // digits as spaces

  // Terrain positions, all row-major (engine §0).
  const std::vector<Pos>& counters() const { return counters_; }
  const std::vector<Pos>& pots() const { return pots_; }
  const std::vector<Pos>& onion_dispensers() const { return onion_dispensers_; }
  const std::vector<Pos>& tomato_dispensers() const { return tomato_dispensers_; }
  const std::vector<Pos>& dish_dispensers() const { return dish_dispensers_; }
  const std::vector<Pos>& serving() const { return serving_; }
  const std::vector<Pos>& start_positions() const { return start_positions_; }
  int pot_index(int cell) const { return pot_index_[cell]; }

  bool old_dynamics() const { return old_dynamics_; }
  const Shaping& shaping() const { return shaping_; }
  // Orders as written in the file, and bonus orders (recipe indices). An empty list of orders
  // means every recipe is an order.
  const std::vector<int>& orders() const { return orders_; }
  const std::vector<int>& bonus_orders() const { return bonus_orders_; }
  bool is_order(int r) const { return (order_mask_ >> r) & 1u; }
  bool is_bonus(int r) const { return (bonus_mask_ >> r) & 1u; }
  double order_bonus() const { return order_bonus_; }
  double value(int r) const { return value_[r]; }
  int cook_time(int r) const { return cook_time_[r]; }
  double order_value(int r) const { return r == kNoRecipe ? 0.0 : order_value_[r]; }
  // best(start, order_value).score of engine §3.4; start may be kNoRecipe.
  double best_order_score(int start) const { return best_order_score_[start]; }
  // The recipe configuration and resolved shaping dict as overcooked_ai reports them.
  const Value& recipe_config() const { return recipe_config_; }
  Value ShapingValue() const;
  // Ingredient values used by φ (engine §10).
  double phi_onion_value() const { return phi_onion_value_; }
  double phi_tomato_value() const { return phi_tomato_value_; }

  // The standard start state (engine §4.5).
  const State& start_state() const { return start_state_; }
  const MotionPlanner& planner() const { return *planner_; }

  // Cook time of a soup (explicit time from loaded JSON wins, engine §4.4).
  int SoupCookTime(const Object& s) const {
    return s.has_explicit_cook_time ? s.explicit_cook_time : cook_time_[s.recipe()];
  }
  bool SoupIdle(const Object& s) const { return s.cooking_tick < 0; }
  bool SoupReady(const Object& s) const {
    return s.cooking_tick >= 0 && s.cooking_tick >= SoupCookTime(s);
  }
  bool SoupCooking(const Object& s) const {
    return s.cooking_tick >= 0 && s.cooking_tick < SoupCookTime(s);
  }
  bool SoupFull(const Object& s) const { return s.cooking_tick >= 0 || s.num_ingredients == 3; }

 private:
  friend class LayoutBuilder;
  std::string name_;
  int width_ = 0;
  int height_ = 0;
  std::vector<std::string> grid_rows_;
  std::vector<Terrain> terrain_;
  std::vector<int8_t> pot_index_;
  std::vector<Pos> counters_, pots_, onion_dispensers_, tomato_dispensers_, dish_dispensers_,
      serving_, start_positions_;
  bool old_dynamics_ = false;
  Shaping shaping_;
  std::vector<int> orders_, bonus_orders_;
  uint32_t order_mask_ = 0;
  uint32_t bonus_mask_ = 0;
  double order_bonus_ = 2;
  std::array<double, kNumRecipes> value_{};
  std::array<int, kNumRecipes> cook_time_{};
  std::array<double, kNumRecipes> order_value_{};
  std::array<double, kNumRecipes + 1> best_order_score_{};
  double phi_onion_value_ = 21;
  double phi_tomato_value_ = 13;
  Value recipe_config_;
  State start_state_;
  std::shared_ptr<const MotionPlanner> planner_;
};

// Names of the layouts compiled into the library (game/layouts/), sorted.
std::vector<std::string> BundledLayoutNames();
// Text of a bundled layout, or nullptr.
const char* BundledLayoutText(std::string_view name);

// best(start, score) of engine §3.4 over per-recipe scores; returns the recipe (or `start`).
struct BestCompletion {
  int recipe;
  double score;
};
BestCompletion BestCompletionSearch(int start, const std::array<double, kNumRecipes>& score);

// The outcome of one transition (engine §5).
struct StepResult {
  std::array<double, kMaxPlayers> sparse{};
  std::array<double, kMaxPlayers> shaped{};
  std::array<uint32_t, kMaxPlayers> events{};  // bit e = Event e fired for that player
};

// Applies a joint action in place. Actions must be valid (0..5); use ValidateJointAction for
// untrusted input.
void StepInPlace(const Layout& layout, State& state, const uint8_t* joint_action,
                 StepResult& result);
// Pure form: returns the next state.
State Step(const Layout& layout, const State& state, const uint8_t* joint_action,
           StepResult& result);

// Throws InputError unless `actions` has one integer 0..5 per player.
void ValidateJointAction(const Layout& layout, const std::vector<int64_t>& actions);
// Throws InputError if the state cannot occur on this layout (wrong player count, players off
// the floor or overlapping, objects on impossible tiles, malformed soups).
void ValidateState(const Layout& layout, const State& state);

}  // namespace goat::overcooked
