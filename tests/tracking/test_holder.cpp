// The endoscope holder of Agustinos 2014 §III.B-D in closed loop on the simulated holder and
// marker-less view: convergence within the cycles lambda gives, the degraded mode's zone, two
// instruments, the intersection mode, stops on faults, limits on every command, no allocation.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <vector>

#include "alloc_counter.hpp"
#include "scenes.hpp"
#include "trocar/control/endoscope_holder.hpp"
#include "trocar/sim/clock.hpp"
#include "trocar/sim/instrument_view.hpp"
#include "trocar/sim/joint_robot.hpp"

namespace trocar {
namespace {

using Loop = control::EndoscopeHolderLoop<sim::HolderCamera, sim::EndoscopeHolder, sim::SimClock>;

constexpr double kPeriod = 1.0 / 12.0;  // the paper's 12 Hz

/// The bench: the holder at the trocar (world = base frame), the camera 5 cm in, tissue 12 cm
/// ahead, instruments whose shafts end at the given camera-frame points.
struct Bench {
  sim::SimClock clock;
  control::HolderModel model;
  sim::EndoscopeHolder robot;
  sim::InstrumentScene scene;
  std::unique_ptr<sim::HolderCamera> camera;

  Bench(std::uint64_t seed, const std::vector<Vec3<double>>& tips_cam,
        const std::vector<Vec3<double>>& insertions)
      : robot(make_robot()), scene(make_scene(seed, T_world_cam0())) {
    model.X = kX;
    camera =
        std::make_unique<sim::HolderCamera>(scene, robot, model, Pose3d::Identity(), cam(), &clock, seed);
    const Pose3d T_world_cam = camera->pose();
    for (std::size_t i = 0; i < tips_cam.size(); ++i) {
      sim::SimInstrument ins;
      ins.insertion = T_world_cam * insertions[i];
      const Vec3<double> end = T_world_cam * tips_cam[i];
      ins.tip_length_m = 0.012;
      ins.direction = (end - ins.insertion).normalized();
      ins.depth_m = (end - ins.insertion).norm() + ins.tip_length_m;
      ins.shaft_grey = 170.0 - 30.0 * static_cast<double>(i);
      scene.instruments.push_back(ins);
    }
  }
  static inline const Pose3d kX =
      se3::make_pose<double>(Mat3<double>::Identity(), Vec3<double>(0.0, 0.0, 0.01));
  static inline const Vec3<double> kQ0{0.0, 0.5, 0.04};  // the scope tilted 29 degrees from the pan axis
  static Pose3d T_world_cam0() {
    control::HolderModel m;
    m.X = kX;
    return m.T_base_cam(kQ0);
  }
  static sim::PinholeCamera<double> cam() {
    return *sim::PinholeCamera<double>::create(sim::make_intrinsics<double>(480, 320, 70.0 * M_PI / 180.0));
  }
  static sim::EndoscopeHolder make_robot() {
    sim::JointRobotConfig<3> c;
    c.period_s = kPeriod;
    c.limits.min_position = Vec3<double>(-0.8, -0.8, 0.0);
    c.limits.max_position = Vec3<double>(0.8, 0.8, 0.1);
    c.limits.max_velocity = Vec3<double>(0.6, 0.6, 0.02);
    c.limits.max_acceleration = Vec3<double>(3.0, 3.0, 0.2);
    c.q0 = kQ0;
    return *sim::EndoscopeHolder::create(c);
  }
  static sim::InstrumentScene make_scene(std::uint64_t seed, const Pose3d& T_world_cam) {
    const auto& bank = test::tracking::photo_textures();
    Rng r(seed);
    const Image<float> tex = bank.empty() ? sim::procedural_tissue(512, 512, r) : bank[seed % bank.size()];
    auto s = *sim::InstrumentScene::create(
        tex, 0.3 / tex.width(),
        T_world_cam * se3::make_pose<double>(Mat3<double>::Identity(), Vec3<double>(0, 0, 0.12)));
    s.noise_sigma = 2.0;
    s.speculars.push_back(sim::TissueSpecular{Vec2<double>(0.01, -0.01), 0.002, 180.0});
    return s;
  }
  /// The insertion points in the camera frame at the current joints (eq. (1)'s reference).
  std::vector<Vec3<double>> insertion_cam() const {
    std::vector<Vec3<double>> p;
    const Pose3d T_cam_world = camera->pose().inverse();
    for (const auto& ins : scene.instruments) p.push_back(T_cam_world * ins.insertion);
    return p;
  }
  Result<Loop> loop(const control::HolderLoopConfig& c, int particles = 1000) {
    vision::InstrumentTrackerConfig t;
    t.particles = particles;
    return Loop::create(*camera, robot, clock, model, insertion_cam(), t, c, 5);
  }
  /// Ground-truth tip of instrument i in the current view, px.
  Vec2<double> true_tip(std::size_t i) const { return scene.truth(camera->camera_now(), i).tip_px; }
  control::HolderCycle cycle(Loop& l) {
    const control::HolderCycle r = l.cycle();
    (void)clock.advance(kPeriod);
    return r;
  }
};

// Insertion points in the first camera frame, beside the view.
const Vec3<double> kInsertA(0.09, 0.02, 0.01), kInsertB(-0.08, 0.05, 0.01);

/// Cycles for (1 - lambda)^n e0 < 0.5 px, plus the ramp of the acceleration limit and the
/// tracker's settling (a few cycles).
int cycles_for(double e0, double lambda) {
  return static_cast<int>(std::ceil(std::log(0.5 / e0) / std::log(1.0 - lambda))) + 12;
}

bool within_limits(const Vec3<double>& v, const Vec3<double>& prev, const hw::JointLimits<3>& l) {
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(v(i)) || std::abs(v(i)) > l.max_velocity(i) * (1 + 1e-9)) return false;
    if (std::abs(v(i) - prev(i)) > l.max_acceleration(i) * kPeriod * (1 + 1e-6)) return false;
  }
  return true;
}

