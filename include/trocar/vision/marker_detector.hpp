// The blinking-marker detector of Krupa 2003 §III, the pipeline: blink filter with per-field
// thresholds, combing suppression, sparse labelling, laser-spot centres, the S/N check, temporal
// confirmation and ROI tracking. Including this header gives the whole detector API.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <span>
#include <type_traits>
#include <vector>

#include <Eigen/Cholesky>

#include "trocar/core/image.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/types.hpp"
#include "trocar/vision/blink_filter.hpp"
#include "trocar/vision/blob.hpp"
#include "trocar/vision/combing.hpp"
#include "trocar/vision/faint_rescue.hpp"
#include "trocar/vision/field_motion.hpp"
#include "trocar/vision/labelling.hpp"
#include "trocar/vision/laser_pattern.hpp"
#include "trocar/vision/marker_config.hpp"
#include "trocar/vision/marker_detection.hpp"
#include "trocar/vision/occlusion.hpp"
#include "trocar/vision/saturation.hpp"
#include "trocar/vision/screened_scan.hpp"
#include "trocar/vision/spot_fit.hpp"
#include "trocar/vision/temporal_confirmation.hpp"

namespace trocar::vision {

/// The detector. Owns its workspace: the first frame (or a larger one) sizes it, later frames
/// allocate nothing. detect() is noexcept and returns clear errors for bad input.
template <BlinkPixel P>
class MarkerDetector {
 public:
  using Pixel = std::remove_const_t<P>;

  /// Checked construction.
  [[nodiscard]] static Result<MarkerDetector> create(const MarkerDetectorConfig& c) noexcept {
    TROCAR_TRY(check(c));
    MarkerDetector d;
    d.cfg_ = c;
    d.lowpass_ = FeatureLowPass(c.lowpass_alpha);
    if (!d.gen_.init()) return fail(Errc::kDeviceError, "MarkerDetector: out of memory");
    return d;
  }

  [[nodiscard]] static Status check(const MarkerDetectorConfig& c) noexcept {
    if (c.expected_lasers < 1 || c.expected_lasers > LaserPattern::kMax)
      return fail(Errc::kInvalidArgument, "MarkerDetector: expected_lasers must be in [1, 8]");
    if (c.expected_leds < 0 || c.expected_leds > 8)
      return fail(Errc::kInvalidArgument, "MarkerDetector: expected_leds must be in [0, 8]");
    if (c.threshold_even < 0 || c.threshold_odd < 0)
      return fail(Errc::kInvalidArgument, "MarkerDetector: thresholds must be >= 0 (0 = automatic)");
    if (c.threshold_even > kBlinkMaxResponse<Pixel> || c.threshold_odd > kBlinkMaxResponse<Pixel>)
      return fail(Errc::kOutOfRange, "MarkerDetector: threshold above the largest possible response");
    if (!(c.threshold_sigmas > 0.0 && c.threshold_sigmas < 1e3))
      return fail(Errc::kInvalidArgument, "MarkerDetector: threshold_sigmas must be in (0, 1000)");
    if (!(c.min_amplitude >= 0.0 && c.min_amplitude < 1e5))
      return fail(Errc::kInvalidArgument, "MarkerDetector: min_amplitude must be in [0, 1e5)");
    if (c.noise_rows < 1 || c.noise_rows > 4096)
      return fail(Errc::kInvalidArgument, "MarkerDetector: noise_rows must be in [1, 4096]");
    if (c.noise_row_samples < 0 || c.noise_row_samples > (1 << 20))
      return fail(Errc::kInvalidArgument, "MarkerDetector: noise_row_samples must be in [0, 2^20]");
    if (c.combing.half_width < 0 || c.combing.half_width > 16 || c.combing.max_shift < 0 ||
        c.combing.max_shift > 64 || c.combing.max_vertical < 0 || c.combing.max_vertical > 3)
      return fail(Errc::kInvalidArgument,
                  "MarkerDetector: combing half_width [0,16], max_shift [0,64], max_vertical [0,3]");
    if (!(c.combing.tolerance >= 0.0 && c.combing.tolerance < 1e6) ||
        !(c.combing.relative_tolerance >= 0.0 && c.combing.relative_tolerance <= 1.0) ||
        !(c.combing_sigmas >= 0.0 && c.combing_sigmas < 1e3) ||
        !(c.compensated_relative_tolerance >= 0.0 && c.compensated_relative_tolerance <= 1.0))
      return fail(Errc::kInvalidArgument, "MarkerDetector: combing tolerances out of range");
    if (c.min_blob_pixels < 1 || c.min_marker_pixels < 1)
      return fail(Errc::kInvalidArgument,
                  "MarkerDetector: min_blob_pixels and min_marker_pixels must be >= 1");
    if (!(c.min_marker_sigma >= 0.0 && c.min_marker_sigma <= 64.0))
      return fail(Errc::kInvalidArgument, "MarkerDetector: min_marker_sigma must be in [0, 64] px");
    if (c.max_blobs_per_field < 1 || c.max_blobs_per_field > 1024)
      return fail(Errc::kInvalidArgument, "MarkerDetector: max_blobs_per_field must be in [1, 1024]");
    if (c.roi_margin < 0 || c.roi_margin > 4096 || c.full_frame_every < 1)
      return fail(Errc::kInvalidArgument, "MarkerDetector: roi_margin in [0, 4096], full_frame_every >= 1");
    if (!(c.max_elongation >= 1.0 && c.max_elongation < 1e6))
      return fail(Errc::kInvalidArgument, "MarkerDetector: max_elongation must be finite and >= 1");
    if (!(c.border_fraction >= 0.0 && c.border_fraction <= 1.0))
      return fail(Errc::kInvalidArgument, "MarkerDetector: border_fraction must be in [0, 1]");
    if (!(c.faint_max_thresholds >= 1.0 && c.faint_max_thresholds <= 100.0))
      return fail(Errc::kInvalidArgument, "MarkerDetector: faint_max_thresholds must be in [1, 100]");
    if (c.max_split_pixels < 0)
      return fail(Errc::kInvalidArgument, "MarkerDetector: max_split_pixels must be >= 0");
    if (!(c.occlusion_fraction >= 0.0 && c.occlusion_fraction <= 1.0))
      return fail(Errc::kInvalidArgument, "MarkerDetector: occlusion_fraction must be in [0, 1]");
    if (!(c.lowpass_alpha > 0.0 && c.lowpass_alpha <= 1.0))
      return fail(Errc::kInvalidArgument, "MarkerDetector: lowpass_alpha must be in (0, 1]");
    if (!(c.confirm_radius >= 0.0 && c.confirm_radius < 1e4) || c.confirm_memory < 0 ||
        c.confirm_memory > 100000)
      return fail(Errc::kInvalidArgument,
                  "MarkerDetector: confirm_radius must be in [0, 1e4), confirm_memory in [0, 1e5]");
    if (c.max_candidates < 0)
      return fail(Errc::kInvalidArgument, "MarkerDetector: max_candidates must be >= 0");
    if (c.noise_every < 1 || c.noise_every > 100000)
      return fail(Errc::kInvalidArgument, "MarkerDetector: noise_every must be in [1, 100000]");
    if (c.servo_min_lasers < 0 || c.servo_min_lasers > c.expected_lasers)
      return fail(Errc::kInvalidArgument, "MarkerDetector: servo_min_lasers must be in [0, expected_lasers]");
    if (c.motion.max_dx < 0 || c.motion.max_dx > 32 || c.motion.max_dy < 0 || c.motion.max_dy > 8 ||
        c.motion.rows < 1 || c.motion.rows > 16 || c.motion.span < 16 || c.motion.span > 4096 ||
        !(c.motion_gain > 0.0 && c.motion_gain <= 1.0) ||
        !(c.motion_min_shift >= 0.0 && c.motion_min_shift < 1e3) || c.compensated_max_shift < 0 ||
        c.compensated_max_shift > 64)
      return fail(
          Errc::kInvalidArgument,
          "MarkerDetector: motion max_dx [0,32], max_dy [0,8], rows [1,16], span [16,4096], gain (0,1]");
    if (c.saturation.margin < 1 || c.saturation.margin > 16 || c.saturation.max_box < 8 ||
        c.saturation.max_box > 64 ||
        !(c.saturation.max_centre_sigma > 0.0 && c.saturation.max_centre_sigma < 1e3))
      return fail(Errc::kInvalidArgument,
                  "MarkerDetector: saturation margin [1,16], max_box [8,64], max_centre_sigma (0,1000)");
    const auto valid_field = [](Field f) noexcept { return f == Field::Even || f == Field::Odd; };
    if (!valid_field(c.laser_field) || !valid_field(c.first_field))
      return fail(Errc::kInvalidArgument, "MarkerDetector: laser_field and first_field must be Even or Odd");
    return ok();
  }

  [[nodiscard]] const MarkerDetectorConfig& config() const noexcept { return cfg_; }

