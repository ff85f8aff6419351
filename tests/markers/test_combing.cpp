// is_combing() against the first implementation of the combing test (kept below as the
// reference, unchanged): the same decision for every pixel of simulator frames with breathing and
// a fast instrument, moving-edge and clipped-stripe scenes, random 8- and 16-bit images, under
// Envelope and Resample, max_vertical 0..3, several shifts, widths, tolerances and saturations.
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

// ---- The reference: is_combing() and resample_fits() as first written (do not edit). ----
namespace ref {

/// Does one resampling (fixed line pair and integer shift dx; horizontal phase beta on a
/// quarter-pixel grid, vertical phase alpha by least squares) explain the pattern
/// a[x+i0 .. x+i1]? Clipped pixels need only lie in the envelope.
template <class P>
bool resample_fits(const P* a, const P* b0, const P* b1, int x, int i0, int i1, int dx, int W, int sat,
                   const CombingParams& p) noexcept {
  constexpr double kPhases[5] = {0.0, 0.25, 0.5, 0.75, 1.0};
  for (double beta : kPhases) {
    double num = 0.0, den = 0.0;
    for (int i = i0; i <= i1; ++i) {
      const int xb = x + i + dx;
      if (xb < 0 || xb + 1 >= W) continue;
      const int av = a[x + i];
      if (av >= sat || b0[xb] >= sat || b0[xb + 1] >= sat || b1[xb] >= sat || b1[xb + 1] >= sat) continue;
      const double lo = (1.0 - beta) * b0[xb] + beta * b0[xb + 1];
      const double up = (1.0 - beta) * b1[xb] + beta * b1[xb + 1];
      num += (av - lo) * (up - lo);
      den += (up - lo) * (up - lo);
    }
    const double alpha = den > 0.0 ? std::clamp(num / den, 0.0, 1.0) : 0.5;
    bool ok = true;
    for (int i = i0; i <= i1 && ok; ++i) {
      const int xb = x + i + dx;
      if (xb < 0 || xb + 1 >= W) continue;
      const int av = a[x + i];
      const double tol = p.tolerance + p.relative_tolerance * static_cast<double>(av);
      const int c00 = b0[xb], c01 = b0[xb + 1], c10 = b1[xb], c11 = b1[xb + 1];
      if (av >= sat || c00 >= sat || c01 >= sat || c10 >= sat || c11 >= sat) {
        // Clipped: the unclipped values are unknown; the value must lie in the (clipped) envelope.
        const int lo = std::min(std::min(c00, c01), std::min(c10, c11));
        const int hi = std::max(std::max(c00, c01), std::max(c10, c11));
        ok = !(av > hi + tol || av < lo - tol);
        continue;
      }
      const double lo = (1.0 - beta) * c00 + beta * c01;
      const double up = (1.0 - beta) * c10 + beta * c11;
      ok = std::abs(av - (lo + alpha * (up - lo))) <= tol;
    }
    if (ok) return true;
  }
  return false;
}

/// True when the detected pixel (x, y) is explained by motion of the other field (drop it).
/// Cost: O(max_shift * half_width) per call with early exits; only detected pixels are tested.

template <class P>
[[nodiscard]] bool is_combing(ImageView<const P> img, int x, int y, const CombingParams& p,
                              CombingHint* hint = nullptr) noexcept {
  if (p.test == CombingTest::Off) return false;
  const int W = img.width();
  const int H = img.height();
  const int w = p.half_width;
  const int i0 = std::max(-w, -x);
  const int i1 = std::min(w, W - 1 - x);
  const P* a = img.row(y);
  // Near the left and right borders the shifted pattern leaves the image: the pixels that stay
  // inside decide, and a shift that leaves none inside cannot be ruled out (counts as a match
  // unless min_compared asks for enough compared columns). So with min_compared = 0 pixels closer
  // than max_shift - half_width to a side border are treated as combing.
  const auto tol_at = [&](int v) noexcept {
    return p.tolerance + p.relative_tolerance * static_cast<double>(v);
  };
  if (p.test == CombingTest::HorizontalShift) {
    for (int dy : {-1, 1}) {
      const int yb = y + dy;
      if (yb < 0 || yb >= H) continue;
      const P* b = img.row(yb);
      for (int dx = -p.max_shift; dx <= p.max_shift; ++dx) {
        bool match = true;
        int compared = 0;
        for (int i = i0; i <= i1 && match; ++i) {
          const int xb = x + i + dx;
          if (xb < 0 || xb >= W) continue;
          const int av = a[x + i];
          ++compared;
          match = std::abs(av - static_cast<int>(b[xb])) <= tol_at(av);
        }
        if (match && compared >= p.min_compared) return true;
      }
    }
    return false;
  }
  // Envelope test. Pairs of other-field lines bracketing the scene line y after vertical motion.
  const int pairs[3][2] = {{y - 1, y + 1}, {y - 3, y - 1}, {y + 1, y + 3}};
  const int npairs = p.max_vertical >= 2 ? 3 : 1;
  const int av0 = a[x];
  const double tol0 = tol_at(av0);
  const int sat =
      p.saturation > 0 ? p.saturation : static_cast<int>(std::numeric_limits<std::remove_const_t<P>>::max());
  const auto try_combo = [&](int k, int dx, bool own_row_only) noexcept -> bool {
    const int ya = pairs[k][0];
    const int yb = pairs[k][1];
    if (ya < 0 || yb >= H) return false;
    const P* b0 = img.row(ya);
    const P* b1 = img.row(yb);
    // The centre pixel first: it rejects almost every (pair, shift) for a real marker.
    const int xc = x + dx;
    const bool centre_inside = xc >= 0 && xc + 1 < W;
    if (centre_inside) {
      const int lo = std::min(std::min<int>(b0[xc], b0[xc + 1]), std::min<int>(b1[xc], b1[xc + 1]));
      const int hi = std::max(std::max<int>(b0[xc], b0[xc + 1]), std::max<int>(b1[xc], b1[xc + 1]));
      if (av0 > hi + tol0 || av0 < lo - tol0) return false;
    }
    // Two one-sided patterns, [x-w, x] and [x, x+w]: a combing pixel beside a marker has one
    // side free of the marker's light, while a marker pixel's own (lit) value is in both.
    // Resample also asks the same motion to explain the field's lines y-2 and y+2: combing of
    // a moving surface is consistent over lines, a marker next to a steep highlight is not.
    for (int side = 0; side < 2; ++side) {
      const int j0 = side == 0 ? i0 : 0;
      const int j1 = side == 0 ? 0 : i1;
      if (p.min_compared > 0) {
        // Columns of the own row this side compares inside the image (the centre included).
        int compared = centre_inside ? 1 : 0;
        for (int i = j0; i <= j1; ++i)
          if (i != 0 && x + i + dx >= 0 && x + i + dx + 1 < W) ++compared;
        if (compared < p.min_compared) continue;
      }
      static constexpr int kRows[3] = {0, -2, 2};
      const int nrows = p.test == CombingTest::Resample && !own_row_only ? 3 : 1;
      bool match = true;
      for (int q = 0; q < nrows && match; ++q) {
        const int r = kRows[q];
        if (ya + r < 0 || yb + r >= H || y + r < 0 || y + r >= H) continue;
        const P* ar = img.row(y + r);
        const P* c0 = img.row(ya + r);
        const P* c1 = img.row(yb + r);
        for (int i = j0; i <= j1 && match; ++i) {
          if (i == 0 && r == 0) continue;
          const int xb = x + i + dx;
          if (xb < 0 || xb + 1 >= W) continue;
          const int av = ar[x + i];
          const double tol = tol_at(av);
          const int lo = std::min(std::min<int>(c0[xb], c0[xb + 1]), std::min<int>(c1[xb], c1[xb + 1]));
          const int hi = std::max(std::max<int>(c0[xb], c0[xb + 1]), std::max<int>(c1[xb], c1[xb + 1]));
          match = !(av > hi + tol || av < lo - tol);
        }
      }
      for (int q = 0; q < nrows && match && p.test == CombingTest::Resample; ++q) {
        const int r = kRows[q];
        if (ya + r < 0 || yb + r >= H || y + r < 0 || y + r >= H) continue;
        match = resample_fits<std::remove_const_t<P>>(img.row(y + r), img.row(ya + r), img.row(yb + r), x, j0,
                                                      j1, dx, W, sat, p);
      }
      if (match) return true;
    }
    return false;
  };
  // A pixel that its own row explains without motion is not lit itself (the filter's 5x5 support
  // spreads a marker's response a little beyond its light): drop it at once.
  if (try_combo(0, -1, true) || try_combo(0, 0, true)) return true;
  // Fast rejection (most real marker pixels): brighter or darker than every other-field pixel
  // the search can reach, by more than the tolerance.
  if (x - p.max_shift - w >= 0 && x + p.max_shift + w + 1 < W) {
    const int c0 = std::max(0, x - p.max_shift);
    const int c1 = std::min(W - 1, x + p.max_shift);
    int hi = 0, lo = std::numeric_limits<int>::max();
    for (int yy : {y - 3, y - 1, y + 1, y + 3}) {
      if (yy < 0 || yy >= H || (npairs == 1 && (yy == y - 3 || yy == y + 3))) continue;
      const P* b = img.row(yy);
      int rh = 0, rl = std::numeric_limits<int>::max();
      for (int c = c0; c <= c1; ++c) {
        const int v = b[c];
        rh = v > rh ? v : rh;
        rl = v < rl ? v : rl;
      }
      hi = std::max(hi, rh);
      lo = std::min(lo, rl);
    }
    if (av0 > hi + tol0 || av0 < lo - tol0) return false;
  }
  // Neighbouring combing pixels share their motion: the last match is tried first.
  if (hint != nullptr && hint->valid && hint->pair < npairs && hint->dx >= -p.max_shift &&
      hint->dx < p.max_shift && try_combo(hint->pair, hint->dx, false))
    return true;
  // Small motions first (they are the common ones): shifts -1, 0, -2, 1, -3, 2, ... (the cell
  // [dx, dx+1] covers the real shifts dx .. dx+1), the pair (y-1, y+1) before the outer ones.
  for (int step = 0; step < 2 * p.max_shift; ++step) {
    const int dx = (step & 1) == 0 ? -1 - step / 2 : step / 2;
    for (int k = 0; k < npairs; ++k) {
      if (try_combo(k, dx, false)) {
        if (hint != nullptr) *hint = CombingHint{k, dx, true};
        return true;
      }
    }
  }
  return false;
}

}  // namespace ref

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
  for (int y = 0; y < H; ++y) {
    CombingHint h1{}, h2{};
    for (int x0 = 0; x0 < W; x0 += CombingRow<P>::kMaxColumns) {
      const int x1 = std::min(W - 1, x0 + CombingRow<P>::kMaxColumns - 1);
      const int first = x0 + (((y - x0) % step) + step) % step;
      if (by_row && first <= x1) row.start(img, y, first, x1, p);
      for (int x = first; x <= x1; x += step) {
        if (only != nullptr && (*only)[static_cast<std::size_t>(y) * static_cast<std::size_t>(W) +
                                       static_cast<std::size_t>(x)] == 0)
          continue;
        const bool r = ref::is_combing<const P>(img, x, y, p);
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
  sim::EndoscopeConfig ec;
  auto scene = sim::EndoscopeScene::make_default(11, ec);
  ASSERT_TRUE(scene);
  scene->set_instruments({test::sweeping_instrument(Vec3<double>(0.05, -0.004, 0.0))});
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

/// Interlaced scene moving by (dx, dy) between the fields: a bright box, a slanted bar, a
/// saturated specular stripe (clipped after rendering), lasers on the even field, LEDs on the odd.
std::function<double(double, double)> moving(Field f, double dx, double dy, double scale) {
  return [=](double x, double y) {
    const double sx = f == Field::Odd ? dx : 0.0, sy = f == Field::Odd ? dy : 0.0;
    const double u = x - sx, v = y - sy;
    double val = test::background(x, y);
    val += 110.0 * test::edge(u, v, 60.0, 0.0, 0.0) * (1.0 - test::edge(u, v, 150.0, 0.0, 0.0)) *
           test::edge(u, v, 0.0, 30.0, std::numbers::pi / 2) *
           (1.0 - test::edge(u, v, 0.0, 120.0, std::numbers::pi / 2));
    val += 90.0 * test::edge(u, v, 250.0, 80.0, 0.6) * (1.0 - test::edge(u, v, 280.0, 80.0, 0.6));
    val += 400.0 * test::spot(u, v, 190.0 + 0.2 * (v - 90.0), 90.0, 5.0) *
           test::edge(u, v, 0.0, 40.0, std::numbers::pi / 2) *
           (1.0 - test::edge(u, v, 0.0, 140.0, std::numbers::pi / 2));
    if (f == Field::Even)
      val += 70.0 * test::disc(x, y, 110.3, 170.6, 6.0) + 60.0 * test::disc(x, y, 40.8, 60.2, 5.0);
    else
      val += 90.0 * test::disc(x, y, 300.2, 150.4, 4.0) + 90.0 * test::disc(x, y, 200.7, 180.1, 4.0);
    return val * scale;
  };
}

TEST(CombingExact, MovingEdgesAndClippedStripes) {
  Tally t8, t16;
  unsigned seed = 5;
  for (const auto& [dx, dy] : {std::pair{2.5, 0.0}, std::pair{-6.0, 1.0}, std::pair{9.0, -3.0},
                               std::pair{1.0, 2.0}, std::pair{-3.25, 0.5}, std::pair{0.0, 0.0}}) {
    const auto img = test::render<std::uint8_t>(320, 200, moving(Field::Even, dx, dy, 1.0),
                                                moving(Field::Odd, dx, dy, 1.0), 2.0, seed);
    const auto img16 = test::render<std::uint16_t>(320, 200, moving(Field::Even, dx, dy, 180.0),
                                                   moving(Field::Odd, dx, dy, 180.0), 300.0, seed, 65535.0);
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
  const auto img = test::render<std::uint8_t>(200, 120, moving(Field::Even, 4.5, 1.0, 1.0),
                                              moving(Field::Odd, 4.5, 1.0, 1.0), 2.0, 3);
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

}  // namespace
