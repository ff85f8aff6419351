// Concepts of light sources and beam steering: the marker strobe of Krupa 2003 §III.A, the
// steering mirror of Tamadazte 2014 §V.A and the ablation or pointing laser (Gras 2016 §III).
#pragma once

#include <concepts>

#include "trocar/core/command.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/types.hpp"

namespace trocar::hw {

/// The device that switches the markers in step with the video fields (synchronised to the
/// vertical blanking): lit_field(g) is the field in which group g is on; in the other field it is
/// off. lit_field and enabled are read from the vision thread; set_enabled may be called from any
/// thread (an implementation makes it atomic).
template <class M>
concept MarkerStrobe = requires(M& m, const M& cm, MarkerGroup g, bool on) {
  { cm.lit_field(g) } -> std::same_as<Field>;
  { cm.enabled(g) } -> std::same_as<bool>;
  { m.set_enabled(g, on) } -> std::same_as<Status>;
};

/// A 2-DoF mirror steering a laser (Tamadazte 2014). command_velocity takes only a
/// CheckedCommand<2> of joint rates (rad/s), held until the next command; joint_positions() reads
/// back the joints (rad) without blocking. Called from the control thread.
template <class M>
concept SteeringMirror = requires(M& m, const M& cm, const CheckedCommand<2>& qdot) {
  { m.command_velocity(qdot) } -> std::same_as<Status>;
  { cm.joint_positions() } -> std::convertible_to<Vec2<double>>;
  { cm.limits() } -> std::convertible_to<MirrorLimits>;
};

/// A laser source (ablation or pointing). fire() switches the beam on until off(); pulse(d) for
/// d seconds; both refuse while the interlock is open (Errc::kSafetyStop). set_power(w) takes
/// watts in [0, max_power_w()] (else kOutOfRange). off() is noexcept, callable from any thread,
/// and always switches the beam off; the accessors never block.
template <class L>
concept Laser = requires(L& l, const L& cl, double x) {
  { l.fire() } -> std::same_as<Status>;
  { l.pulse(x) } -> std::same_as<Status>;
  { l.set_power(x) } -> std::same_as<Status>;
  { l.off() }
  noexcept;
  { cl.is_firing() } -> std::same_as<bool>;
  { cl.interlock_closed() } -> std::same_as<bool>;
  { cl.power_w() } -> std::convertible_to<double>;
  { cl.max_power_w() } -> std::convertible_to<double>;
};

}  // namespace trocar::hw
