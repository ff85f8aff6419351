// The laparoscope interaction matrix of Krupa 2003 (Appendix, eq. (12)-(17)): how the image
// (u_p, v_p) of the laser spot moves with the instrument's rotation (omega_x, omega_y) about the
// incision point and the rate of d = d0 + d2, and its reduced 2x2 part J_omega (eq. (6)).
#pragma once

#include <cmath>
#include <type_traits>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::control {

// Frames: R_L at the instrument tip O_L, z_L along the tool axis pointing from the incision point
// O_Q towards the organ, so that P = O_Q + d z_L; R_C the camera frame (x right, y down, z
// forward). R_CL maps R_L coordinates to R_C coordinates (T_C_L's rotation); the paper's name is
// kept here, and in DESIGN.md's frame naming (T_a_b maps b into a) it is R_cam_tool, the rotation
// of T_cam_tool, e.g. (T_world_cam.inverse() * T_world_tool).linear(). (omega_x, omega_y)
// is the instrument's angular velocity relative to the (motionless) incision point and camera,
// expressed in R_L, so that R_CL(t + dt) = R_CL(t) exp([omega]x dt). Then (eq. (14))
//     dP/dt (in R_C) = R_CL (d omega_y, -d omega_x, d_dot)^T
// and, with z_p [u_p v_p 1]^T = A P (eq. (15)),
//     J_S = (1 / z_p) ([a1; a2] R_CL - (u_p, v_p)^T r3) [[0, d, 0], [-d, 0, 0], [0, 0, 1]]   (eq. (17))
// with a1, a2 the first two rows of A and r3 the third row of R_CL.

/// J_S of eq. (17), mapping (omega_x, omega_y, d_dot) to (u_p_dot, v_p_dot) in px/s.
/// A: camera matrix (upper triangular, last row (0, 0, 1) within 1e-9, 1e-4 in float); R_CL: rotation
/// instrument -> camera (the paper's R_CL; R_cam_tool in DESIGN.md's naming, T_cam_tool.linear()); d:
/// distance from the incision point to the spot P (m); z_p: depth of P in the camera frame (m, > 0); p: the
/// image (u_p, v_p) of P (px). kInvalidArgument for an A whose last row is not (0, 0, 1), a non-rotation R_CL
/// or z_p <= 0; kNotFinite for non-finite input. noexcept.
template <Scalar S>
[[nodiscard]] Result<Eigen::Matrix<S, 2, 3>> laparoscope_interaction(const Mat3<S>& A, const Mat3<S>& R_CL,
                                                                     S d, S z_p, const Vec2<S>& p) noexcept {
  if (!A.allFinite() || !R_CL.allFinite() || !std::isfinite(d) || !std::isfinite(z_p) || !p.allFinite())
    return fail(Errc::kNotFinite, "laparoscope_interaction: non-finite input");
  const S tol = std::is_same_v<S, float> ? S(1e-4) : S(1e-9);
  if (!(std::abs(A(2, 0)) <= tol) || !(std::abs(A(2, 1)) <= tol) || !(std::abs(A(2, 2) - S(1)) <= tol))
    return fail(Errc::kInvalidArgument, "laparoscope_interaction: A's last row must be (0, 0, 1)");
  if (!((R_CL.transpose() * R_CL - Mat3<S>::Identity()).cwiseAbs().maxCoeff() <= tol) ||
      !(R_CL.determinant() > S(0)))
    return fail(Errc::kInvalidArgument, "laparoscope_interaction: R_CL is not a rotation");
  if (!(z_p > S(0))) return fail(Errc::kInvalidArgument, "laparoscope_interaction: z_p must be positive");
  if (!(d >= S(0))) return fail(Errc::kInvalidArgument, "laparoscope_interaction: d must be >= 0");
  // B = [a1; a2] R_CL - p r3 (2x3), then J_S = B M / z_p with M = [[0, d, 0], [-d, 0, 0], [0, 0, 1]].
  const Eigen::Matrix<S, 2, 3> B = A.template topRows<2>() * R_CL - p * R_CL.row(2);
  Eigen::Matrix<S, 2, 3> J;
  J.col(0) = -d * B.col(1);
  J.col(1) = d * B.col(0);
  J.col(2) = B.col(2);
  J /= z_p;
  if (!J.allFinite()) return fail(Errc::kNotFinite, "laparoscope_interaction: overflow");
  return J;
}

/// J_omega = J_2x2 of eq. (6): the first two columns of J_S, mapping (omega_x, omega_y) to the
/// image velocity of the spot at constant d. Same arguments and errors as laparoscope_interaction.
template <Scalar S>
[[nodiscard]] Result<Mat2<S>> laparoscope_rotation_jacobian(const Mat3<S>& A, const Mat3<S>& R_CL, S d, S z_p,
                                                            const Vec2<S>& p) noexcept {
  auto J = laparoscope_interaction<S>(A, R_CL, d, z_p, p);
  if (!J) return J.error();
  return Mat2<S>(J->template leftCols<2>());
}

}  // namespace trocar::control
