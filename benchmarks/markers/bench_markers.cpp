// Speed of the whole marker detection (filter on both fields, combing suppression, blobs,
// centres) beside the plain OpenCV way (sepFilter2D to 16 bit, compare per field, the same
// matching, connectedComponentsWithStats) and the memory floor (memcpy of the frame). One thread.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstring>
#include <ctime>
#include <map>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <utility>
#include <vector>

#include "patterns.hpp"
#include "real_scenes.hpp"
#include "trocar/opencv/markers_opencv.hpp"
#include "trocar/vision/combing.hpp"
#include "trocar/vision/marker_detector.hpp"

namespace {

using namespace trocar;
using namespace trocar::vision;

/// A frame of the given size: smooth background, noise 2, four laser spots (even field), three
/// LEDs (odd field) and an edge moving 1.5 px between the fields (combing): a short one
/// (`heavy_motion` false) or one across the whole frame. Scaled with the image width.
const Image<std::uint8_t>& frame(int w, int h, bool heavy_motion = false) {
  static std::map<std::pair<int, int>, Image<std::uint8_t>> cache[2];
  auto it = cache[heavy_motion].find({w, h});
  if (it != cache[heavy_motion].end()) return it->second;
  const double s = w / 768.0;
  struct M {
    double x, y, r, a;
    Field f;
  };
  const std::vector<M> ms = {
      {300 * s, 250 * s, 6 * s, 60, Field::Even}, {360 * s, 248 * s, 6 * s, 60, Field::Even},
      {302 * s, 310 * s, 6 * s, 60, Field::Even}, {362 * s, 308 * s, 6 * s, 60, Field::Even},
      {480 * s, 330 * s, 4 * s, 90, Field::Odd},  {520 * s, 341 * s, 4 * s, 90, Field::Odd},
      {560 * s, 352 * s, 4 * s, 90, Field::Odd}};
  const auto scene = [&](Field f) {
    return [&, f](double x, double y) {
      const double shift = f == Field::Odd ? 1.5 : 0.0;
      const double extent = heavy_motion ? 1.0
                                         : test::edge(y, 0.0, 100.0 * s, 0.0, 0.0) *
                                               (1.0 - test::edge(y, 0.0, 160.0 * s, 0.0, 0.0));
      double v =
          test::background(x / s, y / s) + 60.0 * extent * test::edge(x - shift, y, 120.0 * s, 0.0, 0.3);
      for (const M& m : ms)
        if (m.f == f) v += m.a * test::disc(x, y, m.x, m.y, m.r);
      return v;
    };
  };
  return cache[heavy_motion]
      .emplace(std::make_pair(w, h),
               test::render<std::uint8_t>(w, h, scene(Field::Even), scene(Field::Odd), 2.0, 1))
      .first->second;
}

MarkerDetectorConfig bench_config(bool screen = true, int noise_every = 1, int noise_row_samples = 480) {
  MarkerDetectorConfig c;
  c.use_roi = false;  // the full frame every time: the worst case
  c.screen_rows = screen;
  c.noise_every = noise_every;
  c.noise_row_samples = noise_row_samples;
  return c;
}

void BM_Detect(benchmark::State& st, int w, int h, bool heavy_motion = false, bool screen = true,
               int noise_every = 1, int noise_row_samples = 480) {
  const auto& img = frame(w, h, heavy_motion);
  auto det = *MarkerDetector<std::uint8_t>::create(bench_config(screen, noise_every, noise_row_samples));
  auto first = det.detect(img.cview());
  // Counts taken now: the loop's detections make `first` stale (its blobs are no longer readable).
  const std::size_t lasers = first ? first->passing_lasers()->size() : 0;
  const std::size_t leds = first ? first->passing_leds()->size() : 0;
  if (!first || lasers < 4) st.SkipWithError("detection failed");
  for (auto _ : st) {
    auto d = det.detect(img.cview());
    benchmark::DoNotOptimize(d);
  }
  st.counters["lasers"] = static_cast<double>(lasers);
  st.counters["leds"] = static_cast<double>(leds);
  st.counters["candidates"] = first->stats.candidates;
  st.counters["combing"] = first->stats.combing_dropped;
  st.SetBytesProcessed(static_cast<std::int64_t>(st.iterations()) * w * h);
}

/// BM_Detect and BM_Memcpy interleaved, one detection and one copy per iteration, each timed on
/// its own: both see the same machine load, so their ratio (counter `detect_over_memcpy`) holds on
/// a shared machine where the two benchmarks run seconds apart and their times drift by 10-25 %.
void BM_DetectOverMemcpy(benchmark::State& st, int w, int h) {
  const auto& img = frame(w, h);
  auto det = *MarkerDetector<std::uint8_t>::create(bench_config());
  std::vector<std::uint8_t> dst(static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
  (void)det.detect(img.cview());
  using Clock = std::chrono::steady_clock;
  Clock::duration td{}, tm{};
  for (auto _ : st) {
    const auto t0 = Clock::now();
    auto d = det.detect(img.cview());
    benchmark::DoNotOptimize(d);
    const auto t1 = Clock::now();
    std::memcpy(dst.data(), img.data(), dst.size());
    benchmark::DoNotOptimize(dst.data());
    benchmark::ClobberMemory();
    const auto t2 = Clock::now();
    td += t1 - t0;
    tm += t2 - t1;
  }
  const double n = static_cast<double>(st.iterations());
  st.counters["detect_us"] = std::chrono::duration<double, std::micro>(td).count() / n;
  st.counters["memcpy_us"] = std::chrono::duration<double, std::micro>(tm).count() / n;
  st.counters["detect_over_memcpy"] =
      std::chrono::duration<double>(td).count() / std::chrono::duration<double>(tm).count();
}

void BM_Detect_Roi(benchmark::State& st, int w, int h) {
  const auto& img = frame(w, h);
  MarkerDetectorConfig c;
  c.full_frame_every = 1 << 30;
  auto det = *MarkerDetector<std::uint8_t>::create(c);
  (void)det.detect(img.cview());
  for (auto _ : st) {
    auto d = det.detect(img.cview());
    benchmark::DoNotOptimize(d);
  }
  st.SetBytesProcessed(static_cast<std::int64_t>(st.iterations()) * w * h);
}

/// The plain OpenCV way of one detection: sepFilter2D to 16 bit, compare per field with the
/// detector's thresholds, the same matching (is_combing) per pixel above them,
/// connectedComponentsWithStats. Returns the components found.
struct OpenCvWay {
  cv::Mat kx = (cv::Mat_<float>(1, 5) << 1, 4, 6, 4, 1);
  cv::Mat ky = (cv::Mat_<float>(5, 1) << 1, -4, 6, -4, 1);
  cv::Mat resp, mask[2], labels, stats, centroids, comp, moved;
  std::vector<cv::Point> pts;
  /// With `shift` (the scene's motion between the fields, as the detector measured it): first
  /// the odd (LED) field resampled at (x + dx, y + dy) by cv::warpAffine (bicubic) on the field's
  /// own rows, as the detector's motion compensation does, and everything after on that frame.
  int operator()(const Image<std::uint8_t>& img, const std::int32_t thr[2], const CombingParams& cp,
                 const Vec2<double>* shift = nullptr) {
    cv::Mat src = cvx::as_mat<std::uint8_t>(img.cview());
    ImageView<const std::uint8_t> frame = img.cview();
    if (shift != nullptr) {
      src.copyTo(comp);
      const cv::Mat odd(src.rows / 2, src.cols, CV_8U, src.data + src.step[0], src.step[0] * 2);
      cv::Mat odd_out(comp.rows / 2, comp.cols, CV_8U, comp.data + comp.step[0], comp.step[0] * 2);
      const cv::Mat M = (cv::Mat_<double>(2, 3) << 1, 0, shift->x(), 0, 1, shift->y() / 2.0);
      cv::warpAffine(odd, moved, M, odd.size(), cv::INTER_CUBIC | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);
      moved.copyTo(odd_out);
      src = comp;
      frame = ImageView<const std::uint8_t>(comp.data, comp.cols, comp.rows,
                                            static_cast<std::ptrdiff_t>(comp.step[0]));
    }
    cv::sepFilter2D(src, resp, CV_16S, kx, ky, cv::Point(-1, -1), 0.0, cv::BORDER_REFLECT_101);
    int found = 0;
    for (int f = 0; f < 2; ++f) {
      const cv::Mat field(resp.rows / 2, resp.cols, CV_16S, resp.ptr(f), resp.step[0] * 2);
      cv::compare(field, cv::Scalar(thr[f]), mask[f], cv::CMP_GT);
      cv::findNonZero(mask[f], pts);
      for (const cv::Point& p : pts)
        if (is_combing<const std::uint8_t>(frame, p.x, 2 * p.y + f, cp)) mask[f].at<std::uint8_t>(p) = 0;
      found += cv::connectedComponentsWithStats(mask[f], labels, stats, centroids, 8, CV_32S) - 1;
    }
    return found;
  }
};

/// The thresholds and the combing parameters the detector used on `img` (so that the OpenCV way
/// differs in the plumbing only).
void detector_settings(MarkerDetector<std::uint8_t>& det, const Image<std::uint8_t>& img, std::int32_t thr[2],
                       CombingParams& cp, Vec2<double>* shift = nullptr, bool* compensated = nullptr) {
  det.reset();
  const auto ref = det.detect(img.cview());
  thr[0] = ref ? ref->stats.threshold[0] : 1;
  thr[1] = ref ? ref->stats.threshold[1] : 1;
  cp = det.config().combing;
  if (ref)
    cp.tolerance =
        std::max(cp.tolerance, det.config().combing_sigmas * ref->stats.sigma[0] / kBlinkNoiseGain);
  if (shift != nullptr && compensated != nullptr) {
    *compensated = ref && ref->stats.compensated;
    *shift = ref ? ref->stats.field_shift : Vec2<double>::Zero();
    if (*compensated) {  // the detector's search on a compensated frame
      cp.max_shift = std::min(cp.max_shift, det.config().compensated_max_shift);
      cp.max_vertical = std::min(cp.max_vertical, 1);
    }
  }
}

void BM_Detect_OpenCV(benchmark::State& st, int w, int h) {
  cv::setNumThreads(1);
  const auto& img = frame(w, h);
  auto det = *MarkerDetector<std::uint8_t>::create(bench_config());
  std::int32_t thr[2];
  CombingParams cp;
  detector_settings(det, img, thr, cp);
  OpenCvWay way;
  int found = 0;
  for (auto _ : st) {
    found = way(img, thr, cp);
    benchmark::DoNotOptimize(found);
  }
  st.counters["components"] = found;
  st.SetBytesProcessed(static_cast<std::int64_t>(st.iterations()) * w * h);
}

/// The real-scene set of the tests (tests/markers/real_scenes.hpp: PAL frames from photographs,
/// the scene moving 3-8 px between the fields, instruments, speculars): one iteration detects every
/// frame once, each frame alone (reset(): single frames, the defaults). Counters: the median and the
/// worst frame, each frame's thread CPU time taken as its minimum over the iterations (robust to the load of
/// a shared machine). `opencv` runs the OpenCV way with the detector's thresholds on the same frames.
void BM_Detect_RealScene(benchmark::State& st, bool opencv) {
  cv::setNumThreads(1);
  const auto& set = test::real::real_scene_set(1);
  if (set.empty()) {
    st.SkipWithError("no photographs (package python3-skimage)");
    return;
  }
  auto det = *MarkerDetector<std::uint8_t>::create(MarkerDetectorConfig{});
  std::vector<std::array<std::int32_t, 2>> thr(set.size());
  std::vector<CombingParams> cps(set.size());
  std::vector<Vec2<double>> shifts(set.size());
  std::vector<char> comp(set.size(), 0);
  for (std::size_t i = 0; i < set.size(); ++i) {
    bool c = false;
    detector_settings(det, set[i].image, thr[i].data(), cps[i], &shifts[i], &c);
    comp[i] = c ? 1 : 0;
  }
  OpenCvWay way;
  // Thread CPU time per frame: the wall clock of this shared machine counts other tenants' work.
  const auto cpu_us = [] {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return 1e6 * static_cast<double>(ts.tv_sec) + 1e-3 * static_cast<double>(ts.tv_nsec);
  };
  std::vector<double> best(set.size(), 1e30);
  int overflow = 0;
  for (auto _ : st) {
    overflow = 0;
    for (std::size_t i = 0; i < set.size(); ++i) {
      const double t0 = cpu_us();
      if (opencv) {
        int n = way(set[i].image, thr[i].data(), cps[i], comp[i] != 0 ? &shifts[i] : nullptr);
        benchmark::DoNotOptimize(n);
      } else {
        det.reset();
        auto d = det.detect(set[i].image.cview());
        benchmark::DoNotOptimize(d);
        overflow += d && d->stats.overflow ? 1 : 0;
      }
      best[i] = std::min(best[i], cpu_us() - t0);
    }
  }
  std::vector<double> sorted = best;
  std::sort(sorted.begin(), sorted.end());
  st.counters["frames"] = static_cast<double>(set.size());
  st.counters["median_frame_us"] = sorted[sorted.size() / 2];
  st.counters["p90_frame_us"] = sorted[sorted.size() * 9 / 10];
  st.counters["worst_frame_us"] = sorted.back();
  // The OpenCV way over the detector per frame (the detector's run before this one, same frames):
  // the median of the per-frame ratios and the ratio of the medians.
  static std::vector<double> trocar_best;
  if (!opencv) {
    trocar_best = best;
  } else if (trocar_best.size() == best.size()) {
    std::vector<double> ratio(best.size());
    for (std::size_t i = 0; i < best.size(); ++i) ratio[i] = best[i] / trocar_best[i];
    std::sort(ratio.begin(), ratio.end());
    std::vector<double> t = trocar_best;
    std::sort(t.begin(), t.end());
    st.counters["median_ratio"] = ratio[ratio.size() / 2];
    st.counters["worst_ratio"] = ratio.front();
    st.counters["ratio_of_medians"] = sorted[sorted.size() / 2] / t[t.size() / 2];
  }
  if (!opencv) st.counters["overflow_frames"] = overflow;
  st.SetItemsProcessed(static_cast<std::int64_t>(st.iterations() * set.size()));
}

/// The detector's noise estimate alone (both fields, 16 rows each, the detector's column step):
/// `mode` 0 the histogram path (detail::estimate_response_noise_histogram), 1 one call per field
/// with a sample workspace, 2 as the detector calls it (both fields at once, the last median bins
/// as hints).
void BM_NoiseEstimate(benchmark::State& st, int w, int h, int mode) {
  const auto& img = frame(w, h);
  const int step = 2 * std::max(1, w / (2 * 480));
  std::vector<BlinkAcc<std::uint8_t>> v(static_cast<std::size_t>(w) + 64), r(v.size()),
      s(estimate_response_noise_samples(w, 16, step)), s2(s.size());
  const BlinkRowBuffers<std::uint8_t> buf{std::span(v), std::span(r)};
  std::array<int, 2> hints{-1, -1};
  double sum = 0.0;
  for (auto _ : st) {
    if (mode == 2) {
      const auto both = estimate_response_noise_fields<std::uint8_t>(img.cview(), 16, buf, step, std::span(s),
                                                                     std::span(s2), &hints);
      sum += *both[0] + *both[1];
    } else {
      for (Field f : {Field::Even, Field::Odd}) {
        const auto sigma =
            mode == 1 ? estimate_response_noise<std::uint8_t>(img.cview(), f, 16, buf, step, std::span(s))
                      : estimate_response_noise<std::uint8_t>(img.cview(), f, 16, buf, step);
        sum += *sigma;
      }
    }
    benchmark::DoNotOptimize(sum);
  }
  st.counters["sigma_even"] = *estimate_response_noise<std::uint8_t>(img.cview(), Field::Even, 16, buf, step);
}

// Reading the frame once (an OR over its 8-byte words in eight chains, which the compiler vectorises): the
// floor of any pass that must look at every pixel, below memcpy's read + write.
void BM_ReadFrame(benchmark::State& st, int w, int h) {
  const auto& img = frame(w, h);
  const std::size_t n = static_cast<std::size_t>(w) * static_cast<std::size_t>(h) / 8;
  std::vector<std::uint64_t> words(n);
  std::memcpy(words.data(), img.data(), n * 8);
  for (auto _ : st) {
    // Four independent accumulators: the loop is bound by the loads, not by one OR chain.
    std::uint64_t a0 = 0, a1 = 0, a2 = 0, a3 = 0, a4 = 0, a5 = 0, a6 = 0, a7 = 0;
    for (std::size_t i = 0; i + 8 <= n; i += 8) {
      a0 |= words[i], a1 |= words[i + 1], a2 |= words[i + 2], a3 |= words[i + 3];
      a4 |= words[i + 4], a5 |= words[i + 5], a6 |= words[i + 6], a7 |= words[i + 7];
    }
    std::uint64_t acc = a0 | a1 | a2 | a3 | a4 | a5 | a6 | a7;
    benchmark::DoNotOptimize(acc);
  }
  st.SetBytesProcessed(static_cast<std::int64_t>(st.iterations()) * w * h);
}

void BM_Memcpy(benchmark::State& st, int w, int h) {
  const auto& img = frame(w, h);
  std::vector<std::uint8_t> dst(static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
  for (auto _ : st) {
    std::memcpy(dst.data(), img.data(), dst.size());
    benchmark::DoNotOptimize(dst.data());
    benchmark::ClobberMemory();
  }
  st.SetBytesProcessed(static_cast<std::int64_t>(st.iterations()) * w * h);
}

}  // namespace

BENCHMARK_CAPTURE(BM_Detect, 768x572, 768, 572)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Detect, 1920x1080, 1920, 1080)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Detect, 3840x2160, 3840, 2160)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_DetectOverMemcpy, 1920x1080, 1920, 1080)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Detect, motion_768x572, 768, 572, true)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Detect, motion_1920x1080, 1920, 1080, true)->Unit(benchmark::kMicrosecond);
// The exact path (every row filtered): screen_rows off.
BENCHMARK_CAPTURE(BM_Detect, exact_768x572, 768, 572, false, false)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Detect, exact_1920x1080, 1920, 1080, false, false)->Unit(benchmark::kMicrosecond);
// The noise estimate on every 8th frame only (noise_every = 8).
BENCHMARK_CAPTURE(BM_Detect, noise8_1920x1080, 1920, 1080, false, true, 8)->Unit(benchmark::kMicrosecond);
// The noise estimate on every 2nd column at any width (noise_row_samples = 0, as before).
BENCHMARK_CAPTURE(BM_Detect, noisecols0_1920x1080, 1920, 1080, false, true, 1, 0)
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Detect_Roi, 768x572, 768, 572)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Detect_Roi, 1920x1080, 1920, 1080)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Detect_OpenCV, 768x572, 768, 572)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Detect_OpenCV, 1920x1080, 1920, 1080)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Detect_OpenCV, 3840x2160, 3840, 2160)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Detect_RealScene, trocar, false)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Detect_RealScene, opencv, true)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_NoiseEstimate, 1920x1080, 1920, 1080, 1)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_NoiseEstimate, fields_1920x1080, 1920, 1080, 2)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_NoiseEstimate, histogram_1920x1080, 1920, 1080, 0)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_ReadFrame, 1920x1080, 1920, 1080)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Memcpy, 768x572, 768, 572)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Memcpy, 1920x1080, 1920, 1080)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Memcpy, 3840x2160, 3840, 2160)->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
