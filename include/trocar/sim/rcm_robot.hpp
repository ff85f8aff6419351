// Simulated RCM robot holding an instrument through a trocar, in the frames of Krupa 2003 §II.A
// and its Appendix (R_Q at the incision point, R_L at the tool tip): the tip moves at
// (d2 wy, -d2 wx, d2') in R_L (Krupa 2003 eq. (12)); state readback (hw::RcmVelocityRobot).
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>

#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/concepts.hpp"
#include "trocar/sim/clock.hpp"
#include "trocar/sim/devices.hpp"
#include "trocar/sim/organ.hpp"

namespace trocar::sim {

/// Configuration of a simulated RCM robot.
struct RcmRobotConfig {
  /// Control period (s): send() advances the simulation by this much when advance_on_send.
  double period_s{0.02};
  /// Velocity, acceleration and insertion-depth limits.
  hw::RcmLimits limits{};
  /// Largest angle between the tool axis and the trocar's z axis (rad, in (0, pi/2]): a hard
  /// mechanical stop of the trocar.
  double max_tilt{1.3};
  /// The incision point frame R_Q in the world: origin at the trocar point, z into the body.
  Pose3d T_world_trocar{Pose3d::Identity()};
  /// Initial orientation of the tool frame R_L relative to R_Q (must be a rotation).
  Mat3<double> R_trocar_tool{Mat3<double>::Identity()};
  /// Initial insertion depth d2 (m): distance from the trocar point to the tool tip.
  double depth{0.1};
  /// When true, send() stores the command and advances the robot by one period; when false,
  /// the caller advances it with step(dt).
  bool advance_on_send{true};
  /// Time base of state().timestamp_s (the simulated time since construction when null).
  const SimClock* clock{nullptr};
};

/// A velocity-controlled robot that holds an instrument through a trocar point O_Q. Its state is
/// the orientation of the tool frame R_L (the tool axis z_L and the roll about it), the insertion
/// depth d2 and the accumulated roll angle; the tool tip is O_L = O_Q + d2 z_L, so the tool passes
/// through the trocar point in every state, by construction.
///
/// A command hw::RcmVelocity (wx, wy about the x and y axes of R_L, vz = d2' along z_L, roll rate
/// about z_L) is saturated by one common factor (its direction is kept) so that every component is
/// within its bound, braked so that the depth can stop inside [min_depth, max_depth] with the
/// insertion acceleration, and then followed with each component's rate of change bounded by its
/// acceleration limit. Two hard stops exist: the depth range (reached only through discretisation
/// overshoot), which zeroes vz, and the tilt cone max_tilt, which removes the part of (wx, wy)
/// that would tilt the axis further out and keeps the tangential part (the tool slides along the
/// cone's rim, and the axis is put back exactly on the rim); both are counted in limit_hits().
/// stop() is an emergency brake, not a latch: the next send() is followed again (see stop()).
/// Satisfies hw::RcmVelocityRobot. step() and send() are noexcept and allocation-free.
template <typename S = double>
class BasicRcmRobot {
 public:
  /// Checked construction: a positive finite period, positive finite limits, a valid depth range
  /// containing the initial depth, a finite trocar pose and a rotation R_trocar_tool.
  [[nodiscard]] static Result<BasicRcmRobot> create(const RcmRobotConfig& config) noexcept {
    const hw::RcmLimits& l = config.limits;
    if (!std::isfinite(config.period_s) || !(config.period_s > 0.0))
      return fail(Errc::kInvalidArgument, "RcmRobot: the control period must be positive and finite");
    if (!positive(l.max_angular_rate) || !positive(l.max_insertion_speed) || !positive(l.max_roll_rate) ||
        !positive(l.max_angular_accel) || !positive(l.max_insertion_accel) || !positive(l.max_roll_accel))
      return fail(Errc::kInvalidArgument,
                  "RcmRobot: velocity and acceleration limits must be positive and finite");
    if (!std::isfinite(l.min_depth) || !std::isfinite(l.max_depth) || !(l.min_depth >= 0.0) ||
        !(l.max_depth > l.min_depth))
      return fail(Errc::kInvalidArgument, "RcmRobot: need 0 <= min_depth < max_depth, finite");
    if (!std::isfinite(config.depth) || config.depth < l.min_depth || config.depth > l.max_depth)
      return fail(Errc::kOutOfRange, "RcmRobot: the initial depth is outside [min_depth, max_depth]");
    if (!std::isfinite(config.max_tilt) || !(config.max_tilt > 0.0) ||
        config.max_tilt > 0.5 * 3.14159265358979323846)
      return fail(Errc::kInvalidArgument, "RcmRobot: max_tilt must be in (0, pi/2]");
    if (!config.T_world_trocar.matrix().allFinite() || !config.R_trocar_tool.allFinite())
      return fail(Errc::kNotFinite, "RcmRobot: non-finite trocar pose or tool orientation");
    const Mat3<double> Rq = config.T_world_trocar.linear();
    if (!is_rotation(Rq) || !is_rotation(config.R_trocar_tool))
      return fail(Errc::kInvalidArgument, "RcmRobot: T_world_trocar and R_trocar_tool must hold rotations");
    if (config.R_trocar_tool(2, 2) < std::cos(config.max_tilt) - 1e-12)
      return fail(Errc::kOutOfRange, "RcmRobot: the initial tool axis is outside the tilt cone");
    BasicRcmRobot r;
    r.config_ = config;
    r.trocar_ = config.T_world_trocar.translation();
    r.q_world_trocar_ = Eigen::Quaterniond(Rq).normalized();
    r.q_world_tool_ = (r.q_world_trocar_ * Eigen::Quaterniond(config.R_trocar_tool)).normalized();
    r.depth_ = config.depth;
    r.cos_max_tilt_ = std::cos(config.max_tilt);
    return r;
  }

