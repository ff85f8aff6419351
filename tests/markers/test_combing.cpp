// is_combing() and CombingRow against the first implementation of the combing test (kept in the
// header, unchanged, as detail::is_combing_generic): the same decision for every pixel of simulator frames
// with breathing and a fast instrument, moving-edge and clipped-stripe scenes, random 8- and 16-bit images,
// under Envelope and Resample, max_vertical 0..3, several shifts, widths, tolerances and saturations.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <functional>
#include <limits>
#include <numbers>
#include <random>
#include <type_traits>
#include <vector>

#include "patterns.hpp"
#include "sim_eval.hpp"
#include "trocar/vision/blink_filter.hpp"
#include "trocar/vision/combing.hpp"

namespace {

using namespace trocar;
using namespace trocar::vision;

// ---- The reference: the first implementation of the test, kept in the header unchanged as
// detail::is_combing_generic() (the path for parameters outside CombingRow's limits). ----

// ---- Comparison ----

struct Tally {
  long pixels{0};
  long combing{0};
  long differences{0};
};

// Compares, on every `step`-th pixel of each row (offset by the row), the reference with
// is_combing() (a hint threaded along the row, as the detector does per field) and with
// CombingRow over segments of kMaxColumns columns (the detector's path).
template <class P>
void compare(ImageView<const P> img, const CombingParams& p, Tally& t, int step = 1,
             const std::vector<char>* only = nullptr) {
  const int W = img.width(), H = img.height();
  CombingRow<P> row;
  const bool by_row = CombingRow<P>::supports(p);
  // 8-bit: CombingRow through the tolerance table (the detector's path); is_combing() without it.
  detail::TolTable table;
  table.update(p);
  for (int y = 0; y < H; ++y) {
    CombingHint h1{}, h2{};
    for (int x0 = 0; x0 < W; x0 += CombingRow<P>::kMaxColumns) {
      const int x1 = std::min(W - 1, x0 + CombingRow<P>::kMaxColumns - 1);
      const int first = x0 + (((y - x0) % step) + step) % step;
      if (by_row && first <= x1) row.start(img, y, first, x1, p, &table);
      for (int x = first; x <= x1; x += step) {
        if (only != nullptr && (*only)[static_cast<std::size_t>(y) * static_cast<std::size_t>(W) +
                                       static_cast<std::size_t>(x)] == 0)
          continue;
        const bool r = detail::is_combing_generic<const P>(img, x, y, p);
        const bool a = is_combing<const P>(img, x, y, p, &h1);
        const bool b = by_row ? row.test(x, &h2) : a;
        ++t.pixels;
        t.combing += r ? 1 : 0;
        if (a != r || b != r) {
          if (++t.differences <= 5)
            ADD_FAILURE() << "pixel (" << x << ", " << y << ") " << img.width() << "x" << img.height()
                          << ": reference " << r << ", is_combing " << a << ", CombingRow " << b << " (test "
                          << static_cast<int>(p.test) << ", max_vertical " << p.max_vertical << ", max_shift "
                          << p.max_shift << ", half_width " << p.half_width << ", tolerance " << p.tolerance
                          << " + " << p.relative_tolerance << ", saturation " << p.saturation
                          << ", min_compared " << p.min_compared << ")";
        }
      }
    }
  }
}

CombingParams params(CombingTest test, int max_vertical, int max_shift, int half_width = 3, double tol = 6.0,
                     double rel = 0.03) {
  CombingParams p;
  p.test = test;
  p.max_vertical = max_vertical;
  p.max_shift = max_shift;
  p.half_width = half_width;
  p.tolerance = tol;
  p.relative_tolerance = rel;
  return p;
}

#ifdef TROCAR_MARKERS_SANITIZED
constexpr int kScale = 4;  // the sanitizer build compares a quarter of the pixels
#else
constexpr int kScale = 1;
#endif

TEST(CombingExact, SimulatorFramesWithBreathingAndAFastInstrument) {
  // PAL frames with breathing, camera motion, the highlight, speckles, noise 2 and the
  // marker-less instrument sweeping at 0.05 m/s (~8 px per field: combing along its edges).
  auto scene = test::fast_instrument_scene(11);
  ASSERT_TRUE(scene);
  const auto& K = scene->camera().intrinsics();
  Image<std::uint8_t> img(K.width, K.height);
  Tally t, tc;
  Image<std::int32_t> resp(K.width, K.height);
  std::vector<std::int16_t> vb(static_cast<std::size_t>(K.width) + 64), rb(vb.size());
  const BlinkRowBuffers<std::uint8_t> buf{std::span(vb), std::span(rb)};
  std::vector<char> cand(static_cast<std::size_t>(K.width) * static_cast<std::size_t>(K.height));
  for (int f = 0; f < 3; ++f) {
    ASSERT_TRUE(scene->render(0.3 + 0.37 * f, img.view()));
    // The detector's parameters (tolerance from noise 2: max(6, 4 sigma) ~ 8), every pixel.
    compare(img.cview(), params(CombingTest::Resample, 3, 10, 3, 8.25), t, kScale);
    // The detector's candidates (response above 7 sigma of its field) under many parameters.
    ASSERT_TRUE(blink_filter<std::uint8_t>(img.cview(), resp.view(), buf));
    double thr[2];
    for (int fl = 0; fl < 2; ++fl) {
      const auto s = estimate_response_noise<std::uint8_t>(img.cview(), static_cast<Field>(fl), 16, buf);
      ASSERT_TRUE(s);
      thr[fl] = 7.0 * *s;
    }
    for (int y = 0; y < K.height; ++y)
      for (int x = 0; x < K.width; ++x)
        cand[static_cast<std::size_t>(y * K.width + x)] = resp(x, y) > thr[y & 1] ? 1 : 0;
    for (CombingTest test : {CombingTest::Envelope, CombingTest::Resample})
      for (int mv = 0; mv <= 3; ++mv)
        for (int shift : {2, 10})
          for (int hw : {1, 3}) compare(img.cview(), params(test, mv, shift, hw, 8.25), tc, kScale, &cand);
    CombingParams strict = params(CombingTest::Resample, 3, 10, 3, 8.25);
    strict.min_compared = strict.half_width + 1;
    compare(img.cview(), strict, tc, kScale, &cand);
  }
  std::printf(
      "simulator frames: %ld pixels compared (%ld combing), candidates %ld (%ld combing), %ld + %ld "
      "differences\n",
      t.pixels, t.combing, tc.pixels, tc.combing, t.differences, tc.differences);
  EXPECT_EQ(t.differences + tc.differences, 0);
  EXPECT_GT(tc.combing, tc.pixels / 4);               // the candidates hold combing
  EXPECT_GT(tc.pixels - tc.combing, tc.pixels / 20);  // and marker pixels
}

TEST(CombingExact, MovingEdgesAndClippedStripes) {
  Tally t8, t16;
  unsigned seed = 5;
  for (const auto& [dx, dy] : {std::pair{2.5, 0.0}, std::pair{-6.0, 1.0}, std::pair{9.0, -3.0},
                               std::pair{1.0, 2.0}, std::pair{-3.25, 0.5}, std::pair{0.0, 0.0}}) {
    const auto img = test::render<std::uint8_t>(320, 200, test::moving_scene(Field::Even, dx, dy, 1.0),
                                                test::moving_scene(Field::Odd, dx, dy, 1.0), 2.0, seed);
    const auto img16 =
        test::render<std::uint16_t>(320, 200, test::moving_scene(Field::Even, dx, dy, 180.0),
                                    test::moving_scene(Field::Odd, dx, dy, 180.0), 300.0, seed, 65535.0);
    ++seed;
    for (CombingTest test : {CombingTest::Envelope, CombingTest::Resample})
      for (int mv = 0; mv <= 3; ++mv)
        for (int shift : {0, 3, 10}) {
          compare(img.cview(), params(test, mv, shift), t8, 3 * kScale);
          compare(img16.cview(), params(test, mv, shift, 3, 6.0 * 180.0), t16, 11 * kScale);
        }
    // Other widths, tolerances (integer ones too), a lower saturation, the strict border version.
    for (int hw : {0, 1, 5, 16})
      compare(img.cview(), params(CombingTest::Resample, 3, 10, hw), t8, 7 * kScale);
    for (const auto& [tol, rel] :
         {std::pair{6.0, 0.0}, std::pair{5.0, 0.05}, std::pair{0.0, 0.0}, std::pair{12.5, 0.1}})
      compare(img.cview(), params(CombingTest::Resample, 3, 10, 3, tol, rel), t8, 5 * kScale);
    CombingParams sat = params(CombingTest::Resample, 3, 10);
    sat.saturation = 160;
    compare(img.cview(), sat, t8, 3 * kScale);
    sat.min_compared = 4;
    compare(img.cview(), sat, t8, 3 * kScale);
    CombingParams wide = params(CombingTest::Resample, 3, 64, 3);
    compare(img.cview(), wide, t8, 17 * kScale);
  }
  std::printf("moving scenes: 8 bit %ld pixels (%ld combing), 16 bit %ld (%ld), differences %ld + %ld\n",
              t8.pixels, t8.combing, t16.pixels, t16.combing, t8.differences, t16.differences);
  EXPECT_EQ(t8.differences + t16.differences, 0);
  EXPECT_GT(t8.combing, t8.pixels / 10);
  EXPECT_GT(t16.combing, t16.pixels / 10);
}

/// A random interlaced image rich in near-matches: each row is a random band-limited profile of
/// its field shifted by a random sub-pixel amount, plus noise, some of it clipped.
template <class P>
Image<P> random_combing_image(int w, int h, std::mt19937& rng, double vmax) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> n(0.0, 1.0);
  std::vector<double> prof(static_cast<std::size_t>(w + 40));
  double v = 0.5;
  for (double& q : prof) {
    v = std::clamp(v + 0.15 * n(rng), -0.1, 1.2);
    q = v;
  }
  Image<P> img(w, h);
  const double noise = u(rng) * 0.03;
  for (int y = 0; y < h; ++y) {
    const double shift = 20.0 + ((y & 1) == 0 ? 0.0 : 12.0 * (u(rng) - 0.5)) + 0.4 * (u(rng) - 0.5) * y / 8.0;
    for (int x = 0; x < w; ++x) {
      const double pos = std::clamp(x + shift, 0.0, w + 38.0);
      const int i = static_cast<int>(pos);
      const double fr = pos - i;
      const double val = (1.0 - fr) * prof[static_cast<std::size_t>(i)] +
                         fr * prof[static_cast<std::size_t>(i + 1)] + noise * n(rng) +
                         (u(rng) < 0.02 ? u(rng) : 0.0);
      img(x, y) = static_cast<P>(std::clamp(std::round(val * vmax), 0.0, vmax));
    }
  }
  return img;
}

