// The one checked command path: every control law's output passes a CommandGate, which turns NaN
// or infinity into an explicit stop and saturates velocity and acceleration per axis, before a
// device sees it (DESIGN.md conventions; no paper equation). Devices accept only CheckedCommand.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string_view>

#include "trocar/core/result.hpp"

namespace trocar {

/// Why a command is a stop. kNone on a command that moves.
enum class StopReason : std::uint8_t {
  kNone,          ///< not a stop
  kNotFinite,     ///< NaN or infinity in the raw command
  kSafetyCheck,   ///< a safety check of the caller failed (depth, force, workspace, S/N, ...)
  kFeaturesLost,  ///< the visual features the law needs are not visible
  kTimeout,       ///< a measurement or the operator came too late
  kDeviceFault,   ///< a device reported a fault
  kRequested,     ///< the operator or the program asked for a stop
};

/// Short name of a stop reason, for logs.
constexpr std::string_view to_string(StopReason r) noexcept {
  switch (r) {
    case StopReason::kNone:
      return "none";
    case StopReason::kNotFinite:
      return "not finite";
    case StopReason::kSafetyCheck:
      return "safety check";
    case StopReason::kFeaturesLost:
      return "features lost";
    case StopReason::kTimeout:
      return "timeout";
    case StopReason::kDeviceFault:
      return "device fault";
    case StopReason::kRequested:
      return "requested";
  }
  return "unknown";
}

/// Symmetric per-axis limits of an N-axis velocity command: |v_i| <= max_velocity(i) and
/// |v_i(k) - v_i(k-1)| <= max_acceleration(i) * period. Units are the axis' own (rad/s or m/s, and
/// per second for the acceleration). Every entry must be positive and finite.
template <int N>
struct CommandLimits {
  Eigen::Matrix<double, N, 1> max_velocity{Eigen::Matrix<double, N, 1>::Ones()};
  Eigen::Matrix<double, N, 1> max_acceleration{Eigen::Matrix<double, N, 1>::Ones()};
};

template <int N>
class CommandGate;

/// A velocity command that passed a CommandGate: finite, within the velocity limits and within
/// the acceleration limits of the previous output, or an explicit stop (zero velocity) with a
/// reason. Only CommandGate can make one, so a value that failed the check cannot reach a device.
template <int N>
class CheckedCommand {
  static_assert(N >= 1 && N <= 32, "CheckedCommand: 1 to 32 axes (saturated_axes() is a 32-bit mask)");

 public:
  using Vector = Eigen::Matrix<double, N, 1>;
  static constexpr int kAxes = N;

  /// The velocity to apply, per axis; zero for a stop.
  [[nodiscard]] const Vector& velocity() const noexcept { return velocity_; }
  [[nodiscard]] bool is_stop() const noexcept { return stop_ != StopReason::kNone; }
  [[nodiscard]] StopReason stop_reason() const noexcept { return stop_; }
  /// Why the command is a stop or was changed; "" when it passed unchanged. A static string.
  [[nodiscard]] const char* reason() const noexcept { return reason_; }
  /// True when the velocity or the acceleration limit changed the raw command.
  [[nodiscard]] bool saturated() const noexcept { return axes_ != 0u; }
  /// Bit i set when axis i exceeded its velocity or its acceleration limit.
  [[nodiscard]] std::uint32_t saturated_axes() const noexcept { return axes_; }
  /// The common factor in (0, 1] by which the raw velocity was scaled to its limits (1 when none;
  /// 0 for a stop).
  [[nodiscard]] double velocity_scale() const noexcept { return velocity_scale_; }
  /// The common factor in [0, 1] by which the change from the previous output was scaled to the
  /// acceleration limits (1 when none; 0 for a stop).
  [[nodiscard]] double acceleration_scale() const noexcept { return acceleration_scale_; }

 private:
  friend class CommandGate<N>;
  CheckedCommand() noexcept = default;

  Vector velocity_{Vector::Zero()};
  StopReason stop_{StopReason::kNone};
  const char* reason_{""};
  std::uint32_t axes_{0u};
  double velocity_scale_{1.0};
  double acceleration_scale_{1.0};
};

/// The gate between a control law and a device, one per device and control loop, called from the
/// control thread once per period. check() is noexcept, allocation-free and runs in O(N).
///
/// check(raw): NaN or infinity anywhere gives a stop (StopReason::kNotFinite). Otherwise the raw
/// velocity is scaled by one common factor s = min_i(max_velocity_i / |raw_i|, 1), which keeps its
/// direction, then the change d = v - last() is scaled by one common factor
/// a = min_i(max_acceleration_i * period / |d_i|, 1), which keeps the direction of the change; the
/// output is last() + a d. A stop resets the gate's memory to rest, so the next output ramps up
/// from zero. The device behind the gate brakes on a stop with its own means.
template <int N>
class CommandGate {
 public:
  using Vector = Eigen::Matrix<double, N, 1>;
  using Command = CheckedCommand<N>;

