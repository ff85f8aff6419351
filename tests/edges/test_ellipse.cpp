#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <cstdio>
#include <limits>
#include <numbers>
#include <opencv2/imgproc.hpp>
#include <random>
#include <string_view>
#include <trocar/geometry/ellipse.hpp>
#include <vector>

#include "alloc_counter.hpp"
#include "render.hpp"

#ifndef TROCAR_EDGES_TRIALS
#define TROCAR_EDGES_TRIALS 500
#endif

namespace {

using trocar::Errc;
using trocar::Vec2;
using trocar::geometry::Ellipse;
using trocar::geometry::EllipseFitOptions;
using trocar::geometry::EllipseMethod;
using trocar::geometry::fit_ellipse;
using trocar::geometry::fit_ellipse_direct;
using trocar::geometry::fit_ellipse_geometric;
namespace tt = trocar::test;

constexpr int kTrials = TROCAR_EDGES_TRIALS;

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// The angle difference of two axes (modulo pi).
double axis_angle_error(double a, double b) {
  const double d = std::remainder(a - b, std::numbers::pi);
  return std::abs(d);
}

// Kanatani-Cramer-Rao bound of the centre: sigma^2 (J^T J)^-1 with J the Jacobian of the
// orthogonal distances of the true points w.r.t. (cx, cy, a, b, angle), derived here from the
// parametric form x(t) = c + R (a cos t, b sin t) and the unit normal at x(t).
Eigen::Matrix2d kcr_center(const Ellipse<double>& e, const std::vector<double>& ts, double sigma) {
  Eigen::Matrix<double, 5, 5> fisher = Eigen::Matrix<double, 5, 5>::Zero();
  const double c = std::cos(e.angle), s = std::sin(e.angle);
  Eigen::Matrix2d r;
  r << c, -s, s, c;
  Eigen::Matrix2d dr;
  dr << -s, -c, c, -s;
  for (const double t : ts) {
    const Eigen::Vector2d n = (r * Eigen::Vector2d(std::cos(t) / e.a, std::sin(t) / e.b)).normalized();
    Eigen::Matrix<double, 2, 5> dx;
    dx.block<2, 2>(0, 0).setIdentity();
    dx.col(2) = r * Eigen::Vector2d(std::cos(t), 0.0);
    dx.col(3) = r * Eigen::Vector2d(0.0, std::sin(t));
    dx.col(4) = dr * Eigen::Vector2d(e.a * std::cos(t), e.b * std::sin(t));
    const Eigen::Matrix<double, 1, 5> row = n.transpose() * dx;
    fisher += row.transpose() * row;
  }
  const Eigen::Matrix<double, 5, 5> cov = sigma * sigma * fisher.fullPivLu().inverse();
  return cov.topLeftCorner<2, 2>();
}

std::vector<cv::Point2f> to_cv(const std::vector<Vec2<double>>& p) {
  std::vector<cv::Point2f> out;
  for (const auto& q : p) out.emplace_back(static_cast<float>(q.x()), static_cast<float>(q.y()));
  return out;
}

double cv_center_error(const cv::RotatedRect& r, const Ellipse<double>& truth) {
  const double e = std::hypot(r.center.x - truth.center.x(), r.center.y - truth.center.y());
  return std::isfinite(e) ? e : 1e300;
}

TEST(EllipseFit, NoiseFreeArcsOfTwentyDegreesOrMoreAreExact) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> start(0.0, 2 * std::numbers::pi);
  for (const double arc : {20.0, 30.0, 45.0, 90.0, 180.0, 270.0, 360.0}) {
    double worst = 0.0;
    for (int trial = 0; trial < 60; ++trial) {
      const Ellipse<double> truth = tt::random_ellipse(rng);
      const auto pts = tt::arc_points(truth, arc, 30, start(rng), 0.0, rng);
      auto fit = fit_ellipse<double>(pts);
      ASSERT_TRUE(fit) << "arc " << arc << ": " << fit.error().message;
      worst = std::max({worst, (fit->center - truth.center).norm(), std::abs(fit->a - truth.a),
                        std::abs(fit->b - truth.b)});
      if (truth.a - truth.b > 0.5) {
        EXPECT_LT(axis_angle_error(fit->angle, truth.angle), 1e-7);
      }
      EXPECT_LT(fit->rms_residual, 1e-9);
    }
    EXPECT_LT(worst, 1e-6) << "arc " << arc;
  }
}

