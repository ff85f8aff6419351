// The 5x5 vertical high-pass "blink" filter of Krupa 2003 §III (Fig. 3), its definition: taps,
// gains, accumulator type, border rule, input checks and a slow reference response.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <type_traits>

#include "trocar/core/image.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar::vision {

/// A pixel type the blink filter accepts.
template <class P>
concept BlinkPixel =
    std::same_as<std::remove_const_t<P>, std::uint8_t> || std::same_as<std::remove_const_t<P>, std::uint16_t>;

/// Vertical taps (rows y-2 .. y+2). Sum 0, first moment 0, second moment 0: a fourth difference.
inline constexpr std::array<int, 5> kBlinkVertical{1, -4, 6, -4, 1};
/// Horizontal taps (columns x-2 .. x+2): binomial smoothing, sum 16.
inline constexpr std::array<int, 5> kBlinkHorizontal{1, 4, 6, 4, 1};
/// Response at a lit row of a wide flat marker of amplitude 1 (lit rows +1, dark rows 0): 8 * 16.
inline constexpr int kBlinkLitGain = 128;
/// Response to a full-amplitude alternation (+1, -1, +1, ...): 16 * 16, the filter's maximum gain.
inline constexpr int kBlinkNyquistGain = 256;
/// Standard deviation of the response to white pixel noise of unit standard deviation:
/// sqrt(sum of squared taps) = sqrt(70) * sqrt(70).
inline constexpr double kBlinkNoiseGain = 70.0;

/// Accumulator of the filter: int16 suffices for 8-bit pixels (|R| <= 8*255*16 = 32640), int32 for 16-bit.
template <class P>
using BlinkAcc = std::conditional_t<sizeof(std::remove_const_t<P>) == 1, std::int16_t, std::int32_t>;

/// Largest possible |response| for the pixel type.
template <class P>
inline constexpr std::int64_t kBlinkMaxResponse =
    std::int64_t{8} * 16 * static_cast<std::int64_t>(std::numeric_limits<std::remove_const_t<P>>::max());

/// Reflect-101 index (…2 1 | 0 1 2 … n-1 | n-2 …); valid for -n < i < 2n-1 and n >= 2.
[[nodiscard]] constexpr int reflect101(int i, int n) noexcept {
  if (i < 0) return -i;
  if (i >= n) return 2 * n - 2 - i;
  return i;
}

/// Checks that a frame can be filtered: non-empty, at least 8x8, an even number of rows (two
/// complete fields), a stride not smaller than a row and a whole number of pixels.
template <class P>
[[nodiscard]] Status check_frame(ImageView<const P> img) noexcept {
  if (img.empty() || img.data() == nullptr) return fail(Errc::kEmptyInput, "blink filter: empty image");
  if (img.stride_bytes() < static_cast<std::ptrdiff_t>(img.width()) * static_cast<std::ptrdiff_t>(sizeof(P)))
    return fail(Errc::kInvalidArgument, "blink filter: stride smaller than a row");
  if (img.stride_bytes() % static_cast<std::ptrdiff_t>(sizeof(P)) != 0)
    return fail(Errc::kInvalidArgument, "blink filter: stride not a multiple of the pixel size");
  if (img.width() < 8 || img.height() < 8)
    return fail(Errc::kInvalidArgument, "blink filter: image smaller than 8x8");
  if (img.height() % 2 != 0)
    return fail(Errc::kInvalidArgument,
                "blink filter: odd number of rows (an interlaced frame has two whole fields)");
  return ok();
}

/// Reference implementation: the response at one pixel, borders reflected (reflect-101, which
/// keeps a row in its own field). Slow; for tests and for sparse evaluation.
template <class P>
[[nodiscard]] std::int32_t blink_response_at(ImageView<const P> img, int x, int y) noexcept {
  std::int32_t r = 0;
  for (int j = 0; j < 5; ++j) {
    const auto* row = img.row(reflect101(y + j - 2, img.height()));
    std::int32_t h = 0;
    for (int i = 0; i < 5; ++i)
      h += kBlinkHorizontal[i] * static_cast<std::int32_t>(row[reflect101(x + i - 2, img.width())]);
    r += kBlinkVertical[j] * h;
  }
  return r;
}

/// Receives the pixels whose response exceeds their field's threshold, in raster order.
/// `push` returns false when the sink is full (the scan then stops recording).
template <class S>
concept BlinkSink = requires(S s, int x, int y, std::int32_t r) {
  { s.push(x, y, r) } -> std::same_as<bool>;
};

/// Row workspace of the filter: two accumulator rows of the widest region (allocated once).
template <class P>
struct BlinkRowBuffers {
  using A = BlinkAcc<P>;
  std::span<A> vertical;  ///< at least width + 4 + 32
  std::span<A> response;  ///< at least width + 32
};

/// Demodulated amplitude of row y at column x: the row minus the mean of the other field's rows
/// y - 1 and y + 1 (positive where the row's field is lit).
template <class Pixel>
[[nodiscard]] double demodulated(ImageView<const Pixel> frame, int x, int y) noexcept {
  return static_cast<double>(frame.row(y)[x]) -
         0.5 * (static_cast<double>(frame.row(y - 1)[x]) + static_cast<double>(frame.row(y + 1)[x]));
}

}  // namespace trocar::vision
