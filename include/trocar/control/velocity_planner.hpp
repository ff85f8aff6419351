// A 3-DoF velocity planner with velocity and acceleration limits (Gras 2016 §II.B): it follows a
// desired velocity with bounded acceleration, brakes faster on OFF and holds its velocity while
// PAUSED, without a full stop (Gras 2016 §II.A).
#pragma once

#include <cmath>
#include <cstdint>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::control {

/// What the planner does this cycle.
enum class PlannerMode : std::uint8_t {
  kTrack,  ///< follow the desired velocity (intention ON)
  kHold,   ///< keep the current velocity, ignore the desired one (intention PAUSED)
  kBrake,  ///< decelerate to rest with the braking limit (intention OFF)
};

/// Limits of the planner, on the Euclidean norm of the 3-vector (rad/s and rad/s^2 for the
/// rotation vector of the camera; any unit works).
template <Scalar S>
struct VelocityPlannerConfig {
  S max_velocity{S(0.25)};       ///< bound on |v|, > 0
  S max_acceleration{S(0.6)};    ///< bound on |dv/dt| while tracking, > 0
  S brake_acceleration{S(1.5)};  ///< bound on |dv/dt| while braking, >= max_acceleration
};

/// The planner's state after a step.
template <Scalar S>
struct PlannerOutput {
  Vec3<S> velocity{Vec3<S>::Zero()};  ///< the velocity to command
  bool velocity_limited{false};       ///< the desired velocity was scaled to max_velocity
  bool acceleration_limited{false};   ///< the change was scaled to the acceleration bound
  bool at_rest{true};                 ///< velocity is exactly zero
};

/// v_{k+1} = v_k + clip(v_d - v_k, a dt) with v_d = clip(desired, v_max), where clip scales a
/// vector to a norm bound (keeping its direction): one direction of change, so the velocity moves
/// on a straight line towards its target and its transitions are continuous. a is
/// max_acceleration in kTrack and brake_acceleration in kBrake (v_d = 0); kHold keeps v_k.
/// step() is noexcept and allocation-free; a non-finite desired velocity or period is refused
/// and the planner brakes instead, so its output is always finite and within the limits.
template <Scalar S>
class VelocityPlanner {
 public:
  [[nodiscard]] static Result<VelocityPlanner> create(const VelocityPlannerConfig<S>& c = {}) noexcept {
    using std::isfinite;
    if (!isfinite(c.max_velocity) || !(c.max_velocity > S(0)))
      return fail(Errc::kInvalidArgument, "VelocityPlanner: max_velocity must be positive and finite");
    if (!isfinite(c.max_acceleration) || !(c.max_acceleration > S(0)))
      return fail(Errc::kInvalidArgument, "VelocityPlanner: max_acceleration must be positive and finite");
    if (!isfinite(c.brake_acceleration) || !(c.brake_acceleration >= c.max_acceleration))
      return fail(Errc::kInvalidArgument,
                  "VelocityPlanner: brake_acceleration must be finite and >= max_acceleration");
    VelocityPlanner p;
    p.c_ = c;
    return p;
  }

  /// One planning cycle of dt seconds. kNotFinite for a non-finite desired velocity (the planner
  /// then brakes this cycle), kInvalidArgument for dt not positive and finite (nothing changes).
  /// The returned output is the state after the step in both error cases too (see output()).
  Result<PlannerOutput<S>> step(const Vec3<S>& desired, PlannerMode mode, S dt) noexcept {
    using std::isfinite;
    if (!isfinite(dt) || !(dt > S(0))) return fail(Errc::kInvalidArgument, "VelocityPlanner: dt must be > 0");
    const bool bad = !desired.allFinite();
    if (bad) mode = PlannerMode::kBrake;
    PlannerOutput<S> out;
    if (mode == PlannerMode::kHold) {
      out.velocity = v_;
    } else {
      Vec3<S> target = Vec3<S>::Zero();
      S a = c_.brake_acceleration;
      if (mode == PlannerMode::kTrack) {
        target = desired;
        a = c_.max_acceleration;
        out.velocity_limited = clip(target, c_.max_velocity);
      }
      Vec3<S> d = target - v_;
      out.acceleration_limited = clip(d, a * dt);
      v_ = out.acceleration_limited ? Vec3<S>(v_ + d) : target;
      // Rounding of the two clips may leave |v| a few ulps above the bound.
      clip(v_, c_.max_velocity);
      out.velocity = v_;
    }
    out.at_rest = (out.velocity.array() == S(0)).all();
    last_ = out;
    if (bad) return fail(Errc::kNotFinite, "VelocityPlanner: non-finite desired velocity, braking");
    return out;
  }

  /// Rest at once (after a device stop, for example).
  void reset() noexcept {
    v_.setZero();
    last_ = PlannerOutput<S>{};
  }
  /// Start from a measured velocity (clipped to max_velocity; ignored unless finite).
  void set_velocity(const Vec3<S>& v) noexcept {
    if (!v.allFinite()) return;
    v_ = v;
    clip(v_, c_.max_velocity);
  }
  [[nodiscard]] const Vec3<S>& velocity() const noexcept { return v_; }
  [[nodiscard]] const PlannerOutput<S>& output() const noexcept { return last_; }
  [[nodiscard]] const VelocityPlannerConfig<S>& config() const noexcept { return c_; }

 private:
  VelocityPlanner() noexcept = default;

  /// Scale x down to |x| <= bound; true when it was scaled.
  static bool clip(Vec3<S>& x, S bound) noexcept {
    using std::sqrt;
    const S n = sqrt(x.squaredNorm());
    if (!(n > bound)) return false;
    x *= bound / n;
    return true;
  }

  VelocityPlannerConfig<S> c_{};
  Vec3<S> v_{Vec3<S>::Zero()};
  PlannerOutput<S> last_{};
};

}  // namespace trocar::control
