// Fundamental matrices: iF_j from (R, t) and intrinsics, the laser's virtual camera 0F_j of
// Tamadazte 2014 eq. (9)-(10), epipolar lines, the transfer of a desired spot via LF_R (Tamadazte 2014 §V.A),
// the Sampson distance and a normalised 8-point estimator (rank 2) inside trocar::ransac.
#pragma once

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <cmath>
#include <cstddef>
#include <limits>
#include <span>

#include "trocar/core/lie.hpp"
#include "trocar/core/random.hpp"
#include "trocar/core/ransac.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::geometry {

/// The inverse of an upper-triangular camera matrix A = [fx s cx; 0 fy cy; 0 0 1] (no
/// decomposition). Errors: kSingular for a zero focal length, kNotFinite for NaN.
template <Scalar S>
[[nodiscard]] Result<Mat3<S>> camera_matrix_inverse(const Mat3<S>& A) noexcept {
  if (!A.allFinite()) return fail(Errc::kNotFinite, "camera_matrix_inverse: non-finite A");
  const S fx = A(0, 0), fy = A(1, 1), s = A(0, 1), cx = A(0, 2), cy = A(1, 2);
  using std::abs;
  if (!(abs(fx) > S(0)) || !(abs(fy) > S(0)))
    return fail(Errc::kSingular, "camera_matrix_inverse: zero focal length");
  Mat3<S> Ai;
  Ai << S(1) / fx, -s / (fx * fy), (s * cy - cx * fy) / (fx * fy), S(0), S(1) / fy, -cy / fy, S(0), S(0),
      S(1);
  return Ai;
}

/// The fundamental matrix iF_j of Tamadazte 2014 eq. (2), p_i^T iF_j p_j = 0 for homogeneous pixels,
/// of camera j seen from camera i: p_i ~ A_i (R x + t) with x = A_j^-1 p_j and T_i_j = (R, t),
/// so iF_j = A_i^-T [t]x R A_j^-1. Errors: kSingular for a singular A, kNotFinite, kDegenerate for
/// t = 0 (a pure rotation has no epipolar geometry).
template <Scalar S>
[[nodiscard]] Result<Mat3<S>> fundamental_from_pose(const Mat3<S>& A_i, const Mat3<S>& A_j,
                                                    const Pose3<S>& T_i_j) noexcept {
  if (!T_i_j.matrix().allFinite()) return fail(Errc::kNotFinite, "fundamental_from_pose: non-finite pose");
  if (!(T_i_j.translation().norm() > S(0)))
    return fail(Errc::kDegenerate, "fundamental_from_pose: zero baseline");
  auto Ai = camera_matrix_inverse<S>(A_i);
  if (!Ai) return Ai.error();
  auto Aj = camera_matrix_inverse<S>(A_j);
  if (!Aj) return Aj.error();
  const Mat3<S> E = skew(T_i_j.translation()) * T_i_j.linear();
  return Mat3<S>(Ai->transpose() * E * *Aj);
}

/// The fundamental matrix 0F_j between the laser's virtual camera (frame 0: origin at the mirror's
/// reflection point, z along the beam at rest, unit camera matrix so that 0z ~ p of Tamadazte 2014 eq. (7))
/// and camera j at T_0_j: 0z^T 0F_j p_j = 0 (Tamadazte 2014 eq. (9)-(10)), 0F_j = [t]x R A_j^-1.
template <Scalar S>
[[nodiscard]] Result<Mat3<S>> laser_fundamental(const Mat3<S>& A_j, const Pose3<S>& T_0_j) noexcept {
  return fundamental_from_pose<S>(Mat3<S>::Identity(), A_j, T_0_j);
}

/// The epipolar line l = iF_j p_j in image i of the pixel p_j of image j, scaled so that
/// l(0)^2 + l(1)^2 = 1 (then l . (u, v, 1) is a signed distance in pixels). Errors: kDegenerate
/// when p_j is the epipole (the line vanishes), kNotFinite.
template <Scalar S>
[[nodiscard]] Result<Vec3<S>> epipolar_line(const Mat3<S>& F_i_j, const Vec2<S>& p_j) noexcept {
  const Vec3<S> l = F_i_j * p_j.homogeneous();
  if (!l.allFinite()) return fail(Errc::kNotFinite, "epipolar_line: non-finite F or point");
  using std::sqrt;
  const S n = sqrt(l(0) * l(0) + l(1) * l(1));
  if (!(n > S(1e-12) * F_i_j.norm() * p_j.homogeneous().norm()))
    return fail(Errc::kDegenerate, "epipolar_line: the point is at the epipole");
  return Vec3<S>(l / n);
}

