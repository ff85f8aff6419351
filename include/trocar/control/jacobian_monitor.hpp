// Monitoring of the identified Jacobian during servoing (Krupa 2003 §IV.C): re-identification is
// asked for when the prediction residual |Delta s - J_hat Delta q| grows, the image trajectory leaves
// the straight line, or J_omega J_hat^-1 stops being positive definite (Krupa 2003 eq. (11)).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::control {

/// Smallest eigenvalue of the symmetric part of J J_hat^-1 (2x2): the loop with the constant
/// J_hat is stable while it is > 0 (Krupa 2003 eq. (11)). kSingular for a singular J_hat, kNotFinite
/// for non-finite input.
template <Scalar S>
[[nodiscard]] Result<S> positive_definite_margin(const Mat2<S>& J, const Mat2<S>& J_hat) noexcept {
  if (!J.allFinite() || !J_hat.allFinite())
    return fail(Errc::kNotFinite, "positive_definite_margin: non-finite input");
  const S det = J_hat.determinant();
  if (!(std::abs(det) > S(0))) return fail(Errc::kSingular, "positive_definite_margin: J_hat is singular");
  Mat2<S> inv;
  inv << J_hat(1, 1), -J_hat(0, 1), -J_hat(1, 0), J_hat(0, 0);
  inv /= det;
  const Mat2<S> G = J * inv;
  const S a = G(0, 0), d = G(1, 1), b = (G(0, 1) + G(1, 0)) / S(2);
  const S m = (a + d) / S(2), h = std::sqrt(((a - d) / S(2)) * ((a - d) / S(2)) + b * b);
  const S lmin = m - h;
  if (!std::isfinite(lmin)) return fail(Errc::kNotFinite, "positive_definite_margin: overflow");
  return lmin;
}

/// Why re-identification is asked for (bit flags).
enum class MonitorFlag : std::uint8_t {
  kNone = 0,
  kResidual = 1,             ///< smoothed prediction residual above its bound
  kOffLine = 2,              ///< the spot left the straight image line to its set point
  kNotPositiveDefinite = 4,  ///< J J_hat^-1's symmetric part has an eigenvalue below the margin
};

/// Settings of JacobianMonitor.
template <Scalar S>
struct MonitorConfig {
  S residual_bound{S(2)};       ///< px per step, on the smoothed |Delta s - J_hat Delta q|, > 0
  S residual_relative{S(0.3)};  ///< or this fraction of the smoothed |Delta s|, whichever is larger, >= 0
  S smoothing{S(0.2)};          ///< weight of a new step in the smoothed residual, in (0, 1]
  S line_bound{S(5)};           ///< px off the line from the start to the set point, > 0
  S line_relative{S(0.1)};      ///< or this fraction of the start's distance to the set point, >= 0
  S pd_margin{S(0.1)};          ///< smallest accepted eigenvalue of sym(J J_hat^-1), >= 0
};

/// Watches a 2-feature, 2-DoF servo (the spot and (omega_x, omega_y)). The loop calls step() per
/// cycle, start_path() when it sets a new set point, on_path() with the spot, and, when the true
/// J_omega is known (markers visible: laparoscope_jacobian_omega), check_model(). flags() collects
/// the reasons until clear(); needs_reidentification() is flags() != kNone. No allocation.
template <Scalar S>
class JacobianMonitor {
 public:
  [[nodiscard]] static Result<JacobianMonitor> create(const MonitorConfig<S>& c) noexcept {
    if (!std::isfinite(c.residual_bound) || !std::isfinite(c.residual_relative) ||
        !std::isfinite(c.smoothing) || !std::isfinite(c.line_bound) || !std::isfinite(c.line_relative) ||
        !std::isfinite(c.pd_margin))
      return fail(Errc::kNotFinite, "JacobianMonitor: non-finite setting");
    if (!(c.residual_bound > S(0)) || !(c.residual_relative >= S(0)) || !(c.smoothing > S(0)) ||
        !(c.smoothing <= S(1)) || !(c.line_bound > S(0)) || !(c.line_relative >= S(0)) ||
        !(c.pd_margin >= S(0)))
      return fail(Errc::kInvalidArgument, "JacobianMonitor: a setting is out of range");
    JacobianMonitor m;
    m.c_ = c;
    return m;
  }

