// The instrument model of Agustinos 2014 §III.A: a cylinder of known radius through a known
// insertion point, and its image under a pinhole camera: the projected 2-D axis (clipped to the
// image) and the two silhouette lines (the borders). noexcept, allocation-free.
#pragma once

#include <algorithm>
#include <cmath>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/types.hpp"

namespace trocar::vision {

/// An image line a u + b v + c = 0 with (a, b) a unit normal.
template <Scalar S>
struct ImageLine {
  Vec3<S> l{S(0), S(1), S(0)};
  [[nodiscard]] S distance(const Vec2<S>& p) const noexcept { return l.x() * p.x() + l.y() * p.y() + l.z(); }
  [[nodiscard]] Vec2<S> normal() const noexcept { return Vec2<S>(l.x(), l.y()); }
  /// Foot of the perpendicular from p.
  [[nodiscard]] Vec2<S> foot(const Vec2<S>& p) const noexcept { return p - distance(p) * normal(); }
};

/// A pinhole camera without distortion, as the tracker uses it (pixels; x right, y down, z ahead).
template <Scalar S>
struct PinholeModel {
  S fx{800}, fy{800}, cx{359.5}, cy{239.5}, skew{0};
  int width{720}, height{480};

  /// From hw::Intrinsics; kInvalidArgument when the focal lengths are not positive, the size is
  /// empty or the intrinsics are distorted (the tracker expects undistorted images).
  [[nodiscard]] static Result<PinholeModel> create(const hw::Intrinsics<double>& k) noexcept {
    if (!(k.fx > 0.0) || !(k.fy > 0.0) || !std::isfinite(k.fx) || !std::isfinite(k.fy))
      return fail(Errc::kInvalidArgument, "PinholeModel: focal lengths must be positive and finite");
    if (k.width < 8 || k.height < 8)
      return fail(Errc::kInvalidArgument, "PinholeModel: image smaller than 8 px");
    if (!std::isfinite(k.cx) || !std::isfinite(k.cy) || !std::isfinite(k.skew))
      return fail(Errc::kNotFinite, "PinholeModel: non-finite intrinsics");
    if (k.distorted())
      return fail(Errc::kInvalidArgument, "PinholeModel: undistort the image first (k1, k2 != 0)");
    PinholeModel m;
    m.fx = S(k.fx);
    m.fy = S(k.fy);
    m.cx = S(k.cx);
    m.cy = S(k.cy);
    m.skew = S(k.skew);
    m.width = k.width;
    m.height = k.height;
    return m;
  }
  [[nodiscard]] Vec2<S> project(const Vec3<S>& p) const noexcept {
    const S x = p.x() / p.z(), y = p.y() / p.z();
    return Vec2<S>(fx * x + skew * y + cx, fy * y + cy);
  }
  /// Ray direction (not normalised, z = 1) through a pixel.
  [[nodiscard]] Vec3<S> ray(const Vec2<S>& uv) const noexcept {
    const S y = (uv.y() - cy) / fy;
    return Vec3<S>((uv.x() - cx - skew * y) / fx, y, S(1));
  }
  /// The image line of the plane through the optical centre with normal n (camera frame):
  /// l = A^-T n, normalised; false when the plane is (nearly) the image plane's parallel.
  [[nodiscard]] bool line_of_plane(const Vec3<S>& n, ImageLine<S>& out) const noexcept {
    // A^-T n for A = [fx skew cx; 0 fy cy; 0 0 1].
    const S a = n.x() / fx;
    const S b = (n.y() - skew * a) / fy;
    const S c = n.z() - cx * a - cy * b;
    const S h = std::sqrt(a * a + b * b);
    if (!(h > S(1e-12))) return false;
    out.l = Vec3<S>(a / h, b / h, c / h);
    return true;
  }
};

/// The image of one instrument pose: the 2-D axis from where it enters the image (`entry`)
/// towards its far end (`exit`), its unit direction, and the two borders.
template <Scalar S>
struct CylinderImage {
  Vec2<S> entry{Vec2<S>::Zero()};  ///< first image point of the axis, on the insertion side
  Vec2<S> exit{Vec2<S>::Zero()};   ///< last image point of the axis, on the far side
  Vec2<S> direction{S(1), S(0)};   ///< unit, entry towards exit
  ImageLine<S> axis{};
  ImageLine<S> border[2]{};  ///< silhouette lines
  S half_width_px{0};        ///< half the distance between the borders at the entry point
  [[nodiscard]] S length() const noexcept { return (exit - entry).norm(); }
};

/// Clips the segment a-b to [lo, hi] (Liang-Barsky); false when nothing is left.
template <Scalar S>
[[nodiscard]] bool clip_segment(Vec2<S>& a, Vec2<S>& b, const Vec2<S>& lo, const Vec2<S>& hi) noexcept {
  S t0 = S(0), t1 = S(1);
  const Vec2<S> d = b - a;
  for (int k = 0; k < 2; ++k) {
    const S p[2] = {-d(k), d(k)};
    const S q[2] = {a(k) - lo(k), hi(k) - a(k)};
    for (int j = 0; j < 2; ++j) {
      if (p[j] == S(0)) {
        if (q[j] < S(0)) return false;
      } else {
        const S r = q[j] / p[j];
        if (p[j] < S(0))
          t0 = std::max(t0, r);
        else
          t1 = std::min(t1, r);
      }
    }
  }
  if (!(t0 < t1)) return false;
  const Vec2<S> a0 = a;
  a = a0 + t0 * d;
  b = a0 + t1 * d;
  return true;
}

/// Image of the cylinder of radius r whose axis runs from p (insertion point, camera frame) along
/// the unit d for `length` metres. kNotVisible when the axis misses the image or lies behind the
/// camera; kDegenerate when the optical centre is inside the cylinder or the axis points at it.
/// With `to_border` the 2-D axis runs on from the entry to the image border (the tracker's use:
/// the image pins the axis' line better than the 3-D direction's vanishing point).
template <Scalar S>
[[nodiscard]] Result<CylinderImage<S>> project_cylinder(const PinholeModel<S>& cam, const Vec3<S>& p,
                                                        const Vec3<S>& d, S r, S length,
                                                        bool to_border = false) noexcept {
  const S z_near = S(1e-3);
  Vec3<S> a3 = p, b3 = p + length * d;
  if (a3.z() < z_near && b3.z() < z_near)
    return fail(Errc::kNotVisible, "project_cylinder: behind the camera");
  if (a3.z() < z_near) a3 = a3 + (z_near - a3.z()) / (b3.z() - a3.z()) * (b3 - a3);
  if (b3.z() < z_near) b3 = b3 + (z_near - b3.z()) / (a3.z() - b3.z()) * (a3 - b3);
  CylinderImage<S> ci;
  ci.entry = cam.project(a3);
  ci.exit = cam.project(b3);
  if (!clip_segment<S>(ci.entry, ci.exit, Vec2<S>(S(1), S(1)), Vec2<S>(S(cam.width - 2), S(cam.height - 2))))
    return fail(Errc::kNotVisible, "project_cylinder: the axis misses the image");
  const S len = (ci.exit - ci.entry).norm();
  if (!(len > S(1))) return fail(Errc::kNotVisible, "project_cylinder: less than a pixel of axis in view");
  ci.direction = (ci.exit - ci.entry) / len;
  if (to_border) {
    Vec2<S> far = ci.entry + S(4) * S(cam.width + cam.height) * ci.direction;
    Vec2<S> start = ci.entry;
    if (clip_segment<S>(start, far, Vec2<S>(S(1), S(1)), Vec2<S>(S(cam.width - 2), S(cam.height - 2))))
      ci.exit = far;
  }
  // Silhouette: F is the axis point nearest the optical centre, D its distance; the tangent planes
  // through the centre touch the cylinder at F + r (cos a u + sin a v), cos a = r / D.
  const Vec3<S> F = p - p.dot(d) * d;
  const S D = F.norm();
  if (!(D > r * S(1.0001)))
    return fail(Errc::kDegenerate, "project_cylinder: the camera is inside the cylinder");
  const Vec3<S> u = -F / D;
  const Vec3<S> v = d.cross(u);
  const S ca = r / D, sa = std::sqrt(std::max(S(0), S(1) - ca * ca));
  if (!cam.line_of_plane(p.cross(d), ci.axis))
    return fail(Errc::kDegenerate, "project_cylinder: the axis points at the camera");
  for (int k = 0; k < 2; ++k) {
    const Vec3<S> g = F + r * (ca * u + (k == 0 ? sa : -sa) * v);
    if (!cam.line_of_plane(g.cross(d), ci.border[k]))
      return fail(Errc::kDegenerate, "project_cylinder: a border points at the camera");
  }
  ci.half_width_px =
      S(0.5) * (std::abs(ci.border[0].distance(ci.entry)) + std::abs(ci.border[1].distance(ci.entry)));
  return ci;
}

}  // namespace trocar::vision
