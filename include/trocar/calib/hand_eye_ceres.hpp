// Maximum-likelihood refinement of hand-eye calibration (Agustinos 2014 §II.B, Gras 2016 eq. (2))
// with Ceres: X and Y of G_i X H_i = Y jointly over all stations, noise on robot and camera poses
// (first-order, then exact errors-in-variables likelihood), Huber/Cauchy loss, covariance of X and
// per-station residuals for outlier reporting.
#pragma once

#include <ceres/ceres.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <numbers>
#include <utility>
#include <vector>

#include "trocar/calib/hand_eye.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"

namespace trocar::calib {

enum class RobustLoss : std::uint8_t { kNone, kHuber, kCauchy };

/// How the first stage's Jacobian is computed: closed form (fast), or ceres::Jet through trocar's
/// so3::exp and so3::log (the reference the closed form is tested against). The exact stage always
/// uses its closed form (tested against HandEyeEivAutoDiff).
enum class HandEyeJacobian : std::uint8_t { kAnalytic, kAutoDiff };

/// Which likelihood is maximised: the per-station residual whitened to first order (fast, but its
/// Jacobian holds the noisy poses, which leaves an O(σ²) bias in t_X that does not average out with
/// N), or the exact errors-in-variables one, where each station's true robot pose is estimated too
/// (a 6-parameter nuisance per station, eliminated by a Schur complement), started from the first.
enum class HandEyeLikelihood : std::uint8_t { kFirstOrder, kExact };

/// Settings of refine_hand_eye. Sigmas are per axis, of right perturbations of the given poses.
struct HandEyeRefineOptions {
  double sigma_robot_rotation{0.5 * std::numbers::pi / 180.0};   ///< rad, of T_base_flange
  double sigma_robot_translation{0.5e-3};                        ///< m, of T_base_flange
  double sigma_camera_rotation{0.5 * std::numbers::pi / 180.0};  ///< rad, of T_cam_target
  double sigma_camera_translation{0.5e-3};                       ///< m, of T_cam_target
  RobustLoss loss{RobustLoss::kCauchy};
  double loss_scale{3.0};      ///< whitened residual norm where the loss starts to bend, > 0
  double outlier_chi2{22.46};  ///< whitened squared norm above which a station is an outlier (6 dof, 99.9 %)
  int max_iterations{50};      ///< Levenberg–Marquardt iterations per stage
  bool compute_covariance{true};  ///< Gauss–Newton covariance of X at the estimate
  HandEyeJacobian jacobian{HandEyeJacobian::kAnalytic};
  double initial_scale_factor{
      2.0};             ///< first robust scale = this × median initial whitened norm (≥ loss_scale)
  bool reweight{true};  ///< rebuild the noise weights at the estimate between loss stages
  HandEyeLikelihood likelihood{HandEyeLikelihood::kExact};  ///< kExact: first order, then exact EIV
};

/// What the refinement found and how sure it is.
template <class Pose>
struct HandEyeRefinement {
  Pose X = Pose::Identity();  ///< T_flange_cam (eye-in-hand) or T_base_cam (eye-to-hand)
  Pose Y = Pose::Identity();  ///< T_base_target (eye-in-hand) or T_flange_target (eye-to-hand)
  /// Covariance of the error of X̂ = (R_X exp([e_ω]x), t_X + e_t), e = (e_t, e_ω) = (t̂ − t, log(R_Xᵀ R̂_X)):
  /// the estimate relative to the truth in both parts; translation in m, rotation in rad.
  Mat6<double> covariance_X = Mat6<double>::Zero();
  bool covariance_valid{false};
  std::vector<double> station_residuals;  ///< whitened residual norm of each station (≈ √6 when inlying)
  std::vector<std::size_t> outliers;      ///< stations whose squared residual exceeds outlier_chi2
  double rotation_rms{0.0};               ///< RMS rotation of Y⁻¹ G X H over the inliers, rad
  double translation_rms{0.0};            ///< RMS translation of Y⁻¹ G X H over the inliers, m
  int iterations{0};
  double final_cost{0.0};
};

namespace detail {

/// Per-station constants of the residual W (t_E, ω_E) of E = Y⁻¹ G X H, with X = (R_X0 exp(x_ω), x_t)
/// and Y = (R_Y0 exp(y_ω), y_t): R_E = exp(y_ω)ᵀ M exp(x_ω) R_H, t_E = exp(y_ω)ᵀ u with
/// u = M exp(x_ω) t_H + B x_t + R_Y0ᵀ (t_G − y_t).
struct HandEyeStation {
  Mat3<double> M;     // R_Y0ᵀ R_G R_X0
  Mat3<double> RH;    // R_H
  Mat3<double> B;     // R_Y0ᵀ R_G
  Mat3<double> RY0t;  // R_Y0ᵀ
  Vec3<double> tH, tG;
  Mat6<double> W;  // whitening: inverse Cholesky factor of the residual's first-order covariance
};

/// The residual differentiated automatically through trocar's SO(3) code (so3::exp, so3::log): the
/// reference the analytic Jacobian is tested against.
struct HandEyeStationAutoDiff {
  const HandEyeStation* s;
  template <class T>
  bool operator()(const T* x, const T* y, T* res) const {
    using M3 = Mat3<T>;
    using V3 = Vec3<T>;
    const M3 dRx = so3::exp<T>(V3(x[0], x[1], x[2]));
    const M3 dRy = so3::exp<T>(V3(y[0], y[1], y[2]));
    const V3 tX(x[3], x[4], x[5]), tY(y[3], y[4], y[5]);
    const M3 RE = dRy.transpose() * (s->M.cast<T>() * (dRx * s->RH.cast<T>()));
    const V3 u = s->M.cast<T>() * (dRx * s->tH.cast<T>()) + s->B.cast<T>() * tX +
                 s->RY0t.cast<T>() * (s->tG.cast<T>() - tY);
    Vec6<T> r;
    r << dRy.transpose() * u, so3::log<T>(RE);
    Eigen::Map<Vec6<T>> out(res);
    out = s->W.cast<T>() * r;
    return true;
  }
};

/// The same residual with its exact Jacobian. With J_r(w) = J_l(w)ᵀ the right Jacobian of SO(3):
/// ∂ω_E/∂x_ω = J_r⁻¹(ω_E) R_Hᵀ J_r(x_ω), ∂ω_E/∂y_ω = −J_r⁻¹(ω_E) R_Eᵀ J_r(y_ω),
/// ∂t_E/∂x_ω = −R_yᵀ M R_x [t_H]× J_r(x_ω), ∂t_E/∂y_ω = [t_E]× J_r(y_ω), ∂t_E/∂x_t = R_yᵀ B,
/// ∂t_E/∂y_t = −R_yᵀ R_Y0ᵀ (R_x = exp(x_ω), R_y = exp(y_ω)).
class HandEyeStationAnalytic final : public ::ceres::SizedCostFunction<6, 6, 6> {
 public:
  explicit HandEyeStationAnalytic(const HandEyeStation* s) noexcept : s_(s) {}

