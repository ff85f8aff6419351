// The marker detector on hand-built interlaced frames: accuracy, combing from motion (horizontal,
// vertical, sub-pixel, clipped), hidden spots, speculars, faint markers, the S/N check, removal,
// ROIs, the low-pass, allocation-freedom and bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <vector>

#include "alloc_counter.hpp"
#include "patterns.hpp"
#include "trocar/vision/marker_detector.hpp"
#include "trocar/vision/marker_removal.hpp"

namespace {

using namespace trocar;
using namespace trocar::vision;

struct Marker {
  double x, y, r, amp;
  Field field;
};

/// Frame with markers on the smooth background; `extra(x, y, field)` adds scene content per field.
template <class P = std::uint8_t>
Image<P> frame_with(const std::vector<Marker>& ms, double noise, unsigned seed,
                    const std::function<double(double, double, Field)>& extra = nullptr, int w = 768,
                    int h = 572, double scale = 1.0) {
  const auto scene = [&](Field f) {
    return [&, f](double x, double y) {
      double v = test::background(x, y) + (extra ? extra(x, y, f) : 0.0);
      for (const Marker& m : ms)
        if (m.field == f) v += m.amp * test::disc(x, y, m.x, m.y, m.r);
      return v * scale;
    };
  };
  return test::render<P>(w, h, scene(Field::Even), scene(Field::Odd), noise * scale, seed,
                         sizeof(P) == 1 ? 255.0 : 65535.0);
}

MarkerDetector<std::uint8_t> make_detector(MarkerDetectorConfig c = {}) {
  auto d = MarkerDetector<std::uint8_t>::create(c);
  EXPECT_TRUE(d);
  return std::move(*d);
}

/// Distance from `m` to the nearest passing blob of the right field, or infinity.
double nearest(const MarkerDetection& d, const Marker& m, Field laser_field = Field::Even) {
  const auto set = *(m.field == laser_field ? d.passing_lasers() : d.passing_leds());
  double best = 1e9;
  for (const Blob& b : set)
    if (b.snr_passed) best = std::min(best, std::hypot(b.centroid.x() - m.x, b.centroid.y() - m.y));
  return best;
}

int passing(std::span<const Blob> s) {
  int n = 0;
  for (const Blob& b : s) n += b.snr_passed ? 1 : 0;
  return n;
}

std::vector<Marker> standard_markers(double dx = 0.0, double dy = 0.0) {
  return {{200.3 + dx, 150.6 + dy, 6.0, 70.0, Field::Even}, {260.8 + dx, 148.2 + dy, 5.0, 60.0, Field::Even},
          {205.1 + dx, 212.7 + dy, 5.5, 65.0, Field::Even}, {262.4 + dx, 209.9 + dy, 6.5, 55.0, Field::Even},
          {480.2 + dx, 330.4 + dy, 4.0, 90.0, Field::Odd},  {520.7 + dx, 341.1 + dy, 4.0, 90.0, Field::Odd},
          {560.5 + dx, 352.8 + dy, 4.0, 90.0, Field::Odd}};
}

TEST(MarkerDetector, NoiselessMarkersWithinHalfAPixel) {
  auto det = make_detector();
  const auto ms = standard_markers();
  const auto img = frame_with(ms, 0.0, 1);
  auto d = det.detect(img.cview());
  ASSERT_TRUE(d);
  EXPECT_EQ(passing(*d->passing_lasers()), 4);
  EXPECT_EQ(passing(*d->passing_leds()), 3);
  for (const Marker& m : ms) EXPECT_LT(nearest(*d, m), 0.5) << m.x << "," << m.y;
  auto c = d->laser_centre();
  ASSERT_TRUE(c);
  EXPECT_EQ(c->spots, 4);
  const Vec2<double> truth = 0.25 * (Vec2<double>(ms[0].x, ms[0].y) + Vec2<double>(ms[1].x, ms[1].y) +
                                     Vec2<double>(ms[2].x, ms[2].y) + Vec2<double>(ms[3].x, ms[3].y));
  EXPECT_LT((c->uv - truth).norm(), 0.3);
  auto leds = d->leds_for_servo();
  ASSERT_TRUE(leds);
  EXPECT_EQ(leds->size(), 3u);
  for (const Blob& b : *leds) {
    EXPECT_EQ(b.field, Field::Odd);
    EXPECT_EQ(static_cast<int>(b.pixels.size()), b.pixel_count);
    for (const BlobPixel& p : b.pixels) {
      EXPECT_TRUE(b.bbox.contains(p.x, p.y));
      EXPECT_EQ(p.y & 1, 1);
      EXPECT_GT(p.response, 0.0f);
    }
  }
}

TEST(MarkerDetector, NoisyMarkersWithinOnePixel) {
  auto det = make_detector();
  double worst = 0.0;
  for (unsigned s = 0; s < 10; ++s) {
    const auto ms = standard_markers(0.37 * s, -0.23 * s);
    const auto img = frame_with(ms, 3.0, 100 + s);
    auto d = det.detect(img.cview());
    ASSERT_TRUE(d);
    EXPECT_EQ(passing(*d->passing_lasers()), 4);
    EXPECT_EQ(passing(*d->passing_leds()), 3);
    for (const Marker& m : ms) worst = std::max(worst, nearest(*d, m));
  }
  EXPECT_LT(worst, 1.0);
}

/// A bright textured object (edges in several directions, a saturated specular stripe) that
/// moves by (dx, dy) between the even and the odd field.
std::function<double(double, double, Field)> moving_object(double dx, double dy) {
  return [dx, dy](double x, double y, Field f) {
    const double sx = f == Field::Odd ? dx : 0.0, sy = f == Field::Odd ? dy : 0.0;
    const double u = x - sx, v = y - sy;
    double val = 110.0 * test::edge(u, v, 300.0, 0.0, 0.0) * (1.0 - test::edge(u, v, 420.0, 0.0, 0.0)) *
                 test::edge(u, v, 0.0, 200.0, std::numbers::pi / 2) *
                 (1.0 - test::edge(u, v, 0.0, 330.0, std::numbers::pi / 2));
    val += 90.0 * test::edge(u, v, 650.0, 300.0, 0.6) * (1.0 - test::edge(u, v, 690.0, 300.0, 0.6));
    // A specular stripe far above saturation (clips at 255).
    val += 400.0 * test::spot(u, v, 360.0 + 0.2 * (v - 260.0), 260.0, 6.0) *
           test::edge(u, v, 0.0, 215.0, 1.5708) * (1.0 - test::edge(u, v, 0.0, 315.0, 1.5708));
    return val;
  };
}

struct CombingCount {
  int pixels{0};
  int markers{0};
};

/// Blob pixels and S/N-passing blobs left by each combing test on the same moving scenes.
std::array<CombingCount, 4> count_combing(double noise) {
  std::array<CombingCount, 4> n{};
  std::vector<MarkerDetector<std::uint8_t>> dets;
  for (CombingTest t :
       {CombingTest::Off, CombingTest::HorizontalShift, CombingTest::Envelope, CombingTest::Resample}) {
    MarkerDetectorConfig c;
    c.combing.test = t;
    c.use_roi = false;
    dets.push_back(make_detector(c));
  }
  unsigned seed = 7;
  for (double dy : {0.0, 0.5, 1.0, 2.0, 3.0, -1.5, -3.0}) {
    for (double dx : {1.0, 2.5, 6.0, 10.0, -3.0, -7.5}) {
      const auto img = frame_with({}, noise, seed++, moving_object(dx, dy));
      for (std::size_t k = 0; k < dets.size(); ++k) {
        auto d = dets[k].detect(img.cview());
        EXPECT_TRUE(d);
        for (const auto& set :
             {*d->passing_lasers(), *d->rejected_lasers(), *d->passing_leds(), *d->rejected_leds()})
          for (const Blob& b : set) n[k].pixels += b.pixel_count;
        n[k].markers += passing(*d->passing_lasers()) + passing(*d->passing_leds());
      }
    }
  }
  return n;
}

TEST(MarkerDetector, CombingFromMotionIsSuppressed) {
  const auto n = count_combing(2.0);
  const auto &none = n[0], &horizontal = n[1], &envelope = n[2], &resample = n[3];
  std::printf(
      "combing over 42 motions (1-10 px horizontal, 0-3 px vertical, sub-pixel, clipped highlight):\n"
      "  no test          %7d px %4d markers\n  horizontal shift %7d px %4d markers\n"
      "  envelope         %7d px %4d markers\n  resample         %7d px %4d markers\n",
      none.pixels, none.markers, horizontal.pixels, horizontal.markers, envelope.pixels, envelope.markers,
      resample.pixels, resample.markers);
  EXPECT_GT(none.markers, 42);        // the motion does produce combing
  EXPECT_GT(horizontal.markers, 42);  // the horizontal-shift match alone leaves much of it
  EXPECT_EQ(envelope.markers, 0);
  EXPECT_EQ(resample.markers, 0);
  EXPECT_LT(resample.pixels, horizontal.pixels / 20 + 1);
}

TEST(MarkerDetector, MarkersSurviveMotionOfTheSceneAroundThem) {
  auto det = make_detector();
  for (double dx : {2.0, 6.0, 10.0}) {
    const auto ms = standard_markers();
    const auto img = frame_with(ms, 2.0, 55, moving_object(dx, 1.0));
    auto d = det.detect(img.cview());
    ASSERT_TRUE(d);
    for (const Marker& m : ms) EXPECT_LT(nearest(*d, m), 1.0);
    EXPECT_EQ(passing(*d->passing_lasers()), 4);
    EXPECT_EQ(passing(*d->passing_leds()), 3);
  }
}

TEST(MarkerDetector, HiddenSpotsKeepTheCentre) {
  MarkerDetectorConfig cfg;
  cfg.servo_min_lasers = 1;  // the remembered pattern stands in for hidden spots
  auto det = make_detector(cfg);
  const auto all = standard_markers();
  const Vec2<double> truth = 0.25 * (Vec2<double>(all[0].x, all[0].y) + Vec2<double>(all[1].x, all[1].y) +
                                     Vec2<double>(all[2].x, all[2].y) + Vec2<double>(all[3].x, all[3].y));
  ASSERT_TRUE(det.detect(frame_with(all, 1.5, 3).cview()));
  for (int hidden = 1; hidden <= 3; ++hidden) {
    std::vector<Marker> ms(all.begin() + hidden, all.end());
    auto d = det.detect(frame_with(ms, 1.5, 10 + static_cast<unsigned>(hidden)).cview());
    ASSERT_TRUE(d);
    auto c = d->laser_centre();
    ASSERT_TRUE(c);
    EXPECT_EQ(c->spots, 4 - hidden);
    EXPECT_TRUE(c->corrected);
    EXPECT_LT((c->uv - truth).norm(), 1.0) << hidden << " hidden";
    // A plain mean of the visible spots would be far off.
    Vec2<double> plain = Vec2<double>::Zero();
    for (int i = hidden; i < 4; ++i)
      plain += Vec2<double>(all[static_cast<std::size_t>(i)].x, all[static_cast<std::size_t>(i)].y);
    plain /= 4.0 - hidden;
    EXPECT_GT((plain - truth).norm(), 10.0);
  }
}

TEST(MarkerDetector, LasersBesideSaturatedSpeculars) {
  auto det = make_detector();
  const std::vector<Marker> ms = {{300.4, 200.2, 5.0, 50.0, Field::Even},
                                  {340.6, 240.5, 4.0, 45.0, Field::Even}};
  for (double dx : {0.0, 3.0, 7.0}) {
    // Saturated highlights 2-4 pixels from the spots' rims, moving between fields.
    const auto spec = [dx](double x, double y, Field f) {
      const double s = f == Field::Odd ? dx : 0.0;
      return 500.0 * test::spot(x - s, y, 290.0, 200.0 + 11.0, 3.0) +
             500.0 * test::spot(x - s, y, 352.0, 238.0, 3.5);
    };
    const auto img = frame_with(ms, 2.0, 21, spec);
    auto d = det.detect(img.cview());
    ASSERT_TRUE(d);
    for (const Marker& m : ms) EXPECT_LT(nearest(*d, m), 1.0) << "dx " << dx;
    EXPECT_EQ(passing(*d->passing_lasers()), 2) << "dx " << dx;
    EXPECT_EQ(passing(*d->passing_leds()), 0) << "dx " << dx;
  }
}

TEST(MarkerDetector, MovingInstrumentWithSpecularStripeCrossingLasers) {
  auto det = make_detector();
  const auto ms = standard_markers();
  int frames = 0;
  for (double pos = 150.0; pos < 320.0; pos += 17.0, ++frames) {
    // A dark metallic shaft (no markers) with a saturated stripe along it, moving 6 px and 1.5 px
    // between fields, passing over the laser spots (it hides the ones it covers).
    const auto tool = [pos](double x, double y, Field f) {
      const double s = f == Field::Odd ? 6.0 : 0.0, t = f == Field::Odd ? 1.5 : 0.0;
      const double u = x - pos - s - 0.4 * (y - t - 180.0);
      const double inside = test::edge(u, 0.0, -12.0, 0.0, 0.0) * (1.0 - test::edge(u, 0.0, 12.0, 0.0, 0.0));
      return inside * (-60.0 + 420.0 * std::exp(-0.5 * (u - 3.0) * (u - 3.0) / 4.0));
    };
    const auto img = frame_with(ms, 2.0, 300 + static_cast<unsigned>(frames), tool);
    auto d = det.detect(img.cview());
    ASSERT_TRUE(d);
    // Every spot far enough from the shaft is found; nothing else is reported as a marker.
    for (int i = 0; i < 4; ++i) {
      const Marker& m = ms[static_cast<std::size_t>(i)];
      const double u = m.x - pos - 0.4 * (m.y - 180.0);
      if (std::abs(u) > 12.0 + m.r + 8.0) {
        EXPECT_LT(nearest(*d, m), 1.0) << "pos " << pos << " spot " << i;
      }
    }
    // A passing blob lies on a spot: its centroid inside the spot's disc (a spot the shaft partly
    // covers shows its visible part, whose centroid stays within the radius), else it is false.
    for (const Blob& b : *d->passing_lasers()) {
      double slack = 1e9;  // distance to the nearest spot minus that spot's radius
      for (int i = 0; i < 4; ++i) {
        const Marker& m = ms[static_cast<std::size_t>(i)];
        slack = std::min(slack, std::hypot(b.centroid.x() - m.x, b.centroid.y() - m.y) - m.r);
      }
      EXPECT_LT(slack, 0.0) << "false laser at " << b.centroid.transpose() << " pos " << pos;
    }
    EXPECT_EQ(passing(*d->passing_leds()), 3) << "pos " << pos;
  }
}

TEST(MarkerDetector, SmallFaintMarkers) {
  auto det = make_detector();
  for (unsigned s = 0; s < 5; ++s) {
    const std::vector<Marker> ms = {{150.3 + s, 100.7, 3.0, 22.0, Field::Even},
                                    {400.6, 420.2 + s, 3.0, 22.0, Field::Odd}};
    auto d = det.detect(frame_with(ms, 2.0, 40 + s).cview());
    ASSERT_TRUE(d);
    for (const Marker& m : ms) EXPECT_LT(nearest(*d, m), 1.0) << s;
    EXPECT_EQ(passing(*d->passing_lasers()), 1);
    EXPECT_EQ(passing(*d->passing_leds()), 1);
  }
}

TEST(MarkerDetector, NoMarkersMeansNothingFoundAndTheSafetyCheckFails) {
  auto det = make_detector();
  for (unsigned s = 0; s < 5; ++s) {
    auto d = det.detect(frame_with({}, 3.0, 70 + s, moving_object(4.0 + s, 0.5 * s)).cview());
    ASSERT_TRUE(d);
    EXPECT_EQ(passing(*d->passing_lasers()), 0);
    EXPECT_EQ(passing(*d->passing_leds()), 0);
    EXPECT_EQ(d->laser_centre().code(), Errc::kSafetyStop);
    EXPECT_EQ(d->leds_for_servo().code(), Errc::kSafetyStop);
  }
}

TEST(MarkerDetector, FewPixelsFailTheSnrCheck) {
  MarkerDetectorConfig c;
  c.min_marker_pixels = 200;  // more than a radius-4 LED has on its field
  c.min_marker_sigma = 0.0;   // the fixed count alone (the paper's rule)
  auto det = make_detector(c);
  auto d = det.detect(frame_with(standard_markers(), 1.0, 5).cview());
  ASSERT_TRUE(d);
  EXPECT_TRUE(d->passing_leds()->empty());
  EXPECT_GE(d->rejected_leds()->size(), 3u);
  for (const Blob& b : *d->rejected_leds()) EXPECT_FALSE(b.snr_passed);
  EXPECT_EQ(d->leds_for_servo().code(), Errc::kSafetyStop);
}

TEST(MarkerDetector, RemovalLeavesNoNyquistEnergyWhereMarkersWere) {
  auto det = make_detector();
  const auto ms = standard_markers();
  auto img = frame_with(ms, 2.0, 9);
  auto d = det.detect(img.cview());
  ASSERT_TRUE(d);
  const std::int32_t thr = std::min(d->stats.threshold[0], d->stats.threshold[1]);
  std::vector<Blob> blobs;
  for (const auto& set :
       {*d->passing_lasers(), *d->rejected_lasers(), *d->passing_leds(), *d->rejected_leds()})
    blobs.insert(blobs.end(), set.begin(), set.end());
  ASSERT_TRUE(remove_markers<std::uint8_t>(img.view(), blobs));
  for (const Marker& m : ms) {
    std::int32_t peak = 0;
    for (int y = static_cast<int>(m.y - m.r - 2); y <= static_cast<int>(m.y + m.r + 2); ++y)
      for (int x = static_cast<int>(m.x - m.r - 2); x <= static_cast<int>(m.x + m.r + 2); ++x)
        peak = std::max(peak, std::abs(blink_response_at<std::uint8_t>(img.cview(), x, y)));
    EXPECT_LT(peak, thr / 2) << m.x << "," << m.y;
  }
  auto after = det.detect(img.cview());
  ASSERT_TRUE(after);
  EXPECT_EQ(passing(*after->passing_lasers()) + passing(*after->passing_leds()), 0);
}

TEST(MarkerDetector, RoiTrackingFallsBackToTheFullFrame) {
  auto det = make_detector();
  auto d1 = det.detect(frame_with(standard_markers(), 2.0, 1).cview());
  ASSERT_TRUE(d1);
  EXPECT_TRUE(d1->stats.full_frame);
  auto d2 = det.detect(frame_with(standard_markers(3.0, 2.0), 2.0, 2).cview());
  ASSERT_TRUE(d2);
  EXPECT_FALSE(d2->stats.full_frame);
  EXPECT_EQ(passing(*d2->passing_lasers()), 4);
  // One LED jumps out of its region: the ROI pass misses it, the full frame finds it.
  auto ms = standard_markers(3.0, 2.0);
  ms[6].x = 700.0;
  ms[6].y = 520.0;
  auto d3 = det.detect(frame_with(ms, 2.0, 3).cview());
  ASSERT_TRUE(d3);
  EXPECT_TRUE(d3->stats.full_frame);
  for (const Marker& m : ms) EXPECT_LT(nearest(*d3, m), 1.0);
}

TEST(MarkerDetector, LowPassReducesCentreJitterByItsGain) {
  // y_k = a x_k + (1 - a) y_{k-1} on independent jitter of variance s^2 has the steady variance
  // a / (2 - a) s^2: 0.176 s^2 at a = 0.3 (0.43 at a = 0.6, 1 without filtering). Variances about
  // the mean centre (the low-pass does not remove a bias); 160 frames after 10 to settle: the
  // filtered series has ~30 independent samples, so the ratio is known to about +-25 %.
  MarkerDetectorConfig c;
  c.lowpass_alpha = 0.3;
  auto det = make_detector(c);
  const auto ms = standard_markers();
  std::vector<Vec2<double>> raw, filt;
  for (unsigned s = 0; s < 170; ++s) {
    auto d = det.detect(frame_with(ms, 6.0, 500 + s).cview());
    ASSERT_TRUE(d);
    auto cc = d->laser_centre();
    ASSERT_TRUE(cc);
    if (s < 10) continue;  // settle
    raw.push_back(cc->uv);
    filt.push_back(cc->uv_filtered);
  }
  const auto variance = [](const std::vector<Vec2<double>>& v) {
    Vec2<double> m = Vec2<double>::Zero();
    for (const auto& x : v) m += x;
    m /= static_cast<double>(v.size());
    double s2 = 0.0;
    for (const auto& x : v) s2 += (x - m).squaredNorm();
    return s2 / static_cast<double>(v.size() - 1);
  };
  const double ratio = variance(filt) / variance(raw);
  const double expected = 0.3 / (2.0 - 0.3);
  std::printf("low-pass variance ratio %.3f (expected %.3f)\n", ratio, expected);
  EXPECT_GT(ratio, 0.6 * expected);
  EXPECT_LT(ratio, 1.5 * expected);
}

TEST(MarkerDetector, NoAllocationAfterTheFirstFrameAndNoexcept) {
  auto det = make_detector();
  static_assert(noexcept(det.detect(std::declval<ImageView<const std::uint8_t>>())));
  std::vector<Image<std::uint8_t>> frames;
  for (int i = 0; i < 8; ++i)
    frames.push_back(frame_with(standard_markers(1.5 * i, 0.7 * i), 2.0, 900u + static_cast<unsigned>(i),
                                moving_object(5.0, 1.0)));
  ASSERT_TRUE(det.detect(frames[0].cview()));
  test::AllocationCounter counter;
  for (int k = 0; k < 3; ++k)
    for (const auto& f : frames) {
      auto d = det.detect(f.cview());
      ASSERT_TRUE(d);
      EXPECT_TRUE(d->laser_centre());
    }
  EXPECT_EQ(counter.count(), 0u);
}

TEST(MarkerDetector, SixteenBitFrames) {
  auto det = MarkerDetector<std::uint16_t>::create({});
  ASSERT_TRUE(det);
  const auto ms = standard_markers();
  const auto img = frame_with<std::uint16_t>(ms, 2.0, 4, nullptr, 768, 572, 200.0);
  auto d = det->detect(img.cview());
  ASSERT_TRUE(d);
  EXPECT_EQ(passing(*d->passing_lasers()), 4);
  EXPECT_EQ(passing(*d->passing_leds()), 3);
  for (const Marker& m : ms) EXPECT_LT(nearest(*d, m), 1.0);
}

TEST(MarkerDetector, BadInputGivesClearErrors) {
  MarkerDetectorConfig c;
  c.expected_lasers = 0;
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c = {};
  c.threshold_sigmas = -1.0;
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c = {};
  c.threshold_even = 1 << 30;
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kOutOfRange);
  c = {};
  c.lowpass_alpha = 0.0;
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c = {};
  c.combing.max_shift = 1000;
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c = {};
  c.roi_margin = 1 << 30;  // b.width + 2 * margin would overflow
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c = {};
  c.max_elongation = 0.5;
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c.max_elongation = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c = {};
  c.occlusion_fraction = 1.5;
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c.occlusion_fraction = -0.1;
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c = {};
  c.compensated_relative_tolerance = -0.1;
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c.compensated_relative_tolerance = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c = {};
  c.max_split_pixels = -1;
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);
  c.border_fraction = 1.5;
  c.max_split_pixels = 0;
  EXPECT_EQ(MarkerDetector<std::uint8_t>::create(c).code(), Errc::kInvalidArgument);

  auto det = make_detector();
  EXPECT_EQ(det.detect(ImageView<const std::uint8_t>()).code(), Errc::kEmptyInput);
  std::vector<std::uint8_t> px(64 * 65, 0);
  EXPECT_EQ(det.detect(ImageView<const std::uint8_t>(px.data(), 64, 63)).code(), Errc::kInvalidArgument);
  EXPECT_EQ(det.detect(ImageView<const std::uint8_t>(px.data(), 4, 64)).code(), Errc::kInvalidArgument);
  const ImageView<const std::uint8_t> ok_view(px.data(), 64, 64);
  EXPECT_EQ(det.detect(ok_view, Rect{60, 0, 10, 10}).code(), Errc::kOutOfRange);
  EXPECT_EQ(det.detect(ok_view, Rect{0, 0, 0, 10}).code(), Errc::kEmptyInput);
  EXPECT_TRUE(det.detect(ok_view, Rect{8, 8, 16, 16}));
  Image<std::uint8_t> small(64, 64, 0);
  EXPECT_EQ(remove_markers<std::uint8_t>(small.view(), {}, -1).code(), Errc::kInvalidArgument);
}

