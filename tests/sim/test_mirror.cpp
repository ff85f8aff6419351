// The simulated steering mirror and its rig: the reflection law, joint and rate limits, the beam
// turning by twice the mirror angle, the spot lying on the beam and the organ, its projection
// matching a hand computation with the camera matrix, occlusion against a brute-force check,
// seeded pixel noise, breathing, and no allocation in the loop.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <trocar/sim/mirror.hpp>
#include <trocar/sim/random.hpp>

#include "alloc_counter.hpp"
#include "devices.hpp"

namespace {

using namespace trocar;

TEST(SimMirror, ReflectionLawAtEveryJointPosition) {
  auto rig = sim::make_default_mirror_rig();
  ASSERT_TRUE(rig);
  const sim::SteeringMirror& m = rig->mirror();
  const double qmax = m.limits().max_angle;
  const Vec3<double> d = rig->laser_direction();
  sim::Rng rng(5);
  for (int i = 0; i < 2000; ++i) {
    const Vec2<double> q = test::random_in_square(rng, qmax);
    const Vec3<double> n = m.T_world_mirror().linear() * sim::SteeringMirror::normal_mirror(q);
    ASSERT_NEAR(n.norm(), 1.0, 1e-14);
    const sim::MirrorObservation o = rig->truth_at(q);
    ASSERT_TRUE(o.reflected);
    const Vec3<double>& r = o.beam_world;
    ASSERT_NEAR(r.norm(), 1.0, 1e-14);
    // Angle of incidence equals angle of reflection, and d, n, r are coplanar.
    ASSERT_NEAR(-d.dot(n), r.dot(n), 1e-14);
    ASSERT_NEAR(d.cross(n).dot(r), 0.0, 1e-14);
    // The beam in the mirror frame is the same vector.
    ASSERT_LT((m.T_world_mirror().linear() * o.beam_mirror - r).norm(), 1e-14);
  }
}

TEST(SimMirror, BeamTurnsByTwiceTheMirrorAngle) {
  // In the default rig the alpha axis is perpendicular to the plane of incidence, so the beam
  // turns by 2 alpha (the factor 2 of Tamadazte et al. eq. 18).
  auto rig = sim::make_default_mirror_rig();
  ASSERT_TRUE(rig);
  const Vec3<double> z0 = rig->truth_at(Vec2<double>::Zero()).beam_world;
  EXPECT_LT((z0 - Vec3<double>::UnitZ()).norm(), 1e-14);  // rest beam along +z
  for (double a : {-0.02, -0.005, 0.001, 0.0261}) {
    const Vec3<double> z = rig->truth_at(Vec2<double>(a, 0.0)).beam_world;
    EXPECT_NEAR(std::acos(std::clamp(z.dot(z0), -1.0, 1.0)), 2.0 * std::abs(a), 1e-9);
  }
  // The beta axis lies in the plane of incidence, at 45 degrees to the beam: the beam turns by
  // about 2 cos(45 deg) beta = sqrt(2) beta, out of the plane of incidence (along world y).
  const Vec3<double> zb = rig->truth_at(Vec2<double>(0.0, 0.02)).beam_world;
  EXPECT_NEAR(std::acos(zb.dot(z0)), std::sqrt(2.0) * 0.02, 1e-5);
  EXPECT_GT(std::abs(zb.y()), 50.0 * std::abs(zb.x()));
}

TEST(SimMirror, JointAndRateLimitsHold) {
  auto created = sim::SteeringMirror::create(sim::MirrorConfig{});
  ASSERT_TRUE(created);
  sim::SteeringMirror& m = *created;
  const hw::MirrorLimits l = m.limits();
  EXPECT_NEAR(l.max_angle, 1.5 * std::numbers::pi / 180.0, 1e-5);
  sim::Rng rng(9);
  const double dt = 0.04;
  int at_limit = 0;
  Vec2<double> prev = m.joint_positions();
  for (int i = 0; i < 5000; ++i) {
    if (i % 10 == 0) {
      ASSERT_TRUE(
          m.command_velocity(test::pass(Vec2<double>(test::random_in_square(rng, 3.0) * l.max_rate))));
    }
    ASSERT_TRUE(m.step(dt));
    const Vec2<double> q = m.joint_positions();
    ASSERT_LE(q.cwiseAbs().maxCoeff(), l.max_angle);
    ASSERT_LE((q - prev).cwiseAbs().maxCoeff(), l.max_rate * dt + 1e-15);
    ASSERT_LE(m.commanded_velocity().cwiseAbs().maxCoeff(), l.max_rate);
    at_limit += m.at_limit();
    prev = q;
  }
  EXPECT_GT(at_limit, 100);
  // A held command stops at the limit exactly.
  ASSERT_TRUE(m.command_velocity(test::pass(Vec2<double>(10.0, -10.0))));
  EXPECT_TRUE(m.saturated());
  for (int i = 0; i < 100; ++i) ASSERT_TRUE(m.step(dt));
  EXPECT_EQ(m.joint_positions(), Vec2<double>(l.max_angle, -l.max_angle));
  EXPECT_EQ(m.joint_velocities(), Vec2<double>::Zero());
  // Non-finite commands become stops at the gate and stop the mirror.
  const CheckedCommand<2> nan_cmd = test::pass(Vec2<double>(std::nan(""), 0.0));
  EXPECT_TRUE(nan_cmd.is_stop());
  EXPECT_TRUE(m.command_velocity(nan_cmd));
  EXPECT_EQ(m.commanded_velocity(), Vec2<double>::Zero());
  EXPECT_FALSE(m.step(0.0));
}

TEST(SimMirror, SpotLiesOnBeamAndOrganAndProjectsAsTheCameraMatrixSays) {
  for (sim::OrganShape shape : {sim::OrganShape::Plane, sim::OrganShape::Hills, sim::OrganShape::Ellipsoid}) {
    auto rig = sim::make_default_mirror_rig(shape);
    ASSERT_TRUE(rig);
    const double qmax = rig->mirror().limits().max_angle;
    sim::Rng rng(21);
    int visible = 0;
    for (int i = 0; i < 300; ++i) {
      const Vec2<double> q = test::random_in_square(rng, qmax);
      const sim::MirrorObservation o = rig->truth_at(q);
      ASSERT_TRUE(o.hit);
      // On the beam, at distance d (eq. 6: P = d z).
      ASSERT_LT((o.spot_world - (rig->mirror().pivot() + o.distance * o.beam_world)).norm(), 1e-12);
      ASSERT_GT(o.distance, 0.04);
      ASSERT_LT(o.distance, 0.06);
      // On the organ surface.
      if (shape == sim::OrganShape::Plane) {
        ASSERT_NEAR(o.spot_world.z(), 0.05, 1e-12);
      }
      if (shape == sim::OrganShape::Hills) {
        // Organ frame z is the normal (-z world), origin at z = 0.05: height above the plane.
        const Vec3<double> p = rig->organ().T_world_organ().inverse() * o.spot_world;
        ASSERT_NEAR(p.z(), rig->organ().height(p.x(), p.y()), 1e-9);
      }
      if (shape == sim::OrganShape::Ellipsoid) {
        const Vec3<double> s = o.spot_world.cwiseQuotient(rig->organ().semi_axes());
        ASSERT_NEAR(s.squaredNorm(), 1.0, 1e-9);
      }
      for (int c = 0; c < 2; ++c) {
        const sim::PinholeCamera<double>& cam = rig->camera(c);
        const sim::SpotView& v = o.view[c];
        ASSERT_TRUE(v.in_front);
        // Hand computation: z_p [u v 1]^T = A P_cam (Krupa et al. eq. 15).
        const Vec3<double> p_cam = cam.T_world_cam().inverse() * o.spot_world;
        const Vec3<double> h = cam.A() * p_cam;
        ASSERT_LT((v.uv - Vec2<double>(h.x() / h.z(), h.y() / h.z())).norm(), 1e-9);
        // The camera ray through the pixel passes through the spot.
        const Vec3<double> ray = cam.ray_world(v.uv);
        const Vec3<double> w = o.spot_world - cam.centre_world();
        ASSERT_LT((w - w.dot(ray) * ray).norm(), 1e-12);
        visible += v.visible;
      }
    }
    // The default rig sees the spot over the whole joint range (nothing hides it there).
    EXPECT_EQ(visible, 600) << static_cast<int>(shape);
  }
}

TEST(SimMirror, OcclusionAgreesWithABruteForceLineOfSight) {
  // Hills seen at a grazing angle: the spot is often hidden behind a hill.
  auto hills = sim::Organ<double>::hills(Vec3<double>(0, 0, 0.05), Vec3<double>(0, 0, -1), 0.005, 0.02);
  ASSERT_TRUE(hills);
  auto base = sim::make_default_mirror_rig();
  ASSERT_TRUE(base);
  const Vec3<double> target(0.0, 0.0, 0.047);
  auto grazing =
      sim::PinholeCamera<double>::create(sim::make_intrinsics<double>(640, 480, 0.6),
                                         sim::look_at<double>(Vec3<double>(-0.08, 0.0, 0.043), target));
  ASSERT_TRUE(grazing);
  auto rig = sim::MirrorRig::create(base->mirror(), base->laser_source(), *hills, *grazing, base->camera(1));
  ASSERT_TRUE(rig);
  const sim::Organ<double>& organ = rig->organ();
  const Pose3d T_organ_world = organ.T_world_organ().inverse();
  const double qmax = rig->mirror().limits().max_angle;
  int occluded = 0, seen = 0;
  for (int i = 0; i <= 40; ++i) {
    for (int j = 0; j <= 10; ++j) {
      const Vec2<double> q(-qmax + 2 * qmax * i / 40.0, -qmax + 2 * qmax * j / 10.0);
      const sim::MirrorObservation o = rig->truth_at(q);
      ASSERT_TRUE(o.hit);
      const sim::SpotView& v = o.view[0];
      ASSERT_TRUE(v.in_front);
      // Brute force: walk the line of sight; below the surface anywhere before the spot = hidden.
      const Vec3<double> c = grazing->centre_world();
      bool hidden = false;
      for (int k = 1; k < 4000; ++k) {
        const double s = k / 4000.0;
        if (s > 1.0 - 1e-3) break;  // the last 0.1 % touch the spot itself
        const Vec3<double> p = T_organ_world * (c + s * (o.spot_world - c));
        if (p.z() < organ.height(p.x(), p.y()) - 1e-7) {
          hidden = true;
          break;
        }
      }
      EXPECT_EQ(v.occluded, hidden) << q.transpose();
      occluded += v.occluded;
      seen += v.visible;
      if (v.occluded) {
        EXPECT_FALSE(v.visible);
      }
    }
  }
  EXPECT_GT(occluded, 20);
  EXPECT_GT(seen, 20);
}

// A camera behind the organ plane sees the back of the lit surface: no spot. Before the
// back-face check its line of sight met the plane only at the spot, so it was "visible".
TEST(SimMirror, CameraBehindTheSurfaceDoesNotSeeTheSpot) {
  auto base = sim::make_default_mirror_rig();  // plane z = 0.05, lit from below (beam along +z)
  ASSERT_TRUE(base);
  const Vec3<double> target(0.0, 0.0, 0.05);
  auto above =
      sim::PinholeCamera<double>::create(sim::make_intrinsics<double>(640, 480, 0.6),
                                         sim::look_at<double>(Vec3<double>(0.01, -0.02, 0.1), target));
  ASSERT_TRUE(above);
  auto rig =
      sim::MirrorRig::create(base->mirror(), base->laser_source(), base->organ(), *above, base->camera(1));
  ASSERT_TRUE(rig);
  const double qmax = rig->mirror().limits().max_angle;
  for (double a : {-qmax, 0.0, 0.5 * qmax}) {
    const sim::MirrorObservation o = rig->truth_at(Vec2<double>(a, -0.3 * a));
    ASSERT_TRUE(o.hit);
    const sim::SpotView& v = o.view[0];
    EXPECT_TRUE(v.in_front);
    EXPECT_TRUE(v.in_image);
    EXPECT_FALSE(v.occluded);
    EXPECT_TRUE(v.back_face);
    EXPECT_FALSE(v.visible);
    // The camera below the plane, on the lit side, still sees it.
    EXPECT_FALSE(o.view[1].back_face);
    EXPECT_TRUE(o.view[1].visible);
    EXPECT_GT(o.spot_normal.dot(rig->camera(1).centre_world() - o.spot_world), 0.0);
  }
}

// The pixel noise stream does not depend on what the cameras see: a rig whose left camera looks
// away from the spot gives the right camera exactly the same noisy measurements.
TEST(SimMirror, NoiseStreamIsIndependentOfVisibility) {
  const sim::MirrorRigOptions opt = test::noisy_rig_options(0.4, 99);
  auto normal = sim::make_default_mirror_rig(sim::OrganShape::Plane, opt);
  ASSERT_TRUE(normal);
  auto away = sim::PinholeCamera<double>::create(
      sim::make_intrinsics<double>(640, 480, 0.2),
      sim::look_at<double>(Vec3<double>(-0.019, -0.005, 0.0), Vec3<double>(-0.019, -0.005, -0.05)));
  ASSERT_TRUE(away);
  auto blind = sim::MirrorRig::create(normal->mirror(), normal->laser_source(), normal->organ(), *away,
                                      normal->camera(1), opt);
  ASSERT_TRUE(blind);
  int blind_frames = 0;
  for (int i = 0; i < 200; ++i) {
    const Vec2<double> qdot(0.02 * std::sin(0.1 * i), 0.02 * std::cos(0.07 * i));
    ASSERT_TRUE(normal->mirror().command_velocity(test::pass(Vec2<double>(qdot))));
    ASSERT_TRUE(blind->mirror().command_velocity(test::pass(Vec2<double>(qdot))));
    const sim::MirrorObservation a = normal->observe(), b = blind->observe();
    ASSERT_TRUE(a.view[0].visible);
    blind_frames += !b.view[0].visible;
    ASSERT_TRUE(a.view[1].visible && b.view[1].visible);
    ASSERT_EQ(a.view[1].measured, b.view[1].measured) << "frame " << i;
    ASSERT_NE(a.view[1].measured, a.view[1].uv);
    ASSERT_TRUE(normal->advance_frame());
    ASSERT_TRUE(blind->advance_frame());
  }
  EXPECT_EQ(blind_frames, 200);
}

TEST(SimMirror, LaserOffHidesTheSpot) {
  auto rig = sim::make_default_mirror_rig();
  ASSERT_TRUE(rig);
  EXPECT_TRUE(rig->truth().view[0].visible);
  rig->laser().set_interlock(false);
  const sim::MirrorObservation o = rig->truth();
  EXPECT_FALSE(o.beam_on);
  EXPECT_TRUE(o.hit);  // the geometry is still reported
  EXPECT_FALSE(o.view[0].visible);
  EXPECT_FALSE(o.view[1].visible);
}

TEST(SimMirror, PixelNoiseIsSeededWithTheConfiguredSpread) {
  auto a = sim::make_default_mirror_rig(sim::OrganShape::Plane, test::noisy_rig_options(0.5, 77));
  auto b = sim::make_default_mirror_rig(sim::OrganShape::Plane, test::noisy_rig_options(0.5, 77));
  auto c = sim::make_default_mirror_rig(sim::OrganShape::Plane, test::noisy_rig_options(0.5, 78));
  ASSERT_TRUE(a && b && c);
  double sum2 = 0.0;
  int n = 0;
  bool differs = false;
  for (int i = 0; i < 4000; ++i) {
    const sim::MirrorObservation oa = a->observe(), ob = b->observe(), oc = c->observe();
    for (int k = 0; k < 2; ++k) {
      ASSERT_EQ(oa.view[k].measured, ob.view[k].measured);
      differs |= oa.view[k].measured != oc.view[k].measured;
      sum2 += (oa.view[k].measured - oa.view[k].uv).squaredNorm();
      n += 2;
    }
  }
  EXPECT_TRUE(differs);
  EXPECT_NEAR(std::sqrt(sum2 / n), 0.5, 0.01);  // standard error ~ 0.5 / sqrt(2 * 16000)
  EXPECT_EQ(a->truth().view[0].measured, a->truth().view[0].uv);
}

TEST(SimMirror, BreathingMovesTheSpotWithItsPeriod) {
  auto base = sim::make_default_mirror_rig();
  ASSERT_TRUE(base);
  sim::Breathing<double> b;
  b.amplitude = 0.003;
  b.period = 4.0;
  b.direction = Vec3<double>(0, 0, 1);
  auto organ = sim::Organ<double>::plane(Vec3<double>(0, 0, 0.05), Vec3<double>(0, 0, -1), b);
  ASSERT_TRUE(organ);
  auto rig =
      sim::MirrorRig::create(base->mirror(), base->laser_source(), *organ, base->camera(0), base->camera(1));
  ASSERT_TRUE(rig);
  double dmin = 1.0, dmax = 0.0;
  for (int i = 0; i < 100; ++i) {  // 4 s at 25 frames per second
    const sim::MirrorObservation o = rig->truth();
    dmin = std::min(dmin, o.distance);
    dmax = std::max(dmax, o.distance);
    ASSERT_TRUE(rig->advance_frame());
  }
  EXPECT_NEAR(rig->time_s(), 4.0, 1e-9);
  EXPECT_NEAR(dmax - dmin, 0.006, 1e-4);           // peak to peak 2 A along the rest beam
  EXPECT_NEAR(rig->truth().distance, 0.05, 1e-9);  // back in phase after one period
}

TEST(SimMirror, ClosedLoopSteersTheSpotToATargetPixel) {
  // A law in the spirit of Tamadazte et al. eq. 21 (exponential decay of the image error), with a
  // finite-difference joint-to-pixel Jacobian in camera 0, run on noisy measurements at 25 fps.
  auto rig = sim::make_default_mirror_rig(sim::OrganShape::Hills, test::noisy_rig_options(0.2, 5));
  ASSERT_TRUE(rig);
  const double h = 1e-5;
  Mat2<double> J;
  for (int k = 0; k < 2; ++k) {
    const Vec2<double> dq = k == 0 ? Vec2<double>(h, 0) : Vec2<double>(0, h);
    J.col(k) = (rig->truth_at(dq).view[0].uv - rig->truth_at(-dq).view[0].uv) / (2 * h);
  }
  const Mat2<double> J_inv = J.inverse();
  const Vec2<double> target = rig->truth_at(Vec2<double>(0.015, -0.01)).view[0].uv;  // reachable
  for (int i = 0; i < 100; ++i) {
    const sim::MirrorObservation o = rig->observe();
    ASSERT_TRUE(o.view[0].visible);
    ASSERT_TRUE(rig->mirror().command_velocity(
        test::pass(Vec2<double>(-2.0 * J_inv * (o.view[0].measured - target)))));
    ASSERT_TRUE(rig->advance_frame());
  }
  // After 4 s (8 time constants) only the noise is left: within a few noise sigmas.
  EXPECT_LT((rig->truth().view[0].uv - target).norm(), 1.0);
  EXPECT_LT((rig->mirror().joint_positions() - Vec2<double>(0.015, -0.01)).norm(), 5e-4);
}

TEST(SimMirror, ClosedLoopCycleAllocatesNothing) {
  auto rig = sim::make_default_mirror_rig(sim::OrganShape::Hills, test::noisy_rig_options(0.2, 1));
  ASSERT_TRUE(rig);
  double sink = 0.0;
  test::AllocationCounter counter;
  for (int i = 0; i < 1000; ++i) {
    const sim::MirrorObservation o = rig->observe();
    // A crude proportional law towards the image centre of camera 0, just to move the mirror.
    const Vec2<double> e = o.view[0].measured - Vec2<double>(319.5, 239.5);
    (void)rig->mirror().command_velocity(test::pass(Vec2<double>(-1e-4 * e.y(), 1e-4 * e.x())));
    (void)rig->advance_frame();
    sink += o.spot_world.x();
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_TRUE(std::isfinite(sink));
}

}  // namespace
