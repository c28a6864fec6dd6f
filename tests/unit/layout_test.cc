#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include "game/check.h"
#include "game/overcooked.h"
#include "tests/support/data.h"

namespace goat::overcooked {
namespace {

using nlohmann::json;

TEST(Layouts, AllBundledLayoutsLoad) {
  auto names = BundledLayoutNames();
  EXPECT_EQ(names.size(), 55u);  // 49 overcooked_ai + 6 GAMMA
  for (const auto& n : names) {
    Layout L = Layout::Load(n);
    EXPECT_EQ(L.name(), n);
    EXPECT_GE(L.num_players(), 1);
    EXPECT_FALSE(L.pots().empty());
    ValidateState(L, L.start_state());
  }
}

TEST(Layouts, PaperLayouts) {
  Layout cc = Layout::Load("counter_circuit_o_1order");
  EXPECT_EQ(cc.width(), 8);
  EXPECT_EQ(cc.height(), 5);
  ASSERT_EQ(cc.pots().size(), 2u);
  EXPECT_EQ(cc.pots()[0], (Pos{3, 0}));
  EXPECT_EQ(cc.pots()[1], (Pos{4, 0}));
  int ooo = RecipeIndex(3, 0);
  EXPECT_TRUE(cc.is_order(ooo));
  EXPECT_EQ(cc.order_value(ooo), 20);
  EXPECT_EQ(cc.cook_time(ooo), 20);
  EXPECT_EQ(cc.order_value(RecipeIndex(2, 0)), 0);
  Layout msc = Layout::Load("diverse_counter_circuit_6x5", LayoutOptions{true});
  EXPECT_TRUE(msc.old_dynamics());
  EXPECT_EQ(msc.start_positions()[0], (Pos{2, 3}));
  EXPECT_EQ(msc.start_positions()[1], (Pos{3, 1}));
  EXPECT_TRUE(msc.is_order(RecipeIndex(0, 3)));
}

TEST(Layouts, RecipeValuesAndTimes) {
  Layout L = Layout::Load("counter_circuit");
  int ott = RecipeIndex(1, 2), ot = RecipeIndex(1, 1);
  EXPECT_EQ(L.value(ott), 13 * 2 + 21);
  EXPECT_EQ(L.cook_time(ott), 15 + 7 * 2);
  EXPECT_EQ(L.order_value(ot), 2 * (13 + 21));  // bonus order
  Layout t3 = Layout::Load("tutorial_3");
  EXPECT_TRUE(std::isinf(t3.order_bonus()));
  EXPECT_TRUE(t3.is_order(RecipeIndex(1, 0)));  // empty order list = every recipe
  EXPECT_TRUE(std::isinf(t3.order_value(RecipeIndex(1, 2))));
}

TEST(Layouts, GammaLayoutsMatchParsedCopies) {
  json parsed = json::parse(std::ifstream(testing::DataPath("parsed_layouts.json")));
  ASSERT_EQ(parsed.size(), 9u);
  auto positions = [](const std::vector<Pos>& ps) {
    json j = json::array();
    for (Pos p : ps) j.push_back({p.x, p.y});
    return j;
  };
  for (const auto& e : parsed) {
    Layout L = Layout::Load(e["layout_name"].get<std::string>());
    EXPECT_EQ(L.width(), e["width"]);
    EXPECT_EQ(L.height(), e["height"]);
    EXPECT_EQ(positions(L.start_positions()), e["start_positions"]);
    EXPECT_EQ(positions(L.pots()), e["pots"]);
    EXPECT_EQ(positions(L.onion_dispensers()), e["onion_dispensers"]);
    EXPECT_EQ(positions(L.tomato_dispensers()), e["tomato_dispensers"]);
    EXPECT_EQ(positions(L.dish_dispensers()), e["dish_dispensers"]);
    EXPECT_EQ(positions(L.serving()), e["serving"]);
    EXPECT_EQ(positions(L.counters()), e["counters"]) << e["layout_name"];
  }
}

TEST(Layouts, LoadByPathAndName) {
  std::string path = std::string(GOAT_SOURCE_DIR) + "/game/layouts/cramped_room.layout";
  Layout a = Layout::Load(path), b = Layout::Load("cramped_room");
  EXPECT_EQ(a.name(), "cramped_room");
  EXPECT_EQ(a.grid_rows(), b.grid_rows());
  try {
    Layout::Load("no_such_layout");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("not found; known layouts: asymmetric_advantages"),
              std::string::npos);
  }
  EXPECT_THROW(Layout::Load("/nonexistent/x.layout"), InputError);
}

TEST(Layouts, OldDynamicsRefusesShortOrders) {
  EXPECT_THROW(Layout::Load("counter_circuit_6x5_2pots_3orders", LayoutOptions{true}), InputError);
  EXPECT_THROW(Layout::Load("tutorial_3", LayoutOptions{true}), InputError);
  EXPECT_NO_THROW(Layout::Load("cramped_room", LayoutOptions{true}));
}

TEST(Layouts, StartStateFromFile) {
  Layout L = Layout::Load("tutorial_1");
  const State& s = L.start_state();
  ASSERT_EQ(s.num_objects, 1);
  EXPECT_EQ(s.objects[0].kind, ObjKind::kSoup);
  EXPECT_EQ(s.objects[0].num_ingredients, 2);
  EXPECT_EQ(s.objects[0].cooking_tick, -1);  // _cooking_tick is ignored
  EXPECT_EQ(s.players[0].dir, 3);            // [-1, 0] = WEST
}

}  // namespace
}  // namespace goat::overcooked
