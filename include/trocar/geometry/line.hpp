// 2-D lines in the image: construction, total-least-squares fitting and the weighted
// least-squares intersection of several lines with its conditioning. Used for o_q, the image of
// the incision point, as the meeting point of the tool-axis images (Krupa 2003 §IV.A).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <span>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::geometry {

/// An oriented 2-D line n·x + c = 0 with a unit normal n. direction() is n rotated by -90°,
/// so that with u right and v down the normal points to the right of the direction.
template <Scalar S>
struct Line2 {
  Vec2<S> normal{S(0), S(1)};
  S offset{S(0)};

  /// The line through two distinct points, directed from a to b.
  [[nodiscard]] static Result<Line2> through(const Vec2<S>& a, const Vec2<S>& b) noexcept {
    if (!a.allFinite() || !b.allFinite()) return fail(Errc::kNotFinite, "Line2::through: non-finite point");
    const Vec2<S> d = b - a;
    const S len = d.norm();
    if (!(len > S(0))) return fail(Errc::kDegenerate, "Line2::through: the two points coincide");
    Line2 l;
    l.normal = Vec2<S>(-d.y(), d.x()) / len;
    l.offset = -l.normal.dot(a);
    return l;
  }

  /// The line a u + b v + c = 0 (coefficients need not be normalised).
  [[nodiscard]] static Result<Line2> from_coefficients(S a, S b, S c) noexcept {
    using std::hypot;
    using std::isfinite;
    if (!isfinite(a) || !isfinite(b) || !isfinite(c))
      return fail(Errc::kNotFinite, "Line2::from_coefficients: non-finite coefficient");
    const S len = hypot(a, b);
    if (!(len > S(0))) return fail(Errc::kDegenerate, "Line2::from_coefficients: a and b are both zero");
    Line2 l;
    l.normal = Vec2<S>(a, b) / len;
    l.offset = c / len;
    return l;
  }

  /// Unit direction of the line.
  [[nodiscard]] Vec2<S> direction() const noexcept { return Vec2<S>(normal.y(), -normal.x()); }
  /// Signed distance of x from the line (positive on the side the normal points to).
  [[nodiscard]] S signed_distance(const Vec2<S>& x) const noexcept { return normal.dot(x) + offset; }
  /// Orthogonal projection of x onto the line.
  [[nodiscard]] Vec2<S> project(const Vec2<S>& x) const noexcept { return x - signed_distance(x) * normal; }
  /// The same line with the opposite orientation.
  [[nodiscard]] Line2 reversed() const noexcept { return Line2{-normal, -offset}; }
};

/// A total-least-squares line fit and what is needed to judge it.
template <Scalar S>
struct LineFit {
  Line2<S> line;                      ///< the fitted line (directed along the principal axis)
  Vec2<S> centroid{Vec2<S>::Zero()};  ///< weighted centroid of the points (on the line)
  S weight_sum{S(0)};                 ///< sum of the weights (the number of points if unweighted)
  S spread{S(0)};                     ///< sum of w t^2 of the points' coordinates t along the line
  S rms_residual{S(0)};               ///< weighted rms of the orthogonal distances
  S max_residual{S(0)};               ///< largest orthogonal distance of a point from the line

  /// Variance of the fitted line's orthogonal offset at the point x, for isotropic point noise
  /// of standard deviation sigma: sigma^2 (1/W + t^2 / spread), t the coordinate of x along the
  /// line from the centroid. With weights equal to inverse variances, pass sigma = 1.
  [[nodiscard]] S offset_variance_at(const Vec2<S>& x, S sigma = S(1)) const noexcept {
    const S t = line.direction().dot(x - centroid);
    return sigma * sigma * (S(1) / weight_sum + t * t / spread);
  }
};

