#include "plot/plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "game/check.h"

namespace goat::plot {

namespace {

const int kFont = cv::FONT_HERSHEY_SIMPLEX;

void Text(cv::Mat& img, const std::string& s, cv::Point p, double scale, const cv::Scalar& color, int thick = 1) {
  cv::putText(img, s, p, kFont, scale, color, thick, cv::LINE_AA);
}

const cv::Scalar kColors[] = {{180, 119, 31}, {14, 127, 255}, {44, 160, 44}, {40, 39, 214},
                              {189, 103, 148}, {75, 86, 140}, {194, 119, 227}, {127, 127, 127}};

void DrawPanel(cv::Mat& img, const Panel& p) {
  const int W = img.cols, H = img.rows, left = 62, right = 14, top = 30, bottom = 44;
  img.setTo(cv::Scalar(255, 255, 255));
  Text(img, p.title, {left, 20}, 0.55, {0, 0, 0}, 1);
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const Series& s : p.series)
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.y[i])) continue;
      x0 = std::min(x0, s.x[i]);
      x1 = std::max(x1, s.x[i]);
      y0 = std::min(y0, s.y[i]);
      y1 = std::max(y1, s.y[i]);
    }
  const cv::Rect plot(left, top, W - left - right, H - top - bottom);
  cv::rectangle(img, plot, cv::Scalar(0, 0, 0), 1);
  if (!(x0 <= x1)) {
    Text(img, "no data", {plot.x + plot.width / 2 - 30, plot.y + plot.height / 2}, 0.5, {0, 0, 0});
    return;
  }
  if (x1 == x0) x1 = x0 + 1;
  if (y1 == y0) {
    y0 -= 1;
    y1 += 1;
  }
  const double pad = 0.05 * (y1 - y0);
  y0 -= pad;
  y1 += pad;
  auto px = [&](double x) { return plot.x + static_cast<int>(std::lround((x - x0) / (x1 - x0) * plot.width)); };
  auto py = [&](double y) { return plot.y + plot.height - static_cast<int>(std::lround((y - y0) / (y1 - y0) * plot.height)); };
  const Ticks yt = NiceTicks(y0, y1), xt = NiceTicks(x0, x1);
  for (size_t k = 0; k < yt.values.size(); ++k) {
    cv::line(img, {plot.x, py(yt.values[k])}, {plot.x + plot.width, py(yt.values[k])}, cv::Scalar(225, 225, 225), 1);
    const std::string& label = yt.labels[k];
    const int w = cv::getTextSize(label, kFont, 0.38, 1, nullptr).width;
    Text(img, label, {plot.x - 6 - w, py(yt.values[k]) + 4}, 0.38, {60, 60, 60});
  }
  for (size_t k = 0; k < xt.values.size(); ++k) {
    const std::string& label = xt.labels[k];
    const int w = cv::getTextSize(label, kFont, 0.38, 1, nullptr).width;
    cv::line(img, {px(xt.values[k]), plot.y + plot.height}, {px(xt.values[k]), plot.y + plot.height + 4}, cv::Scalar(0, 0, 0), 1);
    Text(img, label, {px(xt.values[k]) - w / 2, plot.y + plot.height + 17}, 0.38, {60, 60, 60});
  }
  Text(img, p.x_label, {plot.x + plot.width / 2 - 30, H - 8}, 0.42, {0, 0, 0});
  int legend_y = plot.y + 16;
  for (size_t k = 0; k < p.series.size(); ++k) {
    const Series& s = p.series[k];
    const cv::Scalar c = kColors[k % 8];
    std::vector<cv::Point> pts;
    for (size_t i = 0; i < s.x.size(); ++i)
      if (std::isfinite(s.y[i])) pts.emplace_back(px(s.x[i]), py(s.y[i]));
    if (pts.size() == 1) cv::circle(img, pts[0], 3, c, cv::FILLED, cv::LINE_AA);
    if (pts.size() > 1) cv::polylines(img, pts, false, c, 2, cv::LINE_AA);
    if (p.series.size() > 1 || !s.name.empty()) {
      cv::line(img, {plot.x + 8, legend_y - 4}, {plot.x + 28, legend_y - 4}, c, 2);
      Text(img, s.name, {plot.x + 34, legend_y}, 0.4, {0, 0, 0});
      legend_y += 16;
    }
  }
}

void Write(const std::string& path, const cv::Mat& img) {
  bool ok = false;
  try {
    ok = cv::imwrite(path, img);
  } catch (const cv::Exception&) {
    ok = false;
  }
  if (!ok) throw InputError("cannot write " + path);
}

}  // namespace

