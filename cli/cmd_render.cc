// goat render: a saved game (server replay or human-data trial) to MP4 or PNG frames.
#include <cstdio>
#include <memory>
#include <string>

#include "cli/commands.h"
#include "cli/draw.h"

namespace goat::cli {

namespace {
struct RenderArgs {
  std::string replay;
  std::string out;
  int tile = 75;
  double fps = 0;  // 0: 1000 / tick_ms
  std::string sprite_dir;
};
}  // namespace

Runner RegisterRender(CLI::App& app) {
  auto args = std::make_shared<RenderArgs>();
  CLI::App* sub = app.add_subcommand(
      "render",
      "Draw a saved game with the browser's sprites: a server replay (data/replays/*.jsonl, one "
      "step per line) or a human-data trial line, to MP4 (H.264 if available, else MJPG AVI) or "
      "PNG frames");
  sub->add_option("--replay", args->replay, "replay file (JSON lines)")->required();
  sub->add_option("--out", args->out, "game.mp4, game.avi, or a folder for PNG frames (frames/)")->required();
  sub->add_option("--tile", args->tile, "pixels per cell (default 75; multiples of 15 are exact)")
      ->check(CLI::Range(15, 300));
  sub->add_option("--fps", args->fps, "video frame rate (default 1000 / tick_ms)")->check(CLI::Range(0.1, 240.0));
  sub->add_option("--sprites", args->sprite_dir, "sprite folder (default web_static/sprites)");
  return [args] {
    std::fprintf(stderr, "%s\n", RenderReplayFile(args->replay, args->out, args->tile, args->fps, args->sprite_dir).c_str());
    return 0;
  };
}

}  // namespace goat::cli