/// Total-least-squares (orthogonal) line through two or more points, optionally weighted.
/// Fails with kInsufficientData (fewer than two points), kNotFinite, kInvalidArgument (negative
/// or mismatched weights) or kDegenerate (coincident points or no dominant direction).
template <Scalar S>
[[nodiscard]] Result<LineFit<S>> fit_line(std::span<const Vec2<S>> points,
                                          std::span<const S> weights = {}) noexcept {
  using std::abs;
  using std::hypot;
  using std::isfinite;
  using std::sqrt;
  if (points.size() < 2) return fail(Errc::kInsufficientData, "fit_line: need at least two points");
  if (!weights.empty() && weights.size() != points.size())
    return fail(Errc::kInvalidArgument, "fit_line: one weight per point");
  S W = S(0);
  Vec2<S> m = Vec2<S>::Zero();
  for (std::size_t i = 0; i < points.size(); ++i) {
    const S w = weights.empty() ? S(1) : weights[i];
    if (!points[i].allFinite() || !isfinite(w)) return fail(Errc::kNotFinite, "fit_line: non-finite input");
    if (w < S(0)) return fail(Errc::kInvalidArgument, "fit_line: negative weight");
    W += w;
    m += w * points[i];
  }
  if (!(W > S(0))) return fail(Errc::kInvalidArgument, "fit_line: the weights sum to zero");
  m /= W;
  S sxx = S(0), sxy = S(0), syy = S(0);
  for (std::size_t i = 0; i < points.size(); ++i) {
    const S w = weights.empty() ? S(1) : weights[i];
    const Vec2<S> q = points[i] - m;
    sxx += w * q.x() * q.x();
    sxy += w * q.x() * q.y();
    syy += w * q.y() * q.y();
  }
  const S half_trace = S(0.5) * (sxx + syy);
  const S root = hypot(S(0.5) * (sxx - syy), sxy);
  const S lmax = half_trace + root;
  const S lmin = half_trace - root < S(0) ? S(0) : half_trace - root;
  // Coincident points, or a scatter without a dominant direction (relative to the precision).
  if (!(lmax > S(0))) return fail(Errc::kDegenerate, "fit_line: all points coincide");
  if (!(root > S(64) * Eigen::NumTraits<S>::epsilon() * lmax))
    return fail(Errc::kDegenerate, "fit_line: the points have no dominant direction");
  // Eigenvector of lambda_max: either column of (S - lambda_min I), whichever is longer.
  const Vec2<S> c0(sxx - lmin, sxy), c1(sxy, syy - lmin);
  const Vec2<S> d = (c0.squaredNorm() >= c1.squaredNorm() ? c0 : c1).normalized();
  LineFit<S> f;
  f.line.normal = Vec2<S>(-d.y(), d.x());
  f.line.offset = -f.line.normal.dot(m);
  f.centroid = m;
  f.weight_sum = W;
  f.spread = lmax;
  f.rms_residual = sqrt(lmin / W);
  for (const Vec2<S>& p : points) f.max_residual = std::max(f.max_residual, abs(f.line.signed_distance(p)));
  return f;
}

/// Options of the least-squares intersection.
template <Scalar S>
struct IntersectionOptions {
  /// Smallest accepted effective angle between the lines (radians). For two equally weighted
  /// lines it is their angle; in general 2 atan(sqrt(lambda_min / lambda_max)) of the normal matrix.
  S min_angle{S(0.0174533)};  // 1 degree
};

/// The weighted least-squares meeting point of two or more lines, with its quality.
template <Scalar S>
struct LineIntersection {
  Vec2<S> point{Vec2<S>::Zero()};
  /// Inverse of the normal matrix sum w n n^T: the covariance of `point` when each weight is the
  /// inverse variance of its line's orthogonal offset near the intersection.
  Mat2<S> covariance{Mat2<S>::Zero()};
  S condition{S(1)};        ///< lambda_max / lambda_min of the normal matrix (1 = orthogonal pair)
  S effective_angle{S(0)};  ///< 2 atan(1 / sqrt(condition)), radians
  S chi2{S(0)};             ///< sum w r^2 of the lines' signed distances r to `point`
  S rms_residual{S(0)};     ///< sqrt(chi2 / sum w), pixels
  std::size_t count{0};     ///< number of lines used (weight > 0)
};

namespace detail {

/// Accumulated normal equations sum w n n^T x = -sum w c n of a line intersection.
template <Scalar S>
struct NormalEquations {
  Mat2<S> M{Mat2<S>::Zero()};
  Vec2<S> b{Vec2<S>::Zero()};
  S W{S(0)};
  std::size_t count{0};

