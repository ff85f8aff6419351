// 3-D lines and the point closest to N of them in weighted least squares, with its conditioning:
// the grid corners that the laser is aimed at from several poses (Gras 2016 §III, before eq. (5)).
#pragma once

#include <Eigen/Eigenvalues>
#include <cmath>
#include <cstddef>
#include <span>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::geometry {

/// A 3-D line through `origin` along the unit vector `direction`.
template <Scalar S>
struct Line3 {
  Vec3<S> origin = Vec3<S>::Zero();
  Vec3<S> direction = Vec3<S>::UnitZ();

  /// The line through `o` along `d` (normalised); d must be non-zero.
  [[nodiscard]] static Result<Line3> make(const Vec3<S>& o, const Vec3<S>& d) noexcept {
    if (!o.allFinite() || !d.allFinite()) return fail(Errc::kNotFinite, "Line3::make: non-finite input");
    const S n = d.norm();
    if (!(n > S(0))) return fail(Errc::kDegenerate, "Line3::make: zero direction");
    return Line3{o, d / n};
  }
  /// Distance from p to the line.
  [[nodiscard]] S distance(const Vec3<S>& p) const noexcept {
    const Vec3<S> v = p - origin;
    return (v - direction * direction.dot(v)).norm();
  }
};

/// The point nearest to a set of lines and how well it is determined.
template <Scalar S>
struct LinesPoint {
  Vec3<S> point = Vec3<S>::Zero();
  S rms_distance{S(0)};  ///< weighted RMS distance from the point to the lines, in m
  S condition{S(0)};     ///< λmin/λmax of Σ w (I - d dᵀ): 0 for parallel lines, up to 1
};

/// argmin_p Σ w_i |(I - d_i d_iᵀ)(p - o_i)|² (weights optional; empty: all 1). Refuses lines
/// that are (nearly) parallel: condition below min_condition.
template <Scalar S>
[[nodiscard]] Result<LinesPoint<S>> closest_point_to_lines(std::span<const Line3<S>> lines,
                                                           std::span<const S> weights = {},
                                                           S min_condition = S(1e-8)) noexcept {
  if (lines.size() < 2) return fail(Errc::kInsufficientData, "closest_point_to_lines: fewer than two lines");
  if (!weights.empty() && weights.size() != lines.size())
    return fail(Errc::kInvalidArgument, "closest_point_to_lines: one weight per line is needed");
  Mat3<S> A = Mat3<S>::Zero();
  Vec3<S> b = Vec3<S>::Zero();
  S wsum = S(0);
  for (std::size_t i = 0; i < lines.size(); ++i) {
    const S w = weights.empty() ? S(1) : weights[i];
    const Line3<S>& l = lines[i];
    if (!l.origin.allFinite() || !l.direction.allFinite() || !std::isfinite(w))
      return fail(Errc::kNotFinite, "closest_point_to_lines: non-finite line or weight");
    if (w < S(0)) return fail(Errc::kInvalidArgument, "closest_point_to_lines: negative weight");
    const Mat3<S> P = Mat3<S>::Identity() - l.direction * l.direction.transpose();
    A += w * P;
    b += w * P * l.origin;
    wsum += w;
  }
  if (!(wsum > S(0))) return fail(Errc::kInvalidArgument, "closest_point_to_lines: all weights are zero");
  const Eigen::SelfAdjointEigenSolver<Mat3<S>> eig(A);
  const Vec3<S> ev = eig.eigenvalues();
  LinesPoint<S> r;
  r.condition = ev(2) > S(0) ? ev(0) / ev(2) : S(0);
  if (!(r.condition >= min_condition))
    return fail(Errc::kDegenerate, "closest_point_to_lines: parallel lines");
  r.point = eig.eigenvectors() * (eig.eigenvectors().transpose() * b).cwiseQuotient(ev);
  S sq = S(0);
  for (std::size_t i = 0; i < lines.size(); ++i) {
    const S w = weights.empty() ? S(1) : weights[i];
    const S d = lines[i].distance(r.point);
    sq += w * d * d;
  }
  r.rms_distance = std::sqrt(sq / wsum);
  return r;
}

}  // namespace trocar::geometry
