#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <trocar/control/interaction.hpp>
#include <trocar/core/lie.hpp>

#include "alloc_counter.hpp"
#include "scene.hpp"

namespace {

using trocar::Errc;
using trocar::Mat2;
using trocar::Mat3;
using trocar::Vec2;
using trocar::Vec3;
namespace c = trocar::control;
using trocar::test::random_scene;
using trocar::test::ToolScene;
using J23 = Eigen::Matrix<double, 2, 3>;

// The simulator's image of the spot after rotating the tool by w (in R_L) about the incision
// point and moving the spot by dd along the axis: P = O_Q + (d + dd) R_WL exp([w]x) e_z.
Vec2<double> spot_image(const ToolScene& s, const Vec3<double>& w, double dd) {
  const Mat3<double> R = s.R_WL * trocar::so3::exp<double>(w);
  return *s.camera.project(s.oq + (s.d + dd) * R.col(2));
}

J23 analytic(const ToolScene& s) {
  const Mat3<double> R_CL = s.camera.T_cam_world().linear() * s.R_WL;
  const Vec3<double> p_cam = s.camera.T_cam_world() * s.spot();
  const auto J =
      c::laparoscope_interaction<double>(s.camera.A(), R_CL, s.d, p_cam.z(), *s.camera.project(s.spot()));
  EXPECT_TRUE(J);
  return *J;
}

TEST(Interaction, MatchesNumericalDifferentiationOfTheSimulator) {
  std::mt19937 rng(51);
  for (int i = 0; i < 200; ++i) {
    const ToolScene s = random_scene(rng);
    const J23 J = analytic(s);
    const double h = 1e-6;
    J23 num;
    for (int k = 0; k < 2; ++k) {
      Vec3<double> w = Vec3<double>::Zero();
      w(k) = h;
      num.col(k) = (spot_image(s, w, 0.0) - spot_image(s, -w, 0.0)) / (2 * h);
    }
    num.col(2) = (spot_image(s, Vec3<double>::Zero(), h) - spot_image(s, Vec3<double>::Zero(), -h)) / (2 * h);
    EXPECT_LT((num - J).norm() / J.norm(), 1e-6) << "J\n" << J << "\nnumerical\n" << num;
    // Rotation about the tool axis does not move the spot.
    const Vec3<double> wz(0, 0, 1e-3);
    EXPECT_LT((spot_image(s, wz, 0.0) - spot_image(s, Vec3<double>::Zero(), 0.0)).norm(), 1e-9);
    // J_omega is the left 2x2 block.
    const Mat3<double> R_CL = s.camera.T_cam_world().linear() * s.R_WL;
    const Vec3<double> p_cam = s.camera.T_cam_world() * s.spot();
    const auto Jw =
        c::laparoscope_jacobian_2x2<double>(s.camera.A(), R_CL, s.d, p_cam.z(), *s.camera.project(s.spot()));
    ASSERT_TRUE(Jw);
    EXPECT_EQ((*Jw - J.leftCols<2>()).norm(), 0.0);
  }
}

// The same with the spot on the organ: rotating the tool about the incision point moves the spot
// over the plane and changes d; insertion at a fixed organ changes d2 and d0 oppositely and
// leaves d and the spot still. du/dt = J_omega w + J_3 d_dot with d_dot from the plane.
TEST(Interaction, PredictsTheSpotMotionOnTheOrganPlane) {
  std::mt19937 rng(52);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 100; ++i) {
    const ToolScene s = random_scene(rng);
    const J23 J = analytic(s);
    const Vec3<double> w(u(rng), u(rng), 0.0);  // rad/s, in R_L
    const double h = 1e-6;
    auto at = [&](double t) {
      const Mat3<double> R = s.R_WL * trocar::so3::exp<double>(Vec3<double>(w * t));
      const auto hit = s.organ.intersect(s.oq, R.col(2));
      return std::make_pair(*s.camera.project(hit->point), hit->t);
    };
    const auto [up, dp] = at(h);
    const auto [um, dm] = at(-h);
    const Vec2<double> du = (up - um) / (2 * h);
    const double d_dot = (dp - dm) / (2 * h);
    const Vec2<double> predicted = J * Vec3<double>(w.x(), w.y(), d_dot);
    EXPECT_LT((du - predicted).norm() / du.norm(), 1e-6);
  }
}

