// Robust noise level of the blink filter's response per field (1.4826 median |R|, Krupa 2003 §III:
// the automatic threshold's sigma), from sampled rows, without allocation.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <limits>
#include <span>
#include <type_traits>

#include "trocar/core/image.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/blink_scan.hpp"
#include "trocar/vision/blink_taps.hpp"
#include "trocar/vision/detail/avx2_dispatch.hpp"
#include "trocar/vision/detail/noise_avx2.hpp"
#include "trocar/vision/detail/noise_kernels.hpp"

namespace trocar::vision {

namespace detail {

/// The input checks of both noise-estimate paths.
template <BlinkPixel P>
[[nodiscard]] Status check_noise_inputs(ImageView<const P> img, int rows, BlinkRowBuffers<P> buf,
                                        int column_step) noexcept {
  TROCAR_TRY(check_frame(img));
  if (rows < 1) return fail(Errc::kInvalidArgument, "estimate_response_noise: rows must be >= 1");
  if (column_step < 1)
    return fail(Errc::kInvalidArgument, "estimate_response_noise: column_step must be >= 1");
  if (static_cast<int>(buf.vertical.size()) < img.width() + 36 ||
      static_cast<int>(buf.response.size()) < img.width() + 36)
    return fail(Errc::kInvalidArgument, "estimate_response_noise: row buffers too small");
  return ok();
}

/// The histogram path of estimate_response_noise(): the sampled |R| / Q counted into a
/// fixed histogram of 2048 bins, the rows filtered again for each coarser bin width. Used when no
/// sample workspace is given (or it is too small); the reference the sample path is tested against.
template <BlinkPixel P>
[[nodiscard]] Result<double> estimate_response_noise_histogram(ImageView<const P> img, Field field, int rows,
                                                               BlinkRowBuffers<P> buf,
                                                               int column_step = 2) noexcept {
  TROCAR_TRY(detail::check_noise_inputs<P>(img, rows, buf, column_step));
  constexpr int kBins = 2048;
  std::array<std::uint32_t, kBins> hist;
  const int field_rows = img.height() / 2;
  const int nrows = std::min(rows, field_rows);
  struct NoSink {
    bool push(int, int, std::int32_t) noexcept { return true; }
  } none;
  const std::int32_t never = static_cast<std::int32_t>(std::numeric_limits<BlinkAcc<P>>::max());
  // 1.4826 * the median of |R| from a histogram of bin width Q; NaN when the median lies in the
  // last bin (|R| beyond the histogram's range: a coarser bin is needed).
  const auto robust_sigma = [&]<std::uint32_t Q>(std::integral_constant<std::uint32_t, Q>) noexcept {
    hist.fill(0);
    std::uint32_t total = 0;
    for (int k = 0; k < nrows; ++k) {
      const int y = noise_sample_row(k, nrows, field_rows, field);
      blink_scan<P>(img, Rect{0, y, img.width(), 1}, never, never, buf, none);
      total += detail::histogram_abs<BlinkAcc<P>, Q>(buf.response.data(), 2, img.width() - 2, column_step,
                                                     hist.data(), kBins);
    }
    if (total == 0) return -1.0;
    const std::uint32_t half = (total + 1) / 2;
    std::uint32_t acc = 0;
    int bin = 0;
    double frac = 0.5;
    for (; bin < kBins; ++bin) {
      if (acc + hist[static_cast<std::size_t>(bin)] >= half) {
        frac = (static_cast<double>(half - acc) - 0.5) /
               static_cast<double>(hist[static_cast<std::size_t>(bin)]);
        break;
      }
      acc += hist[static_cast<std::size_t>(bin)];
    }
    if (bin >= kBins - 1) return std::numeric_limits<double>::quiet_NaN();
    return 1.4826 * (static_cast<double>(bin) + std::clamp(frac, 0.0, 1.0)) * static_cast<double>(Q);
  };
  // The rows are histogrammed again with coarser bins while the median lies beyond the histogram.
  const double sigma = over_bin_widths<P>(robust_sigma);
  if (sigma < 0.0) return fail(Errc::kInsufficientData, "estimate_response_noise: no samples");
  if (std::isnan(sigma)) return fail(Errc::kOutOfRange, "estimate_response_noise: response beyond range");
  return sigma;
}

template <class P>
int noise_row(ImageView<const P> img, int y, BlinkRowBuffers<P> buf, int step, BlinkAcc<P>* out) noexcept {
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if (cpu_has_avx2()) {
    if constexpr (std::is_same_v<std::remove_const_t<P>, std::uint8_t>)
      if (step == 4) return noise_row_step4_avx2(ImageView<const std::uint8_t>(img), y, out);
    return noise_row_avx2<P>(img, y, buf, step, out);
  }
#endif
  return noise_row_generic<P>(img, y, buf, step, out);
}
template <class A>
std::uint32_t count_below(const A* s, std::uint32_t n, A t) noexcept {
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if (cpu_has_avx2()) return count_below_avx2<A>(s, n, t);
#endif
  return count_below_generic<A>(s, n, t);
}

/// estimate_response_noise() from the sampled |R| s[0, total): the median bin's search.
template <BlinkPixel P>
[[nodiscard]] Result<double> noise_from_samples(const BlinkAcc<P>* s, std::uint32_t total,
                                                int* bin_hint) noexcept {
  using A = BlinkAcc<P>;
  if (total == 0) return fail(Errc::kInsufficientData, "estimate_response_noise: no samples");
  constexpr int kBins = 2048;
  // The histogram's median bin with bins min(|R| / Q, kBins - 1): the first bin b whose count
  // below b + 1, C(b + 1) = #{|R| < (b + 1) Q} (b + 1 < kBins), reaches half. NaN when it is the
  // last bin (a coarser bin is needed).
  bool finest = true;  // the first call: the bin width bin_hint refers to
  const auto robust_sigma = [&]<std::uint32_t Q>(std::integral_constant<std::uint32_t, Q>) noexcept {
    const std::uint32_t half = (total + 1) / 2;
    int lo = 0, hi = kBins - 1;               // the bin lies in [lo, hi]
    std::uint32_t c_lo = 0, c_hi = total;     // C(lo), C(hi + 1)
    const auto count = [&](int b) noexcept {  // C(b), 0 < b <= kBins - 1
      return count_below<A>(s, total, static_cast<A>(static_cast<std::uint32_t>(b) * Q));
    };
    const bool hinted = finest && bin_hint != nullptr && *bin_hint >= 0 && *bin_hint < kBins - 1;
    if (hinted) {
      // The bin is >= h exactly when C(h) < half. Gallop from h in that direction, keeping the
      // invariant (c_lo = C(lo), c_hi = C(hi + 1)); the bisection below finishes.
      const int h = *bin_hint;
      const std::uint32_t c = h == 0 ? 0u : count(h);
      if (c < half) {
        lo = h;
        c_lo = c;
        for (int step = 1; lo < hi; step *= 2) {
          const int t = std::min(h + step, kBins - 1);
          const std::uint32_t ct = count(t);
          if (ct >= half) {
            hi = t - 1;
            c_hi = ct;
            break;
          }
          lo = t;
          c_lo = ct;
        }
      } else {
        hi = h - 1;
        c_hi = c;
        for (int step = 1; lo < hi; step *= 2) {
          const int t = std::max(h - step, 1);
          const std::uint32_t ct = count(t);
          if (ct < half) {
            lo = t;
            c_lo = ct;
            break;
          }
          hi = t - 1;
          c_hi = ct;
        }
      }
    }
    while (lo < hi) {
      const int mid = (lo + hi) / 2;
      const std::uint32_t c = count(mid + 1);
      if (c >= half) {
        hi = mid;
        c_hi = c;
      } else {
        lo = mid + 1;
        c_lo = c;
      }
    }
    if (finest && bin_hint != nullptr) *bin_hint = lo < kBins - 1 ? lo : -1;
    finest = false;
    if (lo >= kBins - 1) return std::numeric_limits<double>::quiet_NaN();
    const double frac = (static_cast<double>(half - c_lo) - 0.5) / static_cast<double>(c_hi - c_lo);
    return 1.4826 * (static_cast<double>(lo) + std::clamp(frac, 0.0, 1.0)) * static_cast<double>(Q);
  };
  // Bin widths as in the histogram path; (kBins - 1) Q fits A (8 bits: 2047 * 16 = 32752).
  const double sigma = over_bin_widths<P>(robust_sigma);
  if (std::isnan(sigma)) return fail(Errc::kOutOfRange, "estimate_response_noise: response beyond range");
  return sigma;
}

}  // namespace detail

/// Size of the sample workspace estimate_response_noise() needs for a frame `width` pixels wide,
/// `rows` rows per field and a column step `column_step` (>= 1): rows * the columns 2, 2 + step,
/// ... below width - 2.
[[nodiscard]] constexpr std::size_t estimate_response_noise_samples(int width, int rows,
                                                                    int column_step) noexcept {
  if (rows < 1 || column_step < 1) return 0;
  return static_cast<std::size_t>(rows) * static_cast<std::size_t>(detail::noise_columns(width, column_step));
}

/// Robust noise level of the response on one field: 1.4826 * median |R| over `rows` rows of the
/// field spread over the frame (every `column_step`-th column, from column 2), the median bin of
/// width Q interpolated linearly. Returns the standard deviation of the response (pixel noise
/// sigma * kBlinkNoiseGain for white noise). The estimate's relative standard error is about
/// 1.2 / sqrt(n) for n independent samples (responses two or more columns apart are nearly so).
///
/// With a workspace `samples` of at least estimate_response_noise_samples(width, min(rows,
/// height / 2), column_step) elements, the sampled |R| are stored once and the median bin b is
/// found by bisection on the counts below b Q (11 vectorised counting passes); the bin's count
/// below and its own count are those of a 2048-bin histogram, so the result is the same double as
/// without the workspace (then: a fixed histogram, rows filtered again for a coarser bin width).
/// No allocation either way.
///
/// `bin_hint` (optional, sample path only): where the search for the median bin of the finest bin
/// width starts, and on return that bin (-1 when it was not found there). With the last frame's
/// bin, which video noise keeps, the search takes 2 counting passes instead of 11; from a wrong
/// or out-of-range hint it gallops (at most twice as many passes). The result is the same double
/// with any hint or none: the hint only decides which counts are taken.
template <BlinkPixel P>
[[nodiscard]] Result<double> estimate_response_noise(ImageView<const P> img, Field field, int rows,
                                                     BlinkRowBuffers<P> buf, int column_step,
                                                     std::span<BlinkAcc<P>> samples,
                                                     int* bin_hint = nullptr) noexcept {
  TROCAR_TRY(detail::check_noise_inputs<P>(img, rows, buf, column_step));
  const int field_rows = img.height() / 2;
  const int nrows = std::min(rows, field_rows);
  if (samples.size() < estimate_response_noise_samples(img.width(), nrows, column_step) ||
      samples.size() > std::numeric_limits<std::uint32_t>::max())
    return detail::estimate_response_noise_histogram<P>(img, field, rows, buf, column_step);
  std::uint32_t total = 0;
  for (int k = 0; k < nrows; ++k) {
    total += static_cast<std::uint32_t>(
        detail::noise_row<P>(img, detail::noise_sample_row(k, nrows, field_rows, field), buf, column_step,
                             samples.data() + total));
  }
  return detail::noise_from_samples<P>(samples.data(), total, bin_hint);
}

/// estimate_response_noise() of both fields at once: index 0 the even field (workspace
/// `samples_even`, hint (*bin_hints)[0]), index 1 the odd one. The k-th sampled rows of the two
/// fields are neighbours (2 fr and 2 fr + 1) and share four of their five input rows: on 8-bit
/// frames at a column step of 4 (with AVX2) the two are filtered together and those rows' taps
/// are taken once; otherwise (also when the two workspaces overlap) this is two calls. The same
/// doubles, errors and hints as two calls of estimate_response_noise() with the same arguments.
template <BlinkPixel P>
[[nodiscard]] std::array<Result<double>, 2> estimate_response_noise_fields(
    ImageView<const P> img, int rows, BlinkRowBuffers<P> buf, int column_step,
    std::span<BlinkAcc<P>> samples_even, std::span<BlinkAcc<P>> samples_odd,
    std::array<int, 2>* bin_hints = nullptr) noexcept {
  int* const hint0 = bin_hints != nullptr ? bin_hints->data() : nullptr;
  int* const hint1 = bin_hints != nullptr ? bin_hints->data() + 1 : nullptr;
  bool joint = false;
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if constexpr (std::is_same_v<std::remove_const_t<P>, std::uint8_t>)
    joint = column_step == 4 && detail::cpu_has_avx2();
#endif
  const int nrows = std::min(rows, img.height() / 2);
  const std::size_t need = estimate_response_noise_samples(img.width(), nrows, column_step);
  constexpr std::size_t kMaxSamples = std::numeric_limits<std::uint32_t>::max();
  // std::less: a total order on pointers into unrelated arrays (the built-in < is unspecified there).
  const std::less<const BlinkAcc<P>*> before;
  const bool overlap = before(samples_even.data(), samples_odd.data() + samples_odd.size()) &&
                       before(samples_odd.data(), samples_even.data() + samples_even.size());
  if (!joint || !detail::check_noise_inputs<P>(img, rows, buf, column_step) || samples_even.size() < need ||
      samples_odd.size() < need || samples_even.size() > kMaxSamples || samples_odd.size() > kMaxSamples ||
      overlap)
    return {estimate_response_noise<P>(img, Field::Even, rows, buf, column_step, samples_even, hint0),
            estimate_response_noise<P>(img, Field::Odd, rows, buf, column_step, samples_odd, hint1)};
  std::uint32_t total = 0;
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if constexpr (std::is_same_v<std::remove_const_t<P>, std::uint8_t>) {
    const int field_rows = img.height() / 2;
    for (int k = 0; k < nrows; ++k) {
      // The even field's row y, the odd field's row y + 1 (< height: the height is even).
      const int y = detail::noise_sample_row(k, nrows, field_rows, Field::Even);
      total += static_cast<std::uint32_t>(detail::noise_rows_step4_pair_avx2(
          ImageView<const std::uint8_t>(img), y, samples_even.data() + total, samples_odd.data() + total));
    }
  }
#endif
  return {detail::noise_from_samples<P>(samples_even.data(), total, hint0),
          detail::noise_from_samples<P>(samples_odd.data(), total, hint1)};
}

/// estimate_response_noise() without a sample workspace (the histogram path).
template <BlinkPixel P>
[[nodiscard]] Result<double> estimate_response_noise(ImageView<const P> img, Field field, int rows,
                                                     BlinkRowBuffers<P> buf, int column_step = 2) noexcept {
  return detail::estimate_response_noise_histogram<P>(img, field, rows, buf, column_step);
}

}  // namespace trocar::vision
