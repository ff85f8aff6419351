// The simulated RCM robot: the tool passes through the trocar point in every state (1e-9 m over
// thousands of random commands), velocity and acceleration limits hold, the tip moves as Krupa et
// al.'s eq. 12 says, the depth and tilt stops hold, bad commands brake, stop() halts at once, and
// the control cycle allocates nothing.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <thread>
#include <trocar/core/command.hpp>
#include <trocar/sim/camera.hpp>
#include <trocar/sim/organ.hpp>
#include <trocar/sim/random.hpp>
#include <trocar/sim/rcm_robot.hpp>
#include <type_traits>

#include "alloc_counter.hpp"
#include "devices.hpp"

namespace {

using namespace trocar;

/// Distance from the trocar point to the tool's line (through the tip, along z of R_L).
double trocar_to_tool_line(const sim::RcmRobot& r) {
  const Pose3d T = r.T_world_tool();
  const Vec3<double> z = T.linear().col(2);
  const Vec3<double> q = r.trocar_point() - T.translation();
  return (q - q.dot(z) * z).norm();
}

sim::RcmRobotConfig tilted_config() {
  sim::RcmRobotConfig c;
  c.T_world_trocar =
      se3::make_pose<double>(so3::exp<double>(Vec3<double>(0.3, -0.2, 0.1)), Vec3<double>(0.1, -0.05, 0.2));
  c.R_trocar_tool = so3::exp<double>(Vec3<double>(0.2, 0.1, 0.4));
  c.depth = 0.12;
  c.limits.min_depth = 0.02;
  c.limits.max_depth = 0.25;
  return c;
}

TEST(SimRcmRobot, ToolPassesThroughTheTrocarInEveryState) {
  auto robot = sim::RcmRobot::create(tilted_config());
  ASSERT_TRUE(robot);
  sim::RcmRobot& r = *robot;
  const hw::RcmLimits& l = r.limits();
  sim::Rng rng(7);
  int stops = 0, nan_commands = 0;
  double max_dist = 0.0;
  for (int i = 0; i < 20000; ++i) {
    // Hold each random command for a few cycles, up to twice the limits.
    if (i % 5 == 0) {
      hw::RcmVelocity v = test::random_rcm_command(rng, l, 2.0);
      if (rng.bernoulli(0.01)) {
        v.wy = std::numeric_limits<double>::quiet_NaN();
        ++nan_commands;
        // The gate turns it into a stop: the robot halts at once.
        ASSERT_TRUE(r.send(test::pass(v)));
        EXPECT_EQ(r.last_stop_reason(), StopReason::kNotFinite);
        EXPECT_EQ(r.velocity().wx, 0.0);
        continue;
      }
      if (rng.bernoulli(0.01)) {
        r.stop();
        ++stops;
      }
      ASSERT_TRUE(r.send(test::pass(v)));
    } else {
      ASSERT_TRUE(r.send(test::pass(r.command())));
    }
    const double d = trocar_to_tool_line(r);
    max_dist = std::max(max_dist, d);
    ASSERT_LT(d, 1e-9) << "cycle " << i;
    // The trocar point is at -d2 along the tool axis in R_L.
    ASSERT_LT((r.T_world_tool() * Vec3<double>(0, 0, -r.depth()) - r.trocar_point()).norm(), 1e-9);
    const Mat3<double> R = r.T_world_tool().linear();
    ASSERT_LT((R.transpose() * R - Mat3<double>::Identity()).cwiseAbs().maxCoeff(), 1e-12);
    ASSERT_GE(r.depth(), l.min_depth);
    ASSERT_LE(r.depth(), l.max_depth);
    ASSERT_LE(r.tilt(), r.config().max_tilt + 1e-9);
  }
  EXPECT_GT(stops, 10);
  EXPECT_GT(nan_commands, 10);
  EXPECT_EQ(r.stop_count(), static_cast<std::uint64_t>(stops));
  std::printf("max trocar-to-tool-line distance over 20000 random cycles: %.3g m\n", max_dist);
}

TEST(SimRcmRobot, VelocityAndAccelerationLimitsHold) {
  sim::RcmRobotConfig c = tilted_config();
  c.max_tilt = 1.5;
  auto robot = sim::RcmRobot::create(c);
  ASSERT_TRUE(robot);
  sim::RcmRobot& r = *robot;
  const hw::RcmLimits& l = r.limits();
  const double dt = r.period_s(), tol = 1e-12;
  sim::Rng rng(11);
  hw::RcmVelocity prev = r.velocity();
  int checked = 0, saturated = 0;
  for (int i = 0; i < 10000; ++i) {
    if (i % 7 == 0) {
      const hw::RcmVelocity v = test::random_rcm_command(rng, l, 3.0);
      ASSERT_TRUE(r.send(test::pass(v)));
    } else {
      ASSERT_TRUE(r.send(test::pass(r.command())));
    }
    const hw::RcmVelocity v = r.velocity();
    saturated += r.saturated();
    ASSERT_LE(std::abs(v.wx), l.max_angular_rate + tol);
    ASSERT_LE(std::abs(v.wy), l.max_angular_rate + tol);
    ASSERT_LE(std::abs(v.vz), l.max_insertion_speed + tol);
    ASSERT_LE(std::abs(v.roll_rate), l.max_roll_rate + tol);
    if (!r.hit_limit()) {  // a hard stop is the one allowed jump
      ASSERT_LE(std::abs(v.wx - prev.wx), l.max_angular_accel * dt + tol) << i;
      ASSERT_LE(std::abs(v.wy - prev.wy), l.max_angular_accel * dt + tol) << i;
      ASSERT_LE(std::abs(v.vz - prev.vz), l.max_insertion_accel * dt + tol) << i;
      ASSERT_LE(std::abs(v.roll_rate - prev.roll_rate), l.max_roll_accel * dt + tol) << i;
      ++checked;
    }
    prev = v;
  }
  EXPECT_GT(saturated, 1000);
  EXPECT_GT(checked, 9000);  // hard stops are rare: the depth is braked before its limits
}

TEST(SimRcmRobot, SaturationKeepsTheDirectionAndRampsAtTheAccelerationLimit) {
  sim::RcmRobotConfig c;
  c.depth = 0.1;
  auto robot = sim::RcmRobot::create(c);
  ASSERT_TRUE(robot);
  sim::RcmRobot& r = *robot;
  const hw::RcmLimits& l = r.limits();
  const double dt = r.period_s();
  // wx = 4 * max, wy = 2 * max: scaled by 1/4, so wy reaches half of max.
  const hw::RcmVelocity cmd{4 * l.max_angular_rate, 2 * l.max_angular_rate, 0.0, 0.0};
  ASSERT_TRUE(r.send(test::pass(cmd)));
  EXPECT_TRUE(r.saturated());
  EXPECT_NEAR(r.velocity().wx, l.max_angular_accel * dt, 1e-12);  // one period of ramp
  const int ramp = static_cast<int>(std::ceil(l.max_angular_rate / (l.max_angular_accel * dt)));
  for (int i = 1; i < ramp + 2; ++i) ASSERT_TRUE(r.send(test::pass(cmd)));
  EXPECT_NEAR(r.velocity().wx, l.max_angular_rate, 1e-12);
  EXPECT_NEAR(r.velocity().wy, 0.5 * l.max_angular_rate, 1e-12);
}

TEST(SimRcmRobot, TipMovesAsEquation12) {
  sim::RcmRobotConfig c = tilted_config();
  c.advance_on_send = false;
  auto robot = sim::RcmRobot::create(c);
  ASSERT_TRUE(robot);
  sim::RcmRobot& r = *robot;
  const hw::RcmVelocity cmd{0.12, -0.07, 0.004, 0.3};
  ASSERT_TRUE(r.send(test::pass(cmd)));
  EXPECT_EQ(r.time_s(), 0.0);                              // no motion without step()
  for (int i = 0; i < 50; ++i) ASSERT_TRUE(r.step(0.01));  // reach the commanded velocity
  ASSERT_NEAR(r.velocity().wx, cmd.wx, 1e-12);
  ASSERT_NEAR(r.velocity().vz, cmd.vz, 1e-12);
  const Pose3d T0 = r.T_world_tool();
  const double d2 = r.depth();
  const double h = 1e-6;
  ASSERT_TRUE(r.step(h));
  const Vec3<double> v_tool = T0.linear().transpose() * (r.tip() - T0.translation()) / h;
  const Vec3<double> expected(d2 * cmd.wy, -d2 * cmd.wx, cmd.vz);  // eq. 12
  EXPECT_LT((v_tool - expected).norm(), 1e-6 * expected.norm() + 1e-12) << v_tool.transpose();
  EXPECT_LT((r.tip_velocity_tool() - expected).norm(), 1e-7);
  // The roll turns the tool frame about its own axis: the axis itself does not move by roll.
  EXPECT_NEAR(r.roll(), 0.3 * (50 * 0.01 - 0.5 * 0.3 / 10.0) + 0.3 * h, 1e-9);
  EXPECT_EQ(r.step(0.0).code(), Errc::kInvalidArgument);
  EXPECT_FALSE(r.step(-1.0));
}

TEST(SimRcmRobot, PointedOrganPointMovesAsEquation14) {
  // The tool points at a tilted plane; P (where the axis meets it) moves at (d wy, -d wx, d') in
  // R_L with d = d0 + d2 (Krupa et al. eq. 14 before the rotation R_CL into the camera frame).
  sim::RcmRobotConfig c = tilted_config();
  c.advance_on_send = false;
  auto robot = sim::RcmRobot::create(c);
  ASSERT_TRUE(robot);
  sim::RcmRobot& r = *robot;
  const Vec3<double> axis = r.tool_axis();
  auto organ =
      sim::Organ<double>::plane(r.tip() + 0.06 * axis, -(axis + Vec3<double>(0.2, -0.1, 0.0)).normalized());
  ASSERT_TRUE(organ);
  const hw::RcmVelocity cmd{0.1, 0.05, 0.003, 0.0};
  ASSERT_TRUE(r.send(test::pass(cmd)));
  for (int i = 0; i < 50; ++i) ASSERT_TRUE(r.step(0.01));
  const auto h0 = sim::tool_axis_hit(r, *organ);
  ASSERT_TRUE(h0);
  EXPECT_NEAR(h0->d, h0->d0 + r.depth(), 1e-15);
  EXPECT_LT((h0->point - (r.trocar_point() + h0->d * r.tool_axis())).norm(), 1e-12);
  const Mat3<double> R0 = r.T_world_tool().linear();
  const double h = 1e-6;
  ASSERT_TRUE(r.step(h));
  const auto h1 = sim::tool_axis_hit(r, *organ);
  ASSERT_TRUE(h1);
  const Vec3<double> v = R0.transpose() * (h1->point - h0->point) / h;
  const double d_dot = (h1->d - h0->d) / h;
  const Vec3<double> expected(h0->d * cmd.wy, -h0->d * cmd.wx, d_dot);
  EXPECT_LT((v - expected).norm(), 1e-5 * expected.norm()) << v.transpose() << " vs " << expected.transpose();
  // A tool pointing away from the organ reports no hit.
  auto behind = sim::Organ<double>::plane(r.tip() - 0.05 * r.tool_axis(), r.tool_axis());
  ASSERT_TRUE(behind);
  EXPECT_EQ(sim::tool_axis_hit(r, *behind).code(), Errc::kNotVisible);
}

TEST(SimRcmRobot, DepthIsBrakedInsideItsRange) {
  sim::RcmRobotConfig c;
  c.depth = 0.2;
  c.limits.max_depth = 0.22;
  auto robot = sim::RcmRobot::create(c);
  ASSERT_TRUE(robot);
  sim::RcmRobot& r = *robot;
  double prev_vz = 0.0;
  for (int i = 0; i < 500; ++i) {
    ASSERT_TRUE(r.send(test::pass(hw::RcmVelocity{0.0, 0.0, 1.0, 0.0})));  // push deeper, saturated
    ASSERT_LE(r.depth(), 0.22);
    if (!r.hit_limit()) {
      ASSERT_LE(std::abs(r.velocity().vz - prev_vz), r.limits().max_insertion_accel * r.period_s() + 1e-12);
    }
    prev_vz = r.velocity().vz;
  }
  EXPECT_NEAR(r.depth(), 0.22, 1e-3);
  EXPECT_NEAR(r.velocity().vz, 0.0, 1e-3);
  EXPECT_LE(r.limit_hits(), 5u);
  // And back out to min_depth = 0.
  for (int i = 0; i < 2000; ++i) ASSERT_TRUE(r.send(test::pass(hw::RcmVelocity{0.0, 0.0, -1.0, 0.0})));
  EXPECT_GE(r.depth(), 0.0);
  EXPECT_NEAR(r.depth(), 0.0, 1e-3);
}

TEST(SimRcmRobot, TiltConeIsAHardStop) {
  sim::RcmRobotConfig c;
  c.max_tilt = 0.4;
  auto robot = sim::RcmRobot::create(c);
  ASSERT_TRUE(robot);
  sim::RcmRobot& r = *robot;
  for (int i = 0; i < 400; ++i) {
    ASSERT_TRUE(r.send(test::pass(hw::RcmVelocity{0.5, 0.0, 0.0, 0.2})));
    ASSERT_LE(r.tilt(), 0.4 + 1e-12);
    ASSERT_LT(trocar_to_tool_line(r), 1e-9);
  }
  EXPECT_GT(r.tilt(), 0.4 - 0.5 * 0.02 - 1e-9);  // stopped within one period of motion
  EXPECT_GT(r.limit_hits(), 0u);
}

// At the cone's rim only the outward part of (wx, wy) is dropped: a command with a tangential
// part slides the axis round the rim at the tangential rate. (The stop used to freeze wx and wy
// altogether, so the azimuth did not move.)
TEST(SimRcmRobot, TiltConeKeepsTheTangentialMotion) {
  sim::RcmRobotConfig c;
  c.max_tilt = 0.4;
  c.R_trocar_tool = so3::exp<double>(Vec3<double>(0.38, 0.0, 0.0));  // 0.02 rad inside the rim
  auto robot = sim::RcmRobot::create(c);
  ASSERT_TRUE(robot);
  sim::RcmRobot& r = *robot;
  auto azimuth = [&r] {
    const Vec3<double> a = r.T_trocar_tool().linear().col(2);
    return std::atan2(a.y(), a.x());
  };
  // wx > 0 tilts the axis further out (towards -y of R_Q); wy moves it along x of R_Q: tangential.
  const hw::RcmVelocity cmd{0.3, 0.3, 0.0, 0.0};
  const double az0 = azimuth();
  int on_rim = 0;
  double az_prev = az0, slide = 0.0;
  for (int i = 0; i < 50; ++i) {  // 1 s
    ASSERT_TRUE(r.send(test::pass(cmd)));
    ASSERT_LE(r.tilt(), 0.4 + 1e-12);
    ASSERT_LT(trocar_to_tool_line(r), 1e-9);
    if (r.hit_limit()) {
      ++on_rim;
      EXPECT_NEAR(r.tilt(), 0.4, 1e-12);
      slide += std::abs(azimuth() - az_prev);
      // The tangential rate is kept; the outward one is gone.
      EXPECT_GT(std::abs(r.velocity().wy) + std::abs(r.velocity().wx), 0.2);
    }
    az_prev = azimuth();
  }
  EXPECT_GT(on_rim, 30);
  // On the rim the axis moves at the tangential rate ~0.3 rad/s (|d a / dt| = |(wy, -wx)| with the
  // outward part removed), i.e. its azimuth at ~0.3 / sin(0.4) rad/s.
  EXPECT_GT(slide, 0.5 * 0.3 / std::sin(0.4) * on_rim * r.period_s());
  EXPECT_GT(std::abs(azimuth() - az0), 0.3);
  // A purely outward command on the rim does not move the axis at all.
  sim::RcmRobot r2 = *sim::RcmRobot::create(c);
  for (int i = 0; i < 30; ++i) ASSERT_TRUE(r2.send(test::pass(hw::RcmVelocity{0.3, 0.0, 0.0, 0.0})));
  const Vec3<double> a_before = r2.tool_axis();
  ASSERT_TRUE(r2.send(test::pass(hw::RcmVelocity{0.3, 0.0, 0.0, 0.0})));
  EXPECT_TRUE(r2.hit_limit());
  EXPECT_LT((r2.tool_axis() - a_before).norm(), 1e-9);
}

TEST(SimRcmRobot, BadCommandsBrakeAndStopHaltsAtOnce) {
  auto robot = sim::RcmRobot::create(sim::RcmRobotConfig{});
  ASSERT_TRUE(robot);
  sim::RcmRobot& r = *robot;
  const hw::RcmVelocity go{0.3, 0.0, 0.01, 0.0};
  for (int i = 0; i < 30; ++i) ASSERT_TRUE(r.send(test::pass(go)));
  ASSERT_NEAR(r.velocity().wx, 0.3, 1e-12);

  // An infinite command becomes a stop at the gate: the robot halts at once and says why.
  const Status s =
      r.send(test::pass(hw::RcmVelocity{std::numeric_limits<double>::infinity(), 0.0, 0.0, 0.0}));
  EXPECT_TRUE(s);
  EXPECT_EQ(r.velocity().wx, 0.0);
  EXPECT_EQ(r.command().wx, 0.0);
  EXPECT_EQ(r.last_stop_reason(), StopReason::kNotFinite);
  EXPECT_EQ(r.stop_commands(), 1u);
  for (int i = 0; i < 10; ++i) ASSERT_TRUE(r.send(test::pass(r.command())));
  EXPECT_EQ(r.velocity().wx, 0.0);
  EXPECT_TRUE(std::isfinite(r.tip().norm()));

  // stop() halts at once, from any thread; a later send resumes.
  for (int i = 0; i < 30; ++i) ASSERT_TRUE(r.send(test::pass(go)));
  std::thread t([&r] { r.stop(); });
  t.join();
  EXPECT_EQ(r.velocity().wx, 0.0);
  EXPECT_EQ(r.command().wx, 0.0);
  const Pose3d before = r.T_world_tool();
  ASSERT_TRUE(r.send(test::pass(hw::RcmVelocity{})));
  EXPECT_LT((r.T_world_tool().matrix() - before.matrix()).norm(), 1e-15);
  ASSERT_TRUE(r.send(test::pass(go)));
  EXPECT_NEAR(r.velocity().wx, r.limits().max_angular_accel * r.period_s(), 1e-12);
  EXPECT_EQ(r.stop_count(), 1u);

  // An injected fault fails send() and brakes.
  r.set_fault(true);
  EXPECT_EQ(r.send(test::pass(go)).code(), Errc::kDeviceError);
  EXPECT_EQ(r.command().wx, 0.0);
  r.set_fault(false);
  EXPECT_TRUE(r.send(test::pass(go)));
}

TEST(SimRcmRobot, ClosedLoopCentresThePointedSpotInTheImage) {
  // Krupa et al.'s first stage in simulation: rotate the tool (wx, wy) so that the pointed organ
  // point P reaches a target pixel, with a 2x2 image Jacobian identified by constant-rate motions.
  sim::RcmRobotConfig c;
  c.depth = 0.1;
  auto created = sim::RcmRobot::create(c);
  ASSERT_TRUE(created);
  auto organ = sim::Organ<double>::plane(Vec3<double>(0, 0, 0.2), Vec3<double>(0, 0, -1));
  ASSERT_TRUE(organ);
  auto cam = sim::PinholeCamera<double>::create(
      sim::pal_intrinsics<double>(1.0),
      sim::look_at<double>(Vec3<double>(0.05, 0.0, 0.05), Vec3<double>(0, 0, 0.2)));
  ASSERT_TRUE(cam);
  auto pixel = [&](const sim::RcmRobot& r) {
    const auto h = sim::tool_axis_hit(r, *organ);
    EXPECT_TRUE(h);
    return *cam->project(h->point);
  };
  // Identify: hold each rate for 20 periods on a copy; the integrated angle is w (N dt - dt / 2)
  // (one period of ramp at the acceleration limit).
  const double w = 0.05, dt = c.period_s;
  const int N = 20;
  Mat2<double> J;
  for (int k = 0; k < 2; ++k) {
    sim::RcmRobot probe = *created;
    const Vec2<double> uv0 = pixel(probe);
    for (int i = 0; i < N; ++i)
      ASSERT_TRUE(probe.send(test::pass(k == 0 ? hw::RcmVelocity{w, 0, 0, 0} : hw::RcmVelocity{0, w, 0, 0})));
    J.col(k) = (pixel(probe) - uv0) / (w * (N * dt - 0.5 * dt));
  }
  ASSERT_GT(std::abs(J.determinant()), 1e3);
  const Mat2<double> J_inv = J.inverse();
  sim::RcmRobot& r = *created;
  const Vec2<double> target(500.0, 200.0);
  double err = 0.0;
  for (int i = 0; i < 400; ++i) {
    const Vec2<double> e = pixel(r) - target;
    err = e.norm();
    const Vec2<double> wxy = -1.5 * J_inv * e;
    ASSERT_TRUE(r.send(test::pass(hw::RcmVelocity{wxy.x(), wxy.y(), 0.0, 0.0})));
    ASSERT_LT(trocar_to_tool_line(r), 1e-9);
  }
  EXPECT_LT(err, 0.05);                // pixels: converged (8 s at 50 Hz)
  EXPECT_NEAR(r.depth(), 0.1, 1e-15);  // vz = 0: the depth has not moved
}

TEST(SimRcmRobot, ControlCycleAllocatesNothing) {
  auto robot = sim::RcmRobot::create(tilted_config());
  ASSERT_TRUE(robot);
  sim::RcmRobot& r = *robot;
  sim::Rng rng(3);
  double sink = 0.0;
  test::AllocationCounter counter;
  for (int i = 0; i < 2000; ++i) {
    const Status s = r.send(
        test::pass(hw::RcmVelocity{rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-0.05, 0.05), 0.1}));
    if (i % 100 == 0) r.stop();
    sink += r.T_world_tool().translation().x() + r.tip().y() + r.tilt() + (s ? 0.0 : 1.0);
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_TRUE(std::isfinite(sink));
}

// A raw velocity cannot reach the robot: send() takes only what a CommandGate made.
template <class R, class V>
concept Accepts = requires(R& r, const V& v) {
  r.send(v);
};
static_assert(Accepts<sim::RcmRobot, hw::RcmCommand>);
static_assert(!Accepts<sim::RcmRobot, hw::RcmVelocity>);
static_assert(!Accepts<sim::RcmRobot, Vec4<double>>);
static_assert(!std::is_default_constructible_v<hw::RcmCommand>);
static_assert(!std::is_constructible_v<hw::RcmCommand, Vec4<double>>);

TEST(SimRcmRobot, ReceivesOnlyGateOutputsInAFuzzedLoop) {
  // A fuzzed control law (NaN, infinities, 1e30, denormals, sign flips, huge steps) behind the
  // gate built from the robot's own limits: every command the robot received is the gate's
  // output, finite, within the velocity limits and within the acceleration limits of the one
  // before, or a stop; the robot then never has to saturate.
  auto robot = sim::RcmRobot::create(tilted_config());
  ASSERT_TRUE(robot);
  sim::RcmRobot& r = *robot;
  const CommandLimits<4> lim = hw::command_limits(r.limits());
  auto gate = CommandGate<4>::create(lim, r.period_s());
  ASSERT_TRUE(gate);
  sim::Rng rng(11);
  const double inf = std::numeric_limits<double>::infinity();
  const double specials[] = {std::numeric_limits<double>::quiet_NaN(),  inf,     -inf, 1e30, -1e30,
                             std::numeric_limits<double>::denorm_min(), -1e-310, 0.0};
  Vec4<double> prev = Vec4<double>::Zero();
  int stops = 0, saturated = 0;
  for (int i = 0; i < 5000; ++i) {
    Vec4<double> raw;
    for (int k = 0; k < 4; ++k) raw(k) = rng.uniform(-3.0, 3.0) * lim.max_velocity(k);
    if (i % 2 == 1) raw = -raw;  // sign flip every cycle
    if (rng.bernoulli(0.05)) raw(static_cast<int>(rng.uniform(0.0, 3.999))) = specials[i % 8];
    const hw::RcmCommand c = (*gate).check(raw);
    ASSERT_TRUE(r.send(c));
    ASSERT_TRUE(r.last_received().has_value());
    const hw::RcmCommand& got = *r.last_received();
    ASSERT_EQ(got.velocity(), c.velocity());
    ASSERT_EQ(got.is_stop(), c.is_stop());
    ASSERT_TRUE(got.velocity().allFinite());
    ASSERT_TRUE((got.velocity().cwiseAbs().array() <= lim.max_velocity.array()).all());
    if (got.is_stop()) {
      ++stops;
      ASSERT_EQ(got.velocity(), Vec4<double>::Zero());
    } else {
      const Vec4<double> dv = (got.velocity() - prev).cwiseAbs();
      ASSERT_TRUE((dv.array() <= lim.max_acceleration.array() * r.period_s() * (1.0 + 1e-12)).all()) << i;
      // Within the robot's own limits already: the robot does not saturate what it gets.
      ASSERT_FALSE(r.saturated()) << i;
      saturated += got.saturated() ? 1 : 0;
    }
    prev = got.velocity();
  }
  EXPECT_EQ(r.command_count(), 5000u);
  EXPECT_EQ(r.stop_commands(), static_cast<std::uint64_t>(stops));
  EXPECT_GT(stops, 50);  // about 5 % * 5/8 of the cycles carried NaN or infinity
  EXPECT_GT(saturated, 2500);
  EXPECT_EQ(r.last_stop_reason(), StopReason::kNotFinite);
}

}  // namespace
