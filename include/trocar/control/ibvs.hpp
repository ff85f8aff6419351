// A general image-based visual servoing task for any M features and N degrees of freedom:
// v = -lambda(|e|) L^+ e (the proportional law that Krupa 2003 eq. (7) specialises), with L current,
// desired, their mean or estimated, an adaptive gain, a smooth start and a null-space secondary task.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::control {

namespace detail {

/// Sweep bound of one_sided_jacobi (on 6 columns a cold start takes 4 to 7 sweeps, a warm one 1 to 4).
inline constexpr int kMaxJacobiSweeps = 30;

/// One-sided (Hestenes) Jacobi SVD of X (R x K, R >= K) warm-started from the orthogonal W (K x K):
/// on return B = X W has columns orthogonal to within a backward error of R eps |X| (checked on dot
/// products taken afresh), so sigma_i = |b_i| and X = B W^T, as accurate as a two-sided SVD. Returns the
/// sweeps used (the last one rotates nothing), or -1 after kMaxJacobiSweeps. A W that is not orthogonal to 64
/// eps is re-orthonormalised first (Gram-Schmidt), or replaced by I when degenerate.
template <typename S, int R, int K>
int one_sided_jacobi(const Eigen::Matrix<S, R, K>& X, Eigen::Matrix<S, K, K>& W,
                     Eigen::Matrix<S, R, K>& B) noexcept {
  static_assert(R >= K, "one_sided_jacobi: needs at least as many rows as columns");
  // Each rotation keeps W orthogonal to ~eps; the drift over many warm starts is reset here.
  const S eps = std::numeric_limits<S>::epsilon();
  Eigen::Matrix<S, K, K> G;
  G.noalias() = W.transpose().lazyProduct(W);
  G.diagonal().array() -= S(1);
  if (!(G.cwiseAbs().maxCoeff() <= S(64) * eps)) {
    for (int j = 0; j < K; ++j) {
      for (int i = 0; i < j; ++i) W.col(j) -= W.col(i).dot(W.col(j)) * W.col(i);
      const S n = W.col(j).norm();
      if (!(n > S(0.5))) {  // not a warm start any more (non-finite or degenerate): start cold
        W.setIdentity();
        break;
      }
      W.col(j) /= n;
    }
  }
  B.noalias() = X.lazyProduct(W);
  const S tol = S(R) * eps;
  for (int sweep = 1; sweep <= kMaxJacobiSweeps; ++sweep) {
    // Columns p, q count as orthogonal when |b_p . b_q| <= R eps |X| max(|b_p|, |b_q|): a backward
    // perturbation of X of size R eps |X| (|X| ~ the largest column of B) would make them so.
    // Squared norms are taken afresh at the start of each sweep and updated after each rotation
    // (that only steers the later rotations: a sweep that rotates nothing saw fresh norms only).
    S n2[K];
    S smax2 = S(0);
    for (int i = 0; i < K; ++i) smax2 = std::max(smax2, n2[i] = B.col(i).squaredNorm());
    const S lim2 = tol * tol * smax2;
    bool rotated = false;
    for (int p = 0; p < K - 1; ++p) {
      for (int q = p + 1; q < K; ++q) {
        const S alpha = n2[p], beta = n2[q], gamma = B.col(p).dot(B.col(q));
        if (!(gamma * gamma > lim2 * std::max(alpha, beta))) continue;
        rotated = true;
        // t = tan of the angle that zeroes gamma, the smaller root of t^2 + 2 zeta t - 1 = 0, zeta =
        // (beta - alpha) / (2 gamma). For |zeta| > 20 (most rotations of a warm start) the series
        // t = u - u^3 + 2 u^5 (u = 1 / (2 zeta), relative error 5 u^6 < 2e-9: the residual is left to
        // the next sweep) and c = (1 + t^2)^(-1/2) to t^8 (error < t^10 / 4 < eps / 8, so the
        // rotation is orthogonal to rounding) spare two square roots and two divisions.
        const S dab = beta - alpha;
        S t, c;
        if (std::abs(dab) > S(40) * std::abs(gamma)) {
          const S u = gamma / dab, u2 = u * u;
          t = u * (S(1) - u2 * (S(1) - S(2) * u2));
          const S x = t * t;
          c = S(1) - x * (S(0.5) - x * (S(0.375) - x * (S(0.3125) - x * S(0.2734375))));
        } else {
          const S zeta = dab / (S(2) * gamma);
          t = (zeta >= S(0) ? S(1) : S(-1)) / (std::abs(zeta) + std::sqrt(S(1) + zeta * zeta));
          c = S(1) / std::sqrt(S(1) + t * t);
        }
        const S s = c * t;
        n2[p] = std::max(S(0), c * c * alpha - S(2) * c * s * gamma + s * s * beta);
        n2[q] = std::max(S(0), s * s * alpha + S(2) * c * s * gamma + c * c * beta);
        const Eigen::Matrix<S, R, 1> bp = B.col(p);
        B.col(p) = c * bp - s * B.col(q);
        B.col(q) = s * bp + c * B.col(q);
        const Eigen::Matrix<S, K, 1> wp = W.col(p);
        W.col(p) = c * wp - s * W.col(q);
        W.col(q) = s * wp + c * W.col(q);
      }
    }
    if (!rotated) return sweep;
  }
  return -1;
}

}  // namespace detail

