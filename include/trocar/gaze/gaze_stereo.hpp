// The 3-D point at the gaze from a rectified stereo pair (Gras 2016 §II.C: the reconstruction aimed
// at the fixation's neighbourhood only): a ZNCC patch match along the epipolar row, sub-pixel by a
// parabola, checked for texture, uniqueness and left-right consistency, with its depth sensitivity.
#pragma once

#include <algorithm>
#include <cmath>
#include <type_traits>

#include "trocar/core/image.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::gaze {

/// A rectified pair: both images share the focal length f (pixels) and the principal point's row;
/// the right camera sits `baseline` (m) along +x of the left one. A left pixel (u, v) at depth z
/// appears in the right image at (u - d, v) with d = f baseline / z - doffs, where doffs is the
/// difference of the principal points' columns (cx_right - cx_left; 0 for a symmetric pair).
struct RectifiedStereo {
  double f{800.0};   ///< pixels (> 0)
  double cx{319.5};  ///< left principal point, pixels
  double cy{239.5};
  double baseline{0.005};  ///< m (> 0)
  double doffs{0.0};       ///< cx_right - cx_left, pixels
};

/// Settings of the match.
struct GazeStereoConfig {
  int half_window{7};    ///< the patch is (2 h + 1)^2 pixels, h in [1, 32]
  int min_disparity{0};  ///< searched disparities [min, max], pixels (0 <= min < max)
  int max_disparity{128};
  double min_zncc{0.8};      ///< a match correlates at least this well, (0, 1]
  double min_contrast{2.0};  ///< standard deviation of the left patch, grey levels (>= 0)
  double uniqueness{0.05};   ///< the best score beats any other more than a pixel away by this, [0, 1)
  int max_lr_difference{1};  ///< left-right consistency: the reverse match within this, pixels (>= 0)
  double noise_sigma{1.0};   ///< image noise, grey levels (>= 0), for the reported disparity_sigma
};

/// A match at the gaze and its quality.
struct GazeStereoMatch {
  Vec3<double> p_camera{Vec3<double>::Zero()};  ///< the point in the left camera frame, m
  double disparity{0.0};                        ///< sub-pixel disparity d, pixels
  double zncc{0.0};                             ///< the correlation at the best integer disparity
  double second_zncc{-1.0};                     ///< the best other correlation peak (more than a pixel away)
  double contrast{0.0};                         ///< standard deviation of the left patch
  double depth_per_pixel{0.0};                  ///< |dz / dd| = z^2 / (f baseline), m per pixel of disparity
  /// Spread of the disparity from the image noise alone: noise_sigma sqrt(2 / sum I_x^2) over the
  /// left patch (the translation bound of a patch, both images noisy), pixels; and its depth.
  double disparity_sigma{0.0};
  double depth_sigma{0.0};
};

/// The pixel of a normalised screen position ((0, 0) top-left corner, (1, 1) bottom-right, the
/// image filling the screen), pixel centres at integers.
[[nodiscard]] inline Vec2<double> gaze_to_pixel(const Vec2<double>& gaze, int width, int height) noexcept {
  return Vec2<double>(gaze.x() * width - 0.5, gaze.y() * height - 0.5);
}

