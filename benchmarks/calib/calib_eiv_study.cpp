// calib_eiv_study: where the translation bias of the first-order hand-eye refinement at large N
// comes from (docs/calib.md, end of "Speed and accuracy"). Per seed: the cost of eiv_residual, Park,
// refine_hand_eye with the exact likelihood (CPU time) and the first-order one, the first-order cost
// with its weights from the measured, the true (oracle) and the predicted poses, and the exact
// errors-in-variables problem solved by Ceres (DENSE_SCHUR, autodiff) as a reference; errors of t_X
// in mm, also in the camera frame. Stations 5-20° from a nominal pose, target 0.5 m away.
// Usage: calib_eiv_study [N = 4000] [seeds = 3] [sigma in deg and mm = 1]
#include <ceres/ceres.h>

#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <trocar/calib/hand_eye_ceres.hpp>
#include <vector>

#include "../../tests/calib/scene.hpp"

namespace {

using trocar::Mat3;
using trocar::Mat6;
using trocar::Pose3d;
using trocar::Vec3;
using trocar::Vec6;
using trocar::test::HandEyeScene;
using trocar::test::kDeg;
namespace so3 = trocar::so3;
namespace se3 = trocar::se3;
namespace d = trocar::calib::detail;

// Exact errors-in-variables camera residual: true robot pose G = G_m D⁻¹ with D = (exp(a), b) the
// nuisance (the robot noise itself), predicted camera pose H = X⁻¹ G⁻¹ Y, residual the camera noise
// (v, w) with H_m = H (exp(w), v) [the scene's perturbation].
struct EivCamera {
  Mat3<double> RGm, RX0, RY0, RHm;
  Vec3<double> tGm, tHm;
  double inv_sr, inv_st;
  template <class T>
  bool operator()(const T* x, const T* y, const T* dd, T* res) const {
    using M3 = Mat3<T>;
    using V3 = Vec3<T>;
    const M3 RX = RX0.cast<T>() * so3::exp<T>(V3(x[0], x[1], x[2]));
    const M3 RY = RY0.cast<T>() * so3::exp<T>(V3(y[0], y[1], y[2]));
    const V3 tX(x[3], x[4], x[5]), tY(y[3], y[4], y[5]);
    const M3 Ra = so3::exp<T>(V3(dd[3], dd[4], dd[5]));
    const V3 b(dd[0], dd[1], dd[2]);
    const M3 RG = RGm.cast<T>() * Ra.transpose();
    const V3 tG = tGm.cast<T>() - RG * b;
    // H = X⁻¹ G⁻¹ Y: R = RXᵀ RGᵀ RY, t = RXᵀ (RGᵀ (tY − tG) − tX)
    const M3 RH = RX.transpose() * RG.transpose() * RY;
    const V3 tH = RX.transpose() * (RG.transpose() * (tY - tG) - tX);
    const V3 w = so3::log<T>(M3(RH.transpose() * RHm.cast<T>()));
    const V3 v = RH.transpose() * (tHm.cast<T>() - tH);
    for (int k = 0; k < 3; ++k) {
      res[k] = v(k) * T(inv_st);
      res[k + 3] = w(k) * T(inv_sr);
    }
    return true;
  }
};

struct Prior {
  double inv_sr, inv_st;
  template <class T>
  bool operator()(const T* dd, T* res) const {
    for (int k = 0; k < 3; ++k) {
      res[k] = dd[k] * T(inv_st);
      res[k + 3] = dd[k + 3] * T(inv_sr);
    }
    return true;
  }
};

Pose3d current(const double* p, const Mat3<double>& R0) {
  return se3::make_pose<double>(Mat3<double>(R0 * so3::exp<double>(Vec3<double>(p[0], p[1], p[2]))),
                                Vec3<double>(p[3], p[4], p[5]));
}

Pose3d eiv(const HandEyeScene& s, const Pose3d& X0, const Pose3d& Y0, double sr, double st, bool schur) {
  const std::size_t n = s.T_base_flange.size();
  double x[6] = {0, 0, 0, X0.translation()(0), X0.translation()(1), X0.translation()(2)};
  double y[6] = {0, 0, 0, Y0.translation()(0), Y0.translation()(1), Y0.translation()(2)};
  std::vector<std::array<double, 6>> dd(n);
  ceres::Problem problem;
  auto* ordering = new ceres::ParameterBlockOrdering;
  for (std::size_t i = 0; i < n; ++i) {
    dd[i].fill(0.0);
    EivCamera c{s.T_base_flange[i].linear(),
                X0.linear(),
                Y0.linear(),
                s.T_cam_target[i].linear(),
                s.T_base_flange[i].translation(),
                s.T_cam_target[i].translation(),
                1.0 / sr,
                1.0 / st};
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<EivCamera, 6, 6, 6, 6>(new EivCamera(c)),
                             nullptr, x, y, dd[i].data());
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Prior, 6, 6>(new Prior{1.0 / sr, 1.0 / st}),
                             nullptr, dd[i].data());
    ordering->AddElementToGroup(dd[i].data(), 0);
  }
  ordering->AddElementToGroup(x, 1);
  ordering->AddElementToGroup(y, 1);
  ceres::Solver::Options so;
  so.linear_solver_type = schur ? ceres::DENSE_SCHUR : ceres::SPARSE_NORMAL_CHOLESKY;
  so.linear_solver_ordering.reset(ordering);
  so.max_num_iterations = 50;
  so.num_threads = 1;
  so.function_tolerance = 1e-12;
  so.parameter_tolerance = 1e-14;
  ceres::Solver::Summary sum;
  ceres::Solve(so, &problem, &sum);
  std::printf("    [eiv: %zu iterations, %.1f ms]\n", sum.iterations.size(), sum.total_time_in_seconds * 1e3);
  return current(x, X0.linear());
}

