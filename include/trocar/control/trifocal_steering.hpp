// The trifocal laser steering law of Tamadazte 2014 eq. (11)-(22): the beam direction 0z from the two
// image spots and the fundamental matrices 0F_L, 0F_R (eq. (16)), the mirror rotation rate omega that
// gives a first-order decay of both image errors (eq. (21)-(22), with the feed-forward term, k = 0 of
// eq. (19) and the factor 2 of eq. (18)), joint rates through D, and D identified in the images.
#pragma once

#include <Eigen/Core>
#include <cmath>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::control {

/// The weak calibration the law needs: the laser-to-camera fundamental matrices (any scale or sign,
/// e.g. from geometry::laser_fundamental with rough poses) and D, which maps the x and y components
/// of the mirror rotation rate omega (frame 0) to the joint rates: qdot = D (omega_x, omega_y).
template <Scalar S = double>
struct TrifocalCalibration {
  Mat3<S> F_0L{Mat3<S>::Zero()};   ///< 0F_L: 0z^T 0F_L p_L = 0 (eq. (10))
  Mat3<S> F_0R{Mat3<S>::Zero()};   ///< 0F_R: 0z^T 0F_R p_R = 0 (eq. (9))
  Mat2<S> D{Mat2<S>::Identity()};  ///< (omega_x, omega_y) -> qdot, 1/(rad/s) -> rad/s
};

/// The beam seen by the two cameras (eq. (11), (12), (16)).
template <Scalar S = double>
struct TrifocalBeam {
  Vec3<S> h_L{Vec3<S>::Zero()};  ///< 0F_L p_L (eq. (12)), the normal of the left epipolar plane
  Vec3<S> h_R{Vec3<S>::Zero()};  ///< 0F_R p_R (eq. (11))
  Vec3<S> z{Vec3<S>::UnitZ()};   ///< 0z = h_R x h_L / |h_R x h_L| (eq. (16))
  S kappa{0};                    ///< 1 / |h_R x h_L|
  S sin_angle{0};                ///< |h_R x h_L| / (|h_R| |h_L|): sine of the angle between the two planes
};

/// Settings of the law.
struct TrifocalSteeringConfig {
  double lambda{2.0};          ///< gain of eq. (21), 1/s, > 0 (lambda * period < 1 for a monotone decay)
  double min_sin_angle{1e-3};  ///< refuse when the two epipolar planes are closer than this (sine), in (0, 1)
};

/// One evaluation of the law.
template <Scalar S = double>
struct TrifocalCommand {
  Vec3<S> omega{Vec3<S>::Zero()};  ///< mirror rotation rate in frame 0 (eq. (22)), rad/s
  Vec3<S> z_dot{Vec3<S>::Zero()};  ///< the beam rate that omega gives, 2 omega x z (eq. (18))
  Vec2<S> qdot{Vec2<S>::Zero()};   ///< joint rates D (omega_x, omega_y), rad/s
  TrifocalBeam<S> beam{};          ///< the beam at the current spots
};

/// The beam direction from the two spots (eq. (11), (12), (16)). Errors: kNotFinite for NaN,
/// kDegenerate when h_R x h_L degenerates (the spot on the trifocal plane through the three
/// centres, at an epipole, or a zero F): sin_angle below min_sin_angle.
template <Scalar S>
[[nodiscard]] Result<TrifocalBeam<S>> trifocal_beam(const Mat3<S>& F_0L, const Mat3<S>& F_0R,
                                                    const Vec2<S>& p_L, const Vec2<S>& p_R,
                                                    S min_sin_angle = S(1e-3)) noexcept {
  if (!p_L.allFinite() || !p_R.allFinite()) return fail(Errc::kNotFinite, "trifocal_beam: non-finite spot");
  TrifocalBeam<S> b;
  b.h_L = F_0L * p_L.homogeneous();
  b.h_R = F_0R * p_R.homogeneous();
  if (!b.h_L.allFinite() || !b.h_R.allFinite())
    return fail(Errc::kNotFinite, "trifocal_beam: non-finite fundamental matrix");
  if (!(b.h_L.norm() > S(1e-9) * F_0L.norm() * p_L.homogeneous().norm()) ||
      !(b.h_R.norm() > S(1e-9) * F_0R.norm() * p_R.homogeneous().norm()))
    return fail(Errc::kDegenerate, "trifocal_beam: a spot is at the laser's epipole (h vanishes)");
  const Vec3<S> c = b.h_R.cross(b.h_L);
  const S nc = c.norm();
  const S nn = b.h_L.norm() * b.h_R.norm();
  if (!(nn > S(0))) return fail(Errc::kDegenerate, "trifocal_beam: a spot is at an epipole (h vanishes)");
  b.sin_angle = nc / nn;
  if (!(b.sin_angle >= min_sin_angle))
    return fail(Errc::kDegenerate, "trifocal_beam: h_R x h_L degenerates (spot near the trifocal plane)");
  b.kappa = S(1) / nc;
  b.z = c * b.kappa;
  return b;
}