// J_omega (eq. (11)) against a central difference of the ray-cast spot image when the tool pivots
// about O_Q by w (in R_L): the spot slides on the organ and d follows the surface.
Mat2<double> numeric_jacobian_omega(const ToolScene& s, double h = 1e-6) {
  Mat2<double> num;
  for (int k = 0; k < 2; ++k) {
    Vec3<double> w = Vec3<double>::Zero();
    w(k) = h;
    auto at = [&](const Vec3<double>& wk) {
      const Mat3<double> R = s.R_WL * trocar::so3::exp<double>(wk);
      const auto hit = s.organ.intersect(s.oq, R.col(2));
      EXPECT_TRUE(hit);
      return *s.camera.project(hit->point);
    };
    num.col(k) = (at(w) - at(-w)) / (2 * h);
  }
  return num;
}

trocar::Result<Mat2<double>> analytic_omega(const ToolScene& s) {
  const Mat3<double> R_cw = s.camera.T_cam_world().linear();
  const Mat3<double> R_CL = R_cw * s.R_WL;
  const auto hit = s.organ.intersect(s.oq, s.axis());
  EXPECT_TRUE(hit);
  const Vec3<double> p_cam = s.camera.T_cam_world() * hit->point;
  return c::laparoscope_jacobian_omega<double>(
      s.camera.A(), R_CL, hit->t, p_cam.z(), *s.camera.project(hit->point), Vec3<double>(R_cw * hit->normal));
}

TEST(Interaction, JacobianOmegaMatchesRayCastOnPlanes) {
  std::mt19937 rng(53);
  double max_rel = 0.0, min_organ_term = 1e9;
  for (int i = 0; i < 200; ++i) {
    const ToolScene s = random_scene(rng);
    const auto Jw = analytic_omega(s);
    ASSERT_TRUE(Jw);
    const Mat2<double> num = numeric_jacobian_omega(s);
    max_rel = std::max(max_rel, (num - *Jw).norm() / num.norm());
    // The organ term is not negligible on these oblique tools: J_2x2 alone is wrong.
    const Mat2<double> J22 = analytic(s).leftCols<2>();
    min_organ_term = std::min(min_organ_term, (num - J22).norm() / num.norm());
  }
  EXPECT_LT(max_rel, 1e-6);
  EXPECT_GT(min_organ_term, 1e-3);
}

