#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <trocar/control/interaction.hpp>
#include <trocar/control/multistage_law.hpp>
#include <trocar/core/lie.hpp>
#include <trocar/sim/camera.hpp>
#include <trocar/sim/organ.hpp>

#include "alloc_counter.hpp"

namespace {

using trocar::Errc;
using trocar::Mat2;
using trocar::Mat3;
using trocar::Vec2;
using trocar::Vec3;
namespace c = trocar::control;
using Law = c::MultistageLaw<double>;
using Gains = c::MultistageGains<double>;

Mat2<double> mat2(double a, double b, double cc, double d) {
  Mat2<double> m;
  m << a, b, cc, d;
  return m;
}

TEST(MultistageLaw, CentringMatchesHandComputedEq7) {
  Gains g;
  g.K = mat2(1, 0, 0, 2);
  const auto law = Law::create(g, mat2(2, 1, 0, 4));
  ASSERT_TRUE(law);
  // e = s* - s = (-10, -20), K e = (-10, -40), J^-1 = [[4, -1], [0, 2]] / 8.
  const auto w = law->centring(Vec2<double>(10, 20), Vec2<double>(0, 0));
  ASSERT_TRUE(w);
  EXPECT_NEAR(w->x(), 0.0, 1e-12);
  EXPECT_NEAR(w->y(), -10.0, 1e-12);
  EXPECT_EQ(w->z(), 0.0);
  // With the d_dot term: K e - J3 d_dot = (-14, -48) for J3 = (8, 16), d_dot = 0.5.
  const auto w2 = law->centring(Vec2<double>(10, 20), Vec2<double>(0, 0), Vec2<double>(8, 16), 0.5);
  ASSERT_TRUE(w2);
  EXPECT_NEAR(w2->x(), -1.0, 1e-12);
  EXPECT_NEAR(w2->y(), -12.0, 1e-12);
  EXPECT_EQ(w2->z(), 0.0);
  EXPECT_NEAR(law->condition(), c::condition_number_2x2<double>(mat2(2, 1, 0, 4)), 1e-12);
  // Closed form against the singular values: J^T J = [[4, 2], [2, 17]].
  const double tr = 21, det = 64;
  const double l1 = (tr + std::sqrt(tr * tr - 4 * det)) / 2, l2 = (tr - std::sqrt(tr * tr - 4 * det)) / 2;
  EXPECT_NEAR(law->condition(), std::sqrt(l1 / l2), 1e-12);
}

TEST(MultistageLaw, DescentAndDepthLaw) {
  Gains g;
  g.k = 2.0;
  g.descent_speed = 0.004;
  const auto law = Law::create(g, mat2(300, 20, -10, 250));
  ASSERT_TRUE(law);
  const auto open = law->descent();
  ASSERT_TRUE(open);
  EXPECT_EQ(*open, Vec3<double>(0, 0, 0.004));
  // Descent with the orientation servo: omega of eq. (7), v_z the constant speed.
  const Vec2<double> s(330, 250), s_star(320, 240);
  const auto run = law->descent(s, s_star);
  const auto cen = law->centring(s, s_star);
  ASSERT_TRUE(run && cen);
  EXPECT_EQ(run->head<2>(), cen->head<2>());
  EXPECT_EQ(run->z(), 0.004);
  // Eq. (8): v_z = d_dot - k (d0* - d0) = 0.001 - 2 (0.02 - 0.03) = 0.021.
  const auto dep = law->depth(s, s_star, 0.03, 0.02, 0.001);
  ASSERT_TRUE(dep);
  EXPECT_NEAR(dep->z(), 0.021, 1e-15);
  // The M_I structure of eq. (10): with d_dot = 0 the law is W* = M_I^-1 diag(K, k) (S* - S).
  const auto dep0 = law->depth(s, s_star, 0.03, 0.02);
  ASSERT_TRUE(dep0);
  const Mat3<double> MI = law->model();
  EXPECT_EQ(MI(2, 2), -1.0);
  EXPECT_EQ((MI.block<2, 1>(0, 2)), Vec2<double>::Zero());
  EXPECT_EQ((MI.block<1, 2>(2, 0)), Eigen::RowVector2d::Zero());
  Mat3<double> K3 = Mat3<double>::Zero();
  K3.topLeftCorner<2, 2>() = g.K;
  K3(2, 2) = g.k;
  const Vec3<double> e(s_star.x() - s.x(), s_star.y() - s.y(), 0.02 - 0.03);
  EXPECT_LT((MI.inverse() * K3 * e - *dep0).norm(), 1e-12);
}

// Linear plant s_dot = J omega, Euler at dt: with J_hat = J the error is exactly (I - K dt)^n e0,
// whatever J is (the law's invariance), and with K = lambda I the image path is the straight line.
TEST(MultistageLaw, ExponentialDecreaseAndInvarianceWithTheTrueJacobian) {
  const double dt = 0.02, lambda = 1.5;
  Gains g;
  g.K = lambda * Mat2<double>::Identity();
  const Vec2<double> s0(120, -80), s_star(0, 0);
  const Mat2<double> J1 = mat2(400, 30, -20, 350);
  const Mat2<double> R60 = mat2(std::cos(1.047), -std::sin(1.047), std::sin(1.047), std::cos(1.047));
  const Mat2<double> J2 = 0.3 * R60 * J1;  // endoscope rotated 60 degrees and zoomed out
  for (const Mat2<double>& J : {J1, J2}) {
    const auto law = Law::create(g, J);
    ASSERT_TRUE(law);
    Vec2<double> s = s0;
    for (int n = 1; n <= 200; ++n) {
      const auto w = law->centring(s, s_star);
      ASSERT_TRUE(w);
      s += J * w->head<2>() * dt;
      const Vec2<double> expected = std::pow(1 - lambda * dt, n) * (s0 - s_star) + s_star;
      ASSERT_LT((s - expected).norm(), 1e-9 * s0.norm()) << n;
      // On the line from s0 to s*: the cross product with the initial direction vanishes.
      const Vec2<double> a = s0 - s_star, b = s - s_star;
      ASSERT_LT(std::abs(a.x() * b.y() - a.y() * b.x()), 1e-9 * a.squaredNorm());
    }
    EXPECT_LT((s - s_star).norm(), 0.5);
  }
}

TEST(MultistageLaw, LawLevelBoundsKeepDirection) {
  Gains g;
  g.max_omega = 0.1;
  g.max_vz = 0.002;
  g.descent_speed = 0.01;
  const auto law = Law::create(g, mat2(300, 20, -10, 250));
  ASSERT_TRUE(law);
  Gains free = g;
  free.max_omega = 0;
  free.max_vz = 0;
  const auto unbounded = Law::create(free, mat2(300, 20, -10, 250));
  ASSERT_TRUE(unbounded);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-300.0, 300.0);
  for (int i = 0; i < 200; ++i) {
    const Vec2<double> s(u(rng), u(rng)), s_star(u(rng), u(rng));
    const auto w = law->depth(s, s_star, 0.05 + 0.0001 * u(rng), 0.02);
    const auto w_free = unbounded->depth(s, s_star, 0.05 + 0.0001 * u(rng), 0.02);
    ASSERT_TRUE(w && w_free);
    EXPECT_LE(w->head<2>().norm(), 0.1 * (1 + 1e-12));
    EXPECT_LE(std::abs(w->z()), 0.002);
    // Same direction as the unbounded rotation, and equal to it below the bound.
    const Vec2<double> a = w->head<2>(), b = w_free->head<2>();
    EXPECT_NEAR(a.normalized().dot(b.normalized()), 1.0, 1e-12);
    if (b.norm() <= 0.1) {
      EXPECT_LT((a - b).norm(), 1e-15);
    }
  }
  EXPECT_EQ(law->descent()->z(), 0.002);
}