Ticks NiceTicks(double lo, double hi, int intervals) {
  GOAT_CHECK(lo <= hi && std::isfinite(lo) && std::isfinite(hi) && intervals > 0, "NiceTicks: bad range");
  Ticks t;
  if (hi == lo) hi = lo + 1;
  // The step is 1, 2 or 5 times a power of ten, closest to an even split into `intervals`.
  const double raw = (hi - lo) / intervals, mag = std::pow(10.0, std::floor(std::log10(raw)));
  const double f = raw / mag;
  t.step = (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * mag;
  // Labels in k or M when the largest value is that big; as many decimals as the step needs.
  const double top = std::max(std::fabs(lo), std::fabs(hi));
  const double unit = top >= 1e6 ? 1e6 : top >= 1e4 ? 1e3 : 1;
  const char* suffix = unit == 1e6 ? "M" : unit == 1e3 ? "k" : "";
  const int decimals = std::clamp(static_cast<int>(-std::floor(std::log10(t.step / unit) + 1e-9)), 0, 12);
  for (double k = std::ceil(lo / t.step - 1e-9); k * t.step <= hi + 1e-9 * t.step; k += 1) {
    const double v = k * t.step;
    char buf[40];
    if (v == 0) std::snprintf(buf, sizeof buf, "0");  // also for -0
    else std::snprintf(buf, sizeof buf, "%.*f%s", decimals, v / unit, suffix);
    t.values.push_back(v);
    t.labels.emplace_back(buf);
  }
  return t;
}

void WriteLineCharts(const std::string& path, const std::vector<Panel>& panels, int columns, int width,
                     int height) {
  if (panels.empty()) throw InputError("nothing to plot");
  columns = std::max(1, std::min(columns, static_cast<int>(panels.size())));
  const int rows = (static_cast<int>(panels.size()) + columns - 1) / columns;
  cv::Mat img(rows * height, columns * width, CV_8UC3, cv::Scalar(255, 255, 255));
  for (size_t k = 0; k < panels.size(); ++k) {
    cv::Mat cell = img(cv::Rect(static_cast<int>(k % columns) * width, static_cast<int>(k / columns) * height, width, height));
    DrawPanel(cell, panels[k]);
  }
  Write(path, img);
}

void WriteHeatmap(const std::string& path, const std::string& title, const std::vector<std::string>& row_names,
                  const std::vector<std::string>& col_names, const std::vector<std::vector<double>>& mean,
                  const std::vector<std::vector<double>>& se) {
  const int R = static_cast<int>(row_names.size()), C = static_cast<int>(col_names.size());
  if (R == 0 || C == 0) throw InputError("empty matrix");
  int label_w = 0;
  for (const auto& n : row_names) label_w = std::max(label_w, cv::getTextSize(n, kFont, 0.45, 1, nullptr).width);
  int cw = 110;
  for (const auto& n : col_names) cw = std::max(cw, cv::getTextSize(n, kFont, 0.42, 1, nullptr).width + 12);
  const int ch = 56, left = label_w + 16, top = 60;
  const int note_w = cv::getTextSize("rows: agent, columns: partner; mean sparse return +/- s.e., both seats", kFont, 0.42, 1, nullptr).width;
  cv::Mat img(top + R * ch + 40, std::max(left + C * cw + 20, note_w + 20), CV_8UC3, cv::Scalar(255, 255, 255));
  Text(img, title, {8, 22}, 0.6, {0, 0, 0}, 1);
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const auto& r : mean)
    for (double v : r)
      if (std::isfinite(v)) {
        lo = std::min(lo, v);
        hi = std::max(hi, v);
      }
  if (!(lo <= hi)) lo = hi = 0;
  for (int c = 0; c < C; ++c) Text(img, col_names[c], {left + c * cw + 6, top - 10}, 0.42, {0, 0, 0});
  for (int r = 0; r < R; ++r) {
    Text(img, row_names[r], {8, top + r * ch + ch / 2 + 5}, 0.45, {0, 0, 0});
    for (int c = 0; c < C; ++c) {
      const cv::Rect cell(left + c * cw, top + r * ch, cw, ch);
      const double v = mean[r][c];
      if (!std::isfinite(v)) {
        cv::rectangle(img, cell, cv::Scalar(235, 235, 235), cv::FILLED);
      } else {
        // White (lowest) to dark green (highest).
        const double t = hi > lo ? (v - lo) / (hi - lo) : 1.0;
        const cv::Scalar color(255 - 200 * t, 255 - 80 * t, 255 - 200 * t);
        cv::rectangle(img, cell, color, cv::FILLED);
        char buf[64];
        std::snprintf(buf, sizeof buf, "%.1f", v);
        const cv::Scalar ink = t > 0.6 ? cv::Scalar(255, 255, 255) : cv::Scalar(0, 0, 0);
        Text(img, buf, {cell.x + 10, cell.y + 24}, 0.6, ink, 1);
        std::snprintf(buf, sizeof buf, "+/- %.1f", se[r][c]);
        Text(img, buf, {cell.x + 10, cell.y + 46}, 0.42, ink, 1);
      }
      cv::rectangle(img, cell, cv::Scalar(160, 160, 160), 1);
    }
  }
  Text(img, "rows: agent, columns: partner; mean sparse return +/- s.e., both seats", {8, img.rows - 14}, 0.42,
       {60, 60, 60});
  Write(path, img);
}

