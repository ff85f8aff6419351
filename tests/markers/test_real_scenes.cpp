// The marker detector on interlaced frames built from real photographs (real_scenes.hpp): the
// set's motion budget checked by optical flow, then precision, recall, faint recall, false
// markers per marker-free frame and the median centroid error, per category, with the defaults.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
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
  auto dis = cv::DISOpticalFlow::create(cv::DISOpticalFlow::PRESET_MEDIUM);
  std::vector<double> errors;  // |measured - generated shift| per frame
#ifdef TROCAR_MARKERS_SANITIZED
  constexpr std::size_t kEvery = 12;  // the same check on fewer frames under the sanitizers
#else
  constexpr std::size_t kEvery = 4;
#endif
  for (std::size_t i = 0; i < set.size(); i += kEvery) {
    const auto& fr = set[i];
    const int w = fr.image.width(), h = fr.image.height();
    const cv::Mat full(h, w, CV_8U, const_cast<std::uint8_t*>(fr.image.data()));
    // The central half of the columns (the flow's cost on this shared machine), every row.
    const int x0 = w / 4;
    const cv::Mat even(h / 2, w / 2, CV_8U, full.data + x0, full.step[0] * 2);
    const cv::Mat odd(h / 2, w / 2, CV_8U, full.data + full.step[0] + x0, full.step[0] * 2);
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
    errors.push_back((Vec2<double>(dx, dy) - fr.scene_shift).norm());
  }
  // The generator moves the scene by what it says: the flow agrees within half a pixel on the
  // median frame and within 1 px on 9 frames in 10 (an instrument or a textureless crop pulls the
  // median flow of a few frames off).
  std::sort(errors.begin(), errors.end());
  const double median = errors[errors.size() / 2], p90 = errors[errors.size() * 9 / 10];
  std::printf("optical flow on %zu frames: |measured - generated| shift median %.2f p90 %.2f max %.2f px\n",
              errors.size(), median, p90, errors.back());
  EXPECT_LT(median, 0.5);
  EXPECT_LT(p90, 1.0);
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
  // The goal: precision and recall >= 0.98, faint recall >= 0.9, <= 1 false marker per 20
  // marker-free frames, median error <= 0.3 px. The median error is met (docs/markers.md,
  // "Quality on real scenes"); the rest is held where it is measured (precision 0.948, recall
  // 0.947, faint recall 0.893, 10 false markers in 20 marker-free frames) less about three binomial
  // (Poisson) sigmas of the counts (recall 0.009, faint recall 0.026), so that a regression fails;
  // no floor is lowered below an earlier one (precision 0.93, 15 false markers).
  const bool goal = all.precision() >= 0.98 && all.recall() >= 0.98 && all.faint_recall() >= 0.9 &&
                    free.false_markers * 20 <= free.frames;
  std::printf("issue 15 goal on single frames: %s\n", goal ? "met" : "NOT met");
  EXPECT_LE(all.median_error(), 0.3);
  EXPECT_GE(all.precision(), 0.93);
  EXPECT_GE(all.recall(), 0.92);
  EXPECT_GE(all.faint_recall(), 0.81);
  EXPECT_LE(free.false_markers, 15);
  // Without compensation (the detector before it) the same set gives recall 0.542: the
  // compensation is what lifts it.
  auto still = vision::MarkerDetectorConfig{};
  still.compensate_motion = false;
  const auto s0 = test::real::score_set(the_set(), still);
  std::printf("without motion compensation: precision %.3f recall %.3f faint recall %.3f\n",
              s0[6].precision(), s0[6].recall(), s0[6].faint_recall());
  EXPECT_GT(all.recall(), s0[6].recall() + 0.2);
  // A compensated frame's combing test with the relative tolerance of the frame as it came (3 % of
  // the brightness) explains faint markers on bright tissue away: 0.757 faint recall against 0.893.
  auto gain = vision::MarkerDetectorConfig{};
  gain.compensated_relative_tolerance = gain.combing.relative_tolerance;
  const auto s1 = test::real::score_set(the_set(), gain);
  std::printf("compensated frame with the relative tolerance: faint recall %.3f\n", s1[6].faint_recall());
  EXPECT_GT(all.faint_recall(), s1[6].faint_recall() + 0.06);
}

// Where a compensated frame's LED field is resampled from beyond the frame's side (the scene's
// shift moves it out), the resampling clamps: that content is not the frame's, and nothing found
// there may pass (an LED blob there would be reported outside the frame).
TEST(RealScenes, NoPassingBlobOutsideTheFrame) {
  TROCAR_NEED_PHOTOS();
  auto det = vision::MarkerDetector<std::uint8_t>::create(vision::MarkerDetectorConfig{});
  ASSERT_TRUE(det);
  int compensated = 0;
  for (const auto& fr : the_set()) {
    det->reset();
    auto d = det->detect(fr.image.cview());
    ASSERT_TRUE(d);
    compensated += d->stats.compensated ? 1 : 0;
    const double W = fr.image.width(), H = fr.image.height();
    for (const auto& list : {d->passing_lasers(), d->passing_leds()}) {
      ASSERT_TRUE(list);
      for (const auto& b : *list) {
        EXPECT_GE(b.centre.x(), 0.0) << fr.photo;
        EXPECT_GE(b.centre.y(), 0.0) << fr.photo;
        EXPECT_LE(b.centre.x(), W - 1.0) << fr.photo;
        EXPECT_LE(b.centre.y(), H - 1.0) << fr.photo;
      }
    }
  }
  EXPECT_GT(2 * compensated, static_cast<int>(the_set().size()));  // most frames comb: compensated
}

