// A simulated gaze-controlled stereoscope for the loop tests and the example: a clock, the 60 Hz
// eye tracker, a Cartesian arm holding the camera through a trocar, flat tissue 90 mm ahead and a
// depth source that answers every 500 ms with a 500 ms old, noisy point at the gaze.
#pragma once

#include <cmath>
#include <cstdint>
#include <optional>
#include <trocar/core/random.hpp>
#include <trocar/gaze/gaze_loop.hpp>
#include <trocar/sim/cartesian_arm.hpp>
#include <trocar/sim/clock.hpp>
#include <trocar/sim/eye_tracker.hpp>
#include <utility>
#include <vector>

namespace trocar::test {

/// The camera's view: normalised screen coordinates to a ray in the optical frame (70 degrees
/// horizontally, 4:3).
inline Vec3<double> gaze_ray(const Vec2<double>& g) {
  const double tx = std::tan(35.0 * 3.141592653589793 / 180.0), ty = 0.75 * tx;
  return Vec3<double>((g.x() - 0.5) * 2 * tx, (g.y() - 0.5) * 2 * ty, 1.0);
}

/// The tissue plane z = plane_z of the base frame seen along the gaze from T_base_camera: the
/// point in the camera frame (nullopt when the ray misses it).
inline std::optional<Vec3<double>> tissue_point(const Pose3d& T_base_camera, double plane_z,
                                                const Vec2<double>& g) {
  const Vec3<double> o = T_base_camera.translation();
  const Vec3<double> d = T_base_camera.linear() * gaze_ray(g);
  if (!(std::abs(d.z()) > 1e-9)) return std::nullopt;
  const double s = (plane_z - o.z()) / d.z();
  if (!(s > 0)) return std::nullopt;
  return Vec3<double>(T_base_camera.inverse() * Vec3<double>(o + s * d));
}

/// Stereo at the gaze, as slow as the paper's: a capture every `period_s`, delivered `period_s`
/// later with the capture's timestamp, the point moved along its ray by N(0, sigma).
struct SimStereoDepth {
  const sim::CartesianArm* arm{nullptr};
  double plane_z{0.09};
  double period_s{0.5};
  double sigma{0.0003};
  Rng rng{3};
  // A plain point and a flag rather than an optional: GCC's -Wmaybe-uninitialized misreads a
  // copied std::optional<GazePoint> under the sanitizer build's -O1.
  gaze::GazePoint pending{};
  bool has_pending{false};
  double ready_at{0.0};
  int delivered{0};

  std::optional<gaze::GazePoint> depth_at(const Vec2<double>& g, double now) noexcept {
    if (has_pending && now >= ready_at) {
      has_pending = false;
      ++delivered;
      return pending;
    }
    if (!has_pending) {
      if (auto p = tissue_point(arm->T_base_tool(), plane_z, g)) {
        const double n = p->norm();
        pending = gaze::GazePoint{now, Vec3<double>(*p * (1.0 + sigma * rng.normal() / n))};
        has_pending = true;
        ready_at = now + period_s;
      }
    }
    return std::nullopt;
  }
};

/// Everything a loop test drives. T_base_tool starts at the identity (camera at the origin,
/// looking along +z); the trocar is 150 mm behind the tip.
struct GazeScene {
  sim::SimClock clock{};
  sim::EyeTracker tracker;
  sim::CartesianArm arm;
  double dt{0.01};

  static sim::CartesianArmConfig arm_config(const sim::SimClock* c) {
    sim::CartesianArmConfig a;
    a.period_s = 0.01;
    a.clock = c;
    return a;
  }
  explicit GazeScene(sim::EyeTracker t)
      : tracker(std::move(t)), arm(*sim::CartesianArm::create(arm_config(&clock))) {}
  GazeScene(const GazeScene&) = delete;
  GazeScene& operator=(const GazeScene&) = delete;

  static gaze::GazeLoopConfig loop_config() {
    gaze::GazeLoopConfig c;
    c.p_base_pivot = Vec3<double>(0, 0, -0.15);
    return c;
  }

  /// Advance the clock and the tracker by one period (call before the loop's step()).
  void tick() {
    (void)clock.advance(dt);
    tracker.advance(dt);
  }
};

/// Rotation angle between two poses' orientations (rad).
inline double angle_between(const Pose3d& a, const Pose3d& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle();
}

}  // namespace trocar::test
