// The LED stage (Krupa 2003 §III, Fig. 6): after the detector's high-pass filter and motion
// matching, edges on the filtered LED field and ellipses fitted to every contour of each LED give
// p1, p2, p3 ordered from the laser spot's side, and the roll feature (axis ratio, §IV).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <span>
#include <vector>

#include "trocar/core/image.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/geometry/ellipse.hpp"
#include "trocar/vision/blink_filter.hpp"
#include "trocar/vision/blob.hpp"
#include "trocar/vision/edges.hpp"

namespace trocar::vision {

/// The roll feature: the minor/major semi-axis ratio of the LED ellipses and its standard deviation.
template <Scalar S>
struct RollFeature {
  S ratio{0};  ///< inverse-variance weighted mean of b / a, in (0, 1]
  S sigma{0};  ///< its standard deviation from the ellipses' covariances (first order), > 0
};

/// The roll feature of a set of ellipses (Krupa 2003 §IV: the slow roll servo regulates it).
/// kEmptyInput for no ellipse, kInsufficientData when an ellipse has no covariance (fitted without
/// quality or from 5 points: its uncertainty is unknown).
template <Scalar S>
[[nodiscard]] Result<RollFeature<S>> roll_feature(std::span<const geometry::Ellipse<S>> ellipses) noexcept {
  if (ellipses.empty()) return fail(Errc::kEmptyInput, "roll_feature: no ellipse");
  S wsum = 0, rsum = 0;
  bool all_have_cov = true;
  for (const auto& e : ellipses) {
    if (!(e.a > S(0)) || !(e.b > S(0)))
      return fail(Errc::kInvalidArgument, "roll_feature: non-positive semi-axis");
    const S r = e.b / e.a;
    // d(b/a) = db / a - b da / a^2.
    const S ga = -e.b / (e.a * e.a), gb = S(1) / e.a;
    const S var =
        ga * ga * e.covariance(2, 2) + gb * gb * e.covariance(3, 3) + S(2) * ga * gb * e.covariance(2, 3);
    if (!(var > S(0))) {
      all_have_cov = false;
      continue;
    }
    wsum += S(1) / var;
    rsum += r / var;
  }
  // Without every covariance the uncertainty is unknown: never report it as zero.
  if (!all_have_cov || !(wsum > S(0)))
    return fail(Errc::kInsufficientData, "roll_feature: an ellipse has no covariance (sigma unknown)");
  RollFeature<S> f;
  f.ratio = rsum / wsum;
  f.sigma = std::sqrt(S(1) / wsum);
  return f;
}

/// The blink filter's 5 x 5 support at frame pixel (x, y) holds a clipped pixel (>= sat) of either
/// field: its response there is a saturated edge's field difference (or nothing), not LED light.
template <class Pixel>
[[nodiscard]] bool blink_support_clipped(ImageView<const Pixel> frame, int x, int y, int sat) noexcept {
  for (int j = -2; j <= 2; ++j) {
    const auto* row = frame.row(reflect101(y + j, frame.height()));
    for (int i = -2; i <= 2; ++i)
      if (static_cast<int>(row[reflect101(x + i, frame.width())]) >= sat) return true;
  }
  return false;
}

/// An LED centre from its observable pixels only (BasicLedStage::masked_centre()).
struct MaskedLedCentre {
  Vec2<double> centre{0.0, 0.0};  ///< frame pixels
  int used{0};                    ///< pixels weighted (observable, and so is their mirror image)
  int masked{0};  ///< pixels above the weight floor whose filter support touches clipped pixels
};

/// The centre of an LED that lies near clipped pixels, treating the pixels whose blink-filter support
/// touches them as missing data: a pixel counts only when it and its mirror image about the current
/// centre are both observable LED pixels, so that for a centrally symmetric LED image the missing
/// side does not pull the centroid (iterated from the observable centroid). The LED pixels and
/// weights are the blob's (its detected pixels and their responses); a blob without pixels takes
/// the high-pass response on the LED field (row k = frame row 2k + f) in its box plus `margin`, less
/// a fifth of its observable peak. Without masked pixels the result is the plain weighted centroid.
/// kNotVisible when no observable weight is left, kOutOfRange for a region over 48 x 48.
template <class Pixel>
[[nodiscard]] Result<MaskedLedCentre> masked_led_centre(ImageView<const Pixel> frame,
                                                        ImageView<const float> led_field, Field field,
                                                        const Blob& b, int margin, int sat) noexcept {
  constexpr int kMax = 48;  // region side limit, frame columns x field rows
  const int f = first_row(field);
  const int m = std::max(margin, 0);
  const int x0 = std::max(b.bbox.x - m, 0), x1 = std::min(b.bbox.right() + m, led_field.width());
  const int k0 = std::max((b.bbox.y - m - f + 1) / 2, 0);
  const int k1 =
      std::min((b.bbox.bottom() + m - f + 1) / 2, std::min(led_field.height(), frame.height() / 2));
  if (x1 <= x0 || k1 <= k0) return fail(Errc::kNotVisible, "masked_led_centre: empty region");
  if (x1 - x0 > kMax || k1 - k0 > kMax)
    return fail(Errc::kOutOfRange, "masked_led_centre: LED region too large");
  const auto at = [&](int x, int k) noexcept { return static_cast<std::size_t>((k - k0) * kMax + (x - x0)); };
  std::array<std::uint8_t, kMax * kMax> bad{};
  std::array<float, kMax * kMax> w{};
  float peak = 0.0f;
  for (int k = k0; k < k1; ++k)
    for (int x = x0; x < x1; ++x) {
      const bool clipped = blink_support_clipped<Pixel>(frame, x, 2 * k + f, sat);
      bad[at(x, k)] = clipped ? 1 : 0;
      if (!clipped) peak = std::max(peak, led_field(x, k));
    }
  if (!b.pixels.empty()) {
    for (const BlobPixel& p : b.pixels) {
      const int k = (p.y - f) / 2;
      if (p.x >= x0 && p.x < x1 && k >= k0 && k < k1) w[at(p.x, k)] = std::max(p.response, 0.0f);
    }
  } else {
    for (int k = k0; k < k1; ++k)
      for (int x = x0; x < x1; ++x) w[at(x, k)] = std::max(0.0f, led_field(x, k) - 0.2f * peak);
  }
  MaskedLedCentre out;
  for (int k = k0; k < k1; ++k)
    for (int x = x0; x < x1; ++x)
      if (bad[at(x, k)] && w[at(x, k)] > 0.0f) ++out.masked;
  bool symmetric = false;  // the first pass: every observable pixel
  for (int it = 0; it < (out.masked > 0 ? 40 : 1); ++it) {
    double sw = 0.0, sx = 0.0, sy = 0.0;
    int used = 0;
    for (int k = k0; k < k1; ++k)
      for (int x = x0; x < x1; ++x) {
        const double wx = w[at(x, k)];
        if (bad[at(x, k)] || !(wx > 0.0)) continue;
        double wx_used = wx;
        if (symmetric) {  // times the observable fraction at the mirror image (bilinear, field rows)
          const double xm = 2.0 * out.centre.x() - x;
          const double km = (2.0 * out.centre.y() - (2 * k + f) - f) / 2.0;
          const int xa = static_cast<int>(std::floor(xm)), ka = static_cast<int>(std::floor(km));
          const double tx = xm - xa, tk = km - ka;
          double frac = 0.0;
          for (int j = 0; j < 2; ++j)
            for (int i = 0; i < 2; ++i) {
              const int xi = xa + i, ki = ka + j;
              if (xi < x0 || xi >= x1 || ki < k0 || ki >= k1 || bad[at(xi, ki)] || !(w[at(xi, ki)] > 0.0f))
                continue;
              frac += (i ? tx : 1.0 - tx) * (j ? tk : 1.0 - tk);
            }
          wx_used = wx * frac;
          if (!(wx_used > 0.0)) continue;
        }
        sw += wx_used;
        sx += wx_used * x;
        sy += wx_used * (2 * k + f);
        ++used;
      }
    if (!(sw > 0.0)) return fail(Errc::kNotVisible, "masked_led_centre: no observable LED light");
    out.centre = Vec2<double>(sx / sw, sy / sw);
    out.used = used;
    symmetric = true;
  }
  return out;
}

/// Parameters of BasicLedStage::process(), for ellipses fitted in scalar S.
template <Scalar S>
struct BasicLedStageConfig {
  EdgeConfig edges{};  ///< edge detection on each LED's region of interest
  int roi_margin{4};   ///< frame pixels added around each blob's bounding box
  /// The S/N safety test of §III: fewer detected pixels in an LED returns Errc::kSafetyStop.
  int min_pixels{8};
  int min_contour_points{10};            ///< a shorter longest contour chain returns Errc::kNotVisible
  geometry::EllipseFitOptions<S> fit{};  ///< ellipse fit (geometric by default)
  /// Largest allowed RMS distance of the three centres from their line, as a fraction of the
  /// p1-p3 distance; beyond it Errc::kDegenerate (the three ellipses are not one tool's LEDs).
  S max_collinearity_ratio{S(0.05)};
  /// Direction (frame pixels) from p1 towards p3, e.g. the previous frame's axis. Without it (and
  /// without spot) the axis points right (or down when vertical): p1 is the leftmost (or topmost).
  std::optional<Vec2<S>> axis_hint{};
  /// The laser spot's image (frame pixels): p1 is the LED on its side, as in the paper (P1 is the
  /// LED nearest the organ). Takes precedence over axis_hint; process(frame, detection) sets it
  /// from the detection's laser centre.
  std::optional<Vec2<S>> spot{};
};

/// Three LED ellipses ordered along the tool axis.
template <Scalar S>
struct BasicLedEllipses {
  std::array<geometry::Ellipse<S>, 3> leds{};  ///< p1, p2, p3 = leds[i].center, frame pixels
  std::array<int, 3> blob_index{};             ///< index of each LED's blob in the input span
  Vec2<S> axis{S(1), S(0)};                    ///< unit direction p1 -> p3 (least-squares line)
  S collinearity_rms{0};                       ///< RMS distance of p1, p2, p3 from their line, pixels
  S collinearity_ratio{0};                     ///< collinearity_rms / |p3 - p1|
  RollFeature<S> roll{};                       ///< minor/major semi-axis ratio (§IV)
  bool ordered_by_spot{false};                 ///< p1 was taken on the laser spot's side
  std::array<int, 3> contour_count{};          ///< merged contour chains fitted per LED (p1..p3)
};

/// The double-precision configuration and result (what LedStage takes and returns).
using LedStageConfig = BasicLedStageConfig<double>;
using LedEllipses = BasicLedEllipses<double>;

/// From the detector's LED blobs to three ellipses. The image is the detector's high-pass filter
/// response restricted to the LED field: row k of `led_field` is frame row 2k + f, column x is
/// frame column x (as ImageView::field() gives it). Blob coordinates are frame coordinates.
/// Each blob's bounding box (plus a margin) is a region of interest; its longest merged contour,
/// mapped to frame coordinates, is fitted by an ellipse. Allocation-free after the first frame
/// (or after reserve()). A class template, so that only a translation unit that calls process()
/// compiles the ellipse fit (an eigen decomposition); `LedStage` is the double version.
template <Scalar S>
class BasicLedStage {
 public:
  /// Grows its workspace on demand (allocating only for an LED larger than any before).
  BasicLedStage() = default;
  /// Fixed workspace, see reserve().
  BasicLedStage(int roi_width, int roi_field_rows, int max_points) {
    reserve(roi_width, roi_field_rows, max_points);
  }

