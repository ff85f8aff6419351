// The marker detector on the simulator's interlaced endoscope frames: the quality goal over 1000
// frames (breathing, camera motion, highlight, speckles, noise), per category; accuracy without
// noise; a marker-less instrument sweeping across; hidden spots; the S/N stop; display removal.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "sim_eval.hpp"
#include "trocar/sim/endoscope.hpp"
#include "trocar/vision/marker_detector.hpp"
#include "trocar/vision/marker_removal.hpp"

namespace {

using namespace trocar;

#ifdef TROCAR_MARKERS_SANITIZED
constexpr int kQualityFrames = 150;  // the same loop, shorter under the sanitizers
constexpr int kSideFrames = 40;
constexpr int kFaintFrames = 100;
#else
constexpr int kQualityFrames = 1000;
constexpr int kSideFrames = 200;
constexpr int kFaintFrames = 300;
#endif

double max_error(const test::CategoryQuality& c) {
  return c.quantile(1.0);
}

TEST(MarkersOnSim, QualityGoalOnBreathingMovingFrames) {
  // A third of the 1000 frames (the CI budget: the issue's 1000-frame scenario with the
  // instrument runs below); docs/markers.md gives the 1000-frame figures of the same code.
  const test::SimScenario sc{"breathing + camera motion", 0.01, false};
  const auto q = test::evaluate_on_sim(sc, kQualityFrames / 3, 7);
  ASSERT_EQ(q.frames, kQualityFrames / 3);
  std::printf("| scenario | category | visible | recall | false markers | median err px | p95 err px |\n");
  test::print_quality(sc.name, q);
  for (int k = 0; k < 2; ++k) {
    const auto& c = q.cat[static_cast<std::size_t>(k)];
    EXPECT_GE(c.recall(), 0.995) << k;
    EXPECT_LE(c.false_markers * 1000, q.frames) << k;  // at most 1 per 1000 frames
    EXPECT_LE(c.quantile(0.5), 0.3) << k;
  }
  EXPECT_EQ(q.cat[2].false_markers, 0);
  EXPECT_GE(q.cat[2].recall(), 0.85);  // spots centred in the saturated highlight: only a rim shows
  EXPECT_EQ(q.safety_stops, 0);
  ASSERT_FALSE(q.centre_errors.empty());
  test::CategoryQuality centre;
  centre.errors = q.centre_errors;
  EXPECT_LT(centre.quantile(0.5), 0.3);
}

TEST(MarkersOnSim, WithinHalfAPixelWithoutNoiseAndOnePixelWithNoise) {
  const auto clean = test::evaluate_on_sim({"noiseless", 0.01, false, 0.0}, kSideFrames / 2, 9);
  const auto noisy = test::evaluate_on_sim({"noise 2", 0.01, false, 2.0}, kSideFrames / 2, 9);
  for (int k = 0; k < 2; ++k) {
    EXPECT_EQ(clean.cat[static_cast<std::size_t>(k)].recall(), 1.0);
    EXPECT_LT(max_error(clean.cat[static_cast<std::size_t>(k)]), 0.5) << k;
    EXPECT_GE(noisy.cat[static_cast<std::size_t>(k)].recall(), 0.99) << k;
    EXPECT_LT(max_error(noisy.cat[static_cast<std::size_t>(k)]), 1.0) << k;
  }
}

TEST(MarkersOnSim, MarkerlessInstrumentSweepingAcross) {
  const test::SimScenario sc{"instrument", 0.0, true};
  const auto q = test::evaluate_on_sim(sc, kSideFrames, 5);
  test::print_quality(sc.name, q);
  // Spots are found and accurate; the instrument's edges leave (dis)occlusion combing that no
  // resampling of the other field explains (temporal confirmation removes it, next test). Without
  // it the false markers are bounded by their measured rate per frame (1.24 lasers, 1.34 LEDs, 0.12
  // centred in saturation over 200 frames) plus three Poisson sigmas of the count.
  const double rate[3] = {1.24, 1.34, 0.12};
  for (int k = 0; k < 3; ++k) {
    const double n = rate[k] * q.frames;
    EXPECT_LE(q.cat[static_cast<std::size_t>(k)].false_markers, n + 3.0 * std::sqrt(n)) << k;
  }
  EXPECT_GE(q.cat[0].recall(), 0.99);
  EXPECT_GE(q.cat[1].recall(), 0.99);
  EXPECT_LE(q.cat[0].quantile(0.5), 0.3);
  EXPECT_LE(q.cat[1].quantile(0.5), 0.3);
}

TEST(MarkersOnSim, MarkerlessInstrumentWithTemporalConfirmation) {
  // Confirmation (a blob passes only near a blob of the previous frame or a remembered marker)
  // removes the disocclusion blobs along the fast instrument's edges; the first frame is not scored.
  const test::SimScenario sc{"instrument, confirmed", 0.0, true};
  const auto cfg = vision::MarkerDetectorConfig::video();  // temporal confirmation, 4 px
  const auto q = test::evaluate_on_sim(sc, kSideFrames, 5, cfg);
  test::print_quality(sc.name, q);
  EXPECT_EQ(q.frames, kSideFrames - 1);
  for (int k = 0; k < 3; ++k)
    EXPECT_LE(q.cat[static_cast<std::size_t>(k)].false_markers * 1000, q.frames) << k;
  EXPECT_GE(q.cat[0].recall(), 0.995);  // spots merged with the edge's combing are split out
  EXPECT_GE(q.cat[1].recall(), 0.995);
  EXPECT_LE(q.cat[0].quantile(0.5), 0.3);
  EXPECT_LE(q.cat[1].quantile(0.5), 0.3);
  ASSERT_FALSE(q.centre_errors.empty());
  test::CategoryQuality centre;
  centre.errors = q.centre_errors;
  std::printf("laser centre with the instrument: median %.3f p95 %.3f max %.3f px\n", centre.quantile(0.5),
              centre.quantile(0.95), centre.quantile(1.0));
  // Median: the four spots' centroid noise. The tail: frames where the instrument hides spots and
  // the remembered pattern stands in for them (measured p95 0.74 px, max 2.3 px over 200 frames).
  EXPECT_LT(centre.quantile(0.5), 0.3);
  EXPECT_LT(centre.quantile(0.95), 1.0);
  EXPECT_LT(centre.quantile(1.0), 3.0);
}

TEST(MarkersOnSim, QualityScenarioOfTheIssue) {
  // The issue's scenario: 1000 frames with breathing, camera motion, the highlight, speckles,
  // noise and a marker-less instrument sweeping across at a brisk surgical speed (0.02 m/s,
  // ~3 px per field), detector configured for video (temporal confirmation).
  test::SimScenario sc{"breathing + camera motion + instrument 0.02 m/s, confirmed", 0.01, true};
  sc.instrument_speed = 0.02;
  const auto cfg = vision::MarkerDetectorConfig::video();  // temporal confirmation, 4 px
  const auto q = test::evaluate_on_sim(sc, kQualityFrames, 7, cfg);
  test::print_quality(sc.name, q);
  ASSERT_EQ(q.frames, kQualityFrames - 1);
  // The goal: recall >= 99.5 %, <= 1 false marker per 1000 frames, median error <= 0.3 px.
  for (int k = 0; k < 2; ++k) EXPECT_GE(q.cat[static_cast<std::size_t>(k)].recall(), 0.995) << k;
  for (int k = 0; k < 3; ++k)
    EXPECT_LE(q.cat[static_cast<std::size_t>(k)].false_markers * 1000, q.frames) << k;
  EXPECT_LE(q.cat[0].quantile(0.5), 0.3);
  EXPECT_LE(q.cat[1].quantile(0.5), 0.3);
  ASSERT_FALSE(q.centre_errors.empty());
  test::CategoryQuality centre;
  centre.errors = q.centre_errors;
  EXPECT_LT(centre.quantile(0.5), 0.3);
}

TEST(MarkersOnSim, QualityGoalWithTemporalConfirmation) {
  const test::SimScenario sc{"breathing + camera motion, confirmed", 0.01, false};
  const auto cfg = vision::MarkerDetectorConfig::video();                // temporal confirmation, 4 px
  const auto q = test::evaluate_on_sim(sc, kQualityFrames / 5, 7, cfg);  // a fifth: the CI budget
  test::print_quality(sc.name, q);
  for (int k = 0; k < 2; ++k) {
    const auto& c = q.cat[static_cast<std::size_t>(k)];
    EXPECT_GE(c.recall(), 0.995) << k;
    EXPECT_LE(c.false_markers * 1000, q.frames) << k;
    EXPECT_LE(c.quantile(0.5), 0.3) << k;
  }
  EXPECT_EQ(q.safety_stops, 0);
}

TEST(MarkersOnSim, FaintMarkersOnTheHighlightsFlank) {
  // Lasers and LEDs of peak 60 under noise 4: wide, faint spots, some on the steep flank of the
  // centre highlight, where the combing test explains them as the flank moved (docs/markers.md,
  // "Faint markers"). The second opinion per set (faint_rescue) keeps them; without it a tenth
  // of the lasers is lost (measured over 300 frames: 90.1 %).
  const test::SimScenario sc{"faint (peak 60, noise 4)", 0.01, false, 4.0, 60.0, 60.0};
  const auto q = test::evaluate_on_sim(sc, kFaintFrames, 7);
  test::print_quality(sc.name, q);
  ASSERT_EQ(q.frames, kFaintFrames);
  EXPECT_GE(q.cat[0].recall(), 0.99);
  EXPECT_GE(q.cat[1].recall(), 0.995);
  for (int k = 0; k < 3; ++k) EXPECT_EQ(q.cat[static_cast<std::size_t>(k)].false_markers, 0) << k;
  EXPECT_LE(q.cat[0].quantile(0.5), 0.3);
  EXPECT_LE(q.cat[1].quantile(0.5), 0.3);
#ifndef TROCAR_MARKERS_SANITIZED
  // The rescue does the work: the same frames without it lose the spots on the flank.
  vision::MarkerDetectorConfig off;
  off.faint_rescue = false;
  const auto q_off = test::evaluate_on_sim(sc, kFaintFrames, 7, off);
  test::print_quality("faint, faint_rescue off", q_off);
  EXPECT_LT(q_off.cat[0].recall(), 0.95);
#endif
}

class ScreenedRows : public ::testing::TestWithParam<int> {};

TEST_P(ScreenedRows, GiveTheExactPathsMarkers) {
  // The screened filter (default) against the exact one (every row) on frames with breathing and a
  // fast instrument: the same passing blobs with the same centres, also with min_marker_pixels
  // small enough that one-row blobs would pass the size test.
  auto scene = test::fast_instrument_scene(11);
  ASSERT_TRUE(scene);
  const auto& K = scene->camera().intrinsics();
  Image<std::uint8_t> img(K.width, K.height);
  vision::MarkerDetectorConfig fast_cfg;
  fast_cfg.min_marker_pixels = GetParam();
  vision::MarkerDetectorConfig exact_cfg = fast_cfg;
  exact_cfg.screen_rows = false;
  auto fast = vision::MarkerDetector<std::uint8_t>::create(fast_cfg);
  auto exact = vision::MarkerDetector<std::uint8_t>::create(exact_cfg);
  ASSERT_TRUE(fast && exact);
  int compared = 0, missing = 0;
  for (int f = 0; f < kSideFrames / 4; ++f) {
    ASSERT_TRUE(scene->render(0.04 * f, img.view()));
    auto a = fast->detect(img.cview());
    auto b = exact->detect(img.cview());
    ASSERT_TRUE(a && b);
    EXPECT_LE(a->stats.candidates, b->stats.candidates);
    for (const int k : {0, 1}) {
      const auto list = *(k == 0 ? b->passing_lasers() : b->passing_leds());
      const auto other = *(k == 0 ? a->passing_lasers() : a->passing_leds());
      for (const auto& m : list) {
        if (!m.snr_passed) continue;
        bool same = false;
        for (const auto& n : other)
          if (n.snr_passed && (n.centre - m.centre).norm() < 1e-6 && n.pixel_count == m.pixel_count)
            same = true;
        ++compared;
        missing += same ? 0 : 1;
      }
    }
  }
  EXPECT_GT(compared, 5 * (kSideFrames / 4));
  EXPECT_EQ(missing, 0);
}

INSTANTIATE_TEST_SUITE_P(MarkersOnSim, ScreenedRows, ::testing::Values(8, 1));

// 12-bit data in 16-bit pixels (CombingParams::saturation = 4080, the clip level): every stage
// that skips clipped pixels (the combing test, the faint rescue, the spot fits) must clip there,
// so the frames scaled by 16 give the markers of the 8-bit frames. The faint scenario, where the
// rescue decides many spots on the clipped highlight's flank.
TEST(MarkersOnSim, TwelveBitDataInSixteenBitPixelsClipAtItsLevel) {
  sim::EndoscopeConfig ec;
  ec.noise_sigma = 4.0;
  ec.lasers.peak = 60.0;
  ec.leds.peak = 60.0;
  auto scene = sim::EndoscopeScene::make_default(7, ec);
  ASSERT_TRUE(scene);
  const auto& K = scene->camera().intrinsics();
  Image<std::uint8_t> img8(K.width, K.height);
  Image<std::uint16_t> img16(K.width, K.height);
  vision::MarkerDetectorConfig c8;
  c8.use_roi = false;
  vision::MarkerDetectorConfig c16 = c8;
  c16.combing.saturation = 255 * 16;
  auto d8 = vision::MarkerDetector<std::uint8_t>::create(c8);
  auto d16 = vision::MarkerDetector<std::uint16_t>::create(c16);
  ASSERT_TRUE(d8 && d16);
  int lasers8 = 0, lasers16 = 0, differing = 0, rescued = 0;
  for (int f = 0; f < kSideFrames / 5; ++f) {
    ASSERT_TRUE(scene->render(0.04 * f, img8.view()));
    for (int y = 0; y < img8.height(); ++y)
      for (int x = 0; x < img8.width(); ++x) img16(x, y) = static_cast<std::uint16_t>(16 * img8(x, y));
    auto a = d8->detect(img8.cview());
    auto b = d16->detect(img16.cview());
    ASSERT_TRUE(a && b);
    const auto passing = [](const auto& blobs) {
      int n = 0;
      for (const auto& bl : blobs) n += bl.snr_passed ? 1 : 0;
      return n;
    };
    const int na = passing(*a->passing_lasers()), nb = passing(*b->passing_lasers());
    lasers8 += na;
    lasers16 += nb;
    differing += na != nb ? 1 : 0;
    rescued += a->stats.faint_kept;
  }
  EXPECT_GT(rescued, 0);  // the rescue is at work on these frames
  EXPECT_GE(lasers8, 3 * (kSideFrames / 5));
  EXPECT_EQ(lasers16, lasers8);
  EXPECT_EQ(differing, 0);
}

TEST(MarkersOnSim, HiddenSpotsKeepThePatternCentre) {
  auto scene = sim::EndoscopeScene::make_default(21);
  ASSERT_TRUE(scene);
  const auto& K = scene->camera().intrinsics();
  Image<std::uint8_t> img(K.width, K.height);
  vision::MarkerDetectorConfig cfg;
  cfg.servo_min_lasers = 1;  // the remembered pattern stands in for the beams switched off
  auto det = vision::MarkerDetector<std::uint8_t>::create(cfg);
  ASSERT_TRUE(det);
  double worst = 0.0;
  int evaluated = 0;
  for (int f = 0; f < 12; ++f) {
    const double t = 0.04 * f;
    sim::FrameTruth all;
    scene->mutable_config().lasers.enabled = {true, true, true, true};
    ASSERT_TRUE(scene->render(t, img.view(), &all));
    ASSERT_TRUE(det->detect(img.cview()));
    if (all.visible_lasers != 4) continue;
    // The same instant with 1..3 beams off.
    const int hidden = 1 + f % 3;
    std::array<bool, 4> en{true, true, true, true};
    for (int k = 0; k < hidden; ++k) en[static_cast<std::size_t>((f + k) % 4)] = false;
    scene->mutable_config().lasers.enabled = en;
    sim::FrameTruth some;
    ASSERT_TRUE(scene->render(t + 1e-6, img.view(), &some));
    auto d = det->detect(img.cview());
    ASSERT_TRUE(d);
    auto c = d->laser_centre();
    ASSERT_TRUE(c);
    EXPECT_EQ(c->spots, 4 - hidden);
    EXPECT_TRUE(c->corrected);
    worst = std::max(worst, (c->uv - all.laser_centre_uv).norm());
    ++evaluated;
  }
  EXPECT_GT(evaluated, 0);
  EXPECT_LT(worst, 1.0);
}

TEST(MarkersOnSim, NoMarkersStopsTheServo) {
  sim::EndoscopeConfig ec;
  ec.lasers_on = false;
  ec.leds_on = false;
  auto scene = sim::EndoscopeScene::make_default(3, ec);
  ASSERT_TRUE(scene);
  const auto& K = scene->camera().intrinsics();
  Image<std::uint8_t> img(K.width, K.height);
  auto det = vision::MarkerDetector<std::uint8_t>::create({});
  ASSERT_TRUE(det);
  for (int f = 0; f < 10; ++f) {
    ASSERT_TRUE(scene->render(0.04 * f, img.view()));
    auto d = det->detect(img.cview());
    ASSERT_TRUE(d);
    EXPECT_EQ(d->laser_centre().code(), Errc::kSafetyStop);
    EXPECT_EQ(d->leds_for_servo().code(), Errc::kSafetyStop);
  }
}

TEST(MarkersOnSim, RemovalLeavesNoNyquistEnergyAtTheMarkers) {
  auto scene = sim::EndoscopeScene::make_default(4);
  ASSERT_TRUE(scene);
  const auto& K = scene->camera().intrinsics();
  Image<std::uint8_t> img(K.width, K.height);
  sim::FrameTruth truth;
  ASSERT_TRUE(scene->render(0.3, img.view(), &truth));
  auto det = vision::MarkerDetector<std::uint8_t>::create({});
  ASSERT_TRUE(det);
  auto d = det->detect(img.cview());
  ASSERT_TRUE(d);
  const std::int32_t thr = std::min(d->stats.threshold[0], d->stats.threshold[1]);
  for (const auto& set :
       {*d->passing_lasers(), *d->rejected_lasers(), *d->passing_leds(), *d->rejected_leds()})
    ASSERT_TRUE(vision::remove_markers<std::uint8_t>(img.view(), set));
  int checked = 0;
  const auto check = [&](const sim::MarkerTruth& m) {
    if (!m.visible) return;
    const int r = static_cast<int>(std::ceil(m.radius_px));
    std::int32_t peak = 0;
    for (int y = std::max(2, static_cast<int>(m.uv.y()) - r);
         y <= std::min(K.height - 3, static_cast<int>(m.uv.y()) + r); ++y)
      for (int x = std::max(2, static_cast<int>(m.uv.x()) - r);
           x <= std::min(K.width - 3, static_cast<int>(m.uv.x()) + r); ++x) {
        // Clipping makes a static kink with a 4th-difference response: skip windows that touch it.
        bool clipped = false;
        for (int j = -2; j <= 2; ++j)
          for (int i = -2; i <= 2; ++i) clipped = clipped || img(x + i, y + j) == 255;
        if (!clipped)
          peak = std::max(peak, std::abs(vision::blink_response_at<std::uint8_t>(img.cview(), x, y)));
      }
    EXPECT_LT(peak, thr) << m.uv.transpose();
    ++checked;
  };
  for (const auto& m : truth.lasers) check(m);
  for (const auto& m : truth.leds) check(m);
  EXPECT_GE(checked, 5);
}

}  // namespace
