#include "server/render/renderer.h"

#include <algorithm>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "game/check.h"
#include "server/core/game.h"

namespace goat::server {
namespace ov = goat::overcooked;

namespace {

constexpr int kUnscaled = 15;
const cv::Scalar kBackground(0, 101, 155);  // (155, 101, 0) RGB as BGR
const char* kDirNames[] = {"NORTH", "SOUTH", "EAST", "WEST"};

std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot read sprite file " + path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string StripPng(std::string s) {
  if (s.size() > 4 && s.compare(s.size() - 4, 4, ".png") == 0) s.resize(s.size() - 4);
  return s;
}

std::vector<std::string> OrderIngredients(int r) {
  std::vector<std::string> out;
  for (int j = 0; j < ov::kRecipeOnions[r]; ++j) out.push_back("onion");
  for (int j = 0; j < ov::kRecipeTomatoes[r]; ++j) out.push_back("tomato");
  return out;
}

std::string TitleKey(const std::string& key) { return TitleCase(key) + ": "; }

// Hershey simplex at a scale whose digit height is about `px` pixels (22 px at scale 1).
double FontScaleFor(int px) { return px / 22.0; }

}  // namespace

cv::Rect Renderer::Atlas::Find(const std::string& name) const {
  for (const auto& [n, r] : frames)
    if (n == name) return r;
  throw InputError("sprite frame '" + name + "' not found");
}

Renderer::Renderer(const std::string& dir) {
  auto load = [&](const std::string& name, Atlas& atlas) {
    const std::string base = dir + "/" + name;
    atlas.image = cv::imread(base + ".png", cv::IMREAD_UNCHANGED);
    if (atlas.image.empty()) throw InputError("cannot read sprite image " + base + ".png");
    if (atlas.image.channels() == 3) cv::cvtColor(atlas.image, atlas.image, cv::COLOR_BGR2BGRA);
    if (atlas.image.channels() == 1) cv::cvtColor(atlas.image, atlas.image, cv::COLOR_GRAY2BGRA);
    nlohmann::json meta = nlohmann::json::parse(ReadText(base + ".json"), nullptr, false);
    if (meta.is_discarded()) throw InputError(base + ".json: not valid JSON");
    auto add = [&](const std::string& key, const nlohmann::json& f) {
      cv::Rect r(f.at("x").get<int>(), f.at("y").get<int>(), f.at("w").get<int>(), f.at("h").get<int>());
      r &= cv::Rect(0, 0, atlas.image.cols, atlas.image.rows);  // four soup frames overhang
      atlas.frames.emplace_back(StripPng(key), r);
    };
    if (meta.contains("frames")) {
      for (const auto& [key, f] : meta["frames"].items()) add(key, f.at("frame"));
    } else {
      for (const auto& f : meta.at("textures").at(0).at("frames")) add(f.at("filename"), f.at("frame"));
    }
  };
  load("terrain", terrain_);
  load("chefs", chefs_);
  load("objects", objects_);
  load("soups", soups_);
}

void Renderer::Blit(cv::Mat& dst, const Atlas& atlas, const std::string& frame, int x, int y) const {
  const cv::Rect src = atlas.Find(frame);
  for (int r = 0; r < src.height; ++r) {
    const int dy = y + r;
    if (dy < 0 || dy >= dst.rows) continue;
    const cv::Vec4b* s = atlas.image.ptr<cv::Vec4b>(src.y + r) + src.x;
    cv::Vec3b* d = dst.ptr<cv::Vec3b>(dy);
    for (int c = 0; c < src.width; ++c) {
      const int dx = x + c;
      if (dx < 0 || dx >= dst.cols) continue;
      const int a = s[c][3];
      if (a == 0) continue;
      for (int k = 0; k < 3; ++k)
        d[dx][k] = static_cast<uchar>((s[c][k] * a + d[dx][k] * (255 - a) + 127) / 255);
    }
  }
}

