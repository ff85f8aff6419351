// Tests of the steering loop (trocar/control/steering_loop.hpp) on the simulated rig with rendered
// camera images: bright-spot detection, convergence, and the commands the mirror receives under
// injected faults (spot lost, NaN spot, stale frame, camera fault, target beyond the joint limits).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <trocar/control/steering_loop.hpp>
#include <trocar/sim/camera.hpp>
#include <trocar/sim/clock.hpp>
#include <trocar/sim/mirror.hpp>

#include "alloc_counter.hpp"
#include "steer_scene.hpp"

namespace {

using namespace trocar;

/// The rig with two rendering cameras (3x3 spots at 255 on 10) and a clock, and the loop.
struct LoopBench {
  sim::MirrorRig rig;
  sim::SimClock clock;
  sim::ProgressiveCamera<std::uint8_t> left, right;
  control::TrifocalSteeringLoop loop;

  /// Draw the spot in the cameras that see it (grab() draws the points set here).
  void render() {
    const sim::MirrorObservation o = rig.truth();
    for (int i = 0; i < 2; ++i) {
      sim::ProgressiveCamera<std::uint8_t>& cam = i == 0 ? left : right;
      cam.set_points(&o.spot_world, o.view[i].visible ? 1u : 0u);
    }
  }
  Result<control::SteeringStep> cycle(const control::SteeringTarget& t) {
    render();
    auto s = loop.step(rig.mirror(), left, right, clock, t);
    (void)rig.advance_frame();
    (void)clock.advance(rig.frame_period_s());
    return s;
  }
};

sim::ProgressiveCamera<std::uint8_t> spot_camera(const sim::PinholeCamera<double>& c,
                                                 const sim::SimClock* clock, double period) {
  sim::ProgressiveCamera<std::uint8_t> cam(c, clock, period);
  cam.background = 10;
  cam.spot = 255;
  cam.spot_half_px = 1;
  return cam;
}

LoopBench make_bench(sim::OrganShape shape, const test::CalibrationError& err, std::uint64_t seed) {
  auto rig = sim::make_default_mirror_rig(shape, test::rig_options(0.2, seed));
  Rng rng(seed + 7);
  const test::RigFundamentals f = test::rig_fundamentals(*rig, err, rng);
  auto D = test::identify_d(*rig, f);
  control::SteeringLoopConfig cfg;
  cfg.law.lambda = 5.0;
  cfg.period_s = rig->frame_period_s();
  auto loop =
      control::TrifocalSteeringLoop::create({f.F_0L, f.F_0R, *D}, f.F_LR, rig->mirror().limits(), cfg);
  sim::SimClock clock;
  const double T = rig->frame_period_s();
  return LoopBench{*rig, clock, spot_camera(rig->camera(0), nullptr, T),
                   spot_camera(rig->camera(1), nullptr, T), *loop};
}

/// Every command the mirror holds is finite and within its rate limit.
void expect_safe(const sim::SteeringMirror& m) {
  const Vec2<double> v = m.commanded_velocity();
  EXPECT_TRUE(v.allFinite());
  EXPECT_LE(v.cwiseAbs().maxCoeff(), m.limits().max_rate);
  EXPECT_LE(m.joint_positions().cwiseAbs().maxCoeff(), m.limits().max_angle);
}

TEST(SteeringLoop, BrightSpotCentroidFindsTheSpotAndRefusesEmptyImages) {
  Image<std::uint8_t> img(64, 48);
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 64; ++x) img.view().row(y)[x] = 12;
  EXPECT_EQ(control::bright_spot_centroid(img.cview()).error().code, Errc::kNotVisible);
  // A 2x2 spot with weights 200/100 on the left/right columns.
  img.view().row(20)[30] = 200;
  img.view().row(21)[30] = 200;
  img.view().row(20)[31] = 160;
  img.view().row(21)[31] = 160;
  const auto c = control::bright_spot_centroid(img.cview());
  ASSERT_TRUE(c);
  const double w0 = 200 - 128 + 1, w1 = 160 - 128 + 1;
  EXPECT_NEAR(c->x(), (30 * w0 + 31 * w1) / (w0 + w1), 1e-12);
  EXPECT_NEAR(c->y(), 20.5, 1e-12);
  EXPECT_EQ(control::bright_spot_centroid(ImageView<const std::uint8_t>()).error().code, Errc::kEmptyInput);
}

