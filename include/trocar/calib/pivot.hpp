// Pivot calibration of a pointed tool (linear least squares with 3σ outlier rejection and RMSE, as
// PLUS and SlicerIGT do), the laser firing direction of Gras 2016 eq. (4) averaged over poses with
// its angular spread, and the laser axis (with the laser-tip origin) in the flange frame.
#pragma once

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <span>
#include <vector>

#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/geometry/lines3d.hpp"

namespace trocar::calib {

/// Settings of calibrate_pivot.
template <Scalar S>
struct PivotOptions {
  S rejection_sigmas{S(3)};  ///< a pose is an outlier when its residual exceeds this many σ
  int max_rounds{10};        ///< fit / reject rounds, >= 1
  S min_condition{S(1e-8)};  ///< λmin/λmax of the 6x6 normal matrix below this: kDegenerate
};

/// Tool tip in the flange frame and the pivot in the base frame, with the fit's quality.
template <Scalar S>
struct PivotCalibration {
  Vec3<S> p_flange_tip = Vec3<S>::Zero();
  Vec3<S> p_base_pivot = Vec3<S>::Zero();
  S rmse{S(0)};       ///< RMS of |R_i p_tip + t_i - p_pivot| over the inliers, m
  S condition{S(0)};  ///< λmin/λmax of the normal matrix (rotation diversity)
  std::size_t inliers{0};
  std::vector<std::size_t> outliers;  ///< indices of the rejected poses
};

/// Solves R_i p_tip - p_pivot = -t_i for all poses T_base_flange_i = (R_i, t_i) by linear least
/// squares, then rejects poses whose residual exceeds rejection_sigmas robust σ (from the median
/// residual) and refits, until no pose changes side.
template <Scalar S>
[[nodiscard]] Result<PivotCalibration<S>> calibrate_pivot(std::span<const Pose3<S>> T_base_flange,
                                                          const PivotOptions<S>& o = {}) {
  const std::size_t n = T_base_flange.size();
  if (n < 3) return fail(Errc::kInsufficientData, "calibrate_pivot: fewer than three poses");
  if (!(o.rejection_sigmas > S(0)) || o.max_rounds < 1)
    return fail(Errc::kInvalidArgument, "calibrate_pivot: rejection_sigmas and max_rounds must be positive");
  for (const Pose3<S>& T : T_base_flange)
    if (!T.matrix().allFinite()) return fail(Errc::kNotFinite, "calibrate_pivot: non-finite pose");
  std::vector<char> in(n, 1);
  std::vector<S> res(n);
  PivotCalibration<S> out;
  for (int round = 0; round < o.max_rounds; ++round) {
    Mat6<S> N = Mat6<S>::Zero();
    Vec6<S> b = Vec6<S>::Zero();
    std::size_t used = 0;
    for (std::size_t i = 0; i < n; ++i) {
      if (!in[i]) continue;
      Eigen::Matrix<S, 3, 6> J;
      J.template leftCols<3>() = T_base_flange[i].linear();
      J.template rightCols<3>() = -Mat3<S>::Identity();
      N += J.transpose() * J;
      b -= J.transpose() * T_base_flange[i].translation();
      ++used;
    }
    if (used < 3) return fail(Errc::kInsufficientData, "calibrate_pivot: fewer than three inlying poses");
    const Eigen::SelfAdjointEigenSolver<Mat6<S>> eig(N);
    out.condition = eig.eigenvalues()(0) / eig.eigenvalues()(5);
    if (!(out.condition >= o.min_condition))
      return fail(Errc::kDegenerate, "calibrate_pivot: the poses do not rotate about two axes");
    const Vec6<S> x =
        eig.eigenvectors() * (eig.eigenvectors().transpose() * b).cwiseQuotient(eig.eigenvalues());
    out.p_flange_tip = x.template head<3>();
    out.p_base_pivot = x.template tail<3>();
    std::vector<S> inl_res;
    inl_res.reserve(used);
    for (std::size_t i = 0; i < n; ++i) {
      res[i] = (T_base_flange[i] * out.p_flange_tip - out.p_base_pivot).norm();
      if (in[i]) inl_res.push_back(res[i]);
    }
    // Robust σ of the residual norm: for 3-D Gaussian errors median |e| = 1.538 σ, RMS |e| = √3 σ.
    std::nth_element(inl_res.begin(), inl_res.begin() + static_cast<std::ptrdiff_t>(inl_res.size() / 2),
                     inl_res.end());
    const S sigma = inl_res[inl_res.size() / 2] / S(1.538);
    const S limit = o.rejection_sigmas * std::sqrt(S(3)) * sigma;
    bool changed = false;
    for (std::size_t i = 0; i < n; ++i) {
      const char keep = res[i] <= limit ? 1 : 0;
      if (keep != in[i]) changed = true;
      in[i] = keep;
    }
    if (!changed) break;
  }
  S sq = S(0);
  out.inliers = 0;
  out.outliers.clear();
  for (std::size_t i = 0; i < n; ++i) {
    if (in[i]) {
      sq += res[i] * res[i];
      ++out.inliers;
    } else {
      out.outliers.push_back(i);
    }
  }
  out.rmse = out.inliers > 0 ? std::sqrt(sq / static_cast<S>(out.inliers)) : S(0);
  return out;
}

/// A mean unit direction and the spread of the samples about it.
template <Scalar S>
struct DirectionMean {
  Vec3<S> direction = Vec3<S>::UnitZ();
  S rms_angle{S(0)};  ///< RMS angle from the samples to the mean, rad
  S max_angle{S(0)};  ///< largest angle from a sample to the mean, rad
};

/// Laser firing direction in the laser-tip frame, Gras 2016 eq. (4): V_t = T_laser_flange
/// T_flange_base_t p_base_pivot for each pose aimed at the pivot, normalised and averaged.
template <Scalar S>
[[nodiscard]] Result<DirectionMean<S>> laser_direction(std::span<const Pose3<S>> T_base_flange,
                                                       const Pose3<S>& T_flange_laser,
                                                       const Vec3<S>& p_base_pivot) noexcept {
  if (T_base_flange.empty()) return fail(Errc::kEmptyInput, "laser_direction: no poses");
  if (!T_flange_laser.matrix().allFinite() || !p_base_pivot.allFinite())
    return fail(Errc::kNotFinite, "laser_direction: non-finite laser pose or pivot");
  const Pose3<S> T_laser_flange = T_flange_laser.inverse();
  Vec3<S> sum = Vec3<S>::Zero();
  for (const Pose3<S>& T : T_base_flange) {
    if (!T.matrix().allFinite()) return fail(Errc::kNotFinite, "laser_direction: non-finite pose");
    const Vec3<S> V = T_laser_flange * (T.inverse() * p_base_pivot);
    const S len = V.norm();
    if (!(len > S(0))) return fail(Errc::kDegenerate, "laser_direction: the pivot is at the laser tip");
    sum += V / len;
  }
  DirectionMean<S> m;
  const S ls = sum.norm();
  if (!(ls > S(0))) return fail(Errc::kDegenerate, "laser_direction: the directions cancel");
  m.direction = sum / ls;
  S sq = S(0);
  for (const Pose3<S>& T : T_base_flange) {
    const Vec3<S> V = (T_laser_flange * (T.inverse() * p_base_pivot)).normalized();
    const S a = std::atan2(V.cross(m.direction).norm(), V.dot(m.direction));
    sq += a * a;
    m.max_angle = std::max(m.max_angle, a);
  }
  m.rms_angle = std::sqrt(sq / static_cast<S>(T_base_flange.size()));
  return m;
}

/// The laser beam as a line in the flange frame, from poses aimed at a known pivot: the pivot
/// seen from the flange, q_t = T_flange_base_t p_base_pivot, lies on the beam. The origin is the
/// point of the beam nearest to a nominal laser tip (the beam gives no point along itself).
template <Scalar S>
struct LaserAxis {
  geometry::Line3<S> beam_flange;  ///< origin: laser-tip origin; direction: firing direction
  S rms_distance{S(0)};            ///< RMS distance of the q_t from the fitted beam, m
  S extent{S(0)};                  ///< RMS spread of the q_t along the beam, m (small: poorly fixed)
};

template <Scalar S>
[[nodiscard]] Result<LaserAxis<S>> laser_axis(std::span<const Pose3<S>> T_base_flange,
                                              const Vec3<S>& p_base_pivot,
                                              const Vec3<S>& p_flange_nominal_tip) noexcept {
  const std::size_t n = T_base_flange.size();
  if (n < 2) return fail(Errc::kInsufficientData, "laser_axis: fewer than two poses");
  if (!p_base_pivot.allFinite() || !p_flange_nominal_tip.allFinite())
    return fail(Errc::kNotFinite, "laser_axis: non-finite pivot or nominal tip");
  Vec3<S> c = Vec3<S>::Zero();
  for (const Pose3<S>& T : T_base_flange) {
    if (!T.matrix().allFinite()) return fail(Errc::kNotFinite, "laser_axis: non-finite pose");
    c += T.inverse() * p_base_pivot;
  }
  c /= static_cast<S>(n);
  Mat3<S> C = Mat3<S>::Zero();
  for (const Pose3<S>& T : T_base_flange) {
    const Vec3<S> d = T.inverse() * p_base_pivot - c;
    C += d * d.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Mat3<S>> eig(C);
  const Vec3<S> ev = eig.eigenvalues().cwiseMax(S(0));
  if (!(ev(2) > S(0)) || ev(1) > S(0.01) * ev(2))
    return fail(Errc::kDegenerate, "laser_axis: the pivot seen from the flange does not lie along one line");
  Vec3<S> d = eig.eigenvectors().col(2);
  if (d.dot(c - p_flange_nominal_tip) < S(0)) d = -d;  // fire away from the tip, towards the pivot
  LaserAxis<S> a;
  a.beam_flange.direction = d;
  a.beam_flange.origin = c + d * d.dot(p_flange_nominal_tip - c);
  a.rms_distance = std::sqrt((ev(0) + ev(1)) / static_cast<S>(n));
  a.extent = std::sqrt(ev(2) / static_cast<S>(n));
  return a;
}

}  // namespace trocar::calib
