// The checked command path: whatever a control law emits (NaN, infinities, 1e30, denormals, sign
// flips every cycle, huge steps), what leaves the gate is finite, within the velocity limits and
// within the acceleration limits of the previous output, or an explicit stop with its reason;
// saturation is reported with the right axes; the gate allocates nothing.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <string_view>
#include <trocar/core/command.hpp>
#include <type_traits>

#include "alloc_counter.hpp"

namespace {

using namespace trocar;
using V3 = Eigen::Matrix<double, 3, 1>;

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPeriod = 0.01;

// A failed check is unreachable: nothing but the gate can make a CheckedCommand.
static_assert(!std::is_default_constructible_v<CheckedCommand<3>>);
static_assert(!std::is_constructible_v<CheckedCommand<3>, V3>);
static_assert(std::is_copy_constructible_v<CheckedCommand<3>>);

CommandLimits<3> limits() {
  CommandLimits<3> l;
  l.max_velocity = V3(0.5, 0.02, 1.0);
  l.max_acceleration = V3(5.0, 0.2, 10.0);
  return l;
}

CommandGate<3> make_gate() {
  auto g = CommandGate<3>::create(limits(), kPeriod);
  EXPECT_TRUE(g);
  return *g;
}

/// Uniform in [a, b) from the engine's raw bits (std::uniform_real_distribution differs between
/// standard libraries; the engine's output does not).
double uniform(std::mt19937_64& eng, double a, double b) {
  return a + (b - a) * static_cast<double>(eng() >> 11) * 0x1.0p-53;
}

/// Within the velocity limits, and within the acceleration limits of `prev` (a relative 1e-12 for
/// the rounding of the subtraction that measures it).
::testing::AssertionResult within_limits(const V3& v, const V3& prev) {
  const CommandLimits<3> l = limits();
  if (!v.allFinite()) return ::testing::AssertionFailure() << "not finite: " << v.transpose();
  for (int i = 0; i < 3; ++i) {
    if (std::abs(v(i)) > l.max_velocity(i))
      return ::testing::AssertionFailure() << "axis " << i << " velocity " << v(i);
    if (std::abs(v(i) - prev(i)) > l.max_acceleration(i) * kPeriod * (1.0 + 1e-12))
      return ::testing::AssertionFailure() << "axis " << i << " step " << v(i) - prev(i);
  }
  return ::testing::AssertionSuccess();
}

TEST(CommandGate, RejectsBadLimitsAndPeriods) {
  CommandLimits<3> l = limits();
  EXPECT_TRUE(CommandGate<3>::create(l, kPeriod));
  EXPECT_EQ(CommandGate<3>::create(l, 0.0).code(), Errc::kInvalidArgument);
  EXPECT_EQ(CommandGate<3>::create(l, -0.01).code(), Errc::kInvalidArgument);
  EXPECT_EQ(CommandGate<3>::create(l, kNaN).code(), Errc::kInvalidArgument);
  EXPECT_EQ(CommandGate<3>::create(l, kInf).code(), Errc::kInvalidArgument);
  for (double bad : {0.0, -1.0, kNaN, kInf}) {
    CommandLimits<3> v = limits();
    v.max_velocity(1) = bad;
    EXPECT_EQ(CommandGate<3>::create(v, kPeriod).code(), Errc::kInvalidArgument) << bad;
    CommandLimits<3> a = limits();
    a.max_acceleration(2) = bad;
    EXPECT_EQ(CommandGate<3>::create(a, kPeriod).code(), Errc::kInvalidArgument) << bad;
  }
  // A step that underflows to zero.
  CommandLimits<3> tiny = limits();
  tiny.max_acceleration(0) = 1e-300;
  EXPECT_EQ(CommandGate<3>::create(tiny, 1e-300).code(), Errc::kOutOfRange);
}

TEST(CommandGate, NonFiniteGivesAnExplicitStopAndResetsToRest) {
  for (double bad : {kNaN, kInf, -kInf}) {
    for (int axis = 0; axis < 3; ++axis) {
      CommandGate<3> gate = make_gate();
      for (int i = 0; i < 200; ++i) (void)gate.check(V3(0.4, 0.01, -0.9));  // moving
      ASSERT_NE(gate.last(), V3::Zero());
      V3 raw(0.1, 0.01, 0.2);
      raw(axis) = bad;
      const CheckedCommand<3> c = gate.check(raw);
      EXPECT_TRUE(c.is_stop());
      EXPECT_EQ(c.stop_reason(), StopReason::kNotFinite);
      EXPECT_EQ(c.velocity(), V3::Zero());
      EXPECT_NE(std::string_view(c.reason()).find("NaN"), std::string_view::npos);
      EXPECT_EQ(gate.last(), V3::Zero());
      // The next output ramps up from rest.
      const CheckedCommand<3> next = gate.check(V3(0.5, 0.02, 1.0));
      EXPECT_FALSE(next.is_stop());
      EXPECT_TRUE(within_limits(next.velocity(), V3::Zero()));
      EXPECT_NEAR(next.velocity()(1), 0.2 * kPeriod, 1e-15);  // the binding axis
    }
  }
}

TEST(CommandGate, VelocitySaturationKeepsTheDirectionAndNamesTheAxes) {
  CommandGate<3> gate = make_gate();
  // Axis 1 (limit 0.02) is exceeded four times, axis 2 (limit 1) twice: the common factor is
  // 0.02 / 0.08 = 0.25, and both are reported.
  const V3 raw(0.2, 0.08, 2.0);
  CheckedCommand<3> c = gate.check(raw);
  for (int i = 0; i < 100; ++i) c = gate.check(raw);  // past the ramp
  EXPECT_FALSE(c.is_stop());
  EXPECT_EQ(c.stop_reason(), StopReason::kNone);
  EXPECT_TRUE(c.saturated());
  EXPECT_EQ(c.saturated_axes(), 0b110u);
  EXPECT_DOUBLE_EQ(c.velocity_scale(), 0.25);
  EXPECT_DOUBLE_EQ(c.acceleration_scale(), 1.0);
  EXPECT_LT((c.velocity() - 0.25 * raw).norm(), 1e-15);
  EXPECT_NEAR(c.velocity().normalized().dot(raw.normalized()), 1.0, 1e-15);
  EXPECT_EQ(std::string_view(c.reason()), "CommandGate: velocity limit applied");

  // A command within the limits passes unchanged and reports nothing.
  CommandGate<3> calm = make_gate();
  const V3 small(0.001, 0.0001, -0.002);
  const CheckedCommand<3> u = calm.check(small);
  EXPECT_FALSE(u.saturated());
  EXPECT_EQ(u.saturated_axes(), 0u);
  EXPECT_EQ(u.velocity(), small);
  EXPECT_EQ(u.velocity_scale(), 1.0);
  EXPECT_EQ(std::string_view(u.reason()), "");
}

TEST(CommandGate, AccelerationBoundsTheChangeAlongItsDirection) {
  CommandGate<3> gate = make_gate();
  // From rest to (0.1, 0.002, -0.5): the changes' ratios to the steps (0.05, 0.002, 0.1) are
  // 2, 0.5 and 5, so axis 2 binds with a factor 0.2 and axes 0 and 2 are reported.
  const V3 target(0.1, 0.001, -0.5);
  const CheckedCommand<3> c = gate.check(target);
  EXPECT_EQ(c.saturated_axes(), 0b101u);
  EXPECT_DOUBLE_EQ(c.velocity_scale(), 1.0);
  EXPECT_NEAR(c.acceleration_scale(), 0.2, 1e-15);
  EXPECT_LT((c.velocity() - 0.2 * target).norm(), 1e-15);
  EXPECT_EQ(std::string_view(c.reason()), "CommandGate: acceleration limit applied");
  // Reached in exactly five cycles (up to rounding), then no more saturation.
  CheckedCommand<3> last = c;
  for (int i = 1; i < 6; ++i) last = gate.check(target);
  EXPECT_LT((last.velocity() - target).norm(), 1e-12);
  EXPECT_FALSE(gate.check(target).saturated());
}

TEST(CommandGate, FuzzedLawNeverLetsAnythingOutsideTheLimitsThrough) {
  CommandGate<3> gate = make_gate();
  std::mt19937_64 eng(2026);
  const double specials[] = {kNaN,
                             kInf,
                             -kInf,
                             1e30,
                             -1e30,
                             std::numeric_limits<double>::max(),
                             -std::numeric_limits<double>::max(),
                             std::numeric_limits<double>::denorm_min(),
                             -std::numeric_limits<double>::denorm_min(),
                             std::numeric_limits<double>::min() / 4.0,
                             -0.0};
  constexpr int kSpecials = static_cast<int>(sizeof(specials) / sizeof(specials[0]));
  V3 prev = V3::Zero();
  int stops = 0, nonfinite = 0, saturated = 0;
  std::uint32_t axes_seen = 0u;
  for (int i = 0; i < 100000; ++i) {
    V3 raw;
    for (int k = 0; k < 3; ++k) raw(k) = uniform(eng, -1.0, 1.0) * 5.0 * limits().max_velocity(k);
    if (i % 2 == 1) raw = -raw;   // sign flip every cycle
    if (i % 97 == 0) raw *= 1e6;  // huge step
    for (int k = 0; k < 3; ++k)   // special values on random axes
      if (uniform(eng, 0.0, 1.0) < 0.03) raw(k) = specials[static_cast<int>(uniform(eng, 0.0, kSpecials))];
    const bool finite = raw.allFinite();
    nonfinite += finite ? 0 : 1;
    const CheckedCommand<3> c = gate.check(raw);
    ASSERT_EQ(c.is_stop(), !finite) << i;
    if (c.is_stop()) {
      ++stops;
      ASSERT_EQ(c.stop_reason(), StopReason::kNotFinite);
      ASSERT_EQ(c.velocity(), V3::Zero());
    } else {
      ASSERT_TRUE(within_limits(c.velocity(), prev)) << "cycle " << i << " raw " << raw.transpose();
      // The report says which axes were over a limit: the others were not.
      for (int k = 0; k < 3; ++k) {
        const bool over_v = std::abs(raw(k)) > limits().max_velocity(k);
        if (over_v) {
          ASSERT_TRUE(c.saturated_axes() & (1u << k)) << i;
        }
      }
      ASSERT_EQ(c.saturated(), c.saturated_axes() != 0u);
      ASSERT_GT(c.velocity_scale(), 0.0);
      ASSERT_LE(c.velocity_scale(), 1.0);
      saturated += c.saturated() ? 1 : 0;
      axes_seen |= c.saturated_axes();
    }
    ASSERT_EQ(gate.last(), c.velocity());
    prev = c.velocity();
  }
  EXPECT_EQ(stops, nonfinite);
  EXPECT_GT(stops, 1000);
  EXPECT_GT(saturated, 90000);
  EXPECT_EQ(axes_seen, 0b111u);
}

TEST(CommandGate, ExplicitStopsCarryTheirReason) {
  CommandGate<3> gate = make_gate();
  (void)gate.check(V3(0.01, 0.001, 0.02));
  const CheckedCommand<3> s = gate.stop(StopReason::kSafetyCheck, "Servo: depth below the safety margin");
  EXPECT_TRUE(s.is_stop());
  EXPECT_EQ(s.stop_reason(), StopReason::kSafetyCheck);
  EXPECT_EQ(std::string_view(s.reason()), "Servo: depth below the safety margin");
  EXPECT_EQ(s.velocity(), V3::Zero());
  EXPECT_EQ(s.velocity_scale(), 0.0);
  EXPECT_EQ(gate.last(), V3::Zero());
  EXPECT_EQ(gate.stop(StopReason::kNone, nullptr).stop_reason(), StopReason::kRequested);
  EXPECT_NE(std::string_view(gate.stop(StopReason::kTimeout, nullptr).reason()), "");
  (void)gate.check(V3(0.01, 0.001, 0.02));
  gate.reset();
  EXPECT_EQ(gate.last(), V3::Zero());
  EXPECT_EQ(to_string(StopReason::kFeaturesLost), "features lost");
  EXPECT_EQ(to_string(StopReason::kDeviceFault), "device fault");
  EXPECT_EQ(to_string(StopReason::kNone), "none");
}

TEST(CommandGate, AllocatesNothingAfterWarmUp) {
  CommandGate<3> gate = make_gate();
  std::mt19937_64 eng(5);
  (void)gate.check(V3::Ones());
  double sink = 0.0;
  test::AllocationCounter counter;
  for (int i = 0; i < 10000; ++i) {
    V3 raw(uniform(eng, -2, 2), uniform(eng, -0.1, 0.1), i % 50 == 0 ? kNaN : uniform(eng, -3, 3));
    const CheckedCommand<3> c = i % 333 == 0 ? gate.stop(StopReason::kFeaturesLost, "test") : gate.check(raw);
    sink += c.velocity().sum() + c.velocity_scale();
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_TRUE(std::isfinite(sink));
}

}  // namespace