  // ---- hw::RcmVelocityRobot ------------------------------------------------------------------

  /// Command a checked velocity screw (see hw::RcmCommand); advances one period when
  /// advance_on_send. A stop command brakes at once, like stop(), and is counted in
  /// stop_commands(); while a fault is injected, send() fails with kDeviceError and the robot
  /// brakes to a zero command at its acceleration limits. The robot still saturates what it
  /// receives to its own limits (a gate may be configured wider than the robot).
  Status send(const hw::RcmCommand& c) noexcept {
    apply_pending_stop();
    Status status = ok();
    last_received_ = c;
    if (c.is_stop()) {
      velocity_ = {};
      command_ = {};
      last_stop_reason_ = c.stop_reason();
      ++stop_commands_;
    } else if (fault_.load()) {
      command_ = {};
      status = fail(Errc::kDeviceError, "RcmRobot: device fault, braking");
    } else {
      command_ = hw::rcm_velocity(c);
    }
    ++commands_;
    if (config_.advance_on_send) (void)step(config_.period_s);
    return status;
  }

  /// Bring the robot to rest at once (an emergency brake: the velocity drops to zero without the
  /// acceleration limit) and clear the command. Thread-safe: the stop is recorded atomically and
  /// applied before the next motion; the accessors report zero velocity from the call on.
  ///
  /// Not latched: the stop clears the command and the velocity, and the next send() is followed
  /// again from rest (ramping up at the acceleration limits). That is what hw::RcmVelocityRobot
  /// asks for ("brings the robot to rest"); a caller that must keep the robot stopped (a failed
  /// safety check) stops sending, or sends zero, until it has cleared the cause.
  void stop() noexcept {
    stop_pending_.store(true);
    stops_.fetch_add(1);
  }

  [[nodiscard]] const hw::RcmLimits& limits() const noexcept { return config_.limits; }
  [[nodiscard]] double period_s() const noexcept { return config_.period_s; }
  /// Pose, RCM coordinates, actual velocity, saturation of the last step and fault, stamped with
  /// the configured SimClock (or the simulated time without one).
  [[nodiscard]] hw::RcmState state() const noexcept {
    hw::RcmState s;
    s.timestamp_s = config_.clock != nullptr ? config_.clock->now() : time_;
    s.T_world_trocar = config_.T_world_trocar;
    s.T_world_tool = T_world_tool();
    const Vec3<double> a = q_world_trocar_.conjugate() * tool_axis();
    s.coordinates.tilt = std::atan2(std::hypot(a.x(), a.y()), a.z());
    s.coordinates.azimuth = std::atan2(a.y(), a.x());
    s.coordinates.depth = depth_;
    s.coordinates.roll = roll_;
    s.velocity = velocity();
    s.saturated = saturated_;
    s.fault = fault_.load() ? hw::Fault::kDevice : hw::Fault::kNone;
    return s;
  }

  // ---- simulation ------------------------------------------------------------------------------

