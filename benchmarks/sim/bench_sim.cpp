// Rendered frames per second of the simulated endoscope, one thread: PAL and 1080p, grey and BGR,
// with breathing, a moving marker-less instrument, speckles and noise. Goal: >= 200 PAL frames/s,
// so that the simulator never slows closed-loop tests.
#include <benchmark/benchmark.h>

#include <trocar/sim/endoscope.hpp>

namespace {

using namespace trocar;

sim::EndoscopeScene make_scene(int width, int height) {
  sim::EndoscopeConfig c;
  c.intrinsics = sim::make_intrinsics<double>(width, height, 1.0);
  c.specular_radius_px = 26.0 * width / 768.0;
  auto scene = sim::EndoscopeScene::make_default(1, c);
  if (!scene) std::abort();
  sim::Cylinder cyl;
  cyl.tip = Vec3<double>(-0.01, 0.015, 0.09);
  cyl.axis = Vec3<double>(-0.6, 0.5, -0.6).normalized();
  cyl.velocity = Vec3<double>(0.05, 0.0, 0.0);
  scene->set_instruments({cyl});
  return std::move(*scene);
}

void BM_RenderGrey(benchmark::State& state) {
  const int w = static_cast<int>(state.range(0)), h = static_cast<int>(state.range(1));
  sim::EndoscopeScene scene = make_scene(w, h);
  Image<std::uint8_t> img(w, h);
  sim::FrameTruth truth;
  double t = 0.0;
  for (auto _ : state) {
    if (!scene.render(t, img.view(), &truth)) state.SkipWithError("render failed");
    benchmark::DoNotOptimize(img.data());
    t += 0.04;
  }
  state.counters["frames/s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_RenderGrey)->Args({768, 572})->Args({1920, 1080})->Unit(benchmark::kMillisecond);

void BM_RenderBgr(benchmark::State& state) {
  const int w = static_cast<int>(state.range(0)), h = static_cast<int>(state.range(1));
  sim::EndoscopeScene scene = make_scene(w, h);
  Image<sim::Bgr> img(w, h);
  double t = 0.0;
  for (auto _ : state) {
    if (!scene.render_bgr(t, img.view())) state.SkipWithError("render failed");
    benchmark::DoNotOptimize(img.data());
    t += 0.04;
  }
  state.counters["frames/s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_RenderBgr)->Args({768, 572})->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