  /// Detects the markers in a whole interlaced frame (using ROIs around the last detections when
  /// enabled, with fall-back to the full frame).
  [[nodiscard]] Result<MarkerDetection> detect(ImageView<const Pixel> frame) noexcept {
    gen_.bump();
    TROCAR_TRY(check_frame(frame));
    TROCAR_TRY(prepare(frame));
    frame = compensated(frame);
    const bool try_roi = cfg_.use_roi && tracking_ && frames_since_full_ + 1 < cfg_.full_frame_every &&
                         frame.width() == last_w_ && frame.height() == last_h_;
    if (try_roi) {
      build_rois(frame.rect());
      run(frame, std::span<const Rect>(rois_.data(), n_rois_), /*full=*/false);
      if (found_all()) {
        ++frames_since_full_;
        return finish();
      }
    }
    const Rect all = frame.rect();
    run(frame, std::span<const Rect>(&all, 1), /*full=*/true);
    frames_since_full_ = 0;
    return finish();
  }

  /// Detects the markers inside `roi` only (frame coordinates; the filter still reads the rows
  /// around it). kOutOfRange when the region is not inside the frame.
  [[nodiscard]] Result<MarkerDetection> detect(ImageView<const Pixel> frame, const Rect& roi) noexcept {
    gen_.bump();
    TROCAR_TRY(check_frame(frame));
    if (roi.empty()) return fail(Errc::kEmptyInput, "MarkerDetector: empty region of interest");
    if (!frame.rect().contains(roi))
      return fail(Errc::kOutOfRange, "MarkerDetector: region outside the frame");
    TROCAR_TRY(prepare(frame));
    frame = compensated(frame);
    run(frame, std::span<const Rect>(&roi, 1), /*full=*/true);
    return finish();
  }

  /// Detects the markers in a grabbed frame after checking its field parity: the frame's
  /// first_field must be the configuration's, else kSafetyStop and reset() (a field swap puts every
  /// marker into the other field).
  [[nodiscard]] Result<MarkerDetection> detect(const hw::InterlacedFrame<Pixel>& frame) noexcept {
    if (frame.first_field != cfg_.first_field) {
      reset();
      return fail(Errc::kSafetyStop,
                  "MarkerDetector: field parity flipped (frame's first_field is not the configured one)");
    }
    return detect(frame.image);
  }

  /// As detect(frame), and the strobe's lit fields must be the configuration's (lasers in
  /// laser_field, LEDs in the other one when expected_leds > 0), else kSafetyStop and reset().
  template <class Strobe>
  requires requires(const Strobe& m) {
    { m.lit_field(hw::MarkerGroup::Lasers) } -> std::same_as<Field>;
  }
  [[nodiscard]] Result<MarkerDetection> detect(const hw::InterlacedFrame<Pixel>& frame,
                                               const Strobe& strobe) noexcept {
    if (strobe.lit_field(hw::MarkerGroup::Lasers) != cfg_.laser_field ||
        (cfg_.expected_leds > 0 && strobe.lit_field(hw::MarkerGroup::Leds) != other(cfg_.laser_field))) {
      reset();
      return fail(Errc::kSafetyStop,
                  "MarkerDetector: field parity flipped (strobe's lit field is not the configured one)");
    }
    return detect(frame);
  }

  /// Forgets the tracking state (ROIs, low-pass, remembered laser pattern, confirmation history, the noise
  /// estimate). Earlier detections become stale.
  void reset() noexcept {
    gen_.bump();
    frames_since_reset_ = 0;
    tracking_ = false;
    have_noise_ = false;  // a new source may have another noise level: estimate on the next frame
    lowpass_.reset();
    pattern_.reset();
    frames_since_full_ = 0;
    confirm_.reset();
  }

 private:
  using A = BlinkAcc<Pixel>;

  // Keeps the candidates off the 2-pixel frame border, where reflection raises the noise gain
  // of the filter by a quarter (and a marker is cut anyway).
  struct Sink {
    BlobPixel* out;
    int cap;
    int n;
    int w, h;
    bool push(int x, int y, std::int32_t r) noexcept {
      if (x < 2 || y < 2 || x >= w - 2 || y >= h - 2) return true;
      if (n >= cap) return false;
      out[n++] = BlobPixel{x, y, static_cast<float>(r)};
      return true;
    }
  };
  using Run = CandidateRun;
  using Acc = CandidateSet;

  Status prepare(ImageView<const Pixel> frame) noexcept {
    const std::size_t w = static_cast<std::size_t>(frame.width());
    const std::size_t cap =
        cfg_.max_candidates > 0
            ? static_cast<std::size_t>(cfg_.max_candidates)
            : std::max<std::size_t>(4096, w * static_cast<std::size_t>(frame.height()) / 16);
    try {
      if (vbuf_.size() < w + 64) vbuf_.resize(w + 64);
      if (rbuf_.size() < w + 64) rbuf_.resize(w + 64);
      const std::size_t masks = (static_cast<std::size_t>(frame.height()) + 3) *
                                static_cast<std::size_t>(screen_words(frame.width()));
      if (mask_.size() < masks) mask_.resize(masks);
      if (rej_.size() < w + 1) rej_.resize(w + 1);
      const std::size_t ns = estimate_response_noise_samples(
          frame.width(), std::min(cfg_.noise_rows, frame.height() / 2), noise_step(frame.width()));
      if (noise_.size() < 2 * ns)
        noise_.resize(2 * ns);  // both fields' samples (estimate_response_noise_fields)
      if (stage_.size() < 2 * w) stage_.resize(2 * w);
      if (cfg_.compensate_motion) {
        const std::size_t n = w * static_cast<std::size_t>(frame.height());
        if (comp_.size() < n) comp_.resize(n);
        if (comp2_.size() < n) comp2_.resize(n);
        if (comp2_ready_.size() < static_cast<std::size_t>(frame.height()))
          comp2_ready_.resize(static_cast<std::size_t>(frame.height()));
        if (shift_work_.size() < field_shift_workspace(frame.width()))
          shift_work_.resize(field_shift_workspace(frame.width()));
        if (comp_row_.size() < compensate_workspace(frame.width()))
          comp_row_.resize(compensate_workspace(frame.width()));
        if (comp_row_i_.size() < compensate_workspace(frame.width()))
          comp_row_i_.resize(compensate_workspace(frame.width()));
      }
      if (cand_.size() < cap) {
        cand_.resize(cap);
        sorted_.resize(cap);
        runs_.resize(cap);
        accs_.resize(cap);
      }
      if (cfg_.saturation.enabled && sat_pix_.size() < kSatPixels) sat_pix_.resize(kSatPixels);
      if (blobs_.size() < 2 * static_cast<std::size_t>(cfg_.max_blobs_per_field))
        blobs_.resize(2 * static_cast<std::size_t>(cfg_.max_blobs_per_field));
    } catch (...) {
      // No dedicated code for allocation failure: reported as a device (host memory) error.
      return fail(Errc::kDeviceError, "MarkerDetector: out of memory for the workspace");
    }
    cap_ = static_cast<int>(
        std::min<std::size_t>(cap, static_cast<std::size_t>(std::numeric_limits<int>::max() / 2)));
    return ok();
  }

  // The frame the pipeline reads: with compensate_motion and a scene shift that pays, the frame
  // with its LED field resampled to the laser field's pose (run() moves LED blobs back).
  ImageView<const Pixel> compensated(ImageView<const Pixel> frame) noexcept {
    shift_ = FieldShift{};
    compensating_ = false;
    second_ = false;
    if (!cfg_.compensate_motion) return frame;
    // With a noise estimate (not the first frame after reset()): fields that differ by little more
    // than the noise (the mean |difference| of a pixel and the mean of two others is 0.98 sigma)
    // do not comb, and the search is skipped.
    if (have_noise_ && field_still_cost<Pixel>(frame, cfg_.laser_field, cfg_.motion) <
                           2.0 * std::max(sigma_[0], sigma_[1]) / kBlinkNoiseGain)
      return frame;
    shift_ = estimate_field_shift<Pixel>(frame, cfg_.laser_field, cfg_.motion, std::span(shift_work_));
    if (!shift_.worth(cfg_.motion_gain, cfg_.motion_min_shift)) return frame;
    raw_ = frame;
    const ImageView<Pixel> out(comp_.data(), frame.width(), frame.height(),
                               static_cast<std::ptrdiff_t>(frame.width() * sizeof(Pixel)));
    resample_field(frame, shift_.d, out);
    compensating_ = true;
    second_ = shift_.has_second;
    if (second_) {
      const ImageView<Pixel> o2(comp2_.data(), frame.width(), frame.height(),
                                static_cast<std::ptrdiff_t>(frame.width() * sizeof(Pixel)));
      comp2_view_ = o2;
      // 8-bit: resampled row by row where raw_combing() asks it (second_rows()), since it is read
      // only around the candidates the compensated frame keeps.
      if constexpr (std::is_same_v<Pixel, std::uint8_t>)
        std::fill(comp2_ready_.begin(), comp2_ready_.begin() + frame.height(), std::uint8_t{0});
      else
        resample_field(frame, shift_.second, o2);
    }
    return ImageView<const Pixel>(out);
  }

