// The simulated devices of the second half's concepts: a monotonic SimClock stamps every reading;
// the joint robot and the Cartesian arm take only gate outputs, keep their limits and report
// saturation; the RCM robot's state readback agrees with its pose; the pose tracker samples at its
// rate with the noise it claims; progressive and stereo cameras draw a point where it projects;
// the laser's power, pulse and interlock; the eye tracker's connection status.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <trocar/core/command.hpp>
#include <trocar/core/random.hpp>
#include <trocar/sim/camera.hpp>
#include <trocar/sim/cartesian_arm.hpp>
#include <trocar/sim/clock.hpp>
#include <trocar/sim/devices.hpp>
#include <trocar/sim/eye_tracker.hpp>
#include <trocar/sim/joint_robot.hpp>
#include <trocar/sim/pose_tracker.hpp>
#include <trocar/sim/rcm_robot.hpp>
#include <vector>

#include "alloc_counter.hpp"
#include "devices.hpp"

namespace {

using namespace trocar;

TEST(SimClock, IsMonotonic) {
  sim::SimClock clock(1.0);
  EXPECT_EQ(clock.now(), 1.0);
  ASSERT_TRUE(clock.advance(0.5));
  EXPECT_EQ(clock.now(), 1.5);
  EXPECT_FALSE(clock.advance(-0.1));
  EXPECT_FALSE(clock.advance(std::numeric_limits<double>::quiet_NaN()));
  EXPECT_FALSE(clock.set(1.0));  // backwards
  ASSERT_TRUE(clock.set(2.0));
  EXPECT_EQ(clock.now(), 2.0);
}

hw::JointLimits<3> holder_limits() {
  hw::JointLimits<3> l;
  l.min_position = Vec3<double>(-0.8, -0.6, 0.0);
  l.max_position = Vec3<double>(0.8, 0.6, 0.15);
  l.max_velocity = Vec3<double>(0.5, 0.5, 0.02);
  l.max_acceleration = Vec3<double>(2.0, 2.0, 0.1);
  return l;
}

TEST(SimJointRobot, GateFedFuzzKeepsRangeAndLimitsAndIsStampedByTheClock) {
  sim::SimClock clock;
  sim::JointRobotConfig<3> cfg;
  cfg.limits = holder_limits();
  cfg.q0 = Vec3<double>(0.1, -0.1, 0.05);
  cfg.clock = &clock;
  auto robot = sim::EndoscopeHolder::create(cfg);
  ASSERT_TRUE(robot);
  sim::EndoscopeHolder& r = *robot;
  auto gate = CommandGate<3>::create(hw::command_limits(r.joint_limits()), r.period_s());
  ASSERT_TRUE(gate);
  Rng rng(21);
  const hw::JointLimits<3> l = r.joint_limits();
  Vec3<double> prev = Vec3<double>::Zero();
  int at_bound = 0;
  for (int i = 0; i < 4000; ++i) {
    Vec3<double> raw(rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-0.1, 0.1));
    if (i % 2 == 1) raw = -raw;
    if (i % 400 < 100) raw = Vec3<double>(1.0, -1.0, 0.05);  // drive into the bounds
    if (rng.bernoulli(0.01)) raw(1) = std::numeric_limits<double>::infinity();
    ASSERT_TRUE(r.send((*gate).check(raw)));
    ASSERT_TRUE(clock.advance(r.period_s()));
    const hw::JointState<3> s = r.state();
    ASSERT_EQ(s.timestamp_s, clock.now());
    ASSERT_TRUE((s.position.array() >= l.min_position.array()).all()) << i;
    ASSERT_TRUE((s.position.array() <= l.max_position.array()).all()) << i;
    ASSERT_TRUE((s.velocity.cwiseAbs().array() <= l.max_velocity.array() * (1.0 + 1e-12)).all()) << i;
    for (int k = 0; k < 3; ++k) {  // bounded change, or halted (a stop, or a joint on its bound)
      ASSERT_TRUE(std::abs(s.velocity(k) - prev(k)) <= l.max_acceleration(k) * r.period_s() + 1e-12 ||
                  s.velocity(k) == 0.0)
          << i;
    }
    at_bound += (s.position - l.max_position).cwiseAbs().minCoeff() < 1e-12 ? 1 : 0;
    prev = s.velocity;
  }
  EXPECT_GT(r.stop_commands(), 10u);
  EXPECT_GT(at_bound, 10);  // the bounds were reached and held
  EXPECT_EQ(r.command_count(), 4000u);

