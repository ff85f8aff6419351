// Robot concepts: RCM velocity robot (Krupa 2003 §II.A), joint-space robot (the 3-DoF endoscope
// holder of Agustinos 2014 §II.A) and Cartesian twist arm (Gras 2016 §III). Each accepts only checked
// commands (trocar/core/command.hpp), saturates to its limits, reports it and reads back its state.
#pragma once

#include <concepts>

#include "trocar/core/command.hpp"
#include "trocar/core/result.hpp"
#include "trocar/hw/types.hpp"

namespace trocar::hw {

/// A velocity-controlled robot holding an instrument through a trocar. send() takes only an
/// RcmCommand made by a CommandGate<4> (wx, wy in rad/s, vz in m/s, roll rate in rad/s; a raw
/// velocity cannot reach the device); it is called once per control period (period_s(), s) from
/// the control thread and must return within that period; a stop command brakes to rest. The
/// device saturates to limits() whatever it gets and says so in state().saturated. state() reads
/// back pose, RCM coordinates, actual velocity, timestamp and fault without blocking. stop() is
/// noexcept, may be called from any thread and brings the robot to rest.
template <class R>
concept RcmVelocityRobot = requires(R& r, const R& cr, const RcmCommand& c) {
  { r.send(c) } -> std::same_as<Status>;
  { r.stop() }
  noexcept;
  { cr.state() } -> std::convertible_to<RcmState>;
  { cr.limits() } -> std::convertible_to<RcmLimits>;
  { cr.period_s() } -> std::convertible_to<double>;
};

/// A velocity-controlled joint-space robot with R::kJoints joints (the 3-DoF endoscope holder of
/// Agustinos 2014: two rotations about the trocar and the insertion). send() takes only a
/// CheckedCommand<kJoints> of joint rates (rad/s or m/s), once per period_s() from the control
/// thread; the device holds each joint inside [min_position, max_position], saturates to its
/// limits and reports it in state(). stop() as for RcmVelocityRobot.
template <class R>
concept JointVelocityRobot = requires(R& r, const R& cr, const CheckedCommand<R::kJoints>& c) {
  requires(R::kJoints >= 1 && R::kJoints <= 32);
  { r.send(c) } -> std::same_as<Status>;
  { r.stop() }
  noexcept;
  { cr.state() } -> std::convertible_to<JointState<R::kJoints>>;
  { cr.joint_limits() } -> std::convertible_to<JointLimits<R::kJoints>>;
  { cr.period_s() } -> std::convertible_to<double>;
};

/// A Cartesian arm driven by tool twists (the robots of Gras 2016 that carry the stereoscope and
/// the laser). send() takes only a TwistCommand (v, w in the base frame, m/s and rad/s) once per
/// period_s() from the control thread; a pose target is reached by a control law whose twists
/// pass the gate like any other command. state() reads back T_base_tool, the actual twist, the
/// timestamp and the fault without blocking; limits() are the arm's own, per component.
template <class A>
concept CartesianArm = requires(A& a, const A& ca, const TwistCommand& c) {
  { a.send(c) } -> std::same_as<Status>;
  { a.stop() }
  noexcept;
  { ca.state() } -> std::convertible_to<CartesianState>;
  { ca.limits() } -> std::convertible_to<CommandLimits<6>>;
  { ca.period_s() } -> std::convertible_to<double>;
};

}  // namespace trocar::hw