TEST(EllipseFit, DirectFitIsExactOnNoiseFreeFullArcsAndMatchesOpenCV) {
  std::mt19937 rng(12);
  for (int trial = 0; trial < 50; ++trial) {
    const Ellipse<double> truth = tt::random_ellipse(rng);
    const auto pts = tt::arc_points(truth, 360.0, 40, 0.3, 0.0, rng);
    auto fit = fit_ellipse_direct<double>(pts);
    ASSERT_TRUE(fit);
    EXPECT_LT((fit->center - truth.center).norm(), 1e-8);
    EXPECT_NEAR(fit->a, truth.a, 1e-8);
    EXPECT_NEAR(fit->b, truth.b, 1e-8);
    // Cross-check: OpenCV's direct fit agrees to within its own (float, unnormalised) accuracy,
    // which is much coarser: it misses noise-free ellipses by up to a few tenths of a pixel.
    const cv::RotatedRect r = cv::fitEllipseDirect(to_cv(pts));
    EXPECT_LT(cv_center_error(r, truth), 0.5);
    EXPECT_NEAR(std::max(r.size.width, r.size.height) / 2.0, fit->a, 0.5);
    // The conic is consistent with the parameters: every point satisfies it.
    for (const auto& p : pts) {
      const auto& k = fit->conic;
      const double v = k[0] * p.x() * p.x() + k[1] * p.x() * p.y() + k[2] * p.y() * p.y() + k[3] * p.x() +
                       k[4] * p.y() + k[5];
      const double g =
          std::hypot(2 * k[0] * p.x() + k[1] * p.y() + k[3], k[1] * p.x() + 2 * k[2] * p.y() + k[4]);
      EXPECT_LT(std::abs(v) / g, 1e-8);
    }
  }
}

struct Stats {
  double kcr_ratio;  // sqrt(mean(err^2 / tr KCR))
  double med_geo, med_direct, med_cv, med_ams, med_cvdirect;
  int errors;        // estimator failures (any error with the gate off)
  int undetermined;  // trials the default options report as not determined
  double covered;    // fraction of fits whose covariance covers the truth (99.9 % region)
};

Stats run_setting(double arc, double sigma, int n_points, int trials, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> start(0.0, 2 * std::numbers::pi);
  std::vector<double> geo, direct, cvf, ams, cvd;
  double ratio_sum = 0.0;
  int errors = 0, undetermined = 0, covered = 0;
  std::vector<double> ts;
  for (int trial = 0; trial < trials; ++trial) {
    const Ellipse<double> truth = tt::random_ellipse(rng);
    const auto pts = tt::arc_points(truth, arc, n_points, start(rng), sigma, rng, &ts);
    // The estimator itself, with the "not determined" gate off, so that every trial counts.
    EllipseFitOptions<double> ungated;
    ungated.max_center_sigma_ratio = std::numeric_limits<double>::infinity();
    ungated.max_axis_to_spread = std::numeric_limits<double>::infinity();
    ungated.min_arc_degrees = 0.0;
    ungated.min_minor_to_noise = 0.0;
    ungated.min_turning_degrees = 0.0;
    ungated.profile_max_arc_degrees = 0.0;
    auto fit = fit_ellipse<double>(pts, ungated);
    if (!fit) {
      ++errors;
      continue;
    }
    const double e = (fit->center - truth.center).norm();
    geo.push_back(e);
    // The bound is compared on the fits the default options accept as determined: where the
    // centre is uncertain by more than half an axis the first-order bound does not apply.
    if (fit_ellipse<double>(pts).has_value()) {
      const Eigen::Vector2d dc = fit->center - truth.center;
      covered += dc.dot(fit->covariance.topLeftCorner<2, 2>().ldlt().solve(dc)) < 13.8;
      ratio_sum += e * e / kcr_center(truth, ts, sigma).trace();
    } else {
      ++undetermined;
    }
    auto d = fit_ellipse_direct<double>(pts, {}, false);
    direct.push_back(d ? (d->center - truth.center).norm() : 1e300);
    const auto cvp = to_cv(pts);
    cvf.push_back(cv_center_error(cv::fitEllipse(cvp), truth));
    ams.push_back(cv_center_error(cv::fitEllipseAMS(cvp), truth));
    cvd.push_back(cv_center_error(cv::fitEllipseDirect(cvp), truth));
  }
  const double ok_trials = std::max<double>(1.0, double(geo.size()) - undetermined);
  return {std::sqrt(ratio_sum / ok_trials),
          median(geo),
          median(direct),
          median(cvf),
          median(ams),
          median(cvd),
          errors,
          undetermined,
          double(covered) / ok_trials};
}

TEST(EllipseFit, GeometricFitReachesTheKcrBoundAndBeatsOpenCV) {
  std::printf(
      "| arc | sigma px | err/KCR | median geometric | median direct | fitEllipse | AMS | Direct (cv) | "
      "covered | not determined |\n");
  std::uint32_t seed = 100;
  for (const double arc : {360.0, 180.0}) {
    for (const double sigma : {0.1, 0.5, 1.0}) {
      const Stats s = run_setting(arc, sigma, 50, kTrials, seed++);
      std::printf("| %.0f | %.1f | %.3f | %.4f | %.4f | %.4f | %.4f | %.4f | %.3f | %d |\n", arc, sigma,
                  s.kcr_ratio, s.med_geo, s.med_direct, s.med_cv, s.med_ams, s.med_cvdirect, s.covered,
                  s.undetermined);
      EXPECT_EQ(s.errors, 0) << "arc " << arc << " sigma " << sigma;
      // Full arcs are always determined; on half arcs some are not: elongated ellipses cut across
      // the minor axis (the centre's profile-likelihood sigma exceeds half the major axis, or the
      // points turn by less than min_turning_degrees about their circle and a circle fits them).
      // Measured 1 and 9 of 500 at 0.5 and 1 px without the profile check, 7 and 66 with it, 21 and
      // 86 with the medial rule too (thin half ellipses whose noise reaches across them).
      EXPECT_LE(s.undetermined, arc >= 360.0 ? 0 : (sigma >= 1.0 ? kTrials / 5 : kTrials / 20))
          << "arc " << arc << " sigma " << sigma;
      EXPECT_GT(s.covered, 0.95) << "arc " << arc << " sigma " << sigma;
      if (kTrials >= 300) {  // the 10 % window needs enough trials to be a fair test
        EXPECT_GT(s.kcr_ratio, 0.9) << "arc " << arc << " sigma " << sigma;
        EXPECT_LT(s.kcr_ratio, 1.1) << "arc " << arc << " sigma " << sigma;
      }
      EXPECT_LE(s.med_geo, std::min({s.med_cv, s.med_ams, s.med_cvdirect}))
          << "arc " << arc << " sigma " << sigma;
    }
  }
}

}  // namespace