  /// Warm-up that fixes the workspace: regions of interest up to `roi_width` x `roi_field_rows`
  /// and contours of up to `max_points` points. After it process() never allocates; a larger LED
  /// returns Errc::kOutOfRange.
  void reserve(int roi_width, int roi_field_rows, int max_points) {
    edges_.reserve(roi_width, roi_field_rows);
    for (auto& c : contours_) c.reserve(static_cast<std::size_t>(std::max(max_points, 0)));
    fixed_ = true;
  }

  /// The settings' ranges: min_pixels >= 1, roi_margin in [0, 1024], min_contour_points >= 6 (an
  /// ellipse's quality needs 6), max_collinearity_ratio in (0, 1], a finite non-zero axis_hint.
  [[nodiscard]] static Status check(const BasicLedStageConfig<S>& cfg) noexcept {
    if (cfg.min_pixels < 1 || cfg.roi_margin < 0 || cfg.roi_margin > 1024 || cfg.min_contour_points < 6)
      return fail(Errc::kInvalidArgument,
                  "LedStage: min_pixels >= 1, roi_margin in [0, 1024], min_contour_points >= 6");
    if (!(cfg.max_collinearity_ratio > S(0) && cfg.max_collinearity_ratio <= S(1)))
      return fail(Errc::kInvalidArgument, "LedStage: max_collinearity_ratio must be in (0, 1]");
    if (cfg.axis_hint && !(cfg.axis_hint->allFinite() && cfg.axis_hint->squaredNorm() > S(0)))
      return fail(Errc::kInvalidArgument, "LedStage: axis_hint must be finite and non-zero");
    if (cfg.spot && !cfg.spot->allFinite())
      return fail(Errc::kInvalidArgument, "LedStage: spot must be finite");
    return ok();
  }

