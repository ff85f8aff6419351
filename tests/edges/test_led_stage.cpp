#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <trocar/vision/led_stage.hpp>
#include <vector>

#include "alloc_counter.hpp"
#include "render.hpp"

namespace {

using trocar::Errc;
using trocar::Field;
using trocar::Image;
using trocar::Vec2;
using trocar::geometry::Ellipse;
using trocar::vision::LedStage;
using trocar::vision::LedStageConfig;
namespace tt = trocar::test;

constexpr int kPalWidth = 768, kPalFieldRows = 288;

// Three LEDs along a line in frame coordinates, rendered into one field of a PAL frame.
struct Scene {
  std::vector<Ellipse<double>> leds;
  Image<float> field_img;
  tt::BlobSet blobs;
};

Scene make_scene(Field f, const std::vector<Ellipse<double>>& leds, double noise, std::uint32_t seed) {
  Scene s;
  s.leds = leds;
  s.field_img = Image<float>(kPalWidth, kPalFieldRows, 0.0f);
  for (const auto& e : leds) tt::render_ellipse(s.field_img, e, 100.0f, trocar::first_row(f), 2);
  std::mt19937 rng(seed);
  tt::add_noise(s.field_img, noise, rng);
  s.blobs = tt::label_blobs(s.field_img, f, 50.0f);
  return s;
}

std::vector<Ellipse<double>> tool_leds(Vec2<double> p1, Vec2<double> dir, double spacing, double a,
                                       double b) {
  const double ang = std::atan2(dir.y(), dir.x()) + std::numbers::pi / 2;  // LED major axis across the tool
  std::vector<Ellipse<double>> out;
  for (int k = 0; k < 3; ++k) {
    const Vec2<double> c = p1 + k * spacing * dir.normalized();
    out.push_back(tt::ellipse(c.x(), c.y(), a, b, ang));
  }
  return out;
}

TEST(LedStage, FindsThreeOrderedCollinearEllipsesWithTheirRollFeature) {
  for (const Field f : {Field::Odd, Field::Even}) {
    const auto leds = tool_leds(Vec2<double>(300.3, 201.7), Vec2<double>(1.0, 0.6), 45.0, 12.0, 7.0);
    auto scene = make_scene(f, leds, 1.0, 41);
    ASSERT_EQ(scene.blobs.blobs.size(), 3u);
    // Present the blobs (found in raster order, p1 first) scrambled: the stage orders them.
    std::rotate(scene.blobs.blobs.begin(), scene.blobs.blobs.begin() + 1, scene.blobs.blobs.end());
    LedStage stage;
    auto r = stage.process(scene.field_img.cview(), f, scene.blobs.blobs);
    ASSERT_TRUE(r) << r.error().message;
    for (int k = 0; k < 3; ++k) {
      const auto& got = r->leds[static_cast<std::size_t>(k)];
      EXPECT_LT((got.center - leds[static_cast<std::size_t>(k)].center).norm(), 0.25) << "LED " << k;
      EXPECT_NEAR(got.a, 12.0, 0.5);
      EXPECT_NEAR(got.b, 7.0, 0.5);
      EXPECT_LT(got.center_sigma(), 0.3);
    }
    EXPECT_EQ(r->blob_index[0], 2);
    EXPECT_EQ(r->blob_index[1], 0);
    EXPECT_EQ(r->blob_index[2], 1);
    EXPECT_GT(r->axis.dot(Vec2<double>(1.0, 0.6).normalized()), 0.999);
    EXPECT_LT(r->collinearity_rms, 0.2);
    EXPECT_NEAR(r->roll.ratio, 7.0 / 12.0, 0.04);
    EXPECT_GT(r->roll.sigma, 0.0);
    EXPECT_LT(r->roll.sigma, 0.05);
    // The axis hint reverses the order.
    LedStageConfig cfg;
    cfg.axis_hint = Vec2<double>(-1.0, -0.5);
    auto rev = stage.process(scene.field_img.cview(), f, scene.blobs.blobs, cfg);
    ASSERT_TRUE(rev);
    EXPECT_LT((rev->leds[0].center - leds[2].center).norm(), 0.25);
    EXPECT_LT((rev->leds[2].center - leds[0].center).norm(), 0.25);
  }
}

TEST(LedStage, RollFeatureFollowsTheAxisRatio) {
  // Rolling the tool turns the LED discs: the minor/major ratio goes from 1 (facing) down.
  double prev = 2.0;
  for (const double ratio : {0.95, 0.75, 0.55, 0.4}) {
    const auto leds =
        tool_leds(Vec2<double>(200.0, 300.0), Vec2<double>(1.0, -0.2), 50.0, 13.0, 13.0 * ratio);
    auto scene = make_scene(Field::Odd, leds, 1.0, 42);
    LedStage stage;
    auto r = stage.process(scene.field_img.cview(), Field::Odd, scene.blobs.blobs);
    ASSERT_TRUE(r) << r.error().message;
    EXPECT_NEAR(r->roll.ratio, ratio, 0.04);
    EXPECT_LT(r->roll.ratio, prev);
    prev = r->roll.ratio;
  }
}

TEST(LedStage, ErrorsForMissingSmallOrMisplacedLeds) {
  const auto leds = tool_leds(Vec2<double>(300.0, 200.0), Vec2<double>(1.0, 0.0), 40.0, 10.0, 8.0);
  auto scene = make_scene(Field::Odd, leds, 1.0, 43);
  ASSERT_EQ(scene.blobs.blobs.size(), 3u);
  LedStage stage;
  const auto img = scene.field_img.cview();
  std::span<const trocar::vision::Blob> blobs(scene.blobs.blobs);
  EXPECT_EQ(stage.process(img, Field::Odd, blobs.first(2)).code(), Errc::kNotVisible);
  EXPECT_EQ(stage.process(trocar::ImageView<const float>{}, Field::Odd, blobs).code(), Errc::kEmptyInput);
  EXPECT_EQ(stage.process(img, Field::Even, blobs).code(), Errc::kInvalidArgument);
  LedStageConfig strict;
  strict.min_pixels = 10000;  // the S/N safety test
  EXPECT_EQ(stage.process(img, Field::Odd, blobs, strict).code(), Errc::kSafetyStop);
  // Three LEDs that are not on one line.
  auto bent = leds;
  bent[1].center.y() += 15.0;
  auto scene2 = make_scene(Field::Odd, bent, 1.0, 44);
  EXPECT_EQ(stage.process(scene2.field_img.cview(), Field::Odd, scene2.blobs.blobs).code(),
            Errc::kDegenerate);
  // A blob with no contour (flat response): not visible.
  Image<float> flat(kPalWidth, kPalFieldRows, 0.0f);
  EXPECT_EQ(stage.process(flat.cview(), Field::Odd, blobs).code(), Errc::kNotVisible);
  // More than three blobs: the three largest are the LEDs.
  auto with_spot = leds;
  with_spot.push_back(tt::ellipse(600.0, 400.0, 3.0, 3.0, 0.0));
  auto scene3 = make_scene(Field::Odd, with_spot, 1.0, 45);
  ASSERT_EQ(scene3.blobs.blobs.size(), 4u);
  auto r = stage.process(scene3.field_img.cview(), Field::Odd, scene3.blobs.blobs);
  ASSERT_TRUE(r) << r.error().message;
  EXPECT_LT((r->leds[0].center - leds[0].center).norm(), 0.3);
}

TEST(LedStage, AllocatesNothingAfterTheFirstFrame) {
  const auto leds = tool_leds(Vec2<double>(310.0, 210.0), Vec2<double>(0.8, 0.6), 42.0, 11.0, 8.0);
  auto scene = make_scene(Field::Odd, leds, 1.0, 46);
  LedStage stage;
  ASSERT_TRUE(stage.process(scene.field_img.cview(), Field::Odd, scene.blobs.blobs));
  trocar::test::AllocationCounter counter;
  for (int i = 0; i < 3; ++i)
    ASSERT_TRUE(stage.process(scene.field_img.cview(), Field::Odd, scene.blobs.blobs));
  EXPECT_EQ(counter.count(), 0u);
}

TEST(LedStage, FixedWorkspaceTakesLargerLedsWithinItsCapAndRejectsBeyond) {
  const auto small = tool_leds(Vec2<double>(310.0, 210.0), Vec2<double>(0.8, 0.6), 42.0, 11.0, 8.0);
  const auto large = tool_leds(Vec2<double>(250.0, 200.0), Vec2<double>(0.8, 0.6), 70.0, 22.0, 16.0);
  auto s_scene = make_scene(Field::Odd, small, 1.0, 47);
  auto l_scene = make_scene(Field::Odd, large, 1.0, 48);
  // A cap that holds the large LEDs: warm up on the small ones, then the large ones allocate nothing.
  LedStage roomy(96, 48, 1000);
  ASSERT_TRUE(roomy.process(s_scene.field_img.cview(), Field::Odd, s_scene.blobs.blobs));
  {
    trocar::test::AllocationCounter counter;
    auto r = roomy.process(l_scene.field_img.cview(), Field::Odd, l_scene.blobs.blobs);
    EXPECT_EQ(counter.count(), 0u);
    ASSERT_TRUE(r) << r.error().message;
    EXPECT_LT((r->leds[0].center - large[0].center).norm(), 0.3);
  }
  // A cap that holds only the small LEDs: the large ones are rejected, still without allocating.
  LedStage tight(40, 24, 1000);
  ASSERT_TRUE(tight.process(s_scene.field_img.cview(), Field::Odd, s_scene.blobs.blobs));
  LedStage few_points(96, 48, 20);
  {
    trocar::test::AllocationCounter counter;
    EXPECT_EQ(tight.process(l_scene.field_img.cview(), Field::Odd, l_scene.blobs.blobs).code(),
              Errc::kOutOfRange);
    EXPECT_EQ(few_points.process(l_scene.field_img.cview(), Field::Odd, l_scene.blobs.blobs).code(),
              Errc::kOutOfRange);
    EXPECT_EQ(counter.count(), 0u);
  }
}

TEST(RollFeature, WeighsByCovarianceAndRejectsEmptyInput) {
  EXPECT_EQ(trocar::vision::roll_feature<double>({}).code(), Errc::kEmptyInput);
  std::vector<Ellipse<double>> es(2);
  es[0].a = 10;
  es[0].b = 5;
  es[0].covariance(2, 2) = es[0].covariance(3, 3) = 0.01;
  es[1].a = 10;
  es[1].b = 8;
  es[1].covariance(2, 2) = es[1].covariance(3, 3) = 1.0;  // far less certain
  auto f = trocar::vision::roll_feature<double>(es);
  ASSERT_TRUE(f);
  EXPECT_GT(f->ratio, 0.5);
  EXPECT_LT(f->ratio, 0.52);
  EXPECT_GT(f->sigma, 0.0);
  // An ellipse without covariance: the uncertainty is unknown, not zero.
  es[1].covariance.setZero();
  EXPECT_EQ(trocar::vision::roll_feature<double>(es).code(), Errc::kInsufficientData);
}

// An LED lit on the even field, 5 px from a clipped highlight whose sharp edge (a shaft against it)
// is slanted across rows (the two fields see it at different columns), 2 grey levels of noise. The
// blink filter takes the edge's field difference for light: the blob's centroid is pulled about
// 0.3 px towards the edge (and fails the bounds below). masked_led_centre() reports
// the LED pixels whose blink-filter support touches clipped ones and centres the LED on its
// observable pixels within a noise bound; far from the highlight it is the blob's centroid.
struct ClippedScene {
  Image<std::uint8_t> frame;
  Image<float> led;
  std::vector<trocar::vision::BlobPixel> px;
  trocar::vision::Blob blob;
};

ClippedScene clipped_scene(double cx, double cy, double gap, double slope, std::uint32_t seed) {
  constexpr int kW = 64, kH = 64;
  ClippedScene s{Image<std::uint8_t>(kW, kH, 0), Image<float>(kW, kH / 2, 0.0f), {}, {}};
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 2.0);
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      double v = 90.0 + noise(rng) + (x >= cx + gap + slope * (y - cy) ? 300.0 : 0.0);
      if (y % 2 == 0) v += 120.0 * std::exp(-((x - cx) * (x - cx) + (y - cy) * (y - cy)) / (2.0 * 1.6 * 1.6));
      s.frame.view()(x, y) = static_cast<std::uint8_t>(std::clamp(std::lround(v), 0L, 255L));
    }
  for (int k = 0; k < kH / 2; ++k)
    for (int x = 0; x < kW; ++x)
      s.led.view()(x, k) = static_cast<float>(
          std::max(0, trocar::vision::blink_response_at<std::uint8_t>(s.frame.cview(), x, 2 * k)));
  // The blob: the pixels above a fifth of the LED's peak within 6 px of it.
  float peak = 0.0f;
  for (int k = 0; k < kH / 2; ++k)
    for (int x = 0; x < kW; ++x)
      if (std::hypot(x - cx, 2 * k - cy) < 3.0) peak = std::max(peak, s.led.view()(x, k));
  int x0 = kW, x1 = -1, y0 = kH, y1 = -1;
  double sw = 0, sx = 0, sy = 0;
  for (int k = 0; k < kH / 2; ++k)
    for (int x = 0; x < kW; ++x) {
      const float r = s.led.view()(x, k);
      if (std::hypot(x - cx, 2 * k - cy) >= 6.0 || !(r > 0.2f * peak)) continue;
      s.px.push_back({x, 2 * k, r});
      x0 = std::min(x0, x);
      x1 = std::max(x1, x);
      y0 = std::min(y0, 2 * k);
      y1 = std::max(y1, 2 * k);
      sw += r;
      sx += r * x;
      sy += r * 2 * k;
    }
  s.blob.field = Field::Even;
  s.blob.pixels = s.px;
  s.blob.bbox = trocar::Rect{x0, y0, x1 - x0 + 1, y1 - y0 + 1};
  s.blob.centroid = s.blob.centre = Vec2<double>(sx / sw, sy / sw);
  return s;
}

