// Per-measurement cost of the cross-ratio depth (Krupa et al. eq. 1-2), its first-order sigma,
// the insertion depth (eq. 3-4), the o_q line intersection and the interaction matrix (eq. 17).
// These run every frame or control cycle; the goal is well under 1 us each. The plain OpenCV way
// (cv::fitLine on the LEDs, then the cross ratio by hand) is measured in the same binary.
#include <benchmark/benchmark.h>

#include <cmath>
#include <opencv2/imgproc.hpp>
#include <trocar/control/interaction.hpp>
#include <trocar/core/lie.hpp>
#include <trocar/geometry/cross_ratio.hpp>
#include <trocar/geometry/line.hpp>
#include <trocar/sim/camera.hpp>
#include <vector>

namespace {

namespace g = trocar::geometry;
using trocar::Mat3;
using trocar::Vec2;
using trocar::Vec3;

// One Fig. 8 configuration: 60 degrees between the optical axis and the tool, d0 = 30 mm,
// dC = 100 mm, LEDs 10 and 20 mm from the first one, PAL camera.
template <class S>
struct Fixture {
  Mat3<S> A = trocar::sim::pal_intrinsics<S>(S(1.0)).A();
  g::LedSpacing<S> spacing = *g::LedSpacing<S>::create(S(0.01), S(0.02));
  g::AxisImage<S> image;
  Fixture() {
    g::SensitivityConfig<S> c;
    c.angle = S(1.047);
    c.d0 = S(0.03);
    c.camera_distance = S(0.1);
    image = g::make_sensitivity_scene<S>(A, c, spacing)->image;
  }
};

template <class S>
void BM_MeasureDepth(benchmark::State& state) {
  Fixture<S> f;
  for (auto _ : state) {
    benchmark::DoNotOptimize(f.image);
    auto m = g::measure_depth<S>(f.image, f.spacing);
    benchmark::DoNotOptimize(m);
  }
}
BENCHMARK_TEMPLATE(BM_MeasureDepth, double);
BENCHMARK_TEMPLATE(BM_MeasureDepth, float);

template <class S>
void BM_DepthUncertainty(benchmark::State& state) {
  Fixture<S> f;
  for (auto _ : state) {
    benchmark::DoNotOptimize(f.image);
    auto u = g::depth_uncertainty<S>(f.image, f.spacing, S(0.5));
    benchmark::DoNotOptimize(u);
  }
}
BENCHMARK_TEMPLATE(BM_DepthUncertainty, double);
BENCHMARK_TEMPLATE(BM_DepthUncertainty, float);

// The plain OpenCV way: cv::fitLine through the LEDs, coordinates along it, eq. 1-2 by hand.
void BM_OpenCvFitLineDepth(benchmark::State& state) {
  Fixture<float> f;
  std::vector<cv::Point2f> leds(3);
  const double alpha = f.spacing.alpha(), beta = f.spacing.beta();
  for (auto _ : state) {
    benchmark::DoNotOptimize(f.image);
    leds[0] = {f.image.led1.x(), f.image.led1.y()};
    leds[1] = {f.image.led2.x(), f.image.led2.y()};
    leds[2] = {f.image.led3.x(), f.image.led3.y()};
    cv::Vec4f line;
    cv::fitLine(leds, line, cv::DIST_L2, 0, 0.01, 0.01);
    auto s = [&](const Vec2<float>& p) { return line[0] * (p.x() - line[2]) + line[1] * (p.y() - line[3]); };
    const double s0 = s(f.image.spot), s1 = s(f.image.led1), s2 = s(f.image.led2), s3 = s(f.image.led3);
    const double tau = ((s2 - s0) * (s3 - s1)) / ((s2 - s1) * (s3 - s0));
    double d0 = alpha * (1 - tau) / (tau - beta);
    benchmark::DoNotOptimize(d0);
  }
}
BENCHMARK(BM_OpenCvFitLineDepth);

void BM_MeasureInsertion(benchmark::State& state) {
  Fixture<double> f;
  // o_q far along the LED line beyond p3.
  const Vec2<double> oq = f.image.led3 + 20.0 * (f.image.led3 - f.image.led1);
  g::DepthOptions<double> opt;
  for (auto _ : state) {
    benchmark::DoNotOptimize(f.image);
    auto m = g::measure_insertion<double>(f.image.led1, f.image.led2, f.image.led3, oq, f.spacing, opt);
    benchmark::DoNotOptimize(m);
  }
}
BENCHMARK(BM_MeasureInsertion);

void BM_IntersectLines(benchmark::State& state) {
  const Vec2<double> x(-600.0, 900.0);
  std::vector<g::Line2<double>> lines;
  for (int i = 0; i < state.range(0); ++i) {
    const double a = 0.2 + 0.15 * i;
    lines.push_back(*g::Line2<double>::through(x, x + Vec2<double>(std::cos(a), std::sin(a))));
  }
  for (auto _ : state) {
    auto r = g::intersect_lines<double>(lines);
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_IntersectLines)->Arg(2)->Arg(8);

// o_q from four tool poses (two weighted passes); done once per displacement sequence. The poses
// are the fixture's image rotated about a point o_q on its axis, so that every axis meets there.
void BM_EstimateIncisionImage(benchmark::State& state) {
  Fixture<double> f;
  const Vec2<double> oq = f.image.led3 + 10.0 * (f.image.led3 - f.image.led1);
  std::vector<g::AxisImage<double>> poses(4, f.image);
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const Eigen::Rotation2D<double> R(0.1 * static_cast<double>(i));
    for (auto* p : {&poses[i].spot, &poses[i].led1, &poses[i].led2, &poses[i].led3}) *p = oq + R * (*p - oq);
  }
  const auto check = g::estimate_incision_image<double>(poses, 0.5);
  if (!check || (check->point - oq).norm() > 1e-6) {
    state.SkipWithError("estimate_incision_image did not recover o_q");
    return;
  }
  for (auto _ : state) {
    auto r = g::estimate_incision_image<double>(poses, 0.5);
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_EstimateIncisionImage);

void BM_LaparoscopeInteraction(benchmark::State& state) {
  const Mat3<double> A = trocar::sim::pal_intrinsics<double>(1.0).A();
  const Mat3<double> R = trocar::so3::exp<double>(Vec3<double>(0.3, -0.2, 0.5));
  const Vec2<double> p(300, 200);
  for (auto _ : state) {
    benchmark::DoNotOptimize(p);
    auto J = trocar::control::laparoscope_interaction<double>(A, R, 0.2, 0.1, p);
    benchmark::DoNotOptimize(J);
  }
}
BENCHMARK(BM_LaparoscopeInteraction);

}  // namespace

BENCHMARK_MAIN();
