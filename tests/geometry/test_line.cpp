#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <trocar/geometry/line.hpp>
#include <vector>

#include "alloc_counter.hpp"

namespace {

using trocar::Errc;
using trocar::Mat2;
using trocar::Vec2;
namespace g = trocar::geometry;

TEST(Line2, ThroughTwoPointsAndSignedDistance) {
  const auto l = g::Line2<double>::through(Vec2<double>(0, 0), Vec2<double>(10, 0));
  ASSERT_TRUE(l);
  EXPECT_NEAR((l->direction() - Vec2<double>(1, 0)).norm(), 0.0, 1e-15);
  // u right, v down: the normal points down the image (to the right of the direction).
  EXPECT_NEAR(l->signed_distance(Vec2<double>(3, 2)), 2.0, 1e-15);
  EXPECT_NEAR(l->reversed().signed_distance(Vec2<double>(3, 2)), -2.0, 1e-15);
  EXPECT_NEAR((l->project(Vec2<double>(3, 2)) - Vec2<double>(3, 0)).norm(), 0.0, 1e-15);
  EXPECT_EQ(g::Line2<double>::through(Vec2<double>(1, 1), Vec2<double>(1, 1)).code(), Errc::kDegenerate);
  const auto c = g::Line2<double>::from_coefficients(0.0, 2.0, -4.0);  // v = 2
  ASSERT_TRUE(c);
  EXPECT_NEAR(c->signed_distance(Vec2<double>(5, 3)), 1.0, 1e-15);
  EXPECT_EQ(g::Line2<double>::from_coefficients(0.0, 0.0, 1.0).code(), Errc::kDegenerate);
  EXPECT_EQ(g::Line2<double>::from_coefficients(std::nan(""), 1.0, 1.0).code(), Errc::kNotFinite);
}

TEST(FitLine, RecoversANoisyLineAndPredictsItsOffsetVariance) {
  std::mt19937 rng(1);
  std::normal_distribution<double> n(0.0, 0.5);
  const Vec2<double> o(100, 200), d = Vec2<double>(3, 1).normalized(), nn(-d.y(), d.x());
  const Vec2<double> far = o - 150.0 * d;  // extrapolated point, like the spot beyond the LEDs
  const double ts[5] = {0, 10, 20, 30, 40};
  double s2 = 0.0;
  const int trials = 4000;
  g::LineFit<double> last;
  for (int t = 0; t < trials; ++t) {
    Vec2<double> pts[5];
    for (int i = 0; i < 5; ++i) pts[i] = o + ts[i] * d + n(rng) * nn + n(rng) * d;
    const auto f = g::fit_line<double>(std::span<const Vec2<double>>(pts, 5));
    ASSERT_TRUE(f);
    EXPECT_LT(std::abs(f->line.direction().dot(nn)), 0.1);
    const double off = f->line.signed_distance(far) * (f->line.normal.dot(nn) > 0 ? 1.0 : -1.0);
    s2 += off * off;
    last = *f;
  }
  const double predicted = last.offset_variance_at(far, 0.5);
  EXPECT_NEAR(s2 / trials / predicted, 1.0, 0.1);

  const Vec2<double> exact[3] = {Vec2<double>(0, 0), Vec2<double>(1, 2), Vec2<double>(2, 4)};
  const auto f = g::fit_line<double>(std::span<const Vec2<double>>(exact, 3));
  ASSERT_TRUE(f);
  EXPECT_LT(f->max_residual, 1e-12);
  EXPECT_LT(f->rms_residual, 1e-7);
  EXPECT_NEAR(std::abs(f->line.direction().dot(Vec2<double>(1, 2).normalized())), 1.0, 1e-12);
}

TEST(FitLine, Errors) {
  const Vec2<double> one[1] = {Vec2<double>(1, 1)};
  EXPECT_EQ(g::fit_line<double>(std::span<const Vec2<double>>(one, 1)).code(), Errc::kInsufficientData);
  const Vec2<double> same[3] = {Vec2<double>(1, 1), Vec2<double>(1, 1), Vec2<double>(1, 1)};
  EXPECT_EQ(g::fit_line<double>(std::span<const Vec2<double>>(same, 3)).code(), Errc::kDegenerate);
  const Vec2<double> square[4] = {Vec2<double>(0, 0), Vec2<double>(1, 0), Vec2<double>(1, 1),
                                  Vec2<double>(0, 1)};
  EXPECT_EQ(g::fit_line<double>(std::span<const Vec2<double>>(square, 4)).code(), Errc::kDegenerate);
  const Vec2<double> nan[2] = {Vec2<double>(0, 0), Vec2<double>(std::nan(""), 0)};
  EXPECT_EQ(g::fit_line<double>(std::span<const Vec2<double>>(nan, 2)).code(), Errc::kNotFinite);
  const Vec2<double> two[2] = {Vec2<double>(0, 0), Vec2<double>(1, 0)};
  const double w_bad[2] = {1.0, -1.0};
  EXPECT_EQ(
      g::fit_line<double>(std::span<const Vec2<double>>(two, 2), std::span<const double>(w_bad, 2)).code(),
      Errc::kInvalidArgument);
  const double w_short[1] = {1.0};
  EXPECT_EQ(
      g::fit_line<double>(std::span<const Vec2<double>>(two, 2), std::span<const double>(w_short, 1)).code(),
      Errc::kInvalidArgument);
}

std::vector<g::Line2<double>> lines_through(const Vec2<double>& x, std::span<const double> angles) {
  std::vector<g::Line2<double>> ls;
  for (double a : angles)
    ls.push_back(*g::Line2<double>::through(x, x + Vec2<double>(std::cos(a), std::sin(a))));
  return ls;
}

TEST(IntersectLines, ExactMeetingPointAndConditioning) {
  const Vec2<double> x(-850.0, 1200.0);  // o_q may be far outside the image
  const double angles[4] = {0.3, 0.5, 0.9, 1.2};
  const auto ls = lines_through(x, angles);
  const auto r = g::intersect_lines<double>(ls);
  ASSERT_TRUE(r);
  EXPECT_LT((r->point - x).norm(), 1e-9);
  EXPECT_LT(r->rms_residual, 1e-9);
  EXPECT_EQ(r->count, 4u);
  // Two lines: the effective angle is their angle, the condition cot^2(angle / 2).
  const double two[2] = {0.2, 0.2 + 0.35};
  const auto r2 = g::intersect_lines<double>(lines_through(x, two));
  ASSERT_TRUE(r2);
  EXPECT_NEAR(r2->effective_angle, 0.35, 1e-12);
  EXPECT_NEAR(r2->condition, 1.0 / std::pow(std::tan(0.175), 2), 1e-6);
  const auto p2 = g::intersect<double>(lines_through(x, two)[0], lines_through(x, two)[1]);
  ASSERT_TRUE(p2);
  EXPECT_LT((*p2 - x).norm(), 1e-9);
}

TEST(IntersectLines, CovarianceMatchesMonteCarlo) {
  // Lines with offset noise sigma_i; weights 1 / sigma_i^2 make `covariance` the point's covariance.
  std::mt19937 rng(5);
  const Vec2<double> x(300, -400);
  const double angles[3] = {0.1, 0.4, 0.8};
  const double sig[3] = {0.5, 1.0, 2.0};
  const double w[3] = {1 / (sig[0] * sig[0]), 1 / (sig[1] * sig[1]), 1 / (sig[2] * sig[2])};
  Mat2<double> emp = Mat2<double>::Zero();
  const int trials = 5000;
  g::LineIntersection<double> last;
  double chi2 = 0.0;
  for (int t = 0; t < trials; ++t) {
    auto ls = lines_through(x, angles);
    for (int i = 0; i < 3; ++i) ls[i].offset += std::normal_distribution<double>(0.0, sig[i])(rng);
    const auto r = g::intersect_lines<double>(ls, std::span<const double>(w, 3));
    ASSERT_TRUE(r);
    const Vec2<double> e = r->point - x;
    emp += e * e.transpose();
    chi2 += r->chi2;
    last = *r;
  }
  emp /= trials;
  EXPECT_LT((emp - last.covariance).norm() / last.covariance.norm(), 0.08);
  EXPECT_NEAR(chi2 / trials, 1.0, 0.1);  // three lines, two unknowns: one degree of freedom
}

TEST(IntersectLines, ParallelAndNearlyParallelLinesAreRefused) {
  const Vec2<double> x(0, 0);
  const double parallel[2] = {0.3, 0.3};
  EXPECT_EQ(g::intersect_lines<double>(lines_through(x, parallel)).code(), Errc::kDegenerate);
  // Two parallel lines that are apart.
  std::vector<g::Line2<double>> apart = {*g::Line2<double>::through(Vec2<double>(0, 0), Vec2<double>(1, 0)),
                                         *g::Line2<double>::through(Vec2<double>(0, 5), Vec2<double>(1, 5))};
  EXPECT_EQ(g::intersect_lines<double>(apart).code(), Errc::kDegenerate);
  const double close[3] = {0.3, 0.3 + 0.004, 0.3 + 0.008};  // spread 0.46 degrees
  EXPECT_EQ(g::intersect_lines<double>(lines_through(x, close)).code(), Errc::kDegenerate);
  g::IntersectionOptions<double> loose;
  loose.min_angle = 0.001;
  EXPECT_TRUE(g::intersect_lines<double>(lines_through(x, close), {}, loose));
  const double ok[2] = {0.3, 0.3 + 0.03};
  EXPECT_TRUE(g::intersect_lines<double>(lines_through(x, ok)));
}

TEST(IntersectLines, InputErrorsAndNoAllocation) {
  const Vec2<double> x(10, 20);
  const double angles[3] = {0.1, 0.7, 1.3};
  auto ls = lines_through(x, angles);
  EXPECT_EQ(g::intersect_lines<double>(std::span<const g::Line2<double>>(ls.data(), 1)).code(),
            Errc::kInsufficientData);
  const double w0[3] = {1.0, 0.0, 0.0};
  EXPECT_EQ(g::intersect_lines<double>(ls, std::span<const double>(w0, 3)).code(), Errc::kInsufficientData);
  const double wneg[3] = {1.0, -1.0, 1.0};
  EXPECT_EQ(g::intersect_lines<double>(ls, std::span<const double>(wneg, 3)).code(), Errc::kInvalidArgument);
  EXPECT_EQ(g::intersect_lines<double>(ls, std::span<const double>(wneg, 2)).code(), Errc::kInvalidArgument);
  auto bad = ls;
  bad[1].offset = std::numeric_limits<double>::infinity();
  EXPECT_EQ(g::intersect_lines<double>(bad).code(), Errc::kNotFinite);
  static_assert(noexcept(g::intersect_lines<double>(std::span<const g::Line2<double>>(ls))));
  trocar::test::AllocationCounter counter;
  double acc = 0.0;
  for (int i = 0; i < 100; ++i)
    acc += g::intersect_lines<double>(std::span<const g::Line2<double>>(ls))->point.x();
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_NEAR(acc, 1000.0, 1e-6);
}

}  // namespace