// Within max_shift + half_width of a side border a motion that moves the compared pattern out of
// the image cannot be ruled out. The detector keeps candidates that only such a motion explains and
// decides their blobs as a whole (MarkerDetectorConfig::border_blob_test, docs/markers.md): without
// that, every candidate there is dropped as combing and these markers are lost.
TEST(MarkerDetector, MarkersNearTheSideBordersAreFound) {
  const std::vector<Marker> ms{{5.0, 200.0, 4.0, 90.0, Field::Even},
                               {762.0, 300.0, 4.0, 90.0, Field::Even},
                               {6.0, 420.0, 4.0, 90.0, Field::Odd}};
  const auto img = frame_with(ms, 1.0, 31);
  auto det = make_detector();
  auto d = det.detect(img.cview());
  ASSERT_TRUE(d);
  for (const Marker& m : ms) EXPECT_LT(nearest(*d, m), 1.0) << m.x << "," << m.y;
  EXPECT_EQ(passing(*d->passing_lasers()), 2);
  EXPECT_EQ(passing(*d->passing_leds()), 1);
  EXPECT_EQ(d->stats.blobs_border, 0);
  // The old behaviour (all border-band candidates dropped as combing) loses them.
  MarkerDetectorConfig off;
  off.border_blob_test = false;
  auto det_off = make_detector(off);
  auto d_off = det_off.detect(img.cview());
  ASSERT_TRUE(d_off);
  std::printf("markers near the side borders: %d of 3 found with border_blob_test, %d without\n",
              passing(*d->passing_lasers()) + passing(*d->passing_leds()),
              passing(*d_off->passing_lasers()) + passing(*d_off->passing_leds()));
  EXPECT_EQ(passing(*d_off->passing_lasers()) + passing(*d_off->passing_leds()), 0);
}

