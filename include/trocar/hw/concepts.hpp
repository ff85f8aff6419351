// The hardware contract: C++20 concepts that a user's device drivers implement so that trocar's
// algorithms can drive them. Data types are in trocar/hw/types.hpp; units are SI (s, m,
// rad), gaze in normalised screen coordinates. trocar/sim has a simulated device for each.
#pragma once

#include <concepts>
#include <optional>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/types.hpp"

namespace trocar::hw {

/// An interlaced video source: the endoscope camera. grab() blocks until the next frame (or
/// fails with Errc::kDeviceError) and is called from one thread, the vision thread. The frame's
/// view stays valid until the next grab(). Pixel type: uint8, uint16 or float.
template <class C>
concept InterlacedCamera = requires(C& cam, const C& ccam) {
  typename C::pixel_type;
  requires PixelType<typename C::pixel_type>;
  { cam.grab() } -> std::same_as<Result<InterlacedFrame<typename C::pixel_type>>>;
  { ccam.width() } -> std::convertible_to<int>;
  { ccam.height() } -> std::convertible_to<int>;
};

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

/// A velocity-controlled robot holding an instrument through a trocar. send() takes only an
/// RcmCommand made by a CommandGate<4> (wx, wy in rad/s, vz in m/s, roll rate in rad/s; a raw
/// velocity cannot reach the device), is called once per control period (period_s(), seconds)
/// from the control thread and must return within that period; a stop command brakes to rest.
/// stop() is noexcept, may be called from any thread and brings the robot to rest.
template <class R>
concept RcmVelocityRobot = requires(R& r, const R& cr, const RcmCommand& c) {
  { r.send(c) } -> std::same_as<Status>;
  { r.stop() }
  noexcept;
  { cr.limits() } -> std::convertible_to<RcmLimits>;
  { cr.period_s() } -> std::convertible_to<double>;
};

/// A 2-DoF mirror steering a laser (Tamadazte et al.). command_velocity takes joint rates in
/// rad/s, held until the next command; joint_positions() in rad. Called from the control thread.
template <class M>
concept SteeringMirror = requires(M& m, const M& cm, const Vec2<double>& qdot) {
  { m.command_velocity(qdot) } -> std::same_as<Status>;
  { cm.joint_positions() } -> std::convertible_to<Vec2<double>>;
  { cm.limits() } -> std::convertible_to<MirrorLimits>;
};

/// An eye tracker. poll() returns the next GazeSample when one is ready and std::nullopt
/// otherwise; it never blocks. Samples come in timestamp order; a dropped sample is simply never
/// returned. rate_hz() is the nominal sample rate. Called from one thread.
template <class E>
concept EyeTracker = requires(E& e, const E& ce) {
  { e.poll() } -> std::same_as<std::optional<GazeSample>>;
  { ce.rate_hz() } -> std::convertible_to<double>;
};

/// A laser source (ablation or pointing). fire() may refuse (interlock open: Errc::kSafetyStop);
/// off() is noexcept, callable from any thread, and always switches the beam off.
template <class L>
concept Laser = requires(L& l, const L& cl) {
  { l.fire() } -> std::same_as<Status>;
  { l.off() }
  noexcept;
  { cl.is_firing() } -> std::same_as<bool>;
};

}  // namespace trocar::hw
