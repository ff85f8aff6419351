// Blinking-marker detector of Krupa 2003 §III: blink filter with per-field thresholds,
// combing suppression, sparse blob labelling per field, laser-spot centre of mass, the S/N safety
// check (min pixels per marker), a temporal low-pass on feature coordinates and ROI tracking.
#pragma once

#include <algorithm>
#include <array>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <new>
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
#include "trocar/vision/field_motion.hpp"

namespace trocar::vision {

/// Parameters of the detector. Response thresholds are in filter units (kBlinkLitGain per grey
/// level of marker amplitude); 0 means "derive from the frame's noise".
struct MarkerDetectorConfig {
  Field laser_field{Field::Even};  ///< field in which the lasers are lit; the LEDs are lit in the other
  int expected_lasers{4};          ///< laser spots in the pattern (1..8)
  int expected_leds{3};            ///< LEDs on the instrument (0..8)

  std::int32_t threshold_even{0};  ///< response threshold on even rows (0: automatic)
  std::int32_t threshold_odd{0};   ///< response threshold on odd rows (0: automatic)
  double threshold_sigmas{
      7.0};  ///< automatic threshold = threshold_sigmas * robust sigma of the field's response
  double min_amplitude{2.0};  ///< the automatic threshold is at least this marker amplitude (grey levels)
  int noise_rows{16};         ///< rows per field sampled for the noise estimate
  /// Samples per sampled row of the noise estimate, about: every 2k-th column, k = max(1,
  /// floor(width / (2 noise_row_samples))). 480 keeps every 2nd column up to 1919 px wide (PAL: 382
  /// per row) and takes every 4th at 1080p, every 8th at 4K (479 per row: the estimate's relative
  /// error, ~1.2 / sqrt(16 * 479) = 1.4 %, stays below PAL's 1.5 %). 0: every 2nd column at any width.
  int noise_row_samples{480};
  /// Estimate the noise (automatic thresholds) on every noise_every-th full-frame search only
  /// (always on the first frame and after a change of frame size); the frames in between keep the
  /// last thresholds and report the last sigma. 1 (default): every full frame, as before. The
  /// estimate costs about 32 filtered rows; video whose noise level changes slowly can use 8-25.
  int noise_every{1};

  /// Motion compensation: estimate the scene's shift between the fields (estimate_field_shift)
  /// and, when it pays, detect on a frame whose LED field is resampled to the laser field's pose
  /// (compensate_field); LED blobs are moved back to the frame's own coordinates.
  bool compensate_motion{true};
  FieldShiftParams motion{};  ///< the shift search's range and samples
  double motion_gain{0.97};   ///< compensate when the residual at the shift is below this of the still one
  double motion_min_shift{0.25};  ///< and the shift is at least this long (px)
  int compensated_max_shift{2};   ///< the combing test's horizontal range on the compensated frame (px)
  bool match_raw{true};           ///< also ask the combing test on the frame as it came
  /// With a second motion (an instrument moving on its own): drop blobs that are its (dis)occlusion,
  /// content one field shows and the other does not (docs/markers.md, "Motion compensation").
  bool second_motion_occlusion{true};

  CombingParams combing{};     ///< motion-artifact test (its tolerance is set from the noise when
  double combing_sigmas{4.0};  ///< combing_sigmas > 0: tolerance = max(combing.tolerance, k * pixel sigma)
  /// Markers near the left/right border. Within max_shift + half_width px of a side border the
  /// combing test cannot rule out a motion that moves the compared pattern out of the image. With
  /// this on, a candidate there that only such a motion explains (is_combing() with min_compared
  /// = half_width + 1 finds no match) is kept, and the blob it joins is decided as a whole: a blob
  /// within that band whose field is lit at the border column itself (demodulated amplitude at
  /// column 0 or width-1 above border_fraction of the blob's peak on any of its rows) is combing
  /// that came in from beyond the border and is dropped (MarkerStats::blobs_border). Off: such
  /// candidates are dropped as combing (markers closer than ~10 px to a side border are lost).
  bool border_blob_test{true};
  double border_fraction{0.25};  ///< see border_blob_test
  /// Faint markers on steep flanks (the rim of a highlight). The combing test may move the other
  /// field by max_shift columns and 3 rows; on a flank of g grey levels per pixel that changes its
  /// intensity by up to about g (max_shift + 3), so the 7-px pattern of a faint, wide marker there
  /// matches the flank moved. With this on, a candidate the test drops that is weak (response at
  /// most faint_max_thresholds times its field's threshold) is asked again together with its
  /// connected set of such candidates (rescue_faint): the set is kept when the lit field's
  /// demodulated amplitude around it is a compact bump on a plane and the other field shows no
  /// such bump anywhere the combing search reaches (a moved flank or edge does: it is the other
  /// field's own content). MarkerStats::faint_asked / faint_kept count the pixels.
  bool faint_rescue{true};
  double faint_max_thresholds{4.0};  ///< see faint_rescue

  int min_blob_pixels{4};      ///< smaller connected sets are noise and are dropped
  double max_elongation{3.0};  ///< sqrt of the ratio of the blob's principal second moments; longer: combing
  bool fit_laser_spots{true};  ///< refine laser centres by a Gaussian fit that skips clipped pixels
  bool occlusion_test{false};  ///< (experimental, off: drops real spots too) drop blobs that look like a
                               ///< moving object's (dis)occlusion
  double occlusion_fraction{0.35};  ///< tolerance of that test, as a fraction of the blob's amplitude
  int min_marker_pixels{8};         ///< the S/N check: a marker with fewer pixels fails it, unless...
  /// ...its peak response is so close to the threshold that the smallest marker (a Gaussian of this
  /// sigma, px) would show fewer: then it needs that many, at least min_blob_pixels, and a round
  /// blob (0: the fixed count alone, the paper's rule).
  double min_marker_sigma{1.0};
  /// The servo's rule (Krupa 2003 §III): laser_centre() stops unless this many laser spots passed
  /// the S/N check. 0 (default): all expected_lasers, the paper's rule; 1..expected_lasers lets the
  /// remembered pattern stand in for hidden spots. More passing blobs than expected always stop.
  int servo_min_lasers{0};
  Field first_field{
      Field::Even};  ///< the field the camera exposes first (checked by detect(InterlacedFrame))
  /// Laser spots merged with combing (a spot partly under a moving instrument's edge): a laser
  /// blob that is elongated, or whose spot fit leaves much of it outside the spot, is refitted as
  /// a round Gaussian on a plane (the lit field's own intensity) around its roundest bright bump,
  /// and cut to that spot; when no compact spot fits, an elongated blob is dropped as before.
  /// Elongated laser blobs are kept until then, so they count in max_blobs_per_field.
  bool split_merged_spots{true};
  /// Blobs larger than this are not split (a spot merged with an edge's combing is a few hundred
  /// pixels; a huge lit band is not a spot): bounds the split's cost per frame.
  int max_split_pixels{4000};
  /// Temporal confirmation (0: off). A blob passes only if a blob of the same field (any size
  /// >= min_blob_pixels) lay within this many pixels of its centre in the previous frame: markers
  /// move 1-2 px per frame, (dis)occlusion combing along a fast instrument's edge moves with the
  /// edge. Costs one frame of latency after reset() (the first frame passes nothing) and when a
  /// marker appears.
  double confirm_radius{0.0};
  /// With confirmation: a marker that passed stays remembered this many frames after it was last
  /// seen, and a blob near a remembered marker (within 2 confirm_radius) is confirmed at once, so a
  /// marker uncovered again after an occlusion is not delayed.
  int confirm_memory{25};
  int max_blobs_per_field{16};

  bool use_roi{true};        ///< search only around the last detections while all markers are found
  int roi_margin{32};        ///< pixels added around each last bounding box
  int full_frame_every{25};  ///< a full-frame search at least this often (frames)

  double lowpass_alpha{0.6};  ///< temporal low-pass gain on the laser centre (1 = no filtering)
  int max_candidates{0};      ///< capacity for above-threshold pixels (0: width * height / 16)
  /// Screening: filter only the rows y with (y / 2) even (one row of each field in four; there a
  /// cheap bound, blink_screen_rows(), first rules out most 32-px blocks),
  /// and the other rows only within 64 px of a 32-px block that held a candidate on the field's
  /// rows y +- 2. A passing marker spans at least two rows of its field (a blob on one row of its
  /// field always fails the S/N check), so it is always seen; candidates farther than that from a screened
  /// hit (an isolated noise pixel, or combing confined to one row) are not looked for.
  bool screen_rows{true};
  /// Decide the combing test's window rejection (a pixel brighter or darker than every other-field
  /// pixel any tested motion reaches: not combing) for runs of candidates at once (16 pixels
  /// against the max/min of their windows together), and ask is_combing() only for the others. Same result,
  /// less time (most candidates are marker pixels, which that rejection decides).
  bool combing_prefilter{true};