  // Braking at the bound is reported as saturation.
  for (int i = 0; i < 300; ++i) ASSERT_TRUE(r.send((*gate).check(Vec3<double>(0.5, 0.0, 0.0))));
  EXPECT_NEAR(r.state().position.x(), l.max_position.x(), 1e-12);
  EXPECT_TRUE(r.state().saturated);

  // A fault fails send() and is reported.
  r.set_fault(true);
  EXPECT_EQ(r.send((*gate).check(Vec3<double>::Zero())).code(), Errc::kDeviceError);
  EXPECT_EQ(r.state().fault, hw::Fault::kDevice);
  r.set_fault(false);
  EXPECT_EQ(r.state().fault, hw::Fault::kNone);

  EXPECT_FALSE(sim::EndoscopeHolder::create([] {
    sim::JointRobotConfig<3> c;
    c.q0 = Vec3<double>(5.0, 0.0, 0.0);  // outside [-1, 1]
    return c;
  }()));
}

TEST(SimJointRobot, ControlCycleAllocatesNothing) {
  auto robot = sim::JointRobot<6>::create(sim::JointRobotConfig<6>{});
  ASSERT_TRUE(robot);
  auto gate = CommandGate<6>::create(hw::command_limits((*robot).joint_limits()), (*robot).period_s());
  ASSERT_TRUE(gate);
  Rng rng(4);
  double sink = 0.0;
  test::AllocationCounter counter;
  for (int i = 0; i < 1000; ++i) {
    Vec6<double> raw;
    for (int k = 0; k < 6; ++k) raw(k) = rng.uniform(-3, 3);
    (void)(*robot).send((*gate).check(raw));
    sink += (*robot).state().position.sum();
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_TRUE(std::isfinite(sink));
}

TEST(SimCartesianArm, ConstantTwistMovesThePoseAndSaturationIsReported) {
  sim::CartesianArmConfig cfg;
  cfg.T_base_tool.translation() = Vec3<double>(0.3, 0.0, 0.4);
  auto arm = sim::CartesianArm::create(cfg);
  ASSERT_TRUE(arm);
  sim::CartesianArm& a = *arm;
  auto gate = CommandGate<6>::create(a.limits(), a.period_s());
  ASSERT_TRUE(gate);
  // v = 0.05 m/s along x, w = 0.2 rad/s about z, held 2 s (after ramps of 0.05 s and 0.04 s).
  Vec6<double> xi;
  xi << 0.05, 0.0, 0.0, 0.0, 0.0, 0.2;
  for (int i = 0; i < 200; ++i) ASSERT_TRUE(a.send((*gate).check(xi)));
  const hw::CartesianState s = a.state();
  EXPECT_LT((s.twist - xi).norm(), 1e-12);
  EXPECT_FALSE(s.saturated);
  // Linear ramp from rest over tau = 0.05 s: distance = v (T - tau / 2).
  const double x = 0.3 + 0.05 * (2.0 - 0.05 / 2.0);
  // The gate scales the change by one factor, so both ramps last the slower one's 0.05 s.
  const double yaw = 0.2 * (2.0 - 0.05 / 2.0);
  EXPECT_NEAR(s.T_base_tool.translation().x(), x, 1e-12);
  EXPECT_NEAR(s.T_base_tool.translation().z(), 0.4, 1e-15);
  EXPECT_NEAR(std::atan2(s.T_base_tool.linear()(1, 0), s.T_base_tool.linear()(0, 0)), yaw, 1e-12);
  // A twist beyond the arm's own limits through a wider gate: scaled by one factor, reported.
  CommandLimits<6> wide = a.limits();
  wide.max_velocity *= 10.0;
  auto loose = CommandGate<6>::create(wide, a.period_s());
  ASSERT_TRUE(loose);
  Vec6<double> fast;
  fast << 0.4, 0.0, 0.0, 0.0, 0.0, 0.2;
  for (int i = 0; i < 100; ++i) ASSERT_TRUE(a.send((*loose).check(fast)));
  EXPECT_TRUE(a.state().saturated);
  EXPECT_NEAR(a.state().twist(0), 0.1, 1e-12);   // the binding component at its bound
  EXPECT_NEAR(a.state().twist(5), 0.05, 1e-12);  // the other scaled by the same 1/4
  // A stop brakes at once.
  ASSERT_TRUE(a.send((*gate).stop(StopReason::kRequested, "test")));
  EXPECT_TRUE(a.state().twist.isZero());
  EXPECT_EQ(a.stop_commands(), 1u);
}

TEST(SimRcmRobot, StateReadbackAgreesWithThePose) {
  sim::SimClock clock(3.0);
  sim::RcmRobotConfig cfg;
  cfg.clock = &clock;
  auto robot = sim::RcmRobot::create(cfg);
  ASSERT_TRUE(robot);
  sim::RcmRobot& r = *robot;
  for (int i = 0; i < 50; ++i) ASSERT_TRUE(r.send(test::pass(hw::RcmVelocity{0.2, -0.1, 0.005, 0.3})));
  const hw::RcmState s = r.state();
  EXPECT_EQ(s.timestamp_s, 3.0);
  EXPECT_LT((s.T_world_tool.matrix() - r.T_world_tool().matrix()).norm(), 1e-15);
  EXPECT_DOUBLE_EQ(s.coordinates.depth, r.depth());
  EXPECT_NEAR(s.coordinates.tilt, r.tilt(), 1e-15);
  EXPECT_DOUBLE_EQ(s.coordinates.roll, r.roll());
  // Tool axis from (tilt, azimuth) in R_Q.
  const Vec3<double> axis(std::sin(s.coordinates.tilt) * std::cos(s.coordinates.azimuth),
                          std::sin(s.coordinates.tilt) * std::sin(s.coordinates.azimuth),
                          std::cos(s.coordinates.tilt));
  EXPECT_LT((s.T_world_trocar.linear() * axis - r.tool_axis()).norm(), 1e-12);
  EXPECT_DOUBLE_EQ(s.velocity.wx, r.velocity().wx);
  EXPECT_FALSE(s.saturated);
  ASSERT_TRUE(r.send(test::pass(hw::RcmVelocity{5.0, 0.0, 0.0, 0.0})));
  EXPECT_TRUE(r.state().saturated);
}

TEST(SimPoseTracker, SamplesAtItsRateWithTheNoiseItClaims) {
  sim::SimClock clock;
  sim::PoseTrackerConfig cfg;
  cfg.rate_hz = 100.0;
  cfg.position_sigma = 1e-3;
  cfg.angle_sigma = 2e-3;
  cfg.seed = 9;
  auto tracker = sim::PoseTracker::create(cfg, clock);
  ASSERT_TRUE(tracker);
  const Pose3d truth =
      se3::make_pose<double>(so3::exp<double>(Vec3<double>(0.3, -0.2, 1.0)), Vec3<double>(0.1, 0.2, 1.5));
  (*tracker).set_true_pose(truth);
  int n = 0;
  double sum_sq = 0.0, sum_ang_sq = 0.0, last_t = -1.0;
  Vec3<double> sum = Vec3<double>::Zero();
  for (int i = 0; i < 10000; ++i) {  // 10 s at 1 kHz polling
    ASSERT_TRUE(clock.advance(0.001));
    while (auto s = (*tracker).poll()) {
      ASSERT_TRUE(s->valid);
      ASSERT_GT(s->timestamp_s, last_t);
      ASSERT_LE(s->timestamp_s, clock.now() + 1e-12);
      last_t = s->timestamp_s;
      const Vec3<double> e = s->T_tracker_marker.translation() - truth.translation();
      sum += e;
      sum_sq += e.squaredNorm();
      sum_ang_sq += so3::log<double>(s->T_tracker_marker.linear() * truth.linear().transpose()).squaredNorm();
      EXPECT_NEAR(s->residual_m, std::sqrt(3.0) * 1e-3, 1e-15);
      ++n;
    }
  }
  EXPECT_NEAR(n, 1000, 1);
  // Per-axis std 1 mm: the mean of n samples is within 4 sigma / sqrt(n); the RMS within 5 %.
  EXPECT_LT(sum.cwiseAbs().maxCoeff() / n, 4.0 * 1e-3 / std::sqrt(n));
  EXPECT_NEAR(std::sqrt(sum_sq / (3.0 * n)), 1e-3, 0.05e-3);
  EXPECT_NEAR(std::sqrt(sum_ang_sq / (3.0 * n)), 2e-3, 0.1e-3);
  // Hidden marker: samples still come, marked invalid.
  (*tracker).set_visible(false);
  ASSERT_TRUE(clock.advance(0.05));
  int invalid = 0;
  while (auto s = (*tracker).poll()) invalid += s->valid ? 0 : 1;
  EXPECT_GE(invalid, 1);
  // Fallen far behind: the stale slots are dropped, not replayed.
  ASSERT_TRUE(clock.advance(10.0));
  int burst = 0;
  while ((*tracker).poll()) ++burst;
  EXPECT_LE(burst, 2);
}

TEST(SimCameras, ProgressiveAndStereoDrawAPointWhereItProjects) {
  sim::SimClock clock(0.5);
  const hw::Intrinsics<double> k = sim::make_intrinsics<double>(160, 120, 1.0);
  hw::StereoCalibration calib;
  calib.left = calib.right = k;
  calib.T_left_right.translation() = Vec3<double>(0.06, 0.0, 0.0);  // 6 cm baseline
  auto pair = sim::StereoPair<std::uint8_t>::create(calib, Pose3d::Identity(), &clock);
  ASSERT_TRUE(pair);
  const Vec3<double> p(0.02, -0.01, 0.5);
  (*pair).set_points(&p, 1);
  (*pair).left().spot = (*pair).right().spot = 200;
  auto f = (*pair).grab();
  ASSERT_TRUE(f);
  EXPECT_EQ(f->left.timestamp_s, 0.5);
  EXPECT_EQ(f->right.timestamp_s, 0.5);
  EXPECT_EQ(f->left.sequence, 0u);
  const double fx = k.fx;
  // Left: u = fx x / z + cx; right camera 6 cm to the right sees it fx * 0.06 / z further left.
  const int ul = static_cast<int>(std::lround(fx * 0.02 / 0.5 + k.cx));
  const int ur = static_cast<int>(std::lround(fx * (0.02 - 0.06) / 0.5 + k.cx));
  const int v = static_cast<int>(std::lround(k.fy * -0.01 / 0.5 + k.cy));
  EXPECT_EQ(f->left.image(ul, v), 200);
  EXPECT_EQ(f->right.image(ur, v), 200);
  EXPECT_EQ(f->left.image(ur, v), 0);
  EXPECT_EQ((*pair).calibration().T_left_right.translation().x(), 0.06);

  auto cam = sim::PinholeCamera<double>::create(k);
  ASSERT_TRUE(cam);
  sim::ProgressiveCamera<hw::Rgb8> colour(*cam);
  colour.spot = hw::Rgb8{255, 0, 0};
  colour.set_points(&p, 1);
  auto c0 = colour.grab();
  auto c1 = colour.grab();
  ASSERT_TRUE(c0 && c1);
  EXPECT_EQ(c1->sequence, 1u);
  EXPECT_DOUBLE_EQ(c1->timestamp_s, 0.04);
  EXPECT_EQ(c1->image(ul, v).r, 255);
  EXPECT_EQ(c1->image(ul, v).g, 0);
  EXPECT_EQ(colour.intrinsics().width, 160);
  colour.set_fault(true);
  EXPECT_EQ(colour.grab().code(), Errc::kDeviceError);
}

TEST(SimLaser, PowerPulseAndInterlock) {
  sim::Laser laser(true, 1.5);
  EXPECT_EQ(laser.max_power_w(), 1.5);
  ASSERT_TRUE(laser.set_power(1.0));
  EXPECT_EQ(laser.power_w(), 1.0);
  EXPECT_EQ(laser.set_power(2.0).code(), Errc::kOutOfRange);
  EXPECT_EQ(laser.set_power(-0.1).code(), Errc::kOutOfRange);
  EXPECT_EQ(laser.set_power(std::numeric_limits<double>::quiet_NaN()).code(), Errc::kOutOfRange);
  EXPECT_EQ(laser.power_w(), 1.0);
  EXPECT_EQ(laser.pulse(0.0).code(), Errc::kInvalidArgument);
  ASSERT_TRUE(laser.pulse(0.1));
  EXPECT_TRUE(laser.is_firing());
  for (int i = 0; i < 9; ++i) laser.advance(0.01);
  EXPECT_TRUE(laser.is_firing());
  EXPECT_NEAR(laser.pulse_remaining_s(), 0.01, 1e-12);
  laser.advance(0.011);
  EXPECT_FALSE(laser.is_firing());
  laser.set_interlock(false);
  EXPECT_FALSE(laser.interlock_closed());
  EXPECT_EQ(laser.pulse(0.1).code(), Errc::kSafetyStop);
  EXPECT_FALSE(laser.is_firing());
}

TEST(SimEyeTracker, ConnectionStatus) {
  // A scripted fixation, then a scripted outage of 0.3 s, then fixation for ever.
  std::vector<sim::GazeSegment> script{{sim::GazeEvent::Fixation, 1.5, Vec2<double>(0.4, 0.6)},
                                       {sim::GazeEvent::ConnectionLost, 0.3, Vec2<double>(0.4, 0.6)},
                                       {sim::GazeEvent::Fixation, 0.5, Vec2<double>(0.4, 0.6)}};
  auto tracker = sim::EyeTracker::create(test::exact_tracker_config(), script, sim::ScriptEnd::Hold, 3);
  ASSERT_TRUE(tracker);
  sim::EyeTracker& e = *tracker;
  EXPECT_TRUE(e.connected());
  e.advance(0.5);
  int before = 0;
  while (e.poll()) ++before;
  EXPECT_GT(before, 0);
  e.set_connected(false);
  EXPECT_FALSE(e.connected());
  e.advance(0.5);
  EXPECT_FALSE(e.poll().has_value());
  e.set_connected(true);
  EXPECT_TRUE(e.connected());
  EXPECT_FALSE(e.poll().has_value());  // the samples of the outage are lost
  e.advance(0.1);
  EXPECT_TRUE(e.poll().has_value());
  // The scripted outage (1.5 s to 1.8 s) reads as disconnected while its slots are produced.
  e.advance(0.5);  // now 1.6 s
  while (e.poll()) {
  }
  EXPECT_FALSE(e.connected());
  e.advance(0.4);
  EXPECT_TRUE(e.poll().has_value());
  EXPECT_TRUE(e.connected());
}

}  // namespace
