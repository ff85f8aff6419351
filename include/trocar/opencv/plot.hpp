// A small plotting helper for trocar's examples: line and scatter plots with axes, ticks,
// labels and a legend, drawn with OpenCV and written as PNG (no Python needed).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "trocar/core/result.hpp"

namespace trocar::plot {

/// How a series is drawn.
enum class Style { Line, Scatter, LineMarkers };

/// One data series.
struct Series {
  std::vector<double> x;
  std::vector<double> y;
  std::string label;
  cv::Scalar color;
  Style style{Style::Line};
  int thickness{2};
};

/// A colour of the default palette (BGR), cycling.
inline cv::Scalar palette(std::size_t i) {
  static const cv::Scalar colors[] = {{180, 119, 31},  {14, 127, 255}, {44, 160, 44},   {40, 39, 214},
                                      {189, 103, 148}, {75, 86, 140},  {194, 119, 227}, {127, 127, 127},
                                      {34, 189, 188},  {207, 190, 23}};
  return colors[i % (sizeof(colors) / sizeof(colors[0]))];
}

/// Tick positions at 1, 2 or 5 times a power of ten covering [lo, hi], about `target` of them.
inline std::vector<double> nice_ticks(double lo, double hi, int target = 6) {
  std::vector<double> ticks;
  if (!(hi > lo) || !std::isfinite(lo) || !std::isfinite(hi)) return ticks;
  const double raw = (hi - lo) / std::max(1, target);
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0}) {
    step = m * mag;
    if (step >= raw) break;
  }
  for (double t = std::ceil(lo / step) * step; t <= hi + 1e-9 * step; t += step)
    ticks.push_back(std::abs(t) < 1e-12 * step ? 0.0 : t);
  return ticks;
}

/// A figure with one set of axes.
class Figure {
 public:
  explicit Figure(int width = 800, int height = 560) : width_(width), height_(height) {}

  Figure& title(std::string t) {
    title_ = std::move(t);
    return *this;
  }
  Figure& xlabel(std::string t) {
    xlabel_ = std::move(t);
    return *this;
  }
  Figure& ylabel(std::string t) {
    ylabel_ = std::move(t);
    return *this;
  }
  Figure& xlim(double lo, double hi) {
    xlim_ = {lo, hi};
    fixed_x_ = true;
    return *this;
  }
  Figure& ylim(double lo, double hi) {
    ylim_ = {lo, hi};
    fixed_y_ = true;
    return *this;
  }

  /// Add a series drawn as a polyline.
  Figure& line(std::vector<double> x, std::vector<double> y, std::string label = {}, int thickness = 2) {
    return add(std::move(x), std::move(y), std::move(label), Style::Line, thickness);
  }
  /// Add a series drawn as markers.
  Figure& scatter(std::vector<double> x, std::vector<double> y, std::string label = {}) {
    return add(std::move(x), std::move(y), std::move(label), Style::Scatter, 1);
  }
  /// Add a series drawn as a polyline with markers.
  Figure& line_markers(std::vector<double> x, std::vector<double> y, std::string label = {}) {
    return add(std::move(x), std::move(y), std::move(label), Style::LineMarkers, 2);
  }
  /// Add a fully specified series.
  Figure& add(Series s) {
    series_.push_back(std::move(s));
    return *this;
  }

  [[nodiscard]] const std::vector<Series>& series() const noexcept { return series_; }