  /// Advance the simulation by dt seconds (dt > 0, finite) under the current command.
  Status step(double dt) noexcept {
    if (!std::isfinite(dt) || !(dt > 0.0))
      return fail(Errc::kInvalidArgument, "RcmRobot::step: dt must be positive");
    apply_pending_stop();
    const hw::RcmLimits& l = config_.limits;
    hit_limit_ = false;

    // 1. Saturate the command by one common factor.
    hw::RcmVelocity target = command_;
    double scale = 1.0;
    scale = std::min(scale, bound_ratio(target.wx, l.max_angular_rate));
    scale = std::min(scale, bound_ratio(target.wy, l.max_angular_rate));
    scale = std::min(scale, bound_ratio(target.vz, l.max_insertion_speed));
    scale = std::min(scale, bound_ratio(target.roll_rate, l.max_roll_rate));
    saturated_ = scale < 1.0;
    target.wx *= scale;
    target.wy *= scale;
    target.vz *= scale;
    target.roll_rate *= scale;

    // 2. Brake the insertion so that it can stop inside the depth range.
    const double a_z = l.max_insertion_accel;
    target.vz = std::clamp(target.vz, -std::sqrt(2.0 * a_z * std::max(0.0, depth_ - l.min_depth)),
                           std::sqrt(2.0 * a_z * std::max(0.0, l.max_depth - depth_)));

    // 3. Follow the target with bounded accelerations.
    const hw::RcmVelocity v0 = velocity_;
    hw::RcmVelocity v1;
    v1.wx = approach(v0.wx, target.wx, l.max_angular_accel * dt);
    v1.wy = approach(v0.wy, target.wy, l.max_angular_accel * dt);
    v1.vz = approach(v0.vz, target.vz, a_z * dt);
    v1.roll_rate = approach(v0.roll_rate, target.roll_rate, l.max_roll_accel * dt);

    // 4. Integrate with the mean velocity over the step (exact for the piecewise-linear profile
    // of the depth; second order for the rotation).
    double depth = depth_ + 0.5 * (v0.vz + v1.vz) * dt;
    if (depth > l.max_depth || depth < l.min_depth) {
      depth = std::clamp(depth, l.min_depth, l.max_depth);
      v1.vz = 0.0;
      hit_limit_ = true;
    }
    const Vec3<double> w_tool(0.5 * (v0.wx + v1.wx) * dt, 0.5 * (v0.wy + v1.wy) * dt,
                              0.5 * (v0.roll_rate + v1.roll_rate) * dt);
    Eigen::Quaterniond q = (q_world_tool_ * quaternion_exp(w_tool)).normalized();
    // Tilt cone: the tool axis in R_Q must stay within max_tilt of z_Q.
    if ((q_world_trocar_.conjugate() * (q * Vec3<double>::UnitZ())).z() < cos_max_tilt_) {
      // Hard stop on the cone: turn the axis back onto the rim about the normal of the plane of
      // z_Q and the axis (the azimuth is kept), which drops only the outward part of the motion;
      // the tangential part is kept and the tool slides along the rim. The reported velocity
      // loses its outward part likewise.
      hit_limit_ = true;
      project_out(v1, outward_tilt_direction_tool());
      // The projection shortens (wx, wy) but can turn it: keep each component within its bound.
      const double k =
          std::min(bound_ratio(v1.wx, l.max_angular_rate), bound_ratio(v1.wy, l.max_angular_rate));
      v1.wx *= k;
      v1.wy *= k;
      q = clamp_to_cone(q);
    }
    if (hit_limit_) ++limit_hits_;
    q_world_tool_ = q;
    depth_ = depth;
    roll_ += w_tool.z();
    velocity_ = v1;
    time_ += dt;
    return ok();
  }

