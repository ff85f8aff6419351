// The LED stage on the detector's output (Krupa 2003 §III, then the cross ratio of §IV-A):
// simulated interlaced frames -> MarkerDetector -> LedStage (adapter from a MarkerDetection) ->
// measure_depth, against the simulator's true d0, within a bound from the pixel noise
// (depth_uncertainty of the fitted centres' sigmas).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <span>
#include <trocar/geometry/cross_ratio.hpp>
#include <trocar/geometry/spot_pattern.hpp>
#include <trocar/geometry/surface_leds.hpp>
#include <trocar/sim/endoscope.hpp>
#include <trocar/vision/led_stage.hpp>
#include <trocar/vision/marker_detector.hpp>
#include <vector>

#include "alloc_counter.hpp"

namespace {

using namespace trocar;

struct Trial {
  double d0_true;     // the simulator's |P P1| along the axis, at the laser field's time
  double drift;       // how much the true d0 changes in one field period (the LEDs are lit 20 ms later)
  double d0_image;    // eq. 2 on the simulator's true image centres (spot mean, LED faces)
  double d0;          // the pipeline's
  double sigma;       // depth_uncertainty at the pipeline's centres and sigmas
  double led_err;     // worst LED centre error against the simulator, px
  bool spot_first;    // p1 was taken on the spot's side
  bool plain{false};  // eq. 2 accepted the pipeline's points (d0_image, d0, sigma are set)
  // Surface LEDs, with P the diagonals' intersection of the detected spots (as the closed loop):
  bool metric{false};      // all four spots passed and the metric model gave a depth
  double d0_metric{0};     // surface_led_depth (DepthOptions::surface_leds) at the pipeline's points
  double sigma_metric{0};  // its first-order sigma
  double d0_cr_axis{0};    // eq. 2 with the same P (nan when eq. 2 refuses the points)
  double d0_corrected{0};  // eq. 2 plus r cot(beta) from the metric geometry (roll-0 correction)
  double p_err{0};         // |P - true axis point| in the image, px
  double p_true_err{0};    // |diagonals of the true spot centres - true axis point|, px
  Vec2<double> p_offset{Vec2<double>::Zero()};  // P - true axis point, px
};

// The metric depth of the surface-LED model on the pipeline's LED centres, with P the intersection
// of the diagonals of the four detected spots (the closed loop's axis point), and P's error.
void surface_depth(const sim::EndoscopeScene& scene, const vision::MarkerDetection& d,
                   const sim::FrameTruth& truth, geometry::AxisImage<double> ax,
                   const geometry::LedSpacing<double>& spacing, double s_px, Trial& tr) {
  std::array<Vec2<double>, 4> t{};
  bool all_visible = true;
  for (std::size_t i = 0; i < 4; ++i) {
    t[i] = truth.lasers[i].uv;
    all_visible = all_visible && truth.lasers[i].visible;
  }
  auto pt = geometry::spot_axis_point<double>(std::span<const Vec2<double>>(t));
  tr.p_true_err = all_visible && pt ? (pt->uv - truth.axis_point_uv).norm() : std::nan("");
  auto las = d.lasers_for_servo();
  if (!las || las->size() != 4) return;
  std::array<Vec2<double>, 4> p{};
  for (std::size_t i = 0; i < 4; ++i) p[i] = (*las)[i].centre;
  auto a = geometry::spot_axis_point<double>(std::span<const Vec2<double>>(p));
  if (!a) return;
  ax.spot = a->uv;
  tr.p_offset = a->uv - truth.axis_point_uv;
  tr.p_err = tr.p_offset.norm();
  geometry::DepthOptions<double> o;
  o.surface_leds = geometry::SurfaceLedModel<double>{scene.camera().intrinsics(), scene.config().tool_radius};
  auto m = geometry::measure_depth<double>(ax, spacing, o);
  auto u = geometry::depth_uncertainty<double>(ax, spacing, s_px, s_px, o);
  if (!m || !u) {
    std::printf("metric depth: %s\n", m ? u.error().message : m.error().message);
    return;
  }
  tr.metric = true;
  tr.d0_metric = m->d0;
  tr.sigma_metric = u->sigma;
  auto cr = geometry::measure_depth<double>(ax, spacing);
  tr.d0_cr_axis = cr ? cr->d0 : std::nan("");
  // The roll-0 correction r cot(beta), beta between the reconstructed axis and the ray to S.
  const Vec3<double> S = m->surface->axis_point, w = m->surface->leds.direction;
  const double cb = (-S).normalized().dot(-w);
  tr.d0_corrected = tr.d0_cr_axis + scene.config().tool_radius * cb / std::sqrt(1.0 - cb * cb);
}

struct PipelineRun {
  std::vector<Trial> trials;
  int frames{0}, stage_errors{0}, spot_outliers{0}, plain_refusals{0};
};

// `frames` frames of the default PAL scene (breathing organ, moving tool tip, noise 2 grey levels),
// 0.13 s apart. With `on_axis` the scene is the paper's model: the LEDs on the tool axis (shaft
// radius 0, not drawn) and the four beams parallel to it, so that the spots' centre is the image of
// P on a plane. Otherwise the simulator's default: LEDs on the 2.5-mm shaft's surface, beams
// diverging by 0.06 rad (both move the image points off the axis's image).
PipelineRun run_pipeline(int frames, bool on_axis, std::uint64_t seed, std::optional<double> roll = {}) {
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
  // The default scene's pose with another roll of the LEDs about the axis.
  if (roll)
    scene->set_tool_from_trocar(Vec3<double>(0.08, -0.055, 0.035), Vec3<double>(0.004, 0.003, 0.112), 0.1,
                                *roll);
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
    // Pixel noise of the points: each LED centre's sigma from its ellipse covariance; the spot
    // centre (the mean of four Gaussian spots' centroids) is given the same sigma.
    double s_px = 0.0;
    for (const auto& e : leds->leds) s_px = std::max(s_px, e.center_sigma());
    double led_err = 0.0;
    for (std::size_t k = 0; k < 3; ++k)
      led_err = std::max(led_err, (leds->leds[k].center - truth.leds[k].uv).norm());
    Trial tr{truth.d0, std::abs(truth_later.d0 - truth.d0), 0.0, 0.0, 0.0, led_err, leds->ordered_by_spot};
    auto m = geometry::measure_depth<double>(ax, *spacing);
    if (m) {
      auto u = geometry::depth_uncertainty<double>(ax, *spacing, s_px, s_px);
      geometry::AxisImage<double> ti{truth.laser_centre_uv, truth.leds[0].uv, truth.leds[1].uv,
                                     truth.leds[2].uv};
      auto mi = geometry::measure_depth<double>(ti, *spacing);
      if (!u || !mi) {
        ADD_FAILURE() << (u ? mi.error().message : u.error().message);
        continue;
      }
      tr.plain = true;
      tr.d0_image = mi->d0;
      tr.d0 = m->d0;
      tr.sigma = u->sigma;
      if (std::getenv("TROCAR_PIPELINE_VERBOSE"))
        std::printf(
            "f %d d0 true %.3f image %.3f ours %.3f sigma %.3f mm | led err %.3f px spot err %.3f px sig "
            "%.3f\n",
            f, 1e3 * truth.d0, 1e3 * mi->d0, 1e3 * m->d0, 1e3 * u->sigma, led_err,
            (centre->uv - truth.laser_centre_uv).norm(), s_px);
    } else if (!roll) {
      ++r.stage_errors;
      std::printf("frame %d: depth: %s\n", f, m.error().message);
      continue;
    } else {
      ++r.plain_refusals;  // a rolled tool puts the spot off the LED line: eq. 2 refuses it
    }
    if (!on_axis) surface_depth(*scene, *d, truth, ax, *spacing, s_px, tr);
    if (tr.plain || tr.metric) r.trials.push_back(tr);
  }
  return r;
}

