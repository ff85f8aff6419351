// Simulated pinhole camera with optional radial distortion (k1, k2), used as ground truth by
// tests, examples and benchmarks. Camera frame: x right, y down, z forward (u right, v down,
// pixel centres at integers). z_p [u v 1]^T = A [x y z]^T as in Krupa 2003 eq. (15).
#pragma once

#include <cmath>

#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::sim {

/// Intrinsic parameters: focal lengths and principal point in pixels, skew, radial distortion
/// on normalised coordinates (x_d = x (1 + k1 r^2 + k2 r^4)) and the image size.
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

/// PAL (768 x 572) intrinsics for a horizontal field of view `hfov` (radians), square pixels.
template <Scalar S>
[[nodiscard]] Intrinsics<S> pal_intrinsics(S hfov = S(1.0)) {
  Intrinsics<S> k;
  k.width = 768;
  k.height = 572;
  k.fx = k.fy = S(0.5) * S(k.width) / std::tan(S(0.5) * hfov);
  k.cx = S(0.5) * S(k.width - 1);
  k.cy = S(0.5) * S(k.height - 1);
  return k;
}

/// Intrinsics of the given size and horizontal field of view (radians), square pixels.
template <Scalar S>
[[nodiscard]] Intrinsics<S> make_intrinsics(int width, int height, S hfov) {
  Intrinsics<S> k;
  k.width = width;
  k.height = height;
  k.fx = k.fy = S(0.5) * S(width) / std::tan(S(0.5) * hfov);
  k.cx = S(0.5) * S(width - 1);
  k.cy = S(0.5) * S(height - 1);
  return k;
}

/// A posed pinhole camera. T_world_cam maps camera-frame points into the world frame.
template <Scalar S>
class PinholeCamera {
 public:
  /// Checked construction: positive focal lengths, a non-empty image, finite parameters.
  [[nodiscard]] static Result<PinholeCamera> create(const Intrinsics<S>& k,
                                                    const Pose3<S>& T_world_cam = Pose3<S>::Identity()) {
    if (!(k.fx > S(0)) || !(k.fy > S(0)))
      return fail(Errc::kInvalidArgument, "PinholeCamera: focal lengths must be positive");
    if (k.width <= 0 || k.height <= 0) return fail(Errc::kInvalidArgument, "PinholeCamera: empty image size");
    if (!std::isfinite(k.cx) || !std::isfinite(k.cy) || !std::isfinite(k.skew) || !std::isfinite(k.k1) ||
        !std::isfinite(k.k2))
      return fail(Errc::kNotFinite, "PinholeCamera: non-finite intrinsics");
    if (!T_world_cam.matrix().allFinite()) return fail(Errc::kNotFinite, "PinholeCamera: non-finite pose");
    PinholeCamera c;
    c.k_ = k;
    c.T_world_cam_ = T_world_cam;
    c.T_cam_world_ = T_world_cam.inverse();
    return c;
  }

  [[nodiscard]] const Intrinsics<S>& intrinsics() const noexcept { return k_; }
  [[nodiscard]] Mat3<S> A() const { return k_.A(); }
  [[nodiscard]] int width() const noexcept { return k_.width; }
  [[nodiscard]] int height() const noexcept { return k_.height; }
  [[nodiscard]] const Pose3<S>& T_world_cam() const noexcept { return T_world_cam_; }
  [[nodiscard]] const Pose3<S>& T_cam_world() const noexcept { return T_cam_world_; }
  void set_pose(const Pose3<S>& T_world_cam) {
    T_world_cam_ = T_world_cam;
    T_cam_world_ = T_world_cam.inverse();
  }

  /// Pixel of a point given in the camera frame; kNotVisible when it is not in front (z <= 0).
  [[nodiscard]] Result<Vec2<S>> project_camera(const Vec3<S>& p_cam) const noexcept {
    if (!(p_cam.z() > S(1e-9))) return fail(Errc::kNotVisible, "PinholeCamera: point behind the camera");
    return project_normalised(Vec2<S>(p_cam.x() / p_cam.z(), p_cam.y() / p_cam.z()));
  }
  /// Pixel of a world point.
  [[nodiscard]] Result<Vec2<S>> project(const Vec3<S>& p_world) const noexcept {
    return project_camera(T_cam_world_ * p_world);
  }
  /// Pixel of normalised image coordinates (x/z, y/z), distortion applied.
  [[nodiscard]] Vec2<S> project_normalised(const Vec2<S>& xy) const noexcept {
    const S r2 = xy.squaredNorm();
    const S f = S(1) + k_.k1 * r2 + k_.k2 * r2 * r2;
    const S xd = xy.x() * f, yd = xy.y() * f;
    return Vec2<S>(k_.fx * xd + k_.skew * yd + k_.cx, k_.fy * yd + k_.cy);
  }
  /// Normalised undistorted coordinates of a pixel (inverse of project_normalised).
  [[nodiscard]] Vec2<S> normalise(const Vec2<S>& uv) const noexcept {
    const S yd = (uv.y() - k_.cy) / k_.fy;
    const S xd = (uv.x() - k_.cx - k_.skew * yd) / k_.fx;
    if (!k_.distorted()) return Vec2<S>(xd, yd);
    Vec2<S> xy(xd, yd);
    for (int i = 0; i < 20; ++i) {  // fixed-point iteration; converges for moderate distortion
      const S r2 = xy.squaredNorm();
      const S f = S(1) + k_.k1 * r2 + k_.k2 * r2 * r2;
      xy = Vec2<S>(xd / f, yd / f);
    }
    return xy;
  }
  /// Unit ray through a pixel, in the camera frame.
  [[nodiscard]] Vec3<S> ray_camera(const Vec2<S>& uv) const noexcept {
    const Vec2<S> xy = normalise(uv);
    return Vec3<S>(xy.x(), xy.y(), S(1)).normalized();
  }
  /// Unit ray through a pixel, in the world frame (starting at the optical centre).
  [[nodiscard]] Vec3<S> ray_world(const Vec2<S>& uv) const noexcept {
    return T_world_cam_.linear() * ray_camera(uv);
  }
  [[nodiscard]] Vec3<S> centre_world() const noexcept { return T_world_cam_.translation(); }

  /// True when a pixel lies inside the image with the given margin (pixels).
  [[nodiscard]] bool in_image(const Vec2<S>& uv, S margin = S(0)) const noexcept {
    return uv.x() >= -S(0.5) + margin && uv.y() >= -S(0.5) + margin &&
           uv.x() <= S(k_.width) - S(0.5) - margin && uv.y() <= S(k_.height) - S(0.5) - margin;
  }

 private:
  PinholeCamera() = default;
  Intrinsics<S> k_{};
  Pose3<S> T_world_cam_{Pose3<S>::Identity()};
  Pose3<S> T_cam_world_{Pose3<S>::Identity()};
};

/// A camera pose looking from `eye` towards `target`, with image-down roughly along `down`.
template <Scalar S>
[[nodiscard]] Pose3<S> look_at(const Vec3<S>& eye, const Vec3<S>& target,
                               const Vec3<S>& down = Vec3<S>(0, 1, 0)) {
  const Vec3<S> z = (target - eye).normalized();
  Vec3<S> x = down.cross(z);
  if (x.norm() < S(1e-9)) x = Vec3<S>(0, 0, 1).cross(z);
  x.normalize();
  const Vec3<S> y = z.cross(x);
  Mat3<S> R;
  R.col(0) = x;
  R.col(1) = y;
  R.col(2) = z;
  return se3::make_pose<S>(R, eye);
}

}  // namespace trocar::sim
