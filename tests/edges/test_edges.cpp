#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <opencv2/imgproc.hpp>
#include <trocar/geometry/ellipse.hpp>
#include <trocar/vision/edges.hpp>
#include <vector>

#include "alloc_counter.hpp"
#include "render.hpp"

namespace {

using trocar::Errc;
using trocar::Image;
using trocar::Vec2;
using trocar::geometry::Ellipse;
using trocar::vision::EdgeChain;
using trocar::vision::EdgeConfig;
using trocar::vision::EdgeDetector;
using trocar::vision::EdgePoint;
namespace tt = trocar::test;

// The test's own quantised gradient direction (Sobel), for the one-pixel-width check; false when
// the direction is within 3 degrees of a sector boundary (where rounding may pick either sector).
bool direction(const Image<float>& img, int x, int y, int& dx, int& dy) {
  auto p = [&](int u, int v) { return img(u, v); };
  const double gx = (p(x + 1, y - 1) - p(x - 1, y - 1)) + 2 * (p(x + 1, y) - p(x - 1, y)) +
                    (p(x + 1, y + 1) - p(x - 1, y + 1));
  const double gy = (p(x - 1, y + 1) - p(x - 1, y - 1)) + 2 * (p(x, y + 1) - p(x, y - 1)) +
                    (p(x + 1, y + 1) - p(x + 1, y - 1));
  const double ang = std::atan2(gy, gx);
  const double q = ang / (std::numbers::pi / 4);
  const int sector = static_cast<int>(std::lround(q)) & 3;  // 0, 45, 90, 135 deg
  static constexpr int kDx[4] = {1, 1, 0, -1};
  static constexpr int kDy[4] = {0, 1, 1, 1};
  dx = kDx[sector];
  dy = kDy[sector];
  return std::abs(std::abs(q - std::round(q)) - 0.5) > 3.0 / 45.0;
}

TEST(Edges, NonMaximaSuppressionLeavesOnePixelWideEdges) {
  const Image<float> img = tt::ellipse_image(
      120, 100,
      {{tt::ellipse(40.3, 45.7, 22.0, 13.0, 0.4), 1.0f}, {tt::ellipse(88.6, 50.2, 15.0, 15.0, 0.0), 0.7f}},
      0.01, 31);
  EdgeDetector det;
  ASSERT_TRUE(det.detect(img.cview()));
  const auto map = det.edge_map();
  int edges = 0;
  for (int y = 1; y + 1 < img.height(); ++y)
    for (int x = 1; x + 1 < img.width(); ++x) {
      if (map(x, y) != EdgeDetector::kEdge) continue;
      ++edges;
      int dx, dy;
      if (!direction(img, x, y, dx, dy)) continue;
      EXPECT_NE(map(x + dx, y + dy), EdgeDetector::kEdge) << x << "," << y;
      EXPECT_NE(map(x - dx, y - dy), EdgeDetector::kEdge) << x << "," << y;
      // No 2x2 block of edge pixels.
      EXPECT_FALSE(map(x + 1, y) == EdgeDetector::kEdge && map(x, y + 1) == EdgeDetector::kEdge &&
                   map(x + 1, y + 1) == EdgeDetector::kEdge);
    }
  // About the two perimeters (in pixels, between 1 and 1.5 pixels per unit length).
  const double perimeter = 2 * std::numbers::pi * (std::sqrt((22.0 * 22 + 13.0 * 13) / 2) + 15.0);
  EXPECT_GT(edges, 0.9 * perimeter);
  EXPECT_LT(edges, 1.2 * perimeter);
}

TEST(Edges, HysteresisKeepsWeakEdgesOnlyWhereTheyTouchStrongOnes) {
  // A vertical step at x = 10 whose contrast fades smoothly from 1 (strong) to 0.2 (weak) between
  // rows 10 and 30, and a weak step at x = 30 in rows y >= 32 that touches nothing strong.
  Image<float> img(40, 40, 0.0f);
  for (int y = 0; y < 40; ++y)
    for (int x = 0; x < 40; ++x) {
      float v = 0.0f;
      if (x >= 10) v += static_cast<float>(1.0 - 0.8 * std::clamp((y - 10) / 20.0, 0.0, 1.0));
      if (x >= 30 && y >= 32) v += 0.2f;
      img(x, y) = v;
    }
  EdgeConfig cfg;
  cfg.relative = false;
  cfg.low = 0.05f;
  cfg.high = 0.3f;
  EdgeDetector det;
  ASSERT_TRUE(det.detect(img.cview(), cfg));
  const auto map = det.edge_map();
  // (The step lies between columns 9 and 10; NMS keeps one of the two.)
  auto edge_at = [&](int x, int y) {
    return map(x, y) == EdgeDetector::kEdge || map(x + 1, y) == EdgeDetector::kEdge;
  };
  auto weak_at = [&](int x, int y) {
    return map(x, y) == EdgeDetector::kWeak || map(x + 1, y) == EdgeDetector::kWeak;
  };
  for (int y = 2; y < 38; ++y) EXPECT_TRUE(edge_at(9, y)) << "connected edge, y = " << y;
  for (int y = 34; y < 38; ++y) {
    EXPECT_FALSE(edge_at(29, y)) << "isolated weak edge, y = " << y;
    EXPECT_TRUE(weak_at(29, y)) << "weak candidate, y = " << y;
  }
  // Raising low above the weak response drops the continuation.
  cfg.low = 0.15f;
  ASSERT_TRUE(det.detect(img.cview(), cfg));
  EXPECT_FALSE(edge_at(9, 35));
  EXPECT_TRUE(edge_at(9, 5));
}

TEST(Edges, ChainsAreOrderedSubPixelContours) {
  const Ellipse<double> truth = tt::ellipse(50.37, 41.81, 24.0, 16.0, -0.6);
  const Image<float> img = tt::ellipse_image(100, 90, {{truth, 1.0f}}, 0.005, 32);
  EdgeDetector det;
  ASSERT_TRUE(det.detect(img.cview()));
  ASSERT_EQ(det.chains().size(), 1u);
  const EdgeChain c = det.chains()[0];
  EXPECT_TRUE(c.closed);
  const auto pts = det.chain_points(c);
  double max_step = 0.0, mean_abs = 0.0;
  std::vector<Vec2<double>> fit_pts;
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const auto& p = pts[i];
    const auto& q = pts[(i + 1) % pts.size()];
    max_step = std::max(max_step, double(std::hypot(q.x - p.x, q.y - p.y)));
    const double d = trocar::geometry::orthogonal_distance(truth, Vec2<double>(p.x, p.y));
    mean_abs += std::abs(d);
    fit_pts.emplace_back(p.x, p.y);
    // The gradient points inwards (towards the brighter disc).
    const double c2 = std::cos(truth.angle), s2 = std::sin(truth.angle);
    const double u = c2 * (p.x - truth.center.x()) + s2 * (p.y - truth.center.y());
    const double v = -s2 * (p.x - truth.center.x()) + c2 * (p.y - truth.center.y());
    const Vec2<double> out(c2 * u / (truth.a * truth.a) - s2 * v / (truth.b * truth.b),
                           s2 * u / (truth.a * truth.a) + c2 * v / (truth.b * truth.b));
    EXPECT_LT(out.normalized().dot(Vec2<double>(p.nx, p.ny)), -0.9);
  }
  mean_abs /= double(pts.size());
  EXPECT_LT(max_step, 1.5);   // consecutive points are neighbours: the chain is ordered
  EXPECT_LT(mean_abs, 0.15);  // sub-pixel positions on the anti-aliased contour
  auto fit = trocar::geometry::fit_ellipse<double>(fit_pts);
  ASSERT_TRUE(fit);
  EXPECT_LT((fit->center - truth.center).norm(), 0.05);
  EXPECT_NEAR(fit->a, truth.a, 0.2);
  EXPECT_NEAR(fit->b, truth.b, 0.2);
}

