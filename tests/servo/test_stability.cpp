#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>
#include <trocar/control/stability.hpp>
#include <vector>

namespace {

using trocar::Errc;
using trocar::Mat2;
using trocar::Mat3;
using trocar::Vec2;
using trocar::Vec3;
namespace c = trocar::control;

// A PAL-like camera (768 x 572, 1 rad horizontal field of view) at the origin looking along +z,
// inside an ellipsoid cavity, the incision point beside it.
c::PointingRig<double> default_rig() {
  c::PointingRig<double> rig;
  const double f = 384.0 / std::tan(0.5);
  rig.A << f, 0.0, 383.5, 0.0, f, 285.5, 0.0, 0.0, 1.0;
  rig.trocar_cam = Vec3<double>(0.05, -0.04, 0.0);
  rig.cavity.centre = Vec3<double>(0.0, 0.0, 0.05);
  rig.cavity.semi_axes = Vec3<double>(0.15, 0.12, 0.10);
  return rig;
}

// Tool frame aimed from the incision point at the wall point seen at pixel uv.
Mat3<double> aim_at_pixel(const c::PointingRig<double>& rig, const Vec2<double>& uv) {
  const Vec3<double> ray = (rig.A.inverse() * Vec3<double>(uv.x(), uv.y(), 1.0)).normalized();
  const auto p = c::cavity_hit<double>(rig.cavity, Vec3<double>::Zero(), ray);
  EXPECT_TRUE(p);
  const Vec3<double> z = (p->p_cam - rig.trocar_cam).normalized();
  return c::tool_frame_towards<double>(Mat3<double>::Identity(), z);
}

// Image of the spot for the tool frame R (ray cast from the incision point).
Vec2<double> spot_uv(const c::PointingRig<double>& rig, const Mat3<double>& R) {
  const auto h = c::cavity_hit<double>(rig.cavity, rig.trocar_cam, R.col(2));
  EXPECT_TRUE(h);
  const Vec3<double> q = rig.A * h->p_cam;
  return Vec2<double>(q.x() / q.z(), q.y() / q.z());
}

TEST(Stability, PointingJacobianMatchesFiniteDifferencesOfTheRayCastSpot) {
  const auto rig = default_rig();
  for (const Vec2<double>& uv :
       {Vec2<double>(383.5, 285.5), Vec2<double>(100.0, 60.0), Vec2<double>(700.0, 500.0)}) {
    const Mat3<double> R = aim_at_pixel(rig, uv);
    c::SpotOnOrgan<double> spot;
    const auto J = c::organ_pointing_jacobian<double>(rig, R, &spot);
    ASSERT_TRUE(J) << J.error().message;
    EXPECT_LT((spot.uv - uv).norm(), 1e-6);
    const double h = 1e-6;
    for (int k = 0; k < 2; ++k) {
      Vec3<double> w = Vec3<double>::Zero();
      w[k] = h;
      const Mat3<double> Rp = R * Eigen::AngleAxisd(h, w.normalized()).toRotationMatrix();
      const Mat3<double> Rm = R * Eigen::AngleAxisd(-h, w.normalized()).toRotationMatrix();
      const Vec2<double> fd = (spot_uv(rig, Rp) - spot_uv(rig, Rm)) / (2.0 * h);
      EXPECT_LT((J->col(k) - fd).norm(), 1e-4 * fd.norm() + 1e-3)
          << "column " << k << " at " << uv.transpose();
    }
    // The depth change matters on a curved wall: the constant-d Jacobian of eq. (6) differs.
    const auto J2 = c::laparoscope_jacobian_2x2<double>(rig.A, R, spot.d, spot.p_cam.z(), spot.uv);
    ASSERT_TRUE(J2);
    EXPECT_GT((*J2 - *J).norm(), 0.05 * J->norm());
  }
}

TEST(Stability, DampingRatioOfRotatedAndScaledJacobians) {
  const Mat2<double> J_hat = (Mat2<double>() << 900.0, 40.0, -30.0, 700.0).finished();
  for (double deg : {0.0, 20.0, 45.0, 60.0, 80.0, 100.0, 150.0}) {
    const double a = deg * std::numbers::pi / 180.0;
    const Mat2<double> Rz =
        (Mat2<double>() << std::cos(a), -std::sin(a), std::sin(a), std::cos(a)).finished();
    const auto d = c::loop_damping<double>(1.7 * Rz * J_hat, J_hat);
    ASSERT_TRUE(d);
    EXPECT_NEAR(d->zeta, std::cos(a), 1e-9) << deg;
    EXPECT_EQ(d->stable, deg < 90.0) << deg;
    EXPECT_NEAR(std::abs(d->mu0), 1.7, 1e-9);
  }
  // Real eigenvalues of opposite signs: unstable, zeta = -1.
  const auto s =
      c::loop_damping<double>((Mat2<double>() << 1.0, 0.0, 0.0, -2.0).finished(), Mat2<double>::Identity());
  ASSERT_TRUE(s);
  EXPECT_FALSE(s->stable);
  EXPECT_DOUBLE_EQ(s->zeta, -1.0);
  EXPECT_EQ(c::loop_damping<double>(J_hat, (Mat2<double>() << 1.0, 2.0, 2.0, 4.0).finished()).error().code,
            Errc::kSingular);
  Mat2<double> bad = J_hat;
  bad(0, 1) = std::nan("");
  EXPECT_EQ(c::loop_damping<double>(bad, J_hat).error().code, Errc::kNotFinite);
}

// Krupa 2003 §IV.C / Fig. 12: with Jhat identified at the image centre, the configurations with
// zeta < 0.5 lie outside the camera's field of view.
TEST(Stability, DampedEverywhereInTheImageForAJacobianIdentifiedAtTheCentre) {
  const auto rig = default_rig();
  const Mat3<double> R0 = aim_at_pixel(rig, Vec2<double>(383.5, 285.5));
  const int cols = 73, rows = 55;
  std::vector<c::StabilitySample<double>> map(static_cast<std::size_t>(cols * rows));
  ASSERT_TRUE(c::stability_map<double>(rig, R0, -3072.0, 3840.0, -2288.0, 2860.0, cols, rows, map));
  int in_image = 0;
  double min_zeta_outside = 1.0;
  double min_zeta_in_image = 1.0;
  for (const auto& s : map) {
    if (!s.valid) continue;
    const bool inside = s.uv.x() >= 0 && s.uv.x() <= 767 && s.uv.y() >= 0 && s.uv.y() <= 571;
    if (inside) {
      ++in_image;
      min_zeta_in_image = std::min(min_zeta_in_image, s.zeta);
      EXPECT_TRUE(s.stable);
    } else {
      min_zeta_outside = std::min(min_zeta_outside, s.zeta);
    }
  }
  EXPECT_GT(in_image, 20);
  EXPECT_GE(min_zeta_in_image, 0.5);
  // The study is not vacuous: the damping falls away from the nominal pose.
  EXPECT_LT(min_zeta_outside, min_zeta_in_image - 0.05);
  std::printf("stability map: min zeta in the image %.3f, outside it %.3f\n", min_zeta_in_image,
              min_zeta_outside);
  // At the nominal pixel the loop is exactly decoupled.
  const auto& centre = map[static_cast<std::size_t>((rows / 2) * cols + cols / 2)];
  EXPECT_NEAR(centre.zeta, 1.0, 1e-6);
  EXPECT_EQ(c::stability_map<double>(rig, R0, 0.0, 1.0, 0.0, 1.0, 1, 4, map).error().code,
            Errc::kInvalidArgument);
}

// Krupa 2003 §IV.C: "a rotation of the endoscope as big as 60 deg still preserves the stability".
TEST(Stability, SixtyDegreeEndoscopeRotationKeepsTheLoopStable) {
  const auto rig = default_rig();
  const Mat3<double> R0 = aim_at_pixel(rig, Vec2<double>(383.5, 285.5));
  const auto J_hat = c::organ_pointing_jacobian<double>(rig, R0);
  ASSERT_TRUE(J_hat);
  for (double deg : {30.0, 60.0, 100.0}) {
    const double a = deg * std::numbers::pi / 180.0;
    const auto turned = c::rotate_camera<double>(rig, a);
    int checked = 0;
    bool all_stable = true;
    double zeta_centre = 0.0;
    // The same physical tool poses, aimed at wall points across the original image.
    for (double u = 0.0; u <= 767.0; u += 95.875)
      for (double v = 0.0; v <= 571.0; v += 95.1667) {
        Mat3<double> R = aim_at_pixel(rig, Vec2<double>(u, v));
        const auto rig_r = c::rotate_camera<double>(rig, a, &R);
        const auto J = c::organ_pointing_jacobian<double>(rig_r, R);
        ASSERT_TRUE(J);
        const auto d = c::loop_damping<double>(*J, *J_hat);
        ASSERT_TRUE(d);
        all_stable = all_stable && d->stable;
        ++checked;
      }
    Mat3<double> Rc = R0;
    (void)c::rotate_camera<double>(rig, a, &Rc);
    const auto Jc = c::organ_pointing_jacobian<double>(turned, Rc);
    ASSERT_TRUE(Jc);
    zeta_centre = c::loop_damping<double>(*Jc, *J_hat)->zeta;
    EXPECT_GT(checked, 30);
    if (deg <= 60.0) {
      EXPECT_TRUE(all_stable) << deg;
      EXPECT_NEAR(zeta_centre, std::cos(a), 0.02) << deg;
    } else {
      EXPECT_FALSE(all_stable) << deg;  // beyond 90 deg the loop diverges: the test can fail
    }
  }
}

}  // namespace
