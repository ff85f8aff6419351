#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <numbers>
#include <random>
#include <trocar/control/identification.hpp>
#include <trocar/control/interaction.hpp>
#include <trocar/control/jacobian_estimators.hpp>
#include <trocar/control/jacobian_monitor.hpp>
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

Mat2<double> mat2(double a, double b, double cc, double d) {
  Mat2<double> m;
  m << a, b, cc, d;
  return m;
}

TEST(Identification, Eq9AndLeastSquaresAreExactOnALinearPlant) {
  const Mat2<double> J = mat2(420, -35, 60, 380);
  const auto e9 = c::jacobian_from_axis_moves<double>(0.01, J.col(0) * 0.01, -0.02, J.col(1) * -0.02);
  ASSERT_TRUE(e9);
  EXPECT_LT((e9->J - J).norm(), 1e-10);
  EXPECT_NEAR(e9->condition, c::condition_number_2x2<double>(J), 1e-9);
  c::JacobianLeastSquares<double> ls;
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 0.01);
  for (int i = 0; i < 10; ++i) {
    const Vec2<double> dq(n(rng), n(rng));
    ASSERT_TRUE(ls.add(dq, J * dq));
  }
  const auto e = ls.solve();
  ASSERT_TRUE(e);
  EXPECT_LT((e->J - J).norm(), 1e-9 * J.norm());
  EXPECT_LT(e->residual_rms, 1e-6);  // from sums of squares: ~sqrt(eps) of |ds| ~ 4 px
  EXPECT_EQ(e->moves, 10);
  // Errors: too few moves, one axis only, no motion, NaN.
  c::JacobianLeastSquares<double> one_axis;
  EXPECT_EQ(one_axis.solve().code(), Errc::kInsufficientData);
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(one_axis.add(Vec2<double>(0.01 * (i + 1), 0), Vec2<double>(4, 1)));
  EXPECT_EQ(one_axis.solve().code(), Errc::kSingular);
  EXPECT_EQ(one_axis.add(Vec2<double>(std::nan(""), 0), Vec2<double>(0, 0)).code(), Errc::kNotFinite);
  EXPECT_EQ(one_axis.moves(), 4);
  EXPECT_EQ((c::jacobian_from_axis_moves<double>(0.0, Vec2<double>(1, 0), 0.01, Vec2<double>(0, 1)).code()),
            Errc::kInvalidArgument);
  EXPECT_EQ((c::jacobian_from_axis_moves<double>(0.01, Vec2<double>(1, 2), 0.01, Vec2<double>(2, 4)).code()),
            Errc::kSingular);
}

TEST(Identification, PlanSequenceTimingAndErrors) {
  c::IdentificationConfig<double> cfg;
  cfg.omega = 0.1;
  cfg.move_time = 0.1;
  cfg.hold_time = 0.04;
  cfg.cycles = 2;
  auto plan = *c::IdentificationPlan<double>::create(cfg);
  EXPECT_EQ(plan.total_moves(), 8);
  EXPECT_NEAR(plan.duration(), 8 * 0.14, 1e-12);
  const Mat2<double> J = mat2(400, 20, -30, 350);
  Vec2<double> s(300, 200);
  const double dt = 0.02;
  int cycles = 0;
  double t = 0;
  std::vector<Vec3<double>> refs;
  while (!plan.done() && cycles < 1000) {
    const auto W = plan.update(t, s);
    ASSERT_TRUE(W);
    refs.push_back(*W);
    s += J * W->head<2>() * dt;
    t += dt;
    ++cycles;
  }
  ASSERT_TRUE(plan.done());
  // 8 moves of 5 samples and 7 holds of 2 samples; the first move starts at once, the call that
  // ends the last move returns zero.
  EXPECT_EQ(cycles, 8 * 5 + 7 * 2 + 1);
  EXPECT_EQ(refs.front(), Vec3<double>(0.1, 0, 0));
  for (const auto& r : refs) EXPECT_EQ(r.z(), 0.0);
  EXPECT_EQ(*plan.update(t, s), Vec3<double>::Zero());
  const auto e = plan.result();
  ASSERT_TRUE(e);
  EXPECT_LT((e->J - J).norm(), 1e-9 * J.norm());
  EXPECT_EQ(e->moves, 8);
  EXPECT_LT((s - Vec2<double>(300, 200)).norm(), 1e-9);  // back and forth: back at the start
  EXPECT_EQ(plan.update(t + 1, Vec2<double>(std::nan(""), 0)).code(), Errc::kNotFinite);
  plan.reset();
  ASSERT_TRUE(plan.update(1.0, s));
  EXPECT_EQ(plan.update(0.5, s).code(), Errc::kInvalidArgument);
  cfg.cycles = 0;
  EXPECT_EQ(c::IdentificationPlan<double>::create(cfg).code(), Errc::kInvalidArgument);
  cfg.cycles = 1;
  cfg.omega = -1;
  EXPECT_EQ(c::IdentificationPlan<double>::create(cfg).code(), Errc::kInvalidArgument);
}