TEST(SteeringLoop, ConvergesOnRenderedImagesWithinTheQuantisationOfTheSpot) {
  // The simulated camera draws the spot at the rounded pixel: the detector's error is up to
  // 0.5 px per axis, so the loop ends within sqrt(2) / 2 px (plus the measured 0.2 px noise's
  // share through rounding) of the target.
  for (sim::OrganShape shape : {sim::OrganShape::Plane, sim::OrganShape::Hills}) {
    LoopBench b = make_bench(shape, {0.003, 0.05, 0.1, 20.0}, 21);
    Rng rng(22);
    for (int trial = 0; trial < 4; ++trial) {
      const double r = 0.8 * b.rig.mirror().limits().max_angle;
      ASSERT_TRUE(test::move_mirror_to(b.rig, test::random_visible_joints(b.rig, rng, r)));
      const Vec2<double> q1 = test::random_visible_joints(b.rig, rng, r);
      const sim::MirrorObservation goal = b.rig.truth_at(q1);
      control::SteeringTarget t;
      t.p_L_star = goal.view[0].uv;
      for (int i = 0; i < 60; ++i) {
        auto s = b.cycle(t);
        ASSERT_TRUE(s);
        EXPECT_TRUE(s->detected);
        expect_safe(b.rig.mirror());
      }
      EXPECT_LT((b.rig.truth().view[0].uv - goal.view[0].uv).norm(), 0.75);
      EXPECT_LT((b.rig.truth().view[1].uv - goal.view[1].uv).norm(), 1.5);
    }
  }
}

TEST(SteeringLoop, InjectedFaultsStopTheMirrorAndNeverSendAnUncheckedCommand) {
  LoopBench b = make_bench(sim::OrganShape::Hills, {0.003, 0.05, 0.1, 20.0}, 23);
  const sim::MirrorObservation goal = b.rig.truth_at(Vec2<double>(0.01, -0.008));
  control::SteeringTarget t;
  t.p_L_star = goal.view[0].uv;
  for (int i = 0; i < 5; ++i) ASSERT_TRUE(b.cycle(t));
  EXPECT_GT(b.rig.mirror().commanded_velocity().norm(), 0.0);
  // 1. The spot is lost (laser off): a stop, zero rates.
  (void)b.rig.laser().off();
  auto s = b.cycle(t);
  ASSERT_TRUE(s);
  EXPECT_EQ(s->stop, StopReason::kFeaturesLost);
  EXPECT_FALSE(s->detected);
  EXPECT_EQ(b.rig.mirror().commanded_velocity(), Vec2<double>::Zero());
  (void)b.rig.laser().fire();
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(b.cycle(t));
  EXPECT_GT(b.rig.mirror().commanded_velocity().norm(), 0.0);
  // 2. A NaN spot from the user's tracker: a stop.
  s = b.loop.step_spots(b.rig.mirror(),
                        control::StereoSpot<double>{Vec2<double>(std::nan(""), 1), goal.view[1].uv}, t);
  ASSERT_TRUE(s);
  EXPECT_EQ(s->stop, StopReason::kNotFinite);
  EXPECT_EQ(b.rig.mirror().commanded_velocity(), Vec2<double>::Zero());
  // 3. A NaN target: a stop.
  control::SteeringTarget bad = t;
  bad.p_L_star.x() = std::nan("");
  b.render();
  s = b.loop.step(b.rig.mirror(), b.left, b.right, b.clock, bad);
  ASSERT_TRUE(s);
  EXPECT_NE(s->stop, StopReason::kNone);
  EXPECT_EQ(b.rig.mirror().commanded_velocity(), Vec2<double>::Zero());
  // 4. A stale frame: the clock jumps 1 s ahead of the cameras' stamps.
  sim::SimClock late(b.clock.now() + 1.0);
  sim::ProgressiveCamera<std::uint8_t> l2 = spot_camera(b.rig.camera(0), &b.clock, 0.04);
  sim::ProgressiveCamera<std::uint8_t> r2 = spot_camera(b.rig.camera(1), &b.clock, 0.04);
  s = b.loop.step(b.rig.mirror(), l2, r2, late, t);
  ASSERT_TRUE(s);
  EXPECT_EQ(s->stop, StopReason::kTimeout);
  // 5. A camera fault: an error, and the mirror stopped.
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(b.cycle(t));
  b.right.set_fault(true);
  s = b.cycle(t);
  EXPECT_FALSE(s);
  EXPECT_EQ(b.rig.mirror().commanded_velocity(), Vec2<double>::Zero());
  b.right.set_fault(false);
  // 6. A target beyond the joint limits: the axis stays at its limit, rates stay within the gate.
  const sim::MirrorObservation far = b.rig.truth_at(Vec2<double>(0.045, 0.0));
  ASSERT_TRUE(far.view[0].in_front);
  control::SteeringTarget beyond;
  beyond.p_L_star = far.view[0].uv;
  int held = 0;
  for (int i = 0; i < 80; ++i) {
    auto st = b.cycle(beyond);
    ASSERT_TRUE(st);
    expect_safe(b.rig.mirror());
    if (st->held_axes & 1u) {
      ++held;
      EXPECT_EQ(st->qdot_sent(0), 0.0);
    }
  }
  EXPECT_GT(held, 10);
  EXPECT_NEAR(b.rig.mirror().joint_positions()(0), b.rig.mirror().limits().max_angle, 1e-3);
}

