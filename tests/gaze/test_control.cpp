// The control laws behind the gaze loop: Gras 2016 eq. (1) (zero zone, linear growth to Va_max,
// direction, continuity, camera signs), the 3-DoF velocity planner (limits on random inputs,
// faster braking, hold without stopping, NaN), and the zoom controller (60 mm from a slow, late,
// noisy depth, without overshoot), with their validation.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <trocar/control/gaze_panning.hpp>
#include <trocar/control/gaze_zoom.hpp>
#include <trocar/control/velocity_planner.hpp>
#include <trocar/core/random.hpp>
#include <vector>

#include "alloc_counter.hpp"

namespace {

using namespace trocar;
using control::PlannerMode;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

TEST(GazePanning, Eq1ZeroZoneLinearGrowthAndDirection) {
  const control::GazePanningConfig<double> cfg;  // R = 0.1, Va_max = 0.25
  const auto pan = *control::GazePanning<double>::create(cfg);
  Rng rng(5);
  for (int i = 0; i < 20000; ++i) {
    const Vec2<double> Vt(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5));
    const Vec2<double> v = *pan.screen_velocity(Vt);
    const double n = Vt.norm();
    if (n <= cfg.zero_zone_radius) {
      ASSERT_EQ(v.norm(), 0.0);
      continue;
    }
    const double expect = std::min(cfg.max_angular_rate, cfg.max_angular_rate * (n - 0.1) / (0.5 - 0.1));
    ASSERT_NEAR(v.norm(), expect, 1e-12);
    ASSERT_NEAR(v.normalized().dot(Vt / n), 1.0, 1e-12);  // along V_t
  }
  // Va_max at the middle of an edge.
  EXPECT_NEAR(pan.screen_velocity(Vec2<double>(0.5, 0.0))->norm(), cfg.max_angular_rate, 1e-12);
  EXPECT_NEAR(pan.screen_velocity(Vec2<double>(0.0, -0.5))->norm(), cfg.max_angular_rate, 1e-12);
}

TEST(GazePanning, ContinuousWithTheSlopeOfEq1) {
  // Lipschitz constant Va_max / (0.5 - R) (the zone's edge included): continuous transitions.
  const control::GazePanningConfig<double> cfg;
  const auto pan = *control::GazePanning<double>::create(cfg);
  const double L = cfg.max_angular_rate / (0.5 - cfg.zero_zone_radius);
  Rng rng(6);
  for (int i = 0; i < 20000; ++i) {
    const Vec2<double> a(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5));
    const Vec2<double> b = a + Vec2<double>(rng.normal(), rng.normal()) * 1e-3;
    const double d = (*pan.screen_velocity(b) - *pan.screen_velocity(a)).norm();
    ASSERT_LE(d, L * (b - a).norm() * (1 + 1e-9) + 1e-15);
  }
}

TEST(GazePanning, CameraRatesTurnTheAxisTowardsTheGaze) {
  const auto pan = *control::GazePanning<double>::create();
  // Right of the centre: yaw about +y (turns z towards +x). Below: pitch about -x (z towards +y).
  const Vec3<double> right = *pan.camera_rate(Vec2<double>(0.9, 0.5));
  EXPECT_GT(right.y(), 0.0);
  EXPECT_EQ(right.x(), 0.0);
  const Vec3<double> below = *pan.camera_rate(Vec2<double>(0.5, 0.9));
  EXPECT_LT(below.x(), 0.0);
  EXPECT_EQ(below.y(), 0.0);
  for (const Vec3<double>& w : {right, below}) EXPECT_EQ(w.z(), 0.0);
  // A small rotation by w dt moves the optical axis towards the fixated direction.
  const Vec3<double> z(0, 0, 1);
  EXPECT_GT((right.cross(z)).x(), 0.0);
  EXPECT_GT((below.cross(z)).y(), 0.0);
  // Off the screen beyond the margin: no steering.
  EXPECT_EQ(pan.camera_rate(Vec2<double>(1.2, 0.5))->norm(), 0.0);
  EXPECT_GT(pan.camera_rate(Vec2<double>(1.04, 0.5))->norm(), 0.0);
}

