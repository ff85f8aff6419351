// Insertion-point update of Agustinos 2014 eq. (1) (§III.D): the instrument's insertion point, known in the
// camera frame at a reference robot pose, carried to the current pose through the hand-eye X.
#pragma once

#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"

namespace trocar::calib {

/// Agustinos 2014 eq. (1) with frame names: p_cam_now = (T_base_flange_now X)⁻¹ (T_base_flange_ref X)
/// p_cam_ref, X = T_flange_cam. Real-time safe: no allocation, no throw.
template <Scalar S>
[[nodiscard]] Result<Vec3<S>> update_insertion_point(const Pose3<S>& T_flange_cam,
                                                     const Pose3<S>& T_base_flange_ref,
                                                     const Pose3<S>& T_base_flange_now,
                                                     const Vec3<S>& p_cam_ref) noexcept {
  if (!T_flange_cam.matrix().allFinite() || !T_base_flange_ref.matrix().allFinite() ||
      !T_base_flange_now.matrix().allFinite() || !p_cam_ref.allFinite())
    return fail(Errc::kNotFinite, "update_insertion_point: non-finite input");
  const Pose3<S> T_base_cam_now = T_base_flange_now * T_flange_cam;
  const Pose3<S> T_base_cam_ref = T_base_flange_ref * T_flange_cam;
  return Vec3<S>(T_base_cam_now.inverse() * (T_base_cam_ref * p_cam_ref));
}

}  // namespace trocar::calib
