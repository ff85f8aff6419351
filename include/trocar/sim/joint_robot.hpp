// Simulated joint-space velocity robot (hw::JointVelocityRobot), e.g. the 3-DoF endoscope holder
// of Agustinos 2014 §II.A (two rotations about the trocar and the insertion): joint rates saturated
// by one common factor, bounded accelerations, joints braked and held inside their range.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "trocar/core/command.hpp"
#include "trocar/core/result.hpp"
#include "trocar/hw/robot.hpp"
#include "trocar/sim/clock.hpp"
#include "trocar/sim/devices.hpp"

namespace trocar::sim {

/// Configuration of a simulated joint robot.
template <int N>
struct JointRobotConfig {
  double period_s{0.02};        ///< control period, s
  hw::JointLimits<N> limits{};  ///< position, rate and acceleration limits per joint
  Eigen::Matrix<double, N, 1> q0{Eigen::Matrix<double, N, 1>::Zero()};  ///< initial joints
  bool advance_on_send{true};      ///< send() advances one period; else call step(dt)
  const SimClock* clock{nullptr};  ///< time base of state().timestamp_s (own time if null)
};

/// An N-joint velocity-controlled robot. A command is saturated by one common factor to
/// max_velocity (direction kept), braked so that each joint can stop inside its range with its
/// acceleration, and followed with each rate's change bounded by max_acceleration * dt; a joint
/// that would leave its range stops on its bound. Every scaling, braking or stop on a bound is
/// reported in state().saturated. A stop command or stop() brakes to rest at once. noexcept and
/// allocation-free.
template <int N>
class JointRobot {
 public:
  static constexpr int kJoints = N;
  using Vector = Eigen::Matrix<double, N, 1>;

  /// Checked construction: positive finite period and limits, min < max, q0 inside the range.
  [[nodiscard]] static Result<JointRobot> create(const JointRobotConfig<N>& config) noexcept {
    const hw::JointLimits<N>& l = config.limits;
    if (!std::isfinite(config.period_s) || !(config.period_s > 0.0))
      return fail(Errc::kInvalidArgument, "JointRobot: the period must be positive and finite");
    if (!positive(l.max_velocity) || !positive(l.max_acceleration))
      return fail(Errc::kInvalidArgument,
                  "JointRobot: rate and acceleration limits must be positive and finite");
    if (!l.min_position.allFinite() || !l.max_position.allFinite() ||
        !(l.min_position.array() < l.max_position.array()).all())
      return fail(Errc::kInvalidArgument, "JointRobot: need min_position < max_position, finite");
    if (!config.q0.allFinite() || (config.q0.array() < l.min_position.array()).any() ||
        (config.q0.array() > l.max_position.array()).any())
      return fail(Errc::kOutOfRange, "JointRobot: q0 is outside the joint range");
    JointRobot r;
    r.config_ = config;
    r.q_ = config.q0;
    return r;
  }

  // ---- hw::JointVelocityRobot ------------------------------------------------------------------

  /// Follow a checked joint-rate command (a stop brakes at once); fails with kDeviceError and
  /// brakes at the acceleration limits while a fault is injected.
  Status send(const CheckedCommand<N>& c) noexcept {
    apply_pending_stop();
    Status status = ok();
    if (c.is_stop()) {
      qdot_.setZero();
      cmd_.setZero();
      ++stop_commands_;
    } else if (fault_.load()) {
      cmd_.setZero();
      status = fail(Errc::kDeviceError, "JointRobot: device fault, braking");
    } else {
      cmd_ = c.velocity();
    }
    ++commands_;
    if (config_.advance_on_send) (void)step(config_.period_s);
    return status;
  }
  /// Brake to rest at once (thread-safe; applied before the next motion).
  void stop() noexcept { stop_pending_.store(true); }
  [[nodiscard]] hw::JointState<N> state() const noexcept {
    hw::JointState<N> s;
    s.timestamp_s = config_.clock != nullptr ? config_.clock->now() : time_;
    s.position = q_;
    s.velocity = stop_pending_.load() ? Vector::Zero() : qdot_;
    s.saturated = saturated_;
    s.fault = fault_.load() ? hw::Fault::kDevice : hw::Fault::kNone;
    return s;
  }
  [[nodiscard]] const hw::JointLimits<N>& joint_limits() const noexcept { return config_.limits; }
  [[nodiscard]] double period_s() const noexcept { return config_.period_s; }

  // ---- simulation ------------------------------------------------------------------------------

  /// Advance by dt seconds (positive, finite) under the held command.
  Status step(double dt) noexcept {
    if (!std::isfinite(dt) || !(dt > 0.0))
      return fail(Errc::kInvalidArgument, "JointRobot::step: dt must be positive");
    apply_pending_stop();
    const hw::JointLimits<N>& l = config_.limits;
    double s = 1.0;
    for (int i = 0; i < N; ++i)
      if (std::abs(cmd_(i)) > l.max_velocity(i)) s = std::min(s, l.max_velocity(i) / std::abs(cmd_(i)));
    saturated_ = s < 1.0;
    Vector target = cmd_ * s;
    for (int i = 0; i < N; ++i) {
      // Brake so that the joint can stop inside its range: |v| <= sqrt(2 a r).
      const double a = l.max_acceleration(i);
      const double up = std::sqrt(2.0 * a * std::max(0.0, l.max_position(i) - q_(i)));
      const double down = -std::sqrt(2.0 * a * std::max(0.0, q_(i) - l.min_position(i)));
      const double t = std::clamp(target(i), down, up);
      if (t != target(i)) saturated_ = true;
      const double v0 = qdot_(i);
      double v1 = v0 + std::clamp(t - v0, -a * dt, a * dt);
      double q = q_(i) + 0.5 * (v0 + v1) * dt;
      if (q > l.max_position(i) || q < l.min_position(i)) {
        q = std::clamp(q, l.min_position(i), l.max_position(i));
        v1 = 0.0;
        saturated_ = true;
      }
      q_(i) = q;
      qdot_(i) = v1;
    }
    time_ += dt;
    return ok();
  }
  /// Inject (true) or clear a device fault.
  void set_fault(bool fault) noexcept { fault_.store(fault); }
  [[nodiscard]] std::uint64_t command_count() const noexcept { return commands_; }
  [[nodiscard]] std::uint64_t stop_commands() const noexcept { return stop_commands_; }
  [[nodiscard]] const Vector& command() const noexcept { return cmd_; }

 private:
  JointRobot() = default;
  static bool positive(const Vector& x) noexcept { return x.allFinite() && (x.array() > 0.0).all(); }
  void apply_pending_stop() noexcept {
    if (stop_pending_.exchange(false)) {
      qdot_.setZero();
      cmd_.setZero();
    }
  }

  JointRobotConfig<N> config_{};
  Vector q_{Vector::Zero()};
  Vector qdot_{Vector::Zero()};
  Vector cmd_{Vector::Zero()};
  bool saturated_{false};
  double time_{0.0};
  std::uint64_t commands_{0};
  std::uint64_t stop_commands_{0};
  detail::CopyableAtomic<bool> stop_pending_{false};
  detail::CopyableAtomic<bool> fault_{false};
};

/// The 3-DoF endoscope holder of Agustinos 2014: joints (pan, tilt, insertion) in (rad, rad, m).
using EndoscopeHolder = JointRobot<3>;

static_assert(hw::JointVelocityRobot<JointRobot<3>>);
static_assert(hw::JointVelocityRobot<JointRobot<6>>);

}  // namespace trocar::sim
