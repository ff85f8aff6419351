// Tests of the trifocal steering law (Tamadazte 2014 eq. (11)-(22)) on the simulated mirror rig of
// trocar/sim/mirror.hpp: the beam of eq. (16), convergence from random starts to random targets with
// the exact and the coarse calibration of §V.B, the exponential decay of eq. (21), straight image
// paths in both cameras, on the plane and on the 5 mm hills, the robustness to calibration errors,
// degenerate inputs and the allocation-free cycle.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <trocar/control/trifocal_steering.hpp>
#include <trocar/sim/mirror.hpp>

#include "alloc_counter.hpp"
#include "steer_scene.hpp"

namespace {

using namespace trocar;

constexpr double kNoise = 0.2;   // pixel noise of the rig (sigma, per axis)
constexpr double kLambda = 5.0;  // gain of eq. (21), 1/s
constexpr double kTol = 0.5;     // convergence: both image errors below this (pixels)
#ifdef TROCAR_SANITIZE
constexpr int kTrials = 4;
#else
constexpr int kTrials = 25;
#endif

/// The coarse calibration of the tests (Tamadazte 2014 §V.B guesses the poses; here every camera's
/// position is off by 3 mm, its orientation by 2.9 degrees, its focal length by up to 10 % and its
/// principal point by up to 20 px, and D is identified in the images with those F).
constexpr test::CalibrationError kCoarse{0.003, 0.05, 0.1, 20.0};

CommandGate<2> mirror_gate(const sim::MirrorRig& rig) {
  CommandLimits<2> l;
  l.max_velocity = Vec2<double>::Constant(rig.mirror().limits().max_rate);
  l.max_acceleration = Vec2<double>::Constant(50.0);
  return *CommandGate<2>::create(l, rig.frame_period_s());
}

/// Iterations for a first-order discrete decay of gain g = lambda dt from e0 to tol.
int decay_iterations(double e0, double g, double tol) {
  return static_cast<int>(std::ceil(std::log(e0 / tol) / -std::log(1.0 - g)));
}

struct SteerSetup {
  sim::MirrorRig rig;
  test::RigFundamentals f;
  control::TrifocalSteeringLaw<double> law;
};

SteerSetup make_setup(sim::OrganShape shape, const test::CalibrationError& err, std::uint64_t seed,
                      double lambda = kLambda) {
  auto rig = sim::make_default_mirror_rig(shape, test::rig_options(kNoise, seed));
  Rng rng(seed + 100);
  const test::RigFundamentals f = test::rig_fundamentals(*rig, err, rng);
  auto D = test::identify_d(*rig, f);
  control::TrifocalSteeringConfig cfg;
  cfg.lambda = lambda;
  auto law = control::TrifocalSteeringLaw<double>::create(
      control::TrifocalCalibration<double>{f.F_0L, f.F_0R, *D}, cfg);
  return SteerSetup{*rig, f, *law};
}

/// Statistics of point-to-point runs between random visible joint positions.
struct Study {
  int runs{0}, converged{0}, failed{0};
  int worst_excess{-1000};      // iterations beyond the first-order prediction, worst run
  double worst_final{0.0};      // largest mean error over the last 10 iterations (px)
  double worst_dev_ratio{0.0};  // largest max line deviation / move length, either image
  double worst_dev_px{0.0};
  double worst_decay_ratio{0.0};  // largest |e_i - e0 (1 - g)^i| / e0 over the run (left image)
};

Study run_study(SteerSetup& s, int trials, std::uint64_t seed, int n_iter = 60) {
  Study st;
  Rng rng(seed);
  CommandGate<2> gate = mirror_gate(s.rig);
  const double g = s.law.config().lambda * s.rig.frame_period_s();
  const double r = 0.8 * s.rig.mirror().limits().max_angle;
  for (int t = 0; t < trials; ++t) {
    const Vec2<double> q0 = test::random_visible_joints(s.rig, rng, r);
    const Vec2<double> q1 = test::random_visible_joints(s.rig, rng, r);
    if (!test::move_mirror_to(s.rig, q0)) continue;
    const test::SteerRun run = test::steer_to(s.rig, s.law, s.f.F_LR, gate, q1, n_iter, kTol);
    ++st.runs;
    if (run.failed) {
      ++st.failed;
      continue;
    }
    const double e0 =
        std::max((run.uv_L.front() - run.target_L).norm(), (run.uv_R.front() - run.target_R).norm());
    if (run.iterations_to >= 0) {
      ++st.converged;
      st.worst_excess = std::max(st.worst_excess, run.iterations_to - decay_iterations(e0, g, kTol));
    }
    double fin = 0.0;
    for (std::size_t i = run.uv_L.size() - 10; i < run.uv_L.size(); ++i)
      fin += std::max((run.uv_L[i] - run.target_L).norm(), (run.uv_R[i] - run.target_R).norm()) / 10.0;
    st.worst_final = std::max(st.worst_final, fin);
    const double dL = test::max_line_deviation(run.uv_L, run.target_L);
    const double dR = test::max_line_deviation(run.uv_R, run.target_R);
    const double lenL = (run.uv_L.front() - run.target_L).norm(),
                 lenR = (run.uv_R.front() - run.target_R).norm();
    st.worst_dev_px = std::max({st.worst_dev_px, dL, dR});
    st.worst_dev_ratio = std::max({st.worst_dev_ratio, dL / lenL, dR / lenR});
    const double eL0 = (run.uv_L.front() - run.target_L).norm();
    for (std::size_t i = 0; i < run.uv_L.size(); ++i) {
      const double ideal = eL0 * std::pow(1.0 - g, static_cast<double>(i));
      st.worst_decay_ratio =
          std::max(st.worst_decay_ratio, std::abs((run.uv_L[i] - run.target_L).norm() - ideal) / eL0);
    }
  }
  return st;
}

void print_study(const char* name, const Study& st) {
  std::printf(
      "%s: %d/%d converged (%d refused), worst +%d iterations over the first-order count, "
      "final error %.3f px, line deviation %.2f px (%.1f %% of the move), decay gap %.1f %% of e0\n",
      name, st.converged, st.runs, st.failed, st.worst_excess, st.worst_final, st.worst_dev_px,
      100.0 * st.worst_dev_ratio, 100.0 * st.worst_decay_ratio);
}

TEST(TrifocalSteering, BeamOfEq16IsTheTrueBeamWithExactFundamentals) {
  auto rig = sim::make_default_mirror_rig(sim::OrganShape::Hills);
  ASSERT_TRUE(rig);
  Rng rng(1);
  const test::RigFundamentals f = test::rig_fundamentals(*rig, {}, rng);
  for (int k = 0; k < 50; ++k) {
    const Vec2<double> q = test::random_visible_joints(*rig, rng, rig->mirror().limits().max_angle);
    const sim::MirrorObservation o = rig->truth_at(q);
    const auto b = control::trifocal_beam<double>(f.F_0L, f.F_0R, o.view[0].uv, o.view[1].uv);
    ASSERT_TRUE(b);
    // Frame 0 of the rig is the world (pivot at the origin): z = +-beam, eq. (9)-(10) hold.
    EXPECT_LT(b->z.cross(o.beam_world).norm(), 1e-9);
    EXPECT_LT(std::abs(b->z.dot(b->h_L)) * b->kappa, 1e-9);
    EXPECT_GT(b->sin_angle, 0.1);
  }
}

TEST(TrifocalSteering, LawIsInvariantToTheScaleAndSignOfEachF) {
  SteerSetup s = make_setup(sim::OrganShape::Plane, {}, 2);
  const sim::MirrorObservation o = s.rig.truth();
  const Vec2<double> tL = o.view[0].uv + Vec2<double>(30, -20), tR = o.view[1].uv + Vec2<double>(28, -21);
  const auto ref = s.law.compute(o.view[0].uv, o.view[1].uv, tL, tR, Vec2<double>(3, 1), Vec2<double>(2, 1));
  ASSERT_TRUE(ref);
  control::TrifocalCalibration<double> c = s.law.calibration();
  c.F_0L *= -37.0;
  c.F_0R *= 1e-3;
  auto law2 = control::TrifocalSteeringLaw<double>::create(c, s.law.config());
  ASSERT_TRUE(law2);
  const auto out = law2->compute(o.view[0].uv, o.view[1].uv, tL, tR, Vec2<double>(3, 1), Vec2<double>(2, 1));
  ASSERT_TRUE(out);
  EXPECT_LT((out->omega - ref->omega).norm(), 1e-12 * ref->omega.norm());
  EXPECT_LT((out->qdot - ref->qdot).norm(), 1e-12 * ref->qdot.norm());
  // k = 0 of eq. (19): omega is perpendicular to the beam; eq. (18): zdot = 2 omega x z.
  EXPECT_LT(std::abs(ref->omega.dot(ref->beam.z)), 1e-12 * ref->omega.norm());
  EXPECT_LT((ref->z_dot - 2.0 * ref->omega.cross(ref->beam.z)).norm(), 1e-15);
}

TEST(TrifocalSteering, ConvergesExponentiallyOnStraightLinesWithTheExactCalibration) {
  for (sim::OrganShape shape : {sim::OrganShape::Plane, sim::OrganShape::Hills}) {
    SteerSetup s = make_setup(shape, {}, 3);
    const Study st = run_study(s, kTrials, 30);
    print_study(shape == sim::OrganShape::Plane ? "exact, plane" : "exact, hills", st);
    EXPECT_EQ(st.converged, st.runs);
    // Within the iterations of a first-order decay e0 (1 - lambda dt)^i plus 5 (the noise and the
    // mirror's nonlinearity near the end).
    EXPECT_LE(st.worst_excess, 5);
    // Steady state: a first-order loop of gain g on white noise sigma keeps an error of std
    // sigma sqrt(g / (2 - g)) per axis (0.067 px here); 0.3 px is more than 4 of those in norm.
    EXPECT_LT(st.worst_final, 0.3);
    // The error follows the exponential within 10 % of e0 at every iteration.
    EXPECT_LT(st.worst_decay_ratio, 0.10);
    // Straight in both images (measured: plane 2.5 %, hills 5 %).
    EXPECT_LT(st.worst_dev_ratio, shape == sim::OrganShape::Plane ? 0.05 : 0.10);
  }
}

TEST(TrifocalSteering, ConvergesWithTheCoarseCalibrationOfSectionVB) {
  for (sim::OrganShape shape : {sim::OrganShape::Plane, sim::OrganShape::Hills}) {
    for (std::uint64_t seed : {4u, 5u, 6u}) {
      SteerSetup s = make_setup(shape, kCoarse, seed);
      const Study st = run_study(s, kTrials / 2 + 1, 40 + seed);
      print_study(shape == sim::OrganShape::Plane ? "coarse, plane" : "coarse, hills", st);
      EXPECT_EQ(st.converged, st.runs);
      EXPECT_LT(st.worst_final, 0.3);
      // The rough F bends the paths and changes the rate: looser but still bounded.
      EXPECT_LE(st.worst_excess, 12);       // measured 8
      EXPECT_LT(st.worst_dev_ratio, 0.15);  // measured 7.6 %
    }
  }
}

}  // namespace

