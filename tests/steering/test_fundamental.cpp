// Tests of the fundamental matrices (trocar/geometry/fundamental.hpp): the epipolar constraint of
// Tamadazte 2014 eq. (2), (9)-(10) from (R, t), the transfer of §V.A, and the 8-point estimator, plain
// and inside RANSAC, cross-checked against cv::findFundamentalMat on noisy scenes with outliers.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <trocar/core/lie.hpp>
#include <trocar/core/random.hpp>
#include <trocar/geometry/fundamental.hpp>
#include <vector>

#include "alloc_counter.hpp"

namespace {

using namespace trocar;
using geometry::Correspondence;

#ifdef TROCAR_SANITIZE
constexpr int kScenes = 5;
#else
constexpr int kScenes = 40;
#endif

/// A random two-view scene: camera j at T_i_j (10-40 mm baseline, up to 15 degrees), points
/// 40-80 mm in front of camera i that both see (640 x 480, f = 800 px).
struct TwoViews {
  Mat3<double> A;
  Pose3d T_i_j;
  std::vector<Correspondence<double>> exact;
  Mat3<double> F;
};

TwoViews random_two_views(Rng& rng, int n) {
  TwoViews s;
  s.A << 800, 0, 319.5, 0, 800, 239.5, 0, 0, 1;
  for (;;) {
    const Vec3<double> w(rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25));
    const Vec3<double> t(rng.uniform(-0.04, 0.04), rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01));
    if (t.norm() < 0.01) continue;
    s.T_i_j = se3::make_pose<double>(so3::exp<double>(w), t);
    break;
  }
  const Pose3d T_j_i = s.T_i_j.inverse();
  while (static_cast<int>(s.exact.size()) < n) {
    const Vec3<double> X_i(rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.02), rng.uniform(0.04, 0.08));
    const Vec3<double> X_j = T_j_i * X_i;
    if (X_j.z() < 0.01) continue;
    const Vec3<double> pi = s.A * X_i, pj = s.A * X_j;
    Correspondence<double> c{pi.hnormalized(), pj.hnormalized()};
    if (c.p_i.x() < 0 || c.p_i.x() > 639 || c.p_i.y() < 0 || c.p_i.y() > 479) continue;
    if (c.p_j.x() < 0 || c.p_j.x() > 639 || c.p_j.y() < 0 || c.p_j.y() > 479) continue;
    s.exact.push_back(c);
  }
  s.F = *geometry::fundamental_from_pose<double>(s.A, s.A, s.T_i_j);
  return s;
}

std::vector<Correspondence<double>> add_noise(const std::vector<Correspondence<double>>& in, double sigma,
                                              Rng& rng) {
  std::vector<Correspondence<double>> out = in;
  for (auto& c : out) {
    c.p_i += sigma * Vec2<double>(rng.normal(), rng.normal());
    c.p_j += sigma * Vec2<double>(rng.normal(), rng.normal());
  }
  return out;
}

/// RMS Sampson distance of the exact correspondences to F: how well F explains the true geometry.
double rms_to_truth(const Mat3<double>& F, const std::vector<Correspondence<double>>& exact) {
  double s = 0.0;
  for (const auto& c : exact) {
    const double d = geometry::sampson_distance<double>(F, c.p_i, c.p_j);
    s += d * d;
  }
  return std::sqrt(s / static_cast<double>(exact.size()));
}

/// OpenCV's F for p_i^T F p_j = 0: points1 = p_j, points2 = p_i.
Mat3<double> opencv_fundamental(const std::vector<Correspondence<double>>& data, int method,
                                double threshold) {
  std::vector<cv::Point2d> pj, pi;
  for (const auto& c : data) {
    pj.emplace_back(c.p_j.x(), c.p_j.y());
    pi.emplace_back(c.p_i.x(), c.p_i.y());
  }
  const cv::Mat F = cv::findFundamentalMat(pj, pi, method, threshold, 0.999);
  Mat3<double> out = Mat3<double>::Zero();
  if (F.rows != 3 || F.cols != 3) return out;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out(r, c) = F.at<double>(r, c);
  return out;
}

