// calib_accuracy: median hand-eye errors over seeded trials, ours beside cv::calibrateHandEye (and
// vpHandEyeCalibration when ViSP is found), for N ∈ {5, 10, 30, 100} stations and σ ∈ {0.1, 0.5, 1}°
// and mm on robot and camera poses (stations 5-20° from a nominal pose, target 0.5 m away).
// Usage: calib_accuracy [trials = 50] [trials at N = 4000 = 5] [ViSP trials at N = 100 = 10] (ViSP
// takes seconds per solve at N = 100); prints the table of docs/calib.md.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <trocar/calib/hand_eye.hpp>
#include <trocar/calib/hand_eye_ceres.hpp>
#include <vector>

#include "../../tests/calib/opencv_ref.hpp"
#include "../../tests/calib/scene.hpp"
#ifdef TROCAR_HAVE_VISP
#include "visp_ref.hpp"
#endif

namespace {

using trocar::Pose3d;
using trocar::calib::EyeInHandSamples;
using trocar::test::HandEyeScene;
using trocar::test::kDeg;

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

struct Column {
  std::string name;
  std::vector<double> rot, trans;  // degrees, mm
  int gross() const {              // errors above 5x the median (issue 16's gross failure)
    const double mr = median(rot), mt = median(trans);
    int g = 0;
    for (std::size_t i = 0; i < rot.size(); ++i)
      if (rot[i] > 5 * mr || trans[i] > 5 * mt) ++g;
    return g;
  }
};

trocar::calib::HandEyeRefineOptions options_for(double sigma) {
  trocar::calib::HandEyeRefineOptions o;
  o.sigma_robot_rotation = o.sigma_camera_rotation = sigma * kDeg;
  o.sigma_robot_translation = o.sigma_camera_translation = sigma * 1e-3;
  return o;
}

}  // namespace

int main(int argc, char** argv) {
  const int trials = argc > 1 ? std::atoi(argv[1]) : 50;
  const int trials_4000 = argc > 2 ? std::atoi(argv[2]) : 5;
  [[maybe_unused]] const int visp_trials_100 = argc > 3 ? std::atoi(argv[3]) : 10;
  const cv::HandEyeCalibrationMethod cv_methods[] = {cv::CALIB_HAND_EYE_TSAI, cv::CALIB_HAND_EYE_PARK,
                                                     cv::CALIB_HAND_EYE_HORAUD, cv::CALIB_HAND_EYE_ANDREFF,
                                                     cv::CALIB_HAND_EYE_DANIILIDIS};
  const char* cv_names[] = {"cv TSAI", "cv PARK", "cv HORAUD", "cv ANDREFF", "cv DANIILIDIS"};
  std::printf(
      "median rotation (deg) / translation (mm) error of X over %d trials; [g] = trials above 5x "
      "the median\n\n",
      trials);
  bool header = false;
  for (int n : {5, 10, 30, 100}) {
    for (double sigma : {0.1, 0.5, 1.0}) {
      std::vector<Column> cols;
      cols.push_back({"refine (ours)", {}, {}});
      cols.push_back({"Park (ours)", {}, {}});
      for (const char* name : cv_names) cols.push_back({name, {}, {}});
#ifdef TROCAR_HAVE_VISP
      cols.push_back({"ViSP", {}, {}});
#endif
      for (int k = 0; k < trials; ++k) {
        const HandEyeScene s = HandEyeScene::make(static_cast<std::uint64_t>(1000 * n + 100 * sigma + k), n,
                                                  5 * kDeg, 20 * kDeg, sigma * kDeg, sigma * 1e-3, false);
        auto add = [&](std::size_t c, const Pose3d& X) {
          cols[c].rot.push_back(trocar::test::rotation_error(X, s.X) / kDeg);
          cols[c].trans.push_back(trocar::test::translation_error(X, s.X) * 1e3);
        };
        const EyeInHandSamples<double> in{s.T_base_flange, s.T_cam_target};
        const auto init = trocar::calib::calibrate_hand_eye(in);
        const auto r = init ? trocar::calib::refine_hand_eye(in, *init, options_for(sigma))
                            : trocar::Result<trocar::calib::HandEyeRefinement<Pose3d>>(init.error());
        add(0, r ? r->X : Pose3d::Identity());
        add(1, init ? init->T_flange_cam : Pose3d::Identity());
        for (std::size_t m = 0; m < 5; ++m)
          add(2 + m, trocar::test::opencv_hand_eye(s.T_base_flange, s.T_cam_target, cv_methods[m]));
#ifdef TROCAR_HAVE_VISP
        if (n < 100 || k < visp_trials_100) {
          Pose3d Xv = Pose3d::Identity();
          if (!trocar::bench::visp_hand_eye(s.T_base_flange, s.T_cam_target, Xv)) Xv = Pose3d::Identity();
          add(7, Xv);
        }
#endif
      }
      if (!header) {
        std::printf("| N | σ | ");
        for (const Column& c : cols) std::printf("%s | ", c.name.c_str());
        std::printf("refine / best peer (rot) |\n|---|---|");
        for (std::size_t c = 0; c <= cols.size(); ++c) std::printf("---|");
        std::printf("\n");
        header = true;
      }
      std::printf("| %d | %.1f | ", n, sigma);
      double best_peer = 1e9;
      for (std::size_t c = 0; c < cols.size(); ++c) {
        const int g = cols[c].gross();
        std::printf("%.3f / %.2f%s | ", median(cols[c].rot), median(cols[c].trans),
                    g > 0 ? (" [" + std::to_string(g) + "]").c_str() : "");
        if (c >= 2) best_peer = std::min(best_peer, median(cols[c].rot));
      }
      std::printf("%.2f |\n", median(cols[0].rot) / best_peer);
      std::fflush(stdout);
    }
  }
  // Many stations: the errors-in-variables check of issue 16 (σ = 1°/1 mm, N = 4000).
  std::vector<double> rot, trans;
  for (int k = 0; k < trials_4000; ++k) {
    const HandEyeScene s = HandEyeScene::make(static_cast<std::uint64_t>(77 + k), 4000, 5 * kDeg, 20 * kDeg,
                                              1.0 * kDeg, 1e-3, false);
    const EyeInHandSamples<double> in{s.T_base_flange, s.T_cam_target};
    const auto init = trocar::calib::calibrate_hand_eye(in);
    if (!init) continue;
    const auto r = trocar::calib::refine_hand_eye(in, *init, options_for(1.0));
    if (!r) continue;
    rot.push_back(trocar::test::rotation_error(r->X, s.X) / kDeg);
    trans.push_back(trocar::test::translation_error(r->X, s.X) * 1e3);
  }
  if (!rot.empty())
    std::printf(
        "\nN 4000, 1 deg / 1 mm, %zu trials: refine median %.4f deg / %.3f mm, largest %.4f deg / %.3f mm\n",
        rot.size(), median(rot), median(trans), *std::max_element(rot.begin(), rot.end()),
        *std::max_element(trans.begin(), trans.end()));
  return 0;
}
