// The point where the tool axis meets the organ, seen in the image, from the four laser spots of
// the laser-pointing holder (Krupa 2003 §II.B, Fig. 2): the intersection of the diagonals of the
// spot quadrilateral, which stays on the axis where the spots' centre of mass (§IV.A) does not; with
// one spot hidden, the complete diagonal at the remembered parameter; with two, the remembered
// pattern matched to them.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <span>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::geometry {

/// The axis point and its quality.
template <Scalar S>
struct SpotAxisPoint {
  Vec2<S> uv{Vec2<S>::Zero()};  ///< intersection of the two diagonals (px)
  /// Smallest of the four parameters along the diagonals, each in (0, 1) for a convex pattern: near
  /// 0 the point sits at a spot's end of its diagonal (a nearly degenerate quadrilateral).
  S margin{S(0)};
  S sine{S(0)};  ///< |sin| of the angle between the diagonals (1: perpendicular)
  /// The spots in angular order about their mean: the diagonals are q[0] q[2] and q[1] q[3].
  std::array<Vec2<S>, 4> q{};
  S a{S(0.5)};  ///< uv = q[0] + a (q[2] - q[0])
  S b{S(0.5)};  ///< uv = q[1] + b (q[3] - q[1])
};

/// The axis point from three spots, one of the four hidden, and its quality.
template <Scalar S>
struct ThreeSpotAxisPoint {
  Vec2<S> uv{Vec2<S>::Zero()};  ///< on the complete diagonal at the remembered parameter (px)
  int hidden{0};                ///< index (in the remembered SpotAxisPoint::q) of the hidden spot
  S residual{S(0)};  ///< RMS distance of the three spots from the remembered ones, moved with them (px)
  /// The pattern now, in the remembered order: the three spots, and the hidden one where the
  /// remembered pattern moved with them puts it.
  std::array<Vec2<S>, 4> q{};
};

/// The axis point when two of the four spots are hidden, and its quality.
template <Scalar S>
struct TwoSpotAxisPoint {
  Vec2<S> uv{Vec2<S>::Zero()};  ///< the axis point (px)
  std::array<int, 2> index{};   ///< indices (in the remembered SpotAxisPoint::q) of the two spots seen
  S residual{S(0)};             ///< RMS distance of the two spots from the expected ones (px)
  bool diagonal{false};         ///< the two are opposite: uv on their diagonal at the remembered parameter
};

/// Why the diagonals: the beams are symmetric about the tool axis, each opposite pair in a plane
/// that contains the axis. On a locally planar wall that plane cuts the wall along a line through
/// the axis point, so both opposite spots and the axis point are collinear, and the axis point is
/// where the two such lines cross. Collinearity and intersection survive the perspective
/// projection, so the same holds for the spot images. The centre of mass does not: with diverging
/// beams on an oblique wall the far spots spread more than the near ones.
///
/// spots: the four spot centres in any order (px). They are sorted by angle about their mean, so
/// opposite spots are the diagonals of the convex quadrilateral. kInsufficientData unless exactly
/// four spots, kNotFinite for non-finite input, kDegenerate when the quadrilateral is not convex
/// (margin <= min_margin) or its diagonals are nearly parallel (sine <= min_sine).
template <Scalar S>
[[nodiscard]] Result<SpotAxisPoint<S>> spot_axis_point(std::span<const Vec2<S>> spots, S min_margin = S(0.1),
                                                       S min_sine = S(0.2)) noexcept {
  if (spots.size() != 4) return fail(Errc::kInsufficientData, "spot_axis_point: need exactly four spots");
  Vec2<S> mean = Vec2<S>::Zero();
  for (const auto& p : spots) {
    if (!p.allFinite()) return fail(Errc::kNotFinite, "spot_axis_point: non-finite spot");
    mean += p;
  }
  mean /= S(4);
  std::array<Vec2<S>, 4> q{spots[0], spots[1], spots[2], spots[3]};
  std::array<S, 4> ang{};
  for (std::size_t i = 0; i < 4; ++i) ang[i] = std::atan2(q[i].y() - mean.y(), q[i].x() - mean.x());
  // Insertion sort of four points by angle.
  for (std::size_t i = 1; i < 4; ++i)
    for (std::size_t j = i; j > 0 && ang[j] < ang[j - 1]; --j) {
      std::swap(ang[j], ang[j - 1]);
      std::swap(q[j], q[j - 1]);
    }
  // q0 + a (q2 - q0) = q1 + b (q3 - q1).
  const Vec2<S> d1 = q[2] - q[0], d2 = q[3] - q[1], r = q[1] - q[0];
  const S cross = d1.x() * d2.y() - d1.y() * d2.x();
  const S n = d1.norm() * d2.norm();
  if (!(n > S(0))) return fail(Errc::kDegenerate, "spot_axis_point: coincident spots");
  SpotAxisPoint<S> out;
  out.sine = std::abs(cross) / n;
  if (!(out.sine > min_sine)) return fail(Errc::kDegenerate, "spot_axis_point: diagonals nearly parallel");
  const S a = (r.x() * d2.y() - r.y() * d2.x()) / cross;
  const S b = (r.x() * d1.y() - r.y() * d1.x()) / cross;
  out.margin = std::min({a, S(1) - a, b, S(1) - b});
  if (!(out.margin > min_margin))
    return fail(Errc::kDegenerate, "spot_axis_point: the spot quadrilateral is not convex");
  out.uv = q[0] + a * d1;
  if (!out.uv.allFinite()) return fail(Errc::kNotFinite, "spot_axis_point: overflow");
  out.q = q;
  out.a = a;
  out.b = b;
  return out;
}

