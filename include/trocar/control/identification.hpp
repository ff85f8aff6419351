// Identification of the image Jacobian J_omega from constant rotation references applied for
// Delta T (Krupa 2003 eq. (9)), several small back-and-forth displacements averaged by least squares
// to reject breathing (Krupa 2003 §V.C, Fig. 14), and the plan that drives it from the loop.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "trocar/control/multistage_law.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::control {

/// An identified J_omega with its quality.
template <Scalar S>
struct JacobianEstimate {
  Mat2<S> J{Mat2<S>::Zero()};  ///< px/rad
  S residual_rms{0};  ///< RMS of |Delta s - J Delta q| over the moves (px), resolved to ~1e-8 RMS |Delta s|
  S condition{std::numeric_limits<S>::infinity()};             ///< condition number of J
  S excitation_condition{std::numeric_limits<S>::infinity()};  ///< of sum Delta q Delta q^T
  int moves{0};                                                ///< displacements used
};

/// Eq. (9) as printed: one move along omega_x (q_x = omega_x* Delta T, image displacement ds_x) and
/// one along omega_y give the columns ds_x / q_x and ds_y / q_y. kInvalidArgument for |q| <= 0 (no
/// motion), kNotFinite for non-finite input, kSingular for a singular result.
template <Scalar S>
[[nodiscard]] Result<JacobianEstimate<S>> jacobian_from_axis_moves(S q_x, const Vec2<S>& ds_x, S q_y,
                                                                   const Vec2<S>& ds_y) noexcept {
  if (!std::isfinite(q_x) || !std::isfinite(q_y) || !ds_x.allFinite() || !ds_y.allFinite())
    return fail(Errc::kNotFinite, "jacobian_from_axis_moves: non-finite input");
  if (!(std::abs(q_x) > S(0)) || !(std::abs(q_y) > S(0)))
    return fail(Errc::kInvalidArgument, "jacobian_from_axis_moves: both rotations must be non-zero");
  JacobianEstimate<S> e;
  e.J.col(0) = ds_x / q_x;
  e.J.col(1) = ds_y / q_y;
  e.condition = condition_number_2x2<S>(e.J);
  e.excitation_condition = std::max(q_x * q_x, q_y * q_y) / std::min(q_x * q_x, q_y * q_y);
  e.moves = 2;
  if (!e.J.allFinite() || !std::isfinite(e.condition))
    return fail(Errc::kSingular, "jacobian_from_axis_moves: the identified Jacobian is singular");
  return e;
}

/// Least squares over many moves: J = argmin sum |Delta s_i - J Delta q_i|^2, i.e.
/// J = (sum Delta s Delta q^T)(sum Delta q Delta q^T)^-1. Fixed-size accumulators, no allocation.
template <Scalar S>
class JacobianLeastSquares {
 public:
  /// One move: the rotation Delta q = omega* Delta T applied (rad) and the spot's displacement (px).
  /// kNotFinite for non-finite input (the move is not added).
  Status add(const Vec2<S>& dq, const Vec2<S>& ds) noexcept {
    if (!dq.allFinite() || !ds.allFinite())
      return fail(Errc::kNotFinite, "JacobianLeastSquares: non-finite move");
    Qq_ += dq * dq.transpose();
    Sq_ += ds * dq.transpose();
    ss_ += ds.squaredNorm();
    ++n_;
    return ok();
  }

  void reset() noexcept { *this = JacobianLeastSquares{}; }
  [[nodiscard]] int moves() const noexcept { return n_; }

  /// kInsufficientData with fewer than 2 moves; kSingular when the moves do not span both axes
  /// (excitation condition above max_excitation_condition) or the result is singular.
  [[nodiscard]] Result<JacobianEstimate<S>> solve(S max_excitation_condition = S(1e6)) const noexcept {
    if (n_ < 2) return fail(Errc::kInsufficientData, "JacobianLeastSquares: need at least two moves");
    const S exc = condition_number_2x2<S>(Qq_);  // Qq is symmetric PSD: eigenvalue ratio
    if (!(exc <= max_excitation_condition))
      return fail(Errc::kSingular, "JacobianLeastSquares: the moves do not excite both rotation axes");
    Mat2<S> Qinv;
    Qinv << Qq_(1, 1), -Qq_(0, 1), -Qq_(1, 0), Qq_(0, 0);
    Qinv /= Qq_.determinant();
    JacobianEstimate<S> e;
    e.J = Sq_ * Qinv;
    // sum |ds - J dq|^2 = sum |ds|^2 - 2 tr(J^T Sq) + tr(J Qq J^T).
    const S rss = ss_ - S(2) * (e.J.transpose() * Sq_).trace() + (e.J * Qq_ * e.J.transpose()).trace();
    e.residual_rms = std::sqrt(std::max(S(0), rss) / S(n_));
    e.condition = condition_number_2x2<S>(e.J);
    e.excitation_condition = exc;
    e.moves = n_;
    if (!e.J.allFinite() || !std::isfinite(e.condition))
      return fail(Errc::kSingular, "JacobianLeastSquares: the identified Jacobian is singular");
    return e;
  }