  /// The configuration for video, a detector fed consecutive frames: the defaults plus temporal
  /// confirmation (confirm_radius 4 px), which removes the false markers a moving instrument's
  /// edges leave (docs/markers.md, "Quality on the simulator": the quality goal is measured with
  /// it). The defaults alone suit single, unrelated frames (no frame of latency).
  [[nodiscard]] static MarkerDetectorConfig video() noexcept {
    MarkerDetectorConfig c;
    c.confirm_radius = 4.0;
    return c;
  }
};

/// The laser pattern's centre.
struct LaserCentre {
  Vec2<double> uv{0.0, 0.0};  ///< centre of the spot centroids (frame pixels), corrected for hidden spots
  Vec2<double> uv_filtered{0.0, 0.0};  ///< after the temporal low-pass
  int spots{0};                        ///< spots that passed the S/N check
  bool corrected{false};               ///< some spots were hidden and the remembered pattern was used
};

/// Per-frame statistics.
struct MarkerStats {
  std::array<double, 2> sigma{0.0, 0.0};        ///< robust response sigma per field (even, odd)
  std::array<std::int32_t, 2> threshold{0, 0};  ///< thresholds used per field
  int candidates{0};                            ///< pixels above threshold
  int combing_dropped{0};                       ///< of which removed as motion artifacts
  int combing_prefiltered{0};  ///< candidates the combing prefilter kept without asking is_combing
  int blobs_dropped{0};        ///< connected sets below min_blob_pixels
  int blobs_elongated{0};      ///< connected sets dropped by the shape test
  int blobs_occlusion{0};      ///< connected sets dropped as combing at an occlusion boundary
  int blobs_border{0};         ///< blobs near a side border dropped as combing from beyond it
  int faint_asked{0};        ///< weak candidates the combing test dropped, asked again per set (faint_rescue)
  int faint_kept{0};         ///< of which kept: their set is a bump the other field does not show
  int blobs_unconfirmed{0};  ///< blobs failed because nothing lay near them in the previous frame
  bool full_frame{true};     ///< searched the full frame (false: ROIs only)
  bool overflow{false};      ///< more candidates than capacity (detection unreliable)
  Vec2<double> field_shift{0.0, 0.0};  ///< the scene's shift between the fields (compensate_motion)
  bool compensated{false};             ///< the frame was motion-compensated before detection
  int combing_raw{0};  ///< candidates of the compensated frame dropped as combing of the frame as it came
};

namespace detail {
/// The detector's frame counter, watched (weakly) by its detections. A copied detector counts on
/// its own, so a detection never takes a copy's frames for its own detector's.
class DetectionGeneration {
 public:
  DetectionGeneration() = default;
  DetectionGeneration(const DetectionGeneration&) : p_(std::make_shared<std::atomic<std::uint64_t>>(0)) {}
  DetectionGeneration& operator=(const DetectionGeneration& o) {
    if (this != &o) p_ = std::make_shared<std::atomic<std::uint64_t>>(0);
    return *this;
  }
  DetectionGeneration(DetectionGeneration&&) noexcept = default;
  DetectionGeneration& operator=(DetectionGeneration&&) noexcept = default;
  ~DetectionGeneration() = default;
  /// Allocates the counter (at the detector's creation); false when out of memory.
  [[nodiscard]] bool init() noexcept {
    try {
      p_ = std::make_shared<std::atomic<std::uint64_t>>(0);
    } catch (...) {
      return false;
    }
    return true;
  }
  /// Invalidates every detection handed out so far.
  void bump() noexcept {
    if (p_) p_->fetch_add(1, std::memory_order_acq_rel);
  }
  [[nodiscard]] std::weak_ptr<const std::atomic<std::uint64_t>> watch() const noexcept { return p_; }
  [[nodiscard]] std::uint64_t value() const noexcept { return p_ ? p_->load(std::memory_order_acquire) : 0; }

 private:
  std::shared_ptr<std::atomic<std::uint64_t>> p_;
};
}  // namespace detail

/// One frame's detection: a view into its detector's workspace, valid until that detector's next
/// detect() or reset(), its destruction or its reassignment. Every accessor checks this (a frame
/// counter shared with the detector) and returns Errc::kSafetyStop on a stale detection, so a kept
/// detection cannot dangle silently; a span it returned is valid as long as the detection.
/// The servo reads markers only through laser_centre(), lasers_for_servo() and leds_for_servo():
/// they stop (kSafetyStop) unless every expected marker passed its S/N check (Krupa 2003 §III), no
/// surplus blob passed it and the candidates did not overflow. Blobs that failed are reachable only
/// through rejected_lasers() and rejected_leds(), for display and logging.
struct MarkerDetection {
  MarkerStats stats{};

  /// True while the detection still describes its detector's workspace.
  [[nodiscard]] bool current() const noexcept {
    const auto g = gen_.lock();
    return g && g->load(std::memory_order_acquire) == gen_value_;
  }
  /// The laser centre for control; kSafetyStop when stale, on overflow, when fewer than the
  /// required spots (config servo_min_lasers, default all expected) or more than expected passed.
  [[nodiscard]] Result<LaserCentre> laser_centre() const noexcept {
    TROCAR_TRY(laser_status());
    if (!centre_valid_) return fail(Errc::kSafetyStop, "markers: non-finite laser centre");
    return centre_;
  }
  /// The passing laser spots for control (largest response first), under laser_centre()'s rule.
  [[nodiscard]] Result<std::span<const Blob>> lasers_for_servo() const noexcept {
    TROCAR_TRY(laser_status());
    return std::span<const Blob>(las_, static_cast<std::size_t>(las_pass_));
  }
  /// The LED blobs for control: exactly expected_leds passing blobs, else kSafetyStop.
  [[nodiscard]] Result<std::span<const Blob>> leds_for_servo() const noexcept {
    TROCAR_TRY(common_status());
    if (led_pass_ < expected_leds_) {
      if (first_frame_ && led_unconfirmed_ > 0)
        return fail(Errc::kSafetyStop,
                    "markers: LEDs unconfirmed: temporal confirmation needs a previous frame");
      if (led_pass_ + led_unconfirmed_ >= expected_leds_)
        return fail(Errc::kSafetyStop,
                    "markers: an LED is unconfirmed (nothing near it in the previous frame)");
      return fail(Errc::kSafetyStop,
                  "markers: an expected LED failed the S/N check (too few pixels, or not seen)");
    }
    if (led_pass_ > expected_leds_)
      return fail(Errc::kSafetyStop,
                  "markers: surplus LED blobs passed the S/N check (more than expected_leds)");
    return std::span<const Blob>(led_, static_cast<std::size_t>(led_pass_));
  }
  /// Both groups' verdict: ok when laser_centre() and leds_for_servo() both succeed.
  [[nodiscard]] Status servo_status() const noexcept {
    TROCAR_TRY(laser_centre());
    TROCAR_TRY(leds_for_servo());
    return ok();
  }
  /// Every blob that passed the S/N check, whatever their number (display, evaluation; not a servo:
  /// it bypasses the count rules). kSafetyStop when stale.
  [[nodiscard]] Result<std::span<const Blob>> passing_lasers() const noexcept {
    if (!current()) return stale();
    return std::span<const Blob>(las_, static_cast<std::size_t>(las_pass_));
  }
  [[nodiscard]] Result<std::span<const Blob>> passing_leds() const noexcept {
    if (!current()) return stale();
    return std::span<const Blob>(led_, static_cast<std::size_t>(led_pass_));
  }
  /// The blobs kept that failed the S/N check (or its temporal confirmation): display and logging.
  [[nodiscard]] Result<std::span<const Blob>> rejected_lasers() const noexcept {
    if (!current()) return stale();
    return std::span<const Blob>(las_ + las_pass_, static_cast<std::size_t>(n_las_ - las_pass_));
  }
  [[nodiscard]] Result<std::span<const Blob>> rejected_leds() const noexcept {
    if (!current()) return stale();
    return std::span<const Blob>(led_ + led_pass_, static_cast<std::size_t>(n_led_ - led_pass_));
  }
  /// The centre without the safety check (a copy, never stale): for display and logging only.
  [[nodiscard]] const LaserCentre& laser_centre_unchecked() const noexcept { return centre_; }

 private:
  template <BlinkPixel>
  friend class MarkerDetector;
  static Failure stale() noexcept {
    return fail(Errc::kSafetyStop,
                "markers: stale detection (its detector ran again, was reset or destroyed)");
  }
  [[nodiscard]] Status common_status() const noexcept {
    if (!current()) return stale();
    if (stats.overflow) return fail(Errc::kSafetyStop, "markers: candidate overflow, detection unreliable");
    return ok();
  }
  [[nodiscard]] Status laser_status() const noexcept {
    TROCAR_TRY(common_status());
    if (las_pass_ < min_lasers_) {
      if (first_frame_ && las_unconfirmed_ > 0)
        return fail(Errc::kSafetyStop,
                    "markers: laser spots unconfirmed: temporal confirmation needs a previous frame");
      if (las_pass_ + las_unconfirmed_ >= min_lasers_)
        return fail(Errc::kSafetyStop,
                    "markers: a laser spot is unconfirmed (nothing near it in the previous frame)");
      return fail(Errc::kSafetyStop,
                  "markers: an expected laser spot failed the S/N check (too few pixels, or not seen)");
    }
    if (las_pass_ > expected_lasers_)
      return fail(Errc::kSafetyStop,
                  "markers: surplus laser spots passed the S/N check (more than expected_lasers)");
    return ok();
  }
  const Blob* las_{nullptr};  // passing first, then rejected
  const Blob* led_{nullptr};
  int n_las_{0}, las_pass_{0}, las_unconfirmed_{0};
  int n_led_{0}, led_pass_{0}, led_unconfirmed_{0};
  int expected_lasers_{1}, min_lasers_{1}, expected_leds_{0};
  bool first_frame_{false};  // the first frame after reset() (confirmation has no history)
  LaserCentre centre_{};
  bool centre_valid_{false};
  std::weak_ptr<const std::atomic<std::uint64_t>> gen_{};
  std::uint64_t gen_value_{0};
};

/// First-order low-pass on a feature coordinate: y += alpha (x - y); restarts after a loss.
class FeatureLowPass {
 public:
  explicit FeatureLowPass(double alpha = 0.5) noexcept : alpha_(std::clamp(alpha, 1e-3, 1.0)) {}
  /// Feeds a measurement; returns the filtered value.
  Vec2<double> update(const Vec2<double>& x) noexcept {
    if (!valid_ || !y_.allFinite()) {
      y_ = x;
      valid_ = true;
    } else {
      y_ += alpha_ * (x - y_);
    }
    return y_;
  }
  void reset() noexcept { valid_ = false; }
  [[nodiscard]] bool valid() const noexcept { return valid_; }
  [[nodiscard]] const Vec2<double>& value() const noexcept { return y_; }

