#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <trocar/geometry/cross_ratio.hpp>
#include <trocar/geometry/line.hpp>
#include <vector>

#include <trocar/core/random.hpp>
#include "alloc_counter.hpp"
#include "scene.hpp"

namespace {

using trocar::Errc;
using trocar::Mat3;
using trocar::Vec2;
using trocar::Vec3;
namespace g = trocar::geometry;
using trocar::test::pivoted_images;
using trocar::test::random_scene;
using trocar::test::ToolScene;

g::AxisImage<double> add_noise(const g::AxisImage<double>& im, std::mt19937& rng, double sigma) {
  std::normal_distribution<double> n(0.0, sigma);
  g::AxisImage<double> r = im;
  for (Vec2<double>* p : {&r.spot, &r.led1, &r.led2, &r.led3}) *p += Vec2<double>(n(rng), n(rng));
  return r;
}

TEST(CrossRatio, OneDimensionalValueAndInvarianceUnderHomography) {
  // P = -d0, P1 = 0, P2 = a, P3 = b: tau = b (a + d0) / (a (b + d0)).
  const double a = 0.01, b = 0.02, d0 = 0.03;
  const auto tau = g::cross_ratio<double>(-d0, 0.0, a, b);
  ASSERT_TRUE(tau);
  EXPECT_NEAR(*tau, b * (a + d0) / (a * (b + d0)), 1e-15);
  // A 1-D homography x -> (h11 x + h12) / (h21 x + h22) keeps it (points on one side of the pole).
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 200; ++i) {
    const double h11 = 1 + 0.5 * u(rng), h12 = 0.1 * u(rng), h21 = 5 * u(rng), h22 = 1.0;
    auto H = [&](double x) { return (h11 * x + h12) / (h21 * x + h22); };
    const auto t2 = g::cross_ratio<double>(H(-d0), H(0.0), H(a), H(b));
    ASSERT_TRUE(t2);
    EXPECT_NEAR(*t2, *tau, 1e-9);
  }
  EXPECT_EQ(g::cross_ratio<double>(0.0, 0.0, a, b).code(), Errc::kDegenerate);
  EXPECT_EQ(g::cross_ratio<double>(std::nan(""), 0.0, a, b).code(), Errc::kNotFinite);
}

TEST(CrossRatio, SameInSpaceAndInTheSimulatedImage) {
  std::mt19937 rng(11);
  for (int i = 0; i < 100; ++i) {
    const ToolScene s = random_scene(rng);
    const auto t3 = g::cross_ratio<double, 3>(s.spot(), s.led(0), s.led(1), s.led(2));
    ASSERT_TRUE(t3);
    const auto im = s.image();
    const auto t2 = g::cross_ratio<double, 2>(im.spot, im.led1, im.led2, im.led3, 1e-6);
    ASSERT_TRUE(t2);
    EXPECT_NEAR(*t2, *t3, 1e-8);
    // Eq. 2 with alpha, beta from the spacing gives back d0 = |PP1| from the 3-D cross ratio.
    const auto d0 = g::depth_from_cross_ratio<double>(*t3, s.spacing());
    ASSERT_TRUE(d0);
    EXPECT_NEAR(*d0, s.d0, 1e-12);
    EXPECT_GT(*t3, 1.0);
    EXPECT_LT(*t3, s.spacing().beta());
  }
  // Not collinear in 3-D.
  EXPECT_EQ((g::cross_ratio<double, 3>(Vec3<double>(0, 1e-3, -0.03), Vec3<double>::Zero(),
                                       Vec3<double>(0, 0, 0.01), Vec3<double>(0, 0, 0.02))
                 .code()),
            Errc::kDegenerate);
}

TEST(CrossRatio, InsertionEquationFourFromThreeDPoints) {
  std::mt19937 rng(12);
  for (int i = 0; i < 50; ++i) {
    const ToolScene s = random_scene(rng);
    // mu = (P1P3 / P2P3) / (P1O_Q / P2O_Q) with signed distances along P1 -> P2.
    const double a = s.p1p2, b = s.p1p3, q = s.d2();
    const double mu = (b / (b - a)) / (q / (q - a));
    const auto d2 = g::insertion_from_cross_ratio<double>(mu, s.spacing());
    ASSERT_TRUE(d2);
    EXPECT_NEAR(*d2, q, 1e-12);
  }
}

TEST(Depth, ExactOnSimulatedScenesWithoutNoise) {
  std::mt19937 rng(21);
  double worst = 0.0;
  for (int i = 0; i < 500; ++i) {
    const ToolScene s = random_scene(rng);
    const auto m = g::measure_depth<double>(s.image(), s.spacing());
    ASSERT_TRUE(m) << m.error().message;
    worst = std::max(worst, std::abs(m->d0 - s.d0));
    EXPECT_LT(m->spot_line_distance, 1e-6);
    EXPECT_LT(m->led_line_residual, 1e-6);
    EXPECT_GT(m->tau, 1.0);
  }
  EXPECT_LT(worst, 0.05e-3);  // issue: within 0.05 mm; in double it is ~1e-12 m
  EXPECT_LT(worst, 1e-9);
}

