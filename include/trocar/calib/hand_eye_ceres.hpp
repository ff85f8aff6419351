// Maximum-likelihood refinement of hand-eye calibration (Agustinos 2014 §II.B, Gras 2016 eq. (2))
// with Ceres: X and Y of G_i X H_i = Y jointly over all stations, noise on robot and camera poses,
// Huber/Cauchy loss, covariance of X and per-station residuals for outlier reporting.
#pragma once

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <numbers>
#include <utility>
#include <vector>

#include "trocar/calib/hand_eye.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"

namespace trocar::calib {

enum class RobustLoss : std::uint8_t { kNone, kHuber, kCauchy };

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
  bool compute_covariance{true};  ///< ceres::Covariance of X
};

/// What the refinement found and how sure it is.
template <class Pose>
struct HandEyeRefinement {
  Pose X = Pose::Identity();  ///< T_flange_cam (eye-in-hand) or T_base_cam (eye-to-hand)
  Pose Y = Pose::Identity();  ///< T_base_target (eye-in-hand) or T_flange_target (eye-to-hand)
  /// Covariance of (t_X, ω) with X = (R̂_X exp([ω]x), t_X): translation in m, rotation in rad.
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

/// Residual W (t_E, ω_E) of E = Y⁻¹ G X H with X = (R_X0 exp(x_ω), x_t), Y likewise.
struct HandEyeStationCost {
  Eigen::Matrix3d M;     // R_Y0ᵀ R_G R_X0
  Eigen::Matrix3d RH;    // R_H
  Eigen::Matrix3d RYG;   // R_Y0ᵀ R_G
  Eigen::Matrix3d RY0t;  // R_Y0ᵀ
  Eigen::Vector3d tH, tG;
  Eigen::Matrix3d RX0;
  Eigen::Matrix<double, 6, 6> W;  // whitening

  template <class T>
  bool operator()(const T* x, const T* y, T* res) const {
    using M3 = Eigen::Matrix<T, 3, 3>;
    using V3 = Eigen::Matrix<T, 3, 1>;
    M3 dRx, dRy;
    ::ceres::AngleAxisToRotationMatrix(x, dRx.data());
    ::ceres::AngleAxisToRotationMatrix(y, dRy.data());
    const V3 tX(x[3], x[4], x[5]), tY(y[3], y[4], y[5]);
    // R_E = dR_yᵀ M dR_x R_H; t_E = R_Yᵀ (R_G (R_X t_H + t_X) + t_G - t_Y)
    const M3 RE = dRy.transpose() * (M.cast<T>() * (dRx * RH.cast<T>()));
    const V3 RXtH = RX0.cast<T>() * (dRx * tH.cast<T>());
    const V3 tE = dRy.transpose() * (RYG.cast<T>() * (RXtH + tX) + RY0t.cast<T>() * (tG.cast<T>() - tY));
    T w[3];
    ::ceres::RotationMatrixToAngleAxis(RE.data(), w);
    Eigen::Matrix<T, 6, 1> r;
    r << tE, w[0], w[1], w[2];
    Eigen::Map<Eigen::Matrix<T, 6, 1>> out(res);
    out = W.cast<T>() * r;
    return true;
  }
};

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
  Mat6<double> Sg = Mat6<double>::Zero(), Sh = Mat6<double>::Zero();
  Sg.diagonal() << Vec3<double>::Constant(o.sigma_robot_translation * o.sigma_robot_translation),
      Vec3<double>::Constant(o.sigma_robot_rotation * o.sigma_robot_rotation);
  Sh.diagonal() << Vec3<double>::Constant(o.sigma_camera_translation * o.sigma_camera_translation),
      Vec3<double>::Constant(o.sigma_camera_rotation * o.sigma_camera_rotation);
  const Mat3<double> RX0 = X0.linear(), RY0 = Y0.linear();
  double x[6] = {0, 0, 0, X0.translation()(0), X0.translation()(1), X0.translation()(2)};
  double y[6] = {0, 0, 0, Y0.translation()(0), Y0.translation()(1), Y0.translation()(2)};

