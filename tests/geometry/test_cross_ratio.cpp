#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <trocar/geometry/cross_ratio.hpp>
#include <trocar/geometry/line.hpp>
#include <vector>

#include "alloc_counter.hpp"
#include "scene.hpp"

namespace {

using trocar::Errc;
using trocar::Mat3;
using trocar::Vec2;
using trocar::Vec3;
namespace g = trocar::geometry;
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

// Normalised errors (d0_hat - d0) / sigma_d0 under 0.5 px noise on every point: unit variance.
TEST(Depth, PropagatedSigmaAgreesWithMonteCarlo) {
  std::mt19937 rng(24);
  g::DepthOptions<double> opt;
  opt.max_line_distance =
      10.0;  // the spot lies beyond the LEDs: its offset from their line has sigma > 0.5 px
  int scenes = 0;
  while (scenes < 5) {
    const ToolScene s = random_scene(rng, 15.0);
    const auto im = s.image();
    const auto u = g::depth_uncertainty<double>(im, s.spacing(), 0.5, opt);
    ASSERT_TRUE(u);
    if (u->sigma > 0.1 * s.d0) continue;  // first order needs sigma well below d0
    ++scenes;
    double sum2 = 0.0;
    int n = 0;
    for (int t = 0; t < 1000; ++t) {
      const auto m = g::measure_depth<double>(add_noise(im, rng, 0.5), s.spacing(), opt);
      ASSERT_TRUE(m) << m.error().message;
      const double z = (m->d0 - s.d0) / u->sigma;
      sum2 += z * z;
      ++n;
    }
    const double var = sum2 / n;
    EXPECT_GT(var, 0.9) << "sigma " << u->sigma;
    EXPECT_LT(var, 1.1) << "sigma " << u->sigma;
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
  auto off = im;
  off.spot += 3.0 * n;
  const auto m_ok = g::measure_depth<double>(off, sp);
  ASSERT_TRUE(m_ok);
  EXPECT_NEAR(m_ok->spot_line_distance, 3.0, 1e-6);
  off.spot += 2.0 * n;
  EXPECT_EQ(g::measure_depth<double>(off, sp).code(), Errc::kDegenerate);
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
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  double worst = 0.0;
  int done = 0;
  while (done < 100) {
    ToolScene s = random_scene(rng, 8.0);
    std::vector<g::Line2<double>> lines;
    ToolScene moved = s;
    for (int k = 0; k < 4 && lines.size() < 3; ++k) {
      moved.aim(Vec3<double>(0.03 * u(rng), 0.03 * u(rng), 0.0));
      if (!moved.visible()) continue;
      const auto im = moved.image();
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
  g::DepthOptions<double> opt;
  opt.max_line_distance = 10.0;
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
  double short_out[2];
  EXPECT_EQ(
      (g::depth_sigma_curve<double>(A, c, sp, std::span<const double>(sig), std::span<double>(short_out))
           .code()),
      trocar::Errc::kInvalidArgument);
}

}  // namespace

namespace {

// o_q from noisy axis images at four poses: its reported covariance explains the errors
// (mean squared Mahalanobis distance 2 for a 2-D point), and d2 follows from it.
TEST(IncisionImage, CovarianceExplainsTheNoiseAndGivesD2) {
  std::mt19937 rng(61);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int scenes = 0;
  while (scenes < 3) {
    ToolScene s = random_scene(rng, 15.0);
    std::vector<g::AxisImage<double>> clean;
    ToolScene moved = s;
    for (int k = 0; k < 20 && clean.size() < 4; ++k) {
      moved.aim(Vec3<double>(0.04 * u(rng), 0.04 * u(rng), 0.0));
      if (moved.visible(20.0)) clean.push_back(moved.image());
    }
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
  EXPECT_EQ(g::estimate_incision_image<double>(one, 0.5).code(), Errc::kInsufficientData);
  const ToolScene s = random_scene(rng);
  std::vector<g::AxisImage<double>> same = {s.image(), s.image()};
  EXPECT_EQ(g::estimate_incision_image<double>(same, 0.5).code(), Errc::kDegenerate);
  EXPECT_EQ(g::estimate_incision_image<double>(same, 0.0).code(), Errc::kInvalidArgument);
}

}  // namespace

namespace {

// Every entry point also works in float, to float accuracy.
TEST(FloatPaths, InsertionIncisionImageAndUncertainty) {
  std::mt19937 rng(71);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  auto to_f = [](const g::AxisImage<double>& im) {
    return g::AxisImage<float>{im.spot.cast<float>(), im.led1.cast<float>(), im.led2.cast<float>(),
                               im.led3.cast<float>()};
  };
  ToolScene s = random_scene(rng, 15.0);
  const auto spf = *g::LedSpacing<float>::create(float(s.p1p2), float(s.p1p3));
  std::vector<g::AxisImage<float>> poses = {to_f(s.image())};
  ToolScene moved = s;
  while (poses.size() < 3) {
    moved.aim(Vec3<double>(0.04 * u(rng), 0.04 * u(rng), 0.0));
    if (moved.visible(20.0)) poses.push_back(to_f(moved.image()));
  }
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
