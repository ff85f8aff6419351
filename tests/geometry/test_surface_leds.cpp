// The metric depth for LEDs on the shaft surface (geometry/surface_leds.hpp): random tool poses,
// rolls and radii projected by the simulator's camera (independent of the code under test), exact
// without noise, within the propagated noise with it, errors for bad input, and the opt-in through
// DepthOptions.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <random>
#include <trocar/geometry/cross_ratio.hpp>
#include <trocar/geometry/surface_leds.hpp>
#include <trocar/sim/camera.hpp>

#include "alloc_counter.hpp"

namespace {

using trocar::Errc;
using trocar::Vec2;
using trocar::Vec3;
namespace g = trocar::geometry;
namespace sim = trocar::sim;

constexpr double kP1P2 = 0.010, kP1P3 = 0.025;
constexpr double kDeg = std::numbers::pi / 180.0;

// A tool in the camera frame: the axis point S on the organ, the axis direction z (from the
// incision point towards the organ), the LEDs at S - (d0 + offset) z + r n with n the LEDs'
// outward normal, perpendicular to z, turned by `roll` about z from facing the camera.
struct SurfaceScene {
  sim::PinholeCamera<double> camera = *sim::PinholeCamera<double>::create(sim::pal_intrinsics<double>(1.0));
  Vec3<double> spot{0, 0, 0.1};
  Vec3<double> z{0, 0, 1};
  Vec3<double> n{1, 0, 0};
  double d0{0.03}, radius{0.0025}, roll{0}, beta{0};
  [[nodiscard]] Vec3<double> led(int i) const {
    const double off[3] = {0.0, kP1P2, kP1P3};
    return spot - (d0 + off[i]) * z + radius * n;
  }
  [[nodiscard]] g::AxisImage<double> image() const {
    return {*camera.project_camera(spot), *camera.project_camera(led(0)), *camera.project_camera(led(1)),
            *camera.project_camera(led(2))};
  }
  [[nodiscard]] g::SurfaceLedModel<double> model() const {
    g::SurfaceLedModel<double> m;
    m.camera = camera.intrinsics();
    m.radius = radius;
    return m;
  }
};

// Random scene: spot 50-150 mm from the camera anywhere in the image, the axis at 20-80 deg to the
// ray from S to the camera (beta), d0 10-50 mm, radius in [0, max_radius], roll within +-max_roll;
// every LED faces the camera and every point is in the image, 4 px or more apart.
SurfaceScene random_surface_scene(
    std::mt19937& rng, double max_roll, double max_radius = 0.004,
    const trocar::hw::Intrinsics<double>& K = sim::pal_intrinsics<double>(1.0)) {
  std::uniform_real_distribution<double> u(-1.0, 1.0), un(0.0, 1.0);
  for (;;) {
    SurfaceScene s;
    s.camera = *sim::PinholeCamera<double>::create(K);
    const Vec2<double> px(K.width * (0.15 + 0.7 * un(rng)), K.height * (0.15 + 0.7 * un(rng)));
    const Vec3<double> ray = s.camera.ray_camera(px);
    s.spot = (0.05 + 0.1 * un(rng)) * ray;
    s.beta = (20.0 + 60.0 * un(rng)) * kDeg;
    // z makes the angle beta with -ray (S -> camera is -ray): -z = cos(beta) (-ray) + sin(beta) q.
    const Vec3<double> q = ray.unitOrthogonal();
    const double phi = std::numbers::pi * u(rng);
    const Vec3<double> q2 = std::cos(phi) * q + std::sin(phi) * ray.cross(q);
    s.z = -(std::cos(s.beta) * (-ray) + std::sin(s.beta) * q2);
    const Vec3<double> to_cam = -s.spot;
    const Vec3<double> x0 = (to_cam - s.z * s.z.dot(to_cam)).normalized();
    s.roll = max_roll * u(rng);
    s.n = std::cos(s.roll) * x0 + std::sin(s.roll) * s.z.cross(x0);
    s.d0 = 0.010 + 0.040 * un(rng);
    s.radius = max_radius * un(rng);
    bool ok = true;
    for (int i = 0; i < 3 && ok; ++i) {
      const auto uv = s.camera.project_camera(s.led(i));
      ok = uv && s.camera.in_image(*uv, 10.0) && s.n.dot(-s.led(i)) > 0.0;
    }
    if (!ok) continue;
    const auto im = s.image();
    if ((im.spot - im.led1).norm() < 4.0 || (im.led1 - im.led2).norm() < 4.0 ||
        (im.led2 - im.led3).norm() < 4.0)
      continue;
    return s;
  }
}

g::AxisImage<double> noisy(const g::AxisImage<double>& im, std::mt19937& rng, double sigma) {
  std::normal_distribution<double> nd(0.0, sigma);
  g::AxisImage<double> r = im;
  for (Vec2<double>* p : {&r.spot, &r.led1, &r.led2, &r.led3}) *p += Vec2<double>(nd(rng), nd(rng));
  return r;
}

Vec2<double> image_line_offset(const g::AxisImage<double>& im) {
  const Vec2<double> e = (im.led3 - im.led1).normalized();
  const Vec2<double> v = im.spot - im.led1;
  return Vec2<double>(e.dot(v), e.x() * v.y() - e.y() * v.x());
}

trocar::Result<g::SurfaceLedDepth<double>> metric(const g::AxisImage<double>& im,
                                                  const g::SurfaceLedModel<double>& m,
                                                  const g::SurfaceLedTolerances<double>& tol = {}) {
  return g::surface_led_depth<double>(im.spot, im.led1, im.led2, im.led3, kP1P2, kP1P3, m, tol);
}

TEST(SurfaceLeds, ExactWithoutNoiseForRandomPosesRollsAndRadii) {
  std::mt19937 rng(101);
  int off_line = 0;
  for (int k = 0; k < 500; ++k) {
    const SurfaceScene s = random_surface_scene(rng, 60.0 * kDeg);
    const auto r = metric(s.image(), s.model());
    ASSERT_TRUE(r) << k << ": " << r.error().message;
    EXPECT_NEAR(r->d0, s.d0, 1e-9) << k;
    EXPECT_LT((r->axis_point - s.spot).norm(), 1e-9) << k;
    EXPECT_LT((r->leds.led1 - s.led(0)).norm(), 1e-9) << k;
    EXPECT_LT((r->leds.led3 - s.led(2)).norm(), 1e-9) << k;
    EXPECT_LT((r->leds.direction - s.z).norm(), 1e-9) << k;
    EXPECT_LT(r->leds.residual_px, 1e-9);
    EXPECT_EQ(r->miss, 0.0);
    EXPECT_GT(r->incidence, 0.0);
    off_line += std::abs(image_line_offset(s.image()).y()) > 8.0;
  }
  // The rolled tools put the spot well off the LED image line in a good part of the scenes.
  EXPECT_GT(off_line, 50);
}

TEST(SurfaceLeds, ExactWithRadialDistortion) {
  std::mt19937 rng(102);
  auto K = sim::pal_intrinsics<double>(1.0);
  K.k1 = -0.25;
  K.k2 = 0.05;
  K.skew = 0.5;
  for (int k = 0; k < 200; ++k) {
    const SurfaceScene s = random_surface_scene(rng, 50.0 * kDeg, 0.004, K);
    const auto r = metric(s.image(), s.model());
    ASSERT_TRUE(r) << k << ": " << r.error().message;
    EXPECT_NEAR(r->d0, s.d0, 1e-9) << k;
  }
}

// With the LEDs on the axis (radius 0) the model is the paper's: the metric d0 is eq. (2).
TEST(SurfaceLeds, RadiusZeroIsTheCrossRatio) {
  std::mt19937 rng(103);
  const auto sp = *g::LedSpacing<double>::create(kP1P2, kP1P3);
  for (int k = 0; k < 300; ++k) {
    const SurfaceScene s = random_surface_scene(rng, 0.0, 0.0);
    const auto im = s.image();
    const auto cr = g::measure_depth<double>(im, sp);
    ASSERT_TRUE(cr) << cr.error().message;
    const auto r = metric(im, s.model());
    ASSERT_TRUE(r) << r.error().message;
    EXPECT_NEAR(r->d0, cr->d0, 1e-9);
    EXPECT_NEAR(r->d0, s.d0, 1e-9);
  }
}

// The paper's eq. (2) on surface LEDs: at roll 0 it is short of d0 by about r cot(beta) (the ray
// through p meets the LED line before the axis), which the metric model removes.
TEST(SurfaceLeds, CrossRatioBiasIsRCotBetaAtRollZero) {
  std::mt19937 rng(104);
  const auto sp = *g::LedSpacing<double>::create(kP1P2, kP1P3);
  for (int k = 0; k < 300; ++k) {
    SurfaceScene s = random_surface_scene(rng, 0.0);
    s.radius = 0.0025;
    const auto im = s.image();
    EXPECT_LT(std::abs(image_line_offset(im).y()), 1e-6);  // roll 0: the spot is on the LED line
    const auto cr = g::measure_depth<double>(im, sp);
    ASSERT_TRUE(cr) << cr.error().message;
    // Exactly: the LED line is crossed where the ray is r / sin(beta) past S towards the camera;
    // the cross ratio reads that point's axial distance, r cot(beta) short of S along the axis.
    EXPECT_NEAR(s.d0 - cr->d0, s.radius / std::tan(s.beta), 1e-9) << k;
    const auto r = metric(im, s.model());
    ASSERT_TRUE(r);
    EXPECT_NEAR(r->d0, s.d0, 1e-9);
  }
}

// Rolled tools (+-40 deg): the spot is off the LED image line; the farther intersection of its
// ray with the cylinder is the axis point, the nearer one is not.
TEST(SurfaceLeds, FartherIntersectionIsTheAxisForRolledTools) {
  std::mt19937 rng(105);
  for (const double roll : {-40.0 * kDeg, 40.0 * kDeg}) {
    for (int k = 0; k < 100; ++k) {
      SurfaceScene s = random_surface_scene(rng, 0.0);
      s.radius = 0.003;
      // Turn the LEDs by `roll` from facing the camera, keeping them visible.
      const Vec3<double> x0 = s.n;
      s.n = std::cos(roll) * x0 + std::sin(roll) * s.z.cross(x0);
      if (s.n.dot(-s.led(0)) <= 0.0 || s.n.dot(-s.led(2)) <= 0.0) continue;
      const auto im = s.image();
      const auto r = metric(im, s.model());
      ASSERT_TRUE(r) << r.error().message;
      EXPECT_NEAR(r->d0, s.d0, 1e-9);
      // The other root of |t D + E| = r along the same ray is a different point, nearer the camera.
      const Vec3<double> ray = s.camera.ray_camera(im.spot);
      const Vec3<double> w = r->leds.direction;
      const Vec3<double> D = ray - w * w.dot(ray), E = -(r->leds.led1 - w * w.dot(r->leds.led1));
      const double a = D.squaredNorm(), b = D.dot(E), c = E.squaredNorm() - s.radius * s.radius;
      const double near = (-b - std::sqrt(b * b - a * c)) / a;
      EXPECT_LT(near * ray.norm(), s.spot.norm() - 1e-4);
      const double d0_near = (near * ray - r->leds.led1).dot(w);
      EXPECT_GT(std::abs(d0_near - s.d0), 1e-4);
      // The spot's image is off the LED image line by about r sin(roll) f / z at the LEDs' depth.
      const double z_far = std::max({s.led(0).z(), s.led(1).z(), s.led(2).z()});
      EXPECT_GT(std::abs(image_line_offset(im).y()), 0.5 * s.radius * std::sin(40.0 * kDeg) * 700.0 / z_far);
    }
  }
}

// With pixel noise: the propagated sigma describes the spread over Monte Carlo trials, and the
// error is within a few sigma in every scene.
TEST(SurfaceLeds, NoiseWithinThePropagatedSigma) {
  std::mt19937 rng(106);
  const double sigma_px = 0.3;
  int scenes = 0;
  double z2_sum = 0.0, worst_z = 0.0;
  int trials = 0, misses = 0, failures = 0;
  for (int k = 0; k < 60; ++k) {
    const SurfaceScene s = random_surface_scene(rng, 50.0 * kDeg);
    const auto im = s.image();
    const auto m = s.model();
    const auto u = g::surface_led_uncertainty<double>(im.spot, im.led1, im.led2, im.led3, kP1P2, kP1P3, m,
                                                      sigma_px, sigma_px);
    ASSERT_TRUE(u) << u.error().message;
    ASSERT_NEAR(u->d0, s.d0, 1e-9);
    ++scenes;
    for (int t = 0; t < 100; ++t) {
      const auto r = metric(noisy(im, rng, sigma_px), m);
      if (!r) {
        ++failures;
        continue;
      }
      misses += r->miss > 0.0;
      const double z = (r->d0 - s.d0) / u->sigma;
      z2_sum += z * z;
      worst_z = std::max(worst_z, std::abs(z));
      ++trials;
    }
  }
  const double rms_z = std::sqrt(z2_sum / trials);
  std::printf(
      "surface LEDs, %d scenes x 100 at %.1f px: RMS z %.3f, worst |z| %.2f, misses %d, failures %d\n",
      scenes, sigma_px, rms_z, worst_z, misses, failures);
  EXPECT_LE(failures, trials / 100);
  // First order: RMS z near 1 (within 15 %), and no trial beyond 6 sigma.
  EXPECT_GT(rms_z, 0.85);
  EXPECT_LT(rms_z, 1.15);
  EXPECT_LT(worst_z, 6.0);
}

TEST(SurfaceLeds, GradientAlongTheLineMatchesDepthUncertaintyAtRadiusZero) {
  std::mt19937 rng(107);
  const auto sp = *g::LedSpacing<double>::create(kP1P2, kP1P3);
  for (int k = 0; k < 50; ++k) {
    const SurfaceScene s = random_surface_scene(rng, 0.0, 0.0);
    const auto im = s.image();
    const auto a = g::depth_uncertainty<double>(im, sp, 0.5);
    ASSERT_TRUE(a);
    const auto b = g::surface_led_uncertainty<double>(im.spot, im.led1, im.led2, im.led3, kP1P2, kP1P3,
                                                      s.model(), 0.5, 0.5);
    ASSERT_TRUE(b) << b.error().message;
    // Along the LED line both are the same projective map; across it the cross ratio projects the
    // spot orthogonally in the image and the metric model takes the ray's closest point in space,
    // so only the along-line components must agree.
    const Vec2<double> e = (im.led3 - im.led1).normalized();
    for (int i = 0; i < 4; ++i)
      EXPECT_NEAR(a->gradient.segment<2>(2 * i).dot(e), b->gradient.segment<2>(2 * i).dot(e),
                  1e-6 * a->gradient.norm())
          << k << " point " << i;
  }
}

TEST(SurfaceLeds, OptInThroughDepthOptions) {
  std::mt19937 rng(108);
  const auto sp = *g::LedSpacing<double>::create(kP1P2, kP1P3);
  for (int k = 0; k < 100; ++k) {
    const SurfaceScene s = random_surface_scene(rng, 40.0 * kDeg);
    const auto im = s.image();
    g::DepthOptions<double> o;
    EXPECT_FALSE(o.surface_leds);  // off by default
    o.surface_leds = s.model();
    const auto m = g::measure_depth<double>(im, sp, o);
    ASSERT_TRUE(m) << m.error().message;
    ASSERT_TRUE(m->surface);
    EXPECT_NEAR(m->d0, s.d0, 1e-9);
    EXPECT_NEAR(*g::depth_from_cross_ratio<double>(m->tau, sp), m->d0, 1e-9);  // tau is eq. (1) of d0
    EXPECT_EQ(m->d0, m->surface->d0);
    const auto u = g::depth_uncertainty<double>(im, sp, 0.4, o);
    ASSERT_TRUE(u) << u.error().message;
    const auto v = g::surface_led_uncertainty<double>(im.spot, im.led1, im.led2, im.led3, kP1P2, kP1P3,
                                                      s.model(), 0.4, 0.4);
    ASSERT_TRUE(v);
    EXPECT_EQ(u->sigma, v->sigma);
    // Without the model the default behaviour is unchanged: eq. (2) (or a refusal when the rolled
    // tool puts the spot off the LED line).
    const auto plain = g::measure_depth<double>(im, sp);
    if (plain) {
      EXPECT_FALSE(plain->surface);
    }
  }
}

TEST(SurfaceLeds, FloatAgreesWithinATenthOfAMillimetre) {
  std::mt19937 rng(109);
  for (int k = 0; k < 100; ++k) {
    const SurfaceScene s = random_surface_scene(rng, 40.0 * kDeg);
    const auto im = s.image();
    const auto md = s.model();
    g::SurfaceLedModel<float> mf;
    mf.camera.fx = static_cast<float>(md.camera.fx);
    mf.camera.fy = static_cast<float>(md.camera.fy);
    mf.camera.cx = static_cast<float>(md.camera.cx);
    mf.camera.cy = static_cast<float>(md.camera.cy);
    mf.radius = static_cast<float>(md.radius);
    const auto r =
        g::surface_led_depth<float>(im.spot.cast<float>(), im.led1.cast<float>(), im.led2.cast<float>(),
                                    im.led3.cast<float>(), 0.010f, 0.025f, mf);
    ASSERT_TRUE(r) << r.error().message;
    EXPECT_NEAR(r->d0, s.d0, 1e-4);
  }
}

TEST(SurfaceLeds, RealTimePathsAllocateNothing) {
  std::mt19937 rng(110);
  const SurfaceScene s = random_surface_scene(rng, 30.0 * kDeg);
  const auto im = s.image();
  const auto sp = *g::LedSpacing<double>::create(kP1P2, kP1P3);
  g::DepthOptions<double> o;
  o.surface_leds = s.model();
  static_assert(noexcept(g::measure_depth<double>(im, sp, o)));
  static_assert(noexcept(g::depth_uncertainty<double>(im, sp, 0.5, o)));
  trocar::test::AllocationCounter counter;
  double acc = 0.0;
  for (int i = 0; i < 100; ++i) {
    acc += g::measure_depth<double>(im, sp, o)->d0;
    acc += g::depth_uncertainty<double>(im, sp, 0.5, o)->sigma;
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_GT(acc, 0.0);
}

TEST(SurfaceLeds, BadInputsReturnTheirErrors) {
  std::mt19937 rng(111);
  SurfaceScene s = random_surface_scene(rng, 0.0);
  s.radius = 0.002;
  const auto im = s.image();
  const auto m = s.model();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  auto code = [](const auto& r) { return r ? Errc::kDeviceError : r.code(); };
  ASSERT_TRUE(metric(im, m));
  // Non-finite points, spacing, model.
  for (int i = 0; i < 4; ++i) {
    g::AxisImage<double> b = im;
    Vec2<double>* p[4] = {&b.spot, &b.led1, &b.led2, &b.led3};
    p[i]->x() = nan;
    EXPECT_EQ(code(metric(b, m)), Errc::kNotFinite) << i;
  }
  EXPECT_EQ(code(g::surface_led_depth<double>(im.spot, im.led1, im.led2, im.led3, nan, kP1P3, m)),
            Errc::kNotFinite);
  {
    auto b = m;
    b.camera.fx = nan;
    EXPECT_EQ(code(metric(im, b)), Errc::kNotFinite);
    b = m;
    b.radius = nan;
    EXPECT_EQ(code(metric(im, b)), Errc::kNotFinite);
  }
  // Invalid spacing, radius, focal length, tolerances.
  EXPECT_EQ(code(g::surface_led_depth<double>(im.spot, im.led1, im.led2, im.led3, kP1P3, kP1P2, m)),
            Errc::kInvalidArgument);
  EXPECT_EQ(code(g::surface_led_depth<double>(im.spot, im.led1, im.led2, im.led3, 0.0, kP1P3, m)),
            Errc::kInvalidArgument);
  {
    auto b = m;
    b.radius = -0.001;
    EXPECT_EQ(code(metric(im, b)), Errc::kInvalidArgument);
    b = m;
    b.camera.fy = 0.0;
    EXPECT_EQ(code(metric(im, b)), Errc::kInvalidArgument);
    b = m;
    b.max_miss_px = -1.0;
    EXPECT_EQ(code(metric(im, b)), Errc::kInvalidArgument);
    g::SurfaceLedTolerances<double> t;
    t.min_separation = 0.0;
    EXPECT_EQ(code(metric(im, m, t)), Errc::kInvalidArgument);
  }
  // LEDs that do not fit a line, coincide or are out of order.
  const Vec2<double> e = (im.led3 - im.led1).normalized(), nrm(-e.y(), e.x());
  {
    g::AxisImage<double> b = im;
    b.led2 += 9.0 * nrm;  // 6 px from the fitted line
    EXPECT_EQ(code(metric(b, m)), Errc::kDegenerate);
    b = im;
    b.led2 = b.led1 + 0.1 * e;
    EXPECT_EQ(code(metric(b, m)), Errc::kDegenerate);
    b = im;
    std::swap(b.led1, b.led2);
    EXPECT_EQ(code(metric(b, m)), Errc::kDegenerate);
    b = im;
    b.led1 = b.led2 = b.led3;
    EXPECT_EQ(code(metric(b, m)), Errc::kDegenerate);
  }
  // A spot whose ray misses the cylinder by far more than max_miss_px, or between the LEDs.
  {
    g::AxisImage<double> b = im;
    b.spot += 80.0 * nrm;
    EXPECT_EQ(code(metric(b, m)), Errc::kDegenerate);
    b = im;
    b.spot = 0.5 * (im.led2 + im.led3);
    EXPECT_EQ(code(metric(b, m)), Errc::kDegenerate);
  }
  // Depth beyond max_depth.
  {
    g::SurfaceLedTolerances<double> t;
    t.max_depth = 0.5 * s.d0;
    EXPECT_EQ(code(metric(im, m, t)), Errc::kOutOfRange);
  }
  // A LED line behind the camera.
  {
    auto leds = metric(im, m)->leds;
    leds.led1 = -leds.led1;
    leds.led2 = -leds.led2;
    leds.led3 = -leds.led3;
    leds.direction = -leds.direction;
    EXPECT_EQ(code(g::axis_point_on_cylinder<double>(im.spot, leds, m)), Errc::kNotVisible);
  }
  // Through DepthOptions: invalid options and uncertainty arguments.
  const auto sp = *g::LedSpacing<double>::create(kP1P2, kP1P3);
  g::DepthOptions<double> o;
  o.surface_leds = m;
  o.max_oq_line_distance = -1.0;
  EXPECT_EQ(code(g::measure_depth<double>(im, sp, o)), Errc::kInvalidArgument);
  EXPECT_EQ(code(g::depth_uncertainty<double>(im, sp, 0.5, o)), Errc::kInvalidArgument);
  o.max_oq_line_distance = 20.0;
  EXPECT_EQ(code(g::depth_uncertainty<double>(im, sp, -0.5, o)), Errc::kInvalidArgument);
  EXPECT_EQ(code(g::surface_led_uncertainty<double>(im.spot, im.led1, im.led2, im.led3, kP1P2, kP1P3, m, 0.5,
                                                    0.5, {}, 0.0)),
            Errc::kInvalidArgument);
}

}  // namespace