  /// Errors: invalid settings (kInvalidArgument, see check()), fewer than 3 blobs (kNotVisible), a blob of
  /// another field (kInvalidArgument), an LED that failed the detector's S/N check (Blob::snr_passed) or is
  /// below min_pixels (kSafetyStop), no usable contour (kNotVisible), an ellipse fit error (its code),
  /// coincident or non-collinear centres (kDegenerate).
  [[nodiscard]] Result<BasicLedEllipses<S>> process(ImageView<const float> led_field, Field field,
                                                    std::span<const Blob> blobs,
                                                    const BasicLedStageConfig<S>& cfg = {}) noexcept {
    TROCAR_TRY(check(cfg));
    if (led_field.empty()) return fail(Errc::kEmptyInput, "LedStage: empty LED field image");
    if (blobs.size() < 3) return fail(Errc::kNotVisible, "LedStage: fewer than 3 LED blobs");
    // The three largest blobs are the LEDs.
    std::array<int, 3> pick{-1, -1, -1};
    for (int i = 0; i < static_cast<int>(blobs.size()); ++i) {
      if (blobs[static_cast<std::size_t>(i)].field != field)
        return fail(Errc::kInvalidArgument, "LedStage: a blob of the other field");
      int pos = 3;
      while (pos > 0 &&
             (pick[static_cast<std::size_t>(pos - 1)] < 0 ||
              blobs[static_cast<std::size_t>(pick[static_cast<std::size_t>(pos - 1)])].pixel_count <
                  blobs[static_cast<std::size_t>(i)].pixel_count))
        --pos;
      if (pos < 3) {
        for (int k = 2; k > pos; --k)
          pick[static_cast<std::size_t>(k)] = pick[static_cast<std::size_t>(k - 1)];
        pick[static_cast<std::size_t>(pos)] = i;
      }
    }
    for (int k = 0; k < 3; ++k) {  // every LED's S/N verdict before any work on one of them
      const Blob& b = blobs[static_cast<std::size_t>(pick[static_cast<std::size_t>(k)])];
      if (!b.snr_passed || b.pixel_count < cfg.min_pixels)
        return fail(Errc::kSafetyStop,
                    "LedStage: an LED failed the detector's S/N check or has fewer than min_pixels pixels");
    }
    std::array<geometry::Ellipse<S>, 3> fits{};
    std::array<Vec2<S>, 3> centres{};
    for (int k = 0; k < 3; ++k)
      centres[static_cast<std::size_t>(k)] =
          blobs[static_cast<std::size_t>(pick[static_cast<std::size_t>(k)])].centre.template cast<S>();
    std::array<int, 3> chains{};
    for (int k = 0; k < 3; ++k) {
      const Blob& b = blobs[static_cast<std::size_t>(pick[static_cast<std::size_t>(k)])];
      auto fit = fit_blob(led_field, field, b, cfg, contours_[static_cast<std::size_t>(k)], centres, k,
                          &chains[static_cast<std::size_t>(k)]);
      if (!fit) return fit.error();
      fits[static_cast<std::size_t>(k)] = *fit;
    }
    // Least-squares line through the centres.
    Vec2<S> mean = Vec2<S>::Zero();
    for (const auto& e : fits) mean += e.center;
    mean /= S(3);
    Mat2<S> scatter = Mat2<S>::Zero();
    for (const auto& e : fits) scatter += (e.center - mean) * (e.center - mean).transpose();
    const S tr = scatter.trace(), det = scatter.determinant();
    const S disc = std::sqrt(std::max(S(0), S(0.25) * tr * tr - det));
    const S lmax = S(0.5) * tr + disc, lmin = std::max(S(0), S(0.5) * tr - disc);
    if (!(lmax > S(1e-12))) return fail(Errc::kDegenerate, "LedStage: the LED centres coincide");
    Vec2<S> dir(scatter(0, 1), lmax - scatter(0, 0));
    if (dir.squaredNorm() < S(1e-24)) dir = Vec2<S>(lmax - scatter(1, 1), scatter(0, 1));
    dir.normalize();
    bool by_spot = false;
    if (cfg.spot) {
      // p1 on the spot's side: the axis points away from the spot (its projection is before p1).
      const S t = (*cfg.spot - mean).dot(dir);
      if (t != S(0)) {
        if (t > S(0)) dir = -dir;
        by_spot = true;
      }
    }
    if (by_spot) {
    } else if (cfg.axis_hint) {
      if (dir.dot(*cfg.axis_hint) < S(0)) dir = -dir;
    } else if (std::abs(dir.x()) >= std::abs(dir.y()) ? dir.x() < S(0) : dir.y() < S(0)) {
      dir = -dir;
    }
    std::array<int, 3> order{0, 1, 2};
    std::array<S, 3> proj{};
    for (int k = 0; k < 3; ++k)
      proj[static_cast<std::size_t>(k)] = (fits[static_cast<std::size_t>(k)].center - mean).dot(dir);
    std::sort(order.begin(), order.end(), [&](int i, int j) {
      return proj[static_cast<std::size_t>(i)] < proj[static_cast<std::size_t>(j)];
    });
    BasicLedEllipses<S> out;
    for (int k = 0; k < 3; ++k) {
      out.leds[static_cast<std::size_t>(k)] =
          fits[static_cast<std::size_t>(order[static_cast<std::size_t>(k)])];
      out.blob_index[static_cast<std::size_t>(k)] =
          pick[static_cast<std::size_t>(order[static_cast<std::size_t>(k)])];
      out.contour_count[static_cast<std::size_t>(k)] =
          chains[static_cast<std::size_t>(order[static_cast<std::size_t>(k)])];
    }
    out.ordered_by_spot = by_spot;
    out.axis = dir;
    out.collinearity_rms = std::sqrt(lmin / S(3));
    const S span13 = (out.leds[2].center - out.leds[0].center).norm();
    if (!(span13 > S(0))) return fail(Errc::kDegenerate, "LedStage: the LED centres coincide");
    out.collinearity_ratio = out.collinearity_rms / span13;
    if (out.collinearity_ratio > cfg.max_collinearity_ratio)
      return fail(Errc::kDegenerate, "LedStage: the three LED centres are not collinear");
    auto roll = roll_feature<S>(out.leds);
    if (!roll) return roll.error();
    out.roll = *roll;
    return out;
  }

