// trocar::ransac on 2-D lines and 3-D rigid transforms with 30 % and 60 % outliers, many seeded
// trials: the model within a bound from the inlier noise (a chi-square quantile of the estimator's
// first-order covariance), inlier recall and precision, the inliers' RMS against the truncated
// noise, an iteration count that adapts to the outlier ratio, errors and no allocation.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <optional>
#include <trocar/core/lie.hpp>
#include <trocar/core/ransac.hpp>
#include <vector>

#include "alloc_counter.hpp"
#include "ransac_problems.hpp"

namespace {

using trocar::Rng;
using namespace trocar::test;  // the problems and scenes of ransac_problems.hpp

// chi-square quantiles at 1 - 1e-6 (a trial in a million may exceed them).
constexpr double kChi2_1 = 23.93;
constexpr double kChi2_3 = 30.66;

struct Stats;
void print(const char* what, const Stats& st);

struct Stats {
  double mean_hypotheses{0};
  double mean_required{0};
  double worst_model_chi2{0};
  double min_recall{1};
  double mean_recall{0};
  double min_precision{1};
  double mean_rms_over_sigma{0};
  int failures{0};
};

void print(const char* what, const Stats& st) {
  std::printf(
      "%s: worst model chi2 %.2f, recall %.4f (>= %.4f), precision >= %.4f, rms/sigma %.4f, "
      "hypotheses %.1f, required %.1f, failures %d\n",
      what, st.worst_model_chi2, st.mean_recall, st.min_recall, st.min_precision, st.mean_rms_over_sigma,
      st.mean_hypotheses, st.mean_required, st.failures);
}

Stats run_lines(double outlier_ratio, int trials, std::uint64_t seed) {
  constexpr double sigma = 0.005;
  constexpr std::size_t n = 200;
  Rng scene_rng(seed);
  Rng ransac_rng(seed + 1000);
  trocar::RansacWorkspace ws;
  ws.reserve(n);
  trocar::RansacOptions opt;
  opt.threshold = 3 * sigma;
  opt.confidence = 0.99;
  opt.max_iterations = 5000;
  Stats st;
  const LineProblem problem;
  for (int k = 0; k < trials; ++k) {
    const LineScene s = make_line_scene(scene_rng, n, outlier_ratio, sigma);
    const auto r = trocar::ransac(problem, std::span<const Eigen::Vector2d>(s.data), opt, ransac_rng, ws);
    if (!r) {
      ++st.failures;
      continue;
    }
    EXPECT_TRUE(r->refined);
    // First-order errors of the TLS line on the true inliers: the angle with variance
    // sigma^2 / sum (t - t_mean)^2 and the offset at the centroid with variance sigma^2 / n_in.
    double t_mean = 0;
    for (double t : s.t) t_mean += t;
    t_mean /= static_cast<double>(s.t.size());
    double stt = 0;
    for (double t : s.t) stt += (t - t_mean) * (t - t_mean);
    Eigen::Vector2d n_est = r->model.n;
    double c_est = r->model.c;
    if (n_est.dot(s.truth.n) < 0) {
      n_est = -n_est;
      c_est = -c_est;
    }
    const double dphi =
        std::asin(std::clamp(n_est.x() * s.truth.n.y() - n_est.y() * s.truth.n.x(), -1.0, 1.0));
    const Eigen::Vector2d centroid = s.origin + t_mean * s.dir;
    const double doff = n_est.dot(centroid) + c_est;
    const double chi_phi = dphi * dphi * stt / (sigma * sigma);
    const double chi_off = doff * doff * static_cast<double>(s.n_in) / (sigma * sigma);
    st.worst_model_chi2 = std::max({st.worst_model_chi2, chi_phi, chi_off});

    std::size_t true_found = 0;
    for (std::size_t i : r->inliers) true_found += i < s.n_in ? 1 : 0;
    const double recall = static_cast<double>(true_found) / static_cast<double>(s.n_in);
    st.min_recall = std::min(st.min_recall, recall);
    st.mean_recall += recall / trials;
    st.min_precision = std::min(st.min_precision, static_cast<double>(true_found) / r->inlier_count);
    EXPECT_EQ(r->inliers.size(), r->inlier_count);
    EXPECT_EQ(r->mask.size(), n);
    st.mean_rms_over_sigma += r->rms / sigma / trials;
    st.mean_hypotheses += static_cast<double>(r->hypotheses) / trials;
    st.mean_required += static_cast<double>(r->required_iterations) / trials;
  }
  return st;
}

// A 3-sigma gate keeps 99.73 % of a Gaussian: the expected recall (outliers are 6 sigma off, so
// precision is exact). Truncated at 3 sigma, the
// normal residual has RMS sigma * sqrt(1 - 6 phi(3) / (2 Phi(3) - 1)) = 0.9866 sigma.
void expect_line_stats(const Stats& st) {
  print("lines", st);
  EXPECT_EQ(st.failures, 0);
  EXPECT_LT(st.worst_model_chi2, kChi2_1);
  EXPECT_GT(st.mean_recall, 0.99);
  EXPECT_GT(st.min_recall, 0.95);
  EXPECT_EQ(st.min_precision, 1.0);
  EXPECT_NEAR(st.mean_rms_over_sigma, 0.9866, 0.03);
}

TEST(Ransac, LinesWith30PercentOutliers) {
  const Stats st = run_lines(0.3, 200, 31);
  expect_line_stats(st);
  RecordProperty("mean_hypotheses", std::to_string(st.mean_hypotheses));
}

TEST(Ransac, LinesWith60PercentOutliers) {
  const Stats st = run_lines(0.6, 200, 61);
  expect_line_stats(st);
}

// The adaptive count: log(1 - 0.99) / log(1 - w^2) is 7 for w = 0.7 and 27 for w = 0.4. The
// best minimal-sample hypothesis sees a few inliers fewer than the truth, so the final count
// sits slightly above the theory; far fewer hypotheses are drawn at 30 % than at 60 %.
TEST(Ransac, IterationCountAdaptsToTheOutlierRatio) {
  const Stats low = run_lines(0.3, 200, 32);
  const Stats high = run_lines(0.6, 200, 62);
  const double n_low = static_cast<double>(trocar::ransac_required_iterations(0.7, 2, 0.99, 5000));
  const double n_high = static_cast<double>(trocar::ransac_required_iterations(0.4, 2, 0.99, 5000));
  EXPECT_EQ(n_low, 7);
  EXPECT_EQ(n_high, 27);
  EXPECT_LT(2 * low.mean_hypotheses, high.mean_hypotheses);
  EXPECT_GE(low.mean_required, n_low);
  EXPECT_LE(low.mean_required, 1.5 * n_low);
  EXPECT_GE(high.mean_required, n_high);
  EXPECT_LE(high.mean_required, 1.5 * n_high);
  EXPECT_GE(high.mean_hypotheses, n_high);
  EXPECT_LE(high.mean_hypotheses, 2 * n_high);
}

TEST(Ransac, RequiredIterationsFormula) {
  EXPECT_EQ(trocar::ransac_required_iterations(1.0, 3, 0.99, 100), 1u);
  EXPECT_EQ(trocar::ransac_required_iterations(0.0, 3, 0.99, 100), 100u);
  EXPECT_EQ(trocar::ransac_required_iterations(1e-9, 3, 0.99, 100), 100u);
  // w = 0.5, s = 4: log(0.01) / log(15 / 16) = 71.4.
  EXPECT_EQ(trocar::ransac_required_iterations(0.5, 4, 0.99, 1000), 72u);
}

Stats run_rigid(double outlier_ratio, int trials, std::uint64_t seed) {
  constexpr double sigma = 5e-4;  // 0.5 mm
  constexpr std::size_t n = 150;
  Rng scene_rng(seed);
  Rng ransac_rng(seed + 1000);
  trocar::RansacWorkspace ws;
  ws.reserve(n);
  trocar::RansacOptions opt;
  opt.threshold = 4 * sigma;  // |3-D Gaussian| < 4 sigma with probability 0.9989
  opt.max_iterations = 5000;
  Stats st;
  const RigidProblem problem;
  for (int k = 0; k < trials; ++k) {
    const RigidScene s = make_rigid_scene(scene_rng, n, outlier_ratio, sigma);
    const auto r = trocar::ransac(problem, std::span<const Pair3>(s.data), opt, ransac_rng, ws);
    if (!r) {
      ++st.failures;
      continue;
    }
    // First-order Kabsch errors: the rotation error dtheta (in frame a) has information
    // H = sum (|a_i'|^2 I - a_i' a_i'^T) / sigma^2 over the rotated centred points, and the
    // position of the centroid has covariance sigma^2 / n_in.
    Eigen::Vector3d ma = Eigen::Vector3d::Zero();
    for (std::size_t i = 0; i < s.n_in; ++i) ma += s.data[i].a;
    ma /= static_cast<double>(s.n_in);
    Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
    for (std::size_t i = 0; i < s.n_in; ++i) {
      const Eigen::Vector3d q = s.T_a_b.linear() * (s.data[i].a - ma);
      H += q.squaredNorm() * Eigen::Matrix3d::Identity() - q * q.transpose();
    }
    const Eigen::Vector3d dtheta =
        trocar::so3::log<double>(Eigen::Matrix3d(r->model.linear() * s.T_a_b.linear().transpose()));
    const Eigen::Vector3d dc = r->model * ma - s.T_a_b * ma;
    const double chi_rot = dtheta.dot(H * dtheta) / (sigma * sigma);
    const double chi_pos = dc.squaredNorm() * static_cast<double>(s.n_in) / (sigma * sigma);
    st.worst_model_chi2 = std::max({st.worst_model_chi2, chi_rot, chi_pos});
    std::size_t true_found = 0;
    for (std::size_t i : r->inliers) true_found += i < s.n_in ? 1 : 0;
    const double recall = static_cast<double>(true_found) / static_cast<double>(s.n_in);
    st.min_recall = std::min(st.min_recall, recall);
    st.mean_recall += recall / trials;
    st.min_precision = std::min(st.min_precision, static_cast<double>(true_found) / r->inlier_count);
    st.mean_rms_over_sigma += r->rms / sigma / trials;
    st.mean_hypotheses += static_cast<double>(r->hypotheses) / trials;
    st.mean_required += static_cast<double>(r->required_iterations) / trials;
  }
  return st;
}

// |3-D Gaussian| truncated at 4 sigma has RMS sqrt(3) sigma * 0.9975; fitting 6 parameters on
// 3 n_in residuals takes another factor sqrt(1 - 6 / (3 n_in)) (0.991 at 60 % of 150).
void expect_rigid_stats(const Stats& st) {
  print("rigid", st);
  EXPECT_EQ(st.failures, 0);
  EXPECT_LT(st.worst_model_chi2, kChi2_3);
  EXPECT_GT(st.mean_recall, 0.995);
  EXPECT_GT(st.min_recall, 0.95);
  EXPECT_EQ(st.min_precision, 1.0);
  EXPECT_NEAR(st.mean_rms_over_sigma, std::sqrt(3.0) * 0.99, 0.04);
}

TEST(Ransac, RigidTransformsWith30PercentOutliers) {
  expect_rigid_stats(run_rigid(0.3, 100, 33));
}

TEST(Ransac, RigidTransformsWith60PercentOutliers) {
  const Stats high = run_rigid(0.6, 100, 63);
  expect_rigid_stats(high);
  const Stats low = run_rigid(0.3, 100, 34);
  // log(0.01) / log(1 - w^3): 11 at w = 0.7, 70 at w = 0.4.
  EXPECT_LT(2 * low.mean_hypotheses, high.mean_hypotheses);
  EXPECT_LE(high.mean_hypotheses, 2 * 70.0);
}

// ---- errors, degeneracy, allocation ------------------------------------------------------------

TEST(Ransac, TooFewDataAndBadOptionsAreErrors) {
  const LineProblem problem;
  Rng rng(1);
  trocar::RansacWorkspace ws;
  const std::vector<Eigen::Vector2d> one{Eigen::Vector2d(0, 0)};
  trocar::RansacOptions opt;
  auto r = trocar::ransac(problem, std::span<const Eigen::Vector2d>(one), opt, rng, ws);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.code(), trocar::Errc::kInsufficientData);

