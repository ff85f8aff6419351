// Ellipse fitting to 2-D points (the LED contours of Krupa 2003 §III, Fig. 6): the direct fit in
// Halir and Flusser's stable form and a geometric (orthogonal-distance) refinement, computed in
// double, with the RMS residual and an F-scaled covariance checked against the profile
// likelihood on open arcs; short noisy arcs, and fits the noise folds across, are refused.
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <span>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::geometry {

/// An ellipse with its fit quality. Parameters are (cx, cy, a, b, angle): centre, semi-major axis
/// a >= semi-minor axis b > 0, and the angle of the major axis from the u axis, in (-pi/2, pi/2].
template <Scalar S>
struct Ellipse {
  Vec2<S> center{Vec2<S>::Zero()};  ///< centre, pixels
  S a{0};                           ///< semi-major axis, pixels
  S b{0};                           ///< semi-minor axis, pixels
  S angle{0};                       ///< major-axis direction, radians, (-pi/2, pi/2]
  /// Implicit conic (A, B, C, D, E, F): A u^2 + B uv + C v^2 + D u + E v + F = 0, unit norm, A + C > 0.
  Eigen::Matrix<S, 6, 1> conic{Eigen::Matrix<S, 6, 1>::Zero()};
  S rms_residual{0};  ///< RMS orthogonal distance of the points to the ellipse, pixels
  /// Covariance of (cx, cy, a, b, angle), k sigma^2 (J^T J)^-1 with J the orthogonal-distance
  /// Jacobian. sigma is EllipseFitOptions::noise_sigma when given (k = 1), else the residual
  /// estimate with dof degrees of freedom and k = dof (20^(2/dof) - 1) / (2 ln 20) (66.6 at 1 dof,
  /// 1.07 at 45, -> 1): the centre's chi^2(2) 95 % ellipse is then the exact 95 % region under
  /// estimated noise (F distribution). On open arcs of the geometric fit it is widened to hold the
  /// centre's profile-likelihood region (EllipseFitOptions::profile_max_arc_degrees). The angle's
  /// variance is capped at pi^2 / 12 (uniform angle) for circles, where it is undetermined.
  Eigen::Matrix<S, 5, 5> covariance{Eigen::Matrix<S, 5, 5>::Zero()};
  S noise_sigma{0};  ///< the point noise sigma behind the covariance (given or estimated), pixels
  /// False when the fit is returned without a usable covariance: an open noisy arc whose noise is
  /// estimated with fewer than EllipseFitOptions::min_open_arc_dof residual degrees of freedom.
  /// The covariance's diagonal is then +infinity (and center_sigma() infinite), never a false bound.
  bool covariance_determined{true};
  int dof{0};          ///< residual degrees of freedom of the estimate (distinct points - 5); 0 if given
  int point_count{0};  ///< number of points fitted
  int iterations{0};   ///< Levenberg-Marquardt iterations (0 for the direct fit)

  /// Minor/major semi-axis ratio b / a in (0, 1] (the roll feature of Krupa 2003 §IV).
  [[nodiscard]] S axis_ratio() const noexcept { return b / a; }
  /// Standard deviation of the centre along its worst direction (sqrt of the largest eigenvalue).
  [[nodiscard]] S center_sigma() const noexcept {
    const Mat2<S> c = covariance.template topLeftCorner<2, 2>();
    const S tr = c(0, 0) + c(1, 1);
    const S det = c(0, 0) * c(1, 1) - c(0, 1) * c(1, 0);
    const S disc = std::sqrt(std::max(S(0), tr * tr / S(4) - det));
    return std::sqrt(std::max(S(0), tr / S(2) + disc));
  }
  /// The point at eccentric anomaly t: center + R(angle) (a cos t, b sin t).
  [[nodiscard]] Vec2<S> point(S t) const noexcept {
    const S c = std::cos(angle), s = std::sin(angle);
    const S x = a * std::cos(t), y = b * std::sin(t);
    return center + Vec2<S>(c * x - s * y, s * x + c * y);
  }
};

/// Fit method.
enum class EllipseMethod {
  kDirect,     ///< Fitzgibbon's ellipse-specific algebraic fit, Halir-Flusser form (fast, biased)
  kGeometric,  ///< orthogonal-distance (maximum-likelihood) refinement of the direct fit
};

/// Options of fit_ellipse().
template <Scalar S>
struct EllipseFitOptions {
  EllipseMethod method{EllipseMethod::kGeometric};
  /// Fill rms_residual and covariance for the direct fit too (one orthogonal-distance pass).
  bool direct_quality{true};
  int max_iterations{60};  ///< Levenberg-Marquardt iteration limit
  /// Relative step size (of the semi-major axis, and radians) at which the refinement stops.
  S step_tolerance{std::is_same_v<S, float> ? S(1e-5) : S(1e-10)};
  /// The ellipse counts as not determined (Errc::kInsufficientData) when the centre's standard
  /// deviation exceeds this fraction of the semi-major axis. Set to infinity to disable.
  S max_center_sigma_ratio{S(0.5)};
  /// Also not determined when the semi-major axis exceeds this multiple of the points' spread
  /// (their RMS distance from the centroid; about 0.1 a for a 20-degree arc).
  S max_axis_to_spread{S(50)};
  /// Short arcs: when the points cover less than min_arc_degrees of the fitted ellipse (eccentric
  /// anomaly, in 5-degree bins) and the centre's standard deviation exceeds
  /// short_arc_center_sigma_to_minor semi-minor axes, the fit returns kInsufficientData: there the
  /// estimate is biased by more than its first-order covariance says (it covered the truth in
  /// under 60 % of 90-degree arcs at 0.5-1 px noise). 0 disables.
  S min_arc_degrees{S(150)};
  S short_arc_center_sigma_to_minor{S(0.01)};
  /// Short arcs, measured without the ellipse: kInsufficientData under the same centre-sigma
  /// condition when the points (covering less than 300 degrees of the ellipse) turn through less
  /// than this angle about their best circle's centre and that circle is not rejected against the
  /// ellipse at 99.9 % (F test; chi^2 with a known noise): half of a thin ellipse can wrap a noisy
  /// short arc so that it seems to span 180 degrees of it. Degrees; 0 disables.
  S min_turning_degrees{S(120)};
  /// Not determined either when the semi-minor axis is below this many noise sigmas: a thin
  /// ellipse threaded through both sides of a noisy, nearly straight arc. 0 disables.
  S min_minor_to_noise{S(3)};
  /// Open noisy arcs (the points cover less than profile_max_arc_degrees of the fitted ellipse and
  /// the centre's sigma exceeds short_arc_center_sigma_to_minor semi-minor axes): not determined when, at a
  /// point's foot, the ellipse's medial axis (where the nearest point jumps to the other side) is closer than
  /// this many noise sigmas along the inward normal (b at the minor vertex, the curvature radius b^2 / a at
  /// the major one). The noise then carries points across it, and the orthogonal- distance model behind the
  /// covariance fails: a small or thin ellipse wrapped around a noisy short arc. 0 disables.
  S min_medial_to_noise{S(2)};
  /// Open arcs (under profile_max_arc_degrees of the fitted ellipse) with an estimated noise: with
  /// fewer residual degrees of freedom than this, the noise estimate is too uncertain to judge the
  /// arc (at 1 degree of freedom sigma-hat is below half of sigma in 38 % of the fits; the noise
  /// test on the centre's sigma is luck too, so it is not applied), and the fit is returned with
  /// Ellipse::covariance_determined = false. A given noise_sigma lifts this. 0 disables.
  int min_open_arc_dof{2};
  /// Profile check of open arcs (geometric fit; the points cover less than profile_max_arc_degrees
  /// of the fitted ellipse and the centre's sigma exceeds short_arc_center_sigma_to_minor semi-minor
  /// axes): the cost is minimised with the centre held at 1, 2, 4, ... profile_max_radii times the
  /// 95 % region's half-width along the region's major axis, on both sides, until it crosses the
  /// region's level. The covariance is widened (rank one) until its 95 % region holds the
  /// profile's; kInsufficientData when the profile never rises to the level, falls below the fit's
  /// cost, leaves a centre sigma above max_center_sigma_ratio a, or reaches an ellipse on which the
  /// points cover less than profile_min_arc_degrees (this rule then replaces min_arc_degrees, which
  /// looks at the estimate alone). With quality, the direct fit refuses such arcs
  /// (kInsufficientData): its estimate is no minimum, so its covariance cannot be checked.
  /// Degrees; profile_max_arc_degrees = 0 disables.
  S profile_max_arc_degrees{S(270)};
  S profile_max_radii{S(8)};
  S profile_min_arc_degrees{S(120)};
  /// Known noise of the points (pixels, > 0), or 0: estimate it from the residual.
  S noise_sigma{S(0)};
};

namespace detail {

/// Distinct points are counted up to this many (an O(n kDistinctCap) scan without allocation).
inline constexpr int kDistinctCap = 64;

/// Foot point on the ellipse u^2/a^2 + v^2/b^2 = 1 (a >= b > 0) of (u, v), in the ellipse frame.
/// Returns the signed distance (positive outside), the foot point and the unit outward normal.
template <Scalar S>
struct FootPoint {
  S distance;
  Vec2<S> foot;
  Vec2<S> normal;
};

template <Scalar S>
inline FootPoint<S> foot_point(S a, S b, S u, S v) noexcept {
  const S x = std::abs(u), y = std::abs(v);
  const S a2 = a * a, b2 = b * b;
  S xi, eta;
  if (y == S(0)) {
    // On the major axis: the foot is the vertex, or (inside, near the centre) off the axis.
    if (a * x >= a2 - b2) {
      xi = a;
      eta = S(0);
    } else {
      xi = a2 * x / (a2 - b2);
      eta = b * std::sqrt(std::max(S(0), S(1) - (xi / a) * (xi / a)));
    }
  } else {
    // Lagrange multiplier tau, through s = tau + b^2 > 0 (accurate when the foot point is far
    // from the minor vertex): f(s) = (a x/(a^2-b^2+s))^2 + (b y/s)^2 - 1 = 0 is convex and
    // decreasing on s > 0, with its root in [b y, sqrt(a^2x^2 + b^2y^2)]. Safeguarded Newton.
    const S ax = a * x, by = b * y, d2 = a2 - b2;
    S lo = by;
    S hi = std::sqrt(ax * ax + by * by);
    S sv = std::clamp(b2, lo, hi);
    const S tol = std::numeric_limits<S>::epsilon() * S(4);
    for (int it = 0; it < 64; ++it) {
      const S ia = S(1) / (d2 + sv), ib = S(1) / sv;
      const S p = ax * ia, q = by * ib;
      const S f = p * p + q * q - S(1);
      if (f > S(0))
        lo = sv;
      else
        hi = sv;
      if (f == S(0)) break;
      const S df = -S(2) * (p * p * ia + q * q * ib);
      S next = sv - f / df;
      if (!(next > lo && next < hi)) next = S(0.5) * (lo + hi);
      const S step = std::abs(next - sv);
      sv = next;
      if (step <= tol * sv || hi - lo <= tol * sv) break;
    }

    xi = a2 * x / (d2 + sv);
    eta = b2 * y / sv;
  }
  const S su = u < S(0) ? S(-1) : S(1), sv = v < S(0) ? S(-1) : S(1);
  FootPoint<S> r;
  r.foot = Vec2<S>(su * xi, sv * eta);
  Vec2<S> g(su * xi / a2, sv * eta / b2);
  const S gn = g.norm();
  r.normal = gn > S(0) ? Vec2<S>(g / gn) : Vec2<S>(S(1), S(0));
  r.distance = (Vec2<S>(u, v) - r.foot).dot(r.normal);
  return r;
}

/// Sum of squared orthogonal distances, J^T J and J^T d for parameters (cx, cy, a, b, angle).
template <Scalar S>
struct GeometricEval {
  S cost{0};
  Eigen::Matrix<S, 5, 5> jtj{Eigen::Matrix<S, 5, 5>::Zero()};
  Eigen::Matrix<S, 5, 1> jtd{Eigen::Matrix<S, 5, 1>::Zero()};
};

template <Scalar S, Scalar P = S>
inline GeometricEval<S> evaluate(std::span<const Vec2<P>> pts, const Eigen::Matrix<S, 5, 1>& th) noexcept {
  GeometricEval<S> ev;
  const S c = std::cos(th[4]), s = std::sin(th[4]);
  const S ia = S(1) / th[2], ib = S(1) / th[3];
  // The 15 distinct entries of J^T J, accumulated in scalars (faster than a 5x5 rank update).
  S h[15] = {};
  S g[5] = {};
  S cost = 0;
  for (const Vec2<P>& p : pts) {
    const S dx = S(p.x()) - th[0], dy = S(p.y()) - th[1];
    const S u = c * dx + s * dy, v = -s * dx + c * dy;  // R^T (p - centre)
    const FootPoint<S> fp = foot_point(th[2], th[3], u, v);
    const S nu = fp.normal.x(), nv = fp.normal.y();
    const S r[5] = {-(c * nu - s * nv), -(s * nu + c * nv), -nu * fp.foot.x() * ia, -nv * fp.foot.y() * ib,
                    nu * fp.foot.y() - nv * fp.foot.x()};
    const S d = fp.distance;
    cost += d * d;
    int k = 0;
    for (int i = 0; i < 5; ++i) {
      g[i] += r[i] * d;
      for (int j = i; j < 5; ++j) h[k++] += r[i] * r[j];
    }
  }
  ev.cost = cost;
  int k = 0;
  for (int i = 0; i < 5; ++i) {
    ev.jtd[i] = g[i];
    for (int j = i; j < 5; ++j) {
      ev.jtj(i, j) = h[k];
      ev.jtj(j, i) = h[k];
      ++k;
    }
  }
  return ev;
}

/// Wrap the angle into (-pi/2, pi/2].
template <Scalar S>
inline S wrap_half_turn(S t) noexcept {
  const S pi = std::numbers::pi_v<S>;
  t = std::remainder(t, pi);  // [-pi/2, pi/2]
  if (t <= -pi / S(2)) t += pi;
  return t;
}

/// Make a >= b by swapping and turning the angle, then wrap the angle.
template <Scalar S>
inline void canonicalize(Eigen::Matrix<S, 5, 1>& th) noexcept {
  if (th[3] > th[2]) {
    std::swap(th[2], th[3]);
    th[4] += std::numbers::pi_v<S> / S(2);
  }
  th[4] = wrap_half_turn(th[4]);
}

/// Ellipse parameters of a conic (A..F); false when it is not a real ellipse.
template <Scalar S>
inline bool conic_to_parameters(const Eigen::Matrix<S, 6, 1>& k, Eigen::Matrix<S, 5, 1>& th) noexcept {
  const S A = k[0], B = k[1], C = k[2], D = k[3], E = k[4], F = k[5];
  const S det = S(4) * A * C - B * B;
  if (!(det > S(0))) return false;
  const S cx = (B * E - S(2) * C * D) / det;
  const S cy = (B * D - S(2) * A * E) / det;
  const S fc = F + S(0.5) * (D * cx + E * cy);  // conic value at the centre
  // Eigenvalues of [[A, B/2], [B/2, C]].
  const S mean = S(0.5) * (A + C);
  const S rad = std::hypot(S(0.5) * (A - C), S(0.5) * B);
  const S l_small = mean - rad, l_big = mean + rad;  // |l| small -> major axis when A + C > 0
  S sa2, sb2;
  if (mean > S(0)) {
    sa2 = -fc / l_small;
    sb2 = -fc / l_big;
  } else {
    sa2 = -fc / l_big;
    sb2 = -fc / l_small;
  }
  if (!(sa2 > S(0)) || !(sb2 > S(0)) || !std::isfinite(sa2) || !std::isfinite(sb2)) return false;
  // The major axis is the eigenvector of the eigenvalue of smaller magnitude.
  const S lm = mean > S(0) ? l_small : l_big;
  // (A - lm) x + (B/2) y = 0  ->  direction (B/2, lm - A) or (lm - C, B/2).
  Vec2<S> d1(S(0.5) * B, lm - A), d2(lm - C, S(0.5) * B);
  const Vec2<S> dir = d1.squaredNorm() >= d2.squaredNorm() ? d1 : d2;
  const S ang = dir.squaredNorm() > S(0) ? std::atan2(dir.y(), dir.x()) : S(0);
  th << cx, cy, std::sqrt(sa2), std::sqrt(sb2), ang;
  canonicalize(th);
  return std::isfinite(cx) && std::isfinite(cy);
}

/// The unit-norm conic of parameters th, with A + C > 0.
template <Scalar S>
inline Eigen::Matrix<S, 6, 1> parameters_to_conic(const Eigen::Matrix<S, 5, 1>& th) noexcept {
  const S c = std::cos(th[4]), s = std::sin(th[4]);
  const S ia2 = S(1) / (th[2] * th[2]), ib2 = S(1) / (th[3] * th[3]);
  const S A = c * c * ia2 + s * s * ib2;
  const S B = S(2) * c * s * (ia2 - ib2);
  const S C = s * s * ia2 + c * c * ib2;
  const S x0 = th[0], y0 = th[1];
  const S D = -(S(2) * A * x0 + B * y0);
  const S E = -(B * x0 + S(2) * C * y0);
  const S F = A * x0 * x0 + B * x0 * y0 + C * y0 * y0 - S(1);
  Eigen::Matrix<S, 6, 1> k;
  k << A, B, C, D, E, F;
  return k / k.norm();
}

template <Scalar S>
inline Ellipse<S> make_ellipse(const Eigen::Matrix<S, 5, 1>& th, int n) noexcept {
  Ellipse<S> e;
  e.center = Vec2<S>(th[0], th[1]);
  e.a = th[2];
  e.b = th[3];
  e.angle = th[4];
  e.conic = parameters_to_conic(th);
  e.point_count = n;
  return e;
}

/// Fill rms_residual and covariance from an evaluation at the final parameters; reports whether
/// the ellipse is determined.
template <Scalar S>
inline Status fill_quality(Ellipse<S>& e, const GeometricEval<S>& ev, const EllipseFitOptions<S>& opt,
                           S spread, int distinct, S* sigma2_out = nullptr, S* k_out = nullptr) noexcept {
  if (e.a > opt.max_axis_to_spread * spread)
    return fail(Errc::kInsufficientData,
                "fit_ellipse: the arc does not determine the ellipse (run-away axis)");
  const int n = e.point_count;
  // Five points leave no residual degree of freedom: the noise, hence the covariance, is unknown
  // (sigma^2 = 0 would report a perfectly certain ellipse).
  if (n <= 5)
    return fail(Errc::kInsufficientData,
                "fit_ellipse: quality needs more than 5 points (no residual degree of freedom)");
  // Five distinct points, however often repeated, are interpolated: a zero residual says nothing.
  if (distinct <= 5 && !(opt.noise_sigma > S(0)))
    return fail(Errc::kInsufficientData,
                "fit_ellipse: quality needs more than 5 distinct points (no residual degree of freedom)");
  e.rms_residual = std::sqrt(ev.cost / S(n));
  S sigma2;
  if (k_out) *k_out = S(1);
  if (opt.noise_sigma > S(0)) {
    sigma2 = opt.noise_sigma * opt.noise_sigma;
    e.dof = 0;
  } else {
    // Degrees of freedom from the distinct points (counted up to kDistinctCap, beyond it all n).
    const int nu = (distinct < kDistinctCap ? distinct : n) - 5;
    const S k = S(nu) * (std::pow(S(20), S(2) / S(nu)) - S(1)) / (S(2) * std::log(S(20)));
    sigma2 = k * ev.cost / S(n - 5);
    if (k_out) *k_out = k;
    e.dof = nu;
  }
  e.noise_sigma = opt.noise_sigma > S(0) ? opt.noise_sigma : std::sqrt(ev.cost / S(n - 5));
  // Scale the columns so that the inverse is well conditioned whatever the units.
  Eigen::Matrix<S, 5, 1> scale;
  for (int i = 0; i < 5; ++i) scale[i] = ev.jtj(i, i) > S(0) ? S(1) / std::sqrt(ev.jtj(i, i)) : S(0);
  const S angle_cap = std::numbers::pi_v<S> * std::numbers::pi_v<S> / S(12);
  Eigen::Matrix<S, 5, 5> cov = Eigen::Matrix<S, 5, 5>::Zero();
  const S eps = std::numeric_limits<S>::epsilon();
  const bool angle_known = ev.jtj(4, 4) > S(1e4) * eps * (ev.jtj(2, 2) + ev.jtj(3, 3)) * e.a * e.a;
  if (angle_known) {
    const Eigen::Matrix<S, 5, 5> h = scale.asDiagonal() * ev.jtj * scale.asDiagonal();
    Eigen::LDLT<Eigen::Matrix<S, 5, 5>> ldlt(h);
    if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > S(100) * eps))
      return fail(Errc::kInsufficientData,
                  "fit_ellipse: the points do not determine the ellipse (singular J^T J)");
    cov = scale.asDiagonal() * ldlt.solve(Eigen::Matrix<S, 5, 5>::Identity()) * scale.asDiagonal();
  } else {
    // A circle: the angle is free; invert the (centre, axes) block alone.
    const Eigen::Matrix<S, 4, 1> s4 = scale.template head<4>();
    const Eigen::Matrix<S, 4, 4> h =
        s4.asDiagonal() * ev.jtj.template topLeftCorner<4, 4>() * s4.asDiagonal();
    Eigen::LDLT<Eigen::Matrix<S, 4, 4>> ldlt(h);
    if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > S(100) * eps))
      return fail(Errc::kInsufficientData,
                  "fit_ellipse: the points do not determine the ellipse (singular J^T J)");
    cov.template topLeftCorner<4, 4>() =
        s4.asDiagonal() * ldlt.solve(Eigen::Matrix<S, 4, 4>::Identity()) * s4.asDiagonal();
  }
  cov *= sigma2;
  if (sigma2_out) *sigma2_out = sigma2;
  if (!angle_known || cov(4, 4) > angle_cap) cov(4, 4) = angle_cap;
  e.covariance = cov;
  if (!e.covariance.allFinite() || !std::isfinite(e.rms_residual))
    return fail(Errc::kNotFinite, "fit_ellipse: non-finite covariance");
  if (e.center_sigma() > opt.max_center_sigma_ratio * e.a)
    return fail(Errc::kInsufficientData,
                "fit_ellipse: the arc does not determine the ellipse (centre uncertainty)");
  if (e.b < opt.min_minor_to_noise * e.noise_sigma)
    return fail(Errc::kInsufficientData,
                "fit_ellipse: the arc does not determine the ellipse (semi-minor axis within the noise)");
  return ok();
}