TEST(GazePanning, BadInputAndConfig) {
  const auto pan = *control::GazePanning<double>::create();
  EXPECT_EQ(pan.camera_rate(Vec2<double>(kNaN, 0.5)).code(), Errc::kNotFinite);
  control::GazePanningConfig<double> c;
  c.zero_zone_radius = 0.5;
  EXPECT_FALSE(control::GazePanning<double>::create(c));
  c = {};
  c.max_angular_rate = 0;
  EXPECT_FALSE(control::GazePanning<double>::create(c));
  c = {};
  c.off_screen_margin = kNaN;
  EXPECT_FALSE(control::GazePanning<double>::create(c));
  // float works too.
  EXPECT_TRUE(control::GazePanning<float>::create()->camera_rate(Vec2<float>(0.9f, 0.5f)));
}

TEST(VelocityPlanner, LimitsHoldOnRandomInputsInEveryMode) {
  const control::VelocityPlannerConfig<double> cfg;
  auto p = *control::VelocityPlanner<double>::create(cfg);
  Rng rng(9);
  const double dt = 0.01;
  Vec3<double> prev = Vec3<double>::Zero();
  for (int i = 0; i < 50000; ++i) {
    const Vec3<double> desired = Vec3<double>(rng.normal(), rng.normal(), rng.normal()) * 0.3;
    const int m = static_cast<int>(rng.below(3));
    const PlannerMode mode = m == 0 ? PlannerMode::kTrack : m == 1 ? PlannerMode::kHold : PlannerMode::kBrake;
    const auto out = p.step(desired, mode, dt);
    ASSERT_TRUE(out);
    const Vec3<double> v = out->velocity;
    ASSERT_LE(v.norm(), cfg.max_velocity * (1 + 1e-12));
    const double dv = (v - prev).norm();
    switch (mode) {
      case PlannerMode::kTrack:
        ASSERT_LE(dv, cfg.max_acceleration * dt * (1 + 1e-9));
        break;
      case PlannerMode::kBrake:
        ASSERT_LE(dv, cfg.brake_acceleration * dt * (1 + 1e-9));
        ASSERT_LE(v.norm(), prev.norm() + 1e-15);  // braking never speeds up
        break;
      case PlannerMode::kHold:
        ASSERT_EQ(v, prev);  // PAUSED: no full stop, no change
        break;
    }
    prev = v;
  }
}

TEST(VelocityPlanner, TracksWithinTheAccelerationTimeAndBrakesFasterOnOff) {
  const control::VelocityPlannerConfig<double> cfg;  // 0.25 rad/s, 0.6 and 1.5 rad/s^2
  Rng rng(10);
  const double dt = 0.01;
  for (int trial = 0; trial < 200; ++trial) {
    auto p = *control::VelocityPlanner<double>::create(cfg);
    Vec3<double> d(rng.normal(), rng.normal(), 0.0);
    d *= rng.uniform(0.02, 0.15) / d.norm();
    const int n_up = static_cast<int>(std::ceil(d.norm() / (cfg.max_acceleration * dt)));
    for (int k = 0; k < n_up; ++k) (void)p.step(d, PlannerMode::kTrack, dt);
    ASSERT_NEAR((p.velocity() - d).norm(), 0.0, 1e-12) << "reached within |v|/(a dt) cycles";
    // A pause holds the velocity...
    for (int k = 0; k < 30; ++k) (void)p.step(Vec3<double>::Zero(), PlannerMode::kHold, dt);
    ASSERT_NEAR((p.velocity() - d).norm(), 0.0, 1e-12);
    // ...OFF brakes at the braking limit: at rest within |v| / (a_brake dt) cycles, faster than
    // tracking to zero would.
    const int n_brake = static_cast<int>(std::ceil(d.norm() / (cfg.brake_acceleration * dt)));
    for (int k = 0; k < n_brake; ++k) (void)p.step(Vec3<double>::Zero(), PlannerMode::kBrake, dt);
    EXPECT_TRUE(p.output().at_rest);
    EXPECT_LT(n_brake, n_up + 1);
  }
}