  /// Render to a BGR image.
  [[nodiscard]] cv::Mat render() const {
    cv::Mat img(height_, width_, CV_8UC3, cv::Scalar(255, 255, 255));
    const auto [xr, yr] = ranges();
    const int left = 80, right = 20, top = title_.empty() ? 20 : 45, bottom = 60;
    const cv::Rect plot(left, top, std::max(10, width_ - left - right), std::max(10, height_ - top - bottom));
    auto px = [&](double x) { return plot.x + (x - xr.first) / (xr.second - xr.first) * plot.width; };
    auto py = [&](double y) {
      return plot.y + plot.height - (y - yr.first) / (yr.second - yr.first) * plot.height;
    };
    const int font = cv::FONT_HERSHEY_SIMPLEX;
    const cv::Scalar black(0, 0, 0), grid(225, 225, 225);

    char buf[64];
    for (double t : nice_ticks(xr.first, xr.second)) {
      const int x = static_cast<int>(std::lround(px(t)));
      cv::line(img, {x, plot.y}, {x, plot.y + plot.height}, grid, 1);
      cv::line(img, {x, plot.y + plot.height}, {x, plot.y + plot.height + 5}, black, 1);
      std::snprintf(buf, sizeof(buf), "%g", t);
      const cv::Size ts = cv::getTextSize(buf, font, 0.45, 1, nullptr);
      cv::putText(img, buf, {x - ts.width / 2, plot.y + plot.height + 20}, font, 0.45, black, 1, cv::LINE_AA);
    }
    for (double t : nice_ticks(yr.first, yr.second)) {
      const int y = static_cast<int>(std::lround(py(t)));
      cv::line(img, {plot.x, y}, {plot.x + plot.width, y}, grid, 1);
      cv::line(img, {plot.x - 5, y}, {plot.x, y}, black, 1);
      std::snprintf(buf, sizeof(buf), "%g", t);
      const cv::Size ts = cv::getTextSize(buf, font, 0.45, 1, nullptr);
      cv::putText(img, buf, {plot.x - 8 - ts.width, y + ts.height / 2}, font, 0.45, black, 1, cv::LINE_AA);
    }
    cv::rectangle(img, plot, black, 1);

    cv::Mat clip = img(plot);
    for (const Series& s : series_) {
      std::vector<cv::Point> pts;
      for (std::size_t i = 0; i < std::min(s.x.size(), s.y.size()); ++i) {
        if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
        pts.emplace_back(static_cast<int>(std::lround((px(s.x[i]) - plot.x) * 16)),
                         static_cast<int>(std::lround((py(s.y[i]) - plot.y) * 16)));
      }
      if (s.style != Style::Scatter && pts.size() > 1)
        cv::polylines(clip, pts, false, s.color, s.thickness, cv::LINE_AA, 4);
      if (s.style != Style::Line)
        for (const cv::Point& p : pts) cv::circle(clip, p, 3 * 16, s.color, -1, cv::LINE_AA, 4);
    }

    if (!title_.empty()) {
      const cv::Size ts = cv::getTextSize(title_, font, 0.6, 1, nullptr);
      cv::putText(img, title_, {plot.x + (plot.width - ts.width) / 2, 28}, font, 0.6, black, 1, cv::LINE_AA);
    }
    if (!xlabel_.empty()) {
      const cv::Size ts = cv::getTextSize(xlabel_, font, 0.5, 1, nullptr);
      cv::putText(img, xlabel_, {plot.x + (plot.width - ts.width) / 2, height_ - 15}, font, 0.5, black, 1,
                  cv::LINE_AA);
    }
    if (!ylabel_.empty()) {
      const cv::Size ts = cv::getTextSize(ylabel_, font, 0.5, 1, nullptr);
      cv::Mat label(ts.height + 10, ts.width + 4, CV_8UC3, cv::Scalar(255, 255, 255));
      cv::putText(label, ylabel_, {2, ts.height + 2}, font, 0.5, black, 1, cv::LINE_AA);
      cv::Mat rotated;
      cv::rotate(label, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
      const int y0 = std::max(0, plot.y + (plot.height - rotated.rows) / 2);
      if (y0 + rotated.rows <= img.rows && rotated.cols + 4 <= img.cols)
        rotated.copyTo(img(cv::Rect(4, y0, rotated.cols, rotated.rows)));
    }
    draw_legend(img, plot);
    return img;
  }

  /// Render and write a PNG.
  [[nodiscard]] Status save(const std::string& path) const {
    try {
      if (!cv::imwrite(path, render()))
        return fail(Errc::kDeviceError, "plot::Figure::save: cannot write file");
    } catch (const cv::Exception&) {
      return fail(Errc::kDeviceError, "plot::Figure::save: OpenCV could not encode the image");
    }
    return ok();
  }

 private:
  Figure& add(std::vector<double> x, std::vector<double> y, std::string label, Style style, int thickness) {
    Series s{std::move(x), std::move(y), std::move(label), palette(series_.size()), style, thickness};
    series_.push_back(std::move(s));
    return *this;
  }

  [[nodiscard]] std::pair<std::pair<double, double>, std::pair<double, double>> ranges() const {
    double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
    for (const Series& s : series_) {
      for (double v : s.x)
        if (std::isfinite(v)) {
          x0 = std::min(x0, v);
          x1 = std::max(x1, v);
        }
      for (double v : s.y)
        if (std::isfinite(v)) {
          y0 = std::min(y0, v);
          y1 = std::max(y1, v);
        }
    }
    auto widen = [](double& lo, double& hi, bool pad) {
      if (!std::isfinite(lo) || !std::isfinite(hi)) {
        lo = 0;
        hi = 1;
      }
      if (hi - lo < 1e-12 * std::max(1.0, std::abs(hi))) {
        lo -= 0.5;
        hi += 0.5;
      }
      if (pad) {
        const double m = 0.05 * (hi - lo);
        lo -= m;
        hi += m;
      }
    };
    widen(x0, x1, false);
    widen(y0, y1, true);
    if (fixed_x_) std::tie(x0, x1) = xlim_;
    if (fixed_y_) std::tie(y0, y1) = ylim_;
    return {{x0, x1}, {y0, y1}};
  }

  void draw_legend(cv::Mat& img, const cv::Rect& plot) const {
    std::vector<const Series*> labelled;
    int text_w = 0;
    for (const Series& s : series_)
      if (!s.label.empty()) {
        labelled.push_back(&s);
        text_w = std::max(text_w, cv::getTextSize(s.label, cv::FONT_HERSHEY_SIMPLEX, 0.45, 1, nullptr).width);
      }
    if (labelled.empty()) return;
    const int row_h = 20;
    const cv::Rect box(plot.x + plot.width - text_w - 50, plot.y + 8, text_w + 42,
                       row_h * static_cast<int>(labelled.size()) + 8);
    cv::rectangle(img, box, cv::Scalar(255, 255, 255), -1);
    cv::rectangle(img, box, cv::Scalar(160, 160, 160), 1);
    for (std::size_t i = 0; i < labelled.size(); ++i) {
      const int y = box.y + 14 + row_h * static_cast<int>(i);
      const Series& s = *labelled[i];
      if (s.style != Style::Scatter) cv::line(img, {box.x + 6, y}, {box.x + 28, y}, s.color, 2, cv::LINE_AA);
      if (s.style != Style::Line) cv::circle(img, {box.x + 17, y}, 3, s.color, -1, cv::LINE_AA);
      cv::putText(img, s.label, {box.x + 34, y + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1,
                  cv::LINE_AA);
    }
  }

  int width_;
  int height_;
  std::string title_, xlabel_, ylabel_;
  std::pair<double, double> xlim_{0, 1}, ylim_{0, 1};
  bool fixed_x_{false}, fixed_y_{false};
  std::vector<Series> series_;
};

}  // namespace trocar::plot