TEST(Edges, MergingJoinsTheHalvesOfABrokenContourAndNotUnrelatedChains) {
  // Real contours: a disc and a small unrelated disc; the big contour is then cut twice (gaps of
  // 3 points, about 3 px) into two halves, as an occlusion or a weak stretch would.
  const Ellipse<double> e = tt::ellipse(45.2, 48.6, 26.0, 20.0, 0.3);
  const Image<float> img =
      tt::ellipse_image(110, 100, {{e, 1.0f}, {tt::ellipse(88.0, 22.0, 8.0, 8.0, 0.0), 1.0f}});
  EdgeDetector det;
  ASSERT_TRUE(det.detect(img.cview()));
  ASSERT_EQ(det.chains().size(), 2u);
  const int big = det.longest_chain();
  const auto full = det.chain_points(det.chains()[static_cast<std::size_t>(big)]);
  const auto other = det.chain_points(det.chains()[static_cast<std::size_t>(1 - big)]);
  const int n = static_cast<int>(full.size());
  std::vector<EdgePoint> pts;
  std::vector<EdgeChain> chains;
  auto add = [&](int from, int to) {  // points [from, to) of the big contour, wrapping around
    EdgeChain c;
    c.begin = static_cast<int>(pts.size());
    for (int k = from; k < to; ++k) pts.push_back(full[static_cast<std::size_t>(k % n)]);
    c.end = static_cast<int>(pts.size());
    chains.push_back(c);
  };
  add(10, n / 2);         // first half
  add(n / 2 + 3, n + 7);  // second half (gaps [n/2, n/2+3) and [7, 10))
  EdgeChain small;
  small.begin = static_cast<int>(pts.size());
  for (const auto& p : other) pts.push_back(p);
  small.end = static_cast<int>(pts.size());
  small.closed = false;  // even opened, it must not join the big contour
  chains.push_back(small);
  det.set_chains(pts, chains);
  EdgeConfig cfg;
  cfg.merge_max_gap = 6.0f;  // 3 missing points are 4 steps of up to 1.4 px
  int rounds = 0;
  while (rounds < 5 && det.merge_round(cfg)) ++rounds;
  EXPECT_GE(rounds, 1);
  ASSERT_EQ(det.chains().size(), 2u);
  const int merged = det.longest_chain();
  const EdgeChain& m = det.chains()[static_cast<std::size_t>(merged)];
  EXPECT_EQ(m.size(), n - 6);
  EXPECT_TRUE(m.closed);
  // Still one ordered contour: consecutive points at most a gap apart, all on the ellipse.
  const auto mp = det.chain_points(m);
  double max_step = 0.0;
  for (std::size_t i = 1; i < mp.size(); ++i)
    max_step = std::max(max_step, double(std::hypot(mp[i].x - mp[i - 1].x, mp[i].y - mp[i - 1].y)));
  EXPECT_LE(max_step, cfg.merge_max_gap);
  for (const auto& p : mp)
    EXPECT_LT(std::abs(trocar::geometry::orthogonal_distance(e, Vec2<double>(p.x, p.y))), 0.5);
  EXPECT_EQ(det.chains()[static_cast<std::size_t>(1 - merged)].size(), static_cast<int>(other.size()));
}