/// How the secondary velocity q2_dot is projected.
enum class SecondaryProjection {
  kNullSpace,  ///< I - L^+ L: leaves every feature's rate unchanged (nothing left when L has full column
               ///< rank)
  kErrorNorm,  ///< I - g g^T / |g|^2, g = L^T e: leaves only d|e|/dt unchanged, N - 1 free directions
               ///< (ViSP's large projection operator); kNullSpace where L^T e = 0 (e at the goal)
};

/// Which interaction matrix the law inverts.
enum class InteractionChoice {
  kCurrent,    ///< L(s) given at every cycle
  kDesired,    ///< L(s*) given once with the set point (cached decomposition)
  kMean,       ///< (L(s) + L(s*)) / 2
  kEstimated,  ///< an estimate L_hat given at every cycle (e.g. from a Broyden or RLS estimator)
};

/// lambda(x) = (lambda_0 - lambda_inf) exp(-slope_0 x / (lambda_0 - lambda_inf)) + lambda_inf of
/// x = |e|: lambda(0) = lambda_0, lambda(inf) = lambda_inf, lambda'(0) = -slope_0 (ViSP's
/// vpAdaptiveGain). A constant gain has lambda_0 = lambda_inf.
template <Scalar S>
class AdaptiveGain {
 public:
  /// The constant gain lambda (1/s, > 0).
  [[nodiscard]] static Result<AdaptiveGain> constant(S lambda) noexcept {
    return create(lambda, lambda, S(0));
  }

  /// kInvalidArgument unless lambda_0 >= lambda_inf > 0 and slope_0 > 0 (slope_0 ignored when
  /// lambda_0 == lambda_inf); kNotFinite for non-finite input.
  [[nodiscard]] static Result<AdaptiveGain> create(S lambda_0, S lambda_inf, S slope_0) noexcept {
    if (!std::isfinite(lambda_0) || !std::isfinite(lambda_inf) || !std::isfinite(slope_0))
      return fail(Errc::kNotFinite, "AdaptiveGain: non-finite parameter");
    if (!(lambda_inf > S(0)) || !(lambda_0 >= lambda_inf))
      return fail(Errc::kInvalidArgument, "AdaptiveGain: need lambda_0 >= lambda_inf > 0");
    AdaptiveGain g;
    g.a_ = lambda_0 - lambda_inf;
    g.c_ = lambda_inf;
    if (g.a_ > S(0)) {
      if (!(slope_0 > S(0))) return fail(Errc::kInvalidArgument, "AdaptiveGain: slope_0 must be > 0");
      g.b_ = slope_0 / g.a_;
    }
    return g;
  }