// Ellipsoids seen from outside (a convex organ) and from inside (the paper's abdominal cavity, with
// the incision point and the camera inside it).
TEST(Interaction, JacobianOmegaMatchesRayCastOnEllipsoids) {
  std::mt19937 rng(54);
  std::uniform_real_distribution<double> u(-1.0, 1.0), un(0.0, 1.0);
  int tested = 0;
  double max_rel = 0.0;
  for (int i = 0; i < 400 && tested < 200; ++i) {
    ToolScene s;
    const bool cavity = (i % 2) == 1;
    if (cavity) {
      // Cavity: semi-axes 12-16 cm, 10-14 cm, 8-10 cm, centre at z = 0.1; the tool and camera enter
      // near the top and look at the floor.
      s.organ = *trocar::sim::Organ<double>::ellipsoid(
          Vec3<double>(0, 0, 0.1),
          Vec3<double>(0.12 + 0.04 * un(rng), 0.10 + 0.04 * un(rng), 0.08 + 0.02 * un(rng)),
          trocar::so3::exp<double>(Vec3<double>(0.2 * u(rng), 0.2 * u(rng), 3.0 * u(rng))));
      s.oq = Vec3<double>(0.05 * u(rng), 0.05 * u(rng), 0.15);
      s.camera.set_pose(trocar::sim::look_at<double>(Vec3<double>(0.03 * u(rng), -0.04, 0.13),
                                                     Vec3<double>(0.01 * u(rng), 0.01 * u(rng), 0.03)));
      s.aim(Vec3<double>(0.04 * u(rng), 0.04 * u(rng), 0.0));
    } else {
      // A convex organ below the tool: semi-axes 4-8 cm, 3-6 cm, 2-4 cm, centre 3 cm below z = 0.
      s.organ = *trocar::sim::Organ<double>::ellipsoid(
          Vec3<double>(0, 0, -0.03),
          Vec3<double>(0.04 + 0.04 * un(rng), 0.03 + 0.03 * un(rng), 0.02 + 0.02 * un(rng)),
          trocar::so3::exp<double>(Vec3<double>(0.3 * u(rng), 0.3 * u(rng), 3.0 * u(rng))));
      s.oq = Vec3<double>(0.1 * u(rng), 0.1 * u(rng), 0.15 + 0.1 * un(rng));
      s.camera.set_pose(trocar::sim::look_at<double>(Vec3<double>(0.03 * u(rng), -0.06, 0.10),
                                                     Vec3<double>(0.01 * u(rng), 0.01 * u(rng), 0.0)));
      s.aim(Vec3<double>(0.02 * u(rng), 0.02 * u(rng), -0.03));
    }
    const auto hit = s.organ.intersect(s.oq, s.axis());
    if (!hit) continue;
    const auto uv = s.camera.project(hit->point);
    if (!uv || !s.camera.in_image(*uv, 10.0)) continue;
    if (std::abs(hit->normal.dot(s.axis())) < 0.2) continue;  // stay away from grazing for the FD
    const auto Jw = analytic_omega(s);
    ASSERT_TRUE(Jw) << Jw.error().message;
    const Mat2<double> num = numeric_jacobian_omega(s, 1e-7);
    max_rel = std::max(max_rel, (num - *Jw).norm() / num.norm());
    ++tested;
  }
  EXPECT_GE(tested, 100);
  EXPECT_LT(max_rel, 1e-5);
}

TEST(Interaction, JacobianOmegaRefusesZeroDepthAndGrazingIncidence) {
  const Mat3<double> A = trocar::sim::pal_intrinsics<double>(1.0).A();
  const Mat3<double> R = trocar::so3::exp<double>(Vec3<double>(0.3, -0.2, 0.5));
  const Vec2<double> p(300, 200);
  const Vec3<double> n_facing = R.col(2);  // normal along the tool axis: head-on
  ASSERT_TRUE((c::laparoscope_jacobian_omega<double>(A, R, 0.2, 0.1, p, n_facing)));
  // Head-on, the organ induces no d_dot: J_omega = J_2x2.
  const auto g = c::organ_depth_rate<double>(R, 0.2, n_facing);
  ASSERT_TRUE(g);
  EXPECT_LT(g->norm(), 1e-12);
  EXPECT_EQ((c::laparoscope_jacobian_omega<double>(A, R, 0.0, 0.1, p, n_facing).code()),
            Errc::kInvalidArgument);
  EXPECT_EQ((c::laparoscope_jacobian_omega<double>(A, R, -0.1, 0.1, p, n_facing).code()),
            Errc::kInvalidArgument);
  // Normal perpendicular to the tool axis: the spot would slide to infinity.
  const Vec3<double> n_grazing = R.col(0);
  EXPECT_EQ((c::laparoscope_jacobian_omega<double>(A, R, 0.2, 0.1, p, n_grazing).code()), Errc::kDegenerate);
  const Vec3<double> n_shallow = (R.col(0) + 0.01 * R.col(2)).normalized();
  EXPECT_EQ((c::organ_depth_rate<double>(R, 0.2, n_shallow).code()), Errc::kDegenerate);
  EXPECT_TRUE((c::organ_depth_rate<double>(R, 0.2, n_shallow, 0.005)));
  EXPECT_EQ((c::organ_depth_rate<double>(R, 0.2, Vec3<double>::Zero()).code()), Errc::kInvalidArgument);
  EXPECT_EQ((c::organ_depth_rate<double>(R, 0.2, n_facing, 0.0).code()), Errc::kInvalidArgument);
  EXPECT_EQ((c::organ_depth_rate<double>(R, 0.2, Vec3<double>(std::nan(""), 0, 1)).code()), Errc::kNotFinite);
  static_assert(noexcept(c::laparoscope_jacobian_omega<double>(A, R, 0.2, 0.1, p, n_facing)));
  // The sign of the normal does not matter.
  const Vec3<double> n_tilted = (R.col(2) + 0.4 * R.col(0) - 0.3 * R.col(1)).normalized();
  const auto Ja = c::laparoscope_jacobian_omega<double>(A, R, 0.2, 0.1, p, n_tilted);
  const auto Jb = c::laparoscope_jacobian_omega<double>(A, R, 0.2, 0.1, p, Vec3<double>(-n_tilted));
  ASSERT_TRUE(Ja && Jb);
  EXPECT_LT((*Ja - *Jb).norm(), 1e-12 * Ja->norm());
}