/// Normalisation of a point set: centroid and scale (RMS coordinate spread).
template <Scalar S>
struct Normalization {
  Vec2<S> mean;
  S scale;
};

}  // namespace detail

namespace detail {
/// The direct fit's parameters (cx, cy, a, b, angle) and the RMS distance of the points from
/// their centroid (their spread).
template <Scalar S, Scalar P = S>
inline Status direct_fit(std::span<const Vec2<P>> pts, Eigen::Matrix<S, 5, 1>& th, S& spread, int& distinct,
                         Vec2<S>& centroid) noexcept {
  const int n = static_cast<int>(pts.size());
  if (n < 5) return fail(Errc::kInsufficientData, "fit_ellipse: fewer than 5 points");
  // Pass 1: centroid and spread, about the first point for accuracy.
  const Vec2<S> p0 = pts[0].template cast<S>();
  S sx = 0, sy = 0, sxx = 0, syy = 0;
  for (const Vec2<P>& p : pts) {
    const S x = S(p.x()) - p0.x(), y = S(p.y()) - p0.y();
    sx += x;
    sy += y;
    sxx += x * x;
    syy += y * y;
  }
  if (!std::isfinite(sx + sy + sxx + syy)) return fail(Errc::kNotFinite, "fit_ellipse: non-finite point");
  const S inv_n = S(1) / S(n);
  const S mx = sx * inv_n, my = sy * inv_n;
  const S var = std::max(S(0), (sxx * inv_n - mx * mx) + (syy * inv_n - my * my));
  const S eps = std::numeric_limits<S>::epsilon();
  const S mag = std::max({std::abs(p0.x()), std::abs(p0.y()), S(1)});
  if (!(std::sqrt(var) > S(16) * eps * mag)) return fail(Errc::kDegenerate, "fit_ellipse: coincident points");
  const Vec2<S> mean(p0.x() + mx, p0.y() + my);
  const S scale = std::sqrt(var / S(2));
  const S inv_s = S(1) / scale;
  // Distinct points (up to kDistinctCap): closer than a relative 1e-9 of the spread counts as one.
  {
    std::array<Vec2<S>, kDistinctCap> reps;
    const S tol2 = S(1e-18) * var;
    distinct = 0;
    for (int i = 0; i < n && distinct < kDistinctCap; ++i) {
      const Vec2<S> q = pts[static_cast<std::size_t>(i)].template cast<S>();
      bool seen = false;
      for (int k = 0; k < distinct && !seen; ++k)
        seen = (reps[static_cast<std::size_t>(k)] - q).squaredNorm() <= tol2;
      if (!seen) reps[static_cast<std::size_t>(distinct++)] = q;
    }
  }

  // Pass 2: moments of the normalised points up to degree 4.
  S m40 = 0, m31 = 0, m22 = 0, m13 = 0, m04 = 0, m30 = 0, m21 = 0, m12 = 0, m03 = 0, m20 = 0, m11 = 0,
    m02 = 0, m10 = 0, m01 = 0;
  for (const Vec2<P>& p : pts) {
    const S x = (S(p.x()) - mean.x()) * inv_s, y = (S(p.y()) - mean.y()) * inv_s;
    const S xx = x * x, xy = x * y, yy = y * y;
    m40 += xx * xx;
    m31 += xx * xy;
    m22 += xx * yy;
    m13 += xy * yy;
    m04 += yy * yy;
    m30 += xx * x;
    m21 += xx * y;
    m12 += x * yy;
    m03 += yy * y;
    m20 += xx;
    m11 += xy;
    m02 += yy;
    m10 += x;
    m01 += y;
  }
  // Collinear: the 2x2 scatter of the normalised points is (nearly) rank one.
  {
    const S tr = m20 + m02, det = m20 * m02 - m11 * m11;
    const S lmin = S(0.5) * tr - std::sqrt(std::max(S(0), S(0.25) * tr * tr - det));
    if (!(lmin > S(1e3) * eps * tr)) return fail(Errc::kDegenerate, "fit_ellipse: collinear points");
  }
  Mat3<S> s1, s2, s3;
  s1 << m40, m31, m22, m31, m22, m13, m22, m13, m04;
  s2 << m30, m21, m20, m21, m12, m11, m12, m03, m02;
  s3 << m20, m11, m10, m11, m02, m01, m10, m01, S(n);
  Eigen::LDLT<Mat3<S>> s3f(s3);
  if (s3f.info() != Eigen::Success || !(s3f.vectorD().minCoeff() > S(1e3) * eps * S(n)))
    return fail(Errc::kDegenerate, "fit_ellipse: collinear points");
  const Mat3<S> t = -s3f.solve(s2.transpose());
  Mat3<S> red = s1 + s2 * t;  // reduced scatter matrix (symmetric, PSD)
  red = (S(0.5) * (red + red.transpose())).eval();
  {
    Eigen::SelfAdjointEigenSolver<Mat3<S>> es;
    es.computeDirect(red, Eigen::EigenvaluesOnly);
    const Vec3<S> ev = es.eigenvalues();
    if (!(ev[1] > S(1e2) * eps * std::max(ev[2], S(1))))
      return fail(Errc::kDegenerate, "fit_ellipse: fewer than 5 distinct points (conic not unique)");
  }
  // C1^-1 * red with C1 = [[0, 0, 2], [0, -1, 0], [2, 0, 0]].
  Mat3<S> m;
  m.row(0) = S(0.5) * red.row(2);
  m.row(1) = -red.row(1);
  m.row(2) = S(0.5) * red.row(0);
  Eigen::EigenSolver<Mat3<S>> es(m, true);
  if (es.info() != Eigen::Success) return fail(Errc::kDegenerate, "fit_ellipse: eigen decomposition failed");
  int best = -1;
  S best_cond = 0;
  Vec3<S> a1 = Vec3<S>::Zero();
  for (int i = 0; i < 3; ++i) {
    // Only real eigenpairs: the real part of a complex eigenvector is no solution.
    const auto lam = es.eigenvalues()[i];
    if (std::abs(lam.imag()) > S(16) * eps * std::abs(lam)) continue;
    const Vec3<S> v = es.eigenvectors().col(i).real();
    const S nv = v.squaredNorm();
    if (!(nv > S(0))) continue;
    const S cond = (S(4) * v[0] * v[2] - v[1] * v[1]) / nv;
    if (cond > best_cond) {
      best_cond = cond;
      best = i;
      a1 = v;
    }
  }
  if (best < 0 || !(best_cond > S(1e2) * eps))
    return fail(Errc::kDegenerate, "fit_ellipse: no ellipse solution");
  Eigen::Matrix<S, 6, 1> k;
  k.template head<3>() = a1;
  k.template tail<3>() = t * a1;
  if (!conic_to_parameters(k, th)) return fail(Errc::kDegenerate, "fit_ellipse: no ellipse solution");
  th[0] = mean.x() + scale * th[0];
  th[1] = mean.y() + scale * th[1];
  th[2] *= scale;
  th[3] *= scale;
  if (!th.allFinite()) return fail(Errc::kNotFinite, "fit_ellipse: non-finite result");
  spread = std::sqrt(var);
  centroid = mean;
  return ok();
}
}  // namespace detail

