// Reading a saved game for rendering: the server's per-step JSON lines (overcooked_ai human-data
// schema) or a human-data trial line (`states`, `scores`, `time_left` lists, as in
// data/human/*.jsonl); and writing it as MP4 (H.264 where the encoder exists, else MJPG AVI) or
// PNG frames.
#pragma once

#include <string>
#include <vector>

#include "game/overcooked.h"

namespace goat::server {

struct ReplayFrame {
  overcooked::State state;
  double score = 0;
  double time_left = 0;
};

struct Replay {
  std::shared_ptr<const overcooked::Layout> layout;
  int tick_ms = 150;
  std::vector<ReplayFrame> frames;  // every state, the final one included
};

// Throws InputError naming the line and field on bad input.
Replay ReadReplay(const std::string& path);

struct RenderOptions {
  int tile = 75;
  double fps = 0;  // 0: 1000 / tick_ms
  std::string sprite_dir;
};

// Renders to `out`: "*.mp4" / "*.avi" → video, anything else (e.g. "frames/") → PNG frames.
// Returns a one-line description of what was written.
std::string RenderReplay(const Replay& replay, const std::string& out, const RenderOptions& o);

}  // namespace goat::server