void WriteScatter(const std::string& path, const Scatter& s, int width, int height) {
  if (s.x.size() != s.y.size() || s.x.size() != s.t.size()) throw InputError("scatter: x, y and t differ in length");
  if (s.x.empty()) throw InputError("scatter: no points");
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const int left = 56, right = 20, top = 56, bottom = 84;
  double lim = s.radius * 1.15;
  for (size_t i = 0; i < s.x.size(); ++i) lim = std::max({lim, std::fabs(s.x[i]), std::fabs(s.y[i])});
  lim = lim > 0 ? lim * 1.05 : 1.0;
  const int pw = width - left - right, ph = height - top - bottom, side = std::min(pw, ph);
  const int ox = left + (pw - side) / 2, oy = top + (ph - side) / 2;
  auto px = [&](double x, double y) {
    return cv::Point(ox + static_cast<int>((x + lim) / (2 * lim) * side), oy + static_cast<int>((lim - y) / (2 * lim) * side));
  };
  Text(img, s.title, {8, 24}, 0.55, {0, 0, 0}, 1);
  cv::rectangle(img, {ox, oy}, {ox + side, oy + side}, cv::Scalar(160, 160, 160), 1);
  const Ticks ticks = NiceTicks(-lim, lim, 4);
  for (size_t k = 0; k < ticks.values.size(); ++k) {
    const cv::Point a = px(ticks.values[k], -lim), b = px(-lim, ticks.values[k]);
    cv::line(img, {a.x, oy}, {a.x, oy + side}, cv::Scalar(235, 235, 235), 1);
    cv::line(img, {ox, b.y}, {ox + side, b.y}, cv::Scalar(235, 235, 235), 1);
    Text(img, ticks.labels[k], {a.x - 10, oy + side + 16}, 0.38, {80, 80, 80});
    Text(img, ticks.labels[k], {ox - 40, b.y + 4}, 0.38, {80, 80, 80});
  }
  Text(img, s.x_label, {ox + side / 2 - 30, oy + side + 34}, 0.42, {0, 0, 0});
  Text(img, s.y_label, {ox, oy - 8}, 0.42, {0, 0, 0});
  if (s.radius > 0) {
    const cv::Point c = px(0, 0);
    const int r = static_cast<int>(s.radius / (2 * lim) * side);
    for (int a = 0; a < 360; a += 10) cv::ellipse(img, c, {r, r}, 0, a, a + 5, cv::Scalar(90, 90, 90), 1, cv::LINE_AA);
  }
  for (size_t i = 0; i < s.x.size(); ++i) {
    const double t = std::clamp(s.t[i], 0.0, 1.0);
    const cv::Scalar color(255 * (1 - t), 60, 255 * t);  // BGR: blue early, red late
    cv::circle(img, px(s.x[i], s.y[i]), 2, color, cv::FILLED, cv::LINE_AA);
  }
  if (s.radius > 0) {  // again on top of the points, so that a crowded centre does not hide it
    const cv::Point c = px(0, 0);
    const int r = std::max(2, static_cast<int>(s.radius / (2 * lim) * side));
    for (int a = 0; a < 360; a += 20) cv::ellipse(img, c, {r, r}, 0, a, a + 10, cv::Scalar(0, 0, 0), 2, cv::LINE_AA);
  }
  // Legend: the colour ramp and the circle.
  const int ly = height - 18;
  for (int k = 0; k <= 100; ++k) {
    const double t = k / 100.0;
    cv::line(img, {left + 2 * k, ly}, {left + 2 * k, ly + 8}, cv::Scalar(255 * (1 - t), 60, 255 * t), 1);
  }
  Text(img, s.color_label, {left + 210, ly + 9}, 0.4, {0, 0, 0});
  if (s.radius > 0 && !s.circle_label.empty()) {
    for (int k = 0; k < 4; ++k) cv::line(img, {left + 12 * k, ly - 14}, {left + 12 * k + 6, ly - 14}, cv::Scalar(90, 90, 90), 1);
    Text(img, s.circle_label, {left + 54, ly - 10}, 0.4, {60, 60, 60});
  }
  Write(path, img);
}

