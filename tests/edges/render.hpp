// Test and benchmark helpers for the edges module: points on elliptic arcs, anti-aliased ellipses
// rendered into float images (whole frames or one field of an interlaced frame) and a small blob
// labeller standing in for the marker detector. Not part of the library.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <numbers>
#include <random>
#include <vector>

#include <trocar/core/image.hpp>
#include <trocar/geometry/ellipse.hpp>
#include <trocar/vision/blob.hpp>

namespace trocar::test {

/// The ellipse with centre (cx, cy), semi-axes a and b and major-axis angle `angle` (radians).
inline geometry::Ellipse<double> ellipse(double cx, double cy, double a, double b, double angle) {
  geometry::Ellipse<double> e;
  e.center = Vec2<double>(cx, cy);
  e.a = a;
  e.b = b;
  e.angle = angle;
  return e;
}

/// A random ellipse: semi-axes in [amin, amax] (a >= b), centre in [0, 200]^2, any angle.
inline geometry::Ellipse<double> random_ellipse(std::mt19937& rng, double amin = 5.0, double amax = 60.0) {
  std::uniform_real_distribution<double> ax(amin, amax), pos(0.0, 200.0),
      ang(-std::numbers::pi / 2, std::numbers::pi / 2);
  geometry::Ellipse<double> e;
  e.a = ax(rng);
  e.b = ax(rng);
  if (e.b > e.a) std::swap(e.a, e.b);
  e.center = Vec2<double>(pos(rng), pos(rng));
  e.angle = ang(rng);
  return e;
}

/// `n` points evenly spaced in eccentric anomaly on an arc of `arc_deg` degrees starting at t0
/// (a full arc does not repeat its first point), with isotropic Gaussian noise sigma.
inline std::vector<Vec2<double>> arc_points(const geometry::Ellipse<double>& e, double arc_deg, int n,
                                            double t0, double sigma, std::mt19937& rng,
                                            std::vector<double>* ts = nullptr) {
  std::normal_distribution<double> noise(0.0, 1.0);
  const double arc = arc_deg * std::numbers::pi / 180.0;
  const bool full = arc_deg >= 360.0;
  std::vector<Vec2<double>> p;
  p.reserve(static_cast<std::size_t>(n));
  if (ts) ts->clear();
  for (int i = 0; i < n; ++i) {
    const double t = t0 + arc * (full ? double(i) / n : double(i) / (n - 1));
    Vec2<double> q = e.point(t);
    if (sigma > 0.0) q += sigma * Vec2<double>(noise(rng), noise(rng));
    p.push_back(q);
    if (ts) ts->push_back(t);
  }
  return p;
}

/// Approximate signed distance (positive outside) of (x, y) to an ellipse, F / |grad F|.
inline double approx_distance(const geometry::Ellipse<double>& e, double x, double y) {
  const double c = std::cos(e.angle), s = std::sin(e.angle);
  const double dx = x - e.center.x(), dy = y - e.center.y();
  const double u = c * dx + s * dy, v = -s * dx + c * dy;
  const double f = u * u / (e.a * e.a) + v * v / (e.b * e.b) - 1.0;
  const double gu = 2.0 * u / (e.a * e.a), gv = 2.0 * v / (e.b * e.b);
  const double g = std::hypot(gu, gv);
  return g > 1e-12 ? f / g : -e.b;
}

/// Add an anti-aliased filled ellipse of amplitude `amp` into rows `first_row + k * row_step` of a
/// frame: image row k samples frame row first_row + k * row_step (row_step 2 for one field).
inline void render_ellipse(Image<float>& img, const geometry::Ellipse<double>& e, float amp,
                           int first_row = 0, int row_step = 1) {
  const int x0 = std::max(0, static_cast<int>(std::floor(e.center.x() - e.a - 2)));
  const int x1 = std::min(img.width() - 1, static_cast<int>(std::ceil(e.center.x() + e.a + 2)));
  for (int k = 0; k < img.height(); ++k) {
    const double y = first_row + double(k) * row_step;
    if (y < e.center.y() - e.a - 2 || y > e.center.y() + e.a + 2) continue;
    for (int x = x0; x <= x1; ++x) {
      const double d = approx_distance(e, x, y);
      const double cover = std::clamp(0.5 - d, 0.0, 1.0);
      img(x, k) += static_cast<float>(amp * cover);
    }
  }
}

inline void add_noise(Image<float>& img, double sigma, std::mt19937& rng) {
  std::normal_distribution<double> noise(0.0, sigma);
  for (int y = 0; y < img.height(); ++y)
    for (int x = 0; x < img.width(); ++x) img(x, y) += static_cast<float>(noise(rng));
}

/// One filled ellipse of a synthetic image and its amplitude.
struct Shape {
  geometry::Ellipse<double> ellipse;
  float amp{1.0f};
};

/// A w x h image, zero but for the given anti-aliased ellipses (rendered in order), plus Gaussian
/// noise of standard deviation `sigma` from std::mt19937(seed) (no noise, no draw, for sigma 0).
inline Image<float> ellipse_image(int w, int h, std::initializer_list<Shape> shapes, double sigma = 0.0,
                                  std::uint32_t seed = 0) {
  Image<float> img(w, h, 0.0f);
  for (const Shape& s : shapes) render_ellipse(img, s.ellipse, s.amp);
  if (sigma > 0.0) {
    std::mt19937 rng(seed);
    add_noise(img, sigma, rng);
  }
  return img;
}

/// Connected components (8-connected) of pixels above `threshold` in a field image whose row k is
/// frame row 2k + f: the marker detector's hand-over, in frame coordinates.
struct BlobSet {
  std::vector<vision::BlobPixel> pixels;
  std::vector<vision::Blob> blobs;
};

inline BlobSet label_blobs(const Image<float>& field_img, Field field, float threshold) {
  BlobSet out;
  const int w = field_img.width(), h = field_img.height(), f = first_row(field);
  std::vector<int> label(static_cast<std::size_t>(w) * static_cast<std::size_t>(h), -1);
  std::vector<std::pair<int, int>> ranges;
  std::vector<int> stack;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * w + x;
      if (label[i] >= 0 || field_img(x, y) <= threshold) continue;
      const int id = static_cast<int>(ranges.size());
      const int begin = static_cast<int>(out.pixels.size());
      label[i] = id;
      stack.assign(1, static_cast<int>(i));
      while (!stack.empty()) {
        const int j = stack.back();
        stack.pop_back();
        const int u = j % w, v = j / w;
        out.pixels.push_back({u, 2 * v + f, field_img(u, v)});
        for (int dv = -1; dv <= 1; ++dv)
          for (int du = -1; du <= 1; ++du) {
            const int uu = u + du, vv = v + dv;
            if (uu < 0 || vv < 0 || uu >= w || vv >= h) continue;
            const std::size_t k = static_cast<std::size_t>(vv) * w + uu;
            if (label[k] < 0 && field_img(uu, vv) > threshold) {
              label[k] = id;
              stack.push_back(static_cast<int>(k));
            }
          }
      }
      ranges.emplace_back(begin, static_cast<int>(out.pixels.size()));
    }
  for (const auto& [b, e] : ranges) {
    vision::Blob blob;
    blob.field = field;
    int xmin = 1 << 30, ymin = 1 << 30, xmax = -1, ymax = -1;
    Vec2<double> c = Vec2<double>::Zero();
    for (int i = b; i < e; ++i) {
      const auto& p = out.pixels[static_cast<std::size_t>(i)];
      xmin = std::min(xmin, p.x);
      xmax = std::max(xmax, p.x);
      ymin = std::min(ymin, p.y);
      ymax = std::max(ymax, p.y);
      blob.response_sum += p.response;
      c += double(p.response) * Vec2<double>(p.x, p.y);
    }
    blob.bbox = Rect{xmin, ymin, xmax - xmin + 1, ymax - ymin + 1};
    blob.pixel_count = e - b;
    blob.snr_passed = blob.pixel_count >= 8;  // the detector's default S/N check (min_marker_pixels)
    blob.centroid = c / blob.response_sum;
    blob.pixels = std::span<const vision::BlobPixel>(out.pixels.data() + b, static_cast<std::size_t>(e - b));
    out.blobs.push_back(blob);
  }
  return out;
}

}  // namespace trocar::test
