// Simulated 6-DoF pose tracker (hw::PoseTracker; no paper's device, no equation): samples on a
// SimClock at a fixed rate, seeded Gaussian noise on position and orientation, visibility
// switched by the test.
#pragma once

#include <cmath>
#include <cstdint>
#include <optional>

#include "trocar/core/lie.hpp"
#include "trocar/core/random.hpp"
#include "trocar/core/result.hpp"
#include "trocar/hw/tracker.hpp"
#include "trocar/sim/clock.hpp"

namespace trocar::sim {

/// Configuration of a simulated pose tracker.
struct PoseTrackerConfig {
  double rate_hz{60.0};         ///< sample rate, Hz (positive)
  double position_sigma{2e-4};  ///< per-axis position noise, m (>= 0)
  double angle_sigma{1e-3};     ///< per-axis rotation noise (rotation vector), rad (>= 0)
  std::uint64_t seed{1};        ///< noise stream
};

/// A pose tracker that watches one marker whose true pose the test sets. poll() returns, in
/// order, one sample per period whose slot time (k / rate_hz) has passed on the clock; if the
/// caller fell behind by more than one period the older slots are dropped (as a tracker's buffer
/// overflows). A sample taken while the marker is hidden has valid == false. The noise is
/// T = (exp(dw) R, p + dp) with dw, dp ~ N(0, sigma^2) per axis; residual_m reports
/// sqrt(3) position_sigma, the expected RMS position error. poll() is noexcept and allocation-free.
template <typename S = double>
class BasicPoseTracker {
 public:
  [[nodiscard]] static Result<BasicPoseTracker> create(const PoseTrackerConfig& config,
                                                       const SimClock& clock) noexcept {
    if (!std::isfinite(config.rate_hz) || !(config.rate_hz > 0.0))
      return fail(Errc::kInvalidArgument, "PoseTracker: rate_hz must be positive and finite");
    if (!std::isfinite(config.position_sigma) || !std::isfinite(config.angle_sigma) ||
        config.position_sigma < 0.0 || config.angle_sigma < 0.0)
      return fail(Errc::kInvalidArgument, "PoseTracker: noise sigmas must be finite and >= 0");
    return BasicPoseTracker(config, clock);
  }

  // ---- hw::PoseTracker -------------------------------------------------------------------------

  std::optional<hw::PoseSample> poll() noexcept {
    const double period = 1.0 / config_.rate_hz;
    const double now = clock_->now();
    if (now < next_slot_) return std::nullopt;
    if (now - next_slot_ > period) {
      const double k = std::floor(now * config_.rate_hz);
      next_slot_ = k * period;  // drop the stale slots
    }
    hw::PoseSample s;
    s.timestamp_s = next_slot_;
    next_slot_ += period;
    s.valid = visible_;
    if (!visible_) return s;
    const Vec3<double> dp(rng_.normal(0.0, config_.position_sigma), rng_.normal(0.0, config_.position_sigma),
                          rng_.normal(0.0, config_.position_sigma));
    const Vec3<double> dw(rng_.normal(0.0, config_.angle_sigma), rng_.normal(0.0, config_.angle_sigma),
                          rng_.normal(0.0, config_.angle_sigma));
    s.T_tracker_marker = truth_;
    s.T_tracker_marker.linear() = so3::exp<double>(dw) * truth_.linear();
    s.T_tracker_marker.translation() = truth_.translation() + dp;
    s.residual_m = std::sqrt(3.0) * config_.position_sigma;
    return s;
  }
  [[nodiscard]] double rate_hz() const noexcept { return config_.rate_hz; }

  // ---- simulation ------------------------------------------------------------------------------

  /// The marker's true pose in the tracker frame (used by the next samples).
  void set_true_pose(const Pose3d& T_tracker_marker) noexcept { truth_ = T_tracker_marker; }
  [[nodiscard]] const Pose3d& true_pose() const noexcept { return truth_; }
  /// Whether the tracker sees the marker.
  void set_visible(bool visible) noexcept { visible_ = visible; }

 private:
  BasicPoseTracker(const PoseTrackerConfig& c, const SimClock& clock) noexcept
      : config_(c),
        clock_(&clock),
        rng_(c.seed),
        next_slot_(std::ceil(clock.now() * c.rate_hz) / c.rate_hz) {}

  PoseTrackerConfig config_;
  const SimClock* clock_;
  Rng rng_;
  double next_slot_;
  Pose3d truth_{Pose3d::Identity()};
  bool visible_{true};
};

/// S is unused: a class template only so that its member functions are compiled where they are
/// called, not in every includer (docs/index.md, "Compile time").
using PoseTracker = BasicPoseTracker<double>;

static_assert(hw::PoseTracker<PoseTracker>);

}  // namespace trocar::sim
