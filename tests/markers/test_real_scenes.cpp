// The marker detector on interlaced frames built from real photographs (real_scenes.hpp): the
// set's motion budget checked by optical flow, then precision, recall, faint recall, false
// markers per marker-free frame and the median centroid error, per category, with the defaults.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <opencv2/video.hpp>
#include <set>

#include "real_scenes.hpp"

namespace {

using namespace trocar;
using test::real::Category;

const std::vector<test::real::RealFrame>& the_set() {
  return test::real::real_scene_set(1);
}

#define TROCAR_NEED_PHOTOS() \
  if (the_set().empty())     \
  GTEST_SKIP() << "no photographs in " << test::real::photo_dir() << " (package python3-skimage)"

TEST(RealScenes, SetIsVariedAndItsMotionWithinTheBudgetByOpticalFlow) {
  TROCAR_NEED_PHOTOS();
  const auto& set = the_set();
  std::set<std::string> photos;
  for (const auto& f : set) photos.insert(f.photo);
  EXPECT_GE(photos.size(), 8u);
  // The whole-scene motion between the fields, measured on the frame itself: DIS flow from the
  // even field (rows 2k) to the odd one (rows 2k+1); a frame shift (dx, dy) is a field flow of
  // (dx, (dy - 1) / 2). Median over the frame: the instrument and markers are a minority.
  auto dis = cv::DISOpticalFlow::create(cv::DISOpticalFlow::PRESET_FAST);
  int measured = 0;
  double worst = 0.0;
  for (std::size_t i = 0; i < set.size(); i += 6) {
    const auto& fr = set[i];
    const int w = fr.image.width(), h = fr.image.height();
    const cv::Mat full(h, w, CV_8U, const_cast<std::uint8_t*>(fr.image.data()));
    const cv::Mat even(h / 2, w, CV_8U, full.data, full.step[0] * 2);
    const cv::Mat odd(h / 2, w, CV_8U, full.data + full.step[0], full.step[0] * 2);
    cv::Mat flow;
    dis->calc(even.clone(), odd.clone(), flow);
    std::vector<float> fx, fy;
    for (int y = 16; y < flow.rows - 16; y += 2)
      for (int x = 16; x < flow.cols - 16; x += 2) {
        const auto v = flow.at<cv::Vec2f>(y, x);
        fx.push_back(v[0]);
        fy.push_back(v[1]);
      }
    std::nth_element(fx.begin(), fx.begin() + static_cast<std::ptrdiff_t>(fx.size() / 2), fx.end());
    std::nth_element(fy.begin(), fy.begin() + static_cast<std::ptrdiff_t>(fy.size() / 2), fy.end());
    const double dx = fx[fx.size() / 2], dy = 2.0 * fy[fy.size() / 2] + 1.0;
    // The budget: 3-8 px horizontally, up to 3 px vertically (half a pixel of flow error).
    EXPECT_GE(std::abs(dx), 2.5) << fr.photo << " " << i;
    EXPECT_LE(std::abs(dx), 8.5) << fr.photo << " " << i;
    EXPECT_LE(std::abs(dy), 3.5) << fr.photo << " " << i;
    worst = std::max(worst, (Vec2<double>(dx, dy) - fr.scene_shift).norm());
    ++measured;
  }
  std::printf("optical flow on %d frames: worst |measured - generated| shift %.2f px\n", measured, worst);
  EXPECT_LT(worst, 1.0);  // the generator moves the scene by what it says
}

TEST(RealScenes, GroundTruthIsTheVisibleCentroid) {
  TROCAR_NEED_PHOTOS();
  int clipped = 0, visible = 0, faint = 0, hidden = 0;
  for (const auto& fr : the_set())
    for (const auto& m : fr.markers) {
      if (!m.is_visible()) {
        ++hidden;
        continue;
      }
      ++visible;
      faint += m.faint ? 1 : 0;
      if (m.visible_fraction < 0.95) {
        ++clipped;
        EXPECT_LE((m.visible - m.centre).norm(), m.extent + 1.0);
      } else {
        EXPECT_LE((m.visible - m.centre).norm(), 0.75);  // unclipped: the light's own centre (one field)
      }
    }
  std::printf("markers: %d visible (%d faint, %d partly clipped), %d hidden in saturation\n", visible, faint,
              clipped, hidden);
  EXPECT_GT(clipped, 20);  // the saturated cases are there
  EXPECT_GT(faint, 100);
}

TEST(RealScenes, DefaultsOnSingleFrames) {
  TROCAR_NEED_PHOTOS();
  const auto s = test::real::score_set(the_set(), vision::MarkerDetectorConfig{});
  test::real::print_scores(s);
  const auto& all = s[6];
  const auto& free = s[static_cast<std::size_t>(Category::kMarkerFree)];
  ASSERT_EQ(all.frames, static_cast<int>(the_set().size()));
  std::printf(
      "all: precision %.3f recall %.3f faint recall %.3f, false markers per marker-free frame %.3f, "
      "median error %.3f px\n",
      all.precision(), all.recall(), all.faint_recall(),
      static_cast<double>(free.false_markers) / free.frames, all.median_error());
  EXPECT_GE(all.precision(), 0.98);
  EXPECT_GE(all.recall(), 0.98);
  EXPECT_GE(all.faint_recall(), 0.9);
  EXPECT_LE(free.false_markers * 20, free.frames);
  EXPECT_LE(all.median_error(), 0.3);
}

}  // namespace