TEST(Fundamental, FromPoseSatisfiesTheEpipolarConstraintAndHasRankTwo) {
  Rng rng(3);
  for (int s = 0; s < kScenes; ++s) {
    const TwoViews v = random_two_views(rng, 30);
    const Eigen::JacobiSVD<Mat3<double>> svd(v.F);
    EXPECT_LT(svd.singularValues()(2), 1e-12 * svd.singularValues()(0));
    for (const auto& c : v.exact) EXPECT_LT(geometry::sampson_distance<double>(v.F, c.p_i, c.p_j), 1e-8);
    // The epipolar line of p_j passes through p_i, in pixels.
    const auto l = geometry::epipolar_line<double>(v.F, v.exact[0].p_j);
    ASSERT_TRUE(l);
    EXPECT_LT(std::abs(l->dot(v.exact[0].p_i.homogeneous())), 1e-8);
  }
}

TEST(Fundamental, LaserFundamentalHoldsForTheBeamDirection) {
  // The virtual camera of the laser (Tamadazte 2014 eq. (7), (10)): 0z^T 0F_j p_j = 0 for the beam
  // direction z of any point seen by camera j.
  Rng rng(4);
  const TwoViews v = random_two_views(rng, 20);
  const auto F0 = geometry::laser_fundamental<double>(v.A, v.T_i_j);
  ASSERT_TRUE(F0);
  const Pose3d T_j_0 = v.T_i_j.inverse();
  for (const auto& c : v.exact) {
    const Vec3<double> X_0 = (v.A.inverse() * c.p_i.homogeneous()) * 0.05;  // a point on the ray of p_i
    const Vec3<double> z = X_0.normalized();
    const Vec2<double> pj = (v.A * (T_j_0 * X_0)).hnormalized();
    EXPECT_LT(std::abs(z.dot(*F0 * pj.homogeneous())) / (*F0 * pj.homogeneous()).norm(), 1e-12);
  }
}

TEST(Fundamental, BadInputIsRefused) {
  const Mat3<double> A = Mat3<double>::Identity();
  EXPECT_EQ(geometry::fundamental_from_pose<double>(A, A, Pose3d::Identity()).error().code,
            Errc::kDegenerate);
  Mat3<double> Z = A;
  Z(0, 0) = 0.0;
  Pose3d T = Pose3d::Identity();
  T.translation() = Vec3<double>(0.01, 0, 0);
  EXPECT_EQ(geometry::fundamental_from_pose<double>(Z, A, T).error().code, Errc::kSingular);
  T.translation().x() = std::nan("");
  EXPECT_EQ(geometry::fundamental_from_pose<double>(A, A, T).error().code, Errc::kNotFinite);
  // The epipole has no epipolar line: F e = 0 for e = (A t) of camera i seen from j.
  Rng rng(5);
  const TwoViews v = random_two_views(rng, 10);
  const Vec3<double> e_j = v.A * (v.T_i_j.inverse().translation());  // camera i's centre in image j
  EXPECT_EQ(geometry::epipolar_line<double>(v.F, Vec2<double>(e_j.hnormalized())).error().code,
            Errc::kDegenerate);
  std::vector<Correspondence<double>> few(v.exact.begin(), v.exact.begin() + 7);
  EXPECT_EQ(geometry::fundamental_8point<double>(few).error().code, Errc::kInsufficientData);
  // All points on one line in both images: the design does not fix F.
  std::vector<Correspondence<double>> line;
  for (int k = 0; k < 12; ++k)
    line.push_back({Vec2<double>(10.0 * k, 5.0 * k + 1.0), Vec2<double>(7.0 * k + 3.0, 2.0 * k)});
  EXPECT_EQ(geometry::fundamental_8point<double>(line).error().code, Errc::kDegenerate);
  std::vector<Correspondence<double>> nan = v.exact;
  nan[3].p_i.x() = std::nan("");
  EXPECT_FALSE(geometry::fundamental_8point<double>(nan));
}