TEST(Edges, MutualFavoritePairingNeedsBothEndsToAgree) {
  // Chain A: an arc of a circle (radius 20) from 0 to 150 degrees; chain B continues it after a
  // 2-pixel gap; chain C starts right next to A's end but heads off at a right angle.
  std::vector<EdgePoint> pts;
  std::vector<EdgeChain> chains;
  auto arc = [&](double t0, double t1, int n) {
    EdgeChain c;
    c.begin = static_cast<int>(pts.size());
    for (int i = 0; i < n; ++i) {
      const double t = t0 + (t1 - t0) * i / (n - 1);
      pts.push_back({static_cast<float>(20 * std::cos(t)), static_cast<float>(20 * std::sin(t)), 0, 0, 1});
    }
    c.end = static_cast<int>(pts.size());
    chains.push_back(c);
  };
  const double deg = std::numbers::pi / 180;
  arc(0.0, 150 * deg, 53);        // A
  arc(156 * deg, 300 * deg, 51);  // B (gap ~2.1 px)
  {
    // C: from near A's end, along the outward radial direction (perpendicular to the arc).
    EdgeChain c;
    c.begin = static_cast<int>(pts.size());
    const double t = 152 * deg;
    for (int i = 0; i < 12; ++i) {
      const double r = 21.5 + i;
      pts.push_back({static_cast<float>(r * std::cos(t)), static_cast<float>(r * std::sin(t)), 0, 0, 1});
    }
    c.end = static_cast<int>(pts.size());
    chains.push_back(c);
  }
  EdgeDetector det;
  det.set_chains(pts, chains);
  EdgeConfig cfg;
  ASSERT_TRUE(det.merge_round(cfg));
  ASSERT_EQ(det.chains().size(), 2u);
  int sizes[2] = {det.chains()[0].size(), det.chains()[1].size()};
  std::sort(sizes, sizes + 2);
  EXPECT_EQ(sizes[0], 12);       // C untouched
  EXPECT_EQ(sizes[1], 53 + 51);  // A + B
  // No further merge: C's end is not A+B's favourite.
  EXPECT_FALSE(det.merge_round(cfg));
}