/// The axis point when one of the four spots is hidden (behind the tool, in a highlight), from the
/// three others and the last four-spot solution `last`. The axis point lies on the diagonal whose
/// two spots are both seen (the same plane argument as spot_axis_point), at a parameter along it
/// that changes only with the wall's slant relative to the beams: the remembered one (last.a or
/// last.b). Which spot is hidden is found by matching the three to the remembered pattern moved by
/// their mean displacement (all 4 x 6 assignments). kInsufficientData unless exactly three spots,
/// kNotFinite for non-finite input, kDegenerate when the best match leaves an RMS residual above
/// max_residual times the remembered pattern's mean diagonal (the pattern changed, or a blob is
/// not one of the spots).
template <Scalar S>
[[nodiscard]] Result<ThreeSpotAxisPoint<S>> spot_axis_point_three(std::span<const Vec2<S>> spots,
                                                                  const SpotAxisPoint<S>& last,
                                                                  S max_residual = S(0.1)) noexcept {
  if (spots.size() != 3)
    return fail(Errc::kInsufficientData, "spot_axis_point_three: need exactly three spots");
  for (const auto& p : spots)
    if (!p.allFinite()) return fail(Errc::kNotFinite, "spot_axis_point_three: non-finite spot");
  for (const auto& p : last.q)
    if (!p.allFinite()) return fail(Errc::kNotFinite, "spot_axis_point_three: non-finite remembered pattern");
  static constexpr std::array<std::array<int, 3>, 6> perms{
      {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}}};
  const Vec2<S> mean_now = (spots[0] + spots[1] + spots[2]) / S(3);
  S best = std::numeric_limits<S>::infinity();
  int best_m = 0;
  std::array<int, 3> best_perm{0, 1, 2};
  for (int m = 0; m < 4; ++m) {
    std::array<int, 3> idx{(m + 1) % 4, (m + 2) % 4, (m + 3) % 4};
    const Vec2<S> mean_then =
        (last.q[static_cast<std::size_t>(idx[0])] + last.q[static_cast<std::size_t>(idx[1])] +
         last.q[static_cast<std::size_t>(idx[2])]) /
        S(3);
    for (const auto& pm : perms) {
      S cost = S(0);
      for (std::size_t i = 0; i < 3; ++i)
        cost += (spots[static_cast<std::size_t>(pm[i])] - mean_now -
                 (last.q[static_cast<std::size_t>(idx[i])] - mean_then))
                    .squaredNorm();
      if (cost < best) {
        best = cost;
        best_m = m;
        best_perm = pm;
      }
    }
  }
  const S diag = S(0.5) * ((last.q[2] - last.q[0]).norm() + (last.q[3] - last.q[1]).norm());
  ThreeSpotAxisPoint<S> out;
  out.hidden = best_m;
  out.residual = std::sqrt(best / S(3));
  if (!(diag > S(0)) || !(out.residual <= max_residual * diag))
    return fail(Errc::kDegenerate,
                "spot_axis_point_three: the three spots do not match the remembered pattern");
  // The spot now matched to remembered index k.
  std::array<Vec2<S>, 4> now{};
  for (std::size_t i = 0; i < 3; ++i)
    now[static_cast<std::size_t>((best_m + 1 + static_cast<int>(i)) % 4)] =
        spots[static_cast<std::size_t>(best_perm[i])];
  now[static_cast<std::size_t>(best_m)] = last.q[static_cast<std::size_t>(best_m)] + mean_now -
                                          (last.q[static_cast<std::size_t>((best_m + 1) % 4)] +
                                           last.q[static_cast<std::size_t>((best_m + 2) % 4)] +
                                           last.q[static_cast<std::size_t>((best_m + 3) % 4)]) /
                                              S(3);
  out.q = now;
  out.uv = best_m % 2 == 1 ? Vec2<S>(now[0] + last.a * (now[2] - now[0]))
                           : Vec2<S>(now[1] + last.b * (now[3] - now[1]));
  if (!out.uv.allFinite()) return fail(Errc::kNotFinite, "spot_axis_point_three: overflow");
  return out;
}