namespace detail {

/// Mean and standard deviation of a patch, and ZNCC between two patches of the same size.
template <class P>
struct Patch {
  const ImageView<const P>* img;
  int u0, v0, h;
  double mean{0.0}, sd{0.0};
  void stats() noexcept {
    double s = 0.0, s2 = 0.0;
    for (int y = v0 - h; y <= v0 + h; ++y) {
      const P* row = img->row(y);
      for (int x = u0 - h; x <= u0 + h; ++x) {
        const double g = static_cast<double>(row[x]);
        s += g;
        s2 += g * g;
      }
    }
    const double n = static_cast<double>((2 * h + 1) * (2 * h + 1));
    mean = s / n;
    sd = std::sqrt(std::max(0.0, s2 / n - mean * mean));
  }
};

template <class P>
double zncc(const Patch<P>& a, const Patch<P>& b) noexcept {
  if (!(a.sd > 0.0) || !(b.sd > 0.0)) return -1.0;
  double s = 0.0;
  for (int y = -a.h; y <= a.h; ++y) {
    const P* ra = a.img->row(a.v0 + y);
    const P* rb = b.img->row(b.v0 + y);
    for (int x = -a.h; x <= a.h; ++x)
      s += (static_cast<double>(ra[a.u0 + x]) - a.mean) * (static_cast<double>(rb[b.u0 + x]) - b.mean);
  }
  const double n = static_cast<double>((2 * a.h + 1) * (2 * a.h + 1));
  return s / (n * a.sd * b.sd);
}

/// Best disparity of the patch `ref` of image `a` in image `b` along its row, looking at
/// u_b = u_a + sign * d for d in [lo, hi]; returns the best d and its score, and the best other
/// local maximum more than a pixel away. Scores outside the image are skipped.
template <class P>
int search(const Patch<P>& ref, const ImageView<const P>& b, int sign, int lo, int hi, double* best_score,
           double* second, double* scores) noexcept {
  int best = -1;
  *best_score = -2.0;
  for (int d = lo; d <= hi; ++d) {
    const int u = ref.u0 + sign * d;
    double sc = -2.0;
    if (u - ref.h >= 0 && u + ref.h < b.width()) {
      Patch<P> q{&b, u, ref.v0, ref.h};
      q.stats();
      sc = zncc(ref, q);
    }
    if (scores != nullptr) scores[d - lo] = sc;
    if (sc > *best_score) {
      *best_score = sc;
      best = d;
    }
  }
  if (second != nullptr && scores != nullptr) {
    // The best other local maximum: a broad peak around `best` is one peak, not an ambiguity.
    *second = -2.0;
    for (int d = lo; d <= hi; ++d) {
      if (std::abs(d - best) <= 1) continue;
      const double sc = scores[d - lo];
      const bool left_ok = d == lo || scores[d - 1 - lo] <= sc;
      const bool right_ok = d == hi || scores[d + 1 - lo] <= sc;
      if (left_ok && right_ok) *second = std::max(*second, sc);
    }
  }
  return best;
}

}  // namespace detail

