// Plain data exchanged with hardware: frames and intrinsics, robot commands, limits and states,
// mirror limits, gaze and pose samples, faults (no paper equation). Layer hw, directly above core, beside the
// device concepts that produce and consume them (trocar/hw/concepts.hpp). Units are SI (s, m, rad).
#pragma once

#include <Eigen/Core>
#include <concepts>
#include <cstdint>
#include <string_view>
#include <type_traits>

#include "trocar/core/command.hpp"
#include "trocar/core/image.hpp"
#include "trocar/core/lie.hpp"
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

/// What a device reports about its health. Anything but kNone means the device will not move
/// (or fire) until the cause is cleared.
enum class Fault : std::uint8_t {
  kNone,           ///< healthy
  kDevice,         ///< the device reported an internal fault
  kEmergencyStop,  ///< an emergency stop is engaged
  kCommunication,  ///< the link to the device is lost or late
  kLimit,          ///< a hard limit was hit and must be cleared
};

/// Short name of a fault, for logs.
constexpr std::string_view to_string(Fault f) noexcept {
  switch (f) {
    case Fault::kNone:
      return "none";
    case Fault::kDevice:
      return "device";
    case Fault::kEmergencyStop:
      return "emergency stop";
    case Fault::kCommunication:
      return "communication";
    case Fault::kLimit:
      return "limit";
  }
  return "unknown";
}

/// Where the instrument of an RCM robot is, in coordinates about the trocar point: the tool axis
/// tilted by `tilt` from z of the trocar frame R_Q towards the azimuth `azimuth` (angle of the
/// axis' projection on x-y of R_Q, from x), the insertion depth d2 and the accumulated roll.
struct RcmCoordinates {
  double tilt{0.0};     ///< rad, in [0, pi/2]
  double azimuth{0.0};  ///< rad, in (-pi, pi]
  double depth{0.0};    ///< m, trocar point to tool tip
  double roll{0.0};     ///< rad, integral of the roll rate
};

/// State readback of an RCM velocity robot, read once per control period.
struct RcmState {
  double timestamp_s{0.0};                    ///< when it was measured (the device's Clock)
  Pose3d T_world_trocar{Pose3d::Identity()};  ///< incision point frame R_Q
  Pose3d T_world_tool{Pose3d::Identity()};    ///< tool frame R_L (origin at the tip)
  RcmCoordinates coordinates{};               ///< the same, about the trocar point
  RcmVelocity velocity{};                     ///< actual velocity, components of RcmVelocity
  bool saturated{false};                      ///< the device scaled the last command down
  Fault fault{Fault::kNone};                  ///< health
};

/// Limits of an N-joint robot, per joint (rad or m, and per second, per second squared).
template <int N>
struct JointLimits {
  Eigen::Matrix<double, N, 1> min_position{Eigen::Matrix<double, N, 1>::Constant(-1.0)};
  Eigen::Matrix<double, N, 1> max_position{Eigen::Matrix<double, N, 1>::Constant(1.0)};
  Eigen::Matrix<double, N, 1> max_velocity{Eigen::Matrix<double, N, 1>::Ones()};
  Eigen::Matrix<double, N, 1> max_acceleration{Eigen::Matrix<double, N, 1>::Constant(10.0)};
};

/// The gate limits that match a joint robot's own.
template <int N>
[[nodiscard]] CommandLimits<N> command_limits(const JointLimits<N>& l) noexcept {
  CommandLimits<N> c;
  c.max_velocity = l.max_velocity;
  c.max_acceleration = l.max_acceleration;
  return c;
}

/// State readback of an N-joint robot.
template <int N>
struct JointState {
  double timestamp_s{0.0};                                                    ///< the device's Clock
  Eigen::Matrix<double, N, 1> position{Eigen::Matrix<double, N, 1>::Zero()};  ///< rad or m
  Eigen::Matrix<double, N, 1> velocity{Eigen::Matrix<double, N, 1>::Zero()};  ///< actual, per second
  bool saturated{false};  ///< the device scaled the last command down or held a joint at a limit
  Fault fault{Fault::kNone};
};

/// The checked command a Cartesian arm accepts: a twist (v, w) of the tool, linear part first
/// (as se3::exp), both expressed in the arm's base frame, v the velocity of the tool origin (m/s),
/// w the angular velocity (rad/s).
using TwistCommand = CheckedCommand<6>;

/// State readback of a Cartesian arm.
struct CartesianState {
  double timestamp_s{0.0};                   ///< the device's Clock
  Pose3d T_base_tool{Pose3d::Identity()};    ///< tool (flange or instrument tip) in the base frame
  Vec6<double> twist{Vec6<double>::Zero()};  ///< actual (v, w) in the base frame
  bool saturated{false};                     ///< the device scaled the last command down
  Fault fault{Fault::kNone};
};

/// An 8-bit colour pixel (sRGB order).
struct Rgb8 {
  std::uint8_t r{0};
  std::uint8_t g{0};
  std::uint8_t b{0};
};

/// A pixel a progressive camera may deliver: mono (uint8, uint16, float) or colour (Rgb8).
template <class P>
concept CameraPixel = PixelType<P> || std::same_as<std::remove_const_t<P>, Rgb8>;

/// Pinhole intrinsics with radial distortion: u = fx x_d + skew y_d + cx, v = fy y_d + cy with
/// x_d = x (1 + k1 r^2 + k2 r^4) on normalised coordinates (pixels; pixel centres at integers).
template <Scalar S>
struct Intrinsics {
  S fx{800};
  S fy{800};
  S cx{383.5};
  S cy{285.5};
  S skew{0};
  S k1{0};
  S k2{0};
  int width{768};
  int height{572};

  /// The upper-triangular matrix A of the camera parameters.
  [[nodiscard]] Mat3<S> A() const {
    Mat3<S> a;
    a << fx, skew, cx, S(0), fy, cy, S(0), S(0), S(1);
    return a;
  }
  [[nodiscard]] bool distorted() const noexcept { return k1 != S(0) || k2 != S(0); }
};

/// One progressive (non-interlaced) frame. The view stays valid until the next grab().
template <class Pixel>
struct Frame {
  ImageView<const Pixel> image;  ///< the whole frame
  double timestamp_s{0.0};       ///< exposure start (the device's Clock)
  std::uint64_t sequence{0};     ///< frame counter, increasing by one per frame
};

/// Calibration of a stereo pair: both cameras' intrinsics and the right camera in the left one's
/// frame (p_left = T_left_right p_right).
struct StereoCalibration {
  Intrinsics<double> left{};
  Intrinsics<double> right{};
  Pose3d T_left_right{Pose3d::Identity()};
};

/// A synchronised pair of frames, exposed together.
template <class Pixel>
struct StereoFrame {
  Frame<Pixel> left;
  Frame<Pixel> right;
};

/// One sample of a 6-DoF pose tracker (optical or electromagnetic): the tracked marker in the
/// tracker's frame, whether the tracker saw it, and the tracker's own fit residual.
struct PoseSample {
  double timestamp_s{0.0};                      ///< the device's Clock
  Pose3d T_tracker_marker{Pose3d::Identity()};  ///< meaningless when !valid
  bool valid{false};                            ///< the marker was seen and fitted
  double residual_m{0.0};                       ///< RMS fit error of the marker's points, m
};

}  // namespace trocar::hw