  // The LED field resampled to the laser field's pose (8-bit: the fixed-point version).
  void resample_field(ImageView<const Pixel> frame, const Vec2<double>& d, ImageView<Pixel> out) noexcept {
    if constexpr (std::is_same_v<Pixel, std::uint8_t>)
      compensate_field(frame, cfg_.laser_field, d, out, std::span(comp_row_i_));
    else
      compensate_field<Pixel>(frame, cfg_.laser_field, d, out, std::span(comp_row_));
  }

  // LED blobs found on the compensated frame lie at p - d: back to the frame's coordinates (the
  // pixels and box by the whole pixels and even rows nearest to d, keeping them on their field).
  void unshift_leds() noexcept {
    const Vec2<double> d = shift_.d;
    const int ix = static_cast<int>(std::lround(d.x()));
    const int iy = 2 * static_cast<int>(std::lround(d.y() / 2.0));
    Blob* led = blobs_.data() + cfg_.max_blobs_per_field;
    for (int i = 0; i < n_led_; ++i) {
      Blob& b = led[i];
      b.centroid += d;
      b.centre += d;
      b.bbox.x += ix;
      b.bbox.y += iy;
      for (const BlobPixel& q : b.pixels) {
        BlobPixel& m = const_cast<BlobPixel&>(q);  // the detector's own workspace
        m.x += ix;
        m.y += iy;
      }
    }
  }

  // One of the frames raw_combing() asks (the second motion's, the frame as it came): the
  // candidates of a run are tested through one CombingRow per row segment (the per-column work
  // shared, as the compensated frame's test does) with that frame's own motion hints per field.
  // Same decisions as is_combing() per pixel; only the speed differs.
  struct OtherFrameRow {
    CombingRow<Pixel> row;
    int y{-1};
    int x0{0}, end{-1};  // the segment `row` was started on
    std::array<CombingHint, 2> hint{};
  };

  // On a compensated frame, what moves on its own (an instrument over the scene) is combing of
  // the frame as it came: a candidate the compensated frame keeps is asked again there, at its
  // place in that frame (an LED field candidate moved back by the shift's whole pixels and rows).
  // `run_last` is the last column of the candidate's run (the segments end there).
  bool raw_combing(const BlobPixel& c, const CombingParams& cp, int run_last,
                   std::array<OtherFrameRow, 2>& rows) noexcept {
    if (!compensating_ || cp.test == CombingTest::Off) return false;
    const bool led_row = (c.y & 1) != first_row(cfg_.laser_field);
    // Asks `img` at the candidate's place there: LED field content at p sits at p + d - d_img.
    const auto ask = [&](ImageView<const Pixel> img, const Vec2<double>& d_img, const CombingParams& q,
                         OtherFrameRow& r) noexcept {
      int x = c.x, y = c.y, last = run_last;
      if (led_row) {
        const int ox = static_cast<int>(std::lround(c.x + shift_.d.x() - d_img.x())) - c.x;
        x = c.x + ox;
        last = run_last + ox;
        y = c.y + 2 * static_cast<int>(std::lround((shift_.d.y() - d_img.y()) / 2.0));
        if (x < 2 || y < 2 || x >= img.width() - 2 || y >= img.height() - 2) return false;
      }
      const bool second = img.data() == comp2_view_.data();
      CombingHint* hint = &r.hint[static_cast<std::size_t>(y & 1)];
      if (!CombingRow<Pixel>::supports(q)) {
        if (second) second_rows(y);
        return is_combing<const Pixel>(img, x, y, q, hint);
      }
      if (y != r.y || x < r.x0 || x > r.end) {
        if (second && y != r.y) second_rows(y);
        // A new segment from this pixel to the run's end, at most kMaxOtherSegment columns (the
        // cells are computed on demand, so a long segment costs only where pixels are asked).
        r.y = y;
        r.x0 = x;
        r.end = std::min({last, x + kMaxOtherSegment - 1, img.width() - 3});
        r.row.start(img, y, x, r.end, q, &tol_full_);
      }
      return r.row.test(x, hint);
    };
    // The configured search on the frame as it came and on the second motion's frame (an
    // instrument's (dis)occlusion and its motion's error need the range).
    // Without a second motion the frame as it came is asked only for strong candidates and near
    // the side borders: its wide search (2 max_shift + 1 shifts, 2 max_vertical rows) finds chance
    // matches in textured background for a weak marker's pattern, which the compensated frame kept.
    const bool strong =
        !(static_cast<double>(c.response) <=
          cfg_.faint_max_thresholds * static_cast<double>(thr_[static_cast<std::size_t>(c.y & 1)]));
    const int band = border_band(cp);
    const bool raw = cfg_.match_raw && (second_ || strong || c.x < band || c.x >= raw_.width() - band);
    // The second motion's frame first: an object moving on its own is most of what these explain.
    const bool hit = (second_ && ask(comp2_view_, shift_.second, cp, rows[0])) ||
                     (raw && ask(raw_, Vec2<double>::Zero(), cp, rows[1]));
    stats_.combing_raw += hit ? 1 : 0;
    return hit;
  }
  static constexpr int kMaxOtherSegment = 32;

  // The second motion's frame (8-bit) around row y: rows y - 5 .. y + 5, which a combing test of
  // row y reads, resampled where not done yet this frame.
  void second_rows(int y) noexcept {
    if constexpr (std::is_same_v<Pixel, std::uint8_t>) {
      const int h = raw_.height();
      const ImageView<Pixel> o2(comp2_.data(), raw_.width(), h,
                                static_cast<std::ptrdiff_t>(raw_.width() * sizeof(Pixel)));
      for (int r = std::max(0, y - 5), hi = std::min(h - 1, y + 5); r <= hi;) {
        if (comp2_ready_[static_cast<std::size_t>(r)] != 0) {
          ++r;
          continue;
        }
        int e = r;
        while (e + 1 <= hi && comp2_ready_[static_cast<std::size_t>(e + 1)] == 0) ++e;
        compensate_field_rows(raw_, cfg_.laser_field, shift_.second, o2, std::span(comp_row_i_), r, e + 1);
        std::fill(comp2_ready_.begin() + r, comp2_ready_.begin() + e + 1, std::uint8_t{1});
        r = e + 1;
      }
    } else {
      (void)y;
    }
  }

  // On a compensated frame an LED-field pixel at p shows the frame's LED field at p + d. Where
  // that lies outside the frame (or within the filter's 2-px support of its border) the pixel is
  // the resampling's clamped extrapolation, not content of the frame: its candidates are dropped.
  [[nodiscard]] bool outside_source(const BlobPixel& c) const noexcept {
    if (!compensating_ || (c.y & 1) == first_row(cfg_.laser_field)) return false;
    const double x = c.x + shift_.d.x(), y = c.y + shift_.d.y();
    return x < 2.0 || y < 2.0 || x > raw_.width() - 3.0 || y > raw_.height() - 3.0;
  }

  BlinkRowBuffers<Pixel> buffers() noexcept {
    return BlinkRowBuffers<Pixel>{std::span<A>(vbuf_), std::span<A>(rbuf_)};
  }

  // Column step of the noise estimate (noise_row_samples).
  int noise_step(int width) const noexcept {
    return 2 * (cfg_.noise_row_samples > 0 ? std::max(1, width / (2 * cfg_.noise_row_samples)) : 1);
  }

  void estimate_thresholds(ImageView<const Pixel> frame) noexcept {
    const int step = noise_step(frame.width());
    const std::span<A> half0 = std::span<A>(noise_).first(noise_.size() / 2);
    const std::span<A> half1 = std::span<A>(noise_).subspan(noise_.size() / 2);
    // Both fields in one pass when both thresholds come from the noise. The last estimate's median
    // bin starts each search (the same result, 2 counting passes instead of 11).
    const auto given = [&](int f) noexcept { return f == 0 ? cfg_.threshold_even : cfg_.threshold_odd; };
    const auto one = [&](int f) noexcept -> Result<double> {
      if (given(f) > 0) return fail(Errc::kInvalidArgument, "threshold given");  // not used
      return estimate_response_noise<Pixel>(frame, static_cast<Field>(f), cfg_.noise_rows, buffers(), step,
                                            half0, &noise_bin_[static_cast<std::size_t>(f)]);
    };
    const std::array<Result<double>, 2> est =
        given(0) <= 0 && given(1) <= 0
            ? estimate_response_noise_fields<Pixel>(frame, cfg_.noise_rows, buffers(), step, half0, half1,
                                                    &noise_bin_)
            : std::array<Result<double>, 2>{one(0), one(1)};
    for (int f = 0; f < 2; ++f) {
      if (given(f) > 0) {
        thr_[static_cast<std::size_t>(f)] = given(f);
        continue;
      }
      const Result<double>& s = est[static_cast<std::size_t>(f)];
      sigma_[static_cast<std::size_t>(f)] = s ? *s : 0.0;
      const double t = std::max(cfg_.threshold_sigmas * sigma_[static_cast<std::size_t>(f)],
                                cfg_.min_amplitude * kBlinkLitGain);
      thr_[static_cast<std::size_t>(f)] = static_cast<std::int32_t>(
          std::clamp(std::ceil(t), 1.0, static_cast<double>(kBlinkMaxResponse<Pixel>)));
    }
  }