 private:
  double alpha_;
  Vec2<double> y_{0.0, 0.0};
  bool valid_{false};
};

/// Centre of a laser pattern from the visible spot centroids, robust to hidden spots: while all
/// `expected` spots are seen it remembers each spot's offset from their mean; with some hidden it
/// matches the visible spots to the remembered ones (nearest predicted position) and averages
/// (spot - offset), which removes the bias of a plain mean over the visible spots.
class LaserPattern {
 public:
  static constexpr int kMax = 8;
  LaserPattern() noexcept { offset_.fill(Vec2<double>::Zero()); }  // Eigen leaves `{}` uninitialised
  /// Returns the centre; `corrected` says the remembered pattern was used.
  Vec2<double> update(std::span<const Vec2<double>> spots, int expected, bool& corrected) noexcept {
    corrected = false;
    // Non-finite spots are dropped: a NaN distance would leave a spot unassigned.
    std::array<Vec2<double>, kMax> pts;
    pts.fill(Vec2<double>::Zero());
    int n = 0;
    for (std::size_t i = 0; i < spots.size() && n < kMax; ++i)
      if (spots[i].allFinite()) pts[static_cast<std::size_t>(n++)] = spots[i];
    Vec2<double> mean = Vec2<double>::Zero();
    for (int i = 0; i < n; ++i) mean += pts[static_cast<std::size_t>(i)];
    if (n > 0) mean /= static_cast<double>(n);
    if (n == expected && n > 0) {
      for (int i = 0; i < n; ++i)
        offset_[static_cast<std::size_t>(i)] = pts[static_cast<std::size_t>(i)] - mean;
      count_ = n;
      last_ = mean;
      have_ = true;
      return mean;
    }
    if (!have_ || n == 0 || n > count_) {
      if (n > 0) last_ = mean;
      return mean;
    }
    // Greedy assignment of the visible spots to remembered ones by predicted position.
    std::array<bool, kMax> used{};
    Vec2<double> c = Vec2<double>::Zero();
    int assigned = 0;
    for (int i = 0; i < n; ++i) {
      const Vec2<double>& p = pts[static_cast<std::size_t>(i)];
      int best = -1;
      double best_d = std::numeric_limits<double>::infinity();
      for (int j = 0; j < count_; ++j) {
        if (used[static_cast<std::size_t>(j)]) continue;
        const double d = (p - (last_ + offset_[static_cast<std::size_t>(j)])).squaredNorm();
        if (d < best_d) {
          best_d = d;
          best = j;
        }
      }
      if (best < 0) continue;  // no remembered spot left (cannot happen with finite spots)
      used[static_cast<std::size_t>(best)] = true;
      c += p - offset_[static_cast<std::size_t>(best)];
      ++assigned;
    }
    if (assigned == 0) {
      last_ = mean;
      return mean;
    }
    c /= static_cast<double>(assigned);
    corrected = true;
    last_ = c;
    return c;
  }
  void reset() noexcept { have_ = false; }

