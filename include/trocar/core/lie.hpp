// Small Lie-group helpers on Eigen, for float, double and ceres::Jet: skew, SO(3) and SE(3)
// exp/log, frame conventions. No paper. Frames: T_a_b maps points of frame b into frame a
// (p_a = T_a_b * p_b); T_a_c = T_a_b * T_b_c. A twist is (v, w), linear part first (as Sophus).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>

#include "trocar/core/types.hpp"

namespace trocar {

/// The library's one rigid-transform type: T_a_b maps points of frame b into frame a.
template <Scalar S>
using Pose3 = Eigen::Transform<S, 3, Eigen::Isometry>;
using Pose3d = Pose3<double>;
using Pose3f = Pose3<float>;

/// The skew-symmetric matrix [w]x with [w]x v = w x v.
template <class Derived>
[[nodiscard]] Eigen::Matrix<typename Derived::Scalar, 3, 3> skew(
    const Eigen::MatrixBase<Derived>& w) noexcept {
  using S = typename Derived::Scalar;
  Eigen::Matrix<S, 3, 3> m;
  m << S(0), -w(2), w(1), w(2), S(0), -w(0), -w(1), w(0), S(0);
  return m;
}

/// The vector w of a skew-symmetric matrix (the antisymmetric part of a general one).
template <class Derived>
[[nodiscard]] Eigen::Matrix<typename Derived::Scalar, 3, 1> vee(
    const Eigen::MatrixBase<Derived>& m) noexcept {
  using S = typename Derived::Scalar;
  return Eigen::Matrix<S, 3, 1>(m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)) * S(0.5);
}

namespace so3 {

// Every function below is written for ceres::Jet as well as float and double: math on S is
// called unqualified after `using std::...` (argument-dependent lookup finds ceres::sin), the
// small-angle branches test theta^2 (sqrt has no derivative at 0) and use Taylor series whose
// derivatives match the closed form's to rounding, and no branch computes 1 - cos or
// theta - sin theta where they cancel.

/// Rotation matrix exp([w]x) (Rodrigues), accurate near w = 0.
template <Scalar S>
[[nodiscard]] Mat3<S> exp(const Vec3<S>& w) noexcept {
  using std::sin;
  using std::sqrt;
  const S theta2 = w.squaredNorm();
  const Mat3<S> W = skew(w);
  S a;
  S b;
  if (theta2 < S(1e-8)) {  // theta < 1e-4: the dropped terms are below theta^4 / 120
    a = S(1) - theta2 / S(6);
    b = S(0.5) - theta2 / S(24);
  } else {
    const S theta = sqrt(theta2);
    const S s = sin(theta / S(2));
    a = sin(theta) / theta;
    b = S(2) * s * s / theta2;  // (1 - cos theta) / theta^2 without the cancellation
  }
  return Mat3<S>::Identity() + a * W + b * W * W;
}

/// Rotation vector w with exp(w) = R, |w| in [0, pi]. R must be a rotation matrix.
template <Scalar S>
[[nodiscard]] Vec3<S> log(const Mat3<S>& R) noexcept {
  using std::atan2;
  using std::sqrt;
  // The quaternion route is stable at every angle, including theta near pi.
  Eigen::Quaternion<S> q(R);
  q.normalize();
  if (q.w() < S(0)) q.coeffs() = -q.coeffs();
  const Vec3<S> v = q.vec();
  const S sin2 = v.squaredNorm();
  const S c = q.w();
  if (sin2 < S(1e-16)) {
    // sin(theta / 2) < 1e-8: 2 atan2(s, c) / s = 2 / c - 2 s^2 / (3 c^3) + O(s^4).
    return v * (S(2) / c - S(2) * sin2 / (S(3) * c * c * c));
  }
  const S sin_half = sqrt(sin2);
  const S theta = S(2) * atan2(sin_half, c);
  return v * (theta / sin_half);
}

/// Left Jacobian V(w) of SO(3): the map from a twist's linear part to the translation of exp.
template <Scalar S>
[[nodiscard]] Mat3<S> left_jacobian(const Vec3<S>& w) noexcept {
  using std::sin;
  using std::sqrt;
  const S theta2 = w.squaredNorm();
  const Mat3<S> W = skew(w);
  S b;
  S c;
  if (theta2 < S(1e-2)) {  // theta < 0.1: series to theta^8, truncation below 1e-19
    const S t4 = theta2 * theta2;
    b = S(0.5) - theta2 / S(24) + t4 / S(720) - t4 * theta2 / S(40320) + t4 * t4 / S(3628800);
    c = S(1) / S(6) - theta2 / S(120) + t4 / S(5040) - t4 * theta2 / S(362880) + t4 * t4 / S(39916800);
  } else {
    const S theta = sqrt(theta2);
    const S s = sin(theta / S(2));
    b = S(2) * s * s / theta2;
    c = (theta - sin(theta)) / (theta2 * theta);
  }
  return Mat3<S>::Identity() + b * W + c * W * W;
}

/// Inverse of left_jacobian(w).
template <Scalar S>
[[nodiscard]] Mat3<S> left_jacobian_inverse(const Vec3<S>& w) noexcept {
  using std::cos;
  using std::sin;
  using std::sqrt;
  const S theta2 = w.squaredNorm();
  const Mat3<S> W = skew(w);
  S e;
  if (theta2 < S(1e-2)) {  // (1 - (theta/2) cot(theta/2)) / theta^2, series to theta^8
    const S t4 = theta2 * theta2;
    e = S(1) / S(12) + theta2 / S(720) + t4 / S(30240) + t4 * theta2 / S(1209600) + t4 * t4 / S(47900160);
  } else {
    const S theta = sqrt(theta2);
    const S half = theta / S(2);
    e = (S(1) - half * cos(half) / sin(half)) / theta2;
  }
  return Mat3<S>::Identity() - S(0.5) * W + e * W * W;
}

/// Geodesic angle between two rotations, in radians.
template <Scalar S>
[[nodiscard]] S angle_between(const Mat3<S>& Ra, const Mat3<S>& Rb) noexcept {
  return log<S>(Ra.transpose() * Rb).norm();
}

}  // namespace so3

