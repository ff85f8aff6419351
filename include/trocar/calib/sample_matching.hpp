// Time matching of robot state readbacks and tracker or camera poses into hand-eye samples (issue
// point 11; no paper equation): nearest reading or SE(3) interpolation (slerp and lerp) between the
// two readings that bracket a pose's timestamp, with a time bound whose violations are counted.
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <concepts>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "trocar/calib/hand_eye.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/hw/types.hpp"

namespace trocar::calib {

/// The pose a robot's state readback reports for its tool (the flange in hand-eye calibration).
[[nodiscard]] inline const Pose3d& robot_pose(const hw::CartesianState& s) noexcept {
  return s.T_base_tool;
}
[[nodiscard]] inline const Pose3d& robot_pose(const hw::RcmState& s) noexcept {
  return s.T_world_tool;
}

/// A state readback with a timestamp and a tool pose: hw::CartesianState, hw::RcmState, or a
/// user type with `timestamp_s` and a `robot_pose(state)` overload found by lookup.
template <class R>
concept TimedRobotState = requires(const R& r) {
  { r.timestamp_s } -> std::convertible_to<double>;
  { robot_pose(r) } -> std::convertible_to<Pose3d>;
};

/// The pose a fraction s in [0, 1] of the way from T0 to T1: rotation by quaternion slerp,
/// translation by linear interpolation (exact for a constant angular velocity about a fixed axis
/// and a constant linear velocity).
template <Scalar S>
[[nodiscard]] Pose3<S> interpolate_pose(const Pose3<S>& T0, const Pose3<S>& T1, S s) noexcept {
  const Eigen::Quaternion<S> q0(T0.linear()), q1(T1.linear());
  Pose3<S> T = Pose3<S>::Identity();
  T.linear() = q0.slerp(s, q1).toRotationMatrix();
  T.translation() = (S(1) - s) * T0.translation() + s * T1.translation();
  return T;
}

enum class MatchMethod : std::uint8_t {
  kNearest,      ///< the robot reading nearest in time
  kInterpolate,  ///< interpolate_pose between the two readings that bracket the pose's time
};

/// Settings of match_samples.
struct SampleMatchOptions {
  MatchMethod method{MatchMethod::kInterpolate};
  /// A pose is refused when a robot reading it uses lies farther than this in time, s (> 0).
  /// kNearest: |t_pose − t_nearest|; kInterpolate: the farther bracketing reading, so the bound
  /// must exceed the robot's period, and a gap in the readings refuses the poses inside it.
  double max_time_difference_s{0.005};
  /// Added to every pose timestamp to bring it onto the robot's clock: t_robot = t_pose + offset.
  double pose_to_robot_offset_s{0.0};
};

/// Matched pairs (one per accepted pose) and what was refused. Views for calibrate_hand_eye are
/// eye_in_hand() and eye_to_hand(); they point into this object.
struct MatchedSamples {
  std::vector<Pose3d> T_base_flange;      ///< robot pose at each accepted pose's time
  std::vector<Pose3d> T_cam_target;       ///< the accepted tracker or camera poses
  std::vector<double> timestamp_s;        ///< each accepted pose's time on the robot's clock
  std::vector<double> time_difference_s;  ///< the time to the (farthest) robot reading used, s
  std::size_t refused_time{0};            ///< a needed robot reading farther than max_time_difference_s
  std::size_t refused_outside{0};         ///< kInterpolate: before the first or after the last reading
  std::size_t invalid{0};                 ///< poses the tracker marked as not seen (valid == false)