std::string Renderer::SoupFrame(const std::string& status, int onions, int tomatoes) {
  return "soup_" + status + "_tomato_" + std::to_string(tomatoes) + "_onion_" + std::to_string(onions);
}

std::string Renderer::ChefBodyFrame(const ov::Player& p) {
  std::string dir = kDirNames[p.dir];
  switch (p.held.kind) {
    case ov::ObjKind::kNone: return dir;
    case ov::ObjKind::kOnion: return dir + "-onion";
    case ov::ObjKind::kTomato: return dir + "-tomato";
    case ov::ObjKind::kDish: return dir + "-dish";
    case ov::ObjKind::kSoup: return dir + (p.held.onions() > 0 ? "-soup-onion" : "-soup-tomato");
  }
  return dir;
}

cv::Mat Renderer::RenderGrid(const ov::Layout& L, const ov::State& s, int tile,
                             const std::vector<std::string>& hats, bool cooking_timers) const {
  cv::Mat grid(L.height() * kUnscaled, L.width() * kUnscaled, CV_8UC3, cv::Scalar(0, 0, 0));
  static const char* kTerrain[] = {"floor", "counter", "pot", "onions", "tomatoes", "dishes", "serve"};
  for (int y = 0; y < L.height(); ++y) {
    for (int x = 0; x < L.width(); ++x) {
      char c = L.grid_rows()[y][x];
      const char* name = c == 'X' ? kTerrain[1] : c == 'P' ? kTerrain[2] : c == 'O' ? kTerrain[3]
                       : c == 'T' ? kTerrain[4] : c == 'D' ? kTerrain[5] : c == 'S' ? kTerrain[6]
                                  : kTerrain[0];
      Blit(grid, terrain_, name, x * kUnscaled, y * kUnscaled);
    }
  }
  for (int i = 0; i < s.num_players; ++i) {
    const ov::Player& p = s.players[i];
    Blit(grid, chefs_, ChefBodyFrame(p), p.x * kUnscaled, p.y * kUnscaled);
    const std::string& hat = hats.empty() ? std::string("blue") : hats[i % hats.size()];
    Blit(grid, chefs_, std::string(kDirNames[p.dir]) + "-" + hat + "hat", p.x * kUnscaled, p.y * kUnscaled);
  }
  for (int i = 0; i < s.num_objects; ++i) {
    const ov::Object& o = s.objects[i];
    if (o.kind == ov::ObjKind::kSoup) {
      const bool on_pot = L.terrain(o.pos()) == ov::Terrain::kPot;
      const std::string status = on_pot ? (L.SoupReady(o) ? "cooked" : "idle") : "done";
      Blit(grid, soups_, SoupFrame(status, o.onions(), o.tomatoes()), o.x * kUnscaled, o.y * kUnscaled);
    } else {
      Blit(grid, objects_, ov::ObjName(o.kind), o.x * kUnscaled, o.y * kUnscaled);
    }
  }
  cv::Mat scaled;
  if (tile == kUnscaled) {
    scaled = grid;
  } else {
    const double f = static_cast<double>(tile) / kUnscaled;
    cv::resize(grid, scaled,
               cv::Size(static_cast<int>(grid.cols * f), static_cast<int>(grid.rows * f)), 0, 0,
               cv::INTER_NEAREST);
  }
  // Cooking numbers, drawn after scaling: centred, 0.9 of the free height from the top.
  const int font = cv::FONT_HERSHEY_SIMPLEX;
  const double fs = FontScaleFor(std::max(7, tile * 14 / 75));
  const int thick = tile >= 60 ? 2 : 1;
  for (int i = 0; i < s.num_objects; ++i) {
    const ov::Object& o = s.objects[i];
    if (!cooking_timers || o.kind != ov::ObjKind::kSoup || L.terrain(o.pos()) != ov::Terrain::kPot ||
        o.cooking_tick < 0)
      continue;
    const std::string text = std::to_string(o.cooking_tick);
    int base = 0;
    cv::Size sz = cv::getTextSize(text, font, fs, thick, &base);
    const int tx = o.x * tile + (tile - sz.width) / 2;
    const int ty = o.y * tile + static_cast<int>((tile - sz.height - base) * 0.9) + sz.height;
    cv::putText(scaled, text, cv::Point(tx, ty), font, fs, cv::Scalar(0, 0, 255), thick, cv::LINE_AA);
  }
  return scaled;
}