  [[nodiscard]] S operator()(S x) const noexcept { return a_ > S(0) ? a_ * std::exp(-b_ * x) + c_ : c_; }
  [[nodiscard]] S at_zero() const noexcept { return a_ + c_; }
  [[nodiscard]] S at_infinity() const noexcept { return c_; }
  [[nodiscard]] S slope_at_zero() const noexcept { return a_ * b_; }

 private:
  AdaptiveGain() = default;
  S a_{0}, b_{0}, c_{S(0.5)};
};

/// Settings of IbvsTask.
template <Scalar S>
struct IbvsConfig {
  InteractionChoice interaction{InteractionChoice::kCurrent};  ///< which L is inverted
  AdaptiveGain<S> gain{*AdaptiveGain<S>::constant(S(0.5))};    ///< lambda(|e|) (1/s)
  S smooth_start{S(0)};  ///< mu of the e(0) exp(-mu t) start term (1/s), >= 0; 0 = off
  /// sigma_i counts in the rank when > rank_tolerance sigma_max; in [64 eps, 1) (1e-6 double, 1e-5 float)
  S rank_tolerance{sizeof(S) >= 8 ? S(1e-6) : S(1e-5)};
  S damping{S(0)};        ///< delta of the damped pseudo-inverse (units of L), >= 0; 0 = plain L^+
  int required_rank{-1};  ///< rank below which compute() fails when damping == 0; -1 = min(M, N)
  S max_speed{S(0)};      ///< law-level bound on |v| (scaled uniformly), >= 0; 0 = none
  SecondaryProjection secondary{SecondaryProjection::kNullSpace};  ///< projection of q2_dot
};

/// What the last evaluation saw: the task's conditioning and the gain used.
template <Scalar S, int M, int N>
struct IbvsDiagnostics {
  static constexpr int kK = M < N ? M : N;
  Eigen::Matrix<S, kK, 1> singular_values{Eigen::Matrix<S, kK, 1>::Zero()};  ///< of L, descending
  int rank{0};                                                               ///< sigma_i > tol sigma_max
  S condition{std::numeric_limits<S>::infinity()};                           ///< sigma_max / sigma_min
  S error_norm{0};                                                           ///< |e|
  S gain{0};                                                                 ///< lambda(|e|)
  bool bounded{false};                                                       ///< max_speed scaled v
  int sweeps{0};  ///< Jacobi sweeps of the decomposition used (1: the warm start was already exact)
};

/// v = -lambda(|e|) L^+ e + lambda(|e|) L^+_0 e(0) exp(-mu (t - t0)) + (I - L^+ L) q2_dot, with
/// e = s - s*. Fixed-size (M features, N DoF); one compute() allocates nothing. L^+ comes from a
/// one-sided Jacobi SVD of L warm-started from the previous cycle's right rotation (a moving camera's
/// L needs three or four sweeps, an unchanged one a single checking sweep); singular values are
/// resolved down to a few eps sigma_max.
template <Scalar S, int M, int N>
class IbvsTask {
  static_assert(M > 0 && N > 0, "IbvsTask: fixed sizes only");

 public:
  using Features = Eigen::Matrix<S, M, 1>;
  using Velocity = Eigen::Matrix<S, N, 1>;
  using Interaction = Eigen::Matrix<S, M, N>;
  using PseudoInverse = Eigen::Matrix<S, N, M>;
  using Projector = Eigen::Matrix<S, N, N>;
  using Diagnostics = IbvsDiagnostics<S, M, N>;
  static constexpr int kK = Diagnostics::kK;

