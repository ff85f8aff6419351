// Laser targeting from the gaze (Gras 2016 §III): the 3-D point at the gaze carried through the
// calibration chain into the laser robot's base (hand-eye, base-to-base of Gras 2016 eq. (3), then
// T_error of the grid compensation), and a pointing law that turns the calibrated beam onto it.
#pragma once

#include <cmath>

#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/geometry/lines3d.hpp"

namespace trocar::control {

/// The chain from the stereoscope's camera to the laser robot's base: the camera in robot 1's
/// flange (hand-eye), robot 1's base in robot 2's base (the inverse of calib's T_base1_base2), and
/// the residual correction T_error of calib::compensate_laser_targeting (identity without one).
template <Scalar S>
struct LaserChain {
  Pose3<S> T_flange1_camera{Pose3<S>::Identity()};
  Pose3<S> T_base2_base1{Pose3<S>::Identity()};
  Pose3<S> T_error{Pose3<S>::Identity()};
};

/// The laser target in robot 2's base: T_error T_base2_base1 T_base1_flange1 T_flange1_camera
/// p_camera, with T_base1_flange1 robot 1's pose when the stereo images were taken.
/// kNotFinite for non-finite input.
template <Scalar S>
[[nodiscard]] Result<Vec3<S>> laser_target(const LaserChain<S>& chain, const Pose3<S>& T_base1_flange1,
                                           const Vec3<S>& p_camera) noexcept {
  if (!p_camera.allFinite() || !T_base1_flange1.matrix().allFinite())
    return fail(Errc::kNotFinite, "laser_target: non-finite point or pose");
  const Vec3<S> p =
      chain.T_error * (chain.T_base2_base1 * (T_base1_flange1 * (chain.T_flange1_camera * p_camera)));
  if (!p.allFinite()) return fail(Errc::kNotFinite, "laser_target: non-finite chain");
  return p;
}

/// Settings of the pointing law.
template <Scalar S>
struct LaserPointingConfig {
  S gain{S(4)};            ///< rate per radian of pointing error, 1/s (> 0)
  S max_rate{S(0.5)};      ///< bound on |w|, rad/s (> 0)
  S tolerance{S(0.0005)};  ///< on target when the beam passes this close, m (> 0)
  S min_range{S(0.005)};   ///< targets nearer the laser tip than this are refused, m (> 0)
};

/// One step of the pointing law and where the beam is.
template <Scalar S>
struct LaserPointing {
  Vec6<S> twist{Vec6<S>::Zero()};  ///< (v, w) of the flange origin in the base frame: rotation about the tip
  S angle{S(0)};                   ///< between the beam and the tip-to-target direction, rad
  S miss{S(0)};                    ///< distance of the target from the beam, m
  S range{S(0)};                   ///< tip to target, m
  bool on_target{false};           ///< miss <= tolerance
};

/// Turns the beam (a Line3 in the flange frame: calib::laser_axis, or the tip and eq. (4)'s
/// direction) onto a target about the laser tip, so the tip stays put: with o and d the tip and
/// direction in the base frame and e the unit vector from o to the target, w = clip(gain angle
/// (d x e) / |d x e|, max_rate) and v = w x (p_flange - o). The twist is a raw command: send it
/// through the laser robot's CommandGate. noexcept, allocation-free.
template <Scalar S>
class LaserPointer {
 public:
  [[nodiscard]] static Result<LaserPointer> create(const LaserPointingConfig<S>& c = {}) noexcept {
    using std::isfinite;
    const auto pos = [](S x) { return isfinite(x) && x > S(0); };
    if (!pos(c.gain) || !pos(c.max_rate) || !pos(c.tolerance) || !pos(c.min_range))
      return fail(Errc::kInvalidArgument,
                  "LaserPointer: gain, max_rate, tolerance and min_range must be > 0");
    LaserPointer p;
    p.c_ = c;
    return p;
  }

  [[nodiscard]] Result<LaserPointing<S>> step(const Pose3<S>& T_base_flange,
                                              const geometry::Line3<S>& beam_flange,
                                              const Vec3<S>& p_base_target) const noexcept {
    using std::atan2;
    using std::sqrt;
    if (!T_base_flange.matrix().allFinite() || !beam_flange.origin.allFinite() ||
        !beam_flange.direction.allFinite() || !p_base_target.allFinite())
      return fail(Errc::kNotFinite, "LaserPointer: non-finite pose, beam or target");
    const S dn = sqrt(beam_flange.direction.squaredNorm());
    if (!(dn > S(0))) return fail(Errc::kInvalidArgument, "LaserPointer: zero beam direction");
    const Vec3<S> o = T_base_flange * beam_flange.origin;
    const Vec3<S> d = T_base_flange.linear() * (beam_flange.direction / dn);
    const Vec3<S> to = p_base_target - o;
    LaserPointing<S> r;
    r.range = sqrt(to.squaredNorm());
    if (!(r.range >= c_.min_range))
      return fail(Errc::kDegenerate, "LaserPointer: the target is at the laser tip");
    const Vec3<S> e = to / r.range;
    const Vec3<S> axis = d.cross(e);
    const S s = sqrt(axis.squaredNorm());
    r.angle = atan2(s, d.dot(e));
    r.miss = r.range * (d.dot(e) >= S(0) ? s : S(1));  // behind the tip: the whole range
    r.on_target = d.dot(e) > S(0) && r.miss <= c_.tolerance;
    Vec3<S> w = Vec3<S>::Zero();
    if (s > S(0)) {
      w = (c_.gain * r.angle / s) * axis;
    } else if (d.dot(e) < S(0)) {  // exactly backwards: turn about any axis normal to d
      const Vec3<S> any = std::abs(d.x()) < S(0.9) ? Vec3<S>::UnitX() : Vec3<S>::UnitY();
      w = c_.gain * r.angle * d.cross(any).normalized();
    }
    const S wn = sqrt(w.squaredNorm());
    if (wn > c_.max_rate) w *= c_.max_rate / wn;
    r.twist.template head<3>() = w.cross(Vec3<S>(T_base_flange.translation() - o));
    r.twist.template tail<3>() = w;
    return r;
  }

  [[nodiscard]] const LaserPointingConfig<S>& config() const noexcept { return c_; }

 private:
  LaserPointer() noexcept = default;
  LaserPointingConfig<S> c_{};
};

}  // namespace trocar::control
