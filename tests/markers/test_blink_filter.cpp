// Response properties of the 5x5 blink filter (Krupa et al. 2003 §III) and of its fast scan.
#include <gtest/gtest.h>

#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <limits>
#include <numbers>
#include <random>
#include <vector>

#include "patterns.hpp"
#include "sim_eval.hpp"
#include "trocar/sim/endoscope.hpp"
#include "trocar/vision/blink_filter.hpp"
#include "trocar/vision/combing.hpp"
#include "trocar/vision/marker_detector.hpp"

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

TEST(BlinkFilter, NoiseEstimateHoldsForNoisyFullRange16BitData) {
  // Pixel noise of 1000 on 16-bit data: median |R| ~ 47 000, beyond the fine histogram's range
  // (it used to clamp there, giving sigma ~ 48 600 instead of ~ 70 000); and the same for 8-bit
  // pixel noise of 100 (beyond the 8-bit fine histogram).
  Bufs<std::uint16_t> b16(320);
  Bufs<std::uint8_t> b8(320);
  const auto mid = [](double, double) { return 32768.0; };
  const auto img16 = test::render<std::uint16_t>(320, 240, mid, mid, 1000.0, 3, 65535.0);
  const auto grey = [](double, double) { return 128.0; };
  const auto img8 = test::render<std::uint8_t>(320, 240, grey, grey, 100.0, 4);
  for (Field f : {Field::Even, Field::Odd}) {
    auto s16 = estimate_response_noise<std::uint16_t>(img16.cview(), f, 16, b16.get());
    ASSERT_TRUE(s16);
    EXPECT_NEAR(*s16, kBlinkNoiseGain * 1000.0, 0.12 * kBlinkNoiseGain * 1000.0);
    auto s8 = estimate_response_noise<std::uint8_t>(img8.cview(), f, 16, b8.get());
    ASSERT_TRUE(s8);
    // Clipping at 0 and 255 takes a little off a sigma of 100 around 128.
    EXPECT_NEAR(*s8, kBlinkNoiseGain * 100.0, 0.2 * kBlinkNoiseGain * 100.0);
  }
}

TEST(BlinkFilter, NoiseEstimateOnEveryFourthColumnKeepsItsPrecision) {
  // The detector samples every 4th column from 1920 px on (noise_row_samples): the estimate must
  // stay within its statistical error (relative ~1.2 / sqrt(n), n = 16 rows x 479 columns: 1.4 %)
  // of the truth and of the every-2nd-column estimate.
  for (double sigma : {1.0, 2.0, 5.0}) {
    const auto img = test::render<std::uint8_t>(
        1920, 240, [](double x, double y) { return test::background(x, y); },
        [](double x, double y) { return test::background(x, y); }, sigma, 5);
    Bufs<std::uint8_t> b(1920);
    for (Field f : {Field::Even, Field::Odd}) {
      auto s2 = estimate_response_noise<std::uint8_t>(img.cview(), f, 16, b.get(), 2);
      auto s4 = estimate_response_noise<std::uint8_t>(img.cview(), f, 16, b.get(), 4);
      ASSERT_TRUE(s2 && s4);
      const double expected = kBlinkNoiseGain * std::sqrt(sigma * sigma + 1.0 / 12.0);
      EXPECT_NEAR(*s4, expected, 0.12 * expected) << "sigma " << sigma;
      EXPECT_NEAR(*s4, *s2, 0.045 * *s2) << "sigma " << sigma;  // 3 standard errors
    }
  }
  Bufs<std::uint8_t> b(64);
  Image<std::uint8_t> flat(64, 16);
  EXPECT_EQ(estimate_response_noise<std::uint8_t>(flat.cview(), Field::Even, 4, b.get(), 0).code(),
            Errc::kInvalidArgument);
}