  /// kInvalidArgument for settings out of range; kNotFinite for non-finite ones.
  [[nodiscard]] static Result<IbvsTask> create(const IbvsConfig<S>& c) noexcept {
    if (!std::isfinite(c.smooth_start) || !std::isfinite(c.rank_tolerance) || !std::isfinite(c.damping) ||
        !std::isfinite(c.max_speed))
      return fail(Errc::kNotFinite, "IbvsTask: non-finite setting");
    if (!(c.smooth_start >= S(0)) || !(c.damping >= S(0)) || !(c.max_speed >= S(0)))
      return fail(Errc::kInvalidArgument, "IbvsTask: smooth_start, damping and max_speed must be >= 0");
    if (!(c.rank_tolerance >= S(64) * std::numeric_limits<S>::epsilon()) || !(c.rank_tolerance < S(1)))
      return fail(Errc::kInvalidArgument, "IbvsTask: rank_tolerance must be in [64 eps, 1)");
    if (c.required_rank < -1 || c.required_rank > kK)
      return fail(Errc::kInvalidArgument, "IbvsTask: required_rank must be -1 or in [0, min(M, N)]");
    IbvsTask t;
    t.c_ = c;
    t.required_rank_ = c.required_rank < 0 ? kK : c.required_rank;
    return t;
  }

  /// The set point s* and, for kDesired and kMean, L(s*) (ignored otherwise). kNotFinite for
  /// non-finite input; for kDesired, the errors of the decomposition (kSingular when L(s*) is
  /// rank-deficient and damping == 0). Restarts the smooth start.
  Status set_desired(const Features& s_star, const Interaction& L_star = Interaction::Zero()) noexcept {
    if (!s_star.allFinite() || !L_star.allFinite())
      return fail(Errc::kNotFinite, "IbvsTask: non-finite set point");
    if (c_.interaction == InteractionChoice::kDesired) {
      TROCAR_TRY(decompose(L_star, desired_));
      desired_ready_ = true;
    }
    s_star_ = s_star;
    L_star_ = L_star;
    has_desired_ = true;
    restart();
    return ok();
  }

  /// The next compute() takes its e(0) and t0 (smooth start).
  void restart() noexcept { started_ = false; }

  /// One cycle from the features s, the interaction matrix L (current or estimated; ignored for
  /// kDesired), the time t (s) and an optional secondary velocity q2_dot projected on L's null space.
  /// kInvalidArgument before set_desired or for t before the start; kNotFinite for non-finite input
  /// or output; kSingular when rank(L) < required_rank and damping == 0.
  [[nodiscard]] Result<Velocity> compute(const Features& s, const Interaction& L, S t,
                                         const Velocity* q2_dot = nullptr) noexcept {
    if (!has_desired_) return fail(Errc::kInvalidArgument, "IbvsTask: set_desired first");
    if (!s.allFinite()) return fail(Errc::kNotFinite, "IbvsTask: non-finite features");
    return compute_from_error(Features(s - s_star_), L, t, q2_dot);
  }

  /// As compute, with the error e given (for features whose difference is not s - s*, e.g. angles).
  [[nodiscard]] Result<Velocity> compute_from_error(const Features& e, const Interaction& L, S t,
                                                    const Velocity* q2_dot = nullptr) noexcept {
    if (!e.allFinite() || !std::isfinite(t) || (q2_dot != nullptr && !q2_dot->allFinite()))
      return fail(Errc::kNotFinite, "IbvsTask: non-finite input");
    const Decomposition* dec = &current_;
    switch (c_.interaction) {
      case InteractionChoice::kDesired:
        if (!desired_ready_) return fail(Errc::kInvalidArgument, "IbvsTask: set_desired first");
        dec = &desired_;
        break;
      case InteractionChoice::kMean:
        if (!has_desired_) return fail(Errc::kInvalidArgument, "IbvsTask: set_desired first");
        if (!L.allFinite()) return fail(Errc::kNotFinite, "IbvsTask: non-finite interaction matrix");
        TROCAR_TRY(decompose(Interaction((L + L_star_) / S(2)), current_));
        break;
      case InteractionChoice::kCurrent:
      case InteractionChoice::kEstimated:
        if (!L.allFinite()) return fail(Errc::kNotFinite, "IbvsTask: non-finite interaction matrix");
        TROCAR_TRY(decompose(L, current_));
        break;
    }
    const S en = e.norm();
    const S lambda = c_.gain(en);
    Velocity v1 = dec->pinv * e;
    if (!started_) {
      if (c_.smooth_start > S(0))
        v1_start_ = v1;
      else
        v1_start_.setZero();
      t0_ = t;
      started_ = true;
    }
    if (!(t >= t0_)) return fail(Errc::kInvalidArgument, "IbvsTask: time before the start");
    Velocity v = -lambda * v1;
    if (c_.smooth_start > S(0)) v += lambda * std::exp(-c_.smooth_start * (t - t0_)) * v1_start_;
    if (q2_dot != nullptr) v += project_secondary(*dec, e, *q2_dot);
    diag_.singular_values = dec->sigma;
    diag_.rank = dec->rank;
    diag_.condition = dec->condition;
    diag_.sweeps = dec->sweeps;
    diag_.error_norm = en;
    diag_.gain = lambda;
    diag_.bounded = false;
    if (c_.max_speed > S(0)) {
      const S n = v.norm();
      if (n > c_.max_speed) {
        v *= c_.max_speed / n;
        diag_.bounded = true;
      }
    }
    if (!v.allFinite()) return fail(Errc::kNotFinite, "IbvsTask: velocity overflow");
    return v;
  }

