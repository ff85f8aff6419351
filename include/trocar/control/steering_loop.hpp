// The laser steering loop of Tamadazte 2014 §V.A over the hw concepts: a bright-spot centroid in each
// camera, the right target transferred from the left one via LF_R, the law of Tamadazte 2014 eq. (22),
// joint-limit handling, and every mirror command through a CommandGate.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "trocar/control/trifocal_steering.hpp"
#include "trocar/core/command.hpp"
#include "trocar/core/image.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/geometry/fundamental.hpp"
#include "trocar/hw/camera.hpp"
#include "trocar/hw/clock.hpp"
#include "trocar/hw/light.hpp"
#include "trocar/hw/types.hpp"

namespace trocar::control {

/// Settings of the bright-spot detector.
struct SpotDetectorConfig {
  double threshold{128.0};  ///< a spot pixel is >= threshold (grey levels); the brightest must reach it
  int half_window{6};       ///< centroid over the (2 h + 1)^2 window around the brightest pixel, h >= 0
};

/// The laser spot in one image: the centroid of the pixels above the threshold, weighted by their
/// excess over threshold - 1, in the window around the brightest pixel (the first in raster order on
/// ties). O(width height), noexcept, allocation-free. Errors: kEmptyInput, kInvalidArgument, kNotVisible
/// when no pixel reaches the threshold.
template <PixelType Pixel>
[[nodiscard]] Result<Vec2<double>> bright_spot_centroid(const ImageView<Pixel>& image,
                                                        const SpotDetectorConfig& config = {}) noexcept {
  if (image.empty()) return fail(Errc::kEmptyInput, "bright_spot_centroid: empty image");
  if (!std::isfinite(config.threshold) || config.half_window < 0)
    return fail(Errc::kInvalidArgument, "bright_spot_centroid: bad threshold or window");
  double best = -std::numeric_limits<double>::infinity();
  int bx = -1, by = -1;
  for (int y = 0; y < image.height(); ++y) {
    const Pixel* row = image.row(y);
    for (int x = 0; x < image.width(); ++x) {
      const double v = static_cast<double>(row[x]);
      if (v > best) {  // false for NaN pixels
        best = v;
        bx = x;
        by = y;
      }
    }
  }
  if (bx < 0 || !(best >= config.threshold)) return fail(Errc::kNotVisible, "bright_spot_centroid: no spot");
  const int h = config.half_window;
  double sw = 0.0, su = 0.0, sv = 0.0;
  for (int y = std::max(0, by - h); y <= std::min(image.height() - 1, by + h); ++y) {
    const Pixel* row = image.row(y);
    for (int x = std::max(0, bx - h); x <= std::min(image.width() - 1, bx + h); ++x) {
      const double v = static_cast<double>(row[x]);
      if (!(v >= config.threshold)) continue;
      const double w = v - config.threshold + 1.0;
      sw += w;
      su += w * x;
      sv += w * y;
    }
  }
  return Vec2<double>(su / sw, sv / sw);
}

/// Settings of the steering loop.
struct SteeringLoopConfig {
  TrifocalSteeringConfig law{};   ///< gain and degeneracy threshold of eq. (22)
  double period_s{0.04};          ///< control period (the camera frame period), s, > 0
  double max_acceleration{50.0};  ///< joint acceleration limit of the gate, rad/s^2, > 0
  /// An axis within this of its joint limit is not driven further out (rad, >= 0).
  double limit_margin{1e-4};
  double max_frame_age_s{0.1};  ///< frames older than this on the loop's clock stop the mirror, s, > 0
  SpotDetectorConfig spot{};
};

/// The target of one cycle: the desired left spot and, for trajectory tracking, its rate and the
/// right spot's rate (pixels/s, the feed-forward of eq. (21)).
struct SteeringTarget {
  Vec2<double> p_L_star{Vec2<double>::Zero()};
  Vec2<double> pdot_L_star{Vec2<double>::Zero()};
  Vec2<double> pdot_R_star{Vec2<double>::Zero()};
};

/// What one cycle did. The command the mirror received is `qdot_sent` (zero for a stop).
struct SteeringStep {
  bool detected{false};                          ///< both spots found (and fresh, finite)
  StereoSpot<double> spots{};                    ///< measured spots, when detected
  Vec2<double> p_R_star{Vec2<double>::Zero()};   ///< the transferred right target
  Vec2<double> error_L{Vec2<double>::Zero()};    ///< p_L - p_L*, when detected
  Vec2<double> error_R{Vec2<double>::Zero()};    ///< p_R - p_R*, when detected
  Vec2<double> qdot_law{Vec2<double>::Zero()};   ///< the law's joint rates, before limits and gate
  Vec2<double> qdot_sent{Vec2<double>::Zero()};  ///< what the mirror was sent
  StopReason stop{StopReason::kNone};            ///< why the command is a stop (kNone: it moves)
  Errc error{Errc::kInvalidArgument};            ///< the law's or detector's error, when stopped
  bool saturated{false};                         ///< the gate limited the command
  std::uint8_t held_axes{0};                     ///< bit i: axis i held at its joint limit
};

/// The loop of Tamadazte 2014 §V.A: per cycle, detect both spots, transfer the left target to the right
/// image (geometry::transfer_point_anchored with LF_R), evaluate eq. (22), hold any axis at its joint
/// limit that the law drives outwards, and send the result through the loop's CommandGate. A lost
/// or stale spot, NaN, or a degenerate beam sends an explicit stop. noexcept and allocation-free;
/// one loop per mirror, called from the control thread at the camera rate.
class TrifocalSteeringLoop {
 public:
  /// Checked construction: the law's checks, a finite LF_R, positive period, acceleration,
  /// frame age and limits, limit_margin >= 0.
  [[nodiscard]] static Result<TrifocalSteeringLoop> create(const TrifocalCalibration<double>& calib,
                                                           const Mat3<double>& F_LR,
                                                           const hw::MirrorLimits& limits,
                                                           const SteeringLoopConfig& config = {}) noexcept {
    auto law = TrifocalSteeringLaw<double>::create(calib, config.law);
    if (!law) return law.error();
    if (!F_LR.allFinite() || !(F_LR.norm() > 0.0))
      return fail(Errc::kInvalidArgument, "TrifocalSteeringLoop: LF_R must be finite and non-zero");
    if (!std::isfinite(limits.max_angle) || !(limits.max_angle > 0.0) || !std::isfinite(limits.max_rate) ||
        !(limits.max_rate > 0.0))
      return fail(Errc::kInvalidArgument, "TrifocalSteeringLoop: mirror limits must be positive and finite");
    if (!(config.limit_margin >= 0.0) || !(config.limit_margin < limits.max_angle))
      return fail(Errc::kInvalidArgument, "TrifocalSteeringLoop: limit_margin must be in [0, max_angle)");
    if (!std::isfinite(config.max_frame_age_s) || !(config.max_frame_age_s > 0.0))
      return fail(Errc::kInvalidArgument, "TrifocalSteeringLoop: max_frame_age_s must be positive");
    CommandLimits<2> cl;
    cl.max_velocity = Vec2<double>::Constant(limits.max_rate);
    cl.max_acceleration = Vec2<double>::Constant(config.max_acceleration);
    auto gate = CommandGate<2>::create(cl, config.period_s);
    if (!gate) return gate.error();
    return TrifocalSteeringLoop(*law, F_LR, limits, config, *gate);
  }

