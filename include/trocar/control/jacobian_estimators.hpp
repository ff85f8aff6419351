// Online image-Jacobian estimators for re-identification during servoing (Krupa 2003 §IV.C, after
// eq. (11)): Broyden's rank-one update (Jägersand), recursive least squares with forgetting and a
// bounded covariance, and a Huber-weighted RLS, all behind the JacobianEstimator concept.
#pragma once

#include <algorithm>
#include <cmath>
#include <concepts>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::control {

/// What the re-identification code needs from an estimator of J (M features, N DoF): an update
/// from one step (Delta q, Delta s), the current J, the last residual |Delta s - J Delta q| before
/// the update, and a reset to a known J.
template <class E>
concept JacobianEstimator = requires(E e, const E ce, const typename E::Step& dq,
                                     const typename E::Features& ds, const typename E::Jacobian& J) {
  { e.update(dq, ds) } -> std::same_as<Status>;
  { ce.jacobian() } -> std::convertible_to<typename E::Jacobian>;
  { ce.last_residual() } -> std::convertible_to<typename E::Scalar>;
  { e.reset(J) } -> std::same_as<Status>;
};

namespace detail {
template <Scalar S, int M, int N>
struct EstimatorTypes {
  using Scalar = S;
  using Step = Eigen::Matrix<S, N, 1>;
  using Features = Eigen::Matrix<S, M, 1>;
  using Jacobian = Eigen::Matrix<S, M, N>;
};
}  // namespace detail

/// Broyden: J += alpha (Delta s - J Delta q) Delta q^T / |Delta q|^2, skipped (Status ok, J kept)
/// when |Delta q| < min_step, since small steps amplify image noise.
template <Scalar S, int M, int N>
class BroydenEstimator : public detail::EstimatorTypes<S, M, N> {
 public:
  using T = detail::EstimatorTypes<S, M, N>;
  using typename T::Features;
  using typename T::Jacobian;
  using typename T::Step;

  /// kInvalidArgument unless alpha in (0, 1] and min_step > 0; the errors of reset for J0.
  [[nodiscard]] static Result<BroydenEstimator> create(const Jacobian& J0, S alpha, S min_step) noexcept {
    if (!std::isfinite(alpha) || !std::isfinite(min_step))
      return fail(Errc::kNotFinite, "BroydenEstimator: non-finite setting");
    if (!(alpha > S(0)) || !(alpha <= S(1)) || !(min_step > S(0)))
      return fail(Errc::kInvalidArgument, "BroydenEstimator: need alpha in (0, 1] and min_step > 0");
    BroydenEstimator e;
    e.alpha_ = alpha;
    e.min_step_ = min_step;
    TROCAR_TRY(e.reset(J0));
    return e;
  }

  Status reset(const Jacobian& J) noexcept {
    if (!J.allFinite()) return fail(Errc::kNotFinite, "BroydenEstimator: non-finite Jacobian");
    J_ = J;
    residual_ = S(0);
    return ok();
  }

  /// kNotFinite for non-finite input (J kept).
  Status update(const Step& dq, const Features& ds) noexcept {
    if (!dq.allFinite() || !ds.allFinite())
      return fail(Errc::kNotFinite, "BroydenEstimator: non-finite step");
    const Features r = ds - J_ * dq;
    residual_ = r.norm();
    const S q2 = dq.squaredNorm();
    if (!(std::sqrt(q2) >= min_step_)) {
      ++skipped_;
      return ok();
    }
    J_ += (alpha_ / q2) * r * dq.transpose();
    return ok();
  }

  [[nodiscard]] const Jacobian& jacobian() const noexcept { return J_; }
  [[nodiscard]] S last_residual() const noexcept { return residual_; }
  /// Steps below min_step that left J unchanged.
  [[nodiscard]] int skipped() const noexcept { return skipped_; }

 private:
  BroydenEstimator() = default;
  Jacobian J_{Jacobian::Zero()};
  S alpha_{1}, min_step_{1}, residual_{0};
  int skipped_{0};
};

/// Settings of RlsEstimator.
template <Scalar S>
struct RlsConfig {
  S forgetting{S(0.98)};         ///< lambda in (0, 1]: past steps weigh lambda^age
  S initial_covariance{S(1e2)};  ///< P0 = p0 I (rad^-2), > 0
  S max_trace{S(1e4)};           ///< anti-windup: trace(P) is scaled back to this bound (rad^-2), >= p0 N
  S huber{S(0)};                 ///< Huber threshold on |residual| (px); 0 = plain least squares
};