namespace se3 {

/// exp of a twist xi = (v, w): rotation exp(w), translation V(w) v.
template <Scalar S>
[[nodiscard]] Pose3<S> exp(const Vec6<S>& xi) noexcept {
  const Vec3<S> v = xi.template head<3>();
  const Vec3<S> w = xi.template tail<3>();
  Pose3<S> T = Pose3<S>::Identity();
  T.linear() = so3::exp<S>(w);
  T.translation() = so3::left_jacobian<S>(w) * v;
  return T;
}

/// Twist (v, w) with exp(xi) = T.
template <Scalar S>
[[nodiscard]] Vec6<S> log(const Pose3<S>& T) noexcept {
  const Vec3<S> w = so3::log<S>(T.linear());
  Vec6<S> xi;
  xi.template head<3>() = so3::left_jacobian_inverse<S>(w) * T.translation();
  xi.template tail<3>() = w;
  return xi;
}

/// A pose from a rotation and a translation.
template <Scalar S>
[[nodiscard]] Pose3<S> make_pose(const Mat3<S>& R, const Vec3<S>& t) noexcept {
  Pose3<S> T = Pose3<S>::Identity();
  T.linear() = R;
  T.translation() = t;
  return T;
}

/// The 6x6 adjoint of T, mapping twists (v, w) expressed in frame b to frame a for T = T_a_b.
template <Scalar S>
[[nodiscard]] Mat6<S> adjoint(const Pose3<S>& T) noexcept {
  Mat6<S> A = Mat6<S>::Zero();
  const Mat3<S> R = T.linear();
  A.template topLeftCorner<3, 3>() = R;
  A.template topRightCorner<3, 3>() = skew(T.translation()) * R;
  A.template bottomRightCorner<3, 3>() = R;
  return A;
}

/// Project a near-rotation part back onto SO(3) (e.g. after many compositions in float).
template <Scalar S>
[[nodiscard]] Pose3<S> orthonormalize(const Pose3<S>& T) noexcept {
  Eigen::Quaternion<S> q(Mat3<S>(T.linear()));
  q.normalize();
  return make_pose<S>(q.toRotationMatrix(), T.translation());
}

}  // namespace se3

}  // namespace trocar