TEST(HolderLaw, InteractionTimesJacobianPredictsThePixelMotion) {
  control::HolderModel m;
  m.X = se3::make_pose<double>(so3::exp<double>(Vec3<double>(0.02, -0.01, 0.3)),
                               Vec3<double>(0.001, 0.0, 0.01));
  const auto cam = *vision::PinholeModel<double>::create(sim::make_intrinsics<double>(720, 480, 1.2));
  Rng rng(4);
  for (int k = 0; k < 50; ++k) {
    const Vec3<double> q(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0.02, 0.08));
    const Vec3<double> p_base =
        m.T_base_cam(q) *
        Vec3<double>(rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.02), rng.uniform(0.05, 0.12));
    const Vec3<double> p_cam = m.T_base_cam(q).inverse() * p_base;
    const auto L = control::point_interaction(cam, cam.project(p_cam), p_cam.z());
    ASSERT_TRUE(L.has_value());
    const Vec3<double> dq = 1e-5 * Vec3<double>(rng.normal(), rng.normal(), rng.normal());
    const Vec2<double> predicted = (*L) * m.camera_jacobian(q) * dq;
    const Vec2<double> actual = cam.project(m.T_base_cam(q + dq).inverse() * p_base) - cam.project(p_cam);
    EXPECT_LT((predicted - actual).norm(), 1e-3 * actual.norm() + 1e-9);
  }
  EXPECT_FALSE(control::point_interaction(cam, Vec2<double>(1, 1), -0.1).has_value());
  EXPECT_FALSE(control::holder_ibvs<double>(Eigen::Matrix<double, 2, 6>::Zero(),
                                            m.camera_jacobian(Vec3<double>(0, 0, 0.05)), Vec2<double>(10, 0),
                                            0.25, kPeriod, false)
                   .has_value());
  EXPECT_FALSE(control::holder_ibvs<double>(Eigen::Matrix<double, 2, 6>::Ones(),
                                            m.camera_jacobian(Vec3<double>(0, 0, 0.05)), Vec2<double>(NAN, 0),
                                            0.25, kPeriod, false)
                   .has_value());
}

