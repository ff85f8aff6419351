// Laser spots on saturated highlights (Krupa 2003 §III, the S/N check): pixels where the lit field
// is clipped and the other field is within the threshold of the clip level carry no blink signal
// (unobservable); a spot touching them is regrown on its observable lit pixels, joined across them.
#pragma once

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "trocar/core/image.hpp"
#include "trocar/core/types.hpp"
#include "trocar/vision/blink_taps.hpp"
#include "trocar/vision/blob.hpp"
#include "trocar/vision/labelling.hpp"

namespace trocar::vision {

/// Settings of the saturation-aware spot (MarkerDetectorConfig::saturation).
struct SaturationParams {
  bool enabled{true};  ///< regrow and judge laser spots that touch unobservable pixels
  int margin{6};       ///< px around the blob's box searched for its observable pixels [1, 16]
  int max_box{48};     ///< larger blobs (not a spot) are left as they are, px [8, 64]
  double max_centre_sigma{
      0.5};  ///< a partly unobservable spot passes only with a fitted centre this sure, px
};

/// Pixel (x, y) of a lit row is unobservable: clipped (>= sat), and the other field's mean there
/// within t_amp grey levels (the threshold as an amplitude) of the clip level, so the largest
/// demodulated amplitude the data allow, sat - (I(y-1) + I(y+1)) / 2, cannot tell lit from unlit.
/// Needs 1 <= y <= height - 2.
template <class Pixel>
[[nodiscard]] bool unobservable_at(ImageView<const Pixel> f, int x, int y, int sat, double t_amp) noexcept {
  const int v = f(x, y);
  if (v < sat) return false;
  const double other = 0.5 * (static_cast<double>(f(x, y - 1)) + static_cast<double>(f(x, y + 1)));
  return static_cast<double>(sat) - other < t_amp;
}

/// The fixed workspace of regrow_saturated_spot() (no allocation; a window of at most
/// kMaxW x 2 kMaxRows frame pixels).
struct SaturatedSpotWork {
  static constexpr int kMaxW = 80;
  static constexpr int kMaxRows = 40;
  std::array<std::uint8_t, kMaxW * kMaxRows> state{};  // 0 unknown, 1 lit, 2 unobservable, 3 dark
  std::array<std::uint8_t, kMaxW * kMaxRows> reached{};
  std::array<std::int16_t, 2 * kMaxW * kMaxRows> queue{};
};

/// What regrow_saturated_spot() found in its window.
struct SaturatedSpot {
  int lit{0};           ///< observable lit pixels connected to the blob (written to `out`)
  int unobservable{0};  ///< unobservable pixels connected to them
  Rect window{};        ///< the searched window (frame coordinates)
};

/// The connected set, within the blob's box grown by `margin` (rows of the blob's field), of the
/// blob's pixels, the lit pixels (blink response > thr, observable) and the unobservable ones; a
/// path may cross unobservable pixels (they are neither lit nor unlit), so parts of one spot split
/// by a saturated band are joined. The lit pixels are written to out (raster order, at most cap).
/// `reached(x, y)` afterwards tells whether a pixel of the window belongs to the set.
template <class Pixel>
SaturatedSpot regrow_saturated_spot(ImageView<const Pixel> frame, const Blob& b, int margin, std::int32_t thr,
                                    int sat, double t_amp, SaturatedSpotWork& w, BlobPixel* out,
                                    int cap) noexcept {
  SaturatedSpot res{};
  const int parity = b.bbox.y & 1;
  Rect win = Rect{b.bbox.x - margin, b.bbox.y - 2 * (margin / 2), b.bbox.width + 2 * margin,
                  b.bbox.height + 4 * (margin / 2)}
                 .intersect(Rect{2, 2, frame.width() - 4, frame.height() - 4});
  if (win.empty()) return res;
  if ((win.y & 1) != parity) {
    ++win.y;
    --win.height;
  }
  const int cols = std::min(win.width, SaturatedSpotWork::kMaxW);
  const int rows = std::min((win.height + 1) / 2, SaturatedSpotWork::kMaxRows);
  win.width = cols;
  win.height = 2 * rows - 1;
  res.window = win;
  const auto idx = [&](int x, int y) noexcept { return ((y - win.y) / 2) * cols + (x - win.x); };
  std::fill(w.state.begin(), w.state.begin() + rows * cols, std::uint8_t{0});
  std::fill(w.reached.begin(), w.reached.begin() + rows * cols, std::uint8_t{0});
  const auto classify = [&](int x, int y) noexcept -> std::uint8_t {
    std::uint8_t& s = w.state[static_cast<std::size_t>(idx(x, y))];
    if (s == 0) {
      if (unobservable_at<Pixel>(frame, x, y, sat, t_amp))
        s = 2;
      else
        s = blink_response_at<Pixel>(frame, x, y) > thr ? 1 : 3;
    }
    return s;
  };
  int head = 0, tail = 0;
  const auto push = [&](int x, int y) noexcept {
    w.reached[static_cast<std::size_t>(idx(x, y))] = 1;
    w.queue[static_cast<std::size_t>(tail++)] = static_cast<std::int16_t>(x - win.x);
    w.queue[static_cast<std::size_t>(tail++)] = static_cast<std::int16_t>(y - win.y);
  };
  for (const BlobPixel& q : b.pixels) {
    if (!win.contains(q.x, q.y) || w.reached[static_cast<std::size_t>(idx(q.x, q.y))] != 0) continue;
    if (classify(q.x, q.y) == 1) push(q.x, q.y);
  }
  while (head < tail) {
    const int x0 = win.x + w.queue[static_cast<std::size_t>(head)];
    const int y0 = win.y + w.queue[static_cast<std::size_t>(head + 1)];
    head += 2;
    for (int dy = -2; dy <= 2; dy += 2)
      for (int dx = -1; dx <= 1; ++dx) {
        const int x = x0 + dx, y = y0 + dy;
        if (!win.contains(x, y) || w.reached[static_cast<std::size_t>(idx(x, y))] != 0) continue;
        const std::uint8_t s = classify(x, y);
        if (s == 1 || s == 2) push(x, y);
      }
  }
  for (int y = win.y; y < win.bottom(); y += 2)
    for (int x = win.x; x < win.right(); ++x) {
      const std::size_t i = static_cast<std::size_t>(idx(x, y));
      if (w.reached[i] == 0) continue;
      if (w.state[i] == 2) {
        ++res.unobservable;
      } else if (res.lit < cap) {
        out[res.lit++] = BlobPixel{x, y, static_cast<float>(blink_response_at<Pixel>(frame, x, y))};
      }
    }
  return res;
}

/// Whether window pixel (x, y) belongs to the last regrow_saturated_spot() set of `win`.
[[nodiscard]] inline bool saturated_reached(const SaturatedSpotWork& w, const Rect& win, int x,
                                            int y) noexcept {
  if (!win.contains(x, y) || ((y - win.y) & 1) != 0) return false;
  const int cols = win.width;
  return w.reached[static_cast<std::size_t>(((y - win.y) / 2) * cols + (x - win.x))] != 0;
}

/// Sets a blob's pixels, count, response sum, centroid, box and elongation from `px` (non-empty,
/// positive responses); its centre becomes the centroid.
inline void set_blob_pixels(Blob& b, std::span<const BlobPixel> px) noexcept {
  CandidateSet s{0.0, 0.0, 0.0, 0, px[0].x, px[0].y, px[0].x, px[0].y, -1, 0.0, 0.0, 0.0, 0.0, 0.0};
  for (const BlobPixel& q : px) {
    const double r = q.response;
    s.sw += r;
    s.swx += r * q.x;
    s.swy += r * q.y;
    ++s.n;
    s.x0 = std::min(s.x0, q.x);
    s.x1 = std::max(s.x1, q.x);
    s.y0 = std::min(s.y0, q.y);
    s.y1 = std::max(s.y1, q.y);
    s.sx += q.x;
    s.sy += q.y;
    s.sxx += static_cast<double>(q.x) * q.x;
    s.syy += static_cast<double>(q.y) * q.y;
    s.sxy += static_cast<double>(q.x) * q.y;
  }
  b.pixels = px;
  b.pixel_count = s.n;
  b.response_sum = s.sw;
  b.centroid = Vec2<double>(s.swx / s.sw, s.swy / s.sw);
  b.centre = b.centroid;
  b.bbox = Rect{s.x0, s.y0, s.x1 - s.x0 + 1, s.y1 - s.y0 + 1};
  b.elongation = set_elongation(s);
}

}  // namespace trocar::vision