  void run(ImageView<const Pixel> frame, std::span<const Rect> regions, bool full) noexcept {
    stats_ = MarkerStats{};
    stats_.full_frame = full;
    stats_.field_shift = shift_.d;
    stats_.compensated = compensating_;
    // The noise estimate: on every noise_every-th full-frame search (and on the first frame, and
    // when the frame size changes); in between the last thresholds are kept.
    const bool resized = frame.width() != noise_w_ || frame.height() != noise_h_;
    if (!have_noise_ || resized || (full && ++full_since_noise_ >= cfg_.noise_every)) {
      estimate_thresholds(frame);
      have_noise_ = true;
      full_since_noise_ = 0;
      noise_w_ = frame.width();
      noise_h_ = frame.height();
    }
    stats_.sigma = sigma_;
    stats_.threshold = thr_;
    // 1. Filter + threshold, sparse candidates.
    Sink sink{cand_.data(), cap_, 0, frame.width(), frame.height()};
    region_end_count_ = 0;
    for (const Rect& r : regions) {
      const bool ok = cfg_.screen_rows
                          ? screened_scan(frame, r, thr_, buffers(), mask_.data(), stage_.data(), sink)
                          : blink_scan<Pixel>(frame, r, thr_[0], thr_[1], buffers(), sink);
      if (!ok) stats_.overflow = true;
      region_end_[static_cast<std::size_t>(region_end_count_++)] = sink.n;
    }
    stats_.candidates = sink.n;
    // 2. Combing suppression, compacting in place (raster order kept).
    CombingParams cp = cfg_.combing;
    const double pix_sigma = std::max(sigma_[0], sigma_[1]) / kBlinkNoiseGain;
    if (cfg_.combing_sigmas > 0.0) cp.tolerance = std::max(cp.tolerance, cfg_.combing_sigmas * pix_sigma);
    // On a compensated frame the scene stands still: its test searches only the shift estimate's
    // residual motion (a wider search lets a textured other field explain faint markers away); the
    // frame as it came and the second motion's frame are asked with the configured one (raw_combing).
    const CombingParams cp_full = cp;
    if (compensating_) {
      cp.max_shift = std::min(cp.max_shift, cfg_.compensated_max_shift);
      cp.max_vertical = std::min(cp.max_vertical, 1);
      cp.relative_tolerance = cfg_.compensated_relative_tolerance;
    }
    int kept = 0;
    int begin = 0;
    std::array<CombingHint, 2> hint{};  // per field: the two fields' combing has opposite shifts
    const bool prefilter =
        cfg_.combing_prefilter && (cp.test == CombingTest::Envelope || cp.test == CombingTest::Resample);
    // Near the side borders: the strict test (every compared column inside the image).
    CombingParams strict = cp;
    strict.min_compared = cp.half_width + 1;
    const int band = border_band(cp);
    const bool border_test = cfg_.border_blob_test && cp.test != CombingTest::Off;
    // Envelope and Resample: the candidates of a row segment through one CombingRow (the same
    // decisions as is_combing(), the work on shared columns done once).
    const bool fast = CombingRow<Pixel>::supports(cp);
    // 8-bit: the tolerance bounds of all 256 values (rebuilt only when the tolerance changed).
    if constexpr (sizeof(Pixel) == 1) {
      tol_table_.update(cp);
      if (compensating_) tol_full_.update(cp_full);
    }
    CombingRow<Pixel> row;
    std::array<OtherFrameRow, 2> other_rows;  // raw_combing(): the second motion's frame, the raw one
    bool other_first = false;                 // the last raw_combing() asked explained its candidate
    const bool faint = cfg_.faint_rescue && cp.test != CombingTest::Off;
    for (int ri = 0; ri < region_end_count_; ++ri) {
      const int end = region_end_[static_cast<std::size_t>(ri)];
      for (int i = begin; i < end;) {
        // A run of consecutive candidates on a row; the window rejection for all of it at once.
        int j = i + 1;
        const int y = cand_[static_cast<std::size_t>(i)].y, xa = cand_[static_cast<std::size_t>(i)].x;
        while (j < end && cand_[static_cast<std::size_t>(j)].y == y &&
               cand_[static_cast<std::size_t>(j)].x == cand_[static_cast<std::size_t>(j - 1)].x + 1)
          ++j;
        std::uint8_t* rej = rej_.data();
        if (prefilter)
          combing_window(frame, cp, y, xa, xa + (j - i) - 1, rej, tol_table_);
        else
          std::fill(rej, rej + (j - i), std::uint8_t{0});
        int chunk_end = -1;  // last column of the segment `row` was started on
        const auto combing = [&](int k, const BlobPixel& c) noexcept {
          if (!fast)
            return is_combing<const Pixel>(frame, c.x, c.y, cp, &hint[static_cast<std::size_t>(c.y & 1)]);
          if (c.x > chunk_end) {
            // A new segment from this pixel to the last one is_combing() is asked for within
            // CombingRow's width (the per-column work of the segment is shared).
            int last = std::min(j - 1, k + CombingRow<Pixel>::kMaxColumns - 1);
            while (last > k && rej[last - i] != 0) --last;
            chunk_end = c.x + (last - k);
            row.start(frame, y, c.x, chunk_end, cp, &tol_table_);
          }
          return row.test(c.x, &hint[static_cast<std::size_t>(c.y & 1)]);
        };
        for (int k = i; k < j; ++k) {
          const BlobPixel c = cand_[static_cast<std::size_t>(k)];
          if (outside_source(c)) continue;
          // Kept by the compensated frame but explained by another motion: a weak one is asked
          // again with its connected set (rescue_faint), as the test's other weak drops are.
          bool asked = false;  // raw_combing() already asked (and missed)
          const auto other_motion = [&]() noexcept {
            if (asked) return false;
            const bool hit = raw_combing(c, cp_full, xa + (j - i) - 1, other_rows);
            other_first = hit;
            if (!hit) return false;
            if (faint && faint_candidate(frame, c, cp, band))
              cand_[static_cast<std::size_t>(kept++)] = BlobPixel{c.x, c.y, -c.response};
            return true;
          };
          // Where the last candidate asked was explained by another motion (an instrument moving
          // on its own), that motion is asked first: off the side bands a candidate it explains
          // goes the same way whatever the compensated frame says (dropped, or to the faint
          // rescue), so the compensated frame's test is skipped. The decisions do not change.
          if (other_first && compensating_ && c.x >= band && c.x < frame.width() - band) {
            if (other_motion()) continue;
            asked = true;
          }
          if (rej[k - i] != 0) {
            if (other_motion()) continue;
            ++stats_.combing_prefiltered;
            cand_[static_cast<std::size_t>(kept++)] = c;
          } else if (!combing(k, c)) {
            if (other_motion()) continue;
            cand_[static_cast<std::size_t>(kept++)] = c;
          } else if (border_test && (c.x < band || c.x >= frame.width() - band) &&
                     !is_combing<const Pixel>(frame, c.x, c.y, strict)) {
            // Only a motion out of the image explains it: kept, its blob decides (border_combing).
            cand_[static_cast<std::size_t>(kept++)] = c;
          } else if (faint && faint_candidate(frame, c, cp, band)) {
            // Weak: kept provisionally (negative response), its connected set decides (rescue_faint).
            cand_[static_cast<std::size_t>(kept++)] = BlobPixel{c.x, c.y, -c.response};
          }
        }
        i = j;
      }
      begin = end;
      region_end_[static_cast<std::size_t>(ri)] = kept;
    }
    if (faint) kept = rescue_faint(frame, kept, pix_sigma, cp);
    stats_.combing_dropped = stats_.candidates - kept;
    // 3. Sparse labelling and blobs.
    label(kept);
    if (border_test)
      drop_blobs_if(
          [&](const Blob& b) noexcept {
            return border_combing(frame, b, cp.tolerance, band, cfg_.border_fraction);
          },
          stats_.blobs_border);
    if (cfg_.occlusion_test)
      drop_blobs_if([&](const Blob& b) noexcept { return occlusion_like(frame, b, cfg_.occlusion_fraction); },
                    stats_.blobs_occlusion);
    if (cfg_.saturation.enabled) regrow_saturated(frame);
    if (cfg_.fit_laser_spots) refine_spots(frame, pix_sigma);
    drop_unsplit();
    centre_quality();
    if (compensating_) unshift_leds();
    if (second_ && cfg_.second_motion_occlusion)
      drop_blobs_if(
          [&](const Blob& b) noexcept {
            return occluded_by_second(raw_, b, cp.tolerance, cfg_.laser_field, shift_);
          },
          stats_.blobs_occlusion);
    if (cfg_.confirm_radius > 0.0) confirm_blobs();
    last_w_ = frame.width();
    last_h_ = frame.height();
  }