namespace {

TEST(EllipseFit, ShortNoisyArcsNeverReturnAbsurdEllipsesSilently) {
  std::printf(
      "| arc | sigma px | errors (not determined) | |err| > 3a: geometric | fitEllipse | AMS | Direct (cv) | "
      "covered (Mahalanobis^2 < 13.8) |\n");
  std::mt19937 rng(300);
  std::uniform_real_distribution<double> start(0.0, 2 * std::numbers::pi);
  for (const double arc : {90.0, 45.0}) {
    for (const double sigma : {0.5, 1.0}) {
      int errors = 0, absurd = 0, absurd_cv = 0, absurd_ams = 0, absurd_cvd = 0, covered = 0, ok = 0;
      for (int trial = 0; trial < kTrials; ++trial) {
        const Ellipse<double> truth = tt::random_ellipse(rng);
        const auto pts = tt::arc_points(truth, arc, 50, start(rng), sigma, rng);
        const auto cvp = to_cv(pts);
        absurd_cv += cv_center_error(cv::fitEllipse(cvp), truth) > 3 * truth.a;
        absurd_ams += cv_center_error(cv::fitEllipseAMS(cvp), truth) > 3 * truth.a;
        absurd_cvd += cv_center_error(cv::fitEllipseDirect(cvp), truth) > 3 * truth.a;
        auto fit = fit_ellipse<double>(pts);
        if (!fit) {
          EXPECT_TRUE(fit.code() == Errc::kInsufficientData || fit.code() == Errc::kDegenerate)
              << fit.error().message;
          ++errors;
          continue;
        }
        ++ok;
        const Eigen::Vector2d d = fit->center - truth.center;
        const double m2 = d.dot(fit->covariance.topLeftCorner<2, 2>().ldlt().solve(d));
        covered += m2 < 13.8;  // chi^2, 2 dof, 99.9 %
        // A returned ellipse far from the truth must say so through its covariance.
        if (d.norm() > 3 * truth.a) {
          ++absurd;
          EXPECT_GT(3 * fit->center_sigma(), d.norm()) << "absurd ellipse with a confident covariance";
        }
      }
      std::printf("| %.0f | %.1f | %d / %d | %d | %d | %d | %d | %d / %d |\n", arc, sigma, errors, kTrials,
                  absurd, absurd_cv, absurd_ams, absurd_cvd, covered, ok);
      EXPECT_EQ(absurd, 0);
    }
  }
}

}  // namespace

