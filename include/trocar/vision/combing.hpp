// Motion-artifact (interlace combing) suppression of Krupa et al. 2003 §III (Fig. 4): a detected
// pixel whose horizontal pattern is explained by the other field's lines under some motion is
// combing, not a blinking marker. Extended here to vertical and sub-pixel motion and to clipping.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <type_traits>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"

namespace trocar::vision {

/// How detected pixels are tested against the other field.
enum class CombingTest : std::uint8_t {
  Off,              ///< no suppression
  HorizontalShift,  ///< the paper's test: the row's pattern equals line y-1 or y+1 shifted by an integer dx
  Envelope,         ///< the row's pattern lies, pixel by pixel, inside the envelope of two other-field
                    ///< lines (y-3,y-1), (y-1,y+1) or (y+1,y+3) at columns x+dx, x+dx+1: any bilinear
                    ///< (sub-pixel, vertical up to 3 lines) resampling of the other field, clipped or not
  Resample,         ///< Envelope as a pre-test, then one consistent resampling must fit the whole
                    ///< pattern: horizontal phase on a quarter-pixel grid, vertical phase by least squares;
                    ///< clipped pixels (saturated in the row or the lines) need only lie in the envelope
};

/// Parameters of the combing test.
struct CombingParams {
  CombingTest test{CombingTest::Resample};
  int half_width{3};                ///< the pattern is columns x-half_width .. x+half_width
  int max_shift{10};                ///< horizontal motion searched, pixels (both directions)
  int max_vertical{3};              ///< vertical motion searched: 1 (pairs y-1,y+1 only) or 3
  double tolerance{6.0};            ///< allowed difference, grey levels (set from the noise by the detector)
  double relative_tolerance{0.03};  ///< plus this fraction of the pixel value (gain differences)
  int saturation{0};                ///< pixel value treated as clipped (0: the pixel type's maximum)
  /// A motion counts as a match only if at least this many columns of the pixel's own row are
  /// compared inside the image (per one-sided pattern for Envelope/Resample, of the whole
  /// pattern for HorizontalShift). 0 (default): any, so near a side border a shift that moves the
  /// pattern out of the image matches (cannot be ruled out). The detector asks the strict version
  /// (half_width + 1) near the side borders to tell combing the image shows from combing it
  /// cannot rule out (decided per blob, see MarkerDetectorConfig::border_blob_test).
  int min_compared{0};
};

namespace detail {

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

}  // namespace detail

/// True when the detected pixel (x, y) is explained by motion of the other field (drop it).
/// Cost: O(max_shift * half_width) per call with early exits; only detected pixels are tested.
/// The motion of the last match (a hint that speeds up the next call on a neighbouring pixel).
struct CombingHint {
  int pair{0};
  int dx{0};
  bool valid{false};
};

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
        match = detail::resample_fits<std::remove_const_t<P>>(img.row(y + r), img.row(ya + r),
                                                              img.row(yb + r), x, j0, j1, dx, W, sat, p);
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

}  // namespace trocar::vision
