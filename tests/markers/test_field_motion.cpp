// The scene's shift between the fields (estimate_field_shift) on textured interlaced frames of
// known motion, and the compensated frame (compensate_field): its fields agree within the noise.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <numbers>
#include <random>
#include <vector>

#include "patterns.hpp"
#include "trocar/vision/field_motion.hpp"

namespace {

using namespace trocar;
using namespace trocar::vision;

// A band-limited random texture (sum of sines of periods 6-60 px), contrast about +-40 grey levels.
struct Texture {
  std::vector<std::array<double, 4>> waves;  // kx, ky, phase, amplitude
  explicit Texture(unsigned seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    for (int i = 0; i < 24; ++i) {
      const double period = 6.0 + 54.0 * u(rng), angle = 2.0 * std::numbers::pi * u(rng);
      const double k = 2.0 * std::numbers::pi / period;
      waves.push_back({k * std::cos(angle), k * std::sin(angle), 2.0 * std::numbers::pi * u(rng), 12.0});
    }
  }
  [[nodiscard]] double operator()(double x, double y) const {
    double v = 120.0;
    for (const auto& w : waves) v += w[3] * std::sin(w[0] * x + w[1] * y + w[2]);
    return v;
  }
};

Image<std::uint8_t> moving_texture(const Texture& t, const Vec2<double>& d, double noise, unsigned seed) {
  // The odd field sees the scene moved by d: its value at p is the scene's at p - d.
  return test::render<std::uint8_t>(
      384, 288, [&](double x, double y) { return t(x, y); },
      [&](double x, double y) { return t(x - d.x(), y - d.y()); }, noise, seed);
}

TEST(FieldMotion, ShiftOfATexturedSceneWithinTheFitsBias) {
  // Whole and sub-pixel shifts within the search range; noise 2. Bound: the parabola fit's bias
  // towards whole pixels on a texture with periods down to 6 px (measured: worst 0.36 px
  // horizontally, 0.31 rows vertically, where the fit spans two rows), plus a margin for the noise.
  std::vector<std::int32_t> work(field_shift_workspace(384));
  int n = 0;
  double worst_x = 0.0, worst_y = 0.0;
  for (unsigned s = 0; s < 12; ++s) {
    const Texture tex(100 + s);
    const Vec2<double> d(-7.5 + 1.37 * s, -2.6 + 0.47 * s);
    const auto img = moving_texture(tex, d, 2.0, s);
    const FieldShift e = estimate_field_shift<std::uint8_t>(img.cview(), Field::Even, {}, work);
    ASSERT_GT(e.samples, 0);
    EXPECT_FALSE(e.on_border);
    EXPECT_TRUE(e.worth(0.8, 0.25)) << d.transpose();
    if (std::getenv("TROCAR_EVAL_VERBOSE"))
      std::printf("  %.2f %.2f -> %.3f %.3f\n", d.x(), d.y(), e.d.x(), e.d.y());
    worst_x = std::max(worst_x, std::abs(e.d.x() - d.x()));
    worst_y = std::max(worst_y, std::abs(e.d.y() - d.y()));
    ++n;
  }
  std::printf("field shift on %d textured frames: worst error %.3f px, %.3f rows\n", n, worst_x, worst_y);
  EXPECT_LT(worst_x, 0.45);
  EXPECT_LT(worst_y, 0.45);
}

TEST(FieldMotion, StillSceneIsNotWorthCompensating) {
  std::vector<std::int32_t> work(field_shift_workspace(384));
  const Texture tex(7);
  const auto img = moving_texture(tex, Vec2<double>(0.0, 0.0), 2.0, 3);
  const FieldShift e = estimate_field_shift<std::uint8_t>(img.cview(), Field::Even, {}, work);
  EXPECT_LT(e.d.norm(), 0.5);
  EXPECT_FALSE(e.worth(0.8, 0.25)) << e.d.transpose();
  // A flat frame: no texture to measure the motion by.
  Image<std::uint8_t> flat(384, 288);
  flat.fill(80);
  EXPECT_FALSE(estimate_field_shift<std::uint8_t>(flat.cview(), Field::Even, {}, work).worth(0.8, 0.25));
  // Too small a frame, or too small a workspace: no estimate.
  std::vector<std::int32_t> small(8);
  EXPECT_EQ(estimate_field_shift<std::uint8_t>(img.cview(), Field::Even, {}, small).samples, 0);
}

TEST(FieldMotion, CompensatedFieldsAgreeWithinTheNoise) {
  // After compensation the odd field is the even field's scene: the mean |even - odd at the same
  // place| between neighbouring rows falls from the texture's motion to the noise and the
  // resampling's error (noise 1.5: |difference of two samples| ~ 1.1 sigma sqrt(2) = 2.4 grey
  // levels plus the vertical interpolation of a texture of 6-px periods).
  std::vector<std::int32_t> work(field_shift_workspace(384));
  std::vector<float> tmp(compensate_workspace(384));
  const Texture tex(11);
  const Vec2<double> d(5.3, 1.6);
  const auto img = moving_texture(tex, d, 1.5, 5);
  const FieldShift e = estimate_field_shift<std::uint8_t>(img.cview(), Field::Even, {}, work);
  Image<std::uint8_t> out(384, 288);
  compensate_field<std::uint8_t>(img.cview(), Field::Even, e.d, out.view(), tmp);
  const auto residual = [](const Image<std::uint8_t>& im) {
    double s = 0.0;
    int n = 0;
    for (int y = 20; y < im.height() - 20; y += 2)
      for (int x = 20; x < im.width() - 20; ++x) {
        s += std::abs(im(x, y) - 0.5 * (im(x, y - 1) + im(x, y + 1)));
        ++n;
      }
    return s / n;
  };
  const double before = residual(img), after = residual(out);
  std::printf("mean |even - odd between| before %.2f after %.2f grey levels\n", before, after);
  for (int y = 0; y < 288; y += 2)
    for (int x = 0; x < 384; ++x) ASSERT_EQ(out(x, y), img(x, y));  // the kept field is untouched
  EXPECT_GT(before, 8.0);
  EXPECT_LT(after, 0.35 * before);
}

}  // namespace

