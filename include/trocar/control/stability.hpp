// Stability of the laser-spot centring loop for a constant identified Jacobian (Krupa 2003 §IV.C,
// Fig. 12): J_omega of Krupa 2003 eq. (11) on an ellipsoid cavity (eq. (17) plus the depth change the
// organ induces), the eigenvalues of J_omega Jhat_omega^-1, their damping ratio and a map over the image.
#pragma once

#include <algorithm>
#include <cmath>
#include <complex>
#include <span>

#include <Eigen/Geometry>
#include <Eigen/LU>

#include "trocar/control/interaction.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::control {

/// An ellipsoid cavity wall seen from inside, expressed in the camera frame R_C.
template <Scalar S>
struct EllipsoidCavity {
  Vec3<S> centre{S(0), S(0), S(0.05)};           ///< m, camera frame
  Vec3<S> semi_axes{S(0.15), S(0.12), S(0.10)};  ///< m, along the columns of R_cam_organ
  Mat3<S> R_cam_organ{Mat3<S>::Identity()};      ///< orientation of the ellipsoid axes
};

/// The pointing geometry of the stability study: camera matrix A (eq. (15)), incision point O_Q
/// and cavity, all in the camera frame (camera and incision point motionless).
template <Scalar S>
struct PointingRig {
  Mat3<S> A{Mat3<S>::Identity()};                 ///< upper triangular, last row (0, 0, 1)
  Vec3<S> trocar_cam{S(0.05), S(-0.04), S(0.0)};  ///< O_Q in R_C, m
  EllipsoidCavity<S> cavity{};
};

/// Where the tool axis meets the cavity: the spot P, its image, d = |O_Q P| and the unit normal.
template <Scalar S>
struct SpotOnOrgan {
  Vec3<S> p_cam{Vec3<S>::Zero()};  ///< P in R_C, m
  Vec2<S> uv{Vec2<S>::Zero()};     ///< its projection, px
  Vec3<S> normal{Vec3<S>::UnitZ()};
  S d{0};  ///< |O_Q P|, m
};

/// First hit, for t > 0, of the ray o + t dir (dir unit) on the cavity wall, from inside.
/// kNotVisible when the ray misses (o outside and pointing away), kNotFinite for NaN input.
template <Scalar S>
[[nodiscard]] Result<SpotOnOrgan<S>> cavity_hit(const EllipsoidCavity<S>& c, const Vec3<S>& o,
                                                const Vec3<S>& dir) noexcept {
  if (!o.allFinite() || !dir.allFinite() || !c.centre.allFinite() || !c.semi_axes.allFinite())
    return fail(Errc::kNotFinite, "cavity_hit: non-finite input");
  if (!(c.semi_axes.minCoeff() > S(0)))
    return fail(Errc::kInvalidArgument, "cavity_hit: semi-axes must be > 0");
  const Vec3<S> inv = c.semi_axes.cwiseInverse();
  const Vec3<S> ol = (c.R_cam_organ.transpose() * (o - c.centre)).cwiseProduct(inv);
  const Vec3<S> dl = (c.R_cam_organ.transpose() * dir).cwiseProduct(inv);
  const S a = dl.squaredNorm(), b = ol.dot(dl), cc = ol.squaredNorm() - S(1);
  const S disc = b * b - a * cc;
  if (!(a > S(0)) || !(disc >= S(0))) return fail(Errc::kNotVisible, "cavity_hit: the ray misses the cavity");
  const S sq = std::sqrt(disc);
  S t = (-b - sq) / a;
  if (!(t > S(0))) t = (-b + sq) / a;
  if (!(t > S(0))) return fail(Errc::kNotVisible, "cavity_hit: the cavity is behind the ray");
  SpotOnOrgan<S> h;
  h.p_cam = o + t * dir;
  const Vec3<S> pl = c.R_cam_organ.transpose() * (h.p_cam - c.centre);
  h.normal = (c.R_cam_organ * pl.cwiseProduct(inv).cwiseProduct(inv)).normalized();
  return h;
}