  /// Contour points (frame coordinates) fitted for the k-th picked blob of the last process() call,
  /// in the order of the blobs picked (not of p1..p3); for display and tests.
  [[nodiscard]] std::span<const Vec2<S>> contour(int k) const noexcept {
    return contours_[static_cast<std::size_t>(std::clamp(k, 0, 2))];
  }

  /// The ellipse of one blob: edges on its region of interest, then one fit to the points of every
  /// merged contour chain of the LED (a contour broken by noise or a highlight keeps all its
  /// pieces). A chain belongs to the LED when its mean point is nearer this blob's centre than any
  /// other of `centres` (index `self`); `chains` receives how many were fitted.
  [[nodiscard]] Result<geometry::Ellipse<S>> fit_blob(ImageView<const float> led_field, Field field,
                                                      const Blob& b, const BasicLedStageConfig<S>& cfg,
                                                      std::vector<Vec2<S>>& pts,
                                                      std::span<const Vec2<S>> centres = {}, int self = -1,
                                                      int* chains = nullptr) noexcept {
    const int f = first_row(field);
    const int m = std::max(cfg.roi_margin, 0);
    const int x0 = std::max(b.bbox.x - m, 0);
    const int x1 = std::min(b.bbox.right() + m, led_field.width());
    // Field rows k whose frame row 2k + f lies in [y - m, bottom + m).
    const int fy0 = b.bbox.y - m - f;
    const int k0 = std::max(fy0 <= 0 ? 0 : (fy0 + 1) / 2, 0);
    const int k1 = std::min((b.bbox.bottom() + m - f + 1) / 2, led_field.height());
    if (x1 - x0 < 3 || k1 - k0 < 3)
      return fail(Errc::kNotVisible, "LedStage: LED region of interest too small");
    auto roi = led_field.roi(Rect{x0, k0, x1 - x0, k1 - k0});
    if (!roi) return roi.error();
    TROCAR_TRY(edges_.detect(*roi, cfg.edges));
    const auto to_frame = [&](const EdgePoint& p) noexcept {
      return Vec2<S>(static_cast<S>(x0) + static_cast<S>(p.x),
                     S(2) * (static_cast<S>(k0) + static_cast<S>(p.y)) + static_cast<S>(f));
    };
    const Vec2<S> own = b.centre.template cast<S>();
    const auto belongs = [&](std::span<const EdgePoint> chain) noexcept {
      Vec2<S> c = Vec2<S>::Zero();
      for (const EdgePoint& p : chain) c += to_frame(p);
      c /= static_cast<S>(chain.size());
      const S d = (c - own).squaredNorm();
      for (int i = 0; i < static_cast<int>(centres.size()); ++i)
        if (i != self && (c - centres[static_cast<std::size_t>(i)]).squaredNorm() < d) return false;
      return true;
    };
    std::size_t total = 0;
    int used = 0;
    for (const EdgeChain& c : edges_.chains()) {
      const auto chain = edges_.chain_points(c);
      if (!chain.empty() && belongs(chain)) {
        total += chain.size();
        ++used;
      }
    }
    if (used == 0 || total < static_cast<std::size_t>(cfg.min_contour_points))
      return fail(Errc::kNotVisible, "LedStage: no LED contour long enough");
    if (total > pts.capacity()) {
      if (fixed_) return fail(Errc::kOutOfRange, "LedStage: LED contour longer than the reserved max_points");
      try {
        pts.reserve(total);
      } catch (...) {
        return fail(Errc::kOutOfRange, "LedStage: out of memory for the LED contour");
      }
    }
    pts.clear();
    for (const EdgeChain& c : edges_.chains()) {
      const auto chain = edges_.chain_points(c);
      if (chain.empty() || !belongs(chain)) continue;
      for (const EdgePoint& p : chain) pts.push_back(to_frame(p));
    }
    if (chains) *chains = used;
    return geometry::fit_ellipse<S>(pts, cfg.fit);
  }