  /// The tool frame R_L: origin at the tip, z along the tool axis pointing into the body.
  [[nodiscard]] Pose3d T_world_tool() const noexcept {
    Pose3d T = Pose3d::Identity();
    T.linear() = q_world_tool_.toRotationMatrix();
    T.translation() = trocar_ + depth_ * T.linear().col(2);
    return T;
  }
  /// The tool frame relative to the incision point frame R_Q.
  [[nodiscard]] Pose3d T_trocar_tool() const noexcept {
    return config_.T_world_trocar.inverse() * T_world_tool();
  }
  [[nodiscard]] const Pose3d& T_world_trocar() const noexcept { return config_.T_world_trocar; }
  /// Unit tool axis z_L in the world.
  [[nodiscard]] Vec3<double> tool_axis() const noexcept { return q_world_tool_ * Vec3<double>::UnitZ(); }
  /// Tool tip O_L in the world.
  [[nodiscard]] Vec3<double> tip() const noexcept { return trocar_ + depth_ * tool_axis(); }
  /// Trocar (incision) point O_Q in the world.
  [[nodiscard]] const Vec3<double>& trocar_point() const noexcept { return trocar_; }
  /// Insertion depth d2 (m).
  [[nodiscard]] double depth() const noexcept { return depth_; }
  /// Accumulated roll angle (rad): the integral of the roll rate.
  [[nodiscard]] double roll() const noexcept { return roll_; }
  /// Angle between the tool axis and the trocar's z axis (rad).
  [[nodiscard]] double tilt() const noexcept {
    const Vec3<double> a = q_world_trocar_.conjugate() * tool_axis();
    return std::atan2(std::hypot(a.x(), a.y()), a.z());
  }
  /// Current (actual) velocity, in the same components as the command; zero after stop().
  [[nodiscard]] hw::RcmVelocity velocity() const noexcept {
    return stop_pending_.load() ? hw::RcmVelocity{} : velocity_;
  }
  /// The command being followed (after the last send(); zero after stop()).
  [[nodiscard]] hw::RcmVelocity command() const noexcept {
    return stop_pending_.load() ? hw::RcmVelocity{} : command_;
  }
  /// Velocity of the tip relative to R_Q, expressed in R_L (Krupa 2003 eq. (12)): (d2 wy, -d2 wx, d2').
  [[nodiscard]] Vec3<double> tip_velocity_tool() const noexcept {
    const hw::RcmVelocity v = velocity();
    return Vec3<double>(depth_ * v.wy, -depth_ * v.wx, v.vz);
  }
  /// Simulated time (s) since construction.
  [[nodiscard]] double time_s() const noexcept { return time_; }
  /// True when the last step's command was scaled down to the velocity limits.
  [[nodiscard]] bool saturated() const noexcept { return saturated_; }
  /// True when the last step hit a hard stop (depth range or tilt cone).
  [[nodiscard]] bool hit_limit() const noexcept { return hit_limit_; }
  [[nodiscard]] std::uint64_t limit_hits() const noexcept { return limit_hits_; }
  /// Number of stop() calls, of send() calls and of stop commands received so far.
  [[nodiscard]] std::uint64_t stop_count() const noexcept { return stops_.load(); }
  [[nodiscard]] std::uint64_t command_count() const noexcept { return commands_; }
  [[nodiscard]] std::uint64_t stop_commands() const noexcept { return stop_commands_; }
  /// The reason of the last stop command received (kNone before the first).
  [[nodiscard]] StopReason last_stop_reason() const noexcept { return last_stop_reason_; }
  /// The last command received by send(), exactly as the gate made it (empty before the first).
  [[nodiscard]] const std::optional<hw::RcmCommand>& last_received() const noexcept { return last_received_; }
  /// Inject (true) or clear a device fault: while set, send() fails with kDeviceError.
  void set_fault(bool fault) noexcept { fault_.store(fault); }
  [[nodiscard]] const RcmRobotConfig& config() const noexcept { return config_; }

 private:
  BasicRcmRobot() = default;