// The current first-order cost with W built by `weights` (no loss).
template <class F>
Pose3d first_order(const HandEyeScene& s, const Pose3d& X0, const Pose3d& Y0, double sr, double st, F weights,
                   int rounds) {
  const std::size_t n = s.T_base_flange.size();
  Mat6<double> S = Mat6<double>::Zero();
  S.diagonal() << Vec3<double>::Constant(st * st), Vec3<double>::Constant(sr * sr);
  std::vector<d::HandEyeStation> data(n);
  double x[6] = {0, 0, 0, X0.translation()(0), X0.translation()(1), X0.translation()(2)};
  double y[6] = {0, 0, 0, Y0.translation()(0), Y0.translation()(1), Y0.translation()(2)};
  for (std::size_t i = 0; i < n; ++i)
    (void)d::make_station(data[i], s.T_base_flange[i], s.T_cam_target[i], X0, Y0, true, S, S);
  Pose3d X = X0, Y = Y0;
  for (int r = 0; r < rounds; ++r) {
    for (std::size_t i = 0; i < n; ++i) data[i].W = weights(i, X, Y, S);
    ceres::Problem problem;
    for (std::size_t i = 0; i < n; ++i)
      problem.AddResidualBlock(new d::HandEyeStationAnalytic(&data[i]), nullptr, x, y);
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
    so.max_num_iterations = 50;
    so.num_threads = 1;
    so.function_tolerance = 1e-12;
    so.parameter_tolerance = 1e-14;
    ceres::Solver::Summary sum;
    ceres::Solve(so, &problem, &sum);
    X = current(x, X0.linear());
    Y = current(y, Y0.linear());
  }
  return X;
}

Mat6<double> whiten(const Mat6<double>& Ad, const Mat6<double>& S) {
  const Eigen::LLT<Mat6<double>> llt(Ad * S * Ad.transpose() + S);
  return llt.matrixL().solve(Mat6<double>::Identity());
}

void report(const char* name, const Pose3d& X, const HandEyeScene& s) {
  const Vec3<double> e = s.X.linear().transpose() * (X.translation() - s.X.translation());
  std::printf("  %-34s %.3f mm  (cam frame %+.3f %+.3f %+.3f)  %.4f deg\n", name, e.norm() * 1e3, e(0) * 1e3,
              e(1) * 1e3, e(2) * 1e3, trocar::test::rotation_error(X, s.X) / kDeg);
}

}  // namespace

