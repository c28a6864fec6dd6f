// Targeted rules of the transition function (engine §5, §12) and the JSON forms.
#include <gtest/gtest.h>

#include "game/check.h"
#include "game/encodings.h"
#include "game/overcooked.h"
#include "game/state_json.h"
#include "tests/support/data.h"

namespace goat::overcooked {
namespace {

// cramped_room:  XXPXX / O  2O / X1  X / XDXSX
State Make(const Layout& L, const std::string& json) { return StateFromJson(L, json, "test"); }

std::string P(int x, int y, const char* dir, const char* held = "null") {
  return "{\"position\":[" + std::to_string(x) + "," + std::to_string(y) +
         "],\"orientation\":" + dir + ",\"held_object\":" + held + "}";
}
constexpr const char* N = "[0,-1]";
constexpr const char* S = "[0,1]";
constexpr const char* E = "[1,0]";
constexpr const char* W = "[-1,0]";

State Two(const Layout& L, const std::string& p0, const std::string& p1,
          const std::string& objects = "[]", int t = 0) {
  return Make(L, "{\"timestep\":" + std::to_string(t) + ",\"players\":[" + p0 + "," + p1 +
                     "],\"objects\":" + objects + "}");
}

State Do(const Layout& L, const State& s, uint8_t a0, uint8_t a1, StepResult* r = nullptr) {
  StepResult tmp;
  uint8_t a[2] = {a0, a1};
  return Step(L, s, a, r ? *r : tmp);
}

TEST(Engine, BlockedMoveTurnsInPlace) {
  Layout L = Layout::Load("cramped_room");
  State s = Do(L, L.start_state(), kWest, kStay);
  EXPECT_EQ(s.players[0].pos(), (Pos{1, 2}));
  EXPECT_EQ(s.players[0].dir, kWest);
  EXPECT_EQ(s.timestep, 1);
}

TEST(Engine, CollisionsRevertEveryoneButTurn) {
  Layout L = Layout::Load("cramped_room");
  State s = Two(L, P(1, 1, N), P(3, 1, N));
  State same_cell = Do(L, s, kEast, kWest);
  EXPECT_EQ(same_cell.players[0].pos(), (Pos{1, 1}));
  EXPECT_EQ(same_cell.players[1].pos(), (Pos{3, 1}));
  EXPECT_EQ(same_cell.players[0].dir, kEast);
  EXPECT_EQ(same_cell.players[1].dir, kWest);
  State adj = Two(L, P(1, 1, N), P(2, 1, N));
  State swap = Do(L, adj, kEast, kWest);
  EXPECT_EQ(swap.players[0].pos(), (Pos{1, 1}));
  EXPECT_EQ(swap.players[1].pos(), (Pos{2, 1}));
  State follow = Do(L, adj, kEast, kEast);
  EXPECT_EQ(follow.players[0].pos(), (Pos{2, 1}));
  EXPECT_EQ(follow.players[1].pos(), (Pos{3, 1}));
  State into_stayer = Do(L, adj, kEast, kStay);
  EXPECT_EQ(into_stayer.players[0].pos(), (Pos{1, 1}));
}

TEST(Engine, PottingStartingAndCookingNewDynamics) {
  Layout L = Layout::Load("cramped_room");
  State s = Two(L, P(2, 1, N, "{\"name\":\"onion\",\"position\":[2,1]}"), P(3, 2, S));
  StepResult r;
  State a = Do(L, s, kInteract, kStay, &r);
  ASSERT_EQ(a.num_objects, 1);
  EXPECT_EQ(a.objects[0].kind, ObjKind::kSoup);
  EXPECT_EQ(a.objects[0].num_ingredients, 1);
  EXPECT_EQ(a.objects[0].cooking_tick, -1);
  EXPECT_EQ(a.players[0].held.kind, ObjKind::kNone);
  EXPECT_EQ(r.shaped[0], 3);
  EXPECT_TRUE(r.events[0] & (1u << kPottingOnion));
  EXPECT_TRUE(r.events[0] & (1u << kViableOnionPotting));
  EXPECT_TRUE(r.events[0] & (1u << kOptimalOnionPotting));
  // Interacting with an empty hand starts cooking; the starting step already ticks (§12.9).
  State b = Do(L, a, kInteract, kStay, &r);
  EXPECT_EQ(b.objects[0].cooking_tick, 1);
  EXPECT_EQ(r.events[0], 0u);
  EXPECT_TRUE(L.SoupCooking(b.objects[0]));
  // A 1-onion soup is not an order here: it cooks for time(r) = 20 all the same.
  State c = b;
  for (int k = 0; k < 19; ++k) c = Do(L, c, kStay, kStay);
  EXPECT_TRUE(L.SoupReady(c.objects[0]));
  EXPECT_EQ(c.objects[0].cooking_tick, 20);
  State d = Do(L, c, kStay, kStay);
  EXPECT_EQ(d.objects[0].cooking_tick, 20);  // ready soups stop ticking
}

TEST(Engine, OldDynamicsAutoStartOnlyWithThree) {
  Layout L = Layout::Load("cramped_room", LayoutOptions{true});
  std::string pot2 =
      "[{\"name\":\"soup\",\"position\":[2,0],\"ingredients\":[\"onion\",\"onion\"],\"cooking_"
      "tick\":-1}]";
  State s = Two(L, P(2, 1, N), P(3, 2, S), pot2);
  State a = Do(L, s, kInteract, kStay);  // empty hand on a pot: nothing in old dynamics
  EXPECT_EQ(a.objects[0].cooking_tick, -1);
  State b = Two(L, P(2, 1, N, "{\"name\":\"onion\",\"position\":[2,1]}"), P(3, 2, S), pot2);
  State c = Do(L, b, kInteract, kStay);
  EXPECT_EQ(c.objects[0].num_ingredients, 3);
  EXPECT_EQ(c.objects[0].cooking_tick, 1);
}

TEST(Engine, DeliveringANonOrderSoupPaysNothingButFires) {
  Layout L = Layout::Load("cramped_room");
  // Serving tile (3,3) is south of (3,2).
  std::string soup =
      "{\"name\":\"soup\",\"position\":[3,2],\"ingredients\":[\"onion\"],\"cooking_tick\":20}";
  StepResult r;
  State s = Do(L, Two(L, P(1, 1, N), P(3, 2, S, soup.c_str())), kStay, kInteract, &r);
  EXPECT_EQ(r.sparse[1], 0);
  EXPECT_TRUE(r.events[1] & (1u << kSoupDelivery));
  EXPECT_EQ(s.players[1].held.kind, ObjKind::kNone);
  std::string good =
      "{\"name\":\"soup\",\"position\":[3,2],\"ingredients\":[\"onion\",\"onion\",\"onion\"],"
      "\"cooking_tick\":20}";
  Do(L, Two(L, P(1, 1, N), P(3, 2, S, good.c_str())), kStay, kInteract, &r);
  EXPECT_EQ(r.sparse[1], 20);
}

TEST(Engine, TomatoDispenserFiresNoEvent) {
  Layout L = Layout::Load("cramped_room_tomato");
  // Find a player facing a tomato dispenser by searching the floor.
  const State& s0 = L.start_state();
  bool tested = false;
  for (int y = 0; y < L.height() && !tested; ++y)
    for (int x = 0; x < L.width() && !tested; ++x)
      for (int d = 0; d < 4 && !tested; ++d) {
        if (!L.IsFloor(x, y) || !L.InBounds(x + kDx[d], y + kDy[d])) continue;
        if (L.terrain(Pos{static_cast<uint8_t>(x + kDx[d]), static_cast<uint8_t>(y + kDy[d])}) !=
            Terrain::kTomatoDispenser)
          continue;
        State s = s0;
        int other =
            s.players[1].pos() == Pos{static_cast<uint8_t>(x), static_cast<uint8_t>(y)} ? 0 : 1;
        s.players[1 - other].x = static_cast<uint8_t>(x);
        s.players[1 - other].y = static_cast<uint8_t>(y);
        s.players[1 - other].dir = static_cast<uint8_t>(d);
        if (s.players[0].pos() == s.players[1].pos()) continue;
        uint8_t a[2] = {kStay, kStay};
        a[1 - other] = kInteract;
        StepResult r;
        State n = Step(L, s, a, r);
        EXPECT_EQ(n.players[1 - other].held.kind, ObjKind::kTomato);
        EXPECT_EQ(r.events[0] | r.events[1], 0u);
        tested = true;
      }
  EXPECT_TRUE(tested);
}

TEST(Engine, BestCompletionVisitingOrder) {
  std::array<double, kNumRecipes> ones;
  ones.fill(1);
  EXPECT_EQ(BestCompletionSearch(kNoRecipe, ones).recipe, RecipeIndex(0, 1));  // t is visited first
  std::array<double, kNumRecipes> zero{};
  EXPECT_EQ(BestCompletionSearch(kNoRecipe, zero).recipe, kNoRecipe);
  EXPECT_EQ(BestCompletionSearch(RecipeIndex(1, 0), zero).recipe, RecipeIndex(1, 0));
  std::array<double, kNumRecipes> only{};
  only[RecipeIndex(3, 0)] = 5;
  BestCompletion b = BestCompletionSearch(RecipeIndex(1, 0), only);
  EXPECT_EQ(b.recipe, RecipeIndex(3, 0));
  EXPECT_EQ(b.score, 5);
  EXPECT_EQ(BestCompletionSearch(RecipeIndex(0, 1), only).score, 0);  // ooo is no superset of t
}

TEST(Engine, PythonSetOrderCheckValues) {
  // Engine Appendix A check values and two-pot orders.
  auto order = [](std::vector<Pos> in) {
    Pos out[4];
    int n = PythonSetOrder(in.data(), static_cast<int>(in.size()), out);
    return std::vector<Pos>(out, out + n);
  };
  EXPECT_EQ(order({{3, 0}, {4, 0}}), (std::vector<Pos>{{4, 0}, {3, 0}}));
  EXPECT_EQ(order({{3, 0}, {5, 0}}), (std::vector<Pos>{{5, 0}, {3, 0}}));
  EXPECT_EQ(order({{3, 0}, {4, 1}}), (std::vector<Pos>{{4, 1}, {3, 0}}));
  EXPECT_EQ(order({{2, 0}, {3, 0}}), (std::vector<Pos>{{2, 0}, {3, 0}}));
  EXPECT_EQ(order({{3, 0}, {2, 0}}), (std::vector<Pos>{{2, 0}, {3, 0}}));
  EXPECT_EQ(order({{4, 2}, {4, 3}}), (std::vector<Pos>{{4, 2}, {4, 3}}));
  EXPECT_EQ(order({{2, 3}, {2, 0}}), (std::vector<Pos>{{2, 3}, {2, 0}}));
  EXPECT_EQ(order({{2, 0}, {2, 3}}), (std::vector<Pos>{{2, 3}, {2, 0}}));
}

TEST(StateJson, PackageFormRoundTripsExactly) {
  // Every scenario state: write to_dict form, read it back, write again.
  auto recs = testing::ReadJsonLines(testing::DataPath("reference/transition_scenarios.jsonl.gz"));
  std::map<int, Layout> layouts;
  int n = 0;
  for (const auto& r : recs) {
    if (r["type"] == "layout") {
      layouts.emplace(r["layout_index"].get<int>(),
                      Layout::Load(r["layout_name"].get<std::string>(),
                                   LayoutOptions{r["old_dynamics"].get<bool>()}));
      continue;
    }
    const Layout& L = layouts.at(r["layout_index"].get<int>());
    State s = StateFromJson(L, r["state"].dump(), "scenario");
    std::string text = StateToJson(L, s, StateFormat::kPackage);
    State back = StateFromJson(L, text, "roundtrip");
    // to_dict carries cook_time, which reads back as an explicit cook time of the same value.
    for (int i = 0; i < back.num_objects; ++i) back.objects[i].has_explicit_cook_time = 0;
    for (int i = 0; i < back.num_players; ++i) back.players[i].held.has_explicit_cook_time = 0;
    State plain = s;
    for (int i = 0; i < plain.num_objects; ++i) plain.objects[i].has_explicit_cook_time = 0;
    for (int i = 0; i < plain.num_players; ++i) plain.players[i].held.has_explicit_cook_time = 0;
    EXPECT_TRUE(back == plain);
    EXPECT_EQ(StateToJson(L, back, StateFormat::kPackage), text);
    auto j = nlohmann::json::parse(text);
    EXPECT_TRUE(j.contains("bonus_orders") && j.contains("all_orders") && j.contains("timestep"));
    ++n;
  }
  EXPECT_EQ(n, 700);
}

TEST(StateJson, ToDictSchema) {
  Layout L = Layout::Load("tutorial_1");
  auto j = nlohmann::json::parse(StateToJson(L, L.start_state()));
  const auto& soup = j["objects"][0];
  EXPECT_EQ(soup["name"], "soup");
  EXPECT_EQ(soup["_ingredients"].size(), 2u);
  EXPECT_EQ(soup["_ingredients"][0]["position"], nlohmann::json({2, 2}));
  EXPECT_EQ(soup["cooking_tick"], -1);
  EXPECT_EQ(soup["_cooking_tick"], -1);
  EXPECT_EQ(soup["is_idle"], true);
  EXPECT_EQ(soup["cook_time"], -1);
  // Orders sorted by the canonical key: [o,t] before [o,t,t].
  EXPECT_EQ(j["all_orders"][0]["ingredients"], nlohmann::json({"onion", "tomato"}));
  EXPECT_EQ(j["all_orders"][1]["ingredients"], nlohmann::json({"onion", "tomato", "tomato"}));
  Layout t3 = Layout::Load("tutorial_3");
  EXPECT_EQ(nlohmann::json::parse(StateToJson(t3, t3.start_state()))["all_orders"].size(), 9u);
}

TEST(StateJson, ExplicitCookTimeIsDroppedByATransition) {
  Layout L = Layout::Load("cramped_room");
  State s = Two(L, P(1, 1, N), P(3, 1, N),
                "[{\"name\":\"soup\",\"position\":[2,0],\"ingredients\":[\"onion\"],\"cooking_"
                "tick\":5,\"cook_time\":5}]");
  EXPECT_TRUE(L.SoupReady(s.objects[0]));  // explicit cook time 5
  State n = Do(L, s, kStay, kStay);
  EXPECT_FALSE(n.objects[0].has_explicit_cook_time);
  EXPECT_TRUE(L.SoupCooking(n.objects[0]));
  EXPECT_EQ(n.objects[0].cooking_tick, 6);
}

}  // namespace
}  // namespace goat::overcooked
