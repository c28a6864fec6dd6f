// Malformed layout files, states and actions: each gives an InputError whose message names the
// problem, never a crash (this suite also runs under -DGOAT_SANITIZE=address,undefined).
#include <gtest/gtest.h>

#include "game/check.h"
#include "game/overcooked.h"
#include "game/rng.h"
#include "game/state_json.h"

namespace goat::overcooked {
namespace {

struct Bad {
  const char* name;
  std::string text;
  const char* expect;  // substring of the message
};

std::string G(const std::string& grid, const std::string& extra = "") {
  return "{\n    \"grid\": \"\"\"" + grid + "\"\"\",\n    \"start_bonus_orders\": []" + extra +
         "\n}";
}
const std::string kGrid =
    "XXPXX\n                O  2O\n                X1  X\n                XDXSX";
const std::string kOrders =
    ",\n    \"start_all_orders\": [{\"ingredients\": [\"onion\", \"onion\", \"onion\"]}]";

std::vector<Bad> BadLayouts() {
  return {
      {"empty file", "", "expected a value"},
      {"not a dict", "[1, 2]", "one dictionary literal"},
      {"unterminated dict", "{\"grid\": \"X\"", "unterminated object"},
      {"unterminated string", "{\"grid\": \"\"\"XX", "unterminated string"},
      {"missing grid", "{\"start_all_orders\": []}", "missing key \"grid\""},
      {"grid not a string", "{\"grid\": 5}", "\"grid\" must be a string"},
      {"grid empty", "{\"grid\": \"\"}", "empty"},
      {"unknown key", G(kGrid, ",\n    \"colour\": 3"), "unknown key \"colour\""},
      {"unknown symbol", G("XXPXX\nO  2O\nX1 QX\nXDXSX"), "unknown symbol 'Q'"},
      {"ragged rows", G("XXPXX\nO  2O\nX1 X\nXDXSX"), "all rows must have equal length"},
      {"edge spaces are stripped (left)", G("XXPXX\n   2O\nX1  X\nXDXSX"),
       "all rows must have equal length"},
      {"edge spaces are stripped (right)", G("XXPXX\nO  2 \nX1  X\nXDXSX"),
       "all rows must have equal length"},
      {"open border top", G("XX XX\nO  2O\nX1  X\nXDXSX"), "outer border"},
      {"open border bottom", G("XXPXX\nO  2O\nX1  X\nXD SX"), "outer border"},
      {"digit on border", G("XXPX1\nO  2O\nX   X\nXDXSX"), "outer border"},
      {"no players", G("XXPXX\nO   O\nX   X\nXDXSX"), "no player start positions"},
      {"duplicate player", G("XXPXX\nO 22O\nX1  X\nXDXSX"), "more than once"},
      {"player gap", G("XXPXX\nO  3O\nX1  X\nXDXSX"), "without gaps"},
      {"no pot", G("XXXXX\nO  2O\nX1  X\nXDXSX"), "no pot"},
      {"no dish dispenser", G("XXPXX\nO  2O\nX1  X\nXXXSX"), "no dish dispenser"},
      {"no serving", G("XXPXX\nO  2O\nX1  X\nXDXXX"), "no serving"},
      {"no ingredient dispenser", G("XXPXX\nX  2X\nX1  X\nXDXSX"), "no onion 'O' or tomato 'T'"},
      {"too many pots", G("XPPPPPX\nO  2  O\nX1    X\nXDXSXXX"), "at most 4"},
      {"orders not a list", G(kGrid, ",\n    \"start_all_orders\": 3"), "must be a list"},
      {"order not a dict", G(kGrid, ",\n    \"start_all_orders\": [\"onion\"]"),
       "an order must be"},
      {"order extra key",
       G(kGrid, ",\n    \"start_all_orders\": [{\"ingredients\": [\"onion\"], \"x\": 1}]"),
       "an order must be"},
      {"bad ingredient", G(kGrid, ",\n    \"start_all_orders\": [{\"ingredients\": [\"garlic\"]}]"),
       "\"onion\" or \"tomato\""},
      {"four ingredients",
       G(kGrid,
         ",\n    \"start_all_orders\": [{\"ingredients\": "
         "[\"onion\",\"onion\",\"onion\",\"onion\"]}]"),
       "1 to 3 ingredients"},
      {"empty recipe", G(kGrid, ",\n    \"start_all_orders\": [{\"ingredients\": []}]"),
       "1 to 3 ingredients"},
      {"bonus not an order",
       "{\"grid\": \"\"\"" + kGrid + "\"\"\"" + kOrders +
           ", \"start_bonus_orders\": [{\"ingredients\": [\"tomato\"]}]}",
       "must also be an order"},
      {"duplicate bonus",
       "{\"grid\": \"\"\"" + kGrid + "\"\"\"" + kOrders +
           ", \"start_bonus_orders\": [{\"ingredients\": [\"onion\",\"onion\",\"onion\"]}, "
           "{\"ingredients\": [\"onion\",\"onion\",\"onion\"]}]}",
       "duplicate bonus"},
      {"order_bonus string", G(kGrid, ",\n    \"order_bonus\": \"two\""),
       "\"order_bonus\" must be a number"},
      {"old_dynamics not bool", G(kGrid, ",\n    \"old_dynamics\": 1"), "True or False"},
      {"old dynamics with short order",
       G(kGrid,
         ",\n    \"old_dynamics\": True,\n    \"start_all_orders\": [{\"ingredients\": "
         "[\"onion\"]}]"),
       "exactly 3 ingredients"},
      {"shaping not a dict", G(kGrid, ",\n    \"rew_shaping_params\": [1]"), "dictionary or None"},
      {"shaping missing key",
       G(kGrid, ",\n    \"rew_shaping_params\": {\"PLACEMENT_IN_POT_REW\": 3}"),
       "missing key \"DISH_PICKUP_REWARD\""},
      {"shaping unknown key",
       G(kGrid,
         ",\n    \"rew_shaping_params\": {\"PLACEMENT_IN_POT_REW\": 3, \"DISH_PICKUP_REWARD\": 3, "
         "\"SOUP_PICKUP_REWARD\": 5, \"BONUS\": 1}"),
       "unknown key \"BONUS\""},
      {"shaping not a number",
       G(kGrid,
         ",\n    \"rew_shaping_params\": {\"PLACEMENT_IN_POT_REW\": \"3\", \"DISH_PICKUP_REWARD\": "
         "3, \"SOUP_PICKUP_REWARD\": 5}"),
       "must be a number"},
      {"onion_time alone", G(kGrid, ",\n    \"onion_time\": 5"), "given together"},
      {"onion_value alone", G(kGrid, ",\n    \"onion_value\": 5"), "given together"},
      {"two value sources",
       G(kGrid, ",\n    \"delivery_reward\": 5, \"onion_value\": 1, \"tomato_value\": 2"),
       "mutually exclusive"},
      {"two time sources",
       G(kGrid, ",\n    \"cook_time\": 5, \"onion_time\": 1, \"tomato_time\": 2"),
       "mutually exclusive"},
      {"recipe_values without orders", G(kGrid, ",\n    \"recipe_values\": [1]"),
       "non-empty start_all_orders"},
      {"recipe_values wrong length",
       "{\"grid\": \"\"\"" + kGrid + "\"\"\"" + kOrders + ", \"recipe_values\": [1, 2]}",
       "same length"},
      {"recipe_times not ints",
       "{\"grid\": \"\"\"" + kGrid + "\"\"\"" + kOrders + ", \"recipe_times\": [1.5]}",
       "whole numbers"},
      {"cook_time negative", G(kGrid, ",\n    \"cook_time\": -3"), "whole number of ticks"},
      {"cook_time float", G(kGrid, ",\n    \"cook_time\": 2.5"), "whole number of ticks"},
      {"max ingredients", G(kGrid, ",\n    \"max_num_ingredients\": 4"), "only 3"},
      {"num_items string", G(kGrid, ",\n    \"num_items_for_soup\": \"3\""), "must be an integer"},
      {"start_state not a dict", G(kGrid, ",\n    \"start_state\": 3"), "start_state"},
      {"start_state player on counter",
       G(kGrid,
         ",\n    \"start_state\": {\"players\": [{\"position\": [0, 0], \"orientation\": [0, -1], "
         "\"held_object\": None}, {\"position\": [3, 1], \"orientation\": [0, -1], "
         "\"held_object\": None}], \"objects\": []}"),
       "not a floor cell"},
      {"start_state one player",
       G(kGrid,
         ",\n    \"start_state\": {\"players\": [{\"position\": [1, 1], \"orientation\": [0, -1], "
         "\"held_object\": None}], \"objects\": []}"),
       "has 2 players"},
      {"bad python float", G(kGrid, ",\n    \"order_bonus\": float('lots')"), "is not a number"},
      {"stray text after", G(kGrid) + " extra", "unexpected text after"},
      {"duplicate key", "{\"grid\": \"X\", \"grid\": \"Y\"}", "duplicate key"},
      {"bad escape", "{\"grid\": \"\\q\"}", "invalid escape"},
      {"huge grid",
       G(std::string(40, 'X') + "\n" + "X1" + std::string(37, ' ') + "X\n" + std::string(40, 'X')),
       "at most 32"},
      {"binary junk", std::string("{\"grid\": \x01\x02\xff}"), "unexpected character"},
  };
}

TEST(Malformed, LayoutFilesGiveClearErrors) {
  auto cases = BadLayouts();
  EXPECT_GE(cases.size(), 50u);
  for (const auto& c : cases) {
    try {
      Layout::FromText(c.text, "bad", "bad.layout");
      ADD_FAILURE() << c.name << ": accepted";
    } catch (const InputError& e) {
      std::string msg = e.what();
      EXPECT_NE(msg.find(c.expect), std::string::npos) << c.name << ": message was: " << msg;
      EXPECT_EQ(msg.rfind("bad.layout", 0), 0u) << c.name << ": message names the file: " << msg;
    }
  }
}

TEST(Malformed, ErrorsNameTheLine) {
  try {
    Layout::FromText(
        "{\n  \"grid\": \"\"\"XXPXX\n  O  2O\n  X1  X\n  XDXSX\"\"\",\n  \"colour\": 1\n}", "bad",
        "bad.layout");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_STREQ(
        e.what(),
        "bad.layout:6: unknown key \"colour\" (known keys: grid, start_all_orders, "
        "start_bonus_orders, order_bonus, rew_shaping_params, old_dynamics, num_items_for_soup, "
        "start_state, cook_time, delivery_reward, recipe_values, recipe_times, onion_value, "
        "tomato_value, onion_time, tomato_time, max_num_ingredients)");
  }
}

const char* kPlayers =
    R"("players": [{"position": [1, 1], "orientation": [0, -1], "held_object": null}, {"position": [3, 1], "orientation": [0, -1], "held_object": null}])";

std::vector<Bad> BadStates() {
  std::string p = kPlayers;
  auto with_objects = [&](const std::string& objs) {
    return "{" + p + ", \"objects\": " + objs + "}";
  };
  auto with_player0 = [&](const std::string& p0) {
    return "{\"players\": [" + p0 +
           R"(, {"position": [3, 1], "orientation": [0, -1], "held_object": null}], "objects": []})";
  };
  return {
      {"not json", "{\"players\": [", "unexpected end of input"},
      {"not an object", "[]", "expected a JSON object"},
      {"missing players", "{\"objects\": []}", "missing key \"players\""},
      {"players not a list", "{\"players\": 3}", "expected a list"},
      {"one player",
       R"({"players": [{"position": [1, 1], "orientation": [0, -1], "held_object": null}]})",
       "has 2 players"},
      {"unknown key", "{" + p + ", \"score\": 3}", "unknown key \"score\""},
      {"player not object", R"({"players": [1, 2]})", "expected an object"},
      {"missing position", with_player0(R"({"orientation": [0, -1], "held_object": null})"),
       "missing key \"position\""},
      {"position short", with_player0(R"({"position": [1], "orientation": [0, -1]})"),
       "expected [x, y]"},
      {"position string", with_player0(R"({"position": ["1", 1], "orientation": [0, -1]})"),
       "expected an integer"},
      {"position outside", with_player0(R"({"position": [9, 1], "orientation": [0, -1]})"),
       "outside the 5x4 grid"},
      {"position negative", with_player0(R"({"position": [-1, 1], "orientation": [0, -1]})"),
       "out of range"},
      {"player on counter", with_player0(R"({"position": [0, 1], "orientation": [0, -1]})"),
       "not a floor cell"},
      {"players overlap", with_player0(R"({"position": [3, 1], "orientation": [0, -1]})"),
       "occupied by player 0"},
      {"bad orientation", with_player0(R"({"position": [1, 1], "orientation": [1, 1]})"),
       "orientation must be"},
      {"orientation range", with_player0(R"({"position": [1, 1], "orientation": [2, 0]})"),
       "out of range"},
      {"held elsewhere",
       with_player0(
           R"({"position": [1, 1], "orientation": [0, -1], "held_object": {"name": "onion", "position": [2, 1]}})"),
       "holder's"},
      {"held unknown",
       with_player0(
           R"({"position": [1, 1], "orientation": [0, -1], "held_object": {"name": "garlic", "position": [1, 1]}})"),
       "unknown object"},
      {"objects not list", with_objects("{}"), "expected a list"},
      {"object on floor", with_objects(R"([{"name": "onion", "position": [2, 2]}])"),
       "cannot lie at"},
      {"onion in pot", with_objects(R"([{"name": "onion", "position": [2, 0]}])"), "cannot lie at"},
      {"soup on dispenser",
       with_objects(R"([{"name": "soup", "position": [0, 1], "ingredients": ["onion"]}])"),
       "cannot lie at"},
      {"two objects",
       with_objects(
           R"([{"name": "dish", "position": [0, 0]}, {"name": "onion", "position": [0, 0]}])"),
       "two objects"},
      {"soup no ingredients", with_objects(R"([{"name": "soup", "position": [2, 0]}])"),
       "needs \"ingredients\""},
      {"soup empty", with_objects(R"([{"name": "soup", "position": [2, 0], "ingredients": []}])"),
       "1 to 3 ingredients"},
      {"soup four",
       with_objects(
           R"([{"name": "soup", "position": [2, 0], "ingredients": ["onion","onion","onion","onion"]}])"),
       "1 to 3 ingredients"},
      {"soup bad ingredient",
       with_objects(R"([{"name": "soup", "position": [2, 0], "ingredients": ["rice"]}])"),
       "\"onion\" or \"tomato\""},
      {"soup tick",
       with_objects(
           R"([{"name": "soup", "position": [2, 0], "ingredients": ["onion"], "cooking_tick": -5}])"),
       "out of range"},
      {"soup flag type",
       with_objects(
           R"([{"name": "soup", "position": [2, 0], "ingredients": ["onion"], "is_ready": 1}])"),
       "expected true or false"},
      {"ingredient elsewhere",
       with_objects(
           R"([{"name": "soup", "position": [2, 0], "_ingredients": [{"name": "onion", "position": [1, 0]}]}])"),
       "soup's position"},
      {"ingredient forms differ",
       with_objects(
           R"([{"name": "soup", "position": [2, 0], "ingredients": ["tomato"], "_ingredients": [{"name": "onion", "position": [2, 0]}]}])"),
       "differs"},
      {"legacy short",
       with_objects(R"([{"name": "soup", "position": [2, 0], "state": ["onion", 2]}])"),
       "expected [ingredient, count, time]"},
      {"object extra key",
       with_objects(R"([{"name": "dish", "position": [0, 0], "colour": "red"}])"),
       "unknown key \"colour\""},
      {"timestep negative", "{" + p + ", \"timestep\": -1}", "out of range"},
      {"timestep float", "{" + p + ", \"timestep\": 1.5}", "expected an integer"},
      {"orders malformed", "{" + p + ", \"all_orders\": [{\"ingredients\": \"onion\"}]}",
       "1 to 3 ingredients"},
  };
}

TEST(Malformed, StatesGiveClearErrors) {
  Layout L = Layout::Load("cramped_room");
  for (const auto& c : BadStates()) {
    try {
      StateFromJson(L, c.text, "state.json");
      ADD_FAILURE() << c.name << ": accepted";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(c.expect), std::string::npos)
          << c.name << ": " << e.what();
    }
  }
}

TEST(Malformed, JointActions) {
  Layout L = Layout::Load("cramped_room");
  EXPECT_THROW(ValidateJointAction(L, {0}), InputError);
  EXPECT_THROW(ValidateJointAction(L, {0, 1, 2}), InputError);
  EXPECT_THROW(ValidateJointAction(L, {0, 6}), InputError);
  EXPECT_THROW(ValidateJointAction(L, {-1, 0}), InputError);
  EXPECT_NO_THROW(ValidateJointAction(L, {5, 4}));
}

// Random byte-level mutations of a valid layout and a valid state: anything may be rejected, but
// only with an InputError.
TEST(Malformed, FuzzedInputsNeverCrash) {
  std::string layout_text = BundledLayoutText("counter_circuit");
  Layout L = Layout::Load("cramped_room");
  std::string state_text = StateToJson(L, L.start_state());
  Rng rng(7);
  const char alphabet[] = "XPODST 123\n\"'{}[](),:#\\.-0e\x00\xff";
  int accepted = 0;
  for (int round = 0; round < 3000; ++round) {
    std::string t = round % 2 ? layout_text : state_text;
    int edits = 1 + static_cast<int>(rng.Below(4));
    for (int e = 0; e < edits; ++e) {
      size_t at = rng.Below(static_cast<uint32_t>(t.size() + 1));
      switch (rng.Below(3)) {
        case 0:
          t.insert(t.begin() + at, alphabet[rng.Below(sizeof alphabet - 1)]);
          break;
        case 1:
          if (at < t.size()) t.erase(at, 1 + rng.Below(8));
          break;
        default:
          if (at < t.size()) t[at] = alphabet[rng.Below(sizeof alphabet - 1)];
      }
    }
    try {
      if (round % 2) {
        Layout::FromText(t, "fuzz", "fuzz.layout");
      } else {
        StateFromJson(L, t, "fuzz.json");
      }
      ++accepted;
    } catch (const InputError&) {
    }
  }
  EXPECT_GT(accepted, 0);  // some mutations are harmless (e.g. inside whitespace)
}

}  // namespace
}  // namespace goat::overcooked