 private:
  Mat2<S> Qq_{Mat2<S>::Zero()};
  Mat2<S> Sq_{Mat2<S>::Zero()};
  S ss_{0};
  int n_{0};
};

/// Least squares over moves made while the scene drifts (breathing, Krupa 2003 §V.C): each move i
/// gives Delta s_i = J Delta q_i + b + c t_i, where b is the drift per move and c its trend (t_i:
/// the move's mid-time, s, relative to any fixed origin). Four unknowns per image axis, fixed-size
/// normal equations, no allocation. The residual is what the drift model does not explain.
template <Scalar S>
class JacobianDriftLeastSquares {
 public:
  /// One move: Delta q (rad), the spot's displacement over it (px) and its mid-time t (s).
  /// kNotFinite for non-finite input (the move is not added).
  Status add(const Vec2<S>& dq, const Vec2<S>& ds, S t) noexcept {
    if (!dq.allFinite() || !ds.allFinite() || !std::isfinite(t))
      return fail(Errc::kNotFinite, "JacobianDriftLeastSquares: non-finite move");
    const Eigen::Matrix<S, 4, 1> x(dq.x(), dq.y(), S(1), t);
    N_ += x * x.transpose();
    R_ += x * ds.transpose();
    ss_ += ds.squaredNorm();
    dqq_ += dq.squaredNorm();
    ++n_;
    return ok();
  }

  void reset() noexcept { *this = JacobianDriftLeastSquares{}; }
  [[nodiscard]] int moves() const noexcept { return n_; }

  /// kInsufficientData with fewer than 5 moves (4 unknowns and one degree of freedom for the
  /// residual); kSingular when the moves and times do not separate J from the drift (the normal
  /// matrix's condition above max_excitation_condition) or J is singular.
  [[nodiscard]] Result<JacobianEstimate<S>> solve(S max_excitation_condition = S(1e8)) const noexcept {
    if (n_ < 5) return fail(Errc::kInsufficientData, "JacobianDriftLeastSquares: need at least five moves");
    // Scale the columns so the condition number measures the design, not the units.
    Eigen::Matrix<S, 4, 1> sc;
    for (int i = 0; i < 4; ++i) sc(i) = N_(i, i) > S(0) ? S(1) / std::sqrt(N_(i, i)) : S(0);
    const Eigen::Matrix<S, 4, 4> Ns = sc.asDiagonal() * N_ * sc.asDiagonal();
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<S, 4, 4>> eig(Ns, Eigen::EigenvaluesOnly);
    const S lmin = eig.eigenvalues()(0), lmax = eig.eigenvalues()(3);
    const S exc = lmin > S(0) ? lmax / lmin : std::numeric_limits<S>::infinity();
    if (!(exc <= max_excitation_condition))
      return fail(Errc::kSingular, "JacobianDriftLeastSquares: the moves do not separate J from the drift");
    const Eigen::Matrix<S, 4, 2> theta = sc.asDiagonal() * Ns.ldlt().solve(sc.asDiagonal() * R_);
    JacobianEstimate<S> e;
    e.J = theta.template topRows<2>().transpose();
    // sum |ds - theta^T x|^2 = sum |ds|^2 - 2 tr(theta^T R) + tr(theta^T N theta).
    const S rss = ss_ - S(2) * (theta.transpose() * R_).trace() + (theta.transpose() * N_ * theta).trace();
    e.residual_rms = std::sqrt(std::max(S(0), rss) / S(n_));
    e.condition = condition_number_2x2<S>(e.J);
    e.excitation_condition = exc;
    e.moves = n_;
    if (!e.J.allFinite() || !std::isfinite(e.condition))
      return fail(Errc::kSingular, "JacobianDriftLeastSquares: the identified Jacobian is singular");
    return e;
  }

  /// RMS rotation of the moves (rad): residual_rms / (rms_rotation sigma_min(J)) bounds the
  /// relative error of J that the residual implies.
  [[nodiscard]] S rms_rotation() const noexcept { return n_ > 0 ? std::sqrt(dqq_ / S(n_)) : S(0); }

 private:
  Eigen::Matrix<S, 4, 4> N_{Eigen::Matrix<S, 4, 4>::Zero()};
  Eigen::Matrix<S, 4, 2> R_{Eigen::Matrix<S, 4, 2>::Zero()};
  S ss_{0};
  S dqq_{0};
  int n_{0};
};

/// Settings of IdentificationPlan. The slow procedure of Fig. 14 uses several cycles spread over
/// breathing periods; the fast one a single cycle between two breaths.
template <Scalar S>
struct IdentificationConfig {
  S omega{S(0.05)};                    ///< rotation rate of each move (rad/s), > 0
  S move_time{S(0.2)};                 ///< Delta T of each move (s), > 0
  S hold_time{S(0)};                   ///< pause at zero velocity after each move (s), >= 0
  int cycles{4};                       ///< repetitions of (+x, -x, +y, -y), >= 1
  S max_excitation_condition{S(1e6)};  ///< passed to JacobianLeastSquares::solve
};