// The identification on the simulator with breathing (the organ moves 3 mm peak along its normal,
// period 4 s) and 0.3 px detector noise: the tool pivots about O_Q at 50 Hz as the plan says.
struct BreathingScene {
  trocar::sim::PinholeCamera<double> camera =
      *trocar::sim::PinholeCamera<double>::create(trocar::sim::pal_intrinsics<double>(1.0));
  trocar::sim::Organ<double> organ =
      *trocar::sim::Organ<double>::plane(Vec3<double>::Zero(), Vec3<double>::UnitZ());
  Vec3<double> oq{0.10, 0.05, 0.20};
  Mat3<double> R_WL{Mat3<double>::Identity()};

  explicit BreathingScene(double phase) {
    camera.set_pose(trocar::sim::look_at<double>(Vec3<double>(0.0, -0.05, 0.10), Vec3<double>(0, 0, 0)));
    trocar::sim::Breathing<double> b;
    b.amplitude = 0.003;
    b.period = 4.0;
    b.phase = phase;
    organ = *trocar::sim::Organ<double>::plane(Vec3<double>::Zero(), Vec3<double>::UnitZ(), b);
    const Vec3<double> z = (Vec3<double>(0.01, 0.005, 0) - oq).normalized();
    const Vec3<double> x = (Vec3<double>::UnitX() - z * z.x()).normalized();
    R_WL << x, z.cross(x), z;
  }
  [[nodiscard]] Vec2<double> spot(double t) const {
    return *camera.project(organ.intersect(oq, R_WL.col(2), t)->point);
  }
  // J_omega at the organ's rest position (eq. (11)).
  [[nodiscard]] Mat2<double> true_jacobian() const {
    const auto hit = organ.intersect(oq, R_WL.col(2), -b_time());
    const Mat3<double> R_cw = camera.T_cam_world().linear();
    return *c::laparoscope_jacobian_omega<double>(
        camera.A(), Mat3<double>(R_cw * R_WL), hit->t, (camera.T_cam_world() * hit->point).z(),
        *camera.project(hit->point), Vec3<double>(R_cw * hit->normal));
  }
  // A time at which the breathing displacement is zero.
  [[nodiscard]] double b_time() const {
    return organ.breathing().phase / (2 * std::numbers::pi) * organ.breathing().period;
  }
};

struct IdentificationRun {
  Mat2<double> J_true, J_hat;
  double breathing_px{0};  // peak image displacement of the spot by breathing, tool still
  double q{0};             // rotation of one move (rad)
  int moves{0};
};

IdentificationRun identify(double phase, const c::IdentificationConfig<double>& cfg, double sigma,
                           std::mt19937& rng) {
  BreathingScene sc(phase);
  IdentificationRun out;
  out.J_true = sc.true_jacobian();
  const Vec2<double> rest = sc.spot(-sc.b_time());
  for (int i = 0; i < 400; ++i)
    out.breathing_px = std::max(out.breathing_px, (sc.spot(0.01 * i) - rest).norm());
  auto plan = *c::IdentificationPlan<double>::create(cfg);
  std::normal_distribution<double> noise(0.0, sigma);
  const double dt = 0.02;
  double t = 0;
  for (int k = 0; k < 5000 && !plan.done(); ++k, t += dt) {
    const Vec2<double> meas = sc.spot(t) + Vec2<double>(noise(rng), noise(rng));
    const auto W = plan.update(t, meas);
    EXPECT_TRUE(W);
    sc.R_WL = sc.R_WL * trocar::so3::exp<double>(Vec3<double>(W->x() * dt, W->y() * dt, 0.0));
  }
  EXPECT_TRUE(plan.done());
  const auto e = plan.result();
  EXPECT_TRUE(e);
  out.J_hat = e->J;
  out.q = cfg.omega * cfg.move_time;
  out.moves = e->moves;
  return out;
}