  // The pixel value treated as clipped: the combing test's (CombingParams::saturation, for 10- or
  // 12-bit data in 16-bit pixels), else the pixel type's maximum.
  [[nodiscard]] int clip_level() const noexcept {
    return cfg_.combing.saturation > 0 ? cfg_.combing.saturation
                                       : static_cast<int>(std::numeric_limits<Pixel>::max());
  }

  // Columns from a side border within which is_combing() may try a motion that moves part of the
  // pattern out of the image (the cells x + i + dx, x + i + dx + 1 for |i| <= half_width,
  // -max_shift <= dx < max_shift, and the own-row tests dx = -1, 0).
  static int border_band(const CombingParams& p) noexcept {
    return std::max(p.max_shift, 1) + p.half_width + 1;
  }

  // --- Faint markers the combing test explained as a moved flank (faint_rescue.hpp). ---

  [[nodiscard]] bool faint_candidate(ImageView<const Pixel> frame, const BlobPixel& c,
                                     const CombingParams& cp, int band) const noexcept {
    return vision::faint_candidate<Pixel>(frame, c, cp, band, thr_, cfg_.faint_max_thresholds);
  }

  // The per-set decision over the provisional candidates (negative response) of cand_[0, kept):
  // runs of them are joined as label() joins runs (same field, rows two apart, overlapping), each
  // set is asked faint_bump(), and cand_ is compacted in place: provisional pixels of accepted sets
  // within 2.5 s of the bump's centre are kept (response restored), all others dropped as the
  // combing test said. Uses runs_ and accs_ as scratch (label() fills them afresh afterwards).
  // Returns the new count; region_end_ follows.
  int rescue_faint(ImageView<const Pixel> frame, int kept, double pix_sigma,
                   const CombingParams& cp) noexcept {
    const int nruns = join_runs([](const BlobPixel& c) noexcept { return c.response < 0.0f; });
    if (nruns == 0) return kept;
    // Sets: box, count, response-weighted centroid; then the decision (root: 1 keep, 0 drop; the
    // bump's centre in sx, sy and its keep radius squared in sxx).
    const int nacc = accumulate_sets(nruns, -1.0);
    // Bounded time: at most 2 max_blobs_per_field sets that could be a marker, and never more than
    // kFaintMaxSets, are fitted per frame (in raster order: a frame full of round weak sets near
    // its top can use the budget up before a faint marker lower down is asked).
    const int budget = std::min(2 * cfg_.max_blobs_per_field, kFaintMaxSets);
    int asked = 0;
    for (int a = 0; a < nacc; ++a) {
      Acc& s = accs_[static_cast<std::size_t>(a)];
      Vec2<double> centre(0.0, 0.0);
      double keep2 = 0.0;
      const bool ask =
          faint_shape(s, std::max(cfg_.min_marker_pixels, cfg_.min_blob_pixels), cfg_.max_elongation) &&
          asked < budget;
      asked += ask ? 1 : 0;
      s.root = ask && faint_bump<Pixel>(frame, s, a, runs_.data(), nruns, pix_sigma, cp, thr_, clip_level(),
                                        std::span<BlobPixel>(sorted_), centre, keep2)
                   ? 1
                   : 0;
      s.sx = centre.x();
      s.sy = centre.y();
      s.sxx = keep2;
    }
    // Compaction, region by region (the runs are in index order).
    int w = 0, rk = 0, begin = 0;
    for (int ri = 0; ri < region_end_count_; ++ri) {
      const int end = region_end_[static_cast<std::size_t>(ri)];
      for (int i = begin; i < end; ++i) {
        BlobPixel c = cand_[static_cast<std::size_t>(i)];
        if (c.response < 0.0f) {
          while (runs_[static_cast<std::size_t>(rk)].first + runs_[static_cast<std::size_t>(rk)].count <= i)
            ++rk;
          const Acc& s = accs_[static_cast<std::size_t>(runs_[static_cast<std::size_t>(rk)].acc)];
          ++stats_.faint_asked;
          const double dx = c.x - s.sx, dy = c.y - s.sy;
          if (s.root != 1 || dx * dx + dy * dy > s.sxx) continue;
          ++stats_.faint_kept;
          c.response = -c.response;
        }
        cand_[static_cast<std::size_t>(w++)] = c;
      }
      begin = end;
      region_end_[static_cast<std::size_t>(ri)] = w;
    }
    return w;
  }

  // Removes the blobs of both fields for which `drop(blob)` holds (in place, order kept) and
  // counts them in `dropped`.
  template <class Drop>
  void drop_blobs_if(Drop drop, int& dropped) noexcept {
    const auto filter = [&](Blob* arr, int& n) noexcept {
      int w = 0;
      for (int i = 0; i < n; ++i) {
        if (drop(arr[i])) {
          ++dropped;
          continue;
        }
        arr[w++] = arr[i];
      }
      n = w;
    };
    filter(blobs_.data(), n_las_);
    filter(blobs_.data() + cfg_.max_blobs_per_field, n_led_);
  }

  // Temporal confirmation: a blob fails unless the previous frame had a blob of its field nearby.
  void confirm_blobs() noexcept {
    stats_.blobs_unconfirmed += confirm_.confirm(blobs_.data(), n_las_, cfg_.confirm_radius);
    stats_.blobs_unconfirmed +=
        confirm_.confirm(blobs_.data() + cfg_.max_blobs_per_field, n_led_, cfg_.confirm_radius);
  }
  // Gaussian fit of each laser spot on the demodulated amplitude m = I(y) - (I(y-1) + I(y+1)) / 2
  // of its lit rows, skipping clipped pixels (a spot on bright tissue, or cut by a saturated
  // highlight): ln m = c0 + c1 x + c2 y + c3 (x^2 + y^2), weighted by m^2 (Guo's weighting).
  void refine_spots(ImageView<const Pixel> frame, double pix_sigma) noexcept {
    const int sat = clip_level();
    const double floor_m = std::max(2.0, 3.0 * pix_sigma);
    for (int k = 0; k < n_las_; ++k) {
      Blob& b = blobs_[static_cast<std::size_t>(k)];
      const Rect r = Rect{b.bbox.x - 4, b.bbox.y - 4, b.bbox.width + 8, b.bbox.height + 8}.intersect(
          Rect{0, 1, frame.width(), frame.height() - 2});
      if (r.empty()) continue;
      const int parity = first_row(b.field);
      detail::SpotSums sums{};
      spot_sums<Pixel>(frame, r, parity, b.centroid, sat, floor_m, sums);
      const int used = sums.used;
      const auto& a = sums.a;
      if (used < 8) continue;
      // a[0] = (s1, sx, sy, sq), a[i][j] = sum (w f_i) f_j for i = 1..3 (the rounding of w f f^T,
      // both triangles), a[4] = sum w ln m f.
      Eigen::Matrix4d N;
      N << a[0][0], a[0][1], a[0][2], a[0][3], a[0][1], a[1][1], a[1][2], a[1][3], a[0][2], a[2][1], a[2][2],
          a[2][3], a[0][3], a[3][1], a[3][2], a[3][3];
      const Eigen::Vector4d rhs(a[4][0], a[4][1], a[4][2], a[4][3]);
      const Eigen::Vector4d c = N.ldlt().solve(rhs);
      if (!c.allFinite() || !(c(3) < 0.0)) continue;
      const double sigma2 = -0.5 / c(3);
      const Vec2<double> d(-0.5 * c(1) / c(3), -0.5 * c(2) / c(3));
      const double size = std::max(b.bbox.width, b.bbox.height);
      if (!(sigma2 > 0.09 && sigma2 < size * size) || !(d.norm() < size + 2.0)) continue;
      // The fit may extrapolate the centre beyond the blob only into clipped pixels (a spot whose
      // centre is in the highlight); a spot cut by an instrument's edge has its (visible) centre
      // in the blob, and a centre beyond it is an extrapolation of the cut side.
      {
        const Vec2<double> ce = b.centroid + d;
        const Rect& bb = b.bbox;
        const bool in_box = ce.x() >= bb.x - 1.0 && ce.x() <= bb.right() && ce.y() >= bb.y - 2.0 &&
                            ce.y() <= bb.bottom() + 1.0;
        // Nor may the fitted spot reach above the threshold more than three times as far as the
        // blob does (radius sqrt(2 n / pi) on one field): the fit window then holds a band of
        // combing beside the blob (an instrument's edge). A Gaussian of amplitude a and width s is
        // above the threshold t out to s sqrt(2 ln(a / t)).
        const double ln_a = c(0) + c(1) * d.x() + c(2) * d.y() + c(3) * d.squaredNorm();
        const double t = static_cast<double>(thr_[static_cast<std::size_t>(parity)]) / kBlinkLitGain;
        const double reach2 = ln_a > std::log(t) ? 2.0 * sigma2 * (ln_a - std::log(t)) : 0.0;
        const bool narrow = reach2 <= 9.0 * (2.0 * b.pixel_count / std::numbers::pi);
        if (!in_box || !narrow) {
          const int cx = static_cast<int>(std::lround(ce.x()));
          int cy = static_cast<int>(std::lround(ce.y()));
          if ((cy & 1) != parity) ++cy;
          const bool clipped = cx >= 0 && cy >= 0 && cx < frame.width() && cy < frame.height() &&
                               static_cast<int>(frame(cx, cy)) >= sat;
          if (!clipped) continue;
        }
      }
      b.centre = b.centroid + d;
      b.centre_fitted = true;
      const double sigma_m =
          std::max(kDemodulatedNoiseGain * pix_sigma,
                   spot_fit_residual_sigma<Pixel>(frame, r, parity, b.centroid, sat, floor_m, c));
      b.centre_sigma = spot_centre_sigma(N, c, sigma_m);
      // A spot merged with combing: much of the blob lies outside the fitted spot.
      if (cfg_.split_merged_spots && !to_split(b)) {
        const double r2 = 9.0 * sigma2;
        int inside = 0;
        for (const BlobPixel& q : b.pixels)
          inside +=
              (q.x - b.centre.x()) * (q.x - b.centre.x()) + (q.y - b.centre.y()) * (q.y - b.centre.y()) <= r2
                  ? 1
                  : 0;
        if (4 * inside < 3 * b.pixel_count) split_spot(frame, b, pix_sigma);
      }
    }
    if (cfg_.split_merged_spots)
      for (int k = 0; k < n_las_; ++k)
        if (to_split(blobs_[static_cast<std::size_t>(k)]))
          split_spot(frame, blobs_[static_cast<std::size_t>(k)], pix_sigma);
  }