  const std::vector<Eigen::Vector2d> two{Eigen::Vector2d(0, 0), Eigen::Vector2d(1, 0)};
  for (double bad : {0.0, -1.0, std::nan(""), std::numeric_limits<double>::infinity()}) {
    opt = {};
    opt.threshold = bad;
    r = trocar::ransac(problem, std::span<const Eigen::Vector2d>(two), opt, rng, ws);
    ASSERT_FALSE(r);
    EXPECT_EQ(r.code(), trocar::Errc::kInvalidArgument);
  }
  for (double bad : {0.0, 1.0, std::nan("")}) {
    opt = {};
    opt.confidence = bad;
    EXPECT_EQ(trocar::ransac(problem, std::span<const Eigen::Vector2d>(two), opt, rng, ws).code(),
              trocar::Errc::kInvalidArgument);
  }
  opt = {};
  opt.max_iterations = 0;
  EXPECT_EQ(trocar::ransac(problem, std::span<const Eigen::Vector2d>(two), opt, rng, ws).code(),
            trocar::Errc::kInvalidArgument);
}

TEST(Ransac, DegenerateSamplesAreSkippedAndCounted) {
  const LineProblem problem;
  Rng rng(2);
  trocar::RansacWorkspace ws;
  trocar::RansacOptions opt;
  opt.max_iterations = 50;
  // All points coincide: every sample is degenerate, no model can be found.
  const std::vector<Eigen::Vector2d> same(20, Eigen::Vector2d(0.3, 0.4));
  const auto r = trocar::ransac(problem, std::span<const Eigen::Vector2d>(same), opt, rng, ws);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.code(), trocar::Errc::kNotConverged);

  // Half the points coincide: samples of two of them are skipped and counted, the line is found.
  std::vector<Eigen::Vector2d> pts(20, Eigen::Vector2d(0, 0));
  for (int i = 0; i < 10; ++i) pts[static_cast<std::size_t>(i)] = Eigen::Vector2d(0.1 * (i + 1), 0.0);
  opt.max_iterations = 200;
  opt.min_iterations = 100;
  const auto ok = trocar::ransac(problem, std::span<const Eigen::Vector2d>(pts), opt, rng, ws);
  ASSERT_TRUE(ok);
  EXPECT_GT(ok->degenerate, 0u);
  EXPECT_EQ(ok->iterations, ok->hypotheses + ok->degenerate + ok->failed_fits);
  EXPECT_EQ(ok->inlier_count, 20u);
  EXPECT_NEAR(std::abs(ok->model.n.y()), 1.0, 1e-12);
  EXPECT_NEAR(ok->rms, 0.0, 1e-12);
}

