// Rigid (optionally similarity) registration of two point sets by SVD (Kabsch/Umeyama), giving
// T_error of Gras 2016 §III (after eq. (5)), and rotation averaging: chordal mean, then geodesic
// (Karcher) refinement, used to combine the per-sample base-to-base transforms of Gras 2016 eq. (3).
#pragma once

#include <Eigen/SVD>
#include <cmath>
#include <cstddef>
#include <span>

#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::geometry {

/// T_a_b with p_a ≈ scale * R p_b + t, and how well it fits.
template <Scalar S>
struct Registration {
  Pose3<S> T_a_b = Pose3<S>::Identity();  ///< rotation and translation (scale not included)
  S scale{S(1)};                          ///< 1 unless a similarity was asked for
  S rms{S(0)};                            ///< RMS of |p_a - (scale R p_b + t)| over the pairs, in m
  S condition{S(0)};                      ///< σ2/σ1 of the centred cross-covariance (0: collinear)
};

/// The rotation nearest to M in the Frobenius norm: U diag(1, 1, det(U Vᵀ)) Vᵀ for M = U Σ Vᵀ.
template <Scalar S>
[[nodiscard]] Mat3<S> project_to_rotation(const Mat3<S>& M) noexcept {
  const Eigen::JacobiSVD<Mat3<S>> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3<S> D = Mat3<S>::Identity();
  D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < S(0) ? S(-1) : S(1);
  return svd.matrixU() * D * svd.matrixV().transpose();
}

/// Kabsch (with_scale false) or Umeyama (with_scale true) fit of p_a ≈ s R p_b + t. Weights are
/// optional (empty span: all 1). Needs three non-collinear pairs.
template <Scalar S>
[[nodiscard]] Result<Registration<S>> register_points(std::span<const Vec3<S>> p_a,
                                                      std::span<const Vec3<S>> p_b, bool with_scale = false,
                                                      std::span<const S> weights = {}) noexcept {
  if (p_a.size() != p_b.size())
    return fail(Errc::kInvalidArgument, "register_points: sets of different sizes");
  if (!weights.empty() && weights.size() != p_a.size())
    return fail(Errc::kInvalidArgument, "register_points: one weight per pair is needed");
  if (p_a.size() < 3) return fail(Errc::kInsufficientData, "register_points: fewer than three pairs");
  S wsum = S(0);
  Vec3<S> ca = Vec3<S>::Zero(), cb = Vec3<S>::Zero();
  for (std::size_t i = 0; i < p_a.size(); ++i) {
    const S w = weights.empty() ? S(1) : weights[i];
    if (!p_a[i].allFinite() || !p_b[i].allFinite() || !std::isfinite(w))
      return fail(Errc::kNotFinite, "register_points: non-finite point or weight");
    if (w < S(0)) return fail(Errc::kInvalidArgument, "register_points: negative weight");
    wsum += w;
    ca += w * p_a[i];
    cb += w * p_b[i];
  }
  if (!(wsum > S(0))) return fail(Errc::kInvalidArgument, "register_points: all weights are zero");
  ca /= wsum;
  cb /= wsum;
  Mat3<S> C = Mat3<S>::Zero();
  S var_b = S(0);
  for (std::size_t i = 0; i < p_a.size(); ++i) {
    const S w = weights.empty() ? S(1) : weights[i];
    const Vec3<S> da = p_a[i] - ca, db = p_b[i] - cb;
    C += w * da * db.transpose();
    var_b += w * db.squaredNorm();
  }
  const Eigen::JacobiSVD<Mat3<S>> svd(C, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Vec3<S> sv = svd.singularValues();
  if (!(sv(0) > S(0))) return fail(Errc::kDegenerate, "register_points: all points coincide");
  Registration<S> r;
  r.condition = sv(1) / sv(0);
  if (r.condition < S(1e-9)) return fail(Errc::kDegenerate, "register_points: the points are collinear");
  Mat3<S> D = Mat3<S>::Identity();
  const bool reflect = (svd.matrixU() * svd.matrixV().transpose()).determinant() < S(0);
  if (reflect) D(2, 2) = S(-1);
  const Mat3<S> R = svd.matrixU() * D * svd.matrixV().transpose();
  if (with_scale) r.scale = (sv(0) + sv(1) + (reflect ? -sv(2) : sv(2))) / var_b;
  r.T_a_b.linear() = R;
  r.T_a_b.translation() = ca - r.scale * R * cb;
  S sq = S(0);
  for (std::size_t i = 0; i < p_a.size(); ++i) {
    const S w = weights.empty() ? S(1) : weights[i];
    sq += w * (p_a[i] - (r.scale * R * p_b[i] + r.T_a_b.translation())).squaredNorm();
  }
  r.rms = std::sqrt(sq / wsum);
  return r;
}

/// A mean rotation and the spread of the samples about it.
template <Scalar S>
struct RotationMean {
  Mat3<S> R = Mat3<S>::Identity();
  S rms_angle{S(0)};  ///< RMS geodesic angle from the samples to R, in rad
  S max_angle{S(0)};  ///< largest geodesic angle from a sample to R, in rad
  int iterations{0};  ///< geodesic refinement steps taken
};

/// Chordal L2 mean (the rotation nearest to the sum of the matrices), then geodesic (Karcher)
/// refinement R <- R exp(mean log(R^T R_i)) until the step is below tol (rad).
template <Scalar S>
[[nodiscard]] Result<RotationMean<S>> mean_rotation(std::span<const Mat3<S>> Rs, int max_iterations = 20,
                                                    S tol = S(1e-12)) noexcept {
  if (Rs.empty()) return fail(Errc::kEmptyInput, "mean_rotation: no rotations");
  Mat3<S> sum = Mat3<S>::Zero();
  for (const Mat3<S>& R : Rs) {
    if (!R.allFinite()) return fail(Errc::kNotFinite, "mean_rotation: non-finite rotation");
    sum += R;
  }
  RotationMean<S> m;
  m.R = project_to_rotation<S>(sum);
  for (; m.iterations < max_iterations; ++m.iterations) {
    Vec3<S> step = Vec3<S>::Zero();
    for (const Mat3<S>& R : Rs) step += so3::log<S>(Mat3<S>(m.R.transpose() * R));
    step /= static_cast<S>(Rs.size());
    m.R = m.R * so3::exp<S>(step);
    if (step.norm() < tol) break;
  }
  S sq = S(0);
  for (const Mat3<S>& R : Rs) {
    const S a = so3::angle_between<S>(m.R, R);
    sq += a * a;
    m.max_angle = a > m.max_angle ? a : m.max_angle;
  }
  m.rms_angle = std::sqrt(sq / static_cast<S>(Rs.size()));
  return m;
}

}  // namespace trocar::geometry
