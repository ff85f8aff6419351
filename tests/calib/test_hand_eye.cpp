#include <gtest/gtest.h>

#include <algorithm>
#include <trocar/calib/hand_eye.hpp>
#include <vector>

#include "opencv_ref.hpp"
#include "scene.hpp"

namespace {

using trocar::Errc;
using trocar::Pose3d;
using trocar::calib::calibrate_hand_eye;
using trocar::calib::EyeInHandSamples;
using trocar::calib::EyeToHandSamples;
using trocar::calib::HandEyeMethod;
using trocar::calib::HandEyeOptions;
using trocar::calib::MotionSelection;
using trocar::test::HandEyeScene;
using trocar::test::kDeg;
using trocar::test::rotation_error;
using trocar::test::translation_error;

constexpr HandEyeMethod kMethods[] = {HandEyeMethod::kTsai, HandEyeMethod::kPark, HandEyeMethod::kDaniilidis,
                                      HandEyeMethod::kLinearAXYB};

TEST(HandEye, EveryMethodIsExactWithoutNoiseFor5To170Degrees) {
  const double ranges[][2] = {{5, 10}, {10, 40}, {30, 90}, {90, 150}, {150, 170}};
  std::uint64_t seed = 1;
  for (const auto& r : ranges) {
    for (int trial = 0; trial < 4; ++trial) {
      const HandEyeScene s = HandEyeScene::make(seed++, 8, r[0] * kDeg, r[1] * kDeg);
      for (HandEyeMethod m : kMethods) {
        for (MotionSelection sel : {MotionSelection::kConsecutive, MotionSelection::kAllPairs}) {
          HandEyeOptions o;
          o.method = m;
          o.selection = sel;
          const auto res = calibrate_hand_eye(EyeInHandSamples<double>{s.T_base_flange, s.T_cam_target}, o);
          ASSERT_TRUE(res) << res.error().message << " range " << r[0] << " method " << int(m);
          EXPECT_LT(rotation_error(res->T_flange_cam, s.X), 1e-9) << r[0] << " method " << int(m);
          EXPECT_LT(translation_error(res->T_flange_cam, s.X), 1e-9) << r[0] << " method " << int(m);
          EXPECT_LT(translation_error(res->T_base_target, s.Y), 1e-9);
          EXPECT_LT(res->quality.rotation_rms, 1e-9);
          EXPECT_LT(res->quality.translation_rms, 1e-9);
        }
      }
    }
  }
}

TEST(HandEye, EyeToHandRecoversTheFixedCamera) {
  // Reuse the scene with the roles swapped: the camera is fixed (T_base_cam), the target rides on
  // the flange (T_flange_target); T_cam_target = T_base_cam⁻¹ T_base_flange T_flange_target.
  const HandEyeScene s = HandEyeScene::make(77, 10, 20 * kDeg, 80 * kDeg);
  const Pose3d T_base_cam = s.Y, T_flange_target = s.X;
  std::vector<Pose3d> cam;
  for (const Pose3d& T : s.T_base_flange) cam.push_back(T_base_cam.inverse() * T * T_flange_target);
  for (HandEyeMethod m : kMethods) {
    HandEyeOptions o;
    o.method = m;
    const auto res = calibrate_hand_eye(EyeToHandSamples<double>{s.T_base_flange, cam}, o);
    ASSERT_TRUE(res) << res.error().message;
    EXPECT_LT(rotation_error(res->T_base_cam, T_base_cam), 1e-9);
    EXPECT_LT(translation_error(res->T_base_cam, T_base_cam), 1e-9);
    EXPECT_LT(translation_error(res->T_flange_target, T_flange_target), 1e-9);
    // The same data read as eye-in-hand does not explain the motions.
    const auto wrong = calibrate_hand_eye(EyeInHandSamples<double>{s.T_base_flange, cam}, o);
    if (wrong) {
      EXPECT_GT(wrong->quality.rotation_rms, 1e-3);
    }
  }
}

TEST(HandEye, DegenerateSetsAreRefusedWithTheirAxisSpread) {
  std::mt19937_64 rng(5);
  const HandEyeScene base = HandEyeScene::make(3, 6, 20 * kDeg, 40 * kDeg);
  // All robot motions about one axis (z of the flange): parallel axes.
  std::vector<Pose3d> bf, ct;
  Pose3d T = base.T_base_flange[0];
  for (int i = 0; i < 6; ++i) {
    T = T * trocar::se3::make_pose<double>(
                trocar::so3::exp<double>(trocar::Vec3<double>(0, 0, (20 + 5 * i) * kDeg)),
                trocar::Vec3<double>(0.01 * i, 0.02, 0.0));
    bf.push_back(T);
    ct.push_back(base.X.inverse() * T.inverse() * base.Y);
  }
  for (HandEyeMethod m : kMethods) {
    HandEyeOptions o;
    o.method = m;
    const auto r = calibrate_hand_eye(EyeInHandSamples<double>{bf, ct}, o);
    ASSERT_FALSE(r);
    EXPECT_EQ(r.code(), Errc::kDegenerate);
  }
  const auto spread = trocar::calib::motion_axis_spread(EyeInHandSamples<double>{bf, ct});
  ASSERT_TRUE(spread);
  EXPECT_LT(*spread, 1e-6);
  const auto good =
      trocar::calib::motion_axis_spread(EyeInHandSamples<double>{base.T_base_flange, base.T_cam_target});
  ASSERT_TRUE(good);
  EXPECT_GT(*good, 10 * kDeg);
  // Too few stations, mismatched lists, NaN.
  EXPECT_EQ(
      calibrate_hand_eye(EyeInHandSamples<double>{std::span(bf).first(2), std::span(ct).first(2)}).code(),
      Errc::kInsufficientData);
  EXPECT_EQ(calibrate_hand_eye(EyeInHandSamples<double>{bf, std::span(ct).first(5)}).code(),
            Errc::kInvalidArgument);
  std::vector<Pose3d> bad = base.T_base_flange;
  bad[2].translation().x() = std::nan("");
  EXPECT_EQ(calibrate_hand_eye(EyeInHandSamples<double>{bad, base.T_cam_target}).code(), Errc::kNotFinite);
  // Every motion rotating by 180°: dropped, then too few remain.
  std::vector<Pose3d> bf2, ct2;
  const Pose3d F = trocar::se3::make_pose<double>(trocar::so3::exp<double>(trocar::Vec3<double>(M_PI, 0, 0)),
                                                  trocar::Vec3<double>(0.1, 0, 0));
  T = base.T_base_flange[0];
  for (int i = 0; i < 4; ++i) {
    bf2.push_back(T);
    ct2.push_back(base.X.inverse() * T.inverse() * base.Y);
    T = T * F;
  }
  HandEyeOptions o;
  o.selection = MotionSelection::kConsecutive;
  EXPECT_EQ(calibrate_hand_eye(EyeInHandSamples<double>{bf2, ct2}, o).code(), Errc::kInsufficientData);
}

TEST(HandEye, SampledMotionsForLargeNStayAccurate) {
  const HandEyeScene s = HandEyeScene::make(11, 400, 5 * kDeg, 30 * kDeg, 0.2 * kDeg, 0.2e-3);
  for (HandEyeMethod m : kMethods) {
    HandEyeOptions o;
    o.method = m;
    const auto r = calibrate_hand_eye(EyeInHandSamples<double>{s.T_base_flange, s.T_cam_target}, o);
    ASSERT_TRUE(r) << r.error().message;
    EXPECT_EQ(r->quality.motions + r->quality.dropped_small + r->quality.dropped_near_pi, 399u + 4u * 400u);
    EXPECT_LT(rotation_error(r->T_flange_cam, s.X), 0.1 * kDeg) << int(m);
    EXPECT_LT(translation_error(r->T_flange_cam, s.X), 2e-3) << int(m);
  }
}

// ---- cross-check with OpenCV -------------------------------------------------------------------

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

TEST(HandEye, ClosedFormsWithinTenPercentOfOpenCV) {
  struct Pair {
    HandEyeMethod ours;
    cv::HandEyeCalibrationMethod cv;
  };
  const Pair pairs[] = {{HandEyeMethod::kPark, cv::CALIB_HAND_EYE_PARK},
                        {HandEyeMethod::kDaniilidis, cv::CALIB_HAND_EYE_DANIILIDIS},
                        {HandEyeMethod::kTsai, cv::CALIB_HAND_EYE_TSAI}};
  for (const Pair& p : pairs) {
    for (int n : {10, 30}) {
      std::vector<double> er_ours, er_cv, et_ours, et_cv;
      for (int trial = 0; trial < 15; ++trial) {
        const HandEyeScene s = HandEyeScene::make(1000 + trial, n, 5 * kDeg, 20 * kDeg, 0.5 * kDeg, 0.5e-3);
        HandEyeOptions o;
        o.method = p.ours;
        o.selection = MotionSelection::kAllPairs;  // as OpenCV does
        const auto r = calibrate_hand_eye(EyeInHandSamples<double>{s.T_base_flange, s.T_cam_target}, o);
        ASSERT_TRUE(r) << r.error().message;
        const Pose3d Xcv = trocar::test::opencv_hand_eye(s.T_base_flange, s.T_cam_target, p.cv);
        er_ours.push_back(rotation_error(r->T_flange_cam, s.X));
        et_ours.push_back(translation_error(r->T_flange_cam, s.X));
        er_cv.push_back(rotation_error(Xcv, s.X));
        et_cv.push_back(translation_error(Xcv, s.X));
      }
      const double mr = median(er_ours), mcv = median(er_cv), mt = median(et_ours), mtcv = median(et_cv);
      // OpenCV's TSAI and DANIILIDIS fail grossly on some sets (issue 16); compare where it does not.
      if (mcv > 5 * kDeg) continue;
      EXPECT_LT(mr, 1.1 * mcv) << "method " << int(p.ours) << " N " << n;
      EXPECT_LT(mt, 1.1 * mtcv) << "method " << int(p.ours) << " N " << n;
    }
  }
}

}  // namespace
