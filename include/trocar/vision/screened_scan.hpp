// The blink filter's scan (Krupa 2003 §III, Fig. 3) on the screened path: a cheap bound on one row
// of each field in four rules out most 32-px blocks, and the other rows are filtered only near
// the blocks that held a candidate.
#pragma once

#include <algorithm>
#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/blink_scan.hpp"
#include "trocar/vision/blink_taps.hpp"
#include "trocar/vision/blob.hpp"

namespace trocar::vision {

/// Screening (config screen_rows), one pass over the region in steps of four rows. At the pair
/// p, p + 1 (p = 4k, the screened rows): the cheap bound blink_screen_rows() marks the 32-px
/// blocks that may hold a candidate, and the exact filter on those blocks finds the pair's
/// candidates (kept aside) and marks the blocks that hold one (the same marks as the exact filter
/// on the whole row). Then the rows p - 2, p - 1 (not screened) are filtered on the marks of their
/// field's rows y +- 2, dilated by two blocks (whole rows where y - 2 or y + 2 leaves the region),
/// and the pair's candidates follow: raster order, while the rows are still in cache, and no
/// screened row is filtered twice. Marks are bit sets, 64 blocks a word.
/// Columns of a screening block.
inline constexpr int kScreenBlock = 32;
/// Words of 64 block marks per row of a region `width` px wide.
[[nodiscard]] constexpr int screen_words(int width) noexcept {
  return ((width + kScreenBlock - 1) / kScreenBlock + 63) / 64;
}

/// Calls f(b, e) for each run [b, e) of set bits among the first nb bits of `bits`; stops when f returns
/// false.
template <class F>
bool for_each_run(const std::uint64_t* bits, int nb, F&& f) noexcept {
  const int nw = (nb + 63) / 64;
  int b = 0;
  while (b < nb) {
    int k = b >> 6;
    std::uint64_t w = bits[k] & (~std::uint64_t{0} << (b & 63));
    while (w == 0) {
      if (++k >= nw) return true;
      w = bits[k];
    }
    b = k * 64 + std::countr_zero(w);
    if (b >= nb) return true;
    w = ~bits[k] & (~std::uint64_t{0} << (b & 63));
    while (w == 0 && k + 1 < nw) w = ~bits[++k];
    const int e = std::min(nb, w == 0 ? nw * 64 : k * 64 + std::countr_zero(w));
    if (!f(b, e)) return false;
    b = e;
  }
  return true;
}

/// The candidates of blink_scan() over `region` (same pixels, same order) on the screened path
/// above. Workspace: `mask` (region.height + 3 rows of screen_words(region.width) words) and
/// `stage` (2 frame widths of pixels). Returns false when the sink refused a pixel.
template <class Pixel, class Sink>
bool screened_scan(ImageView<const Pixel> frame, const Rect& region, const std::array<std::int32_t, 2>& thr,
                   BlinkRowBuffers<Pixel> buf, std::uint64_t* mask_words, BlobPixel* stage,
                   Sink& sink) noexcept {
  const int nb = (region.width + kScreenBlock - 1) / kScreenBlock;
  const int nw = screen_words(region.width);
  std::uint64_t* mask = mask_words;  // region.height rows of nw words
  std::uint64_t* bound = mask + static_cast<std::size_t>(region.height) * nw;  // 2 rows
  std::uint64_t* act = bound + 2 * static_cast<std::size_t>(nw);               // 1 row
  const auto row_mask = [&](int y) noexcept { return mask + static_cast<std::size_t>(y - region.y) * nw; };
  const auto scan_blocks = [&](int y, int b, int e, auto& out) noexcept {
    const int x0 = region.x + b * kScreenBlock;
    const int x1 = std::min(region.right(), region.x + e * kScreenBlock);
    return blink_scan<Pixel>(frame, Rect{x0, y, x1 - x0, 1}, thr[0], thr[1], buf, out);
  };
  // The screened rows' exact pass: marks every block with a response above the threshold, and
  // keeps the candidates the detector's Sink would take (off the 2-pixel frame border). At most
  // one per column and row: 2 rows fit in stage.
  struct StageSink {
    std::uint64_t* m;
    int x0;
    BlobPixel* out;
    int n;
    int w, h;
    bool push(int x, int y, std::int32_t r) noexcept {
      const int b = (x - x0) / kScreenBlock;
      m[b >> 6] |= std::uint64_t{1} << (b & 63);
      if (x < 2 || y < 2 || x >= w - 2 || y >= h - 2) return true;
      out[n++] = BlobPixel{x, y, static_cast<float>(r)};
      return true;
    }
  };
  // A row that is not screened: on the dilated marks of y - 2 and y + 2, or whole.
  const auto other_row = [&](int y) noexcept {
    if (y - 2 < region.y || y + 2 >= region.bottom())
      return blink_scan<Pixel>(frame, Rect{region.x, y, region.width, 1}, thr[0], thr[1], buf, sink);
    const std::uint64_t* up = row_mask(y - 2);
    const std::uint64_t* dn = row_mask(y + 2);
    for (int k = 0; k < nw; ++k) {
      const std::uint64_t m = up[k] | dn[k];
      const std::uint64_t lo = k > 0 ? up[k - 1] | dn[k - 1] : 0;
      const std::uint64_t hi = k + 1 < nw ? up[k + 1] | dn[k + 1] : 0;
      act[k] = m | m << 1 | m << 2 | m >> 1 | m >> 2 | lo >> 63 | lo >> 62 | hi << 63 | hi << 62;
    }
    return for_each_run(act, nb, [&](int b, int e) noexcept { return scan_blocks(y, b, e, sink); });
  };
  // Row 4k is even, 4k + 1 odd; 4k + 1 < height (even) always.
  int p = region.y & ~3;
  for (; p < region.bottom(); p += 4) {
    if (p + 1 < region.y) continue;  // rows p + 2, p + 3 follow the next pair
    blink_screen_rows<Pixel>(frame, p, region.x, region.width, thr[0], thr[1], bound, bound + nw);
    StageSink st{nullptr, region.x, stage, 0, frame.width(), frame.height()};
    for (int r = 0; r < 2; ++r) {
      const int y = p + r;
      if (y < region.y || y >= region.bottom()) continue;
      st.m = row_mask(y);
      std::fill(st.m, st.m + nw, std::uint64_t{0});
      for_each_run(bound + static_cast<std::size_t>(r) * nw, nb,
                   [&](int b, int e) noexcept { return scan_blocks(y, b, e, st); });
    }
    for (int y = std::max(p - 2, region.y); y < p; ++y)
      if (!other_row(y)) return false;
    for (int i = 0; i < st.n; ++i) {
      const BlobPixel& c = stage[i];
      if (!sink.push(c.x, c.y, static_cast<std::int32_t>(c.response))) return false;
    }
  }
  for (int y = std::max(p - 2, region.y); y < std::min(p, region.bottom()); ++y)
    if (!other_row(y)) return false;
  return true;
}

}  // namespace trocar::vision
