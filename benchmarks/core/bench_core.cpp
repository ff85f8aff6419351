// Cost of core's seeded draws against the std:: distributions on the same engine, and of a RANSAC
// fit against the plain OpenCV way: 3-D rigid registration of 150 pairs with 30 % and 60 %
// outliers (trocar::ransac with a Kabsch refit vs cv::estimateAffine3D's RANSAC, a 12-parameter
// affine model on 4-point samples), and 2-D lines of 200 points (trocar::ransac vs cv::fitLine
// with the Huber M-estimator, which breaks down at 60 %). The rotation error is a counter.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <trocar/core/random.hpp>
#include <trocar/core/ransac.hpp>
#include <vector>

#include "../../tests/core/ransac_problems.hpp"

namespace {

namespace tt = trocar::test;

void BM_RngUniform(benchmark::State& state) {
  trocar::Rng rng(1);
  for (auto _ : state) benchmark::DoNotOptimize(rng.uniform());
}
BENCHMARK(BM_RngUniform);

void BM_StdUniform(benchmark::State& state) {
  std::mt19937_64 engine(1);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (auto _ : state) benchmark::DoNotOptimize(u(engine));
}
BENCHMARK(BM_StdUniform);

void BM_RngNormal(benchmark::State& state) {
  trocar::Rng rng(1);
  for (auto _ : state) benchmark::DoNotOptimize(rng.normal());
}
BENCHMARK(BM_RngNormal);

void BM_StdNormal(benchmark::State& state) {
  std::mt19937_64 engine(1);
  std::normal_distribution<double> n(0.0, 1.0);
  for (auto _ : state) benchmark::DoNotOptimize(n(engine));
}
BENCHMARK(BM_StdNormal);

constexpr double kSigma3 = 5e-4;
constexpr double kSigma2 = 0.005;

double rotation_error(const Eigen::Matrix3d& R, const trocar::Pose3d& truth) {
  return trocar::so3::angle_between<double>(R, Eigen::Matrix3d(truth.linear()));
}

void BM_RansacRigid(benchmark::State& state) {
  trocar::Rng scene_rng(7);
  const tt::RigidScene s =
      tt::make_rigid_scene(scene_rng, 150, static_cast<double>(state.range(0)) / 100, kSigma3);
  trocar::RansacWorkspace ws;
  ws.reserve(s.data.size());
  trocar::RansacOptions opt;
  opt.threshold = 4 * kSigma3;
  trocar::Rng rng(8);
  double err = 0, iters = 0;
  for (auto _ : state) {
    const auto r = trocar::ransac(tt::RigidProblem{}, std::span<const tt::Pair3>(s.data), opt, rng, ws);
    if (!r) {
      state.SkipWithError("ransac failed");
      break;
    }
    err += rotation_error(Eigen::Matrix3d(r->model.linear()), s.T_a_b);
    iters += static_cast<double>(r->hypotheses);
    benchmark::DoNotOptimize(r->inlier_count);
  }
  state.counters["rot_err_mrad"] = benchmark::Counter(1e3 * err, benchmark::Counter::kAvgIterations);
  state.counters["hypotheses"] = benchmark::Counter(iters, benchmark::Counter::kAvgIterations);
}
BENCHMARK(BM_RansacRigid)->Arg(30)->Arg(60)->Unit(benchmark::kMicrosecond);

void BM_OpenCVEstimateAffine3D(benchmark::State& state) {
  trocar::Rng scene_rng(7);
  const tt::RigidScene s =
      tt::make_rigid_scene(scene_rng, 150, static_cast<double>(state.range(0)) / 100, kSigma3);
  std::vector<cv::Point3d> src, dst;
  for (const auto& p : s.data) {
    src.emplace_back(p.a.x(), p.a.y(), p.a.z());
    dst.emplace_back(p.b.x(), p.b.y(), p.b.z());
  }
  cv::setRNGSeed(8);
  double err = 0;
  for (auto _ : state) {
    cv::Mat affine, inliers;
    const int ok = cv::estimateAffine3D(src, dst, affine, inliers, 4 * kSigma3, 0.99);
    if (!ok) {
      state.SkipWithError("estimateAffine3D failed");
      break;
    }
    Eigen::Matrix3d M;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) M(i, j) = affine.at<double>(i, j);
    // The nearest rotation to the affine part, to compare like with like.
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
    err += rotation_error(svd.matrixU() * svd.matrixV().transpose(), s.T_a_b);
    benchmark::DoNotOptimize(inliers.data);
  }
  state.counters["rot_err_mrad"] = benchmark::Counter(1e3 * err, benchmark::Counter::kAvgIterations);
}
BENCHMARK(BM_OpenCVEstimateAffine3D)->Arg(30)->Arg(60)->Unit(benchmark::kMicrosecond);

double angle_error(const Eigen::Vector2d& n_est, const Eigen::Vector2d& n_true) {
  return std::abs(std::asin(std::clamp(n_est.x() * n_true.y() - n_est.y() * n_true.x(), -1.0, 1.0)));
}

void BM_RansacLine(benchmark::State& state) {
  trocar::Rng scene_rng(9);
  const tt::LineScene s =
      tt::make_line_scene(scene_rng, 200, static_cast<double>(state.range(0)) / 100, kSigma2);
  trocar::RansacWorkspace ws;
  ws.reserve(s.data.size());
  trocar::RansacOptions opt;
  opt.threshold = 3 * kSigma2;
  trocar::Rng rng(10);
  double err = 0;
  for (auto _ : state) {
    const auto r = trocar::ransac(tt::LineProblem{}, std::span<const Eigen::Vector2d>(s.data), opt, rng, ws);
    if (!r) {
      state.SkipWithError("ransac failed");
      break;
    }
    err += angle_error(r->model.n, s.truth.n);
    benchmark::DoNotOptimize(r->inlier_count);
  }
  state.counters["angle_err_mrad"] = benchmark::Counter(1e3 * err, benchmark::Counter::kAvgIterations);
}
BENCHMARK(BM_RansacLine)->Arg(30)->Arg(60)->Unit(benchmark::kMicrosecond);

void BM_OpenCVFitLineHuber(benchmark::State& state) {
  trocar::Rng scene_rng(9);
  const tt::LineScene s =
      tt::make_line_scene(scene_rng, 200, static_cast<double>(state.range(0)) / 100, kSigma2);
  std::vector<cv::Point2f> pts;
  for (const auto& p : s.data) pts.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()));
  double err = 0;
  for (auto _ : state) {
    cv::Vec4f line;
    cv::fitLine(pts, line, cv::DIST_HUBER, 0, 0.01, 0.01);
    err += angle_error(Eigen::Vector2d(-line[1], line[0]), s.truth.n);
    benchmark::DoNotOptimize(line);
  }
  state.counters["angle_err_mrad"] = benchmark::Counter(1e3 * err, benchmark::Counter::kAvgIterations);
}
BENCHMARK(BM_OpenCVFitLineHuber)->Arg(30)->Arg(60)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
