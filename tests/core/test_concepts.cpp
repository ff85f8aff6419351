// Minimal device types, one per hardware concept: they show what a driver must provide and the
// static_asserts prove that the concepts accept them (and reject types that miss a member).
#include <gtest/gtest.h>

#include <cstdint>
#include <trocar/hw/concepts.hpp>
#include <vector>

namespace {

using namespace trocar;

struct MinimalCamera {
  using pixel_type = std::uint8_t;
  std::vector<std::uint8_t> pixels = std::vector<std::uint8_t>(8 * 6, 0);
  std::uint64_t n = 0;
  Result<hw::InterlacedFrame<std::uint8_t>> grab() {
    hw::InterlacedFrame<std::uint8_t> f;
    f.image = ImageView<const std::uint8_t>(pixels.data(), 8, 6);
    f.timestamp_s = 0.04 * static_cast<double>(n);
    f.first_field = Field::Odd;
    f.sequence = n++;
    return f;
  }
  [[nodiscard]] int width() const { return 8; }
  [[nodiscard]] int height() const { return 6; }
};

struct MinimalStrobe {
  bool on[2] = {true, true};
  [[nodiscard]] Field lit_field(hw::MarkerGroup g) const {
    return g == hw::MarkerGroup::Lasers ? Field::Even : Field::Odd;
  }
  [[nodiscard]] bool enabled(hw::MarkerGroup g) const { return on[static_cast<int>(g)]; }
  Status set_enabled(hw::MarkerGroup g, bool v) {
    on[static_cast<int>(g)] = v;
    return ok();
  }
};

struct MinimalRobot {
  hw::RcmVelocity last;
  Status send(const hw::RcmCommand& c) {
    last = hw::rcm_velocity(c);
    return ok();
  }
  void stop() noexcept { last = {}; }
  [[nodiscard]] hw::RcmState state() const {
    hw::RcmState s;
    s.velocity = last;
    return s;
  }
  [[nodiscard]] hw::RcmLimits limits() const { return {}; }
  [[nodiscard]] double period_s() const { return 0.02; }
};

struct RobotWhoseStopMayThrow {
  Status send(const hw::RcmCommand&) { return ok(); }
  void stop() {}
  [[nodiscard]] hw::RcmState state() const { return {}; }
  [[nodiscard]] hw::RcmLimits limits() const { return {}; }
  [[nodiscard]] double period_s() const { return 0.02; }
};

struct MinimalMirror {
  Vec2<double> q = Vec2<double>::Zero();
  Status command_velocity(const CheckedCommand<2>&) { return ok(); }
  [[nodiscard]] Vec2<double> joint_positions() const { return q; }
  [[nodiscard]] hw::MirrorLimits limits() const { return {}; }
};

struct MinimalEyeTracker {
  std::optional<hw::GazeSample> poll() { return std::nullopt; }
  [[nodiscard]] double rate_hz() const { return 60.0; }
  [[nodiscard]] bool connected() const { return true; }
};

struct MinimalLaser {
  bool firing = false;
  Status fire() {
    firing = true;
    return ok();
  }
  Status pulse(double) { return fire(); }
  Status set_power(double w) {
    if (!(w >= 0.0 && w <= 1.0)) return fail(Errc::kOutOfRange, "MinimalLaser: power outside [0, 1] W");
    power = w;
    return ok();
  }
  void off() noexcept { firing = false; }
  [[nodiscard]] bool is_firing() const { return firing; }
  [[nodiscard]] bool interlock_closed() const { return true; }
  [[nodiscard]] double power_w() const { return power; }
  [[nodiscard]] double max_power_w() const { return 1.0; }
  double power = 0.1;
};

struct MinimalClock {
  double t = 0.0;
  [[nodiscard]] double now() const noexcept { return t; }
};
struct ClockThatMayThrow {
  [[nodiscard]] double now() const { return 0.0; }
};

struct MinimalJointRobot {
  static constexpr int kJoints = 3;
  Vec3<double> q = Vec3<double>::Zero();
  Status send(const CheckedCommand<3>& c) {
    q += 0.02 * c.velocity();
    return ok();
  }
  void stop() noexcept {}
  [[nodiscard]] hw::JointState<3> state() const {
    hw::JointState<3> s;
    s.position = q;
    return s;
  }
  [[nodiscard]] hw::JointLimits<3> joint_limits() const { return {}; }
  [[nodiscard]] double period_s() const { return 0.02; }
};

struct MinimalArm {
  Status send(const hw::TwistCommand&) { return ok(); }
  void stop() noexcept {}
  [[nodiscard]] hw::CartesianState state() const { return {}; }
  [[nodiscard]] CommandLimits<6> limits() const { return {}; }
  [[nodiscard]] double period_s() const { return 0.01; }
};

template <class Pixel>
struct MinimalProgressiveCamera {
  using pixel_type = Pixel;
  std::vector<Pixel> pixels = std::vector<Pixel>(4 * 3);
  Result<hw::Frame<Pixel>> grab() {
    hw::Frame<Pixel> f;
    f.image = ImageView<const Pixel>(pixels.data(), 4, 3);
    return f;
  }
  [[nodiscard]] hw::Intrinsics<double> intrinsics() const { return {}; }
};

struct MinimalStereo {
  using pixel_type = std::uint16_t;
  Result<hw::StereoFrame<std::uint16_t>> grab() { return hw::StereoFrame<std::uint16_t>{}; }
  [[nodiscard]] hw::StereoCalibration calibration() const { return {}; }
};

struct MinimalPoseTracker {
  std::optional<hw::PoseSample> poll() { return hw::PoseSample{}; }
  [[nodiscard]] double rate_hz() const { return 100.0; }
};

static_assert(hw::InterlacedCamera<MinimalCamera>);
static_assert(hw::MarkerStrobe<MinimalStrobe>);
static_assert(hw::RcmVelocityRobot<MinimalRobot>);
static_assert(!hw::RcmVelocityRobot<RobotWhoseStopMayThrow>, "stop() must be noexcept");
struct RobotTakingRawVelocities {
  Status send(const hw::RcmVelocity&) { return ok(); }
  void stop() noexcept {}
  [[nodiscard]] hw::RcmState state() const { return {}; }
  [[nodiscard]] hw::RcmLimits limits() const { return {}; }
  [[nodiscard]] double period_s() const { return 0.02; }
};
static_assert(!hw::RcmVelocityRobot<RobotTakingRawVelocities>, "a raw velocity must not reach a device");
static_assert(hw::SteeringMirror<MinimalMirror>);
static_assert(hw::EyeTracker<MinimalEyeTracker>);
static_assert(hw::Laser<MinimalLaser>);
static_assert(!hw::Laser<MinimalEyeTracker>);
static_assert(hw::Clock<MinimalClock>);
static_assert(!hw::Clock<ClockThatMayThrow>, "now() must be noexcept");
static_assert(hw::JointVelocityRobot<MinimalJointRobot>);
static_assert(!hw::JointVelocityRobot<MinimalRobot>);
static_assert(hw::CartesianArm<MinimalArm>);
static_assert(!hw::CartesianArm<MinimalJointRobot>);
static_assert(hw::ProgressiveCamera<MinimalProgressiveCamera<std::uint8_t>>);
static_assert(hw::ProgressiveCamera<MinimalProgressiveCamera<hw::Rgb8>>);
static_assert(hw::ProgressiveCamera<MinimalProgressiveCamera<float>>);
static_assert(!hw::ProgressiveCamera<MinimalProgressiveCamera<int>>, "int is no camera pixel");
static_assert(!hw::ProgressiveCamera<MinimalCamera>, "an interlaced camera is not progressive");
static_assert(hw::StereoCamera<MinimalStereo>);
static_assert(hw::PoseTracker<MinimalPoseTracker>);
static_assert(!hw::PoseTracker<MinimalEyeTracker>);
static_assert(!hw::InterlacedCamera<MinimalLaser>);

// A generic function written against a concept, as trocar's algorithms are.
template <hw::RcmVelocityRobot R>
Status send_twice(R& robot, CommandGate<4>& gate, const hw::RcmVelocity& v) {
  TROCAR_TRY(robot.send(gate.check(hw::to_vector(v))));
  return robot.send(gate.check(hw::to_vector(v)));
}

TEST(Concepts, GenericCodeDrivesAMinimalDevice) {
  MinimalRobot robot;
  auto gate = CommandGate<4>::create(hw::command_limits(robot.limits()), robot.period_s());
  ASSERT_TRUE(gate);
  ASSERT_TRUE(send_twice(robot, *gate, hw::RcmVelocity{0.01, -0.01, 0.001, 0.0}));
  EXPECT_DOUBLE_EQ(robot.last.wx, 0.01);
  robot.stop();
  EXPECT_DOUBLE_EQ(robot.last.wx, 0.0);

  MinimalCamera cam;
  const auto f1 = cam.grab();
  const auto f2 = cam.grab();
  ASSERT_TRUE(f1 && f2);
  EXPECT_EQ(f2->sequence, f1->sequence + 1);
  EXPECT_EQ(f1->image.field(f1->first_field).height(), 3);
}

// A joint-space loop written against the concept, every command through the gate.
template <hw::JointVelocityRobot R>
Status drive(R& robot, const Eigen::Matrix<double, R::kJoints, 1>& raw, int cycles) {
  auto gate = CommandGate<R::kJoints>::create(hw::command_limits(robot.joint_limits()), robot.period_s());
  if (!gate) return gate.error();
  for (int i = 0; i < cycles; ++i) TROCAR_TRY(robot.send((*gate).check(raw)));
  return ok();
}

TEST(Concepts, GenericJointLoopSendsOnlyCheckedRates) {
  MinimalJointRobot robot;
  // 5 rad/s asked, 1 rad/s allowed, 10 rad/s^2: after the 0.1 s ramp each cycle moves 0.02 rad.
  ASSERT_TRUE(drive(robot, Vec3<double>(5.0, 0.0, 0.0), 50));
  EXPECT_GT(robot.state().position.x(), 0.0);
  EXPECT_LE(robot.state().position.x(), 50 * 0.02 * 1.0 + 1e-12);
  EXPECT_EQ(robot.state().position.y(), 0.0);
  MinimalLaser laser;
  EXPECT_EQ(laser.set_power(3.0).code(), Errc::kOutOfRange);
  EXPECT_DOUBLE_EQ(laser.power_w(), 0.1);
}

}  // namespace