// A spot cut by a side border (its light reaches column 0) has no measurable centre: the part
// beyond the border is missing, so its centroid would be off by up to its radius. The border rule
// drops it, and the laser centre goes on from the remembered pattern, as with a hidden spot. The
// pattern drifts out through the left border, 2 px per frame. A spot whose rim only touches column
// 0 (light there below a quarter of its peak) keeps an accurate centre and may be kept.
TEST(MarkerDetector, SpotsCutByTheSideBorderCountAsHidden) {
  const auto lasers = standard_markers();  // 0-3 lasers, 4-6 LEDs
  MarkerDetectorConfig cfg;
  cfg.servo_min_lasers = 1;  // cut spots count as hidden: the remembered pattern stands in
  auto det = make_detector(cfg);
  int cut_frames = 0, dropped_by_rule = 0;
  for (int k = 0; k < 24; ++k) {
    const double dx = 40.0 - 2.0 * k - 200.3;  // the pattern's left column at x = 40 .. -6
    std::vector<Marker> ms = standard_markers(dx, 0.0);
    for (std::size_t i = 4; i < ms.size(); ++i) ms[i] = lasers[i];  // the LEDs stay
    Vec2<double> truth = Vec2<double>::Zero();
    int cut = 0, clear = 0;
    for (int i = 0; i < 4; ++i) {
      const Marker& m = ms[static_cast<std::size_t>(i)];
      truth += 0.25 * Vec2<double>(m.x, m.y);
      const double inner = m.x - m.r - 0.5;  // where the disc's light ends on the border side
      cut += inner <= -0.5 ? 1 : 0;          // at least half the amplitude at column 0
      clear += inner >= 1.0 ? 1 : 0;
    }
    auto d = det.detect(frame_with(ms, 1.5, 200 + static_cast<unsigned>(k)).cview());
    ASSERT_TRUE(d);
    dropped_by_rule += d->stats.blobs_border;
    // Every reported spot is a whole one: within 1 px of a true centre.
    for (const Blob& b : *d->passing_lasers()) {
      double best = 1e9;
      for (int i = 0; i < 4; ++i) {
        const Marker& m = ms[static_cast<std::size_t>(i)];
        best = std::min(best, std::hypot(b.centroid.x() - m.x, b.centroid.y() - m.y));
      }
      EXPECT_LT(best, 1.0) << "frame " << k << ": a spot at x = " << b.centroid.x();
    }
    auto c = d->laser_centre();
    ASSERT_TRUE(c) << "frame " << k;
    EXPECT_LT((c->uv - truth).norm(), 1.0) << "frame " << k;
    if (cut > 0 && cut + clear == 4) {
      ++cut_frames;
      EXPECT_EQ(passing(*d->passing_lasers()), clear) << "frame " << k;
      EXPECT_EQ(c->spots, clear) << "frame " << k;
      EXPECT_TRUE(c->corrected) << "frame " << k;
    } else if (cut == 0 && clear == 4) {
      EXPECT_EQ(passing(*d->passing_lasers()), 4) << "frame " << k;
    }
  }
  std::printf(
      "pattern leaving through the left border: %d frames with cut spots, %d blobs dropped by "
      "the border rule\n",
      cut_frames, dropped_by_rule);
  EXPECT_GE(cut_frames, 5);       // left column at x = 6, 4, 0, -2, -4, -6
  EXPECT_GT(dropped_by_rule, 0);  // the rule, not the threshold, is what drops them
}