namespace {

TEST(EllipseFit, DegenerateSetsReturnTheirErrors) {
  using P = std::vector<Vec2<double>>;
  const P four = {{0, 0}, {1, 0}, {0, 1}, {1, 1}};
  for (const auto m : {EllipseMethod::kDirect, EllipseMethod::kGeometric}) {
    EllipseFitOptions<double> o;
    o.method = m;
    EXPECT_EQ(fit_ellipse<double>(four, o).code(), Errc::kInsufficientData);
    EXPECT_EQ(fit_ellipse<double>(P{}, o).code(), Errc::kInsufficientData);
    P line, same, repeated, nan;
    for (int i = 0; i < 20; ++i) {
      line.emplace_back(3.0 + 2.0 * i, -1.0 + 0.5 * i);
      same.emplace_back(7.25, -3.5);
      repeated.push_back(four[static_cast<std::size_t>(i % 4)] * 10.0);
      nan.emplace_back(std::cos(0.3 * i), std::sin(0.3 * i));
    }
    nan[5].x() = std::numeric_limits<double>::quiet_NaN();
    EXPECT_EQ(fit_ellipse<double>(line, o).code(), Errc::kDegenerate);
    EXPECT_EQ(fit_ellipse<double>(same, o).code(), Errc::kDegenerate);
    EXPECT_EQ(fit_ellipse<double>(repeated, o).code(), Errc::kDegenerate);
    EXPECT_EQ(fit_ellipse<double>(nan, o).code(), Errc::kNotFinite);
    // Nearly collinear: a 1e-9 px wobble on a 100 px line.
    P wobble;
    for (int i = 0; i < 30; ++i) wobble.emplace_back(i * 3.3, 1e-9 * ((i * 7) % 3));
    EXPECT_FALSE(fit_ellipse<double>(wobble, o).has_value());
    // Two parallel lines (a degenerate conic, no ellipse through them).
    P lines;
    for (int i = 0; i < 20; ++i) lines.emplace_back(i, (i % 2) ? 5.0 : -5.0);
    EXPECT_FALSE(fit_ellipse<double>(lines, o).has_value());
  }
}

TEST(EllipseFit, PermutingThePointsChangesNothing) {
  std::mt19937 rng(21);
  for (int trial = 0; trial < 20; ++trial) {
    const Ellipse<double> truth = tt::random_ellipse(rng);
    auto pts = tt::arc_points(truth, trial % 2 ? 360.0 : 200.0, 60, 0.7 * trial, 0.5, rng);
    const auto ref = fit_ellipse<double>(pts);
    // With quality the direct fit refuses the noisy 200-degree arcs (their covariance is unchecked).
    const bool closed = trial % 2 == 1;
    const auto ref_d = fit_ellipse_direct<double>(pts, {}, closed);
    ASSERT_TRUE(ref && ref_d);
    for (int k = 0; k < 5; ++k) {
      if (k == 0)
        std::reverse(pts.begin(), pts.end());
      else
        std::shuffle(pts.begin(), pts.end(), rng);
      const auto f = fit_ellipse<double>(pts);
      const auto d = fit_ellipse_direct<double>(pts, {}, closed);
      ASSERT_TRUE(f && d);
      const double tol = 1e-9 * truth.a;
      EXPECT_LT((f->center - ref->center).norm(), tol);
      EXPECT_NEAR(f->a, ref->a, tol);
      EXPECT_NEAR(f->b, ref->b, tol);
      EXPECT_LT(axis_angle_error(f->angle, ref->angle), 1e-9);
      EXPECT_LT((d->center - ref_d->center).norm(), tol);
      EXPECT_NEAR(f->rms_residual, ref->rms_residual, 1e-9);
      EXPECT_LT((f->covariance - ref->covariance).norm(), 1e-9 * ref->covariance.norm());
    }
  }
}

TEST(EllipseFit, CirclesHaveAFreeAngleButADeterminedCentre) {
  std::mt19937 rng(22);
  const Ellipse<double> circle = tt::ellipse(40.0, -12.0, 17.0, 17.0, 0.0);
  const auto exact = tt::arc_points(circle, 360.0, 40, 0.0, 0.0, rng);
  auto f = fit_ellipse<double>(exact);
  ASSERT_TRUE(f) << f.error().message;
  EXPECT_LT((f->center - circle.center).norm(), 1e-9);
  EXPECT_NEAR(f->a, 17.0, 1e-9);
  EXPECT_NEAR(f->axis_ratio(), 1.0, 1e-9);
  const auto noisy = tt::arc_points(circle, 360.0, 40, 0.0, 0.3, rng);
  f = fit_ellipse<double>(noisy);
  ASSERT_TRUE(f);
  EXPECT_TRUE(f->covariance.allFinite());
  EXPECT_LE(f->covariance(4, 4), std::numbers::pi * std::numbers::pi / 12 + 1e-12);
  EXPECT_LT(f->center_sigma(), 0.3);
}

TEST(EllipseFit, FloatScalarWorks) {
  std::mt19937 rng(23);
  const Ellipse<double> truth = tt::random_ellipse(rng, 20.0, 60.0);
  const auto pts = tt::arc_points(truth, 360.0, 100, 0.1, 0.1, rng);
  std::vector<Vec2<float>> pf;
  for (const auto& p : pts) pf.push_back(p.cast<float>());
  auto f = fit_ellipse<float>(pf);
  ASSERT_TRUE(f) << f.error().message;
  EXPECT_LT((f->center.cast<double>() - truth.center).norm(), 0.1);
  EXPECT_NEAR(f->a, truth.a, 0.1);
  EXPECT_NEAR(f->b, truth.b, 0.1);
  EXPECT_NEAR(f->rms_residual, 0.1, 0.03);
}

TEST(EllipseFit, AllocatesNothing) {
  std::mt19937 rng(24);
  const auto pts = tt::arc_points(tt::random_ellipse(rng), 250.0, 200, 0.0, 0.3, rng);
  // A noisy half arc, where the profile check runs (it widens this fit's covariance).
  std::mt19937 r2(25);
  const auto half = tt::arc_points(tt::random_ellipse(r2), 180.0, 200, 0.0, 1.0, r2);
  trocar::test::AllocationCounter counter;
  auto g = fit_ellipse<double>(pts);
  auto d = fit_ellipse_direct<double>(pts, {}, false);
  auto h = fit_ellipse<double>(half);
  auto hd = fit_ellipse_direct<double>(half);  // refused: a noisy open arc (no allocation either)
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_TRUE(g && d && h);
  EXPECT_EQ(hd.code(), Errc::kInsufficientData);
}

TEST(EllipseFit, OrthogonalDistanceIsExact) {
  const Ellipse<double> e = tt::ellipse(3.0, 4.0, 10.0, 4.0, 0.4);
  const double c = std::cos(e.angle), s = std::sin(e.angle);
  auto world = [&](double u, double v) {
    return Vec2<double>(e.center.x() + c * u - s * v, e.center.y() + s * u + c * v);
  };
  EXPECT_NEAR(trocar::geometry::orthogonal_distance(e, world(13.0, 0.0)), 3.0, 1e-12);  // beyond the vertex
  EXPECT_NEAR(trocar::geometry::orthogonal_distance(e, world(0.0, -6.0)), 2.0,
              1e-12);  // beyond the co-vertex
  EXPECT_NEAR(trocar::geometry::orthogonal_distance(e, world(0.0, 0.0)), -4.0, 1e-12);  // the centre
  {
    // Inside, on the major axis: the foot point leaves the axis (xi = a^2 x / (a^2 - b^2)).
    const double xi = 100.0 * 2.0 / 84.0, eta = 4.0 * std::sqrt(1.0 - xi * xi / 100.0);
    EXPECT_NEAR(trocar::geometry::orthogonal_distance(e, world(2.0, 0.0)), -std::hypot(xi - 2.0, eta), 1e-12);
  }
  // Points pushed along the normal by a known amount.
  for (double t = 0.05; t < 6.3; t += 0.37) {
    const Vec2<double> p = e.point(t);
    const Vec2<double> n = Vec2<double>(c * std::cos(t) / e.a - s * std::sin(t) / e.b,
                                        s * std::cos(t) / e.a + c * std::sin(t) / e.b)
                               .normalized();
    for (const double d : {-1.5, -0.2, 0.0, 0.7, 5.0})
      EXPECT_NEAR(trocar::geometry::orthogonal_distance(e, Vec2<double>(p + d * n)), d, 1e-10);
  }
}

}  // namespace