 private:
  std::array<Vec2<double>, kMax> offset_{};
  Vec2<double> last_{0.0, 0.0};
  int count_{0};
  bool have_{false};
};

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
        !(c.combing_sigmas >= 0.0 && c.combing_sigmas < 1e3))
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
    n_hist_ = {0, 0};
    n_mem_ = {0, 0};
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
  struct Run {
    int y, x0, x1, first, count, parent, acc;
  };
  struct Acc {
    double sw, swx, swy;
    int n, x0, y0, x1, y1;
    int root;
    double sx, sy, sxx, syy, sxy;  // unweighted moments, for the shape test
  };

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
      resample_field(frame, shift_.second, o2);
      comp2_view_ = o2;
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

  // On a compensated frame, what moves on its own (an instrument over the scene) is combing of
  // the frame as it came: a candidate the compensated frame keeps is asked again there, at its
  // place in that frame (an LED field candidate moved back by the shift's whole pixels and rows).
  bool raw_combing(const BlobPixel& c, const CombingParams& cp) noexcept {
    if (!compensating_ || cp.test == CombingTest::Off) return false;
    const bool led_row = (c.y & 1) != first_row(cfg_.laser_field);
    // Asks `img` at the candidate's place there: LED field content at p sits at p + d - d_img.
    const auto ask = [&](ImageView<const Pixel> img, const Vec2<double>& d_img,
                         const CombingParams& q) noexcept {
      int x = c.x, y = c.y;
      if (led_row) {
        x = static_cast<int>(std::lround(c.x + shift_.d.x() - d_img.x()));
        y = c.y + 2 * static_cast<int>(std::lround((shift_.d.y() - d_img.y()) / 2.0));
        if (x < 2 || y < 2 || x >= img.width() - 2 || y >= img.height() - 2) return false;
      }
      return is_combing<const Pixel>(img, x, y, q);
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
    const bool hit =
        (second_ && ask(comp2_view_, shift_.second, cp)) || (raw && ask(raw_, Vec2<double>::Zero(), cp));
    stats_.combing_raw += hit ? 1 : 0;
    return hit;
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
      const bool ok = cfg_.screen_rows ? screened_scan(frame, r, sink)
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
    if constexpr (sizeof(Pixel) == 1) tol_table_.update(cp);
    CombingRow<Pixel> row;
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
          combing_window(frame, cp, y, xa, xa + (j - i) - 1, rej);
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
          // Kept by the compensated frame but explained by another motion: a weak one is asked
          // again with its connected set (rescue_faint), as the test's other weak drops are.
          const auto other_motion = [&]() noexcept {
            if (!raw_combing(c, cp_full)) return false;
            if (faint && faint_candidate(frame, c, cp, band))
              cand_[static_cast<std::size_t>(kept++)] = BlobPixel{c.x, c.y, -c.response};
            return true;
          };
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
      drop_blobs_if([&](const Blob& b) noexcept { return border_combing(frame, b, cp.tolerance, band); },
                    stats_.blobs_border);
    if (cfg_.occlusion_test)
      drop_blobs_if([&](const Blob& b) noexcept { return occlusion_like(frame, b); }, stats_.blobs_occlusion);
    if (cfg_.fit_laser_spots) refine_spots(frame, pix_sigma);
    drop_unsplit();
    if (compensating_) unshift_leds();
    if (second_ && cfg_.second_motion_occlusion)
      drop_blobs_if([&](const Blob& b) noexcept { return occluded_by_second(raw_, b, cp.tolerance); },
                    stats_.blobs_occlusion);
    if (cfg_.confirm_radius > 0.0) confirm_blobs();
    last_w_ = frame.width();
    last_h_ = frame.height();
  }

  // A field's value at frame position (x, y), bilinear across its rows and along them (clamped).
  static double field_sample(ImageView<const Pixel> im, int f, double x, double y) noexcept {
    const int w = im.width(), rows = (im.height() - f + 1) / 2;
    x = std::clamp(x, 0.0, w - 1.001);
    const double t = std::clamp((y - f) / 2.0, 0.0, rows - 1.001);
    const int k = static_cast<int>(t), x0 = static_cast<int>(x);
    const double a = t - k, b = x - x0;
    const auto row = [&](int kk) noexcept {
      const Pixel* r = im.row(2 * kk + f);
      return (1.0 - b) * static_cast<double>(r[x0]) + b * static_cast<double>(r[std::min(x0 + 1, w - 1)]);
    };
    return (1.0 - a) * row(k) + a * row(std::min(k + 1, rows - 1));
  }

  // (Dis)occlusion by an object moving on its own (FieldShift::second): where the object covers in
  // one field what the other field sees, the frame holds content that only one field shows, and
  // no motion of the other field explains it. Such a blob's dark rows show the object (the lit
  // field's view of it moved by the second motion), and the object's support lies beside it:
  // - a laser-field blob at p: the LED field there, O(p + d), is the object seen by the laser field
  //   at p + d - d2 (median |difference| within the tolerance), and around that place the laser
  //   field is the object's (explained by d2, not by d) for at least a third of the pixels;
  // - an LED-field blob at q: the laser field at q - d is the object, O(q - d + d2), and less than
  //   half of the LED field's own pixels around the blob are the object's (an LED on the object
  //   sits on its surface, which both fields see: its surroundings move by d2).
  // Blobs are in frame coordinates (after unshift_leds()); `raw` is the frame as it came.
  [[nodiscard]] bool occluded_by_second(ImageView<const Pixel> raw, const Blob& b,
                                        double tol) const noexcept {
    const int W = raw.width(), H = raw.height();
    const int lf = first_row(cfg_.laser_field), of = 1 - lf;
    const bool laser = first_row(b.field) == lf;
    const Vec2<double> d = shift_.d, d2 = shift_.second;
    // 1. The dark rows are the object (the median over the blob's pixels, by partial counting).
    int n = 0, close = 0;
    for (const BlobPixel& q : b.pixels) {
      double dark, object;
      if (laser) {
        dark = field_sample(raw, of, q.x + d.x(), q.y + d.y());
        object = field_sample(raw, lf, q.x + d.x() - d2.x(), q.y + d.y() - d2.y());
      } else {
        dark = field_sample(raw, lf, q.x - d.x(), q.y - d.y());
        object = field_sample(raw, of, q.x - d.x() + d2.x(), q.y - d.y() + d2.y());
      }
      ++n;
      close += std::abs(dark - object) <= tol ? 1 : 0;
    }
    if (n == 0 || 2 * close < n) return false;
    // 2. The object's support beside it: the box grown by 4 px.
    const int x0 = b.bbox.x - 4, x1 = b.bbox.right() + 4, y0 = b.bbox.y - 4, y1 = b.bbox.bottom() + 4;
    int ring = 0, object = 0;
    if (laser) {
      const Vec2<double> off = d - d2;  // where the laser field sees the object the LED field shows
      for (int y = y0; y <= y1; ++y)
        for (int x = x0; x <= x1; ++x) {
          const int qx = static_cast<int>(std::lround(x + off.x()));
          int qy = static_cast<int>(std::lround(y + off.y()));
          if ((qy & 1) != lf) ++qy;
          if (qx < 2 || qy < 2 || qx >= W - 2 || qy >= H - 2) continue;
          ++ring;
          const double l = raw.row(qy)[qx];
          const bool by2 = std::abs(l - field_sample(raw, of, qx + d2.x(), qy + d2.y())) <= tol;
          const bool by1 = std::abs(l - field_sample(raw, of, qx + d.x(), qy + d.y())) <= 2.0 * tol;
          object += by2 && !by1 ? 1 : 0;
        }
      return ring > 0 && 3 * object >= ring;
    }
    for (int y = y0; y <= y1; ++y) {
      if ((y & 1) != of) continue;
      for (int x = x0; x <= x1; ++x) {
        if (x >= b.bbox.x - 1 && x <= b.bbox.right() && y >= b.bbox.y - 1 && y <= b.bbox.bottom()) continue;
        if (x < 2 || y < 2 || x >= W - 2 || y >= H - 2) continue;
        ++ring;
        const double o = raw.row(y)[x];
        object += std::abs(o - field_sample(raw, lf, x - d2.x(), y - d2.y())) <= tol ? 1 : 0;
      }
    }
    return ring > 0 && 2 * object < ring;
  }

  // Combing that no resampling explains: where a moving object uncovers the background, one field
  // sees the background and the other the object. Such a blob's lit rows continue the far side's
  // rows (same surface), and its dark rows continue the near side's dark rows (the object); a
  // marker's lit rows stand out from both sides. Tested per row on bands 2..4 px beside the box.
  [[nodiscard]] bool occlusion_like(ImageView<const Pixel> frame, const Blob& b) const noexcept {
    const int W = frame.width(), H = frame.height();
    const int parity = first_row(b.field);
    const int xl0 = b.bbox.x - 4, xl1 = b.bbox.x - 2, xr0 = b.bbox.right() + 1, xr1 = b.bbox.right() + 3;
    if (xl0 < 0 || xr1 >= W) return false;
    int rows = 0, hits = 0;
    for (int y = b.bbox.y + (((b.bbox.y & 1) != parity) ? 1 : 0); y < b.bbox.bottom(); y += 2) {
      if (y < 1 || y + 1 >= H) continue;
      const Pixel* a = frame.row(y);
      const Pixel* u = frame.row(y - 1);
      const Pixel* d = frame.row(y + 1);
      const auto mean = [](const Pixel* r, int x0, int x1) noexcept {
        double s = 0.0;
        for (int x = x0; x <= x1; ++x) s += r[x];
        return s / (x1 - x0 + 1);
      };
      const double ai = mean(a, b.bbox.x, b.bbox.right() - 1), al = mean(a, xl0, xl1), ar = mean(a, xr0, xr1);
      const double bi = 0.5 * (mean(u, b.bbox.x, b.bbox.right() - 1) + mean(d, b.bbox.x, b.bbox.right() - 1));
      const double bl = 0.5 * (mean(u, xl0, xl1) + mean(d, xl0, xl1));
      const double br = 0.5 * (mean(u, xr0, xr1) + mean(d, xr0, xr1));
      const double m = ai - bi;
      if (!(m > 0.0)) continue;
      ++rows;
      const double k = cfg_.occlusion_fraction * m;
      const bool object_left = std::abs(bi - bl) < k && std::abs(ai - ar) < k;
      const bool object_right = std::abs(bi - br) < k && std::abs(ai - al) < k;
      if (object_left || object_right) ++hits;
    }
    return rows >= 2 && hits * 5 >= rows * 3;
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

  // Demodulated amplitude of row y at column x: the row minus the mean of the other field's rows
  // y - 1 and y + 1 (positive where the row's field is lit).
  static double demodulated(ImageView<const Pixel> frame, int x, int y) noexcept {
    return static_cast<double>(frame.row(y)[x]) -
           0.5 * (static_cast<double>(frame.row(y - 1)[x]) + static_cast<double>(frame.row(y + 1)[x]));
  }

  // Combing that the combing test could not rule out near a side border (only a motion out of
  // the image, or one beyond max_shift, explains it) is decided per blob. A blob within the border
  // band is combing when, on any of its field's rows (1) its field is lit at the nearest border
  // column itself (demodulated amplitude above border_fraction of the blob's peak): the moving
  // object's light came in from beyond the border, while a marker's light ends inside the image;
  // or (2) its field is still lit two columns beyond the blob's first or last pixel on that row
  // (above half the peak): the blob is the border end of a lit structure whose pixels farther in
  // were explained as combing (a marker's blob holds all of its lit pixels; its light falls off
  // within a pixel of the blob's edge). Both limits are at least the combing tolerance.
  [[nodiscard]] bool border_combing(ImageView<const Pixel> frame, const Blob& b, double tol,
                                    int band) const noexcept {
    const int W = frame.width(), H = frame.height();
    const bool left = b.bbox.x < band;
    const bool right = b.bbox.right() > W - band;
    if (!left && !right) return false;
    double peak = 0.0;
    for (const BlobPixel& q : b.pixels)
      if (q.y >= 1 && q.y + 1 < H) peak = std::max(peak, demodulated(frame, q.x, q.y));
    const double at_border = std::max(tol, cfg_.border_fraction * peak);
    const double beyond = std::max(tol, 0.5 * peak);
    const auto lit_beyond = [&](int x0, int x1, int y) noexcept {
      return (x0 - 2 >= 0 && demodulated(frame, x0 - 2, y) > beyond) ||
             (x1 + 2 < W && demodulated(frame, x1 + 2, y) > beyond);
    };
    const int parity = first_row(b.field);
    for (int y = b.bbox.y + (((b.bbox.y & 1) != parity) ? 1 : 0); y < b.bbox.bottom(); y += 2) {
      if (y < 1 || y + 1 >= H) continue;
      if (left && demodulated(frame, 0, y) > at_border) return true;
      if (right && demodulated(frame, W - 1, y) > at_border) return true;
    }
    // The pixels are in raster order within the blob: each row's first and last pixel.
    int row = -1, x0 = 0, x1 = 0;
    for (const BlobPixel& q : b.pixels) {
      if (q.y != row) {
        if (row >= 1 && row + 1 < H && lit_beyond(x0, x1, row)) return true;
        row = q.y;
        x0 = x1 = q.x;
      }
      x0 = std::min(x0, q.x);
      x1 = std::max(x1, q.x);
    }
    return row >= 1 && row + 1 < H && lit_beyond(x0, x1, row);
  }

  // --- Faint markers the combing test explained as a moved flank (config faint_rescue). ---

  // Step 2: a candidate that is_combing() dropped is asked again, with its set, when it is weak and
  // outside the side-border band (decided there by border_combing()).
  // Only lit pixels are asked: the row must exceed the mean of the other field's rows y - 1 and
  // y + 1 by more than the combing tolerance (the filter's support reaches a little beyond a
  // marker's light; is_combing() drops such pixels without any motion, and so they stay dropped).
  [[nodiscard]] bool faint_candidate(ImageView<const Pixel> frame, const BlobPixel& c,
                                     const CombingParams& cp, int band) const noexcept {
    if (c.x < band || c.x >= frame.width() - band) return false;
    if (!(static_cast<double>(c.response) <=
          cfg_.faint_max_thresholds * static_cast<double>(thr_[static_cast<std::size_t>(c.y & 1)])))
      return false;
    const double v = frame.row(c.y)[c.x];
    return demodulated(frame, c.x, c.y) > cp.tolerance + cp.relative_tolerance * v;
  }

  static constexpr int kFaintMaxBox = 48;   // a set this large or larger is not one faint spot
  static constexpr int kFaintMargin = 6;    // the fit window: the set's box grown by this
  static constexpr int kFaintMaxSets = 32;  // sets fitted per frame at most (bounded time)

  // The second opinion for one connected set of provisional candidates (`s`: box, counts, moments,
  // response-weighted centroid; all on the rows of one field; its runs carry acc == set).
  // Physics: a marker adds light to its field only, so (1) its demodulated amplitude
  // m = I(y) - (I(y-1) + I(y+1)) / 2 is a compact bump on a plane (the scene adds only the small,
  // smooth difference of what the two fields saw), and (2) no motion of the other field explains
  // the lit field there: combing is the other field's own content moved, a marker is not in it.
  // (1) m = A exp(-|p - c|^2 / 2 s^2) + b0 + b1 x + b2 y on the set's box grown by kFaintMargin:
  // the plane from the window's rim, c and s from the log-linear fit of the rest (as the spot fit),
  // then A and the plane by linear least squares. (2) Least squares over the lit pixels within
  // 2.5 s of c for every motion d the combing test searches (odd dy: the other field's rows, even
  // dy: the mean of the two rows around, dx on a half-pixel grid): combing says
  // L(p) = O(p + d) + k, a marker L(p) = O(p + d) + k + a g(p), g the fitted bump. Kept when one
  // motion and the bump explain the pixels within the noise while the best motion alone leaves
  // at least three times the residual energy. On success the centre and the squared radius of
  // the pixels to keep (2.5 s) go to (centre, keep2). Scratch: sorted_ (free until label()).
  // The cheap part: a set that could be one marker (enough pixels on two rows or more of its field,
  // smaller than kFaintMaxBox, round). Such a set always lies on a screened row (screen_rows), so
  // the screened and the exact path ask the same sets.
  [[nodiscard]] bool faint_shape(const Acc& s) const noexcept {
    if (s.n < std::max(cfg_.min_marker_pixels, cfg_.min_blob_pixels) || s.y1 <= s.y0) return false;
    if (s.x1 - s.x0 >= kFaintMaxBox || s.y1 - s.y0 >= kFaintMaxBox) return false;
    return elongation(s) <= cfg_.max_elongation;  // longer: a band of combing, not a round marker
  }

  bool faint_bump(ImageView<const Pixel> frame, const Acc& s, int set, int nruns, double pix_sigma,
                  const CombingParams& cp, Vec2<double>& centre, double& keep2) noexcept {
    const int W = frame.width(), H = frame.height();
    const int parity = s.y0 & 1;
    const int sat = clip_level();
    const int S = std::max(cp.max_shift, 1), V = cp.max_vertical >= 2 ? 3 : 1;
    const int wx0 = std::max(s.x0 - kFaintMargin, S + 1), wx1 = std::min(s.x1 + kFaintMargin, W - S - 3);
    int wy0 = std::max(s.y0 - kFaintMargin, V + 1);
    const int wy1 = std::min(s.y1 + kFaintMargin, H - V - 2);
    if ((wy0 & 1) != parity) ++wy0;
    if (wx1 - wx0 < 4 || wy1 <= wy0) return false;
    const double t = static_cast<double>(thr_[static_cast<std::size_t>(parity)]) / kBlinkLitGain;
    const double sigma_m = std::max(0.5, pix_sigma) * std::sqrt(1.5);
    const double x0 = s.swx / s.sw, y0 = s.swy / s.sw;
    // Samples: the window's unclipped lit pixels and their m (in `response`).
    BlobPixel* smp = sorted_.data();
    const int cap = static_cast<int>(sorted_.size());
    int n = 0;
    for (int y = wy0; y <= wy1; y += 2) {
      const Pixel* a = frame.row(y);
      const Pixel* u = frame.row(y - 1);
      const Pixel* d = frame.row(y + 1);
      for (int x = wx0; x <= wx1 && n < cap; ++x) {
        if (a[x] >= sat || u[x] >= sat || d[x] >= sat) continue;
        smp[n++] = BlobPixel{x, y, static_cast<float>(a[x] - 0.5 * (u[x] + d[x]))};
      }
    }
    if (n < 24) return false;
    // (1a) The plane from the window's rim (2 px and more outside the set's box).
    Eigen::Matrix3d N3 = Eigen::Matrix3d::Zero();
    Eigen::Vector3d r3 = Eigen::Vector3d::Zero();
    int rim = 0;
    for (int i = 0; i < n; ++i) {
      const BlobPixel& q = smp[i];
      if (q.x >= s.x0 - 2 && q.x <= s.x1 + 2 && q.y >= s.y0 - 2 && q.y <= s.y1 + 2) continue;
      const Eigen::Vector3d f(1.0, q.x - x0, q.y - y0);
      N3.noalias() += f * f.transpose();
      r3 += q.response * f;
      ++rim;
    }
    if (rim < 12) return false;
    const Eigen::Vector3d pl = N3.ldlt().solve(r3);
    if (!pl.allFinite()) return false;
    // (1b) c and s: ln (m - plane) = c0 + c1 u + c2 v + c3 (u^2 + v^2), weights (m - plane)^2.
    const double floor_m = std::max(0.5 * t, 2.0 * sigma_m);
    Eigen::Matrix4d N4 = Eigen::Matrix4d::Zero();
    Eigen::Vector4d r4 = Eigen::Vector4d::Zero();
    int lit = 0;
    for (int i = 0; i < n; ++i) {
      const BlobPixel& q = smp[i];
      const double u = q.x - x0, v = q.y - y0;
      const double mm = q.response - (pl(0) + pl(1) * u + pl(2) * v);
      if (!(mm > floor_m)) continue;
      const Eigen::Vector4d f(1.0, u, v, u * u + v * v);
      N4.noalias() += (mm * mm) * f * f.transpose();
      r4 += (mm * mm * std::log(mm)) * f;
      ++lit;
    }
    if (lit < 8) return false;
    const Eigen::Vector4d lc = N4.ldlt().solve(r4);
    if (!lc.allFinite() || !(lc(3) < 0.0)) return false;
    const double sg = std::sqrt(-0.5 / lc(3));
    const Vec2<double> c(x0 - 0.5 * lc(1) / lc(3), y0 - 0.5 * lc(2) / lc(3));
    if (!(sg > 0.8) || !(sg < 15.0) || !c.allFinite()) return false;
    // (1c) A and the plane given c and s, and the residual.
    Eigen::Matrix4d M4 = Eigen::Matrix4d::Zero();
    Eigen::Vector4d q4 = Eigen::Vector4d::Zero();
    const double k2 = -0.5 / (sg * sg);
    for (int i = 0; i < n; ++i) {
      const BlobPixel& q = smp[i];
      const double dx = q.x - c.x(), dy = q.y - c.y();
      const Eigen::Vector4d f(std::exp(k2 * (dx * dx + dy * dy)), 1.0, q.x - x0, q.y - y0);
      M4.noalias() += f * f.transpose();
      q4 += q.response * f;
    }
    const Eigen::Vector4d ab = M4.ldlt().solve(q4);
    if (!ab.allFinite()) return false;
    double rss = 0.0;
    for (int i = 0; i < n; ++i) {
      const BlobPixel& q = smp[i];
      const double dx = q.x - c.x(), dy = q.y - c.y();
      const double r = q.response - (ab(0) * std::exp(k2 * (dx * dx + dy * dy)) + ab(1) + ab(2) * (q.x - x0) +
                                     ab(3) * (q.y - y0));
      rss += r * r;
    }
    const double amp = ab(0), rms = std::sqrt(rss / n);
    // A compact bump well above the noise and the fit residual.
    if (!(amp > t) || !(amp > 4.0 * rms) || !(rms < 2.0 * sigma_m + 0.15 * amp)) return false;
    // Centred on the set itself: the set holds a pixel within max(1.5, s / 2) of the bump's centre.
    // Where the combing test kept a marker's centre, the marker is detected and the set is its rim:
    // it stays dropped, so a detected marker's blob is never changed and never split.
    {
      const double near2 = std::max(2.25, 0.25 * sg * sg);
      bool centred = false;
      for (int k = 0; k < nruns && !centred; ++k) {
        const Run& r = runs_[static_cast<std::size_t>(k)];
        if (r.acc != set) continue;
        const double dy = r.y - c.y();
        const double dx = std::max({0.0, r.x0 - c.x(), c.x() - r.x1});
        centred = dx * dx + dy * dy <= near2;
      }
      if (!centred) return false;
    }
    // (2) The motions. Samples: every other column of the unclipped lit pixels within 2.5 s of c
    // (where the bump is; near-clipped ones left out: their value is unknown), g in `response`.
    const int near_sat = sat - static_cast<int>(std::ceil(cp.tolerance + cp.relative_tolerance * sat));
    int ns = 0;
    double sg1 = 0.0, sg2 = 0.0;
    for (int i = 0; i < n; ++i) {
      const BlobPixel q = smp[i];
      const double dx = q.x - c.x(), dy = q.y - c.y(), r2 = dx * dx + dy * dy;
      if (((q.x - wx0) & 1) != 0 || r2 > 6.25 * sg * sg || frame.row(q.y)[q.x] >= near_sat) continue;
      const double g = std::exp(k2 * r2);
      smp[ns++] = BlobPixel{q.x, q.y, static_cast<float>(g)};
      sg1 += g;
      sg2 += g * g;
    }
    if (ns < 24) return false;
    const double gvar = sg2 - sg1 * sg1 / ns;
    if (!(gvar > 0.0)) return false;
    // Residual energies of motion (dy, dx2 half pixels): combing alone and with the bump; false
    // when the motion puts a clipped pixel of the other field onto an unclipped lit one (then it
    // is not the lit field's motion: that pixel would be clipped in both).
    const auto motion = [&](int dy, int dx2, double& rc, double& rb) noexcept {
      const int ya = (dy & 1) != 0 ? dy : dy - 1, yb = (dy & 1) != 0 ? dy : dy + 1;
      const int xa = dx2 >= 0 ? dx2 / 2 : -((1 - dx2) / 2), xb = (dx2 & 1) != 0 ? xa + 1 : xa;
      double s1 = 0.0, s2 = 0.0, sgr = 0.0;
      for (int i = 0; i < ns; ++i) {
        const BlobPixel& q = smp[i];
        const Pixel* row_a = frame.row(q.y + ya);
        const Pixel* row_b = frame.row(q.y + yb);
        const int o00 = row_a[q.x + xa], o01 = row_a[q.x + xb], o10 = row_b[q.x + xa], o11 = row_b[q.x + xb];
        if (std::max(std::max(o00, o01), std::max(o10, o11)) >= sat) return false;
        const double r = frame.row(q.y)[q.x] - 0.25 * (o00 + o01 + o10 + o11);
        s1 += r;
        s2 += r * r;
        sgr += q.response * r;
      }
      rc = s2 - s1 * s1 / ns;
      const double cg = sgr - sg1 * s1 / ns;
      rb = rc - cg * cg / gvar;
      return true;
    };
    // Whole pixels and the other field's rows first, then the half-pixel neighbours of the best
    // motion for each hypothesis. A motion that alone explains the pixels within the noise
    // (residual sigma sqrt(2) per pixel) decides at once: combing.
    const double noise = std::max(0.5, pix_sigma) * std::sqrt(2.0);
    const double explained = noise * noise * ns;
    double best_c = std::numeric_limits<double>::infinity(), best_b = best_c;
    int bc_dy = 0, bc_dx = 0, bb_dy = 0, bb_dx = 0;
    for (int dy = (V & 1) != 0 ? -V : -V + 1; dy <= V; dy += 2)
      for (int dx2 = -2 * S; dx2 <= 2 * S + 2; dx2 += 2) {
        double rc, rb;
        if (!motion(dy, dx2, rc, rb)) continue;
        if (rc <= explained) return false;
        if (rc < best_c) {
          best_c = rc;
          bc_dy = dy;
          bc_dx = dx2;
        }
        if (rb < best_b) {
          best_b = rb;
          bb_dy = dy;
          bb_dx = dx2;
        }
      }
    if (!(best_c < std::numeric_limits<double>::infinity())) return false;
    for (int h = 0; h < 2; ++h) {
      const int cy0 = h == 0 ? bc_dy : bb_dy, cx0 = h == 0 ? bc_dx : bb_dx;
      for (int ddy = -1; ddy <= 1; ++ddy)
        for (int ddx = -1; ddx <= 1; ++ddx) {
          const int dy = cy0 + ddy, dx2 = cx0 + ddx;
          if ((ddy == 0 && ddx == 0) || dy < -V || dy > V || dx2 < -2 * S || dx2 > 2 * S + 2) continue;
          double rc, rb;
          if (!motion(dy, dx2, rc, rb)) continue;
          if (rc <= explained) return false;
          best_c = std::min(best_c, rc);
          best_b = std::min(best_b, rb);
        }
    }
    if (!(best_b <= 4.0 * explained) || !(best_c >= 3.0 * best_b)) return false;
    centre = c;
    keep2 = 6.25 * sg * sg;
    return true;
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
      const bool ask = faint_shape(s) && asked < budget;
      asked += ask ? 1 : 0;
      s.root = ask && faint_bump(frame, s, a, nruns, pix_sigma, cp, centre, keep2) ? 1 : 0;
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

  // The window rejection of is_combing() (Envelope, Resample) for a run of candidates [xa, xb]
  // on row y: rej[x - xa] = 1 where the pixel is brighter or darker, by more than its tolerance,
  // than every pixel of the other-field lines (y +- 1, and y +- 3 when max_vertical >= 2) within
  // max(max_shift, 1) columns. is_combing() returns false for such a pixel: each match it tries (own-row
  // zero-motion tests, the hint, the search) first requires the centre pixel inside the envelope
  // of a 2x2 cell of those lines and columns. Only pixels at least max_shift + half_width from the
  // side borders (where is_combing() applies the same rejection) are decided here; the others get
  // 0 and are asked. The run is cut into segments of 16 pixels and each segment tested against
  // the max/min over its pixels' windows together (a superset of each pixel's window: a pixel it
  // rejects, its own window rejects; a few it does not reject are asked instead).
  void combing_window(ImageView<const Pixel> frame, const CombingParams& p, int y, int xa, int xb,
                      std::uint8_t* rej) noexcept {
    const int W = frame.width(), H = frame.height();
    // Columns x - S .. x + S: the cells the search tries (shifts -max_shift .. max_shift - 1) and
    // those of the own-row zero-motion tests (x - 1 .. x + 1), so S >= 1 even for max_shift 0.
    const int S = std::max(p.max_shift, 1), w = p.half_width;
    std::fill(rej, rej + (xb - xa + 1), std::uint8_t{0});
    const int lo_x = std::max(xa, S + w), hi_x = std::min(xb, W - S - w - 2);
    if (lo_x > hi_x) return;
    const Pixel* rows[4];
    int nr = 0;
    for (int yy : {y - 3, y - 1, y + 1, y + 3}) {
      if (yy < 0 || yy >= H || (p.max_vertical < 2 && (yy == y - 3 || yy == y + 3))) continue;
      rows[nr++] = frame.row(yy);
    }
    if (nr == 0) return;
    constexpr int kSeg = 16;
    const Pixel* a = frame.row(y);
    for (int s0 = lo_x; s0 <= hi_x; s0 += kSeg) {
      const int s1 = std::min(hi_x, s0 + kSeg - 1);
      int hi = 0, lo = 0;
      detail::window_max_min<Pixel>(rows, nr, s0 - S, s1 + S, hi, lo);
      if constexpr (sizeof(Pixel) == 1) {
        if (tol_table_.matches(p)) {
          // The same test through the tolerance bounds (detail::tol_bound): hi, lo are pixel values.
          for (int x = s0; x <= s1; ++x) {
            const detail::TolBound& b = tol_table_.bound[a[x]];
            rej[x - xa] = (hi < b.hmin || lo > b.lmax) ? 1 : 0;
          }
          continue;
        }
      }
      for (int x = s0; x <= s1; ++x) {
        const int av0 = a[x];
        const double tol0 = p.tolerance + p.relative_tolerance * static_cast<double>(av0);
        rej[x - xa] = (av0 > hi + tol0 || av0 < lo - tol0) ? 1 : 0;
      }
    }
  }

  // Screening (config screen_rows), one pass over the region in steps of four rows. At the pair
  // p, p + 1 (p = 4k, the screened rows): the cheap bound blink_screen_rows() marks the 32-px
  // blocks that may hold a candidate, and the exact filter on those blocks finds the pair's
  // candidates (kept aside) and marks the blocks that hold one (the same marks as the exact filter
  // on the whole row). Then the rows p - 2, p - 1 (not screened) are filtered on the marks of their
  // field's rows y +- 2, dilated by two blocks (whole rows where y - 2 or y + 2 leaves the region),
  // and the pair's candidates follow: raster order, while the rows are still in cache, and no
  // screened row is filtered twice. Marks are bit sets, 64 blocks a word.
  static constexpr int kScreenBlock = 32;
  static bool screened(int y) noexcept { return ((y >> 1) & 1) == 0; }
  static int screen_words(int width) noexcept {
    return ((width + kScreenBlock - 1) / kScreenBlock + 63) / 64;
  }

  // Calls f(b, e) for each run [b, e) of set bits among the first nb bits of `bits`; stops when f returns
  // false.
  template <class F>
  static bool for_each_run(const std::uint64_t* bits, int nb, F&& f) noexcept {
    const int nw = (nb + 63) / 64;
    int b = 0;
    while (b < nb) {
      int k = b >> 6;
      std::uint64_t w = bits[k] & (~std::uint64_t{0} << (b & 63));
      while (w == 0) {
        if (++k >= nw) return true;
        w = bits[k];
      }
      b = k * 64 + std::countr_zero(w);
      if (b >= nb) return true;
      w = ~bits[k] & (~std::uint64_t{0} << (b & 63));
      while (w == 0 && k + 1 < nw) w = ~bits[++k];
      const int e = std::min(nb, w == 0 ? nw * 64 : k * 64 + std::countr_zero(w));
      if (!f(b, e)) return false;
      b = e;
    }
    return true;
  }

  bool screened_scan(ImageView<const Pixel> frame, const Rect& region, Sink& sink) noexcept {
    const int nb = (region.width + kScreenBlock - 1) / kScreenBlock;
    const int nw = screen_words(region.width);
    std::uint64_t* mask = mask_.data();  // region.height rows of nw words
    std::uint64_t* bound = mask + static_cast<std::size_t>(region.height) * nw;  // 2 rows
    std::uint64_t* act = bound + 2 * static_cast<std::size_t>(nw);               // 1 row
    const auto row_mask = [&](int y) noexcept { return mask + static_cast<std::size_t>(y - region.y) * nw; };
    const auto scan_blocks = [&](int y, int b, int e, auto& out) noexcept {
      const int x0 = region.x + b * kScreenBlock;
      const int x1 = std::min(region.right(), region.x + e * kScreenBlock);
      return blink_scan<Pixel>(frame, Rect{x0, y, x1 - x0, 1}, thr_[0], thr_[1], buffers(), out);
    };
    // The screened rows' exact pass: marks every block with a response above the threshold, and
    // keeps the candidates the detector's Sink would take (off the 2-pixel frame border). At most
    // one per column and row: 2 rows fit in stage_.
    struct StageSink {
      std::uint64_t* m;
      int x0;
      BlobPixel* out;
      int n;
      int w, h;
      bool push(int x, int y, std::int32_t r) noexcept {
        const int b = (x - x0) / kScreenBlock;
        m[b >> 6] |= std::uint64_t{1} << (b & 63);
        if (x < 2 || y < 2 || x >= w - 2 || y >= h - 2) return true;
        out[n++] = BlobPixel{x, y, static_cast<float>(r)};
        return true;
      }
    };
    // A row that is not screened: on the dilated marks of y - 2 and y + 2, or whole.
    const auto other_row = [&](int y) noexcept {
      if (y - 2 < region.y || y + 2 >= region.bottom())
        return blink_scan<Pixel>(frame, Rect{region.x, y, region.width, 1}, thr_[0], thr_[1], buffers(),
                                 sink);
      const std::uint64_t* up = row_mask(y - 2);
      const std::uint64_t* dn = row_mask(y + 2);
      for (int k = 0; k < nw; ++k) {
        const std::uint64_t m = up[k] | dn[k];
        const std::uint64_t lo = k > 0 ? up[k - 1] | dn[k - 1] : 0;
        const std::uint64_t hi = k + 1 < nw ? up[k + 1] | dn[k + 1] : 0;
        act[k] = m | m << 1 | m << 2 | m >> 1 | m >> 2 | lo >> 63 | lo >> 62 | hi << 63 | hi << 62;
      }
      return for_each_run(act, nb, [&](int b, int e) noexcept { return scan_blocks(y, b, e, sink); });
    };
    // Row 4k is even, 4k + 1 odd; 4k + 1 < height (even) always.
    int p = region.y & ~3;
    for (; p < region.bottom(); p += 4) {
      if (p + 1 < region.y) continue;  // rows p + 2, p + 3 follow the next pair
      blink_screen_rows<Pixel>(frame, p, region.x, region.width, thr_[0], thr_[1], bound, bound + nw);
      StageSink st{nullptr, region.x, stage_.data(), 0, frame.width(), frame.height()};
      for (int r = 0; r < 2; ++r) {
        const int y = p + r;
        if (y < region.y || y >= region.bottom()) continue;
        st.m = row_mask(y);
        std::fill(st.m, st.m + nw, std::uint64_t{0});
        for_each_run(bound + static_cast<std::size_t>(r) * nw, nb,
                     [&](int b, int e) noexcept { return scan_blocks(y, b, e, st); });
      }
      for (int y = std::max(p - 2, region.y); y < p; ++y)
        if (!other_row(y)) return false;
      for (int i = 0; i < st.n; ++i) {
        const BlobPixel& c = stage_[static_cast<std::size_t>(i)];
        if (!sink.push(c.x, c.y, static_cast<std::int32_t>(c.response))) return false;
      }
    }
    for (int y = std::max(p - 2, region.y); y < std::min(p, region.bottom()); ++y)
      if (!other_row(y)) return false;
    return true;
  }

  // Temporal confirmation: a blob fails unless the previous frame had a blob of its field nearby.
  void confirm_blobs() noexcept {
    const double r2 = cfg_.confirm_radius * cfg_.confirm_radius;
    const auto confirm = [&](Blob* arr, int n) {
      for (int i = 0; i < n; ++i) {
        Blob& b = arr[i];
        const std::size_t f = static_cast<std::size_t>(first_row(b.field));
        bool near = false;
        for (int k = 0; k < n_hist_[f] && !near; ++k) {
          const Point& p = hist_[f][static_cast<std::size_t>(k)];
          const double dx = p.x - b.centre.x(), dy = p.y - b.centre.y();
          near = dx * dx + dy * dy <= r2;
        }
        for (int k = 0; k < n_mem_[f] && !near; ++k) {
          const Memory& p = mem_[f][static_cast<std::size_t>(k)];
          const double dx = p.x - b.centre.x(), dy = p.y - b.centre.y();
          near = dx * dx + dy * dy <= 4.0 * r2;
        }
        if (!near && b.snr_passed) {
          b.snr_passed = false;
          b.unconfirmed = true;
          ++stats_.blobs_unconfirmed;
        }
      }
    };
    confirm(blobs_.data(), n_las_);
    confirm(blobs_.data() + cfg_.max_blobs_per_field, n_led_);
  }

  // ln(k / 2): a table for 8-bit pixels (k = 2 m, |k| <= 510, the same value std::log gives), std::log
  // otherwise.
  static double log_half(int k) noexcept {
    if constexpr (sizeof(Pixel) == 1) {
      static const std::array<double, 511> table = [] {
        std::array<double, 511> t{};
        for (std::size_t i = 1; i < t.size(); ++i) t[i] = std::log(0.5 * static_cast<double>(i));
        return t;
      }();
      if (k > 0 && k < 511) return table[static_cast<std::size_t>(k)];
    }
    return std::log(0.5 * k);
  }

  // The sums of refine_spots()'s normal equations over the unclipped lit-row pixels of window r
  // (rows of `parity`) with m > floor_m, features f = (1, x, y, q = x^2 + y^2) about `c`, weight
  // w = m^2: a[0][j] = sum w f_j, a[i][j] = sum (w f_i) f_j (i = 1..3), a[4][j] = sum (w ln m) f_j,
  // each summed in pixel order, so the same doubles as seventeen scalar sums. Written as rows of
  // four lanes (the compiler makes them vector operations; no FMA contraction: none of these
  // targets has FMA). The 8-bit build is also compiled for AVX2 and picked at run time.
  struct SpotSums {
    std::array<std::array<double, 4>, 5> a;
    int used;
  };
  [[gnu::always_inline]] static inline void spot_sums_body(ImageView<const Pixel> frame, const Rect& r,
                                                           int parity, const Vec2<double>& c, int sat,
                                                           double floor_m, SpotSums& out) noexcept {
#if defined(__GNUC__) || defined(__clang__)
    // GCC/Clang vector extension: lane-wise IEEE operations (two SSE2 or one AVX operation).
    using L4 = double __attribute__((vector_size(32)));
#else
    struct L4 {
      double v[4];
      double operator[](int j) const noexcept { return v[j]; }
      L4& operator+=(const L4& o) noexcept {
        for (int j = 0; j < 4; ++j) v[j] += o.v[j];
        return *this;
      }
      friend L4 operator*(double s, const L4& o) noexcept {
        return L4{{s * o.v[0], s * o.v[1], s * o.v[2], s * o.v[3]}};
      }
    };
#endif
    L4 a0{}, a1{}, a2{}, a3{}, a4{};
    int used = 0;
    for (int y = r.y + (((r.y & 1) != parity) ? 1 : 0); y < r.bottom(); y += 2) {
      const Pixel* up = frame.row(y - 1);
      const Pixel* row = frame.row(y);
      const Pixel* dn = frame.row(y + 1);
      const double yy = y - c.y();
      for (int x = r.x; x < r.right(); ++x) {
        const int av = row[x], u = up[x], d = dn[x];
        if (av >= sat || u >= sat || d >= sat) continue;
        const int twice_m = 2 * av - u - d;  // m = twice_m / 2 exactly
        const double m = 0.5 * twice_m;
        if (m <= floor_m) continue;
        const double xx = x - c.x();
        const L4 f{1.0, xx, yy, xx * xx + yy * yy};
        const double w = m * m;
        const double wl = w * log_half(twice_m);
        const L4 wf = w * f;
        a0 += wf;
        a1 += wf[1] * f;
        a2 += wf[2] * f;
        a3 += wf[3] * f;
        a4 += wl * f;
        ++used;
      }
    }
    for (int j = 0; j < 4; ++j) {
      const std::size_t k = static_cast<std::size_t>(j);
      out.a[0][k] = a0[j];
      out.a[1][k] = a1[j];
      out.a[2][k] = a2[j];
      out.a[3][k] = a3[j];
      out.a[4][k] = a4[j];
    }
    out.used = used;
  }
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  __attribute__((target("avx2"))) static void spot_sums_avx2(ImageView<const Pixel> frame, const Rect& r,
                                                             int parity, const Vec2<double>& c, int sat,
                                                             double floor_m, SpotSums& out) noexcept {
    spot_sums_body(frame, r, parity, c, sat, floor_m, out);
  }
#endif
  static void spot_sums(ImageView<const Pixel> frame, const Rect& r, int parity, const Vec2<double>& c,
                        int sat, double floor_m, SpotSums& out) noexcept {
#ifdef TROCAR_BLINK_AVX2_DISPATCH
    if constexpr (sizeof(Pixel) == 1) {
      if (detail::cpu_has_avx2()) return spot_sums_avx2(frame, r, parity, c, sat, floor_m, out);
    }
#endif
    spot_sums_body(frame, r, parity, c, sat, floor_m, out);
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
      SpotSums sums{};
      spot_sums(frame, r, parity, b.centroid, sat, floor_m, sums);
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

  // Splits a laser spot out of a blob merged with combing. Where a moving instrument's edge
  // crosses a spot, the lit field sees the tissue (plus the spot) and the other field the
  // instrument: the demodulated amplitude has a step there, but the lit field's own intensity is
  // the smooth tissue plus the round spot. Fits I = A exp(-|p - c|^2 / 2 s^2) + b0 + b1 x + b2 y to
  // the blob's unclipped pixels around a seed (Levenberg-Marquardt, two windows); on success the
  // blob is cut to the pixels within 2.5 s of c.
  void split_spot(ImageView<const Pixel> frame, Blob& b, double pix_sigma) noexcept {
    if (b.pixel_count > cfg_.max_split_pixels) return;
    // Seeds: the blob pixels where the lit field stands out most from two rings around them in
    // the same field (radius ~5 and ~9 px), against the ring's second-brightest point: a round
    // bump (the spot) stands out from every side; a band, an edge or the highlight's flank (clipped
    // ring points count as the maximum) have bright ring points. Up to three, 12 px apart.
    const int sat = clip_level();
    const int W = frame.width(), H = frame.height();
    const auto bump = [&](const BlobPixel& q) noexcept {
      static constexpr int kRing[2][8][2] = {
          {{5, 0}, {-5, 0}, {0, 4}, {0, -4}, {4, 4}, {-4, 4}, {4, -4}, {-4, -4}},
          {{9, 0}, {-9, 0}, {0, 8}, {0, -8}, {6, 6}, {-6, 6}, {6, -6}, {-6, -6}}};
      const int v = frame(q.x, q.y);
      if (v >= sat) return -1.0;
      double best = -1.0;
      for (const auto& ring : kRing) {
        int m1 = 0, m2 = 0;  // largest and second largest ring values
        bool inside = true;
        for (const auto& o : ring) {
          const int x = q.x + o[0], y = q.y + o[1];
          if (x < 0 || y < 0 || x >= W || y >= H) {
            inside = false;
            break;
          }
          const int r = frame(x, y);
          if (r > m1) {
            m2 = m1;
            m1 = r;
          } else if (r > m2) {
            m2 = r;
          }
        }
        if (inside) best = std::max(best, static_cast<double>(v - m2));
      }
      return best;
    };
    std::array<Vec2<double>, 3> seeds{};
    for (int k = 0; k < 3; ++k) {
      const BlobPixel* best = nullptr;
      double best_v = 0.0;
      for (const BlobPixel& q : b.pixels) {
        const double bv = bump(q);
        if (!(bv > best_v)) continue;
        bool far = true;
        for (int j = 0; j < k; ++j)
          far = far && (Vec2<double>(q.x, q.y) - seeds[static_cast<std::size_t>(j)]).squaredNorm() > 144.0;
        if (far) {
          best = &q;
          best_v = bv;
        }
      }
      if (best == nullptr) return;
      seeds[static_cast<std::size_t>(k)] = Vec2<double>(best->x, best->y);
      if (fit_spot(frame, b, pix_sigma, seeds[static_cast<std::size_t>(k)])) return;
    }
  }

  // One fit of split_spot around `seed`; true when a compact spot was found and the blob was cut.
  bool fit_spot(ImageView<const Pixel> frame, Blob& b, double pix_sigma, const Vec2<double>& seed) noexcept {
    const int sat = clip_level();
    const double x0 = seed.x(), y0 = seed.y();
    using V7 = Eigen::Matrix<double, 7, 1>;
    using M7 = Eigen::Matrix<double, 7, 7>;
    V7 p = V7::Zero();
    double lo = std::numeric_limits<double>::infinity();
    for (const BlobPixel& q : b.pixels)
      if ((q.x - x0) * (q.x - x0) + (q.y - y0) * (q.y - y0) <= 144.0)
        lo = std::min(lo, static_cast<double>(frame(q.x, q.y)));
    const double peak = frame(static_cast<int>(x0), static_cast<int>(y0));
    if (!(lo < peak)) return false;
    p << peak - lo, x0, y0, 3.0, lo, 0.0, 0.0;
    double window = 12.0;
    int used = 0;
    double rms = 0.0;
    // Each pass visits only the blob's rows within the window (the pixels are in raster order), so
    // a fit costs in proportion to the window, not to the blob: a long band of combing is cheap.
    const bool by_rows =
        std::is_sorted(b.pixels.begin(), b.pixels.end(),
                       [](const BlobPixel& u, const BlobPixel& v) noexcept { return u.y < v.y; });
    const auto rows_near = [&](double yc) noexcept {
      if (!by_rows) return b.pixels;
      const auto lo_it = std::lower_bound(b.pixels.begin(), b.pixels.end(), yc - window,
                                          [](const BlobPixel& q, double y) noexcept { return q.y < y; });
      const auto hi_it = std::upper_bound(lo_it, b.pixels.end(), yc + window,
                                          [](double y, const BlobPixel& q) noexcept { return y < q.y; });
      return b.pixels.subspan(static_cast<std::size_t>(lo_it - b.pixels.begin()),
                              static_cast<std::size_t>(hi_it - lo_it));
    };
    const auto cost = [&](const V7& q, bool accumulate, M7* JtJ, V7* Jtr) noexcept {
      double c = 0.0;
      int n = 0;
      const double cx = q(1), cy = q(2), s2 = q(3) * q(3);
      for (const BlobPixel& px : rows_near(p(2))) {
        const double dxs = px.x - p(1), dys = px.y - p(2);  // window around the current estimate
        if (dxs * dxs + dys * dys > window * window) continue;
        const int v = frame(px.x, px.y);
        if (v >= sat) continue;
        const double dx = px.x - cx, dy = px.y - cy, r2 = dx * dx + dy * dy;
        const double e = std::exp(-0.5 * r2 / s2);
        const double model = q(0) * e + q(4) + q(5) * (px.x - x0) + q(6) * (px.y - y0);
        const double r = v - model;
        c += r * r;
        ++n;
        if (accumulate) {
          V7 J;
          J << e, q(0) * e * dx / s2, q(0) * e * dy / s2, q(0) * e * r2 / (s2 * q(3)), 1.0, px.x - x0,
              px.y - y0;
          JtJ->noalias() += J * J.transpose();
          *Jtr += J * r;
        }
      }
      used = n;
      return c;
    };
    for (int stage = 0; stage < 2; ++stage) {
      double lambda = 1e-2;
      for (int it = 0; it < 15; ++it) {
        M7 JtJ = M7::Zero();
        V7 Jtr = V7::Zero();
        const double c0 = cost(p, true, &JtJ, &Jtr);
        if (used < 12) return false;
        M7 H = JtJ;
        H.diagonal() += lambda * JtJ.diagonal().cwiseMax(1e-9);
        const V7 step = H.ldlt().solve(Jtr);
        if (!step.allFinite()) return false;
        V7 q = p + step;
        q(3) = std::clamp(std::abs(q(3)), 0.7, 20.0);
        const V7 keep = p;
        const double c1 = cost(q, false, nullptr, nullptr);
        if (c1 < c0) {
          p = q;
          lambda = std::max(1e-6, lambda * 0.3);
          if (step.head<4>().norm() < 1e-3) break;
        } else {
          p = keep;
          lambda *= 10.0;
        }
      }
      window = std::clamp(3.0 * p(3), 5.0, 30.0);
    }
    rms = std::sqrt(cost(p, false, nullptr, nullptr) / std::max(1, used));
    if (used < 12) return false;  // the final window holds too few unclipped pixels to judge the fit
    // A compact bright spot: amplitude well above the noise and the fit residual, centre near
    // the seed, a plausible width, and at least a third of its core present in the blob.
    const double amp = p(0), sg = p(3);
    const Vec2<double> c(p(1), p(2));
    if (!p.allFinite() || !(amp > std::max(10.0, 8.0 * pix_sigma)) || !(amp > 4.0 * rms) || !(sg > 0.8) ||
        !(sg < 15.0) || (c - Vec2<double>(x0, y0)).norm() > 2.0 * sg + 2.0)
      return false;
    const double core2 = 2.25 * sg * sg, keep2 = 6.25 * sg * sg;
    int core = 0;
    for (const BlobPixel& q : b.pixels)
      core += (q.x - c.x()) * (q.x - c.x()) + (q.y - c.y()) * (q.y - c.y()) <= core2 ? 1 : 0;
    // The core disc of radius 1.5 s covers ~ pi (1.5 s)^2 / 2 pixels of one field.
    if (3.0 * core < 0.5 * std::numbers::pi * core2) return false;
    // Cut the blob to the spot: its pixels within 2.5 s first (in place, no buffer), then the new statistics.
    BlobPixel* first = sorted_.data() + (b.pixels.data() - sorted_.data());
    BlobPixel* last = first + b.pixels.size();
    BlobPixel* mid = std::partition(first, last, [&](const BlobPixel& q) noexcept {
      return (q.x - c.x()) * (q.x - c.x()) + (q.y - c.y()) * (q.y - c.y()) <= keep2;
    });
    const int n = static_cast<int>(mid - first);
    if (n <= 0) return false;
    double sw = 0.0, swx = 0.0, swy = 0.0;
    int bx0 = first->x, bx1 = first->x, by0 = first->y, by1 = first->y;
    for (BlobPixel* q = first; q != mid; ++q) {
      sw += q->response;
      swx += q->response * q->x;
      swy += q->response * q->y;
      bx0 = std::min(bx0, q->x);
      bx1 = std::max(bx1, q->x);
      by0 = std::min(by0, q->y);
      by1 = std::max(by1, q->y);
    }
    if (!(sw > 0.0)) return false;
    b.pixels = std::span<const BlobPixel>(first, static_cast<std::size_t>(n));
    b.pixel_count = n;
    b.response_sum = sw;
    b.centroid = Vec2<double>(swx / sw, swy / sw);
    b.centre = c;
    b.bbox = Rect{bx0, by0, bx1 - bx0 + 1, by1 - by0 + 1};
    b.elongation = 1.0;  // cut to a disc
    b.snr_passed = snr_passes(b);
    return true;
  }

  // sqrt of the ratio of the principal second moments of a set's pixels (its unweighted moments).
  static double elongation(const Acc& s) noexcept {
    const double inv = 1.0 / s.n;
    const double mx = s.sx * inv, my = s.sy * inv;
    // The field samples every other row: add the row quantisation of the continuous shape.
    const double cxx = s.sxx * inv - mx * mx + 1.0 / 12.0;
    const double cyy = s.syy * inv - my * my + 4.0 / 12.0;
    const double cxy = s.sxy * inv - mx * my;
    const double tr = cxx + cyy, det = cxx * cyy - cxy * cxy;
    const double disc = std::sqrt(std::max(0.0, 0.25 * tr * tr - det));
    const double l1 = 0.5 * tr + disc, l2 = std::max(1e-9, 0.5 * tr - disc);
    return std::sqrt(l1 / l2);
  }

  // Runs of consecutive pixels on a row; a run joins the runs of the same field two rows above
  // that overlap it (8-connectivity within the field). Union-find over runs.
  int find(int i) noexcept {
    while (runs_[static_cast<std::size_t>(i)].parent != i) {
      Run& r = runs_[static_cast<std::size_t>(i)];
      r.parent = runs_[static_cast<std::size_t>(r.parent)].parent;
      i = r.parent;
    }
    return i;
  }
  void unite(int a, int b) noexcept {
    a = find(a);
    b = find(b);
    if (a == b) return;
    if (a < b)
      runs_[static_cast<std::size_t>(b)].parent = a;
    else
      runs_[static_cast<std::size_t>(a)].parent = b;
  }

  // Runs of consecutive candidates of cand_ (per region, in raster order) for which take(c) holds,
  // joined into sets (union-find on runs_): a run and a run of its field two rows above that
  // overlap or touch. Returns the number of runs.
  template <class Take>
  int join_runs(Take take) noexcept {
    int nruns = 0;
    int begin = 0;
    for (int ri = 0; ri < region_end_count_; ++ri) {
      const int end = region_end_[static_cast<std::size_t>(ri)];
      // Per parity: the range of runs of the last row of that parity seen in this region.
      std::array<int, 2> prev_b{0, 0}, prev_e{0, 0}, prev_y{-10, -10};
      int row_y = -10, row_b = nruns;
      for (int i = begin; i < end;) {
        const BlobPixel& c = cand_[static_cast<std::size_t>(i)];
        if (!take(c)) {
          ++i;
          continue;
        }
        if (c.y != row_y) {
          if (row_y >= 0) {
            const std::size_t p = static_cast<std::size_t>(row_y & 1);
            prev_b[p] = row_b;
            prev_e[p] = nruns;
            prev_y[p] = row_y;
          }
          row_y = c.y;
          row_b = nruns;
        }
        int j = i + 1;
        while (j < end && take(cand_[static_cast<std::size_t>(j)]) &&
               cand_[static_cast<std::size_t>(j)].y == c.y &&
               cand_[static_cast<std::size_t>(j)].x == cand_[static_cast<std::size_t>(j - 1)].x + 1)
          ++j;
        Run run{c.y, c.x, cand_[static_cast<std::size_t>(j - 1)].x, i, j - i, nruns, 0};
        runs_[static_cast<std::size_t>(nruns)] = run;
        const std::size_t p = static_cast<std::size_t>(c.y & 1);
        if (prev_y[p] == c.y - 2) {
          for (int k = prev_b[p]; k < prev_e[p]; ++k) {
            const Run& q = runs_[static_cast<std::size_t>(k)];
            if (q.x1 + 1 < run.x0) continue;
            if (q.x0 > run.x1 + 1) break;
            unite(k, nruns);
          }
        }
        ++nruns;
        i = j;
      }
      begin = end;
    }
    return nruns;
  }

  // Per set of the runs [0, nruns) (their acc set here): box, count, moments and the centroid
  // weighted by sign * response, in accs_. unite() keeps the smaller index as root, so a run's
  // root precedes it. Returns the number of sets.
  int accumulate_sets(int nruns, double sign) noexcept {
    int nacc = 0;
    for (int k = 0; k < nruns; ++k) {
      const int root = find(k);
      Run& r = runs_[static_cast<std::size_t>(k)];
      if (root == k) {
        r.acc = nacc;
        accs_[static_cast<std::size_t>(nacc++)] =
            Acc{0.0, 0.0, 0.0, 0, r.x0, r.y, r.x1, r.y, -1, 0.0, 0.0, 0.0, 0.0, 0.0};
      } else {
        r.acc = runs_[static_cast<std::size_t>(root)].acc;
      }
      Acc& s = accs_[static_cast<std::size_t>(r.acc)];
      s.n += r.count;
      s.x0 = std::min(s.x0, r.x0);
      s.x1 = std::max(s.x1, r.x1);
      s.y0 = std::min(s.y0, r.y);
      s.y1 = std::max(s.y1, r.y);
      for (int i = r.first; i < r.first + r.count; ++i) {
        const BlobPixel& c = cand_[static_cast<std::size_t>(i)];
        const double w = sign * static_cast<double>(c.response);
        s.sw += w;
        s.swx += w * c.x;
        s.swy += w * c.y;
        s.sx += c.x;
        s.sy += c.y;
        s.sxx += static_cast<double>(c.x) * c.x;
        s.syy += static_cast<double>(c.y) * c.y;
        s.sxy += static_cast<double>(c.x) * c.y;
      }
    }
    return nacc;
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
    // History for the next frame's confirmation: every kept blob, passing or not.
    n_hist_ = {0, 0};
    const auto remember = [&](const Blob* arr, int n) {
      for (int i = 0; i < n; ++i) {
        const std::size_t f = static_cast<std::size_t>(first_row(arr[i].field));
        if (n_hist_[f] < kHist)
          hist_[f][static_cast<std::size_t>(n_hist_[f]++)] = Point{arr[i].centre.x(), arr[i].centre.y()};
        // A blob whose fitted centre left its centroid (a spot partly covered, or merged with
        // combing) confirms near either next frame.
        if (n_hist_[f] < kHist && (arr[i].centre - arr[i].centroid).squaredNorm() > 1.0)
          hist_[f][static_cast<std::size_t>(n_hist_[f]++)] = Point{arr[i].centroid.x(), arr[i].centroid.y()};
      }
    };
    remember(blobs_.data(), n_las_);
    remember(blobs_.data() + cfg_.max_blobs_per_field, n_led_);
    // Memory of passing markers: refreshed where seen, aged elsewhere, forgotten after confirm_memory.
    if (cfg_.confirm_radius > 0.0) {
      const double r2 = cfg_.confirm_radius * cfg_.confirm_radius;
      for (std::size_t f = 0; f < 2; ++f)
        for (int k = 0; k < n_mem_[f]; ++k) ++mem_[f][static_cast<std::size_t>(k)].age;
      const auto refresh = [&](const Blob* arr, int n) {
        for (int i = 0; i < n; ++i) {
          if (!arr[i].snr_passed) continue;
          const std::size_t f = static_cast<std::size_t>(first_row(arr[i].field));
          const double qx = arr[i].centre.x(), qy = arr[i].centre.y();
          int best = -1;
          double best_d = 4.0 * r2;
          for (int k = 0; k < n_mem_[f]; ++k) {
            const Memory& p = mem_[f][static_cast<std::size_t>(k)];
            const double d2 = (p.x - qx) * (p.x - qx) + (p.y - qy) * (p.y - qy);
            if (d2 <= best_d) {
              best_d = d2;
              best = k;
            }
          }
          if (best < 0 && n_mem_[f] < kHist) best = n_mem_[f]++;
          if (best >= 0) mem_[f][static_cast<std::size_t>(best)] = Memory{qx, qy, 0};
        }
      };
      refresh(blobs_.data(), n_las_);
      refresh(blobs_.data() + cfg_.max_blobs_per_field, n_led_);
      for (std::size_t f = 0; f < 2; ++f) {
        int w = 0;
        for (int k = 0; k < n_mem_[f]; ++k)
          if (mem_[f][static_cast<std::size_t>(k)].age <= cfg_.confirm_memory)
            mem_[f][static_cast<std::size_t>(w++)] = mem_[f][static_cast<std::size_t>(k)];
        n_mem_[f] = w;
      }
    }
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
  bool second_{false};
  std::vector<BlobPixel> cand_, sorted_;
  std::vector<Run> runs_;
  std::vector<Acc> accs_;
  std::vector<Blob> blobs_;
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
  static constexpr int kHist = 64;
  struct Point {
    double x, y;
  };
  std::array<std::array<Point, kHist>, 2> hist_{};
  std::array<int, 2> n_hist_{0, 0};
  struct Memory {
    double x, y;
    int age;
  };
  std::array<std::array<Memory, kHist>, 2> mem_{};
  std::array<int, 2> n_mem_{0, 0};
};

}  // namespace trocar::vision
