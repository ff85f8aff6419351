// Portable loops of the blink response's robust noise estimate (vision/noise_estimate.hpp): the
// sampled |R| of a row, the counts below a bin edge; detail/noise_avx2.hpp has their AVX2 versions.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <type_traits>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/blink_taps.hpp"
#include "trocar/vision/detail/blink_kernels.hpp"

namespace trocar::vision::detail {

/// The noise estimate's bin widths Q, finest first: `robust_sigma(integral_constant<Q>)` (NaN when
/// the median lies beyond its 2048 bins) for Q = 2 (8 bits) or 16 (16 bits; white noise of 1 grey
/// level gives median |R| ~ 47), then coarser (8 bits: pixel noise above ~85 grey levels; 16 bits:
/// above ~700) up to bins that hold the type's whole response range (32640 / 16 and 8388480 / 8192
/// are below 2047 bins). Returns the first result that is not NaN, else NaN.
template <BlinkPixel P, class F>
[[gnu::always_inline]] inline double over_bin_widths(F& robust_sigma) noexcept {
  double sigma = 0.0;
  if constexpr (sizeof(P) == 1) {
    sigma = robust_sigma(std::integral_constant<std::uint32_t, 2>{});
    if (std::isnan(sigma)) sigma = robust_sigma(std::integral_constant<std::uint32_t, 16>{});
  } else {
    sigma = robust_sigma(std::integral_constant<std::uint32_t, 16>{});
    if (std::isnan(sigma)) sigma = robust_sigma(std::integral_constant<std::uint32_t, 512>{});
    if (std::isnan(sigma)) sigma = robust_sigma(std::integral_constant<std::uint32_t, 8192>{});
  }
  return sigma;
}

/// Adds |r[x]| / Q (clamped to the last of `bins` bins) to `hist` for x = begin, begin + step, ...
/// < end; returns the number of samples. Out of line: a small loop with its own registers.
template <class A, std::uint32_t Q>
[[gnu::noinline]] inline std::uint32_t histogram_abs(const A* __restrict r, int begin, int end, int step,
                                                     std::uint32_t* __restrict hist, int bins) noexcept {
  const auto last = static_cast<std::uint32_t>(bins - 1);
  std::uint32_t n = 0;
  for (int x = begin; x < end;) {
    // |R| <= kBlinkMaxResponse: the absolute value fits, and / Q of a non-negative value is a shift.
    const auto a = static_cast<std::uint32_t>(std::abs(static_cast<std::int32_t>(r[x]))) / Q;
    ++hist[a < last ? a : last];
    ++n;
    if (step >= end - x) break;  // x + step would reach end (or overflow for a huge step)
    x += step;
  }
  return n;
}

/// The k-th of the nrows rows of `field` the noise estimate samples (the histogram path's rows).
inline int noise_sample_row(int k, int nrows, int field_rows, Field field) noexcept {
  const int fr = static_cast<int>((static_cast<std::int64_t>(2 * k + 1) * field_rows) / (2 * nrows));
  return 2 * fr + first_row(field);
}

/// The noise estimate's sampled columns of a row `width` wide: x = 2, 2 + step, ... <= width - 3
/// (the filter's window inside the row). Their number.
[[nodiscard]] constexpr int noise_columns(int width, int step) noexcept {
  return width <= 4 ? 0 : (width - 5) / step + 1;
}

/// out[i] = |r[2 + i step]| for 2 + i step < width - 2 (step = S when S > 0); returns their number.
template <class A, int S>
[[gnu::always_inline]] inline int gather_abs(const A* __restrict r, int width, int step,
                                             A* __restrict out) noexcept {
  const int s = S > 0 ? S : step;
  const int n = noise_columns(width, s);
  // |R| <= kBlinkMaxResponse fits A.
  for (int i = 0; i < n; ++i) {
    const std::int32_t v = r[2 + s * i];
    out[i] = static_cast<A>(v < 0 ? -v : v);
  }
  return n;
}

/// |R(x)| of row y for x = 2, 2 + step, ... < width - 2 (the same taps and border reflection as
/// blink_scan() on the whole row) into out; returns their number. No thresholded block pass.
template <class P>
[[gnu::always_inline]] inline int noise_row_body(ImageView<const P> img, int y, BlinkRowBuffers<P> buf,
                                                 int step, BlinkAcc<P>* __restrict out) noexcept {
  using A = BlinkAcc<P>;
  const int W = img.width();
  const int H = img.height();
  A* v = buf.vertical.data();  // v[j] <-> column j - 2
  A* r = buf.response.data();  // r[j] <-> column j
  vertical_taps<P, A>(img.row(reflect101(y - 2, H)), img.row(reflect101(y - 1, H)), img.row(y),
                      img.row(reflect101(y + 1, H)), img.row(reflect101(y + 2, H)), v + 2, W);
  for (int j = 0; j < 2; ++j) v[j] = v[reflect101(j - 2, W) + 2];
  for (int j = W + 2; j < W + 4; ++j) v[j] = v[reflect101(j - 2, W) + 2];
  horizontal_taps<A>(v, r, W);
  // The detector's steps as constants: the strided gather then vectorises (packs).
  switch (step) {
    case 2:
      return gather_abs<A, 2>(r, W, 2, out);
    case 4:
      return gather_abs<A, 4>(r, W, 4, out);
    case 8:
      return gather_abs<A, 8>(r, W, 8, out);
    default:
      return gather_abs<A, 0>(r, W, step, out);
  }
}

/// The number of s[0, n) below t. Counted in blocks of 2^15 with counters of the element's width,
/// so that the loop vectorises without widening.
template <class A>
[[gnu::always_inline]] inline std::uint32_t count_below_body(const A* __restrict s, std::uint32_t n,
                                                             A t) noexcept {
  using C = std::conditional_t<sizeof(A) == 2, std::uint16_t, std::uint32_t>;
  // Blocks of up to 2^16 elements counted as two halves side by side: two independent vector
  // accumulators, each lane counting at most 2^15 / lanes.
  constexpr std::uint32_t kHalf = 1u << 15;
  std::uint32_t total = 0;
  for (std::uint32_t b = 0; b < n;) {
    const std::uint32_t len = std::min(n - b, 2 * kHalf);
    const std::uint32_t h = len / 2;
    const A* __restrict p = s + b;
    const A* __restrict q = s + b + h;
    C c0 = 0, c1 = 0;
    for (std::uint32_t i = 0; i < h; ++i) {
      c0 = static_cast<C>(c0 + (p[i] < t ? 1 : 0));
      c1 = static_cast<C>(c1 + (q[i] < t ? 1 : 0));
    }
    total += std::uint32_t{c0} + std::uint32_t{c1};
    if (len % 2 != 0) total += s[b + len - 1] < t ? 1u : 0u;
    b += len;
  }
  return total;
}

template <class P>
int noise_row_generic(ImageView<const P> img, int y, BlinkRowBuffers<P> buf, int step,
                      BlinkAcc<P>* out) noexcept {
  return noise_row_body<P>(img, y, buf, step, out);
}
template <class A>
std::uint32_t count_below_generic(const A* s, std::uint32_t n, A t) noexcept {
  return count_below_body<A>(s, n, t);
}

}  // namespace trocar::vision::detail
