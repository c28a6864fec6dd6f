// Figures as PNG with OpenCV (core, imgproc, imgcodecs only): line charts of training curves
// (`goat plot`, run reports) and heat maps of evaluation matrices (`goat eval --heatmap`). A leaf
// library: training, the CLI and the server may all use it, and it uses none of them.
#pragma once

#include <string>
#include <vector>

namespace goat::plot {

struct Series {
  std::string name;
  std::vector<double> x, y;
};

struct Panel {
  std::string title, x_label;
  std::vector<Series> series;
};

// Axis ticks inside [lo, hi]: a step of 1, 2 or 5 × 10^k giving about `intervals` intervals, and
// labels with the decimals that step needs, in k or M for large values ("0", "500k", "1.5M").
struct Ticks {
  double step = 0;
  std::vector<double> values;
  std::vector<std::string> labels;
};
Ticks NiceTicks(double lo, double hi, int intervals = 5);

// Panels in a grid of `columns`, each `width`×`height` pixels; throws InputError when the file
// cannot be written.
void WriteLineCharts(const std::string& path, const std::vector<Panel>& panels, int columns = 2,
                     int width = 560, int height = 360);

// rows × cols values (NaN: empty cell), each cell labelled "mean ± se".
void WriteHeatmap(const std::string& path, const std::string& title, const std::vector<std::string>& row_names,
                  const std::vector<std::string>& col_names, const std::vector<std::vector<double>>& mean,
                  const std::vector<std::vector<double>>& stderr_);

// A scatter plot of points (x[i], y[i]) coloured by t[i] ∈ [0, 1] (blue → red, e.g. early → late
// in training), with a dashed reference circle of `radius` around the origin (0: none) and a
// legend line for the colours.
struct Scatter {
  std::string title, x_label, y_label, color_label, circle_label;
  std::vector<double> x, y, t;
  double radius = 0;
};
void WriteScatter(const std::string& path, const Scatter& s, int width = 620, int height = 560);

// Square matrices as images (white → dark), one panel per matrix, in a grid of `columns`.
struct MatrixImage {
  std::string title;
  int n = 0;
  std::vector<double> values;  // n×n row-major
};
void WriteMatrixImages(const std::string& path, const std::vector<MatrixImage>& panels, int columns = 4,
                       int cell = 3);

// Bars with ± error whiskers.
void WriteBars(const std::string& path, const std::string& title, const std::string& y_label,
               const std::vector<std::string>& names, const std::vector<double>& mean, const std::vector<double>& se);

}  // namespace goat::plot