TEST(HolderLoop, DirectModeCentresTheTipWithinTheCyclesLambdaGives) {
  Bench b(11, {Vec3<double>(0.025, 0.012, 0.07)}, {kInsertA});
  control::HolderLoopConfig c;
  auto loop = b.loop(c);
  ASSERT_TRUE(loop.has_value());
  const Vec2<double> e0 = b.true_tip(0) - loop->desired();
  const int n = cycles_for(e0.cwiseAbs().maxCoeff(), c.lambda);
  int reached = -1;
  Vec3<double> prev = Vec3<double>::Zero();
  for (int k = 0; k < n + 10 && reached < 0; ++k) {
    const auto r = b.cycle(*loop);
    ASSERT_EQ(r.stop, control::HolderStop::kNone) << "cycle " << k;
    EXPECT_TRUE(within_limits(r.sent, prev, b.robot.joint_limits()));
    prev = r.sent;
    if (r.error.cwiseAbs().maxCoeff() < 0.5) reached = k;
  }
  std::printf("direct mode: |e0| %.1f px, 0.5 px reached at cycle %d (bound %d)\n", e0.norm(), reached, n);
  ASSERT_GE(reached, 0);
  EXPECT_LE(reached, n);
  std::printf("direct mode: true tip %.2f px from the centre\n", (b.true_tip(0) - loop->desired()).norm());
  // The true tip is where the tracker says, to the tracker's accuracy (10 px, §IV).
  EXPECT_LT((b.true_tip(0) - loop->desired()).norm(), 10.0);
}

TEST(HolderLoop, DegradedModeHoldsInsideTheZoneAndRecentresOutside) {
#ifdef TROCAR_SANITIZE
  GTEST_SKIP() << "closed loops of 30-60 cycles: release only (the direct mode runs under the sanitizers)";
#endif
  Bench b(12, {Vec3<double>(0.006, 0.004, 0.07)}, {kInsertA});
  control::HolderLoopConfig c;
  c.mode = control::HolderMode::kDegraded;
  auto loop = b.loop(c);
  ASSERT_TRUE(loop.has_value());
  const Vec3<double> q0 = b.robot.state().position;
  for (int k = 0; k < 8; ++k) {
    const auto r = b.cycle(*loop);
    ASSERT_EQ(r.stop, control::HolderStop::kNone)
        << "cycle " << k << " conf " << loop->tracker(0).last_confidence() << " shaft "
        << loop->tracker(0).last().shaft_px;
    EXPECT_TRUE(r.holding);
    EXPECT_EQ(r.sent.norm(), 0.0);
  }
  EXPECT_EQ((b.robot.state().position - q0).norm(), 0.0);
  // The instrument moves out of the zone: the holder follows until the tip is recentred.
  // (moving 4 mm per cycle, as a hand would at 5 cm/s).
  sim::SimInstrument& ins = b.scene.instruments[0];
  const Vec3<double> start = ins.shaft_end(), goal = b.camera->pose() * Vec3<double>(0.04, 0.02, 0.07);
  const int steps = static_cast<int>(std::ceil((goal - start).norm() / 0.004));
  bool servoed = false, held_again = false;
  for (int k = 0; k < 60 + steps && !held_again; ++k) {
    if (k <= steps) {
      const Vec3<double> end = start + (goal - start) * (static_cast<double>(k) / steps);
      ins.direction = (end - ins.insertion).normalized();
      ins.depth_m = (end - ins.insertion).norm() + ins.tip_length_m;
    }
    const auto r = b.cycle(*loop);
    ASSERT_EQ(r.stop, control::HolderStop::kNone);
    if (!r.holding) servoed = true;
    if (servoed && r.holding) held_again = true;
  }
  EXPECT_TRUE(servoed);
  EXPECT_TRUE(held_again);
  std::printf("degraded mode: true tip %.2f px from the centre after recentring\n",
              (b.true_tip(0) - loop->desired()).norm());
  EXPECT_LT((b.true_tip(0) - loop->desired()).norm(), 12.0);
}