void WriteMatrixImages(const std::string& path, const std::vector<MatrixImage>& panels, int columns, int cell) {
  if (panels.empty()) throw InputError("matrix images: no panels");
  const int n = panels[0].n, side = n * cell, pad = 14, head = 26;
  for (const auto& p : panels)
    if (p.n != n || static_cast<int>(p.values.size()) != n * n) throw InputError("matrix images: panels differ in size");
  const int cols = std::min<int>(columns, static_cast<int>(panels.size()));
  const int rows = (static_cast<int>(panels.size()) + cols - 1) / cols;
  cv::Mat img(rows * (side + head + pad) + pad, cols * (side + pad) + pad, CV_8UC3, cv::Scalar(255, 255, 255));
  for (size_t k = 0; k < panels.size(); ++k) {
    const int x0 = pad + static_cast<int>(k % cols) * (side + pad), y0 = static_cast<int>(k / cols) * (side + head + pad) + head;
    Text(img, panels[k].title, {x0, y0 - 8}, 0.45, {0, 0, 0});
    double hi = 0;
    for (double v : panels[k].values) hi = std::max(hi, v);
    for (int a = 0; a < n; ++a)
      for (int b = 0; b < n; ++b) {
        const double t = hi > 0 ? std::sqrt(panels[k].values[static_cast<size_t>(a) * n + b] / hi) : 0.0;  // sqrt: faint mass stays visible
        const cv::Scalar c(255 - 215 * t, 255 - 150 * t, 255 - 40 * t);  // white → dark blue (BGR)
        cv::rectangle(img, {x0 + b * cell, y0 + a * cell}, {x0 + (b + 1) * cell - 1, y0 + (a + 1) * cell - 1}, c, cv::FILLED);
      }
    cv::rectangle(img, {x0 - 1, y0 - 1}, {x0 + side, y0 + side}, cv::Scalar(160, 160, 160), 1);
  }
  Write(path, img);
}

void WriteBars(const std::string& path, const std::string& title, const std::string& y_label,
               const std::vector<std::string>& names, const std::vector<double>& mean, const std::vector<double>& se) {
  if (names.empty() || names.size() != mean.size() || names.size() != se.size()) throw InputError("bars: sizes differ");
  const int bw = 64, gap = 22, left = 64, top = 44, h = 300, bottom = 60;
  const int W = left + static_cast<int>(names.size()) * (bw + gap) + gap, H = top + h + bottom;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  Text(img, title, {8, 24}, 0.55, {0, 0, 0});
  double hi = 0;
  for (size_t i = 0; i < mean.size(); ++i) hi = std::max(hi, mean[i] + se[i]);
  hi = hi > 0 ? hi * 1.1 : 1.0;
  const Ticks t = NiceTicks(0, hi, 5);
  auto y = [&](double v) { return top + h - static_cast<int>(v / hi * h); };
  for (size_t k = 0; k < t.values.size(); ++k) {
    cv::line(img, {left, y(t.values[k])}, {W - gap / 2, y(t.values[k])}, cv::Scalar(230, 230, 230), 1);
    Text(img, t.labels[k], {8, y(t.values[k]) + 4}, 0.38, {80, 80, 80});
  }
  Text(img, y_label, {left, top - 8}, 0.4, {60, 60, 60});
  for (size_t i = 0; i < names.size(); ++i) {
    const int x = left + gap + static_cast<int>(i) * (bw + gap);
    cv::rectangle(img, {x, y(mean[i])}, {x + bw, y(0)}, cv::Scalar(200, 140, 60), cv::FILLED);
    const int cx = x + bw / 2;
    cv::line(img, {cx, y(mean[i] - se[i])}, {cx, y(mean[i] + se[i])}, cv::Scalar(0, 0, 0), 1);
    cv::line(img, {cx - 6, y(mean[i] + se[i])}, {cx + 6, y(mean[i] + se[i])}, cv::Scalar(0, 0, 0), 1);
    cv::line(img, {cx - 6, y(mean[i] - se[i])}, {cx + 6, y(mean[i] - se[i])}, cv::Scalar(0, 0, 0), 1);
    char b[32];
    std::snprintf(b, sizeof b, "%.3f", mean[i]);
    Text(img, b, {x + 4, y(mean[i] + se[i]) - 6}, 0.38, {0, 0, 0});
    Text(img, names[i], {x, top + h + 20}, 0.42, {0, 0, 0});
  }
  cv::line(img, {left, y(0)}, {W - gap / 2, y(0)}, cv::Scalar(0, 0, 0), 1);
  Write(path, img);
}

}  // namespace goat::plot