TEST(FitEllipse, FivePointsGiveNoQuality) {
  // Five points determine the conic exactly: no residual degree of freedom, so no covariance.
  const trocar::geometry::Ellipse<double> truth = tt::ellipse(3.0, -2.0, 10.0, 6.0, 0.3);
  std::vector<trocar::Vec2<double>> pts;
  for (int i = 0; i < 5; ++i) pts.push_back(truth.point(0.2 + 1.2 * i));
  EXPECT_EQ(trocar::geometry::fit_ellipse<double>(pts).code(), trocar::Errc::kInsufficientData);
  trocar::geometry::EllipseFitOptions<double> direct;
  direct.method = trocar::geometry::EllipseMethod::kDirect;
  EXPECT_EQ(trocar::geometry::fit_ellipse<double>(pts, direct).code(), trocar::Errc::kInsufficientData);
  // Without quality the direct fit still gives the ellipse (its covariance stays zero).
  direct.direct_quality = false;
  auto fit = trocar::geometry::fit_ellipse<double>(pts, direct);
  ASSERT_TRUE(fit) << fit.error().message;
  EXPECT_NEAR(fit->a, 10.0, 1e-6);
  EXPECT_NEAR((fit->center - truth.center).norm(), 0.0, 1e-6);
  // A sixth point gives one degree of freedom and a quality.
  pts.push_back(truth.point(6.1));
  EXPECT_TRUE(trocar::geometry::fit_ellipse<double>(pts));
}

namespace {

// Share of returned fits whose centre covariance puts the truth inside its chi^2(2) 95 % region,
// and how many were returned, over `trials` seeded arcs.
struct Coverage {
  int returned{0}, covered{0}, absurd_unflagged{0}, flagged{0};  // flagged: no covariance, not counted
  [[nodiscard]] double rate() const { return returned > 0 ? double(covered) / returned : 0.0; }
};

Coverage coverage(double arc, double sigma, int n_points, int trials, std::uint32_t seed,
                  const EllipseFitOptions<double>& opt = {}) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> start(0.0, 2 * std::numbers::pi);
  Coverage c;
  for (int t = 0; t < trials; ++t) {
    const Ellipse<double> truth = tt::random_ellipse(rng);
    const auto pts = tt::arc_points(truth, arc, n_points, start(rng), sigma, rng);
    auto fit = fit_ellipse<double>(pts, opt);
    if (!fit) {
      EXPECT_TRUE(fit.code() == Errc::kInsufficientData || fit.code() == Errc::kDegenerate)
          << fit.error().message;
      continue;
    }
    if (!fit->covariance_determined) {
      EXPECT_FALSE(std::isfinite(fit->center_sigma()));
      ++c.flagged;
      continue;
    }
    ++c.returned;
    const Eigen::Vector2d d = fit->center - truth.center;
    c.covered += d.dot(fit->covariance.topLeftCorner<2, 2>().ldlt().solve(d)) < 5.991;
    if (d.norm() > 3 * truth.a && 3 * fit->center_sigma() < d.norm()) ++c.absurd_unflagged;
  }
  return c;
}

