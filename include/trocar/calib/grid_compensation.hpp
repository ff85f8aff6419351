// Laser-targeting compensation of Gras 2016 §III: grid corners from laser lines (closest point to
// N 3-D lines), the whole grid rebuilt from its four corners (eq. (5)), and T_error between the
// stereo-triangulated grid and the laser-measured one (SVD registration).
#pragma once

#include <array>
#include <cstddef>
#include <span>
#include <vector>

#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/geometry/lines3d.hpp"
#include "trocar/geometry/registration.hpp"

namespace trocar::calib {

/// The grid frame of eq. (5): centre P_c and full-side vectors V_x, V_y.
template <Scalar S>
struct GridFrame {
  Vec3<S> centre = Vec3<S>::Zero();
  Vec3<S> vx = Vec3<S>::UnitX();
  Vec3<S> vy = Vec3<S>::UnitY();

  /// The grid point at normalised coordinates (u, v) in [0, 1]²: corner 1 is (0, 0), 2 is (0, 1),
  /// 3 is (1, 1), 4 is (1, 0).
  [[nodiscard]] Vec3<S> at(const Vec2<S>& uv) const noexcept {
    return centre + (uv.x() - S(0.5)) * vx + (uv.y() - S(0.5)) * vy;
  }
};

/// Gras 2016 eq. (5): P_c the mean of the corners, V_i = P_i - P_c,
/// V_x = (V_3 + V_4 - V_1 - V_2) / 2, V_y = (V_3 + V_2 - V_1 - V_4) / 2 (spreads the corners' errors).
template <Scalar S>
[[nodiscard]] Result<GridFrame<S>> grid_from_corners(const std::array<Vec3<S>, 4>& corners) noexcept {
  GridFrame<S> g;
  g.centre = Vec3<S>::Zero();
  for (const Vec3<S>& p : corners) {
    if (!p.allFinite()) return fail(Errc::kNotFinite, "grid_from_corners: non-finite corner");
    g.centre += p / S(4);
  }
  const Vec3<S> v1 = corners[0] - g.centre, v2 = corners[1] - g.centre, v3 = corners[2] - g.centre,
                v4 = corners[3] - g.centre;
  g.vx = (v3 + v4 - v1 - v2) / S(2);
  g.vy = (v3 + v2 - v1 - v4) / S(2);
  if (!(g.vx.cross(g.vy).norm() > S(1e-12) * (g.vx.squaredNorm() + g.vy.squaredNorm())))
    return fail(Errc::kDegenerate, "grid_from_corners: the corners are collinear or out of order");
  return g;
}

/// The compensation: corners from the laser lines aimed at each, the grid from eq. (5), and
/// T_error with p_laser ≈ T_error p_stereo over the grid points (apply T_error to a stereo
/// target before aiming the laser at it).
template <Scalar S>
struct LaserCompensation {
  Pose3<S> T_error = Pose3<S>::Identity();
  GridFrame<S> grid;
  std::array<geometry::LinesPoint<S>, 4> corners{};  ///< each with its rms distance and condition
  S rms{S(0)};  ///< RMS distance between T_error p_stereo and the rebuilt grid, m
};

template <Scalar S>
[[nodiscard]] Result<LaserCompensation<S>> compensate_laser_targeting(
    const std::array<std::span<const geometry::Line3<S>>, 4>& corner_lines, std::span<const Vec2<S>> grid_uv,
    std::span<const Vec3<S>> p_stereo) {
  if (grid_uv.size() != p_stereo.size())
    return fail(Errc::kInvalidArgument,
                "compensate_laser_targeting: one stereo point per grid point is needed");
  LaserCompensation<S> out;
  std::array<Vec3<S>, 4> corners;
  for (std::size_t k = 0; k < 4; ++k) {
    auto c = geometry::closest_point_to_lines<S>(corner_lines[k]);
    if (!c) return c.error();
    out.corners[k] = *c;
    corners[k] = c->point;
  }
  auto g = grid_from_corners<S>(corners);
  if (!g) return g.error();
  out.grid = *g;
  std::vector<Vec3<S>> p_laser(grid_uv.size());
  for (std::size_t i = 0; i < grid_uv.size(); ++i) p_laser[i] = g->at(grid_uv[i]);
  auto reg = geometry::register_points<S>(p_laser, p_stereo);
  if (!reg) return reg.error();
  out.T_error = reg->T_a_b;
  out.rms = reg->rms;
  return out;
}

}  // namespace trocar::calib