/// The epipolar line in image j of the pixel p_i of image i: iF_j^T p_i, normalised as above.
template <Scalar S>
[[nodiscard]] Result<Vec3<S>> epipolar_line_transposed(const Mat3<S>& F_i_j, const Vec2<S>& p_i) noexcept {
  return epipolar_line<S>(Mat3<S>(F_i_j.transpose()), p_i);
}

/// The Sampson distance (pixels) of a pair to iF_j: the first-order geometric distance
/// |p_i^T F p_j| / sqrt((F p_j)_1^2 + (F p_j)_2^2 + (F^T p_i)_1^2 + (F^T p_i)_2^2). Infinity when the
/// gradient vanishes; NaN only for NaN input.
template <Scalar S>
[[nodiscard]] S sampson_distance(const Mat3<S>& F_i_j, const Vec2<S>& p_i, const Vec2<S>& p_j) noexcept {
  const Vec3<S> Fpj = F_i_j * p_j.homogeneous();
  const Vec3<S> Ftpi = F_i_j.transpose() * p_i.homogeneous();
  const S r = p_i.homogeneous().dot(Fpj);
  const S g = Fpj(0) * Fpj(0) + Fpj(1) * Fpj(1) + Ftpi(0) * Ftpi(0) + Ftpi(1) * Ftpi(1);
  using std::abs;
  using std::sqrt;
  if (!(g > S(0))) return r == S(0) ? S(0) : std::numeric_limits<S>::infinity();
  return abs(r) / sqrt(g);
}

/// The desired spot in the right image for the desired spot p_L_star in the left one (Tamadazte 2014
/// §V.A): the point of the epipolar line LF_R^T p_L_star closest to `hint_R` (for the laser loop, the
/// current right spot moved by the left image's remaining error, p_R + p_L_star - p_L, which is
/// exact for a fronto-parallel plane). A pair of views fixes only the line; the hint fixes the depth.
/// Errors: kDegenerate when p_L_star is the epipole, kNotFinite.
template <Scalar S>
[[nodiscard]] Result<Vec2<S>> transfer_point(const Mat3<S>& F_L_R, const Vec2<S>& p_L_star,
                                             const Vec2<S>& hint_R) noexcept {
  if (!hint_R.allFinite()) return fail(Errc::kNotFinite, "transfer_point: non-finite hint");
  auto l = epipolar_line_transposed<S>(F_L_R, p_L_star);
  if (!l) return l.error();
  const S d = l->dot(hint_R.homogeneous());
  return Vec2<S>(hint_R - d * l->template head<2>());
}

/// The desired right spot anchored on the current correspondence (p_L, p_R): p_R plus the change
/// that transfer_point predicts, p_R + transfer(p_L_star, h) - transfer(p_L, p_R) with
/// h = p_R + p_L_star - p_L. With an exact LF_R it equals transfer_point; with a rough one it
/// still returns p_R when p_L = p_L_star, so a loop that re-transfers every cycle converges to the
/// left target whatever the error of LF_R (transfer_point would end on the wrong epipolar line).
/// Errors: those of transfer_point.
template <Scalar S>
[[nodiscard]] Result<Vec2<S>> transfer_point_anchored(const Mat3<S>& F_L_R, const Vec2<S>& p_L_star,
                                                      const Vec2<S>& p_L, const Vec2<S>& p_R) noexcept {
  if (!p_L.allFinite() || !p_R.allFinite())
    return fail(Errc::kNotFinite, "transfer_point_anchored: non-finite spot");
  auto to = transfer_point<S>(F_L_R, p_L_star, Vec2<S>(p_R + p_L_star - p_L));
  if (!to) return to.error();
  auto from = transfer_point<S>(F_L_R, p_L, p_R);
  if (!from) return from.error();
  return Vec2<S>(p_R + (*to - *from));
}

/// One correspondence: p_i in image i and p_j in image j, for p_i^T iF_j p_j = 0.
template <Scalar S = double>
struct Correspondence {
  Vec2<S> p_i{Vec2<S>::Zero()};
  Vec2<S> p_j{Vec2<S>::Zero()};
};