/// The law of eq. (13)-(22). Derivation used here: differentiating eq. (13) gives eq. (15),
/// zdot x (h_R x h_L) = z x B with B = h_L x (0F_R pdot_R) - h_R x (0F_L pdot_L); with eq. (16),
/// zdot x z = kappa z x B, and eq. (18)-(19) with k = 0 give omega = z x zdot / 2 = -(kappa / 2) z x B.
/// Eq. (21), pdot_i = -lambda (p_i - p_i*) + pdot_i*, then gives
///   omega = (lambda kappa / 2) z x (h_L x 0F_R e_R - h_R x 0F_L e_L)
///           - (kappa / 2) z x (h_L x 0F_R pdot_R* - h_R x 0F_L pdot_L*),
/// eq. (22) with its signs and factor 1/2 written out (the paper's print folds them into lambda
/// and into the sign of the feed-forward). Image velocities are (u_dot, v_dot, 0). omega is
/// invariant to the scale and sign of either F. noexcept, allocation-free.
template <Scalar S = double>
class TrifocalSteeringLaw {
 public:
  /// Checked construction: finite F of rank >= 2 (non-zero), finite invertible D, lambda > 0.
  [[nodiscard]] static Result<TrifocalSteeringLaw> create(
      const TrifocalCalibration<S>& calib, const TrifocalSteeringConfig& config = {}) noexcept {
    if (!calib.F_0L.allFinite() || !calib.F_0R.allFinite() || !calib.D.allFinite())
      return fail(Errc::kNotFinite, "TrifocalSteeringLaw: non-finite calibration");
    if (!(calib.F_0L.norm() > S(0)) || !(calib.F_0R.norm() > S(0)))
      return fail(Errc::kDegenerate, "TrifocalSteeringLaw: a fundamental matrix is zero");
    using std::abs;
    if (!(abs(calib.D.determinant()) > S(1e-12) * calib.D.squaredNorm()))
      return fail(Errc::kSingular, "TrifocalSteeringLaw: D is singular");
    if (!std::isfinite(config.lambda) || !(config.lambda > 0.0))
      return fail(Errc::kInvalidArgument, "TrifocalSteeringLaw: lambda must be positive and finite");
    if (!(config.min_sin_angle > 0.0 && config.min_sin_angle < 1.0))
      return fail(Errc::kInvalidArgument, "TrifocalSteeringLaw: min_sin_angle must be in (0, 1)");
    TrifocalSteeringLaw law;
    law.calib_ = calib;
    law.config_ = config;
    return law;
  }