  /// The task's conditioning and gain at the last successful compute().
  [[nodiscard]] const Diagnostics& diagnostics() const noexcept { return diag_; }
  /// L^+ (damped when damping > 0) and I - L^+ L (the exact null-space projector of the rank-r
  /// part) of the last decomposition used.
  [[nodiscard]] const PseudoInverse& pseudo_inverse() const noexcept { return last().pinv; }
  [[nodiscard]] const Projector& null_space_projector() const noexcept { return last().projector; }
  [[nodiscard]] const IbvsConfig<S>& config() const noexcept { return c_; }
  [[nodiscard]] const Features& desired() const noexcept { return s_star_; }

 private:
  struct Decomposition {
    PseudoInverse pinv{PseudoInverse::Zero()};
    Projector projector{Projector::Identity()};
    Eigen::Matrix<S, kK, 1> sigma{Eigen::Matrix<S, kK, 1>::Zero()};
    int rank{0};
    S condition{std::numeric_limits<S>::infinity()};
    int sweeps{0};
    Eigen::Matrix<S, kK, kK> W{Eigen::Matrix<S, kK, kK>::Identity()};  // warm start of the next one
    Eigen::Matrix<S, (M > N ? M : N), kK> B{Eigen::Matrix<S, (M > N ? M : N), kK>::Zero()};
  };

  IbvsTask() = default;

  // kErrorNorm: g = L^T e from the decomposition (L = B W^T, or L^T = B W^T when M < N), and the
  // null-space projector where g vanishes to rounding (|g| <= R eps |L| |e|).
  [[nodiscard]] Velocity project_secondary(const Decomposition& d, const Features& e,
                                           const Velocity& q2) const noexcept {
    if (c_.secondary == SecondaryProjection::kErrorNorm) {
      Velocity g;
      if constexpr (M >= N)
        g.noalias() = d.W * (d.B.transpose() * e);
      else
        g.noalias() = d.B * (d.W.transpose() * e);
      const S g2 = g.squaredNorm();
      const S floor = S(M > N ? M : N) * std::numeric_limits<S>::epsilon() * d.sigma(0) * e.norm();
      if (g2 > floor * floor) return q2 - g * (g.dot(q2) / g2);
    }
    return d.projector * q2;
  }

  [[nodiscard]] const Decomposition& last() const noexcept {
    return c_.interaction == InteractionChoice::kDesired ? desired_ : current_;
  }

