// Response properties of the 5x5 blink filter (Krupa et al. 2003 §III) and of its fast scan.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <numbers>
#include <random>
#include <vector>

#include "patterns.hpp"
#include "trocar/vision/blink_filter.hpp"

namespace {

using namespace trocar;
using namespace trocar::vision;

template <class P>
struct Bufs {
  std::vector<BlinkAcc<P>> v, r;
  explicit Bufs(int w) : v(static_cast<std::size_t>(w) + 64), r(static_cast<std::size_t>(w) + 64) {}
  BlinkRowBuffers<P> get() { return {std::span(v), std::span(r)}; }
};

template <class P>
Image<std::int32_t> full_response(const Image<P>& img) {
  Image<std::int32_t> out(img.width(), img.height());
  Bufs<P> b(img.width());
  EXPECT_TRUE(blink_filter<P>(img.cview(), out.view(), b.get()));
  return out;
}

TEST(BlinkFilter, KernelIsSymmetricSeparableAndAnnihilatesPolynomials) {
  int s0 = 0, s1 = 0, s2 = 0, h0 = 0;
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ(kBlinkVertical[i], kBlinkVertical[4 - i]);
    EXPECT_EQ(kBlinkHorizontal[i], kBlinkHorizontal[4 - i]);
    s0 += kBlinkVertical[i];
    s1 += kBlinkVertical[i] * (i - 2);
    s2 += kBlinkVertical[i] * (i - 2) * (i - 2);
    h0 += kBlinkHorizontal[i];
  }
  EXPECT_EQ(s0, 0);
  EXPECT_EQ(s1, 0);
  EXPECT_EQ(s2, 0);
  EXPECT_EQ(h0, 16);
}

TEST(BlinkFilter, ZeroForConstantLinearAndQuadraticVerticalContent) {
  const int w = 40, h = 30;
  for (int kind = 0; kind < 3; ++kind) {
    Image<std::uint16_t> img(w, h);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const int v = kind == 0 ? 117 : kind == 1 ? 20 + 7 * y + x : 10 + 3 * (y - 3) * (y - 3) + x;
        img(x, y) = static_cast<std::uint16_t>(v);
      }
    const auto r = full_response(img);
    // Reflection at the borders turns a ramp into a kink, so only rows 2..h-3 see pure polynomials.
    const int y0 = kind == 0 ? 0 : 2, y1 = kind == 0 ? h : h - 2;
    for (int y = y0; y < y1; ++y)
      for (int x = 0; x < w; ++x) ASSERT_EQ(r(x, y), 0) << "kind " << kind << " at " << x << "," << y;
  }
}

TEST(BlinkFilter, AlternatingLinesGiveTheLargestResponseAndItsSignIsTheLitField) {
  const int w = 32, h = 24;
  for (Field lit : {Field::Even, Field::Odd}) {
    Image<std::uint8_t> img(w, h);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) img(x, y) = field_of_row(y) == lit ? 255 : 0;
    const auto r = full_response(img);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const int expected = (field_of_row(y) == lit ? 1 : -1) * kBlinkLitGain * 255;
        ASSERT_EQ(r(x, y), expected);
      }
  }
  // No 8-bit image exceeds that bound (positive taps of the 2-D kernel sum to 128).
  std::mt19937 rng(3);
  Image<std::uint8_t> img(64, 48);
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 64; ++x) img(x, y) = static_cast<std::uint8_t>(rng() & 255);
  const auto r = full_response(img);
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 64; ++x) ASSERT_LE(std::abs(r(x, y)), kBlinkLitGain * 255);
}

TEST(BlinkFilter, GainGrowsWithVerticalFrequencyUpToNyquist) {
  const int w = 16, h = 64;
  double prev = -1.0;
  for (int k = 1; k <= 8; ++k) {
    const double omega = std::numbers::pi * k / 8.0;
    Image<std::uint16_t> img(w, h);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        img(x, y) = static_cast<std::uint16_t>(std::lround(30000.0 + 20000.0 * std::cos(omega * y)));
    const auto r = full_response(img);
    double peak = 0.0;
    for (int y = 8; y < h - 8; ++y) peak = std::max(peak, std::abs(static_cast<double>(r(8, y))));
    const double theory = 16.0 * 20000.0 * std::pow(2.0 - 2.0 * std::cos(omega), 2.0);
    EXPECT_NEAR(peak, theory, 0.02 * theory + 16.0 * 16.0) << "k=" << k;
    EXPECT_GT(peak, prev);
    prev = peak;
  }
}