TEST(EllipseFit, FiveDistinctPointsWithDuplicatesAreRefused) {
  std::mt19937 rng(31);
  for (int trial = 0; trial < 50; ++trial) {
    const Ellipse<double> truth = tt::random_ellipse(rng);
    auto pts = tt::arc_points(truth, 200.0, 5, 0.1 * trial, 1.0, rng);
    for (int k = 0; k < 1 + trial % 7; ++k) pts.push_back(pts[static_cast<std::size_t>(k % 5)]);
    auto g = fit_ellipse<double>(pts);
    ASSERT_FALSE(g) << "a zero residual from 5 distinct points is no quality (center_sigma "
                    << g->center_sigma() << ")";
    EXPECT_EQ(g.code(), Errc::kInsufficientData);
    EXPECT_NE(std::string_view(g.error().message).find("distinct"), std::string_view::npos);
    EXPECT_EQ(fit_ellipse_direct<double>(pts).code(), Errc::kInsufficientData);
    // A sixth distinct point gives one degree of freedom back.
    pts.push_back(truth.point(4.0));
    EXPECT_NE(fit_ellipse<double>(pts).code(), Errc::kDegenerate);
  }
}

TEST(EllipseFit, SixPointFitsOnQuarterArcsAreNeverAbsurdAndUnflagged) {
  for (const double sigma : {0.5, 1.0}) {
    const Coverage c = coverage(90.0, sigma, 6, 2000, 400 + static_cast<std::uint32_t>(10 * sigma));
    std::printf("6 points, 90 deg, sigma %.1f: %d / 2000 returned, %d absurd and unflagged\n", sigma,
                c.returned, c.absurd_unflagged);
    EXPECT_EQ(c.absurd_unflagged, 0) << sigma;
  }
}

// The covariance is honest on every arc: over many seeded trials the centre's 95 % region holds
// the truth in about 95 % of the returned fits (binomial sd 0.7 % at 1000 fits; measured 0.86-0.96)
// in every row of 180 degrees and more; where short noisy arcs are mostly refused, few returned fits
// miss. Fits returned with covariance_determined = false (6 points on open arcs: one residual
// degree of freedom) count as not returned. Goal: covered >= 0.85, or at most one uncovered fit per
// 1000 trials; 50-point 45 / 90-degree rows and the 135-degree row at 1 px are not there yet
// (docs/edges.md, "Limitation") and are held at their measured state.
TEST(EllipseFit, CovarianceCoversTheTruthAtItsNominalRate) {
  std::printf("| arc | sigma px | points | returned | covered (95 %% region) | uncovered | flagged |\n");
  std::uint32_t seed = 500;
  for (const double arc : {360.0, 180.0, 90.0, 45.0, 135.0, 270.0})
    for (const double sigma : {0.5, 1.0})
      for (const int n : {50, 6}) {
        const Coverage c = coverage(arc, sigma, n, 1000, seed++);
        const int uncovered = c.returned - c.covered;
        std::printf("| %.0f | %.1f | %d | %d | %.3f | %d | %d |\n", arc, sigma, n, c.returned, c.rate(),
                    uncovered, c.flagged);
        EXPECT_EQ(c.absurd_unflagged, 0);
        const bool goal = c.rate() >= 0.85 || uncovered <= 1;
        if (n == 6 || arc >= 180.0 || (arc == 135.0 && sigma < 1.0)) {
          EXPECT_TRUE(goal) << arc << " " << sigma << " " << n << ": " << c.rate() << ", " << uncovered;
        } else if (arc == 135.0) {
          // Measured 0.825 of 103 (0.733 of 116 before the medial rule).
          EXPECT_GE(c.rate(), 0.8) << arc << " " << sigma << " " << n;
        } else {
          // 50 points, 45 and 90 degrees: measured 1-3 uncovered (4-10 before the medial rule).
          EXPECT_LE(uncovered, 3) << arc << " " << sigma << " " << n;
        }
        if (arc == 135.0 && sigma < 1.0 && n == 50) {
          EXPECT_GE(c.returned, 300);
        }
        // The arcs fitted well are kept: all full arcs with 50 points, 95 % of the half arcs the
        // fit returned before the medial rule (986 / 866 with 50 points at 0.5 / 1 px; now 964 / 826)
        // and the 270-degree arcs (999 / 994). With 6 points open arcs are returned flagged.
        if (arc >= 270.0) {
          EXPECT_GE(c.returned, n == 50 ? (arc >= 360.0 ? 1000 : 990) : 750)
              << arc << " " << sigma << " " << n;
        } else if (arc >= 180.0 && n == 50) {
          EXPECT_GE(c.returned, sigma < 1.0 ? 937 : 820) << sigma << " " << n;
        }
        if (n == 6 && arc < 270.0) {
          EXPECT_GE(c.flagged, arc >= 180.0 ? 200 : 1) << arc << " " << sigma;
        }
        if (arc >= 180.0 && c.returned >= 100) {
          EXPECT_GT(c.rate(), n == 6 ? 0.85 : 0.88) << arc << " " << sigma << " " << n;
          EXPECT_LT(c.rate(), 0.99) << arc << " " << sigma << " " << n;
        } else if (arc < 135.0) {
          // Short noisy arcs do not determine the centre, so they are refused (before the turning
          // test: 87-174 of 1000 with 50 points, 28-49 with 6).
          EXPECT_LE(c.returned, 20) << "short noisy arcs are refused: " << arc << " " << sigma << " " << n;
        }
      }
}