std::vector<HudLine> Renderer::DefaultHud(const ov::Layout& L, const ov::State& s, double score,
                                          double time_left) {
  std::vector<HudLine> hud;
  HudLine all{"all_orders", "", {}};
  if (L.orders().empty()) {
    for (int r = 0; r < ov::kNumRecipes; ++r) all.orders.push_back(OrderIngredients(r));
  } else {
    std::vector<int> o = L.orders();
    std::sort(o.begin(), o.end());
    for (int r : o) all.orders.push_back(OrderIngredients(r));
  }
  HudLine bonus{"bonus_orders", "", {}};
  std::vector<int> b = L.bonus_orders();
  std::sort(b.begin(), b.end());
  for (int r : b) bonus.orders.push_back(OrderIngredients(r));
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", score);
  hud.push_back(all);
  hud.push_back(bonus);
  hud.push_back({"time_left", std::to_string(static_cast<int>(std::ceil(time_left - 1e-9))), {}});
  hud.push_back({"score", buf, {}});
  hud.push_back({"timestep", std::to_string(s.timestep), {}});
  return hud;
}

cv::Mat Renderer::Render(const ov::Layout& L, const ov::State& s, int tile, std::vector<HudLine> hud,
                         const std::vector<std::string>& hats) const {
  cv::Mat grid = RenderGrid(L, s, tile, hats);
  static const std::vector<std::string> kOrder = {"all_orders", "bonus_orders", "time_left", "score",
                                                  "potential"};
  auto rank = [&](const HudLine& h) {
    auto it = std::find(kOrder.begin(), kOrder.end(), h.key);
    return std::make_pair(it == kOrder.end() ? 99999 : static_cast<int>(it - kOrder.begin()), h.key);
  };
  std::stable_sort(hud.begin(), hud.end(), [&](const HudLine& a, const HudLine& b) { return rank(a) < rank(b); });
  const int font_px = 10, interline = 10, margin = 10, order_px = 15, order_gap = 5;
  const int line_h = font_px + interline;
  const int hud_h = margin + static_cast<int>(hud.size()) * line_h + margin;
  cv::Mat out(hud_h + grid.rows, grid.cols, CV_8UC3, kBackground);
  grid.copyTo(out(cv::Rect(0, hud_h, grid.cols, grid.rows)));
  const int font = cv::FONT_HERSHEY_SIMPLEX;
  const double fs = FontScaleFor(9);
  for (size_t i = 0; i < hud.size(); ++i) {
    const HudLine& h = hud[i];
    const std::string text = TitleKey(h.key) + h.value;
    const int y = margin + static_cast<int>(i) * line_h;
    int base = 0;
    cv::Size sz = cv::getTextSize(text, font, fs, 1, &base);
    cv::putText(out, text, cv::Point(margin, y + font_px), font, fs, cv::Scalar(255, 255, 255), 1,
                cv::LINE_AA);
    int x = margin + sz.width + 3;
    for (const auto& ingredients : h.orders) {
      int onions = 0, tomatoes = 0;
      for (const auto& n : ingredients) (n == "onion" ? onions : tomatoes) += 1;
      cv::Mat icon(kUnscaled, kUnscaled, CV_8UC3, kBackground);
      Blit(icon, soups_, SoupFrame("done", onions, tomatoes), 0, 0);
      if (x + order_px > out.cols) break;
      cv::Mat scaled;
      cv::resize(icon, scaled, cv::Size(order_px, order_px), 0, 0, cv::INTER_NEAREST);
      scaled.copyTo(out(cv::Rect(x, y, order_px, order_px)));
      x += order_px + order_gap;
    }
  }
  return out;
}

}  // namespace goat::server