/// J_omega of Krupa 2003 eq. (11) on the cavity: the image velocity of the spot per (omega_x,
/// omega_y) of the tool about O_Q (in R_L), with d changing as the axis sweeps the curved wall:
/// d_dot = -d (n . z_dot) / (n . z), z_dot = omega_y x_L - omega_x y_L, substituted in eq. (17).
/// R_cam_tool: the tool frame (z_L the axis). Errors: the axis misses the wall (kNotVisible), P behind
/// the camera or the axis grazing the wall (kDegenerate), and laparoscope_interaction's.
template <Scalar S>
[[nodiscard]] Result<Mat2<S>> organ_pointing_jacobian(const PointingRig<S>& rig, const Mat3<S>& R_cam_tool,
                                                      SpotOnOrgan<S>* spot = nullptr) noexcept {
  const Vec3<S> z = R_cam_tool.col(2);
  auto hit = cavity_hit<S>(rig.cavity, rig.trocar_cam, z);
  if (!hit) return hit.error();
  hit->d = (hit->p_cam - rig.trocar_cam).norm();
  const S zp = hit->p_cam.z();
  if (!(zp > S(1e-6)))
    return fail(Errc::kDegenerate, "organ_pointing_jacobian: the spot is behind the camera");
  const Vec3<S> h = rig.A * hit->p_cam;
  hit->uv = Vec2<S>(h.x() / h.z(), h.y() / h.z());
  const S nz = hit->normal.dot(z);
  if (!(std::abs(nz) > S(1e-6)))
    return fail(Errc::kDegenerate, "organ_pointing_jacobian: the axis grazes the wall");
  auto Js = laparoscope_interaction<S>(rig.A, R_cam_tool, hit->d, zp, hit->uv);
  if (!Js) return Js.error();
  // d(d)/d(omega) = (d (n.y_L) / (n.z), -d (n.x_L) / (n.z)).
  const Vec2<S> dd(hit->d * hit->normal.dot(R_cam_tool.col(1)) / nz,
                   -hit->d * hit->normal.dot(R_cam_tool.col(0)) / nz);
  const Mat2<S> J = Js->template leftCols<2>() + Js->col(2) * dd.transpose();
  if (!J.allFinite()) return fail(Errc::kNotFinite, "organ_pointing_jacobian: overflow");
  if (spot) *spot = *hit;
  return J;
}

/// Eigenvalues of M = J_omega Jhat_omega^-1 and the loop's damping ratio. With omega = Jhat^-1 K e
/// and K = k I, the image error obeys e_dot = -k M e: each eigenvalue mu of M gives a pole -k mu,
/// whose damping ratio is zeta = Re(mu) / |mu| (1 for a real positive mu, cos 60 deg = 0.5 for a
/// pair at +-60 deg). zeta is the smaller of the two; the loop is stable when both Re(mu) > 0.
template <Scalar S>
struct LoopDamping {
  std::complex<S> mu0{};  ///< eigenvalues of J Jhat^-1 (mu0.imag() >= 0)
  std::complex<S> mu1{};
  S zeta{0};           ///< min Re(mu) / |mu|, in [-1, 1]
  bool stable{false};  ///< both real parts > 0
  S condition{0};      ///< 2-norm condition number of Jhat (its quality)
};

/// Damping of the loop for the true J and the identified Jhat (Krupa 2003 §IV.C). kSingular when
/// Jhat's condition number exceeds max_condition, kNotFinite for NaN input. noexcept.
template <Scalar S>
[[nodiscard]] Result<LoopDamping<S>> loop_damping(const Mat2<S>& J, const Mat2<S>& J_hat,
                                                  S max_condition = S(1e6)) noexcept {
  if (!J.allFinite() || !J_hat.allFinite())
    return fail(Errc::kNotFinite, "loop_damping: non-finite Jacobian");
  // Singular values of a 2x2 in closed form: s1^2 + s2^2 = |A|_F^2, s1 s2 = |det A|.
  const S fro2 = J_hat.squaredNorm(), det = std::abs(J_hat.determinant());
  const S gap = std::sqrt(std::max(S(0), fro2 * fro2 - S(4) * det * det));
  const S s_max = std::sqrt(S(0.5) * (fro2 + gap));
  const S s_min = s_max > S(0) ? det / s_max : S(0);
  if (!(s_max > S(0)) || !(s_min > S(0)) || !(s_max / s_min <= max_condition))
    return fail(Errc::kSingular, "loop_damping: Jhat is singular or ill-conditioned");
  const Mat2<S> M = J * J_hat.inverse();
  const S tr = M.trace(), dm = M.determinant();
  const S disc = S(0.25) * tr * tr - dm;
  LoopDamping<S> r;
  r.condition = s_max / s_min;
  if (disc >= S(0)) {
    const S sq = std::sqrt(disc);
    r.mu0 = {S(0.5) * tr + sq, S(0)};
    r.mu1 = {S(0.5) * tr - sq, S(0)};
  } else {
    const S sq = std::sqrt(-disc);
    r.mu0 = {S(0.5) * tr, sq};
    r.mu1 = {S(0.5) * tr, -sq};
  }
  const auto z = [](std::complex<S> m) noexcept {
    const S a = std::abs(m);
    return a > S(0) ? m.real() / a : S(-1);
  };
  r.zeta = std::min(z(r.mu0), z(r.mu1));
  r.stable = r.mu0.real() > S(0) && r.mu1.real() > S(0);
  if (!std::isfinite(r.zeta)) return fail(Errc::kNotFinite, "loop_damping: overflow");
  return r;
}

