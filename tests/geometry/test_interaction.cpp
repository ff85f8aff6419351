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
    const auto Jw = c::laparoscope_rotation_jacobian<double>(s.camera.A(), R_CL, s.d, p_cam.z(),
                                                             *s.camera.project(s.spot()));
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
  EXPECT_EQ((c::laparoscope_rotation_jacobian<double>(A, R, 0.2, -1.0, p).code()), Errc::kInvalidArgument);
  static_assert(noexcept(c::laparoscope_interaction<double>(A, R, 0.2, 0.1, p)));
  static_assert(noexcept(c::laparoscope_rotation_jacobian<double>(A, R, 0.2, 0.1, p)));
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