// Bound on |J_hat - J|_F: each back-and-forth pair sees the breathing b(t) only through its second
// difference |2 b(t1) - b(t0) - b(t2)| <= 4 A sin^2(pi Delta T / T), divided by 2 q per column; the
// pixel noise gives sqrt(6) sigma / (2 q) per component and pair, averaged over the N pairs of a
// column. Two columns (sqrt 2), 3 sigma for the noise, 10 % for J's change over the moves.
double error_bound(const IdentificationRun& r, double move_time, double sigma) {
  const double breathing =
      4 * r.breathing_px * std::pow(std::sin(std::numbers::pi * move_time / 4.0), 2) / (2 * r.q);
  const double pairs = r.moves / 4.0;
  const double noise = 3 * std::sqrt(2.0) * std::sqrt(6.0) * sigma / (2 * r.q * std::sqrt(pairs));
  return std::sqrt(2.0) * breathing + noise + 0.1 * breathing;
}

TEST(Identification, RejectsBreathingWithinTheBoundFromItsSecondDifference) {
  std::mt19937 rng(11);
  const double sigma = 0.3;
  // Slow procedure (Fig. 14 top): 6 cycles of 0.2 s moves spread over 1.2 breathing periods.
  c::IdentificationConfig<double> slow;
  slow.omega = 0.05;
  slow.move_time = 0.2;
  slow.cycles = 6;
  // Fast procedure (Fig. 14 bottom): one cycle of 0.1 s moves between two breaths.
  c::IdentificationConfig<double> fast;
  fast.omega = 0.1;
  fast.move_time = 0.1;
  fast.cycles = 1;
  double worst_eq9 = 0;
  for (int i = 0; i < 12; ++i) {
    const double phase = 2 * std::numbers::pi * i / 12.0;
    for (const auto* cfg : {&slow, &fast}) {
      const IdentificationRun r = identify(phase, *cfg, sigma, rng);
      const double bound = error_bound(r, cfg->move_time, sigma);
      ASSERT_GT(r.breathing_px, 5.0);  // the disturbance is real
      EXPECT_LT((r.J_hat - r.J_true).norm(), bound) << "phase " << phase << " moves " << r.moves;
      EXPECT_LT(bound, 0.12 * r.J_true.norm());  // and the bound says something
    }
    // Eq. (9) with one one-way move per axis sees the first difference of the breathing.
    BreathingScene sc(phase);
    const Mat2<double> J = sc.true_jacobian();
    const double q = slow.omega * slow.move_time;
    const Vec2<double> bx = sc.spot(0.2) - sc.spot(0.0), by = sc.spot(0.4) - sc.spot(0.2);
    const auto e9 = c::jacobian_from_axis_moves<double>(q, Vec2<double>(J.col(0) * q + bx), q,
                                                        Vec2<double>(J.col(1) * q + by));
    ASSERT_TRUE(e9);
    worst_eq9 = std::max(worst_eq9, (e9->J - J).norm() / J.norm());
  }
  EXPECT_GT(worst_eq9, 0.2);  // averaging matters: single moves are off by more than 20 %
}

// A Jacobian that drifts (the endoscope rotates 60 degrees about its axis over 20 s); the steps
// are random small rotations with 0.2 px noise.
template <class Estimator>
double track_drift(Estimator& est, std::mt19937& rng, double outlier_rate = 0.0) {
  const Mat2<double> J0 = mat2(400, 30, -20, 360);
  std::normal_distribution<double> n(0.0, 0.2), q(0.0, 0.01);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  double err = 0;
  for (int k = 0; k < 1000; ++k) {
    const double a = 1.047 * k / 1000.0;
    const Mat2<double> R = mat2(std::cos(a), -std::sin(a), std::sin(a), std::cos(a));
    const Mat2<double> J = R * J0;
    const Vec2<double> dq(q(rng), q(rng));
    Vec2<double> ds = J * dq + Vec2<double>(n(rng), n(rng));
    if (u(rng) < outlier_rate) ds += Vec2<double>(40, -30);
    EXPECT_TRUE(est.update(dq, ds));
    err = (est.jacobian() - J).norm() / J.norm();
  }
  return err;
}

static_assert(c::JacobianEstimator<c::BroydenEstimator<double, 2, 2>>);
static_assert(c::JacobianEstimator<c::RlsEstimator<double, 2, 2>>);
static_assert(c::JacobianEstimator<c::RlsEstimator<float, 8, 6>>);

