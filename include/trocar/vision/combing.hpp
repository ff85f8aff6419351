// Motion-artifact (interlace combing) suppression of Krupa 2003 §III (Fig. 4): a detected
// pixel whose horizontal pattern is explained by the other field's lines under some motion is
// combing, not a blinking marker. Extended here to vertical and sub-pixel motion and to clipping.
#pragma once

#include <algorithm>
#include <bit>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <type_traits>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/detail/combing_sse2.hpp"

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

/// The motion of the last match (a hint that speeds up the next call on a neighbouring pixel; it
/// never changes the answer).
struct CombingHint {
  int pair{0};
  int dx{0};
  bool valid{false};
};

namespace detail {

/// Does one resampling (fixed line pair and integer shift dx; horizontal phase beta on a
/// quarter-pixel grid, vertical phase alpha by least squares) explain the pattern
/// a[x+i0 .. x+i1]? Clipped pixels need only lie in the envelope.
template <class P>
bool resample_fits(const P* a, const P* b0, const P* b1, int x, int i0, int i1, int dx, int W, int sat,
                   const CombingParams& p) noexcept {
  TROCAR_COMBING_NO_FP_CONTRACT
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

namespace detail {

/// The test as first written (one pixel at a time, double arithmetic): used for parameters
/// outside CombingRow's limits. Same decisions as CombingRow.
template <class P>
[[nodiscard]] bool is_combing_generic(ImageView<const P> img, int x, int y, const CombingParams& p,
                                      CombingHint* hint = nullptr) noexcept {
  TROCAR_COMBING_NO_FP_CONTRACT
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
  if (hint != nullptr && hint->valid && hint->pair >= 0 && hint->pair < npairs && hint->dx >= -p.max_shift &&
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

}  // namespace detail

namespace detail {

/// The tolerance test of a pattern value `av` against an envelope [lo, hi] (lo, hi pixel values),
/// `!(av > hi + tol || av < lo - tol)` with tol = tolerance + relative_tolerance * av in double,
/// in exact integer form: true <=> hi >= hmin && lo <= lmax. Both sides are monotone in hi and lo
/// (IEEE rounding is monotone), so the bounds are found by evaluating that very expression
/// around a first guess; hmin = vmax + 1 / lmax = -1 when no pixel value passes.
struct TolBound {
  std::int32_t hmin;
  std::int32_t lmax;
};

inline TolBound tol_bound(int av, const CombingParams& p, int vmax) noexcept {
  TROCAR_COMBING_NO_FP_CONTRACT
  const double tol = p.tolerance + p.relative_tolerance * static_cast<double>(av);
  if (tol >= 0.0 && tol < 1e9) {
    // tol = f + frac: with frac at least 1e-6 from 0 and 1 (far more than the rounding of
    // h + tol, < 1.2e-7 below 1e9 + 65536), h + tol >= av exactly when h >= av - f, and
    // l - tol <= av exactly when l <= av + f.
    const int f = static_cast<int>(tol);
    const double frac = tol - f;
    if (frac > 1e-6 && frac < 1.0 - 1e-6)
      return TolBound{std::clamp(av - f, 0, vmax + 1), std::clamp(av + f, -1, vmax)};
  }
  if (!(tol == tol)) return TolBound{0, vmax};  // NaN: every comparison false, every envelope passes
  const auto pass_hi = [&](int h) noexcept { return !(av > h + tol); };
  const auto pass_lo = [&](int l) noexcept { return !(av < l - tol); };
  const auto guess = [vmax](double e) noexcept {
    if (!(e > 0.0)) return 0;
    if (!(e < static_cast<double>(vmax))) return vmax;
    return static_cast<int>(e);
  };
  int h = guess(av - tol);
  if (pass_hi(h)) {
    while (h > 0 && pass_hi(h - 1)) --h;
  } else {
    do ++h;
    while (h <= vmax && !pass_hi(h));
  }
  int l = guess(av + tol);
  if (pass_lo(l)) {
    while (l < vmax && pass_lo(l + 1)) ++l;
  } else {
    do --l;
    while (l >= 0 && !pass_lo(l));
  }
  return TolBound{h, l};
}

/// The maximum and minimum of rows[0..nr) (nr >= 1) over the columns c0..c1 (c0 <= c1), into
/// hi and lo. 8-bit rows of 16 columns or more with SSE2: 16-column blocks (the last one
/// overlapping the one before, inside c0..c1), the rows combined column by column, reduced once.
template <class T>
void window_max_min(const T* const* rows, int nr, int c0, int c1, int& hi, int& lo) noexcept {
#if defined(__SSE2__)
  if constexpr (sizeof(T) == 1 && std::is_unsigned_v<T>) {
    if (c1 - c0 + 1 >= 16) {
      window_max_min_u8_sse2(reinterpret_cast<const std::uint8_t* const*>(rows), nr, c0, c1, hi, lo);
      return;
    }
  }
#endif
  hi = 0;
  lo = std::numeric_limits<int>::max();
  for (int r = 0; r < nr; ++r) {
    const T* b = rows[r];
    T rh = 0, rl = std::numeric_limits<T>::max();
    for (int c = c0; c <= c1; ++c) {
      rh = b[c] > rh ? b[c] : rh;
      rl = b[c] < rl ? b[c] : rl;
    }
    hi = std::max<int>(hi, rh);
    lo = std::min<int>(lo, rl);
  }
}

/// tol_bound() of every 8-bit pixel value for one tolerance (tolerance, relative_tolerance): the
/// envelope test of 8-bit patterns is one load. Built on demand; update() rebuilds it only when
/// the tolerance changed (bit for bit), so a detector keeps it across frames.
struct TolTable {
  double tolerance{0.0};
  double relative_tolerance{0.0};
  bool valid{false};
  TolBound bound[256]{};

  /// True when the table holds the bounds of `p`'s tolerance.
  [[nodiscard]] bool matches(const CombingParams& p) const noexcept {
    return valid && std::bit_cast<std::uint64_t>(p.tolerance) == std::bit_cast<std::uint64_t>(tolerance) &&
           std::bit_cast<std::uint64_t>(p.relative_tolerance) ==
               std::bit_cast<std::uint64_t>(relative_tolerance);
  }
  /// Makes the table hold the bounds of `p`'s tolerance (256 tol_bound() calls when it changed).
  void update(const CombingParams& p) noexcept {
    TROCAR_COMBING_NO_FP_CONTRACT
    if (matches(p)) return;
    for (int v = 0; v < 256; ++v) bound[v] = tol_bound(v, p, 255);
    tolerance = p.tolerance;
    relative_tolerance = p.relative_tolerance;
    valid = true;
  }
};

/// resample_fits() for the columns i in [lo_i, hi_i] (all with cells x+i+dx, x+i+dx+1 inside the
/// image), computed exactly as it does but with the least-squares sums in integers: with
/// b = 4 beta, 4 (av - lo) and 4 (up - lo) are integers, so num and den (exact in double there)
/// are 1/16 of integer quadratics in b whose coefficients are summed once for all five phases.
/// The check of each phase evaluates the same double expression (lo and up, exact in double at
/// the quarter phases, are formed from the integers 4 lo and 4 up). The answer is an OR over the
/// phases, so they are tried in the order that most often decides on video: beta = 1 first,
/// then 3/4, 1/2, 1/4 and 0.
/// The clipped pixels' envelope test is left to the caller (is_combing checks every such
/// column's envelope before the fit).

template <class T>
bool resample_fits_exact(const T* a, const T* b0, const T* b1, int x, int lo_i, int hi_i, int dx, int sat,
                         const CombingParams& p) noexcept {
  TROCAR_COMBING_NO_FP_CONTRACT
#if defined(__SSE2__)
  if constexpr (std::is_same_v<T, std::uint8_t>) {
    if (hi_i - lo_i == 3)
      return resample_fits_exact4(a + x + lo_i, b0 + x + lo_i + dx, b1 + x + lo_i + dx, sat, p.tolerance,
                                  p.relative_tolerance);
  }
#endif
  using Acc = std::conditional_t<sizeof(T) == 1, std::int32_t, std::int64_t>;
  constexpr int kMax = 2 * 16 + 1;
  int n = 0;
  int av[kMax], c00[kMax], e0[kMax], c10[kMax], e1[kMax];
  Acc s_eg = 0, s_x = 0, s_dh = 0, s_gg = 0, s_gh = 0, s_hh = 0;
  for (int i = lo_i; i <= hi_i && n < kMax; ++i) {
    const int xb = x + i + dx;
    const int v = a[x + i], p00 = b0[xb], p01 = b0[xb + 1], p10 = b1[xb], p11 = b1[xb + 1];
    if (v >= sat || p00 >= sat || p01 >= sat || p10 >= sat || p11 >= sat) continue;
    const Acc e = v - p00, g = p10 - p00, f0 = p01 - p00, f1 = p11 - p10, h = f1 - f0;
    s_eg += e * g;
    s_x += e * h - f0 * g;
    s_dh += f0 * h;
    s_gg += g * g;
    s_gh += g * h;
    s_hh += h * h;
    av[n] = v;
    c00[n] = 4 * p00;
    e0[n] = p01 - p00;
    c10[n] = 4 * p10;
    e1[n] = p11 - p10;
    ++n;
  }
  static constexpr int kOrder[5] = {4, 3, 2, 1, 0};
  for (const int b : kOrder) {
    const Acc num16 = 16 * s_eg + 4 * b * s_x - b * b * s_dh;
    const Acc den16 = 16 * s_gg + 8 * b * s_gh + b * b * s_hh;
    const double alpha =
        den16 > 0 ? std::clamp(static_cast<double>(num16) / static_cast<double>(den16), 0.0, 1.0) : 0.5;
    bool ok = true;
    for (int j = 0; j < n && ok; ++j) {
      // lo = c00 + beta (c01 - c00), up = c10 + beta (c11 - c10): exact, as in resample_fits().
      const double lo = 0.25 * static_cast<double>(c00[j] + b * e0[j]);
      const double up = 0.25 * static_cast<double>(c10[j] + b * e1[j]);
      const double tol = p.tolerance + p.relative_tolerance * static_cast<double>(av[j]);
      ok = std::abs(static_cast<double>(av[j]) - (lo + alpha * (up - lo))) <= tol;
    }
    if (ok) return true;
  }
  return false;
}

}  // namespace detail

/// The combing test of the candidates of one row segment (pixels x0..x1 of row y, at most
/// kMaxColumns): the per-column work that neighbouring pixels share (the min/max of every 2x2
/// cell of the other field's line pairs y-5..y+5, the integer tolerance bounds of the pattern
/// rows y-2, y, y+2) is done once per segment, on demand. `test(x)` gives exactly the decision of
/// is_combing() (Envelope and Resample; parameters within supports()).
template <class P>
class CombingRow {
  using T = std::remove_const_t<P>;

 public:
  static constexpr int kMaxColumns = 64;
  static constexpr int kMaxHalfWidth = 16;
  static constexpr int kMaxShift = 64;

  /// Parameters this class handles (the detector's own limits); is_combing() uses the first
  /// implementation for others.
  [[nodiscard]] static bool supports(const CombingParams& p) noexcept {
    return (p.test == CombingTest::Envelope || p.test == CombingTest::Resample) && p.half_width >= 0 &&
           p.half_width <= kMaxHalfWidth && p.max_shift >= 0 && p.max_shift <= kMaxShift;
  }

  /// Prepares the tests of pixels x0..x1 (x0 <= x1 < x0 + kMaxColumns) of row y; `p` must be
  /// supported and outlive the tests. 8-bit pixels: `table` (when it matches p's tolerance, and
  /// outlives the tests) gives the tolerance bounds by one load instead of per column.
  void start(ImageView<const T> img, int y, int x0, int x1, const CombingParams& p,
             const detail::TolTable* table = nullptr) noexcept {
    lut_ = nullptr;
    if constexpr (std::is_same_v<T, std::uint8_t>)
      if (table != nullptr && table->matches(p)) lut_ = table->bound;
    img_ = img;
    p_ = &p;
    y_ = y;
    W_ = img.width();
    H_ = img.height();
    w_ = p.half_width;
    S_ = p.max_shift;
    npairs_ = p.max_vertical >= 2 ? 3 : 1;
    resample_ = p.test == CombingTest::Resample;
    sat_ = p.saturation > 0 ? p.saturation : static_cast<int>(std::numeric_limits<T>::max());
    const int sc = std::max(S_, 1);
    cbase_ = x0 - w_ - sc;
    cend_ = x1 + w_ + sc - 1;
    pbase_ = x0 - w_;
    pend_ = x1 + w_;
    for (unsigned& l : cells_level_) l = 0;
    pattern_ready_ = 0;
  }

  /// is_combing() of pixel (x, y_), x0 <= x <= x1.
  [[nodiscard]] bool test(int x, CombingHint* hint = nullptr) noexcept {
    // A pixel that its own row explains without motion is not lit itself (the filter's 5x5
    // support spreads a marker's response a little beyond its light).
    if (own_row(x)) return true;
    // Neighbouring combing pixels share their motion: the last match is tried first.
    if (hint != nullptr && hint->valid && hint->pair >= 0 && hint->pair < npairs_ && hint->dx >= -S_ &&
        hint->dx < S_ && combo(x, hint->pair, hint->dx))
      return true;
    // Small motions first: shifts -1, 0, -2, 1, ... (the cell [dx, dx+1] covers the real shifts
    // dx .. dx+1), the pair (y-1, y+1) before the outer ones. The centre pixel's bounds are the
    // same for every motion: combo()'s first test (the centre cell, which rejects almost every
    // motion for a real marker) is done here inline, and combo() (which repeats it) is called
    // only for the motions it passes.
    need_pattern(1);
    const detail::TolBound centre = bound(1, x);
    int sets[3];
    for (int k = 0; k < npairs_; ++k) {
      const int o = k == 0 ? -1 : (k == 1 ? -3 : 1);
      sets[k] = y_ + o < 0 || y_ + o + 2 >= H_ ? -1 : (o + 5) / 2;  // -1: combo() returns false
      if (sets[k] >= 0) need_cells(sets[k], true);
    }
    for (int step = 0; step < 2 * S_; ++step) {
      const int dx = (step & 1) == 0 ? -1 - step / 2 : step / 2;
      const int xc = x + dx;
      const bool centre_inside = xc >= 0 && xc + 1 < W_;
      for (int k = 0; k < npairs_; ++k) {
        const int s = sets[k];
        if (s < 0) continue;
        if (centre_inside && !(static_cast<int>(cmax_[s][xc - cbase_]) >= centre.hmin &&
                               static_cast<int>(cmin_[s][xc - cbase_]) <= centre.lmax))
          continue;
        if (combo(x, k, dx)) {
          if (hint != nullptr) *hint = CombingHint{k, dx, true};
          return true;
        }
      }
    }
    return false;
  }

 private:
  static constexpr int kCells = kMaxColumns + 2 * kMaxHalfWidth + 2 * kMaxShift;
  static constexpr int kPattern = kMaxColumns + 2 * kMaxHalfWidth;

  // Cell sets s = 0..4: the other-field line pairs (y + 2s - 5, y + 2s - 3); pattern rows
  // t = 0..2: y + 2t - 2.
  // Fills the cells of set s: those of the own-row tests (shifts -1, 0) or all (`all`).
  void need_cells(int s, bool all) noexcept {
    const unsigned level = all ? 2U : 1U;
    if (cells_level_[s] >= level) return;
    cells_level_[s] = level;
    const T* r0 = img_.row(y_ + 2 * s - 5);
    const T* r1 = img_.row(y_ + 2 * s - 3);
    const int sc = std::max(S_, 1);
    const int lo = std::max(all ? cbase_ : cbase_ + sc - 1, 0),
              hi = std::min(all ? cend_ : cend_ - sc + 1, W_ - 2);
    T* mn = cmin_[s] + (lo - cbase_);
    T* mx = cmax_[s] + (lo - cbase_);
    for (int j = 0; j <= hi - lo; ++j) {
      const T a0 = r0[lo + j], a1 = r0[lo + j + 1], c0 = r1[lo + j], c1 = r1[lo + j + 1];
      const T l0 = a0 < a1 ? a0 : a1, l1 = c0 < c1 ? c0 : c1;
      const T h0 = a0 < a1 ? a1 : a0, h1 = c0 < c1 ? c1 : c0;
      mn[j] = l0 < l1 ? l0 : l1;
      mx[j] = h0 < h1 ? h1 : h0;
    }
  }
  void need_pattern(int t) noexcept {
    TROCAR_COMBING_NO_FP_CONTRACT
    if ((pattern_ready_ >> t & 1U) != 0) return;
    pattern_ready_ |= 1U << t;
    const T* a = img_.row(y_ + 2 * t - 2);
    if constexpr (std::is_same_v<T, std::uint8_t>) {
      if (lut_ != nullptr) {
        prow_[t] = a;  // inside() looks the bounds up
        return;
      }
    }
    const int lo = std::max(pbase_, 0), hi = std::min(pend_, W_ - 1);
    const int vmax = static_cast<int>(std::numeric_limits<T>::max());
    detail::TolBound* out = bound_[t] + (lo - pbase_);
    const double T0 = p_->tolerance, R = p_->relative_tolerance;
    if (T0 >= 0.0 && R >= 0.0 && T0 + R * vmax < 1e9) {
      // tol_bound()'s first case without branches (0 <= tol < 1e9 for every pixel value); the
      // columns whose tol lies within 1e-6 of an integer are redone through tol_bound().
      bool redo = false;
      for (int j = 0; j <= hi - lo; ++j) {
        const int av = a[lo + j];
        const double tol = T0 + R * static_cast<double>(av);
        const int f = static_cast<int>(tol);
        const double frac = tol - f;
        redo = redo || !(frac > 1e-6 && frac < 1.0 - 1e-6);
        out[j] = detail::TolBound{std::clamp(av - f, 0, vmax + 1), std::clamp(av + f, -1, vmax)};
      }
      if (!redo) return;
    }
    for (int j = 0; j <= hi - lo; ++j) out[j] = detail::tol_bound(a[lo + j], *p_, vmax);
  }
  // The envelope test of pattern pixel xp of pattern row t against cell xb of set s.
  [[nodiscard]] const detail::TolBound& bound(int t, int xp) const noexcept {
    if constexpr (std::is_same_v<T, std::uint8_t>) {
      if (lut_ != nullptr) return lut_[prow_[t][xp]];
    }
    return bound_[t][xp - pbase_];
  }
  [[nodiscard]] bool inside(int s, int xb, int t, int xp) const noexcept {
    const detail::TolBound& b = bound(t, xp);
    return static_cast<int>(cmax_[s][xb - cbase_]) >= b.hmin &&
           static_cast<int>(cmin_[s][xb - cbase_]) <= b.lmax;
  }

  // The own-row tests: line pair (y-1, y+1), shifts -1 and 0, the pixel's row only (the test
  // that decides most pixels).
  [[nodiscard]] bool own_row(int x) noexcept {
    if (y_ < 1 || y_ + 1 >= H_) return false;
    need_cells(2, false);
    need_pattern(1);
    const int i0 = std::max(-w_, -x), i1 = std::min(w_, W_ - 1 - x);
    const T* a = img_.row(y_);
    const T* b0 = img_.row(y_ - 1);
    const T* b1 = img_.row(y_ + 1);
    for (int dx = -1; dx <= 0; ++dx) {
      const int xc = x + dx;
      if (xc >= 0 && xc + 1 < W_ && !inside(2, xc, 1, x)) continue;
      const int vlo = std::max(i0, -xc), vhi = std::min(i1, W_ - 2 - xc);
      for (int side = 0; side < 2; ++side) {
        const int ja = std::max(side == 0 ? i0 : 0, vlo), jb = std::min(side == 0 ? 0 : i1, vhi);
        if (p_->min_compared > 0 && std::max(0, jb - ja + 1) < p_->min_compared) continue;
        bool match = true;
        for (int i = ja; i <= jb && match; ++i) match = i == 0 || inside(2, xc + i, 1, x + i);
        if (match && resample_) match = detail::resample_fits_exact<T>(a, b0, b1, x, ja, jb, dx, sat_, *p_);
        if (match) return true;
      }
    }
    return false;
  }

  // Does the motion (line pair k, shift dx) explain pixel x (its row and the rows y +- 2)?
  [[nodiscard]] bool combo(int x, int k, int dx) noexcept {
    const int o = k == 0 ? -1 : (k == 1 ? -3 : 1);  // the pair is rows y + o, y + o + 2
    if (y_ + o < 0 || y_ + o + 2 >= H_) return false;
    const int s0 = (o + 5) / 2;
    need_cells(s0, true);
    need_pattern(1);
    // The centre pixel first: it rejects almost every (pair, shift) for a real marker.
    const int xc = x + dx;
    if (xc >= 0 && xc + 1 < W_ && !inside(s0, xc, 1, x)) return false;
    const int i0 = std::max(-w_, -x), i1 = std::min(w_, W_ - 1 - x);
    // Pattern columns whose cells lie inside the image.
    const int vlo = std::max(i0, -xc), vhi = std::min(i1, W_ - 2 - xc);
    static constexpr int kRows[3] = {0, -2, 2};
    const int nrows = resample_ ? 3 : 1;
    // Two one-sided patterns, [x-w, x] and [x, x+w]: a combing pixel beside a marker has one
    // side free of the marker's light, while a marker pixel's own (lit) value is in both.
    // Resample also asks the same motion to explain the field's lines y-2 and y+2.
    for (int side = 0; side < 2; ++side) {
      const int ja = std::max(side == 0 ? i0 : 0, vlo), jb = std::min(side == 0 ? 0 : i1, vhi);
      if (p_->min_compared > 0 && std::max(0, jb - ja + 1) < p_->min_compared) continue;
      bool match = true;
      for (int q = 0; q < nrows && match; ++q) {
        const int r = kRows[q];
        if (y_ + o + r < 0 || y_ + o + 2 + r >= H_ || y_ + r < 0 || y_ + r >= H_) continue;
        const int s = s0 + r / 2, t = 1 + r / 2;
        need_cells(s, true);
        need_pattern(t);
        for (int i = ja; i <= jb && match; ++i) {
          if (i == 0 && r == 0) continue;
          match = inside(s, x + i + dx, t, x + i);
        }
      }
      for (int q = 0; q < nrows && match && resample_; ++q) {
        const int r = kRows[q];
        if (y_ + o + r < 0 || y_ + o + 2 + r >= H_ || y_ + r < 0 || y_ + r >= H_) continue;
        match = detail::resample_fits_exact<T>(img_.row(y_ + r), img_.row(y_ + o + r),
                                               img_.row(y_ + o + 2 + r), x, ja, jb, dx, sat_, *p_);
      }
      if (match) return true;
    }
    return false;
  }

  ImageView<const T> img_{};
  const CombingParams* p_{nullptr};
  int y_{0}, W_{0}, H_{0}, w_{0}, S_{0}, npairs_{1}, sat_{0};
  bool resample_{true};
  int cbase_{0}, cend_{0}, pbase_{0}, pend_{0};
  unsigned cells_level_[5]{};
  unsigned pattern_ready_{0};
  T cmin_[5][kCells];
  T cmax_[5][kCells];
  detail::TolBound bound_[3][kPattern];
  const detail::TolBound* lut_{nullptr};  // 8-bit: the bounds of every pixel value (TolTable)
  const T* prow_[3]{};                    // with lut_: the pattern rows y - 2, y, y + 2
};

/// True when the detected pixel (x, y) is explained by motion of the other field (drop it).
/// Cost: O(max_shift * half_width) per call with early exits; only detected pixels are tested.
/// A pure function of the image and the parameters (`hint` changes only the speed). The
/// detector tests a row's candidates through one CombingRow (same decisions, shared work).
template <class P>
[[nodiscard]] bool is_combing(ImageView<const P> img, int x, int y, const CombingParams& p,
                              CombingHint* hint = nullptr) noexcept {
  if (p.test == CombingTest::Off) return false;
  using T = std::remove_const_t<P>;
  if (!CombingRow<T>::supports(p)) return detail::is_combing_generic<P>(img, x, y, p, hint);
  CombingRow<T> row;
  row.start(img, y, x, x, p);
  return row.test(x, hint);
}

/// The window rejection of is_combing() (Envelope, Resample) for a run of candidates [xa, xb]
/// on row y: rej[x - xa] = 1 where the pixel is brighter or darker, by more than its tolerance,
/// than every pixel of the other-field lines (y +- 1, and y +- 3 when max_vertical >= 2) within
/// max(max_shift, 1) columns. is_combing() returns false for such a pixel: each match it tries (own-row
/// zero-motion tests, the hint, the search) first requires the centre pixel inside the envelope
/// of a 2x2 cell of those lines and columns. Only pixels at least max_shift + half_width from the
/// side borders (where is_combing() applies the same rejection) are decided here; the others get
/// 0 and are asked. The run is cut into segments of 16 pixels and each segment tested against
/// the max/min over its pixels' windows together (a superset of each pixel's window: a pixel it
/// rejects, its own window rejects; a few it does not reject are asked instead). 8-bit: through
/// `table` when it holds p's tolerance.
template <class Pixel>
void combing_window(ImageView<const Pixel> frame, const CombingParams& p, int y, int xa, int xb,
                    std::uint8_t* rej, const detail::TolTable& table) noexcept {
  const int W = frame.width(), H = frame.height();
  // Columns x - S .. x + S: the cells the search tries (shifts -max_shift .. max_shift - 1) and
  // those of the own-row zero-motion tests (x - 1 .. x + 1), so S >= 1 even for max_shift 0.
  const int S = std::max(p.max_shift, 1), w = p.half_width;
  std::fill(rej, rej + (xb - xa + 1), std::uint8_t{0});
  const int lo_x = std::max(xa, S + w), hi_x = std::min(xb, W - S - w - 2);
  if (lo_x > hi_x) return;
  const Pixel* rows[4];
  int nr = 0;
  for (int yy : {y - 3, y - 1, y + 1, y + 3}) {
    if (yy < 0 || yy >= H || (p.max_vertical < 2 && (yy == y - 3 || yy == y + 3))) continue;
    rows[nr++] = frame.row(yy);
  }
  if (nr == 0) return;
  constexpr int kSeg = 16;
  const Pixel* a = frame.row(y);
  for (int s0 = lo_x; s0 <= hi_x; s0 += kSeg) {
    const int s1 = std::min(hi_x, s0 + kSeg - 1);
    int hi = 0, lo = 0;
    detail::window_max_min<Pixel>(rows, nr, s0 - S, s1 + S, hi, lo);
    if constexpr (sizeof(Pixel) == 1) {
      if (table.matches(p)) {
        // The same test through the tolerance bounds (detail::tol_bound): hi, lo are pixel values.
        for (int x = s0; x <= s1; ++x) {
          const detail::TolBound& b = table.bound[a[x]];
          rej[x - xa] = (hi < b.hmin || lo > b.lmax) ? 1 : 0;
        }
        continue;
      }
    }
    for (int x = s0; x <= s1; ++x) {
      const int av0 = a[x];
      const double tol0 = p.tolerance + p.relative_tolerance * static_cast<double>(av0);
      rej[x - xa] = (av0 > hi + tol0 || av0 < lo - tol0) ? 1 : 0;
    }
  }
}

}  // namespace trocar::vision