// The three stages on the simulator: a tool pivoting about its incision point, its spot sliding
// on an organ plane seen by a pinhole camera. J_hat is J_omega (eq. (11)) at the start and is kept
// constant; the true Jacobian changes as the spot moves.
TEST(MultistageLaw, CentresAndPositionsOnTheSimulatedOrgan) {
  using trocar::sim::Organ;
  using trocar::sim::PinholeCamera;
  auto camera = *PinholeCamera<double>::create(trocar::sim::pal_intrinsics<double>(1.0));
  camera.set_pose(trocar::sim::look_at<double>(Vec3<double>(0.0, -0.05, 0.10), Vec3<double>(0, 0, 0)));
  const auto organ = *Organ<double>::plane(Vec3<double>::Zero(), Vec3<double>::UnitZ());
  const Vec3<double> oq(0.10, 0.05, 0.20);
  auto frame_to = [&](const Vec3<double>& target) {
    const Vec3<double> z = (target - oq).normalized();
    const Vec3<double> x = (Vec3<double>::UnitX() - z * z.x()).normalized();
    Mat3<double> R;
    R << x, z.cross(x), z;
    return R;
  };
  Mat3<double> R_WL = frame_to(Vec3<double>(0.025, 0.02, 0));
  const auto hit0 = organ.intersect(oq, R_WL.col(2));
  ASSERT_TRUE(hit0);
  const Mat3<double> R_cw = camera.T_cam_world().linear();
  const Vec3<double> p0 = camera.T_cam_world() * hit0->point;
  const Vec2<double> s0 = *camera.project(hit0->point);
  const auto J_hat = c::laparoscope_jacobian_omega<double>(camera.A(), Mat3<double>(R_cw * R_WL), hit0->t,
                                                           p0.z(), s0, Vec3<double>(R_cw * hit0->normal));
  ASSERT_TRUE(J_hat);
  Gains g;
  g.K = 2.0 * Mat2<double>::Identity();
  g.k = 1.0;
  g.descent_speed = 0.01;
  const auto law = Law::create(g, *J_hat);
  ASSERT_TRUE(law);
  const Vec2<double> s_star = *camera.project(Vec3<double>::Zero());
  ASSERT_GT((s0 - s_star).norm(), 100.0);
  const double dt = 0.02;
  double d2 = hit0->t - 0.06;  // insertion: d0 = d - d2 = 6 cm
  auto spot = [&](double& d) {
    const auto hit = organ.intersect(oq, R_WL.col(2));
    d = hit->t;
    return *camera.project(hit->point);
  };
  auto step = [&](const Vec3<double>& W) {
    R_WL = R_WL * trocar::so3::exp<double>(Vec3<double>(W.x() * dt, W.y() * dt, 0.0));
    d2 += W.z() * dt;
  };
  // Stage 1: centring within 5 s, close to the straight image line.
  double d = 0, max_off_line = 0;
  int n1 = 0;
  Vec2<double> s = spot(d);
  const Vec2<double> dir = (s_star - s0).normalized();
  for (; n1 < 250 && (s - s_star).norm() >= 0.5; ++n1) {
    const auto W = law->centring(s, s_star);
    ASSERT_TRUE(W);
    EXPECT_EQ(W->z(), 0.0);
    step(*W);
    s = spot(d);
    const Vec2<double> r = s - s0;
    max_off_line = std::max(max_off_line, std::abs(r.x() * dir.y() - r.y() * dir.x()));
  }
  EXPECT_LT((s - s_star).norm(), 0.5) << n1;
  EXPECT_LT(max_off_line, 0.05 * (s0 - s_star).norm());
  // Stage 2: descent at constant speed with the orientation servo; the spot stays centred.
  const double d_start = d;
  for (int n = 0; n < 100; ++n) {
    const auto W = law->descent(s, s_star);
    ASSERT_TRUE(W);
    EXPECT_EQ(W->z(), 0.01);
    step(*W);
    s = spot(d);
    EXPECT_LT((s - s_star).norm(), 0.5);
  }
  // Insertion does not move the spot on a still organ: d changes only by the sub-pixel centring.
  EXPECT_NEAR(d, d_start, 1e-4);
  // Stage 3: d0 to 2 cm with k = 1: the error decays as (1 - k dt)^n, 0.98^250 < 0.7 %.
  const double d0_star = 0.02;
  const double e0 = d - d2 - d0_star;
  ASSERT_GT(std::abs(e0), 0.02);
  for (int n = 1; n <= 250; ++n) {
    const auto W = law->depth(s, s_star, d - d2, d0_star);
    ASSERT_TRUE(W);
    step(*W);
    s = spot(d);
    EXPECT_LT((s - s_star).norm(), 0.5);
    EXPECT_LT(std::abs(d - d2 - d0_star), std::abs(e0) * std::pow(1 - dt, n) + 1e-4) << n;
  }
  EXPECT_LT(std::abs(d - d2 - d0_star), 0.0005);
}

