// The laparoscope's multistage servo laws: stage 1 centring (Krupa 2003 eq. (7)), stage 2 open-loop
// descent at constant v_z (Krupa 2003 §IV.B), stage 3 depth law (Krupa 2003 eq. (8)) with the
// centring still running, and the interaction model M_I (Krupa 2003 eq. (10)).
#pragma once

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::control {

/// Gains and law-level bounds of MultistageLaw. The loop's command gate saturates velocity and
/// acceleration again; these bounds keep the law's own output meaningful (a uniformly scaled
/// rotation keeps the straight image trajectory that the gate's per-axis clamp would bend).
template <Scalar S>
struct MultistageGains {
  Mat2<S> K{Mat2<S>::Identity()};  ///< image gain of eq. (7) (1/s); its symmetric part positive definite
  S k{S(1)};                       ///< depth gain of eq. (8) (1/s), > 0
  S descent_speed{S(0.005)};       ///< stage 2 v_z* (m/s), != 0; > 0 inserts the tool towards the organ
  S max_omega{S(0)};               ///< bound on |(omega_x, omega_y)| (rad/s), scaled uniformly; 0 = none
  S max_vz{S(0)};                  ///< bound on |v_z| (m/s), clamped; 0 = none
  S max_condition{S(1e4)};         ///< largest condition number of the identified J_omega accepted, >= 1
};

/// Condition number sigma_max / sigma_min of a 2x2 matrix, in closed form (infinity when singular).
template <Scalar S>
[[nodiscard]] S condition_number_2x2(const Mat2<S>& M) noexcept {
  const S f2 = M.squaredNorm();             // sigma1^2 + sigma2^2
  const S det = std::abs(M.determinant());  // sigma1 sigma2
  const S h = std::sqrt(std::max(S(0), f2 * f2 - S(4) * det * det));
  const S s1 = std::sqrt((f2 + h) / S(2));
  const S s2 = s1 > S(0) ? det / s1 : S(0);
  return s2 > S(0) ? s1 / s2 : std::numeric_limits<S>::infinity();
}

/// M_I of Krupa 2003 eq. (10): the model mapping W* = (omega_x, omega_y, v_z) to the rate of
/// S = (u_p, v_p, d0), [[J_hat, 0], [0, -1]] (v_z = d_dot - d0_dot with d_dot neglected).
template <Scalar S>
[[nodiscard]] Mat3<S> multistage_model(const Mat2<S>& J_hat) noexcept {
  Mat3<S> M = Mat3<S>::Zero();
  M.template topLeftCorner<2, 2>() = J_hat;
  M(2, 2) = S(-1);
  return M;
}

/// The three stages of Krupa 2003 §IV.B as one law object holding the gains and the identified
/// J_omega (eq. (9)) with its inverse. Each stage returns the raw command W* = (omega_x, omega_y,
/// v_z) (rad/s, rad/s, m/s), finite and within the law-level bounds, or an error; the loop passes it
/// through the command gate. One evaluation allocates nothing.
template <Scalar S>
class MultistageLaw {
 public:
  /// kInvalidArgument for a K whose symmetric part is not positive definite, k <= 0, a zero
  /// descent speed, negative bounds or max_condition < 1; kNotFinite for non-finite gains; the
  /// errors of set_jacobian for J_hat.
  [[nodiscard]] static Result<MultistageLaw> create(const MultistageGains<S>& g,
                                                    const Mat2<S>& J_hat) noexcept {
    if (!g.K.allFinite() || !std::isfinite(g.k) || !std::isfinite(g.descent_speed) ||
        !std::isfinite(g.max_omega) || !std::isfinite(g.max_vz) || !std::isfinite(g.max_condition))
      return fail(Errc::kNotFinite, "MultistageLaw: non-finite gain");
    const Mat2<S> Ks = (g.K + g.K.transpose()) / S(2);
    if (!(Ks(0, 0) > S(0)) || !(Ks.determinant() > S(0)))
      return fail(Errc::kInvalidArgument, "MultistageLaw: K's symmetric part must be positive definite");
    if (!(g.k > S(0))) return fail(Errc::kInvalidArgument, "MultistageLaw: the depth gain k must be > 0");
    if (!(g.descent_speed != S(0)))
      return fail(Errc::kInvalidArgument, "MultistageLaw: descent_speed must be != 0");
    if (!(g.max_omega >= S(0)) || !(g.max_vz >= S(0)))
      return fail(Errc::kInvalidArgument, "MultistageLaw: bounds must be >= 0 (0 = none)");
    if (!(g.max_condition >= S(1)))
      return fail(Errc::kInvalidArgument, "MultistageLaw: max_condition must be >= 1");
    MultistageLaw law;
    law.g_ = g;
    TROCAR_TRY(law.set_jacobian(J_hat));
    return law;
  }

  /// Replace the identified J_omega (re-identification). kNotFinite for non-finite entries,
  /// kSingular when its condition number exceeds max_condition; the old one is kept on error.
  Status set_jacobian(const Mat2<S>& J_hat) noexcept {
    if (!J_hat.allFinite()) return fail(Errc::kNotFinite, "MultistageLaw: non-finite Jacobian");
    const S c = condition_number_2x2<S>(J_hat);
    if (!(c <= g_.max_condition))
      return fail(Errc::kSingular, "MultistageLaw: the Jacobian is singular or ill-conditioned");
    const S det = J_hat.determinant();
    Mat2<S> inv;
    inv << J_hat(1, 1), -J_hat(0, 1), -J_hat(1, 0), J_hat(0, 0);
    inv /= det;
    if (!inv.allFinite()) return fail(Errc::kSingular, "MultistageLaw: the Jacobian's inverse overflows");
    J_ = J_hat;
    J_inv_ = inv;
    condition_ = c;
    return ok();
  }

  [[nodiscard]] const MultistageGains<S>& gains() const noexcept { return g_; }
  [[nodiscard]] const Mat2<S>& jacobian() const noexcept { return J_; }
  [[nodiscard]] const Mat2<S>& jacobian_inverse() const noexcept { return J_inv_; }
  /// Condition number of the identified J_omega (quality of the model in use).
  [[nodiscard]] S condition() const noexcept { return condition_; }
  /// M_I of eq. (10) for the J_omega in use.
  [[nodiscard]] Mat3<S> model() const noexcept { return multistage_model<S>(J_); }

  /// Stage 1, eq. (7) with d_dot = 0 (the paper's practice, §IV.C): omega = J^-1 K (s* - s),
  /// v_z = 0. s, s_star: spot image and its set point (px).
  [[nodiscard]] Result<Vec3<S>> centring(const Vec2<S>& s, const Vec2<S>& s_star) const noexcept {
    return centring(s, s_star, Vec2<S>::Zero(), S(0));
  }

  /// Stage 1, eq. (7) with the d_dot term: omega = J^-1 (K (s* - s) - J_3 d_dot), v_z = 0.
  /// J3: the third column of J_S (px/m, laparoscope_interaction); d_dot: rate of d (m/s).
  [[nodiscard]] Result<Vec3<S>> centring(const Vec2<S>& s, const Vec2<S>& s_star, const Vec2<S>& J3,
                                         S d_dot) const noexcept {
    const auto w = orientation(s, s_star, J3, d_dot);
    if (!w) return w.error();
    return Vec3<S>(w->x(), w->y(), S(0));
  }

  /// Stage 2, pure open loop (§IV.B): W* = (0, 0, descent_speed), bounded by max_vz.
  [[nodiscard]] Result<Vec3<S>> descent() const noexcept {
    return Vec3<S>(S(0), S(0), bound_vz(g_.descent_speed));
  }

  /// Stage 2 with the orientation servo running on a fixed set point (§V.B step 4): omega of
  /// eq. (7) with d_dot = 0 and v_z = descent_speed.
  [[nodiscard]] Result<Vec3<S>> descent(const Vec2<S>& s, const Vec2<S>& s_star) const noexcept {
    const auto w = orientation(s, s_star, Vec2<S>::Zero(), S(0));
    if (!w) return w.error();
    return Vec3<S>(w->x(), w->y(), bound_vz(g_.descent_speed));
  }

  /// Stage 3: omega of eq. (7) and the depth law eq. (8), v_z = d_dot - k (d0* - d0). d0: the
  /// measured distance from the first LED to the spot (m, cross ratio eq. (2)); d0_star its set
  /// point; d_dot the rate of d (m/s), 0 in the paper's practice.
  [[nodiscard]] Result<Vec3<S>> depth(const Vec2<S>& s, const Vec2<S>& s_star, S d0, S d0_star,
                                      S d_dot = S(0)) const noexcept {
    return depth(s, s_star, d0, d0_star, d_dot, Vec2<S>::Zero());
  }

  /// Stage 3 with the d_dot term of eq. (7) in the orientation servo as well (J3 as in centring).
  [[nodiscard]] Result<Vec3<S>> depth(const Vec2<S>& s, const Vec2<S>& s_star, S d0, S d0_star, S d_dot,
                                      const Vec2<S>& J3) const noexcept {
    if (!std::isfinite(d0) || !std::isfinite(d0_star) || !std::isfinite(d_dot))
      return fail(Errc::kNotFinite, "MultistageLaw: non-finite depth input");
    const auto w = orientation(s, s_star, J3, d_dot);
    if (!w) return w.error();
    const S vz = d_dot - g_.k * (d0_star - d0);
    if (!std::isfinite(vz)) return fail(Errc::kNotFinite, "MultistageLaw: depth command overflow");
    return Vec3<S>(w->x(), w->y(), bound_vz(vz));
  }

  /// Eq. (7) towards a moving set point s_ref(t) (a planned image path), its rate s_ref_dot (px/s)
  /// as a feedforward: omega = J^-1 (s_ref_dot + K (s_ref - s)), v_z given (0 while centring,
  /// descent_speed while descending; bounded by max_vz). With J exact the tracking error obeys
  /// e_dot = -K e: the gain, hence the bandwidth, is unchanged; the path sets the speed.
  [[nodiscard]] Result<Vec3<S>> tracking(const Vec2<S>& s, const Vec2<S>& s_ref, const Vec2<S>& s_ref_dot,
                                         S vz) const noexcept {
    if (!std::isfinite(vz)) return fail(Errc::kNotFinite, "MultistageLaw: non-finite v_z");
    const auto w = orientation(s, s_ref, -s_ref_dot, S(1));
    if (!w) return w.error();
    return Vec3<S>(w->x(), w->y(), bound_vz(vz));
  }

  /// Eq. (8) towards a moving depth set point d0_ref(t) with its rate d0_ref_dot (m/s) as a
  /// feedforward (M_I of eq. (10): d0_dot = -v_z): v_z = -d0_ref_dot - k (d0_ref - d0), and omega
  /// as in tracking().
  [[nodiscard]] Result<Vec3<S>> depth_tracking(const Vec2<S>& s, const Vec2<S>& s_ref,
                                               const Vec2<S>& s_ref_dot, S d0, S d0_ref,
                                               S d0_ref_dot) const noexcept {
    if (!std::isfinite(d0) || !std::isfinite(d0_ref) || !std::isfinite(d0_ref_dot))
      return fail(Errc::kNotFinite, "MultistageLaw: non-finite depth input");
    return tracking(s, s_ref, s_ref_dot, -d0_ref_dot - g_.k * (d0_ref - d0));
  }

 private:
  MultistageLaw() = default;

  [[nodiscard]] Result<Vec2<S>> orientation(const Vec2<S>& s, const Vec2<S>& s_star, const Vec2<S>& J3,
                                            S d_dot) const noexcept {
    if (!s.allFinite() || !s_star.allFinite() || !J3.allFinite() || !std::isfinite(d_dot))
      return fail(Errc::kNotFinite, "MultistageLaw: non-finite image input");
    Vec2<S> w = J_inv_ * (g_.K * (s_star - s) - J3 * d_dot);
    if (!w.allFinite()) return fail(Errc::kNotFinite, "MultistageLaw: rotation command overflow");
    if (g_.max_omega > S(0)) {
      const S n = w.norm();
      if (n > g_.max_omega) w *= g_.max_omega / n;
    }
    return w;
  }

  [[nodiscard]] S bound_vz(S vz) const noexcept {
    if (g_.max_vz > S(0)) return std::clamp(vz, -g_.max_vz, g_.max_vz);
    return vz;
  }

  MultistageGains<S> g_{};
  Mat2<S> J_{Mat2<S>::Identity()};
  Mat2<S> J_inv_{Mat2<S>::Identity()};
  S condition_{S(1)};
};

}  // namespace trocar::control