TEST(Depth, FloatAgreesWithinAHundredthOfAMillimetre) {
  std::mt19937 rng(22);
  for (int i = 0; i < 200; ++i) {
    const ToolScene s = random_scene(rng);
    const auto im = s.image();
    g::AxisImage<float> f{im.spot.cast<float>(), im.led1.cast<float>(), im.led2.cast<float>(),
                          im.led3.cast<float>()};
    const auto sp = g::LedSpacing<float>::create(float(s.p1p2), float(s.p1p3));
    ASSERT_TRUE(sp);
    const auto m = g::measure_depth<float>(f, *sp);
    ASSERT_TRUE(m) << m.error().message;
    EXPECT_NEAR(m->d0, s.d0, 0.01e-3);
  }
}

TEST(Depth, GradientMatchesNumericalDifferentiation) {
  std::mt19937 rng(23);
  for (int i = 0; i < 50; ++i) {
    const ToolScene s = random_scene(rng);
    const auto im = s.image();
    const auto u = g::depth_uncertainty<double>(im, s.spacing(), 1.0);
    ASSERT_TRUE(u);
    const double h = 1e-4;
    for (int k = 0; k < 8; ++k) {
      g::AxisImage<double> ip = im, im_ = im;
      Vec2<double>* pp[4] = {&ip.spot, &ip.led1, &ip.led2, &ip.led3};
      Vec2<double>* pm[4] = {&im_.spot, &im_.led1, &im_.led2, &im_.led3};
      (*pp[k / 2])(k % 2) += h;
      (*pm[k / 2])(k % 2) -= h;
      const double num =
          (g::measure_depth<double>(ip, s.spacing())->d0 - g::measure_depth<double>(im_, s.spacing())->d0) /
          (2 * h);
      EXPECT_NEAR(u->gradient(k), num, 1e-6 * u->gradient.norm()) << "coordinate " << k;
    }
    // sigma for unit isotropic noise is the gradient's norm.
    EXPECT_NEAR(u->sigma, u->gradient.norm(), 1e-15);
  }
}

g::AxisImage<double> add_noise(const g::AxisImage<double>& im, trocar::Rng& rng, double sigma) {
  g::AxisImage<double> r = im;
  for (Vec2<double>* p : {&r.spot, &r.led1, &r.led2, &r.led3})
    *p += sigma * Vec2<double>(rng.normal(), rng.normal());
  return r;
}

// Normalised errors z = (d0_hat - d0) / sigma_d0 under 0.5 px noise on every point: unit variance.
// The noise comes from Rng (the same stream on every standard library). With n trials the
// mean of z^2 has standard deviation sqrt(2 / n) (chi-square with one degree of freedom per
// trial, to first order); the bound is 3.5 of those (two-sided 5e-4 per scene, 2e-3 over five),
// plus 0.03 for the second-order bias at sigma_d0 <= 0.1 d0. A sigma_d0 wrong by 20 % gives a
// mean of 1/1.44 = 0.69 or 1/0.64 = 1.56: far outside the bound, as checked below.
TEST(Depth, PropagatedSigmaAgreesWithMonteCarlo) {
  std::mt19937 rng(24);
  trocar::Rng noise(24);
  constexpr int n = 4000;
  const double bound = 3.5 * std::sqrt(2.0 / n) + 0.03;
  EXPECT_LT(bound, 0.5 * (1.0 - 1.0 / 1.44));  // the test would catch a 20 % error in sigma
  int scenes = 0;
  while (scenes < 5) {
    const ToolScene s = random_scene(rng, 15.0);
    const auto im = s.image();
    // Default options: the spot tolerance grows with its distance from the LEDs, so the noisy
    // spots far beyond the LEDs are accepted without raising any tolerance.
    const auto u = g::depth_uncertainty<double>(im, s.spacing(), 0.5);
    ASSERT_TRUE(u);
    if (u->sigma > 0.1 * s.d0) continue;  // first order needs sigma well below d0
    ++scenes;
    double sum2 = 0.0;
    for (int t = 0; t < n; ++t) {
      const auto m = g::measure_depth<double>(add_noise(im, noise, 0.5), s.spacing());
      ASSERT_TRUE(m) << m.error().message;
      const double z = (m->d0 - s.d0) / u->sigma;
      sum2 += z * z;
    }
    const double var = sum2 / n;
    EXPECT_NEAR(var, 1.0, bound) << "sigma " << u->sigma;
    // The same data judged with a sigma 20 % too large or too small fails the bound.
    EXPECT_GT(std::abs(var / (1.2 * 1.2) - 1.0), bound);
    EXPECT_GT(std::abs(var / (0.8 * 0.8) - 1.0), bound);
  }
}

TEST(Depth, SeparateSpotAndLedNoise) {
  std::mt19937 rng(25);
  const ToolScene s = random_scene(rng, 15.0);
  const auto im = s.image();
  const auto all = g::depth_uncertainty<double>(im, s.spacing(), 0.5);
  const auto spot_only = g::depth_uncertainty<double>(im, s.spacing(), 0.5, 0.0);
  const auto led_only = g::depth_uncertainty<double>(im, s.spacing(), 0.0, 0.5);
  ASSERT_TRUE(all && spot_only && led_only);
  EXPECT_NEAR(all->sigma * all->sigma,
              spot_only->sigma * spot_only->sigma + led_only->sigma * led_only->sigma, 1e-18);
  EXPECT_NEAR(spot_only->sigma, 0.5 * all->gradient.head<2>().norm(), 1e-15);
}

