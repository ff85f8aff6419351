// Tests of the simulated camera, organs and interlaced endoscope scene: hand computations,
// ray-casting algebra, spot centroids against the projected 3-D points, breathing, field timing,
// determinism, occlusion and bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <trocar/hw/concepts.hpp>
#include <trocar/sim/endoscope.hpp>

#include "alloc_counter.hpp"

namespace {

using namespace trocar;
using sim::EndoscopeConfig;
using sim::EndoscopeScene;

TEST(SimCamera, ProjectionMatchesHandComputation) {
  sim::Intrinsics<double> k;
  k.fx = 800;
  k.fy = 780;
  k.cx = 383.5;
  k.cy = 285.5;
  auto cam = sim::PinholeCamera<double>::create(k);
  ASSERT_TRUE(cam);
  // u = fx x / z + cx, v = fy y / z + cy.
  const auto uv = cam->project_camera(Vec3<double>(0.01, -0.02, 0.1));
  ASSERT_TRUE(uv);
  EXPECT_NEAR(uv->x(), 800 * 0.1 + 383.5, 1e-12);
  EXPECT_NEAR(uv->y(), 780 * -0.2 + 285.5, 1e-12);
  EXPECT_EQ(cam->project_camera(Vec3<double>(0, 0, -0.1)).code(), Errc::kNotVisible);

  // With radial distortion: x_d = x (1 + k1 r^2 + k2 r^4).
  k.k1 = -0.2;
  k.k2 = 0.05;
  auto dcam = sim::PinholeCamera<double>::create(k);
  ASSERT_TRUE(dcam);
  const double x = 0.1, y = -0.2, r2 = x * x + y * y, f = 1 - 0.2 * r2 + 0.05 * r2 * r2;
  const auto duv = dcam->project_camera(Vec3<double>(0.01, -0.02, 0.1));
  EXPECT_NEAR(duv->x(), 800 * x * f + 383.5, 1e-12);
  EXPECT_NEAR(duv->y(), 780 * y * f + 285.5, 1e-12);
  // The ray through the distorted pixel points back at the 3-D point.
  const Vec3<double> ray = dcam->ray_camera(*duv);
  EXPECT_LT((ray - Vec3<double>(0.01, -0.02, 0.1).normalized()).norm(), 1e-9);
  // A posed camera: world point -> camera frame -> pixel.
  const Pose3<double> T_world_cam = sim::look_at<double>(Vec3<double>(0.1, 0, 0), Vec3<double>(0.1, 0, 1));
  cam->set_pose(T_world_cam);
  EXPECT_LT((*cam->project(Vec3<double>(0.11, -0.02, 0.1)) - *uv).norm(), 1e-9);
}

TEST(SimCamera, BadConstructionIsAClearError) {
  sim::Intrinsics<double> k;
  k.fx = -800;
  EXPECT_EQ(sim::PinholeCamera<double>::create(k).code(), Errc::kInvalidArgument);
  k.fx = 800;
  k.width = 0;
  EXPECT_EQ(sim::PinholeCamera<double>::create(k).code(), Errc::kInvalidArgument);
  k.width = 768;
  k.cx = std::nan("");
  EXPECT_EQ(sim::PinholeCamera<double>::create(k).code(), Errc::kNotFinite);

  auto organ = sim::Organ<double>::plane(Vec3<double>(0, 0, 0.1), Vec3<double>(0, 0, -1));
  ASSERT_TRUE(organ);
  EndoscopeConfig c;
  c.field_period_s = 0.0;
  EXPECT_EQ(EndoscopeScene::create(c, *organ, 1).code(), Errc::kInvalidArgument);
  c.field_period_s = -0.02;
  EXPECT_EQ(EndoscopeScene::create(c, *organ, 1).code(), Errc::kInvalidArgument);
  c = EndoscopeConfig{};
  c.intrinsics.height = 0;
  EXPECT_EQ(EndoscopeScene::create(c, *organ, 1).code(), Errc::kInvalidArgument);
  c = EndoscopeConfig{};
  c.intrinsics.fy = -1;
  EXPECT_EQ(EndoscopeScene::create(c, *organ, 1).code(), Errc::kInvalidArgument);
  c = EndoscopeConfig{};
  c.noise_sigma = -1;
  EXPECT_EQ(EndoscopeScene::create(c, *organ, 1).code(), Errc::kInvalidArgument);

  sim::Breathing<double> b;
  b.period = 0.0;
  EXPECT_EQ(sim::Organ<double>::plane(Vec3<double>(0, 0, 0.1), Vec3<double>(0, 0, -1), b).code(),
            Errc::kInvalidArgument);
  EXPECT_EQ(sim::Organ<double>::ellipsoid(Vec3<double>::Zero(), Vec3<double>(0.1, -0.1, 0.1)).code(),
            Errc::kInvalidArgument);
  EXPECT_EQ(sim::Organ<double>::plane(Vec3<double>::Zero(), Vec3<double>::Zero()).code(),
            Errc::kInvalidArgument);

  auto scene = EndoscopeScene::make_default(1);
  ASSERT_TRUE(scene);
  Image<std::uint8_t> wrong(100, 100);
  EXPECT_EQ(scene->render(0.0, wrong.view()).code(), Errc::kInvalidArgument);
}

TEST(SimOrgan, RayMeetsTheEllipsoidWhereTheAlgebraSays) {
  const Vec3<double> centre(0.01, -0.02, 0.05), axes(0.15, 0.1, 0.08);
  const Mat3<double> R = so3::exp<double>(Vec3<double>(0.2, -0.3, 0.5));
  auto organ = sim::Organ<double>::ellipsoid(centre, axes, R);
  ASSERT_TRUE(organ);
  std::mt19937 rng(4);
  std::normal_distribution<double> n(0, 1);
  for (int i = 0; i < 500; ++i) {
    const Vec3<double> d = Vec3<double>(n(rng), n(rng), n(rng)).normalized();
    // From the centre (inside the cavity): t = 1 / |D R^T d|.
    const auto hit = organ->intersect(centre, d);
    ASSERT_TRUE(hit);
    const double t = 1.0 / (R.transpose() * d).cwiseQuotient(axes).norm();
    ASSERT_NEAR(hit->t, t, 1e-12);
    const Vec3<double> q = R.transpose() * (hit->point - centre);
    ASSERT_NEAR(q.cwiseQuotient(axes).squaredNorm(), 1.0, 1e-12);
    // The normal is the gradient direction, facing the ray.
    const Vec3<double> grad = (R * q.cwiseQuotient(axes.cwiseProduct(axes))).normalized();
    ASSERT_NEAR(std::abs(hit->normal.dot(grad)), 1.0, 1e-12);
    ASSERT_LT(hit->normal.dot(d), 0.0);
  }
  // From outside: the near side, and a miss.
  const auto near = organ->intersect(centre - R * Vec3<double>::UnitZ(), R * Vec3<double>::UnitZ());
  ASSERT_TRUE(near);
  EXPECT_NEAR(near->t, 1.0 - axes.z(), 1e-12);
  EXPECT_FALSE(organ->intersect(centre + Vec3<double>(1, 1, -1), Vec3<double>(0, 0, 1)).has_value());
}

TEST(SimOrgan, PlaneAndHills) {
  auto plane = sim::Organ<double>::plane(Vec3<double>(0, 0, 0.1), Vec3<double>(0, 0.2, -1));
  ASSERT_TRUE(plane);
  const auto hit = plane->intersect(Vec3<double>::Zero(), Vec3<double>(0.1, 0.05, 1).normalized());
  ASSERT_TRUE(hit);
  EXPECT_NEAR((hit->point - Vec3<double>(0, 0, 0.1)).dot(Vec3<double>(0, 0.2, -1).normalized()), 0.0, 1e-14);
  EXPECT_FALSE(plane->intersect(Vec3<double>::Zero(), Vec3<double>(0, 0, -1)).has_value());

  // Hills: every hit lies on the height field h(x, y) = H/2 (1 + sin kx sin ky), 0 <= h <= H.
  auto hills = sim::Organ<double>::hills(Vec3<double>(0, 0, 0.12), Vec3<double>(0, 0, -1), 0.005, 0.02);
  ASSERT_TRUE(hills);
  std::mt19937 rng(2);
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  double hmin = 1, hmax = -1;
  for (int i = 0; i < 400; ++i) {
    const Vec3<double> d = Vec3<double>(u(rng), u(rng), 1).normalized();
    const auto h = hills->intersect(Vec3<double>::Zero(), d);
    ASSERT_TRUE(h);
    const Vec3<double> p = hills->T_world_organ().inverse() * h->point;
    ASSERT_NEAR(p.z(), hills->height(p.x(), p.y()), 1e-9);
    hmin = std::min(hmin, p.z());
    hmax = std::max(hmax, p.z());
  }
  EXPECT_GE(hmin, -1e-12);
  EXPECT_LE(hmax, 0.005 + 1e-12);
  EXPECT_GT(hmax - hmin, 0.004);  // the hills are really there
}

TEST(SimOrgan, BreathingHasTheConfiguredPeriodAndAmplitude) {
  sim::Breathing<double> b;  // defaults: 4 s, 3 mm
  EXPECT_DOUBLE_EQ(b.period, 4.0);
  EXPECT_DOUBLE_EQ(b.amplitude, 0.003);
  auto organ = sim::Organ<double>::plane(Vec3<double>(0, 0, 0.1), Vec3<double>(0, 0, -1), b);
  ASSERT_TRUE(organ);
  // Measure the depth along the optical axis over 12 s at 100 Hz.
  std::vector<double> z;
  for (int i = 0; i <= 1200; ++i)
    z.push_back(organ->intersect(Vec3<double>::Zero(), Vec3<double>::UnitZ(), 0.01 * i)->t);
  const auto [lo, hi] = std::minmax_element(z.begin(), z.end());
  EXPECT_NEAR(0.5 * (*hi - *lo), 0.003, 1e-6);
  std::vector<double> up_crossings;
  for (std::size_t i = 1; i < z.size(); ++i)
    if (z[i - 1] < 0.1 && z[i] >= 0.1) up_crossings.push_back(0.01 * static_cast<double>(i));
  ASSERT_GE(up_crossings.size(), 2u);
  for (std::size_t i = 1; i < up_crossings.size(); ++i)
    EXPECT_NEAR(up_crossings[i] - up_crossings[i - 1], 4.0, 0.011);
  // The scene's ground-truth depth d0 breathes too.
  auto scene = EndoscopeScene::make_default(3);
  ASSERT_TRUE(scene);
  Image<std::uint8_t> img(768, 572);
  sim::FrameTruth t0, t1;
  ASSERT_TRUE(scene->render(0.0, img.view(), &t0));
  ASSERT_TRUE(scene->render(4.0, img.view(), &t1));
  EXPECT_NEAR(t0.d0, t1.d0, 1e-9);
  ASSERT_TRUE(scene->render(1.0, img.view(), &t1));
  EXPECT_GT(std::abs(t1.d0 - t0.d0), 0.001);
}

// Render with and without markers (no noise): the difference is the markers' light.
struct MarkerImages {
  Image<std::uint8_t> with{768, 572}, without{768, 572};
  sim::FrameTruth truth;
};

MarkerImages render_pair(EndoscopeScene& scene, double t) {
  MarkerImages m;
  scene.mutable_config().lasers_on = true;
  scene.mutable_config().leds_on = true;
  EXPECT_TRUE(scene.render(t, m.with.view(), &m.truth));
  scene.mutable_config().lasers_on = false;
  scene.mutable_config().leds_on = false;
  EXPECT_TRUE(scene.render(t, m.without.view()));
  scene.mutable_config().lasers_on = true;
  scene.mutable_config().leds_on = true;
  return m;
}

TEST(SimScene, SpotCentroidsMatchTheProjectedPointsWithoutNoise) {
  EndoscopeConfig c;
  c.noise_sigma = 0.0;
  auto scene = EndoscopeScene::make_default(5, c);
  ASSERT_TRUE(scene);
  int checked = 0;
  for (double t : {0.0, 0.7, 1.9, 3.1}) {
    const MarkerImages m = render_pair(*scene, t);
    auto check = [&](const sim::MarkerTruth& mk, double window) {
      if (!mk.visible) return;
      if (mk.uv.x() < window || mk.uv.y() < window || mk.uv.x() > 767 - window || mk.uv.y() > 571 - window)
        return;  // cut by the image border
      double sw = 0, su = 0, sv = 0;
      bool clipped = false;
      for (int y = static_cast<int>(mk.uv.y() - window); y <= static_cast<int>(mk.uv.y() + window); ++y)
        for (int x = static_cast<int>(mk.uv.x() - window); x <= static_cast<int>(mk.uv.x() + window); ++x) {
          if (x < 0 || y < 0 || x >= 768 || y >= 572) continue;
          const int w = m.with(x, y) - m.without(x, y);
          if (m.with(x, y) == 255 && w > 0) clipped = true;
          sw += w;
          su += w * x;
          sv += w * y;
        }
      if (clipped || sw <= 0) return;  // saturation by the highlight biases the centroid
      EXPECT_NEAR(su / sw, mk.uv.x(), 0.3)
          << "marker " << static_cast<int>(mk.group) << mk.index << " t=" << t;
      EXPECT_NEAR(sv / sw, mk.uv.y(), 0.3)
          << "marker " << static_cast<int>(mk.group) << mk.index << " t=" << t;
      ++checked;
    };
    for (const auto& mk : m.truth.lasers) check(mk, 4.0 * mk.radius_px + 2);
    for (const auto& mk : m.truth.leds) check(mk, mk.radius_px + 4);
  }
  EXPECT_GE(checked, 16);
}

TEST(SimScene, SpotsOnTheHighlightAreFlaggedSaturated) {
  // Aim the tool at the image centre, where the endoscope light saturates the tissue.
  EndoscopeConfig c;
  c.noise_sigma = 0.0;
  c.lasers.divergence = 0.0;
  c.lasers.radius = 0.0005;  // spots close together around the axis
  auto scene = EndoscopeScene::make_default(19, c);
  ASSERT_TRUE(scene);
  const Vec3<double> centre = scene->organ().intersect(Vec3<double>::Zero(), Vec3<double>::UnitZ())->point;
  scene->set_tool_from_trocar(Vec3<double>(0.08, -0.055, 0.035), centre, 0.1, 0.2);
  Image<std::uint8_t> img(768, 572);
  sim::FrameTruth tr;
  ASSERT_TRUE(scene->render(0.0, img.view(), &tr));
  for (const auto& m : tr.lasers) EXPECT_TRUE(m.saturated_centre) << m.uv.transpose();
  auto normal = EndoscopeScene::make_default(20, c);
  ASSERT_TRUE(normal);
  ASSERT_TRUE(normal->render(0.0, img.view(), &tr));
  for (const auto& m : tr.leds) EXPECT_FALSE(m.saturated_centre);
}

TEST(SimScene, MarkersAreDrawnOnlyInTheirField) {
  for (Field laser_field : {Field::Even, Field::Odd}) {
    EndoscopeConfig c;
    c.noise_sigma = 0.0;
    c.laser_field = laser_field;
    auto scene = EndoscopeScene::make_default(6, c);
    ASSERT_TRUE(scene);
    const MarkerImages m = render_pair(*scene, 0.3);
    ASSERT_EQ(m.truth.visible_lasers, 4);
    for (const auto& mk : m.truth.lasers) EXPECT_EQ(mk.field, laser_field);
    for (const auto& mk : m.truth.leds) EXPECT_EQ(mk.field, other(laser_field));
    int lit_rows[2] = {0, 0};
    for (int y = 0; y < 572; ++y)
      for (int x = 0; x < 768; ++x)
        if (m.with(x, y) != m.without(x, y)) {
          ++lit_rows[y & 1];
          break;
        }
    // Both fields carry light (lasers in one, LEDs in the other) and every lit row near a
    // marker belongs to that marker's field.
    EXPECT_GT(lit_rows[0], 10);
    EXPECT_GT(lit_rows[1], 10);
    for (const auto& mk : m.truth.lasers) {
      const int r = static_cast<int>(3 * mk.radius_px);
      for (int y = static_cast<int>(mk.uv.y()) - r; y <= static_cast<int>(mk.uv.y()) + r; ++y)
        if (field_of_row(y) != laser_field) {
          for (int x = static_cast<int>(mk.uv.x()) - r; x <= static_cast<int>(mk.uv.x()) + r; ++x)
            ASSERT_EQ(m.with(x, y), m.without(x, y)) << "laser light in the LED field at " << x << "," << y;
        }
    }
  }
}

TEST(SimScene, EachFieldIsRenderedAtItsOwnTime) {
  // A camera panning between the fields: the even field of the interlaced frame must equal the
  // progressive frame at t and the odd field the progressive frame at t + 20 ms.
  EndoscopeConfig c;
  c.noise_sigma = 0.0;
  c.lasers_on = c.leds_on = false;
  auto inter = EndoscopeScene::make_default(7, c);
  c.interlaced = false;
  auto prog = EndoscopeScene::make_default(7, c);
  ASSERT_TRUE(inter && prog);
  const Pose3<double> T0 = inter->camera_pose_at(0.0);
  auto pan = [T0](double t) {
    Pose3<double> T = T0;
    T.translation() += Vec3<double>(0.1 * t, 0.02 * t, 0.0);  // 2 mm per field: combing
    return T;
  };
  inter->set_camera_trajectory(pan);
  prog->set_camera_trajectory(pan);
  Image<std::uint8_t> fi(768, 572), p0(768, 572), p1(768, 572);
  const double t = 1.0;
  ASSERT_TRUE(inter->render(t, fi.view()));
  ASSERT_TRUE(prog->render(t, p0.view()));
  ASSERT_TRUE(prog->render(t + 0.02, p1.view()));
  long diff_even = 0, diff_odd = 0, combing = 0;
  for (int y = 0; y < 572; ++y)
    for (int x = 0; x < 768; ++x) {
      if (y % 2 == 0)
        diff_even += std::abs(fi(x, y) - p0(x, y));
      else
        diff_odd += std::abs(fi(x, y) - p1(x, y));
      if (y % 2 == 1) combing += std::abs(p0(x, y) - p1(x, y));
    }
  EXPECT_EQ(diff_even, 0);
  EXPECT_EQ(diff_odd, 0);
  EXPECT_GT(combing, 768L * 286L);  // the motion really changed the image (> 1 grey level/pixel)
}

TEST(SimScene, DeterministicFromTheSeed) {
  auto a = EndoscopeScene::make_default(11), b = EndoscopeScene::make_default(11),
       c = EndoscopeScene::make_default(12);
  ASSERT_TRUE(a && b && c);
  Image<std::uint8_t> ia(768, 572), ib(768, 572), ic(768, 572);
  ASSERT_TRUE(a->render(0.5, ia.view()));
  ASSERT_TRUE(b->render(2.0, ib.view()));  // call order does not matter
  ASSERT_TRUE(b->render(0.5, ib.view()));
  ASSERT_TRUE(c->render(0.5, ic.view()));
  EXPECT_TRUE(std::equal(ia.data(), ia.data() + 768 * 572, ib.data()));
  EXPECT_FALSE(std::equal(ia.data(), ia.data() + 768 * 572, ic.data()));
}

TEST(SimScene, NoiseHasTheConfiguredSigma) {
  EndoscopeConfig c;
  c.noise_sigma = 3.0;
  c.specular = false;
  c.speckles = 0;
  auto noisy = EndoscopeScene::make_default(13, c);
  c.noise_sigma = 0.0;
  auto clean = EndoscopeScene::make_default(13, c);
  ASSERT_TRUE(noisy && clean);
  Image<std::uint8_t> a(768, 572), b(768, 572);
  ASSERT_TRUE(noisy->render(0.1, a.view()));
  ASSERT_TRUE(clean->render(0.1, b.view()));
  double s2 = 0;
  long n = 0;
  for (int y = 0; y < 572; ++y)
    for (int x = 0; x < 768; ++x)
      if (b(x, y) > 20 && b(x, y) < 235) {
        const double d = a(x, y) - b(x, y);
        s2 += d * d;
        ++n;
      }
  ASSERT_GT(n, 100000);
  EXPECT_NEAR(std::sqrt(s2 / static_cast<double>(n)), 3.0, 0.15);
}

TEST(SimScene, GroundTruthGeometry) {
  auto scene = EndoscopeScene::make_default(8);
  ASSERT_TRUE(scene);
  Image<std::uint8_t> img(768, 572);
  sim::FrameTruth tr;
  ASSERT_TRUE(scene->render(0.0, img.view(), &tr));
  // The tool passes through the trocar point, in every pose we give it.
  std::mt19937 rng(8);
  std::uniform_real_distribution<double> u(-0.03, 0.03), dep(0.05, 0.12), roll(-1, 1);
  for (int i = 0; i < 1000; ++i) {
    const Vec3<double> trocar(0.09 + u(rng), -0.06 + u(rng), 0.03);
    scene->set_tool_from_trocar(trocar, Vec3<double>(u(rng), u(rng), 0.11), dep(rng), roll(rng));
    const Pose3<double> T = scene->tool_pose_at(0.0);
    const Vec3<double> z = T.linear().col(2);
    const Vec3<double> r = trocar - T.translation();
    ASSERT_LT((r - z * z.dot(r)).norm(), 1e-9);
  }
  // d0 is the distance from the first LED (on the axis) to the point where the axis meets the organ.
  ASSERT_TRUE(tr.axis_hits_organ);
  const Vec3<double> z = tr.T_world_tool.linear().col(2);
  const Vec3<double> p1 = tr.T_world_tool * Vec3<double>(0, 0, scene->config().leds.offsets[0]);
  EXPECT_NEAR(tr.d0, (tr.axis_point_world - p1).norm(), 1e-12);
  EXPECT_NEAR(tr.tip_to_organ + std::abs(scene->config().leds.offsets[0]), tr.d0, 1e-12);
  EXPECT_GT(z.dot(tr.axis_point_world - p1), 0.0);
  // Spots lie on the organ, and their uv are their projections.
  for (const auto& m : tr.lasers) {
    ASSERT_TRUE(m.visible);
    EXPECT_LT((*scene->camera().project(m.p_world) - m.uv).norm(), 1e-9);
  }
  for (const auto& m : tr.leds) EXPECT_LT((m.p_axis - m.p_world).norm() - scene->config().tool_radius, 1e-12);
}

TEST(SimScene, OcclusionAndHiddenSpots) {
  EndoscopeConfig c;
  c.lasers.enabled = {true, false, false, true};
  auto scene = EndoscopeScene::make_default(9, c);
  ASSERT_TRUE(scene);
  Image<std::uint8_t> img(768, 572);
  sim::FrameTruth tr;
  ASSERT_TRUE(scene->render(0.0, img.view(), &tr));
  EXPECT_EQ(tr.visible_lasers, 2);
  EXPECT_FALSE(tr.lasers[1].drawn);
  EXPECT_NEAR(tr.laser_centre_uv.x(), 0.5 * (tr.lasers[0].uv.x() + tr.lasers[3].uv.x()), 1e-12);

  // An instrument held just above spot 0 hides it.
  sim::Cylinder cyl;
  const Vec3<double> cam = scene->camera().centre_world();
  cyl.tip = tr.lasers[0].p_world + 0.3 * (cam - tr.lasers[0].p_world);
  cyl.axis = Vec3<double>(-1, 0.3, -0.2).normalized();
  cyl.radius = 0.004;
  scene->set_instruments({cyl});
  ASSERT_TRUE(scene->render(0.0, img.view(), &tr));
  EXPECT_TRUE(tr.lasers[0].drawn);
  EXPECT_FALSE(tr.lasers[0].visible);
  EXPECT_EQ(tr.visible_lasers, 1);
  EXPECT_EQ(tr.instruments_in_image, 1);

  // The tool pushed through the organ: its LEDs are behind the tissue.
  scene->set_instruments({});
  scene->set_tool_from_trocar(Vec3<double>(0.09, -0.06, 0.03), Vec3<double>(0.004, 0.003, 0.112), 0.25, 0.0);
  ASSERT_TRUE(scene->render(0.0, img.view(), &tr));
  for (const auto& m : tr.leds) EXPECT_FALSE(m.drawn);
}

TEST(SimScene, ConfigChangesAreRebuiltNotOverrun) {
  auto scene = EndoscopeScene::make_default(16);
  ASSERT_TRUE(scene);
  Image<std::uint8_t> a(768, 572), b(768, 572);
  ASSERT_TRUE(scene->render(0.0, a.view()));
  scene->mutable_config().grid_step = 4;  // more grid nodes than were allocated
  ASSERT_TRUE(scene->render(0.0, b.view()));
  long diff = 0;
  for (int y = 0; y < 572; ++y)
    for (int x = 0; x < 768; ++x) diff += std::abs(a(x, y) - b(x, y));
  EXPECT_LT(static_cast<double>(diff) / (768.0 * 572.0), 6.0);  // same scene, finer interpolation
  scene->mutable_config().intrinsics = sim::make_intrinsics<double>(320, 240, 1.0);
  EXPECT_EQ(scene->render(0.0, a.view()).code(), Errc::kInvalidArgument);  // the size changed
  Image<std::uint8_t> small(320, 240);
  EXPECT_TRUE(scene->render(0.0, small.view()));
  scene->mutable_config().grid_step = 1;
  EXPECT_EQ(scene->render(0.0, small.view()).code(), Errc::kInvalidArgument);
}

TEST(SimScene, GroundTruthInsideACavity) {
  // Camera and tool inside an ellipsoidal cavity: the axis must meet the wall ahead of the tip.
  auto organ = sim::Organ<double>::ellipsoid(Vec3<double>(0, 0, 0.05), Vec3<double>(0.15, 0.12, 0.1));
  ASSERT_TRUE(organ);
  auto scene = EndoscopeScene::create(EndoscopeConfig{}, *organ, 17);
  ASSERT_TRUE(scene);
  const Vec3<double> trocar(0.08, -0.05, -0.02), target(0.0, 0.0, 0.15);
  scene->set_tool_from_trocar(trocar, target, 0.06, 0.0);
  Image<std::uint8_t> img(768, 572);
  sim::FrameTruth tr;
  ASSERT_TRUE(scene->render(0.0, img.view(), &tr));
  ASSERT_TRUE(tr.axis_hits_organ);
  const Vec3<double> tip = tr.T_world_tool.translation(), z = tr.T_world_tool.linear().col(2);
  const auto ahead = organ->intersect(tip, z);
  ASSERT_TRUE(ahead);
  EXPECT_NEAR(tr.tip_to_organ, ahead->t, 1e-9);
  EXPECT_GT(tr.tip_to_organ, 0.0);
  EXPECT_NEAR(tr.d0, ahead->t + std::abs(scene->config().leds.offsets[0]), 1e-9);
}

TEST(SimScene, LedsBehindAnInstrumentAreNeitherDrawnNorVisible) {
  EndoscopeConfig c;
  c.noise_sigma = 0.0;
  auto scene = EndoscopeScene::make_default(18, c);
  ASSERT_TRUE(scene);
  MarkerImages before = render_pair(*scene, 0.0);
  ASSERT_TRUE(before.truth.leds[1].visible);
  // An instrument between the camera and LED 1.
  sim::Cylinder cyl;
  const Vec3<double> led = before.truth.leds[1].p_world, cam = scene->camera().centre_world();
  cyl.tip = led + 0.3 * (cam - led);
  cyl.axis = Vec3<double>(1, 1, -0.3).normalized();
  cyl.radius = 0.004;
  cyl.specular_stripe = false;
  scene->set_instruments({cyl});
  const MarkerImages after = render_pair(*scene, 0.0);
  EXPECT_FALSE(after.truth.leds[1].visible);
  EXPECT_TRUE(after.truth.leds[0].visible);
  const int u = static_cast<int>(std::lround(after.truth.leds[1].uv.x()));
  int v = static_cast<int>(std::lround(after.truth.leds[1].uv.y()));
  if (field_of_row(v) != after.truth.leds[1].field) ++v;
  EXPECT_EQ(after.with(u, v), after.without(u, v)) << "LED light drawn over the instrument";
  const int u0 = static_cast<int>(std::lround(after.truth.leds[0].uv.x()));
  int v0 = static_cast<int>(std::lround(after.truth.leds[0].uv.y()));
  if (field_of_row(v0) != after.truth.leds[0].field) ++v0;
  EXPECT_GT(after.with(u0, v0), after.without(u0, v0) + 50);
}

TEST(SimOrgan, GrazingRaysOnHillsAreBounded) {
  auto hills = sim::Organ<double>::hills(Vec3<double>(0, 0, 0.1), Vec3<double>(0, 0, -1), 0.005, 0.02);
  ASSERT_TRUE(hills);
  // Nearly parallel to the slab: bounded work (a hang here would time the test out).
  for (double dz : {1e-6, 1e-9, 1e-13}) {
    const auto h = hills->intersect(Vec3<double>(0, 0, 0.0975), Vec3<double>(1, 0, dz).normalized());
    if (h) {
      const Vec3<double> p = hills->T_world_organ().inverse() * h->point;
      EXPECT_NEAR(p.z(), hills->height(p.x(), p.y()), 1e-6);
    }
  }
  EXPECT_EQ(sim::Organ<double>::hills(Vec3<double>(0, 0, 0.1), Vec3<double>(0, 0, -1), 0.0).code(),
            Errc::kInvalidArgument);
}

TEST(SimOrgan, BreathingIsValidatedAndItsDirectionNormalised) {
  sim::Breathing<double> b;
  b.direction = Vec3<double>(0, 0, 2.0);  // not unit: amplitude must still be 3 mm
  auto organ = sim::Organ<double>::plane(Vec3<double>(0, 0, 0.1), Vec3<double>(0, 0, -1), b);
  ASSERT_TRUE(organ);
  EXPECT_NEAR(organ->breathing().displacement(1.0).norm(), 0.003, 1e-12);  // t = T/4: peak
  sim::Breathing<double> bad;
  bad.period = 0.0;
  EXPECT_EQ(organ->set_breathing(bad).code(), Errc::kInvalidArgument);
  bad.period = 4.0;
  bad.phase = std::nan("");
  EXPECT_EQ(organ->set_breathing(bad).code(), Errc::kInvalidArgument);
  EXPECT_NEAR(organ->breathing().displacement(1.0).norm(), 0.003, 1e-12);  // unchanged
}

TEST(SimScene, RenderAllocatesNothingAfterCreation) {
  auto scene = EndoscopeScene::make_default(10);
  ASSERT_TRUE(scene);
  Image<std::uint8_t> img(768, 572);
  sim::FrameTruth tr;
  ASSERT_TRUE(scene->render(0.0, img.view(), &tr));
  test::AllocationCounter counter;
  for (int i = 1; i < 5; ++i) ASSERT_TRUE(scene->render(0.04 * i, img.view(), &tr));
  EXPECT_EQ(counter.count(), 0u);
}

TEST(SimScene, SimulatedCameraSatisfiesTheConcept) {
  static_assert(hw::InterlacedCamera<sim::SimInterlacedCamera>);
  auto scene = EndoscopeScene::make_default(14);
  ASSERT_TRUE(scene);
  sim::SimInterlacedCamera cam(*scene, 0.5);
  const auto f0 = cam.grab();
  ASSERT_TRUE(f0);
  const double t0 = f0->timestamp_s;
  const auto f1 = cam.grab();
  ASSERT_TRUE(f1);
  EXPECT_NEAR(f1->timestamp_s - t0, 0.04, 1e-12);
  EXPECT_EQ(f1->sequence, 1u);
  EXPECT_EQ(f1->image.width(), 768);
  EXPECT_EQ(cam.truth().visible_lasers, 4);
}

TEST(SimScene, BgrFramesKeepTheGeometry) {
  auto scene = EndoscopeScene::make_default(15);
  ASSERT_TRUE(scene);
  Image<sim::Bgr> bgr(768, 572);
  Image<std::uint8_t> grey(768, 572);
  ASSERT_TRUE(scene->render_bgr(0.2, bgr.view()));
  ASSERT_TRUE(scene->render(0.2, grey.view()));
  // Reddish tissue; saturated highlight white.
  const auto& c = bgr(100, 100);
  EXPECT_GT(c.r, c.g);
  EXPECT_GT(c.g, c.b);
  EXPECT_EQ(grey(384, 286), 255);
  EXPECT_EQ(bgr(384, 286).b, 255);
}

}  // namespace
