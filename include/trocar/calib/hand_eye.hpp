// Hand-eye calibration AX = XB from lists of robot and camera poses: Tsai–Lenz, Park–Martin,
// Daniilidis dual quaternion (Agustinos 2014 §II.B, Gras 2016 eq. (2)), and the linear AX = YB form
// on the stations themselves. Eye-in-hand and eye-to-hand inputs are distinct types.
#pragma once

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <numbers>
#include <span>
#include <vector>

#include "trocar/core/lie.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/geometry/registration.hpp"

namespace trocar::calib {

/// Camera on the flange, target fixed in the base. Solves T_flange_cam (and T_base_target).
template <Scalar S>
struct EyeInHandSamples {
  std::span<const Pose3<S>> T_base_flange;  ///< robot readings, one per station
  std::span<const Pose3<S>> T_cam_target;   ///< target poses seen by the camera, same stations
};

/// Camera fixed in the base's world, target on the flange. Solves T_base_cam (and T_flange_target).
template <Scalar S>
struct EyeToHandSamples {
  std::span<const Pose3<S>> T_base_flange;  ///< robot readings, one per station
  std::span<const Pose3<S>> T_cam_target;   ///< target poses seen by the fixed camera, same stations
};

enum class HandEyeMethod : std::uint8_t {
  kTsai,        ///< Tsai–Lenz: Gibbs vector of R_X by linear least squares, then translation
  kPark,        ///< Park–Martin: R_X from the log-rotation correspondences (SVD), then translation
  kDaniilidis,  ///< Daniilidis: rotation and translation together from dual quaternions (8x8 null space)
  kLinearAXYB,  ///< R_X and R_Y from the 18-D null space of R_G R_X = R_Y R_Hᵀ, then t_X, t_Y
};

/// Which station pairs become motions (A_ij, B_ij).
enum class MotionSelection : std::uint8_t {
  kAuto,         ///< all pairs up to max_all_pairs_stations stations, sampled above
  kConsecutive,  ///< (i, i+1)
  kAllPairs,     ///< every (i, j), i < j: N(N-1)/2 motions
  kSampled,      ///< consecutive plus motions_per_station seeded random partners per station
};

/// Settings of calibrate_hand_eye.
struct HandEyeOptions {
  HandEyeMethod method{HandEyeMethod::kPark};
  MotionSelection selection{MotionSelection::kAuto};
  std::size_t max_all_pairs_stations{40};                     ///< kAuto: all pairs up to this many stations
  std::size_t motions_per_station{4};                         ///< kSampled: random partners per station, >= 1
  std::uint64_t seed{1};                                      ///< kSampled: seed of the partner choice
  double min_motion_angle{0.5 * std::numbers::pi / 180.0};    ///< motions rotating less: dropped, rad
  double max_motion_angle{175.0 * std::numbers::pi / 180.0};  ///< motions rotating more: dropped, rad
  double min_axis_spread{1.0 * std::numbers::pi / 180.0};     ///< below: kDegenerate, rad
};

/// How well the motions determine X and how well X explains them.
template <Scalar S>
struct HandEyeQuality {
  S rotation_rms{S(0)};     ///< RMS angle of (A X)⁻¹ X B over the motions used, rad
  S translation_rms{S(0)};  ///< RMS norm of the translation of A X - X B over the motions used, m
  S axis_spread{S(0)};      ///< spread of the motion axes (angle between two axes for a pair), rad
  std::size_t stations{0};
  std::size_t motions{0};  ///< motions used (after dropping too small and near-180° ones)
  std::size_t dropped_small{0};
  std::size_t dropped_near_pi{0};
};

template <Scalar S>
struct EyeInHandCalibration {
  Pose3<S> T_flange_cam = Pose3<S>::Identity();
  Pose3<S> T_base_target = Pose3<S>::Identity();  ///< mean of T_base_flange X T_cam_target
  HandEyeQuality<S> quality;
};

template <Scalar S>
struct EyeToHandCalibration {
  Pose3<S> T_base_cam = Pose3<S>::Identity();
  Pose3<S> T_flange_target = Pose3<S>::Identity();  ///< mean of T_base_flange⁻¹ X T_cam_target
  HandEyeQuality<S> quality;
};

namespace detail {

/// One motion from station i to j: A X = X B with A = G_j⁻¹ G_i and B = H_j H_i⁻¹.
template <Scalar S>
struct Motion {
  Mat3<S> RA, RB;
  Vec3<S> tA, tB;
  Vec3<S> wA, wB;  // rotation vectors
};

/// Stations (G_i, H_i) with G_i X H_i = Y: eye-in-hand G = T_base_flange, eye-to-hand G = T_flange_base.
template <Scalar S>
struct Stations {
  using scalar_type = S;
  std::vector<Pose3<S>> G;
  std::span<const Pose3<S>> H;
};

template <Scalar S>
[[nodiscard]] Stations<S> make_stations(const EyeInHandSamples<S>& in) {
  return Stations<S>{std::vector<Pose3<S>>(in.T_base_flange.begin(), in.T_base_flange.end()),
                     in.T_cam_target};
}

template <Scalar S>
[[nodiscard]] Stations<S> make_stations(const EyeToHandSamples<S>& in) {
  Stations<S> st{{}, in.T_cam_target};
  st.G.reserve(in.T_base_flange.size());
  for (const Pose3<S>& T : in.T_base_flange) st.G.push_back(T.inverse());
  return st;
}

inline std::uint64_t splitmix64(std::uint64_t& state) noexcept {
  std::uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

/// Spread of unit axes: with λ2 the middle eigenvalue of the mean of a aᵀ, 2 asin(sqrt(λ2)),
/// which is the angle between the axes for two of them and 0 when all are parallel.
template <Scalar S>
[[nodiscard]] S axis_spread(const std::vector<Motion<S>>& motions) noexcept {
  Mat3<S> M = Mat3<S>::Zero();
  for (const Motion<S>& m : motions) {
    const Vec3<S> a = m.wA.normalized();
    M += a * a.transpose();
  }
  M /= static_cast<S>(motions.size());
  const Vec3<S> ev = Eigen::SelfAdjointEigenSolver<Mat3<S>>(M, Eigen::EigenvaluesOnly).eigenvalues();
  const S l2 = std::clamp(ev(1), S(0), S(0.5));
  return S(2) * std::asin(std::sqrt(l2));
}

template <Scalar S>
[[nodiscard]] Result<std::vector<Motion<S>>> make_motions(const Stations<S>& st, const HandEyeOptions& o,
                                                          HandEyeQuality<S>& q) {
  const std::size_t n = st.G.size();
  MotionSelection sel = o.selection;
  if (sel == MotionSelection::kAuto)
    sel = n <= o.max_all_pairs_stations ? MotionSelection::kAllPairs : MotionSelection::kSampled;
  std::vector<Motion<S>> out;
  auto add = [&](std::size_t i, std::size_t j) {
    const Pose3<S> A = st.G[j].inverse() * st.G[i];
    const Pose3<S> B = st.H[j] * st.H[i].inverse();
    Motion<S> m{A.linear(), B.linear(), A.translation(), B.translation(), {}, {}};
    m.wA = so3::log<S>(m.RA);
    m.wB = so3::log<S>(m.RB);
    const S angle = m.wA.norm();
    if (angle < S(o.min_motion_angle)) {
      ++q.dropped_small;
    } else if (angle > S(o.max_motion_angle) || m.wB.norm() > S(o.max_motion_angle)) {
      ++q.dropped_near_pi;
    } else {
      out.push_back(m);
    }
  };
  if (sel == MotionSelection::kConsecutive) {
    out.reserve(n - 1);
    for (std::size_t i = 0; i + 1 < n; ++i) add(i, i + 1);
  } else if (sel == MotionSelection::kAllPairs) {
    out.reserve(n * (n - 1) / 2);
    for (std::size_t i = 0; i < n; ++i)
      for (std::size_t j = i + 1; j < n; ++j) add(i, j);
  } else {
    if (o.motions_per_station < 1)
      return fail(Errc::kInvalidArgument, "calibrate_hand_eye: motions_per_station < 1");
    out.reserve(n * (o.motions_per_station + 1));
    std::uint64_t state = o.seed;
    for (std::size_t i = 0; i + 1 < n; ++i) add(i, i + 1);
    for (std::size_t i = 0; i < n; ++i)
      for (std::size_t k = 0; k < o.motions_per_station; ++k) {
        std::size_t j = static_cast<std::size_t>(splitmix64(state) % (n - 1));
        if (j >= i) ++j;
        add(i, j);
      }
  }
  q.motions = out.size();
  if (out.size() < 2)
    return fail(Errc::kInsufficientData,
                "calibrate_hand_eye: fewer than two usable motions (too small or near 180°)");
  q.axis_spread = axis_spread(out);
  if (!(q.axis_spread >= S(o.min_axis_spread)))
    return fail(Errc::kDegenerate,
                "calibrate_hand_eye: motion rotation axes (nearly) parallel; see axis_spread");
  return out;
}

/// t_X (with t_Y) by least squares over the stations, R_G t_X - t_Y = -(t_G + R_G R_X t_H): each
/// measurement enters once, where motion pairs would reuse (and correlate) it.
template <Scalar S>
[[nodiscard]] Result<Pose3<S>> station_translation(const Stations<S>& st, const Mat3<S>& RX) noexcept {
  Mat6<S> A = Mat6<S>::Zero();
  Vec6<S> b = Vec6<S>::Zero();
  for (std::size_t i = 0; i < st.G.size(); ++i) {
    Eigen::Matrix<S, 3, 6> J;
    J.template leftCols<3>() = st.G[i].linear();
    J.template rightCols<3>() = -Mat3<S>::Identity();
    const Vec3<S> rhs = -(st.G[i].translation() + st.G[i].linear() * RX * st.H[i].translation());
    A += J.transpose() * J;
    b += J.transpose() * rhs;
  }
  const Eigen::SelfAdjointEigenSolver<Mat6<S>> e6(A);
  if (!(e6.eigenvalues()(0) > S(1e-12) * e6.eigenvalues()(5)))
    return fail(Errc::kSingular, "calibrate_hand_eye: translation is not determined");
  const Vec6<S> x = e6.eigenvectors() * (e6.eigenvectors().transpose() * b).cwiseQuotient(e6.eigenvalues());
  return se3::make_pose<S>(RX, Vec3<S>(x.template head<3>()));
}

/// t_X by least squares over (R_A - I) t_X = R_X t_B - t_A.
template <Scalar S>
[[nodiscard]] Result<Vec3<S>> solve_translation(const std::vector<Motion<S>>& ms,
                                                const Mat3<S>& RX) noexcept {
  Mat3<S> N = Mat3<S>::Zero();
  Vec3<S> b = Vec3<S>::Zero();
  for (const Motion<S>& m : ms) {
    const Mat3<S> C = m.RA - Mat3<S>::Identity();
    N += C.transpose() * C;
    b += C.transpose() * (RX * m.tB - m.tA);
  }
  const Eigen::SelfAdjointEigenSolver<Mat3<S>> eig(N);
  const Vec3<S> ev = eig.eigenvalues();
  if (!(ev(0) > S(1e-12) * ev(2)))
    return fail(Errc::kSingular, "calibrate_hand_eye: translation is not determined");
  return Vec3<S>(eig.eigenvectors() * (eig.eigenvectors().transpose() * b).cwiseQuotient(ev));
}

template <Scalar S>
[[nodiscard]] Result<Mat3<S>> rotation_park(const std::vector<Motion<S>>& ms) noexcept {
  Mat3<S> M = Mat3<S>::Zero();
  for (const Motion<S>& m : ms) M += m.wA * m.wB.transpose();  // wA = R_X wB
  return geometry::project_to_rotation<S>(M);
}

template <Scalar S>
[[nodiscard]] Result<Mat3<S>> rotation_tsai(const std::vector<Motion<S>>& ms) noexcept {
  // With a = 2 sin(θ/2) n_A, b = 2 sin(θ/2) n_B and a = R_X b, the Gibbs vector g of R_X
  // (tan(φ/2) n_X) satisfies [a + b]x g = b - a (Tsai–Lenz, modified Rodrigues form).
  Mat3<S> N = Mat3<S>::Zero();
  Vec3<S> r = Vec3<S>::Zero();
  for (const Motion<S>& m : ms) {
    const S ta = m.wA.norm(), tb = m.wB.norm();
    const Vec3<S> a = m.wA * (S(2) * std::sin(ta / S(2)) / ta);
    const Vec3<S> b = m.wB * (S(2) * std::sin(tb / S(2)) / tb);
    const Mat3<S> K = skew(Vec3<S>(a + b));
    N += K.transpose() * K;
    r += K.transpose() * (b - a);
  }
  const Eigen::SelfAdjointEigenSolver<Mat3<S>> eig(N);
  const Vec3<S> ev = eig.eigenvalues();
  if (!(ev(0) > S(1e-12) * ev(2)))
    return fail(Errc::kSingular, "calibrate_hand_eye: Tsai system is singular");
  const Vec3<S> g = eig.eigenvectors() * (eig.eigenvectors().transpose() * r).cwiseQuotient(ev);
  if (!(g.norm() < S(1e6)))
    return fail(Errc::kDegenerate, "calibrate_hand_eye: Tsai cannot represent an X rotated by 180°");
  Eigen::Quaternion<S> q(S(1), g(0), g(1), g(2));
  q.normalize();
  return Mat3<S>(q.toRotationMatrix());
}

/// Rotation and translation from the Daniilidis 6x8 blocks, accumulated as an 8x8 normal matrix.
template <Scalar S>
[[nodiscard]] Result<Pose3<S>> solve_daniilidis(const std::vector<Motion<S>>& ms) noexcept {
  using Mat8 = Eigen::Matrix<S, 8, 8>;
  using Vec8 = Eigen::Matrix<S, 8, 1>;
  Mat8 N = Mat8::Zero();
  for (const Motion<S>& m : ms) {
    Eigen::Quaternion<S> ra(m.RA), rb(m.RB);
    if (ra.w() < S(0)) ra.coeffs() = -ra.coeffs();
    if (rb.w() < S(0)) rb.coeffs() = -rb.coeffs();
    // dual parts d = 1/2 (0, t) r
    const Eigen::Quaternion<S> da = Eigen::Quaternion<S>(S(0), m.tA(0), m.tA(1), m.tA(2)) * ra;
    const Eigen::Quaternion<S> db = Eigen::Quaternion<S>(S(0), m.tB(0), m.tB(1), m.tB(2)) * rb;
    const Vec3<S> av = ra.vec(), bv = rb.vec(), adv = da.vec() * S(0.5), bdv = db.vec() * S(0.5);
    Eigen::Matrix<S, 6, 8> T = Eigen::Matrix<S, 6, 8>::Zero();
    // unknown ordering (q_w, q_v, q'_w, q'_v)
    T.template block<3, 1>(0, 0) = av - bv;
    T.template block<3, 3>(0, 1) = skew(Vec3<S>(av + bv));
    T.template block<3, 1>(3, 0) = adv - bdv;
    T.template block<3, 3>(3, 1) = skew(Vec3<S>(adv + bdv));
    T.template block<3, 1>(3, 4) = av - bv;
    T.template block<3, 3>(3, 5) = skew(Vec3<S>(av + bv));
    N += T.transpose() * T;
  }
  const Eigen::SelfAdjointEigenSolver<Mat8> eig(N);
  const auto ev = eig.eigenvalues();
  if (!(ev(2) > S(1e-12) * ev(7)))
    return fail(Errc::kSingular, "calibrate_hand_eye: Daniilidis null space > 2");
  const Vec8 v1 = eig.eigenvectors().col(0), v2 = eig.eigenvectors().col(1);
  const Vec4<S> u1 = v1.template head<4>(), w1 = v1.template tail<4>();
  const Vec4<S> u2 = v2.template head<4>(), w2 = v2.template tail<4>();
  // q = l1 v1 + l2 v2 with q_real · q_dual = 0, a quadratic form lᵀ Q l = 0, and |q_real| = 1.
  // In the eigenbasis of Q (μ1 <= μ2) the zero set is l ∝ sqrt(μ2) e1 ± sqrt(-μ1) e2.
  Mat2<S> Q;
  Q << u1.dot(w1), S(0.5) * (u1.dot(w2) + u2.dot(w1)), S(0.5) * (u1.dot(w2) + u2.dot(w1)), u2.dot(w2);
  Mat2<S> P;
  P << u1.dot(u1), u1.dot(u2), u1.dot(u2), u2.dot(u2);
  const Eigen::SelfAdjointEigenSolver<Mat2<S>> eq(Q);
  const S m1 = eq.eigenvalues()(0), m2 = eq.eigenvalues()(1);
  const Vec2<S> e1 = eq.eigenvectors().col(0), e2 = eq.eigenvectors().col(1);
  Vec2<S> l;
  if (m1 <= S(0) && m2 >= S(0)) {
    const Vec2<S> la = std::sqrt(m2) * e1 + std::sqrt(-m1) * e2;
    const Vec2<S> lb = std::sqrt(m2) * e1 - std::sqrt(-m1) * e2;
    l = la.dot(P * la) / la.squaredNorm() >= lb.dot(P * lb) / lb.squaredNorm() ? la : lb;
  } else {  // noise made Q definite: the direction nearest to the constraint
    l = std::abs(m1) <= std::abs(m2) ? e1 : e2;
  }
  const S nq = l.dot(P * l);
  if (!(nq > S(0))) return fail(Errc::kSingular, "calibrate_hand_eye: Daniilidis real part vanishes");
  const Vec8 qv = (l(0) * v1 + l(1) * v2) / std::sqrt(nq);
  const Eigen::Quaternion<S> qr(qv(0), qv(1), qv(2), qv(3));
  const Eigen::Quaternion<S> qd(qv(4), qv(5), qv(6), qv(7));
  const Eigen::Quaternion<S> tq = qd * qr.conjugate();  // t = 2 q' q*
  Pose3<S> X = Pose3<S>::Identity();
  X.linear() = qr.normalized().toRotationMatrix();
  X.translation() = S(2) * tq.vec() / qr.squaredNorm();
  if (!X.matrix().allFinite())
    return fail(Errc::kNotFinite, "calibrate_hand_eye: Daniilidis gave a non-finite X");
  return X;
}

/// Linear AX = YB on the stations: R_G R_X = R_Y R_Hᵀ (18-D null vector), then t_X, t_Y.
template <Scalar S>
[[nodiscard]] Result<Pose3<S>> solve_axyb(const Stations<S>& st) noexcept {
  using Mat18 = Eigen::Matrix<S, 18, 18>;
  Mat18 N = Mat18::Zero();
  for (std::size_t i = 0; i < st.G.size(); ++i) {
    const Mat3<S> RG = st.G[i].linear(), RH = st.H[i].linear();
    Eigen::Matrix<S, 9, 18> K = Eigen::Matrix<S, 9, 18>::Zero();
    for (int c = 0; c < 3; ++c) K.template block<3, 3>(3 * c, 3 * c) = RG;  // I ⊗ R_G
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) K.template block<3, 3>(3 * r, 9 + 3 * c) = -RH(r, c) * Mat3<S>::Identity();
    N += K.transpose() * K;
  }
  const Eigen::SelfAdjointEigenSolver<Mat18> eig(N);
  if (!(eig.eigenvalues()(1) > S(1e-12) * eig.eigenvalues()(17)))
    return fail(Errc::kSingular, "calibrate_hand_eye: AX=YB rotation null space > 1");
  const Eigen::Matrix<S, 18, 1> v = eig.eigenvectors().col(0);
  Mat3<S> RX = Eigen::Map<const Mat3<S>>(v.data());
  const S det = RX.determinant();
  if (!(std::abs(det) > S(0))) return fail(Errc::kSingular, "calibrate_hand_eye: AX=YB rotation is singular");
  RX = geometry::project_to_rotation<S>(Mat3<S>(RX / std::cbrt(det)));
  return station_translation(st, RX);
}

template <Scalar S>
[[nodiscard]] Result<Pose3<S>> solve_stations(const Stations<S>& st, const HandEyeOptions& o,
                                              HandEyeQuality<S>& q, Pose3<S>& Y) {
  const std::size_t n = st.G.size();
  q.stations = n;
  if (st.H.size() != n)
    return fail(Errc::kInvalidArgument, "calibrate_hand_eye: robot and camera lists differ in size");
  if (n < 3) return fail(Errc::kInsufficientData, "calibrate_hand_eye: fewer than three stations");
  for (std::size_t i = 0; i < n; ++i)
    if (!st.G[i].matrix().allFinite() || !st.H[i].matrix().allFinite())
      return fail(Errc::kNotFinite, "calibrate_hand_eye: non-finite pose");
  auto motions = make_motions(st, o, q);
  if (!motions) return motions.error();
  Pose3<S> X = Pose3<S>::Identity();
  if (o.method == HandEyeMethod::kDaniilidis) {
    auto r = solve_daniilidis(*motions);
    if (!r) return r.error();
    X = *r;
  } else if (o.method == HandEyeMethod::kLinearAXYB) {
    auto r = solve_axyb(st);
    if (!r) return r.error();
    X = *r;
  } else {
    auto R = o.method == HandEyeMethod::kTsai ? rotation_tsai(*motions) : rotation_park(*motions);
    if (!R) return R.error();
    auto t = solve_translation(*motions, *R);
    if (!t) return t.error();
    X = se3::make_pose<S>(*R, *t);
  }
  S sr = S(0), stt = S(0);
  for (const Motion<S>& m : *motions) {
    const Mat3<S> E = (m.RA * X.linear()).transpose() * X.linear() * m.RB;
    sr += so3::log<S>(E).squaredNorm();
    stt += (m.RA * X.translation() + m.tA - X.linear() * m.tB - X.translation()).squaredNorm();
  }
  q.rotation_rms = std::sqrt(sr / static_cast<S>(motions->size()));
  q.translation_rms = std::sqrt(stt / static_cast<S>(motions->size()));
  std::vector<Mat3<S>> Ry(n);
  Vec3<S> ty = Vec3<S>::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    const Pose3<S> Yi = st.G[i] * X * st.H[i];
    Ry[i] = Yi.linear();
    ty += Yi.translation();
  }
  auto mean = geometry::mean_rotation<S>(Ry, 3);
  if (!mean) return mean.error();
  Y = se3::make_pose<S>(mean->R, Vec3<S>(ty / static_cast<S>(n)));
  return X;
}

}  // namespace detail