TEST(MaskedLedCentre, CentresAnLedBesideASlantedClippedEdgeOnItsObservablePixels) {
  constexpr int kRuns = 40;
  Vec2<double> bias = Vec2<double>::Zero();
  double var = 0.0;
  int masked = 0;
  for (int i = 0; i < kRuns; ++i) {
    const Vec2<double> truth(30.3 + 0.13 * (i % 5), 32.0 + 0.23 * (i % 4));
    auto s = clipped_scene(truth.x(), truth.y(), 5.0, 0.35, 200u + static_cast<std::uint32_t>(i));
    auto c = trocar::vision::masked_led_centre<std::uint8_t>(s.frame.cview(), s.led.cview(), Field::Even,
                                                             s.blob, 4, 255);
    ASSERT_TRUE(c);
    masked += c->masked > 0 ? 1 : 0;
    bias += (c->centre - truth) / kRuns;
    var += (c->centre - truth).squaredNorm() / kRuns;
    EXPECT_LT((c->centre - truth).norm(), 0.4) << "run " << i;  // about 4 sigma of one centre
  }
  EXPECT_EQ(masked, kRuns);  // every run reports pixels next to the clipped edge
  // The mean error within 3 standard errors of the per-run scatter, plus 0.03 px of sampling.
  EXPECT_LT(bias.norm(), 3.0 * std::sqrt(var / kRuns) + 0.03);
  // Far from the highlight nothing is masked and the centre is the blob's centroid.
  auto s = clipped_scene(30.4, 32.2, 14.0, 0.35, 7u);
  auto c = trocar::vision::masked_led_centre<std::uint8_t>(s.frame.cview(), s.led.cview(), Field::Even,
                                                           s.blob, 4, 255);
  ASSERT_TRUE(c);
  EXPECT_EQ(c->masked, 0);
  EXPECT_LT((c->centre - s.blob.centroid).norm(), 1e-9);
}

}  // namespace
