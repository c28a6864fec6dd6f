// Scripted agents, the registry and headless evaluation.
#include <gtest/gtest.h>

#include "agents/agent.h"
#include "agents/eval.h"
#include "agents/reaching.h"
#include "agents/scripted.h"
#include "game/check.h"
#include "game/motion.h"
#include "game/state_json.h"

namespace goat::agents {
namespace {

using namespace goat::overcooked;

TEST(Greedy, GreedyPairDeliversOnCrampedRoom) {
  Layout L = Layout::Load("cramped_room");
  EvalResult r = Evaluate(L, "greedy", "greedy", EvalOptions{10, 400, 1, 2});
  ASSERT_EQ(r.orders.size(), 1u);
  Summary s = Summarize(r.orders[0].deliveries);
  EXPECT_GE(s.mean, 6.0) << "greedy pairs deliver several soups per episode";
  for (double d : r.orders[0].deliveries) EXPECT_GE(d, 3);
  EXPECT_EQ(Summarize(r.orders[0].returns).mean, 20 * s.mean);
}

TEST(Greedy, WorksOnBothPaperLayouts) {
  for (const char* name : {"counter_circuit_o_1order", "diverse_counter_circuit_6x5"}) {
    Layout L = Layout::Load(name, LayoutOptions{true});
    // Like overcooked_ai's model, the greedy agent plans through its partner, so two of them can
    // livelock in a narrow corridor; with a partner that moves (random) it cooks and delivers on
    // both layouts, including the two-order Multi-Strategy Counter.
    EvalResult r = Evaluate(L, "greedy", "random", EvalOptions{8, 400, 3, 1});
    for (const auto& o : r.orders)
      EXPECT_GE(Summarize(o.deliveries).mean, 0.5) << name << " " << o.seat0;
  }
}

TEST(Greedy, EvaluationIsDeterministicAndThreadIndependent) {
  Layout L = Layout::Load("cramped_room");
  auto a = Evaluate(L, "greedy:hl_boltzmann=1,hl_temp=0.5", "random", EvalOptions{6, 200, 9, 1});
  auto b = Evaluate(L, "greedy:hl_boltzmann=1,hl_temp=0.5", "random", EvalOptions{6, 200, 9, 2});
  ASSERT_EQ(a.orders.size(), 2u);
  for (int k = 0; k < 2; ++k) {
    EXPECT_EQ(a.orders[k].returns, b.orders[k].returns);
    EXPECT_EQ(a.orders[k].deliveries, b.orders[k].deliveries);
  }
  EXPECT_EQ(a.orders[1].seat0, "random");
  auto c = Evaluate(L, "random", "random", EvalOptions{6, 200, 10, 1});
  auto d = Evaluate(L, "random", "random", EvalOptions{6, 200, 11, 1});
  EXPECT_EQ(c.orders.size(), 1u);
  (void)d;
}

State Make(const Layout& L, const std::string& json) { return StateFromJson(L, json, "test"); }

// cramped_room: XXPXX / O  2O / X1  X / XDXSX; pot (2,0), onions (0,1) (4,1), dish (1,3), serve
// (3,3).
TEST(Greedy, PicksTheTaskOfOvercookedAi) {
  Layout L = Layout::Load("cramped_room");
  GreedyAgent g;
  g.Reset(L, 0);
  Rng rng(1);
  auto act = [&](const std::string& p0held, const std::string& objects,
                 const std::string& p1held = "null") {
    g.Reset(L, 0);
    State s =
        Make(L, R"({"players": [{"position": [2, 1], "orientation": [0, 1], "held_object": )" +
                    p0held + R"(}, {"position": [3, 2], "orientation": [0, 1], "held_object": )" +
                    p1held + R"(}], "objects": )" + objects + "}");
    return g.Act(s, rng);
  };
  // Empty-handed, nothing cooking: fetch an onion (dispensers at (0,1) and (4,1), both 2 moves +
  // turn).
  int a = act("null", "[]");
  EXPECT_TRUE(a == kWest || a == kEast) << a;
  // Holding an onion next to the pot, facing away: turn north to face it.
  EXPECT_EQ(act(R"({"name": "onion", "position": [2, 1]})", "[]"), kNorth);
  // A cooking soup and the partner has no dish: fetch a dish (dispenser (1,3), from (1,2) facing
  // south).
  std::string cooking =
      R"([{"name": "soup", "position": [2, 0], "ingredients": ["onion", "onion", "onion"], "cooking_tick": 3}])";
  EXPECT_EQ(act("null", cooking), kWest);
  // ... unless the partner holds one: then onions again.
  int b = act("null", cooking, R"({"name": "dish", "position": [3, 2]})");
  EXPECT_TRUE(b == kWest || b == kEast) << b;
  // A full idle pot (new dynamics): start it, i.e. face north and interact.
  std::string full =
      R"([{"name": "soup", "position": [2, 0], "ingredients": ["onion", "onion", "onion"], "cooking_tick": -1}])";
  EXPECT_EQ(act("null", full), kNorth);
  // Holding a soup: go to the serving tile (3,3) via (3,1)→ no: via (2,2)… first move is toward it.
  int c = act(
      R"({"name": "soup", "position": [2, 1], "ingredients": ["onion", "onion", "onion"], "cooking_tick": 20})",
      "[]");
  EXPECT_TRUE(c == kSouth || c == kEast) << c;
  // Already facing the pot with an onion: interact.
  g.Reset(L, 0);
  State s = Make(
      L,
      R"({"players": [{"position": [2, 1], "orientation": [0, -1], "held_object": {"name": "onion", "position": [2, 1]}}, {"position": [3, 2], "orientation": [0, 1], "held_object": null}], "objects": []})");
  EXPECT_EQ(g.Act(s, rng), kInteract);
}

TEST(Greedy, UnsticksWhenPosesRepeat) {
  Layout L = Layout::Load("cramped_room");
  GreedyAgent g;
  g.Reset(L, 0);
  Rng rng(2);
  State s = L.start_state();
  int first = g.Act(s, rng);
  (void)first;
  // Same poses again (as if both were blocked): the agent now takes an action that moves it.
  for (int k = 0; k < 20; ++k) {
    int a = g.Act(s, rng);
    uint8_t joint[2] = {static_cast<uint8_t>(a), kStay};
    StepResult r;
    State n = Step(L, s, joint, r);
    EXPECT_FALSE(n.players[0].pos() == s.players[0].pos()) << "action " << a;
  }
}

TEST(Registry, BuildsByNameAndRefusesBadSpecs) {
  EXPECT_EQ(MakeAgent("random")->name(), "random");
  EXPECT_EQ(MakeAgent("stay")->name(), "stay");
  EXPECT_EQ(MakeAgent("greedy:ll_boltzmann=1,ll_temp=3")->name(),
            "greedy:ll_boltzmann=1,ll_temp=3");
  for (const char* bad : {"nobody", "greedy:speed=3", "greedy:hl_temp=x", "greedy:hl_temp",
                          "stay:x=1", "greedy:hl_temp=-1", ""}) {
    try {
      MakeAgent(bad);
      ADD_FAILURE() << bad;
    } catch (const InputError& e) {
      EXPECT_FALSE(std::string(e.what()).empty());
    }
  }
  try {
    MakeAgent("nobody");
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("known agents: random, stay, greedy"), std::string::npos);
  }
  for (int id = 1; id <= 11; ++id)
    EXPECT_EQ(MakeReachingAgent("H" + std::to_string(id))->name(), "H" + std::to_string(id));
  for (const char* bad : {"H0", "H12", "h1", "H", "Hx", "greedy"})
    EXPECT_THROW(MakeReachingAgent(bad), InputError);
  int reaching = 0;
  for (const auto& a : ListAgents()) reaching += a.game == "reaching";
  EXPECT_EQ(reaching, 11);
  Layout one = Layout::Load("cramped_room_single");
  EXPECT_THROW(Evaluate(one, "stay", "stay", EvalOptions{}), InputError);
}

}  // namespace
}  // namespace goat::agents