namespace {

using namespace trocar;

TEST(TrifocalSteering, RobustnessToCalibrationErrors) {
  // Each error alone, then all together, scaled up until runs fail: the largest level at which
  // every run of 8 converges within 60 iterations (printed; docs/steering.md lists it). The
  // assertion: the coarse level of the tests (x1) always converges.
  struct Axis {
    const char* name;
    test::CalibrationError unit;
  };
  const Axis axes[] = {{"translation 3 mm", {0.003, 0, 0, 0}},
                       {"rotation 2.9 deg", {0, 0.05, 0, 0}},
                       {"focal 10 %", {0, 0, 0.1, 0}},
                       {"centre 20 px", {0, 0, 0, 20}},
                       {"all of them", kCoarse}};
  const double scales[] = {1, 2, 4, 8, 16, 32};
  for (const Axis& a : axes) {
    double largest = 0.0;
    for (double k : scales) {
      const test::CalibrationError e{a.unit.translation_m * k, a.unit.rotation_rad * k, a.unit.focal_rel * k,
                                     a.unit.centre_px * k};
      SteerSetup s = make_setup(sim::OrganShape::Hills, e, 7);
      const Study st = run_study(s, kTrials < 8 ? kTrials : 8, 70);
      if (k == 1.0) {
        EXPECT_EQ(st.converged, st.runs) << a.name;
      }
      if (st.converged != st.runs) break;
      largest = k;
    }
    std::printf("robustness, hills: %s x%.0f still converges every run\n", a.name, largest);
  }
}

TEST(TrifocalSteering, DegenerateAndBadInputsAreRefused) {
  SteerSetup s = make_setup(sim::OrganShape::Plane, {}, 8);
  const sim::MirrorObservation o = s.rig.truth();
  const Vec2<double> pL = o.view[0].uv, pR = o.view[1].uv;
  const double nan = std::nan("");
  EXPECT_EQ(s.law.compute(Vec2<double>(nan, 1), pR, pL, pR).error().code, Errc::kNotFinite);
  EXPECT_EQ(s.law.compute(pL, pR, Vec2<double>(1, nan), pR).error().code, Errc::kNotFinite);
  EXPECT_EQ(s.law.compute(pL, pR, pL, pR, Vec2<double>(nan, 0)).error().code, Errc::kNotFinite);
  // Both epipolar planes the same (h_R parallel to h_L): the spot on the trifocal plane.
  const Mat3<double>& F = s.law.calibration().F_0L;
  EXPECT_EQ(control::trifocal_beam<double>(F, F, pL, pL).error().code, Errc::kDegenerate);
  // A spot at the epipole of the laser in the left image (h_L = 0).
  const Eigen::JacobiSVD<Mat3<double>> svd(F, Eigen::ComputeFullV);
  const Vec3<double> e = svd.matrixV().col(2);
  EXPECT_EQ(control::trifocal_beam<double>(F, s.law.calibration().F_0R, Vec2<double>(e.hnormalized()), pR)
                .error()
                .code,
            Errc::kDegenerate);
  // Construction: zero F, singular D, bad gain.
  control::TrifocalCalibration<double> c = s.law.calibration();
  c.F_0R.setZero();
  EXPECT_EQ(control::TrifocalSteeringLaw<double>::create(c).error().code, Errc::kDegenerate);
  c = s.law.calibration();
  c.D << 1, 2, 2, 4;
  EXPECT_EQ(control::TrifocalSteeringLaw<double>::create(c).error().code, Errc::kSingular);
  control::TrifocalSteeringConfig bad;
  bad.lambda = -1.0;
  EXPECT_EQ(control::TrifocalSteeringLaw<double>::create(s.law.calibration(), bad).error().code,
            Errc::kInvalidArgument);
  // D from two moves about the same axis is refused.
  const control::StereoSpot<double> rest{pL, pR};
  EXPECT_EQ(control::identify_mirror_d<double>(F, s.law.calibration().F_0R, rest, rest, 0.01, rest, 0.01)
                .error()
                .code,
            Errc::kSingular);
  EXPECT_EQ(control::identify_mirror_d<double>(F, s.law.calibration().F_0R, rest, rest, 0.0, rest, 0.01)
                .error()
                .code,
            Errc::kInvalidArgument);
}

TEST(TrifocalSteering, IdentifiedDMatchesTheMirrorsTrueDifferentialKinematics) {
  // With exact F and no noise, D identified in the images maps the law's omega to the joint rate
  // that turns the beam as eq. (18) says: check it on the true beam rate by finite differences.
  auto rig = sim::make_default_mirror_rig(sim::OrganShape::Plane);
  ASSERT_TRUE(rig);
  Rng rng(9);
  const test::RigFundamentals f = test::rig_fundamentals(*rig, {}, rng);
  auto D = test::identify_d(*rig, f, 1e-5);
  ASSERT_TRUE(D);
  const double h = 1e-6;
  for (int k = 0; k < 2; ++k) {
    const Vec2<double> dq = k == 0 ? Vec2<double>(h, 0) : Vec2<double>(0, h);
    const Vec3<double> z = rig->truth().beam_world;
    const Vec3<double> zdot = (rig->truth_at(dq).beam_world - rig->truth_at(-dq).beam_world) / (2 * h);
    const Vec3<double> omega = z.cross(zdot) / 2.0;  // eq. (18)-(19), k = 0
    const Vec2<double> qdot = *D * omega.head<2>();
    EXPECT_NEAR(qdot(k), 1.0, 2e-3);
    EXPECT_NEAR(qdot(1 - k), 0.0, 2e-3);
  }
}

TEST(TrifocalSteering, EvaluationAllocatesNothing) {
  SteerSetup s = make_setup(sim::OrganShape::Hills, kCoarse, 10);
  const Mat3<double> F_LR = s.f.F_LR;
  double sink = 0.0;
  test::AllocationCounter counter;
  for (int i = 0; i < 200; ++i) {
    const sim::MirrorObservation o = s.rig.observe();
    const Vec2<double> target = o.view[0].measured + Vec2<double>(5, -3);
    auto pR = geometry::transfer_point_anchored<double>(F_LR, target, o.view[0].measured, o.view[1].measured);
    auto c = s.law.compute(o.view[0].measured, o.view[1].measured, target, *pR);
    sink += c ? c->qdot.sum() : 0.0;
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_TRUE(std::isfinite(sink));
}

}  // namespace

namespace {

using namespace trocar;

/// Mean image error (both cameras, px) while tracking a target that moves along a straight joint
/// path at constant speed, over the second half of the run, with or without the feed-forward of eq. (21).
double tracking_error(bool feed_forward, sim::OrganShape shape) {
  SteerSetup s = make_setup(shape, {}, 12);
  const Vec2<double> qa(-0.015, -0.01), qb(0.015, 0.012);
  const int n = 100;  // 4 s: about 50 px/s in the images
  const double T = s.rig.frame_period_s();
  EXPECT_TRUE(test::move_mirror_to(s.rig, qa));
  CommandGate<2> gate = mirror_gate(s.rig);
  auto target = [&](double i) { return s.rig.truth_at(qa + (qb - qa) * (i / n)); };
  double sum = 0.0;
  int count = 0;
  for (int i = 0; i < n; ++i) {
    const sim::MirrorObservation o = s.rig.observe();
    const sim::MirrorObservation t = target(i), t1 = target(i + 1);
    const Vec2<double> vL =
        feed_forward ? Vec2<double>((t1.view[0].uv - t.view[0].uv) / T) : Vec2<double>::Zero();
    const Vec2<double> vR =
        feed_forward ? Vec2<double>((t1.view[1].uv - t.view[1].uv) / T) : Vec2<double>::Zero();
    auto c = s.law.compute(o.view[0].measured, o.view[1].measured, t.view[0].uv, t.view[1].uv, vL, vR);
    EXPECT_TRUE(c);
    if (!c) return 1e9;
    (void)s.rig.mirror().command_velocity(gate.check(c->qdot));
    (void)s.rig.advance_frame();
    if (i >= n / 2) {
      const sim::MirrorObservation now = s.rig.truth();
      sum += 0.5 * ((now.view[0].uv - t1.view[0].uv).norm() + (now.view[1].uv - t1.view[1].uv).norm());
      ++count;
    }
  }
  return sum / count;
}

TEST(TrifocalSteering, FeedForwardRemovesTheTrackingLag) {
  // Without the feed-forward a first-order loop lags a target moving at v by about v / lambda
  // (measured 9.7 px); with it only the noise and the change of the rate along the path remain
  // (measured 0.30 px).
  for (sim::OrganShape shape : {sim::OrganShape::Plane, sim::OrganShape::Hills}) {
    const double lag = tracking_error(false, shape);
    const double ff = tracking_error(true, shape);
    std::printf("tracking a target at ~50 px/s: mean error %.2f px without feed-forward, %.2f px with it\n",
                lag, ff);
    EXPECT_GT(lag, 5.0);
    EXPECT_LT(ff, 1.0);
    EXPECT_LT(ff, 0.1 * lag);
  }
}

}  // namespace

namespace {

using namespace trocar;

TEST(TrifocalSteering, FloatGivesTheDoubleCommandToSinglePrecision) {
  SteerSetup s = make_setup(sim::OrganShape::Hills, kCoarse, 13);
  const sim::MirrorObservation o = s.rig.truth();
  const Vec2<double> tL = o.view[0].uv + Vec2<double>(-40, 25), tR = o.view[1].uv + Vec2<double>(-41, 24);
  const auto d = s.law.compute(o.view[0].uv, o.view[1].uv, tL, tR);
  ASSERT_TRUE(d);
  const control::TrifocalCalibration<double>& c = s.law.calibration();
  // Scale F to unit norm first: float has the range, but the products of eq. (22) lose digits
  // otherwise.
  const control::TrifocalCalibration<float> cf{(c.F_0L / c.F_0L.norm()).cast<float>(),
                                               (c.F_0R / c.F_0R.norm()).cast<float>(), c.D.cast<float>()};
  auto lf = control::TrifocalSteeringLaw<float>::create(cf, s.law.config());
  ASSERT_TRUE(lf);
  const auto f =
      lf->compute(o.view[0].uv.cast<float>(), o.view[1].uv.cast<float>(), tL.cast<float>(), tR.cast<float>());
  ASSERT_TRUE(f);
  EXPECT_LT((f->qdot.cast<double>() - d->qdot).norm(), 1e-3 * d->qdot.norm());
}

}  // namespace
