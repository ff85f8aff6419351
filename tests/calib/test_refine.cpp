#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <trocar/calib/hand_eye_ceres.hpp>
#include <utility>
#include <vector>

#include "opencv_ref.hpp"
#include "scene.hpp"

namespace {

using trocar::Errc;
using Mat6 = trocar::Mat6<double>;
using trocar::Pose3d;
using trocar::calib::calibrate_hand_eye;
using trocar::calib::EyeInHandSamples;
using trocar::calib::EyeToHandSamples;
using trocar::calib::HandEyeRefineOptions;
using trocar::calib::refine_hand_eye;
using trocar::calib::RobustLoss;
using trocar::test::HandEyeScene;
using trocar::test::kDeg;
using trocar::test::rotation_error;
using trocar::test::translation_error;

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

HandEyeRefineOptions options_for(double sigma_deg, double sigma_mm) {
  HandEyeRefineOptions o;
  o.sigma_robot_rotation = o.sigma_camera_rotation = sigma_deg * kDeg;
  o.sigma_robot_translation = o.sigma_camera_translation = sigma_mm * 1e-3;
  return o;
}

struct Errors {
  double rot, trans;
  double sigma_rot{0.0}, sigma_trans{0.0};  // sqrt of the trace of the covariance blocks
};

Errors refined_error(const HandEyeScene& s, const HandEyeRefineOptions& o) {
  const EyeInHandSamples<double> in{s.T_base_flange, s.T_cam_target};
  const auto init = calibrate_hand_eye(in);
  EXPECT_TRUE(init) << init.error().message;
  if (!init) return {1e9, 1e9};
  const auto r = refine_hand_eye(in, *init, o);
  EXPECT_TRUE(r) << r.error().message;
  if (!r) return {1e9, 1e9};
  return {rotation_error(r->X, s.X), translation_error(r->X, s.X),
          std::sqrt(r->covariance_X.bottomRightCorner<3, 3>().trace()),
          std::sqrt(r->covariance_X.topLeftCorner<3, 3>().trace())};
}

TEST(HandEyeRefine, BetterThanEveryOpenCVMethodInEverySetting) {
  const cv::HandEyeCalibrationMethod cv_methods[] = {cv::CALIB_HAND_EYE_TSAI, cv::CALIB_HAND_EYE_PARK,
                                                     cv::CALIB_HAND_EYE_HORAUD, cv::CALIB_HAND_EYE_ANDREFF,
                                                     cv::CALIB_HAND_EYE_DANIILIDIS};
  std::uint64_t seed = 100;
  for (int n : {5, 10, 30, 100}) {
    for (double sigma : {0.1, 0.5, 1.0}) {
      const int trials = n >= 100 ? 7 : (n >= 30 ? 7 : 15);
      std::vector<double> ours_r, ours_t;
      std::vector<std::vector<double>> cv_r(5), cv_t(5);
      for (int k = 0; k < trials; ++k) {
        const HandEyeScene s =
            HandEyeScene::make(seed++, n, 5 * kDeg, 20 * kDeg, sigma * kDeg, sigma * 1e-3, false);
        const Errors e = refined_error(s, options_for(sigma, sigma));
        ours_r.push_back(e.rot);
        ours_t.push_back(e.trans);
        for (int m = 0; m < 5; ++m) {
          const Pose3d X = trocar::test::opencv_hand_eye(s.T_base_flange, s.T_cam_target, cv_methods[m]);
          cv_r[m].push_back(rotation_error(X, s.X));
          cv_t[m].push_back(translation_error(X, s.X));
        }
      }
      double best_r = 1e9, best_t = 1e9;
      for (int m = 0; m < 5; ++m) {
        best_r = std::min(best_r, median(cv_r[m]));
        best_t = std::min(best_t, median(cv_t[m]));
      }
      EXPECT_LT(median(ours_r), best_r) << "N " << n << " sigma " << sigma;
      EXPECT_LT(median(ours_t), best_t) << "N " << n << " sigma " << sigma;
    }
  }
}

// Wilson–Hilferty quantile of χ²_k at the standard normal quantile z.
double chi2_quantile(double k, double z) {
  const double a = 2.0 / (9.0 * k);
  return k * std::pow(1.0 - a + z * std::sqrt(a), 3.0);
}

double mean_nees(std::uint64_t seed0, int trials, int n, RobustLoss loss) {
  double nees = 0.0;
  for (int k = 0; k < trials; ++k) {
    const HandEyeScene s = HandEyeScene::make(seed0 + static_cast<std::uint64_t>(k), n, 5 * kDeg, 20 * kDeg,
                                              0.5 * kDeg, 0.5e-3, false);
    const EyeInHandSamples<double> in{s.T_base_flange, s.T_cam_target};
    const auto init = calibrate_hand_eye(in);
    EXPECT_TRUE(init);
    if (!init) return 1e9;
    HandEyeRefineOptions o = options_for(0.5, 0.5);
    o.loss = loss;
    const auto r = refine_hand_eye(in, *init, o);
    EXPECT_TRUE(r);
    if (!r) return 1e9;
    EXPECT_TRUE(r->covariance_valid);
    // the estimate relative to the truth in both parts, X̂ = (R_X exp(e_ω), t_X + e_t): measuring the
    // rotation the other way round (log(R̂ᵀ R)) flips the sign of the t-ω correlation and gave a
    // mean NEES of 15 with both 3-dof marginals consistent.
    trocar::Vec6<double> e;
    e.head<3>() = r->X.translation() - s.X.translation();
    e.tail<3>() = trocar::so3::log<double>(trocar::Mat3<double>(s.X.linear().transpose() * r->X.linear()));
    nees += e.dot(r->covariance_X.ldlt().solve(e));
  }
  return nees / trials;
}

TEST(HandEyeRefine, CovarianceMatchesTheActualSpread) {
  // Normalised estimation error squared of X: for a consistent covariance the sum over K trials is
  // χ² with 6K dof, so the mean lies within [q(0.05 %), q(99.95 %)] / K with 99.9 % probability.
  const int trials = 30;
  const double lo = chi2_quantile(6.0 * trials, -3.29) / trials,
               hi = chi2_quantile(6.0 * trials, 3.29) / trials;
  for (RobustLoss loss : {RobustLoss::kNone, RobustLoss::kCauchy}) {
    const double nees = mean_nees(500, trials, 20, loss);
    std::printf("mean NEES of X over %d trials (%s): %.2f, consistent within [%.2f, %.2f]\n", trials,
                loss == RobustLoss::kNone ? "no loss" : "Cauchy", nees, lo, hi);
    EXPECT_GT(nees, lo);
    EXPECT_LT(nees, hi);
  }
}

TEST(HandEyeRefine, AnalyticJacobianMatchesAutoDiffThroughTrocarLie) {
  // The closed-form Jacobian against ceres::Jet through so3::exp / so3::log, at zero, small and
  // large parameter rotations and residual rotations up to about 60°.
  namespace d = trocar::calib::detail;
  std::mt19937_64 rng(77);
  std::normal_distribution<double> nd(0.0, 1.0);
  const HandEyeScene s = HandEyeScene::make(13, 6, 5 * kDeg, 20 * kDeg, 0.5 * kDeg, 0.5e-3, false);
  Mat6 Sg = Mat6::Identity() * 1e-6, Sh = Mat6::Identity() * 4e-6;
  for (int k = 0; k < 40; ++k) {
    const std::size_t i = static_cast<std::size_t>(k) % s.T_base_flange.size();
    const Pose3d X0 = s.X * trocar::test::random_pose(rng, 0.0, 30 * kDeg, 0.02);
    const Pose3d Y0 = s.Y * trocar::test::random_pose(rng, 0.0, 30 * kDeg, 0.02);
    d::HandEyeStation c;
    ASSERT_TRUE(d::make_station(c, s.T_base_flange[i], s.T_cam_target[i], X0, Y0, true, Sg, Sh));
    const double mag = k < 4 ? 0.0 : (k < 8 ? 1e-7 : 0.3);
    double x[6], y[6];
    for (int j = 0; j < 3; ++j) {
      x[j] = mag * nd(rng);
      y[j] = mag * nd(rng);
      x[j + 3] = X0.translation()(j) + 0.01 * nd(rng);
      y[j + 3] = Y0.translation()(j) + 0.01 * nd(rng);
    }
    const double* p[2] = {x, y};
    Eigen::Matrix<double, 6, 6, Eigen::RowMajor> Ja[2], Jd[2];
    double ra[6], rd[6];
    double* ja[2] = {Ja[0].data(), Ja[1].data()};
    double* jd[2] = {Jd[0].data(), Jd[1].data()};
    ASSERT_TRUE(d::HandEyeStationAnalytic(&c).Evaluate(p, ra, ja));
    ceres::AutoDiffCostFunction<d::HandEyeStationAutoDiff, 6, 6, 6> ad(new d::HandEyeStationAutoDiff{&c});
    ASSERT_TRUE(ad.Evaluate(p, rd, jd));
    for (int b = 0; b < 2; ++b) {
      const double scale = std::max(1.0, Jd[b].cwiseAbs().maxCoeff());
      EXPECT_LT((Ja[b] - Jd[b]).cwiseAbs().maxCoeff(), 1e-9 * scale) << "case " << k << " block " << b;
    }
    for (int j = 0; j < 6; ++j) EXPECT_NEAR(ra[j], rd[j], 1e-9 * std::max(1.0, std::abs(rd[j])));
  }
  // and the whole refinement gives the same X either way
  const EyeInHandSamples<double> in{s.T_base_flange, s.T_cam_target};
  const auto init = calibrate_hand_eye(in);
  ASSERT_TRUE(init);
  HandEyeRefineOptions o = options_for(0.5, 0.5);
  o.likelihood = trocar::calib::HandEyeLikelihood::kFirstOrder;  // the stage these Jacobians serve
  const auto a = refine_hand_eye(in, *init, o);
  o.jacobian = trocar::calib::HandEyeJacobian::kAutoDiff;
  const auto b = refine_hand_eye(in, *init, o);
  ASSERT_TRUE(a && b);
  EXPECT_LT(rotation_error(a->X, b->X), 1e-8);
  EXPECT_LT(translation_error(a->X, b->X), 1e-8);
}

TEST(HandEyeRefine, ExactLikelihoodJacobianMatchesAutoDiffThroughTrocarLie) {
  // eiv_residual's closed-form Jacobians (X, Y and the robot-noise nuisance d) against ceres::Jet
  // through so3::exp / so3::log, eye-in-hand and eye-to-hand, nuisances from 0 to 0.3 rad / 3 cm.
  namespace d = trocar::calib::detail;
  std::mt19937_64 rng(91);
  std::normal_distribution<double> nd(0.0, 1.0);
  const HandEyeScene s = HandEyeScene::make(17, 6, 5 * kDeg, 20 * kDeg, 0.5 * kDeg, 0.5e-3, false);
  for (int k = 0; k < 40; ++k) {
    const std::size_t i = static_cast<std::size_t>(k) % s.T_base_flange.size();
    const bool eye_in_hand = k % 2 == 0;
    const Pose3d X0 = s.X * trocar::test::random_pose(rng, 0.0, 30 * kDeg, 0.02);
    const Pose3d Y0 = s.Y * trocar::test::random_pose(rng, 0.0, 30 * kDeg, 0.02);
    const Pose3d G = eye_in_hand ? s.T_base_flange[i] : Pose3d(s.T_base_flange[i].inverse());
    const double mag = k < 4 ? 0.0 : (k < 20 ? 0.02 : 0.3);
    trocar::Vec6<double> dv;
    for (int j = 0; j < 6; ++j) dv(j) = mag * nd(rng) * (j < 3 ? 0.1 : 1.0);
    trocar::Vec6<double> r;
    Eigen::Matrix<double, 6, 12> Jxy;
    Mat6 Jd;
    d::eiv_residual(G, s.T_cam_target[i], X0, Y0, dv, eye_in_hand, r, &Jxy, &Jd);
    const double zero[6] = {0, 0, 0, 0, 0, 0};
    const double* p[3] = {zero, zero, zero};
    Eigen::Matrix<double, 6, 6, Eigen::RowMajor> Jad[3];
    double* jad[3] = {Jad[0].data(), Jad[1].data(), Jad[2].data()};
    double rd[6];
    ceres::AutoDiffCostFunction<d::HandEyeEivAutoDiff, 6, 6, 6, 6> ad(
        new d::HandEyeEivAutoDiff{G, s.T_cam_target[i], X0, Y0, dv, eye_in_hand});
    ASSERT_TRUE(ad.Evaluate(p, rd, jad));
    const Mat6 Jx = Jxy.leftCols<6>(), Jy = Jxy.rightCols<6>();
    const Mat6* ours[3] = {&Jx, &Jy, &Jd};
    for (int b = 0; b < 3; ++b) {
      const double scale = std::max(1.0, Jad[b].cwiseAbs().maxCoeff());
      EXPECT_LT((*ours[b] - Mat6(Jad[b])).cwiseAbs().maxCoeff(), 1e-9 * scale)
          << "case " << k << " block " << b;
    }
    for (int j = 0; j < 6; ++j) EXPECT_NEAR(r(j), rd[j], 1e-12);
  }
}

TEST(HandEyeRefine, NoTranslationBiasAtFourThousandStations) {
  // Issue 16 point 8: N = 4000, σ = 1°/1 mm, stations 5-20° from a nominal pose, target 0.5 m away.
  // The first-order likelihood's O(σ²) bias (about 3 mm, six predicted σ) does not average out with
  // N; the exact errors-in-variables likelihood stays under 1 mm and within 3 predicted σ.
  for (int k = 0; k < 3; ++k) {
    const HandEyeScene s = HandEyeScene::make(77 + k, 4000, 5 * kDeg, 20 * kDeg, 1.0 * kDeg, 1e-3, false);
    HandEyeRefineOptions o = options_for(1.0, 1.0);
    const Errors e = refined_error(s, o);
    std::printf("seed %d: exact %.3f mm (predicted sigma %.3f mm), %.4f deg\n", 77 + k, e.trans * 1e3,
                e.sigma_trans * 1e3, e.rot / kDeg);
    EXPECT_LT(e.trans, 1e-3);
    EXPECT_LT(e.trans, 3.0 * e.sigma_trans);
    EXPECT_LT(e.rot, 3.0 * e.sigma_rot);
    if (k == 0) {  // the same bound catches the bias of the first-order likelihood
      o.likelihood = trocar::calib::HandEyeLikelihood::kFirstOrder;
      const Errors f = refined_error(s, o);
      std::printf("seed %d: first order %.3f mm\n", 77 + k, f.trans * 1e3);
      EXPECT_GT(f.trans, 3.0 * f.sigma_trans);
    }
  }
  // eye-to-hand: the nuisance perturbs T_flange_base on the left
  const HandEyeScene s = HandEyeScene::make(81, 4000, 5 * kDeg, 20 * kDeg, 0.0, 0.0, false);
  std::mt19937_64 rng(5);
  std::vector<Pose3d> robot, cam;
  for (const Pose3d& T : s.T_base_flange_true) {
    robot.push_back(trocar::test::perturb(rng, T, 1.0 * kDeg, 1e-3));
    cam.push_back(trocar::test::perturb(rng, s.Y.inverse() * T * s.X, 1.0 * kDeg, 1e-3));
  }
  const EyeToHandSamples<double> in{robot, cam};
  const auto init = calibrate_hand_eye(in);
  ASSERT_TRUE(init);
  const auto r = refine_hand_eye(in, *init, options_for(1.0, 1.0));
  ASSERT_TRUE(r);
  const double et = translation_error(r->X, s.Y),
               st = std::sqrt(r->covariance_X.topLeftCorner<3, 3>().trace());
  std::printf("eye-to-hand: exact %.3f mm (predicted sigma %.3f mm)\n", et * 1e3, st * 1e3);
  EXPECT_LT(et, 1e-3);
  EXPECT_LT(et, 3.0 * st);
}

TEST(HandEyeRefine, TwentyPercentOutlierStationsStayWithinTwiceTheCleanError) {
  std::vector<double> clean, dirty;
  std::size_t flagged = 0, planted = 0;
  for (int k = 0; k < 7; ++k) {
    HandEyeScene s = HandEyeScene::make(900 + k, 30, 5 * kDeg, 20 * kDeg, 0.5 * kDeg, 0.5e-3, false);
    const HandEyeRefineOptions o = options_for(0.5, 0.5);
    const Errors e0 = refined_error(s, o);
    clean.push_back(e0.rot);
    std::mt19937_64 rng(42 + k);
    std::vector<std::size_t> bad;
    for (std::size_t i = 0; i < s.T_cam_target.size(); i += 5) {  // every fifth station
      s.T_cam_target[i] = s.T_cam_target[i] * trocar::test::random_pose(rng, 5 * kDeg, 20 * kDeg, 0.03);
      bad.push_back(i);
    }
    const EyeInHandSamples<double> in{s.T_base_flange, s.T_cam_target};
    const auto init = calibrate_hand_eye(in);
    ASSERT_TRUE(init);
    const auto r = refine_hand_eye(in, *init, o);
    ASSERT_TRUE(r);
    dirty.push_back(rotation_error(r->X, s.X));
    planted += bad.size();
    for (std::size_t i : bad)
      if (std::find(r->outliers.begin(), r->outliers.end(), i) != r->outliers.end()) ++flagged;
  }
  EXPECT_LT(median(dirty), 2.0 * median(clean));
  EXPECT_EQ(flagged, planted);
}

TEST(HandEyeRefine, NoErrorsInVariablesBiasOverManyStations) {
  // Issue 16: averaging per-station estimates at N = 4000, σ = 1°/1 mm leaves a 7-10 mm bias. Here
  // the error stays within 4 predicted σ (a bias would not shrink with N, the σ does).
  const HandEyeScene s = HandEyeScene::make(2024, 1000, 10 * kDeg, 40 * kDeg, 1.0 * kDeg, 1e-3, false);
  const Errors e = refined_error(s, options_for(1.0, 1.0));
  std::printf("N 1000, 1 deg / 1 mm: error %.3f mm (sigma %.3f mm), %.4f deg (sigma %.4f deg)\n",
              e.trans * 1e3, e.sigma_trans * 1e3, e.rot / kDeg, e.sigma_rot / kDeg);
  EXPECT_LT(e.trans, 4.0 * e.sigma_trans);
  EXPECT_LT(e.rot, 4.0 * e.sigma_rot);
  EXPECT_LT(e.trans, 3e-3);
}

TEST(HandEyeRefine, EyeToHandAndBadInput) {
  const HandEyeScene s = HandEyeScene::make(31, 15, 5 * kDeg, 20 * kDeg, 0.0, 0.0, false);
  const Pose3d T_base_cam = s.Y, T_flange_target = s.X;
  std::vector<Pose3d> cam;
  std::mt19937_64 rng(3);
  for (const Pose3d& T : s.T_base_flange_true)
    cam.push_back(trocar::test::perturb(rng, T_base_cam.inverse() * T * T_flange_target, 0.2 * kDeg, 0.2e-3));
  const EyeToHandSamples<double> in{s.T_base_flange_true, cam};
  const auto init = calibrate_hand_eye(in);
  ASSERT_TRUE(init);
  const auto r = refine_hand_eye(in, *init, options_for(0.2, 0.2));
  ASSERT_TRUE(r) << r.error().message;
  EXPECT_LT(rotation_error(r->X, T_base_cam), 0.3 * kDeg);
  EXPECT_LT(translation_error(r->X, T_base_cam), 3e-3);
  EXPECT_LE(rotation_error(r->X, T_base_cam), rotation_error(init->T_base_cam, T_base_cam) * 1.5);
  HandEyeRefineOptions bad;
  bad.sigma_camera_rotation = 0.0;
  EXPECT_EQ(refine_hand_eye(in, *init, bad).code(), Errc::kInvalidArgument);
  EXPECT_EQ(
      refine_hand_eye(EyeToHandSamples<double>{in.T_base_flange, std::span(cam).first(4)}, *init).code(),
      Errc::kInvalidArgument);
}

TEST(HandEyeRefine, DISABLED_ManyStationsTranslationStudy) {
  // Study behind docs/calib.md's N = 4000 result (not a check): the translation error of X at
  // N = 4000, σ = 1°/1 mm with the exact likelihood (default) and the first-order one, with Cauchy,
  // without a loss, and without a loss started from the truth.
  using trocar::calib::HandEyeLikelihood;
  for (int k = 0; k < 3; ++k) {
    const HandEyeScene s = HandEyeScene::make(77 + k, 4000, 5 * kDeg, 20 * kDeg, 1.0 * kDeg, 1e-3, false);
    const EyeInHandSamples<double> in{s.T_base_flange, s.T_cam_target};
    const auto init = calibrate_hand_eye(in);
    ASSERT_TRUE(init);
    const trocar::calib::EyeInHandCalibration<double> truth{s.X, s.Y, {}};
    std::printf("seed %d: Park %.3f mm\n", 77 + k, translation_error(init->T_flange_cam, s.X) * 1e3);
    for (HandEyeLikelihood l : {HandEyeLikelihood::kExact, HandEyeLikelihood::kFirstOrder}) {
      HandEyeRefineOptions o = options_for(1.0, 1.0);
      o.likelihood = l;
      const auto a = refine_hand_eye(in, *init, o);
      o.loss = RobustLoss::kNone;
      const auto b = refine_hand_eye(in, *init, o);
      const auto c = refine_hand_eye(in, truth, o);
      ASSERT_TRUE(a && b && c);
      std::printf("  %s: Cauchy %.3f mm, no loss %.3f mm, no loss from truth %.3f mm, predicted %.3f mm\n",
                  l == HandEyeLikelihood::kExact ? "exact" : "first order",
                  translation_error(a->X, s.X) * 1e3, translation_error(b->X, s.X) * 1e3,
                  translation_error(c->X, s.X) * 1e3,
                  std::sqrt(b->covariance_X.topLeftCorner<3, 3>().trace()) * 1e3);
    }
  }
}

// Ceres-side reference for the exact stage's covariance: the same errors-in-variables problem (X, Y and
// every station's robot noise as parameters, camera residual and robot prior whitened by the given
// sigmas) posed to Ceres and its covariance of X taken by ceres::Covariance (DENSE_SVD). Ours comes
// from the Schur-reduced 12×12 information; the two are the same Gauss–Newton covariance, so they
// must agree, which also pins the ordering (e_t, e_ω) of covariance_X.
struct WhitenedEiv {
  trocar::calib::detail::HandEyeEivAutoDiff r;
  double inv_ct, inv_cr;
  template <class T>
  bool operator()(const T* x, const T* y, const T* dd, T* res) const {
    if (!r(x, y, dd, res)) return false;
    for (int k = 0; k < 3; ++k) {
      res[k] *= T(inv_ct);
      res[k + 3] *= T(inv_cr);
    }
    return true;
  }
};

struct RobotPrior {
  double inv_rt, inv_rr;
  template <class T>
  bool operator()(const T* dd, T* res) const {
    for (int k = 0; k < 3; ++k) {
      res[k] = dd[k] * T(inv_rt);
      res[k + 3] = dd[k + 3] * T(inv_rr);
    }
    return true;
  }
};

TEST(HandEyeRefine, ExactCovarianceEqualsCeresCovariance) {
  const HandEyeScene s = HandEyeScene::make(31, 20, 5 * kDeg, 20 * kDeg, 0.5 * kDeg, 0.5e-3, false);
  HandEyeRefineOptions o;
  o.loss = RobustLoss::kNone;
  o.sigma_robot_rotation = 0.3 * kDeg;
  o.sigma_robot_translation = 0.4e-3;
  o.sigma_camera_rotation = 0.6 * kDeg;
  o.sigma_camera_translation = 0.8e-3;
  const EyeInHandSamples<double> in{s.T_base_flange, s.T_cam_target};
  const auto init = calibrate_hand_eye(in);
  ASSERT_TRUE(init) << init.error().message;
  const auto r = refine_hand_eye(in, *init, o);
  ASSERT_TRUE(r) << r.error().message;
  ASSERT_TRUE(r->covariance_valid);

  const std::size_t n = s.T_base_flange.size();
  double x[6] = {0, 0, 0, 0, 0, 0}, y[6] = {0, 0, 0, 0, 0, 0};
  std::vector<std::array<double, 6>> dd(n);
  ceres::Problem problem;
  for (std::size_t i = 0; i < n; ++i) {
    dd[i].fill(0.0);
    WhitenedEiv c{{s.T_base_flange[i], s.T_cam_target[i], r->X, r->Y, trocar::Vec6<double>::Zero(), true},
                  1.0 / o.sigma_camera_translation,
                  1.0 / o.sigma_camera_rotation};
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<WhitenedEiv, 6, 6, 6, 6>(new WhitenedEiv(c)),
                             nullptr, x, y, dd[i].data());
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<RobotPrior, 6, 6>(new RobotPrior{
                                 1.0 / o.sigma_robot_translation, 1.0 / o.sigma_robot_rotation}),
                             nullptr, dd[i].data());
  }
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.function_tolerance = 1e-14;
  so.parameter_tolerance = 1e-14;
  so.gradient_tolerance = 1e-14;
  so.max_num_iterations = 50;
  ceres::Solver::Summary sum;
  ceres::Solve(so, &problem, &sum);
  // our estimate is the optimum (the exact stage stops on steps under 0.01 predicted sigma): Ceres
  // moves X by a small fraction of its sigma
  const double st = std::sqrt(r->covariance_X.topLeftCorner<3, 3>().trace());
  const double sr = std::sqrt(r->covariance_X.bottomRightCorner<3, 3>().trace());
  EXPECT_LT(trocar::Vec3<double>(x[3], x[4], x[5]).norm(), 0.05 * st);
  EXPECT_LT(trocar::Vec3<double>(x[0], x[1], x[2]).norm(), 0.05 * sr);

  ceres::Covariance::Options co;
  co.algorithm_type = ceres::DENSE_SVD;
  ceres::Covariance cov(co);
  const std::vector<std::pair<const double*, const double*>> blocks{{x, x}};
  ASSERT_TRUE(cov.Compute(blocks, &problem));
  Eigen::Matrix<double, 6, 6, Eigen::RowMajor> C;
  ASSERT_TRUE(cov.GetCovarianceBlock(x, x, C.data()));
  // Ceres' x is (α, τ); covariance_X is (e_t, e_ω)
  Mat6 Cc;
  Cc.topLeftCorner<3, 3>() = C.bottomRightCorner<3, 3>();
  Cc.bottomRightCorner<3, 3>() = C.topLeftCorner<3, 3>();
  Cc.topRightCorner<3, 3>() = C.bottomLeftCorner<3, 3>();
  Cc.bottomLeftCorner<3, 3>() = C.topRightCorner<3, 3>();
  const double rel = (Cc - r->covariance_X).norm() / Cc.norm();
  std::printf("exact-stage covariance of X against ceres::Covariance: relative difference %.2e\n", rel);
  EXPECT_LT(rel, 1e-3);
}

}  // namespace