/// The direct (ellipse-specific algebraic) fit of Fitzgibbon, Pilu and Fisher in the numerically
/// stable form of Halir and Flusser, on centred and scaled coordinates.
/// Errors: fewer than 5 points (kInsufficientData), non-finite input (kNotFinite), coincident or
/// collinear points or fewer than 5 distinct conic constraints (kDegenerate), no ellipse solution
/// (kDegenerate). With `quality` the RMS orthogonal residual and the covariance are filled in and
/// an undetermined ellipse returns kInsufficientData, as does a noisy open arc (see
/// EllipseFitOptions::profile_max_arc_degrees); without, both stay zero. No allocation.
template <Scalar S>
[[nodiscard]] Result<Ellipse<S>> fit_ellipse_direct(std::span<const Vec2<S>> pts,
                                                    const EllipseFitOptions<S>& opt = {},
                                                    bool quality = true) noexcept;

/// Geometric (orthogonal-distance, maximum-likelihood under isotropic Gaussian noise) fit:
/// Levenberg-Marquardt on (cx, cy, a, b, angle) from the direct fit. The distance Jacobian uses
/// the exact foot points, d(dist)/d(theta) = -n^T d(x_e)/d(theta). Errors as fit_ellipse_direct,
/// plus kInsufficientData when the points do not determine the ellipse (the covariance says the
/// centre is uncertain by more than `max_center_sigma_ratio` semi-major axes, or the fit runs
/// away to an ever longer ellipse). No allocation.
template <Scalar S>
[[nodiscard]] Result<Ellipse<S>> fit_ellipse_geometric(std::span<const Vec2<S>> pts,
                                                       const EllipseFitOptions<S>& opt = {}) noexcept;