// The sample path of estimate_response_noise() (|R| stored once, the median bin found by counting)
// against the histogram path it replaced (kept as detail::estimate_response_noise_histogram): the
// same double, or the same error, on random frames of both pixel types, widths, strides, row
// counts, column steps and noise levels, including the coarser-bin retries.
template <class P>
void compare_noise_paths(std::mt19937& rng, int& cases, int& coarse) {
  constexpr double kTop = static_cast<double>(std::numeric_limits<P>::max());
  std::uniform_int_distribution<int> wd(8, 700), hd(4, 60), rows_d(1, 40), step_d(1, 9);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int it = 0; it < 250; ++it) {
    const int w = it % 25 == 0 ? 1920 : wd(rng);
    const int h = 2 * hd(rng);
    // Pixel noise from 0 to beyond the fine histogram's range (8 bits: ~85 grey levels; 16 bits:
    // ~700, and rows alternating between the extremes for the coarsest bins).
    const int kind = static_cast<int>(u(rng) * 6.0);
    const double noise = kind == 0 ? 0.0 : std::pow(10.0, u(rng) * std::log10(kTop / 2.0));
    const double level = u(rng) * kTop;
    const bool stripes = kind == 5;
    const unsigned seed = static_cast<unsigned>(rng());
    const auto bg = [&](double x, double y) {
      if (stripes) return (static_cast<int>(y) & 1) != 0 ? kTop : 0.0;
      return level + 0.2 * level * std::sin(0.05 * x + 0.03 * y);
    };
    const auto big = test::render<P>(w + 8, h, bg, bg, noise, seed, kTop);
    // Every other case a strided view (a region of a wider image).
    const int off = it % 2 == 0 ? 0 : 1 + it % 7;
    const auto img = *big.cview().roi(Rect{off, 0, w, h});
    Bufs<P> b(w);
    const int rows = rows_d(rng);
    const int step = it % 5 == 0 ? 2 * std::max(1, w / 960) : step_d(rng);
    std::vector<BlinkAcc<P>> samples(estimate_response_noise_samples(w, std::min(rows, h / 2), step));
    for (Field f : {Field::Even, Field::Odd}) {
      const auto ref = detail::estimate_response_noise_histogram<P>(img, f, rows, b.get(), step);
      const auto got = estimate_response_noise<P>(img, f, rows, b.get(), step, std::span(samples));
      ASSERT_EQ(static_cast<bool>(ref), static_cast<bool>(got)) << w << "x" << h << " step " << step;
      if (!ref) {
        EXPECT_EQ(ref.code(), got.code());
        continue;
      }
      // Bit-identical, not merely close.
      EXPECT_EQ(std::bit_cast<std::uint64_t>(*ref), std::bit_cast<std::uint64_t>(*got))
          << w << "x" << h << " rows " << rows << " step " << step << " noise " << noise << ": " << *ref
          << " vs " << *got;
      // The fine bins (8 bits: 2, 16 bits: 16) end at 2047 Q: beyond, a coarser bin was used.
      const double fine_q = sizeof(P) == 1 ? 2.0 : 16.0;
      const double fine_end = 1.4826 * 2047.0 * fine_q;
      if (*ref >= fine_end) ++coarse;
      ++cases;
      // A search started from any hint gives the same double; the hint returned is the fine bin
      // (-1 when the median lay beyond the fine bins), and starting from it gives it again.
      std::uniform_int_distribution<int> hint_d(-3, 2100);
      for (int start : {-1, 0, 1, 2046, 2047, 1 << 20, hint_d(rng), hint_d(rng)}) {
        int hint = start;
        const auto hinted =
            estimate_response_noise<P>(img, f, rows, b.get(), step, std::span(samples), &hint);
        ASSERT_TRUE(hinted) << start;
        EXPECT_EQ(std::bit_cast<std::uint64_t>(*ref), std::bit_cast<std::uint64_t>(*hinted)) << start;
        if (*ref >= fine_end) {
          EXPECT_EQ(hint, -1);
        } else {
          EXPECT_NEAR(hint, *ref / (1.4826 * fine_q) - 0.5, 0.5 + 1e-9) << start;
        }
        const int back = hint;
        const auto again = estimate_response_noise<P>(img, f, rows, b.get(), step, std::span(samples), &hint);
        ASSERT_TRUE(again);
        EXPECT_EQ(std::bit_cast<std::uint64_t>(*ref), std::bit_cast<std::uint64_t>(*again));
        EXPECT_EQ(hint, back);
      }
    }
    // Both fields at once (8 bits at step 4: the two rows filtered together): the same doubles and
    // errors as one call per field.
    {
      std::vector<BlinkAcc<P>> se(samples.size()), so(samples.size());
      std::uniform_int_distribution<int> hd2(-1, 2100);
      std::array<int, 2> hints{hd2(rng), hd2(rng)};
      const auto both =
          estimate_response_noise_fields<P>(img, rows, b.get(), step, std::span(se), std::span(so), &hints);
      for (Field f : {Field::Even, Field::Odd}) {
        const auto one = estimate_response_noise<P>(img, f, rows, b.get(), step, std::span(samples));
        const auto& two = both[static_cast<std::size_t>(first_row(f))];
        ASSERT_EQ(static_cast<bool>(one), static_cast<bool>(two)) << w << "x" << h << " step " << step;
        if (one) {
          EXPECT_EQ(std::bit_cast<std::uint64_t>(*one), std::bit_cast<std::uint64_t>(*two))
              << w << "x" << h << " step " << step;
        } else {
          EXPECT_EQ(one.code(), two.code());
        }
      }
    }
    // A workspace one sample too small: the histogram path, the same result.
    if (!samples.empty()) {
      const auto ref = detail::estimate_response_noise_histogram<P>(img, Field::Even, rows, b.get(), step);
      const auto got = estimate_response_noise<P>(img, Field::Even, rows, b.get(), step,
                                                  std::span(samples).first(samples.size() - 1));
      ASSERT_EQ(static_cast<bool>(ref), static_cast<bool>(got));
      if (ref) {
        EXPECT_EQ(std::bit_cast<std::uint64_t>(*ref), std::bit_cast<std::uint64_t>(*got));
      }
    }
  }
}