/// The 3-D point at a left-image pixel (the gaze, see gaze_to_pixel) of a rectified pair: the
/// (2h+1)^2 left patch around the rounded pixel is correlated (ZNCC) with right patches at
/// u - d for d in [min_disparity, max_disparity]; the best d is refined by the parabola through
/// its neighbours' scores, then z = f baseline / (d + doffs), x = (u - cx) z / f, y = (v - cy) z / f.
/// Errors: kEmptyInput, kInvalidArgument (sizes differ, bad config), kNotFinite, kOutOfRange (the
/// patch leaves the image), kDegenerate (too little contrast, no unique peak, left-right check
/// failed), kNotVisible (best correlation under min_zncc), kSingular (non-positive d + doffs).
/// noexcept and allocation-free; cost (2h+1)^2 (max - min + 1) twice (the reverse check).
template <class P>
[[nodiscard]] Result<GazeStereoMatch> match_at_gaze(ImageView<const P> left, ImageView<const P> right,
                                                    const Vec2<double>& pixel, const RectifiedStereo& cam,
                                                    const GazeStereoConfig& c = {}) noexcept {
  static_assert(std::is_arithmetic_v<P>, "match_at_gaze: grey images (uint8, uint16, float)");
  constexpr int kMaxRange = 1024;
  if (left.empty() || right.empty()) return fail(Errc::kEmptyInput, "match_at_gaze: empty image");
  if (left.width() != right.width() || left.height() != right.height())
    return fail(Errc::kInvalidArgument, "match_at_gaze: the two images differ in size");
  if (c.half_window < 1 || c.half_window > 32 || c.min_disparity < 0 || c.max_disparity <= c.min_disparity ||
      c.max_disparity - c.min_disparity + 1 > kMaxRange || !(c.min_zncc > 0.0 && c.min_zncc <= 1.0) ||
      !(c.min_contrast >= 0.0) || !(c.uniqueness >= 0.0 && c.uniqueness < 1.0) || c.max_lr_difference < 0 ||
      !(c.noise_sigma >= 0.0) || !std::isfinite(c.noise_sigma))
    return fail(Errc::kInvalidArgument, "match_at_gaze: invalid GazeStereoConfig");
  if (!pixel.allFinite() || !std::isfinite(cam.f) || !std::isfinite(cam.cx) || !std::isfinite(cam.cy) ||
      !std::isfinite(cam.baseline) || !std::isfinite(cam.doffs))
    return fail(Errc::kNotFinite, "match_at_gaze: non-finite pixel or camera");
  if (!(cam.f > 0.0) || !(cam.baseline > 0.0))
    return fail(Errc::kInvalidArgument, "match_at_gaze: f and baseline must be positive");
  const int h = c.half_window;
  if (!(pixel.x() > -0.5 && pixel.x() < left.width() - 0.5 && pixel.y() > -0.5 &&
        pixel.y() < left.height() - 0.5))
    return fail(Errc::kOutOfRange, "match_at_gaze: the pixel lies outside the image");
  const int u = static_cast<int>(std::lround(pixel.x())), v = static_cast<int>(std::lround(pixel.y()));
  if (u - h - 1 < 0 || u + h + 1 >= left.width() || v - h < 0 || v + h >= left.height())
    return fail(Errc::kOutOfRange, "match_at_gaze: the patch leaves the image");

  detail::Patch<P> ref{&left, u, v, h};
  ref.stats();
  if (!std::isfinite(ref.sd)) return fail(Errc::kNotFinite, "match_at_gaze: non-finite pixels");
  if (ref.sd < c.min_contrast || !(ref.sd > 0.0))
    return fail(Errc::kDegenerate, "match_at_gaze: too little texture around the gaze");

  double scores[kMaxRange];
  double best_score = -2.0, second = -2.0;
  const int d =
      detail::search(ref, right, -1, c.min_disparity, c.max_disparity, &best_score, &second, scores);
  if (d < 0 || !std::isfinite(best_score))
    return fail(Errc::kNotVisible, "match_at_gaze: no match in the range");
  if (best_score < c.min_zncc)
    return fail(Errc::kNotVisible, "match_at_gaze: the best correlation is too low");
  if (second > best_score - c.uniqueness)
    return fail(Errc::kDegenerate, "match_at_gaze: no unique correlation peak (repetitive texture)");

  // Left-right consistency: the right patch matched back into the left image.
  detail::Patch<P> back{&right, u - d, v, h};
  back.stats();
  double back_score = -2.0;
  const int d_back =
      detail::search(back, left, +1, c.min_disparity, c.max_disparity, &back_score, nullptr, nullptr);
  if (d_back < 0 || std::abs(d_back - d) > c.max_lr_difference)
    return fail(Errc::kDegenerate, "match_at_gaze: left-right consistency check failed");

  // Sub-pixel: the parabola through the scores at d - 1, d, d + 1 (when both neighbours exist).
  double sub = static_cast<double>(d);
  if (d > c.min_disparity && d < c.max_disparity) {
    const double a = scores[d - 1 - c.min_disparity], b = scores[d - c.min_disparity],
                 e = scores[d + 1 - c.min_disparity];
    const double den = a - 2.0 * b + e;
    if (a > -2.0 && e > -2.0 && den < 0.0) sub += std::clamp(0.5 * (a - e) / den, -0.5, 0.5);
  }
  const double dd = sub + cam.doffs;
  if (!(dd > 0.0)) return fail(Errc::kSingular, "match_at_gaze: disparity + doffs is not positive");
  GazeStereoMatch m;
  const double z = cam.f * cam.baseline / dd;
  m.p_camera = Vec3<double>((pixel.x() - cam.cx) * z / cam.f, (pixel.y() - cam.cy) * z / cam.f, z);
  m.disparity = sub;
  m.zncc = best_score;
  m.second_zncc = second;
  m.contrast = ref.sd;
  m.depth_per_pixel = z * z / (cam.f * cam.baseline);
  double gx2 = 0.0;
  for (int y = v - h; y <= v + h; ++y) {
    const P* row = left.row(y);
    for (int x = u - h; x <= u + h; ++x) {
      const double gx = 0.5 * (static_cast<double>(row[x + 1]) - static_cast<double>(row[x - 1]));
      gx2 += gx * gx;
    }
  }
  m.disparity_sigma = gx2 > 0.0 ? c.noise_sigma * std::sqrt(2.0 / gx2) : 0.0;
  m.depth_sigma = m.depth_per_pixel * m.disparity_sigma;
  return m;
}

}  // namespace trocar::gaze
