// Gaze panning velocity: Gras 2016 eq. (1), the 2-D vector from the centred gaze point outside a
// zero-velocity zone (Gras 2016 Fig. 3), scaled to the maximum angular rate and turned into pitch
// and yaw rates of the camera (Gras 2016 §II.B).
#pragma once

#include <cmath>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::control {

/// Settings of the panning law. The paper gives neither R nor Va_max: the defaults are this
/// library's (a zone of a tenth of the screen around the centre, 0.25 rad/s).
template <Scalar S>
struct GazePanningConfig {
  S zero_zone_radius{S(0.1)};   ///< R: radius of the zero-velocity zone, centred normalised units, [0, 0.5)
  S max_angular_rate{S(0.25)};  ///< Va_max, rad/s (> 0), reached at the middle of a screen edge
  /// A gaze farther than this outside the screen (centred |x| or |y| > 0.5 + off_screen_margin)
  /// is not steering the camera: the law returns zero there (the user looks elsewhere).
  S off_screen_margin{S(0.05)};
};

/// Gras 2016 eq. (1) and its camera rates. V_t is the gaze in centred normalised screen
/// coordinates (gaze - 0.5, each in [-0.5, 0.5] on screen, x right, y down):
///   V_2D = Va_max / (0.5 - R) * (V_t - R V_t / |V_t|)   for |V_t| > R, and 0 inside the zone.
/// |V_2D| grows linearly from 0 at the zone's edge to Va_max at |V_t| = 0.5 and is capped at
/// Va_max beyond (towards the corners). The camera rates (optical frame: x right, y down, z along
/// the view) are pitch w_x = -V_2D,y and yaw w_y = V_2D,x, which turn the optical axis towards the
/// fixated point; w_z = 0.
template <Scalar S>
class GazePanning {
 public:
  [[nodiscard]] static Result<GazePanning> create(const GazePanningConfig<S>& c = {}) noexcept {
    using std::isfinite;
    if (!isfinite(c.zero_zone_radius) || !(c.zero_zone_radius >= S(0)) || !(c.zero_zone_radius < S(0.5)))
      return fail(Errc::kInvalidArgument, "GazePanning: zero_zone_radius must be in [0, 0.5)");
    if (!isfinite(c.max_angular_rate) || !(c.max_angular_rate > S(0)))
      return fail(Errc::kInvalidArgument, "GazePanning: max_angular_rate must be positive and finite");
    if (!isfinite(c.off_screen_margin) || !(c.off_screen_margin >= S(0)))
      return fail(Errc::kInvalidArgument, "GazePanning: off_screen_margin must be finite and >= 0");
    GazePanning p;
    p.c_ = c;
    return p;
  }

  /// Gras 2016 eq. (1): V_2D from the centred gaze V_t (normalised units in, rad/s out).
  [[nodiscard]] Result<Vec2<S>> screen_velocity(const Vec2<S>& V_t) const noexcept {
    using std::abs;
    using std::sqrt;
    if (!V_t.allFinite()) return fail(Errc::kNotFinite, "GazePanning: non-finite gaze");
    const S lim = S(0.5) + c_.off_screen_margin;
    if (abs(V_t.x()) > lim || abs(V_t.y()) > lim) return Vec2<S>(Vec2<S>::Zero());
    const S n = sqrt(V_t.squaredNorm());
    const S R = c_.zero_zone_radius;
    if (!(n > R)) return Vec2<S>(Vec2<S>::Zero());
    const S scale = c_.max_angular_rate / (S(0.5) - R);
    Vec2<S> v = scale * (V_t - R * V_t / n);
    const S vn = scale * (n - R);  // |v|
    if (vn > c_.max_angular_rate) v *= c_.max_angular_rate / vn;
    return v;
  }

  /// The camera's angular velocity (w_x pitch, w_y yaw, 0) in its optical frame, rad/s, for a
  /// gaze in normalised screen coordinates ((0, 0) top-left, (1, 1) bottom-right).
  [[nodiscard]] Result<Vec3<S>> camera_rate(const Vec2<S>& gaze) const noexcept {
    auto v = screen_velocity(Vec2<S>(gaze - Vec2<S>::Constant(S(0.5))));
    if (!v) return v.error();
    return Vec3<S>(-v->y(), v->x(), S(0));
  }

  [[nodiscard]] const GazePanningConfig<S>& config() const noexcept { return c_; }

 private:
  GazePanning() noexcept = default;
  GazePanningConfig<S> c_{};
};

}  // namespace trocar::control