/// A fundamental matrix estimate with its quality.
template <Scalar S = double>
struct FundamentalEstimate {
  Mat3<S> F{Mat3<S>::Zero()};  ///< iF_j, unit Frobenius norm, rank 2
  std::size_t inliers{0};      ///< correspondences used (all of them for the plain 8-point fit)
  S rms_sampson{0};            ///< RMS Sampson distance of those correspondences (pixels)
  /// Smallest over second-smallest eigenvalue of the normalised design's normal matrix: near 1
  /// means the data do not fix F (a degenerate configuration), near 0 a well-posed fit.
  S null_ratio{0};
  std::size_t iterations{0};  ///< RANSAC samples drawn (0 for the plain fit)
};

namespace detail {

// Hartley normalisation of one image's points: T p has centroid 0 and mean distance sqrt(2).
template <Scalar S, class Get>
bool hartley_normalisation(std::size_t n, Get get, Mat3<S>& T) noexcept {
  Vec2<S> c = Vec2<S>::Zero();
  for (std::size_t k = 0; k < n; ++k) c += get(k);
  c /= S(static_cast<double>(n));
  S mean = S(0);
  for (std::size_t k = 0; k < n; ++k) mean += (get(k) - c).norm();
  mean /= S(static_cast<double>(n));
  if (!(mean > S(0)) || !(mean < S(std::numeric_limits<double>::max()))) return false;  // NaN fails too
  using std::sqrt;
  const S s = sqrt(S(2)) / mean;
  T << s, S(0), -s * c.x(), S(0), s, -s * c.y(), S(0), S(0), S(1);
  return true;
}

// The normalised 8-point fit over the correspondences data[index(k)], k < n.
template <Scalar S, class Index>
Result<FundamentalEstimate<S>> eight_point(std::span<const Correspondence<S>> data, std::size_t n,
                                           Index index) noexcept {
  if (n < 8) return fail(Errc::kInsufficientData, "fundamental_8point: needs at least 8 correspondences");
  Mat3<S> Ti, Tj;
  if (!hartley_normalisation<S>(
          n, [&](std::size_t k) { return data[index(k)].p_i; }, Ti) ||
      !hartley_normalisation<S>(
          n, [&](std::size_t k) { return data[index(k)].p_j; }, Tj))
    return fail(Errc::kDegenerate, "fundamental_8point: coincident or non-finite points");
  // Normal matrix M = sum a a^T of the rows a = kron(x_i, x_j) of the design (row-major f).
  Eigen::Matrix<S, 9, 9> M = Eigen::Matrix<S, 9, 9>::Zero();
  for (std::size_t k = 0; k < n; ++k) {
    const Correspondence<S>& c = data[index(k)];
    const Vec3<S> xi = Ti * c.p_i.homogeneous();
    const Vec3<S> xj = Tj * c.p_j.homogeneous();
    Eigen::Matrix<S, 9, 1> a;
    for (int r = 0; r < 3; ++r)
      for (int q = 0; q < 3; ++q) a(3 * r + q) = xi(r) * xj(q);
    M.template selfadjointView<Eigen::Lower>().rankUpdate(a);
  }
  M = M.template selfadjointView<Eigen::Lower>();
  if (!M.allFinite()) return fail(Errc::kNotFinite, "fundamental_8point: non-finite correspondences");
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<S, 9, 9>> eig(M);
  if (eig.info() != Eigen::Success)
    return fail(Errc::kNotConverged, "fundamental_8point: eigen solver failed");
  const auto& ev = eig.eigenvalues();  // increasing
  using std::abs;
  const S scale = abs(ev(8)) + std::numeric_limits<S>::min();
  if (!(abs(ev(1)) > S(1e-12) * scale))
    return fail(Errc::kDegenerate, "fundamental_8point: the correspondences do not fix F (degenerate)");
  Mat3<S> Fn;
  for (int r = 0; r < 3; ++r)
    for (int q = 0; q < 3; ++q) Fn(r, q) = eig.eigenvectors()(3 * r + q, 0);
  // Rank 2: the closest rank-2 matrix in the Frobenius norm.
  const Eigen::JacobiSVD<Mat3<S>> svd(Fn, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Vec3<S> sv = svd.singularValues();
  sv(2) = S(0);
  Fn = svd.matrixU() * sv.asDiagonal() * svd.matrixV().transpose();
  Mat3<S> F = Ti.transpose() * Fn * Tj;
  const S nf = F.norm();
  if (!(nf > S(0))) return fail(Errc::kDegenerate, "fundamental_8point: zero matrix");
  F /= nf;
  FundamentalEstimate<S> out;
  out.F = F;
  out.inliers = n;
  out.null_ratio = abs(ev(0)) / abs(ev(1));
  S sq = S(0);
  for (std::size_t k = 0; k < n; ++k) {
    const S d = sampson_distance<S>(F, data[index(k)].p_i, data[index(k)].p_j);
    sq += d * d;
  }
  using std::sqrt;
  out.rms_sampson = sqrt(sq / S(static_cast<double>(n)));
  return out;
}

}  // namespace detail

/// The normalised 8-point algorithm (Hartley normalisation, least squares over all n >= 8
/// correspondences, rank 2 enforced by zeroing the smallest singular value), for p_i^T F p_j = 0.
/// Allocation-free. Errors: kInsufficientData (n < 8), kDegenerate (coincident points or a
/// configuration that does not fix F, e.g. all points on one line), kNotFinite.
template <Scalar S>
[[nodiscard]] Result<FundamentalEstimate<S>> fundamental_8point(
    std::span<const Correspondence<S>> data) noexcept {
  return detail::eight_point<S>(data, data.size(), [](std::size_t k) { return k; });
}

/// The RANSAC problem of a fundamental matrix: 8-point samples, Sampson distance residuals, a
/// refit on all inliers (trocar::RansacProblem and RansacRefit).
template <Scalar S = double>
struct FundamentalRansacProblem {
  using Datum = Correspondence<S>;
  using Model = Mat3<S>;
  static constexpr std::size_t kSampleSize = 8;