  static bool positive(double x) noexcept { return std::isfinite(x) && x > 0.0; }
  static bool is_rotation(const Mat3<double>& R) noexcept {
    return (R.transpose() * R - Mat3<double>::Identity()).cwiseAbs().maxCoeff() < 1e-6 &&
           R.determinant() > 0.0;
  }
  /// Largest factor in (0, 1] that brings |x| within bound.
  static double bound_ratio(double x, double bound) noexcept {
    const double a = std::abs(x);
    return a > bound ? bound / a : 1.0;
  }
  /// Move from `from` towards `to` by at most `max_step`.
  static double approach(double from, double to, double max_step) noexcept {
    return from + std::clamp(to - from, -max_step, max_step);
  }
  /// Unit quaternion of the rotation vector w.
  static Eigen::Quaterniond quaternion_exp(const Vec3<double>& w) noexcept {
    const double theta = w.norm();
    const double half = 0.5 * theta;
    const double k = theta < 1e-8 ? 0.5 - theta * theta / 48.0 : std::sin(half) / theta;
    return Eigen::Quaterniond(std::cos(half), k * w.x(), k * w.y(), k * w.z());
  }
  /// Unit direction, in R_L (z component zero), in which the tool axis moves when its tilt grows;
  /// zero at tilt zero (no such direction).
  [[nodiscard]] Vec3<double> outward_tilt_direction_tool() const noexcept {
    const Eigen::Quaterniond q_trocar_tool = q_world_trocar_.conjugate() * q_world_tool_;
    const Vec3<double> a = q_trocar_tool * Vec3<double>::UnitZ();
    // Gradient of the tilt on the unit sphere: the tangent at a pointing away from z_Q.
    const Vec3<double> r = a * a.z() - Vec3<double>::UnitZ();
    const double n = r.norm();
    if (!(n > 1e-12)) return Vec3<double>::Zero();
    Vec3<double> r_tool = q_trocar_tool.conjugate() * (r / n);
    r_tool.z() = 0.0;  // exactly tangent (a is the tool z axis)
    return r_tool;
  }
  /// Removes from (wx, wy), when positive, the part that moves the tool axis along `out` (the
  /// axis moves as w x e_z = (wy, -wx, 0) in R_L).
  static void project_out(hw::RcmVelocity& w, const Vec3<double>& out) noexcept {
    double mx = w.wy, my = -w.wx;
    const double along = mx * out.x() + my * out.y();
    if (!(along > 0.0)) return;
    mx -= along * out.x();
    my -= along * out.y();
    w.wy = mx;
    w.wx = -my;
  }
  /// q with its axis turned back onto the cone's rim when it lies outside (world-frame rotation
  /// about the normal of the plane of z_Q and the axis, so the azimuth is kept).
  [[nodiscard]] Eigen::Quaterniond clamp_to_cone(const Eigen::Quaterniond& q) const noexcept {
    const Vec3<double> a = q_world_trocar_.conjugate() * (q * Vec3<double>::UnitZ());
    if (!(a.z() < cos_max_tilt_)) return q;
    const double tilt = std::atan2(std::hypot(a.x(), a.y()), a.z());
    const Vec3<double> k = a.cross(Vec3<double>::UnitZ());
    const double kn = k.norm();
    if (!(kn > 1e-12)) return q;
    const Vec3<double> k_world = q_world_trocar_ * (k / kn);
    const double back = tilt - config_.max_tilt;
    return (quaternion_exp(back * k_world) * q).normalized();
  }
  void apply_pending_stop() noexcept {
    if (stop_pending_.exchange(false)) {
      velocity_ = {};
      command_ = {};
    }
  }

  RcmRobotConfig config_{};
  Vec3<double> trocar_{Vec3<double>::Zero()};
  Eigen::Quaterniond q_world_trocar_{Eigen::Quaterniond::Identity()};
  Eigen::Quaterniond q_world_tool_{Eigen::Quaterniond::Identity()};
  double depth_{0.0};
  double roll_{0.0};
  double cos_max_tilt_{0.0};
  double time_{0.0};
  hw::RcmVelocity velocity_{};
  hw::RcmVelocity command_{};
  bool saturated_{false};
  bool hit_limit_{false};
  std::uint64_t limit_hits_{0};
  std::uint64_t commands_{0};
  std::uint64_t stop_commands_{0};
  StopReason last_stop_reason_{StopReason::kNone};
  std::optional<hw::RcmCommand> last_received_{};
  detail::CopyableAtomic<bool> stop_pending_{false};
  detail::CopyableAtomic<std::uint64_t> stops_{0};
  detail::CopyableAtomic<bool> fault_{false};
};

/// S is unused: a class template only so that its member functions are compiled where they are
/// called, not in every includer (docs/index.md, "Compile time").
using RcmRobot = BasicRcmRobot<double>;

/// Where the tool axis meets an organ: the point P of Krupa 2003 (the laser spots' centre, collinear
/// with the tool axis), the depth d0 from the tip to P and the distance d = d0 + d2 from the
/// incision point (eq. (14)).
struct ToolAxisHit {
  Vec3<double> point{Vec3<double>::Zero()};    ///< P in the world
  Vec3<double> normal{Vec3<double>::UnitZ()};  ///< organ normal at P
  double d0{0.0};                              ///< tip to P along the tool axis (m)
  double d{0.0};                               ///< incision point to P: d0 + d2 (m)
};

/// Ground truth of the depth d0 between the tool tip and the organ along the tool axis, at time
/// t of the organ's breathing; Errc::kNotVisible when the axis does not meet the organ ahead of
/// the tip.
template <typename S>
[[nodiscard]] Result<ToolAxisHit> tool_axis_hit(const BasicRcmRobot<S>& robot, const Organ<double>& organ,
                                                double t = 0.0) noexcept {
  const Vec3<double> z = robot.tool_axis();
  const auto hit = organ.intersect(robot.tip(), z, t);
  if (!hit) return fail(Errc::kNotVisible, "tool_axis_hit: the tool axis does not meet the organ");
  ToolAxisHit h;
  h.point = hit->point;
  h.normal = hit->normal;
  h.d0 = hit->t;
  h.d = hit->t + robot.depth();
  return h;
}

static_assert(hw::RcmVelocityRobot<RcmRobot>);

}  // namespace trocar::sim
