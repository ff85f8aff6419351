// One update of the instrument tracker (Agustinos 2014 §III.A, 1000 particles, tracking frames)
// beside the plain OpenCV way of finding straight borders on the same frame: Canny + HoughLines.
#include <benchmark/benchmark.h>

#include <opencv2/imgproc.hpp>
#include <trocar/sim/instrument_view.hpp>
#include <trocar/vision/instrument_tracker.hpp>

namespace {

using namespace trocar;

struct Frame {
  sim::PinholeCamera<double> cam =
      *sim::PinholeCamera<double>::create(sim::make_intrinsics<double>(720, 480, 70.0 * M_PI / 180.0));
  Image<std::uint8_t> img{720, 480};
  Vec3<double> insertion{0.09, 0.03, 0.01};
  Frame() {
    Rng rng(2);
    auto scene = *sim::InstrumentScene::create(
        sim::procedural_tissue(512, 512, rng), 0.35 / 512,
        se3::make_pose<double>(Mat3<double>::Identity(), Vec3<double>(0, 0, 0.13)));
    sim::SimInstrument ins;
    ins.insertion = insertion;
    const Vec3<double> end(0.005, 0.004, 0.07);
    ins.direction = (end - insertion).normalized();
    ins.depth_m = (end - insertion).norm() + ins.tip_length_m;
    scene.instruments.push_back(ins);
    (void)scene.render(cam, img.view(), rng);
  }
};

const Frame& frame() {
  static const Frame f;
  return f;
}

void BM_TrackerUpdate(benchmark::State& state) {
  const Frame& f = frame();
  vision::InstrumentTrackerConfig cfg;
  cfg.particles = static_cast<int>(state.range(0));
  auto tr = *vision::InstrumentTracker<double>::create(cfg, f.cam.intrinsics(), 1);
  (void)tr.set_insertion_point(f.insertion);
  (void)tr.update(f.img.cview());  // initialisation
  for (auto _ : state) {
    auto e = tr.update(f.img.cview());
    benchmark::DoNotOptimize(e);
  }
}
BENCHMARK(BM_TrackerUpdate)->Arg(500)->Arg(1000)->Arg(2000)->Arg(5000)->Unit(benchmark::kMillisecond);

void BM_OpenCvCannyHough(benchmark::State& state) {
  const Frame& f = frame();
  const cv::Mat m(480, 720, CV_8U, const_cast<std::uint8_t*>(f.img.data()));
  cv::Mat edges;
  std::vector<cv::Vec2f> lines;
  for (auto _ : state) {
    cv::Canny(m, edges, 40, 100);
    cv::HoughLines(edges, lines, 1, CV_PI / 720, 80);
    benchmark::DoNotOptimize(lines.data());
  }
}
BENCHMARK(BM_OpenCvCannyHough)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