int main(int argc, char** argv) {
  const int n = argc > 1 ? std::atoi(argv[1]) : 4000;
  const int seeds = argc > 2 ? std::atoi(argv[2]) : 3;
  const double sig = argc > 3 ? std::atof(argv[3]) : 1.0;
  const double sr = sig * kDeg, st = sig * 1e-3;
  for (int k = 0; k < seeds; ++k) {
    const HandEyeScene s = HandEyeScene::make(77 + k, n, 5 * kDeg, 20 * kDeg, sr, st, false);
    const trocar::calib::EyeInHandSamples<double> in{s.T_base_flange, s.T_cam_target};
    const auto init = trocar::calib::calibrate_hand_eye(in);
    if (!init) return 1;
    std::printf("seed %d\n", 77 + k);
    {
      const std::clock_t c0 = std::clock();
      double acc = 0.0;
      for (int rep = 0; rep < 10; ++rep)
        for (std::size_t i = 0; i < s.T_base_flange.size(); ++i) {
          Vec6<double> r;
          Eigen::Matrix<double, 6, 12> Jxy;
          Mat6<double> Jd;
          d::eiv_residual(s.T_base_flange[i], s.T_cam_target[i], init->T_flange_cam, init->T_base_target,
                          Vec6<double>::Constant(1e-3 * rep), true, r, &Jxy, &Jd);
          acc += r(0) + Jxy(1, 1) + Jd(2, 2);
        }
      std::printf("    [eiv_residual with Jacobians: %.2f us per station (%g)]\n",
                  1e6 * static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC / (10.0 * n), acc);
    }
    report("Park", init->T_flange_cam, s);
    trocar::calib::HandEyeRefineOptions o;
    o.sigma_robot_rotation = o.sigma_camera_rotation = sr;
    o.sigma_robot_translation = o.sigma_camera_translation = st;
    {
      const std::clock_t c0 = std::clock();
      const auto e = trocar::calib::refine_hand_eye(in, *init, o);
      std::printf("    [refine_hand_eye %.1f ms CPU]\n",
                  1e3 * static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC);
      report("refine exact (Cauchy)", e->X, s);
      std::printf("    [%d iterations, sigma %.3f mm]\n", e->iterations,
                  std::sqrt(e->covariance_X.topLeftCorner<3, 3>().trace()) * 1e3);
    }
    {
      o.likelihood = trocar::calib::HandEyeLikelihood::kFirstOrder;
      const std::clock_t c0 = std::clock();
      const auto e = trocar::calib::refine_hand_eye(in, *init, o);
      std::printf("    [first order (Cauchy) %.1f ms CPU, %d iterations, %.3f mm]\n",
                  1e3 * static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC, e->iterations,
                  trocar::test::translation_error(e->X, s.X) * 1e3);
      o.likelihood = trocar::calib::HandEyeLikelihood::kExact;
    }
    o.loss = trocar::calib::RobustLoss::kNone;
    report("refine exact (no loss)", trocar::calib::refine_hand_eye(in, *init, o)->X, s);
    o.likelihood = trocar::calib::HandEyeLikelihood::kFirstOrder;
    const auto r = trocar::calib::refine_hand_eye(in, *init, o);
    report("refine first order (no loss)", r->X, s);
    // W at the measured poses, at the final estimate (as refine does between stages)
    auto measured = [&](std::size_t i, const Pose3d& X, const Pose3d&, const Mat6<double>& S) {
      return whiten(se3::adjoint<double>(Pose3d((X * s.T_cam_target[i]).inverse())), S);
    };
    report("W at measured H, 3 rounds",
           first_order(s, init->T_flange_cam, init->T_base_target, sr, st, measured, 3), s);
    // oracle: W at the true H and the true X
    auto oracle = [&](std::size_t i, const Pose3d&, const Pose3d&, const Mat6<double>& S) {
      return whiten(se3::adjoint<double>(Pose3d((s.X * s.T_cam_target_true[i]).inverse())), S);
    };
    report("W at true H, X (oracle)",
           first_order(s, init->T_flange_cam, init->T_base_target, sr, st, oracle, 1), s);
    // predicted: H = X⁻¹ G⁻¹ Y at the estimate
    auto predicted = [&](std::size_t i, const Pose3d& X, const Pose3d& Y, const Mat6<double>& S) {
      const Pose3d H = X.inverse() * s.T_base_flange[i].inverse() * Y;
      return whiten(se3::adjoint<double>(Pose3d((X * H).inverse())), S);
    };
    report("W at predicted H, 3 rounds",
           first_order(s, init->T_flange_cam, init->T_base_target, sr, st, predicted, 3), s);
    report("exact EIV (Schur)", eiv(s, init->T_flange_cam, init->T_base_target, sr, st, true), s);
    std::printf("  predicted sigma %.3f mm\n",
                std::sqrt(r->covariance_X.topLeftCorner<3, 3>().trace()) * 1e3);
  }
  return 0;
}
