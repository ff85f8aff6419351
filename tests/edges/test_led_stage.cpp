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

}  // namespace
