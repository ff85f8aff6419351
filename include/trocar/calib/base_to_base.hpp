// Robot-to-robot (base-to-base) calibration of Gras 2016 eq. (2)-(3): the flange-to-flange X from
// AX = XB over the coupled poses, then T_base1_base2 = K1_t X K2_t⁻¹ combined over all samples
// (chordal then geodesic rotation mean, robust translation) with its RMS.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <span>
#include <vector>

#include "trocar/calib/hand_eye.hpp"
#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/geometry/registration.hpp"

namespace trocar::calib {

/// The two robots' bases and their rigid coupling, with the spread of the per-sample estimates.
template <Scalar S>
struct BaseToBase {
  Pose3<S> T_base1_base2 = Pose3<S>::Identity();
  Pose3<S> T_flange1_flange2 = Pose3<S>::Identity();
  S rotation_rms{S(0)};     ///< RMS angle of the per-sample L_t about the mean, rad
  S translation_rms{S(0)};  ///< RMS distance of the inlying per-sample translations to the mean, m
  std::size_t inliers{0};   ///< samples inside the translation's 3σ gate
  HandEyeQuality<S> hand_eye;
};

/// Gras 2016 eq. (3) over samples with a known coupling: L_t = T_base1_flange1_t T_flange1_flange2
/// T_base2_flange2_t⁻¹, rotation by mean_rotation, translation by the mean of the samples within
/// `gate_sigmas` robust σ of the coordinate-wise median.
template <Scalar S>
[[nodiscard]] Result<BaseToBase<S>> combine_base_to_base(std::span<const Pose3<S>> T_base1_flange1,
                                                         std::span<const Pose3<S>> T_base2_flange2,
                                                         const Pose3<S>& T_flange1_flange2,
                                                         S gate_sigmas = S(3)) {
  const std::size_t n = T_base1_flange1.size();
  if (n != T_base2_flange2.size())
    return fail(Errc::kInvalidArgument, "combine_base_to_base: lists differ in size");
  if (n == 0) return fail(Errc::kEmptyInput, "combine_base_to_base: no samples");
  std::vector<Mat3<S>> R(n);
  std::vector<Vec3<S>> t(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Pose3<S> L = T_base1_flange1[i] * T_flange1_flange2 * T_base2_flange2[i].inverse();
    if (!L.matrix().allFinite()) return fail(Errc::kNotFinite, "combine_base_to_base: non-finite pose");
    R[i] = L.linear();
    t[i] = L.translation();
  }
  auto mean = geometry::mean_rotation<S>(R);
  if (!mean) return mean.error();
  BaseToBase<S> out;
  out.T_flange1_flange2 = T_flange1_flange2;
  out.rotation_rms = mean->rms_angle;
  Vec3<S> med;
  std::vector<S> c(n);
  for (int k = 0; k < 3; ++k) {
    for (std::size_t i = 0; i < n; ++i) c[i] = t[i](k);
    std::nth_element(c.begin(), c.begin() + static_cast<std::ptrdiff_t>(n / 2), c.end());
    med(k) = c[n / 2];
  }
  std::vector<S> d(n);
  for (std::size_t i = 0; i < n; ++i) d[i] = (t[i] - med).norm();
  std::vector<S> ds = d;
  std::nth_element(ds.begin(), ds.begin() + static_cast<std::ptrdiff_t>(n / 2), ds.end());
  const S sigma = ds[n / 2] / S(1.538);  // median |e| of a 3-D Gaussian is 1.538 σ
  const S limit = gate_sigmas * std::sqrt(S(3)) * sigma;
  Vec3<S> sum = Vec3<S>::Zero();
  for (std::size_t i = 0; i < n; ++i)
    if (d[i] <= limit || n < 3) {
      sum += t[i];
      ++out.inliers;
    }
  const Vec3<S> tm = sum / static_cast<S>(out.inliers);
  S sq = S(0);
  for (std::size_t i = 0; i < n; ++i)
    if (d[i] <= limit || n < 3) sq += (t[i] - tm).squaredNorm();
  out.translation_rms = std::sqrt(sq / static_cast<S>(out.inliers));
  out.T_base1_base2 = se3::make_pose<S>(mean->R, tm);
  return out;
}

/// Gras 2016 eq. (2)-(3): the coupling X = T_flange1_flange2 from AX = XB (the stations
/// T_base1_flange1 X T_flange2_base2 = T_base1_base2 are an eye-in-hand set with
/// T_cam_target = T_base2_flange2⁻¹), then combine_base_to_base.
template <Scalar S>
[[nodiscard]] Result<BaseToBase<S>> calibrate_base_to_base(std::span<const Pose3<S>> T_base1_flange1,
                                                           std::span<const Pose3<S>> T_base2_flange2,
                                                           const HandEyeOptions& options = {}) {
  if (T_base1_flange1.size() != T_base2_flange2.size())
    return fail(Errc::kInvalidArgument, "calibrate_base_to_base: lists differ in size");
  std::vector<Pose3<S>> T_flange2_base2;
  T_flange2_base2.reserve(T_base2_flange2.size());
  for (const Pose3<S>& T : T_base2_flange2) T_flange2_base2.push_back(T.inverse());
  auto he = calibrate_hand_eye(EyeInHandSamples<S>{T_base1_flange1, T_flange2_base2}, options);
  if (!he) return he.error();
  auto out = combine_base_to_base<S>(T_base1_flange1, T_base2_flange2, he->T_flange_cam);
  if (!out) return out.error();
  out->hand_eye = he->quality;
  return out;
}

}  // namespace trocar::calib