  ::ceres::LossFunctionWrapper loss(nullptr, ::ceres::TAKE_OWNERSHIP);
  ::ceres::Problem::Options po;
  po.loss_function_ownership = ::ceres::DO_NOT_TAKE_OWNERSHIP;
  ::ceres::Problem problem(po);
  std::vector<const HandEyeStationCost*> costs;
  costs.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    if (!st.G[i].matrix().allFinite() || !st.H[i].matrix().allFinite())
      return fail(Errc::kNotFinite, "refine_hand_eye: non-finite pose");
    // robot noise reaches the residual through Ad((X H)⁻¹) (eye-in-hand, G = T_base_flange) or
    // Ad(Y⁻¹) (eye-to-hand, G = T_flange_base perturbed on the left); camera noise directly.
    const Pose3d XH = X0 * st.H[i];
    const Mat6<double> Ad =
        eye_in_hand ? se3::adjoint<double>(Pose3d(XH.inverse())) : se3::adjoint<double>(Pose3d(Y0.inverse()));
    const Mat6<double> Sigma = Ad * Sg * Ad.transpose() + Sh;
    const Eigen::LLT<Mat6<double>> llt(Sigma);
    if (llt.info() != Eigen::Success)
      return fail(Errc::kSingular, "refine_hand_eye: station covariance not positive");
    auto* c = new HandEyeStationCost;
    c->M = RY0.transpose() * st.G[i].linear() * RX0;
    c->RH = st.H[i].linear();
    c->RYG = RY0.transpose() * st.G[i].linear();
    c->RY0t = RY0.transpose();
    c->tH = st.H[i].translation();
    c->tG = st.G[i].translation();
    c->RX0 = RX0;
    c->W = llt.matrixL().solve(Mat6<double>::Identity());
    costs.push_back(c);
    problem.AddResidualBlock(new ::ceres::AutoDiffCostFunction<HandEyeStationCost, 6, 6, 6>(c),
                             o.loss == RobustLoss::kNone ? nullptr : &loss, x, y);
  }
  auto residual_norms = [&](std::vector<double>& out) {
    out.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      double r[6];
      (*costs[i])(x, y, r);
      out[i] = Eigen::Map<const Vec6<double>>(r).norm();
    }
  };
  ::ceres::Solver::Options so;
  so.linear_solver_type = ::ceres::DENSE_NORMAL_CHOLESKY;
  so.max_num_iterations = o.max_iterations;
  so.num_threads = 1;
  so.logging_type = ::ceres::SILENT;
  so.function_tolerance = 1e-10;
  so.parameter_tolerance = 1e-12;
  HandEyeRefinement<Pose> out;
  // Graduated robust loss: start wide (from the initial residuals, so that a poor start is not
  // cut off), then shrink towards loss_scale.
  std::vector<double> norms;
  residual_norms(norms);
  std::vector<double> sorted = norms;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(n / 2), sorted.end());
  double scale = std::max(o.loss_scale, 2.0 * sorted[n / 2]);
  ::ceres::Solver::Summary summary;
  for (int stage = 0; stage < 8; ++stage) {
    if (o.loss == RobustLoss::kHuber) loss.Reset(new ::ceres::HuberLoss(scale), ::ceres::TAKE_OWNERSHIP);
    if (o.loss == RobustLoss::kCauchy) loss.Reset(new ::ceres::CauchyLoss(scale), ::ceres::TAKE_OWNERSHIP);
    ::ceres::Solve(so, &problem, &summary);
    out.iterations += static_cast<int>(summary.iterations.size());
    if (o.loss == RobustLoss::kNone || scale <= o.loss_scale) break;
    scale = std::max(o.loss_scale, scale / 4.0);
  }
  if (summary.termination_type == ::ceres::FAILURE)
    return fail(Errc::kNotConverged, "refine_hand_eye: Ceres failed");
  out.final_cost = summary.final_cost;
  out.X = se3::make_pose<double>(Mat3<double>(RX0 * so3::exp<double>(Vec3<double>(x[0], x[1], x[2]))),
                                 Vec3<double>(x[3], x[4], x[5]));
  out.Y = se3::make_pose<double>(Mat3<double>(RY0 * so3::exp<double>(Vec3<double>(y[0], y[1], y[2]))),
                                 Vec3<double>(y[3], y[4], y[5]));
  residual_norms(out.station_residuals);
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
  if (o.compute_covariance) {
    ::ceres::Covariance::Options co;
    co.algorithm_type = ::ceres::DENSE_SVD;
    co.num_threads = 1;
    ::ceres::Covariance cov(co);
    const std::vector<std::pair<const double*, const double*>> blocks = {{x, x}};
    if (cov.Compute(blocks, &problem)) {
      Eigen::Matrix<double, 6, 6, Eigen::RowMajor> C;
      cov.GetCovarianceBlock(x, x, C.data());
      // reorder (ω, t) -> (t, ω)
      out.covariance_X.template topLeftCorner<3, 3>() = C.bottomRightCorner<3, 3>();
      out.covariance_X.template bottomRightCorner<3, 3>() = C.topLeftCorner<3, 3>();
      out.covariance_X.template topRightCorner<3, 3>() = C.bottomLeftCorner<3, 3>();
      out.covariance_X.template bottomLeftCorner<3, 3>() = C.topRightCorner<3, 3>();
      out.covariance_valid = true;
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