  /// One step: the rotation applied dq (rad) and the spot's displacement ds (px) over it, with the
  /// J_hat in use. kNotFinite for non-finite input (nothing recorded).
  Status step(const Vec2<S>& dq, const Vec2<S>& ds, const Mat2<S>& J_hat) noexcept {
    if (!dq.allFinite() || !ds.allFinite() || !J_hat.allFinite())
      return fail(Errc::kNotFinite, "JacobianMonitor: non-finite step");
    const S r = (ds - J_hat * dq).norm();
    residual_ = first_ ? r : (S(1) - c_.smoothing) * residual_ + c_.smoothing * r;
    motion_ = first_ ? ds.norm() : (S(1) - c_.smoothing) * motion_ + c_.smoothing * ds.norm();
    first_ = false;
    if (residual_ > std::max(c_.residual_bound, c_.residual_relative * motion_))
      raise(MonitorFlag::kResidual);
    return ok();
  }

  /// A new straight-line segment from `start` to `target` (px).
  Status start_path(const Vec2<S>& start, const Vec2<S>& target) noexcept {
    if (!start.allFinite() || !target.allFinite())
      return fail(Errc::kNotFinite, "JacobianMonitor: non-finite path");
    start_ = start;
    target_ = target;
    has_path_ = true;
    return ok();
  }

  /// The spot now (px): its distance to the segment start-target is checked.
  Status on_path(const Vec2<S>& s) noexcept {
    if (!s.allFinite()) return fail(Errc::kNotFinite, "JacobianMonitor: non-finite spot");
    if (!has_path_) return fail(Errc::kInvalidArgument, "JacobianMonitor: start_path first");
    const Vec2<S> dvec = target_ - start_;
    const S len2 = dvec.squaredNorm();
    const S t = len2 > S(0) ? std::clamp((s - start_).dot(dvec) / len2, S(0), S(1)) : S(0);
    off_line_ = (s - (start_ + t * dvec)).norm();
    if (off_line_ > std::max(c_.line_bound, c_.line_relative * std::sqrt(len2))) raise(MonitorFlag::kOffLine);
    return ok();
  }

  /// The true (or model) J_omega against J_hat: the errors of positive_definite_margin.
  Status check_model(const Mat2<S>& J, const Mat2<S>& J_hat) noexcept {
    const auto m = positive_definite_margin<S>(J, J_hat);
    if (!m) return m.error();
    margin_ = *m;
    if (!(margin_ >= c_.pd_margin)) raise(MonitorFlag::kNotPositiveDefinite);
    return ok();
  }

  [[nodiscard]] std::uint8_t flags() const noexcept { return flags_; }
  [[nodiscard]] bool has(MonitorFlag f) const noexcept {
    return (flags_ & static_cast<std::uint8_t>(f)) != 0;
  }
  [[nodiscard]] bool needs_reidentification() const noexcept { return flags_ != 0; }
  /// After re-identification: flags and the smoothed residual cleared (the path is kept).
  void clear() noexcept {
    flags_ = 0;
    residual_ = S(0);
    motion_ = S(0);
    first_ = true;
  }
  [[nodiscard]] S smoothed_residual() const noexcept { return residual_; }
  [[nodiscard]] S off_line() const noexcept { return off_line_; }
  [[nodiscard]] S margin() const noexcept { return margin_; }

 private:
  JacobianMonitor() = default;
  void raise(MonitorFlag f) noexcept {
    flags_ = static_cast<std::uint8_t>(flags_ | static_cast<std::uint8_t>(f));
  }

  MonitorConfig<S> c_{};
  std::uint8_t flags_{0};
  S residual_{0}, motion_{0}, off_line_{0}, margin_{0};
  bool first_{true};
  bool has_path_{false};
  Vec2<S> start_{Vec2<S>::Zero()}, target_{Vec2<S>::Zero()};
};

}  // namespace trocar::control