  /// One cycle from two cameras and a clock: grab both, detect the spots, then step_spots().
  /// A camera error stops the mirror and is returned (kDeviceError); so is a mirror error.
  template <hw::SteeringMirror M, hw::ProgressiveCamera CL, hw::ProgressiveCamera CR, hw::Clock C>
  requires PixelType<typename CL::pixel_type> && PixelType<typename CR::pixel_type>
  [[nodiscard]] Result<SteeringStep> step(M& mirror, CL& left, CR& right, const C& clock,
                                          const SteeringTarget& target) noexcept {
    auto fl = left.grab();
    auto fr = fl ? right.grab() : Result<hw::Frame<typename CR::pixel_type>>(fl.error());
    if (!fl || !fr) {
      SteeringStep s = send_stop(mirror, StopReason::kDeviceFault, Errc::kDeviceError,
                                 "TrifocalSteeringLoop: camera fault");
      (void)s;
      return fail(Errc::kDeviceError, "TrifocalSteeringLoop: a camera failed to grab");
    }
    return detect_and_step(mirror, *fl, *fr, clock.now(), target);
  }

  /// One cycle from a synchronised stereo pair and a clock (hw::StereoCamera): as the two-camera step.
  template <hw::SteeringMirror M, hw::StereoCamera SC, hw::Clock C>
  requires PixelType<typename SC::pixel_type>
  [[nodiscard]] Result<SteeringStep> step(M& mirror, SC& stereo, const C& clock,
                                          const SteeringTarget& target) noexcept {
    auto f = stereo.grab();
    if (!f) {
      (void)send_stop(mirror, StopReason::kDeviceFault, Errc::kDeviceError,
                      "TrifocalSteeringLoop: camera fault");
      return fail(Errc::kDeviceError, "TrifocalSteeringLoop: the stereo camera failed to grab");
    }
    return detect_and_step(mirror, f->left, f->right, clock.now(), target);
  }