TEST(MultistageLaw, ErrorsForBadGainsJacobiansAndInput) {
  const Mat2<double> J = mat2(300, 20, -10, 250);
  Gains g;
  EXPECT_TRUE(Law::create(g, J));
  Gains bad = g;
  bad.K = mat2(1, 0, 0, -1);
  EXPECT_EQ(Law::create(bad, J).code(), Errc::kInvalidArgument);
  bad = g;
  bad.K = mat2(1, 5, -5, 1);  // not symmetric but its symmetric part is positive: accepted
  EXPECT_TRUE(Law::create(bad, J));
  bad = g;
  bad.k = 0;
  EXPECT_EQ(Law::create(bad, J).code(), Errc::kInvalidArgument);
  bad = g;
  bad.descent_speed = 0;
  EXPECT_EQ(Law::create(bad, J).code(), Errc::kInvalidArgument);
  bad = g;
  bad.max_omega = -1;
  EXPECT_EQ(Law::create(bad, J).code(), Errc::kInvalidArgument);
  bad = g;
  bad.k = std::nan("");
  EXPECT_EQ(Law::create(bad, J).code(), Errc::kNotFinite);
  EXPECT_EQ(Law::create(g, mat2(1, 2, 2, 4)).code(), Errc::kSingular);
  EXPECT_EQ(Law::create(g, mat2(1, 0, 0, 1e-5)).code(), Errc::kSingular);  // condition 1e5 > 1e4
  auto law = *Law::create(g, J);
  EXPECT_EQ(law.set_jacobian(mat2(0, 0, 0, 0)).code(), Errc::kSingular);
  EXPECT_EQ(law.set_jacobian(mat2(std::nan(""), 0, 0, 1)).code(), Errc::kNotFinite);
  EXPECT_EQ(law.jacobian(), J);  // kept after the failed updates
  const double nan = std::nan("");
  EXPECT_EQ(law.centring(Vec2<double>(nan, 0), Vec2<double>(0, 0)).code(), Errc::kNotFinite);
  EXPECT_EQ(law.centring(Vec2<double>(0, 0), Vec2<double>(0, 0), Vec2<double>(1, 1), nan).code(),
            Errc::kNotFinite);
  EXPECT_EQ(law.depth(Vec2<double>(0, 0), Vec2<double>(0, 0), nan, 0.02).code(), Errc::kNotFinite);
  EXPECT_EQ(law.depth(Vec2<double>(0, 0), Vec2<double>(0, 0), 0.03, INFINITY).code(), Errc::kNotFinite);
  EXPECT_EQ(law.centring(Vec2<double>(1e308, 0), Vec2<double>(-1e308, 0)).code(), Errc::kNotFinite);
}