TEST(Depth, RealTimePathsAllocateNothing) {
  std::mt19937 rng(26);
  const ToolScene s = random_scene(rng);
  const auto im = s.image();
  const auto sp = s.spacing();
  static_assert(noexcept(g::measure_depth<double>(im, sp)));
  static_assert(noexcept(g::depth_uncertainty<double>(im, sp, 0.5)));
  static_assert(noexcept(g::measure_insertion<double>(im.led1, im.led2, im.led3, im.spot, sp)));
  trocar::test::AllocationCounter counter;
  double acc = 0.0;
  for (int i = 0; i < 100; ++i) {
    acc += g::measure_depth<double>(im, sp)->d0;
    acc += g::depth_uncertainty<double>(im, sp, 0.5)->sigma;
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_GT(acc, 0.0);
}

TEST(Depth, BadInputsReturnTheirErrors) {
  std::mt19937 rng(27);
  const ToolScene s = random_scene(rng, 15.0);
  const auto im = s.image();
  const auto sp = s.spacing();
  const Vec2<double> e = (im.led3 - im.led1).normalized(), n(-e.y(), e.x());

  // The spot off the LED line: refused, and the distance is reported when within tolerance.
  // The spot tolerance is max_spot_line_distance scaled by sqrt(1 + 1/3 + t^2 / sum t_i^2).
  const auto m0 = g::measure_depth<double>(im, sp);
  ASSERT_TRUE(m0);
  {
    const double c = im.led1.dot(e) / 3 + im.led2.dot(e) / 3 + im.led3.dot(e) / 3;
    const double t = im.spot.dot(e) - c, t1 = im.led1.dot(e) - c, t2 = im.led2.dot(e) - c,
                 t3 = im.led3.dot(e) - c;
    EXPECT_NEAR(m0->spot_line_tolerance, 4.0 * std::sqrt(4.0 / 3.0 + t * t / (t1 * t1 + t2 * t2 + t3 * t3)),
                1e-9);
  }
  EXPECT_GT(m0->spot_line_tolerance, 4.0 * std::sqrt(4.0 / 3.0));
  auto off = im;
  off.spot += 0.9 * m0->spot_line_tolerance * n;
  const auto m_ok = g::measure_depth<double>(off, sp);
  ASSERT_TRUE(m_ok);
  EXPECT_NEAR(m_ok->spot_line_distance, 0.9 * m0->spot_line_tolerance, 1e-6);
  off.spot += 0.2 * m0->spot_line_tolerance * n;
  EXPECT_EQ(g::measure_depth<double>(off, sp).code(), Errc::kDegenerate);
  // The two tolerances are separate: a tight LED tolerance does not refuse an offset spot, and a
  // tight spot tolerance does not refuse collinear LEDs.
  {
    g::DepthOptions<double> tight_leds;
    tight_leds.max_line_distance = 1e-6;
    auto shifted = im;
    shifted.spot += 3.0 * n;
    EXPECT_TRUE(g::measure_depth<double>(shifted, sp, tight_leds));
    g::DepthOptions<double> tight_spot;
    tight_spot.max_spot_line_distance = 0.5;
    EXPECT_TRUE(g::measure_depth<double>(im, sp, tight_spot));
    EXPECT_EQ(g::measure_depth<double>(shifted, sp, tight_spot).code(), Errc::kDegenerate);
    tight_spot.max_spot_line_distance = -1.0;
    EXPECT_EQ(g::measure_depth<double>(im, sp, tight_spot).code(), Errc::kInvalidArgument);
  }
  // An LED off the line of the others.
  auto bent = im;
  bent.led2 += 12.0 * n;
  EXPECT_EQ(g::measure_depth<double>(bent, sp).code(), Errc::kDegenerate);
  // LEDs out of order: p2 and p3 swapped; p1 and p2 swapped.
  auto swapped = im;
  std::swap(swapped.led2, swapped.led3);
  EXPECT_EQ(g::measure_depth<double>(swapped, sp).code(), Errc::kDegenerate);
  swapped = im;
  std::swap(swapped.led1, swapped.led2);
  EXPECT_EQ(g::measure_depth<double>(swapped, sp).code(), Errc::kDegenerate);
  // The spot between the LEDs, or on the far side of p3.
  auto between = im;
  between.spot = 0.5 * (im.led1 + im.led2);
  EXPECT_EQ(g::measure_depth<double>(between, sp).code(), Errc::kDegenerate);
  between.spot = im.led3 + (im.led3 - im.led2);
  EXPECT_EQ(g::measure_depth<double>(between, sp).code(), Errc::kDegenerate);
  // Coincident points.
  auto coinc = im;
  coinc.spot = im.led1 + 0.1 * e * -1.0;
  EXPECT_EQ(g::measure_depth<double>(coinc, sp).code(), Errc::kDegenerate);
  coinc = im;
  coinc.led2 = im.led1;
  EXPECT_EQ(g::measure_depth<double>(coinc, sp).code(), Errc::kDegenerate);
  coinc.led3 = coinc.led2 = coinc.led1;
  EXPECT_EQ(g::measure_depth<double>(coinc, sp).code(), Errc::kDegenerate);
  // tau = beta: the spot image at the vanishing point of the axis (the image of P at infinity),
  // and tau > beta beyond it.
  const Mat3<double> A = s.camera.A();
  const Vec3<double> dir_cam = s.camera.T_cam_world().linear() * s.axis();
  ASSERT_GT(dir_cam.z(),
            1e-3);  // the axis recedes from the camera: its vanishing point is in the image plane
  {
    const Vec3<double> h = A * dir_cam;
    auto vp = im;
    vp.spot = Vec2<double>(h.x() / h.z(), h.y() / h.z());
    const auto r = g::measure_depth<double>(vp, sp);
    EXPECT_FALSE(r);
    EXPECT_TRUE(r.code() == Errc::kDegenerate || r.code() == Errc::kOutOfRange);
    vp.spot += 5.0 * (vp.spot - im.led1).normalized();
    EXPECT_EQ(g::measure_depth<double>(vp, sp).code(), Errc::kDegenerate);
  }
  EXPECT_EQ(g::depth_from_cross_ratio<double>(sp.beta(), sp).code(), Errc::kDegenerate);
  EXPECT_EQ(g::depth_from_cross_ratio<double>(sp.beta() + 0.1, sp).code(), Errc::kDegenerate);
  EXPECT_EQ(g::depth_from_cross_ratio<double>(0.9, sp).code(), Errc::kDegenerate);
  // Depth beyond max_depth.
  g::DepthOptions<double> tight;
  tight.max_depth = 0.5 * s.d0;
  EXPECT_EQ(g::measure_depth<double>(im, sp, tight).code(), Errc::kOutOfRange);
  // Non-finite input, bad options, bad spacing, bad sigma.
  auto nan = im;
  nan.led2.x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(g::measure_depth<double>(nan, sp).code(), Errc::kNotFinite);
  nan = im;
  nan.spot.y() = std::numeric_limits<double>::infinity();
  EXPECT_EQ(g::measure_depth<double>(nan, sp).code(), Errc::kNotFinite);
  g::DepthOptions<double> bad;
  bad.min_separation = 0.0;
  EXPECT_EQ(g::measure_depth<double>(im, sp, bad).code(), Errc::kInvalidArgument);
  EXPECT_EQ(g::LedSpacing<double>::create(0.02, 0.01).code(), Errc::kInvalidArgument);
  EXPECT_EQ(g::LedSpacing<double>::create(0.0, 0.01).code(), Errc::kInvalidArgument);
  EXPECT_EQ(g::LedSpacing<double>::create(0.01, std::nan("")).code(), Errc::kNotFinite);
  EXPECT_EQ(g::depth_uncertainty<double>(im, sp, -1.0).code(), Errc::kInvalidArgument);
  EXPECT_EQ(g::depth_uncertainty<double>(swapped, sp, 0.5).code(), Errc::kDegenerate);
}

// The image lines of the tool axis over several poses about O_Q meet at o_q; eq. 3-4 then give d2.
TEST(Insertion, FromTheIntersectionOfToolAxisImages) {
  std::mt19937 rng(31);
  double worst = 0.0;
  int done = 0;
  while (done < 100) {
    ToolScene s = random_scene(rng, 8.0);
    std::vector<g::Line2<double>> lines;
    for (const auto& im : pivoted_images(s, rng, 0.03, 10.0, 3, 4)) {
      const Vec2<double> pts[3] = {im.led1, im.led2, im.led3};
      const auto f = g::fit_line<double>(std::span<const Vec2<double>>(pts, 3));
      ASSERT_TRUE(f);
      lines.push_back(f->line);
    }
    const auto im = s.image();
    const Vec2<double> pts[3] = {im.led1, im.led2, im.led3};
    lines.push_back(g::fit_line<double>(std::span<const Vec2<double>>(pts, 3))->line);
    if (lines.size() < 2) continue;
    const auto x = g::intersect_lines<double>(lines);
    if (!x) {
      EXPECT_EQ(x.code(), Errc::kDegenerate);
      continue;
    }
    // Where O_Q is in front of the camera, o_q is its projection.
    const Vec3<double> oq_cam = s.camera.T_cam_world() * s.oq;
    const Vec3<double> h = s.camera.A() * oq_cam;
    EXPECT_LT((x->point - Vec2<double>(h.x() / h.z(), h.y() / h.z())).norm(), 1e-6 * (1.0 + x->point.norm()))
        << "O_Q z = " << oq_cam.z();
    g::DepthOptions<double> opt;
    opt.max_oq_line_distance = 1e-3 * (1.0 + x->point.norm());
    const auto m = g::measure_insertion<double>(im.led1, im.led2, im.led3, x->point, s.spacing(), opt);
    ASSERT_TRUE(m) << m.error().message;
    worst = std::max(worst, std::abs(m->d2 - s.d2()));
    EXPECT_NEAR(*g::insertion_from_cross_ratio<double>(m->mu, s.spacing()), m->d2, 1e-9);
    ++done;
  }
  EXPECT_LT(worst, 0.05e-3);
}

TEST(Insertion, BadInputsReturnTheirErrors) {
  std::mt19937 rng(32);
  const ToolScene s = random_scene(rng, 15.0);
  const auto im = s.image();
  const auto sp = s.spacing();
  const Vec3<double> h = s.camera.A() * (s.camera.T_cam_world() * s.oq);
  const Vec2<double> oq(h.x() / h.z(), h.y() / h.z());
  ASSERT_TRUE((g::measure_insertion<double>(im.led1, im.led2, im.led3, oq, sp)));
  const Vec2<double> e = (im.led3 - im.led1).normalized(), n(-e.y(), e.x());
  EXPECT_EQ((g::measure_insertion<double>(im.led1, im.led2, im.led3, oq + 50.0 * n, sp).code()),
            Errc::kDegenerate);
  EXPECT_EQ((g::measure_insertion<double>(im.led1, im.led2, im.led3, im.led3, sp).code()), Errc::kDegenerate);
  EXPECT_EQ((g::measure_insertion<double>(im.led1, im.led3, im.led2, oq, sp).code()), Errc::kDegenerate);
  EXPECT_EQ(
      (g::measure_insertion<double>(im.led1, im.led2, im.led3, Vec2<double>(std::nan(""), 0.0), sp).code()),
      Errc::kNotFinite);
  // o_q on the organ side of p1 gives no positive d2.
  EXPECT_EQ((g::measure_insertion<double>(im.led1, im.led2, im.led3, im.spot, sp).code()), Errc::kDegenerate);
}

// o_q must be the image of a point beyond P3 on the tool (d2 > |P1P3|). Before this was
// checked, an o_q between p2 and p3 or between p1 and p2 gave a plausible d2 below |P1P3|.
TEST(Insertion, OqMustBeBeyondP3OrTheImageOfAPointBehindTheCamera) {
  const Mat3<double> A = trocar::sim::pal_intrinsics<double>(1.0).A();
  const auto sp = *g::LedSpacing<double>::create(0.01, 0.02);
  auto project = [&A](const Vec3<double>& X) {
    const Vec3<double> h = A * X;  // valid for X behind the camera too (z < 0)
    return Vec2<double>(h.x() / h.z(), h.y() / h.z());
  };
  // Camera frame; the axis from P1 towards O_Q comes towards the camera and crosses its
  // principal plane (z = 0) at 0.05 / 0.95 ~ 53 mm from P1.
  const Vec3<double> p1(0.01, 0.004, 0.05);
  const Vec3<double> u = Vec3<double>(0.3, 0.1, -0.95).normalized();
  const double k = 0.05 / -u.z();  // distance from P1 to the principal plane
  ASSERT_GT(k, 0.02 + 0.01);
  const Vec2<double> i1 = project(p1), i2 = project(p1 + 0.01 * u), i3 = project(p1 + 0.02 * u);
  g::DepthOptions<double> opt;
  opt.max_oq_line_distance = 1e-6;
  // O_Q in front of the camera, beyond P3: o_q beyond p3.
  for (double d2 : {0.021, 0.03, 0.045}) {
    const auto m = g::measure_insertion<double>(i1, i2, i3, project(p1 + d2 * u), sp, opt);
    ASSERT_TRUE(m) << d2 << ": " << m.error().message;
    EXPECT_NEAR(m->d2, d2, 1e-9);
    EXPECT_FALSE(m->behind_camera);
  }
  // O_Q behind the camera: its image wraps round to the spot side of p1, and d2 is still right.
  for (double d2 : {k + 0.01, 0.1, 0.3}) {
    const Vec2<double> oq = project(p1 + d2 * u);
    ASSERT_LT((oq - i1).dot(i3 - i1), 0.0);  // indeed on the far side of p1
    const auto m = g::measure_insertion<double>(i1, i2, i3, oq, sp, opt);
    ASSERT_TRUE(m) << d2 << ": " << m.error().message;
    EXPECT_NEAR(m->d2, d2, 1e-9);
    EXPECT_TRUE(m->behind_camera);
  }
  // Impossible: o_q between p2 and p3, between p1 and p2, or between p1 and the vanishing point
  // of the axis, which here lies on the spot side (the images of points on the organ side of P1,
  // d2 < 0; past the vanishing point, away from p1, is the behind-the-camera arc above).
  const Vec2<double> vp = project(u);
  for (const Vec2<double>& oq :
       {Vec2<double>(0.5 * (i2 + i3)), Vec2<double>(0.9 * i3 + 0.1 * i2), Vec2<double>(0.5 * (i1 + i2)),
        Vec2<double>(0.99 * i1 + 0.01 * i2), Vec2<double>(0.5 * (vp + i1)), project(p1 - 0.01 * u)}) {
    const auto m = g::measure_insertion<double>(i1, i2, i3, oq, sp, opt);
    EXPECT_EQ(m.code(), Errc::kDegenerate)
        << oq.transpose() << (m ? " gave d2 = " + std::to_string(m->d2) : "");
  }
  // The same with the axis receding from the camera (no wrap possible): on the spot side of p1
  // there is no d2 > |P1P3|.
  const Vec3<double> w = Vec3<double>(0.3, 0.1, 0.95).normalized();
  const Vec2<double> j1 = project(p1), j2 = project(p1 + 0.01 * w), j3 = project(p1 + 0.02 * w);
  const auto far = g::measure_insertion<double>(j1, j2, j3, project(p1 + 0.2 * w), sp, opt);
  ASSERT_TRUE(far) << far.error().message;
  EXPECT_NEAR(far->d2, 0.2, 1e-9);
  EXPECT_FALSE(far->behind_camera);
  EXPECT_EQ((g::measure_insertion<double>(j1, j2, j3, Vec2<double>(j1 + 2.0 * (j1 - j2)), sp, opt).code()),
            Errc::kDegenerate);
  EXPECT_EQ((g::measure_insertion<double>(j1, j2, j3, Vec2<double>(0.5 * (j2 + j3)), sp, opt).code()),
            Errc::kDegenerate);
  // Here the vanishing point lies beyond p3: past it (away from p3) there is no valid o_q.
  const Vec2<double> vw = project(w);
  ASSERT_GT((vw - j3).dot(j3 - j1), 0.0);
  EXPECT_EQ((g::measure_insertion<double>(j1, j2, j3, Vec2<double>(vw + 0.5 * (vw - j3)), sp, opt).code()),
            Errc::kDegenerate);
  EXPECT_TRUE((g::measure_insertion<double>(j1, j2, j3, Vec2<double>(0.5 * (vw + j3)), sp, opt)));
}

TEST(Sensitivity, FigureEightSlopeMatchesMonteCarloAndGrowsWithDistances) {
  const Mat3<double> A = trocar::sim::pal_intrinsics<double>(1.0).A();
  const auto sp = *g::LedSpacing<double>::create(0.01, 0.02);
  g::SensitivityConfig<double> c;
  c.angle = 1.0;
  c.d0 = 0.03;
  c.camera_distance = 0.08;
  const auto slope = g::depth_sensitivity<double>(A, c, sp);
  ASSERT_TRUE(slope);
  const auto sc = g::make_sensitivity_scene<double>(A, c, sp);
  ASSERT_TRUE(sc);
  EXPECT_NEAR(g::measure_depth<double>(sc->image, sp)->d0, c.d0, 1e-12);
  // Monte Carlo standard deviation at sigma_p = 0.3 px.
  std::mt19937 rng(41);
  g::DepthOptions<double> opt;  // defaults: the spot tolerance scales with its distance
  double s1 = 0, s2 = 0;
  const int n = 4000;
  for (int i = 0; i < n; ++i) {
    const auto m = g::measure_depth<double>(add_noise(sc->image, rng, 0.3), sp, opt);
    ASSERT_TRUE(m);
    s1 += m->d0 - c.d0;
    s2 += (m->d0 - c.d0) * (m->d0 - c.d0);
  }
  const double sd = std::sqrt(s2 / n - (s1 / n) * (s1 / n));
  EXPECT_NEAR(sd / (*slope * 0.3), 1.0, 0.07);
  // Fig. 8: proportional to dC and growing with d0.
  auto far = c;
  far.camera_distance = 0.12;
  EXPECT_GT(*g::depth_sensitivity<double>(A, far, sp), *slope);
  auto deep = c;
  deep.d0 = 0.05;
  EXPECT_GT(*g::depth_sensitivity<double>(A, deep, sp), *slope);
  // The curve is linear in sigma_p.
  const double sig[3] = {0.0, 0.5, 1.0};
  double out[3];
  ASSERT_TRUE((g::depth_sigma_curve<double>(A, c, sp, std::span<const double>(sig), std::span<double>(out))));
  EXPECT_EQ(out[0], 0.0);
  EXPECT_NEAR(out[2], *slope, 1e-15);
  EXPECT_NEAR(out[1], 0.5 * *slope, 1e-15);
  // Bad configurations.
  auto behind = c;
  behind.angle = 0.0;
  behind.camera_distance = 0.02;
  EXPECT_EQ(g::depth_sensitivity<double>(A, behind, sp).code(), trocar::Errc::kNotVisible);
  auto along = c;
  along.angle = 0.0;  // tool along the optical axis: all points project to one pixel
  EXPECT_EQ(g::depth_sensitivity<double>(A, along, sp).code(), trocar::Errc::kDegenerate);
  auto neg = c;
  neg.d0 = -0.01;
  EXPECT_EQ(g::depth_sensitivity<double>(A, neg, sp).code(), trocar::Errc::kInvalidArgument);
  // A bad sigma anywhere in the input is found before anything is written.
  const double bad_sig[3] = {0.5, 1.0, -0.5};
  double kept[3] = {-7.0, -7.0, -7.0};
  EXPECT_EQ((g::depth_sigma_curve<double>(A, c, sp, std::span<const double>(bad_sig), std::span<double>(kept))
                 .code()),
            trocar::Errc::kInvalidArgument);
  EXPECT_EQ(kept[0], -7.0);
  EXPECT_EQ(kept[1], -7.0);
  EXPECT_EQ(kept[2], -7.0);
  const double nan_sig[2] = {0.5, std::nan("")};
  EXPECT_EQ(
      (g::depth_sigma_curve<double>(A, c, sp, std::span<const double>(nan_sig), std::span<double>(kept, 2))
           .code()),
      trocar::Errc::kInvalidArgument);
  EXPECT_EQ(kept[0], -7.0);
  double short_out[2];
  EXPECT_EQ(
      (g::depth_sigma_curve<double>(A, c, sp, std::span<const double>(sig), std::span<double>(short_out))
           .code()),
      trocar::Errc::kInvalidArgument);
}

// Krupa 2003 Fig. 8 (depth noise against pixel noise): the range docs/geometry.md claims, on the
// example's grid (PAL camera, fx = 703 px, LEDs at 10 and 20 mm; neither is given in the paper):
// 45-90 degrees, d0 10-50 mm, dC 50-150 mm. Each bound fails if the slope is off by a factor 1.2.
TEST(Sensitivity, FigureEightRangeOverTheExampleGrid) {
  const Mat3<double> A = trocar::sim::pal_intrinsics<double>(1.0).A();
  const auto sp = *g::LedSpacing<double>::create(0.01, 0.02);
  const double angles[] = {45, 60, 75, 90}, d0s[] = {10, 20, 30, 40, 50}, dcs[] = {50, 75, 100, 125, 150};
  double lo = 1e9, hi = 0.0;
  int in_paper = 0, near = 0, dc_steps = 0, dc_growing = 0;
  for (const double a : angles)
    for (const double d0 : d0s) {
      double prev = 0.0;
      for (const double dc : dcs) {
        g::SensitivityConfig<double> c;
        c.angle = a * std::numbers::pi / 180.0;
        c.d0 = 1e-3 * d0;
        c.camera_distance = 1e-3 * dc;
        const auto s = g::depth_sensitivity<double>(A, c, sp);
        ASSERT_TRUE(s) << a << " " << d0 << " " << dc << ": " << s.error().message;
        const double mm = 1e3 * *s;  // mm per px
        lo = std::min(lo, mm);
        hi = std::max(hi, mm);
        if (dc <= 100 && d0 <= 30) {
          ++near;
          in_paper += mm >= 0.4 && mm <= 3.0;
        }
        if (prev > 0.0) {
          ++dc_steps;
          dc_growing += mm > prev;
        }
        prev = mm;
      }
    }
  std::printf(
      "Fig. 8 grid: s_sigma %.3f - %.2f mm/px, %d of %d near configurations in 0.4-3 mm/px, grows with dC in "
      "%d "
      "of %d steps\n",
      lo, hi, in_paper, near, dc_growing, dc_steps);
  EXPECT_GT(lo, 0.22 / 1.2);
  EXPECT_LT(lo, 0.22 * 1.2);
  EXPECT_GT(hi, 9.3 / 1.2);
  EXPECT_LT(hi, 9.3 * 1.2);
  EXPECT_EQ(near, 36);
  EXPECT_GE(in_paper, 32);
  EXPECT_EQ(dc_growing, dc_steps);
  // The paper's typical case: sigma_p = 0.5 px gives sigma_d0 of about 1 mm.
  g::SensitivityConfig<double> typical;
  typical.angle = 60.0 * std::numbers::pi / 180.0;
  typical.d0 = 0.03;
  typical.camera_distance = 0.1;
  const auto st = g::depth_sensitivity<double>(A, typical, sp);
  ASSERT_TRUE(st);
  EXPECT_NEAR(1e3 * 0.5 * *st, 1.0, 0.1);
}

}  // namespace