TEST(CombingExact, RandomImages8And16Bit) {
  std::mt19937 rng(17);
  std::uniform_int_distribution<int> pick(0, 1 << 20);
  Tally t8, t16;
  for (int trial = 0; trial < 60 / kScale; ++trial) {
    const int w = 40 + pick(rng) % 90, h = 8 + 2 * (pick(rng) % 20);
    const auto a = random_combing_image<std::uint8_t>(w, h, rng, 255.0);
    const auto b = random_combing_image<std::uint16_t>(w, h, rng, 65535.0);
    CombingParams p;
    p.test = pick(rng) % 3 == 0 ? CombingTest::Envelope : CombingTest::Resample;
    p.max_vertical = pick(rng) % 4;
    p.max_shift = pick(rng) % 13;
    p.half_width = pick(rng) % 6;
    p.tolerance = (pick(rng) % 3 == 0) ? static_cast<double>(pick(rng) % 12) : 0.25 * (pick(rng) % 48);
    p.relative_tolerance = (pick(rng) % 2 == 0) ? 0.0 : 0.01 * (pick(rng) % 6);
    p.saturation = pick(rng) % 4 == 0 ? 200 + pick(rng) % 50 : 0;
    p.min_compared = pick(rng) % 4 == 0 ? p.half_width + 1 : 0;
    compare(a.cview(), p, t8);
    CombingParams p16 = p;
    p16.tolerance *= 257.0;
    p16.saturation = p.saturation * 257;
    compare(b.cview(), p16, t16);
  }
  std::printf("random images: 8 bit %ld pixels (%ld combing), 16 bit %ld (%ld), differences %ld + %ld\n",
              t8.pixels, t8.combing, t16.pixels, t16.combing, t8.differences, t16.differences);
  EXPECT_EQ(t8.differences + t16.differences, 0);
  EXPECT_GT(t8.combing, t8.pixels / 20);
  EXPECT_GT(t8.pixels - t8.combing, t8.pixels / 20);
  EXPECT_GT(t16.combing, t16.pixels / 20);
}

