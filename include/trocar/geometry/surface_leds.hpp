// Metric depth d0 for LEDs on the instrument's surface (Krupa 2003 §IV.A: "CMS LEDs attached on the
// instrument"), with a calibrated camera: the 3-D LED line from three image rays and the LED spacing,
// the axis point on the organ where the spot ray meets the shaft cylinder about it, and d0 along it.
#pragma once

#include <cmath>
#include <span>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/geometry/line.hpp"
#include "trocar/hw/types.hpp"

namespace trocar::geometry {

/// What the metric model knows beyond the paper's uncalibrated one (see docs/geometry.md).
template <Scalar S>
struct SurfaceLedModel {
  hw::Intrinsics<S> camera{};  ///< intrinsics of the image the LED and spot centres come from
  S radius{S(0.0025)};         ///< distance of the LED centres from the tool axis, m (>= 0)
  S max_miss_px{S(4)};         ///< largest accepted miss of the spot ray past the cylinder, px
};

/// Image tolerances of the LED line (the same meaning and defaults as in DepthOptions).
template <Scalar S>
struct SurfaceLedTolerances {
  S max_line_distance{S(4)};  ///< largest distance of an LED from the fitted LED line, px
  S min_separation{S(0.5)};   ///< two LED images closer than this along the line coincide, px
  S max_depth{S(1)};          ///< depths beyond this are refused, m
};

/// The three LEDs in the camera frame (x right, y down, z forward), metres.
template <Scalar S>
struct LedLine3 {
  Vec3<S> led1{Vec3<S>::Zero()};
  Vec3<S> led2{Vec3<S>::Zero()};
  Vec3<S> led3{Vec3<S>::Zero()};
  Vec3<S> direction{Vec3<S>::UnitZ()};  ///< unit, from P3 towards P1 (towards the organ)
  S residual_px{S(0)};                  ///< largest distance of an LED image from the fitted line, px
};

/// The metric depth and its quality.
template <Scalar S>
struct SurfaceLedDepth {
  S d0{S(0)};                           ///< axial distance from LED 1's foot on the axis to S, m
  Vec3<S> axis_point{Vec3<S>::Zero()};  ///< S: the axis point on the organ, camera frame, m
  LedLine3<S> leds{};                   ///< the reconstructed LED line
  S miss{S(0)};                         ///< distance by which the spot ray passes outside the cylinder, m
  S miss_px{S(0)};                      ///< the same in pixels at S's depth
  /// |cos| of the angle between the spot ray and the cylinder's normal at S: 1 head-on, 0 tangent
  /// (d0 then reacts strongly to pixel noise across the LED line).
  S incidence{S(0)};
};

/// First-order uncertainty of the metric d0 from independent isotropic pixel noise.
template <Scalar S>
struct SurfaceLedUncertainty {
  S d0{S(0)};     ///< the depth at the given points, m
  S sigma{S(0)};  ///< standard deviation of d0, m
  /// d d0 / d(image coordinates), ordered (p_u, p_v, p1_u, p1_v, p2_u, p2_v, p3_u, p3_v), m/px.
  Eigen::Matrix<S, 8, 1> gradient{Eigen::Matrix<S, 8, 1>::Zero()};
};

namespace detail {

template <Scalar S>
[[nodiscard]] Status check_intrinsics(const hw::Intrinsics<S>& k) noexcept {
  using std::isfinite;
  if (!isfinite(k.fx) || !isfinite(k.fy) || !isfinite(k.cx) || !isfinite(k.cy) || !isfinite(k.skew) ||
      !isfinite(k.k1) || !isfinite(k.k2))
    return fail(Errc::kNotFinite, "surface LEDs: non-finite intrinsics");
  if (!(k.fx > S(0)) || !(k.fy > S(0)))
    return fail(Errc::kInvalidArgument, "surface LEDs: focal lengths must be positive");
  return ok();
}

/// A pixel with the radial distortion removed, as the pinhole part of k would image it.
template <Scalar S>
[[nodiscard]] Result<Vec2<S>> undistorted_pixel(const hw::Intrinsics<S>& k, const Vec2<S>& uv) noexcept {
  if (!uv.allFinite()) return fail(Errc::kNotFinite, "surface LEDs: non-finite image point");
  if (!k.distorted()) return uv;
  const S yd = (uv.y() - k.cy) / k.fy;
  const S xd = (uv.x() - k.cx - k.skew * yd) / k.fx;
  Vec2<S> xy(xd, yd);
  for (int i = 0; i < 50; ++i) {  // fixed point of x = x_d / (1 + k1 r^2 + k2 r^4)
    const S r2 = xy.squaredNorm();
    xy = Vec2<S>(xd, yd) / (S(1) + k.k1 * r2 + k.k2 * r2 * r2);
  }
  const S r2 = xy.squaredNorm();
  const S f = S(1) + k.k1 * r2 + k.k2 * r2 * r2;
  if (!xy.allFinite() ||
      !(std::abs(xy.x() * f - xd) * k.fx < S(1e-6) && std::abs(xy.y() * f - yd) * k.fy < S(1e-6)))
    return fail(Errc::kNotConverged, "surface LEDs: the distortion cannot be inverted at this pixel");
  return Vec2<S>(k.fx * xy.x() + k.skew * xy.y() + k.cx, k.fy * xy.y() + k.cy);
}

/// The ray (x, y, 1) of an undistorted pixel.
template <Scalar S>
[[nodiscard]] Vec3<S> pinhole_ray(const hw::Intrinsics<S>& k, const Vec2<S>& uv) noexcept {
  const S y = (uv.y() - k.cy) / k.fy;
  return Vec3<S>((uv.x() - k.cx - k.skew * y) / k.fx, y, S(1));
}

}  // namespace detail

/// The 3-D LED line from the LED image centres (px, p1 nearest the tip) and the spacing
/// |P1P2| < |P1P3| (m). The distortion is removed, a total-least-squares line is fitted to the
/// three points and each is moved to its foot on it, so that their rays are coplanar. With t =
/// |P1P2| / |P1P3|, P2 = (1 - t) P1 + t P3, i.e. (1 - t) l1 r1 - l2 r2 + t l3 r3 = 0 for P_i = l_i r_i:
/// writing r2 = c1 r1 + c3 r3 in the plane gives l1 = c1 / (1 - t), l3 = c3 / t (l2 = 1), and
/// |P1P3| fixes the scale. This is the projective map of the cross ratio (eq. (1)) made metric.
/// Errors: kNotFinite; kInvalidArgument for a spacing not 0 < p1p2 < p1p3 or bad intrinsics;
/// kDegenerate for LEDs off their line (tol.max_line_distance), coincident or out of order;
/// kNotVisible when the solution puts an LED behind the camera. noexcept, allocation-free.
template <Scalar S>
[[nodiscard]] Result<LedLine3<S>> reconstruct_led_line(const Vec2<S>& led1, const Vec2<S>& led2,
                                                       const Vec2<S>& led3, S p1p2, S p1p3,
                                                       const hw::Intrinsics<S>& camera,
                                                       const SurfaceLedTolerances<S>& tol = {}) noexcept {
  using std::isfinite;
  TROCAR_TRY(detail::check_intrinsics<S>(camera));
  if (!isfinite(p1p2) || !isfinite(p1p3))
    return fail(Errc::kNotFinite, "reconstruct_led_line: non-finite spacing");
  if (!(p1p2 > S(0)) || !(p1p3 > p1p2))
    return fail(Errc::kInvalidArgument, "reconstruct_led_line: need 0 < |P1P2| < |P1P3|");
  if (!(tol.max_line_distance >= S(0)) || !(tol.min_separation > S(0)) || !(tol.max_depth > S(0)))
    return fail(Errc::kInvalidArgument, "reconstruct_led_line: invalid tolerances");
  Vec2<S> q[3];
  const Vec2<S>* in[3] = {&led1, &led2, &led3};
  for (int i = 0; i < 3; ++i) {
    auto u = detail::undistorted_pixel<S>(camera, *in[i]);
    if (!u) return u.error();
    q[i] = *u;
  }
  auto fit = fit_line<S>(std::span<const Vec2<S>>(q, 3));
  if (!fit) return fail(Errc::kDegenerate, "reconstruct_led_line: the LED images coincide");
  LedLine3<S> out;
  out.residual_px = fit->max_residual;
  if (!(out.residual_px <= tol.max_line_distance))
    return fail(Errc::kDegenerate, "reconstruct_led_line: the LED images are not collinear");
  Vec2<S> e = fit->line.direction();
  if (e.dot(q[2] - q[0]) < S(0)) e = -e;
  S s[3];
  for (int i = 0; i < 3; ++i) s[i] = e.dot(q[i] - fit->centroid);
  if (!(s[1] - s[0] >= tol.min_separation) || !(s[2] - s[1] >= tol.min_separation))
    return fail(Errc::kDegenerate, "reconstruct_led_line: LED images coincide or are out of order");
  Vec3<S> r[3];
  for (int i = 0; i < 3; ++i) r[i] = detail::pinhole_ray<S>(camera, fit->centroid + s[i] * e);
  const Vec3<S> n = r[0].cross(r[2]);
  const S nn = n.squaredNorm();
  if (!(nn > S(0))) return fail(Errc::kDegenerate, "reconstruct_led_line: LED rays coincide");
  const S c1 = r[1].cross(r[2]).dot(n) / nn, c3 = r[0].cross(r[1]).dot(n) / nn;
  const S t = p1p2 / p1p3;
  const S l1 = c1 / (S(1) - t), l3 = c3 / t;
  if (!(l1 > S(0)) || !(l3 > S(0)))
    return fail(Errc::kNotVisible, "reconstruct_led_line: the LED line would be behind the camera");
  const Vec3<S> span = l3 * r[2] - l1 * r[0];
  const S len = span.norm();
  if (!(len > S(0))) return fail(Errc::kDegenerate, "reconstruct_led_line: zero LED span");
  const S k = p1p3 / len;
  out.led1 = k * l1 * r[0];
  out.led2 = k * r[1];
  out.led3 = k * l3 * r[2];
  out.direction = -span / len;
  if (!out.led1.allFinite() || !out.led3.allFinite() || !out.direction.allFinite())
    return fail(Errc::kNotFinite, "reconstruct_led_line: overflow");
  return out;
}

/// S, where the spot ray (pixel `spot`) meets the cylinder of radius model.radius about the LED
/// line, and d0 = (S - P1) . direction, the axial distance from LED 1's foot on the axis to S.
/// Of the two intersections the farther one along the ray is S: an LED is seen only when its
/// outward normal n faces the camera C, n . (C - P1) > 0, and the axis lies at -r n from the LED
/// line, so at S the cylinder's outward normal -n satisfies -n . (S - C) = n . (C - P1) + r > 0:
/// the ray leaves the cylinder there. When noise makes the ray pass outside the cylinder (miss >
/// 0), S is the ray's point closest to the LED line. Errors: kNotFinite; kDegenerate when the miss
/// exceeds model.max_miss_px or S is not beyond P1 (d0 <= 0); kOutOfRange for d0 > max_depth;
/// kNotVisible for S behind the camera. noexcept, allocation-free.
template <Scalar S>
[[nodiscard]] Result<SurfaceLedDepth<S>> axis_point_on_cylinder(const Vec2<S>& spot, const LedLine3<S>& leds,
                                                                const SurfaceLedModel<S>& model,
                                                                S max_depth = S(1)) noexcept {
  using std::isfinite;
  using std::sqrt;
  TROCAR_TRY(detail::check_intrinsics<S>(model.camera));
  if (!isfinite(model.radius) || !isfinite(model.max_miss_px))
    return fail(Errc::kNotFinite, "axis_point_on_cylinder: non-finite model");
  if (!(model.radius >= S(0)) || !(model.max_miss_px >= S(0)))
    return fail(Errc::kInvalidArgument, "axis_point_on_cylinder: radius and max_miss_px must be >= 0");
  auto q = detail::undistorted_pixel<S>(model.camera, spot);
  if (!q) return q.error();
  const Vec3<S> ray = detail::pinhole_ray<S>(model.camera, *q);
  const Vec3<S>& w = leds.direction;
  // Points t ray; their components across the line: t D + E.
  const Vec3<S> D = ray - w * w.dot(ray);
  const Vec3<S> E = -(leds.led1 - w * w.dot(leds.led1));
  const S a = D.squaredNorm(), b = D.dot(E);
  if (!(a > S(0)))
    return fail(Errc::kDegenerate, "axis_point_on_cylinder: the spot ray is along the LED line");
  SurfaceLedDepth<S> out;
  out.leds = leds;
  // b^2 - a (|E|^2 - r^2) = a r^2 - |D x E|^2 (Lagrange's identity), free of the cancellation
  // that would make the ray through the line of a zero radius miss it by rounding.
  const S disc = a * model.radius * model.radius - D.cross(E).squaredNorm();
  S t;
  if (disc >= S(0)) {
    t = (-b + sqrt(disc)) / a;
  } else {
    t = -b / a;
    out.miss = (t * D + E).norm() - model.radius;
  }
  if (!isfinite(t)) return fail(Errc::kNotFinite, "axis_point_on_cylinder: non-finite intersection");
  if (!(t > S(0)))
    return fail(Errc::kNotVisible, "axis_point_on_cylinder: the axis point is behind the camera");
  out.axis_point = t * ray;
  out.miss_px = out.miss * model.camera.fx / out.axis_point.z();
  if (!(out.miss_px <= model.max_miss_px))
    return fail(Errc::kDegenerate, "axis_point_on_cylinder: the spot ray misses the shaft cylinder");
  const Vec3<S> radial = t * D + E;
  const S rn = radial.norm();
  out.incidence = rn > S(0) ? std::abs(radial.dot(ray)) / (rn * ray.norm()) : S(1);
  out.d0 = (out.axis_point - leds.led1).dot(w);
  if (!isfinite(out.d0)) return fail(Errc::kNotFinite, "axis_point_on_cylinder: non-finite depth");
  if (!(out.d0 > S(0)))
    return fail(Errc::kDegenerate, "axis_point_on_cylinder: the spot is not beyond LED 1");
  if (!(out.d0 <= max_depth))
    return fail(Errc::kOutOfRange, "axis_point_on_cylinder: depth beyond max_depth");
  return out;
}

/// The metric d0 from the spot and LED image centres (px): reconstruct_led_line, then
/// axis_point_on_cylinder. Errors of both. With model.radius = 0 it is the paper's model (LEDs on
/// the axis), where it equals eq. (2) without noise. noexcept, allocation-free.
template <Scalar S>
[[nodiscard]] Result<SurfaceLedDepth<S>> surface_led_depth(const Vec2<S>& spot, const Vec2<S>& led1,
                                                           const Vec2<S>& led2, const Vec2<S>& led3, S p1p2,
                                                           S p1p3, const SurfaceLedModel<S>& model,
                                                           const SurfaceLedTolerances<S>& tol = {}) noexcept {
  auto leds = reconstruct_led_line<S>(led1, led2, led3, p1p2, p1p3, model.camera, tol);
  if (!leds) return leds.error();
  return axis_point_on_cylinder<S>(spot, *leds, model, tol.max_depth);
}

/// First-order propagation of independent isotropic pixel noise (sigma_spot on the spot, sigma_led
/// on each LED, px) to the metric d0, by central differences of step `step_px` on each of the
/// eight coordinates. Errors of surface_led_depth (also at a perturbed point), kInvalidArgument
/// for a negative or non-finite sigma or a non-positive step. noexcept, allocation-free.
template <Scalar S>
[[nodiscard]] Result<SurfaceLedUncertainty<S>> surface_led_uncertainty(
    const Vec2<S>& spot, const Vec2<S>& led1, const Vec2<S>& led2, const Vec2<S>& led3, S p1p2, S p1p3,
    const SurfaceLedModel<S>& model, S sigma_spot, S sigma_led, const SurfaceLedTolerances<S>& tol = {},
    S step_px = S(1e-3)) noexcept {
  using std::isfinite;
  if (!isfinite(sigma_spot) || !isfinite(sigma_led) || sigma_spot < S(0) || sigma_led < S(0))
    return fail(Errc::kInvalidArgument, "surface_led_uncertainty: sigma must be finite and >= 0");
  if (!isfinite(step_px) || !(step_px > S(0)))
    return fail(Errc::kInvalidArgument, "surface_led_uncertainty: step must be positive");
  auto centre = surface_led_depth<S>(spot, led1, led2, led3, p1p2, p1p3, model, tol);
  if (!centre) return centre.error();
  SurfaceLedUncertainty<S> u;
  u.d0 = centre->d0;
  Vec2<S> pts[4] = {spot, led1, led2, led3};
  S var = S(0);
  for (int i = 0; i < 8; ++i) {
    S v[2];
    for (int k = 0; k < 2; ++k) {
      Vec2<S> moved[4] = {pts[0], pts[1], pts[2], pts[3]};
      moved[i / 2](i % 2) += k == 0 ? step_px : -step_px;
      auto m = surface_led_depth<S>(moved[0], moved[1], moved[2], moved[3], p1p2, p1p3, model, tol);
      if (!m) return m.error();
      v[k] = m->d0;
    }
    const S g = (v[0] - v[1]) / (S(2) * step_px);
    u.gradient(i) = g;
    const S sigma = i < 2 ? sigma_spot : sigma_led;
    var += g * g * sigma * sigma;
  }
  u.sigma = std::sqrt(var);
  if (!isfinite(u.sigma) || !u.gradient.allFinite())
    return fail(Errc::kNotFinite, "surface_led_uncertainty: non-finite uncertainty");
  return u;
}

}  // namespace trocar::geometry