TEST(MultistageLaw, OneEvaluationAllocatesNothing) {
  auto law = *Law::create(Gains{}, mat2(300, 20, -10, 250));
  const Vec2<double> z2 = Vec2<double>::Zero();
  static_assert(noexcept(law.depth(z2, z2, 0.0, 0.0)));
  static_assert(noexcept(law.centring(z2, z2)));
  trocar::test::AllocationCounter counter;
  double acc = 0;
  for (int i = 0; i < 1000; ++i) {
    acc += law.centring(Vec2<double>(i, 2), Vec2<double>(0, 0))->norm();
    acc += law.depth(Vec2<double>(1, i), Vec2<double>(0, 0), 0.03, 0.02)->norm();
    acc += law.descent(Vec2<double>(1, i), Vec2<double>(0, 0))->norm();
    acc += law.set_jacobian(mat2(300 + i, 20, -10, 250)) ? 1.0 : 0.0;
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_GT(acc, 0.0);
  // Float instantiates and agrees.
  c::MultistageGains<float> gf;
  const auto lf = c::MultistageLaw<float>::create(gf, Mat2<double>(mat2(300, 20, -10, 250)).cast<float>());
  ASSERT_TRUE(lf);
  const auto wf = lf->centring(Vec2<float>(10, 20), Vec2<float>(0, 0));
  const auto wd =
      Law::create(Gains{}, mat2(300, 20, -10, 250))->centring(Vec2<double>(10, 20), Vec2<double>(0, 0));
  ASSERT_TRUE(wf);
  EXPECT_LT((wf->cast<double>() - *wd).norm(), 1e-5 * wd->norm());
}

// The tracking form of eq. (7)-(8): with the true J, one Euler step of the plant moves the error
// e = s_ref - s by exactly -K e dt once the set point itself moves by s_ref_dot dt (the feedforward
// carries the path; the gain is unchanged), and the depth error likewise by -k e dt.
TEST(MultistageLaw, TrackingFeedforwardLeavesTheErrorDynamicsOfTheGain) {
  Gains g;
  g.K = 0.8 * Mat2<double>::Identity();
  g.k = 1.3;
  const Mat2<double> J = mat2(310.0, 25.0, -40.0, 270.0);
  auto law = Law::create(g, J);
  ASSERT_TRUE(law);
  const Vec2<double> s(100.0, 200.0), s_ref(120.0, 180.0), s_ref_dot(60.0, -35.0);
  const double d0 = 0.03, d0_ref = 0.025, d0_ref_dot = -0.012, dt = 1e-3;
  auto w = law->depth_tracking(s, s_ref, s_ref_dot, d0, d0_ref, d0_ref_dot);
  ASSERT_TRUE(w);
  const Vec2<double> s_next = s + J * w->head<2>() * dt;
  const Vec2<double> e_next = (s_ref + s_ref_dot * dt) - s_next;
  EXPECT_NEAR((e_next - (s_ref - s)).x(), -(g.K * (s_ref - s)).x() * dt, 1e-9);
  EXPECT_NEAR((e_next - (s_ref - s)).y(), -(g.K * (s_ref - s)).y() * dt, 1e-9);
  const double d0_next = d0 - w->z() * dt;  // M_I of eq. (10): d0_dot = -v_z
  const double ed_next = (d0_ref + d0_ref_dot * dt) - d0_next;
  EXPECT_NEAR(ed_next - (d0_ref - d0), -g.k * (d0_ref - d0) * dt, 1e-12);
  // With the set point fixed the tracking law is eq. (7)-(8) itself.
  auto a = law->tracking(s, s_ref, Vec2<double>::Zero(), 0.0);
  auto b = law->centring(s, s_ref);
  ASSERT_TRUE(a && b);
  EXPECT_NEAR((*a - *b).norm(), 0.0, 1e-12);
  EXPECT_FALSE(law->tracking(s, s_ref, Vec2<double>(NAN, 0.0), 0.0));
  EXPECT_FALSE(law->depth_tracking(s, s_ref, s_ref_dot, d0, NAN, 0.0));
}

}  // namespace