// With one residual degree of freedom the noise estimate cannot judge an open arc: the fit is
// returned with covariance_determined = false and an infinite covariance (never a false bound);
// a known noise gives the covariance back, and closed contours keep theirs.
TEST(EllipseFit, OneDegreeOfFreedomOnOpenArcsFlagsTheCovariance) {
  std::mt19937 rng(81);
  std::uniform_real_distribution<double> start(0.0, 2 * std::numbers::pi);
  EllipseFitOptions<double> known;
  known.noise_sigma = 0.5;
  int flagged = 0, returned = 0, closed_ok = 0;
  for (int t = 0; t < 100; ++t) {
    const Ellipse<double> truth = tt::random_ellipse(rng, 20.0, 60.0);
    const double t0 = start(rng);
    const auto open = tt::arc_points(truth, 180.0, 6, t0, 0.5, rng);
    const auto f = fit_ellipse<double>(open);
    if (f) {
      ++returned;
      if (!f->covariance_determined) {
        ++flagged;
        EXPECT_EQ(f->dof, 1);
        EXPECT_TRUE(std::isinf(f->covariance(0, 0)) && std::isinf(f->center_sigma()));
      }
    }
    const auto g = fit_ellipse<double>(open, known);
    if (g) {
      EXPECT_TRUE(g->covariance_determined && std::isfinite(g->center_sigma()));
    }
    const auto closed = fit_ellipse<double>(tt::arc_points(truth, 360.0, 6, t0, 0.5, rng));
    closed_ok += closed && closed->covariance_determined;
    EllipseFitOptions<double> off;
    off.min_open_arc_dof = 0;
    const auto h = fit_ellipse<double>(open, off);
    if (h) {
      EXPECT_TRUE(h->covariance_determined);
    }
  }
  std::printf("6 points, half arcs: %d returned, %d flagged; closed: %d with covariance\n", returned, flagged,
              closed_ok);
  EXPECT_EQ(flagged, returned);
  EXPECT_GE(returned, 30);
  EXPECT_GE(closed_ok, 80);
  // Seven points (two degrees of freedom) keep their covariance.
  const auto seven =
      fit_ellipse<double>(tt::arc_points(tt::ellipse(50, 50, 30, 20, 0.2), 180.0, 7, 0.3, 0.5, rng));
  if (seven) {
    EXPECT_TRUE(seven->covariance_determined);
  }
}

// The direct fit's covariance is first order, and its estimate is no minimum of the orthogonal
// cost, so it cannot be checked against the profile: with quality it is returned on closed
// contours, where it covers the truth at the nominal rate, and refused on noisy open arcs (it
// covered the truth in 0-57 % of the returned 45-degree fits). Noise-free open arcs are kept.
TEST(EllipseFit, DirectFitCovarianceIsHonestOrRefused) {
  EllipseFitOptions<double> direct;
  direct.method = EllipseMethod::kDirect;
  std::uint32_t seed = 700;
  for (const double sigma : {0.5, 1.0})
    for (const int n : {50, 6}) {
      const Coverage c = coverage(360.0, sigma, n, 1000, seed++, direct);
      std::printf("direct, 360 deg, sigma %.1f, %d points: %d returned, covered %.3f\n", sigma, n, c.returned,
                  c.rate());
      EXPECT_GE(c.returned, n == 50 ? 990 : 800) << sigma << " " << n;
      EXPECT_GE(c.rate(), 0.85) << sigma << " " << n;
      EXPECT_LT(c.rate(), 0.99) << sigma << " " << n;
    }
  std::mt19937 rng(71);
  std::uniform_real_distribution<double> start(0.0, 2 * std::numbers::pi);
  for (const double arc : {45.0, 90.0, 135.0, 180.0}) {
    int returned_noisy = 0, returned_exact = 0;
    for (int t = 0; t < 200; ++t) {
      const Ellipse<double> truth = tt::random_ellipse(rng);
      const double t0 = start(rng);
      const auto noisy = tt::arc_points(truth, arc, 50, t0, 1.0, rng);
      const auto r = fit_ellipse<double>(noisy, direct);
      if (r) {
        ++returned_noisy;
      } else {
        EXPECT_TRUE(r.code() == Errc::kInsufficientData || r.code() == Errc::kDegenerate);
      }
      returned_exact += fit_ellipse<double>(tt::arc_points(truth, arc, 50, t0, 0.0, rng), direct).has_value();
    }
    std::printf("direct, %.0f deg: %d / 200 noisy arcs returned, %d / 200 noise-free\n", arc, returned_noisy,
                returned_exact);
    EXPECT_EQ(returned_noisy, 0) << arc;
    EXPECT_EQ(returned_exact, 200) << arc;
  }
}

