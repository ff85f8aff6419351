// The blink filter of Krupa 2003 §III (Fig. 3) over a frame: thresholded scan of a region, the
// screening bound that rules out 32-px blocks, and the whole response image.
#pragma once

#include <cstdint>
#include <limits>
#include <type_traits>

#include "trocar/core/image.hpp"
#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/blink_taps.hpp"
#include "trocar/vision/detail/avx2_dispatch.hpp"
#include "trocar/vision/detail/blink_avx2.hpp"
#include "trocar/vision/detail/blink_kernels.hpp"

namespace trocar::vision {

/// Filters the rows of `region` (frame coordinates, inside `img`) and hands every pixel whose
/// response exceeds its field's threshold (`thr_even` for even rows, `thr_odd` for odd rows, both
/// >= 1) to `sink`, in raster order. Only positive responses are reported: a marker lit in a field
/// shows up on that field's rows. Returns false when the sink refused a pixel (it was full).
/// `buf` must hold region.width + 36 accumulators in each row. Unchecked; the detector validates.
template <BlinkPixel P, BlinkSink Sink>
bool blink_scan(ImageView<const P> img, Rect region, std::int32_t thr_even, std::int32_t thr_odd,
                BlinkRowBuffers<P> buf, Sink& sink) noexcept {
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if (detail::cpu_has_avx2())
    return detail::blink_rows_avx2<P, Sink>(img, region, thr_even, thr_odd, buf, sink);
#endif
  return detail::blink_rows_generic<P, Sink>(img, region, thr_even, thr_odd, buf, sink);
}

/// Screening level of blink_screen_rows() for a response threshold `thr`: with v = floor(thr / 16)
/// (R > thr needs a vertical response V > v, i.e. V >= v + 1, see blink_screen_rows()) and
/// V / 8 <= a3 - mc + 1/2 (detail::screen_taps()), such a column has the integer a3 - mc >=
/// (v + 1) / 8 - 1/2, so >= ceil((v - 3) / 8): the level. At least 0, at most the pixel type's maximum.
template <BlinkPixel P>
[[nodiscard]] constexpr std::int32_t blink_screen_level(std::int32_t thr) noexcept {
  const std::int32_t v = thr < 0 ? 0 : thr / 16;
  const std::int32_t t = v <= 3 ? 0 : (v - 3 + 7) / 8;
  const std::int32_t top = static_cast<std::int32_t>(std::numeric_limits<std::remove_const_t<P>>::max());
  return t < top ? t : top;
}

/// Screening bound of the filter on the rows y and y + 1 (y + 1 < height), far cheaper than the
/// filter: sets bit b of `marks0` (row y) and `marks1` (row y + 1) (words of 64 bits,
/// ceil(ceil(width / 32) / 64) of each, all written) for every 32-column block b of the columns
/// [x0, x0 + width) that may hold a pixel whose response exceeds the row's threshold (`thr0`,
/// `thr1`), and never leaves such a block unmarked. Why: the horizontal taps are positive and sum
/// to 16, so R(x) > thr needs V(x') > thr / 16 at some x' in [x-2, x+2], V the vertical response;
/// the test (detail::screen_taps) bounds V / 8 from above with averages in the pixel type against
/// blink_screen_level(thr). The two rows share five of their six input rows. Noise and
/// horizontal texture mark some blocks (the bound ignores the horizontal smoothing): filter the
/// marked blocks exactly (blink_scan) to get the candidates. Unchecked (the frame must have passed
/// check_frame; the columns lie inside it).
template <BlinkPixel P>
void blink_screen_rows(ImageView<const P> img, int y, int x0, int width, std::int32_t thr0, std::int32_t thr1,
                       std::uint64_t* marks0, std::uint64_t* marks1) noexcept {
  using Q = std::remove_const_t<P>;
  const Q l0 = static_cast<Q>(blink_screen_level<Q>(thr0));
  const Q l1 = static_cast<Q>(blink_screen_level<Q>(thr1));
  const std::int32_t v0 = thr0 < 0 ? 0 : thr0 / 16, v1 = thr1 < 0 ? 0 : thr1 / 16;
  bool done = false;
#ifdef TROCAR_BLINK_AVX2_DISPATCH
  if (detail::cpu_has_avx2()) {
    detail::screen_pair_avx2<Q>(ImageView<const Q>(img), y, x0, width, l0, l1, v0, v1, marks0, marks1);
    done = true;
  }
#endif
  if (!done)
    detail::screen_pair_generic<Q>(ImageView<const Q>(img), y, x0, width, l0, l1, v0, v1, marks0, marks1);
  // A negative threshold lets R > thr hold with every V <= 0: the bound says nothing, mark all.
  const auto mark_all = [&](std::uint64_t* m) noexcept {
    const int nb = (width + 31) / 32;
    for (int w = 0; 64 * w < nb; ++w) {
      const int bits = nb - 64 * w < 64 ? nb - 64 * w : 64;
      m[w] = bits == 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << bits) - 1;
    }
  };
  if (thr0 < 0) mark_all(marks0);
  if (thr1 < 0) mark_all(marks1);
}

/// The whole response image (for inspection, tests and display); `out` has the frame's size.
/// Allocation-free; `buf` as for blink_scan() with the frame's width.
template <BlinkPixel P>
Status blink_filter(ImageView<const P> img, ImageView<std::int32_t> out, BlinkRowBuffers<P> buf) noexcept {
  TROCAR_TRY(check_frame(img));
  if (out.width() != img.width() || out.height() != img.height())
    return fail(Errc::kInvalidArgument, "blink_filter: output size differs from the input");
  if (static_cast<int>(buf.vertical.size()) < img.width() + 36 ||
      static_cast<int>(buf.response.size()) < img.width() + 36)
    return fail(Errc::kInvalidArgument, "blink_filter: row buffers too small");
  for (int y = 0; y < img.height(); ++y) {
    struct RowSink {
      bool push(int, int, std::int32_t) noexcept { return true; }
    } none;
    // A threshold above any response: the scan only fills the response row.
    const std::int32_t never = static_cast<std::int32_t>(std::numeric_limits<BlinkAcc<P>>::max());
    detail::blink_rows_generic<P, RowSink>(img, Rect{0, y, img.width(), 1}, never, never, buf, none);
    std::int32_t* o = out.row(y);
    for (int x = 0; x < img.width(); ++x)
      o[x] = static_cast<std::int32_t>(buf.response[static_cast<std::size_t>(x)]);
  }
  return ok();
}

}  // namespace trocar::vision
