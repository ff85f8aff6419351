// The laparoscope interaction matrix J_S of Krupa 2003 eq. (17) (Appendix, eq. (12)-(16)), its
// 2x2 block J_2x2 at constant d (Krupa 2003 eq. (6)), and the paper's J_omega (Krupa 2003 eq. (11)):
// the spot's image velocity per rotation rate with the change of d that the organ surface induces.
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

/// J_2x2 of Krupa 2003 eq. (6): the first two columns of J_S, mapping (omega_x, omega_y) to the
/// image velocity of the spot at constant d (not the paper's J_omega, which adds the organ-induced
/// d_dot: see laparoscope_jacobian_omega). Same arguments and errors as laparoscope_interaction.
template <Scalar S>
[[nodiscard]] Result<Mat2<S>> laparoscope_jacobian_2x2(const Mat3<S>& A, const Mat3<S>& R_CL, S d, S z_p,
                                                       const Vec2<S>& p) noexcept {
  auto J = laparoscope_interaction<S>(A, R_CL, d, z_p, p);
  if (!J) return J.error();
  return Mat2<S>(J->template leftCols<2>());
}

/// The rate of d that the organ induces when the spot P = O_Q + d z_L slides on it: P stays in the
/// tangent plane of normal n at P, n . dP/dt = 0 with dP/dt = R_CL (d omega_y, -d omega_x, d_dot)
/// (eq. (14)), so d_dot = g (omega_x, omega_y)^T with g = d (n_y, -n_x) / n_z, n = R_CL^T n_C in R_L.
/// n_C: the surface normal at P in the camera frame (any length, either sign); min_cos: the
/// smallest |cos| of the angle between the tool axis and n that is accepted (grazing incidence makes
/// d_dot unbounded). kInvalidArgument for d <= 0, a zero normal, a non-rotation R_CL or min_cos
/// outside (0, 1]; kDegenerate for grazing incidence; kNotFinite for non-finite input. noexcept.
template <Scalar S>
[[nodiscard]] Result<Eigen::Matrix<S, 1, 2>> organ_depth_rate(const Mat3<S>& R_CL, S d, const Vec3<S>& n_C,
                                                              S min_cos = S(0.05)) noexcept {
  if (!R_CL.allFinite() || !std::isfinite(d) || !n_C.allFinite() || !std::isfinite(min_cos))
    return fail(Errc::kNotFinite, "organ_depth_rate: non-finite input");
  const S tol = std::is_same_v<S, float> ? S(1e-4) : S(1e-9);
  if (!((R_CL.transpose() * R_CL - Mat3<S>::Identity()).cwiseAbs().maxCoeff() <= tol) ||
      !(R_CL.determinant() > S(0)))
    return fail(Errc::kInvalidArgument, "organ_depth_rate: R_CL is not a rotation");
  if (!(d > S(0))) return fail(Errc::kInvalidArgument, "organ_depth_rate: d must be > 0");
  if (!(min_cos > S(0)) || !(min_cos <= S(1)))
    return fail(Errc::kInvalidArgument, "organ_depth_rate: min_cos must be in (0, 1]");
  const S len = n_C.norm();
  if (!(len > S(0))) return fail(Errc::kInvalidArgument, "organ_depth_rate: the normal is zero");
  const Vec3<S> n = R_CL.transpose() * n_C / len;
  if (!(std::abs(n.z()) >= min_cos))
    return fail(Errc::kDegenerate,
                "organ_depth_rate: grazing incidence (tool axis nearly tangent to the organ)");
  Eigen::Matrix<S, 1, 2> g(d * n.y() / n.z(), -d * n.x() / n.z());
  if (!g.allFinite()) return fail(Errc::kNotFinite, "organ_depth_rate: overflow");
  return g;
}

/// J_omega of Krupa 2003 eq. (11) (identified as eq. (9)): (u_p_dot, v_p_dot) = J_omega (omega_x,
/// omega_y) with the spot on the organ, J_omega = J_2x2 + J_3 g where J_3 is the third column of
/// J_S (eq. (17)) and g the organ_depth_rate. n_C: the organ's normal at P in the camera frame;
/// min_cos as in organ_depth_rate. The errors of laparoscope_interaction and organ_depth_rate, and
/// d = 0 is refused (kInvalidArgument). noexcept.
template <Scalar S>
[[nodiscard]] Result<Mat2<S>> laparoscope_jacobian_omega(const Mat3<S>& A, const Mat3<S>& R_CL, S d, S z_p,
                                                         const Vec2<S>& p, const Vec3<S>& n_C,
                                                         S min_cos = S(0.05)) noexcept {
  const auto g = organ_depth_rate<S>(R_CL, d, n_C, min_cos);
  if (!g) return g.error();
  const auto J = laparoscope_interaction<S>(A, R_CL, d, z_p, p);
  if (!J) return J.error();
  const Mat2<S> Jw = J->template leftCols<2>() + J->col(2) * (*g);
  if (!Jw.allFinite()) return fail(Errc::kNotFinite, "laparoscope_jacobian_omega: overflow");
  return Jw;
}

}  // namespace trocar::control
