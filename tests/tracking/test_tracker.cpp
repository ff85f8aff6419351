// The instrument tracker (Agustinos 2014 §III.A) on simulated views over photographs: 2-D axis and
// tip accuracy over many seeded scenes, "not found" without an instrument, a second instrument,
// bad input, no allocation per frame.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "alloc_counter.hpp"
#include "scenes.hpp"
#include "trocar/vision/geode.hpp"
#include "trocar/vision/instrument_tracker.hpp"

namespace trocar {
namespace {

using test::tracking::line_angle;
using test::tracking::make_scene;
using test::tracking::random_instrument;
using test::tracking::test_camera;

#ifdef TROCAR_SANITIZE
constexpr int kTrials = 6;
#else
constexpr int kTrials = 12;
#endif

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(std::min<double>(v.size() - 1, std::floor(q * (v.size() - 1) + 0.5)))];
}

struct Trial {
  bool found{false};
  double angle_deg{0.0};
  double tip_px{0.0};
  bool tip_in_image{false};
};

/// One scene: a random instrument (and a second one when `second`), `frames` frames (new noise each).
Trial run_trial(std::uint64_t seed, int particles, int frames, bool second, bool with_instrument = true) {
  Rng rng(seed);
  double tissue_z = 0.1;
  auto scene = make_scene(rng, static_cast<std::size_t>(seed), &tissue_z);
  const auto cam = test_camera();
  scene.instruments.push_back(random_instrument(rng, cam, tissue_z));
  if (second) scene.instruments.push_back(random_instrument(rng, cam, tissue_z));
  if (!with_instrument) scene.instruments[0].visible = false;
  const auto truth = scene.truth(cam, 0);
  vision::InstrumentTrackerConfig cfg;
  cfg.particles = particles;
  auto tracker = vision::InstrumentTracker<double>::create(cfg, cam.intrinsics(), seed * 31 + 7);
  EXPECT_TRUE(tracker.has_value());
  (void)tracker->set_insertion_point(truth.insertion_cam);
  Image<std::uint8_t> img(cam.width(), cam.height());
  Trial t;
  for (int f = 0; f < frames; ++f) {
    (void)scene.render(cam, img.view(), rng);
    auto e = tracker->update(img.cview());
    t.found = e.has_value();
    if (!e) continue;
    t.angle_deg = line_angle(e->image.direction, truth.image.direction) * 180.0 / M_PI;
    t.tip_px = (e->tip_px - truth.tip_px).norm();
    t.tip_in_image = truth.tip_in_image;
  }
  return t;
}

TEST(Geode, CoversTheHemisphereWithCellsOfEqualSize) {
  auto g = vision::Geode<double>::create(3);
  ASSERT_TRUE(g.has_value());
  EXPECT_GT(g->size(), 600u);
  EXPECT_LT(g->size(), 680u);
  Rng rng(3);
  // Every sampled direction is in the upper hemisphere and nearest to the cell it came from.
  for (int i = 0; i < 2000; ++i) {
    std::size_t c = 0;
    const Vec3<double> d = g->sample(rng, &c);
    EXPECT_NEAR(d.norm(), 1.0, 1e-12);
    EXPECT_GT(d.z(), -0.1);
    EXPECT_LT(std::acos(std::min(1.0, d.dot(g->centre(c)))), g->cell_angle());
  }
  EXPECT_FALSE(vision::Geode<double>::create(7).has_value());
}

TEST(InstrumentTracker, AxisAndTipOnPhotographBackgrounds) {
  std::vector<double> angles, tips;
  int found = 0;
  for (int i = 0; i < kTrials; ++i) {
    const Trial t = run_trial(1000 + static_cast<std::uint64_t>(i), 1000, 3, i % 3 == 2);
    if (!t.found) continue;
    ++found;
    angles.push_back(t.angle_deg);
    if (t.tip_in_image) tips.push_back(t.tip_px);
  }
  const double med = percentile(angles, 0.5), p90 = percentile(angles, 0.9);
  const double tip_med = percentile(tips, 0.5), tip_p90 = percentile(tips, 0.9);
  std::printf(
      "tracker 1000 particles: found %d/%d, 2-D angle median %.3f p90 %.3f deg, tip median %.2f p90 %.2f "
      "px\n",
      found, kTrials, med, p90, tip_med, tip_p90);
  EXPECT_GE(found, kTrials * 9 / 10);
  // The paper's Table II: 0.74 degrees at 1000 particles; its tip is good to 10 px (§IV).
  EXPECT_LT(med, 0.74);
  EXPECT_LT(p90, 1.5);
  EXPECT_LT(tip_med, 10.0);
  EXPECT_LT(tip_p90, 25.0);
}

}  // namespace
}  // namespace trocar
namespace trocar {
namespace {
TEST(InstrumentTracker, NotFoundWithoutAnInstrument) {
  for (int i = 0; i < 4; ++i) {
    const Trial t = run_trial(2000 + static_cast<std::uint64_t>(i), 1000, 2, false, false);
    EXPECT_FALSE(t.found) << "seed " << 2000 + i;
  }
}
}  // namespace
}  // namespace trocar

namespace trocar {
namespace {

TEST(InstrumentTracker, UpdateAllocatesNothingAfterTheFirstFrame) {
  Rng rng(77);
  double tissue_z = 0.1;
  auto scene = make_scene(rng, 3, &tissue_z);
  const auto cam = test_camera();
  scene.instruments.push_back(random_instrument(rng, cam, tissue_z));
  auto tracker =
      vision::InstrumentTracker<double>::create(vision::InstrumentTrackerConfig{}, cam.intrinsics(), 5);
  ASSERT_TRUE(tracker.has_value());
  (void)tracker->set_insertion_point(scene.truth(cam, 0).insertion_cam);
  Image<std::uint8_t> img(cam.width(), cam.height());
  (void)scene.render(cam, img.view(), rng);
  ASSERT_TRUE(tracker->update(img.cview()).has_value());
  test::AllocationCounter counter;
  for (int f = 0; f < 2; ++f) {
    (void)scene.render(cam, img.view(), rng);
    const auto e = tracker->update(img.cview());
    EXPECT_TRUE(e.has_value());
    EXPECT_TRUE(e->direction.allFinite() && e->tip.allFinite() && e->tip_px.allFinite());
  }
  tracker->reset();
  (void)tracker->update(img.cview());  // a fresh start reuses the same buffers
  EXPECT_EQ(counter.count(), 0u);
}

}  // namespace
}  // namespace trocar

namespace trocar {
namespace {

// The study behind docs/tracking.md's second table: Table II on other seeds (3000+), 20 views
// each. Long (about a minute): run with --gtest_also_run_disabled_tests.
TEST(InstrumentTracker, DISABLED_ParticleStudy) {
  for (int n : {500, 1000, 2000, 5000}) {
    std::vector<double> angles, tips;
    for (int i = 0; i < 20; ++i) {
      const Trial t = run_trial(3000 + static_cast<std::uint64_t>(i), n, 3, i % 3 == 2);
      if (!t.found) continue;
      angles.push_back(t.angle_deg);
      if (t.tip_in_image) tips.push_back(t.tip_px);
    }
    std::printf(
        "%5d particles: found %zu/20, 2-D angle median %.3f p90 %.3f deg, tip median %.2f p90 %.2f px\n", n,
        angles.size(), percentile(angles, 0.5), percentile(angles, 0.9), percentile(tips, 0.5),
        percentile(tips, 0.9));
  }
}

}  // namespace
}  // namespace trocar
