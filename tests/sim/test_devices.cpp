// Simulated devices: each satisfies its hardware concept; the laser and the strobe switch as
// specified; bad construction of any simulated device returns a clear error; the seeded random
// generator is deterministic and has the moments it claims.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <limits>
#include <string_view>
#include <thread>
#include <trocar/hw/concepts.hpp>
#include <trocar/sim/camera.hpp>
#include <trocar/sim/devices.hpp>
#include <trocar/sim/eye_tracker.hpp>
#include <trocar/sim/mirror.hpp>
#include <trocar/sim/random.hpp>
#include <trocar/sim/rcm_robot.hpp>

namespace {

using namespace trocar;

static_assert(hw::RcmVelocityRobot<sim::RcmRobot>);
static_assert(hw::SteeringMirror<sim::SteeringMirror>);
static_assert(hw::EyeTracker<sim::EyeTracker>);
static_assert(hw::Laser<sim::Laser>);
static_assert(hw::MarkerStrobe<sim::MarkerStrobe>);
// The concepts are not vacuous for these types.
static_assert(!hw::Laser<sim::MarkerStrobe>);
static_assert(!hw::RcmVelocityRobot<sim::SteeringMirror>);

bool mentions(const Error& e, std::string_view word) {
  return std::string_view(e.message).find(word) != std::string_view::npos;
}

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// ---- Laser -------------------------------------------------------------------------------------

TEST(SimLaser, FiresOnlyWithTheInterlockClosed) {
  sim::Laser laser;
  EXPECT_FALSE(laser.is_firing());
  ASSERT_TRUE(laser.fire());
  EXPECT_TRUE(laser.is_firing());
  EXPECT_EQ(laser.fire_count(), 1u);
  ASSERT_TRUE(laser.fire());  // already on: not a new transition
  EXPECT_EQ(laser.fire_count(), 1u);

  laser.set_interlock(false);  // opening the interlock cuts the beam
  EXPECT_FALSE(laser.is_firing());
  const Status refused = laser.fire();
  ASSERT_FALSE(refused);
  EXPECT_EQ(refused.code(), Errc::kSafetyStop);
  EXPECT_TRUE(mentions(refused.error(), "interlock"));
  EXPECT_FALSE(laser.is_firing());

  laser.set_interlock(true);
  ASSERT_TRUE(laser.fire());
  laser.off();
  EXPECT_FALSE(laser.is_firing());
  EXPECT_EQ(laser.fire_count(), 2u);

  laser.set_fault(true);
  EXPECT_EQ(laser.fire().code(), Errc::kDeviceError);
  EXPECT_FALSE(laser.is_firing());
  laser.set_fault(false);
  EXPECT_TRUE(laser.fire());

  sim::Laser locked(false);
  EXPECT_EQ(locked.fire().code(), Errc::kSafetyStop);
}

TEST(SimLaser, OffFromAnotherThread) {
  sim::Laser laser;
  ASSERT_TRUE(laser.fire());
  std::thread t([&laser] { laser.off(); });
  t.join();
  EXPECT_FALSE(laser.is_firing());
}

// fire() racing set_interlock(false) / set_fault(true): the beam must never be on while the
// interlock is open or a fault is set. The interlock thread owns the interlock, so right after it
// opens it (and until it closes it again) the beam must be off, whatever the firing thread does;
// every snapshot either thread takes must satisfy firing => closed && !fault.
TEST(SimLaser, BeamNeverOnWithTheInterlockOpenUnderRacingThreads) {
  sim::Laser laser;
  constexpr int kRounds = 4000;
  std::atomic<bool> done{false};
  std::atomic<int> bad_snapshots{0};
  std::thread firing([&] {
    while (!done.load(std::memory_order_acquire)) {
      (void)laser.fire();
      const sim::LaserState s = laser.state();
      if (s.firing && (!s.interlock_closed || s.fault)) bad_snapshots.fetch_add(1);
    }
  });
  // Start racing only once the firing thread runs (its first fire() succeeds: interlock closed).
  while (laser.fire_count() == 0) std::this_thread::yield();
  int on_while_open = 0, on_while_fault = 0;
  for (int i = 0; i < kRounds; ++i) {
    if (i % 64 == 0) std::this_thread::yield();  // let the firing thread interleave on one core too
    laser.set_interlock(false);
    for (int k = 0; k < 3; ++k) on_while_open += laser.is_firing();  // the firing thread keeps trying
    laser.set_interlock(true);
    if (i % 4 == 0) {
      laser.set_fault(true);
      on_while_fault += laser.is_firing();
      laser.set_fault(false);
    }
  }
  done.store(true, std::memory_order_release);
  firing.join();
  EXPECT_EQ(on_while_open, 0);
  EXPECT_EQ(on_while_fault, 0);
  EXPECT_EQ(bad_snapshots.load(), 0);
  EXPECT_GT(laser.fire_count(), 1u);  // it fired again after interlock cycles
  // The state word still works after the storm.
  laser.set_interlock(true);
  ASSERT_TRUE(laser.fire());
  EXPECT_TRUE(laser.state().firing);
  laser.set_interlock(false);
  EXPECT_FALSE(laser.state().firing);
  EXPECT_FALSE(laser.state().interlock_closed);
}

// ---- Marker strobe -----------------------------------------------------------------------------

TEST(SimMarkerStrobe, GroupsAreLitInAlternateFields) {
  sim::MarkerStrobe s;  // Krupa et al.: lasers in the even field, LEDs in the odd one
  EXPECT_EQ(s.lit_field(hw::MarkerGroup::Lasers), Field::Even);
  EXPECT_EQ(s.lit_field(hw::MarkerGroup::Leds), Field::Odd);
  EXPECT_TRUE(s.lit(hw::MarkerGroup::Lasers, Field::Even));
  EXPECT_FALSE(s.lit(hw::MarkerGroup::Lasers, Field::Odd));
  EXPECT_TRUE(s.lit(hw::MarkerGroup::Leds, Field::Odd));
  EXPECT_FALSE(s.lit(hw::MarkerGroup::Leds, Field::Even));

  sim::MarkerStrobe swapped(Field::Odd);
  EXPECT_EQ(swapped.lit_field(hw::MarkerGroup::Lasers), Field::Odd);
  EXPECT_EQ(swapped.lit_field(hw::MarkerGroup::Leds), Field::Even);

  ASSERT_TRUE(s.set_enabled(hw::MarkerGroup::Leds, false));
  EXPECT_FALSE(s.enabled(hw::MarkerGroup::Leds));
  EXPECT_FALSE(s.lit(hw::MarkerGroup::Leds, Field::Odd));
  EXPECT_TRUE(s.enabled(hw::MarkerGroup::Lasers));

  ASSERT_TRUE(s.set_lit_field(hw::MarkerGroup::Lasers, Field::Odd));
  EXPECT_TRUE(s.lit(hw::MarkerGroup::Lasers, Field::Odd));

  s.set_fault(true);
  const Status st = s.set_enabled(hw::MarkerGroup::Leds, true);
  EXPECT_EQ(st.code(), Errc::kDeviceError);
  EXPECT_FALSE(s.enabled(hw::MarkerGroup::Leds));  // unchanged by a failed call
  // Moving a group's field respects the fault too.
  const Status moved = s.set_lit_field(hw::MarkerGroup::Lasers, Field::Even);
  EXPECT_EQ(moved.code(), Errc::kDeviceError);
  EXPECT_EQ(s.lit_field(hw::MarkerGroup::Lasers), Field::Odd);  // unchanged
  s.set_fault(false);
  ASSERT_TRUE(s.set_lit_field(hw::MarkerGroup::Lasers, Field::Even));
  EXPECT_EQ(s.lit_field(hw::MarkerGroup::Lasers), Field::Even);
  ASSERT_TRUE(s.set_lit_field(hw::MarkerGroup::Lasers, Field::Odd));
  s.set_fault(true);

  sim::MarkerStrobe copy = swapped;  // copyable (the atomics are read)
  EXPECT_EQ(copy.lit_field(hw::MarkerGroup::Lasers), Field::Odd);
}

TEST(SimMarkerStrobe, SwitchedFromAnotherThread) {
  sim::MarkerStrobe s;
  std::thread t([&s] { (void)s.set_enabled(hw::MarkerGroup::Lasers, false); });
  t.join();
  EXPECT_FALSE(s.enabled(hw::MarkerGroup::Lasers));
}

// ---- Bad construction: clear errors ------------------------------------------------------------

TEST(SimConstruction, CameraRejectsNegativeFocalLengthAndEmptyImage) {
  sim::Intrinsics<double> k = sim::make_intrinsics<double>(640, 480, 0.5);
  k.fx = -500.0;
  const auto neg = sim::PinholeCamera<double>::create(k);
  ASSERT_FALSE(neg);
  EXPECT_EQ(neg.code(), Errc::kInvalidArgument);
  EXPECT_TRUE(mentions(neg.error(), "focal"));

  k = sim::make_intrinsics<double>(640, 480, 0.5);
  k.width = 0;
  const auto empty = sim::PinholeCamera<double>::create(k);
  ASSERT_FALSE(empty);
  EXPECT_TRUE(mentions(empty.error(), "empty"));

  k = sim::make_intrinsics<double>(640, 480, 0.5);
  k.height = -3;
  EXPECT_FALSE(sim::PinholeCamera<double>::create(k));
}

TEST(SimConstruction, RobotRejectsBadPeriodLimitsAndState) {
  auto with = [](auto edit) {
    sim::RcmRobotConfig c;
    edit(c);
    return sim::RcmRobot::create(c);
  };
  ASSERT_TRUE(with([](sim::RcmRobotConfig&) {}));
  for (double period : {0.0, -0.01, kNaN, std::numeric_limits<double>::infinity()}) {
    const auto r = with([period](sim::RcmRobotConfig& c) { c.period_s = period; });
    ASSERT_FALSE(r) << period;
    EXPECT_EQ(r.code(), Errc::kInvalidArgument);
    EXPECT_TRUE(mentions(r.error(), "period"));
  }
  const auto no_speed = with([](sim::RcmRobotConfig& c) { c.limits.max_angular_rate = 0.0; });
  ASSERT_FALSE(no_speed);
  EXPECT_TRUE(mentions(no_speed.error(), "limits"));
  EXPECT_FALSE(with([](sim::RcmRobotConfig& c) { c.limits.max_insertion_accel = -1.0; }));
  EXPECT_FALSE(with([](sim::RcmRobotConfig& c) { c.limits.max_roll_rate = kNaN; }));
  EXPECT_FALSE(with([](sim::RcmRobotConfig& c) { c.limits.max_roll_accel = 0.0; }));
  EXPECT_FALSE(with([](sim::RcmRobotConfig& c) { c.limits.max_depth = c.limits.min_depth; }));
  EXPECT_EQ(with([](sim::RcmRobotConfig& c) { c.depth = 0.5; }).code(), Errc::kOutOfRange);
  EXPECT_EQ(with([](sim::RcmRobotConfig& c) { c.depth = kNaN; }).code(), Errc::kOutOfRange);
  EXPECT_EQ(with([](sim::RcmRobotConfig& c) { c.T_world_trocar.translation().x() = kNaN; }).code(),
            Errc::kNotFinite);
  EXPECT_FALSE(with([](sim::RcmRobotConfig& c) { c.R_trocar_tool(0, 0) = 2.0; }));  // not a rotation
  EXPECT_FALSE(with([](sim::RcmRobotConfig& c) { c.max_tilt = 2.0; }));
  // An initial tool axis outside the tilt cone.
  EXPECT_EQ(with([](sim::RcmRobotConfig& c) {
              c.max_tilt = 0.2;
              c.R_trocar_tool = so3::exp<double>(Vec3<double>(0.5, 0.0, 0.0));
            }).code(),
            Errc::kOutOfRange);
}

TEST(SimConstruction, MirrorAndRigRejectBadInput) {
  sim::MirrorConfig mc;
  mc.limits.max_angle = 0.0;
  EXPECT_EQ(sim::SteeringMirror::create(mc).code(), Errc::kInvalidArgument);
  mc = {};
  mc.limits.max_rate = -1.0;
  EXPECT_FALSE(sim::SteeringMirror::create(mc));
  mc = {};
  mc.q0 = Vec2<double>(0.1, 0.0);  // beyond 1.5 degrees
  EXPECT_EQ(sim::SteeringMirror::create(mc).code(), Errc::kOutOfRange);
  mc = {};
  mc.q0.x() = kNaN;
  EXPECT_EQ(sim::SteeringMirror::create(mc).code(), Errc::kNotFinite);

  auto rig = sim::make_default_mirror_rig();
  ASSERT_TRUE(rig);
  const auto mirror = sim::SteeringMirror::create({});
  ASSERT_TRUE(mirror);
  const auto at_pivot =
      sim::MirrorRig::create(*mirror, mirror->pivot(), rig->organ(), rig->camera(0), rig->camera(1));
  ASSERT_FALSE(at_pivot);
  EXPECT_EQ(at_pivot.code(), Errc::kDegenerate);
  sim::MirrorRigOptions o;
  o.frame_rate_hz = 0.0;
  EXPECT_FALSE(sim::MirrorRig::create(*mirror, Vec3<double>(-1, 0, 0), rig->organ(), rig->camera(0),
                                      rig->camera(1), o));
  o = {};
  o.pixel_noise = -0.1;
  EXPECT_FALSE(sim::MirrorRig::create(*mirror, Vec3<double>(-1, 0, 0), rig->organ(), rig->camera(0),
                                      rig->camera(1), o));
}

TEST(SimConstruction, EyeTrackerRejectsBadConfig) {
  sim::EyeTrackerConfig c;
  ASSERT_TRUE(sim::EyeTracker::create(c, 1));
  c.rate_hz = 0.0;
  const auto r = sim::EyeTracker::create(c, 1);
  ASSERT_FALSE(r);
  EXPECT_TRUE(mentions(r.error(), "rate"));
  c = {};
  c.blink_min_s = 0.2;
  c.blink_max_s = 0.1;
  EXPECT_FALSE(sim::EyeTracker::create(c, 1));
  c = {};
  c.p_blink = 0.7;
  c.p_dropout = 0.5;
  EXPECT_FALSE(sim::EyeTracker::create(c, 1));
  c = {};
  c.missing_probability = 1.0;
  EXPECT_FALSE(sim::EyeTracker::create(c, 1));
  c = {};
  c.jitter = kNaN;
  EXPECT_FALSE(sim::EyeTracker::create(c, 1));
  c = {};
  EXPECT_FALSE(sim::EyeTracker::create(c, {sim::GazeSegment{sim::GazeEvent::Blink, 0.0, {0.5, 0.5}}},
                                       sim::ScriptEnd::Hold, 1));
}

// ---- Rng ---------------------------------------------------------------------------------------

TEST(SimRng, DeterministicWithTheRightMoments) {
  sim::Rng a(42), b(42), c(43);
  bool differs = false;
  double sum = 0.0, sum2 = 0.0, usum = 0.0;
  constexpr int n = 200000;
  for (int i = 0; i < n; ++i) {
    const double x = a.normal();
    ASSERT_EQ(x, b.normal());
    differs |= x != c.normal();
    sum += x;
    sum2 += x * x;
    const double u = a.uniform();
    ASSERT_EQ(u, b.uniform());
    (void)c.uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    usum += u;
  }
  EXPECT_TRUE(differs);
  // Standard errors: mean 1/sqrt(n) ~ 0.0022, variance sqrt(2/n) ~ 0.0032, uniform mean 0.00065.
  EXPECT_NEAR(sum / n, 0.0, 0.01);
  EXPECT_NEAR(sum2 / n - (sum / n) * (sum / n), 1.0, 0.015);
  EXPECT_NEAR(usum / n, 0.5, 0.003);
}

}  // namespace