  /// One cycle from spots measured elsewhere (a tracker of the user's). NaN spots, a degenerate
  /// beam or a failed transfer send a stop and report why; the mirror's error is returned.
  template <hw::SteeringMirror M>
  [[nodiscard]] Result<SteeringStep> step_spots(M& mirror, const StereoSpot<double>& spots,
                                                const SteeringTarget& target) noexcept {
    SteeringStep s;
    if (!spots.p_L.allFinite() || !spots.p_R.allFinite()) {
      s = send_stop(mirror, StopReason::kNotFinite, Errc::kNotFinite,
                    "TrifocalSteeringLoop: non-finite spot");
      return finish(mirror, s);
    }
    auto pR_star = geometry::transfer_point_anchored<double>(F_LR_, target.p_L_star, spots.p_L, spots.p_R);
    if (!pR_star) {
      s = send_stop(mirror, StopReason::kSafetyCheck, pR_star.error().code, pR_star.error().message);
      return finish(mirror, s);
    }
    auto c =
        law_.compute(spots.p_L, spots.p_R, target.p_L_star, *pR_star, target.pdot_L_star, target.pdot_R_star);
    if (!c) {
      s = send_stop(mirror,
                    c.error().code == Errc::kNotFinite ? StopReason::kNotFinite : StopReason::kSafetyCheck,
                    c.error().code, c.error().message);
      return finish(mirror, s);
    }
    s.detected = true;
    s.spots = spots;
    s.p_R_star = *pR_star;
    s.error_L = spots.p_L - target.p_L_star;
    s.error_R = spots.p_R - *pR_star;
    s.qdot_law = c->qdot;
    // Joint limits: an axis at its limit is not driven further out.
    Vec2<double> qdot = c->qdot;
    const Vec2<double> q = mirror.joint_positions();
    const double edge = limits_.max_angle - config_.limit_margin;
    for (int i = 0; i < 2; ++i) {
      if ((q(i) >= edge && qdot(i) > 0.0) || (q(i) <= -edge && qdot(i) < 0.0)) {
        qdot(i) = 0.0;
        s.held_axes = static_cast<std::uint8_t>(s.held_axes | (1u << i));
      }
    }
    const CheckedCommand<2> cmd = gate_.check(qdot);
    s.qdot_sent = cmd.velocity();
    s.stop = cmd.stop_reason();
    s.saturated = cmd.saturated();
    const Status st = mirror.command_velocity(cmd);
    if (!st) return st.error();
    return s;
  }

  /// Stop the mirror (operator request); resets the gate.
  template <hw::SteeringMirror M>
  Status stop(M& mirror) noexcept {
    return mirror.command_velocity(
        gate_.stop(StopReason::kRequested, "TrifocalSteeringLoop: stop requested"));
  }

  [[nodiscard]] const TrifocalSteeringLaw<double>& law() const noexcept { return law_; }
  [[nodiscard]] const CommandGate<2>& gate() const noexcept { return gate_; }
  [[nodiscard]] const SteeringLoopConfig& config() const noexcept { return config_; }

 private:
  TrifocalSteeringLoop(const TrifocalSteeringLaw<double>& law, const Mat3<double>& F_LR,
                       const hw::MirrorLimits& limits, const SteeringLoopConfig& config,
                       const CommandGate<2>& gate) noexcept
      : law_(law), F_LR_(F_LR), limits_(limits), config_(config), gate_(gate) {}

  template <hw::SteeringMirror M, class PL, class PR>
  Result<SteeringStep> detect_and_step(M& mirror, const hw::Frame<PL>& fl, const hw::Frame<PR>& fr,
                                       double now, const SteeringTarget& target) noexcept {
    if (!(now - fl.timestamp_s <= config_.max_frame_age_s) ||
        !(now - fr.timestamp_s <= config_.max_frame_age_s)) {
      SteeringStep s =
          send_stop(mirror, StopReason::kTimeout, Errc::kOutOfRange, "TrifocalSteeringLoop: stale frame");
      return finish(mirror, s);
    }
    auto pl = bright_spot_centroid(fl.image, config_.spot);
    auto pr = bright_spot_centroid(fr.image, config_.spot);
    if (!pl || !pr) {
      SteeringStep s = send_stop(mirror, StopReason::kFeaturesLost, Errc::kNotVisible,
                                 "TrifocalSteeringLoop: laser spot lost");
      return finish(mirror, s);
    }
    return step_spots(mirror, StereoSpot<double>{*pl, *pr}, target);
  }

  template <hw::SteeringMirror M>
  SteeringStep send_stop(M& mirror, StopReason reason, Errc error, const char* why) noexcept {
    SteeringStep s;
    s.stop = reason;
    s.error = error;
    last_status_ = mirror.command_velocity(gate_.stop(reason, why));
    return s;
  }
  template <hw::SteeringMirror M>
  Result<SteeringStep> finish(M&, const SteeringStep& s) noexcept {
    if (!last_status_) return last_status_.error();
    return s;
  }

  TrifocalSteeringLaw<double> law_;
  Mat3<double> F_LR_;
  hw::MirrorLimits limits_;
  SteeringLoopConfig config_;
  CommandGate<2> gate_;
  Status last_status_{ok()};
};

}  // namespace trocar::control
