// The gaze loop over the simulated tracker, Cartesian arm and clock: the camera never moves while
// OFF, the planned and sent velocities stay within their limits with continuous transitions, a
// glance that activates the system moves the camera imperceptibly before the pause, the zoom
// holds the tissue at 60 mm, faults (NaN gaze, disconnect, arm fault) give finite, saturated
// commands or explicit stops, and a cycle allocates nothing.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <optional>
#include <trocar/gaze/gaze_loop.hpp>
#include <vector>

#include "alloc_counter.hpp"
#include "scene.hpp"

namespace {

using namespace trocar;
using gaze::IntentionState;
using sim::GazeEvent;
using sim::GazeSegment;

#if defined(TROCAR_SANITIZE) || defined(__SANITIZE_ADDRESS__)
constexpr int kSessions = 2;
constexpr int kTrials = 8;
#else
constexpr int kSessions = 8;
constexpr int kTrials = 40;
#endif

using Loop = gaze::GazeLoop<sim::EyeTracker, sim::CartesianArm, sim::SimClock, test::SimStereoDepth>;

Loop make_loop(test::GazeScene& s, const gaze::GazeLoopConfig& c = test::GazeScene::loop_config()) {
  test::SimStereoDepth depth;
  depth.arm = &s.arm;
  auto r = Loop::create(s.tracker, s.arm, s.clock, c, depth);
  EXPECT_TRUE(r) << (r ? "" : r.error().message);
  return *std::move(r);
}

TEST(GazeLoop, NeverMovesWhileOffAndKeepsItsLimitsOnARandomGaze) {
  const gaze::GazeLoopConfig cfg = test::GazeScene::loop_config();
  const auto& pl = cfg.planner;
  int moving_cycles = 0, off_brakes = 0;
  for (int session = 0; session < kSessions; ++session) {
    sim::EyeTrackerConfig tc;
    tc.fixation_min_s = 0.3;
    tc.fixation_max_s = 1.5;  // long enough fixations to activate now and then
    test::GazeScene s(*sim::EyeTracker::create(tc, 50 + session));
    Loop loop = make_loop(s);
    Vec3<double> prev_rate = Vec3<double>::Zero();
    Vec6<double> prev_twist = Vec6<double>::Zero();
    int braking_for = -1;  // cycles since ON/PAUSED -> OFF with the camera moving
    double v_at_off = 0.0;
    for (int k = 0; k < 6000; ++k) {
      s.tick();
      const gaze::GazeCycle c = loop.step();
      ASSERT_TRUE(c.twist.allFinite());
      ASSERT_TRUE(c.camera_rate.allFinite());
      const double dv = (c.camera_rate - prev_rate).norm();
      ASSERT_LE(c.camera_rate.norm(), pl.max_velocity * (1 + 1e-12));
      ASSERT_LE(dv, pl.brake_acceleration * s.dt * (1 + 1e-9)) << "continuous at k " << k;
      if (c.intention.state == IntentionState::kOn) {
        ASSERT_LE(dv, pl.max_acceleration * s.dt * (1 + 1e-9));
      }
      // The gate's limits on what the arm got.
      const auto& lim = s.arm.limits();
      ASSERT_TRUE((c.twist.cwiseAbs().array() <= lim.max_velocity.array() * (1 + 1e-12)).all());
      ASSERT_TRUE(
          ((c.twist - prev_twist).cwiseAbs().array() <= lim.max_acceleration.array() * s.dt * (1 + 1e-9))
              .all());
      if (c.intention.state == IntentionState::kOff) {
        // OFF: never starts to move; a camera still moving brakes at the braking limit.
        if (prev_twist.isZero(0.0)) {
          ASSERT_TRUE(c.twist.isZero(0.0)) << "moved while OFF at k " << k;
        }
        if (c.intention.changed() && prev_rate.norm() > 0) {
          braking_for = 0;
          v_at_off = prev_rate.norm();
          ++off_brakes;
        }
        if (braking_for >= 0) {
          ++braking_for;
          if (c.camera_rate.isZero(0.0)) {
            EXPECT_LE(braking_for, std::ceil(v_at_off / (pl.brake_acceleration * s.dt)) + 1);
            braking_for = -1;
          }
        }
      } else {
        braking_for = -1;
      }
      moving_cycles += c.camera_rate.norm() > 0.01;
      prev_rate = c.camera_rate;
      prev_twist = c.twist;
    }
  }
  EXPECT_GT(moving_cycles, 500);  // the sessions did steer the camera
  EXPECT_GT(off_brakes, 2);       // and turned OFF while it moved
}

TEST(GazeLoop, AGlanceThatActivatesMovesTheCameraImperceptiblyBeforeThePause) {
  // The user's gaze crosses the centre long enough to activate (0.7 s), then leaves the screen.
  double worst_angle = 0.0;
  const gaze::GazeLoopConfig cfg = test::GazeScene::loop_config();
  for (int trial = 0; trial < kTrials; ++trial) {
    Rng rng(static_cast<std::uint64_t>(trial));
    const double a = rng.uniform(0.0, 6.283185307179586), out = rng.uniform(0.7, 1.1);
    const Vec2<double> away(0.5 + out * std::cos(a), 0.5 + out * std::sin(a));
    const double hold = rng.uniform(0.72, 0.8);
    test::GazeScene s(*sim::EyeTracker::create(sim::EyeTrackerConfig{},
                                               {{GazeEvent::Fixation, hold, Vec2<double>(0.5, 0.5)},
                                                {GazeEvent::Saccade, 0.02 + 0.1 * out, away},
                                                {GazeEvent::LookAway, 2.0, away}},
                                               sim::ScriptEnd::Hold, 300 + trial));
    Loop loop = make_loop(s, cfg);
    const Pose3d T0 = s.arm.T_base_tool();
    double peak = 0.0, angle = 0.0, moving_on = 0.0;
    bool activated = false;
    for (int k = 0; k < 400; ++k) {
      s.tick();
      const gaze::GazeCycle c = loop.step();
      activated = activated || c.intention.state == IntentionState::kOn;
      if (c.intention.state == IntentionState::kOn && c.intention.has_gaze) {
        const auto pan = control::GazePanning<double>::create(cfg.panning);
        if (pan->camera_rate(c.intention.gaze)->norm() > 0) moving_on += s.dt;
      }
      peak = std::max(peak, c.camera_rate.norm());
      angle = std::max(angle, test::angle_between(T0, s.arm.T_base_tool()));
    }
    ASSERT_TRUE(activated) << "trial " << trial;
    EXPECT_EQ(loop.intention().state(), IntentionState::kOff);
    // Accelerating for at most moving_on seconds, then braking at least as fast: the bounds of
    // a bounded acceleration (one cycle of slack for the sampling).
    const double a_max = cfg.planner.max_acceleration, T = moving_on + s.dt;
    EXPECT_LE(peak, a_max * T + 1e-12) << "trial " << trial;
    EXPECT_LE(angle, a_max * T * T + 1e-9) << "trial " << trial;
    worst_angle = std::max(worst_angle, angle);
  }
  // Imperceptible: under 1 % of the 70 degree field of view (0.7 mm at the tissue 60 mm away).
  EXPECT_LT(worst_angle, 0.7 * 3.141592653589793 / 180.0) << worst_angle;
  std::printf("glance: worst camera rotation %.4f deg over %d trials\n",
              worst_angle * 180.0 / 3.141592653589793, kTrials);
}

TEST(GazeLoop, ZoomHoldsTheFixatedTissueAtSixtyMillimetres) {
  for (int trial = 0; trial < kTrials / 4 + 1; ++trial) {
    Rng rng(static_cast<std::uint64_t>(trial));
    const double plane = rng.uniform(0.075, 0.11);
    test::GazeScene s(*sim::EyeTracker::create(sim::EyeTrackerConfig{},
                                               {{GazeEvent::Fixation, 20.0, Vec2<double>(0.5, 0.5)}},
                                               sim::ScriptEnd::Hold, 400 + trial));
    auto cfg = test::GazeScene::loop_config();
    test::SimStereoDepth depth;
    depth.arm = &s.arm;
    depth.plane_z = plane;
    auto loop = *Loop::create(s.tracker, s.arm, s.clock, cfg, depth);
    double overshoot = 0.0;
    for (int k = 0; k < 1200; ++k) {
      s.tick();
      (void)loop.step();
      const auto p = test::tissue_point(s.arm.T_base_tool(), plane, Vec2<double>(0.5, 0.5));
      ASSERT_TRUE(p);
      overshoot = std::max(overshoot, 0.06 - p->z());
    }
    const auto p = test::tissue_point(s.arm.T_base_tool(), plane, Vec2<double>(0.5, 0.5));
    // Dead band plus 3 sigma of the last depth (sigma 0.3 mm).
    EXPECT_NEAR(p->z(), 0.06, 0.0005 + 3 * 0.0003) << "trial " << trial;
    EXPECT_LE(overshoot, 0.0005 + 3 * 0.0003);
    EXPECT_GE(loop.depth_source().delivered, 15);
  }
}

/// A tracker whose samples carry NaN coordinates during [nan_from, nan_to).
struct NanTracker {
  sim::EyeTracker inner;
  double nan_from{0.0}, nan_to{0.0};
  std::optional<hw::GazeSample> poll() noexcept {
    auto s = inner.poll();
    if (s && s->timestamp_s >= nan_from && s->timestamp_s < nan_to) {
      s->left.x = std::numeric_limits<double>::quiet_NaN();
      s->right.y = std::numeric_limits<double>::quiet_NaN();
    }
    return s;
  }
  double rate_hz() const noexcept { return inner.rate_hz(); }
  bool connected() const noexcept { return inner.connected(); }
};
static_assert(hw::EyeTracker<NanTracker>);

/// ON, then looking at the right edge until the camera turns at full speed.
std::vector<GazeSegment> pan_right() {
  return {{GazeEvent::Fixation, 1.0, Vec2<double>(0.5, 0.5)},
          {GazeEvent::Fixation, 10.0, Vec2<double>(0.98, 0.5)}};
}

TEST(GazeLoop, NanGazeGivesFiniteBrakingCommands) {
  sim::SimClock clock;
  NanTracker tracker{*sim::EyeTracker::create(sim::EyeTrackerConfig{}, pan_right(), sim::ScriptEnd::Hold, 9),
                     2.0, 3.0};
  auto arm = *sim::CartesianArm::create(test::GazeScene::arm_config(&clock));
  auto loop = *gaze::GazeLoop<NanTracker, sim::CartesianArm, sim::SimClock>::create(
      tracker, arm, clock, test::GazeScene::loop_config());
  bool paused = false;
  for (int k = 0; k < 400; ++k) {
    (void)clock.advance(0.01);
    tracker.inner.advance(0.01);
    const auto c = loop.step();
    ASSERT_TRUE(c.twist.allFinite());
    ASSERT_TRUE(arm.state().twist.allFinite());
    if (k == 195) {
      ASSERT_GT(c.camera_rate.norm(), 0.1);  // turning before the NaN
    }
    paused = paused || c.intention.state == IntentionState::kPaused;
  }
  EXPECT_TRUE(paused);  // NaN eyes count as not visible: the noisy check
  EXPECT_EQ(loop.intention().state(), IntentionState::kOff);
  EXPECT_TRUE(arm.state().twist.isZero(0.0));
}

TEST(GazeLoop, ADisconnectTurnsOffAtOnceAndBrakesAtTheBrakingLimit) {
  test::GazeScene s(*sim::EyeTracker::create(sim::EyeTrackerConfig{}, pan_right(), sim::ScriptEnd::Hold, 11));
  Loop loop = make_loop(s);
  const auto& pl = loop.config().planner;
  for (int k = 0; k < 200; ++k) {
    s.tick();
    (void)loop.step();
  }
  const double v0 = loop.planner().velocity().norm();
  ASSERT_GT(v0, 0.1);
  s.tracker.set_connected(false);
  s.tick();
  auto c = loop.step();
  EXPECT_EQ(c.intention.state, IntentionState::kOff);
  EXPECT_EQ(c.intention.previous, IntentionState::kOn);
  EXPECT_EQ(c.intention.transition, gaze::Transition::kMissing);
  double prev = c.camera_rate.norm();
  EXPECT_NEAR(prev, v0 - pl.brake_acceleration * s.dt, 1e-9);
  int cycles = 1;
  while (prev > 0 && cycles < 100) {
    s.tick();
    c = loop.step();
    ASSERT_LE(c.camera_rate.norm(), prev);
    prev = c.camera_rate.norm();
    ++cycles;
  }
  EXPECT_LE(cycles, std::ceil(v0 / (pl.brake_acceleration * s.dt)) + 1);
  // The zoom (10 mm/s at most) brakes at 0.2 m/s^2: at rest within 5 cycles of the rotation.
  for (int k = 0; k < 5; ++k) {
    s.tick();
    (void)loop.step();
  }
  for (int k = 0; k < 50; ++k) {
    s.tick();
    ASSERT_TRUE(loop.step().twist.isZero(0.0));
  }
}

TEST(GazeLoop, AnArmFaultSendsAnExplicitStopAndRestartsFromRest) {
  test::GazeScene s(*sim::EyeTracker::create(sim::EyeTrackerConfig{}, pan_right(), sim::ScriptEnd::Hold, 12));
  Loop loop = make_loop(s);
  for (int k = 0; k < 200; ++k) {
    s.tick();
    (void)loop.step();
  }
  ASSERT_GT(loop.planner().velocity().norm(), 0.1);
  s.arm.set_fault(true);
  for (int k = 0; k < 20; ++k) {
    s.tick();
    const auto c = loop.step();
    EXPECT_TRUE(c.stopped);
    EXPECT_EQ(c.stop_reason, StopReason::kDeviceFault);
    EXPECT_TRUE(c.device_error);
    EXPECT_TRUE(c.twist.isZero(0.0));
    EXPECT_TRUE(s.arm.state().twist.isZero(0.0));
  }
  s.arm.set_fault(false);
  double prev = 0.0;
  for (int k = 0; k < 50; ++k) {
    s.tick();
    const auto c = loop.step();
    EXPECT_FALSE(c.stopped);
    EXPECT_LE(c.camera_rate.norm() - prev, loop.config().planner.max_acceleration * s.dt * (1 + 1e-9));
    prev = c.camera_rate.norm();
  }
  EXPECT_GT(prev, 0.0);
}

TEST(GazeLoop, CreationIsCheckedAndACycleAllocatesNothing) {
  {
    test::GazeScene s(*sim::EyeTracker::create(sim::EyeTrackerConfig{}, 1));
    auto cfg = test::GazeScene::loop_config();
    cfg.planner.max_velocity = 1.0;  // above the arm's 0.5 rad/s
    EXPECT_EQ(Loop::create(s.tracker, s.arm, s.clock, cfg, test::SimStereoDepth{}).code(),
              Errc::kInvalidArgument);
    cfg = test::GazeScene::loop_config();
    cfg.intention.noisy.tolerance = 2.0;
    EXPECT_FALSE(Loop::create(s.tracker, s.arm, s.clock, cfg, test::SimStereoDepth{}));
    cfg = test::GazeScene::loop_config();
    cfg.p_base_pivot = Vec3<double>(std::numeric_limits<double>::quiet_NaN(), 0, 0);
    EXPECT_EQ(Loop::create(s.tracker, s.arm, s.clock, cfg, test::SimStereoDepth{}).code(), Errc::kNotFinite);
  }
  sim::EyeTrackerConfig tc;
  tc.fixation_max_s = 1.5;
  test::GazeScene s(*sim::EyeTracker::create(tc, 21));
  Loop loop = make_loop(s);
  for (int k = 0; k < 500; ++k) {
    s.tick();
    (void)loop.step();
  }
  test::AllocationCounter counter;
  for (int k = 0; k < 5000; ++k) {
    s.tick();
    (void)loop.step();
  }
  EXPECT_EQ(counter.count(), 0u);
}

}  // namespace