  // The demodulated amplitude I(y) - (I(y-1) + I(y+1)) / 2 has sqrt(1 + 1/2) times the pixel noise.
  static constexpr double kDemodulatedNoiseGain = 1.2247448713915890;
  // Workspace of regrow_saturated(): regrown spots' pixels per frame (later spots keep their own).
  static constexpr std::size_t kSatPixels = 8192;

  // Laser spots touching unobservable pixels (saturation.hpp): regrown on their observable lit
  // pixels (the combing test cannot judge pixels next to a clipped plateau: the plateau, moved,
  // explains any clipped value), parts of one spot joined across the unobservable gap, and the
  // S/N count renewed on the observable part.
  void regrow_saturated(ImageView<const Pixel> frame) noexcept {
    const SaturationParams& sp = cfg_.saturation;
    const int sat = clip_level();
    const int cap = static_cast<int>(sat_pix_.size());
    int used = 0;
    Blob* las = blobs_.data();
    std::array<bool, 1024> gone{};
    bool any_gone = false;
    for (int k = 0; k < n_las_; ++k) {
      Blob& b = las[k];
      // Only a blob that fails on its own pixels: one that passes keeps them, its centre and verdict.
      if (b.snr_passed || gone[static_cast<std::size_t>(k)] || b.bbox.width > sp.max_box ||
          b.bbox.height > sp.max_box)
        continue;
      const std::int32_t thr = thr_[static_cast<std::size_t>(b.bbox.y & 1)];
      const double t_amp = static_cast<double>(thr) / kBlinkLitGain;
      // Cheap first: a clipped pixel of its field in the grown box (where the combing test may
      // have explained lit pixels by the clipped plateau).
      const Rect g = Rect{b.bbox.x - sp.margin, b.bbox.y - sp.margin, b.bbox.width + 2 * sp.margin,
                          b.bbox.height + 2 * sp.margin}
                         .intersect(Rect{2, 2, frame.width() - 4, frame.height() - 4});
      bool touches = false;
      for (int y = g.y + (((g.y ^ b.bbox.y) & 1) != 0 ? 1 : 0); y < g.bottom() && !touches; y += 2) {
        const Pixel* row = frame.row(y);
        for (int x = g.x; x < g.right() && !touches; ++x) touches = static_cast<int>(row[x]) >= sat;
      }
      if (!touches) continue;
      const SaturatedSpot r = regrow_saturated_spot<Pixel>(frame, b, sp.margin, thr, sat, t_amp, sat_work_,
                                                           sat_pix_.data() + used, cap - used);
      b.unobservable = r.unobservable;
      if (r.lit <= b.pixel_count || used + r.lit >= cap) continue;
      // A spot, even one half on the plateau, is round; a band (a moving edge's combing along a
      // clipped stripe) is not: it keeps its own pixels.
      // A part of a spot that passed on its own: that spot stays as it is, this part goes.
      bool part_of_passing = false;
      for (int j = 0; j < n_las_ && !part_of_passing; ++j) {
        if (j == k || gone[static_cast<std::size_t>(j)] || !las[j].snr_passed) continue;
        for (const BlobPixel& q : las[j].pixels)
          if (saturated_reached(sat_work_, r.window, q.x, q.y)) {
            part_of_passing = true;
            las[j].unobservable = std::max(las[j].unobservable, r.unobservable);
            break;
          }
      }
      if (part_of_passing) {
        gone[static_cast<std::size_t>(k)] = true;
        any_gone = true;
        continue;
      }
      Blob grown = b;
      set_blob_pixels(grown,
                      std::span<const BlobPixel>(sat_pix_.data() + used, static_cast<std::size_t>(r.lit)));
      if (grown.elongation > cfg_.max_elongation) continue;
      b = grown;
      b.regrown = true;
      used += r.lit;
      for (int j = 0; j < n_las_; ++j) {
        if (j == k || gone[static_cast<std::size_t>(j)]) continue;
        for (const BlobPixel& q : las[j].pixels)
          if (saturated_reached(sat_work_, r.window, q.x, q.y)) {
            gone[static_cast<std::size_t>(j)] = true;  // a part of this spot: joined
            any_gone = true;
            break;
          }
      }
      b.snr_passed = snr_passes(b);
    }
    if (!any_gone) return;
    int w = 0;
    for (int k = 0; k < n_las_; ++k)
      if (!gone[static_cast<std::size_t>(k)]) las[w++] = las[k];
    n_las_ = w;
  }

  // Every blob's centre uncertainty where no fit gave one (the response-weighted centroid, pixels'
  // noise taken as independent); then the rule for partly unobservable spots: they pass only with
  // a fitted centre whose sigma is at most saturation.max_centre_sigma (so do regrown ones).
  void centre_quality() noexcept {
    const auto centroid_sigma = [&](Blob& b) noexcept {
      if (b.centre_fitted || !(b.response_sum > 0.0)) return;
      double sxx = 0.0, syy = 0.0;
      for (const BlobPixel& q : b.pixels) {
        sxx += (q.x - b.centroid.x()) * (q.x - b.centroid.x());
        syy += (q.y - b.centroid.y()) * (q.y - b.centroid.y());
      }
      b.centre_sigma =
          sigma_[static_cast<std::size_t>(b.bbox.y & 1)] * std::sqrt(std::max(sxx, syy)) / b.response_sum;
    };
    Blob* las = blobs_.data();
    Blob* led = blobs_.data() + cfg_.max_blobs_per_field;
    for (int k = 0; k < n_led_; ++k) centroid_sigma(led[k]);
    for (int k = 0; k < n_las_; ++k) {
      Blob& b = las[k];
      centroid_sigma(b);
      if ((b.unobservable > 0 || b.regrown) && b.snr_passed &&
          !(b.centre_fitted && b.centre_sigma <= cfg_.saturation.max_centre_sigma))
        b.snr_passed = false;
    }
  }

  // Blobs kept only to be split (elongated laser blobs): the shape test applies to them.
  [[nodiscard]] bool to_split(const Blob& b) const noexcept {
    return b.pixel_count >= cfg_.min_marker_pixels && b.elongation > cfg_.max_elongation;
  }
  void drop_unsplit() noexcept {
    int w = 0;
    for (int k = 0; k < n_las_; ++k) {
      const Blob& b = blobs_[static_cast<std::size_t>(k)];
      if (to_split(b)) {
        ++stats_.blobs_elongated;
        continue;
      }
      blobs_[static_cast<std::size_t>(w++)] = b;
    }
    n_las_ = w;
  }

  // A laser spot merged with combing: cut to the spot a Gaussian fit finds (spot_fit.hpp).
  void split_spot(ImageView<const Pixel> frame, Blob& b, double pix_sigma) noexcept {
    if (split_merged_spot<Pixel>(frame, b, sorted_.data(), pix_sigma, clip_level(), cfg_.max_split_pixels)) {
      b.snr_passed = snr_passes(b);
      b.centre_fitted = true;
    }
  }

