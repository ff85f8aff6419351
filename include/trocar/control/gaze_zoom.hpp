// Gaze zoom: the proportional controller of Gras 2016 §II.C that translates the camera along its
// optical axis to keep the fixated tissue at 60 mm, from the 3-D point reconstructed at the gaze
// (a slow depth source, about 2 Hz in the paper), dead-reckoned between measurements.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>

#include "trocar/core/result.hpp"
#include "trocar/core/ring_buffer.hpp"
#include "trocar/core/types.hpp"

namespace trocar::control {

/// Settings of the zoom controller (SI units).
template <Scalar S>
struct GazeZoomConfig {
  S target_distance{S(0.060)};  ///< tissue-to-camera distance to hold, m (> 0; 60 mm in the paper)
  S gain{S(1.0)};               ///< proportional gain, 1/s (> 0)
  S max_speed{S(0.01)};         ///< bound on the optical-axis speed, m/s (> 0)
  S dead_band{S(0.0005)};       ///< no motion while |error| <= dead_band, m (>= 0)
  S max_age_s{S(1.5)};          ///< a depth older than this stops the zoom, s (> 0)
  S min_distance{S(0.005)};     ///< depths outside [min, max] are refused, m
  S max_distance{S(0.5)};
};

/// Why the zoom commands zero.
enum class ZoomHold : unsigned char {
  kNone,     ///< zooming (or inside the dead band)
  kNoDepth,  ///< no depth measured yet
  kStale,    ///< the last depth is older than max_age_s
};

/// The zoom rate and what it was computed from.
template <Scalar S>
struct ZoomOutput {
  S speed{S(0)};               ///< along the optical axis, m/s, positive forwards (towards the tissue)
  S predicted_distance{S(0)};  ///< depth of the fixated point now, dead-reckoned, m
  S error{S(0)};               ///< predicted_distance - target_distance, m
  ZoomHold hold{ZoomHold::kNoDepth};
};

/// v = clip(gain (d - d*), max_speed), positive forwards, where d is the depth of the fixated
/// point along the optical axis. A measurement (the z of the gaze's 3-D point in the camera frame,
/// from images taken at t_s) sets d less the camera's forward travel since t_s; between
/// measurements d is reduced by that travel, which the caller reports with advance(), so a slow,
/// late depth (2 Hz, 500 ms old in the paper) does not make the proportional loop overshoot. The
/// travel is remembered for the last kHistory advances. noexcept and allocation-free.
template <Scalar S>
class GazeZoom {
 public:
  [[nodiscard]] static Result<GazeZoom> create(const GazeZoomConfig<S>& c = {}) noexcept {
    using std::isfinite;
    const auto pos = [](S x) { return isfinite(x) && x > S(0); };
    if (!pos(c.target_distance) || !pos(c.gain) || !pos(c.max_speed) || !pos(c.max_age_s))
      return fail(Errc::kInvalidArgument,
                  "GazeZoom: target_distance, gain, max_speed and max_age_s must be positive and finite");
    if (!isfinite(c.dead_band) || !(c.dead_band >= S(0)))
      return fail(Errc::kInvalidArgument, "GazeZoom: dead_band must be finite and >= 0");
    if (!pos(c.min_distance) || !isfinite(c.max_distance) || !(c.max_distance > c.min_distance) ||
        !(c.target_distance >= c.min_distance && c.target_distance <= c.max_distance))
      return fail(Errc::kInvalidArgument,
                  "GazeZoom: need 0 < min_distance < max_distance with the target between them");
    GazeZoom z;
    z.c_ = c;
    return z;
  }

  /// A new depth of the fixated point (camera frame, m) taken at time t_s. kNotFinite or
  /// kOutOfRange (nothing changes) for a depth that is not finite or outside [min, max].
  Status measure(S depth, S t_s) noexcept {
    using std::isfinite;
    if (!isfinite(depth) || !isfinite(t_s))
      return fail(Errc::kNotFinite, "GazeZoom: non-finite depth or time");
    if (depth < c_.min_distance || depth > c_.max_distance)
      return fail(Errc::kOutOfRange, "GazeZoom: depth outside [min_distance, max_distance]");
    d_ = std::max(c_.min_distance, depth - (travel_ - travel_at(t_s)));
    t_meas_ = t_s;
    has_ = true;
    return ok();
  }

  /// The zoom speed at time now_s (no state change).
  [[nodiscard]] ZoomOutput<S> rate(S now_s) const noexcept {
    using std::abs;
    ZoomOutput<S> o;
    if (!has_) return o;
    o.predicted_distance = d_;
    o.error = d_ - c_.target_distance;
    if (!(now_s - t_meas_ <= c_.max_age_s)) {  // also catches a non-finite now_s
      o.hold = ZoomHold::kStale;
      return o;
    }
    o.hold = ZoomHold::kNone;
    if (abs(o.error) <= c_.dead_band) return o;
    o.speed = std::clamp<S>(c_.gain * o.error, -c_.max_speed, c_.max_speed);
    return o;
  }

  /// The camera moved forwards at `speed` (m/s) for the dt seconds ending at now_s: the fixated
  /// point is that much nearer. Ignored unless all are finite and dt > 0.
  void advance(S speed, S dt, S now_s) noexcept {
    using std::isfinite;
    if (!isfinite(speed) || !isfinite(dt) || !isfinite(now_s) || !(dt > S(0))) return;
    // The start of this motion, unless the previous advance ended there.
    if (history_.empty() || history_.back().t < now_s - dt - S(1e-9))
      history_.push(Travel{now_s - dt, travel_});
    travel_ += speed * dt;
    history_.push(Travel{now_s, travel_});
    if (has_) d_ = std::max(c_.min_distance, d_ - speed * dt);
  }

  static constexpr std::size_t kHistory = 512;

  /// Forget the depth (after the fixation moved far, for instance).
  void reset() noexcept { has_ = false; }
  [[nodiscard]] bool has_depth() const noexcept { return has_; }
  [[nodiscard]] const GazeZoomConfig<S>& config() const noexcept { return c_; }

 private:
  struct Travel {
    S t{S(0)};
    S travel{S(0)};
  };

  GazeZoom() noexcept = default;

  /// Forward travel accumulated up to time t (linear between advances; the oldest known value
  /// before the history, the current one after it).
  S travel_at(S t) const noexcept {
    if (history_.empty() || !(t < history_.back().t)) return travel_;
    if (!(t > history_.front().t)) return history_.front().travel;
    std::size_t k = history_.size() - 1;
    while (k > 0 && history_[k - 1].t >= t) --k;
    const Travel& a = history_[k - 1];
    const Travel& b = history_[k];
    const S span = b.t - a.t;
    return span > S(0) ? a.travel + (b.travel - a.travel) * (t - a.t) / span : b.travel;
  }

  GazeZoomConfig<S> c_{};
  RingBuffer<Travel, kHistory> history_{};
  S travel_{S(0)};
  S d_{S(0)};
  S t_meas_{S(0)};
  bool has_{false};
};

}  // namespace trocar::control