  [[nodiscard]] std::size_t accepted() const noexcept { return T_cam_target.size(); }
  [[nodiscard]] std::size_t refused() const noexcept { return refused_time + refused_outside; }
  [[nodiscard]] EyeInHandSamples<double> eye_in_hand() const noexcept {
    return {T_base_flange, T_cam_target};
  }
  [[nodiscard]] EyeToHandSamples<double> eye_to_hand() const noexcept {
    return {T_base_flange, T_cam_target};
  }
};

/// Pairs each tracker or camera pose with the robot pose at its time (after the clock offset),
/// by the nearest robot reading or by interpolation between the bracketing ones. Poses with
/// valid == false are skipped and counted; a pose whose robot reading is too far in time is
/// refused and counted. Both lists must be in strictly increasing time order. Errors:
/// kEmptyInput (no robot reading or no pose), kNotFinite (a timestamp, or the pose of a robot
/// reading or of a valid sample), kInvalidArgument (unsorted timestamps, bad options).
template <TimedRobotState R>
[[nodiscard]] Result<MatchedSamples> match_samples(std::span<const R> robot,
                                                   std::span<const hw::PoseSample> poses,
                                                   const SampleMatchOptions& o = {}) {
  if (!(o.max_time_difference_s > 0.0) || !std::isfinite(o.max_time_difference_s))
    return fail(Errc::kInvalidArgument, "match_samples: max_time_difference_s must be finite and > 0");
  if (!std::isfinite(o.pose_to_robot_offset_s))
    return fail(Errc::kNotFinite, "match_samples: non-finite clock offset");
  if (robot.empty()) return fail(Errc::kEmptyInput, "match_samples: no robot readings");
  if (poses.empty()) return fail(Errc::kEmptyInput, "match_samples: no poses");
  for (std::size_t i = 0; i < robot.size(); ++i) {
    const double t = static_cast<double>(robot[i].timestamp_s);
    if (!std::isfinite(t)) return fail(Errc::kNotFinite, "match_samples: non-finite robot timestamp");
    if (!Pose3d(robot_pose(robot[i])).matrix().allFinite())
      return fail(Errc::kNotFinite, "match_samples: non-finite robot pose");
    if (i > 0 && !(t > static_cast<double>(robot[i - 1].timestamp_s)))
      return fail(Errc::kInvalidArgument, "match_samples: robot timestamps not strictly increasing");
  }
  for (std::size_t j = 0; j < poses.size(); ++j) {
    if (!std::isfinite(poses[j].timestamp_s))
      return fail(Errc::kNotFinite, "match_samples: non-finite pose timestamp");
    if (poses[j].valid && !poses[j].T_tracker_marker.matrix().allFinite())
      return fail(Errc::kNotFinite, "match_samples: non-finite pose");
    if (j > 0 && !(poses[j].timestamp_s > poses[j - 1].timestamp_s))
      return fail(Errc::kInvalidArgument, "match_samples: pose timestamps not strictly increasing");
  }
  MatchedSamples out;
  out.T_base_flange.reserve(poses.size());
  out.T_cam_target.reserve(poses.size());
  out.timestamp_s.reserve(poses.size());
  out.time_difference_s.reserve(poses.size());
  const auto time = [&](std::size_t i) { return static_cast<double>(robot[i].timestamp_s); };
  std::size_t k = 0;  // first robot reading at or after t (both lists are sorted: one merge pass)
  for (const hw::PoseSample& p : poses) {
    if (!p.valid) {
      ++out.invalid;
      continue;
    }
    const double t = p.timestamp_s + o.pose_to_robot_offset_s;
    while (k < robot.size() && time(k) < t) ++k;
    Pose3d T;
    double dt = 0.0;
    if (o.method == MatchMethod::kNearest) {
      std::size_t best = k < robot.size() ? k : k - 1;
      if (k > 0 && (k == robot.size() || t - time(k - 1) < time(k) - t)) best = k - 1;
      dt = std::abs(t - time(best));
      T = robot_pose(robot[best]);
    } else {
      if (k == robot.size() || (time(k) > t && k == 0)) {
        ++out.refused_outside;
        continue;
      }
      if (time(k) == t) {
        T = robot_pose(robot[k]);
      } else {
        const double t0 = time(k - 1), t1 = time(k);
        dt = std::max(t - t0, t1 - t);
        T = interpolate_pose<double>(robot_pose(robot[k - 1]), robot_pose(robot[k]), (t - t0) / (t1 - t0));
      }
    }
    if (dt > o.max_time_difference_s) {
      ++out.refused_time;
      continue;
    }
    out.T_base_flange.push_back(T);
    out.T_cam_target.push_back(p.T_tracker_marker);
    out.timestamp_s.push_back(t);
    out.time_difference_s.push_back(dt);
  }
  return out;
}

/// A robot state readback list (e.g. a second robot's) as pose samples on the same clock, so that
/// match_samples can pair two robots (the coupled flanges of base-to-base calibration).
template <TimedRobotState R>
[[nodiscard]] std::vector<hw::PoseSample> as_pose_samples(std::span<const R> states) {
  std::vector<hw::PoseSample> out;
  out.reserve(states.size());
  for (const R& s : states)
    out.push_back(hw::PoseSample{static_cast<double>(s.timestamp_s), Pose3d(robot_pose(s)), true, 0.0});
  return out;
}

}  // namespace trocar::calib