/// Drives the identification from the loop: at every cycle the loop gives the time and the
/// measured spot and receives the rotation reference W* = (omega_x, omega_y, 0) to apply until the
/// next call. Moves go +x, -x, +y, -y (back and forth, so the spot returns near its start and a
/// breathing disturbance enters each pair only through its second difference); each move's
/// Delta q is omega times the time between the calls that switched it on and off.
template <Scalar S>
class IdentificationPlan {
 public:
  /// kInvalidArgument / kNotFinite for settings out of range.
  [[nodiscard]] static Result<IdentificationPlan> create(const IdentificationConfig<S>& c) noexcept {
    if (!std::isfinite(c.omega) || !std::isfinite(c.move_time) || !std::isfinite(c.hold_time) ||
        !std::isfinite(c.max_excitation_condition))
      return fail(Errc::kNotFinite, "IdentificationPlan: non-finite setting");
    if (!(c.omega > S(0)) || !(c.move_time > S(0)) || !(c.hold_time >= S(0)) || c.cycles < 1 ||
        !(c.max_excitation_condition >= S(1)))
      return fail(Errc::kInvalidArgument,
                  "IdentificationPlan: need omega > 0, move_time > 0, hold_time >= 0, cycles >= 1");
    IdentificationPlan p;
    p.c_ = c;
    return p;
  }

  /// One loop cycle: time t (s, increasing) and the spot measured at t (px). Returns the reference
  /// to apply now, (0, 0, 0) once done(). kNotFinite for a non-finite spot or time, kInvalidArgument
  /// for a time going backwards; the plan restarts the current move after an error.
  [[nodiscard]] Result<Vec3<S>> update(S t, const Vec2<S>& spot) noexcept {
    if (!std::isfinite(t) || !spot.allFinite()) {
      abort_move();
      return fail(Errc::kNotFinite, "IdentificationPlan: non-finite time or spot");
    }
    if (started_ && !(t >= t_last_)) {
      abort_move();
      return fail(Errc::kInvalidArgument, "IdentificationPlan: time went backwards");
    }
    started_ = true;
    t_last_ = t;
    if (done()) return Vec3<S>(Vec3<S>::Zero());
    // Sample times accumulate rounding: a move or hold ends within 1e-6 of its nominal length.
    const S slack = S(1e-6) * c_.move_time;
    if (moving_) {
      if (t - t_on_ >= c_.move_time - slack) {
        // The move ends now: record it, then hold or start the next one.
        const Vec2<S> dq = direction(move_) * (c_.omega * (t - t_on_));
        (void)ls_.add(dq, spot - s_on_);
        moving_ = false;
        ++move_;
        t_off_ = t;
        if (done()) return Vec3<S>(Vec3<S>::Zero());
      } else {
        return reference();
      }
    }
    if (t - t_off_ < c_.hold_time - slack) return Vec3<S>(Vec3<S>::Zero());
    moving_ = true;
    t_on_ = t;
    s_on_ = spot;
    return reference();
  }

  [[nodiscard]] bool done() const noexcept { return move_ >= total_moves(); }
  [[nodiscard]] int moves_done() const noexcept { return move_; }
  [[nodiscard]] int total_moves() const noexcept { return 4 * c_.cycles; }
  /// Nominal duration of the whole plan (s), without the loop's sampling.
  [[nodiscard]] S duration() const noexcept { return S(total_moves()) * (c_.move_time + c_.hold_time); }
  /// The estimate from the moves so far (the errors of JacobianLeastSquares::solve).
  [[nodiscard]] Result<JacobianEstimate<S>> result() const noexcept {
    return ls_.solve(c_.max_excitation_condition);
  }
  /// Start again from the first move.
  void reset() noexcept {
    ls_.reset();
    move_ = 0;
    moving_ = false;
    started_ = false;
    t_off_ = -std::numeric_limits<S>::infinity();
  }

 private:
  IdentificationPlan() = default;

  [[nodiscard]] static Vec2<S> direction(int move) noexcept {
    switch (move % 4) {
      case 0:
        return Vec2<S>(S(1), S(0));
      case 1:
        return Vec2<S>(S(-1), S(0));
      case 2:
        return Vec2<S>(S(0), S(1));
      default:
        return Vec2<S>(S(0), S(-1));
    }
  }
  [[nodiscard]] Vec3<S> reference() const noexcept {
    const Vec2<S> w = direction(move_) * c_.omega;
    return Vec3<S>(w.x(), w.y(), S(0));
  }
  void abort_move() noexcept { moving_ = false; }

  IdentificationConfig<S> c_{};
  JacobianLeastSquares<S> ls_{};
  int move_{0};
  bool moving_{false};
  bool started_{false};
  S t_on_{0};
  S t_off_{-std::numeric_limits<S>::infinity()};
  S t_last_{0};
  Vec2<S> s_on_{Vec2<S>::Zero()};
};

}  // namespace trocar::control