  // Labelling (labelling.hpp) on the detector's candidates and workspace.
  static double elongation(const Acc& s) noexcept { return set_elongation(s); }
  template <class Take>
  int join_runs(Take take) noexcept {
    return vision::join_runs(
        cand_.data(), std::span<const int>(region_end_.data(), static_cast<std::size_t>(region_end_count_)),
        runs_.data(), take);
  }
  int accumulate_sets(int nruns, double sign) noexcept {
    return vision::accumulate_sets(cand_.data(), runs_.data(), nruns, sign, accs_.data());
  }

  void label(int n) noexcept {
    (void)n;
    const int nruns = join_runs([](const BlobPixel&) noexcept { return true; });
    const int nacc = accumulate_sets(nruns, 1.0);
    // Select blobs per field: at least min_blob_pixels, the largest response sums first.
    stats_.blobs_dropped = 0;
    int nl = 0, ne = 0;
    const int laser_parity = first_row(cfg_.laser_field);
    const int maxb = cfg_.max_blobs_per_field;
    Blob* las = blobs_.data();
    Blob* led = blobs_.data() + maxb;
    std::array<int, 1024> las_acc{}, led_acc{};
    for (int a = 0; a < nacc; ++a) {
      const Acc& s = accs_[static_cast<std::size_t>(a)];
      if (s.n < cfg_.min_blob_pixels || !(s.sw > 0.0)) {
        ++stats_.blobs_dropped;
        continue;
      }
      Blob b;
      b.field = static_cast<Field>(s.y0 & 1);
      b.bbox = Rect{s.x0, s.y0, s.x1 - s.x0 + 1, s.y1 - s.y0 + 1};
      b.pixel_count = s.n;
      b.response_sum = s.sw;
      b.centroid = Vec2<double>(s.swx / s.sw, s.swy / s.sw);
      b.centre = b.centroid;
      // A blob on a single row of its field always fails: the screened path (screen_rows) only
      // guarantees to see blobs spanning two rows of their field, and must pass the same blobs.
      b.snr_passed = s.n >= cfg_.min_marker_pixels && s.y1 > s.y0;
      // Shape: markers are round (spots, discs, moderately foreshortened LEDs); combing along a
      // moving edge, even when it survives the matching (disocclusion), is long and thin.
      {
        b.elongation = elongation(s);
        const bool laser_field = (s.y0 & 1) == first_row(cfg_.laser_field);
        const bool keep_to_split = laser_field && cfg_.split_merged_spots && cfg_.fit_laser_spots;
        if (s.n >= cfg_.min_marker_pixels && b.elongation > cfg_.max_elongation && !keep_to_split) {
          ++stats_.blobs_elongated;
          continue;
        }
      }
      const bool is_laser = (s.y0 & 1) == laser_parity;
      Blob* dst = is_laser ? las : led;
      int& cnt = is_laser ? nl : ne;
      auto& ids = is_laser ? las_acc : led_acc;
      // Insert sorted by response sum (descending), keeping at most maxb.
      int pos = cnt;
      while (pos > 0 && dst[pos - 1].response_sum < b.response_sum) --pos;
      if (pos >= maxb) {
        ++stats_.blobs_dropped;
        continue;
      }
      if (cnt == maxb) ++stats_.blobs_dropped;  // the last one falls off
      for (int k = std::min(cnt, maxb - 1); k > pos; --k) {
        dst[k] = dst[k - 1];
        ids[static_cast<std::size_t>(k)] = ids[static_cast<std::size_t>(k - 1)];
      }
      dst[pos] = b;
      ids[static_cast<std::size_t>(pos)] = a;
      cnt = std::min(cnt + 1, maxb);
    }
    // Laser and LED areas never overlap (§III): where blobs of the two fields overlap, the weaker
    // one is combing that met the other field's marker light, and it goes.
    {
      std::array<bool, 1024> drop_l{}, drop_e{};
      for (int i = 0; i < nl; ++i)
        for (int j = 0; j < ne; ++j)
          if (!to_split(las[i]) &&
              !Rect{las[i].bbox.x - 2, las[i].bbox.y - 2, las[i].bbox.width + 4, las[i].bbox.height + 4}
                   .intersect(led[j].bbox)
                   .empty()) {
            if (las[i].response_sum < led[j].response_sum)
              drop_l[static_cast<std::size_t>(i)] = true;
            else
              drop_e[static_cast<std::size_t>(j)] = true;
          }
      const auto compact = [&](Blob* dst, int& cnt, std::array<int, 1024>& ids,
                               const std::array<bool, 1024>& drop) {
        int w = 0;
        for (int i = 0; i < cnt; ++i) {
          if (drop[static_cast<std::size_t>(i)]) {
            ++stats_.blobs_dropped;
            continue;
          }
          dst[w] = dst[i];
          ids[static_cast<std::size_t>(w)] = ids[static_cast<std::size_t>(i)];
          ++w;
        }
        cnt = w;
      };
      compact(las, nl, las_acc, drop_l);
      compact(led, ne, led_acc, drop_e);
    }
    // Pixel lists: the kept blobs' pixels, blob after blob, into sorted_.
    int offset = 0;
    const auto place = [&](Blob* dst, int cnt, const std::array<int, 1024>& ids) {
      for (int k = 0; k < cnt; ++k) {
        Acc& s = accs_[static_cast<std::size_t>(ids[static_cast<std::size_t>(k)])];
        s.root = offset;
        dst[k].pixels = std::span<const BlobPixel>(sorted_.data() + offset, static_cast<std::size_t>(s.n));
        offset += s.n;
      }
    };
    place(las, nl, las_acc);
    place(led, ne, led_acc);
    for (int k = 0; k < nruns; ++k) {
      const Run& r = runs_[static_cast<std::size_t>(k)];
      Acc& s = accs_[static_cast<std::size_t>(r.acc)];
      if (s.root < 0) continue;
      for (int i = r.first; i < r.first + r.count; ++i)
        sorted_[static_cast<std::size_t>(s.root++)] = cand_[static_cast<std::size_t>(i)];
    }
    n_las_ = nl;
    n_led_ = ne;
    for (int k = 0; k < nl; ++k) las[k].snr_passed = snr_passes(las[k]);
    for (int k = 0; k < ne; ++k) led[k].snr_passed = snr_passes(led[k]);
  }

  // A weak marker's blob is round (the filter's spread is the same along both axes); an edge's
  // residue is not. A blob of 4-8 pixels on two or three rows of its field has elongation <= 1.7.
  static constexpr double kWeakMaxElongation = 2.0;

  // The S/N check (Krupa 2003 §III: a minimum number of pixels per marker), the count tied to the
  // expected image of a marker: one of peak response q times its field's threshold and light of
  // std s (px) shows about pi (s^2 + 1) ln q pixels of its field above the threshold (the filter
  // adds 1 px^2 of spread along each axis; one field holds half of the frame's pixels). A blob
  // needs min_marker_pixels, or, when it is that weak, the count of the smallest marker
  // (min_marker_sigma) at its peak, at least min_blob_pixels, and a round shape; and two rows of
  // its field.
  [[nodiscard]] bool snr_passes(const Blob& b) const noexcept {
    if (b.bbox.height < 3) return false;  // a single row of its field
    if (b.pixel_count >= cfg_.min_marker_pixels) return true;
    if (!(cfg_.min_marker_sigma > 0.0) || b.pixel_count < cfg_.min_blob_pixels) return false;
    if (b.elongation > kWeakMaxElongation) return false;
    float peak = 0.0f;
    for (const BlobPixel& q : b.pixels) peak = std::max(peak, q.response);
    const double t = static_cast<double>(thr_[static_cast<std::size_t>(b.bbox.y & 1)]);
    const double q = static_cast<double>(peak) / std::max(t, 1.0);
    const double s2 = cfg_.min_marker_sigma * cfg_.min_marker_sigma;
    const double expected = std::numbers::pi * (s2 + 1.0) * std::log(std::max(q, 1.0));
    return static_cast<double>(b.pixel_count) >= expected;
  }

  [[nodiscard]] bool found_all() const noexcept {
    int lp = 0, ep = 0;
    for (int i = 0; i < n_las_; ++i) lp += blobs_[static_cast<std::size_t>(i)].snr_passed ? 1 : 0;
    for (int i = 0; i < n_led_; ++i)
      ep += blobs_[static_cast<std::size_t>(cfg_.max_blobs_per_field + i)].snr_passed ? 1 : 0;
    // Anything missing (fewer than last frame, or fewer than expected): search the whole frame.
    return !stats_.overflow && lp >= last_laser_passed_ && ep >= last_led_passed_ &&
           lp >= cfg_.expected_lasers && ep >= cfg_.expected_leds;
  }

