// Laser spots on saturated highlights (vision/saturation.hpp): the simulator's highlight with a
// spot at controlled offsets (centre error against the reported uncertainty, the verdicts), parts
// of one spot split by a saturated band joined, the partly-unobservable verdict and no allocation.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <numbers>
#include <string_view>
#include <vector>

#include "alloc_counter.hpp"
#include "patterns.hpp"
#include "trocar/sim/endoscope.hpp"
#include "trocar/vision/marker_detector.hpp"

namespace saturation_test {

using namespace trocar;
using namespace trocar::vision;

/// The closed loop's camera (384 x 288, 1 rad field of view, highlight of 13 px sigma at the
/// centre), a still plane 11 cm away, one laser beam, no LEDs or shaft.
sim::EndoscopeScene sat_scene(std::uint64_t seed) {
  const int W = 384, H = 288;
  sim::EndoscopeConfig cfg;
  cfg.intrinsics.width = W;
  cfg.intrinsics.height = H;
  cfg.intrinsics.fx = cfg.intrinsics.fy = 0.5 * W / std::tan(0.5);
  cfg.intrinsics.cx = 0.5 * (W - 1);
  cfg.intrinsics.cy = 0.5 * (H - 1);
  cfg.field_period_s = 0.01;
  cfg.specular_radius_px = 26.0 * W / 768.0;
  cfg.speckles = 0;
  cfg.draw_tool_shaft = false;
  cfg.leds_on = false;
  cfg.lasers.enabled = {true, false, false, false};
  sim::Breathing<double> still;
  still.amplitude = 0.0;
  auto organ = sim::Organ<double>::plane(Vec3<double>(0.0, 0.0, 0.11), Vec3<double>(0.1, -0.05, -1.0), still);
  EXPECT_TRUE(organ);
  auto scene = sim::EndoscopeScene::create(cfg, *organ, seed);
  EXPECT_TRUE(scene);
  return std::move(*scene);
}

/// Poses the tool so that its first beam lights the organ where pixel uv sees it.
void aim_spot_at(sim::EndoscopeScene& s, const Vec2<double>& uv) {
  const auto hit = s.organ().intersect(s.camera().centre_world(), s.camera().ray_world(uv), 0.0);
  ASSERT_TRUE(hit);
  const Mat3<double> R = Eigen::AngleAxisd(0.3, Vec3<double>::UnitY()).toRotationMatrix();
  const sim::LaserHolder& L = s.config().lasers;
  const Vec3<double> origin(L.radius, 0.0, L.head_offset);
  const Vec3<double> dir =
      (Vec3<double>(0.0, 0.0, 1.0) + std::tan(L.divergence) * Vec3<double>::UnitX()).normalized();
  s.set_tool_pose(se3::make_pose<double>(R, hit->point - R * (origin + 0.05 * dir)));
}

MarkerDetector<std::uint8_t> sat_detector(MarkerDetectorConfig c = {}) {
  auto d = MarkerDetector<std::uint8_t>::create(c);
  EXPECT_TRUE(d);
  return std::move(*d);
}

bool sat_says(const Error& e, std::string_view word) {
  return std::string_view(e.message).find(word) != std::string_view::npos;
}

struct Sample {
  double offset{0.0};
  bool saturated_centre{false};
  bool found{false};   // a passing blob within 3 sigma of the truth
  int surplus{0};      // other passing blobs
  double err{0.0};     // its centre's distance from the truth
  double sigma{0.0};   // its reported centre sigma
  double usable{1.0};  // the fraction of the spot's 2-sigma disc the fit can use (unclipped)
  int unobservable{0};
  bool verdicts_consistent{true};  // every rejected blob's verdict says why
};

/// Spots at offsets 0, 3, .., 60 px from the highlight's centre in `dirs` directions, each frame
/// alone (reset between them).
std::vector<Sample> sat_sweep(const MarkerDetectorConfig& c, int dirs, std::uint64_t seed) {
  sim::EndoscopeScene s = sat_scene(seed);
  auto det = sat_detector(c);
  Image<std::uint8_t> img(s.camera().width(), s.camera().height());
  const Vec2<double> centre(s.config().intrinsics.cx, s.config().intrinsics.cy);
  std::vector<Sample> out;
  for (int k = 0; k < dirs; ++k) {
    const double a = 0.3 + 2.0 * std::numbers::pi * k / dirs;
    for (double off = 0.0; off <= 60.0; off += 3.0) {
      aim_spot_at(s, centre + off * Vec2<double>(std::cos(a), std::sin(a)));
      sim::FrameTruth tr;
      EXPECT_TRUE(s.render(0.0, img.view(), &tr));
      const sim::MarkerTruth& t = tr.lasers[0];
      det.reset();
      const auto d = det.detect(img.cview());
      EXPECT_TRUE(d);
      Sample smp;
      smp.offset = off;
      smp.saturated_centre = t.saturated_centre;
      for (const Blob& b : *d->passing_lasers()) {
        const double e = (b.centre - t.uv).norm();
        if (e < 3.0 * t.radius_px && !smp.found) {
          smp.found = true;
          smp.err = e;
          smp.sigma = b.centre_sigma;
          smp.unobservable = b.unobservable;
          // Lit-row pixels within 2 sigma of the truth that the fit can use: unclipped in the row
          // and in the other field's rows beside it.
          int all = 0, ok = 0;
          const double r2 = 4.0 * t.radius_px * t.radius_px;
          const int parity = first_row(t.field);
          for (int y = static_cast<int>(t.uv.y()) - 10; y <= static_cast<int>(t.uv.y()) + 10; ++y)
            for (int x = static_cast<int>(t.uv.x()) - 10; x <= static_cast<int>(t.uv.x()) + 10; ++x) {
              if ((y & 1) != parity || (x - t.uv.x()) * (x - t.uv.x()) + (y - t.uv.y()) * (y - t.uv.y()) > r2)
                continue;
              ++all;
              ok += img(x, y) < 255 && img(x, y - 1) < 255 && img(x, y + 1) < 255 ? 1 : 0;
            }
          smp.usable = all > 0 ? static_cast<double>(ok) / all : 0.0;
          EXPECT_EQ(b.verdict, MarkerVerdict::kPassed);
        } else {
          ++smp.surplus;
        }
      }
      for (const Blob& b : *d->rejected_lasers())
        smp.verdicts_consistent =
            smp.verdicts_consistent && b.verdict == (b.unobservable > 0 ? MarkerVerdict::kPartlyUnobservable
                                                                        : MarkerVerdict::kFailedSnr);
      out.push_back(smp);
    }
  }
  return out;
}

// The sweep: spots far from the highlight pass untouched; on its flank, the regrown spots pass
// with a centre within 4 of its reported sigmas, and that sigma grows as the observable part
// shrinks (at most 4 sigma_ref / f, f the fraction of its 2-sigma disc the fit can use, sigma_ref
// the untouched spots' mean);
// more flank spots pass than without the saturation handling; no surplus blob passes.
TEST(SaturatedSpots, CentreOnTheHighlightFlankWithinItsUncertainty) {
  const int dirs = 8;
  const std::vector<Sample> on = sat_sweep(MarkerDetectorConfig{}, dirs, 7);
  MarkerDetectorConfig off_cfg;
  off_cfg.saturation.enabled = false;
  const std::vector<Sample> off = sat_sweep(off_cfg, dirs, 7);
  ASSERT_EQ(on.size(), off.size());
  double ref = 0.0;
  int nref = 0;
  for (const Sample& s : on)
    if (s.offset >= 45.0) {
      EXPECT_TRUE(s.found) << "offset " << s.offset;
      EXPECT_EQ(s.unobservable, 0);
      ref += s.sigma;
      ++nref;
    }
  ASSERT_GT(nref, 0);
  ref /= nref;
  int flank_on = 0, flank_off = 0, flank = 0, touched = 0;
  double worst = 0.0;
  for (std::size_t i = 0; i < on.size(); ++i) {
    const Sample& s = on[i];
    EXPECT_EQ(s.surplus, 0) << "offset " << s.offset;
    EXPECT_TRUE(s.verdicts_consistent) << "offset " << s.offset;
    if (s.found) {
      EXPECT_LE(s.err, 4.0 * s.sigma) << "offset " << s.offset << " sigma " << s.sigma;
      EXPECT_LE(s.err, 4.0 * ref / std::max(s.usable, 0.05))
          << "offset " << s.offset << " usable " << s.usable;
      worst = std::max(worst, s.err / s.sigma);
      touched += s.unobservable > 0 ? 1 : 0;
    }
    if (s.offset < 45.0 && !s.saturated_centre) {
      ++flank;
      flank_on += s.found ? 1 : 0;
      flank_off += off[i].found ? 1 : 0;
    }
  }
  std::printf(
      "flank spots (centre observable, < 45 px from the highlight): %d; passing %d (without the "
      "saturation handling %d); passing with unobservable pixels %d; untouched sigma %.3f px; "
      "worst error %.2f sigma\n",
      flank, flank_on, flank_off, touched, ref, worst);
  EXPECT_GT(flank_on, flank_off);
  EXPECT_GT(touched, 0);  // some passing spots touch unobservable pixels
}

// A spot whose observable part cannot place its centre to max_centre_sigma fails as partly
// unobservable: laser_centre() stops (the safety rule is unchanged) and says why.
TEST(SaturatedSpots, StrictCentreRuleGivesPartlyUnobservable) {
  MarkerDetectorConfig c;
  c.expected_lasers = 1;
  c.saturation.max_centre_sigma = 1e-3;
  sim::EndoscopeScene s = sat_scene(7);
  Image<std::uint8_t> img(s.camera().width(), s.camera().height());
  const Vec2<double> centre(s.config().intrinsics.cx, s.config().intrinsics.cy);
  int partly = 0;
  for (int k = 0; k < 8; ++k) {
    const double a = 0.3 + 0.25 * std::numbers::pi * k;
    for (const double off : {18.0, 21.0, 24.0, 27.0}) {
      aim_spot_at(s, centre + off * Vec2<double>(std::cos(a), std::sin(a)));
      ASSERT_TRUE(s.render(0.0, img.view()));
      auto det = sat_detector(c);
      const auto d = det.detect(img.cview());
      ASSERT_TRUE(d);
      bool any = false;
      for (const Blob& b : *d->rejected_lasers())
        any = any || b.verdict == MarkerVerdict::kPartlyUnobservable;
      if (!any) continue;
      ++partly;
      const auto lc = d->laser_centre();
      ASSERT_FALSE(lc);
      EXPECT_EQ(lc.error().code, Errc::kSafetyStop);
      EXPECT_TRUE(sat_says(lc.error(), "partly unobservable")) << lc.error().message;
      EXPECT_EQ(d->laser_verdict(), MarkerVerdict::kPartlyUnobservable);
      EXPECT_FALSE(d->servo_status());
    }
  }
  EXPECT_GE(partly, 3);
  // Far from the highlight the strict rule does not apply: the spot passes.
  aim_spot_at(s, centre + Vec2<double>(60.0, 20.0));
  ASSERT_TRUE(s.render(0.0, img.view()));
  auto det = sat_detector(c);
  const auto d = det.detect(img.cview());
  ASSERT_TRUE(d);
  EXPECT_TRUE(d->laser_centre());
  EXPECT_EQ(d->laser_verdict(), MarkerVerdict::kPassed);
}

// A spot split by a vertical band saturated in both fields (a reflection across it), each part
// below the S/N count: the plain detector fails them; joined across the unobservable gap, they are
// one spot that passes, its centre from both sides.
TEST(SaturatedSpots, PartsSplitByASaturatedBandAreJoined) {
  const double cx = 199.2, cy = 150.6, sg = 2.5, peak = 80.0;
  const auto band = [](double x) { return std::abs(x - 199.0) <= 1.0 ? 400.0 : 0.0; };
  const auto even = [&](double x, double y) {
    return test::background(x, y, 110.0) + band(x) + peak * test::spot(x, y, cx, cy, sg);
  };
  const auto odd = [&](double x, double y) { return test::background(x, y, 110.0) + band(x); };
  int joined = 0, plain_passed = 0;
  for (unsigned seed = 1; seed <= 10; ++seed) {
    const Image<std::uint8_t> img = test::render<std::uint8_t>(384, 288, even, odd, 2.0, seed);
    MarkerDetectorConfig c;
    c.expected_lasers = 1;
    // A still frame; the band (the only texture the fields share) can mislead the shift search
    // by a pixel, and a compensated frame moves the band of the other field off the lit one's.
    c.compensate_motion = false;
    auto det = sat_detector(c);
    const auto d = det.detect(img.cview());
    ASSERT_TRUE(d);
    const auto lasers = *d->passing_lasers();
    ASSERT_LE(lasers.size(), 1u) << "seed " << seed;
    MarkerDetectorConfig plain = c;
    plain.saturation.enabled = false;
    auto det2 = sat_detector(plain);
    const auto d2 = det2.detect(img.cview());
    ASSERT_TRUE(d2);
    plain_passed += d2->passing_lasers()->empty() ? 0 : 1;
    if (lasers.empty()) continue;
    const Blob& b = lasers[0];
    EXPECT_GT(b.unobservable, 0);
    EXPECT_TRUE(b.regrown);
    EXPECT_LE(b.bbox.x, 197);  // both sides of the band
    EXPECT_GE(b.bbox.right(), 202);
    EXPECT_LE((b.centre - Vec2<double>(cx, cy)).norm(), 4.0 * b.centre_sigma) << "seed " << seed;
    ++joined;
  }
  std::printf("spot split by a saturated band: passing in %d of 10 frames (plain detector: %d)\n", joined,
              plain_passed);
  EXPECT_GE(joined, 8);
  EXPECT_LE(plain_passed, 2);
}

TEST(SaturatedSpots, NoAllocationAfterWarmUpAndNoexcept) {
  const double cx = 199.2, cy = 150.6;
  const auto band = [](double x) { return std::abs(x - 199.0) <= 1.0 ? 400.0 : 0.0; };
  const auto even = [&](double x, double y) {
    return test::background(x, y, 110.0) + band(x) + 80.0 * test::spot(x, y, cx, cy, 2.5);
  };
  const auto odd = [&](double x, double y) { return test::background(x, y, 110.0) + band(x); };
  const Image<std::uint8_t> img = test::render<std::uint8_t>(384, 288, even, odd, 2.0, 3);
  MarkerDetectorConfig c;
  c.expected_lasers = 1;
  c.compensate_motion = false;
  auto det = sat_detector(c);
  static_assert(noexcept(det.detect(std::declval<ImageView<const std::uint8_t>>())));
  ASSERT_TRUE(det.detect(img.cview()));
  test::AllocationCounter counter;
  int regrown = 0;
  for (int k = 0; k < 4; ++k) {
    det.reset();
    const auto d = det.detect(img.cview());
    ASSERT_TRUE(d);
    for (const Blob& b : *d->passing_lasers()) regrown += b.regrown ? 1 : 0;
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_EQ(regrown, 4);
}

}  // namespace saturation_test