// The first prototype of the motion compensation that is now in the detector (compensate_motion,
// vision/field_motion.hpp), kept for comparison: a plain search for the scene's motion between
// the fields (median |difference| over a grid of shifts), each field's detection run on a frame
// whose other field is resampled to its pose (Catmull-Rom over the field's rows). Slow (~0.5 s
// per frame); run with --gtest_also_run_disabled_tests. It measured recall 0.83, precision 0.78.
double field_at(const Image<std::uint8_t>& im, int f, double x, double y) {
  const int W = im.width(), rows = (im.height() - f + 1) / 2;
  x = std::clamp(x, 0.0, W - 1.001);
  const double t = (y - f) / 2.0;
  const int k = static_cast<int>(std::floor(t)), x0 = static_cast<int>(x);
  const double a = t - k, b = x - x0;
  const auto row = [&](int kk) {
    const int yy = 2 * std::clamp(kk, 0, rows - 1) + f;
    return (1 - b) * im(x0, yy) + b * im(std::min(x0 + 1, W - 1), yy);
  };
  const double p0 = row(k - 1), p1 = row(k), p2 = row(k + 1), p3 = row(k + 2);
  return p1 + 0.5 * a * (p2 - p0 + a * (2 * p0 - 5 * p1 + 4 * p2 - p3 + a * (3 * (p1 - p2) + p3 - p0)));
}

Vec2<double> field_shift(const Image<std::uint8_t>& im) {
  std::vector<double> r;
  const auto cost = [&](double dx, double dy) {
    r.clear();
    for (int y = 20; y < im.height() - 20; y += 16)
      for (int x = 20; x < im.width() - 20; x += 4)
        r.push_back(std::abs(im(x, y & ~1) - field_at(im, 1, x + dx, (y & ~1) + dy)));
    std::nth_element(r.begin(), r.begin() + static_cast<std::ptrdiff_t>(r.size() / 2), r.end());
    return r[r.size() / 2];
  };
  double best = 1e30;
  Vec2<double> d(0.0, 0.0);
  for (double dy = -4; dy <= 4; dy += 0.5)
    for (double dx = -10; dx <= 10; dx += 1)
      if (const double c = cost(dx, dy); c < best) {
        best = c;
        d = Vec2<double>(dx, dy);
      }
  for (const double s : {0.5, 0.25}) {
    const Vec2<double> c0 = d;
    for (double j = -s; j <= s; j += s)
      for (double i = -s; i <= s; i += s)
        if (const double c = cost(c0.x() + i, c0.y() + j); c < best) {
          best = c;
          d = c0 + Vec2<double>(i, j);
        }
  }
  return d;
}

Image<std::uint8_t> compensated(const Image<std::uint8_t>& im, int keep, const Vec2<double>& d) {
  Image<std::uint8_t> out = im;
  const double s = keep == 0 ? 1.0 : -1.0;
  for (int y = 1 - keep; y < im.height(); y += 2)
    for (int x = 0; x < im.width(); ++x)
      out(x, y) = static_cast<std::uint8_t>(
          std::clamp(std::round(field_at(im, 1 - keep, x + s * d.x(), y + s * d.y())), 0.0, 255.0));
  return out;
}

TEST(RealScenes, DISABLED_MotionCompensatedPrototype) {
  TROCAR_NEED_PHOTOS();
  std::array<test::real::Score, 7> out{};
  vision::MarkerDetectorConfig plain;
  plain.compensate_motion = false;  // the prototype compensates on its own
  auto lasers = vision::MarkerDetector<std::uint8_t>::create(plain);
  auto leds = vision::MarkerDetector<std::uint8_t>::create(plain);
  ASSERT_TRUE(lasers && leds);
  for (const auto& fr : the_set()) {
    const Vec2<double> d = field_shift(fr.image);
    const auto L = compensated(fr.image, 0, d), D = compensated(fr.image, 1, d);
    lasers->reset();
    leds->reset();
    auto a = lasers->detect(L.cview());
    auto b = leds->detect(D.cview());
    ASSERT_TRUE(a && b);
    const auto sc = test::real::score_blobs(fr, *a->passing_lasers(), *b->passing_leds());
    out[static_cast<std::size_t>(fr.category)].add(sc);
    out[6].add(sc);
  }
  test::real::print_scores(out);
  EXPECT_GE(out[6].recall(), 0.8);
}

}  // namespace