TEST(Estimators, TrackADriftingJacobian) {
  const Mat2<double> J0 = mat2(400, 30, -20, 360);
  std::mt19937 rng(21);
  // Without an update the 60-degree drift leaves an error of |R - I| = 2 sin(30 deg) ~ 100 %.
  auto broyden = *c::BroydenEstimator<double, 2, 2>::create(J0, 0.5, 1e-3);
  EXPECT_LT(track_drift(broyden, rng), 0.05);
  EXPECT_GT(broyden.skipped(), 0);
  // Forgetting 0.9: a memory of ~10 steps, a lag of ~1 % against the drift of 0.06 degree/step.
  c::RlsConfig<double> cfg;
  cfg.forgetting = 0.9;
  auto rls = *c::RlsEstimator<double, 2, 2>::create(J0, cfg);
  EXPECT_LT(track_drift(rls, rng), 0.03);
  EXPECT_LE(rls.covariance().trace(), 1e4 * (1 + 1e-12));
  // 5 % outliers of 50 px: plain RLS is thrown off, the Huber variant is not.
  auto plain = *c::RlsEstimator<double, 2, 2>::create(J0, cfg);
  auto huber = *c::make_huber_estimator<double, 2, 2>(J0, 1.0, cfg);
  std::mt19937 rng_a(22), rng_b(22);
  const double e_plain = track_drift(plain, rng_a, 0.05);
  const double e_huber = track_drift(huber, rng_b, 0.05);
  EXPECT_LT(e_huber, 0.05);
  EXPECT_LT(e_huber, 0.5 * e_plain);
}

TEST(Estimators, AntiWindupBoundsTheCovarianceWithoutMotion) {
  c::RlsConfig<double> cfg;
  cfg.forgetting = 0.9;
  cfg.max_trace = 500;
  auto rls = *c::RlsEstimator<double, 2, 2>::create(mat2(400, 0, 0, 400), cfg);
  for (int k = 0; k < 500; ++k) ASSERT_TRUE(rls.update(Vec2<double>(0, 0), Vec2<double>(0.1, -0.1)));
  EXPECT_LE(rls.covariance().trace(), 500 * (1 + 1e-12));  // 0.9^-500 unbounded otherwise
  EXPECT_LT((rls.jacobian() - mat2(400, 0, 0, 400)).norm(), 1e-12);
  EXPECT_EQ(rls.update(Vec2<double>(std::nan(""), 0), Vec2<double>(0, 0)).code(), Errc::kNotFinite);
  cfg.forgetting = 1.5;
  EXPECT_EQ((c::RlsEstimator<double, 2, 2>::create(mat2(1, 0, 0, 1), cfg).code()), Errc::kInvalidArgument);
  EXPECT_EQ((c::BroydenEstimator<double, 2, 2>::create(mat2(1, 0, 0, 1), 0.0, 1e-3).code()),
            Errc::kInvalidArgument);
  EXPECT_EQ((c::make_huber_estimator<double, 2, 2>(mat2(1, 0, 0, 1), 0.0).code()), Errc::kInvalidArgument);
  // No allocation per update.
  auto big =
      *c::RlsEstimator<double, 8, 6>::create(Eigen::Matrix<double, 8, 6>::Ones(), c::RlsConfig<double>{});
  trocar::test::AllocationCounter counter;
  for (int k = 0; k < 100; ++k)
    ASSERT_TRUE(
        big.update(Eigen::Matrix<double, 6, 1>::Constant(0.01 * k), Eigen::Matrix<double, 8, 1>::Ones()));
  EXPECT_EQ(counter.count(), 0u);
}

