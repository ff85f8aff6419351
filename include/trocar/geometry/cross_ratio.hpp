// Projective depth along the instrument axis from a cross ratio (Krupa 2003 §IV.A):
// the cross ratio of four collinear points (eq. (1)), the organ-to-tool depth d0 (eq. (2)), the
// insertion depth d2 from the incision point image o_q (eq. (3)-(4)), first-order σ_d0 and Fig. 8.
#pragma once

#include <cmath>
#include <cstddef>
#include <limits>
#include <optional>
#include <span>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/geometry/line.hpp"
#include "trocar/geometry/surface_leds.hpp"

namespace trocar::geometry {

// Conventions (see docs/geometry.md). Along the instrument axis, going from the organ towards
// the incision point, the points are met in the order
//     P (laser spot on the organ), P1 (LED nearest the tip), P2, P3, O_Q (incision point).
// Distances such as P1P2 are signed, measured positively in the direction P1 -> P2. Then
//     tau = (PP2 / P1P2) / (PP3 / P1P3)                  (eq. (1))
//     d0  = PP1 = alpha (1 - tau) / (tau - beta)          (eq. (2)), alpha = P1P3, beta = P1P3 / P1P2
//     mu  = (P1P3 / P2P3) / (P1O_Q / P2O_Q)               (eq. (3))
//     d2  = P1O_Q = (alpha / (1 - beta)) / (mu + beta / (1 - beta))   (eq. (4))
// and d0, d2 > 0 in the real configuration; 1 < tau < beta, tau -> 1 as the tip touches the organ
// and tau -> beta as the spot recedes to infinity. P1 is taken as the tool tip O_L (so that
// d = d0 + d2 is the incision-point-to-organ distance of eq. (14)); an LED set back from the tip by
// e gives d0 + e from these formulas.

/// The cross ratio of eq. (1) from signed coordinates s, s1, s2, s3 of P, P1, P2, P3 along a line:
/// tau = ((s2 - s) / (s2 - s1)) / ((s3 - s) / (s3 - s1)). The direction of the coordinate axis and
/// its origin do not matter. kDegenerate when two of the points coincide.
template <Scalar S>
[[nodiscard]] Result<S> cross_ratio(S s, S s1, S s2, S s3) noexcept {
  using std::isfinite;  // ADL finds ceres::isfinite for a Jet
  if (!isfinite(s) || !isfinite(s1) || !isfinite(s2) || !isfinite(s3))
    return fail(Errc::kNotFinite, "cross_ratio: non-finite coordinate");
  if (s == s1 || s == s2 || s == s3 || s1 == s2 || s1 == s3 || s2 == s3)
    return fail(Errc::kDegenerate, "cross_ratio: two of the four points coincide");
  const S tau = ((s2 - s) * (s3 - s1)) / ((s2 - s1) * (s3 - s));
  if (!isfinite(tau)) return fail(Errc::kNotFinite, "cross_ratio: overflow");
  return tau;
}

/// The cross ratio of eq. (1) of four collinear points in 2-D or 3-D (P, P1, P2, P3), from their
/// coordinates along the direction P1 -> P3. kDegenerate when P1 = P3, when a point lies farther
/// than rel_tolerance |P1P3| from the line P1P3, or when two points coincide.
template <Scalar S, int N>
[[nodiscard]] Result<S> cross_ratio(const Eigen::Matrix<S, N, 1>& p, const Eigen::Matrix<S, N, 1>& p1,
                                    const Eigen::Matrix<S, N, 1>& p2, const Eigen::Matrix<S, N, 1>& p3,
                                    S rel_tolerance = S(1e-6)) noexcept {
  static_assert(N == 2 || N == 3, "cross_ratio: points must be 2-D or 3-D");
  if (!p.allFinite() || !p1.allFinite() || !p2.allFinite() || !p3.allFinite())
    return fail(Errc::kNotFinite, "cross_ratio: non-finite point");
  const Eigen::Matrix<S, N, 1> d = p3 - p1;
  const S len = d.norm();
  if (!(len > S(0))) return fail(Errc::kDegenerate, "cross_ratio: P1 and P3 coincide");
  const Eigen::Matrix<S, N, 1> e = d / len;
  const S tol = rel_tolerance * len;
  const Eigen::Matrix<S, N, 1>* pts[3] = {&p, &p2, &p3};
  S t[3];
  for (int i = 0; i < 3; ++i) {
    const Eigen::Matrix<S, N, 1> q = *pts[i] - p1;
    t[i] = e.dot(q);
    if (!((q - t[i] * e).norm() <= tol))
      return fail(Errc::kDegenerate, "cross_ratio: the points are not collinear");
  }
  return cross_ratio<S>(t[0], S(0), t[1], t[2]);
}

/// The known positions of the three LEDs on the tool: |P1P2| and |P1P3| (metres), with
/// 0 < P1P2 < P1P3 (P1 nearest the tip, P3 nearest the incision point).
template <Scalar S>
class LedSpacing {
 public:
  /// Checked construction: finite, 0 < p1p2 < p1p3.
  [[nodiscard]] static Result<LedSpacing> create(S p1p2, S p1p3) noexcept {
    using std::isfinite;  // ADL finds ceres::isfinite for a Jet
    if (!isfinite(p1p2) || !isfinite(p1p3)) return fail(Errc::kNotFinite, "LedSpacing: non-finite spacing");
    if (!(p1p2 > S(0)) || !(p1p3 > p1p2))
      return fail(Errc::kInvalidArgument, "LedSpacing: need 0 < |P1P2| < |P1P3|");
    return LedSpacing(p1p2, p1p3);
  }
  [[nodiscard]] S p1p2() const noexcept { return p1p2_; }
  [[nodiscard]] S p1p3() const noexcept { return p1p3_; }
  /// alpha = P1P3 of eq. (2) (metres).
  [[nodiscard]] S alpha() const noexcept { return p1p3_; }
  /// beta = P1P3 / P1P2 of eq. (2) (> 1).
  [[nodiscard]] S beta() const noexcept { return p1p3_ / p1p2_; }