TEST(CombingExact, TheHintNeverChangesTheAnswer) {
  // Any hint, valid or not, in or out of range: the same decision as without one.
  const auto img = test::render<std::uint8_t>(200, 120, test::moving_scene(Field::Even, 4.5, 1.0, 1.0),
                                              test::moving_scene(Field::Odd, 4.5, 1.0, 1.0), 2.0, 3);
  const CombingParams p = params(CombingTest::Resample, 3, 10);
  long n = 0, diff = 0;
  for (int y = 0; y < img.height(); y += 3)
    for (int x = 0; x < img.width(); x += 2) {
      const bool r = is_combing<const std::uint8_t>(img.cview(), x, y, p);
      for (int pair = -1; pair <= 3; ++pair)
        for (int dx : {-12, -10, -3, -1, 0, 2, 9, 10}) {
          CombingHint h{pair, dx, true};
          diff += is_combing<const std::uint8_t>(img.cview(), x, y, p, &h) != r ? 1 : 0;
          ++n;
        }
    }
  EXPECT_GT(n, 10000);
  EXPECT_EQ(diff, 0);
}

TEST(CombingExact, WindowMaxMinAndToleranceTable) {
  // detail::window_max_min (the combing window's SSE2 blocks for 8-bit) against a plain loop,
  // every range of 1..80 columns and 1..4 rows; detail::TolTable against the double expression.
  std::mt19937 rng(23);
  std::uniform_int_distribution<int> v8(0, 255);
  std::vector<std::uint8_t> data(4 * 96);
  std::vector<std::uint16_t> data16(data.size());
  long ranges = 0, diff = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const int spread = 1 + trial * 13;  // narrow and full ranges of values
    const int base = v8(rng);
    for (std::size_t i = 0; i < data.size(); ++i) {
      data[i] = static_cast<std::uint8_t>(std::clamp(base + v8(rng) % spread - spread / 2, 0, 255));
      data16[i] = static_cast<std::uint16_t>(data[i] * 257 + trial);
    }
    const std::uint8_t* rows[4] = {&data[0], &data[96], &data[192], &data[288]};
    const std::uint16_t* rows16[4] = {&data16[0], &data16[96], &data16[192], &data16[288]};
    for (int nr = 1; nr <= 4; ++nr)
      for (int c0 = 0; c0 < 16; ++c0)
        for (int c1 = c0; c1 < std::min(96, c0 + 80); ++c1) {
          int hi = 0, lo = 0, hi16 = 0, lo16 = 0, rh = 0, rl = 1 << 30, rh16 = 0, rl16 = 1 << 30;
          detail::window_max_min<std::uint8_t>(rows, nr, c0, c1, hi, lo);
          detail::window_max_min<std::uint16_t>(rows16, nr, c0, c1, hi16, lo16);
          for (int r = 0; r < nr; ++r)
            for (int c = c0; c <= c1; ++c) {
              rh = std::max<int>(rh, rows[r][c]);
              rl = std::min<int>(rl, rows[r][c]);
              rh16 = std::max<int>(rh16, rows16[r][c]);
              rl16 = std::min<int>(rl16, rows16[r][c]);
            }
          ++ranges;
          diff += (hi != rh || lo != rl || hi16 != rh16 || lo16 != rl16) ? 1 : 0;
        }
  }
  EXPECT_GT(ranges, 100000);
  EXPECT_EQ(diff, 0);
  // The table: for every value and envelope bound, the test it gives equals the double test,
  // for tolerances whose tol lands on or near integers too.
  long checks = 0, tdiff = 0;
  for (const auto& [tol, rel] :
       {std::pair{6.0, 0.03}, std::pair{8.25, 0.03}, std::pair{5.0, 0.0}, std::pair{0.0, 0.0},
        std::pair{2.0, 0.02}, std::pair{3.0, 0.01}, std::pair{6.0, 1.0 / 256.0}, std::pair{1e-7, 0.0},
        std::pair{4.9999999, 0.0}}) {
    CombingParams p;
    p.tolerance = tol;
    p.relative_tolerance = rel;
    detail::TolTable table;
    table.update(p);
    ASSERT_TRUE(table.matches(p));
    for (int av = 0; av < 256; ++av) {
      const double t = tol + rel * static_cast<double>(av);
      const detail::TolBound& b = table.bound[av];
      for (int e = 0; e < 256; ++e) {
        checks += 2;
        tdiff += (!(av > e + t)) != (e >= b.hmin) ? 1 : 0;
        tdiff += (!(av < e - t)) != (e <= b.lmax) ? 1 : 0;
      }
    }
    CombingParams q = p;
    q.tolerance += 0.5;
    EXPECT_FALSE(table.matches(q));
  }
  EXPECT_EQ(tdiff, 0) << checks << " checks";
}

}  // namespace