namespace {

// o_q from noisy axis images at four poses: its reported covariance explains the errors
// (mean squared Mahalanobis distance 2 for a 2-D point), and d2 follows from it.
TEST(IncisionImage, CovarianceExplainsTheNoiseAndGivesD2) {
  std::mt19937 rng(61);
  int scenes = 0;
  while (scenes < 3) {
    ToolScene s = random_scene(rng, 15.0);
    const std::vector<g::AxisImage<double>> clean = pivoted_images(s, rng, 0.04, 20.0, 4, 20);
    const Vec3<double> h = s.camera.A() * (s.camera.T_cam_world() * s.oq);
    const Vec2<double> truth(h.x() / h.z(), h.y() / h.z());
    if (clean.size() < 4 || !g::estimate_incision_image<double>(clean, 0.5)) continue;
    const auto exact = g::estimate_incision_image<double>(clean, 0.5);
    EXPECT_LT((exact->point - truth).norm(), 1e-6 * (1.0 + truth.norm()));
    if (exact->covariance.trace() > 1e4) continue;  // o_q too ill-determined for a first-order check
    ++scenes;
    double m2 = 0.0;
    const int trials = 1000;
    for (int t = 0; t < trials; ++t) {
      std::vector<g::AxisImage<double>> noisy;
      for (const auto& im : clean) noisy.push_back(add_noise(im, rng, 0.5));
      const auto r = g::estimate_incision_image<double>(noisy, 0.5);
      ASSERT_TRUE(r) << r.error().message;
      const Vec2<double> e = r->point - truth;
      m2 += e.dot(r->covariance.inverse() * e);
    }
    EXPECT_NEAR(m2 / trials, 2.0, 0.3) << "covariance\n" << exact->covariance;
    // d2 from the exact o_q.
    const auto im = s.image();
    g::DepthOptions<double> opt;
    opt.max_oq_line_distance = 1e-3 * (1.0 + truth.norm());
    const auto d2 = g::measure_insertion<double>(im.led1, im.led2, im.led3, exact->point, s.spacing(), opt);
    ASSERT_TRUE(d2) << d2.error().message;
    EXPECT_NEAR(d2->d2, s.d2(), 0.05e-3);
  }
  // Errors.
  std::vector<g::AxisImage<double>> one(1);
  {
    const std::vector<g::LineFit<double>> no_fits(1);
    EXPECT_EQ(g::estimate_incision_image<double>(std::span<const g::LineFit<double>>(no_fits), 0.5).code(),
              Errc::kInsufficientData);
  }
  EXPECT_EQ(g::estimate_incision_image<double>(one, 0.5).code(), Errc::kInsufficientData);
  const ToolScene s = random_scene(rng);
  std::vector<g::AxisImage<double>> same = {s.image(), s.image()};
  EXPECT_EQ(g::estimate_incision_image<double>(same, 0.5).code(), Errc::kDegenerate);
  EXPECT_EQ(g::estimate_incision_image<double>(same, 0.0).code(), Errc::kInvalidArgument);
}

}  // namespace