struct Summary {
  double rms_z{0}, worst_z{0}, worst_led{0}, mean_sigma{0}, mean_bias{0};
};

Summary summarise(const PipelineRun& r, bool against_true) {
  Summary s;
  double z2 = 0.0;
  int count = 0;
  for (const Trial& t : r.trials) {
    if (!t.plain) continue;
    ++count;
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
  const double n = std::max(1, count);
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

struct MetricSummary {
  int n{0}, n_cr{0};  // frames with a metric depth; of those, frames where eq. 2 accepted the same points
  double rms_z{0}, worst_z{0}, mean_sigma{0}, mean_err{0}, rms_err{0}, within_half_mm{0};
  double mean_err_cr{0}, mean_err_corrected{0}, rms_err_corrected{0}, rms_p{0}, max_p_true{0};
  Vec2<double> mean_p{Vec2<double>::Zero()};
};

MetricSummary summarise_metric(const PipelineRun& r) {
  MetricSummary s;
  int n_cr = 0;
  double z2 = 0.0, e2 = 0.0, c2 = 0.0, p2 = 0.0;
  for (const Trial& t : r.trials) {
    if (!t.metric) continue;
    ++s.n;
    const double e = t.d0_metric - t.d0_true;
    const double z = e / std::hypot(t.sigma_metric, t.drift);
    z2 += z * z;
    e2 += e * e;
    s.worst_z = std::max(s.worst_z, std::abs(z));
    s.mean_sigma += t.sigma_metric;
    s.mean_err += e;
    s.within_half_mm += std::abs(e) < 5e-4;
    if (std::isfinite(t.d0_cr_axis)) {
      ++n_cr;
      s.mean_err_cr += t.d0_cr_axis - t.d0_true;
      s.mean_err_corrected += t.d0_corrected - t.d0_true;
      c2 += (t.d0_corrected - t.d0_true) * (t.d0_corrected - t.d0_true);
    }
    p2 += t.p_err * t.p_err;
    s.mean_p += t.p_offset;
    if (std::isfinite(t.p_true_err)) s.max_p_true = std::max(s.max_p_true, t.p_true_err);
  }
  const double n = std::max(1, s.n), nc = std::max(1, n_cr);
  s.rms_z = std::sqrt(z2 / n);
  s.rms_err = std::sqrt(e2 / n);
  s.mean_sigma /= n;
  s.mean_err /= n;
  s.within_half_mm /= n;
  s.mean_err_cr /= nc;
  s.mean_err_corrected /= nc;
  s.rms_err_corrected = std::sqrt(c2 / nc);
  s.rms_p = std::sqrt(p2 / n);
  s.n_cr = n_cr;
  s.mean_p /= n;
  return s;
}

void print_metric(const char* what, const PipelineRun& r, const MetricSummary& s) {
  std::printf(
      "%s: metric depth in %d of %d frames (eq. 2 refused %d): error mean %.3f mm, RMS %.3f mm, %.0f %% "
      "within 0.5 mm; mean "
      "sigma_d0 %.3f mm, RMS z %.2f, worst |z| %.2f | eq. 2 with the same P (%d frames): mean error %.2f mm; "
      "eq. 2 + r "
      "cot(beta): mean %.3f, RMS %.3f mm | P - true axis point: RMS %.2f px, mean (%.2f, %.2f) px; "
      "diagonals of the true spots: worst %.3f px\n",
      what, s.n, r.frames, r.plain_refusals, 1e3 * s.mean_err, 1e3 * s.rms_err, 100.0 * s.within_half_mm,
      1e3 * s.mean_sigma, s.rms_z, s.worst_z, s.n_cr, 1e3 * s.mean_err_cr, 1e3 * s.mean_err_corrected,
      1e3 * s.rms_err_corrected, s.rms_p, s.mean_p.x(), s.mean_p.y(), s.max_p_true);
}

// LEDs on the 2.5-mm shaft surface with the metric model (DepthOptions::surface_leds: intrinsics and
// radius): the depth is the TRUE d0 within its propagated pixel noise, at the default roll and with
// the LEDs rolled 40 degrees from facing the camera (the spot then lies off the LED image line).
TEST(LedPipeline, SurfaceLedModelGivesTheTrueDepthWithinThePixelNoise) {
  for (const auto& [roll, seed] :
       {std::pair{std::optional<double>{}, 12}, std::pair{std::optional<double>{0.7}, 13}}) {
    const PipelineRun r = run_pipeline(60, false, static_cast<std::uint64_t>(seed), roll);
    const MetricSummary s = summarise_metric(r);
    print_metric(roll ? "roll 0.7 rad" : "default roll 0.2 rad", r, s);
    // The metric model answers in every frame where the detector passed the four spots and the
    // LEDs (fewer frames pass with the LED discs turned 40 degrees away).
    ASSERT_GE(r.frames, 30);
    EXPECT_GE(s.n, r.frames - 2);
    // z = (d0 - true d0) / hypot(sigma_d0, drift over one field) is within N(0, 1)'s range.
    EXPECT_LT(s.rms_z, 2.0);
    EXPECT_LT(s.worst_z, 5.0);
    // Eq. 2 misses by about r cot(beta) where it accepts the points; the metric model does not.
    if (s.n_cr > 0) {
      EXPECT_LT(std::abs(s.mean_err), 0.1 * std::abs(s.mean_err_cr));
    }
  }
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
