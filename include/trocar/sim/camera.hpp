// Simulated pinhole camera with radial distortion (k1, k2), z_p [u v 1]^T = A [x y z]^T as in
// Krupa 2003 eq. (15) (x right, y down, z forward; pixel centres at integers), and progressive
// mono/colour and stereo cameras built on it (hw::ProgressiveCamera, hw::StereoCamera).
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <utility>

#include "trocar/core/image.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/hw/camera.hpp"
#include "trocar/hw/types.hpp"
#include "trocar/sim/clock.hpp"

namespace trocar::sim {

/// Intrinsic parameters (hw::Intrinsics): focal lengths and principal point in pixels, skew,
/// radial distortion on normalised coordinates (x_d = x (1 + k1 r^2 + k2 r^4)) and the image size.
template <Scalar S>
using Intrinsics = hw::Intrinsics<S>;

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

/// A simulated progressive camera (hw::ProgressiveCamera), mono or colour: each grab() draws up
/// to kMaxPoints world points as filled squares of half-size `spot_half_px` on a uniform
/// background, stamped with the SimClock it was given (or frame_period_s * sequence without one).
/// The image is allocated at construction; grab() allocates nothing.
template <hw::CameraPixel Pixel>
class ProgressiveCamera {
 public:
  using pixel_type = Pixel;
  static constexpr std::size_t kMaxPoints = 32;

  ProgressiveCamera(const PinholeCamera<double>& camera, const SimClock* clock = nullptr,
                    double frame_period_s = 0.04)
      : camera_(camera), clock_(clock), period_(frame_period_s), image_(camera.width(), camera.height()) {}

  Result<hw::Frame<Pixel>> grab() noexcept {
    if (fault_) return fail(Errc::kDeviceError, "ProgressiveCamera: device fault");
    ImageView<Pixel> v = image_.view();
    for (int y = 0; y < v.height(); ++y) {
      Pixel* row = v.row(y);
      for (int x = 0; x < v.width(); ++x) row[x] = background;
    }
    for (std::size_t k = 0; k < n_points_; ++k) {
      const Vec3<double> p = points_.col(static_cast<Eigen::Index>(k));
      const auto uv = camera_.project(p);
      if (!uv) continue;
      const int u0 = static_cast<int>(std::lround(uv->x())), v0 = static_cast<int>(std::lround(uv->y()));
      for (int y = std::max(0, v0 - spot_half_px); y <= std::min(v.height() - 1, v0 + spot_half_px); ++y)
        for (int x = std::max(0, u0 - spot_half_px); x <= std::min(v.width() - 1, u0 + spot_half_px); ++x)
          v.row(y)[x] = spot;
    }
    hw::Frame<Pixel> f;
    f.image = image_.cview();
    f.timestamp_s = clock_ != nullptr ? clock_->now() : period_ * static_cast<double>(sequence_);
    f.sequence = sequence_++;
    return f;
  }
  [[nodiscard]] const hw::Intrinsics<double>& intrinsics() const noexcept { return camera_.intrinsics(); }

  /// The world points to draw (at most kMaxPoints; the rest are ignored).
  void set_points(const Vec3<double>* p_world, std::size_t n) noexcept {
    n_points_ = std::min(n, kMaxPoints);
    for (std::size_t k = 0; k < n_points_; ++k) points_.col(static_cast<Eigen::Index>(k)) = p_world[k];
  }
  [[nodiscard]] PinholeCamera<double>& camera() noexcept { return camera_; }
  [[nodiscard]] const PinholeCamera<double>& camera() const noexcept { return camera_; }
  /// Inject (true) or clear a device fault: grab() fails with kDeviceError while set.
  void set_fault(bool fault) noexcept { fault_ = fault; }

  Pixel background{};  ///< background value
  Pixel spot{};        ///< value of the drawn points
  int spot_half_px{1};

 private:
  PinholeCamera<double> camera_;
  const SimClock* clock_;
  double period_;
  Image<Pixel> image_;
  Eigen::Matrix<double, 3, static_cast<int>(kMaxPoints)> points_{
      Eigen::Matrix<double, 3, static_cast<int>(kMaxPoints)>::Zero()};
  std::size_t n_points_{0};
  std::uint64_t sequence_{0};
  bool fault_{false};
};

/// A simulated stereo pair (hw::StereoCamera): two ProgressiveCameras exposed together, the right
/// one at T_left_right from the left. Moving the rig moves both (set_pose of the left camera).
template <hw::CameraPixel Pixel>
class StereoPair {
 public:
  using pixel_type = Pixel;

  /// Checked construction: both intrinsics valid, T_left_right and T_world_left finite.
  [[nodiscard]] static Result<StereoPair> create(const hw::StereoCalibration& calib,
                                                 const Pose3d& T_world_left, const SimClock* clock = nullptr,
                                                 double frame_period_s = 0.04) {
    if (!calib.T_left_right.matrix().allFinite())
      return fail(Errc::kNotFinite, "StereoPair: non-finite T_left_right");
    auto left = PinholeCamera<double>::create(calib.left, T_world_left);
    if (!left) return left.error();
    auto right = PinholeCamera<double>::create(calib.right, T_world_left * calib.T_left_right);
    if (!right) return right.error();
    return StereoPair(calib, ProgressiveCamera<Pixel>(*left, clock, frame_period_s),
                      ProgressiveCamera<Pixel>(*right, clock, frame_period_s));
  }

  Result<hw::StereoFrame<Pixel>> grab() noexcept {
    hw::StereoFrame<Pixel> f;
    auto l = left_.grab();
    if (!l) return l.error();
    auto r = right_.grab();
    if (!r) return r.error();
    f.left = *l;
    f.right = *r;
    return f;
  }
  [[nodiscard]] const hw::StereoCalibration& calibration() const noexcept { return calib_; }
  /// Draw the same world points in both cameras.
  void set_points(const Vec3<double>* p_world, std::size_t n) noexcept {
    left_.set_points(p_world, n);
    right_.set_points(p_world, n);
  }
  void set_pose(const Pose3d& T_world_left) {
    left_.camera().set_pose(T_world_left);
    right_.camera().set_pose(T_world_left * calib_.T_left_right);
  }
  [[nodiscard]] ProgressiveCamera<Pixel>& left() noexcept { return left_; }
  [[nodiscard]] ProgressiveCamera<Pixel>& right() noexcept { return right_; }

 private:
  StereoPair(const hw::StereoCalibration& c, ProgressiveCamera<Pixel> l, ProgressiveCamera<Pixel> r)
      : calib_(c), left_(std::move(l)), right_(std::move(r)) {}
  hw::StereoCalibration calib_;
  ProgressiveCamera<Pixel> left_;
  ProgressiveCamera<Pixel> right_;
};

static_assert(hw::ProgressiveCamera<ProgressiveCamera<std::uint8_t>>);
static_assert(hw::ProgressiveCamera<ProgressiveCamera<hw::Rgb8>>);
static_assert(hw::StereoCamera<StereoPair<std::uint8_t>>);

}  // namespace trocar::sim