  // L = U Sigma V^T by one-sided Jacobi on X = L (M >= N) or X = L^T (M < N), warm-started from
  // the previous W: X W = B, B = (sigma_i u_i) column-wise. With M >= N, L^+ = W D B^T and
  // L^+ L = W_r W_r^T; with M < N, L^+ = B D W^T and L^+ L = B_r P B_r^T; D_i = 1 / sigma_i^2 on
  // the rank (1 / (sigma_i^2 + delta^2) for all i when damped), P_i = 1 / sigma_i^2 on the rank.
  Status decompose(const Interaction& L, Decomposition& out) const noexcept {
    using Gram = Eigen::Matrix<S, kK, kK>;
    using Vk = Eigen::Matrix<S, kK, 1>;
    if constexpr (M >= N)
      out.sweeps = detail::one_sided_jacobi(L, out.W, out.B);
    else
      out.sweeps = detail::one_sided_jacobi(Eigen::Matrix<S, N, M>(L.transpose()), out.W, out.B);
    if (out.sweeps < 0) return fail(Errc::kNotConverged, "IbvsTask: Jacobi SVD did not converge");
    Vk col_sigma;
    for (int i = 0; i < kK; ++i) col_sigma(i) = out.B.col(i).norm();
    // Descending order for the report (insertion sort of kK indices).
    int order[kK];
    for (int i = 0; i < kK; ++i) {
      int j = i;
      for (; j > 0 && col_sigma(order[j - 1]) < col_sigma(i); --j) order[j] = order[j - 1];
      order[j] = i;
    }
    Vk sigma;
    for (int i = 0; i < kK; ++i) sigma(i) = col_sigma(order[i]);
    const S smax = sigma(0);
    int rank = 0;
    for (int i = 0; i < kK; ++i)
      if (sigma(i) > c_.rank_tolerance * smax && sigma(i) > S(0)) ++rank;
    if (rank < required_rank_ && c_.damping == S(0))
      return fail(Errc::kSingular, "IbvsTask: the interaction matrix is rank-deficient (use damping)");
    bool in_rank[kK] = {};
    for (int i = 0; i < rank; ++i) in_rank[order[i]] = true;
    Vk D = Vk::Zero();  // per column of B and W
    Vk P = Vk::Zero();  // 1/sigma^2 on the rank, undamped
    const S d2 = c_.damping * c_.damping;
    for (int i = 0; i < kK; ++i) {
      const S s2 = col_sigma(i) * col_sigma(i);
      if (in_rank[i]) P(i) = S(1) / s2;
      if (d2 > S(0))
        D(i) = S(1) / (s2 + d2);
      else if (in_rank[i])
        D(i) = S(1) / s2;
    }
    if constexpr (M >= N) {
      const Gram WD = out.W * D.asDiagonal();
      out.pinv.noalias() = WD.lazyProduct(out.B.transpose());
      Gram Wr = out.W;
      for (int i = 0; i < kK; ++i)
        if (!(P(i) > S(0))) Wr.col(i).setZero();
      out.projector.setIdentity();
      out.projector.noalias() -= Wr.lazyProduct(Wr.transpose());
    } else {
      const Eigen::Matrix<S, N, M> BD = out.B * D.asDiagonal();
      out.pinv.noalias() = BD.lazyProduct(out.W.transpose());
      const Eigen::Matrix<S, N, M> BP = out.B * P.asDiagonal();
      out.projector.setIdentity();
      out.projector.noalias() -= BP.lazyProduct(out.B.transpose());
    }
    out.sigma = sigma;
    out.rank = rank;
    out.condition = sigma(kK - 1) > S(0) ? smax / sigma(kK - 1) : std::numeric_limits<S>::infinity();
    if (!out.pinv.allFinite() || !out.projector.allFinite())
      return fail(Errc::kNotFinite, "IbvsTask: pseudo-inverse overflow");
    return ok();
  }

  IbvsConfig<S> c_{};
  int required_rank_{kK};
  Features s_star_{Features::Zero()};
  Interaction L_star_{Interaction::Zero()};
  bool has_desired_{false};
  bool desired_ready_{false};
  Decomposition current_{};
  Decomposition desired_{};
  bool started_{false};
  S t0_{0};
  Velocity v1_start_{Velocity::Zero()};
  Diagnostics diag_{};
};

}  // namespace trocar::control
