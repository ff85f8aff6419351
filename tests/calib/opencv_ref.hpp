// cv::calibrateHandEye on a HandEyeScene, for cross-checks in the calib tests and benchmarks.
#pragma once

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <span>
#include <vector>

#include "trocar/core/lie.hpp"

namespace trocar::test {

inline Pose3d opencv_hand_eye(std::span<const Pose3d> T_base_flange, std::span<const Pose3d> T_cam_target,
                              cv::HandEyeCalibrationMethod method) {
  std::vector<cv::Mat> Rg, tg, Rc, tc;
  for (std::size_t i = 0; i < T_base_flange.size(); ++i) {
    cv::Mat R(3, 3, CV_64F), t(3, 1, CV_64F), R2(3, 3, CV_64F), t2(3, 1, CV_64F);
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) {
        R.at<double>(r, c) = T_base_flange[i].linear()(r, c);
        R2.at<double>(r, c) = T_cam_target[i].linear()(r, c);
      }
      t.at<double>(r) = T_base_flange[i].translation()(r);
      t2.at<double>(r) = T_cam_target[i].translation()(r);
    }
    Rg.push_back(R);
    tg.push_back(t);
    Rc.push_back(R2);
    tc.push_back(t2);
  }
  cv::Mat R, t;
  cv::calibrateHandEye(Rg, tg, Rc, tc, R, t, method);
  Pose3d X = Pose3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) X.linear()(r, c) = R.at<double>(r, c);
    X.translation()(r) = t.at<double>(r);
  }
  return X;
}

}  // namespace trocar::test
