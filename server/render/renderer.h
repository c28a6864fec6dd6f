// Offline rendering with OpenCV (spec server-and-study §3.6): the browser's sprite atlases and
// frame rules, composed like overcooked_ai's StateVisualizer (15-px tiles: terrain, chefs and
// hats, objects; nearest-neighbour scaling; cooking numbers; HUD stacked above).
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "game/overcooked.h"

namespace goat::server {

struct HudLine {
  std::string key;  // all_orders, bonus_orders, time_left, score, ... (sorted as the spec says)
  std::string value;
  std::vector<std::vector<std::string>> orders;  // for *_orders: ingredient names per order
};

class Renderer {
 public:
  // Loads terrain/chefs/objects/soups atlases (.json + .png) from `sprite_dir`; throws InputError.
  explicit Renderer(const std::string& sprite_dir);
  // The board only, `tile` px per cell (a multiple of 15 is exact), BGR.
  cv::Mat RenderGrid(const overcooked::Layout& layout, const overcooked::State& state, int tile,
                     const std::vector<std::string>& hat_colors = {"blue", "green"},
                     bool cooking_timers = true) const;
  // Board plus HUD above it.
  cv::Mat Render(const overcooked::Layout& layout, const overcooked::State& state, int tile,
                 std::vector<HudLine> hud,
                 const std::vector<std::string>& hat_colors = {"blue", "green"}) const;
  // Standard HUD data of a state: orders, time left and score.
  static std::vector<HudLine> DefaultHud(const overcooked::Layout& layout,
                                         const overcooked::State& state, double score,
                                         double time_left);

  // Frame names (exposed for tests): chef body, object/soup frame at a cell.
  static std::string ChefBodyFrame(const overcooked::Player& p);
  static std::string SoupFrame(const std::string& status, int onions, int tomatoes);

 private:
  struct Atlas {
    cv::Mat image;  // BGRA
    std::vector<std::pair<std::string, cv::Rect>> frames;
    cv::Rect Find(const std::string& name) const;
  };
  void Blit(cv::Mat& dst, const Atlas& atlas, const std::string& frame, int x, int y) const;
  Atlas terrain_, chefs_, objects_, soups_;
};

}  // namespace goat::server