/// The axis point when only two of the four spots are seen (one behind the tool, one lost on a
/// highlight), from the remembered four-spot solution `last` moved by `shift` (where the loop
/// expects the pattern now: the displacement measured in the last frames). Each spot is matched to
/// a remembered one (all 12 ordered pairs, the smallest squared distance to the moved pattern); the
/// match must be unambiguous (the second best at least twice as far, RMS) and the vector between
/// the two spots must be the remembered one within max_residual times the pattern's mean diagonal
/// (a rigid pattern). Opposite spots: the axis point on their diagonal at the remembered parameter
/// (the plane argument of spot_axis_point). Adjacent spots: the remembered axis point moved with
/// them, which assumes the pattern translates without changing its shape (the tool at rest, the
/// organ breathing). kInsufficientData unless exactly two spots, kNotFinite for non-finite input,
/// kDegenerate for an ambiguous or non-rigid match or a match farther than max_residual times the
/// diagonal from the moved pattern.
template <Scalar S>
[[nodiscard]] Result<TwoSpotAxisPoint<S>> spot_axis_point_two(std::span<const Vec2<S>> spots,
                                                              const SpotAxisPoint<S>& last,
                                                              const Vec2<S>& shift,
                                                              S max_residual = S(0.1)) noexcept {
  if (spots.size() != 2) return fail(Errc::kInsufficientData, "spot_axis_point_two: need exactly two spots");
  for (const auto& p : spots)
    if (!p.allFinite()) return fail(Errc::kNotFinite, "spot_axis_point_two: non-finite spot");
  for (const auto& p : last.q)
    if (!p.allFinite() || !shift.allFinite())
      return fail(Errc::kNotFinite, "spot_axis_point_two: non-finite remembered pattern");
  S best = std::numeric_limits<S>::infinity(), second = best;
  int bi = 0, bj = 1;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) {
      if (i == j) continue;
      const S cost = (spots[0] - last.q[static_cast<std::size_t>(i)] - shift).squaredNorm() +
                     (spots[1] - last.q[static_cast<std::size_t>(j)] - shift).squaredNorm();
      if (cost < best) {
        second = best;
        best = cost;
        bi = i;
        bj = j;
      } else if (cost < second) {
        second = cost;
      }
    }
  const S diag = S(0.5) * ((last.q[2] - last.q[0]).norm() + (last.q[3] - last.q[1]).norm());
  const Vec2<S>& qi = last.q[static_cast<std::size_t>(bi)];
  const Vec2<S>& qj = last.q[static_cast<std::size_t>(bj)];
  TwoSpotAxisPoint<S> out;
  out.index = {bi, bj};
  out.residual = std::sqrt(best / S(2));
  const S shape = ((spots[1] - spots[0]) - (qj - qi)).norm();
  if (!(diag > S(0)) || !(S(4) * best <= second) || !(shape <= max_residual * diag) ||
      !(out.residual <= S(0.5) * diag))
    return fail(Errc::kDegenerate, "spot_axis_point_two: the two spots do not match the remembered pattern");
  out.diagonal = (bi - bj) % 2 == 0;
  if (out.diagonal) {
    // From the lower remembered index to the higher: q0 -> q2 (parameter a) or q1 -> q3 (b).
    const Vec2<S>& lo = bi < bj ? spots[0] : spots[1];
    const Vec2<S>& hi = bi < bj ? spots[1] : spots[0];
    out.uv = lo + (std::min(bi, bj) == 0 ? last.a : last.b) * (hi - lo);
  } else {
    out.uv = last.uv + S(0.5) * ((spots[0] - qi) + (spots[1] - qj));
  }
  if (!out.uv.allFinite()) return fail(Errc::kNotFinite, "spot_axis_point_two: overflow");
  return out;
}

}  // namespace trocar::geometry
