// server/render: frame selection, the clipped soup frames, pixels against the atlases, replays
// to PNG frames and video.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <opencv2/imgcodecs.hpp>

#include "game/state_json.h"
#include "game/check.h"
#include "server/core/config.h"
#include "plot/plot.h"
#include "server/render/renderer.h"
#include "server/render/replay.h"

namespace goat::server {
namespace {

namespace ov = goat::overcooked;
namespace fs = std::filesystem;

std::string Sprites() { return std::string(GOAT_SOURCE_DIR) + "/web_static/sprites"; }

ov::State WithSoup(const ov::Layout& L, const std::string& soup_json) {
  std::string j = R"({"players":[{"position":[1,2],"orientation":[0,-1],"held_object":null},)"
                  R"({"position":[3,1],"orientation":[0,-1],"held_object":null}],"objects":[)" +
                  soup_json + R"(],"bonus_orders":[],"all_orders":[],"timestep":0})";
  return ov::StateFromJson(L, j, "test");
}

std::string Soup(int x, int y, int onions, int tomatoes, int tick) {
  std::string ings;
  for (int i = 0; i < onions + tomatoes; ++i) {
    if (i) ings += ",";
    ings += "{\"name\":\"" + std::string(i < onions ? "onion" : "tomato") + "\",\"position\":[" +
            std::to_string(x) + "," + std::to_string(y) + "]}";
  }
  return "{\"name\":\"soup\",\"position\":[" + std::to_string(x) + "," + std::to_string(y) +
         "],\"_ingredients\":[" + ings + "],\"cooking_tick\":" + std::to_string(tick) + "}";
}

TEST(Render, FrameNames) {
  EXPECT_EQ(Renderer::SoupFrame("idle", 3, 0), "soup_idle_tomato_0_onion_3");
  const ov::Layout L = ov::Layout::Load("cramped_room");
  ov::State s = L.start_state();
  const char* dirs[] = {"NORTH", "SOUTH", "EAST", "WEST"};
  for (int d = 0; d < 4; ++d) {
    ov::Player p = s.players[0];
    p.dir = static_cast<uint8_t>(d);
    EXPECT_EQ(Renderer::ChefBodyFrame(p), dirs[d]);
    p.held = ov::Object::Item(ov::ObjKind::kOnion, p.pos());
    EXPECT_EQ(Renderer::ChefBodyFrame(p), std::string(dirs[d]) + "-onion");
    p.held = ov::Object::Item(ov::ObjKind::kTomato, p.pos());
    EXPECT_EQ(Renderer::ChefBodyFrame(p), std::string(dirs[d]) + "-tomato");
    p.held = ov::Object::Item(ov::ObjKind::kDish, p.pos());
    EXPECT_EQ(Renderer::ChefBodyFrame(p), std::string(dirs[d]) + "-dish");
    p.held = ov::Object::Item(ov::ObjKind::kSoup, p.pos());
    p.held.AddIngredient(ov::ObjKind::kTomato);
    EXPECT_EQ(Renderer::ChefBodyFrame(p), std::string(dirs[d]) + "-soup-tomato");
    p.held.AddIngredient(ov::ObjKind::kOnion);  // mixed soups look like onion soup
    EXPECT_EQ(Renderer::ChefBodyFrame(p), std::string(dirs[d]) + "-soup-onion");
  }
}

// Every soup variant renders from its atlas rectangle, clipped frames included: the drawn tile
// equals the atlas pixels composited over the pot, row for row, at 15 px per tile.
TEST(Render, EverySoupFrameMatchesTheAtlasIncludingClippedOnes) {
  const ov::Layout L = ov::Layout::Load("cramped_room");  // pot at (2, 0)
  Renderer r(Sprites());
  cv::Mat atlas = cv::imread(Sprites() + "/soups.png", cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(atlas.empty());
  ASSERT_EQ(atlas.rows, 15);
  const cv::Mat grid0 = r.RenderGrid(L, L.start_state(), 15);
  int clipped = 0, checked = 0;
  for (const char* status : {"idle", "cooked", "done"}) {
    const std::string st = status;
    // idle and cooked soups sit in the pot (2, 0); a plated ("done") soup on the counter (1, 0).
    const int cx = st == "done" ? 1 : 2;
    const cv::Mat under_tile = grid0(cv::Rect(cx * 15, 0, 15, 15)).clone();
    for (int o = 0; o <= 3; ++o) {
      for (int t = 0; o + t <= 3; ++t) {
        if (o + t == 0) continue;
        if (st != "idle" && o + t != 3) continue;  // only full soups cook or get plated
        ov::State s = WithSoup(L, Soup(cx, 0, o, t, st == "idle" ? -1 : 20));
        cv::Mat tile = r.RenderGrid(L, s, 15, {"blue", "green"}, false)(cv::Rect(cx * 15, 0, 15, 15));
        std::ifstream in(Sprites() + "/soups.json");
        std::stringstream ss;
        ss << in.rdbuf();
        const std::string json = ss.str();
        const std::string name = Renderer::SoupFrame(st, o, t) + ".png";
        size_t at = json.find("\"" + name + "\"");
        ASSERT_NE(at, std::string::npos) << name;
        size_t fr = json.find("\"frame\"", at);
        auto num = [&](const char* key) {
          size_t k = json.find(std::string("\"") + key + "\"", fr);
          return std::stoi(json.substr(json.find(':', k) + 1));
        };
        int x = num("x"), y = num("y");
        const int rows = std::min(15, atlas.rows - y);
        clipped += rows < 15;
        for (int yy = 0; yy < 15; ++yy) {
          for (int xx = 0; xx < 15; ++xx) {
            cv::Vec3b under = under_tile.at<cv::Vec3b>(yy, xx);
            cv::Vec3b want = under;
            if (yy < rows) {
              cv::Vec4b px = atlas.at<cv::Vec4b>(y + yy, x + xx);
              for (int k = 0; k < 3; ++k)
                want[k] = static_cast<uchar>((px[k] * px[3] + under[k] * (255 - px[3]) + 127) / 255);
            }
            ASSERT_EQ(tile.at<cv::Vec3b>(yy, xx), want) << name << " at " << xx << "," << yy;
          }
        }
        ++checked;
      }
    }
  }
  EXPECT_EQ(checked, 9 + 4 + 4);
  EXPECT_EQ(clipped, 4);  // the four frames that start at y = 1
}

TEST(Render, ScalingIsNearestNeighbourAndHudIsAbove) {
  const ov::Layout L = ov::Layout::Load("counter_circuit_o_1order");
  Renderer r(Sprites());
  const ov::State& s = L.start_state();
  cv::Mat small = r.RenderGrid(L, s, 15);
  cv::Mat big = r.RenderGrid(L, s, 75);
  ASSERT_EQ(big.cols, small.cols * 5);
  for (int y = 0; y < big.rows; y += 7)
    for (int x = 0; x < big.cols; x += 7) ASSERT_EQ(big.at<cv::Vec3b>(y, x), small.at<cv::Vec3b>(y / 5, x / 5));
  cv::Mat full = r.Render(L, s, 75, Renderer::DefaultHud(L, s, 0, 60));
  EXPECT_EQ(full.cols, big.cols);
  const int hud = full.rows - big.rows;
  EXPECT_EQ(hud, 10 + 5 * 20 + 10);
  EXPECT_EQ(full.at<cv::Vec3b>(2, full.cols - 2), cv::Vec3b(0, 101, 155));
  EXPECT_EQ(cv::norm(full(cv::Rect(0, hud, big.cols, big.rows)), big, cv::NORM_INF), 0);
}

TEST(Render, ReplayToFramesAndVideo) {
  const std::string dir = testing::TempDir() + "/goat-render-test";
  fs::remove_all(dir);
  fs::create_directories(dir);
  // A 12-step replay in the server's format.
  const ov::Layout L = ov::Layout::Load("cramped_room");
  ov::State s = L.start_state();
  std::ofstream out(dir + "/game.jsonl");
  for (int t = 0; t < 12; ++t) {
    uint8_t ja[2] = {static_cast<uint8_t>(t % 6), 4};
    out << "{\"state\":" << ov::StateToJson(L, s) << ",\"joint_action\":[" << (t % 6 == 5 ? "\"interact\"" : t % 6 == 4 ? "[0,0]" : t % 6 == 0 ? "[0,-1]" : t % 6 == 1 ? "[0,1]" : t % 6 == 2 ? "[1,0]" : "[-1,0]")
        << ",[0,0]],\"reward\":0,\"score\":0,\"time_left\":" << (12 - t - 1) * 0.15
        << ",\"layout_name\":\"cramped_room\",\"tick_ms\":150}\n";
    ov::StepResult res;
    ov::StepInPlace(L, s, ja, res);
  }
  out.close();
  Replay r = ReadReplay(dir + "/game.jsonl");
  ASSERT_EQ(r.frames.size(), 13u);
  EXPECT_TRUE(r.frames.back().state == s);  // the final state comes from the engine
  RenderOptions o;
  o.sprite_dir = Sprites();
  o.tile = 45;
  RenderReplay(r, dir + "/frames", o);
  EXPECT_TRUE(fs::exists(dir + "/frames/frame_00012.png"));
  EXPECT_FALSE(fs::exists(dir + "/frames/frame_00013.png"));
  std::string what = RenderReplay(r, dir + "/game.mp4", o);
  const bool mp4 = fs::exists(dir + "/game.mp4"), avi = fs::exists(dir + "/game.avi");
  EXPECT_TRUE(mp4 || avi) << what;
  EXPECT_GT(fs::file_size(mp4 ? dir + "/game.mp4" : dir + "/game.avi"), 1000u);
  // Bad input names the line.
  std::ofstream bad(dir + "/bad.jsonl");
  bad << "{\"state\": {\"players\": []}, \"layout_name\": \"cramped_room\"}\n";
  bad.close();
  try {
    ReadReplay(dir + "/bad.jsonl");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.jsonl:1"), std::string::npos) << e.what();
  }
}

TEST(Plot, NiceTicksAreRoundAndLabelledWithTheirUnit) {
  using goat::plot::NiceTicks;
  const auto x = NiceTicks(12800, 2508800);  // env steps of a fast run
  EXPECT_DOUBLE_EQ(x.step, 500000);
  EXPECT_EQ(x.labels, (std::vector<std::string>{"0.5M", "1.0M", "1.5M", "2.0M", "2.5M"}));
  const auto y = NiceTicks(-5.53, 116);  // a return curve with its padding
  EXPECT_DOUBLE_EQ(y.step, 20);
  EXPECT_EQ(y.labels, (std::vector<std::string>{"0", "20", "40", "60", "80", "100"}));
  const auto loss = NiceTicks(-0.0122, -0.0014);
  EXPECT_EQ(loss.labels, (std::vector<std::string>{"-0.012", "-0.010", "-0.008", "-0.006", "-0.004", "-0.002"}));
  const auto k = NiceTicks(0, 40000, 4);
  EXPECT_EQ(k.labels, (std::vector<std::string>{"0", "10k", "20k", "30k", "40k"}));
  EXPECT_EQ(NiceTicks(-1, 1, 4).labels, (std::vector<std::string>{"-1.0", "-0.5", "0", "0.5", "1.0"}));
  EXPECT_NEAR(NiceTicks(3, 3).values.front(), 3, 1e-12);  // an empty range still gets ticks
  EXPECT_DEATH(NiceTicks(1, 0), "bad range");  // a caller bug, not input
}

}  // namespace
}  // namespace goat::server