  /// Eq. (22) at the spots p_L, p_R towards p_L*, p_R*, with the desired spots' rates pdot_L*,
  /// pdot_R* (pixels/s; zero for a point-to-point move). Errors: those of trifocal_beam, kNotFinite for a
  /// non-finite target.
  [[nodiscard]] Result<TrifocalCommand<S>> compute(
      const Vec2<S>& p_L, const Vec2<S>& p_R, const Vec2<S>& p_L_star, const Vec2<S>& p_R_star,
      const Vec2<S>& pdot_L_star = Vec2<S>::Zero(),
      const Vec2<S>& pdot_R_star = Vec2<S>::Zero()) const noexcept {
    if (!p_L_star.allFinite() || !p_R_star.allFinite() || !pdot_L_star.allFinite() ||
        !pdot_R_star.allFinite())
      return fail(Errc::kNotFinite, "TrifocalSteeringLaw: non-finite target");
    auto beam = trifocal_beam<S>(calib_.F_0L, calib_.F_0R, p_L, p_R, S(config_.min_sin_angle));
    if (!beam) return beam.error();
    const S lambda = S(config_.lambda);
    // Desired image velocities of eq. (21), as homogeneous directions (third entry 0).
    const Vec2<S> vL = -lambda * (p_L - p_L_star) + pdot_L_star;
    const Vec2<S> vR = -lambda * (p_R - p_R_star) + pdot_R_star;
    const Vec3<S> hdot_L = calib_.F_0L.template leftCols<2>() * vL;
    const Vec3<S> hdot_R = calib_.F_0R.template leftCols<2>() * vR;
    const Vec3<S> B = beam->h_L.cross(hdot_R) - beam->h_R.cross(hdot_L);
    TrifocalCommand<S> out;
    out.beam = *beam;
    out.omega = (-beam->kappa / S(2)) * beam->z.cross(B);
    out.z_dot = S(2) * out.omega.cross(beam->z);
    out.qdot = calib_.D * out.omega.template head<2>();
    if (!out.qdot.allFinite() || !out.omega.allFinite())
      return fail(Errc::kNotFinite, "TrifocalSteeringLaw: non-finite command");
    return out;
  }

  [[nodiscard]] const TrifocalCalibration<S>& calibration() const noexcept { return calib_; }
  [[nodiscard]] const TrifocalSteeringConfig& config() const noexcept { return config_; }
  /// Change the gain (lambda > 0, finite).
  Status set_lambda(double lambda) noexcept {
    if (!std::isfinite(lambda) || !(lambda > 0.0))
      return fail(Errc::kInvalidArgument, "TrifocalSteeringLaw: lambda must be positive and finite");
    config_.lambda = lambda;
    return ok();
  }

 private:
  TrifocalSteeringLaw() = default;
  TrifocalCalibration<S> calib_{};
  TrifocalSteeringConfig config_{};
};

/// A stereo observation of the spot: left and right pixels.
template <Scalar S = double>
struct StereoSpot {
  Vec2<S> p_L{Vec2<S>::Zero()};
  Vec2<S> p_R{Vec2<S>::Zero()};
};

/// D identified in the images, as Tamadazte 2014 §V.B does: the spot observed at rest and after a small move
/// of each joint (d_alpha, d_beta rad); each move's beam change, from eq. (16), gives the rotation
/// rate per joint rate omega_k = z x (z_k - z) / (2 d_k) (eq. (18)-(19), k = 0), and
/// D = [omega_1 omega_2]_xy^-1. Uses the same F as the law, so errors of a rough F are partly
/// absorbed. Errors: those of trifocal_beam, kInvalidArgument for a zero move, kSingular when
/// the two moves turn the beam about parallel axes.
template <Scalar S>
[[nodiscard]] Result<Mat2<S>> identify_mirror_d(const Mat3<S>& F_0L, const Mat3<S>& F_0R,
                                                const StereoSpot<S>& rest, const StereoSpot<S>& after_alpha,
                                                S d_alpha, const StereoSpot<S>& after_beta,
                                                S d_beta) noexcept {
  using std::abs;
  if (!(abs(d_alpha) > S(0)) || !(abs(d_beta) > S(0)))
    return fail(Errc::kInvalidArgument, "identify_mirror_d: the joint moves must be non-zero");
  auto b0 = trifocal_beam<S>(F_0L, F_0R, rest.p_L, rest.p_R);
  if (!b0) return b0.error();
  auto b1 = trifocal_beam<S>(F_0L, F_0R, after_alpha.p_L, after_alpha.p_R);
  if (!b1) return b1.error();
  auto b2 = trifocal_beam<S>(F_0L, F_0R, after_beta.p_L, after_beta.p_R);
  if (!b2) return b2.error();
  const Vec3<S>& z = b0->z;
  const Vec3<S> w1 = z.cross(b1->z - z) / (S(2) * d_alpha);
  const Vec3<S> w2 = z.cross(b2->z - z) / (S(2) * d_beta);
  Mat2<S> W;
  W.col(0) = w1.template head<2>();
  W.col(1) = w2.template head<2>();
  const S det = W.determinant();
  if (!(abs(det) > S(1e-9) * W.squaredNorm()))
    return fail(Errc::kSingular, "identify_mirror_d: the two moves turn the beam about parallel axes");
  return Mat2<S>(W.inverse());
}

}  // namespace trocar::control
