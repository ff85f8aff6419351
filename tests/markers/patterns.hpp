// Hand-built interlaced test frames for the marker tests: a smooth band-limited background,
// discs lit on one field, edges and saturated stripes that move between the two fields, noise.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <numbers>
#include <random>
#include <vector>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"

namespace trocar::test {

/// A scene intensity as a function of position (continuous, pixels) for one field's exposure.
using SceneFn = std::function<double(double x, double y)>;

/// Renders an interlaced frame: even rows from `even(x, y)`, odd rows from `odd(x, y)`, plus
/// Gaussian noise, rounded and clipped to [0, max].
template <class P = std::uint8_t>
Image<P> render(int w, int h, const SceneFn& even, const SceneFn& odd, double noise_sigma, unsigned seed,
                double max_value = 255.0) {
  Image<P> img(w, h);
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0.0, noise_sigma > 0 ? noise_sigma : 1.0);
  for (int y = 0; y < h; ++y) {
    const SceneFn& f = (y & 1) == 0 ? even : odd;
    for (int x = 0; x < w; ++x) {
      double v = f(x, y) + (noise_sigma > 0 ? n(rng) : 0.0);
      img(x, y) = static_cast<P>(std::clamp(std::round(v), 0.0, max_value));
    }
  }
  return img;
}

/// Smooth background: a few long-wavelength sines (periods >= 40 px), mean `level`.
inline double background(double x, double y, double level = 90.0) {
  return level + 12.0 * std::sin(x / 37.0 + 0.3) + 9.0 * std::cos(y / 29.0 - 0.7) +
         6.0 * std::sin((x + y) / 23.0);
}

/// A soft disc: 1 inside radius r, smooth 1-pixel edge (area-coverage-like ramp).
inline double disc(double x, double y, double cx, double cy, double r) {
  const double d = std::hypot(x - cx, y - cy);
  return std::clamp(r + 0.5 - d, 0.0, 1.0);
}

/// A diffuse spot: Gaussian profile with standard deviation s.
inline double spot(double x, double y, double cx, double cy, double s) {
  const double d2 = (x - cx) * (x - cx) + (y - cy) * (y - cy);
  return std::exp(-0.5 * d2 / (s * s));
}

/// A smooth step edge (0 -> 1 across x = x0, width ~1.5 px), rotated by `angle` (radians).
inline double edge(double x, double y, double x0, double y0, double angle) {
  const double u = (x - x0) * std::cos(angle) + (y - y0) * std::sin(angle);
  return 0.5 * (1.0 + std::tanh(u / 0.8));
}

/// Interlaced scene moving by (dx, dy) between the fields (the odd field sees it moved): a bright
/// box, a slanted bar, a specular stripe bright enough to clip, lasers lit on the even field and
/// LEDs on the odd; intensities times `scale` (for 16-bit frames).
inline SceneFn moving_scene(Field f, double dx, double dy, double scale = 1.0) {
  return [=](double x, double y) {
    const double sx = f == Field::Odd ? dx : 0.0, sy = f == Field::Odd ? dy : 0.0;
    const double u = x - sx, v = y - sy;
    double val = background(x, y);
    val += 110.0 * edge(u, v, 60.0, 0.0, 0.0) * (1.0 - edge(u, v, 150.0, 0.0, 0.0)) *
           edge(u, v, 0.0, 30.0, std::numbers::pi / 2) * (1.0 - edge(u, v, 0.0, 120.0, std::numbers::pi / 2));
    val += 90.0 * edge(u, v, 250.0, 80.0, 0.6) * (1.0 - edge(u, v, 280.0, 80.0, 0.6));
    val += 400.0 * spot(u, v, 190.0 + 0.2 * (v - 90.0), 90.0, 5.0) *
           edge(u, v, 0.0, 40.0, std::numbers::pi / 2) * (1.0 - edge(u, v, 0.0, 140.0, std::numbers::pi / 2));
    if (f == Field::Even)
      val += 70.0 * disc(x, y, 110.3, 170.6, 6.0) + 60.0 * disc(x, y, 40.8, 60.2, 5.0);
    else
      val += 90.0 * disc(x, y, 300.2, 150.4, 4.0) + 90.0 * disc(x, y, 200.7, 180.1, 4.0);
    return val * scale;
  };
}

}  // namespace trocar::test