TEST(VelocityPlanner, NonFiniteInputBrakesAndConfigIsValidated) {
  auto p = *control::VelocityPlanner<double>::create();
  for (int k = 0; k < 50; ++k) (void)p.step(Vec3<double>(0.1, 0, 0), PlannerMode::kTrack, 0.01);
  const double before = p.velocity().norm();
  const auto r = p.step(Vec3<double>(kNaN, 0, 0), PlannerMode::kTrack, 0.01);
  EXPECT_EQ(r.code(), Errc::kNotFinite);
  EXPECT_TRUE(p.velocity().allFinite());
  EXPECT_NEAR(p.velocity().norm(), before - 1.5 * 0.01, 1e-12);  // one braking step
  EXPECT_EQ(p.step(Vec3<double>::Zero(), PlannerMode::kTrack, 0.0).code(), Errc::kInvalidArgument);
  EXPECT_EQ(p.step(Vec3<double>::Zero(), PlannerMode::kTrack, kNaN).code(), Errc::kInvalidArgument);
  control::VelocityPlannerConfig<double> c;
  c.brake_acceleration = 0.1;  // below max_acceleration
  EXPECT_FALSE(control::VelocityPlanner<double>::create(c));
  c = {};
  c.max_velocity = -1;
  EXPECT_FALSE(control::VelocityPlanner<double>::create(c));
  c = {};
  c.max_acceleration = kNaN;
  EXPECT_FALSE(control::VelocityPlanner<double>::create(c));
  test::AllocationCounter counter;
  for (int k = 0; k < 1000; ++k) (void)p.step(Vec3<double>(0.1, 0.02, 0), PlannerMode::kTrack, 0.01);
  EXPECT_EQ(counter.count(), 0u);
}

TEST(VelocityPlanner, FloatInstantiationsKeepTheLimits) {
  auto p = *control::VelocityPlanner<float>::create();
  auto z = *control::GazeZoom<float>::create();
  ASSERT_TRUE(z.measure(0.08f, 0.0f));
  for (int k = 0; k < 200; ++k) {
    const auto out = p.step(Vec3<float>(1.0f, -1.0f, 0.0f), PlannerMode::kTrack, 0.01f);
    ASSERT_TRUE(out);
    ASSERT_LE(out->velocity.norm(), 0.25f * (1 + 1e-5f));
    const float v = z.rate(0.01f * k).speed;
    ASSERT_LE(std::abs(v), 0.01f);
    z.advance(v, 0.01f, 0.01f * (k + 1));
  }
  EXPECT_NEAR(p.velocity().norm(), 0.25f, 1e-5f);
  // Saturated for 1 s (20 -> 10 mm), then exp(-t) until the depth is 1.5 s old and the zoom stops.
  EXPECT_NEAR(z.rate(2.0f).predicted_distance, 0.06f + 0.01f * std::exp(-0.5f), 2e-4f);
  EXPECT_EQ(z.rate(2.0f).hold, control::ZoomHold::kStale);
}

/// A camera on an axis towards tissue at true depth d: the zoom steps at 100 Hz, a depth arrives
/// every 500 ms from images 500 ms old, with Gaussian noise sigma.
struct ZoomRun {
  double final_error{0.0};
  double max_overshoot{0.0};  // beyond the target on the far side of the start, m
  double time_to_band{-1.0};  // first time within 2 mm
};

ZoomRun run_zoom(double d0, double sigma, std::uint64_t seed, double seconds) {
  auto zoom = *control::GazeZoom<double>::create();
  Rng rng(seed);
  const double dt = 0.01, period = 0.5, latency = 0.5;
  double d = d0;
  std::vector<double> history;  // true depth per cycle
  ZoomRun r;
  const double target = 0.06;
  for (int k = 0; k * dt < seconds; ++k) {
    const double t = k * dt;
    history.push_back(d);
    if (k > 0 && k % static_cast<int>(period / dt) == 0) {
      const int lag = static_cast<int>(latency / dt);
      const double d_img = history[static_cast<std::size_t>(std::max(0, k - lag))];
      (void)zoom.measure(d_img + sigma * rng.normal(), t - latency);
    }
    const double v = zoom.rate(t).speed;
    d -= v * dt;
    zoom.advance(v, dt, t + dt);
    if (r.time_to_band < 0 && std::abs(d - target) < 0.002) r.time_to_band = t + dt;
    const double over = d0 > target ? target - d : d - target;
    r.max_overshoot = std::max(r.max_overshoot, over);
  }
  r.final_error = d - target;
  return r;
}