TEST(BlinkFilter, NoiseEstimateBySamplesEqualsTheHistogramPath) {
  std::mt19937 rng(2026);
  int cases8 = 0, coarse8 = 0, cases16 = 0, coarse16 = 0;
  compare_noise_paths<std::uint8_t>(rng, cases8, coarse8);
  compare_noise_paths<std::uint16_t>(rng, cases16, coarse16);
  std::printf("noise estimate, samples vs histogram: %d / %d cases (8 / 16 bit), %d / %d with coarser bins\n",
              cases8, cases16, coarse8, coarse16);
  EXPECT_GE(cases8, 400);
  EXPECT_GE(cases16, 400);
  // The retries with coarser bins were exercised.
  EXPECT_GE(coarse8, 20);
  EXPECT_GE(coarse16, 20);
}

TEST(BlinkFilter, NoiseEstimateTakesAnyColumnStep) {
  // Steps up to INT_MAX: one sample per row (column 2), the same on both paths, no overflow.
  const int w = 40, h = 24;
  const auto bg = [](double x, double y) { return 90.0 + 10.0 * std::sin(0.3 * x + 0.7 * y); };
  const auto img = test::render<std::uint8_t>(w, h, bg, bg, 6.0, 5);
  Bufs<std::uint8_t> b(w);
  for (int step : {w - 6, w - 5, w - 4, w, 1 << 20, std::numeric_limits<int>::max() - 1,
                   std::numeric_limits<int>::max()}) {
    const std::size_t n = estimate_response_noise_samples(w, 12, step);
    EXPECT_EQ(n, step <= w - 5 ? 24u : 12u) << step;  // columns 2 (and 2 + step <= w - 3)
    std::vector<std::int16_t> samples(n);
    const auto ref =
        detail::estimate_response_noise_histogram<std::uint8_t>(img.cview(), Field::Odd, 12, b.get(), step);
    const auto got =
        estimate_response_noise<std::uint8_t>(img.cview(), Field::Odd, 12, b.get(), step, std::span(samples));
    ASSERT_TRUE(ref) << step;
    ASSERT_TRUE(got) << step;
    EXPECT_EQ(std::bit_cast<std::uint64_t>(*ref), std::bit_cast<std::uint64_t>(*got)) << step;
  }
}

TEST(BlinkFilter, NoiseEstimateFieldsEqualsTwoCallsOnEveryInput) {
  // Both fields at once against one call per field: values, error codes and returned hints, with
  // bad arguments, workspaces one sample short, shared or overlapping, and row buffers too small.
  const auto bg = [](double x, double y) { return 100.0 + 20.0 * std::sin(0.05 * x + 0.03 * y); };
  int compared = 0, errors = 0;
  for (int w : {8, 40, 1920}) {
    for (int h : {8, 64}) {
      const auto img = test::render<std::uint8_t>(w, h, bg, bg, 3.0, static_cast<unsigned>(w + h));
      Bufs<std::uint8_t> b(w);
      std::vector<std::int16_t> sv(static_cast<std::size_t>(w) + 35), sr(sv.size());
      const BlinkRowBuffers<std::uint8_t> small{std::span(sv), std::span(sr)};
      for (int rows : {0, 1, 16}) {
        for (int step : {0, 1, 4}) {
          const std::size_t need = estimate_response_noise_samples(w, std::min(rows, h / 2), step);
          std::vector<std::int16_t> pool(2 * need + 8);
          const std::span<std::int16_t> all(pool);
          const std::size_t short_n = need > 0 ? need - 1 : 0;
          const std::array<std::array<std::span<std::int16_t>, 2>, 5> spaces{
              {{all.subspan(0, need), all.subspan(need, need)},       // disjoint
               {all.subspan(0, need), all.subspan(0, need)},          // the same span
               {all.subspan(0, need + 4), all.subspan(4, need)},      // overlapping
               {all.subspan(0, short_n), all.subspan(need, need)},    // even one short
               {all.subspan(0, need), all.subspan(need, short_n)}}};  // odd one short
          for (const auto& ws : spaces) {
            for (const BlinkRowBuffers<std::uint8_t>& buf : {b.get(), small}) {
              for (int hint : {-1, 3, 2000}) {
                int h0 = hint, h1 = hint;
                std::array<int, 2> hh{hint, hint};
                const auto r0 = estimate_response_noise<std::uint8_t>(img.cview(), Field::Even, rows, buf,
                                                                      step, ws[0], &h0);
                const auto r1 = estimate_response_noise<std::uint8_t>(img.cview(), Field::Odd, rows, buf,
                                                                      step, ws[1], &h1);
                const auto both = estimate_response_noise_fields<std::uint8_t>(img.cview(), rows, buf, step,
                                                                               ws[0], ws[1], &hh);
                for (int f = 0; f < 2; ++f) {
                  const auto& one = f == 0 ? r0 : r1;
                  const auto& two = both[static_cast<std::size_t>(f)];
                  ASSERT_EQ(static_cast<bool>(one), static_cast<bool>(two))
                      << w << "x" << h << " " << rows << " " << step;
                  if (one) {
                    EXPECT_EQ(std::bit_cast<std::uint64_t>(*one), std::bit_cast<std::uint64_t>(*two));
                    ++compared;
                  } else {
                    EXPECT_EQ(one.code(), two.code());
                    ++errors;
                  }
                }
                EXPECT_EQ(hh[0], h0);
                EXPECT_EQ(hh[1], h1);
              }
            }
          }
        }
      }
    }
  }
  EXPECT_GT(compared, 100);
  EXPECT_GT(errors, 100);
}