  bool Evaluate(double const* const* p, double* res, double** jac) const override {
    const double* x = p[0];
    const double* y = p[1];
    const Vec3<double> wx(x[0], x[1], x[2]), wy(y[0], y[1], y[2]);
    const Mat3<double> Rx = so3::exp<double>(wx), Ry = so3::exp<double>(wy);
    const Mat3<double> MRx = s_->M * Rx;
    const Mat3<double> RE = Ry.transpose() * MRx * s_->RH;
    const Vec3<double> u = MRx * s_->tH + s_->B * Vec3<double>(x[3], x[4], x[5]) +
                           s_->RY0t * (s_->tG - Vec3<double>(y[3], y[4], y[5]));
    const Vec3<double> tE = Ry.transpose() * u;
    const Vec3<double> wE = so3::log<double>(RE);
    Vec6<double> r;
    r << tE, wE;
    Eigen::Map<Vec6<double>> out(res);
    out = s_->W * r;
    if (jac == nullptr) return true;
    const Mat3<double> Jri = so3::left_jacobian_inverse<double>(wE).transpose();
    if (jac[0] != nullptr) {
      const Mat3<double> Jrx = so3::left_jacobian<double>(wx).transpose();
      Mat6<double> D;
      D.topLeftCorner<3, 3>() = -Ry.transpose() * MRx * skew(s_->tH) * Jrx;
      D.topRightCorner<3, 3>() = Ry.transpose() * s_->B;
      D.bottomLeftCorner<3, 3>() = Jri * s_->RH.transpose() * Jrx;
      D.bottomRightCorner<3, 3>().setZero();
      Eigen::Map<Eigen::Matrix<double, 6, 6, Eigen::RowMajor>> J(jac[0]);
      J = s_->W * D;
    }
    if (jac[1] != nullptr) {
      const Mat3<double> Jry = so3::left_jacobian<double>(wy).transpose();
      Mat6<double> D;
      D.topLeftCorner<3, 3>() = skew(tE) * Jry;
      D.topRightCorner<3, 3>() = -Ry.transpose() * s_->RY0t;
      D.bottomLeftCorner<3, 3>() = -Jri * RE.transpose() * Jry;
      D.bottomRightCorner<3, 3>().setZero();
      Eigen::Map<Eigen::Matrix<double, 6, 6, Eigen::RowMajor>> J(jac[1]);
      J = s_->W * D;
    }
    return true;
  }

