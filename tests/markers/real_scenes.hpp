// The real-scene test set of the marker detector (issue 15): interlaced PAL frames built at test
// time from Debian's scikit-image photographs, the scene moving 3-8 px horizontally and up to 3 px
// vertically between the fields, metallic instruments with saturated stripes, speculars, markers
// lit in one field (Krupa 2003 §III), with the visible centroid of every marker as ground truth.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <numbers>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <span>
#include <string>
#include <vector>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/marker_detector.hpp"

namespace trocar::test::real {

/// Folder of the photographs (package python3-skimage); TROCAR_PHOTO_DIR overrides it.
inline std::string photo_dir() {
  const char* env = std::getenv("TROCAR_PHOTO_DIR");
  return env != nullptr ? std::string(env) : std::string("/usr/lib/python3/dist-packages/skimage/data");
}

/// The photographs used: natural scenes, textures, a retina, cells (grey, float 0..255).
struct Photo {
  std::string name;
  cv::Mat grey;  ///< CV_32F
};

inline const std::vector<Photo>& photos() {
  static const std::vector<Photo> bank = [] {
    std::vector<Photo> out;
    for (const char* n :
         {"astronaut.png", "camera.png", "coffee.png", "chelsea.png", "brick.png", "grass.png", "gravel.png",
          "motorcycle_left.png", "rocket.jpg", "retina.jpg", "coins.png", "ihc.png", "moon.png"}) {
      cv::Mat m = cv::imread(photo_dir() + "/" + n, cv::IMREAD_GRAYSCALE);
      if (m.empty()) continue;
      Photo p;
      p.name = n;
      m.convertTo(p.grey, CV_32F);
      out.push_back(std::move(p));
    }
    return out;
  }();
  return bank;
}

/// What a frame of the set shows (every frame has the whole-scene motion and speculars).
enum class Category : int {
  kMotion = 0,     ///< lasers and LEDs on the moving textured scene
  kFaint,          ///< the same with faint markers (8-14 noise sigmas)
  kInstrument,     ///< a metallic instrument moving on its own, LEDs on its shaft
  kLedOnStripe,    ///< LEDs on the instrument's saturated stripe
  kLaserSpecular,  ///< lasers beside or inside speculars
  kMarkerFree,     ///< no marker: motion, an instrument, speculars
  kCount
};
inline constexpr std::array<const char*, 6> kCategoryNames = {
    "scene motion", "faint markers", "instrument", "LEDs on stripe", "lasers/specular", "marker-free"};

/// Ground truth of one marker.
struct TruthMarker {
  bool laser{true};
  Field field{Field::Even};
  Vec2<double> centre{0.0, 0.0};   ///< where the marker is (its light's centre)
  Vec2<double> visible{0.0, 0.0};  ///< centroid of the light it adds to the clipped frame, its field's rows
  double extent{3.0};              ///< radius of its light, px (disc radius or 2 sigma)
  double amplitude{0.0};           ///< peak grey levels added (before clipping)
  double visible_fraction{0.0};    ///< added light after clipping / before
  bool faint{false};
  [[nodiscard]] bool is_visible() const noexcept { return visible_fraction >= 0.3; }
};

struct RealFrame {
  Image<std::uint8_t> image;
  Category category{Category::kMotion};
  std::string photo;
  Vec2<double> scene_shift{0.0, 0.0};  ///< odd field minus even field, px (whole scene)
  Vec2<double> tool_shift{0.0, 0.0};   ///< the instrument's own motion between the fields
  double noise{2.0};
  std::vector<TruthMarker> markers;
};

namespace detail {

/// A metallic shaft: tip, unit axis towards the outside of the frame, radius, stripe position.
struct Shaft {
  Vec2<double> tip{0.0, 0.0};
  Vec2<double> axis{1.0, 0.0};
  double radius{20.0};
  double stripe_u{0.2};  ///< stripe centre across the shaft, -1..1
  double stripe_peak{450.0};
  [[nodiscard]] Vec2<double> normal() const noexcept { return {-axis.y(), axis.x()}; }
  [[nodiscard]] Vec2<double> at(double along, double u, const Vec2<double>& shift) const noexcept {
    return tip + shift + along * axis + u * radius * normal();
  }
};

/// Coverage (0..1) of the shaft at pixel p and the metal's intensity there.
inline double shaft_sample(const Shaft& s, const Vec2<double>& shift, double x, double y, double& metal) {
  const Vec2<double> q = Vec2<double>(x, y) - (s.tip + shift);
  const double along = q.dot(s.axis);
  const double across = q.dot(s.normal());
  double dist = std::abs(across);
  if (along < 0.0) dist = q.norm();  // rounded tip
  const double cover = std::clamp(s.radius + 0.5 - dist, 0.0, 1.0);
  if (cover <= 0.0) return 0.0;
  const double u = std::clamp(across / s.radius, -1.0, 1.0);
  const double du = (u - s.stripe_u) / 0.1;
  metal = 45.0 + 115.0 * std::sqrt(std::max(0.0, 1.0 - u * u)) + s.stripe_peak * std::exp(-0.5 * du * du);
  return cover;
}

struct Light {
  bool laser{true};
  bool disc{false};
  Vec2<double> c{0.0, 0.0};
  double size{2.0};  ///< disc radius or Gaussian sigma
  double amp{80.0};
  bool faint{false};
  [[nodiscard]] double extent() const noexcept { return disc ? size : 2.0 * size; }
  [[nodiscard]] double value(double x, double y) const noexcept {
    const double d = std::hypot(x - c.x(), y - c.y());
    if (disc) return amp * std::clamp(size + 0.5 - d, 0.0, 1.0);
    return amp * std::exp(-0.5 * d * d / (size * size));
  }
};

struct Specular {
  Vec2<double> c{0.0, 0.0};  ///< scene position (even field)
  double sx{3.0}, sy{2.0}, angle{0.0}, amp{400.0};
  [[nodiscard]] double value(double x, double y, const Vec2<double>& shift) const noexcept {
    const double dx = x - c.x() - shift.x(), dy = y - c.y() - shift.y();
    const double ca = std::cos(angle), sa = std::sin(angle);
    const double u = (ca * dx + sa * dy) / sx, v = (-sa * dx + ca * dy) / sy;
    return amp * std::exp(-0.5 * (u * u + v * v));
  }
};

}  // namespace detail

/// Builds frame `index` of category `cat` (w x h, 8 bit), seeded by (seed, cat, index). Returns a
/// frame with an empty image when no photograph could be read.
inline RealFrame make_frame(Category cat, int index, std::uint64_t seed = 1, int w = 768, int h = 572) {
  RealFrame fr;
  fr.category = cat;
  const auto& bank = photos();
  if (bank.empty()) return fr;
  std::mt19937_64 rng(seed * 1000003ULL + static_cast<std::uint64_t>(cat) * 7919ULL +
                      static_cast<std::uint64_t>(index));
  const auto U = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  const auto sgn = [&] { return U(0.0, 1.0) < 0.5 ? -1.0 : 1.0; };

  // The tissue: a photograph, scaled to cover the frame, blurred like the optics, contrast reduced.
  const Photo& ph = bank[static_cast<std::size_t>(rng() % bank.size())];
  fr.photo = ph.name;
  const int margin = 24;
  const double k =
      std::max((w + 2.0 * margin) / ph.grey.cols, (h + 2.0 * margin) / ph.grey.rows) * U(1.0, 1.4);
  cv::Mat big;
  cv::resize(ph.grey, big, cv::Size(), k, k, cv::INTER_CUBIC);
  cv::GaussianBlur(big, big, cv::Size(0, 0), U(0.6, 1.0));
  const double gain = U(0.45, 0.8), offset = U(25.0, 60.0);
  const double ox = U(margin, big.cols - w - margin), oy = U(margin, big.rows - h - margin);
  fr.scene_shift = {sgn() * U(3.0, 8.0), U(-3.0, 3.0)};
  fr.noise = U(1.5, 3.0);
  std::array<cv::Mat, 2> tissue;  // even, odd: the scene at the field's pose (odd moved by scene_shift)
  for (int f = 0; f < 2; ++f) {
    const double sx = f == 1 ? fr.scene_shift.x() : 0.0, sy = f == 1 ? fr.scene_shift.y() : 0.0;
    const cv::Mat M = (cv::Mat_<double>(2, 3) << 1, 0, -ox + sx, 0, 1, -oy + sy);
    cv::warpAffine(big, tissue[static_cast<std::size_t>(f)], M, cv::Size(w, h), cv::INTER_LINEAR,
                   cv::BORDER_REFLECT_101);
    tissue[static_cast<std::size_t>(f)] = tissue[static_cast<std::size_t>(f)] * gain + offset;
  }

  // Speculars on the tissue (moving with it).
  std::vector<detail::Specular> spec(static_cast<std::size_t>(2 + rng() % 4));
  for (auto& s : spec) {
    s.c = {U(30.0, w - 30.0), U(30.0, h - 30.0)};
    s.sx = U(1.5, 7.0);
    s.sy = U(1.5, 5.0);
    s.angle = U(0.0, std::numbers::pi);
    s.amp = U(250.0, 600.0);
  }

  // The instrument, from a side or the bottom border towards the middle, moving on its own.
  const bool tool =
      cat == Category::kInstrument || cat == Category::kLedOnStripe || cat == Category::kMarkerFree;
  detail::Shaft shaft;
  if (tool) {
    const double ang = U(-0.9, 0.9) + (U(0.0, 1.0) < 0.5 ? 0.0 : std::numbers::pi);
    shaft.axis = {std::cos(ang), std::sin(ang)};
    shaft.tip = {w / 2.0 + U(-120.0, 120.0) - 150.0 * shaft.axis.x(),
                 h / 2.0 + U(-90.0, 90.0) - 100.0 * shaft.axis.y()};
    shaft.radius = U(16.0, 32.0);
    shaft.stripe_u = U(-0.4, 0.4);
    shaft.stripe_peak = U(300.0, 600.0);
    const double sp = U(2.0, 9.0), dir = U(0.0, 2.0 * std::numbers::pi);
    fr.tool_shift = {sp * std::cos(dir), sp * std::sin(dir)};
  }
  const auto shaft_shift = [&](int f) { return f == 1 ? fr.tool_shift : Vec2<double>(0.0, 0.0); };
  const auto scene_shift = [&](int f) { return f == 1 ? fr.scene_shift : Vec2<double>(0.0, 0.0); };

  // Markers: lasers lit in the even field, LEDs in the odd one (the default laser_field).
  std::vector<detail::Light> lights;
  const bool markers = cat != Category::kMarkerFree;
  const bool faint = cat == Category::kFaint;
  const auto amp = [&](bool laser) {
    if (faint) return U(8.0, 14.0) * fr.noise;
    return laser ? U(50.0, 150.0) : U(70.0, 160.0);
  };
  const auto far_from = [&](const Vec2<double>& p, double r) {
    if (p.x() < 24.0 + r || p.y() < 24.0 + r || p.x() > w - 25.0 - r || p.y() > h - 25.0 - r) return false;
    for (const auto& l : lights)
      if ((l.c - p).norm() < l.extent() + r + 18.0) return false;
    if (tool) {
      for (int f = 0; f < 2; ++f) {
        const Vec2<double> q = p - (shaft.tip + shaft_shift(f));
        const double along = q.dot(shaft.axis), across = std::abs(q.dot(shaft.normal()));
        if ((along >= 0.0 ? across : q.norm()) < shaft.radius + r + 8.0) return false;
      }
    }
    return true;
  };
  if (markers) {
    // Four laser spots round a random centre, beside or inside a specular in kLaserSpecular.
    const Vec2<double> pc(U(150.0, w - 150.0), U(130.0, h - 130.0));
    const double side = U(40.0, 90.0), rot = U(0.0, std::numbers::pi / 2);
    for (int i = 0; i < 4; ++i) {
      detail::Light l;
      l.laser = true;
      l.disc = U(0.0, 1.0) < 0.3;
      l.size = l.disc ? U(2.0, 5.0) : U(1.5, 3.5);
      l.amp = amp(true);
      l.faint = faint;
      const double a = rot + i * std::numbers::pi / 2;
      Vec2<double> p =
          pc + side * Vec2<double>(std::cos(a), std::sin(a)) + Vec2<double>(U(-8.0, 8.0), U(-8.0, 8.0));
      if (cat == Category::kLaserSpecular && i < 3) {
        // A specular next to the spot (i = 0, 1) or around it (i = 2).
        detail::Specular s;
        s.sx = U(2.0, 5.0);
        s.sy = U(2.0, 4.0);
        s.angle = U(0.0, std::numbers::pi);
        s.amp = U(300.0, 600.0);
        const double d = i < 2 ? 2.2 * std::max(s.sx, s.sy) + l.extent() + U(1.0, 4.0) : U(0.0, 0.6 * s.sy);
        const double b = U(0.0, 2.0 * std::numbers::pi);
        s.c = p + d * Vec2<double>(std::cos(b), std::sin(b));
        spec.push_back(s);
      }
      int tries = 0;
      while (!far_from(p, l.extent()) && tries++ < 50) p = {U(60.0, w - 60.0), U(60.0, h - 60.0)};
      if (tries > 50) continue;
      l.c = p;
      lights.push_back(l);
    }
    // Three LEDs in a row: on the instrument's shaft (odd field's position) or on the tissue.
    const double r_led = U(2.0, 4.0);
    if (tool) {
      double u = shaft.stripe_u;
      if (cat != Category::kLedOnStripe)
        u = shaft.stripe_u > 0.0 ? shaft.stripe_u - 0.6 : shaft.stripe_u + 0.6;
      const double along0 = U(25.0, 60.0), step = U(22.0, 35.0);
      for (int i = 0; i < 3; ++i) {
        detail::Light l;
        l.laser = false;
        l.disc = true;
        l.size = r_led;
        l.amp = amp(false);
        l.c = shaft.at(along0 + i * step, u, shaft_shift(1));
        if (l.c.x() < 30 || l.c.y() < 30 || l.c.x() > w - 31 || l.c.y() > h - 31) continue;
        lights.push_back(l);
      }
    } else {
      const double a = U(0.0, 2.0 * std::numbers::pi), step = U(22.0, 35.0);
      Vec2<double> p0(U(100.0, w - 100.0), U(100.0, h - 100.0));
      for (int tries = 0; tries < 50; ++tries) {
        bool ok = true;
        for (int i = 0; i < 3; ++i)
          ok = ok && far_from(p0 + i * step * Vec2<double>(std::cos(a), std::sin(a)), r_led);
        if (ok) break;
        p0 = {U(100.0, w - 100.0), U(100.0, h - 100.0)};
      }
      for (int i = 0; i < 3; ++i) {
        detail::Light l;
        l.laser = false;
        l.disc = true;
        l.size = r_led;
        l.amp = amp(false);
        l.faint = faint;
        l.c = p0 + i * step * Vec2<double>(std::cos(a), std::sin(a));
        lights.push_back(l);
      }
    }
  }

  // Each field's noise-free intensity (before clipping) without the markers.
  std::array<std::vector<double>, 2> base;
  for (int f = 0; f < 2; ++f) {
    auto& b = base[static_cast<std::size_t>(f)];
    b.assign(static_cast<std::size_t>(w) * static_cast<std::size_t>(h), 0.0);
    const cv::Mat& t = tissue[static_cast<std::size_t>(f)];
    const auto at = [&](int x, int y) -> double& {
      return b[static_cast<std::size_t>(y) * static_cast<std::size_t>(w) + static_cast<std::size_t>(x)];
    };
    for (int y = f; y < h; y += 2)
      for (int x = 0; x < w; ++x) at(x, y) = t.at<float>(y, x);
    for (const auto& s : spec) {  // within 7 sigma (the rest is below 1e-8 of the peak)
      const Vec2<double> c = s.c + scene_shift(f);
      const int r = static_cast<int>(std::ceil(7.0 * std::max(s.sx, s.sy)));
      for (int y = std::max(0, static_cast<int>(c.y()) - r);
           y <= std::min(h - 1, static_cast<int>(c.y()) + r); ++y) {
        if ((y & 1) != f) continue;
        for (int x = std::max(0, static_cast<int>(c.x()) - r);
             x <= std::min(w - 1, static_cast<int>(c.x()) + r); ++x)
          at(x, y) += s.value(x, y, scene_shift(f));
      }
    }
    if (tool)
      for (int y = f; y < h; y += 2)
        for (int x = 0; x < w; ++x) {
          double metal = 0.0;
          const double c = detail::shaft_sample(shaft, shaft_shift(f), x, y, metal);
          if (c > 0.0) at(x, y) = (1.0 - c) * at(x, y) + c * metal;
        }
  }
  // Markers added on their field (in place), the truth from the light they add after clipping.
  for (const auto& l : lights) {
    const int f = l.laser ? 0 : 1;
    auto& b = base[static_cast<std::size_t>(f)];
    const int r = static_cast<int>(std::ceil(l.disc ? l.size + 1.0 : 3.5 * l.size));
    double sw = 0.0, sx = 0.0, sy = 0.0, total = 0.0;
    for (int y = std::max(0, static_cast<int>(l.c.y()) - r);
         y <= std::min(h - 1, static_cast<int>(l.c.y()) + r); ++y) {
      if ((y & 1) != f) continue;
      for (int x = std::max(0, static_cast<int>(l.c.x()) - r);
           x <= std::min(w - 1, static_cast<int>(l.c.x()) + r); ++x) {
        double& v =
            b[static_cast<std::size_t>(y) * static_cast<std::size_t>(w) + static_cast<std::size_t>(x)];
        // Laser light is reflected by the tissue (scaled by its brightness); an LED emits.
        const double add = l.value(x, y) * (l.laser ? std::clamp(0.6 + 0.4 * v / 128.0, 0.5, 1.4) : 1.0);
        const double seen = std::clamp(v + add, 0.0, 255.0) - std::clamp(v, 0.0, 255.0);
        total += add;
        sw += seen;
        sx += seen * x;
        sy += seen * y;
        v += add;
      }
    }
    TruthMarker m;
    m.laser = l.laser;
    m.field = f == 0 ? Field::Even : Field::Odd;
    m.centre = l.c;
    m.extent = l.extent();
    m.amplitude = l.amp;
    m.faint = l.faint;
    m.visible_fraction = total > 0.0 ? sw / total : 0.0;
    m.visible = sw > 0.0 ? Vec2<double>(sx / sw, sy / sw) : l.c;
    fr.markers.push_back(m);
  }

  fr.image.resize(w, h);
  std::normal_distribution<double> noise(0.0, fr.noise);
  for (int y = 0; y < h; ++y) {
    const auto& b = base[static_cast<std::size_t>(y & 1)];
    for (int x = 0; x < w; ++x) {
      const double v =
          b[static_cast<std::size_t>(y) * static_cast<std::size_t>(w) + static_cast<std::size_t>(x)];
      fr.image(x, y) = static_cast<std::uint8_t>(std::clamp(std::round(v + noise(rng)), 0.0, 255.0));
    }
  }
  return fr;
}

/// Frames per category of the set.
inline constexpr int kFramesPerCategory = 20;

/// The whole set (every category, kFramesPerCategory frames each), built once per process.
inline const std::vector<RealFrame>& real_scene_set(std::uint64_t seed = 1) {
  static const std::vector<RealFrame> set = [seed] {
    std::vector<RealFrame> out;
    for (int c = 0; c < static_cast<int>(Category::kCount); ++c)
      for (int i = 0; i < kFramesPerCategory; ++i) {
        RealFrame f = make_frame(static_cast<Category>(c), i, seed);
        if (f.image.empty()) return std::vector<RealFrame>{};
        out.push_back(std::move(f));
      }
    return out;
  }();
  return set;
}

/// Figures of one category (or of all of them).
struct Score {
  int frames{0};
  int visible{0};  ///< visible truth markers
  int found{0};    ///< matched by a passing blob within the gate
  int faint_visible{0};
  int faint_found{0};
  int passing{0};  ///< passing blobs reported
  int false_markers{0};
  std::vector<double> errors;  ///< |centre - visible centroid| of the matched ones
  [[nodiscard]] double precision() const noexcept {
    return passing > 0 ? static_cast<double>(passing - false_markers) / passing : 1.0;
  }
  [[nodiscard]] double recall() const noexcept {
    return visible > 0 ? static_cast<double>(found) / visible : std::numeric_limits<double>::quiet_NaN();
  }
  [[nodiscard]] double faint_recall() const noexcept {
    return faint_visible > 0 ? static_cast<double>(faint_found) / faint_visible
                             : std::numeric_limits<double>::quiet_NaN();
  }
  [[nodiscard]] double median_error() const {
    if (errors.empty()) return std::numeric_limits<double>::infinity();
    std::vector<double> e = errors;
    std::nth_element(e.begin(), e.begin() + static_cast<std::ptrdiff_t>(e.size() / 2), e.end());
    return e[e.size() / 2];
  }
  void add(const Score& o) {
    frames += o.frames;
    visible += o.visible;
    found += o.found;
    faint_visible += o.faint_visible;
    faint_found += o.faint_found;
    passing += o.passing;
    false_markers += o.false_markers;
    errors.insert(errors.end(), o.errors.begin(), o.errors.end());
  }
};

/// Matching gate round a visible centroid, px: a blob farther off has not found the marker.
inline double gate(const TruthMarker& m) noexcept {
  return std::max(2.0, 0.5 * m.extent);
}

/// Scores one detection against the frame's truth. A passing blob is false unless it is the
/// first match of a visible marker, or lies on a marker too clipped to count (visible < 30 %).
/// The same for passing laser and LED blobs given apart (e.g. from two detectors).
inline Score score_blobs(const RealFrame& fr, std::span<const vision::Blob> passing_lasers,
                         std::span<const vision::Blob> passing_leds) {
  Score s;
  s.frames = 1;
  for (int list = 0; list < 2; ++list) {
    const bool laser = list == 0;
    const std::span<const vision::Blob> blobs = laser ? passing_lasers : passing_leds;
    std::vector<bool> used(blobs.size(), false);
    for (const auto& b : blobs) s.passing += b.snr_passed ? 1 : 0;
    for (const auto& m : fr.markers) {
      if (m.laser != laser || !m.is_visible()) continue;
      ++s.visible;
      s.faint_visible += m.faint ? 1 : 0;
      double best = gate(m);
      int bi = -1;
      for (std::size_t i = 0; i < blobs.size(); ++i) {
        if (!blobs[i].snr_passed || used[i]) continue;
        const double e = (blobs[i].centre - m.visible).norm();
        if (e < best) {
          best = e;
          bi = static_cast<int>(i);
        }
      }
      if (bi < 0) {
        if (std::getenv("TROCAR_EVAL_VERBOSE"))
          std::printf("  missed %s (%.1f, %.1f) extent %.1f amp %.0f visible %.2f [%s, %s]\n",
                      laser ? "laser" : "LED", m.visible.x(), m.visible.y(), m.extent, m.amplitude,
                      m.visible_fraction, kCategoryNames[static_cast<std::size_t>(fr.category)],
                      fr.photo.c_str());
        continue;
      }
      used[static_cast<std::size_t>(bi)] = true;
      ++s.found;
      s.faint_found += m.faint ? 1 : 0;
      s.errors.push_back(best);
    }
    for (std::size_t i = 0; i < blobs.size(); ++i) {
      if (!blobs[i].snr_passed || used[i]) continue;
      bool hidden_marker = false;
      for (const auto& m : fr.markers)
        if (m.laser == laser && !m.is_visible() && (blobs[i].centre - m.centre).norm() < m.extent + 2.0)
          hidden_marker = true;
      if (hidden_marker) {
        --s.passing;  // neither right nor wrong: the marker is mostly under saturation
        continue;
      }
      ++s.false_markers;
      if (std::getenv("TROCAR_EVAL_VERBOSE"))
        std::printf("  false %s (%.1f, %.1f) n=%d el=%.2f [%s, %s]\n", laser ? "laser" : "LED",
                    blobs[i].centre.x(), blobs[i].centre.y(), blobs[i].pixel_count, blobs[i].elongation,
                    kCategoryNames[static_cast<std::size_t>(fr.category)], fr.photo.c_str());
    }
  }
  return s;
}

inline Score score_frame(const RealFrame& fr, const vision::MarkerDetection& d) {
  const auto lasers = d.passing_lasers();
  const auto leds = d.passing_leds();
  if (!lasers || !leds) return score_blobs(fr, {}, {});
  return score_blobs(fr, *lasers, *leds);
}

/// Scores the detector with configuration `cfg` on every frame of `set`, each frame alone
/// (reset() before it: single, unrelated frames). Index kCount of the result is the total.
inline std::array<Score, 7> score_set(const std::vector<RealFrame>& set,
                                      const vision::MarkerDetectorConfig& cfg) {
  std::array<Score, 7> out{};
  auto det = vision::MarkerDetector<std::uint8_t>::create(cfg);
  if (!det) return out;
  for (const auto& fr : set) {
    det->reset();
    auto d = det->detect(fr.image.cview());
    if (!d) continue;
    const Score s = score_frame(fr, *d);
    out[static_cast<std::size_t>(fr.category)].add(s);
    out[6].add(s);
  }
  return out;
}

inline void print_scores(const std::array<Score, 7>& s) {
  std::printf(
      "| category | frames | visible | precision | recall | faint recall | false markers | median err px "
      "|\n");
  std::printf("|---|---|---|---|---|---|---|---|\n");
  for (std::size_t c = 0; c < 7; ++c) {
    const Score& q = s[c];
    std::printf("| %s | %d | %d | %.3f | %.3f | %.3f | %d | %.3f |\n", c < 6 ? kCategoryNames[c] : "all",
                q.frames, q.visible, q.precision(), q.recall(), q.faint_recall(), q.false_markers,
                q.median_error());
  }
}

}  // namespace trocar::test::real