  /// The adapter from the marker detector (Krupa 2003 §III's order: the detector's high-pass
  /// filter and motion matching first, then edges): the LEDs are the detection's
  /// leds_for_servo() (only passing blobs, in the expected number, else its kSafetyStop); the
  /// stage's input is the detector's high-pass response (blink_response_at) around each LED on the
  /// LED field of `frame`; p1 is taken on the side of the detection's laser centre when it passed
  /// (else as cfg says). `Detection` is vision::MarkerDetection (a template, so that this header
  /// does not include the detector). Allocation-free after the first frame of a given size.
  template <class Pixel, class Detection>
  [[nodiscard]] Result<BasicLedEllipses<S>> process(ImageView<const Pixel> frame, const Detection& detection,
                                                    const BasicLedStageConfig<S>& cfg = {}) noexcept {
    auto leds = detection.leds_for_servo();
    if (!leds) return leds.error();
    if (leds->empty()) return fail(Errc::kNotVisible, "LedStage: no LED blob");
    const Field field = (*leds)[0].field;
    TROCAR_TRY(fill_response(frame, field, *leds, cfg.roi_margin));
    BasicLedStageConfig<S> c = cfg;
    if (auto centre = detection.laser_centre()) c.spot = centre->uv.template cast<S>();
    return process(response_.cview(), field, *leds, c);
  }