  [[nodiscard]] Result<Model> fit(std::span<const Datum> sample) const noexcept {
    auto e = fundamental_8point<S>(sample);
    if (!e) return e.error();
    return e->F;
  }
  [[nodiscard]] Result<Model> refit(std::span<const Datum> data, std::span<const std::size_t> inliers,
                                    const Model&) const noexcept {
    auto e = detail::eight_point<S>(data, inliers.size(), [&](std::size_t k) { return inliers[k]; });
    if (!e) return e.error();
    return e->F;
  }
  [[nodiscard]] double residual(const Model& F, const Datum& d) const noexcept {
    return static_cast<double>(sampson_distance<S>(F, d.p_i, d.p_j));
  }
};

/// Robust fundamental matrix: the 8-point problem inside trocar::ransac with the Sampson distance
/// (opt.threshold in pixels), refit on the inliers; quality (inliers, RMS Sampson distance, the null
/// ratio of the final fit, iterations) reported. Allocates only to grow `ws`. Errors: those of
/// ransac() and of the final fit.
template <Scalar S>
[[nodiscard]] Result<FundamentalEstimate<S>> estimate_fundamental(std::span<const Correspondence<S>> data,
                                                                  const RansacOptions& opt, Rng& rng,
                                                                  RansacWorkspace& ws) noexcept {
  const FundamentalRansacProblem<S> problem;
  auto r = ransac(problem, data, opt, rng, ws);
  if (!r) return r.error();
  // Further local optimisation (RANSAC's own refit stops after three passes): refit on the
  // inliers while the truncated quadratic cost falls.
  Mat3<S> F = r->model;
  double sq = 0.0;
  std::size_t count = trocar::detail::ransac_collect(problem, F, data, opt.threshold, ws, sq);
  const auto cost = [&](std::size_t c, double s2) {
    return trocar::detail::ransac_msac(c, s2, data.size(), opt.threshold);
  };
  for (int pass = 0; pass < 10; ++pass) {
    auto e = detail::eight_point<S>(data, ws.inliers.size(), [&](std::size_t k) { return ws.inliers[k]; });
    if (!e) break;
    double sq_new = 0.0;
    const std::size_t c_new = trocar::detail::ransac_score(problem, e->F, data, opt.threshold, sq_new);
    if (!(cost(c_new, sq_new) < cost(count, sq) * (1.0 - 1e-9))) break;
    F = e->F;
    count = trocar::detail::ransac_collect(problem, F, data, opt.threshold, ws, sq);
  }
  auto e = detail::eight_point<S>(data, ws.inliers.size(), [&](std::size_t k) { return ws.inliers[k]; });
  if (!e) return e.error();
  FundamentalEstimate<S> out = *e;  // the conditioning of the fit on the final inliers
  out.F = F / F.norm();
  out.inliers = count;
  out.rms_sampson = count > 0 ? S(std::sqrt(sq / static_cast<double>(count))) : S(0);
  out.iterations = r->iterations;
  return out;
}

}  // namespace trocar::geometry
