// vpHandEyeCalibration::calibrate (ViSP's visp_vision module) for the optional ViSP columns of
// bench_calib and calib_accuracy (built only where ViSP is found). ViSP 3.5's headers do not
// compile as C++20, so the call lives in visp_ref.cpp (C++17) behind this plain interface.
#pragma once

#include <cstddef>

namespace trocar::bench {

/// eMc = X = T_flange_cam from n stations rMe = T_base_flange, cMo = T_cam_target, each a row-major
/// 4x4 (16 doubles per station); false when ViSP fails.
bool visp_hand_eye_raw(const double* rMe, const double* cMo, std::size_t n, double* eMc);

}  // namespace trocar::bench

#if __cplusplus >= 202002L
#include <span>
#include <vector>

#include "trocar/core/lie.hpp"

namespace trocar::bench {

inline bool visp_hand_eye(std::span<const Pose3d> T_base_flange, std::span<const Pose3d> T_cam_target,
                          Pose3d& X) {
  std::vector<double> g, h;
  for (std::size_t i = 0; i < T_base_flange.size(); ++i)
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) {
        g.push_back(T_base_flange[i].matrix()(r, c));
        h.push_back(T_cam_target[i].matrix()(r, c));
      }
  double x[16];
  if (!visp_hand_eye_raw(g.data(), h.data(), T_base_flange.size(), x)) return false;
  X = Pose3d::Identity();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) X.matrix()(r, c) = x[4 * r + c];
  return true;
}

}  // namespace trocar::bench
#endif