  [[nodiscard]] Status add(const Line2<S>& l, S w) noexcept {
    using std::isfinite;
    using std::sqrt;
    if (!l.normal.allFinite() || !isfinite(l.offset) || !isfinite(w))
      return fail(Errc::kNotFinite, "intersect_lines: non-finite line or weight");
    if (w < S(0)) return fail(Errc::kInvalidArgument, "intersect_lines: negative weight");
    if (w == S(0)) return ok();
    const S n2 = l.normal.squaredNorm();
    if (!(n2 > S(0))) return fail(Errc::kInvalidArgument, "intersect_lines: a line has a zero normal");
    // Normalise here so that lines built by hand with non-unit normals still work.
    const S inv = S(1) / sqrt(n2);
    const Vec2<S> n = l.normal * inv;
    M += w * n * n.transpose();
    b -= w * (l.offset * inv) * n;
    W += w;
    ++count;
    return ok();
  }

  /// Point, covariance and conditioning (chi2 and rms are left to the caller).
  [[nodiscard]] Result<LineIntersection<S>> solve(const IntersectionOptions<S>& options) const noexcept {
    using std::atan;
    using std::hypot;
    using std::sqrt;
    if (count < 2) return fail(Errc::kInsufficientData, "intersect_lines: need at least two lines");
    const S half_trace = S(0.5) * (M(0, 0) + M(1, 1));
    const S root = hypot(S(0.5) * (M(0, 0) - M(1, 1)), M(0, 1));
    const S lmax = half_trace + root;
    const S lmin = half_trace - root;
    if (!(lmax > S(0)) || !(lmin > S(0)))
      return fail(Errc::kDegenerate, "intersect_lines: the lines are parallel");
    const S angle = S(2) * atan(sqrt(lmin / lmax));
    if (!(angle >= options.min_angle))
      return fail(Errc::kDegenerate, "intersect_lines: the lines are nearly parallel (ill-conditioned)");
    const S det = M(0, 0) * M(1, 1) - M(0, 1) * M(1, 0);
    Mat2<S> Minv;
    Minv << M(1, 1), -M(0, 1), -M(1, 0), M(0, 0);
    Minv /= det;
    LineIntersection<S> r;
    r.point = Minv * b;
    if (!r.point.allFinite() || !Minv.allFinite())
      return fail(Errc::kNotFinite, "intersect_lines: non-finite intersection");
    r.covariance = Minv;
    r.condition = lmax / lmin;
    r.effective_angle = angle;
    r.count = count;
    return r;
  }
};

}  // namespace detail

/// Weighted least-squares intersection: the point x minimising sum_i w_i (n_i·x + c_i)^2.
/// Fails with kInsufficientData (fewer than two lines of positive weight), kNotFinite,
/// kInvalidArgument (negative or mismatched weights) or kDegenerate when the lines are
/// (nearly) parallel, i.e. their effective angle is below options.min_angle. noexcept, no allocation.
template <Scalar S>
[[nodiscard]] Result<LineIntersection<S>> intersect_lines(
    std::span<const Line2<S>> lines, std::span<const S> weights = {},
    const IntersectionOptions<S>& options = {}) noexcept {
  using std::sqrt;
  if (!weights.empty() && weights.size() != lines.size())
    return fail(Errc::kInvalidArgument, "intersect_lines: one weight per line");
  detail::NormalEquations<S> ne;
  for (std::size_t i = 0; i < lines.size(); ++i)
    TROCAR_TRY(ne.add(lines[i], weights.empty() ? S(1) : weights[i]));
  auto r = ne.solve(options);
  if (!r) return r;
  for (std::size_t i = 0; i < lines.size(); ++i) {
    const S w = weights.empty() ? S(1) : weights[i];
    if (w == S(0)) continue;
    const S res = lines[i].signed_distance(r->point) / lines[i].normal.norm();
    r->chi2 += w * res * res;
  }
  r->rms_residual = sqrt(r->chi2 / ne.W);
  return r;
}

/// Intersection of exactly two lines; kDegenerate when their angle is below min_angle.
template <Scalar S>
[[nodiscard]] Result<Vec2<S>> intersect(const Line2<S>& a, const Line2<S>& b,
                                        S min_angle = IntersectionOptions<S>{}.min_angle) noexcept {
  const Line2<S> both[2] = {a, b};
  IntersectionOptions<S> o;
  o.min_angle = min_angle;
  const auto r = intersect_lines<S>(std::span<const Line2<S>>(both, 2), {}, o);
  if (!r) return r.error();
  return r->point;
}

}  // namespace trocar::geometry