TEST(Fundamental, TransferLandsOnTheTrueSpotAndTheAnchoredOneOnTheCurrentSpot) {
  Rng rng(6);
  for (int s = 0; s < kScenes; ++s) {
    const TwoViews v = random_two_views(rng, 2);
    const Correspondence<double>& c = v.exact[0];
    // A hint off the epipolar line by any amount along its normal comes back to the true spot.
    const auto l = geometry::epipolar_line_transposed<double>(v.F, c.p_i);
    ASSERT_TRUE(l);
    const Vec2<double> hint = c.p_j + rng.uniform(-50, 50) * l->head<2>();
    const auto t = geometry::transfer_point<double>(v.F, c.p_i, hint);
    ASSERT_TRUE(t);
    EXPECT_LT((*t - c.p_j).norm(), 1e-6);
    // With a wrong F the anchored transfer of the current spot is the current spot.
    const Mat3<double> Fw = v.F + 1e-3 * v.F.norm() * Mat3<double>::Random();
    const auto a = geometry::transfer_point_anchored<double>(Fw, c.p_i, c.p_i, c.p_j);
    ASSERT_TRUE(a);
    EXPECT_LT((*a - c.p_j).norm(), 1e-9);
    // With the exact F the anchored transfer lies on the target's epipolar line.
    const auto b = geometry::transfer_point_anchored<double>(v.F, v.exact[1].p_i, c.p_i, c.p_j);
    ASSERT_TRUE(b);
    EXPECT_LT(geometry::sampson_distance<double>(v.F, v.exact[1].p_i, *b), 1e-6);
  }
}

TEST(Fundamental, EightPointOnNoisyScenesIsAsGoodAsOpenCv) {
  // 60 correspondences with 0.5 px noise: F explains the true points to a fraction of the noise,
  // no worse than cv::findFundamentalMat(FM_8POINT) on the same data.
  Rng rng(7);
  const double sigma = 0.5;
  double ours = 0.0, theirs = 0.0;
  for (int s = 0; s < kScenes; ++s) {
    const TwoViews v = random_two_views(rng, 60);
    const auto noisy = add_noise(v.exact, sigma, rng);
    const auto e = geometry::fundamental_8point<double>(noisy);
    ASSERT_TRUE(e);
    const Eigen::JacobiSVD<Mat3<double>> svd(e->F);
    EXPECT_LT(svd.singularValues()(2), 1e-9 * svd.singularValues()(0));
    EXPECT_NEAR(e->F.norm(), 1.0, 1e-12);
    EXPECT_LT(e->null_ratio, 0.1);
    // The residual of the noisy data: about sigma (Sampson distance of two noisy points ~ sigma).
    EXPECT_LT(e->rms_sampson, 2.0 * sigma);
    const double r = rms_to_truth(e->F, v.exact);
    const double rc = rms_to_truth(opencv_fundamental(noisy, cv::FM_8POINT, 0.0), v.exact);
    EXPECT_LT(r, sigma);
    ours += r;
    theirs += rc;
  }
  std::printf(
      "8-point, 60 matches, 0.5 px: RMS Sampson distance of the true points %.3f px (OpenCV FM_8POINT "
      "%.3f)\n",
      ours / kScenes, theirs / kScenes);
  EXPECT_LT(ours, 1.05 * theirs + 1e-9);
}