 private:
  LedSpacing(S a, S b) noexcept : p1p2_(a), p1p3_(b) {}
  S p1p2_;
  S p1p3_;
};

/// Krupa 2003 eq. (2): d0 = alpha (1 - tau) / (tau - beta). kDegenerate unless 1 < tau < beta (tau = beta is
/// the spot at infinity, tau <= 1 a spot at or behind the first LED).
template <Scalar S>
[[nodiscard]] Result<S> depth_from_cross_ratio(S tau, const LedSpacing<S>& spacing) noexcept {
  using std::isfinite;  // ADL finds ceres::isfinite for a Jet
  if (!isfinite(tau)) return fail(Errc::kNotFinite, "depth_from_cross_ratio: non-finite tau");
  if (!(tau < spacing.beta()))
    return fail(Errc::kDegenerate, "depth_from_cross_ratio: tau >= beta (spot at infinity)");
  if (!(tau > S(1)))
    return fail(Errc::kDegenerate, "depth_from_cross_ratio: tau <= 1 (spot not beyond LED 1)");
  const S d0 = spacing.alpha() * (S(1) - tau) / (tau - spacing.beta());
  if (!isfinite(d0)) return fail(Errc::kNotFinite, "depth_from_cross_ratio: overflow");
  return d0;
}

/// Krupa 2003 eq. (4): d2 = (alpha / (1 - beta)) / (mu + beta / (1 - beta)) = alpha / (mu (1 - beta) + beta).
/// kDegenerate when the result is not a positive finite distance.
template <Scalar S>
[[nodiscard]] Result<S> insertion_from_cross_ratio(S mu, const LedSpacing<S>& spacing) noexcept {
  using std::isfinite;  // ADL finds ceres::isfinite for a Jet
  if (!isfinite(mu)) return fail(Errc::kNotFinite, "insertion_from_cross_ratio: non-finite mu");
  const S beta = spacing.beta();
  const S den = mu * (S(1) - beta) + beta;
  const S d2 = spacing.alpha() / den;
  if (!isfinite(d2) || !(d2 > S(0)))
    return fail(Errc::kDegenerate, "insertion_from_cross_ratio: mu gives no positive finite d2");
  return d2;
}

/// Image points of one measurement (pixels): the laser spot centre p and the LEDs p1, p2, p3.
template <Scalar S>
struct AxisImage {
  Vec2<S> spot{Vec2<S>::Zero()};
  Vec2<S> led1{Vec2<S>::Zero()};
  Vec2<S> led2{Vec2<S>::Zero()};
  Vec2<S> led3{Vec2<S>::Zero()};
};

/// Tolerances of the image measurements.
template <Scalar S>
struct DepthOptions {
  /// Largest accepted distance (px) of each LED from the line fitted to the three LEDs.
  S max_line_distance{S(4)};
  /// Spot tolerance (px at the LEDs' centroid): the spot is accepted when its distance from the
  /// LED line is at most max_spot_line_distance * sqrt(1 + 1/3 + t^2 / sum t_i^2), t the spot's
  /// and t_i the LEDs' coordinates along the line from the LEDs' centroid. The factor is the ratio
  /// of the standard deviation of the spot's offset from the extrapolated line to that of one
  /// point, for equal isotropic noise on the four points: the line is only fitted to the LEDs and
  /// its error grows with the distance from them, so a fixed tolerance would refuse correct spots
  /// far from the LEDs. The default, like max_line_distance, is 8 sigma at 0.5 px noise.
  S max_spot_line_distance{S(4)};
  /// Largest accepted distance (px) of o_q from the LED line (o_q is usually far from the LEDs).
  S max_oq_line_distance{S(20)};
  /// Two image points closer than this along the axis (px) count as coincident.
  S min_separation{S(0.5)};
  /// Depths beyond this (m) are refused as out of range (they mean tau is within noise of beta).
  S max_depth{S(1)};
  /// Opt-in metric model for LEDs on the shaft surface (camera intrinsics, shaft radius): when set,
  /// measure_depth and depth_uncertainty use surface_led_depth instead of eq. (2), and the spot is
  /// checked against the shaft cylinder (model.max_miss_px) instead of max_spot_line_distance.
  std::optional<SurfaceLedModel<S>> surface_leds{};
};

/// A depth measurement (eq. (1)-(2)) and its checks.
template <Scalar S>
struct DepthMeasurement {
  S d0{S(0)};                   ///< organ-to-tool depth |PP1|, metres
  S tau{S(1)};                  ///< the image cross ratio of eq. (1)
  S spot_line_distance{S(0)};   ///< distance of p from the LED line, px
  S spot_line_tolerance{S(0)};  ///< the scaled tolerance it was checked against, px
  S led_line_residual{S(0)};    ///< largest distance of an LED from its fitted line, px
  Line2<S> axis{};              ///< the LED line, directed from p1 towards p3
  /// Set when DepthOptions::surface_leds was used: the metric solution and its quality. Then tau
  /// is the cross ratio of eq. (1) of the metric points (d0 = eq. (2) of it), and
  /// spot_line_tolerance is 0 (the spot's check is the cylinder miss).
  std::optional<SurfaceLedDepth<S>> surface{};
};

/// First-order uncertainty of d0 from pixel noise.
template <Scalar S>
struct DepthUncertainty {
  S d0{S(0)};     ///< the depth at the given points, metres
  S sigma{S(0)};  ///< standard deviation of d0, metres
  /// d d0 / d(image coordinates), ordered (p_u, p_v, p1_u, p1_v, p2_u, p2_v, p3_u, p3_v), m/px.
  Eigen::Matrix<S, 8, 1> gradient{Eigen::Matrix<S, 8, 1>::Zero()};
};

/// The insertion depth of eq. (3)-(4) and its checks.
template <Scalar S>
struct InsertionMeasurement {
  S d2{S(0)};                ///< insertion depth |P1 O_Q|, metres
  S mu{S(1)};                ///< the image cross ratio of eq. (3)
  S oq_line_distance{S(0)};  ///< distance of o_q from the LED line, px
  /// True when o_q lies on the spot side of p1: the axis image wrapped through image infinity,
  /// which happens exactly when O_Q is behind the camera (its image is then still valid).
  bool behind_camera{false};
};

namespace detail {

/// The LED line and the coordinates of the LEDs along it (from the centroid, towards p3).
template <Scalar S>
struct LedAxis {
  Line2<S> line;
  Vec2<S> e;
  Vec2<S> centroid;
  S s1, s2, s3;
  S residual;
};

template <Scalar S>
[[nodiscard]] Status check_depth_options(const DepthOptions<S>& o) noexcept {
  if (!(o.max_line_distance >= S(0)) || !(o.min_separation > S(0)) || !(o.max_depth > S(0)) ||
      !(o.max_oq_line_distance >= S(0)) || !(o.max_spot_line_distance >= S(0)))
    return fail(Errc::kInvalidArgument, "cross-ratio depth: invalid DepthOptions");
  return ok();
}

template <Scalar S>
[[nodiscard]] SurfaceLedTolerances<S> surface_tolerances(const DepthOptions<S>& o) noexcept {
  return {o.max_line_distance, o.min_separation, o.max_depth};
}

template <Scalar S>
[[nodiscard]] Result<LedAxis<S>> led_axis(const Vec2<S>& p1, const Vec2<S>& p2, const Vec2<S>& p3,
                                          const DepthOptions<S>& o) noexcept {
  if (!p1.allFinite() || !p2.allFinite() || !p3.allFinite())
    return fail(Errc::kNotFinite, "cross-ratio depth: non-finite LED image");
  TROCAR_TRY(check_depth_options<S>(o));
  const Vec2<S> pts[3] = {p1, p2, p3};
  auto fit = fit_line<S>(std::span<const Vec2<S>>(pts, 3));
  if (!fit) return fail(Errc::kDegenerate, "cross-ratio depth: the LED images coincide");
  LedAxis<S> a;
  a.line = fit->line;
  a.e = a.line.direction();
  if (a.e.dot(p3 - p1) < S(0)) {
    a.line = a.line.reversed();
    a.e = -a.e;
  }
  a.centroid = fit->centroid;
  a.residual = fit->max_residual;
  if (!(a.residual <= o.max_line_distance))
    return fail(Errc::kDegenerate, "cross-ratio depth: the LED images are not collinear");
  a.s1 = a.e.dot(p1 - a.centroid);
  a.s2 = a.e.dot(p2 - a.centroid);
  a.s3 = a.e.dot(p3 - a.centroid);
  const S g12 = a.s2 - a.s1, g23 = a.s3 - a.s2;
  if (std::abs(g12) < o.min_separation || std::abs(g23) < o.min_separation)
    return fail(Errc::kDegenerate, "cross-ratio depth: two LED images coincide");
  if (g12 < S(0) || g23 < S(0))
    return fail(Errc::kDegenerate,
                "cross-ratio depth: LED images out of order (need p1, p2, p3 along the axis)");
  return a;
}

/// Numerator X and denominator N of d0 = alpha X / N, written so that no 1 - tau cancels:
/// X = (s1 - s)(s3 - s2), N = beta (s2 - s1)(s3 - s) - (s2 - s)(s3 - s1).
template <Scalar S>
struct DepthTerms {
  S s, s1, s2, s3, X, N, tau, spot_distance, spot_tolerance;
};

template <Scalar S>
[[nodiscard]] Result<DepthTerms<S>> depth_terms(const AxisImage<S>& im, const LedSpacing<S>& spacing,
                                                const DepthOptions<S>& o, Line2<S>* axis_out,
                                                S* led_residual_out) noexcept {
  if (!im.spot.allFinite()) return fail(Errc::kNotFinite, "cross-ratio depth: non-finite spot image");
  auto ax = led_axis<S>(im.led1, im.led2, im.led3, o);
  if (!ax) return ax.error();
  DepthTerms<S> t;
  t.s = ax->e.dot(im.spot - ax->centroid);
  t.spot_distance = std::abs(ax->line.signed_distance(im.spot));
  // spread > 0: the LED images are at least min_separation apart (checked in led_axis).
  const S spread = ax->s1 * ax->s1 + ax->s2 * ax->s2 + ax->s3 * ax->s3;
  t.spot_tolerance = o.max_spot_line_distance * std::sqrt(S(4) / S(3) + t.s * t.s / spread);
  if (!(t.spot_distance <= t.spot_tolerance))
    return fail(Errc::kDegenerate, "cross-ratio depth: the spot image is off the LED line");
  t.s1 = ax->s1;
  t.s2 = ax->s2;
  t.s3 = ax->s3;
  const S g01 = t.s1 - t.s;
  if (std::abs(g01) < o.min_separation)
    return fail(Errc::kDegenerate, "cross-ratio depth: the spot image coincides with LED 1");
  if (g01 < S(0))
    return fail(Errc::kDegenerate,
                "cross-ratio depth: spot out of order (must lie beyond p1, away from p2, p3)");
  const S beta = spacing.beta();
  t.X = (t.s1 - t.s) * (t.s3 - t.s2);
  t.N = beta * (t.s2 - t.s1) * (t.s3 - t.s) - (t.s2 - t.s) * (t.s3 - t.s1);
  t.tau = ((t.s2 - t.s) * (t.s3 - t.s1)) / ((t.s2 - t.s1) * (t.s3 - t.s));
  if (!(t.N > S(0)))
    return fail(Errc::kDegenerate,
                "cross-ratio depth: tau >= beta (spot image at or beyond the vanishing point)");
  if (axis_out) *axis_out = ax->line;
  if (led_residual_out) *led_residual_out = ax->residual;
  return t;
}

template <Scalar S>
[[nodiscard]] Result<S> checked_depth(const DepthTerms<S>& t, const LedSpacing<S>& spacing,
                                      const DepthOptions<S>& o) noexcept {
  const S d0 = spacing.alpha() * t.X / t.N;
  if (!std::isfinite(d0)) return fail(Errc::kNotFinite, "cross-ratio depth: non-finite depth");
  if (!(d0 <= o.max_depth)) return fail(Errc::kOutOfRange, "cross-ratio depth: depth beyond max_depth");
  return d0;
}

/// measure_depth with DepthOptions::surface_leds set.
template <Scalar S>
[[nodiscard]] Result<DepthMeasurement<S>> surface_measurement(const AxisImage<S>& im,
                                                              const LedSpacing<S>& spacing,
                                                              const DepthOptions<S>& o) noexcept {
  TROCAR_TRY(check_depth_options<S>(o));
  auto r = surface_led_depth<S>(im.spot, im.led1, im.led2, im.led3, spacing.p1p2(), spacing.p1p3(),
                                *o.surface_leds, surface_tolerances<S>(o));
  if (!r) return r.error();
  DepthMeasurement<S> m;
  m.d0 = r->d0;
  // eq. (1) of the metric points along the axis: s = -d0, s1 = 0, s2 = |P1P2|, s3 = |P1P3|.
  m.tau = ((m.d0 + spacing.p1p2()) / spacing.p1p2()) / ((m.d0 + spacing.p1p3()) / spacing.p1p3());
  m.led_line_residual = r->leds.residual_px;
  const Vec2<S> pts[3] = {im.led1, im.led2, im.led3};
  if (auto fit = fit_line<S>(std::span<const Vec2<S>>(pts, 3))) {
    m.axis = fit->line.direction().dot(im.led3 - im.led1) < S(0) ? fit->line.reversed() : fit->line;
    m.spot_line_distance = std::abs(m.axis.signed_distance(im.spot));
  }
  m.spot_line_tolerance = S(0);
  m.surface = *r;
  return m;
}

}  // namespace detail

/// The depth d0 = |PP1| between the organ and the tool (eq. (1)-(2)) from one image measurement.
/// Fits a line to p1, p2, p3, takes the points' coordinates along it (directed p1 -> p3) and
/// evaluates eq. (2) in a form free of cancellation. Errors: kNotFinite; kDegenerate for LEDs off
/// their line (options.max_line_distance), the spot off it (options.max_spot_line_distance,
/// scaled with the distance from the LEDs), coincident points (options.min_separation),
/// points out of the order p, p1, p2, p3, or tau >= beta; kOutOfRange for d0 > options.max_depth.
/// With options.surface_leds set, the metric surface_led_depth (geometry/surface_leds.hpp) instead,
/// with its errors, reported in DepthMeasurement::surface. noexcept, allocation-free; never
/// returns a non-finite depth.
template <Scalar S>
[[nodiscard]] Result<DepthMeasurement<S>> measure_depth(const AxisImage<S>& image,
                                                        const LedSpacing<S>& spacing,
                                                        const DepthOptions<S>& options = {}) noexcept {
  if (options.surface_leds) return detail::surface_measurement<S>(image, spacing, options);
  DepthMeasurement<S> m;
  auto t = detail::depth_terms<S>(image, spacing, options, &m.axis, &m.led_line_residual);
  if (!t) return t.error();
  auto d0 = detail::checked_depth<S>(*t, spacing, options);
  if (!d0) return d0.error();
  m.d0 = *d0;
  m.tau = t->tau;
  m.spot_line_distance = t->spot_distance;
  m.spot_line_tolerance = t->spot_tolerance;
  return m;
}

/// First-order propagation of independent isotropic pixel noise to d0: sigma_spot (px) on the
/// spot centre, sigma_led (px) on each LED centre. The analytic gradient is exact at collinear
/// points (the direction of the fitted line then has no first-order effect on the coordinates).
/// Same errors as measure_depth, plus kInvalidArgument for a negative or non-finite sigma. With
/// options.surface_leds set, surface_led_uncertainty (numerical gradient of the metric d0).
template <Scalar S>
[[nodiscard]] Result<DepthUncertainty<S>> depth_uncertainty(const AxisImage<S>& image,
                                                            const LedSpacing<S>& spacing, S sigma_spot,
                                                            S sigma_led,
                                                            const DepthOptions<S>& options = {}) noexcept {
  if (!std::isfinite(sigma_spot) || !std::isfinite(sigma_led) || sigma_spot < S(0) || sigma_led < S(0))
    return fail(Errc::kInvalidArgument, "depth_uncertainty: sigma must be finite and >= 0");
  if (options.surface_leds) {
    TROCAR_TRY(detail::check_depth_options<S>(options));
    auto su = surface_led_uncertainty<S>(image.spot, image.led1, image.led2, image.led3, spacing.p1p2(),
                                         spacing.p1p3(), *options.surface_leds, sigma_spot, sigma_led,
                                         detail::surface_tolerances<S>(options));
    if (!su) return su.error();
    DepthUncertainty<S> u;
    u.d0 = su->d0;
    u.sigma = su->sigma;
    u.gradient = su->gradient;
    return u;
  }
  Line2<S> axis;
  auto tr = detail::depth_terms<S>(image, spacing, options, &axis, nullptr);
  if (!tr) return tr.error();
  const detail::DepthTerms<S>& t = *tr;
  auto d0 = detail::checked_depth<S>(t, spacing, options);
  if (!d0) return d0.error();
  const S a = spacing.alpha(), b = spacing.beta();
  // d d0 / d s_i = (alpha dX/ds_i - d0 dN/ds_i) / N.
  const S dX[4] = {-(t.s3 - t.s2), t.s3 - t.s2, -(t.s1 - t.s), t.s1 - t.s};
  const S dN[4] = {-b * (t.s2 - t.s1) + (t.s3 - t.s1), -b * (t.s3 - t.s) + (t.s2 - t.s),
                   b * (t.s3 - t.s) - (t.s3 - t.s1), b * (t.s2 - t.s1) - (t.s2 - t.s)};
  const Vec2<S> e = axis.direction();
  DepthUncertainty<S> u;
  u.d0 = *d0;
  S var = S(0);
  for (int i = 0; i < 4; ++i) {
    const S g = (a * dX[i] - *d0 * dN[i]) / t.N;
    u.gradient.template segment<2>(2 * i) = g * e;
    const S sigma = i == 0 ? sigma_spot : sigma_led;
    var += g * g * sigma * sigma;
  }
  u.sigma = std::sqrt(var);
  if (!std::isfinite(u.sigma) || !u.gradient.allFinite())
    return fail(Errc::kNotFinite, "depth_uncertainty: non-finite uncertainty");
  return u;
}

/// The same with one sigma (px) for all four points.
template <Scalar S>
[[nodiscard]] Result<DepthUncertainty<S>> depth_uncertainty(const AxisImage<S>& image,
                                                            const LedSpacing<S>& spacing, S sigma_px,
                                                            const DepthOptions<S>& options = {}) noexcept {
  return depth_uncertainty<S>(image, spacing, sigma_px, sigma_px, options);
}

/// The insertion depth d2 = |P1 O_Q| (eq. (3)-(4)) from the LED images and o_q, the image of the
/// incision point (for example intersect_lines() over several tool poses). O_Q lies beyond P3 on
/// the tool (d2 > alpha = |P1P3|), so o_q must lie on the arc of the axis image that starts at p3,
/// leads away from p2 and ends at the vanishing point of the axis. Two cases are accepted:
///   - o_q beyond p3 (the usual case: O_Q in front of the camera, possibly far outside the image);
///   - o_q on the spot side of p1 with d2 > alpha: the arc wrapped through image infinity, i.e.
///     O_Q is behind the camera; reported as behind_camera = true.
/// Errors: as measure_depth for the LEDs; kDegenerate when o_q is farther than
/// options.max_oq_line_distance from the LED line, coincides with an LED, lies between p1 and p3
/// (it would put O_Q between the LEDs), or is on the far side of the vanishing point (no d2 >
/// alpha; this includes the spot side of p1 when O_Q could not be behind the camera);
/// kOutOfRange for d2 > options.max_depth.
template <Scalar S>
[[nodiscard]] Result<InsertionMeasurement<S>> measure_insertion(
    const Vec2<S>& led1, const Vec2<S>& led2, const Vec2<S>& led3, const Vec2<S>& o_q,
    const LedSpacing<S>& spacing, const DepthOptions<S>& options = {}) noexcept {
  if (!o_q.allFinite()) return fail(Errc::kNotFinite, "measure_insertion: non-finite o_q");
  auto ax = detail::led_axis<S>(led1, led2, led3, options);
  if (!ax) return ax.error();
  InsertionMeasurement<S> m;
  m.oq_line_distance = std::abs(ax->line.signed_distance(o_q));
  if (!(m.oq_line_distance <= options.max_oq_line_distance))
    return fail(Errc::kDegenerate, "measure_insertion: o_q is off the LED line");
  const S sq = ax->e.dot(o_q - ax->centroid);
  const S s1 = ax->s1, s2 = ax->s2, s3 = ax->s3;
  if (std::abs(sq - s1) < options.min_separation || std::abs(sq - s2) < options.min_separation ||
      std::abs(sq - s3) < options.min_separation)
    return fail(Errc::kDegenerate, "measure_insertion: o_q coincides with an LED image");
  // Between p1 and p3 the projective map from the image line to the tool axis gives
  // 0 < d2 < alpha: O_Q between the LEDs, which the tool cannot be. Refuse it before eq. (4).
  if (sq > s1 && sq < s3)
    return fail(Errc::kDegenerate,
                "measure_insertion: o_q lies between the LED images p1 and p3 (O_Q must be beyond P3)");
  const S beta = spacing.beta();
  // d2 = alpha (s3 - s2)(sq - s1) / [(1 - beta)(s3 - s1)(sq - s2) + beta (s3 - s2)(sq - s1)].
  const S num = (s3 - s2) * (sq - s1);
  const S den = (S(1) - beta) * (s3 - s1) * (sq - s2) + beta * num;
  const S d2 = spacing.alpha() * num / den;
  // Beyond p3 (or wrapped round to the spot side of p1), d2 > alpha holds up to the vanishing
  // point of the axis; past it the map gives d2 < 0 (or d2 <= alpha after rounding).
  if (!std::isfinite(d2) || !(d2 > spacing.alpha()))
    return fail(
        Errc::kDegenerate,
        "measure_insertion: o_q is at or beyond the vanishing point of the tool axis (no d2 > |P1P3|)");
  if (!(d2 <= options.max_depth)) return fail(Errc::kOutOfRange, "measure_insertion: d2 beyond max_depth");
  m.behind_camera = sq < s1;
  m.d2 = d2;
  m.mu = ((s3 - s1) * (sq - s2)) / ((s3 - s2) * (sq - s1));
  return m;
}

namespace detail {

/// The two-pass weighted intersection of estimate_incision_image over `count` line fits, fit(i)
/// giving the i-th (a stored fit or a fresh one). Called with validated sigma_px and count >= 2.
template <Scalar S, class FitAt>
[[nodiscard]] Result<LineIntersection<S>> incision_from_fits(std::size_t count, FitAt&& fit, S sigma_px,
                                                             const IntersectionOptions<S>& options) noexcept {
  detail::NormalEquations<S> first;
  for (std::size_t i = 0; i < count; ++i) {
    auto f = fit(i);
    if (!f) return f.error();
    TROCAR_TRY(first.add(f->line, S(1)));
  }
  auto x0 = first.solve(options);
  if (!x0) return x0;
  detail::NormalEquations<S> second;
  for (std::size_t i = 0; i < count; ++i) {
    auto f = fit(i);
    if (!f) return f.error();
    TROCAR_TRY(second.add(f->line, S(1) / f->offset_variance_at(x0->point, sigma_px)));
  }
  auto r = second.solve(options);
  if (!r) return r;
  for (std::size_t i = 0; i < count; ++i) {
    auto f = fit(i);
    if (!f) return f.error();
    const S dist = f->line.signed_distance(r->point);
    r->chi2 += dist * dist / f->offset_variance_at(x0->point, sigma_px);
  }
  r->rms_residual = std::sqrt(r->chi2 / second.W);
  return r;
}

}  // namespace detail

/// Number of poses for which estimate_incision_image keeps every pose's line fit on its stack,
/// so that each pose is fitted exactly once; with more poses it refits them in its later passes
/// (or fit them yourself once and call the LineFit overload).
inline constexpr std::size_t kIncisionFitStack = 32;

/// o_q from the tool-axis line fits of two or more poses (see the AxisImage overload): the fits
/// are used as given, so each pose is fitted exactly once by the caller, whatever their number.
/// Errors: those of intersect_lines, kInvalidArgument for sigma_px <= 0, kInsufficientData for
/// fewer than two fits. noexcept, allocation-free.
template <Scalar S>
[[nodiscard]] Result<LineIntersection<S>> estimate_incision_image(
    std::span<const LineFit<S>> fits, S sigma_px, const IntersectionOptions<S>& options = {}) noexcept {
  if (!std::isfinite(sigma_px) || !(sigma_px > S(0)))
    return fail(Errc::kInvalidArgument, "estimate_incision_image: sigma_px must be positive");
  if (fits.size() < 2)
    return fail(Errc::kInsufficientData, "estimate_incision_image: need at least two poses");
  return detail::incision_from_fits<S>(
      fits.size(), [fits](std::size_t i) noexcept { return Result<LineFit<S>>(fits[i]); }, sigma_px, options);
}

/// o_q, the image of the incision point, from the tool axis imaged at two or more poses about
/// it (Krupa 2003 §IV.A: O_Q is motionless, so the axis images meet at o_q). Each pose's axis is
/// the total-least-squares line through its LED images (and the spot when include_spot); the
/// lines are intersected once with equal weights, then again with each line weighted by the
/// inverse variance of its offset at that first estimate, for isotropic point noise sigma_px.
/// The result's covariance is then o_q's first-order covariance (px^2). Each pose is fitted once
/// (up to kIncisionFitStack poses; beyond, the fits are recomputed per pass). Errors: those of
/// fit_line and intersect_lines (kDegenerate for (nearly) parallel axis images), kInvalidArgument
/// for sigma_px <= 0. noexcept, allocation-free.
template <Scalar S>
[[nodiscard]] Result<LineIntersection<S>> estimate_incision_image(
    std::span<const AxisImage<S>> poses, S sigma_px, bool include_spot = true,
    const IntersectionOptions<S>& options = {}) noexcept {
  if (!std::isfinite(sigma_px) || !(sigma_px > S(0)))
    return fail(Errc::kInvalidArgument, "estimate_incision_image: sigma_px must be positive");
  if (poses.size() < 2)
    return fail(Errc::kInsufficientData, "estimate_incision_image: need at least two poses");
  const std::size_t n = include_spot ? 4 : 3;
  auto fit_pose = [n](const AxisImage<S>& im) noexcept {
    const Vec2<S> pts[4] = {im.led1, im.led2, im.led3, im.spot};
    return fit_line<S>(std::span<const Vec2<S>>(pts, n));
  };
  if (poses.size() <= kIncisionFitStack) {
    LineFit<S> fits[kIncisionFitStack];
    for (std::size_t i = 0; i < poses.size(); ++i) {
      auto f = fit_pose(poses[i]);
      if (!f) return f.error();
      fits[i] = *f;
    }
    return estimate_incision_image<S>(std::span<const LineFit<S>>(fits, poses.size()), sigma_px, options);
  }
  return detail::incision_from_fits<S>(
      poses.size(), [&](std::size_t i) noexcept { return fit_pose(poses[i]); }, sigma_px, options);
}

/// A geometric configuration of Fig. 8: the angle between the optical axis and the tool axis
/// (radians), the depth d0 (m) and the distance dC (m) from the camera centre to the laser spot.
template <Scalar S>
struct SensitivityConfig {
  S angle{S(0.7853981633974483)};
  S d0{S(0.03)};
  S camera_distance{S(0.1)};
};

/// The scene of one Fig. 8 configuration, in the camera frame (x right, y down, z forward): the
/// spot P on the optical axis at z = dC, the tool axis z_L = (sin angle, 0, cos angle) pointing
/// from the incision point towards the organ, P_i = P - (d0 + |P1P_i|) z_L; and its image.
template <Scalar S>
struct SensitivityScene {
  Vec3<S> spot, led1, led2, led3;
  AxisImage<S> image;
};

/// Builds the scene of a Fig. 8 configuration and projects it with the pinhole matrix A (eq. (15)).
/// kInvalidArgument for a non-positive d0 or dC or a non-finite angle; kNotVisible when an LED
/// would be behind the camera.
template <Scalar S>
[[nodiscard]] Result<SensitivityScene<S>> make_sensitivity_scene(const Mat3<S>& A,
                                                                 const SensitivityConfig<S>& c,
                                                                 const LedSpacing<S>& spacing) noexcept {
  if (!A.allFinite() || !std::isfinite(c.angle) || !std::isfinite(c.d0) || !std::isfinite(c.camera_distance))
    return fail(Errc::kNotFinite, "make_sensitivity_scene: non-finite input");
  if (!(c.d0 > S(0)) || !(c.camera_distance > S(0)))
    return fail(Errc::kInvalidArgument, "make_sensitivity_scene: d0 and dC must be positive");
  const Vec3<S> zl(std::sin(c.angle), S(0), std::cos(c.angle));
  SensitivityScene<S> sc;
  sc.spot = Vec3<S>(S(0), S(0), c.camera_distance);
  sc.led1 = sc.spot - c.d0 * zl;
  sc.led2 = sc.spot - (c.d0 + spacing.p1p2()) * zl;
  sc.led3 = sc.spot - (c.d0 + spacing.p1p3()) * zl;
  const Vec3<S>* pts[4] = {&sc.spot, &sc.led1, &sc.led2, &sc.led3};
  Vec2<S>* out[4] = {&sc.image.spot, &sc.image.led1, &sc.image.led2, &sc.image.led3};
  for (int i = 0; i < 4; ++i) {
    if (!(pts[i]->z() > S(1e-6)))
      return fail(Errc::kNotVisible, "make_sensitivity_scene: an LED is behind the camera");
    const Vec3<S> h = A * *pts[i];
    *out[i] = Vec2<S>(h.x() / h.z(), h.y() / h.z());
  }
  return sc;
}

/// The sensitivity s_sigma = d sigma_d0 / d sigma_p of Fig. 8 (metres of sigma_d0 per pixel of
/// sigma_p, equal noise on the four points) for one configuration; to first order sigma_d0 is
/// s_sigma * sigma_p. Errors of make_sensitivity_scene and depth_uncertainty.
template <Scalar S>
[[nodiscard]] Result<S> depth_sensitivity(const Mat3<S>& A, const SensitivityConfig<S>& c,
                                          const LedSpacing<S>& spacing,
                                          const DepthOptions<S>& options = {}) noexcept {
  auto sc = make_sensitivity_scene<S>(A, c, spacing);
  if (!sc) return sc.error();
  auto u = depth_uncertainty<S>(sc->image, spacing, S(1), options);
  if (!u) return u.error();
  return u->sigma;
}

/// Fig. 8 as a curve: sigma_d0 (m) at each sigma_p (px) of `sigma_p`, written to `sigma_d0`
/// (same length). kInvalidArgument for mismatched lengths or a negative or non-finite sigma_p;
/// all inputs are checked first, so on any error `sigma_d0` is left unchanged.
template <Scalar S>
[[nodiscard]] Status depth_sigma_curve(const Mat3<S>& A, const SensitivityConfig<S>& c,
                                       const LedSpacing<S>& spacing, std::span<const S> sigma_p,
                                       std::span<S> sigma_d0, const DepthOptions<S>& options = {}) noexcept {
  if (sigma_p.size() != sigma_d0.size())
    return fail(Errc::kInvalidArgument, "depth_sigma_curve: length mismatch");
  // Validate every input before writing any output: on error sigma_d0 is left untouched.
  for (const S sp : sigma_p)
    if (!std::isfinite(sp) || sp < S(0))
      return fail(Errc::kInvalidArgument, "depth_sigma_curve: sigma_p must be finite and >= 0");
  auto s = depth_sensitivity<S>(A, c, spacing, options);
  if (!s) return s.error();
  for (std::size_t i = 0; i < sigma_p.size(); ++i) sigma_d0[i] = *s * sigma_p[i];
  return ok();
}

}  // namespace trocar::geometry