  void build_rois(const Rect& frame) noexcept {
    n_rois_ = 0;
    const auto add = [&](const Rect& b) {
      const int m = cfg_.roi_margin;
      Rect r{b.x - m, b.y - m, b.width + 2 * m, b.height + 2 * m};
      r = r.intersect(frame);
      if (r.empty() || n_rois_ >= static_cast<int>(rois_.size())) return;
      rois_[static_cast<std::size_t>(n_rois_++)] = r;
    };
    for (int i = 0; i < n_prev_; ++i) add(prev_boxes_[static_cast<std::size_t>(i)]);
    // Merge overlapping or touching regions so that no pixel is scanned twice.
    bool merged = true;
    while (merged) {
      merged = false;
      for (int i = 0; i < n_rois_ && !merged; ++i) {
        for (int j = i + 1; j < n_rois_ && !merged; ++j) {
          const Rect& a = rois_[static_cast<std::size_t>(i)];
          const Rect& b = rois_[static_cast<std::size_t>(j)];
          const Rect g{a.x - 2, a.y - 2, a.width + 4, a.height + 4};
          if (!g.intersect(b).empty()) {
            const int x0 = std::min(a.x, b.x), y0 = std::min(a.y, b.y);
            const int x1 = std::max(a.right(), b.right()), y1 = std::max(a.bottom(), b.bottom());
            rois_[static_cast<std::size_t>(i)] = Rect{x0, y0, x1 - x0, y1 - y0};
            rois_[static_cast<std::size_t>(j)] = rois_[static_cast<std::size_t>(n_rois_ - 1)];
            --n_rois_;
            merged = true;
          }
        }
      }
    }
    // Raster order of regions (by top row) keeps the labelling simple; sort the few regions.
    std::sort(rois_.begin(), rois_.begin() + n_rois_, [](const Rect& a, const Rect& b) { return a.y < b.y; });
  }

  Result<MarkerDetection> finish() noexcept {
    // History and memory for the next frame's confirmation.
    confirm_.remember(blobs_.data(), n_las_, blobs_.data() + cfg_.max_blobs_per_field, n_led_,
                      cfg_.confirm_radius, cfg_.confirm_memory);
    // Passing blobs first in each field (stable, in place: no buffer, unlike stable_partition), so
    // that the detection's spans hold passing and failing blobs apart.
    const auto passing_first = [](Blob* arr, int n) noexcept {
      int w = 0;
      for (int i = 0; i < n; ++i)
        if (arr[i].snr_passed) std::rotate(arr + w++, arr + i, arr + i + 1);
      return w;
    };
    Blob* las = blobs_.data();
    Blob* led = blobs_.data() + cfg_.max_blobs_per_field;
    const auto verdicts = [](Blob* arr, int n) noexcept {
      for (int i = 0; i < n; ++i) {
        Blob& b = arr[i];
        b.verdict = b.snr_passed         ? MarkerVerdict::kPassed
                    : b.unconfirmed      ? MarkerVerdict::kUnconfirmed
                    : b.unobservable > 0 ? MarkerVerdict::kPartlyUnobservable
                                         : MarkerVerdict::kFailedSnr;
      }
    };
    verdicts(las, n_las_);
    verdicts(led, n_led_);
    const int lp = passing_first(las, n_las_);
    const int ep = passing_first(led, n_led_);
    MarkerDetection d;
    d.las_ = las;
    d.led_ = led;
    d.n_las_ = n_las_;
    d.n_led_ = n_led_;
    d.las_pass_ = lp;
    d.led_pass_ = ep;
    for (int i = lp; i < n_las_; ++i) d.las_unconfirmed_ += las[i].unconfirmed ? 1 : 0;
    for (int i = ep; i < n_led_; ++i) d.led_unconfirmed_ += led[i].unconfirmed ? 1 : 0;
    for (int i = lp; i < n_las_; ++i)
      d.las_unobservable_ += las[i].verdict == MarkerVerdict::kPartlyUnobservable ? 1 : 0;
    d.expected_lasers_ = cfg_.expected_lasers;
    d.min_lasers_ = cfg_.servo_min_lasers > 0 ? cfg_.servo_min_lasers : cfg_.expected_lasers;
    d.expected_leds_ = cfg_.expected_leds;
    d.first_frame_ = frames_since_reset_ == 0;
    frames_since_reset_ = frames_since_reset_ < 2 ? frames_since_reset_ + 1 : 2;
    d.gen_ = gen_.watch();
    d.gen_value_ = gen_.value();
    d.stats = stats_;
    // Laser centre from the spots that passed the S/N check (at most expected_lasers, largest first).
    std::array<Vec2<double>, LaserPattern::kMax> spots{};
    int ns = 0;
    for (int i = 0; i < lp && ns < cfg_.expected_lasers; ++i)
      spots[static_cast<std::size_t>(ns++)] = las[i].centre;
    if (ns > 0) {
      bool corrected = false;
      const Vec2<double> c =
          pattern_.update(std::span<const Vec2<double>>(spots.data(), static_cast<std::size_t>(ns)),
                          cfg_.expected_lasers, corrected);
      d.centre_.uv = c;
      d.centre_.uv_filtered = lowpass_.update(c);
      d.centre_.spots = ns;
      d.centre_.corrected = corrected;
      d.centre_valid_ = c.allFinite();
    } else {
      lowpass_.reset();
      d.centre_valid_ = false;
    }
    // Tracking state for the next frame's ROIs.
    n_prev_ = 0;
    for (int i = 0; i < lp && n_prev_ < static_cast<int>(prev_boxes_.size()); ++i)
      prev_boxes_[static_cast<std::size_t>(n_prev_++)] = las[i].bbox;
    for (int i = 0; i < ep && n_prev_ < static_cast<int>(prev_boxes_.size()); ++i)
      prev_boxes_[static_cast<std::size_t>(n_prev_++)] = led[i].bbox;
    last_laser_passed_ = lp;
    last_led_passed_ = ep;
    tracking_ = n_prev_ > 0 && !stats_.overflow && lp >= std::min(1, cfg_.expected_lasers);
    return d;
  }

  MarkerDetectorConfig cfg_{};
  std::vector<A> vbuf_, rbuf_;
  std::vector<std::uint64_t> mask_;       // screening marks (screened_scan)
  std::vector<std::uint8_t> rej_;         // combing window rejections of a run (combing_window)
  detail::TolTable tol_table_{};          // 8-bit: the combing tolerance bounds of every pixel value
  detail::TolTable tol_full_{};           // the same for the configured search (raw_combing)
  std::vector<A> noise_;                  // sampled |R| of the noise estimate (estimate_thresholds)
  std::vector<BlobPixel> stage_;          // candidates of a screened row pair (screened_scan)
  std::vector<Pixel> comp_;               // the motion-compensated frame (compensate_motion)
  std::vector<std::int32_t> shift_work_;  // estimate_field_shift's rows and cell costs
  std::vector<float> comp_row_;
  std::vector<std::int32_t> comp_row_i_;  // the 8-bit fixed-point resampling's row
  FieldShift shift_{};
  bool compensating_{false};
  ImageView<const Pixel> raw_{};  // the frame as it came, while compensating_
  std::vector<Pixel> comp2_;      // the frame compensated by the second motion (FieldShift::second)
  ImageView<const Pixel> comp2_view_{};
  std::vector<std::uint8_t> comp2_ready_;  // 8-bit: rows of comp2_ resampled this frame (second_rows)
  bool second_{false};
  std::vector<BlobPixel> cand_, sorted_;
  std::vector<Run> runs_;
  std::vector<Acc> accs_;
  std::vector<Blob> blobs_;
  std::vector<BlobPixel> sat_pix_;  // regrown spots' pixels (regrow_saturated)
  SaturatedSpotWork sat_work_{};
  std::array<int, 17> region_end_{};
  int region_end_count_{0};
  std::array<Rect, 16> rois_{};
  int n_rois_{0};
  std::array<Rect, 16> prev_boxes_{};
  int n_prev_{0};
  int cap_{0};
  int n_las_{0}, n_led_{0};
  int last_laser_passed_{0}, last_led_passed_{0};
  int last_w_{0}, last_h_{0};
  int frames_since_full_{0};
  bool tracking_{false};
  bool have_noise_{false};
  int full_since_noise_{0}, noise_w_{0}, noise_h_{0};  // noise_every bookkeeping
  std::array<int, 2> noise_bin_{-1, -1};               // per field: the last noise estimate's median bin
  std::array<double, 2> sigma_{0.0, 0.0};
  std::array<std::int32_t, 2> thr_{1, 1};
  MarkerStats stats_{};
  detail::DetectionGeneration gen_{};  // invalidates earlier detections (detect, reset)
  int frames_since_reset_{0};          // 0: the next detection is the first after reset()
  FeatureLowPass lowpass_{0.6};
  LaserPattern pattern_{};
  TemporalConfirmation confirm_{};  // the confirmation history and memory
};

}  // namespace trocar::vision