namespace {

// Each pose's line is fitted once: the LineFit overload on fits made by the caller gives the same
// result bit for bit, and so does the refitting path beyond kIncisionFitStack poses.
TEST(IncisionImage, FitsOnceAndAgreesWithCallerFitsForAnyNumberOfPoses) {
  std::mt19937 rng(62);
  trocar::Rng noise(62);
  ToolScene s = random_scene(rng, 15.0);
  std::vector<g::AxisImage<double>> poses;
  for (const auto& im : pivoted_images(s, rng, 0.04, 20.0, g::kIncisionFitStack + 8))
    poses.push_back(add_noise(im, noise, 0.5));
  for (std::size_t count : {std::size_t(4), g::kIncisionFitStack, g::kIncisionFitStack + 8}) {
    const std::span<const g::AxisImage<double>> some(poses.data(), count);
    std::vector<g::LineFit<double>> fits;
    for (const auto& im : some) {
      const Vec2<double> pts[4] = {im.led1, im.led2, im.led3, im.spot};
      fits.push_back(*g::fit_line<double>(std::span<const Vec2<double>>(pts, 4)));
    }
    const auto a = g::estimate_incision_image<double>(some, 0.5);
    const auto b = g::estimate_incision_image<double>(std::span<const g::LineFit<double>>(fits), 0.5);
    ASSERT_TRUE(a && b) << count;
    EXPECT_EQ(a->point, b->point) << count;
    EXPECT_EQ(a->covariance, b->covariance) << count;
    EXPECT_EQ(a->chi2, b->chi2) << count;
    EXPECT_EQ(a->count, count);
    // chi2 is that of the weighted lines at the result: about one per line beyond the two
    // unknowns (a loose check: 0.5 px noise, first order).
    EXPECT_LT(a->chi2, 3.0 * double(count)) << count;
  }
  trocar::test::AllocationCounter counter;
  const auto r = g::estimate_incision_image<double>(std::span<const g::AxisImage<double>>(poses), 0.5);
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_TRUE(r);
}

// Every entry point also works in float, to float accuracy.
TEST(FloatPaths, InsertionIncisionImageAndUncertainty) {
  std::mt19937 rng(71);
  auto to_f = [](const g::AxisImage<double>& im) {
    return g::AxisImage<float>{im.spot.cast<float>(), im.led1.cast<float>(), im.led2.cast<float>(),
                               im.led3.cast<float>()};
  };
  ToolScene s = random_scene(rng, 15.0);
  const auto spf = *g::LedSpacing<float>::create(float(s.p1p2), float(s.p1p3));
  std::vector<g::AxisImage<float>> poses = {to_f(s.image())};
  for (const auto& im : pivoted_images(s, rng, 0.04, 20.0, 2)) poses.push_back(to_f(im));
  const auto oq = g::estimate_incision_image<float>(poses, 0.5f);
  ASSERT_TRUE(oq) << oq.error().message;
  const auto im = poses[0];
  g::DepthOptions<float> opt;
  opt.max_oq_line_distance = 1.0f;
  const auto d2 = g::measure_insertion<float>(im.led1, im.led2, im.led3, oq->point, spf, opt);
  ASSERT_TRUE(d2) << d2.error().message;
  EXPECT_NEAR(d2->d2, s.d2(), 0.5e-3);
  const auto uf = g::depth_uncertainty<float>(im, spf, 0.5f);
  const auto ud = g::depth_uncertainty<double>(s.image(), s.spacing(), 0.5);
  ASSERT_TRUE(uf && ud);
  EXPECT_NEAR(uf->sigma / ud->sigma, 1.0, 1e-3);
}

}  // namespace