 private:
  const HandEyeStation* s_;
};

/// Station constants about (R_X0, R_Y0), with W from the first-order noise at X, Y: robot noise
/// reaches the residual through Ad((X H)⁻¹) (eye-in-hand, G = T_base_flange perturbed on the right)
/// or Ad(Y⁻¹) (eye-to-hand, G = T_flange_base perturbed on the left), camera noise directly.
template <class Pose>
[[nodiscard]] bool make_station(HandEyeStation& c, const Pose3d& G, const Pose3d& H, const Pose& X,
                                const Pose& Y, bool eye_in_hand, const Mat6<double>& Sg,
                                const Mat6<double>& Sh) {
  const Mat3<double> RX0 = X.linear(), RY0 = Y.linear();
  c.M = RY0.transpose() * G.linear() * RX0;
  c.RH = H.linear();
  c.B = RY0.transpose() * G.linear();
  c.RY0t = RY0.transpose();
  c.tH = H.translation();
  c.tG = G.translation();
  const Mat6<double> Ad = eye_in_hand ? se3::adjoint<double>(Pose3d((X * H).inverse()))
                                      : se3::adjoint<double>(Pose3d(Y.inverse()));
  const Eigen::LLT<Mat6<double>> llt(Ad * Sg * Ad.transpose() + Sh);
  if (llt.info() != Eigen::Success) return false;
  c.W = llt.matrixL().solve(Mat6<double>::Identity());
  return true;
}

/// Exact errors-in-variables residual of one station: with the robot noise D = (exp(a), b) as a
/// nuisance (d = (b, a)), the true robot pose is G_m D⁻¹ (eye-in-hand: right perturbation of
/// T_base_flange) or D G_m (eye-to-hand: G = T_flange_base), and E = Y⁻¹ G X H_m is the camera
/// pose's own noise, r = (t_E, log R_E) (unwhitened). The parameters are increments at the current
/// (X, Y, d): X' = (R_X exp(α), t_X + τ), Y' likewise with (β, υ), d' = d + δd; x = (α, τ),
/// y = (β, υ), dd = δd. The reference the analytic Jacobian of eiv_residual is tested against.
struct HandEyeEivAutoDiff {
  Pose3d G, H, X, Y;
  Vec6<double> d;
  bool eye_in_hand;
  template <class T>
  bool operator()(const T* x, const T* y, const T* dd, T* res) const {
    using M3 = Mat3<T>;
    using V3 = Vec3<T>;
    const M3 RX = X.linear().cast<T>() * so3::exp<T>(V3(x[0], x[1], x[2]));
    const V3 tX = X.translation().cast<T>() + V3(x[3], x[4], x[5]);
    const M3 RY = Y.linear().cast<T>() * so3::exp<T>(V3(y[0], y[1], y[2]));
    const V3 tY = Y.translation().cast<T>() + V3(y[3], y[4], y[5]);
    const V3 b = d.head<3>().cast<T>() + V3(dd[0], dd[1], dd[2]);
    const M3 Ra = so3::exp<T>(V3(d.tail<3>().cast<T>() + V3(dd[3], dd[4], dd[5])));
    const M3 RGm = G.linear().cast<T>();
    const V3 tGm = G.translation().cast<T>();
    M3 RG;
    V3 tG;
    if (eye_in_hand) {  // G_m D⁻¹ = (R_m Raᵀ, t_m − R_m Raᵀ b)
      RG = RGm * Ra.transpose();
      tG = tGm - RG * b;
    } else {  // D G_m = (Ra R_m, Ra t_m + b)
      RG = Ra * RGm;
      tG = Ra * tGm + b;
    }
    const M3 RH = H.linear().cast<T>();
    const V3 tH = H.translation().cast<T>();
    // E = Y⁻¹ G X H
    const M3 RE = RY.transpose() * RG * RX * RH;
    const V3 tE = RY.transpose() * (RG * (RX * tH + tX) + tG - tY);
    const V3 wE = so3::log<T>(RE);
    for (int k = 0; k < 3; ++k) {
      res[k] = tE(k);
      res[k + 3] = wE(k);
    }
    return true;
  }
};

/// HandEyeEivAutoDiff's residual at zero increments and its exact Jacobians: Jxy (6×12) with
/// respect to (α, τ, β, υ), Jd (6×6) with respect to δd. A right perturbation E (R_p, p_t) of E
/// changes r by (R_E p_t, J_r⁻¹(ω_E) p_ω); X, Y and D each give such a perturbation (docs/calib.md).
inline void eiv_residual(const Pose3d& G, const Pose3d& H, const Pose3d& X, const Pose3d& Y,
                         const Vec6<double>& d, bool eye_in_hand, Vec6<double>& r,
                         Eigen::Matrix<double, 6, 12>* Jxy, Mat6<double>* Jd) noexcept {
  const Vec3<double> a = d.tail<3>(), b = d.head<3>();
  const Mat3<double> Ra = so3::exp<double>(a);
  const Pose3d D = se3::make_pose<double>(Ra, b);
  const Pose3d XH = X * H;
  const Pose3d Gt = eye_in_hand ? Pose3d(G * D.inverse()) : Pose3d(D * G);
  const Pose3d E = Y.inverse() * Gt * XH;
  const Mat3<double> RE = E.linear();
  const Vec3<double> tE = E.translation();
  const Vec3<double> wE = so3::log<double>(RE);
  r << tE, wE;
  if (Jxy == nullptr && Jd == nullptr) return;
  const Mat3<double> Jri = so3::left_jacobian_inverse<double>(wE).transpose();
  if (Jxy != nullptr) {
    const Mat3<double> QtT = H.linear().transpose();
    Jxy->block<3, 3>(0, 0) = -RE * QtT * skew(H.translation());
    Jxy->block<3, 3>(0, 3) = RE * QtT * X.linear().transpose();
    Jxy->block<3, 3>(3, 0) = Jri * QtT;
    Jxy->block<3, 3>(3, 3).setZero();
    Jxy->block<3, 3>(0, 6) = skew(tE);
    Jxy->block<3, 3>(0, 9) = -Y.linear().transpose();
    Jxy->block<3, 3>(3, 6) = -Jri * RE.transpose();
    Jxy->block<3, 3>(3, 9).setZero();
  }
  if (Jd != nullptr) {
    const Mat3<double> Jra = so3::left_jacobian<double>(a).transpose();
    // π = J_r(a) δa, c = Raᵀ δb; D⁻¹ (eye-in-hand) with L = D⁻¹ X H: p_ω = −R_Lᵀ π,
    // p_t = R_Lᵀ([t_L]× π − c); D (eye-to-hand) with B = G X H: p_ω = R_Bᵀ π, p_t = R_Bᵀ(c − [t_B]× π).
    const Pose3d L = eye_in_hand ? Pose3d(D.inverse() * XH) : Pose3d(G * XH);
    const double sgn = eye_in_hand ? -1.0 : 1.0;
    const Mat3<double> RLt = L.linear().transpose();
    Jd->block<3, 3>(0, 0) = sgn * RE * RLt * Ra.transpose();
    Jd->block<3, 3>(0, 3) = -sgn * RE * RLt * skew(L.translation()) * Jra;
    Jd->block<3, 3>(3, 0).setZero();
    Jd->block<3, 3>(3, 3) = sgn * Jri * RLt * Jra;
  }
}

/// What the exact stage leaves: per station the squared whitened norm s_i (camera and robot
/// residual together, ≈ χ²₆ for an inlier) and the information of (ω_X, t_X, ω_Y, t_Y) with the
/// nuisances eliminated over the inlying stations: A = Σ w_i S_i, B = Σ w_i² S_i (IRLS weights w_i).
struct HandEyeExactResult {
  std::vector<double> s2;
  Eigen::Matrix<double, 12, 12> A, B;
  int iterations{0};
  double cost{0.0};
};

/// One station's share of the reduced normal equations of the exact cost. With the whitened camera
/// residual r(θ, d) ≈ r + J_θ δθ + J_d δd and the prior |Λ_g d|², eliminating δd (Woodbury) leaves
/// S_i = J_θᵀ C⁻¹ J_θ and g_i = J_θᵀ C⁻¹ (r − J_d d) with C = I + J_d P⁻¹ J_dᵀ, P = Λ_g²: the
/// first-order whitened residual, but linearised at the corrected robot pose, not the measured one.
/// Given δθ, the optimal nuisance is d' = −P⁻¹ J_dᵀ C⁻¹ (r − J_d d + J_θ δθ).
struct HandEyeExactStation {
  Eigen::Matrix<double, 6, 12> WJ;  // L⁻¹ J_θ (C = L Lᵀ)
  Vec6<double> Wr;                  // L⁻¹ (r − J_d d)
  Eigen::Matrix<double, 6, 12> J;   // J_θ
  Vec6<double> r0;                  // r − J_d d
  Mat6<double> PJdt;                // P⁻¹ J_dᵀ
  Eigen::LLT<Mat6<double>> llt;
};

inline bool exact_station(const Pose3d& G, const Pose3d& H, const Pose3d& X, const Pose3d& Y,
                          const Vec6<double>& d, bool eye_in_hand, const Vec6<double>& lh,
                          const Vec6<double>& pinv, HandEyeExactStation& s) noexcept {
  Vec6<double> r;
  Mat6<double> Jd;
  eiv_residual(G, H, X, Y, d, eye_in_hand, r, &s.J, &Jd);
  r = lh.cwiseProduct(r);
  s.J = lh.asDiagonal() * s.J;
  Jd = lh.asDiagonal() * Jd;
  s.PJdt = pinv.asDiagonal() * Jd.transpose();
  Mat6<double> C = Jd * s.PJdt;
  C.diagonal().array() += 1.0;
  s.llt.compute(C);
  if (s.llt.info() != Eigen::Success) return false;
  s.r0 = r - Jd * d;
  s.WJ = s.llt.matrixL().solve(s.J);
  s.Wr = s.llt.matrixL().solve(s.r0);
  return true;
}

/// Levenberg–Marquardt on the exact errors-in-variables cost Σ ρ(|Λ_g d_i|² + |Λ_h r_i|²) over
/// (X, Y, d_1..d_N), each 6-parameter nuisance eliminated in closed form so that only a 12×12
/// system is solved per iteration (a Schur complement, as Ceres' DENSE_SCHUR would form it, without
/// its per-block cost); the robust loss enters by IRLS weights ρ'(s_i) on whole stations.
template <class Pose>
[[nodiscard]] bool refine_exact(const Stations<double>& st, bool eye_in_hand, Pose& X, Pose& Y,
                                const Vec6<double>& lg, const Vec6<double>& lh,
                                const ::ceres::LossFunction* rho, int max_iterations, double outlier_chi2,
                                HandEyeExactResult& out) {
  using M12 = Eigen::Matrix<double, 12, 12>;
  using V12 = Eigen::Matrix<double, 12, 1>;
  const std::size_t n = st.G.size();
  const Vec6<double> pinv = lg.cwiseProduct(lg).cwiseInverse();
  std::vector<Vec6<double>> d(n, Vec6<double>::Zero()), d_new(n);
  std::vector<HandEyeExactStation> sys(n);
  std::vector<double> s2n(n);
  out.s2.assign(n, 0.0);
  auto weight = [&](double s2) {
    if (rho == nullptr) return 1.0;
    double rr[3];
    rho->Evaluate(s2, rr);
    return rr[1];
  };
  auto total = [&](const Pose& Xc, const Pose& Yc, const std::vector<Vec6<double>>& dc,
                   std::vector<double>& s2) {
    double c = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
      Vec6<double> r;
      eiv_residual(st.G[i], st.H[i], Xc, Yc, dc[i], eye_in_hand, r, nullptr, nullptr);
      s2[i] = lh.cwiseProduct(r).squaredNorm() + lg.cwiseProduct(dc[i]).squaredNorm();
      if (rho == nullptr) {
        c += s2[i];
      } else {
        double rr[3];
        rho->Evaluate(s2[i], rr);
        c += rr[0];
      }
    }
    return 0.5 * c;
  };
  auto plus = [](const Pose& T, const double* dx) {
    return Pose(
        se3::make_pose<double>(Mat3<double>(T.linear() * so3::exp<double>(Vec3<double>(dx[0], dx[1], dx[2]))),
                               Vec3<double>(T.translation() + Vec3<double>(dx[3], dx[4], dx[5]))));
  };
  double cost = total(X, Y, d, out.s2);
  double lambda = 1e-4;
  bool linearised = false;  // sys holds the current point
  for (int it = 0; it < max_iterations; ++it) {
    M12 S = M12::Zero();
    V12 gs = V12::Zero();
    if (!linearised) {
      for (std::size_t i = 0; i < n; ++i)
        if (!exact_station(st.G[i], st.H[i], X, Y, d[i], eye_in_hand, lh, pinv, sys[i])) return false;
      linearised = true;
    }
    for (std::size_t i = 0; i < n; ++i) {
      const double w = weight(out.s2[i]);
      S.selfadjointView<Eigen::Lower>().rankUpdate(sys[i].WJ.transpose(), w);
      gs.noalias() += w * (sys[i].WJ.transpose() * sys[i].Wr);
    }
    S.triangularView<Eigen::StrictlyUpper>() = S.transpose();
    S.diagonal() *= 1.0 + lambda;
    const Eigen::LDLT<M12> ldlt(S);
    if (ldlt.info() != Eigen::Success) return false;
    const V12 dxy = -ldlt.solve(gs);
    if (!dxy.allFinite()) return false;
    const Pose Xn = plus(X, dxy.data()), Yn = plus(Y, dxy.data() + 6);
    for (std::size_t i = 0; i < n; ++i)
      d_new[i] = -sys[i].PJdt * sys[i].llt.solve(Vec6<double>(sys[i].r0 + sys[i].J * dxy));
    const double cn = total(Xn, Yn, d_new, s2n);
    ++out.iterations;
    if (cn <= cost) {
      // the step's squared length in predicted σ (δᵀ S δ = −δᵀ g): stop below 0.01 σ
      const bool done = -dxy.dot(gs) < 1e-4 || cost - cn <= 1e-12 * cost;
      X = Xn;
      Y = Yn;
      d.swap(d_new);
      out.s2.swap(s2n);
      cost = cn;
      linearised = false;
      lambda = std::max(1e-9, lambda / 10.0);
      if (done) break;
    } else {
      lambda *= 10.0;
      if (lambda > 1e6) break;
    }
  }
  out.cost = cost;
  // information at the final point without damping, over the inlying stations
  out.A.setZero();
  out.B.setZero();
  for (std::size_t i = 0; i < n; ++i) {
    if (out.s2[i] > outlier_chi2) continue;
    if (!linearised && !exact_station(st.G[i], st.H[i], X, Y, d[i], eye_in_hand, lh, pinv, sys[i]))
      return false;
    const double w = weight(out.s2[i]);
    out.A.selfadjointView<Eigen::Lower>().rankUpdate(sys[i].WJ.transpose(), w);
    out.B.selfadjointView<Eigen::Lower>().rankUpdate(sys[i].WJ.transpose(), w * w);
  }
  out.A.triangularView<Eigen::StrictlyUpper>() = out.A.transpose();
  out.B.triangularView<Eigen::StrictlyUpper>() = out.B.transpose();
  return true;
}

template <class Pose>
[[nodiscard]] Result<HandEyeRefinement<Pose>> refine_stations(const Stations<double>& st, bool eye_in_hand,
                                                              const Pose& X0, const Pose& Y0,
                                                              const HandEyeRefineOptions& o) {
  const std::size_t n = st.G.size();
  if (st.H.size() != n)
    return fail(Errc::kInvalidArgument, "refine_hand_eye: robot and camera lists differ in size");
  if (n < 3) return fail(Errc::kInsufficientData, "refine_hand_eye: fewer than three stations");
  if (!(o.sigma_robot_rotation > 0) || !(o.sigma_robot_translation > 0) || !(o.sigma_camera_rotation > 0) ||
      !(o.sigma_camera_translation > 0) || !(o.loss_scale > 0) || o.max_iterations < 1)
    return fail(Errc::kInvalidArgument,
                "refine_hand_eye: sigmas, loss_scale and max_iterations must be positive");
  if (!X0.matrix().allFinite() || !Y0.matrix().allFinite())
    return fail(Errc::kNotFinite, "refine_hand_eye: non-finite initial X or Y");
  for (std::size_t i = 0; i < n; ++i)
    if (!st.G[i].matrix().allFinite() || !st.H[i].matrix().allFinite())
      return fail(Errc::kNotFinite, "refine_hand_eye: non-finite pose");
  Mat6<double> Sg = Mat6<double>::Zero(), Sh = Mat6<double>::Zero();
  Sg.diagonal() << Vec3<double>::Constant(o.sigma_robot_translation * o.sigma_robot_translation),
      Vec3<double>::Constant(o.sigma_robot_rotation * o.sigma_robot_rotation);
  Sh.diagonal() << Vec3<double>::Constant(o.sigma_camera_translation * o.sigma_camera_translation),
      Vec3<double>::Constant(o.sigma_camera_rotation * o.sigma_camera_rotation);
  const Mat3<double> RX0 = X0.linear(), RY0 = Y0.linear();
  double x[6] = {0, 0, 0, X0.translation()(0), X0.translation()(1), X0.translation()(2)};
  double y[6] = {0, 0, 0, Y0.translation()(0), Y0.translation()(1), Y0.translation()(2)};
  auto current = [&](const double* p, const Mat3<double>& R0) {
    return se3::make_pose<double>(Mat3<double>(R0 * so3::exp<double>(Vec3<double>(p[0], p[1], p[2]))),
                                  Vec3<double>(p[3], p[4], p[5]));
  };
  std::vector<HandEyeStation> data(n);
  auto reweight = [&](const Pose& X, const Pose& Y) {
    for (std::size_t i = 0; i < n; ++i) {
      HandEyeStation c;
      if (!make_station(c, st.G[i], st.H[i], X, Y, eye_in_hand, Sg, Sh)) return false;
      data[i].W = c.W;
    }
    return true;
  };
  for (std::size_t i = 0; i < n; ++i)
    if (!make_station(data[i], st.G[i], st.H[i], X0, Y0, eye_in_hand, Sg, Sh))
      return fail(Errc::kSingular, "refine_hand_eye: station covariance not positive");

  ::ceres::LossFunctionWrapper loss(nullptr, ::ceres::TAKE_OWNERSHIP);
  ::ceres::Problem::Options po;
  po.loss_function_ownership = ::ceres::DO_NOT_TAKE_OWNERSHIP;
  ::ceres::Problem problem(po);
  for (std::size_t i = 0; i < n; ++i) {
    ::ceres::CostFunction* cost = nullptr;
    if (o.jacobian == HandEyeJacobian::kAnalytic)
      cost = new HandEyeStationAnalytic(&data[i]);
    else
      cost = new ::ceres::AutoDiffCostFunction<HandEyeStationAutoDiff, 6, 6, 6>(
          new HandEyeStationAutoDiff{&data[i]});
    problem.AddResidualBlock(cost, o.loss == RobustLoss::kNone ? nullptr : &loss, x, y);
  }
  auto residual_norms = [&](std::vector<double>& out) {
    out.resize(n);
    const double* p[2] = {x, y};
    for (std::size_t i = 0; i < n; ++i) {
      double r[6];
      (void)HandEyeStationAnalytic(&data[i]).Evaluate(p, r, nullptr);
      out[i] = Eigen::Map<const Vec6<double>>(r).norm();
    }
  };
  ::ceres::Solver::Options so;
  so.linear_solver_type = ::ceres::DENSE_NORMAL_CHOLESKY;
  so.max_num_iterations = o.max_iterations;
  so.num_threads = 1;
  so.logging_type = ::ceres::SILENT;
  // the first-order optimum is only the start of the exact stage: it need not be polished
  const bool exact = o.likelihood == HandEyeLikelihood::kExact;
  so.function_tolerance = exact ? 1e-6 : 1e-10;
  so.parameter_tolerance = exact ? 1e-8 : 1e-12;
  HandEyeRefinement<Pose> out;
  // Graduated robust loss: start wide (from the initial residuals, so that a poor start is not
  // cut off), then shrink towards loss_scale; the weights follow the estimate between stages.
  std::vector<double> norms;
  residual_norms(norms);
  std::vector<double> sorted = norms;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(n / 2), sorted.end());
  double scale = std::max(o.loss_scale, o.initial_scale_factor * sorted[n / 2]);
  ::ceres::Solver::Summary summary;
  for (int stage = 0; stage < 8; ++stage) {
    if (o.loss == RobustLoss::kHuber) loss.Reset(new ::ceres::HuberLoss(scale), ::ceres::TAKE_OWNERSHIP);
    if (o.loss == RobustLoss::kCauchy) loss.Reset(new ::ceres::CauchyLoss(scale), ::ceres::TAKE_OWNERSHIP);
    ::ceres::Solve(so, &problem, &summary);
    out.iterations += static_cast<int>(summary.iterations.size());
    if (summary.termination_type == ::ceres::FAILURE) break;
    if (o.loss == RobustLoss::kNone || scale <= o.loss_scale) break;
    scale = std::max(o.loss_scale, scale / 4.0);
    if (o.reweight && !reweight(current(x, RX0), current(y, RY0)))
      return fail(Errc::kSingular, "refine_hand_eye: station covariance not positive");
  }
  if (summary.termination_type == ::ceres::FAILURE)
    return fail(Errc::kNotConverged, "refine_hand_eye: Ceres failed");
  out.final_cost = summary.final_cost;
  out.X = current(x, RX0);
  out.Y = current(y, RY0);
  const ::ceres::LossFunction* rho = o.loss == RobustLoss::kNone ? nullptr : &loss;
  HandEyeExactResult ex;
  if (exact) {
    Vec6<double> lg, lh;
    lg << Vec3<double>::Constant(1.0 / o.sigma_robot_translation),
        Vec3<double>::Constant(1.0 / o.sigma_robot_rotation);
    lh << Vec3<double>::Constant(1.0 / o.sigma_camera_translation),
        Vec3<double>::Constant(1.0 / o.sigma_camera_rotation);
    if (!refine_exact(st, eye_in_hand, out.X, out.Y, lg, lh, rho, o.max_iterations, o.outlier_chi2, ex))
      return fail(Errc::kNotConverged, "refine_hand_eye: errors-in-variables stage failed");
    out.iterations += ex.iterations;
    out.final_cost = ex.cost;
    out.station_residuals.resize(n);
    for (std::size_t i = 0; i < n; ++i) out.station_residuals[i] = std::sqrt(ex.s2[i]);
  } else {
    residual_norms(out.station_residuals);
  }
  double sr = 0.0, stt = 0.0;
  std::size_t inl = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (out.station_residuals[i] * out.station_residuals[i] > o.outlier_chi2) {
      out.outliers.push_back(i);
      continue;
    }
    const Pose3d E = out.Y.inverse() * st.G[i] * out.X * st.H[i];
    sr += so3::log<double>(E.linear()).squaredNorm();
    stt += E.translation().squaredNorm();
    ++inl;
  }
  if (inl > 0) {
    out.rotation_rms = std::sqrt(sr / static_cast<double>(inl));
    out.translation_rms = std::sqrt(stt / static_cast<double>(inl));
  }
  if (o.compute_covariance && inl > 0) {
    // Gauss–Newton covariance of (X, Y) at the estimate, weights and Jacobians taken there (right
    // perturbations of R̂_X, R̂_Y), over the inlying stations with the robust loss' IRLS weights
    // w_i = ρ'(s_i): C = A⁻¹ B A⁻¹, A = Σ w_i J_iᵀ J_i, B = Σ w_i² J_iᵀ J_i (A⁻¹ without a loss).
    Eigen::Matrix<double, 12, 12> A = Eigen::Matrix<double, 12, 12>::Zero(), Bm = A;
    const double xs[6] = {0, 0, 0, x[3], x[4], x[5]}, ys[6] = {0, 0, 0, y[3], y[4], y[5]};
    const double* p[2] = {xs, ys};
    if (exact) {
      A = ex.A;
      Bm = ex.B;
    }
    for (std::size_t i = 0; i < n && !exact; ++i) {
      const double s2 = out.station_residuals[i] * out.station_residuals[i];
      if (s2 > o.outlier_chi2) continue;
      HandEyeStation c;
      if (!make_station(c, st.G[i], st.H[i], out.X, out.Y, eye_in_hand, Sg, Sh)) continue;
      Eigen::Matrix<double, 6, 6, Eigen::RowMajor> Jx, Jy;
      double* jac[2] = {Jx.data(), Jy.data()};
      double r[6];
      (void)HandEyeStationAnalytic(&c).Evaluate(p, r, jac);
      Eigen::Matrix<double, 6, 12> J;
      J << Jx, Jy;
      double w = 1.0;
      if (rho != nullptr) {
        double rr[3];
        rho->Evaluate(Eigen::Map<const Vec6<double>>(r).squaredNorm(), rr);
        w = rr[1];
      }
      const Eigen::Matrix<double, 12, 12> JtJ = J.transpose() * J;
      A += w * JtJ;
      Bm += w * w * JtJ;
    }
    const Eigen::LDLT<Eigen::Matrix<double, 12, 12>> ldlt(A);
    if (ldlt.info() == Eigen::Success && ldlt.isPositive() && (ldlt.vectorD().array() > 0.0).all()) {
      const Eigen::Matrix<double, 12, 12> Ai = ldlt.solve(Eigen::Matrix<double, 12, 12>::Identity());
      const Eigen::Matrix<double, 12, 12> C = Ai * Bm * Ai;
      // parameters are (ω_X, t_X, ω_Y, t_Y); reported as (t_X, ω_X)
      out.covariance_X.template topLeftCorner<3, 3>() = C.block<3, 3>(3, 3);
      out.covariance_X.template bottomRightCorner<3, 3>() = C.block<3, 3>(0, 0);
      out.covariance_X.template topRightCorner<3, 3>() = C.block<3, 3>(3, 0);
      out.covariance_X.template bottomLeftCorner<3, 3>() = C.block<3, 3>(0, 3);
      out.covariance_valid = out.covariance_X.allFinite();
    }
  }
  return out;
}

}  // namespace detail

/// Refines an eye-in-hand calibration: X = T_flange_cam, Y = T_base_target.
[[nodiscard]] inline Result<HandEyeRefinement<Pose3d>> refine_hand_eye(
    const EyeInHandSamples<double>& in, const EyeInHandCalibration<double>& init,
    const HandEyeRefineOptions& options = {}) {
  return detail::refine_stations(detail::make_stations(in), true, init.T_flange_cam, init.T_base_target,
                                 options);
}

/// Refines an eye-to-hand calibration: X = T_base_cam, Y = T_flange_target.
[[nodiscard]] inline Result<HandEyeRefinement<Pose3d>> refine_hand_eye(
    const EyeToHandSamples<double>& in, const EyeToHandCalibration<double>& init,
    const HandEyeRefineOptions& options = {}) {
  return detail::refine_stations(detail::make_stations(in), false, init.T_base_cam, init.T_flange_target,
                                 options);
}

}  // namespace trocar::calib
