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
  [[nodiscard]] hw::RcmLimits limits() const { return {}; }
  [[nodiscard]] double period_s() const { return 0.02; }
};

struct RobotWhoseStopMayThrow {
  Status send(const hw::RcmCommand&) { return ok(); }
  void stop() {}
  [[nodiscard]] hw::RcmLimits limits() const { return {}; }
  [[nodiscard]] double period_s() const { return 0.02; }
};

struct MinimalMirror {
  Vec2<double> q = Vec2<double>::Zero();
  Status command_velocity(const Vec2<double>&) { return ok(); }
  [[nodiscard]] Vec2<double> joint_positions() const { return q; }
  [[nodiscard]] hw::MirrorLimits limits() const { return {}; }
};

struct MinimalEyeTracker {
  std::optional<hw::GazeSample> poll() { return std::nullopt; }
  [[nodiscard]] double rate_hz() const { return 60.0; }
};

struct MinimalLaser {
  bool firing = false;
  Status fire() {
    firing = true;
    return ok();
  }
  void off() noexcept { firing = false; }
  [[nodiscard]] bool is_firing() const { return firing; }
};

static_assert(hw::InterlacedCamera<MinimalCamera>);
static_assert(hw::MarkerStrobe<MinimalStrobe>);
static_assert(hw::RcmVelocityRobot<MinimalRobot>);
static_assert(!hw::RcmVelocityRobot<RobotWhoseStopMayThrow>, "stop() must be noexcept");
struct RobotTakingRawVelocities {
  Status send(const hw::RcmVelocity&) { return ok(); }
  void stop() noexcept {}
  [[nodiscard]] hw::RcmLimits limits() const { return {}; }
  [[nodiscard]] double period_s() const { return 0.02; }
};
static_assert(!hw::RcmVelocityRobot<RobotTakingRawVelocities>, "a raw velocity must not reach a device");
static_assert(hw::SteeringMirror<MinimalMirror>);
static_assert(hw::EyeTracker<MinimalEyeTracker>);
static_assert(hw::Laser<MinimalLaser>);
static_assert(!hw::Laser<MinimalEyeTracker>);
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

}  // namespace
