#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <trocar/control/ibvs.hpp>
#include <trocar/core/lie.hpp>

#include "alloc_counter.hpp"

namespace {

using trocar::Errc;
using trocar::Pose3;
using trocar::Vec3;
using trocar::Vec6;
namespace c = trocar::control;

// Four points seen by a camera in normalised coordinates; the camera moves with the twist v =
// (linear, angular) in its own frame: T_world_cam <- T_world_cam exp(v dt).
using Task = c::IbvsTask<double, 8, 6>;
using F8 = Task::Features;
using L86 = Task::Interaction;

struct PointScene {
  Vec3<double> P_world[4] = {{-0.05, -0.05, 0}, {0.05, -0.05, 0}, {0.05, 0.05, 0}, {-0.05, 0.05, 0}};
  Pose3<double> T_world_cam{Pose3<double>::Identity()};

  void features(F8& s, L86& L) const {
    const Pose3<double> T_cam_world = T_world_cam.inverse();
    for (int i = 0; i < 4; ++i) {
      const Vec3<double> p = T_cam_world * P_world[i];
      const double x = p.x() / p.z(), y = p.y() / p.z(), iz = 1.0 / p.z();
      s(2 * i) = x;
      s(2 * i + 1) = y;
      L.row(2 * i) << -iz, 0, x * iz, x * y, -(1 + x * x), y;
      L.row(2 * i + 1) << 0, -iz, y * iz, 1 + y * y, -x * y, -x;
    }
  }
  void move(const Vec6<double>& v, double dt) {
    T_world_cam = T_world_cam * trocar::se3::exp<double>(Vec6<double>(v * dt));
  }
};

Pose3<double> camera_at(const Vec3<double>& eye, const Vec3<double>& rot) {
  // Looking down -z of the world at the points (z = 0) from above, rotated by `rot`.
  Pose3<double> T = Pose3<double>::Identity();
  Eigen::Matrix3d R;
  R << 1, 0, 0, 0, -1, 0, 0, 0, -1;
  T.linear() = R * trocar::so3::exp<double>(rot);
  T.translation() = eye;
  return T;
}

struct Goal {
  F8 s_star;
  L86 L_star;
};

Goal goal() {
  PointScene g;
  g.T_world_cam = camera_at(Vec3<double>(0, 0, 0.3), Vec3<double>::Zero());
  Goal out;
  g.features(out.s_star, out.L_star);
  return out;
}

double run(Task& task, PointScene& sc, int cycles, double dt, double lambda_expected, bool check_rate) {
  F8 s;
  L86 L;
  sc.features(s, L);
  const double e0 = (s - task.desired()).norm();
  double e = e0;
  for (int k = 1; k <= cycles; ++k) {
    const auto v = task.compute(s, L, k * dt);
    EXPECT_TRUE(v) << v.error().message;
    if (!v) return 1e9;
    sc.move(*v, dt);
    sc.features(s, L);
    const double en = (s - task.desired()).norm();
    // With L current and a small step the error decays as exp(-lambda t) to first order in dt.
    if (check_rate) {
      EXPECT_LT(en, e0 * std::exp(-lambda_expected * k * dt) * 1.05 + 1e-9) << k;
    }
    e = en;
  }
  return e / e0;
}

TEST(Ibvs, CurrentInteractionConvergesExponentially) {
  const Goal g = goal();
  c::IbvsConfig<double> cfg;
  cfg.gain = *c::AdaptiveGain<double>::constant(1.0);
  auto task = *Task::create(cfg);
  ASSERT_TRUE(task.set_desired(g.s_star, g.L_star));
  PointScene sc;
  sc.T_world_cam = camera_at(Vec3<double>(0.03, -0.02, 0.4), Vec3<double>(0.1, -0.1, 0.4));
  EXPECT_LT(run(task, sc, 600, 0.01, 1.0, true), 1.05 * std::exp(-6.0));
  EXPECT_EQ(task.diagnostics().rank, 6);
  EXPECT_GT(task.diagnostics().singular_values(5), 0.0);
  EXPECT_GE(task.diagnostics().singular_values(0), task.diagnostics().singular_values(5));
  EXPECT_NEAR(task.diagnostics().condition,
              task.diagnostics().singular_values(0) / task.diagnostics().singular_values(5), 1e-9);
}

TEST(Ibvs, DesiredMeanAndAdaptiveGainConverge) {
  const Goal g = goal();
  for (const auto choice : {c::InteractionChoice::kDesired, c::InteractionChoice::kMean}) {
    c::IbvsConfig<double> cfg;
    cfg.interaction = choice;
    cfg.gain = *c::AdaptiveGain<double>::create(4.0, 0.5, 30.0);
    auto task = *Task::create(cfg);
    ASSERT_TRUE(task.set_desired(g.s_star, g.L_star));
    PointScene sc;
    sc.T_world_cam = camera_at(Vec3<double>(0.02, 0.01, 0.35), Vec3<double>(0.05, 0.05, 0.3));
    EXPECT_LT(run(task, sc, 1500, 0.01, 0.0, false), 1e-3) << int(choice);
  }
  // The adaptive gain: lambda(0), lambda(inf), slope at 0.
  const auto lam = *c::AdaptiveGain<double>::create(4.0, 0.5, 30.0);
  EXPECT_DOUBLE_EQ(lam(0.0), 4.0);
  EXPECT_NEAR(lam(1e6), 0.5, 1e-12);
  EXPECT_NEAR((lam(1e-7) - lam(0.0)) / 1e-7, -30.0, 1e-4);
  EXPECT_EQ(lam.slope_at_zero(), 30.0);
  EXPECT_EQ(c::AdaptiveGain<double>::create(0.5, 4.0, 30.0).code(), Errc::kInvalidArgument);
  EXPECT_EQ(c::AdaptiveGain<double>::create(4.0, 0.5, 0.0).code(), Errc::kInvalidArgument);
  EXPECT_EQ(c::AdaptiveGain<double>::constant(0.0).code(), Errc::kInvalidArgument);
}

TEST(Ibvs, SmoothStartBeginsAtZeroAndJoinsTheLaw) {
  const Goal g = goal();
  c::IbvsConfig<double> cfg;
  cfg.smooth_start = 5.0;
  auto smooth = *Task::create(cfg);
  cfg.smooth_start = 0.0;
  auto plain = *Task::create(cfg);
  ASSERT_TRUE(smooth.set_desired(g.s_star));
  ASSERT_TRUE(plain.set_desired(g.s_star));
  PointScene sc;
  sc.T_world_cam = camera_at(Vec3<double>(0.03, -0.02, 0.4), Vec3<double>(0.1, -0.1, 0.4));
  F8 s;
  L86 L;
  sc.features(s, L);
  const auto v0 = smooth.compute(s, L, 2.0);
  ASSERT_TRUE(v0);
  EXPECT_LT(v0->norm(), 1e-15);  // v(t0) = 0: no velocity jump at the start
  // At t0 + 2 s the start term is exp(-10) of the first velocity.
  const auto vs = smooth.compute(s, L, 4.0);
  const auto vp = plain.compute(s, L, 4.0);
  ASSERT_TRUE(vs && vp);
  EXPECT_LT((*vs - *vp).norm(), 1e-4 * vp->norm());
  EXPECT_EQ(smooth.compute(s, L, 1.0).code(), Errc::kInvalidArgument);  // before the start
}

// One point (2 features) and 6 DoF: a 4-dimensional null space. A secondary velocity projected on
// it does not change the features' rate, so the main task is undisturbed.
TEST(Ibvs, SecondaryTaskStaysInTheNullSpace) {
  using T26 = c::IbvsTask<double, 2, 6>;
  c::IbvsConfig<double> cfg;
  auto task = *T26::create(cfg);
  ASSERT_TRUE(task.set_desired(T26::Features(0.01, -0.02)));
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0.0, 1.0);
  for (int i = 0; i < 50; ++i) {
    const double x = 0.2 * n(rng), y = 0.2 * n(rng), iz = 1.0 / (0.2 + std::abs(n(rng)));
    T26::Interaction L;
    L << -iz, 0, x * iz, x * y, -(1 + x * x), y, 0, -iz, y * iz, 1 + y * y, -x * y, -x;
    const T26::Features s(x, y);
    T26::Velocity q2;
    for (int k = 0; k < 6; ++k) q2(k) = n(rng);
    task.restart();
    const auto v_main = task.compute(s, L, 0.0);
    const auto v_both = task.compute(s, L, 0.0, &q2);
    ASSERT_TRUE(v_main && v_both);
    EXPECT_LT((L * (*v_both - *v_main)).norm(), 1e-12 * q2.norm() * L.norm());
    EXPECT_GT((*v_both - *v_main).norm(), 0.1 * q2.norm());  // it does move the robot
    EXPECT_EQ(task.diagnostics().rank, 2);
    const T26::Projector& P = task.null_space_projector();
    EXPECT_LT((P * P - P).norm(), 1e-10);
    EXPECT_NEAR(P.trace(), 4.0, 1e-10);
  }
}