TEST(Interaction, ErrorsAndRealTimeProperties) {
  const Mat3<double> A = trocar::sim::pal_intrinsics<double>(1.0).A();
  const Mat3<double> R = trocar::so3::exp<double>(Vec3<double>(0.3, -0.2, 0.5));
  const Vec2<double> p(300, 200);
  ASSERT_TRUE((c::laparoscope_interaction<double>(A, R, 0.2, 0.1, p)));
  Mat3<double> A_bad = A;
  A_bad(2, 2) = 2.0;
  EXPECT_EQ((c::laparoscope_interaction<double>(A_bad, R, 0.2, 0.1, p).code()), Errc::kInvalidArgument);
  EXPECT_EQ((c::laparoscope_interaction<double>(A, Mat3<double>(2.0 * R), 0.2, 0.1, p).code()),
            Errc::kInvalidArgument);
  EXPECT_EQ((c::laparoscope_interaction<double>(A, Mat3<double>(-R), 0.2, 0.1, p).code()),
            Errc::kInvalidArgument);
  EXPECT_EQ((c::laparoscope_interaction<double>(A, R, 0.2, 0.0, p).code()), Errc::kInvalidArgument);
  EXPECT_EQ((c::laparoscope_interaction<double>(A, R, -0.1, 0.1, p).code()), Errc::kInvalidArgument);
  EXPECT_EQ((c::laparoscope_interaction<double>(A, R, 0.2, std::nan(""), p).code()), Errc::kNotFinite);
  EXPECT_EQ((c::laparoscope_jacobian_2x2<double>(A, R, 0.2, -1.0, p).code()), Errc::kInvalidArgument);
  static_assert(noexcept(c::laparoscope_interaction<double>(A, R, 0.2, 0.1, p)));
  static_assert(noexcept(c::laparoscope_jacobian_2x2<double>(A, R, 0.2, 0.1, p)));
  trocar::test::AllocationCounter counter;
  double acc = 0.0;
  for (int i = 0; i < 100; ++i) acc += c::laparoscope_interaction<double>(A, R, 0.2, 0.1, p)->norm();
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_GT(acc, 0.0);
  // Float agrees with double.
  const auto Jf =
      c::laparoscope_interaction<float>(A.cast<float>(), R.cast<float>(), 0.2f, 0.1f, p.cast<float>());
  ASSERT_TRUE(Jf);
  const auto Jd = c::laparoscope_interaction<double>(A, R, 0.2, 0.1, p);
  EXPECT_LT((Jf->cast<double>() - *Jd).norm() / Jd->norm(), 1e-5);
}

}  // namespace
