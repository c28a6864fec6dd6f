// Drawing on demand. Everything that needs OpenCV (replay rendering, training curves, heat maps)
// lives in the plug-in libgoat_draw.so beside the `goat` binary, which is loaded the first time a
// command draws; every other command starts without OpenCV and the ~240 libraries it pulls in
// (FFmpeg, GStreamer, GDAL, …). GOAT_DRAW_PLUGIN names another plug-in file.
#pragma once

#include <string>
#include <vector>

#include "plot/plot.h"

namespace goat::cli {

// The plug-in's table of entry points; each returns "" on success, else the error message (no
// exception crosses the boundary).
struct DrawApi {
  int abi = 0;
  std::string (*render_replay)(const std::string& replay, const std::string& out, int tile, double fps,
                               const std::string& sprite_dir, std::string* summary) = nullptr;
  std::string (*line_charts)(const std::string& path, const std::vector<plot::Panel>& panels) = nullptr;
  std::string (*heatmap)(const std::string& path, const std::string& title, const std::vector<std::string>& rows,
                         const std::vector<std::string>& cols, const std::vector<std::vector<double>>& mean,
                         const std::vector<std::vector<double>>& stderr_) = nullptr;
  std::string (*scatter)(const std::string& path, const plot::Scatter& s) = nullptr;
  std::string (*matrix_images)(const std::string& path, const std::vector<plot::MatrixImage>& panels) = nullptr;
  std::string (*bars)(const std::string& path, const std::string& title, const std::string& y_label,
                      const std::vector<std::string>& names, const std::vector<double>& mean,
                      const std::vector<double>& se) = nullptr;
};
constexpr int kDrawAbi = 3;

// The loaded plug-in (loaded once); InputError saying where it was looked for when it is missing.
const DrawApi& Draw();

// Convenience wrappers that throw InputError with the plug-in's message.
std::string RenderReplayFile(const std::string& replay, const std::string& out, int tile, double fps,
                             const std::string& sprite_dir);
void WriteLineCharts(const std::string& path, const std::vector<plot::Panel>& panels);
void WriteHeatmap(const std::string& path, const std::string& title, const std::vector<std::string>& rows,
                  const std::vector<std::string>& cols, const std::vector<std::vector<double>>& mean,
                  const std::vector<std::vector<double>>& stderr_);

void WriteScatter(const std::string& path, const plot::Scatter& s);
void WriteMatrixImages(const std::string& path, const std::vector<plot::MatrixImage>& panels);
void WriteBars(const std::string& path, const std::string& title, const std::string& y_label,
               const std::vector<std::string>& names, const std::vector<double>& mean, const std::vector<double>& se);

}  // namespace goat::cli
