#include "agents/scripted.h"

#include <cmath>

#include "game/check.h"
#include "game/encodings.h"
#include "game/motion.h"

namespace goat::agents {

using namespace goat::overcooked;

GreedyAgent::GreedyAgent(GreedyOptions options, std::string name)
    : o_(options), name_(std::move(name)) {}

void GreedyAgent::Reset(const Layout& layout, int seat) {
  GOAT_CHECK(seat >= 0 && seat < layout.num_players(), "seat out of range");
  layout_ = &layout;
  seat_ = seat;
  has_prev_ = false;
  const int poses = layout.planner().num_poses();
  dist_.assign(poses, -1);
  first_.assign(poses, kStay);
  queue_.assign(poses, 0);
}

void GreedyAgent::Search(int start, std::vector<int>& dist, std::vector<int>& first) const {
  const MotionPlanner& mp = layout_->planner();
  std::fill(dist.begin(), dist.end(), -1);
  int head = 0, tail = 0;
  dist[start] = 0;
  first[start] = kInteract;
  queue_[tail++] = start;
  while (head < tail) {
    int u = queue_[head++];
    for (int d = 0; d < 4; ++d) {
      int v = mp.Successor(u, d);
      if (dist[v] >= 0) continue;
      dist[v] = dist[u] + 1;
      first[v] = u == start ? d : first[u];
      queue_[tail++] = v;
    }
  }
}

void GreedyAgent::GoalsFor(const std::vector<Pos>& tiles, std::vector<int>& out) const {
  const MotionPlanner& mp = layout_->planner();
  for (Pos t : tiles)
    for (int d = 0; d < 4; ++d) {
      int ax = t.x + kDx[d], ay = t.y + kDy[d];
      if (layout_->IsFloor(ax, ay))
        out.push_back(
            mp.Pose(Pos{static_cast<uint8_t>(ax), static_cast<uint8_t>(ay)}, kOpposite[d]));
    }
}

std::vector<int> GreedyAgent::MotionGoals(const State& s) const {
  const Layout& L = *layout_;
  const Player& me = s.players[seat_];
  bool other_has_dish = false;
  for (int i = 0; i < s.num_players; ++i)
    if (i != seat_) other_has_dish |= s.players[i].held.kind == ObjKind::kDish;
  // Pot states (overcooked_ai's get_pot_states), pots row-major.
  std::vector<Pos> empty, ready, cooking, full_idle, one, two;
  std::vector<int> pot_recipe(L.pots().size(), kNoRecipe);
  for (size_t k = 0; k < L.pots().size(); ++k) {
    Pos p = L.pots()[k];
    int at = s.FindObject(p);
    if (at < 0) {
      empty.push_back(p);
      continue;
    }
    const Object& soup = s.objects[at];
    pot_recipe[k] = soup.recipe();
    if (L.SoupReady(soup)) {
      ready.push_back(p);
    } else if (L.SoupCooking(soup)) {
      cooking.push_back(p);
    } else if (soup.num_ingredients == 3) {
      full_idle.push_back(p);
    } else {
      (soup.num_ingredients == 1 ? one : two).push_back(p);
    }
  }
  // Partially full pots in the order of the Python set that holds them (engine Appendix A).
  std::vector<Pos> seq = one;
  seq.insert(seq.end(), two.begin(), two.end());
  Pos ordered[kMaxPots];
  int num_partial = PythonSetOrder(seq.data(), static_cast<int>(seq.size()), ordered);
  std::vector<Pos> partial(ordered, ordered + num_partial);

  // Does adding ingredient g to the pot at p keep it on the way to an order?
  auto keeps_order = [&](Pos p, ObjKind g) {
    int r = pot_recipe[L.pot_index(L.Cell(p))];
    int o = (r == kNoRecipe ? 0 : kRecipeOnions[r]) + (g == ObjKind::kOnion);
    int t = (r == kNoRecipe ? 0 : kRecipeTomatoes[r]) + (g == ObjKind::kTomato);
    int after = RecipeIndex(o, t);
    return after >= 0 && L.best_order_score(after) > 0;
  };
  auto fillable = [&](ObjKind g) {
    std::vector<Pos> all = partial, useful;
    all.insert(all.end(), empty.begin(), empty.end());
    for (Pos p : all)
      if (keeps_order(p, g)) useful.push_back(p);
    return useful.empty() ? all : useful;
  };

  std::vector<int> goals;
  const ObjKind h = me.held.kind;
  if (h == ObjKind::kNone) {
    bool nearly_ready = !ready.empty() || !cooking.empty();
    if (nearly_ready && !other_has_dish) {
      GoalsFor(L.dish_dispensers(), goals);
    } else if (!full_idle.empty()) {
      GoalsFor(full_idle, goals);  // start cooking (new dynamics)
    } else {
      // overcooked_ai fetches onions (it supports only a three-onion order); fetch the ingredient
      // some pot can use, onions first.
      bool onion_useful = false, tomato_useful = false;
      std::vector<Pos> all = partial;
      all.insert(all.end(), empty.begin(), empty.end());
      for (Pos p : all) {
        onion_useful |= keeps_order(p, ObjKind::kOnion);
        tomato_useful |= keeps_order(p, ObjKind::kTomato);
      }
      bool onions = !L.onion_dispensers().empty() &&
                    (onion_useful || !tomato_useful || L.tomato_dispensers().empty());
      GoalsFor(onions ? L.onion_dispensers() : L.tomato_dispensers(), goals);
    }
  } else if (h == ObjKind::kOnion || h == ObjKind::kTomato) {
    GoalsFor(fillable(h), goals);
  } else if (h == ObjKind::kDish) {
    std::vector<Pos> pots = ready;
    pots.insert(pots.end(), cooking.begin(), cooking.end());
    GoalsFor(pots, goals);
  } else {
    GoalsFor(L.serving(), goals);
  }
  return goals;
}

int GreedyAgent::Act(const State& s, Rng& rng) {
  GOAT_CHECK(layout_, "GreedyAgent::Act before Reset");
  const Layout& L = *layout_;
  const MotionPlanner& mp = L.planner();
  const Player& me = s.players[seat_];
  const int start = mp.Pose(me.pos(), me.dir);
  Search(start, dist_, first_);
  std::vector<int> goals;
  for (int g : MotionGoals(s))
    if (dist_[g] >= 0) goals.push_back(g);
  if (goals.empty()) {
    // Go to the closest feature (onion, tomato, pot, dish), as overcooked_ai does.
    std::vector<Pos> features = L.onion_dispensers();
    for (const auto* list : {&L.tomato_dispensers(), &L.pots(), &L.dish_dispensers()})
      features.insert(features.end(), list->begin(), list->end());
    MotionPlanner::Nearest n = mp.MinCost(start, features, L.width());
    if (n.cell >= 0) {
      GoalsFor(
          {Pos{static_cast<uint8_t>(n.cell % L.width()), static_cast<uint8_t>(n.cell / L.width())}},
          goals);
      std::vector<int> reachable;
      for (int g : goals)
        if (dist_[g] >= 0) reachable.push_back(g);
      goals = reachable;
    }
  }
  int action = kStay;
  int goal = -1;
  if (!goals.empty()) {
    if (o_.hl_boltzmann) {
      std::vector<double> w(goals.size());
      double total = 0;
      for (size_t k = 0; k < goals.size(); ++k)
        total += w[k] = std::exp(-(dist_[goals[k]] + 1) * o_.hl_temp);
      double u = rng.Uniform() * total;
      size_t k = 0;
      while (k + 1 < goals.size() && u >= w[k]) u -= w[k++];
      goal = goals[k];
    } else {
      for (int g : goals)
        if (goal < 0 || dist_[g] < dist_[goal]) goal = g;
    }
    action = first_[goal];
    if (o_.ll_boltzmann && mp.PoseCell(goal) == me.pos()) {
      // One step of look-ahead over all six actions, softmax over the resulting plan costs.
      std::vector<int> d2(dist_.size()), f2(dist_.size());
      double w[kNumActions], total = 0;
      for (int a = 0; a < kNumActions; ++a) {
        int next = a < 4 ? mp.Successor(start, a) : start;
        Search(next, d2, f2);
        double cost = d2[goal] < 0 ? 1e9 : d2[goal] + 1;
        total += w[a] = std::exp(-cost * o_.ll_temp);
      }
      double u = rng.Uniform() * total;
      action = 0;
      while (action + 1 < kNumActions && u >= w[action]) u -= w[action++];
    }
  }
  if (o_.auto_unstuck) {
    bool same = has_prev_;
    for (int i = 0; i < s.num_players && same; ++i)
      same =
          s.players[i].pos() == prev_.players[i].pos() && s.players[i].dir == prev_.players[i].dir;
    if (same) {
      // Stuck: a random action that would move this player if the others stayed.
      int options[kNumActions], num = 0;
      uint8_t joint[kMaxPlayers];
      for (int a = 0; a < kNumActions; ++a) {
        for (int i = 0; i < s.num_players; ++i) joint[i] = kStay;
        joint[seat_] = static_cast<uint8_t>(a);
        StepResult r;
        State next = Step(L, s, joint, r);
        bool moved = false;
        for (int i = 0; i < s.num_players; ++i)
          moved |= !(next.players[i].pos() == prev_.players[i].pos());
        if (moved) options[num++] = a;
      }
      action = num == 0 ? kStay : options[rng.Below(static_cast<uint32_t>(num))];
    }
    prev_ = s;
    has_prev_ = true;
  }
  return action;
}

}  // namespace goat::agents
