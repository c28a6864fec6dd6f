#include "server/render/replay.h"

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "game/action_json.h"
#include "game/check.h"
#include "game/literal.h"
#include "game/state_json.h"
#include "server/core/config.h"
#include "server/render/renderer.h"

namespace goat::server {
namespace ov = goat::overcooked;

namespace {

const Value& Need(const Value& row, const char* key, const std::string& where) {
  const Value* v = row.Find(key);
  if (!v) throw InputError(where + ": missing field '" + key + "'");
  return *v;
}

double Number(const Value& v, const std::string& where) {
  if (!v.is_number()) throw InputError(where + ": expected a number");
  return v.as_number();
}

std::shared_ptr<const ov::Layout> LayoutOf(const Value& row, const std::string& where) {
  const Value* name = row.Find("engine_layout_name");
  if (!name) name = row.Find("layout_name");
  if (!name || !name->is_string()) throw InputError(where + ": missing field 'layout_name'");
  if (!ov::BundledLayoutText(name->as_string()))
    throw InputError(where + ": layout '" + name->as_string() + "' is not a bundled layout");
  ov::LayoutOptions lo;
  const Value* od = row.Find("old_dynamics");
  if (!od)
    if (const Value* rc = row.Find("replay_check")) od = rc->Find("old_dynamics");
  if (od && od->is_bool()) lo.old_dynamics = od->as_bool();
  return std::make_shared<const ov::Layout>(ov::Layout::Load(name->as_string(), lo));
}

ov::State StateOf(const ov::Layout& L, const Value& v, const std::string& where) {
  try {
    if (v.is_string()) return ov::StateFromJson(L, v.as_string(), where);
    return ov::StateFromValue(L, v);
  } catch (const InputError& e) {
    throw InputError(where + ": " + e.what());
  }
}

}  // namespace

Replay ReadReplay(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot read replay " + path);
  Replay r;
  std::string line;
  int n = 0;
  std::vector<uint8_t> last_joint;
  ov::State last;
  double last_score = 0, last_time_left = 0;
  bool per_step = false;
  while (std::getline(in, line)) {
    ++n;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = path + ":" + std::to_string(n);
    Value row;
    try {
      row = ParseLiteral(line, Syntax::kJson, path);
    } catch (const InputError& e) {
      // The parser saw one line: report "<path>:<line>:<column>: ..." of the file.
      const std::string m = e.what(), prefix = path + ":1:";
      throw InputError(m.rfind(prefix, 0) == 0 ? where + ":" + m.substr(prefix.size()) : where + ": " + m);
    }
    if (!row.is_dict()) throw InputError(where + ": expected a JSON object per line");
    if (row.Find("game_over") && !row.Find("state")) continue;  // the server's end-of-game line
    if (!r.layout) r.layout = LayoutOf(row, where);
    if (const Value* t = row.Find("tick_ms"); t && t->is_int()) r.tick_ms = static_cast<int>(t->as_int());
    if (const Value* states = row.Find("states")) {
      // A human-data trial: parallel lists.
      if (!states->is_list()) throw InputError(where + ": 'states' must be a list");
      const auto& S = states->as_list();
      const Value* scores = row.Find("scores");
      const Value* tl = row.Find("time_left");
      for (size_t i = 0; i < S.size(); ++i) {
        ReplayFrame f;
        f.state = StateOf(*r.layout, S[i], where + " states[" + std::to_string(i) + "]");
        if (scores && scores->is_list() && i < scores->as_list().size())
          f.score = Number(scores->as_list()[i], where + " scores");
        if (tl && tl->is_list() && i < tl->as_list().size())
          f.time_left = Number(tl->as_list()[i], where + " time_left");
        r.frames.push_back(std::move(f));
      }
      continue;
    }
    per_step = true;
    ReplayFrame f;
    f.state = StateOf(*r.layout, Need(row, "state", where), where + " state");
    f.score = last_score;  // the score before this step
    const double step_s = r.tick_ms / 1000.0;
    f.time_left = Number(Need(row, "time_left", where), where + " time_left") + step_s;
    r.frames.push_back(f);
    last = f.state;
    last_score = Number(Need(row, "score", where), where + " score");
    last_time_left = f.time_left - step_s;
    const Value* codes = row.Find("joint_action_codes");
    const Value& ja = codes ? *codes : Need(row, "joint_action", where);
    last_joint = ov::JointActionFromValue(ja, r.layout->num_players(), where + " joint_action");
  }
  if (r.frames.empty()) throw InputError(path + ": no steps");
  if (per_step) {
    // The state after the last step, from the engine.
    ov::StepResult res;
    ReplayFrame f;
    f.state = ov::Step(*r.layout, last, last_joint.data(), res);
    f.score = last_score;
    f.time_left = last_time_left;
    r.frames.push_back(f);
  }
  return r;
}

std::string RenderReplay(const Replay& replay, const std::string& out, const RenderOptions& o) {
  namespace fs = std::filesystem;
  const std::string sprites = o.sprite_dir.empty() ? FindStaticDir() + "/sprites" : o.sprite_dir;
  Renderer renderer(sprites);
  const ov::Layout& L = *replay.layout;
  auto frame = [&](const ReplayFrame& f) {
    cv::Mat img = renderer.Render(L, f.state, o.tile, Renderer::DefaultHud(L, f.state, f.score, f.time_left));
    // Even sizes for 4:2:0 video encoders.
    if (img.cols % 2 || img.rows % 2) {
      cv::Mat padded;
      cv::copyMakeBorder(img, padded, 0, img.rows % 2, 0, img.cols % 2, cv::BORDER_CONSTANT,
                         cv::Scalar(0, 101, 155));
      img = padded;
    }
    return img;
  };
  const double fps = o.fps > 0 ? o.fps : 1000.0 / replay.tick_ms;
  auto ends = [&](const char* ext) {
    const size_t k = std::strlen(ext);
    return out.size() >= k && out.compare(out.size() - k, k, ext) == 0;
  };
  if (ends(".mp4") || ends(".avi")) {
    cv::Mat first = frame(replay.frames[0]);
    std::string path = out;
    cv::VideoWriter writer;
    std::string codec;
    if (ends(".mp4")) {
      for (const char* cc : {"avc1", "H264", "X264"}) {
        if (writer.open(path, cv::VideoWriter::fourcc(cc[0], cc[1], cc[2], cc[3]), fps, first.size())) {
          codec = std::string("H.264 (") + cc + ")";
          break;
        }
      }
      if (!writer.isOpened()) path = fs::path(out).replace_extension(".avi").string();
    }
    if (!writer.isOpened()) {
      if (!writer.open(path, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), fps, first.size()))
        throw InputError("cannot open a video writer for " + path);
      codec = "MJPG";
    }
    writer.write(first);
    for (size_t i = 1; i < replay.frames.size(); ++i) writer.write(frame(replay.frames[i]));
    writer.release();
    return "wrote " + path + ": " + std::to_string(replay.frames.size()) + " frames, " +
           std::to_string(first.cols) + "x" + std::to_string(first.rows) + ", " + codec + " at " +
           std::to_string(fps).substr(0, 5) + " fps";
  }
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) throw InputError("cannot create " + out + ": " + ec.message());
  cv::Size size;
  for (size_t i = 0; i < replay.frames.size(); ++i) {
    cv::Mat img = frame(replay.frames[i]);
    size = img.size();
    char name[32];
    std::snprintf(name, sizeof name, "frame_%05zu.png", i);
    if (!cv::imwrite((fs::path(out) / name).string(), img))
      throw InputError("cannot write " + (fs::path(out) / name).string());
  }
  return "wrote " + std::to_string(replay.frames.size()) + " PNG frames (" +
         std::to_string(size.width) + "x" + std::to_string(size.height) + ") to " + out;
}

}  // namespace goat::server
