// The LED stage on the detector's output (Krupa 2003 §III, then the cross ratio of §IV-A):
// simulated interlaced frames -> MarkerDetector -> LedStage (adapter from a MarkerDetection) ->
// measure_depth, against the simulator's true d0, within a bound from the pixel noise
// (depth_uncertainty of the fitted centres' sigmas).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <trocar/geometry/cross_ratio.hpp>
#include <trocar/sim/endoscope.hpp>
#include <trocar/vision/led_stage.hpp>
#include <trocar/vision/marker_detector.hpp>
#include <vector>

#include "alloc_counter.hpp"

namespace {

using namespace trocar;

struct Trial {
  double d0_true;   // the simulator's |P P1| along the axis, at the laser field's time
  double drift;     // how much the true d0 changes in one field period (the LEDs are lit 20 ms later)
  double d0_image;  // eq. 2 on the simulator's true image centres (spot mean, LED faces)
  double d0;        // the pipeline's
  double sigma;     // depth_uncertainty at the pipeline's centres and sigmas
  double led_err;   // worst LED centre error against the simulator, px
  bool spot_first;  // p1 was taken on the spot's side
};

struct PipelineRun {
  std::vector<Trial> trials;
  int frames{0}, stage_errors{0}, spot_outliers{0};
};

// `frames` frames of the default PAL scene (breathing organ, moving tool tip, noise 2 grey levels),
// 0.13 s apart. With `on_axis` the scene is the paper's model: the LEDs on the tool axis (shaft
// radius 0, not drawn) and the four beams parallel to it, so that the spots' centre is the image of
// P on a plane. Otherwise the simulator's default: LEDs on the 2.5-mm shaft's surface, beams
// diverging by 0.06 rad (both move the image points off the axis's image).
PipelineRun run_pipeline(int frames, bool on_axis, std::uint64_t seed) {
  PipelineRun r;
  sim::EndoscopeConfig ec;
  if (on_axis) {
    ec.tool_radius = 0.0;
    ec.draw_tool_shaft = false;
    ec.lasers.divergence = 0.0;
    ec.lasers.radius = 0.008;  // parallel beams 8 mm off the axis: four separate spots
  }
  auto scene = sim::EndoscopeScene::make_default(seed, ec);
  EXPECT_TRUE(scene) << scene.error().message;
  if (!scene) return r;
  const auto& K = scene->camera().intrinsics();
  Image<std::uint8_t> img(K.width, K.height), later(K.width, K.height);
  auto det = vision::MarkerDetector<std::uint8_t>::create({});
  EXPECT_TRUE(det);
  if (!det) return r;
  const auto& strip = scene->config().leds;
  auto spacing = geometry::LedSpacing<double>::create(strip.offsets[0] - strip.offsets[1],
                                                      strip.offsets[0] - strip.offsets[2]);
  EXPECT_TRUE(spacing);
  vision::LedStage stage;
  for (int f = 0; f < frames; ++f) {
    sim::FrameTruth truth, truth_later;
    if (!scene->render(0.13 * f + ec.field_period_s, later.view(), &truth_later)) continue;
    if (!scene->render(0.13 * f, img.view(), &truth)) continue;
    auto d = det->detect(img.cview());
    if (!d) continue;
    auto centre = d->laser_centre();
    // The detector's own verdicts (tested in tests/markers).
    if (!centre || !d->leds_for_servo()) continue;
    ++r.frames;
    // A laser centre beyond the detector's 1-px goal (2.3 px in one frame of the default scene,
    // a spot in the highlight) is the detector's error, not the LED stage's: counted, left out.
    if ((centre->uv - truth.laser_centre_uv).norm() > 1.0) {
      ++r.spot_outliers;
      continue;
    }
    auto leds = stage.process(img.cview(), *d);
    if (!leds) {
      ++r.stage_errors;
      std::printf("frame %d: LED stage: %s\n", f, leds.error().message);
      continue;
    }
    geometry::AxisImage<double> ax{centre->uv, leds->leds[0].center, leds->leds[1].center,
                                   leds->leds[2].center};
    auto m = geometry::measure_depth<double>(ax, *spacing);
    if (!m) {
      ++r.stage_errors;
      std::printf("frame %d: depth: %s\n", f, m.error().message);
      continue;
    }
    // Pixel noise of the points: each LED centre's sigma from its ellipse covariance; the spot
    // centre (the mean of four Gaussian spots' centroids) is given the same sigma.
    double s_px = 0.0;
    for (const auto& e : leds->leds) s_px = std::max(s_px, e.center_sigma());
    auto u = geometry::depth_uncertainty<double>(ax, *spacing, s_px, s_px);
    if (!u) {
      ADD_FAILURE() << u.error().message;
      continue;
    }
    geometry::AxisImage<double> ti{truth.laser_centre_uv, truth.leds[0].uv, truth.leds[1].uv,
                                   truth.leds[2].uv};
    auto mi = geometry::measure_depth<double>(ti, *spacing);
    if (!mi) {
      ADD_FAILURE() << mi.error().message;
      continue;
    }
    double led_err = 0.0;
    for (std::size_t k = 0; k < 3; ++k)
      led_err = std::max(led_err, (leds->leds[k].center - truth.leds[k].uv).norm());
    r.trials.push_back({truth.d0, std::abs(truth_later.d0 - truth.d0), mi->d0, m->d0, u->sigma, led_err,
                        leds->ordered_by_spot});
    if (std::getenv("TROCAR_PIPELINE_VERBOSE"))
      std::printf(
          "f %d d0 true %.3f image %.3f ours %.3f sigma %.3f mm | led err %.3f px spot err %.3f px sig "
          "%.3f\n",
          f, 1e3 * truth.d0, 1e3 * mi->d0, 1e3 * m->d0, 1e3 * u->sigma, led_err,
          (centre->uv - truth.laser_centre_uv).norm(), s_px);
  }
  return r;
}

struct Summary {
  double rms_z{0}, worst_z{0}, worst_led{0}, mean_sigma{0}, mean_bias{0};
};

Summary summarise(const PipelineRun& r, bool against_true) {
  Summary s;
  double z2 = 0.0;
  for (const Trial& t : r.trials) {
    // Against the true d0 the bound adds the change of d0 over the field period between the spot's
    // and the LEDs' exposures.
    const double ref = against_true ? t.d0_true : t.d0_image;
    const double z = (t.d0 - ref) / (against_true ? std::hypot(t.sigma, t.drift) : t.sigma);
    z2 += z * z;
    s.worst_z = std::max(s.worst_z, std::abs(z));
    s.worst_led = std::max(s.worst_led, t.led_err);
    s.mean_sigma += t.sigma;
    s.mean_bias += t.d0_image - t.d0_true;
  }
  const double n = std::max<double>(1.0, static_cast<double>(r.trials.size()));
  s.rms_z = std::sqrt(z2 / n);
  s.mean_sigma /= n;
  s.mean_bias /= n;
  return s;
}

// The paper's geometry (LEDs on the axis): the depth is the true d0 within its propagated noise.
TEST(LedPipeline, DepthFromSimulatedFramesIsTheTrueDepthWithinThePixelNoise) {
  const PipelineRun r = run_pipeline(60, true, 11);
  const Summary s = summarise(r, true);
  std::printf(
      "LEDs on the axis: %zu of %d frames, %d stage/depth errors, mean sigma_d0 %.3f mm, RMS z %.2f, "
      "worst |z| %.2f, worst LED centre error %.3f px\n",
      r.trials.size(), r.frames, r.stage_errors, 1e3 * s.mean_sigma, s.rms_z, s.worst_z, s.worst_led);
  ASSERT_GE(r.frames, 45) << "frames where the detector passed the spots and the LEDs";
  EXPECT_EQ(r.stage_errors, 0);
  for (const Trial& t : r.trials) EXPECT_TRUE(t.spot_first);
  // z = (d0 - d0_true) / sigma_d0 is about N(0, 1): RMS below 2 and no frame beyond 5 sigma.
  EXPECT_LT(s.rms_z, 2.0);
  EXPECT_LT(s.worst_z, 5.0);
  EXPECT_LT(s.worst_led, 1.0);  // the detector's own goal for LED centres with noise (tests/markers)
}

// LEDs on the shaft's surface (the simulator's default, as on a real tool): their images lie on a
// line beside the axis's, and eq. 2 then misses d0 by a geometric bias (reported); the pipeline
// agrees within its noise with eq. 2 on the simulator's true image centres.
TEST(LedPipeline, SurfaceLedsAgreeWithTheCrossRatioOfTheirTrueImages) {
  const PipelineRun r = run_pipeline(60, false, 12);
  const Summary s = summarise(r, false);
  std::printf(
      "LEDs on the 2.5 mm shaft surface: %zu of %d frames, %d errors, RMS z %.2f, worst |z| %.2f, "
      "mean (eq. 2 on true images - true d0) %.2f mm\n",
      r.trials.size(), r.frames, r.stage_errors, s.rms_z, s.worst_z, 1e3 * s.mean_bias);
  ASSERT_GE(r.frames, 45);
  EXPECT_LE(r.spot_outliers, 2);
  EXPECT_EQ(r.stage_errors, 0);
  EXPECT_LT(s.rms_z, 2.0);
  EXPECT_LT(s.worst_z, 5.0);
}

TEST(LedPipeline, AdapterAllocatesNothingAfterTheFirstFrame) {
  sim::EndoscopeConfig ec;
  auto scene = sim::EndoscopeScene::make_default(3, ec);
  ASSERT_TRUE(scene);
  const auto& K = scene->camera().intrinsics();
  Image<std::uint8_t> img(K.width, K.height);
  auto det = vision::MarkerDetector<std::uint8_t>::create({});
  ASSERT_TRUE(det);
  vision::LedStage stage;
  stage.reserve(128, 64, 512);  // as the closed loop does
  int done = 0;
  for (int f = 0; f < 6; ++f) {
    ASSERT_TRUE(scene->render(0.1 * f, img.view()));
    auto d = det->detect(img.cview());
    ASSERT_TRUE(d);
    const trocar::test::AllocationCounter counter;
    auto leds = stage.process(img.cview(), *d);
    if (f > 0) {
      EXPECT_EQ(counter.count(), 0u) << f;
    }
    done += leds.has_value();
  }
  EXPECT_GE(done, 5);
}

// The adapter keeps the detector's safety contract: a detection whose LEDs failed passes nothing.
TEST(LedPipeline, AdapterStopsWhenTheDetectorStops) {
  sim::EndoscopeConfig ec;
  ec.leds_on = false;
  auto scene = sim::EndoscopeScene::make_default(4, ec);
  ASSERT_TRUE(scene);
  const auto& K = scene->camera().intrinsics();
  Image<std::uint8_t> img(K.width, K.height);
  auto det = vision::MarkerDetector<std::uint8_t>::create({});
  ASSERT_TRUE(det);
  ASSERT_TRUE(scene->render(0.0, img.view()));
  auto d = det->detect(img.cview());
  ASSERT_TRUE(d);
  vision::LedStage stage;
  auto leds = stage.process(img.cview(), *d);
  ASSERT_FALSE(leds);
  EXPECT_EQ(leds.code(), Errc::kSafetyStop);
}

}  // namespace