TEST(Ibvs, RankDeficiencyIsAnErrorUnlessDamped) {
  using T46 = c::IbvsTask<double, 4, 6>;
  // Two coincident points: 4 rows of rank 2.
  const double x = 0.1, y = -0.05, iz = 2.0;
  T46::Interaction L;
  L.row(0) << -iz, 0, x * iz, x * y, -(1 + x * x), y;
  L.row(1) << 0, -iz, y * iz, 1 + y * y, -x * y, -x;
  L.row(2) = L.row(0);
  L.row(3) = L.row(1);
  c::IbvsConfig<double> cfg;
  auto task = *T46::create(cfg);
  ASSERT_TRUE(task.set_desired(T46::Features::Zero()));
  const T46::Features s(x, y, x, y);
  EXPECT_EQ(task.compute(s, L, 0.0).code(), Errc::kSingular);
  cfg.damping = 0.05;
  auto damped = *T46::create(cfg);
  ASSERT_TRUE(damped.set_desired(T46::Features::Zero()));
  const auto v = damped.compute(s, L, 0.0);
  ASSERT_TRUE(v);
  EXPECT_EQ(damped.diagnostics().rank, 2);
  EXPECT_LT(damped.diagnostics().singular_values(3), 1e-6 * damped.diagnostics().singular_values(0));
  // The damped step still reduces the error: e_dot = -lambda L L^+ e points against e.
  EXPECT_LT((L * *v).dot(s), 0.0);
  cfg.damping = 0.0;
  cfg.required_rank = 2;
  auto rank2 = *T46::create(cfg);
  ASSERT_TRUE(rank2.set_desired(T46::Features::Zero()));
  EXPECT_TRUE(rank2.compute(s, L, 0.0));
  // kDesired with a singular L* fails at set_desired.
  cfg.required_rank = -1;
  cfg.interaction = c::InteractionChoice::kDesired;
  auto desired = *T46::create(cfg);
  EXPECT_EQ(desired.set_desired(T46::Features::Zero(), L).code(), Errc::kSingular);
}