  /// The LED field of the detector's high-pass response filled by the last adapter call (zero away
  /// from the LEDs); for display and tests.
  [[nodiscard]] ImageView<const float> response() const noexcept { return response_.cview(); }

  /// The edge detector (its chains and edge map describe the last region processed).
  [[nodiscard]] const EdgeDetector& edges() const noexcept { return edges_; }

 private:
  // The high-pass response (clamped at 0) on the LED field rows of the LEDs' regions of interest;
  // the previous call's regions are cleared first. Allocates only when the frame size changes.
  template <class Pixel>
  [[nodiscard]] Status fill_response(ImageView<const Pixel> frame, Field field, std::span<const Blob> leds,
                                     int margin) noexcept {
    if (frame.empty()) return fail(Errc::kEmptyInput, "LedStage: empty frame");
    const int w = frame.width(), h = frame.height() / 2;
    if (response_.width() != w || response_.height() != h) {
      if (fixed_ && !response_.empty())
        return fail(Errc::kOutOfRange, "LedStage: frame size differs from the first frame's");
      try {
        response_ = Image<float>(w, h, 0.0f);
      } catch (...) {
        return fail(Errc::kOutOfRange, "LedStage: out of memory for the LED field");
      }
      n_cleared_ = 0;
    }
    for (std::size_t i = 0; i < n_cleared_; ++i) {
      const Rect& r = cleared_[i];
      for (int k = r.y; k < r.bottom(); ++k) {
        float* row = response_.view().row(k);
        std::fill(row + r.x, row + r.right(), 0.0f);
      }
    }
    n_cleared_ = 0;
    const int f = first_row(field);
    const int m = std::max(margin, 0) + 3;  // the edge detector's gradient needs a border
    for (const Blob& b : leds) {
      const int x0 = std::max(0, b.bbox.x - m), x1 = std::min(w, b.bbox.right() + m);
      const int k0 = std::max(0, (b.bbox.y - m - f) / 2),
                k1 = std::min(h, (b.bbox.bottom() + m - f + 1) / 2 + 1);
      if (x1 <= x0 || k1 <= k0) continue;
      for (int k = k0; k < k1; ++k) {
        const int y = 2 * k + f;
        if (y >= frame.height()) break;
        float* row = response_.view().row(k);
        for (int x = x0; x < x1; ++x)
          row[x] = static_cast<float>(std::max<std::int32_t>(0, blink_response_at<Pixel>(frame, x, y)));
      }
      if (n_cleared_ < cleared_.size()) cleared_[n_cleared_++] = Rect{x0, k0, x1 - x0, k1 - k0};
    }
    return ok();
  }

  EdgeDetector edges_;
  std::array<std::vector<Vec2<S>>, 3> contours_{};
  Image<float> response_{};
  std::array<Rect, 8> cleared_{};
  std::size_t n_cleared_{0};
  bool fixed_{false};
};

/// The LED stage in double precision.
using LedStage = BasicLedStage<double>;

}  // namespace trocar::vision
