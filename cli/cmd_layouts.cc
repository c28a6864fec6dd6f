// goat layouts [show NAME]: list the bundled layouts or draw one.
#include <cstdio>
#include <string>

#include "cli/commands.h"
#include "game/check.h"
#include "game/overcooked.h"
#include "server/core/config.h"

namespace goat::cli {

namespace {

using namespace goat::overcooked;

std::string RecipeText(int r) {
  std::string s;
  for (int i = 0; i < kRecipeOnions[r]; ++i) s += s.empty() ? "onion" : "+onion";
  for (int i = 0; i < kRecipeTomatoes[r]; ++i) s += s.empty() ? "tomato" : "+tomato";
  return s;
}

int ListLayouts(bool json) {
  auto names = BundledLayoutNames();
  if (json) std::printf("[");
  bool first = true;
  for (const auto& name : names) {
    Layout L = Layout::Load(name);
    if (json) {
      std::printf("%s{\"name\":\"%s\",\"width\":%d,\"height\":%d,\"players\":%d,\"pots\":%zu}",
                  first ? "" : ",", name.c_str(), L.width(), L.height(), L.num_players(),
                  L.pots().size());
    } else {
      std::printf("%-38s %2dx%-2d  %d player%s  %zu pot%s  %s\n", name.c_str(), L.width(),
                  L.height(), L.num_players(), L.num_players() == 1 ? " " : "s", L.pots().size(),
                  L.pots().size() == 1 ? " " : "s",
                  L.tomato_dispensers().empty()  ? "onions"
                  : L.onion_dispensers().empty() ? "tomatoes"
                                                 : "onions+tomatoes");
    }
    first = false;
  }
  if (json) std::printf("]\n");
  return 0;
}

int ShowLayout(const std::string& name, bool old_dynamics) {
  LayoutOptions opts;
  if (old_dynamics) opts.old_dynamics = true;
  Layout L = Layout::Load(name, opts);
  std::vector<std::string> rows = L.grid_rows();
  const State& s = L.start_state();
  for (int i = 0; i < s.num_players; ++i)
    rows[s.players[i].y][s.players[i].x] = static_cast<char>('1' + i);
  std::printf("%s  (%dx%d, %d players, %s dynamics)\n", L.name().c_str(), L.width(), L.height(),
              L.num_players(), L.old_dynamics() ? "old" : "new");
  // What `goat serve` (its default config) plays: its offer's dynamics, else the file's; a
  // checkpoint partner always plays under the dynamics it was trained with.
  {
    const server::ServerConfig c = server::DefaultServerConfig();
    std::optional<bool> offer;
    bool offered = false;
    for (const auto& l : c.layouts)
      if (l.name == name) {
        offered = true;
        offer = l.old_dynamics;
      }
    const bool file_old = Layout::Load(name).old_dynamics();
    const bool serve_old = offer.value_or(file_old);
    std::printf("goat serve plays it with %s dynamics (%s): %s\n", serve_old ? "old" : "new",
                offered ? (offer ? "the server's default offer" : "the layout file's setting") : "the layout file's setting; not in the default lobby",
                serve_old ? "a full pot starts cooking by itself" : "press space at a full pot to start cooking");
    std::printf("a checkpoint partner is always played under the dynamics it was trained with\n\n");
  }
  for (const auto& r : rows) std::printf("    %s\n", r.c_str());
  std::printf("\n    X counter  P pot  O onions  T tomatoes  D dishes  S serving  1-9 players\n\n");
  std::printf("orders (value, cook time):\n");
  for (int r = 0; r < kNumRecipes; ++r) {
    if (!L.is_order(r)) continue;
    std::printf("    %-22s %g%s, %d ticks\n", RecipeText(r).c_str(), L.order_value(r),
                L.is_bonus(r) ? " (bonus)" : "", L.cook_time(r));
  }
  std::printf("shaping: placement in pot %g, dish pickup %g, soup pickup %g\n",
              L.shaping().placement_in_pot, L.shaping().dish_pickup, L.shaping().soup_pickup);
  return 0;
}

}  // namespace

Runner RegisterLayouts(CLI::App& app) {
  struct Args {
    bool json = false;
    std::string name;
    bool old_dynamics = false;
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand("layouts", "List the bundled Overcooked layouts");
  sub->add_flag("--json", args->json, "machine-readable list");
  CLI::App* show = sub->add_subcommand("show", "Draw a layout's grid and list its orders");
  show->add_option("name", args->name, "bundled layout name or path to a .layout file")->required();
  show->add_flag("--old-dynamics", args->old_dynamics, "build with the old cooking rules");
  return [args, show] {
    if (show->parsed()) return ShowLayout(args->name, args->old_dynamics);
    return ListLayouts(args->json);
  };
}

}  // namespace goat::cli