  /// Checked construction: every limit and the period positive and finite.
  [[nodiscard]] static Result<CommandGate> create(const CommandLimits<N>& limits, double period_s) noexcept {
    if (!std::isfinite(period_s) || !(period_s > 0.0))
      return fail(Errc::kInvalidArgument, "CommandGate: the period must be positive and finite");
    if (!positive_finite(limits.max_velocity))
      return fail(Errc::kInvalidArgument, "CommandGate: every max_velocity must be positive and finite");
    if (!positive_finite(limits.max_acceleration))
      return fail(Errc::kInvalidArgument, "CommandGate: every max_acceleration must be positive and finite");
    const Vector step = limits.max_acceleration * period_s;
    if (!positive_finite(step))
      return fail(Errc::kOutOfRange, "CommandGate: max_acceleration * period is zero or not finite");
    CommandGate g;
    g.limits_ = limits;
    g.period_s_ = period_s;
    g.max_step_ = step;
    return g;
  }

  /// The raw output of a control law, made safe (see the class comment).
  [[nodiscard]] Command check(const Vector& raw) noexcept {
    if (!raw.allFinite())
      return stop(StopReason::kNotFinite, "CommandGate: NaN or infinity in the raw command");
    Command c;
    std::uint32_t velocity_axes = 0u, accel_axes = 0u;
    // 1. Velocity: one common factor (the smallest per-axis ratio).
    double s = 1.0;
    for (int i = 0; i < N; ++i) {
      const double a = std::abs(raw(i));
      if (a > limits_.max_velocity(i)) {
        velocity_axes |= 1u << i;
        s = std::min(s, limits_.max_velocity(i) / a);
      }
    }
    Vector v = s < 1.0 ? Vector(raw * s) : raw;
    // Rounding of raw * s may leave a component a few ulps outside: clamp (changes nothing else).
    v = v.cwiseMax(-limits_.max_velocity).cwiseMin(limits_.max_velocity);
    // 2. Acceleration: the change from the last output, by one common factor.
    const Vector d = v - last_;
    double k = 1.0;
    for (int i = 0; i < N; ++i) {
      const double a = std::abs(d(i));
      if (a > max_step_(i)) {
        accel_axes |= 1u << i;
        k = std::min(k, max_step_(i) / a);
      }
    }
    if (k < 1.0) {
      v = last_ + k * d;
      v = v.cwiseMax(last_ - max_step_).cwiseMin(last_ + max_step_);
      v = v.cwiseMax(-limits_.max_velocity).cwiseMin(limits_.max_velocity);
    }
    c.velocity_ = v;
    c.axes_ = velocity_axes | accel_axes;
    c.velocity_scale_ = s;
    c.acceleration_scale_ = k;
    if (velocity_axes != 0u && accel_axes != 0u)
      c.reason_ = "CommandGate: velocity and acceleration limits applied";
    else if (velocity_axes != 0u)
      c.reason_ = "CommandGate: velocity limit applied";
    else if (accel_axes != 0u)
      c.reason_ = "CommandGate: acceleration limit applied";
    last_ = v;
    return c;
  }

  /// An explicit stop for a failed safety check (or any other reason; kNone counts as kRequested).
  /// `why` must be a static string; nullptr gives the reason's name. Resets the memory to rest.
  [[nodiscard]] Command stop(StopReason reason, const char* why) noexcept {
    Command c;
    c.stop_ = reason == StopReason::kNone ? StopReason::kRequested : reason;
    c.reason_ = why != nullptr ? why : default_reason(c.stop_);
    c.velocity_scale_ = 0.0;
    c.acceleration_scale_ = 0.0;
    last_.setZero();
    return c;
  }

  /// Forget the last output: the next one ramps up from rest.
  void reset() noexcept { last_.setZero(); }
  /// The last output (zero after a stop or reset()).
  [[nodiscard]] const Vector& last() const noexcept { return last_; }
  [[nodiscard]] const CommandLimits<N>& limits() const noexcept { return limits_; }
  [[nodiscard]] double period_s() const noexcept { return period_s_; }

 private:
  CommandGate() noexcept = default;

  static bool positive_finite(const Vector& x) noexcept { return x.allFinite() && (x.array() > 0.0).all(); }
  static const char* default_reason(StopReason r) noexcept {
    switch (r) {
      case StopReason::kNotFinite:
        return "CommandGate: stop, not finite";
      case StopReason::kSafetyCheck:
        return "CommandGate: stop, safety check failed";
      case StopReason::kFeaturesLost:
        return "CommandGate: stop, features lost";
      case StopReason::kTimeout:
        return "CommandGate: stop, timeout";
      case StopReason::kDeviceFault:
        return "CommandGate: stop, device fault";
      default:
        return "CommandGate: stop requested";
    }
  }

  CommandLimits<N> limits_{};
  double period_s_{0.0};
  Vector max_step_{Vector::Zero()};
  Vector last_{Vector::Zero()};
};

}  // namespace trocar