TEST(GazeZoom, ConvergesToSixtyMillimetresFromASlowLateNoisyDepth) {
  // The bound: the dead band, plus 3 sigma of the last measurement.
  const double sigma = 0.0005;
  for (int seed = 0; seed < 40; ++seed) {
    Rng rng(static_cast<std::uint64_t>(seed));
    const double d0 = rng.bernoulli(0.5) ? rng.uniform(0.075, 0.12) : rng.uniform(0.03, 0.045);
    const ZoomRun r = run_zoom(d0, sigma, 100 + static_cast<std::uint64_t>(seed), 12.0);
    EXPECT_LE(std::abs(r.final_error), 0.0005 + 3 * sigma) << "seed " << seed;
    EXPECT_LE(r.max_overshoot, 0.0005 + 3 * sigma) << "seed " << seed;
    // 10 mm/s at most: |d0 - 60 mm| / 10 mm/s plus the first measurement (0.5 s) and the P tail.
    EXPECT_GT(r.time_to_band, 0.0);
    EXPECT_LE(r.time_to_band, std::abs(d0 - 0.06) / 0.01 + 0.5 + 1.0) << "seed " << seed;
  }
  // Without the latency compensation the same loop would overshoot: check the history matters by
  // feeding a depth as if it were current.
  auto naive = *control::GazeZoom<double>::create();
  (void)naive.measure(0.1, 0.0);
  naive.advance(0.01, 0.5, 0.5);
  EXPECT_NEAR(naive.rate(0.5).predicted_distance, 0.095, 1e-12);
  // A depth from images taken before that travel is corrected by it.
  (void)naive.measure(0.1, 0.0);
  EXPECT_NEAR(naive.rate(0.5).predicted_distance, 0.095, 1e-12);
}

TEST(GazeZoom, StaleOrBadDepthsHoldAndConfigIsValidated) {
  auto zoom = *control::GazeZoom<double>::create();
  EXPECT_EQ(zoom.rate(0.0).hold, control::ZoomHold::kNoDepth);
  EXPECT_EQ(zoom.rate(0.0).speed, 0.0);
  ASSERT_TRUE(zoom.measure(0.09, 1.0));
  EXPECT_GT(zoom.rate(1.1).speed, 0.0);   // too far: forwards
  EXPECT_EQ(zoom.rate(1.1).speed, 0.01);  // saturated
  EXPECT_EQ(zoom.rate(3.0).hold, control::ZoomHold::kStale);
  EXPECT_EQ(zoom.rate(3.0).speed, 0.0);
  EXPECT_EQ(zoom.rate(kNaN).speed, 0.0);
  EXPECT_EQ(zoom.measure(kNaN, 1.0).code(), Errc::kNotFinite);
  EXPECT_EQ(zoom.measure(-0.01, 1.0).code(), Errc::kOutOfRange);
  EXPECT_EQ(zoom.measure(3.0, 1.0).code(), Errc::kOutOfRange);
  ASSERT_TRUE(zoom.measure(0.04, 2.0));
  EXPECT_LT(zoom.rate(2.0).speed, 0.0);  // too near: backwards
  control::GazeZoomConfig<double> c;
  c.target_distance = 0.0;
  EXPECT_FALSE(control::GazeZoom<double>::create(c));
  c = {};
  c.min_distance = 0.1;  // above the target
  EXPECT_FALSE(control::GazeZoom<double>::create(c));
  c = {};
  c.dead_band = -1;
  EXPECT_FALSE(control::GazeZoom<double>::create(c));
  test::AllocationCounter counter;
  for (int k = 0; k < 1000; ++k) {
    zoom.advance(zoom.rate(2.0 + k * 0.001).speed, 0.001, 2.0 + (k + 1) * 0.001);
    if (k % 50 == 0) (void)zoom.measure(0.05, 2.0 + k * 0.001 - 0.3);
  }
  EXPECT_EQ(counter.count(), 0u);
}

}  // namespace