TEST(BlinkFilter, NoiseSampleLoopsAgreeWithTheirGenericBuild) {
  // The dispatched row and counting loops (AVX2 on x86-64 when the CPU has it) against the same
  // templates compiled for the base target.
  std::mt19937 rng(17);
  // Widths around the 8-bit step-4 kernel's vector step (eight samples read 36 columns).
  for (int w : {8, 13, 36, 37, 39, 40, 41, 44, 64, 333, 1920}) {
    const auto bg = [](double x, double y) { return 100.0 + 20.0 * std::sin(0.1 * x + 0.2 * y); };
    const auto img = test::render<std::uint8_t>(w, 12, bg, bg, 8.0, static_cast<unsigned>(w));
    Bufs<std::uint8_t> b1(w), b2(w);
    for (int step : {1, 2, 3, 4, 8}) {
      for (int y : {0, 1, 5, 11}) {
        std::vector<std::int16_t> s1(static_cast<std::size_t>(w)), s2(static_cast<std::size_t>(w));
        const int n1 = detail::noise_row<std::uint8_t>(img.cview(), y, b1.get(), step, s1.data());
        const int n2 = detail::noise_row_generic<std::uint8_t>(img.cview(), y, b2.get(), step, s2.data());
        ASSERT_EQ(n1, n2);
        ASSERT_EQ(static_cast<std::size_t>(n1), estimate_response_noise_samples(w, 1, step));
        for (int i = 0; i < n1; ++i) {
          ASSERT_EQ(s1[static_cast<std::size_t>(i)], s2[static_cast<std::size_t>(i)]);
          const int x = 2 + i * step;
          ASSERT_EQ(s1[static_cast<std::size_t>(i)],
                    std::abs(blink_response_at<std::uint8_t>(img.cview(), x, y)));
        }
      }
    }
  }
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  // The two-row kernel of estimate_response_noise_fields() (8 bits, step 4): rows y and y + 1, the
  // top and bottom rows included, every sample against the reference response.
  if (detail::cpu_has_avx2()) {
    for (int w : {8, 13, 36, 37, 39, 40, 41, 44, 64, 333, 1920}) {
      const auto bg = [](double x, double y) { return 120.0 + 30.0 * std::sin(0.13 * x + 0.4 * y); };
      const auto img = test::render<std::uint8_t>(w, 12, bg, bg, 9.0, static_cast<unsigned>(w) + 1);
      for (int y : {0, 1, 2, 5, 9, 10}) {
        std::vector<std::int16_t> s0(static_cast<std::size_t>(w)), s1(s0.size());
        const int n = detail::noise_rows_step4_pair_avx2(img.cview(), y, s0.data(), s1.data());
        ASSERT_EQ(static_cast<std::size_t>(n), estimate_response_noise_samples(w, 1, 4));
        for (int i = 0; i < n; ++i) {
          const int x = 2 + 4 * i;
          ASSERT_EQ(s0[static_cast<std::size_t>(i)],
                    std::abs(blink_response_at<std::uint8_t>(img.cview(), x, y)))
              << w << " " << y << " " << x;
          ASSERT_EQ(s1[static_cast<std::size_t>(i)],
                    std::abs(blink_response_at<std::uint8_t>(img.cview(), x, y + 1)))
              << w << " " << y + 1 << " " << x;
        }
      }
    }
  }
#endif
  std::uniform_int_distribution<int> v16(0, 32767);
  std::vector<std::int16_t> a(70000);
  for (auto& x : a) x = static_cast<std::int16_t>(v16(rng));
  std::vector<std::int32_t> a32(a.begin(), a.end());
  for (std::uint32_t n : {0u, 1u, 15u, 16u, 17u, 1000u, 32768u, 32769u, 70000u})
    for (int t : {0, 1, 300, 16384, 32767}) {
      std::uint32_t expect = 0;
      for (std::uint32_t i = 0; i < n; ++i) expect += a[i] < t ? 1u : 0u;
      EXPECT_EQ(detail::count_below<std::int16_t>(a.data(), n, static_cast<std::int16_t>(t)), expect);
      EXPECT_EQ(detail::count_below_generic<std::int16_t>(a.data(), n, static_cast<std::int16_t>(t)), expect);
      EXPECT_EQ(detail::count_below<std::int32_t>(a32.data(), n, t), expect);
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

// --- Speed paths: the screening bound and the combing prefilter must change no result. ---

/// Reference of blink_screen_rows(): block b is marked iff a column of [x0 + 32b - 2, x0 + 32b + 34)
/// inside the image has a vertical response above floor(thr / 16).
template <class P>
bool screen_reference(const Image<P>& img, int y, int x0, int b, std::int32_t thr) {
  for (int x = std::max(0, x0 + 32 * b - 2); x < std::min(img.width(), x0 + 32 * b + 34); ++x) {
    std::int32_t v = 0;
    for (int j = 0; j < 5; ++j)
      v += kBlinkVertical[j] * static_cast<std::int32_t>(img(x, reflect101(y + j - 2, img.height())));
    if (v > thr / 16) return true;
  }
  return false;
}

template <class P>
void check_screen(const Image<P>& img, std::int32_t thr0, std::int32_t thr1, int x0, int width,
                  int& exact_marks) {
  const int nb = (width + 31) / 32, nw = (nb + 63) / 64;
  std::vector<std::uint64_t> m0(static_cast<std::size_t>(nw)), m1(m0), g0(m0), g1(m0);
  Bufs<P> bufs(img.width());
  const auto bit = [](const std::vector<std::uint64_t>& m, int b) {
    return (m[static_cast<std::size_t>(b >> 6)] >> (b & 63)) & 1u;
  };
  for (int y = 0; y + 1 < img.height(); y += 2) {
    blink_screen_rows<P>(img.cview(), y, x0, width, thr0, thr1, m0.data(), m1.data());
    detail::screen_pair_generic<P>(img.cview(), y, x0, width, static_cast<P>(blink_screen_level<P>(thr0)),
                                   static_cast<P>(blink_screen_level<P>(thr1)), thr0 / 16, thr1 / 16,
                                   g0.data(), g1.data());
    for (int r = 0; r < 2; ++r) {
      const auto& m = r == 0 ? m0 : m1;
      const auto& g = r == 0 ? g0 : g1;
      const std::int32_t thr = r == 0 ? thr0 : thr1;
      // The exact filter's candidates of the row, as block marks.
      struct Marks {
        std::vector<bool> b;
        int x0;
        bool push(int x, int, std::int32_t) {
          b[static_cast<std::size_t>((x - x0) / 32)] = true;
          return true;
        }
      } exact{std::vector<bool>(static_cast<std::size_t>(nb)), x0};
      ASSERT_TRUE(blink_scan<P>(img.cview(), Rect{x0, y + r, width, 1}, thr, thr, bufs.get(), exact));
      for (int b = 0; b < nb; ++b) {
        ASSERT_EQ(bit(m, b), bit(g, b)) << "dispatched and generic differ at row " << y + r << " block " << b;
        ASSERT_EQ(bit(m, b) != 0, screen_reference(img, y + r, x0, b, thr))
            << "row " << y + r << " block " << b;
        if (exact.b[static_cast<std::size_t>(b)]) {
          ASSERT_TRUE(bit(m, b)) << "a block with a candidate is unmarked: row " << y + r << " block " << b;
          ++exact_marks;
        }
      }
      for (int k = 0; k < nw; ++k) {
        const int valid = std::min(64, nb - 64 * k);
        if (valid < 64) {
          ASSERT_EQ(m[static_cast<std::size_t>(k)] >> valid, 0u) << "bits past the last block";
        }
      }
    }
  }
}

TEST(BlinkScreen, NegativeThresholdsMarkEveryBlock) {
  // R > -1 holds on a flat image, where every vertical response is 0: the bound cannot rule out a
  // block, so all of them (and no bit past the last block) are marked.
  Image<std::uint8_t> img(100, 8);
  for (int y = 0; y < 8; ++y)
    for (int x = 0; x < 100; ++x) img(x, y) = 100;
  std::uint64_t m0 = 0, m1 = 0;
  blink_screen_rows<std::uint8_t>(img.cview(), 2, 0, 100, -1, 50, &m0, &m1);
  EXPECT_EQ(m0, std::uint64_t{0xF});  // 4 blocks of 32 columns
  EXPECT_EQ(m1, std::uint64_t{0});
}

/// The screening level (blink_screen_level) never rules out a column whose vertical response V
/// exceeds floor(thr / 16), checked where it is tightest: V just above that, for many thresholds.
template <class P>
void check_level(std::mt19937& rng, int& tight) {
  const int top = std::numeric_limits<P>::max();
  for (int it = 0; it < 200000; ++it) {
    const auto thr = static_cast<std::int32_t>(rng() % static_cast<unsigned>(kBlinkMaxResponse<P> / 2));
    const std::int32_t vthr = thr / 16;
    std::array<int, 5> r{};
    for (int& v : r) v = static_cast<int>(rng() % static_cast<unsigned>(top + 1));
    // r2 such that V = (r0 + r4) + 6 r2 - 4 (r1 + r3) is the smallest value above vthr.
    const int need = vthr + 1 - (r[0] + r[4]) + 4 * (r[1] + r[3]);
    r[2] = need <= 0 ? 0 : (need + 5) / 6;
    if (r[2] > top) continue;
    const int v = (r[0] + r[4]) + 6 * r[2] - 4 * (r[1] + r[3]);
    if (v <= vthr) continue;
    if (v < vthr + 7) ++tight;
    const P q[5] = {static_cast<P>(r[0]), static_cast<P>(r[1]), static_cast<P>(r[2]), static_cast<P>(r[3]),
                    static_cast<P>(r[4])};
    P hit = 0;
    detail::screen_taps<P>(q, q + 1, q + 2, q + 3, q + 4, static_cast<P>(blink_screen_level<P>(thr)), &hit,
                           1);
    ASSERT_EQ(hit, 1) << "V " << v << " above " << vthr << " missed (thr " << thr << ")";
  }
}

TEST(BlinkScreen, LevelNeverMissesAColumnAboveTheThreshold) {
  std::mt19937 rng(5);
  int tight = 0;
  check_level<std::uint8_t>(rng, tight);
  check_level<std::uint16_t>(rng, tight);
  EXPECT_GT(tight, 100000);  // most cases lie within a few units of the limit
}

TEST(BlinkScreen, MarksEveryBlockThatHoldsACandidate) {
  std::mt19937 rng(21);
  int exact_marks = 0;
  for (int it = 0; it < 150; ++it) {
    // Mostly narrow frames; every 10th wider than 2048 px (more than one 64-bit word of marks).
    const int w = it % 10 == 9 ? 2040 + static_cast<int>(rng() % 2200) : 8 + static_cast<int>(rng() % 230);
    const int h = 8 + 2 * static_cast<int>(rng() % 16);
    Image<std::uint8_t> a(w, h);
    Image<std::uint16_t> b(w, h);
    const int kind = static_cast<int>(rng() % 4);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        int v = 0;
        switch (kind) {
          case 0:
            v = static_cast<int>(rng() % 256);
            break;  // white
          case 1:
            v = ((y & 1) != 0 ? 200 : 10) + static_cast<int>(rng() % 50);
            break;  // combing-like
          case 2:
            v = rng() % 40 == 0 ? 255 : 100 + static_cast<int>(rng() % 5);
            break;  // sparse spikes
          default:
            v = std::clamp(static_cast<int>(120 + 60 * std::sin(0.3 * x) * ((y & 1) ? 1 : -1)), 0, 255);
        }
        a(x, y) = static_cast<std::uint8_t>(std::min(v, 255));
        b(x, y) =
            static_cast<std::uint16_t>(std::min(v, 255) * 257 - static_cast<int>(rng() % 200) * (v > 0));
      }
    const std::int32_t thr = 1 + static_cast<std::int32_t>(rng() % 20000);
    const int x0 = static_cast<int>(rng() % static_cast<unsigned>(w / 2));
    const int width = 1 + static_cast<int>(rng() % static_cast<unsigned>(w - x0));
    check_screen(a, thr, thr / 3 + 1, x0, width, exact_marks);
    check_screen(b, thr * 200, thr * 37 + 5, x0, width, exact_marks);
    if (HasFatalFailure()) return;
  }
  EXPECT_GT(exact_marks, 500);  // the check is not vacuous
}

TEST(CombingPrefilter, WindowRejectionMeansNotCombing) {
  // The property the detector's prefilter relies on, checked on is_combing() itself: a pixel
  // brighter or darker (by more than its tolerance) than every pixel of the other-field lines
  // y +- 1 (and y +- 3) within max(max_shift, 1) columns is never combing.
  int rejected = 0;
  unsigned seed = 3;
  for (const auto& [dx, dy] :
       {std::pair{2.5, 0.0}, std::pair{-6.0, 1.0}, std::pair{9.0, -3.0}, std::pair{1.0, 2.0}}) {
    const auto img = test::render<std::uint8_t>(320, 200, test::moving_scene(Field::Even, dx, dy),
                                                test::moving_scene(Field::Odd, dx, dy), 2.0, seed++);
    for (CombingTest t : {CombingTest::Envelope, CombingTest::Resample}) {
      for (const auto& [mv, shift] : {std::pair{1, 10}, std::pair{3, 10}, std::pair{3, 0}, std::pair{1, 3}}) {
        CombingParams p;
        p.test = t;
        p.max_vertical = mv;
        p.max_shift = shift;
        p.tolerance = 6.0;
        // The own-row zero-motion tests look at columns x - 1 .. x + 1 whatever max_shift.
        const int S = std::max(p.max_shift, 1), w = p.half_width;
        for (int y = 2; y < img.height() - 2; ++y)
          for (int x = S + w; x <= img.width() - S - w - 2; ++x) {
            int hi = 0, lo = 1 << 30;
            for (int yy : {y - 3, y - 1, y + 1, y + 3}) {
              if (yy < 0 || yy >= img.height() || (mv < 2 && (yy == y - 3 || yy == y + 3))) continue;
              for (int c = x - S; c <= x + S; ++c) {
                hi = std::max<int>(hi, img(c, yy));
                lo = std::min<int>(lo, img(c, yy));
              }
            }
            const int av = img(x, y);
            const double tol = p.tolerance + p.relative_tolerance * av;
            if (!(av > hi + tol || av < lo - tol)) continue;
            ++rejected;
            CombingHint hint{};
            ASSERT_FALSE(is_combing<const std::uint8_t>(img.cview(), x, y, p, &hint)) << x << "," << y;
          }
      }
    }
  }
  EXPECT_GT(rejected, 1000);
}

void expect_same_detection(const MarkerDetection& a, const MarkerDetection& b) {
  EXPECT_EQ(a.stats.candidates, b.stats.candidates);
  EXPECT_EQ(a.stats.combing_dropped, b.stats.combing_dropped);
  EXPECT_EQ(a.stats.blobs_dropped, b.stats.blobs_dropped);
  EXPECT_EQ(a.stats.blobs_elongated, b.stats.blobs_elongated);
  EXPECT_EQ(a.stats.threshold, b.stats.threshold);
  for (int k = 0; k < 4; ++k) {
    const auto pick = [k](const MarkerDetection& d) {
      return *(k == 0   ? d.passing_lasers()
               : k == 1 ? d.rejected_lasers()
               : k == 2 ? d.passing_leds()
                        : d.rejected_leds());
    };
    const auto x = pick(a), y = pick(b);
    ASSERT_EQ(x.size(), y.size());
    for (std::size_t i = 0; i < x.size(); ++i) {
      EXPECT_EQ(x[i].pixel_count, y[i].pixel_count);
      EXPECT_EQ(x[i].snr_passed, y[i].snr_passed);
      EXPECT_EQ(x[i].centre, y[i].centre);
      EXPECT_EQ(x[i].bbox, y[i].bbox);
      ASSERT_EQ(x[i].pixels.size(), y[i].pixels.size());
      for (std::size_t j = 0; j < x[i].pixels.size(); ++j) {
        EXPECT_EQ(x[i].pixels[j].x, y[i].pixels[j].x);
        EXPECT_EQ(x[i].pixels[j].y, y[i].pixels[j].y);
      }
    }
  }
}

TEST(CombingPrefilter, SameDetectionsWithAndWithout) {
  int combing = 0, candidates = 0, prefiltered = 0;
  const auto compare = [&](MarkerDetectorConfig c, const Image<std::uint8_t>& img) {
    c.use_roi = false;
    MarkerDetectorConfig off = c;
    off.combing_prefilter = false;
    auto da = MarkerDetector<std::uint8_t>::create(c), db = MarkerDetector<std::uint8_t>::create(off);
    ASSERT_TRUE(da && db);
    const auto a = da->detect(img.cview());
    const auto b = db->detect(img.cview());
    ASSERT_TRUE(a && b);
    expect_same_detection(*a, *b);
    combing += a->stats.combing_dropped;
    candidates += a->stats.candidates;
    prefiltered += a->stats.combing_prefiltered;
    EXPECT_EQ(b->stats.combing_prefiltered, 0);
  };
  unsigned seed = 40;
  for (const auto& [dx, dy] :
       {std::pair{2.5, 0.0}, std::pair{-6.0, 1.0}, std::pair{9.0, -3.0}, std::pair{0.0, 0.0}}) {
    const auto img = test::render<std::uint8_t>(320, 200, test::moving_scene(Field::Even, dx, dy),
                                                test::moving_scene(Field::Odd, dx, dy), 2.0, seed++);
    for (CombingTest t : {CombingTest::Envelope, CombingTest::Resample})
      for (const auto& [mv, shift] :
           {std::pair{1, 10}, std::pair{3, 10}, std::pair{3, 0}, std::pair{0, 10}, std::pair{2, 4}}) {
        MarkerDetectorConfig c;
        c.combing.test = t;
        c.combing.max_vertical = mv;
        c.combing.max_shift = shift;
        compare(c, img);
        // A region of interest touching the left border and ending mid-block.
        c.use_roi = false;
        auto ra = MarkerDetector<std::uint8_t>::create(c);
        MarkerDetectorConfig off = c;
        off.combing_prefilter = false;
        auto rb = MarkerDetector<std::uint8_t>::create(off);
        ASSERT_TRUE(ra && rb);
        const Rect roi{0, 37, 203, 110};
        const auto a = ra->detect(img.cview(), roi);
        const auto b = rb->detect(img.cview(), roi);
        ASSERT_TRUE(a && b);
        expect_same_detection(*a, *b);
      }
  }
  // Simulator frames with breathing and a fast marker-less instrument.
  auto scene = test::fast_instrument_scene(11);
  ASSERT_TRUE(scene);
  const auto& K = scene->camera().intrinsics();
  Image<std::uint8_t> img(K.width, K.height);
  for (int f = 0; f < 12; ++f) {
    ASSERT_TRUE(scene->render(0.08 * f, img.view()));
    compare(MarkerDetectorConfig{}, img);
  }
  EXPECT_GT(combing, 1000);                            // the scenes hold combing for the test to mix up
  EXPECT_GT(candidates - combing, 1000);               // and marker pixels, which the prefilter decides
  EXPECT_GT(prefiltered, (candidates - combing) / 4);  // and it does decide many of them (49 % here)
}

TEST(NoiseEvery, ThresholdsAreReestimatedOnlyEveryNthFullFrame) {
  // Frames whose noise level changes: with noise_every = 3 the thresholds follow on frames 0, 3, 6
  // (equal to a fresh detector's there) and stay put in between; with 1 they follow every frame.
  MarkerDetectorConfig c;
  c.use_roi = false;
  // The noise estimate alone: a detector with a noise estimate skips the shift search on fields
  // that differ by less than 2 sigma, a fresh one searches, so their frames could differ.
  c.compensate_motion = false;
  c.noise_every = 3;
  auto every3 = MarkerDetector<std::uint8_t>::create(c);
  c.noise_every = 1;
  auto every1 = MarkerDetector<std::uint8_t>::create(c);
  ASSERT_TRUE(every3 && every1);
  std::array<std::int32_t, 2> held{};
  for (int f = 0; f < 8; ++f) {
    const double noise = 1.0 + 0.7 * f;
    const auto img = test::render<std::uint8_t>(
        256, 128, [](double x, double y) { return test::background(x, y); },
        [](double x, double y) { return test::background(x, y); }, noise, 60 + static_cast<unsigned>(f));
    auto fresh = MarkerDetector<std::uint8_t>::create(c);
    ASSERT_TRUE(fresh);
    const auto ref = fresh->detect(img.cview());
    const auto a = every3->detect(img.cview());
    const auto b = every1->detect(img.cview());
    ASSERT_TRUE(ref && a && b);
    EXPECT_EQ(b->stats.threshold, ref->stats.threshold);
    if (f % 3 == 0) {
      EXPECT_EQ(a->stats.threshold, ref->stats.threshold) << f;
      held = a->stats.threshold;
    } else {
      EXPECT_EQ(a->stats.threshold, held) << f;
    }
  }
  EXPECT_GT(held[0], 0);
  c.noise_every = 0;
  EXPECT_FALSE(MarkerDetector<std::uint8_t>::create(c));
}

}  // namespace