TEST(MarkerDetector, CombingAtTheSideBordersIsSuppressed) {
  // A bright object between a side border and a (slanted) edge a few pixels from it, moving
  // 3-10 px either way between the fields, so that its combing comes in from beyond the border.
  auto det = make_detector();
  int markers = 0, candidates = 0, border_blobs = 0;
  unsigned seed = 90;
  for (const bool right : {false, true})
    for (const double x0 : {-4.0, 0.0, 7.0})
      for (const double dx : {3.0, 10.0, -9.0})
        for (const double slope : {0.0, 0.3}) {
          const auto object = [=](double x, double y, Field f) {
            const double xs = x - (f == Field::Odd ? dx : 0.0);
            const double xe = (right ? 767.0 - x0 : x0) + slope * (y - 300.0);
            const double u = right ? xs - xe : xe - xs;  // > 0 on the border's side of the edge
            return 110.0 * test::edge(u, 0.0, 0.0, 0.0, 0.0) * test::edge(y, 0.0, 120.0, 0.0, 0.0) *
                   (1.0 - test::edge(y, 0.0, 460.0, 0.0, 0.0));
          };
          auto d = det.detect(frame_with({}, 2.0, seed++, object).cview());
          ASSERT_TRUE(d);
          markers += passing(*d->passing_lasers()) + passing(*d->passing_leds());
          candidates += d->stats.candidates;
          border_blobs += d->stats.blobs_border;
        }
  EXPECT_GT(candidates, 1000);  // the motion does light the filter at the borders
  // The combing the pixel test cannot rule out is there, and the per-blob border rule drops it.
  std::printf("combing at the side borders: %d candidates, %d blobs dropped by the border rule, %d markers\n",
              candidates, border_blobs, markers);
  EXPECT_GT(border_blobs, 0);
  // Any rule that lets markers near the borders through must keep this at zero.
  EXPECT_EQ(markers, 0);
}

TEST(LaserPattern, NonFiniteSpotsAreDroppedNotIndexed) {
  LaserPattern p;
  bool corrected = false;
  const std::vector<Vec2<double>> all{{10, 10}, {30, 10}, {30, 30}, {10, 30}};
  p.update(all, 4, corrected);
  // Three spots, one of them NaN: the two finite ones are matched to the remembered pattern.
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<Vec2<double>> some{{11, 10}, {nan, nan}, {31, 30}};
  const Vec2<double> c = p.update(some, 4, corrected);
  EXPECT_TRUE(corrected);
  EXPECT_TRUE(c.allFinite());
  EXPECT_NEAR(c.x(), 21.0, 1e-9);
  EXPECT_NEAR(c.y(), 20.0, 1e-9);
  const std::vector<Vec2<double>> none{{nan, 1.0}};
  EXPECT_TRUE(p.update(none, 4, corrected).allFinite());
}

}  // namespace
