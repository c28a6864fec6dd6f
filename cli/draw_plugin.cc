// libgoat_draw.so: the OpenCV half of `goat` (see cli/draw.h), loaded on demand.
#include <exception>

#include "cli/draw.h"
#include "plot/plot.h"
#include "server/render/replay.h"

namespace goat::cli {
namespace {

template <typename F>
std::string Guard(F&& f) {
  try {
    f();
    return "";
  } catch (const std::exception& e) {
    return e.what();
  } catch (...) {
    return "unknown error in the drawing plug-in";
  }
}

std::string RenderReplay(const std::string& replay, const std::string& out, int tile, double fps,
                         const std::string& sprite_dir, std::string* summary) {
  return Guard([&] {
    server::RenderOptions o;
    o.tile = tile;
    o.fps = fps;
    o.sprite_dir = sprite_dir;
    const server::Replay r = server::ReadReplay(replay);
    *summary = server::RenderReplay(r, out, o);
  });
}

std::string LineCharts(const std::string& path, const std::vector<plot::Panel>& panels) {
  return Guard([&] { plot::WriteLineCharts(path, panels); });
}

std::string Heatmap(const std::string& path, const std::string& title, const std::vector<std::string>& rows,
                    const std::vector<std::string>& cols, const std::vector<std::vector<double>>& mean,
                    const std::vector<std::vector<double>>& se) {
  return Guard([&] { plot::WriteHeatmap(path, title, rows, cols, mean, se); });
}

std::string ScatterPlot(const std::string& path, const plot::Scatter& s) {
  return Guard([&] { plot::WriteScatter(path, s); });
}

std::string MatrixImages(const std::string& path, const std::vector<plot::MatrixImage>& panels) {
  return Guard([&] { plot::WriteMatrixImages(path, panels); });
}

std::string Bars(const std::string& path, const std::string& title, const std::string& y_label,
                 const std::vector<std::string>& names, const std::vector<double>& mean, const std::vector<double>& se) {
  return Guard([&] { plot::WriteBars(path, title, y_label, names, mean, se); });
}

const DrawApi kApi{kDrawAbi, RenderReplay, LineCharts, Heatmap, ScatterPlot, MatrixImages, Bars};

}  // namespace
}  // namespace goat::cli

extern "C" __attribute__((visibility("default"))) const goat::cli::DrawApi* goat_draw_api() {
  return &goat::cli::kApi;
}
