// The detector's safety contract (Krupa 2003 §III: a marker failing its S/N check stops the servo):
// only passing blobs reach a servo, a missing or surplus marker stops it, a field-parity flip stops
// it, the first confirmed frame says "unconfirmed", a detection cannot outlive its workspace
// silently, and the LED stage reads the detector's verdicts and checks its own settings.
#include <gtest/gtest.h>

#include <cstdint>
#include <string_view>
#include <utility>
#include <vector>

#include "alloc_counter.hpp"
#include "patterns.hpp"
#include "trocar/vision/led_stage.hpp"
#include "trocar/vision/marker_detector.hpp"

namespace {

using namespace trocar;
using namespace trocar::vision;

struct Spot {
  double x, y, r, amp;
  Field field;
};

// Four laser discs on the even field, three LED discs on the odd one (radii 5-6.5 px: 39-66
// pixels on their field, well above the default S/N check of 8).
std::vector<Spot> markers(double dx = 0.0) {
  return {{200.3 + dx, 150.6, 6.0, 70.0, Field::Even}, {260.8 + dx, 148.2, 5.0, 60.0, Field::Even},
          {205.1 + dx, 212.7, 5.5, 65.0, Field::Even}, {262.4 + dx, 209.9, 6.5, 55.0, Field::Even},
          {480.2 + dx, 330.4, 5.0, 90.0, Field::Odd},  {520.7 + dx, 341.1, 5.0, 90.0, Field::Odd},
          {560.5 + dx, 352.8, 5.0, 90.0, Field::Odd}};
}

Image<std::uint8_t> frame(const std::vector<Spot>& ms, unsigned seed, double noise = 1.5) {
  const auto scene = [&](Field f) {
    return [&, f](double x, double y) {
      double v = test::background(x, y);
      for (const Spot& m : ms)
        if (m.field == f) v += m.amp * test::disc(x, y, m.x, m.y, m.r);
      return v;
    };
  };
  return test::render(640, 480, scene(Field::Even), scene(Field::Odd), noise, seed);
}

MarkerDetector<std::uint8_t> detector(const MarkerDetectorConfig& c = {}) {
  auto d = MarkerDetector<std::uint8_t>::create(c);
  EXPECT_TRUE(d) << d.error().message;
  return std::move(*d);
}

bool says(const Error& e, std::string_view word) {
  return std::string_view(e.message).find(word) != std::string_view::npos;
}

TEST(MarkerSafety, SpansHoldOnlyPassingOrOnlyFailingBlobs) {
  auto ms = markers();
  for (std::size_t i = 0; i < ms.size(); ++i) ms[i].r = i == 0 || i == 3 ? 7.0 : 3.5;
  MarkerDetectorConfig c;
  c.min_marker_sigma = 0.0;  // the fixed count alone (the paper's rule)
  c.min_marker_pixels = 40;  // between the 3.5-px discs (~19 px on their field) and the 7-px ones (~77)
  auto det = detector(c);
  const auto img = frame(ms, 1);
  auto d = det.detect(img.cview());
  ASSERT_TRUE(d);
  ASSERT_TRUE(d->passing_lasers() && d->rejected_lasers() && d->passing_leds() && d->rejected_leds());
  for (const Blob& b : *d->passing_lasers()) EXPECT_TRUE(b.snr_passed);
  for (const Blob& b : *d->passing_leds()) EXPECT_TRUE(b.snr_passed);
  for (const Blob& b : *d->rejected_lasers()) EXPECT_FALSE(b.snr_passed);
  for (const Blob& b : *d->rejected_leds()) EXPECT_FALSE(b.snr_passed);
  EXPECT_EQ(d->passing_lasers()->size(), 2u);  // the 7-px discs
  EXPECT_EQ(d->rejected_lasers()->size(), 2u);
  EXPECT_TRUE(d->passing_leds()->empty());
  EXPECT_EQ(d->rejected_leds()->size(), 3u);
  // The servo's accessors stop: expected markers failed.
  EXPECT_EQ(d->laser_centre().code(), Errc::kSafetyStop);
  EXPECT_EQ(d->lasers_for_servo().code(), Errc::kSafetyStop);
  EXPECT_EQ(d->leds_for_servo().code(), Errc::kSafetyStop);
  EXPECT_TRUE(says(d->leds_for_servo().error(), "S/N"));
  EXPECT_EQ(d->servo_status().code(), Errc::kSafetyStop);
}

TEST(MarkerSafety, OneExpectedMarkerFailingItsSnrCheckStopsByDefault) {
  auto ms = markers();
  ms[1].r = 3.0;  // ~14 pixels on its field: a blob, but below the check
  MarkerDetectorConfig c;
  c.min_marker_sigma = 0.0;  // the fixed count alone (the paper's rule)
  c.min_marker_pixels = 25;
  auto det = detector(c);
  for (unsigned s = 0; s < 5; ++s) {
    auto d = det.detect(frame(ms, 10 + s).cview());
    ASSERT_TRUE(d);
    EXPECT_EQ(d->passing_lasers()->size(), 3u);
    EXPECT_EQ(d->rejected_lasers()->size(), 1u);
    auto centre = d->laser_centre();
    ASSERT_FALSE(centre);
    EXPECT_EQ(centre.code(), Errc::kSafetyStop);
    EXPECT_TRUE(says(centre.error(), "S/N")) << centre.error().message;
    EXPECT_EQ(d->lasers_for_servo().code(), Errc::kSafetyStop);
    EXPECT_TRUE(d->leds_for_servo());  // the LEDs are a separate group: all three passed
  }
  // A hidden spot (not seen at all) stops too.
  auto hidden = markers();
  hidden.erase(hidden.begin());
  auto d = det.detect(frame(hidden, 20).cview());
  ASSERT_TRUE(d);
  EXPECT_EQ(d->laser_centre().code(), Errc::kSafetyStop);
  // Opting in to the remembered pattern: three passing spots are enough, and the centre says so.
  c.servo_min_lasers = 3;
  auto lenient = detector(c);
  ASSERT_TRUE(lenient.detect(frame(markers(), 21).cview()));
  auto d2 = lenient.detect(frame(hidden, 22).cview());
  ASSERT_TRUE(d2);
  auto centre = d2->laser_centre();
  ASSERT_TRUE(centre) << centre.error().message;
  EXPECT_EQ(centre->spots, 3);
  EXPECT_TRUE(centre->corrected);
  EXPECT_EQ(d2->lasers_for_servo()->size(), 3u);
  // An LED that fails stops the LEDs.
  auto small_led = markers();
  small_led[5].r = 3.0;
  c.servo_min_lasers = 0;
  auto det3 = detector(c);
  auto d3 = det3.detect(frame(small_led, 23).cview());
  ASSERT_TRUE(d3);
  EXPECT_EQ(d3->leds_for_servo().code(), Errc::kSafetyStop);
  EXPECT_TRUE(d3->laser_centre());
}

TEST(MarkerSafety, SurplusPassingBlobsStop) {
  auto ms = markers();
  ms.push_back({330.0, 180.0, 6.0, 70.0, Field::Even});  // a fifth spot
  ms.push_back({600.0, 364.0, 5.0, 90.0, Field::Odd});   // a fourth LED
  auto det = detector();
  auto d = det.detect(frame(ms, 30).cview());
  ASSERT_TRUE(d);
  EXPECT_EQ(d->passing_lasers()->size(), 5u);
  EXPECT_EQ(d->passing_leds()->size(), 4u);
  EXPECT_EQ(d->laser_centre().code(), Errc::kSafetyStop);
  EXPECT_TRUE(says(d->laser_centre().error(), "surplus"));
  EXPECT_EQ(d->lasers_for_servo().code(), Errc::kSafetyStop);
  EXPECT_EQ(d->leds_for_servo().code(), Errc::kSafetyStop);
  EXPECT_TRUE(says(d->leds_for_servo().error(), "surplus"));
  // The expected set passes everything.
  auto ok = det.detect(frame(markers(), 31).cview());
  ASSERT_TRUE(ok);
  EXPECT_TRUE(ok->servo_status()) << ok->servo_status().error().message;
  EXPECT_EQ(ok->lasers_for_servo()->size(), 4u);
  EXPECT_EQ(ok->leds_for_servo()->size(), 3u);
}

struct FakeStrobe {
  Field lasers{Field::Even}, leds{Field::Odd};
  [[nodiscard]] Field lit_field(hw::MarkerGroup g) const noexcept {
    return g == hw::MarkerGroup::Lasers ? lasers : leds;
  }
};

TEST(MarkerSafety, AFieldParityFlipStops) {
  const auto img = frame(markers(), 40);
  hw::InterlacedFrame<std::uint8_t> f;
  f.image = img.cview();
  f.first_field = Field::Even;
  auto det = detector();
  auto good = det.detect(f, FakeStrobe{});
  ASSERT_TRUE(good);
  EXPECT_TRUE(good->laser_centre());
  // The camera now exposes the odd field first: every marker would be in the other field.
  f.first_field = Field::Odd;
  auto flipped = det.detect(f);
  EXPECT_EQ(flipped.code(), Errc::kSafetyStop);
  EXPECT_TRUE(says(flipped.error(), "parity"));
  EXPECT_FALSE(good->current());  // the flip resets the detector: the earlier detection is stale
  EXPECT_EQ(good->laser_centre().code(), Errc::kSafetyStop);
  EXPECT_EQ(det.detect(f, FakeStrobe{}).code(), Errc::kSafetyStop);
  // The strobe lights the lasers in the odd field, or the LEDs with the lasers.
  f.first_field = Field::Even;
  EXPECT_EQ(det.detect(f, FakeStrobe{Field::Odd, Field::Even}).code(), Errc::kSafetyStop);
  EXPECT_EQ(det.detect(f, FakeStrobe{Field::Even, Field::Even}).code(), Errc::kSafetyStop);
  // Without LEDs in the configuration, their field is not asked.
  MarkerDetectorConfig no_leds;
  no_leds.expected_leds = 0;
  auto det2 = detector(no_leds);
  EXPECT_TRUE(det2.detect(f, FakeStrobe{Field::Even, Field::Even}));
  // A configuration for an odd-first camera accepts odd-first frames.
  MarkerDetectorConfig odd_first;
  odd_first.first_field = Field::Odd;
  auto det3 = detector(odd_first);
  f.first_field = Field::Odd;
  auto d3 = det3.detect(f, FakeStrobe{});
  ASSERT_TRUE(d3);
  EXPECT_TRUE(d3->servo_status());
}

TEST(MarkerSafety, VideoSaysUnconfirmedOnItsFirstFrame) {
  auto det = detector(MarkerDetectorConfig::video());
  for (int round = 0; round < 2; ++round) {  // the first frame, and again after reset()
    auto first = det.detect(frame(markers(), 50).cview());
    ASSERT_TRUE(first);
    auto c = first->laser_centre();
    ASSERT_FALSE(c);
    EXPECT_EQ(c.code(), Errc::kSafetyStop);
    EXPECT_TRUE(says(c.error(), "unconfirmed")) << c.error().message;
    EXPECT_FALSE(says(c.error(), "S/N")) << c.error().message;
    EXPECT_TRUE(says(first->leds_for_servo().error(), "unconfirmed"));
    auto second = det.detect(frame(markers(0.5), 51).cview());
    ASSERT_TRUE(second);
    EXPECT_TRUE(second->servo_status()) << second->servo_status().error().message;
    det.reset();
  }
  // A marker that appears later is "unconfirmed" for one frame, not an S/N failure.
  auto det2 = detector(MarkerDetectorConfig::video());
  auto three = markers();
  three.erase(three.begin());
  ASSERT_TRUE(det2.detect(frame(three, 52).cview()));
  ASSERT_TRUE(det2.detect(frame(three, 53).cview()));
  auto appears = det2.detect(frame(markers(), 54).cview());
  ASSERT_TRUE(appears);
  EXPECT_TRUE(says(appears->laser_centre().error(), "unconfirmed"))
      << appears->laser_centre().error().message;
  // And a real S/N failure says S/N.
  MarkerDetectorConfig strict = MarkerDetectorConfig::video();
  strict.min_marker_pixels = 1000;
  strict.min_marker_sigma = 0.0;  // the fixed count alone
  auto det3 = detector(strict);
  ASSERT_TRUE(det3.detect(frame(markers(), 55).cview()));
  auto d3 = det3.detect(frame(markers(), 56).cview());
  ASSERT_TRUE(d3);
  EXPECT_TRUE(says(d3->laser_centre().error(), "S/N")) << d3->laser_centre().error().message;
}

TEST(MarkerSafety, ADetectionThatOutlivesItsWorkspaceSaysSo) {
  const auto a = frame(markers(), 60), b = frame(markers(1.0), 61);
  auto det = detector();
  auto d1 = det.detect(a.cview());
  ASSERT_TRUE(d1);
  ASSERT_TRUE(d1->current());
  const Vec2<double> first_spot = (*d1->passing_lasers())[0].centre;
  auto d2 = det.detect(b.cview());
  ASSERT_TRUE(d2);
  EXPECT_FALSE(d1->current());
  for (const auto& r : {d1->passing_lasers(), d1->rejected_lasers(), d1->passing_leds(), d1->rejected_leds(),
                        d1->lasers_for_servo(), d1->leds_for_servo()})
    EXPECT_EQ(r.code(), Errc::kSafetyStop);
  EXPECT_EQ(d1->laser_centre().code(), Errc::kSafetyStop);
  EXPECT_TRUE(says(d1->laser_centre().error(), "stale"));
  EXPECT_TRUE(d2->servo_status());
  // A failed detect() (bad input) also invalidates: the workspace may have been resized.
  EXPECT_FALSE(det.detect(ImageView<const std::uint8_t>()));
  EXPECT_FALSE(d2->current());
  // reset() invalidates.
  auto d3 = det.detect(a.cview());
  ASSERT_TRUE(d3);
  EXPECT_LT(((*d3->passing_lasers())[0].centre - first_spot).norm(), 0.1);
  det.reset();
  EXPECT_FALSE(d3->current());
  // A moved detector keeps its workspace: the detection stays readable until the next frame.
  auto d4 = det.detect(a.cview());
  ASSERT_TRUE(d4);
  const Vec2<double> spot4 = (*d4->passing_lasers())[0].centre;
  MarkerDetector<std::uint8_t> moved = std::move(det);
  EXPECT_TRUE(d4->current());
  EXPECT_EQ((*d4->passing_lasers())[0].centre, spot4);
  // A copy counts its own frames: its detections do not make the original's stale.
  MarkerDetector<std::uint8_t> copy = moved;
  auto dc = copy.detect(b.cview());
  ASSERT_TRUE(dc);
  EXPECT_TRUE(d4->current());
  ASSERT_TRUE(moved.detect(b.cview()));
  EXPECT_FALSE(d4->current());
  EXPECT_TRUE(dc->current());
  // A destroyed detector: its last detection is stale (under ASan, reading it would fail here).
  MarkerDetection kept;
  {
    auto scoped = detector();
    auto d = scoped.detect(a.cview());
    ASSERT_TRUE(d);
    kept = *d;
    EXPECT_TRUE(kept.current());
  }
  EXPECT_FALSE(kept.current());
  EXPECT_EQ(kept.passing_lasers().code(), Errc::kSafetyStop);
  EXPECT_EQ(kept.laser_centre().code(), Errc::kSafetyStop);
  // A default-constructed detection holds nothing.
  EXPECT_EQ(MarkerDetection{}.leds_for_servo().code(), Errc::kSafetyStop);
}

TEST(MarkerSafety, TheContractAllocatesNothing) {
  const auto a = frame(markers(), 70), b = frame(markers(1.0), 71);
  auto det = detector();
  hw::InterlacedFrame<std::uint8_t> f;
  f.image = a.cview();
  ASSERT_TRUE(det.detect(f, FakeStrobe{}));
  test::AllocationCounter counter;
  int ok = 0;
  for (int k = 0; k < 6; ++k) {
    f.image = (k % 2 ? b : a).cview();
    auto d = det.detect(f, FakeStrobe{});
    ASSERT_TRUE(d);
    MarkerDetection copy = *d;
    ok += copy.servo_status() && copy.lasers_for_servo() && copy.passing_leds() ? 1 : 0;
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_EQ(ok, 6);
}

TEST(MarkerSafety, ConfigurationChecks) {
  MarkerDetectorConfig c;
  c.servo_min_lasers = 5;  // more than expected_lasers
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c.servo_min_lasers = -1;
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c = {};
  c.first_field = static_cast<Field>(2);
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c = {};
  c.laser_field = static_cast<Field>(3);
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c = {};
  c.servo_min_lasers = 4;
  EXPECT_TRUE(MarkerDetector<std::uint8_t>::create(c));
}

TEST(LedStageSafety, ReadsTheDetectorsVerdictAndChecksItsSettings) {
  Image<float> field(64, 32);
  for (int y = 0; y < 32; ++y)
    for (int x = 0; x < 64; ++x) field(x, y) = 0.0f;
  std::vector<Blob> blobs(3);
  for (int k = 0; k < 3; ++k) {
    blobs[static_cast<std::size_t>(k)].field = Field::Odd;
    blobs[static_cast<std::size_t>(k)].bbox = Rect{4 + 20 * k, 9, 8, 8};
    blobs[static_cast<std::size_t>(k)].pixel_count = 40;
    blobs[static_cast<std::size_t>(k)].snr_passed = true;
  }
  blobs[1].snr_passed = false;  // big enough for min_pixels, but the detector failed it
  LedStage stage;
  auto r = stage.process(field.cview(), Field::Odd, blobs);
  EXPECT_EQ(r.code(), Errc::kSafetyStop);
  EXPECT_TRUE(says(r.error(), "S/N")) << r.error().message;
  // Its own settings.
  LedStageConfig bad;
  bad.min_pixels = 0;
  EXPECT_EQ(LedStage::check(bad).code(), Errc::kInvalidArgument);
  EXPECT_EQ(stage.process(field.cview(), Field::Odd, blobs, bad).code(), Errc::kInvalidArgument);
  bad = {};
  bad.roi_margin = -1;
  EXPECT_EQ(LedStage::check(bad).code(), Errc::kInvalidArgument);
  bad = {};
  bad.min_contour_points = 5;
  EXPECT_EQ(LedStage::check(bad).code(), Errc::kInvalidArgument);
  bad = {};
  bad.max_collinearity_ratio = 0.0;
  EXPECT_EQ(LedStage::check(bad).code(), Errc::kInvalidArgument);
  bad = {};
  bad.axis_hint = Vec2<double>(0.0, 0.0);
  EXPECT_EQ(LedStage::check(bad).code(), Errc::kInvalidArgument);
  EXPECT_TRUE(LedStage::check(LedStageConfig{}));
}

}  // namespace