/// Recursive least squares on the rows of J with exponential forgetting: with r = Delta s -
/// J Delta q and a weight w (1, or min(1, huber / |r|) for the robust variant),
/// k = w P Delta q / (lambda + w Delta q^T P Delta q), J += r k^T, P = (P - k Delta q^T P) / lambda;
/// trace(P) is bounded by max_trace so that P does not blow up while the motion is poor.
template <Scalar S, int M, int N>
class RlsEstimator : public detail::EstimatorTypes<S, M, N> {
 public:
  using T = detail::EstimatorTypes<S, M, N>;
  using typename T::Features;
  using typename T::Jacobian;
  using typename T::Step;
  using Covariance = Eigen::Matrix<S, N, N>;

  [[nodiscard]] static Result<RlsEstimator> create(const Jacobian& J0, const RlsConfig<S>& c) noexcept {
    if (!std::isfinite(c.forgetting) || !std::isfinite(c.initial_covariance) || !std::isfinite(c.max_trace) ||
        !std::isfinite(c.huber))
      return fail(Errc::kNotFinite, "RlsEstimator: non-finite setting");
    if (!(c.forgetting > S(0)) || !(c.forgetting <= S(1)) || !(c.initial_covariance > S(0)) ||
        !(c.max_trace >= c.initial_covariance * S(N)) || !(c.huber >= S(0)))
      return fail(Errc::kInvalidArgument,
                  "RlsEstimator: need forgetting in (0, 1], p0 > 0, max_trace >= p0 N, huber >= 0");
    RlsEstimator e;
    e.c_ = c;
    TROCAR_TRY(e.reset(J0));
    return e;
  }

  /// J = J0 and P = p0 I.
  Status reset(const Jacobian& J) noexcept {
    if (!J.allFinite()) return fail(Errc::kNotFinite, "RlsEstimator: non-finite Jacobian");
    J_ = J;
    P_ = Covariance::Identity() * c_.initial_covariance;
    residual_ = S(0);
    return ok();
  }

  /// kNotFinite for non-finite input or a non-finite update (J and P kept).
  Status update(const Step& dq, const Features& ds) noexcept {
    if (!dq.allFinite() || !ds.allFinite()) return fail(Errc::kNotFinite, "RlsEstimator: non-finite step");
    const Features r = ds - J_ * dq;
    residual_ = r.norm();
    S w = S(1);
    if (c_.huber > S(0) && residual_ > c_.huber) w = c_.huber / residual_;
    const Step Pq = P_ * dq;
    const S den = c_.forgetting + w * dq.dot(Pq);
    const Step k = (w / den) * Pq;
    const Jacobian J_new = J_ + r * k.transpose();
    Covariance P_new = (P_ - k * Pq.transpose()) / c_.forgetting;
    P_new = (P_new + P_new.transpose()) / S(2);
    const S tr = P_new.trace();
    if (tr > c_.max_trace) P_new *= c_.max_trace / tr;
    if (!J_new.allFinite() || !P_new.allFinite())
      return fail(Errc::kNotFinite, "RlsEstimator: update overflow");
    J_ = J_new;
    P_ = P_new;
    return ok();
  }

  [[nodiscard]] const Jacobian& jacobian() const noexcept { return J_; }
  [[nodiscard]] S last_residual() const noexcept { return residual_; }
  /// P: the parameter covariance per unit residual variance (quality of J).
  [[nodiscard]] const Covariance& covariance() const noexcept { return P_; }

 private:
  RlsEstimator() = default;
  RlsConfig<S> c_{};
  Jacobian J_{Jacobian::Zero()};
  Covariance P_{Covariance::Identity()};
  S residual_{0};
};

/// RLS with the Huber weight: a step whose residual exceeds `huber` px counts with weight
/// huber / |r| (an M-estimator), so a breathing jerk or a detector outlier moves J little.
template <Scalar S, int M, int N>
[[nodiscard]] Result<RlsEstimator<S, M, N>> make_huber_estimator(const Eigen::Matrix<S, M, N>& J0, S huber,
                                                                 RlsConfig<S> c = {}) noexcept {
  if (!(huber > S(0))) return fail(Errc::kInvalidArgument, "make_huber_estimator: huber must be > 0");
  c.huber = huber;
  return RlsEstimator<S, M, N>::create(J0, c);
}

}  // namespace trocar::control