namespace {

TEST(FieldMotion, SecondMotionOfAnObjectMovingFartherThanTheScene) {
  // A textured object over a quarter of the columns moves by d2 (up to 7.3 rows vertically, more
  // than the scene's range) while the scene moves by d. The object is a minority of the cells:
  // the scene's shift is the estimate, the object's the second motion, refined below a whole pixel.
  std::vector<std::int32_t> work(field_shift_workspace(384));
  double worst_x = 0.0, worst_y = 0.0;
  for (unsigned s = 0; s < 8; ++s) {
    const Texture scene(200 + s), object(300 + s);
    const Vec2<double> d(-4.5 + 1.1 * s, -1.5 + 0.4 * s);
    const double sg = s % 2 == 0 ? 1.0 : -1.0;
    const Vec2<double> d2(sg * (3.0 + 0.7 * s), -sg * (4.5 + 0.4 * s));  // up to 7.3 rows
    const double x0 = 110.0 + 5.0 * s, x1 = x0 + 100.0;  // the object's columns in the even field
    const auto at = [&](double x, double y, const Vec2<double>& o, const Vec2<double>& so) {
      const double xo = x - o.x();
      return xo >= x0 && xo < x1 ? object(xo, y - o.y()) : scene(x - so.x(), y - so.y());
    };
    const auto img = test::render<std::uint8_t>(
        384, 288, [&](double x, double y) { return at(x, y, Vec2<double>::Zero(), Vec2<double>::Zero()); },
        [&](double x, double y) { return at(x, y, d2, d); }, 2.0, 40 + s);
    const FieldShift e = estimate_field_shift<std::uint8_t>(img.cview(), Field::Even, {}, work);
    ASSERT_TRUE(e.has_second) << s;
    EXPECT_LT((e.d - d).norm(), 1.0) << s;  // the object's border cells pull it a little
    worst_x = std::max(worst_x, std::abs(e.second.x() - d2.x()));
    worst_y = std::max(worst_y, std::abs(e.second.y() - d2.y()));
  }
  std::printf("second motion: worst error %.2f px horizontally, %.2f rows vertically\n", worst_x, worst_y);
  // Cells across the object's border mix both motions (measured: 0.95 px, 0.88 rows at worst).
  // The bound is what the combing test on the second motion's frame needs: its search covers the
  // residual within 2 px (compensated_max_shift) and one row pair.
  EXPECT_LT(worst_x, 1.5);
  EXPECT_LT(worst_y, 1.2);
}

}  // namespace

namespace {

TEST(FieldMotion, FixedPointResamplingWithinOneGreyLevelOfTheFloatOne) {
  // The 8-bit overload (fixed point, AVX2 when the CPU has it) against the portable float version,
  // at sub-pixel shifts of both signs and at the borders, on noise (every value 0..255).
  std::mt19937 rng(7);
  Image<std::uint8_t> img(301, 203);
  for (int y = 0; y < img.height(); ++y)
    for (int x = 0; x < img.width(); ++x) img(x, y) = static_cast<std::uint8_t>(rng() & 255u);
  std::vector<float> tf(compensate_workspace(img.width()));
  std::vector<std::int32_t> ti(compensate_workspace(img.width()));
  Image<std::uint8_t> a(img.width(), img.height()), b(img.width(), img.height());
  for (const Vec2<double>& d : {Vec2<double>(5.37, -2.41), Vec2<double>(-11.8, 3.9), Vec2<double>(0.25, 0.5)})
    for (const Field keep : {Field::Even, Field::Odd}) {
      compensate_field<std::uint8_t>(img.cview(), keep, d, a.view(), tf);
      compensate_field(img.cview(), keep, d, b.view(), std::span<std::int32_t>(ti));
      int worst = 0;
      for (int y = 0; y < img.height(); ++y)
        for (int x = 0; x < img.width(); ++x) worst = std::max(worst, std::abs(a(x, y) - b(x, y)));
      EXPECT_LE(worst, 1) << d.transpose();
    }
}

}  // namespace
