// Ellipse fitting and the LED stage against the plain OpenCV way (cv::fitEllipse*, same points).
#include <benchmark/benchmark.h>

#include <opencv2/imgproc.hpp>
#include <random>
#include <trocar/geometry/ellipse.hpp>
#include <trocar/vision/led_stage.hpp>
#include <vector>

#include "render.hpp"

namespace {

using trocar::Vec2;
namespace tt = trocar::test;

// N points on a full arc of a fixed random ellipse, sigma = 0.5 px.
std::vector<Vec2<double>> points(int n) {
  std::mt19937 rng(7);
  auto e = tt::random_ellipse(rng, 20.0, 60.0);
  return tt::arc_points(e, 360.0, n, 0.3, 0.5, rng);
}

std::vector<cv::Point2f> cv_points(int n) {
  std::vector<cv::Point2f> out;
  for (const auto& p : points(n)) out.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()));
  return out;
}

void BM_FitDirect(benchmark::State& state) {
  const auto pts = points(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    auto r = trocar::geometry::fit_ellipse_direct<double>(pts, {}, false);
    benchmark::DoNotOptimize(r);
  }
}

void BM_FitDirectWithQuality(benchmark::State& state) {
  const auto pts = points(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    auto r = trocar::geometry::fit_ellipse_direct<double>(pts);
    benchmark::DoNotOptimize(r);
  }
}

void BM_FitGeometric(benchmark::State& state) {
  const auto pts = points(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    auto r = trocar::geometry::fit_ellipse_geometric<double>(pts);
    benchmark::DoNotOptimize(r);
  }
}

// An open arc, where the profile check runs: N points on a half arc of the same ellipse, 1 px.
std::vector<Vec2<double>> half_arc_points(int n) {
  std::mt19937 rng(7);
  auto e = tt::random_ellipse(rng, 20.0, 60.0);
  return tt::arc_points(e, 180.0, n, 0.3, 1.0, rng);
}

void BM_FitGeometricHalfArc(benchmark::State& state) {
  const auto pts = half_arc_points(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    auto r = trocar::geometry::fit_ellipse_geometric<double>(pts);
    if (!r) state.SkipWithError(r.error().message);
    benchmark::DoNotOptimize(r);
  }
}

// The same without the profile check (its cost is the difference).
void BM_FitGeometricHalfArcNoProfile(benchmark::State& state) {
  const auto pts = half_arc_points(static_cast<int>(state.range(0)));
  trocar::geometry::EllipseFitOptions<double> opt;
  opt.profile_max_arc_degrees = 0.0;
  for (auto _ : state) {
    auto r = trocar::geometry::fit_ellipse_geometric<double>(pts, opt);
    if (!r) state.SkipWithError(r.error().message);
    benchmark::DoNotOptimize(r);
  }
}

void BM_FitDirect_OpenCV(benchmark::State& state) {
  const auto pts = cv_points(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    auto r = cv::fitEllipseDirect(pts);
    benchmark::DoNotOptimize(r);
  }
}

void BM_FitAMS_OpenCV(benchmark::State& state) {
  const auto pts = cv_points(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    auto r = cv::fitEllipseAMS(pts);
    benchmark::DoNotOptimize(r);
  }
}

void BM_Fit_OpenCV(benchmark::State& state) {
  const auto pts = cv_points(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    auto r = cv::fitEllipse(pts);
    benchmark::DoNotOptimize(r);
  }
}

// Three LEDs (semi-axes 12 x 7 px) in the odd field of a PAL frame (768 x 288 field rows), blobs
// as the marker detector would hand them over; one call processes all three regions of interest.
void BM_LedStage(benchmark::State& state) {
  trocar::Image<float> field(768, 288, 0.0f);
  for (int k = 0; k < 3; ++k) {
    trocar::geometry::Ellipse<double> e;
    e.center = Vec2<double>(300.3 + 38.0 * k, 201.7 + 22.0 * k);
    e.a = 12.0;
    e.b = 7.0;
    e.angle = 2.1;
    tt::render_ellipse(field, e, 100.0f, 1, 2);
  }
  std::mt19937 rng(9);
  tt::add_noise(field, 1.0, rng);
  const auto blobs = tt::label_blobs(field, trocar::Field::Odd, 50.0f);
  trocar::vision::LedStage stage;
  for (auto _ : state) {
    auto r = stage.process(field.cview(), trocar::Field::Odd, blobs.blobs);
    if (!r) state.SkipWithError(r.error().message);
    benchmark::DoNotOptimize(r);
  }
}

}  // namespace

BENCHMARK(BM_FitDirect)->Arg(50)->Arg(200)->Arg(1000)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FitDirectWithQuality)->Arg(50)->Arg(200)->Arg(1000)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FitGeometric)->Arg(50)->Arg(200)->Arg(1000)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FitGeometricHalfArc)->Arg(50)->Arg(200)->Arg(1000)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FitGeometricHalfArcNoProfile)->Arg(50)->Arg(200)->Arg(1000)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FitDirect_OpenCV)->Arg(50)->Arg(200)->Arg(1000)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FitAMS_OpenCV)->Arg(50)->Arg(200)->Arg(1000)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Fit_OpenCV)->Arg(50)->Arg(200)->Arg(1000)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_LedStage)->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