TEST(HolderLoop, FollowsTheInstrumentSelectedByItsInsertionPoint) {
#ifdef TROCAR_SANITIZE
  GTEST_SKIP() << "closed loops of 30-60 cycles: release only (the direct mode runs under the sanitizers)";
#endif
  Bench b(13, {Vec3<double>(-0.02, 0.01, 0.07), Vec3<double>(0.02, -0.012, 0.075)}, {kInsertA, kInsertB});
  control::HolderLoopConfig c;
  c.selected = 1;
  auto loop = b.loop(c);
  ASSERT_TRUE(loop.has_value());
  for (int k = 0; k < 30; ++k)
    ASSERT_EQ(b.cycle(*loop).stop, control::HolderStop::kNone)
        << "cycle " << k << " conf " << loop->tracker(1).last_confidence();
  std::printf("selected instrument: true tip %.2f px from the centre\n",
              (b.true_tip(1) - loop->desired()).norm());
  EXPECT_LT((b.true_tip(1) - loop->desired()).norm(), 10.0);
  EXPECT_GT((b.true_tip(0) - loop->desired()).norm(), 50.0);
}

TEST(HolderLoop, IntersectionModeCentresWhereTheAxesMeet) {
#ifdef TROCAR_SANITIZE
  GTEST_SKIP() << "closed loops of 30-60 cycles: release only (the direct mode runs under the sanitizers)";
#endif
  Bench b(17, {Vec3<double>(0.018, 0.012, 0.07), Vec3<double>(-0.014, 0.016, 0.07)}, {kInsertA, kInsertB});
  control::HolderLoopConfig c;
  c.mode = control::HolderMode::kIntersection;
  auto loop = b.loop(c);
  ASSERT_TRUE(loop.has_value());
  double last = 1e9;
  for (int k = 0; k < 30; ++k) {
    const auto r = b.cycle(*loop);
    ASSERT_EQ(r.stop, control::HolderStop::kNone)
        << "cycle " << k << " conf " << loop->tracker(0).last_confidence() << " "
        << loop->tracker(1).last_confidence();
    last = r.error.cwiseAbs().maxCoeff();
  }
  // The paper: under 1 px after about 40 iterations, with oscillations from the two detections;
  // (1 - 0.25)^n brings 100 px under 1 px in 17 cycles.
  EXPECT_LT(last, 2.0);
  const auto cam = b.camera->camera_now();
  const auto t0 = b.scene.truth(cam, 0), t1 = b.scene.truth(cam, 1);
  const Vec3<double> x = t0.image.axis.l.cross(t1.image.axis.l);
  // Two axes, each good to about a degree, crossing at about 30 degrees: some 20 px.
  std::printf("intersection: measured %.2f px, true %.2f px from the centre\n", last,
              (x.head<2>() / x.z() - loop->desired()).norm());
  EXPECT_LT((x.head<2>() / x.z() - loop->desired()).norm(), 20.0);
}