TEST(Ransac, NonFiniteDataAreNeverInliers) {
  Rng scene_rng(6);
  LineScene s = make_line_scene(scene_rng, 100, 0.3, 0.005);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (std::size_t i = 0; i < 10; ++i) s.data[i * 7] = Eigen::Vector2d(nan, 0.1 * static_cast<double>(i));
  trocar::RansacWorkspace ws;
  Rng rng(7);
  trocar::RansacOptions opt;
  opt.threshold = 0.015;
  const auto r = trocar::ransac(LineProblem{}, std::span<const Eigen::Vector2d>(s.data), opt, rng, ws);
  ASSERT_TRUE(r);
  for (std::size_t i : r->inliers) EXPECT_TRUE(s.data[i].allFinite()) << i;
  EXPECT_TRUE(r->model.n.allFinite() && std::isfinite(r->model.c) && std::isfinite(r->rms));
  EXPECT_GT(r->inlier_count, 55u);  // 70 inliers, 10 of them (at most) replaced by NaN
}

TEST(Ransac, NoAllocationWithAReservedWorkspace) {
  Rng scene_rng(4);
  const RigidScene s = make_rigid_scene(scene_rng, 150, 0.5, 5e-4);
  const LineScene ls = make_line_scene(scene_rng, 200, 0.5, 0.005);
  trocar::RansacWorkspace ws;
  ws.reserve(200);
  Rng rng(5);
  trocar::RansacOptions opt;
  opt.threshold = 2e-3;
  trocar::RansacOptions line_opt;
  line_opt.threshold = 0.015;
  std::size_t inliers = 0;
  trocar::test::AllocationCounter counter;
  for (int k = 0; k < 5; ++k) {
    const auto r = trocar::ransac(RigidProblem{}, std::span<const Pair3>(s.data), opt, rng, ws);
    inliers += r ? r->inlier_count : 0;
    const auto l =
        trocar::ransac(LineProblem{}, std::span<const Eigen::Vector2d>(ls.data), line_opt, rng, ws);
    inliers += l ? l->inlier_count : 0;
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_GT(inliers, 5u * 150u);
}

}  // namespace