TEST(Edges, AgreesWithOpenCVCanny) {
  Image<float> img = tt::ellipse_image(120, 100,
                                       {{tt::ellipse(50.3, 48.2, 30.0, 18.0, 0.7), 200.0f},
                                        {tt::ellipse(100.0, 30.0, 10.0, 9.0, 0.0), 150.0f}},
                                       1.0, 33);
  cv::Mat src(img.height(), img.width(), CV_32F, img.data());
  cv::Mat dx, dy, canny;
  cv::Sobel(src, dx, CV_16S, 1, 0, 3);
  cv::Sobel(src, dy, CV_16S, 0, 1, 3);
  // Same thresholds: ours are Sobel / 8, absolute.
  EdgeConfig cfg;
  cfg.relative = false;
  cfg.low = 20.0f;
  cfg.high = 50.0f;
  cv::Canny(dx, dy, canny, 8.0 * cfg.low, 8.0 * cfg.high, true);
  EdgeDetector det;
  ASSERT_TRUE(det.detect(img.cview(), cfg));
  const auto map = det.edge_map();
  auto near = [](auto&& is_edge, int x, int y, int w, int h) {
    for (int v = std::max(0, y - 1); v <= std::min(h - 1, y + 1); ++v)
      for (int u = std::max(0, x - 1); u <= std::min(w - 1, x + 1); ++u)
        if (is_edge(u, v)) return true;
    return false;
  };
  int ours = 0, ours_near = 0, theirs = 0, theirs_near = 0;
  for (int y = 1; y + 1 < img.height(); ++y)
    for (int x = 1; x + 1 < img.width(); ++x) {
      if (map(x, y) == EdgeDetector::kEdge) {
        ++ours;
        ours_near += near([&](int u, int v) { return canny.at<std::uint8_t>(v, u) != 0; }, x, y, img.width(),
                          img.height());
      }
      if (canny.at<std::uint8_t>(y, x) != 0) {
        ++theirs;
        theirs_near += near([&](int u, int v) { return map(u, v) == EdgeDetector::kEdge; }, x, y, img.width(),
                            img.height());
      }
    }
  ASSERT_GT(ours, 100);
  EXPECT_GT(double(ours_near) / ours, 0.97);
  EXPECT_GT(double(theirs_near) / theirs, 0.97);
  EXPECT_NEAR(double(ours) / theirs, 1.0, 0.1);
}

TEST(Edges, WorksOnRegionsOfInterestAndAllocatesNothingAfterWarmUp) {
  const Image<float> img =
      tt::ellipse_image(200, 150, {{tt::ellipse(120.4, 70.2, 20.0, 12.0, 0.2), 1.0f}}, 0.01, 34);
  auto roi = img.cview().roi(trocar::Rect{90, 50, 70, 45});
  ASSERT_TRUE(roi);
  EdgeDetector det;
  ASSERT_TRUE(det.detect(*roi));  // warm-up
  trocar::test::AllocationCounter counter;
  ASSERT_TRUE(det.detect(*roi));
  auto small = img.cview().roi(trocar::Rect{95, 55, 50, 30});
  ASSERT_TRUE(small);
  ASSERT_TRUE(det.detect(*small));
  EXPECT_EQ(counter.count(), 0u);
  ASSERT_TRUE(det.detect(*roi));
  ASSERT_GE(det.longest_chain(), 0);
  // Positions are in ROI coordinates.
  for (const auto& p : det.chain_points(det.chains()[static_cast<std::size_t>(det.longest_chain())])) {
    const double d = trocar::geometry::orthogonal_distance(tt::ellipse(30.4, 20.2, 20.0, 12.0, 0.2),
                                                           Vec2<double>(p.x, p.y));
    EXPECT_LT(std::abs(d), 0.5);
  }
}

TEST(Edges, BadInputReturnsErrors) {
  EdgeDetector det;
  EXPECT_EQ(det.detect(trocar::ImageView<const float>{}).code(), Errc::kEmptyInput);
  Image<float> tiny(2, 5, 0.0f);
  EXPECT_EQ(det.detect(tiny.cview()).code(), Errc::kInsufficientData);
  Image<float> img(10, 10, 0.0f);
  img(4, 4) = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(det.detect(img.cview()).code(), Errc::kNotFinite);
  img(4, 4) = 0.0f;
  EdgeConfig bad;
  bad.low = 0.5f;
  bad.high = 0.2f;
  EXPECT_EQ(det.detect(img.cview(), bad).code(), Errc::kInvalidArgument);
  ASSERT_TRUE(det.detect(img.cview()));  // flat: no edges, no error
  EXPECT_TRUE(det.chains().empty());
}

}  // namespace

TEST(EdgeDetector, HugeFinitePixelsGiveFiniteEdgesOrNotFinite) {
  // Values near FLT_MAX: the Sobel differences overflow to inf, or gx * gx would in float.
  const float big = std::numeric_limits<float>::max();
  trocar::Image<float> img(16, 16, 0.0f);
  for (int y = 0; y < 16; ++y)
    for (int x = 8; x < 16; ++x) img.view().row(y)[x] = big;
  trocar::vision::EdgeDetector det;
  EXPECT_EQ(det.detect(img.cview()).code(), trocar::Errc::kNotFinite);
  // Large but not overflowing differences: gx * gx overflows float, the magnitude does not.
  for (int y = 0; y < 16; ++y)
    for (int x = 8; x < 16; ++x) img.view().row(y)[x] = 1e30f;
  ASSERT_TRUE(det.detect(img.cview()));
  ASSERT_FALSE(det.points().empty());
  for (const auto& p : det.points()) {
    EXPECT_TRUE(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.nx) && std::isfinite(p.ny));
    EXPECT_TRUE(std::isfinite(p.magnitude));
    EXPECT_NEAR(p.x, 7.5f, 0.6f);
  }
}