template <class P>
void check_scan_matches_reference(unsigned seed) {
  std::mt19937 rng(seed);
  const int w = 37 + static_cast<int>(rng() % 50), h = 2 * (5 + static_cast<int>(rng() % 20));
  Image<P> img(w, h);
  const unsigned mask = sizeof(P) == 1 ? 255u : 65535u;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) img(x, y) = static_cast<P>(rng() & mask);
  const auto r = full_response(img);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) ASSERT_EQ(r(x, y), blink_response_at<P>(img.cview(), x, y)) << x << "," << y;
  // The thresholded scan of a region reports exactly the pixels above the row's field threshold.
  const Rect roi{static_cast<int>(rng() % 5), 1 + static_cast<int>(rng() % 3), w - 7, h - 5};
  const std::int32_t te = static_cast<std::int32_t>(r(roi.x, roi.y)) > 0 ? 1 : 3, to = 7;
  struct Sink {
    std::vector<std::array<std::int32_t, 3>> got;
    bool push(int x, int y, std::int32_t v) {
      got.push_back({x, y, v});
      return true;
    }
  } sink;
  Bufs<P> b(w);
  ASSERT_TRUE(blink_scan<P>(img.cview(), roi, te, to, b.get(), sink));
  std::size_t k = 0;
  for (int y = roi.y; y < roi.bottom(); ++y)
    for (int x = roi.x; x < roi.right(); ++x) {
      if (r(x, y) > ((y & 1) == 0 ? te : to)) {
        ASSERT_LT(k, sink.got.size());
        EXPECT_EQ(sink.got[k][0], x);
        EXPECT_EQ(sink.got[k][1], y);
        EXPECT_EQ(sink.got[k][2], r(x, y));
        ++k;
      }
    }
  EXPECT_EQ(k, sink.got.size());
}

TEST(BlinkFilter, FastScanEqualsTheReferenceOnRandomImages) {
  for (unsigned s = 0; s < 20; ++s) {
    check_scan_matches_reference<std::uint8_t>(s);
    check_scan_matches_reference<std::uint16_t>(100 + s);
  }
}

TEST(BlinkFilter, FlippedImageGivesFlippedResponse) {
  std::mt19937 rng(9);
  const int w = 30, h = 20;
  Image<std::uint8_t> a(w, h), b(w, h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) a(x, y) = static_cast<std::uint8_t>(rng() & 255);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) b(x, y) = a(w - 1 - x, y);
  const auto ra = full_response(a), rb = full_response(b);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) ASSERT_EQ(ra(x, y), rb(w - 1 - x, y));
}

TEST(BlinkFilter, RobustNoiseEstimateMatchesWhiteNoise) {
  for (double sigma : {1.0, 2.5, 6.0}) {
    const auto img = test::render<std::uint8_t>(
        320, 240, [](double x, double y) { return test::background(x, y); },
        [](double x, double y) { return test::background(x, y); }, sigma, 11);
    Bufs<std::uint8_t> b(320);
    for (Field f : {Field::Even, Field::Odd}) {
      auto s = estimate_response_noise<std::uint8_t>(img.cview(), f, 16, b.get());
      ASSERT_TRUE(s);
      // Rounding to integers adds variance 1/12 per pixel.
      const double expected = kBlinkNoiseGain * std::sqrt(sigma * sigma + 1.0 / 12.0);
      EXPECT_NEAR(*s, expected, 0.12 * expected) << "sigma " << sigma;
    }
  }
}

TEST(BlinkFilter, BadInputIsRejected) {
  Bufs<std::uint8_t> b(64);
  Image<std::int32_t> out(16, 16);
  std::vector<std::uint8_t> px(16 * 17, 0);
  EXPECT_EQ(blink_filter<std::uint8_t>(ImageView<const std::uint8_t>(), out.view(), b.get()).code(),
            Errc::kEmptyInput);
  EXPECT_EQ(blink_filter<std::uint8_t>(ImageView<const std::uint8_t>(px.data(), 16, 15), out.view(), b.get())
                .code(),
            Errc::kInvalidArgument);
  EXPECT_EQ(
      blink_filter<std::uint8_t>(ImageView<const std::uint8_t>(px.data(), 16, 16), out.view(), {}).code(),
      Errc::kInvalidArgument);
  Image<std::int32_t> wrong(8, 16);
  EXPECT_EQ(
      blink_filter<std::uint8_t>(ImageView<const std::uint8_t>(px.data(), 16, 16), wrong.view(), b.get())
          .code(),
      Errc::kInvalidArgument);
  EXPECT_FALSE(ImageView<const std::uint8_t>::create(px.data(), 16, 16, 8));  // stride < row
  // 16-bit rows whose stride is an odd number of bytes would be read misaligned.
  std::vector<std::uint16_t> px16(20 * 16, 0);
  EXPECT_FALSE(ImageView<const std::uint16_t>::create(px16.data(), 16, 16, 33));
#ifdef NDEBUG  // the unchecked constructor asserts on such a stride when assertions are on
  const ImageView<const std::uint16_t> odd(px16.data(), 16, 16, 33);
  EXPECT_EQ(check_frame<std::uint16_t>(odd).code(), Errc::kInvalidArgument);
#endif
  EXPECT_TRUE(check_frame<std::uint16_t>(ImageView<const std::uint16_t>(px16.data(), 16, 16, 40)));
}

}  // namespace
