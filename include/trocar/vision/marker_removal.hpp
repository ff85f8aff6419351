// Marker removal for display (Krupa 2003 §III, last paragraph): every pixel of a detected
// marker lies on its lit field's rows; it is replaced by the mean of the two neighbouring lines of
// the other field, which the marker's light does not touch, so the surgeon sees no blinking.
#pragma once

#include <algorithm>
#include <span>

#include "trocar/core/image.hpp"
#include "trocar/core/result.hpp"
#include "trocar/vision/blink_filter.hpp"
#include "trocar/vision/blob.hpp"

namespace trocar::vision {

/// Removes the blobs from `frame` in place: within each blob's bounding box grown by `margin`
/// pixels plus half its size (the faint fringe below the threshold blinks too), every row of the blob's field
/// is replaced by the mean of the other field's rows above and below. Allocation-free.
template <BlinkPixel P>
Status remove_markers(ImageView<P> frame, std::span<const Blob> blobs, int margin = 2) noexcept {
  TROCAR_TRY(check_frame(ImageView<const P>(frame)));
  if (margin < 0 || margin > 64)
    return fail(Errc::kInvalidArgument, "remove_markers: margin must be in [0, 64]");
  const int W = frame.width();
  const int H = frame.height();
  for (const Blob& b : blobs) {
    // Diffuse spots reach beyond their detected pixels: grow by half the box as well.
    const int g = margin + std::max(b.bbox.width, b.bbox.height) / 2;
    const Rect r =
        Rect{b.bbox.x - g, b.bbox.y - g, b.bbox.width + 2 * g, b.bbox.height + 2 * g}.intersect(frame.rect());
    if (r.empty()) continue;
    const int parity = first_row(b.field);
    int y = r.y + (((r.y & 1) != parity) ? 1 : 0);
    for (; y < r.bottom(); y += 2) {
      const P* up = frame.row(y > 0 ? y - 1 : y + 1);
      const P* dn = frame.row(y + 1 < H ? y + 1 : y - 1);
      P* row = frame.row(y);
      const int x1 = std::min(W, r.right());
      for (int x = r.x; x < x1; ++x)
        row[x] = static_cast<P>((static_cast<unsigned>(up[x]) + static_cast<unsigned>(dn[x]) + 1u) / 2u);
    }
  }
  return ok();
}

}  // namespace trocar::vision