namespace detail {

/// Options in the working precision W.
template <Scalar W, Scalar S>
inline EllipseFitOptions<W> options_as(const EllipseFitOptions<S>& o) noexcept {
  EllipseFitOptions<W> r;
  r.method = o.method;
  r.direct_quality = o.direct_quality;
  r.max_iterations = o.max_iterations;
  r.step_tolerance = W(o.step_tolerance);
  r.max_center_sigma_ratio = W(o.max_center_sigma_ratio);
  r.max_axis_to_spread = W(o.max_axis_to_spread);
  r.min_arc_degrees = W(o.min_arc_degrees);
  r.min_minor_to_noise = W(o.min_minor_to_noise);
  r.min_medial_to_noise = W(o.min_medial_to_noise);
  r.min_open_arc_dof = o.min_open_arc_dof;
  r.short_arc_center_sigma_to_minor = W(o.short_arc_center_sigma_to_minor);
  r.min_turning_degrees = W(o.min_turning_degrees);
  r.profile_max_arc_degrees = W(o.profile_max_arc_degrees);
  r.profile_max_radii = W(o.profile_max_radii);
  r.profile_min_arc_degrees = W(o.profile_min_arc_degrees);
  r.noise_sigma = W(o.noise_sigma);
  return r;
}

/// An ellipse in another precision.
template <Scalar S, Scalar W>
inline Ellipse<S> ellipse_as(const Ellipse<W>& e) noexcept {
  Ellipse<S> r;
  r.center = e.center.template cast<S>();
  r.a = S(e.a);
  r.b = S(e.b);
  r.angle = S(e.angle);
  r.conic = e.conic.template cast<S>();
  r.rms_residual = S(e.rms_residual);
  r.covariance = e.covariance.template cast<S>();
  r.noise_sigma = S(e.noise_sigma);
  r.dof = e.dof;
  r.covariance_determined = e.covariance_determined;
  r.point_count = e.point_count;
  r.iterations = e.iterations;
  return r;
}

/// The arc the points cover on the ellipse th, degrees: 360 minus the largest run of empty
/// 5-degree bins of eccentric anomaly.
template <Scalar S, Scalar P>
inline S arc_extent_degrees(std::span<const Vec2<P>> pts, const Eigen::Matrix<S, 5, 1>& th) noexcept {
  constexpr int kBins = 72;
  std::array<bool, kBins> hit{};
  const S c = std::cos(th[4]), s = std::sin(th[4]);
  const S two_pi = S(2) * std::numbers::pi_v<S>;
  for (const Vec2<P>& p : pts) {
    const S dx = S(p.x()) - th[0], dy = S(p.y()) - th[1];
    const S t = std::atan2((-s * dx + c * dy) / th[3], (c * dx + s * dy) / th[2]);  // (-pi, pi]
    const int k = std::clamp(static_cast<int>((t + std::numbers::pi_v<S>) / two_pi * S(kBins)), 0, kBins - 1);
    hit[static_cast<std::size_t>(k)] = true;
  }
  int start = -1;
  for (int k = 0; k < kBins && start < 0; ++k)
    if (hit[static_cast<std::size_t>(k)]) start = k;
  if (start < 0) return S(0);
  int gap = 0, run = 0;
  for (int i = 1; i <= kBins; ++i) {  // circular scan from a hit bin
    if (hit[static_cast<std::size_t>((start + i) % kBins)]) {
      gap = std::max(gap, run);
      run = 0;
    } else {
      ++run;
    }
  }
  return S(360) - S(360) / S(kBins) * S(gap);
}

/// The smallest distance, over the foot points of pts on the ellipse th, from the foot inwards
/// along the normal to the ellipse's medial axis (the part of the major axis where the nearest
/// point of the ellipse jumps to the other side), pixels: b sqrt(sin^2 t + (b/a)^2 cos^2 t) at the
/// foot (a cos t, b sin t); b at the minor vertex, the curvature radius b^2 / a at the major one.
template <Scalar S, Scalar P>
inline S min_medial_distance(std::span<const Vec2<P>> pts, const Eigen::Matrix<S, 5, 1>& th) noexcept {
  const S c = std::cos(th[4]), s = std::sin(th[4]);
  S rmin = std::numeric_limits<S>::infinity();
  for (const Vec2<P>& p : pts) {
    const S dx = S(p.x()) - th[0], dy = S(p.y()) - th[1];
    const FootPoint<S> fp = foot_point(th[2], th[3], c * dx + s * dy, -s * dx + c * dy);
    const S x = fp.foot.x() / th[2], y = fp.foot.y() / th[3];  // (cos t, sin t)
    const S q = th[2] * th[2] * y * y + th[3] * th[3] * x * x;
    rmin = std::min(rmin, th[3] / th[2] * std::sqrt(q));
  }
  return rmin;
}

/// The best circle through the points: how far they turn about its centre and its residual.
template <Scalar S>
struct CircleTurn {
  S degrees{0};  ///< 360 minus the largest empty run of 5-degree bins of polar angle; 0: no circle
  S cost{0};     ///< sum of squared radial distances, squared pixels
};

/// The angle (degrees) the points turn through, measured without the ellipse, about the centre of
/// their best circle (algebraic fit, then Gauss-Newton on the radial distances). A noisy short arc
/// can be fitted by half of a thin ellipse whose 180 degrees of eccentric anomaly hide that the
/// points turn by 45; a circle cannot bend that way, so its turning angle is the arc's.
template <Scalar S, Scalar P>
inline CircleTurn<S> circle_turn(std::span<const Vec2<P>> pts, const Vec2<S>& mean, S scale) noexcept {
  // Kasa fit on normalised points: x^2 + y^2 = 2 cx x + 2 cy y + k.
  Mat3<S> a = Mat3<S>::Zero();
  Vec3<S> r = Vec3<S>::Zero();
  for (const Vec2<P>& p : pts) {
    const Vec3<S> row((S(p.x()) - mean.x()) / scale, (S(p.y()) - mean.y()) / scale, S(1));
    a += row * row.transpose();
    r += row * (row[0] * row[0] + row[1] * row[1]);
  }
  Eigen::LDLT<Mat3<S>> f(a);
  if (f.info() != Eigen::Success) return {};
  const Vec3<S> k = f.solve(r);
  Vec2<S> c(S(0.5) * k[0], S(0.5) * k[1]);
  S rad = std::sqrt(std::max(S(0), k[2] + c.squaredNorm()));
  for (int it = 0; it < 20 && rad > S(0); ++it) {  // geometric refinement (Kasa is biased small)
    Mat3<S> h = Mat3<S>::Zero();
    Vec3<S> g = Vec3<S>::Zero();
    for (const Vec2<P>& p : pts) {
      const Vec2<S> d((S(p.x()) - mean.x()) / scale - c.x(), (S(p.y()) - mean.y()) / scale - c.y());
      const S dn = d.norm();
      if (!(dn > S(0))) continue;
      const Vec3<S> j(-d.x() / dn, -d.y() / dn, S(-1));
      h += j * j.transpose();
      g += j * (dn - rad);
    }
    Eigen::LDLT<Mat3<S>> hf(h);
    const Vec3<S> step = -hf.solve(g);
    if (hf.info() != Eigen::Success || !step.allFinite()) break;
    c += step.template head<2>();
    rad += step[2];
    if (step.norm() <= S(1e-10) * std::max(rad, S(1))) break;
  }
  if (!(rad > S(0)) || !c.allFinite()) return {};
  CircleTurn<S> out;
  constexpr int kBins = 72;
  std::array<bool, kBins> hit{};
  const S two_pi = S(2) * std::numbers::pi_v<S>;
  for (const Vec2<P>& p : pts) {
    const S t = std::atan2((S(p.y()) - mean.y()) / scale - c.y(), (S(p.x()) - mean.x()) / scale - c.x());
    const int b = std::clamp(static_cast<int>((t + std::numbers::pi_v<S>) / two_pi * S(kBins)), 0, kBins - 1);
    hit[static_cast<std::size_t>(b)] = true;
    const S d =
        std::hypot((S(p.x()) - mean.x()) / scale - c.x(), (S(p.y()) - mean.y()) / scale - c.y()) - rad;
    out.cost += d * d * scale * scale;
  }
  int start = -1;
  for (int b = 0; b < kBins && start < 0; ++b)
    if (hit[static_cast<std::size_t>(b)]) start = b;
  if (start < 0) return {};
  int gap = 0, run = 0;
  for (int i = 1; i <= kBins; ++i) {
    if (hit[static_cast<std::size_t>((start + i) % kBins)]) {
      gap = std::max(gap, run);
      run = 0;
    } else {
      ++run;
    }
  }
  out.degrees = S(360) - S(360) / S(kBins) * S(gap);
  return out;
}

/// kInsufficientData when, on an open noisy arc, the noise reaches across the ellipse's medial axis
/// (see EllipseFitOptions::min_medial_to_noise).
template <Scalar S, Scalar P>
inline Status check_medial(std::span<const Vec2<P>> pts, const Eigen::Matrix<S, 5, 1>& th,
                           const Ellipse<S>& e, const EllipseFitOptions<S>& opt) noexcept {
  if (!(opt.min_medial_to_noise > S(0)) || e.center_sigma() <= opt.short_arc_center_sigma_to_minor * e.b)
    return ok();
  if (!(arc_extent_degrees(pts, th) < opt.profile_max_arc_degrees)) return ok();
  if (!(min_medial_distance(pts, th) < opt.min_medial_to_noise * e.noise_sigma)) return ok();
  return fail(Errc::kInsufficientData,
              "fit_ellipse: the noise reaches across the ellipse on an open arc (medial distance below "
              "min_medial_to_noise sigmas)");
}

/// kInsufficientData for a short, noisy arc (see EllipseFitOptions::min_arc_degrees and
/// min_turning_degrees).
template <Scalar S, Scalar P>
inline Status check_arc(std::span<const Vec2<P>> pts, const Eigen::Matrix<S, 5, 1>& th, const Ellipse<S>& e,
                        const EllipseFitOptions<S>& opt, const Vec2<S>& mean, S spread,
                        bool arc_gate = true) noexcept {
  if (e.center_sigma() <= opt.short_arc_center_sigma_to_minor * e.b) return ok();
  const S extent = arc_extent_degrees(pts, th);
  if (arc_gate && opt.min_arc_degrees > S(0) && extent < opt.min_arc_degrees)
    return fail(
        Errc::kInsufficientData,
        "fit_ellipse: the arc is too short for its noise (covariance unreliable below min_arc_degrees)");
  // A closed contour (both sides of a thin ellipse) is no short arc, though no circle follows it.
  if (!(opt.min_turning_degrees > S(0)) || !(extent < S(300)) || !(spread > S(0))) return ok();
  const CircleTurn<S> circ = circle_turn(pts, mean, spread);
  if (!(circ.degrees < opt.min_turning_degrees)) return ok();
  // Refuse only when the circle explains the points about as well as the ellipse: the F(2, nu) test
  // of the two extra parameters does not reject it at 99.9 % (quantile nu/2 ((0.001)^(-2/nu) - 1)).
  const int n = e.point_count;
  const S ecost = e.rms_residual * e.rms_residual * S(n);
  const S nu = S(e.dof > 0 ? e.dof : n - 5);
  if (e.dof == 0 && e.noise_sigma > S(0)) {  // known noise: chi^2(2) at 99.9 % is 13.8
    if ((circ.cost - ecost) / (e.noise_sigma * e.noise_sigma) > S(13.8155)) return ok();
  } else if (nu > S(0) && ecost > S(0)) {
    const S f = (circ.cost - ecost) / S(2) / (ecost / nu);
    const S f999 = nu / S(2) * (std::pow(S(1e-3), -S(2) / nu) - S(1));
    if (f > f999) return ok();
  }
  return fail(Errc::kInsufficientData,
              "fit_ellipse: the points turn too little for their noise (covariance unreliable below "
              "min_turning_degrees)");
}

/// Levenberg-Marquardt on the orthogonal distances from th (in: the start, out: the minimum; ev
/// its evaluation, it the iterations); kInsufficientData when the major axis runs away.
template <Scalar S, Scalar P>
inline Status refine(std::span<const Vec2<P>> pts, Eigen::Matrix<S, 5, 1>& th, GeometricEval<S>& ev, int& it,
                     const EllipseFitOptions<S>& opt, S spread) noexcept {
  ev = evaluate(pts, th);
  // Gauss-Newton steps first (lambda = 0): the direct fit starts close, and damping would freeze
  // the ill-conditioned directions of short arcs. Marquardt damping only after a failed step.
  S lambda = S(0);
  it = 0;
  bool done = false;
  for (; it < opt.max_iterations && !done; ++it) {
    bool accepted = false;
    for (int tries = 0; tries < 16; ++tries) {
      // Solve on the diagonally scaled system, so that units (pixels, radians) do not matter.
      Eigen::Matrix<S, 5, 1> sc;
      for (int i = 0; i < 5; ++i) sc[i] = ev.jtj(i, i) > S(0) ? S(1) / std::sqrt(ev.jtj(i, i)) : S(1);
      Eigen::Matrix<S, 5, 5> h = sc.asDiagonal() * ev.jtj * sc.asDiagonal();
      h.diagonal().array() += lambda;
      Eigen::LDLT<Eigen::Matrix<S, 5, 5>> ldlt(h);
      const Eigen::Matrix<S, 5, 1> step = -(sc.asDiagonal() * ldlt.solve(sc.asDiagonal() * ev.jtd)).eval();
      // Predicted decrease of the cost; when it is below rounding, the minimum is reached.
      const S predicted = -step.dot(ev.jtd);
      if (step.allFinite() && predicted <= S(16) * std::numeric_limits<S>::epsilon() * ev.cost) {
        accepted = true;
        done = true;
        break;
      }
      Eigen::Matrix<S, 5, 1> cand = th + step;
      if (!step.allFinite() || !(cand[2] > S(0)) || !(cand[3] > S(0))) {
        lambda = std::max(lambda * S(10), S(1e-6));
        continue;
      }
      canonicalize(cand);
      const GeometricEval<S> ev2 = evaluate(pts, cand);
      if (ev2.cost <= ev.cost) {
        const S rel = std::max(step.template head<4>().cwiseAbs().maxCoeff() / th[2], std::abs(step[4]));
        const bool tiny_gain = ev.cost - ev2.cost <= S(4) * std::numeric_limits<S>::epsilon() * ev.cost;
        const bool undamped = lambda == S(0);
        th = cand;
        ev = ev2;
        lambda = lambda < S(1e-5) ? S(0) : lambda * S(0.1);
        accepted = true;
        if ((rel <= opt.step_tolerance && undamped) || tiny_gain) done = true;
        break;
      }
      lambda = std::max(lambda * S(10), S(1e-6));
    }
    if (!accepted) done = true;  // no step lowers the cost: a minimum to working precision
    if (th[2] > opt.max_axis_to_spread * spread)
      return fail(Errc::kInsufficientData,
                  "fit_ellipse: the arc does not determine the ellipse (run-away axis)");
  }
  return ok();
}

/// A point of the centre's profile cost: the sum of squared orthogonal distances minimised over
/// (the centre's component across v, a, b, angle) with the centre's component along the unit
/// vector v held at c0 + u v. th is the start on input and the minimiser on output; Levenberg-
/// Marquardt stops when a step gains less than `stop`. Infinity when no valid ellipse is reached.
template <Scalar S, Scalar P>
inline S profile_point(std::span<const Vec2<P>> pts, const Vec2<S>& c0, const Vec2<S>& v, S u,
                       Eigen::Matrix<S, 5, 1>& th, S stop) noexcept {
  const Vec2<S> vp(-v.y(), v.x());
  const S w = (th.template head<2>() - c0).dot(vp);
  th.template head<2>() = c0 + u * v + w * vp;
  if (!(th[2] > S(0)) || !(th[3] > S(0))) return std::numeric_limits<S>::infinity();
  canonicalize(th);
  // The free parameters (w, a, b, angle) map to theta through t.
  Eigen::Matrix<S, 5, 4> t = Eigen::Matrix<S, 5, 4>::Zero();
  t(0, 0) = vp.x();
  t(1, 0) = vp.y();
  t(2, 1) = t(3, 2) = t(4, 3) = S(1);
  GeometricEval<S> ev = evaluate(pts, th);
  S lambda = 0;
  for (int it = 0; it < 12; ++it) {
    const Eigen::Matrix<S, 4, 4> h = t.transpose() * ev.jtj * t;
    const Eigen::Matrix<S, 4, 1> g = t.transpose() * ev.jtd;
    Eigen::Matrix<S, 4, 1> sc;
    for (int i = 0; i < 4; ++i) sc[i] = h(i, i) > S(0) ? S(1) / std::sqrt(h(i, i)) : S(1);
    bool accepted = false, converged = false;
    S gain = 0;
    for (int tries = 0; tries < 10 && !accepted; ++tries) {
      Eigen::Matrix<S, 4, 4> hs = sc.asDiagonal() * h * sc.asDiagonal();
      hs.diagonal().array() += lambda;
      const Eigen::Matrix<S, 4, 1> step = -(sc.asDiagonal() * hs.ldlt().solve(sc.asDiagonal() * g)).eval();
      // The Gauss-Newton model's decrease: below `stop`, the minimum is reached without evaluating.
      if (step.allFinite() && -(step.dot(g) + S(0.5) * step.dot(h * step)) < stop) {
        converged = true;
        break;
      }
      Eigen::Matrix<S, 5, 1> cand = th + t * step;
      if (!step.allFinite() || !(cand[2] > S(0)) || !(cand[3] > S(0))) {
        lambda = std::max(lambda * S(10), S(1e-6));
        continue;
      }
      canonicalize(cand);
      const GeometricEval<S> ev2 = evaluate(pts, cand);
      if (ev2.cost <= ev.cost) {
        gain = ev.cost - ev2.cost;
        th = cand;
        ev = ev2;
        lambda = lambda < S(1e-5) ? S(0) : lambda * S(0.1);
        accepted = true;
      } else {
        lambda = std::max(lambda * S(10), S(1e-6));
      }
    }
    if (converged || !accepted || gain < stop) break;
  }
  return ev.cost;
}

/// The profile check (see EllipseFitOptions::profile_max_arc_degrees): walks the centre's profile
/// cost outwards along the major axis of its covariance, on both sides, and widens e.covariance so
/// that its 95 % region holds the profile's; kInsufficientData when the profile does not rise to
/// the region's level within profile_max_radii half-widths or falls below the fit's cost. ev is
/// the evaluation at th (the minimum) and sigma2 the variance factor of the covariance.
template <Scalar S, Scalar P>
inline Status check_profile(std::span<const Vec2<P>> pts, const Eigen::Matrix<S, 5, 1>& th, Ellipse<S>& e,
                            const GeometricEval<S>& ev, S sigma2, S kf, const EllipseFitOptions<S>& opt,
                            bool& checked) noexcept {
  checked = false;
  if (!(opt.profile_max_arc_degrees > S(0)) || !(sigma2 > S(0)) || !(kf > S(0))) return ok();
  if (e.center_sigma() <= opt.short_arc_center_sigma_to_minor * e.b) return ok();
  if (!(arc_extent_degrees(pts, th) < opt.profile_max_arc_degrees)) return ok();
  const S q = S(5.991464547107979);  // chi^2(2) 95 % quantile
  // The linearisation is checked at the noise estimate taken as known (chi^2 level); the F factor kf
  // of an estimated noise is applied again afterwards.
  const S level = q * sigma2 / kf;  // the cost's rise at the region's edge in the quadratic model
  Eigen::Matrix<S, 5, 5> cov = e.covariance / kf;
  Eigen::SelfAdjointEigenSolver<Mat2<S>> es;
  es.computeDirect(Mat2<S>(cov.template topLeftCorner<2, 2>()));
  const S lmax = es.eigenvalues()[1];
  if (!(lmax > S(0))) return ok();
  const Vec2<S> v = es.eigenvectors().col(1);
  checked = true;
  const S r = std::sqrt(q * lmax);  // half-width of the 95 % region along v
  // The quadratic model's profile path: theta moves by cov [v; 0] / lmax per pixel along v.
  const Eigen::Matrix<S, 5, 1> path = cov.template leftCols<2>() * v / lmax;
  const Vec2<S> c0 = th.template head<2>();
  // Widen cov (rank one) until the centre offset of delta is inside its 95 % region.
  auto widen = [&](Eigen::Matrix<S, 5, 1> delta) {
    delta[4] = wrap_half_turn(delta[4]);
    const Mat2<S> c = cov.template topLeftCorner<2, 2>();
    const S det = c(0, 0) * c(1, 1) - c(0, 1) * c(1, 0);
    const Vec2<S> dc = delta.template head<2>();
    const S m =
        (c(1, 1) * dc.x() * dc.x() - S(2) * c(0, 1) * dc.x() * dc.y() + c(0, 0) * dc.y() * dc.y()) / det;
    if (m > q) cov += (m - q) / (q * m) * delta * delta.transpose();
  };
  const Status short_in_region = fail(
      Errc::kInsufficientData,
      "fit_ellipse: the arc is too short on an ellipse inside the 95 % region (profile_min_arc_degrees)");
  for (const S side : {S(-1), S(1)}) {
    Eigen::Matrix<S, 5, 1> cur = th, before = th;
    S prev_u = 0, prev_d = 0, before_u = 0;
    bool reached = false;
    // The side ends where the profile crosses the level: beyond it the region is not affected.
    for (S s = 1; s <= opt.profile_max_radii * (S(1) + S(1e-6)) && !reached; s *= S(2)) {
      const S u = side * s * r;
      // Start from the quadratic model's path, then from the secant of the last two minimisers.
      Eigen::Matrix<S, 5, 1> at;
      if (prev_u == S(0)) {
        at = th + u * path;
      } else {
        Eigen::Matrix<S, 5, 1> sec = cur - before;
        sec[4] = wrap_half_turn(sec[4]);
        at = cur + (u - prev_u) / (prev_u - before_u) * sec;
      }
      const S cost = profile_point(pts, c0, v, u, at, S(1e-3) * level);
      if (!std::isfinite(cost)) break;
      const S d = (cost - ev.cost) / level;
      if (d < S(-1e-3))
        return fail(Errc::kInsufficientData,
                    "fit_ellipse: a lower cost lies inside the covariance's 95 % region (a local minimum)");
      if (d <= S(1)) {
        if (arc_extent_degrees(pts, at) < opt.profile_min_arc_degrees) return short_in_region;
        widen(at - th);
      } else {
        // The edge, between the last point inside and this one (linear in sqrt(rise), exact for
        // a quadratic profile).
        const S d0 = std::sqrt(std::max(prev_d, S(0)));
        Eigen::Matrix<S, 5, 1> step = at - cur;
        step[4] = wrap_half_turn(step[4]);
        const Eigen::Matrix<S, 5, 1> edge = (cur - th) + (S(1) - d0) / (std::sqrt(d) - d0) * step;
        widen(edge);
        if (arc_extent_degrees(pts, Eigen::Matrix<S, 5, 1>(th + edge)) < opt.profile_min_arc_degrees)
          return short_in_region;
        reached = true;
      }
      before = cur;
      before_u = prev_u;
      cur = at;
      prev_u = u;
      prev_d = d;
    }
    if (!reached)
      return fail(
          Errc::kInsufficientData,
          "fit_ellipse: the centre's profile cost stays below the 95 % level beyond profile_max_radii "
          "(first-order covariance invalid)");
  }
  cov *= kf;
  const S angle_cap = std::numbers::pi_v<S> * std::numbers::pi_v<S> / S(12);
  if (cov(4, 4) > angle_cap) {  // a congruence keeps cov positive semi-definite
    const S f = std::sqrt(angle_cap / cov(4, 4));
    cov.row(4) *= f;
    cov.col(4) *= f;
  }
  if (!cov.allFinite()) return fail(Errc::kNotFinite, "fit_ellipse: non-finite covariance");
  e.covariance = cov;
  if (e.center_sigma() > opt.max_center_sigma_ratio * e.a)
    return fail(Errc::kInsufficientData,
                "fit_ellipse: the arc does not determine the ellipse (centre uncertainty of the profile)");
  return ok();
}

/// One residual degree of freedom cannot judge an open arc: its noise estimate is luck, and the
/// gates passed the fits whose estimate happened to be small. Keep the fit, not a false bound (see
/// EllipseFitOptions::min_open_arc_dof).
template <Scalar S, Scalar P>
inline void flag_few_dof(std::span<const Vec2<P>> pts, const Eigen::Matrix<S, 5, 1>& th, Ellipse<S>& e,
                         const EllipseFitOptions<S>& opt) noexcept {
  if (opt.noise_sigma > S(0) || !(e.dof < opt.min_open_arc_dof)) return;
  if (!(arc_extent_degrees(pts, th) < opt.profile_max_arc_degrees)) return;
  e.covariance_determined = false;
  e.covariance.setZero();
  e.covariance.diagonal().setConstant(std::numeric_limits<S>::infinity());
}

template <Scalar S, Scalar P>
inline Result<Ellipse<S>> fit_direct(std::span<const Vec2<P>> pts, const EllipseFitOptions<S>& opt,
                                     bool quality) noexcept {
  Eigen::Matrix<S, 5, 1> th;
  S spread = 0;
  int distinct = 0;
  Vec2<S> centroid;
  TROCAR_TRY(detail::direct_fit(pts, th, spread, distinct, centroid));
  Ellipse<S> e = detail::make_ellipse(th, static_cast<int>(pts.size()));
  if (quality) {
    const detail::GeometricEval<S> ev = detail::evaluate(pts, th);
    TROCAR_TRY(detail::fill_quality(e, ev, opt, spread, distinct));
    TROCAR_TRY(detail::check_arc(pts, th, e, opt, centroid, spread));
    // The direct estimate is no minimum of the orthogonal cost, so its profile cannot be walked:
    // on an open noisy arc its first-order covariance stays unchecked, and is not returned.
    if (opt.profile_max_arc_degrees > S(0) && e.center_sigma() > opt.short_arc_center_sigma_to_minor * e.b &&
        arc_extent_degrees(pts, th) < opt.profile_max_arc_degrees)
      return fail(
          Errc::kInsufficientData,
          "fit_ellipse: the direct fit's covariance is unchecked on an open noisy arc (use kGeometric, "
          "or no quality)");
    flag_few_dof(pts, th, e, opt);
  }
  return e;
}

template <Scalar S, Scalar P>
inline Result<Ellipse<S>> fit_geometric(std::span<const Vec2<P>> pts,
                                        const EllipseFitOptions<S>& opt) noexcept {
  const int n = static_cast<int>(pts.size());
  Eigen::Matrix<S, 5, 1> th;
  S spread = 0;  // to detect a run-away towards an infinitely long ellipse
  int distinct = 0;
  Vec2<S> centroid;
  TROCAR_TRY(detail::direct_fit(pts, th, spread, distinct, centroid));
  detail::GeometricEval<S> ev;
  int it = 0;
  TROCAR_TRY(detail::refine(pts, th, ev, it, opt, spread));
  if (!th.allFinite()) return fail(Errc::kNotFinite, "fit_ellipse: non-finite result");
  Ellipse<S> e = detail::make_ellipse(th, n);
  e.iterations = it;
  S sigma2 = 0, kf = 1;
  TROCAR_TRY(detail::fill_quality(e, ev, opt, spread, distinct, &sigma2, &kf));
  TROCAR_TRY(detail::check_medial(pts, th, e, opt));
  bool profiled = false;
  TROCAR_TRY(detail::check_profile(pts, th, e, ev, sigma2, kf, opt, profiled));
  // The arc rule on the estimate alone keeps the over-curved fits of an arc just below
  // min_arc_degrees; where the profile check ran, it applied the rule to the whole region instead.
  TROCAR_TRY(detail::check_arc(pts, th, e, opt, centroid, spread, !profiled));
  flag_few_dof(pts, th, e, opt);
  return e;
}

}  // namespace detail

