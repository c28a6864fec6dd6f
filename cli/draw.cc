#include "cli/draw.h"

#include <dlfcn.h>
#include <unistd.h>

#include <filesystem>
#include <mutex>

#include "game/check.h"

namespace goat::cli {

namespace {

std::string PluginPath() {
  if (const char* p = std::getenv("GOAT_DRAW_PLUGIN"); p && *p) return p;
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ((ec ? std::filesystem::path(".") : exe.parent_path()) / "libgoat_draw.so").string();
}

void Check(const std::string& error) {
  if (!error.empty()) throw InputError(error);
}

}  // namespace

const DrawApi& Draw() {
  static std::once_flag once;
  static const DrawApi* api = nullptr;
  static std::string error;
  std::call_once(once, [] {
    const std::string path = PluginPath();
    void* h = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (!h) {
      const char* e = dlerror();
      error = "the drawing plug-in " + path + " could not be loaded (" + (e ? e : "unknown error") +
              "); it is built beside the goat binary (make build)";
      return;
    }
    using Entry = const DrawApi* (*)();
    auto entry = reinterpret_cast<Entry>(dlsym(h, "goat_draw_api"));
    if (!entry) {
      error = path + " is not a goat drawing plug-in (no goat_draw_api)";
      return;
    }
    const DrawApi* a = entry();
    if (!a || a->abi != kDrawAbi) {
      error = path + " was built for another goat (plug-in ABI " + std::to_string(a ? a->abi : -1) + ", goat " +
              std::to_string(kDrawAbi) + ")";
      return;
    }
    api = a;
  });
  if (!api) throw InputError(error);
  return *api;
}

std::string RenderReplayFile(const std::string& replay, const std::string& out, int tile, double fps,
                             const std::string& sprite_dir) {
  std::string summary;
  Check(Draw().render_replay(replay, out, tile, fps, sprite_dir, &summary));
  return summary;
}

void WriteLineCharts(const std::string& path, const std::vector<plot::Panel>& panels) {
  Check(Draw().line_charts(path, panels));
}

void WriteHeatmap(const std::string& path, const std::string& title, const std::vector<std::string>& rows,
                  const std::vector<std::string>& cols, const std::vector<std::vector<double>>& mean,
                  const std::vector<std::vector<double>>& stderr_) {
  Check(Draw().heatmap(path, title, rows, cols, mean, stderr_));
}

void WriteScatter(const std::string& path, const plot::Scatter& s) { Check(Draw().scatter(path, s)); }
void WriteMatrixImages(const std::string& path, const std::vector<plot::MatrixImage>& panels) {
  Check(Draw().matrix_images(path, panels));
}
void WriteBars(const std::string& path, const std::string& title, const std::string& y_label,
               const std::vector<std::string>& names, const std::vector<double>& mean, const std::vector<double>& se) {
  Check(Draw().bars(path, title, y_label, names, mean, se));
}

}  // namespace goat::cli
