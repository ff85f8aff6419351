// Simulated Cartesian arm driven by tool twists (hw::CartesianArm), standing for the robots that
// carry the stereoscope and the laser in Gras 2016 §III: twist saturated by one common factor,
// bounded accelerations, pose integrated on SE(3) and read back.
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "trocar/core/command.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/hw/robot.hpp"
#include "trocar/sim/clock.hpp"
#include "trocar/sim/devices.hpp"

namespace trocar::sim {

/// Configuration of a simulated Cartesian arm.
struct CartesianArmConfig {
  double period_s{0.01};  ///< control period, s
  /// Per-component limits of the twist (v in m/s, w in rad/s) and of its rate of change.
  CommandLimits<6> limits{(Vec6<double>() << 0.1, 0.1, 0.1, 0.5, 0.5, 0.5).finished(),
                          (Vec6<double>() << 1.0, 1.0, 1.0, 5.0, 5.0, 5.0).finished()};
  Pose3d T_base_tool{Pose3d::Identity()};  ///< initial tool pose (a rotation and a translation)
  bool advance_on_send{true};              ///< send() advances one period; else call step(dt)
  const SimClock* clock{nullptr};          ///< time base of state().timestamp_s (own time if null)
};

/// A twist-controlled arm. The command (v, w) in the base frame is saturated by one common
/// factor to the velocity limits (direction kept) and followed with each component's change
/// bounded by its acceleration limit; the tool origin moves by the mean v over the step and the
/// orientation by exp(mean w dt) applied on the left (base frame). A stop command or stop()
/// brakes to rest at once. noexcept and allocation-free.
template <typename S = double>
class BasicCartesianArm {
 public:
  [[nodiscard]] static Result<BasicCartesianArm> create(const CartesianArmConfig& config) noexcept {
    if (!std::isfinite(config.period_s) || !(config.period_s > 0.0))
      return fail(Errc::kInvalidArgument, "CartesianArm: the period must be positive and finite");
    if (!positive(config.limits.max_velocity) || !positive(config.limits.max_acceleration))
      return fail(Errc::kInvalidArgument, "CartesianArm: limits must be positive and finite");
    if (!config.T_base_tool.matrix().allFinite())
      return fail(Errc::kNotFinite, "CartesianArm: non-finite initial pose");
    const Mat3<double> R = config.T_base_tool.linear();
    if ((R.transpose() * R - Mat3<double>::Identity()).cwiseAbs().maxCoeff() > 1e-6 || R.determinant() < 0.0)
      return fail(Errc::kInvalidArgument, "CartesianArm: T_base_tool must hold a rotation");
    BasicCartesianArm a;
    a.config_ = config;
    a.p_ = config.T_base_tool.translation();
    a.q_ = Eigen::Quaterniond(R).normalized();
    return a;
  }

  // ---- hw::CartesianArm ------------------------------------------------------------------------

  /// Follow a checked twist (a stop brakes at once); fails with kDeviceError and brakes at the
  /// acceleration limits while a fault is injected.
  Status send(const hw::TwistCommand& c) noexcept {
    apply_pending_stop();
    Status status = ok();
    if (c.is_stop()) {
      twist_.setZero();
      cmd_.setZero();
      ++stop_commands_;
    } else if (fault_.load()) {
      cmd_.setZero();
      status = fail(Errc::kDeviceError, "CartesianArm: device fault, braking");
    } else {
      cmd_ = c.velocity();
    }
    ++commands_;
    if (config_.advance_on_send) (void)step(config_.period_s);
    return status;
  }
  /// Brake to rest at once (thread-safe; applied before the next motion).
  void stop() noexcept { stop_pending_.store(true); }
  [[nodiscard]] hw::CartesianState state() const noexcept {
    hw::CartesianState s;
    s.timestamp_s = config_.clock != nullptr ? config_.clock->now() : time_;
    s.T_base_tool = T_base_tool();
    s.twist = stop_pending_.load() ? Vec6<double>::Zero() : twist_;
    s.saturated = saturated_;
    s.fault = fault_.load() ? hw::Fault::kDevice : hw::Fault::kNone;
    return s;
  }
  [[nodiscard]] const CommandLimits<6>& limits() const noexcept { return config_.limits; }
  [[nodiscard]] double period_s() const noexcept { return config_.period_s; }

  // ---- simulation ------------------------------------------------------------------------------

  /// Advance by dt seconds (positive, finite) under the held command.
  Status step(double dt) noexcept {
    if (!std::isfinite(dt) || !(dt > 0.0))
      return fail(Errc::kInvalidArgument, "CartesianArm::step: dt must be positive");
    apply_pending_stop();
    const CommandLimits<6>& l = config_.limits;
    double s = 1.0;
    for (int i = 0; i < 6; ++i)
      if (std::abs(cmd_(i)) > l.max_velocity(i)) s = std::min(s, l.max_velocity(i) / std::abs(cmd_(i)));
    saturated_ = s < 1.0;
    const Vec6<double> target = cmd_ * s;
    const Vec6<double> v0 = twist_;
    Vec6<double> v1;
    for (int i = 0; i < 6; ++i) {
      const double a = l.max_acceleration(i) * dt;
      v1(i) = v0(i) + std::clamp(target(i) - v0(i), -a, a);
    }
    const Vec6<double> mean = 0.5 * (v0 + v1);
    p_ += mean.head<3>() * dt;
    const Vec3<double> w = mean.tail<3>() * dt;
    const double theta = w.norm();
    if (theta > 0.0) q_ = (Eigen::Quaterniond(Eigen::AngleAxisd(theta, w / theta)) * q_).normalized();
    twist_ = v1;
    time_ += dt;
    return ok();
  }
  [[nodiscard]] Pose3d T_base_tool() const noexcept {
    Pose3d T = Pose3d::Identity();
    T.linear() = q_.toRotationMatrix();
    T.translation() = p_;
    return T;
  }
  /// Inject (true) or clear a device fault.
  void set_fault(bool fault) noexcept { fault_.store(fault); }
  [[nodiscard]] std::uint64_t command_count() const noexcept { return commands_; }
  [[nodiscard]] std::uint64_t stop_commands() const noexcept { return stop_commands_; }

 private:
  BasicCartesianArm() = default;
  static bool positive(const Vec6<double>& x) noexcept { return x.allFinite() && (x.array() > 0.0).all(); }
  void apply_pending_stop() noexcept {
    if (stop_pending_.exchange(false)) {
      twist_.setZero();
      cmd_.setZero();
    }
  }

  CartesianArmConfig config_{};
  Vec3<double> p_{Vec3<double>::Zero()};
  Eigen::Quaterniond q_{Eigen::Quaterniond::Identity()};
  Vec6<double> twist_{Vec6<double>::Zero()};
  Vec6<double> cmd_{Vec6<double>::Zero()};
  bool saturated_{false};
  double time_{0.0};
  std::uint64_t commands_{0};
  std::uint64_t stop_commands_{0};
  detail::CopyableAtomic<bool> stop_pending_{false};
  detail::CopyableAtomic<bool> fault_{false};
};

/// S is unused: a class template only so that its member functions are compiled where they are
/// called, not in every includer (docs/index.md, "Compile time").
using CartesianArm = BasicCartesianArm<double>;

static_assert(hw::CartesianArm<CartesianArm>);

}  // namespace trocar::sim
