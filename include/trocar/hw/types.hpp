// Plain data exchanged with hardware: interlaced frames, RCM velocity screws and limits, mirror
// limits and gaze samples (no paper equation). Layer hw, directly above core, beside the device
// concepts that produce and consume them (trocar/hw/concepts.hpp). Units are SI (s, m, rad).
#pragma once

#include <cstdint>

#include "trocar/core/command.hpp"
#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"

namespace trocar::hw {

/// One interlaced frame. The view stays valid until the next grab() on the same camera.
template <class Pixel>
struct InterlacedFrame {
  ImageView<const Pixel> image;    ///< full frame: both fields woven together
  double timestamp_s{0.0};         ///< exposure start of the first field, s (monotonic clock)
  double field_period_s{0.02};     ///< time between the two fields' exposures (20 ms for PAL)
  Field first_field{Field::Even};  ///< the field that was exposed first
  std::uint64_t sequence{0};       ///< frame counter, increasing by one per frame
};

/// The two groups of blinking markers of Krupa et al.: laser spots and the LEDs on the tool tip.
enum class MarkerGroup : std::uint8_t { Lasers = 0, Leds = 1 };

/// Velocity screw of an instrument about its remote centre of motion (the trocar point),
/// expressed in the instrument frame: rotation rates about the instrument's x and y axes
/// (rad/s), insertion speed along the tool axis (m/s, positive inwards) and roll rate about the
/// tool axis (rad/s).
struct RcmVelocity {
  double wx{0.0};
  double wy{0.0};
  double vz{0.0};
  double roll_rate{0.0};
};

/// Symmetric limits of each component of an RcmVelocity, and the insertion depth range (m).
struct RcmLimits {
  double max_angular_rate{0.5};      ///< bound on |wx| and |wy|, rad/s
  double max_insertion_speed{0.02};  ///< bound on |vz|, m/s
  double max_roll_rate{1.0};         ///< bound on |roll_rate|, rad/s
  double max_angular_accel{5.0};     ///< bound on the rate of change of wx, wy, rad/s^2
  double max_insertion_accel{0.2};   ///< bound on the rate of change of vz, m/s^2
  double max_roll_accel{10.0};       ///< bound on the rate of change of roll_rate, rad/s^2
  double min_depth{0.0};             ///< insertion depth range, m
  double max_depth{0.3};
};

/// The checked command an RCM robot accepts: (wx, wy, vz, roll_rate), the order of RcmVelocity.
using RcmCommand = CheckedCommand<4>;

/// An RcmVelocity as the 4-vector a CommandGate<4> checks: (wx, wy, vz, roll_rate).
[[nodiscard]] inline Vec4<double> to_vector(const RcmVelocity& v) noexcept {
  return Vec4<double>(v.wx, v.wy, v.vz, v.roll_rate);
}

/// The velocity a checked RCM command carries, by component.
[[nodiscard]] inline RcmVelocity rcm_velocity(const RcmCommand& c) noexcept {
  const Vec4<double>& v = c.velocity();
  return RcmVelocity{v(0), v(1), v(2), v(3)};
}

/// The gate limits that match an RCM robot's own: (angular, angular, insertion, roll) rates and
/// accelerations.
[[nodiscard]] inline CommandLimits<4> command_limits(const RcmLimits& l) noexcept {
  CommandLimits<4> c;
  c.max_velocity =
      Vec4<double>(l.max_angular_rate, l.max_angular_rate, l.max_insertion_speed, l.max_roll_rate);
  c.max_acceleration =
      Vec4<double>(l.max_angular_accel, l.max_angular_accel, l.max_insertion_accel, l.max_roll_accel);
  return c;
}

/// Limits of a 2-DoF steering mirror, per axis.
struct MirrorLimits {
  double max_angle{0.02618};  ///< bound on |q_i|, rad (1.5 degrees)
  double max_rate{0.5};       ///< bound on |dq_i/dt|, rad/s
};

/// One eye's part of a gaze sample: validity and the gaze point on the screen, normalised so
/// that (0, 0) is the top-left corner and (1, 1) the bottom-right (outside means off-screen).
struct EyeSample {
  bool valid{false};
  double x{0.0};
  double y{0.0};
};

/// A timestamped binocular gaze sample (seconds, monotonic clock).
struct GazeSample {
  double timestamp_s{0.0};
  EyeSample left;
  EyeSample right;
};

}  // namespace trocar::hw