TEST(Monitor, FiresOnResidualLineAndDefinitenessButNotOtherwise) {
  auto mon = *c::JacobianMonitor<double>::create(c::MonitorConfig<double>{});
  const Mat2<double> J = mat2(400, 30, -20, 360);
  std::mt19937 rng(31);
  std::normal_distribution<double> n(0.0, 0.3), q(0.0, 0.005);
  // Good model, straight path, small noise: nothing fires.
  ASSERT_TRUE(mon.start_path(Vec2<double>(100, 100), Vec2<double>(300, 200)));
  for (int k = 0; k < 200; ++k) {
    const Vec2<double> dq(q(rng), q(rng));
    ASSERT_TRUE(mon.step(dq, J * dq + Vec2<double>(n(rng), n(rng)), J));
    const double t = k / 200.0;
    ASSERT_TRUE(mon.on_path(Vec2<double>(100 + 200 * t + n(rng), 100 + 100 * t + n(rng))));
  }
  ASSERT_TRUE(mon.check_model(J * 1.3, J));
  EXPECT_FALSE(mon.needs_reidentification()) << int(mon.flags());
  // The endoscope rotates 90 degrees: the residual grows.
  const Mat2<double> R90 = mat2(0, -1, 1, 0);
  for (int k = 0; k < 50; ++k) {
    const Vec2<double> dq(q(rng), q(rng));
    ASSERT_TRUE(mon.step(dq, R90 * J * dq, J));
  }
  EXPECT_TRUE(mon.has(c::MonitorFlag::kResidual));
  EXPECT_FALSE(mon.has(c::MonitorFlag::kOffLine));
  mon.clear();
  // The spot curves away from the line.
  ASSERT_TRUE(mon.on_path(Vec2<double>(200, 190)));
  EXPECT_TRUE(mon.has(c::MonitorFlag::kOffLine));
  EXPECT_NEAR(mon.off_line(), 40 * 2 / std::sqrt(5.0), 1e-9);
  mon.clear();
  // J J_hat^-1 = R(100 deg): its symmetric part is cos(100 deg) I < 0.
  const double a = 100 * std::numbers::pi / 180;
  ASSERT_TRUE(mon.check_model(mat2(std::cos(a), -std::sin(a), std::sin(a), std::cos(a)) * J, J));
  EXPECT_TRUE(mon.has(c::MonitorFlag::kNotPositiveDefinite));
  EXPECT_NEAR(mon.margin(), std::cos(a), 1e-12);
  // 60 degrees keeps it positive (cos 60 = 0.5), as the paper found.
  const auto m60 = c::positive_definite_margin<double>(mat2(0.5, -0.866, 0.866, 0.5) * J, J);
  ASSERT_TRUE(m60);
  EXPECT_NEAR(*m60, 0.5, 1e-9);
  EXPECT_EQ(c::positive_definite_margin<double>(J, mat2(1, 2, 2, 4)).code(), Errc::kSingular);
  EXPECT_EQ(mon.step(Vec2<double>(std::nan(""), 0), Vec2<double>(0, 0), J).code(), Errc::kNotFinite);
  c::MonitorConfig<double> bad;
  bad.smoothing = 0;
  EXPECT_EQ(c::JacobianMonitor<double>::create(bad).code(), Errc::kInvalidArgument);
}

// Moves under a drift that grows linearly in time (a breathing flank): the drift model separates it
// from the moves; with 0.3 px noise the estimate is within a few sigma of the noise's effect on J
// (sigma / |dq| ~ 0.3 px / 0.03 rad = 10 px/rad per element).
TEST(Identification, DriftModelSeparatesALinearDriftFromTheMoves) {
  const Mat2<double> J = (Mat2<double>() << 300.0, -40.0, 30.0, 260.0).finished();
  const Vec2<double> b(2.0, -1.5), cdot(3.0, 2.0);  // px per move, px per move per s
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0.0, 0.3);
  const std::array<std::array<double, 2>, 8> pat{
      {{1, 0}, {0, 1}, {0, -1}, {-1, 0}, {-1, 0}, {0, -1}, {0, 1}, {1, 0}}};
  trocar::control::JacobianDriftLeastSquares<double> drift;
  trocar::control::JacobianLeastSquares<double> plain;
  for (std::size_t i = 0; i < pat.size(); ++i) {
    const Vec2<double> dq(0.03 * pat[i][0], 0.03 * pat[i][1]);
    const double t = 0.18 * static_cast<double>(i) - 0.63;
    const Vec2<double> ds = J * dq + b + cdot * t + Vec2<double>(n(rng), n(rng));
    ASSERT_TRUE(drift.add(dq, ds, t));
    ASSERT_TRUE(plain.add(dq, ds));
  }
  auto e = drift.solve();
  auto p = plain.solve();
  ASSERT_TRUE(e && p);
  EXPECT_LT((e->J - J).norm(), 40.0);
  // The symmetric pattern cancels the drift in J for both; only the drift model explains the
  // displacements, so only its residual can tell a good identification from a bad one.
  EXPECT_LT(e->residual_rms, 0.6);
  EXPECT_GT(p->residual_rms, 1.5);
  EXPECT_EQ(e->moves, 8);
  // Errors: too few moves, non-finite input, moves along one axis only.
  trocar::control::JacobianDriftLeastSquares<double> few, one_axis;
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(few.add(Vec2<double>(0.03, 0.0), Vec2<double>(9.0, 1.0), i * 0.1));
  EXPECT_EQ(few.solve().code(), Errc::kInsufficientData);
  EXPECT_FALSE(few.add(Vec2<double>(NAN, 0.0), Vec2<double>::Zero(), 0.0));
  for (int i = 0; i < 8; ++i)
    ASSERT_TRUE(one_axis.add(Vec2<double>(i % 2 ? 0.03 : -0.03, 0.0), Vec2<double>(9.0, 1.0), i * 0.1));
  EXPECT_EQ(one_axis.solve().code(), Errc::kSingular);
}

}  // namespace