/// The tool frame reached from R_nominal by the smallest rotation that turns its axis onto `z`
/// (what small (omega_x, omega_y) do: no roll about the axis). z need not be unit.
template <Scalar S>
[[nodiscard]] Mat3<S> tool_frame_towards(const Mat3<S>& R_nominal, const Vec3<S>& z) noexcept {
  const Vec3<S> z0 = R_nominal.col(2), z1 = z.normalized();
  const Eigen::Quaternion<S> q = Eigen::Quaternion<S>::FromTwoVectors(z0, z1);
  return q.toRotationMatrix() * R_nominal;
}

/// One sample of the stability map: the image point whose line of sight meets the wall at P, the
/// tool aimed at P from O_Q, and the loop's damping there.
template <Scalar S>
struct StabilitySample {
  Vec2<S> uv{Vec2<S>::Zero()};  ///< px (may lie outside the image)
  S zeta{0};
  bool stable{false};
  bool valid{false};  ///< false where the geometry gives no J_omega
};

/// The Fig. 12 study (Krupa 2003 Fig. 12): Jhat = J_omega at the nominal tool frame R_nominal; for
/// each pixel of a cols x rows grid over [u0, u1] x [v0, v1] the line of sight meets the wall at P,
/// the tool is turned towards P (tool_frame_towards) and loop_damping(J_omega, Jhat) is sampled.
/// `out` must hold cols * rows samples (row-major). kInvalidArgument for a bad grid or size; the
/// nominal Jacobian's errors. noexcept, allocation-free.
template <Scalar S>
Status stability_map(const PointingRig<S>& rig, const Mat3<S>& R_nominal, S u0, S u1, S v0, S v1, int cols,
                     int rows, std::span<StabilitySample<S>> out) noexcept {
  if (cols < 2 || rows < 2 || out.size() < static_cast<std::size_t>(cols) * static_cast<std::size_t>(rows) ||
      !(u1 > u0) || !(v1 > v0))
    return fail(Errc::kInvalidArgument, "stability_map: need a grid of at least 2 x 2 and room for it");
  auto J_hat = organ_pointing_jacobian<S>(rig, R_nominal);
  if (!J_hat) return J_hat.error();
  const Mat3<S> A_inv = rig.A.inverse();
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < cols; ++i) {
      StabilitySample<S>& s = out[static_cast<std::size_t>(j * cols + i)];
      s = StabilitySample<S>{};
      s.uv = Vec2<S>(u0 + (u1 - u0) * S(i) / S(cols - 1), v0 + (v1 - v0) * S(j) / S(rows - 1));
      const Vec3<S> ray = (A_inv * Vec3<S>(s.uv.x(), s.uv.y(), S(1))).normalized();
      auto p = cavity_hit<S>(rig.cavity, Vec3<S>::Zero(), ray);
      if (!p) continue;
      const Vec3<S> axis = p->p_cam - rig.trocar_cam;
      if (!(axis.norm() > S(1e-6))) continue;
      auto J = organ_pointing_jacobian<S>(rig, tool_frame_towards<S>(R_nominal, axis));
      if (!J) continue;
      auto damp = loop_damping<S>(*J, *J_hat);
      if (!damp) continue;
      s.zeta = damp->zeta;
      s.stable = damp->stable;
      s.valid = true;
    }
  return ok();
}

/// The rig seen by a camera turned by `angle` (rad) about its optical axis: every point of the
/// rig is re-expressed in the turned camera frame (p' = Rz(angle)^T p); R_cam_tool turns likewise.
template <Scalar S>
[[nodiscard]] PointingRig<S> rotate_camera(const PointingRig<S>& rig, S angle,
                                           Mat3<S>* R_cam_tool = nullptr) noexcept {
  const Mat3<S> Rt = Eigen::AngleAxis<S>(angle, Vec3<S>::UnitZ()).toRotationMatrix().transpose();
  PointingRig<S> r = rig;
  r.trocar_cam = Rt * rig.trocar_cam;
  r.cavity.centre = Rt * rig.cavity.centre;
  r.cavity.R_cam_organ = Rt * rig.cavity.R_cam_organ;
  if (R_cam_tool) *R_cam_tool = Rt * *R_cam_tool;
  return r;
}

}  // namespace trocar::control