// The profile check only ever widens the covariance of a returned fit, leaves the estimate and
// the closed contours alone, and is what refuses most of the short noisy arcs still returned
// without it.
TEST(EllipseFit, ProfileCheckWidensOpenArcsAndRefusesFlatProfiles) {
  EllipseFitOptions<double> off;
  off.profile_max_arc_degrees = 0.0;
  std::mt19937 rng(61);
  std::uniform_real_distribution<double> start(0.0, 2 * std::numbers::pi);
  int widened = 0, both = 0;
  for (int t = 0; t < 200; ++t) {
    const Ellipse<double> truth = tt::random_ellipse(rng);
    const double arc = t % 2 ? 360.0 : 180.0;
    const auto pts = tt::arc_points(truth, arc, 50, start(rng), 1.0, rng);
    const auto with = fit_ellipse<double>(pts);
    const auto without = fit_ellipse<double>(pts, off);
    if (arc >= 360.0) {  // closed contours are not checked
      ASSERT_TRUE(with && without);
      EXPECT_EQ((with->covariance - without->covariance).norm(), 0.0);
      continue;
    }
    if (!with || !without) continue;
    ++both;
    EXPECT_EQ(with->center, without->center);
    EXPECT_EQ(with->a, without->a);
    const Eigen::Matrix2d dc =
        with->covariance.topLeftCorner<2, 2>() - without->covariance.topLeftCorner<2, 2>();
    const Eigen::Vector2d ev = Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(dc).eigenvalues();
    EXPECT_GE(ev.minCoeff(), -1e-9 * without->covariance.norm()) << "the profile never narrows the region";
    widened += ev.maxCoeff() > 1e-3 * without->covariance.topLeftCorner<2, 2>().norm();
  }
  std::printf("profile check on 100 half arcs at 1 px: %d returned, %d widened\n", both, widened);
  EXPECT_GE(both, 75);     // measured 78 (80 before the medial rule refused the thinnest)
  EXPECT_GE(widened, 10);  // the check does something on half arcs at 1 px
  // On 90-degree arcs at 1 px it refuses most of what the other gates let through.
  int returned_off = 0, returned_on = 0;
  for (int t = 0; t < 500; ++t) {
    const Ellipse<double> truth = tt::random_ellipse(rng);
    const auto pts = tt::arc_points(truth, 90.0, 50, start(rng), 1.0, rng);
    returned_off += fit_ellipse<double>(pts, off).has_value();
    returned_on += fit_ellipse<double>(pts).has_value();
  }
  std::printf("90-degree arcs at 1 px: %d / 500 returned without the profile check, %d with\n", returned_off,
              returned_on);
  EXPECT_LE(2 * returned_on, returned_off);
}

TEST(EllipseFit, KnownNoiseGivesTheKcrCovariance) {
  std::mt19937 rng(41);
  std::uniform_real_distribution<double> start(0.0, 2 * std::numbers::pi);
  EllipseFitOptions<double> known;
  known.noise_sigma = 0.5;
  std::vector<double> ts;
  for (int t = 0; t < 50; ++t) {
    const Ellipse<double> truth = tt::random_ellipse(rng, 20.0, 60.0);
    const auto pts = tt::arc_points(truth, 360.0, 40, start(rng), 0.5, rng, &ts);
    auto f = fit_ellipse<double>(pts, known);
    ASSERT_TRUE(f) << f.error().message;
    EXPECT_EQ(f->dof, 0);
    EXPECT_EQ(f->noise_sigma, 0.5);
    // sigma^2 (J^T J)^-1 at the estimate is within a few % of the bound at the truth.
    const Eigen::Matrix2d kcr = kcr_center(truth, ts, 0.5);
    const double ratio = f->covariance.topLeftCorner<2, 2>().trace() / kcr.trace();
    EXPECT_NEAR(ratio, 1.0, 0.1);
  }
  EllipseFitOptions<double> bad;
  bad.noise_sigma = -1.0;  // not > 0: estimated from the residual, as 0
  std::mt19937 r2(42);
  const auto pts = tt::arc_points(tt::random_ellipse(r2), 360.0, 40, 0.0, 0.5, r2);
  auto f = fit_ellipse<double>(pts, bad);
  ASSERT_TRUE(f);
  EXPECT_EQ(f->dof, 35);
}

TEST(EllipseFit, FloatFitsShortNoiseFreeArcs) {
  // float's 24 bits cannot separate a short arc's conic; the fit computes in double.
  std::mt19937 rng(43);
  std::uniform_real_distribution<double> start(0.0, 2 * std::numbers::pi);
  for (const double arc : {20.0, 30.0, 45.0, 90.0}) {
    int refused = 0;
    double worst = 0.0;
    for (int t = 0; t < 300; ++t) {
      const Ellipse<double> truth = tt::random_ellipse(rng);
      const auto pts = tt::arc_points(truth, arc, 30, start(rng), 0.0, rng);
      std::vector<Vec2<float>> pf;
      for (const auto& p : pts) pf.push_back(p.cast<float>());
      auto f = fit_ellipse<float>(pf);
      if (!f) {
        ++refused;
        continue;
      }
      // Input rounding to float (~1e-5 px at 200 px) is amplified by the short arc's conditioning.
      worst = std::max(worst, (f->center.cast<double>() - truth.center).norm() / truth.a);
    }
    std::printf("float, noise-free %.0f-degree arcs: %d / 300 refused, worst centre error %.2e a\n", arc,
                refused, worst);
    // Was 92-99 % at 45 degrees or less. At 20 degrees the float rounding of the input (~1e-5 px)
    // is noise enough for the short-arc gate to refuse some: the centre is really that uncertain.
    EXPECT_LE(refused, arc <= 20.0 ? 60 : 3) << arc;
    EXPECT_LT(worst, arc >= 45.0 ? 1e-2 : 0.1) << arc;
  }
}

}  // namespace
