// bench_calib: hand-eye closed forms and the Ceres refinement against cv::calibrateHandEye on the
// same synthetic stations (5-20° apart, 0.5°/0.5 mm noise), N = 10, 100, 4000; ViSP where found.
#include <benchmark/benchmark.h>

#include <map>
#include <trocar/calib/hand_eye.hpp>
#include <trocar/calib/hand_eye_ceres.hpp>

#include "../../tests/calib/opencv_ref.hpp"
#include "../../tests/calib/scene.hpp"
#ifdef TROCAR_HAVE_VISP
#include "visp_ref.hpp"
#endif

namespace {

using trocar::calib::EyeInHandSamples;
using trocar::calib::HandEyeMethod;
using trocar::test::HandEyeScene;
using trocar::test::kDeg;

const HandEyeScene& scene(int n) {
  static std::map<int, HandEyeScene> cache;
  auto it = cache.find(n);
  if (it == cache.end())
    it = cache.emplace(n, HandEyeScene::make(7, n, 5 * kDeg, 20 * kDeg, 0.5 * kDeg, 0.5e-3, false)).first;
  return it->second;
}

void report(benchmark::State& state, const HandEyeScene& s, const trocar::Pose3d& X) {
  state.counters["rot_err_deg"] = trocar::test::rotation_error(X, s.X) / kDeg;
  state.counters["trans_err_mm"] = trocar::test::translation_error(X, s.X) * 1e3;
}

template <HandEyeMethod M>
void BM_HandEye(benchmark::State& state) {
  const HandEyeScene& s = scene(static_cast<int>(state.range(0)));
  trocar::calib::HandEyeOptions o;
  o.method = M;
  trocar::Pose3d X;
  for (auto _ : state) {
    auto r = trocar::calib::calibrate_hand_eye(EyeInHandSamples<double>{s.T_base_flange, s.T_cam_target}, o);
    if (!r) state.SkipWithError(r.error().message);
    X = r->T_flange_cam;
    benchmark::DoNotOptimize(X);
  }
  report(state, s, X);
}

// The whole chain: Park–Martin closed form, then the refinement; variants for the time breakdown.
enum class RefineVariant { kDefault, kAutoDiff, kNoCovariance };

template <RefineVariant V>
void BM_HandEyeRefine(benchmark::State& state) {
  const HandEyeScene& s = scene(static_cast<int>(state.range(0)));
  trocar::calib::HandEyeRefineOptions ro;
  if (V == RefineVariant::kAutoDiff) ro.jacobian = trocar::calib::HandEyeJacobian::kAutoDiff;
  if (V == RefineVariant::kNoCovariance) ro.compute_covariance = false;
  trocar::Pose3d X;
  int iterations = 0;
  for (auto _ : state) {
    const EyeInHandSamples<double> in{s.T_base_flange, s.T_cam_target};
    auto init = trocar::calib::calibrate_hand_eye(in);
    if (!init) state.SkipWithError(init.error().message);
    auto r = trocar::calib::refine_hand_eye(in, *init, ro);
    if (!r) state.SkipWithError(r.error().message);
    X = r->X;
    iterations = r->iterations;
    benchmark::DoNotOptimize(X);
  }
  report(state, s, X);
  state.counters["iterations"] = iterations;
}

template <cv::HandEyeCalibrationMethod M>
void BM_HandEye_OpenCV(benchmark::State& state) {
  const HandEyeScene& s = scene(static_cast<int>(state.range(0)));
  trocar::Pose3d X;
  for (auto _ : state) {
    X = trocar::test::opencv_hand_eye(s.T_base_flange, s.T_cam_target, M);
    benchmark::DoNotOptimize(X);
  }
  report(state, s, X);
}

#ifdef TROCAR_HAVE_VISP
void BM_HandEye_ViSP(benchmark::State& state) {
  const HandEyeScene& s = scene(static_cast<int>(state.range(0)));
  trocar::Pose3d X;
  for (auto _ : state) {
    if (!trocar::bench::visp_hand_eye(s.T_base_flange, s.T_cam_target, X)) state.SkipWithError("ViSP failed");
    benchmark::DoNotOptimize(X);
  }
  report(state, s, X);
}
#endif

}  // namespace

BENCHMARK(BM_HandEye<HandEyeMethod::kTsai>)
    ->Name("BM_HandEyeTsai")
    ->Arg(10)
    ->Arg(100)
    ->Arg(4000)
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_HandEye<HandEyeMethod::kPark>)
    ->Name("BM_HandEyePark")
    ->Arg(10)
    ->Arg(100)
    ->Arg(4000)
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_HandEye<HandEyeMethod::kDaniilidis>)
    ->Name("BM_HandEyeDaniilidis")
    ->Arg(10)
    ->Arg(100)
    ->Arg(4000)
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_HandEye<HandEyeMethod::kLinearAXYB>)
    ->Name("BM_HandEyeAXYB")
    ->Arg(10)
    ->Arg(100)
    ->Arg(4000)
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_HandEyeRefine<RefineVariant::kDefault>)
    ->Name("BM_HandEyeRefine")
    ->Arg(10)
    ->Arg(100)
    ->Arg(4000)
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_HandEyeRefine<RefineVariant::kAutoDiff>)
    ->Name("BM_HandEyeRefineAutoDiff")
    ->Arg(10)
    ->Arg(100)
    ->Arg(4000)
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_HandEyeRefine<RefineVariant::kNoCovariance>)
    ->Name("BM_HandEyeRefineNoCovariance")
    ->Arg(4000)
    ->Unit(benchmark::kMillisecond);
// OpenCV forms all N(N-1)/2 pairs: skipped above N = 1000 (minutes at N = 4000).
BENCHMARK(BM_HandEye_OpenCV<cv::CALIB_HAND_EYE_TSAI>)
    ->Name("BM_HandEyeTsai_OpenCV")
    ->Arg(10)
    ->Arg(100)
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_HandEye_OpenCV<cv::CALIB_HAND_EYE_PARK>)
    ->Name("BM_HandEyePark_OpenCV")
    ->Arg(10)
    ->Arg(100)
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_HandEye_OpenCV<cv::CALIB_HAND_EYE_DANIILIDIS>)
    ->Name("BM_HandEyeDaniilidis_OpenCV")
    ->Arg(10)
    ->Arg(100)
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_HandEye_OpenCV<cv::CALIB_HAND_EYE_HORAUD>)
    ->Name("BM_HandEyeHoraud_OpenCV")
    ->Arg(10)
    ->Arg(100)
    ->Unit(benchmark::kMillisecond);

#ifdef TROCAR_HAVE_VISP
// ViSP also forms all pairs (and refines them by virtual visual servoing): N = 10 and 100 only.
BENCHMARK(BM_HandEye_ViSP)->Name("BM_HandEye_ViSP")->Arg(10)->Arg(100)->Unit(benchmark::kMillisecond);
#endif

BENCHMARK_MAIN();