TEST(Ibvs, BadInputAndSettings) {
  c::IbvsConfig<double> cfg;
  auto task = *Task::create(cfg);
  F8 s = F8::Zero();
  L86 L = goal().L_star;
  EXPECT_EQ(task.compute(s, L, 0.0).code(), Errc::kInvalidArgument);  // no set point
  ASSERT_TRUE(task.set_desired(goal().s_star));
  s(3) = std::nan("");
  EXPECT_EQ(task.compute(s, L, 0.0).code(), Errc::kNotFinite);
  s(3) = 0;
  L(2, 2) = INFINITY;
  EXPECT_EQ(task.compute(s, L, 0.0).code(), Errc::kNotFinite);
  L = goal().L_star;
  EXPECT_EQ(task.compute(s, L, std::nan("")).code(), Errc::kNotFinite);
  EXPECT_EQ(task.compute(s, L86::Zero(), 0.0).code(), Errc::kSingular);
  cfg.rank_tolerance = 0;
  EXPECT_EQ(Task::create(cfg).code(), Errc::kInvalidArgument);
  cfg = {};
  cfg.damping = -1;
  EXPECT_EQ(Task::create(cfg).code(), Errc::kInvalidArgument);
  cfg = {};
  cfg.required_rank = 7;
  EXPECT_EQ(Task::create(cfg).code(), Errc::kInvalidArgument);
  // The law-level bound scales v uniformly.
  cfg = {};
  cfg.max_speed = 0.01;
  auto bounded = *Task::create(cfg);
  ASSERT_TRUE(bounded.set_desired(goal().s_star));
  PointScene sc;
  sc.T_world_cam = camera_at(Vec3<double>(0.03, -0.02, 0.4), Vec3<double>(0.1, -0.1, 0.4));
  sc.features(s, L);
  const auto vb = bounded.compute(s, L, 0.0);
  const auto vf = task.compute(s, L, 0.0);
  ASSERT_TRUE(vb && vf);
  EXPECT_NEAR(vb->norm(), 0.01, 1e-12);
  EXPECT_TRUE(bounded.diagnostics().bounded);
  EXPECT_NEAR(vb->normalized().dot(vf->normalized()), 1.0, 1e-12);
}

TEST(Ibvs, OneCycleAllocatesNothing) {
  const Goal g = goal();
  c::IbvsConfig<double> cfg;
  cfg.smooth_start = 1.0;
  auto task = *Task::create(cfg);
  ASSERT_TRUE(task.set_desired(g.s_star, g.L_star));
  PointScene sc;
  sc.T_world_cam = camera_at(Vec3<double>(0.03, -0.02, 0.4), Vec3<double>(0.1, -0.1, 0.4));
  F8 s;
  L86 L;
  sc.features(s, L);
  const Task::Velocity q2 = Task::Velocity::Ones();
  trocar::test::AllocationCounter counter;
  double acc = 0;
  for (int k = 0; k < 100; ++k) acc += task.compute(s, L, 0.01 * k, &q2)->norm();
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_GT(acc, 0.0);
  // Float instantiates and agrees with double to ~cond(L)^2 eps_float (the Gram matrix squares the
  // conditioning).
  c::IbvsConfig<float> cf;
  auto tf = *c::IbvsTask<float, 8, 6>::create(cf);
  ASSERT_TRUE(tf.set_desired(g.s_star.cast<float>()));
  auto td = *Task::create(c::IbvsConfig<double>{});
  ASSERT_TRUE(td.set_desired(g.s_star));
  const auto vf = tf.compute(s.cast<float>(), L.cast<float>(), 0.0f);
  const auto vd = td.compute(s, L, 0.0);
  ASSERT_TRUE(vf && vd);
  const double cond = td.diagnostics().condition;
  EXPECT_LT((vf->cast<double>() - *vd).norm(), 2 * cond * cond * 6e-8 * vd->norm());
}

}  // namespace