TEST(Fundamental, EightPointInFloatExplainsExactData) {
  Rng rng(10);
  for (int s = 0; s < kScenes; ++s) {
    const TwoViews v = random_two_views(rng, 30);
    std::vector<Correspondence<float>> f;
    for (const auto& c : v.exact) f.push_back({c.p_i.cast<float>(), c.p_j.cast<float>()});
    const auto e = geometry::fundamental_8point<float>(f);
    ASSERT_TRUE(e);
    // Float has 24 bits (6e-8 relative); the normal equations square the conditioning: measured
    // at most 2.4e-4 px over the scenes.
    EXPECT_LT(rms_to_truth(e->F.cast<double>(), v.exact), 2e-3);
  }
}

TEST(Fundamental, RansacFindsTheInliersAmongThirtyPercentOutliersLikeOpenCv) {
  Rng rng(8);
  const double sigma = 0.3;
  RansacWorkspace ws;
  ws.reserve(200);
  double ours = 0.0, theirs = 0.0;
  for (int s = 0; s < kScenes; ++s) {
    const TwoViews v = random_two_views(rng, 140);
    auto data = add_noise(v.exact, sigma, rng);
    std::vector<bool> outlier(data.size(), false);
    for (std::size_t k = 0; k < data.size(); ++k) {
      if (rng.uniform() < 0.3) {
        data[k].p_j = Vec2<double>(rng.uniform(0, 639), rng.uniform(0, 479));
        outlier[k] = geometry::sampson_distance<double>(v.F, data[k].p_i, data[k].p_j) > 3.0;
      }
    }
    RansacOptions opt;
    opt.threshold = 1.0;  // 3.3 sigma
    opt.confidence = 0.999;
    opt.max_iterations = 5000;
    const auto e = geometry::estimate_fundamental<double>(data, opt, rng, ws);
    ASSERT_TRUE(e);
    std::size_t true_in = 0, kept_in = 0, kept_out = 0;
    for (std::size_t k = 0; k < data.size(); ++k) {
      const bool in = geometry::sampson_distance<double>(e->F, data[k].p_i, data[k].p_j) <= opt.threshold;
      if (!outlier[k]) ++true_in;
      if (in && !outlier[k]) ++kept_in;
      if (in && outlier[k]) ++kept_out;
    }
    EXPECT_GT(static_cast<double>(kept_in), 0.9 * static_cast<double>(true_in));
    EXPECT_LT(static_cast<double>(kept_out), 0.05 * static_cast<double>(data.size()));
    EXPECT_EQ(e->inliers, kept_in + kept_out);
    EXPECT_LT(e->rms_sampson, opt.threshold);
    // Per scene within 1.5 sigma of the truth (a scene with little depth relief fixes F less well),
    // and on average at least as close as OpenCV's RANSAC (measured: 0.09 px against 0.34 px).
    const double r = rms_to_truth(e->F, v.exact);
    EXPECT_LT(r, 1.5 * sigma);
    ours += r;
    const double rc = rms_to_truth(opencv_fundamental(data, cv::FM_RANSAC, opt.threshold), v.exact);
    theirs += rc;
  }
  std::printf(
      "RANSAC, 140 matches, 30 %% outliers, 0.3 px: RMS Sampson distance of the true points %.3f px (OpenCV "
      "FM_RANSAC %.3f)\n",
      ours / kScenes, theirs / kScenes);
  EXPECT_LT(ours, theirs);
  EXPECT_LT(ours / kScenes, 0.5 * sigma);
}

TEST(Fundamental, RansacAllocatesNothingWithAReservedWorkspace) {
  Rng rng(9);
  const TwoViews v = random_two_views(rng, 100);
  const auto data = add_noise(v.exact, 0.3, rng);
  RansacWorkspace ws;
  ws.reserve(data.size());
  RansacOptions opt;
  opt.threshold = 1.0;
  test::AllocationCounter counter;
  const auto e =
      geometry::estimate_fundamental<double>(std::span<const Correspondence<double>>(data), opt, rng, ws);
  EXPECT_EQ(counter.count(), 0u);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->inliers, data.size());
}

}  // namespace