TEST(SteeringLoop, ConvergesWithASynchronisedStereoPair) {
  LoopBench b = make_bench(sim::OrganShape::Plane, {0.003, 0.05, 0.1, 20.0}, 25);
  hw::StereoCalibration calib;
  calib.left = b.rig.camera(0).intrinsics();
  calib.right = b.rig.camera(1).intrinsics();
  calib.T_left_right = b.rig.camera(0).T_world_cam().inverse() * b.rig.camera(1).T_world_cam();
  auto stereo = sim::StereoPair<std::uint8_t>::create(calib, b.rig.camera(0).T_world_cam(), &b.clock);
  ASSERT_TRUE(stereo);
  for (auto* cam : {&stereo->left(), &stereo->right()}) {
    cam->background = 10;
    cam->spot = 255;
  }
  const sim::MirrorObservation goal = b.rig.truth_at(Vec2<double>(-0.012, 0.009));
  control::SteeringTarget t;
  t.p_L_star = goal.view[0].uv;
  for (int i = 0; i < 60; ++i) {
    const sim::MirrorObservation o = b.rig.truth();
    stereo->set_points(&o.spot_world, 1);
    auto s = b.loop.step(b.rig.mirror(), *stereo, b.clock, t);
    ASSERT_TRUE(s);
    EXPECT_TRUE(s->detected);
    (void)b.rig.advance_frame();
    (void)b.clock.advance(b.rig.frame_period_s());
  }
  EXPECT_LT((b.rig.truth().view[0].uv - goal.view[0].uv).norm(), 0.75);
  stereo->left().set_fault(true);
  EXPECT_FALSE(b.loop.step(b.rig.mirror(), *stereo, b.clock, t));
  EXPECT_EQ(b.rig.mirror().commanded_velocity(), Vec2<double>::Zero());
}

TEST(SteeringLoop, CycleAllocatesNothing) {
  LoopBench b = make_bench(sim::OrganShape::Plane, {}, 24);
  control::SteeringTarget t;
  t.p_L_star = b.rig.truth_at(Vec2<double>(-0.01, 0.005)).view[0].uv;
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(b.cycle(t));
  test::AllocationCounter counter;
  for (int i = 0; i < 50; ++i) (void)b.cycle(t);
  EXPECT_EQ(counter.count(), 0u);
}

}  // namespace