/// Eye-in-hand AX = XB: X = T_flange_cam, with A_ij = T_base_flange_j⁻¹ T_base_flange_i and
/// B_ij = T_cam_target_j T_cam_target_i⁻¹.
template <Scalar S>
[[nodiscard]] Result<EyeInHandCalibration<S>> calibrate_hand_eye(const EyeInHandSamples<S>& in,
                                                                 const HandEyeOptions& options = {}) {
  const detail::Stations<S> st = detail::make_stations(in);
  EyeInHandCalibration<S> out;
  auto X = detail::solve_stations(st, options, out.quality, out.T_base_target);
  if (!X) return X.error();
  out.T_flange_cam = *X;
  return out;
}

/// Eye-to-hand AX = XB: X = T_base_cam, with A_ij = T_base_flange_j T_base_flange_i⁻¹ and
/// B_ij = T_cam_target_j T_cam_target_i⁻¹.
template <Scalar S>
[[nodiscard]] Result<EyeToHandCalibration<S>> calibrate_hand_eye(const EyeToHandSamples<S>& in,
                                                                 const HandEyeOptions& options = {}) {
  const detail::Stations<S> st = detail::make_stations(in);
  EyeToHandCalibration<S> out;
  auto X = detail::solve_stations(st, options, out.quality, out.T_flange_target);
  if (!X) return X.error();
  out.T_base_cam = *X;
  return out;
}

/// The spread of the rotation axes of the motions that `options` would form, in rad (to report
/// why calibrate_hand_eye returned kDegenerate); fails like it on too few usable motions.
template <class Samples>
[[nodiscard]] auto motion_axis_spread(const Samples& in, const HandEyeOptions& options = {})
    -> Result<typename decltype(detail::make_stations(in))::scalar_type> {
  using S = typename decltype(detail::make_stations(in))::scalar_type;
  HandEyeOptions o = options;
  o.min_axis_spread = 0.0;
  const detail::Stations<S> st = detail::make_stations(in);
  if (st.G.size() != st.H.size() || st.G.size() < 2)
    return fail(Errc::kInsufficientData, "motion_axis_spread: fewer than two stations");
  HandEyeQuality<S> q;
  auto m = detail::make_motions(st, o, q);
  if (!m) return m.error();
  return q.axis_spread;
}

}  // namespace trocar::calib
