// Ground-truth laparoscopy scenes for the geometry tests: a camera, an organ plane, an incision
// point O_Q, a tool axis through it with three LEDs P1, P2, P3, and the laser spot P where the
// axis meets the organ. Built from the simulator's camera and organ, independently of trocar's
// geometry code.
#pragma once

#include <cstddef>
#include <limits>
#include <optional>
#include <random>
#include <trocar/core/lie.hpp>
#include <trocar/geometry/cross_ratio.hpp>
#include <trocar/sim/camera.hpp>
#include <trocar/sim/organ.hpp>
#include <vector>

namespace trocar::test {

struct ToolScene {
  sim::PinholeCamera<double> camera = *sim::PinholeCamera<double>::create(sim::pal_intrinsics<double>(1.0));
  sim::Organ<double> organ = *sim::Organ<double>::plane(Vec3<double>::Zero(), Vec3<double>::UnitZ());
  Vec3<double> oq{Vec3<double>::Zero()};        ///< incision point (world)
  Mat3<double> R_WL{Mat3<double>::Identity()};  ///< tool frame: z_L from O_Q towards the organ
  double d{0};                                  ///< |O_Q P|
  double d0{0};                                 ///< |P1 P|
  double p1p2{0.010};
  double p1p3{0.020};

  [[nodiscard]] Vec3<double> axis() const { return R_WL.col(2); }
  [[nodiscard]] Vec3<double> spot() const { return oq + d * axis(); }
  [[nodiscard]] Vec3<double> led(int i) const {
    const double off[3] = {0.0, p1p2, p1p3};
    return spot() - (d0 + off[i]) * axis();
  }
  [[nodiscard]] double d2() const { return d - d0; }
  [[nodiscard]] geometry::LedSpacing<double> spacing() const {
    return *geometry::LedSpacing<double>::create(p1p2, p1p3);
  }
  [[nodiscard]] geometry::AxisImage<double> image() const {
    geometry::AxisImage<double> im;
    im.spot = *camera.project(spot());
    im.led1 = *camera.project(led(0));
    im.led2 = *camera.project(led(1));
    im.led3 = *camera.project(led(2));
    return im;
  }
  /// The tool rotated about the incision point so that it points at `target` (world).
  void aim(const Vec3<double>& target) {
    const Vec3<double> z = (target - oq).normalized();
    Vec3<double> x = Vec3<double>::UnitX() - z * z.x();
    if (x.norm() < 1e-6) x = Vec3<double>::UnitY() - z * z.y();
    x.normalize();
    R_WL.col(0) = x;
    R_WL.col(1) = z.cross(x);
    R_WL.col(2) = z;
    d = organ.intersect(oq, z)->t;
  }
  /// True when the spot and the LEDs are in front of the camera and inside the image.
  [[nodiscard]] bool visible(double margin = 10.0) const {
    const Vec3<double> pts[4] = {spot(), led(0), led(1), led(2)};
    for (const auto& p : pts) {
      const auto uv = camera.project(p);
      if (!uv || !camera.in_image(*uv, margin)) return false;
    }
    return true;
  }
};

/// A random scene: camera 6-14 cm above the organ plane z = 0 looking near the origin, incision
/// point 15-25 cm from the organ, a spot within 3 cm of the origin, d0 in [15, 60] mm. The LEDs
/// and the spot are visible and separated by at least `min_gap_px` in the image.
inline ToolScene random_scene(std::mt19937& rng, double min_gap_px = 4.0) {
  std::uniform_real_distribution<double> u(-1.0, 1.0), un(0.0, 1.0);
  for (;;) {
    ToolScene s;
    const Vec3<double> eye(0.03 * u(rng), -0.04 + 0.02 * u(rng), 0.06 + 0.08 * un(rng));
    const Vec3<double> look(0.01 * u(rng), 0.01 * u(rng), 0.0);
    s.camera.set_pose(sim::look_at<double>(eye, look));
    const double az = 3.14159 * u(rng);
    const double r = 0.08 + 0.08 * un(rng);
    s.oq = Vec3<double>(r * std::cos(az), r * std::sin(az), 0.15 + 0.1 * un(rng));
    s.aim(Vec3<double>(0.03 * u(rng), 0.03 * u(rng), 0.0));
    s.d0 = 0.015 + 0.045 * un(rng);
    if (s.d2() < s.p1p3 + 0.02 || !s.visible()) continue;
    const auto im = s.image();
    if ((im.spot - im.led1).norm() < min_gap_px || (im.led1 - im.led2).norm() < min_gap_px ||
        (im.led2 - im.led3).norm() < min_gap_px)
      continue;
    return s;
  }
}

/// The images of the tool of `s` pivoted about its incision point to aim at random organ points
/// (x and y uniform in [-reach, reach], z = 0), keeping the poses visible with `margin` pixels:
/// `want` of them, or fewer when `tries` aims run out first. Two draws from `rng` per aim.
inline std::vector<geometry::AxisImage<double>> pivoted_images(const ToolScene& s, std::mt19937& rng,
                                                               double reach, double margin, std::size_t want,
                                                               int tries = std::numeric_limits<int>::max()) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<geometry::AxisImage<double>> out;
  ToolScene moved = s;
  for (int k = 0; k < tries && out.size() < want; ++k) {
    moved.aim(Vec3<double>(reach * u(rng), reach * u(rng), 0.0));
    if (moved.visible(margin)) out.push_back(moved.image());
  }
  return out;
}

}  // namespace trocar::test