// Both precisions compute in double: float's 24 bits cannot separate the conic of a short arc
// (the direct fit's scatter matrix is nearly singular there).
template <Scalar S>
Result<Ellipse<S>> fit_ellipse_direct(std::span<const Vec2<S>> pts, const EllipseFitOptions<S>& opt,
                                      bool quality) noexcept {
  if constexpr (std::is_same_v<S, double>) {
    return detail::fit_direct<double, S>(pts, opt, quality);
  } else {
    auto r = detail::fit_direct<double, S>(pts, detail::options_as<double>(opt), quality);
    if (!r) return r.error();
    return detail::ellipse_as<S>(*r);
  }
}

template <Scalar S>
Result<Ellipse<S>> fit_ellipse_geometric(std::span<const Vec2<S>> pts,
                                         const EllipseFitOptions<S>& opt) noexcept {
  if constexpr (std::is_same_v<S, double>) {
    return detail::fit_geometric<double, S>(pts, opt);
  } else {
    EllipseFitOptions<double> o = detail::options_as<double>(opt);
    o.step_tolerance = std::min(o.step_tolerance, 1e-10);  // the float default is float's, not double's
    auto r = detail::fit_geometric<double, S>(pts, o);
    if (!r) return r.error();
    return detail::ellipse_as<S>(*r);
  }
}

/// Fit an ellipse with the method of `opt` (geometric by default). See fit_ellipse_direct() and
/// fit_ellipse_geometric() for the errors. Results do not depend on the order of the points
/// (up to rounding of the sums).
template <Scalar S>
[[nodiscard]] Result<Ellipse<S>> fit_ellipse(std::span<const Vec2<S>> pts,
                                             const EllipseFitOptions<S>& opt = {}) noexcept {
  if (opt.method == EllipseMethod::kDirect) return fit_ellipse_direct(pts, opt, opt.direct_quality);
  return fit_ellipse_geometric(pts, opt);
}

/// Signed orthogonal distance of `p` to the ellipse (positive outside).
template <Scalar S>
[[nodiscard]] S orthogonal_distance(const Ellipse<S>& e, const Vec2<S>& p) noexcept {
  const S c = std::cos(e.angle), s = std::sin(e.angle);
  const Vec2<S> d = p - e.center;
  return detail::foot_point(e.a, e.b, c * d.x() + s * d.y(), -s * d.x() + c * d.y()).distance;
}

}  // namespace trocar::geometry