TEST(HolderLoop, StopsWhenTheInstrumentIsLostOrADeviceFails) {
  Bench b(15, {Vec3<double>(0.02, 0.01, 0.07)}, {kInsertA});
  auto loop = b.loop(control::HolderLoopConfig{});
  ASSERT_TRUE(loop.has_value());
  for (int k = 0; k < 5; ++k)
    ASSERT_EQ(b.cycle(*loop).stop, control::HolderStop::kNone)
        << "cycle " << k << " conf " << loop->tracker(0).last_confidence() << " shaft "
        << loop->tracker(0).last().shaft_px << " z " << loop->tracker(0).last().tip.z() << " found "
        << loop->found(0);
  test::AllocationCounter counter;
  for (int k = 0; k < 3; ++k) (void)b.cycle(*loop);
  EXPECT_EQ(counter.count(), 0u) << "cycle() allocated";
  // The instrument leaves the view: a stop reaches the robot, which comes to rest.
  b.scene.instruments[0].visible = false;
  auto stops = b.robot.stop_commands();
  auto r = b.cycle(*loop);
  EXPECT_EQ(r.stop, control::HolderStop::kLost);
  EXPECT_EQ(b.robot.stop_commands(), stops + 1);
  EXPECT_EQ(b.robot.state().velocity.norm(), 0.0);
  b.scene.instruments[0].visible = true;
  // Camera fault, robot fault: stops too.
  b.camera->set_fault(true);
  EXPECT_EQ(b.cycle(*loop).stop, control::HolderStop::kCameraFault);
  b.camera->set_fault(false);
  b.robot.set_fault(true);
  stops = b.robot.stop_commands();
  EXPECT_EQ(b.cycle(*loop).stop, control::HolderStop::kRobotFault);
  EXPECT_EQ(b.robot.stop_commands(), stops + 1);
  b.robot.set_fault(false);
  // Back to normal: the loop resumes from rest within the limits.
  Vec3<double> prev = Vec3<double>::Zero();
  for (int k = 0; k < 5; ++k) {
    r = b.cycle(*loop);
    if (r.stop != control::HolderStop::kNone) {
      prev.setZero();
      continue;
    }
    EXPECT_TRUE(within_limits(r.sent, prev, b.robot.joint_limits()));
    prev = r.sent;
  }
}

TEST(HolderLoop, RejectsBadSettings) {
  Bench b(16, {Vec3<double>(0.02, 0.01, 0.07)}, {kInsertA});
  vision::InstrumentTrackerConfig t;
  control::HolderLoopConfig c;
  EXPECT_FALSE(Loop::create(*b.camera, b.robot, b.clock, b.model, {}, t, c).has_value());
  c.selected = 1;
  EXPECT_FALSE(Loop::create(*b.camera, b.robot, b.clock, b.model, b.insertion_cam(), t, c).has_value());
  c = {};
  c.mode = control::HolderMode::kIntersection;
  EXPECT_FALSE(Loop::create(*b.camera, b.robot, b.clock, b.model, b.insertion_cam(), t, c).has_value());
  c = {};
  c.lambda = 0.0;
  EXPECT_FALSE(Loop::create(*b.camera, b.robot, b.clock, b.model, b.insertion_cam(), t, c).has_value());
  c = {};
  EXPECT_FALSE(
      Loop::create(*b.camera, b.robot, b.clock, b.model, {Vec3<double>(NAN, 0, 0)}, t, c).has_value());
  t.particles = 3;
  EXPECT_FALSE(Loop::create(*b.camera, b.robot, b.clock, b.model, b.insertion_cam(), t, c).has_value());
  auto tr =
      vision::InstrumentTracker<double>::create(vision::InstrumentTrackerConfig{}, b.camera->intrinsics());
  ASSERT_TRUE(tr.has_value());
  Image<std::uint8_t> small(10, 10);
  EXPECT_FALSE(tr->update(small.cview()).has_value());  // no insertion point yet
  (void)tr->set_insertion_point(Vec3<double>(0.05, 0, 0.02));
  EXPECT_FALSE(tr->update(small.cview()).has_value());  // wrong size
  EXPECT_FALSE(tr->set_insertion_point(Vec3<double>(NAN, 0, 0)).has_value());
  hw::Intrinsics<double> k = b.camera->intrinsics();
  k.k1 = 0.1;
  EXPECT_FALSE(vision::InstrumentTracker<double>::create(vision::InstrumentTrackerConfig{}, k).has_value());
}

}  // namespace
}  // namespace trocar
