// One frame's detection and its safety contract (Krupa 2003 §III): the servo reaches only markers
// that passed the S/N check, through accessors that stop on a stale, incomplete or surplus detection.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/blink_taps.hpp"
#include "trocar/vision/blob.hpp"
#include "trocar/vision/marker_config.hpp"

namespace trocar::vision {

template <BlinkPixel P>
class MarkerDetector;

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
  /// Why laser_centre() passes or stops: kPassed; kUnconfirmed (an expected spot failed only the
  /// temporal confirmation); kPartlyUnobservable (a spot on a saturated highlight whose observable
  /// part does not pass the S/N rule); kFailedSnr otherwise (too few pixels, not seen, surplus,
  /// overflow or stale). For logging and for a procedure's choice after the stop; the servo's rule
  /// is laser_centre()'s.
  [[nodiscard]] MarkerVerdict laser_verdict() const noexcept {
    if (laser_centre()) return MarkerVerdict::kPassed;
    if (!common_status() || las_pass_ >= min_lasers_) return MarkerVerdict::kFailedSnr;
    if (las_pass_ + las_unconfirmed_ >= min_lasers_) return MarkerVerdict::kUnconfirmed;
    if (las_unobservable_ > 0) return MarkerVerdict::kPartlyUnobservable;
    return MarkerVerdict::kFailedSnr;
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
      if (las_unobservable_ > 0)
        return fail(Errc::kSafetyStop,
                    "markers: a laser spot is partly unobservable (on a saturated highlight) and its "
                    "observable part fails the S/N check");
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
  int n_las_{0}, las_pass_{0}, las_unconfirmed_{0}, las_unobservable_{0};
  int n_led_{0}, led_pass_{0}, led_unconfirmed_{0};
  int expected_lasers_{1}, min_lasers_{1}, expected_leds_{0};
  bool first_frame_{false};  // the first frame after reset() (confirmation has no history)
  LaserCentre centre_{};
  bool centre_valid_{false};
  std::weak_ptr<const std::atomic<std::uint64_t>> gen_{};
  std::uint64_t gen_value_{0};
};

}  // namespace trocar::vision
